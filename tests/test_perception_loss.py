"""The region-masked angle and width terms of the LRGN loss (the CPU preset's choice)."""

import pytest
import torch

from transplanter.perception.loss import LossWeights, grasp_loss


def _batch(k=12, h=8):
    torch.manual_seed(0)
    region = torch.zeros(2, h, h)
    region[0, 3:5, 3:5] = 1.0
    angle_bin = torch.full((2, h, h), -1, dtype=torch.int64)
    angle_bin[0, 3:5, 3:5] = 2
    width = region * 0.1
    outputs = {"region": torch.randn(2, 1, h, h), "angle": torch.randn(2, k, h, h),
               "width": torch.randn(2, 1, h, h)}
    return outputs, region, angle_bin, width


def test_region_mask_ignores_pixels_outside_the_region():
    outputs, region, angle_bin, width = _batch()
    changed = {k: v.clone() for k, v in outputs.items()}
    changed["angle"][1] += 5.0  # the second crop is empty: no region pixel
    changed["width"][0, :, 0, 0] -= 5.0  # outside the region of the first crop
    masked = LossWeights(mask="region")
    a = grasp_loss(outputs, region, angle_bin, width, masked)
    b = grasp_loss(changed, region, angle_bin, width, masked)
    assert torch.allclose(a["angle"], b["angle"]) and torch.allclose(a["width"], b["width"])
    full_a = grasp_loss(outputs, region, angle_bin, width)
    full_b = grasp_loss(changed, region, angle_bin, width)
    assert not torch.allclose(full_a["angle"], full_b["angle"])


def test_region_mask_rewards_the_labelled_bins():
    outputs, region, angle_bin, width = _batch()
    right = {k: v.clone() for k, v in outputs.items()}
    wrong = {k: v.clone() for k, v in outputs.items()}
    right["angle"][0, 2, 3:5, 3:5] += 4.0
    right["angle"][0, 8, 3:5, 3:5] += 4.0  # bin 2 + K/2: the same two-finger grasp
    wrong["angle"][0, 5, 3:5, 3:5] += 4.0
    masked = LossWeights(mask="region")
    base = grasp_loss(outputs, region, angle_bin, width, masked)["angle"]
    assert grasp_loss(right, region, angle_bin, width, masked)["angle"] < base
    assert grasp_loss(wrong, region, angle_bin, width, masked)["angle"] > base


def test_support_mask_adds_the_skeleton_term():
    outputs, region, angle_bin, width = _batch()
    support_bin = torch.full_like(angle_bin, -1)
    support_bin[0, 0:3, 5] = 2  # a skeleton away from the region, same grasp
    support_width = (support_bin >= 0).float() * 0.1
    masked, support = LossWeights(mask="region"), LossWeights(mask="support")
    base = grasp_loss(outputs, region, angle_bin, width, masked)
    with_support = grasp_loss(outputs, region, angle_bin, width, support, support_bin,
                              support_width)
    assert with_support["angle"] > base["angle"] and with_support["width"] > base["width"]
    # Raising the labelled bins on the skeleton lowers only the support loss.
    right = {k: v.clone() for k, v in outputs.items()}
    right["angle"][0, 2, 0:3, 5] += 4.0
    right["angle"][0, 8, 0:3, 5] += 4.0
    assert torch.allclose(grasp_loss(right, region, angle_bin, width, masked)["angle"],
                          base["angle"])
    assert grasp_loss(right, region, angle_bin, width, support, support_bin,
                      support_width)["angle"] < with_support["angle"]
    with pytest.raises(ValueError, match="support_bin"):
        grasp_loss(outputs, region, angle_bin, width, support)


def test_unknown_mask_is_refused():
    with pytest.raises(ValueError, match="loss mask must be one of"):
        LossWeights(mask="edges")


def test_compact_weights_halve_the_file_and_load_into_fp32(tmp_path):
    from transplanter.perception.detector import GraspDetector
    from transplanter.perception.lrgn import LRGN, LRGNConfig
    from transplanter.perception.model_card import compact_weights
    from transplanter.perception.train import PRESETS, weights_dict

    torch.manual_seed(0)
    model = LRGN(LRGNConfig.named("baseline"))
    full = weights_dict(model, PRESETS["cpu"])
    torch.save(full, tmp_path / "full.pt")
    torch.save(compact_weights(full), tmp_path / "half.pt")
    assert (tmp_path / "half.pt").stat().st_size < 0.6 * (tmp_path / "full.pt").stat().st_size
    det = GraspDetector(tmp_path / "half.pt", precision="fp32")
    for k, v in det.model.state_dict().items():
        if v.dtype.is_floating_point:
            assert v.dtype == torch.float32
            assert torch.allclose(v, full["model"][k], rtol=1e-2, atol=1e-6), k


@pytest.mark.parametrize("mask", ["region", "support"])
def test_low_resolution_angle_logits_give_the_full_size_loss(mask):
    """The angle logits at the heads' 1/4 resolution, sampled at the labelled pixels, give the
    loss of their full-size bilinear upsampling, edges and corners included."""
    import torch.nn.functional as F

    torch.manual_seed(1)
    low = torch.randn(2, 12, 5, 5)
    full = F.interpolate(low, size=(20, 20), mode="bilinear", align_corners=False)
    angle_bin = torch.full((2, 20, 20), -1, dtype=torch.int64)
    angle_bin[0, 0:3, 0:4] = 3
    angle_bin[1, 17:20, 15:20] = 11
    support_bin = torch.full((2, 20, 20), -1, dtype=torch.int64)
    support_bin[0, 8:12, 2:18] = 7
    region = (angle_bin >= 0).float()
    width = 0.2 * region
    support_width = 0.3 * (support_bin >= 0).float()
    rest = {"region": torch.randn(2, 1, 20, 20), "width": torch.randn(2, 1, 20, 20)}
    weights = LossWeights(mask=mask)
    dense = grasp_loss({**rest, "angle": full}, region, angle_bin, width, weights, support_bin,
                       support_width)
    sparse = grasp_loss({**rest, "angle": low}, region, angle_bin, width, weights, support_bin,
                        support_width)
    for k in dense:
        assert torch.allclose(dense[k], sparse[k], atol=1e-5), k
    with pytest.raises(ValueError, match="full size"):
        grasp_loss({**rest, "angle": low}, region, angle_bin, width, LossWeights(mask="all"))


def test_the_region_weight_scales_the_region_term_alone():
    outputs, region, angle_bin, width = _batch()
    one = grasp_loss(outputs, region, angle_bin, width, LossWeights(mask="region"))
    fifty = grasp_loss(outputs, region, angle_bin, width, LossWeights(mask="region", region=50.0))
    assert torch.allclose(fifty["loss"] - one["loss"], 49.0 * one["region"], atol=1e-5)
    for k in ("region", "angle", "width"):
        assert torch.equal(fifty[k], one[k])
        with pytest.raises(ValueError, match=f"loss weight {k} must be > 0"):
            LossWeights(**{k: 0.0})
