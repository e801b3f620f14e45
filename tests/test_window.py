"""The network's window: the centred fraction of each crop's side that is resized to the input
(train --window). The labels follow it in training, the detector cuts crops to it and returns
candidates in the whole crop's pixels, and the weights carry it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from test_perception import TINY, monkeypatch_module, tiny_variant, write_dataset  # noqa: F401

from transplanter.perception import encoding
from transplanter.perception.data import GraspDataset
from transplanter.perception.detector import GraspDetector, checkpoint_window
from transplanter.perception.lrgn import LRGN, LRGNConfig
from transplanter.perception.train import TrainConfig, weights_dict


def test_window_affine_is_the_cut_and_resize_of_window_image():
    """Warping a crop with window_affine gives what slicing the window and resizing gives
    (upscaling, where both interpolate bilinearly), and the map sends the window's edges to
    the input's."""
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (100, 100, 3), dtype=np.uint8)
    offset, side = encoding.window_px(100, 0.5)
    assert (offset, side) == (25, 50)
    cut = encoding.window_image(image, 64, 0.5)
    warped = encoding.warp_image(image, encoding.window_affine(100, 64, 0.5), 64)
    assert cut.shape == (64, 64, 3)
    # inside the outer ring (whose samples fall a fraction of a pixel outside the window:
    # the warp reads the neighbours there, the cut its own edge)
    assert np.abs(cut.astype(int) - warped.astype(int))[1:-1, 1:-1].max() <= 1
    A = encoding.window_affine(100, 64, 0.5)
    # pixel-centre convention: the window's outer edges (-0.5 and side - 0.5) meet the input's
    for x_crop, x_in in ((offset - 0.5, -0.5), (offset + side - 0.5, 63.5)):
        assert np.allclose(A @ [x_crop, x_crop, 1.0], [x_in, x_in])
    assert np.array_equal(encoding.window_image(image, 100, 1.0), image)


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.2, math.nan, "wide", None])
def test_a_window_outside_zero_one_is_refused(dataset, bad):
    with pytest.raises(ValueError, match=r"window must be .*\(0, 1\]"):
        encoding.window_px(350, bad)
    with pytest.raises(ValueError, match="window must be"):
        GraspDataset(dataset, "train", 48, window=bad)
    with pytest.raises(ValueError, match="window must be"):
        TrainConfig(window=bad)
    with pytest.raises(ValueError, match="bad window"):
        checkpoint_window({"window": bad}, "w.pt")
    assert checkpoint_window({}) == 1.0  # weights written before windows see the whole crop


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("win"), size=64)


def test_labels_follow_the_window(dataset):
    """At window 0.5 the region covers four times the input pixels, and the reference grasp in
    input pixels is the crop's grasp through the window's map (its opening twice as wide)."""
    whole = GraspDataset(dataset, "all", 32, window=1.0)
    half = GraspDataset(dataset, "all", 32, window=0.5)
    seen = 0
    for i in range(len(whole)):
        a, b = whole.decoded(i), half.decoded(i)
        assert np.array_equal(a["grasp"], b["grasp"], equal_nan=True)  # crop px: unchanged
        if a["empty"]:
            assert not b["region"].any()
            continue
        u, v, phi, w = a["grasp"]
        expect = encoding.transform_grasp(a["grasp"], encoding.window_affine(64, 32, 0.5))
        assert np.allclose(b["grasp_in"], expect)
        assert np.isclose(b["grasp_in"][3], 2 * a["grasp_in"][3])
        inside = 16 + 1 <= u <= 48 - 2 and 16 + 1 <= v <= 48 - 2
        if inside:  # a region wholly inside the window: 4x the pixels, give or take its rim
            seen += 1
            ratio = b["region"].sum() / a["region"].sum()
            assert 3.0 < ratio < 5.5, ratio
    assert seen >= 2


