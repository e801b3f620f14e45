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


def test_unknown_mask_is_refused():
    with pytest.raises(ValueError, match="loss mask must be one of"):
        LossWeights(mask="edges")
