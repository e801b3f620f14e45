"""Coarse to fine (train --zoom): training items seen as the square of a fraction of the crop's
side centred at the stem base, and the detector's second pass so centred on its first grasp,
whose candidates come back in the whole crop's pixels and come first."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from test_perception import TINY, monkeypatch_module, tiny_variant, write_dataset  # noqa: F401
from test_window import _peaked_maps

from planning.label_file import read_label
from transplanter.perception import encoding
from transplanter.perception.data import GraspDataset, load_image
from transplanter.perception.detector import GraspDetector, checkpoint_zoom
from transplanter.perception.lrgn import LRGN, LRGNConfig
from transplanter.perception.train import TrainConfig, weights_dict


def test_zoom_affine_centres_the_window_and_halves_the_pixel():
    """The centre lands in the input's middle, the window's outer edges (side = 0.5 of the
    crop) on the input's, and zoom_image is that map: a bright pixel at the centre comes out
    in the middle of the input."""
    A = encoding.zoom_affine(100, 32, 0.5, (40.0, 61.0))
    assert np.allclose(A @ [40.0, 61.0, 1.0], [15.5, 15.5])
    side = encoding.window_px(100, 0.5)[1]
    for dx, x_in in ((-0.5 * side, -0.5), (0.5 * side, 31.5)):
        assert np.allclose(A @ [40.0 + dx, 61.0 + dx, 1.0], [x_in, x_in])
    image = np.zeros((100, 100, 3), np.uint8)
    image[59:63, 38:42] = 255  # a 4 x 4 block around (40, 61) (u 38-41, v 59-62)
    out = encoding.zoom_image(image, 32, 0.5, (39.5, 60.5))
    v, u = np.unravel_index(np.argmax(out[..., 0]), out.shape[:2])
    assert abs(u - 15.5) <= 1 and abs(v - 15.5) <= 1
    assert out[..., 0].max() > 200 and out[0, 0, 0] == 0  # resized, then a subpixel shift
    with pytest.raises(ValueError, match="zoom window's centre must be two finite"):
        encoding.zoom_image(image, 32, 0.5, (np.nan, 3.0))


@pytest.mark.parametrize("bad", [(1.0, 0.5, 1.0), (-0.2, 0.5, 1.0), (0.5, 0.0, 1.0),
                                 (0.5, 1.5, 1.0), (0.5, 0.5, -1.0), (math.nan, 0.5, 1.0),
                                 ("half", 0.5, 1.0)])
def test_a_bad_zoom_is_refused(bad):
    with pytest.raises(ValueError, match="zoom"):
        encoding.check_zoom(*bad)
    with pytest.raises(ValueError, match="zoom"):
        TrainConfig(zoom=bad[0], zoom_share=bad[1], zoom_jitter_mm=bad[2])


@pytest.mark.parametrize("bad", [1.0, -0.2, math.nan, "half"])
def test_a_bad_zoom_in_weights_is_refused(bad):
    with pytest.raises(ValueError, match="bad zoom"):
        checkpoint_zoom({"zoom": bad}, "w.pt")
    assert checkpoint_zoom({}) == 0.0  # weights written before zoom decode in one pass


def test_zoom_and_window_exclude_each_other():
    with pytest.raises(ValueError, match="zoom and window exclude each other"):
        TrainConfig(zoom=0.5, window=0.7)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """write_dataset's crops, each seedling's stem base moved to its reference grasp point
    (write_dataset puts every stem at the tray origin, off the crops) and empty cells' to NaN,
    as `transplanter dataset` writes them."""
    root = write_dataset(tmp_path_factory.mktemp("zoom"), size=64)
    for path in sorted((root / "labels").glob("*.npz")):
        with np.load(path) as z:
            arrays = dict(z)
        label = read_label(path)
        grasp = np.asarray(label["grasp"], float)
        stem = (1e3 * label["crop_frame"].to_tray(grasp[None, :2])[0]
                if np.isfinite(grasp).all() else np.full(2, np.nan))
        np.savez(path, **(arrays | {"stem_xy_mm": stem}))
    return root


def test_zoomed_items_follow_the_window_at_the_stem_base(dataset):
    """Without jitter or augmentation, every item of a dataset with zoom share 1 is the crop
    through zoom_affine centred at its stem base (from the label's stem_xy_mm and crop frame):
    image, quality target and reference grasp, whose opening is twice that of the whole view."""
    zoomed = GraspDataset(dataset, "all", 32, target="quality", zoom=0.5, zoom_share=1.0,
                          zoom_jitter_mm=0.0)
    whole = GraspDataset(dataset, "all", 32, target="quality")
    seen = 0
    for i, s in enumerate(zoomed.samples):
        item = zoomed[i]
        label = read_label(s.label)
        centre = (np.full(2, 0.5 * 63) if s.empty  # an empty cell: the crop's centre
                  else label["crop_frame"].to_crop(1e-3 * np.asarray(label["stem_xy_mm"])[None])[0])
        A = encoding.zoom_affine(64, 32, 0.5, centre)
        expect = encoding.zoom_image(load_image(s.image), 32, 0.5, centre)
        assert np.array_equal(item["image"].numpy(), expect)
        assert item["region"].shape == (32, 32)
        if s.empty:
            assert not item["region"].any()
            continue
        u, v, phi, w = encoding.transform_grasp(label["grasp"], A)
        assert np.isclose(w, 2 * whole.decoded(i)["grasp_in"][3])
        if 0 <= u < 32 and 0 <= v < 32 and item["region"].sum() > 0:
            seen += 1
            # the quality target peaks where the label's grasp moved to
            vv, uu = np.unravel_index(int(item["region"].argmax()), (32, 32))
            assert np.hypot(uu - u, vv - v) <= 3.0
    assert seen >= 2


def test_zoom_share_and_jitter_pick_items_reproducibly(dataset):
    """About the share of items is zoomed (their quality target covers more input pixels),
    the same ones in a second dataset of the same seed, and the jitter moves the window."""
    a = GraspDataset(dataset, "all", 32, target="quality", zoom=0.5, zoom_share=0.5, seed=3)
    b = GraspDataset(dataset, "all", 32, target="quality", zoom=0.5, zoom_share=0.5, seed=3)
    # write_dataset's crops are 2.4 mm a pixel: a jitter of 1.5 mm would move the window by
    # less than a pixel
    a.zoom_jitter_mm = b.zoom_jitter_mm = 10.0
    still = GraspDataset(dataset, "all", 32, target="quality", zoom=0.5, zoom_share=1.0,
                         zoom_jitter_mm=0.0, seed=3)
    flat = GraspDataset(dataset, "all", 32, target="quality")
    n = len(a.samples)
    items = range(8 * n)  # copies of each sample (epoch_pool's item numbers)
    zoomed = [not torch.equal(a[i]["image"], flat[i]["image"]) for i in items]
    assert 0.3 < np.mean(zoomed) < 0.7
    assert all(torch.equal(a[i]["image"], b[i]["image"]) for i in items)
    moved = [not torch.equal(a[i]["image"], still[i % n]["image"])
             for i, z in zip(items, zoomed, strict=True) if z]
    assert np.mean(moved) > 0.9


def _model():
    torch.manual_seed(0)
    model = LRGN(LRGNConfig.named("baseline", **TINY))
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.2 * torch.randn_like(p))
    return model


def test_fine_pass_candidates_come_back_in_the_crops_pixels():
    """A peak at input pixel (u, v) of the fine pass (zoom 0.5 of a 64 px crop at 32 px input:
    one crop px per input px) centred at (cu, cv) lies at (cu - 15.5 + u, cv - 15.5 + v), its
    opening one crop px per input px."""
    det = GraspDetector.from_model(_model(), input_size=32, precision="fp32", candidates=1,
                                   sigma_input_px=0.5, zoom=0.5)
    centre = (30.0, 37.0)
    (d,) = det.decode(_peaked_maps(32, 20, 7), 64, affines=det.fine_affines(64, [centre]))
    assert np.allclose((d.best.u, d.best.v), (30.0 - 15.5 + 20, 37.0 - 15.5 + 7))
    assert np.isclose(d.best.w, 0.1 * encoding.WIDTH_SCALE)


def test_detector_adds_the_fine_pass_from_its_weights(tmp_path, monkeypatch):
    """Weights with a zoom make a two-pass detector: the fine pass looks where the first pass's
    best grasp is, its candidates come first and the first pass's near them are dropped; a
    cell the first pass calls empty is not looked at again; zoom=False decodes one pass.
    (The network's maps are replaced by peaks at known input pixels: 64 px crops, 32 px
    input, two crop px per input px in the first pass, one in the fine pass.)"""
    cfg = TrainConfig(input_size=32, zoom=0.5)
    torch.save(weights_dict(_model(), cfg, {"empty_threshold": 0.5}), tmp_path / "w.pt")
    det = GraspDetector(tmp_path / "w.pt", precision="fp32", candidates=3, sigma_input_px=0.3)
    assert det.zoom == 0.5
    assert GraspDetector(tmp_path / "w.pt", zoom=False).zoom == 0.0
    centres = []

    def maps(crops, centres_=None):
        centres.append(centres_)
        m = {"region": torch.zeros(len(crops), 1, 32, 32),
             "angle": torch.zeros(len(crops), 120, 32, 32),
             "width": torch.full((len(crops), 1, 32, 32), 0.05)}
        peaks = ([(31, 16, 0.9)] if centres_ is not None
                 else [(10, 11, 0.9), (17, 11, 0.8), (25, 25, 0.7)])
        for u, v, value in peaks:
            m["region"][0, 0, v, u] = value
            m["angle"][0, 10, v, u] = 1.0
        if centres_ is None:
            m["region"][1, 0, 5, 5] = 0.2  # below the empty threshold
        return m

    monkeypatch.setattr(det, "predict_maps", maps)
    out = det.detect(np.zeros((2, 64, 64, 3), np.uint8))
    assert centres[0] is None and np.allclose(centres[1], [[20.5, 22.5]])  # the seedling only
    got = [(round(c.u, 3), round(c.v, 3)) for c in out[0].candidates]
    # fine (31, 16) -> 20.5 - 15.5 + 31, 22.5 - 15.5 + 16; coarse (17, 11) -> (34.5, 22.5) is
    # within 10 crop px of it and dropped; the coarse best and (25, 25) -> (50.5, 50.5) stay
    assert got == [(36.0, 23.0), (20.5, 22.5), (50.5, 50.5)]
    assert out[1].empty and len(centres) == 2
    assert not out[0].empty


@pytest.mark.usefixtures("tiny_variant")
def test_train_zoom_reaches_the_weights_and_the_report(dataset, tmp_path, capsys):
    from transplanter.cli import main

    rc = main(["train", "--data", str(dataset), "--out", str(tmp_path / "bad"), "--zoom", "1.5",
               "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "zoom must be" in err
    assert not (tmp_path / "bad").exists()
    rc = main(["train", "--data", str(dataset), "--out", str(tmp_path / "run"), "--epochs", "1",
               "--batch-size", "4", "--input-size", "48", "--zoom", "0.5", "--zoom-jitter-mm",
               "0.5", "--no-progress"])
    assert rc == 0
    weights = torch.load(tmp_path / "run" / "weights.pt", weights_only=True)
    assert weights["zoom"] == 0.5
    assert weights["val"] is not None  # validated with the fine pass
    capsys.readouterr()
    assert main(["evaluate", "--data", str(dataset), "--weights", str(tmp_path / "run" /
                 "weights.pt"), "--speed-repeats", "0", "--no-truth"]) == 0
    head = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("split"))
    assert "then a second pass over the 0.5 of each crop's side centred at the first grasp" in head
    assert main(["evaluate", "--data", str(dataset), "--weights", str(tmp_path / "run" /
                 "weights.pt"), "--speed-repeats", "0", "--no-truth", "--one-pass"]) == 0
    head = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("split"))
    assert "second pass" not in head