def _peaked_maps(size: int, u: int, v: int, k: int = 120, bin_: int = 10, width: float = 0.1):
    region = torch.zeros(1, 1, size, size)
    region[0, 0, v, u] = 1.0
    angle = torch.zeros(1, k, size, size)
    angle[0, bin_, v, u] = 1.0
    return {"region": region, "angle": angle,
            "width": torch.full((1, 1, size, size), width)}


def test_detector_returns_candidates_in_the_whole_crops_pixels():
    """A peak at input pixel (u, v) of a detector with window 0.5 on 64 px crops lies at
    16 + (u + 0.5) * 1 - 0.5 crop px (window 32 px, input 32 px), with the opening in crop
    pixels; the same peak without a window lies at (u + 0.5) * 2 - 0.5."""
    model = LRGN(LRGNConfig.named("baseline", **TINY))
    det = GraspDetector.from_model(model, input_size=32, precision="fp32", candidates=1,
                                   sigma_input_px=0.5, window=0.5)
    (d,) = det.decode(_peaked_maps(32, 20, 7), crop_size=64)
    c = d.best
    assert (c.u, c.v) == (16 + 20.0, 16 + 7.0)
    assert np.isclose(c.w, 0.1 * encoding.WIDTH_SCALE * 1.0)
    whole = GraspDetector.from_model(model, input_size=32, precision="fp32", candidates=1,
                                     sigma_input_px=0.5)
    (d,) = whole.decode(_peaked_maps(32, 20, 7), crop_size=64)
    assert (d.best.u, d.best.v) == (2 * 20 + 0.5, 2 * 7 + 0.5)
    assert np.isclose(d.best.w, 0.1 * encoding.WIDTH_SCALE * 2.0)


def test_detector_sees_only_the_window(tmp_path):
    """The weights carry their window, and the detector they make feeds the network the
    crop's window: a crop changed only outside it gives the same maps, one changed inside it
    different ones; without the window both change them."""
    torch.manual_seed(0)
    model = LRGN(LRGNConfig.named("baseline", **TINY))
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.2 * torch.randn_like(p))
    cfg = TrainConfig(input_size=32, window=0.5)
    torch.save(weights_dict(model, cfg), tmp_path / "w.pt")
    det = GraspDetector(tmp_path / "w.pt", precision="fp32")
    assert det.window == 0.5
    rng = np.random.default_rng(1)
    crop = rng.integers(0, 255, (1, 64, 64, 3), dtype=np.uint8)
    outside, inside = crop.copy(), crop.copy()
    outside[:, :10] = 0  # rows 0-9: outside the window (rows 16-47)
    inside[:, 30:34, 30:34] = 255
    base = det.predict_maps(crop)["region"]
    assert torch.equal(det.predict_maps(outside)["region"], base)
    assert not torch.allclose(det.predict_maps(inside)["region"], base)
    det.window = 1.0
    assert not torch.allclose(det.predict_maps(outside)["region"], det.predict_maps(crop)["region"])


@pytest.mark.usefixtures("tiny_variant")
def test_train_window_reaches_the_weights_and_a_bad_one_is_refused(dataset, tmp_path, capsys):
    from transplanter.cli import main

    rc = main(["train", "--data", str(dataset), "--out", str(tmp_path / "bad"), "--window",
               "1.5", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "window must be" in err
    assert not (tmp_path / "bad").exists()
    rc = main(["train", "--data", str(dataset), "--out", str(tmp_path / "run"), "--epochs", "1",
               "--batch-size", "4", "--input-size", "48", "--window", "0.75", "--no-progress"])
    assert rc == 0
    weights = torch.load(tmp_path / "run" / "weights.pt", weights_only=True)
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert weights["window"] == 0.75 and state["train_config"]["window"] == 0.75
    assert GraspDetector(tmp_path / "run" / "weights.pt").window == 0.75
    capsys.readouterr()
    assert main(["evaluate", "--data", str(dataset), "--weights", str(tmp_path / "run" /
                 "weights.pt"), "--speed-repeats", "0"]) == 0
    head = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("split"))
    assert "the network seeing the centred 0.75 of each crop's side" in head
