"""LRGN perception: network shapes and sizes, label encoding and augmentation, loss, training,
resume, the detector and its checkpoint errors, evaluation. Tiny inputs, fp32."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from planning.frames import CameraModel, CropFrame, image_angle
from planning.grasp import angle_distance
from transplanter.perception import encoding
from transplanter.perception.data import (
    EDGE_MM,
    OFF_CENTRE_MM,
    QUALITY_FLOOR,
    SHIFT_MM,
    GraspDataset,
    load_label,
    read_manifest,
    shift_mm,
)
from transplanter.perception.detector import GraspDetector
from transplanter.perception.evaluate import evaluate_split, score_detections
from transplanter.perception.loss import LossWeights, angle_bce, bce_with_logits, grasp_loss
from transplanter.perception.lrgn import (
    LRGN,
    LRGNConfig,
    count_flops,
    count_parameters,
    normalise,
)
from transplanter.perception.mobilenet import DepthwiseConv2d, MobileNetV2Features
from transplanter.perception.train import TrainConfig, train

TINY = dict(drm_channels=64, branch_channels=32, shallow_channels=16, fuse_channels=32,
            head_channels=16, dropout=0.0)


# --- a tiny synthetic dataset in the format of `transplanter dataset` ------------------------

def draw_cell(size: int, rng: np.random.Generator, empty: bool):
    """A brown cell with (unless empty) a green 'seedling': two leaves along a random axis and a
    stem at a random point. The grasp closes across the leaf axis at the stem."""
    img = np.zeros((size, size, 3), np.uint8)
    img[:] = (110, 80, 50)
    region = np.zeros((size, size), bool)
    angle = np.full((size, size), np.nan, np.float32)
    width = np.full((size, size), np.nan, np.float32)
    if empty:
        return img, region, angle, width, (math.nan,) * 4, region.copy()
    c = rng.uniform(0.3, 0.7, 2) * size
    axis = rng.uniform(0, math.pi)
    d = np.array([math.cos(axis), -math.sin(axis)])
    half = 0.3 * size
    p0, p1 = (c - half * d).astype(int), (c + half * d).astype(int)
    cv2.line(img, tuple(int(t) for t in p0), tuple(int(t) for t in p1), (40, 170, 40),
             max(2, size // 12))
    support = np.zeros((size, size), np.uint8)  # the skeleton: the leaf line
    cv2.line(support, tuple(int(t) for t in p0), tuple(int(t) for t in p1), 1, max(2, size // 12))
    cv2.circle(img, tuple(int(t) for t in c), max(2, size // 20), (230, 230, 120), -1)
    yy, xx = np.mgrid[:size, :size]
    region = (xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= (size / 16) ** 2
    phi = encoding.bin_angle(encoding.angle_bin(axis + math.pi / 2))
    w = 0.25 * size
    angle[region] = phi
    width[region] = w
    return img, region, angle, width, (float(c[0]), float(c[1]), float(phi), w), support > 0


def quality_of(region: np.ndarray, grasp) -> np.ndarray:
    """A graded target like sim.labels.quality_map: 1 at the grasp point, falling off over twice
    the region's radius."""
    size = region.shape[0]
    if not region.any():
        return np.zeros(region.shape, np.float16)
    yy, xx = np.mgrid[:size, :size]
    r2 = (xx - grasp[0]) ** 2 + (yy - grasp[1]) ** 2
    q = np.exp(-0.5 * r2 / (size / 16) ** 2) * (r2 <= (size / 8) ** 2)
    return q.astype(np.float16)


def write_dataset(root, n_train=8, n_val=4, size=64, seed=0, empty_every=4, with_support=True,
                  with_quality=True):
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    camera = CameraModel.looking_down(640, 480, math.radians(60), 0.5)
    rows = []
    for i in range(n_train + n_val):
        sid = f"s{i:04d}"
        empty = i % empty_every == empty_every - 1
        img, region, angle, width, grasp, support = draw_cell(size, rng, empty)
        cv2.imwrite(str(root / "images" / f"{sid}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        frame = CropFrame(camera, 100.0, 100.0, 2.0 * size, size, 0.0)
        np.savez(
            root / "labels" / f"{sid}.npz", region=region, angle=angle, width=width,
            stem_xy_mm=np.array([0.0, 0.0]), leaf_axis_deg=np.float32(0.0),
            wall_distance_mm=np.float32(np.nan if empty else (1.0 if i % 2 else 10.0)),
            grasp=np.array(grasp, np.float64), crop_frame=json.dumps(frame.to_dict()),
            **({"support": support} if with_support else {}),
            **({"quality": quality_of(region, grasp)} if with_quality else {}),
        )
        rows.append(dict(sample_id=sid, tray=i // 4, row=i % 4, col=0, empty=int(empty),
                         split="train" if i < n_train else "val", image=f"images/{sid}.png",
                         label=f"labels/{sid}.npz"))
    with (root / "manifest.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return root


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("ds"))


# --- network ---------------------------------------------------------------------------------

def test_mobilenet_names_and_size_match_torchvision():
    m = MobileNetV2Features()
    keys = m.state_dict().keys()
    for k in ("features.0.0.weight", "features.1.conv.0.0.weight", "features.1.conv.1.weight",
              "features.2.conv.0.0.weight", "features.2.conv.3.running_mean",
              "features.17.conv.2.weight"):
        assert k in keys
    # torchvision's mobilenet_v2: 3,504,872 parameters = features.0-17 + features.18 (412,160)
    # + classifier (1,281,000).
    assert count_parameters(m) == 3_504_872 - 412_160 - 1_281_000
    out = m(torch.zeros(1, 3, 64, 64))
    assert {k: tuple(v.shape[1:]) for k, v in out.items()} == {
        "s2": (16, 32, 32), "s4": (24, 16, 16), "s8": (32, 8, 8), "s16": (96, 4, 4),
        "s32": (320, 4, 4)}


def test_depthwise_layers_run_in_fp32_inside_cpu_autocast():
    m = MobileNetV2Features().eval()
    depthwise = [x for x in m.modules() if isinstance(x, DepthwiseConv2d)]
    # One depthwise layer per inverted residual block (17), none elsewhere.
    assert len(depthwise) == 17 and all(d.groups == d.in_channels > 1 for d in depthwise)
    d = depthwise[3]
    plain = torch.nn.Conv2d(d.in_channels, d.out_channels, 3, d.stride, d.padding,
                            d.dilation, d.groups, bias=False)
    plain.load_state_dict(d.state_dict())
    x = torch.randn(2, d.in_channels, 9, 9)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        fast, slow = d(x.bfloat16()), plain(x)
    assert fast.dtype == torch.float32 and slow.dtype == torch.bfloat16
    with torch.no_grad():
        exact = plain(x.bfloat16().float())
    assert torch.allclose(fast, exact, atol=1e-5)
    assert not torch.allclose(slow.float(), exact, atol=1e-5)  # bf16 rounds the output


def test_imagenet_loading(tmp_path):
    src = MobileNetV2Features()
    state = {k: torch.randn_like(v.float()).to(v.dtype) for k, v in src.state_dict().items()}
    state["features.18.0.weight"] = torch.zeros(1280, 320, 1, 1)  # ignored extras
    state["classifier.1.weight"] = torch.zeros(1000, 1280)
    torch.save(state, tmp_path / "mnv2.pth")
    m = MobileNetV2Features()
    m.load_imagenet(tmp_path / "mnv2.pth")
    assert torch.equal(m.state_dict()["features.3.conv.1.0.weight"],
                       state["features.3.conv.1.0.weight"])
    del state["features.5.conv.2.weight"]
    torch.save(state, tmp_path / "bad.pth")
    with pytest.raises(ValueError, match="lacks"):
        m.load_imagenet(tmp_path / "bad.pth")


def test_lrgn_shapes_params_and_flops():
    model = LRGN().eval()
    n = count_parameters(model)
    assert 12e6 < n < 16e6  # paper: 12.67 M (see the lrgn docstring for the gap)
    with torch.no_grad():
        out = model(torch.zeros(1, 3, 96, 96))
    assert out["region"].shape == (1, 1, 96, 96)
    assert out["angle"].shape == (1, 120, 96, 96)
    assert out["width"].shape == (1, 1, 96, 96)
    baseline = LRGN(LRGNConfig.named("baseline"))
    assert count_parameters(baseline) < n / 2
    assert count_flops(LRGN(LRGNConfig.named("baseline", **TINY)), 64) > 0


@pytest.mark.parametrize("variant", LRGNConfig.VARIANTS)
def test_every_variant_runs(variant):
    model = LRGN(LRGNConfig.named(variant, **TINY))
    out = model(torch.randn(2, 3, 48, 48))
    assert out["angle"].shape == (2, 120, 48, 48)
    assert torch.isfinite(out["region"]).all()


def test_mam_alpha_and_bad_names():
    model = LRGN(LRGNConfig(**TINY))
    assert float(model.att_s.alpha.detach()) == 1.0
    # Heads start at the prior probability 0.01 (bias = logit(0.01)).
    bias = model.angle_head.body[-1].bias.detach()
    assert torch.allclose(torch.sigmoid(bias), torch.full_like(bias, 0.01))
    with pytest.raises(ValueError, match="unknown LRGN variant"):
        LRGNConfig.named("resnet")
    with pytest.raises(ValueError, match="attention"):
        LRGNConfig(attention="se")


# --- encoding and augmentation ---------------------------------------------------------------

def test_encode_decode_round_trip():
    h = w = 20
    region = np.zeros((h, w), bool)
    region[5:9, 6:12] = True
    k = np.arange(region.sum()) % 120
    angle = np.full((h, w), np.nan, np.float32)
    angle[region] = encoding.bin_angle(k)
    width = np.full((h, w), np.nan, np.float32)
    width[region] = np.linspace(10, 150, region.sum())
    t = encoding.encode(region, angle, width)
    assert t.angle.shape == (120, h, w)
    # Two-finger symmetry: exactly the bins of phi and phi + pi are set inside the region.
    assert np.all(t.angle.sum(axis=0)[region] == 2) and t.angle[:, ~region].sum() == 0
    r2, a2, w2 = encoding.decode(t)
    assert np.array_equal(r2, region)
    assert np.allclose(a2[region], angle[region], atol=1e-6)
    assert np.allclose(w2[region], width[region], rtol=1e-6)
    t2 = encoding.encode(r2, a2, w2)
    assert np.array_equal(t2.angle, t.angle) and np.allclose(t2.width, t.width)
    # An arbitrary angle decodes to within half a bin (1.5 degrees), modulo pi.
    phi = 2.0
    one = np.ones((1, 1), bool)
    _, a, _ = encoding.decode(encoding.encode(one, np.full((1, 1), phi), np.ones((1, 1))))
    assert angle_distance(float(a[0, 0]), phi) <= math.radians(1.5) + 1e-9


def _line_angle(mask: np.ndarray) -> float:
    """Image angle of the principal axis of a mask's pixels."""
    vv, uu = np.nonzero(mask)
    pts = np.stack([uu - uu.mean(), vv - vv.mean()], 1)
    _, _, vt = np.linalg.svd(pts, full_matrices=False)
    return image_angle(*vt[0])


@pytest.mark.parametrize("kind", ["hflip", "vflip", "rot", "rot_scale_shift"])
def test_augmentation_transforms_angles_like_the_image(kind):
    size, phi = 101, math.radians(20)
    c = np.array([50.0, 50.0])
    d = np.array([math.cos(phi), -math.sin(phi)])
    img = np.zeros((size, size, 3), np.uint8)
    p0, p1 = (c - 35 * d).round().astype(int), (c + 35 * d).round().astype(int)
    cv2.line(img, tuple(int(t) for t in p0), tuple(int(t) for t in p1), (255, 255, 255), 3)
    cc = (size - 1) / 2
    A = {
        "hflip": np.array([[-1.0, 0, 2 * cc], [0, 1, 0]]),
        "vflip": np.array([[1.0, 0, 0], [0, -1, 2 * cc]]),
        "rot": cv2.getRotationMatrix2D((cc, cc), 35.0, 1.0),
        "rot_scale_shift": encoding.affine_compose(cv2.getRotationMatrix2D((cc, cc), -70, 0.8),
                                                   np.array([[1.0, 0, 5], [0, 1, -3]])),
    }[kind]
    warped = encoding.warp_image(img, A, size)
    seen = _line_angle(warped[..., 0] > 128)
    region = np.zeros((size, size), bool)
    region[48:53, 48:53] = True
    r2, a2, w2 = encoding.warp_labels(region, np.where(region, phi, np.nan),
                                      np.where(region, 30.0, np.nan), A, size)
    assert r2.any()
    assert angle_distance(float(a2[r2][0]), seen) < math.radians(2)
    expected = {"hflip": math.pi - phi, "vflip": -phi, "rot": phi + math.radians(35)}
    if kind in expected:
        assert angle_distance(float(a2[r2][0]), expected[kind]) < 1e-6
        assert np.allclose(w2[r2], 30.0)
    else:
        assert np.allclose(w2[r2], 24.0)
    u, v, p, w = encoding.transform_grasp((50.0, 50.0, phi, 30.0), A)
    assert angle_distance(p, seen) < math.radians(2)
    assert r2[int(round(v)), int(round(u))]


def test_dataset_items_and_augmentation_reproducible(dataset):
    assert len(read_manifest(dataset, "train")) == 8 and len(read_manifest(dataset, "val")) == 4
    ds = GraspDataset(dataset, "train", 48, encoding.AugmentConfig(), seed=3)
    a = ds[0]
    assert a["image"].shape == (48, 48, 3) and a["image"].dtype == torch.uint8
    assert a["angle_bin"].shape == (48, 48)
    inside = a["region"] > 0
    assert inside.any() and (a["angle_bin"][inside] >= 0).all()
    assert (a["angle_bin"][~inside] == -1).all()
    assert torch.equal(ds[0]["image"], a["image"])
    ds.set_epoch(1)
    assert not torch.equal(ds[0]["image"], a["image"])
    with pytest.raises(ValueError, match="split"):
        read_manifest(dataset, "test")


def augmented_items(ds: GraspDataset, epochs: int):
    """Every item of `ds` in each of its first `epochs` epochs (a fresh augmentation each)."""
    for epoch in range(epochs):
        ds.set_epoch(epoch)
        for i in range(len(ds)):
            yield ds[i]


def test_support_targets_carry_the_augmented_reference_grasp(dataset):
    ds = GraspDataset(dataset, "train", 48, encoding.AugmentConfig(), seed=3)
    seen = 0
    for item in augmented_items(ds, 4):
        bins, widths = item["support_bin"], item["support_width"]
        on = bins >= 0
        if item["empty"]:
            assert not on.any() and (widths == 0).all()
            continue
        assert on.sum() > 10 and (widths[~on] == 0).all() and (bins[~on] == -1).all()
        # One grasp: a single bin and width along the skeleton, and where the skeleton
        # meets the region its bin is the region's (the same augmented angle).
        assert len(torch.unique(bins[on])) == 1 and len(torch.unique(widths[on])) == 1
        both = on & (item["region"] > 0)
        if both.any():
            assert torch.equal(bins[both], item["angle_bin"][both])
            seen += 1
        assert widths[on][0] > 0
    assert seen > 10


def test_quality_target_is_graded_and_carries_the_reference_grasp(dataset):
    ds = GraspDataset(dataset, "train", 48, encoding.AugmentConfig(), seed=3, target="quality")
    graded = 0
    for item in augmented_items(ds, 3):
        q, bins = item["region"], item["angle_bin"]
        if item["empty"]:
            assert (q == 0).all() and (bins == -1).all()
            continue
        assert q.max() <= 1.0 and q.min() >= 0.0
        graded += bool(((q > 0.1) & (q < 0.9)).any())
        on = q > QUALITY_FLOOR
        # The reference grasp's one bin and width where the map is above its floor (the
        # support band carries the same augmented grasp), nothing elsewhere.
        assert on.any() and torch.equal(bins >= 0, on)
        assert len(torch.unique(bins[on])) == 1 and len(torch.unique(item["width"][on])) == 1
        assert (item["width"][~on] == 0).all()
        assert int(bins[on][0]) == int(item["support_bin"][item["support_bin"] >= 0][0])
    assert graded >= 10
    with pytest.raises(ValueError, match="target"):
        GraspDataset(dataset, "train", 48, target="disc")


def test_quality_target_refuses_labels_without_it(tmp_path):
    old = write_dataset(tmp_path / "old", with_quality=False)
    ds = GraspDataset(old, "train", 48, target="quality")
    with pytest.raises(ValueError, match="--relabel"):
        ds[0]


# --- loss and training -----------------------------------------------------------------------

def test_loss_matches_dense_bce():
    torch.manual_seed(0)
    region = np.zeros((6, 7), bool)
    region[2:4, 3:6] = True
    angle = np.where(region, 1.1, np.nan)
    width = np.where(region, 40.0, np.nan)
    t = encoding.encode(region, angle, width)
    logits = {"region": torch.randn(1, 1, 6, 7), "angle": torch.randn(1, 120, 6, 7),
              "width": torch.randn(1, 1, 6, 7)}
    k = torch.from_numpy(np.where(region, encoding.angle_bin(np.nan_to_num(angle)), -1))
    dense = F.binary_cross_entropy_with_logits(logits["angle"], torch.from_numpy(t.angle)[None])
    assert torch.allclose(angle_bce(logits["angle"], k[None]), dense, atol=1e-6)
    reg = torch.from_numpy(t.region)
    assert torch.allclose(bce_with_logits(logits["region"][:, 0], reg),
                          F.binary_cross_entropy_with_logits(logits["region"], reg[None]),
                          atol=1e-6)
    terms = grasp_loss(logits, reg, k[None], torch.from_numpy(t.width))
    expected = terms["region"] + 10 * terms["angle"] + 5 * terms["width"]
    assert torch.allclose(terms["loss"], expected)


@pytest.mark.parametrize("target", ["region", "quality"])
def test_a_few_steps_drive_the_loss_down(dataset, target):
    torch.manual_seed(0)
    ds = GraspDataset(dataset, "train", 48, target=target)
    batch = [ds[i] for i in range(4)]
    x = normalise(torch.stack([b["image"] for b in batch]))
    targets = [torch.stack([b[k] for b in batch]) for k in ("region", "angle_bin", "width")]
    model = LRGN(LRGNConfig(**TINY))
    opt = torch.optim.Adam(model.parameters(), 1e-2)
    losses = []
    for _ in range(15):
        loss = grasp_loss(model(x), *targets)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0]


def _tiny_cfg(**kw):
    base = dict(epochs=2, batch_size=4, input_size=48, val_every=1)
    return TrainConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def tiny_variant(monkeypatch_module):
    """Train the TINY architecture under the name 'lrgn' (a full LRGN costs seconds a step)."""
    from transplanter.perception import train as train_mod

    def make_model(cfg):
        return LRGN(LRGNConfig.named(cfg.variant, **TINY))

    monkeypatch_module.setattr(train_mod, "make_model", make_model)


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def test_support_recipe_refuses_labels_without_support(tmp_path, tiny_variant):
    old = write_dataset(tmp_path / "old", with_support=False)
    with pytest.raises(ValueError, match="no 'support' mask"):
        train(old, tmp_path / "run", _tiny_cfg(loss=LossWeights(mask="support")),
              progress=False)
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


def test_quality_recipe_refuses_labels_without_it(tmp_path, tiny_variant, capsys):
    from transplanter.cli import main

    old = write_dataset(tmp_path / "old", with_quality=False)
    rc = main(["train", "--data", str(old), "--out", str(tmp_path / "run"), "--target",
               "quality", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "--relabel" in err
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


@pytest.mark.parametrize("repeat", [1, 2])
def test_train_resume_exact_and_refuses_overwrite(dataset, tmp_path, tiny_variant, repeat):
    cfg = _tiny_cfg(shifted_repeat=repeat)  # 2: the copies' augmentation resumes exactly too
    full = train(dataset, tmp_path / "full", cfg, progress=False)
    assert (tmp_path / "full" / "weights.pt").is_file()
    assert "val" in full and "0.25" in full["val"]["accuracy"]
    with pytest.raises(ValueError, match="--resume"):
        train(dataset, tmp_path / "full", cfg, progress=False)
    # One epoch, then resume to two: the same weights as the uninterrupted run.
    train(dataset, tmp_path / "split", replace(cfg, epochs=1), progress=False)
    with pytest.raises(ValueError, match="only --epochs"):
        train(dataset, tmp_path / "split", cfg, resume=True, progress=False)
    train(dataset, tmp_path / "split", resume=True, epochs=2, progress=False)
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=True)
    assert a["epoch"] == b["epoch"] == 2
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    with pytest.raises(ValueError, match="cannot resume"):
        train(dataset, tmp_path / "nothing", resume=True, progress=False)


def test_train_resumes_inside_an_epoch_exactly(dataset, tmp_path, tiny_variant, monkeypatch,
                                               capsys):
    """An epoch stopped after a mid-epoch checkpoint resumes from its last written batch: the
    same weights and losses as the run that was not stopped."""
    from transplanter.cli import main
    from transplanter.perception import train as train_mod

    cfg = _tiny_cfg(epochs=1, shifted_repeat=2, batch_size=2)
    steps = train(dataset, tmp_path / "whole", cfg, progress=False)["images"] // cfg.batch_size
    assert steps >= 4
    # Cut short by max_batches (a short arm), which the resumed run keeps without being told.
    full = train(dataset, tmp_path / "full", cfg, progress=False, max_batches=steps - 1)

    class Stopped(Exception):
        pass

    real, calls = train_mod.train_step, []

    def stop_at_the_third_batch(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise Stopped
        return real(*args, **kwargs)

    monkeypatch.setattr(train_mod, "train_step", stop_at_the_third_batch)
    with pytest.raises(Stopped):
        train(dataset, tmp_path / "cut", cfg, progress=False, checkpoint_s=0.0,
              max_batches=steps - 1)
    mid = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=True)
    assert (mid["epoch"], mid["step"], mid["history"]) == (0, 2, [])
    monkeypatch.setattr(train_mod, "train_step", real)
    resumed = train(dataset, tmp_path / "cut", resume=True, progress=False)
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=True)
    assert b["epoch"] == 1 and "step" not in b
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert resumed["train_loss"] == full["train_loss"]
    assert resumed["images"] == full["images"] == (steps - 1) * cfg.batch_size
    rc = main(["train", "--data", str(dataset), "--out", str(tmp_path / "bad"),
               "--checkpoint-minutes", "-1", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "--checkpoint-minutes must be >= 0" in err
    assert not (tmp_path / "bad").exists()


def test_detector_and_checkpoint_errors(dataset, tmp_path, tiny_variant):
    train(dataset, tmp_path / "run", _tiny_cfg(epochs=1), progress=False)
    weights = tmp_path / "run" / "weights.pt"
    det = GraspDetector(weights, precision="fp32", candidates=3)
    crops = np.stack([cv2.cvtColor(cv2.imread(str(s.image)), cv2.COLOR_BGR2RGB)
                      for s in read_manifest(dataset, "val")])
    dets = det.detect(crops)
    assert len(dets) == len(crops)
    for d in dets:
        assert 1 <= len(d.candidates) <= 3
        scores = [c.score for c in d.candidates]
        assert scores == sorted(scores, reverse=True)
        assert all(0 <= c.phi < math.pi and -1 <= c.u <= 64 for c in d.candidates)
        assert 0.0 <= d.empty_score <= 1.0
    assert det.detect(crops[:1].copy())[0].best is not None
    bf = GraspDetector(weights, precision="bf16").detect(crops[:2])
    assert len(bf) == 2
    # Errors: corrupt file, foreign file, wrong architecture, bad input.
    (tmp_path / "corrupt.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable"):
        GraspDetector(tmp_path / "corrupt.pt")
    torch.save({"weight": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not an LRGN checkpoint"):
        GraspDetector(tmp_path / "foreign.pt")
    ckpt = torch.load(weights, weights_only=True)
    ckpt["config"]["head_channels"] = 24
    torch.save(ckpt, tmp_path / "wrong.pt")
    with pytest.raises(ValueError, match="do not match"):
        GraspDetector(tmp_path / "wrong.pt")
    with pytest.raises(ValueError, match="not found"):
        GraspDetector(tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="uint8"):
        det.detect(crops.astype(np.float32))


def test_weights_of_removed_decodings_are_refused_and_inert_ones_load(dataset, tmp_path,
                                                                    tiny_variant):
    """Weights that record a removed decoding (the window, the fine pass, the height channel,
    flip decoding) at its inert value (whole crop, one pass, RGB) load and detect as weights
    without it; a file that needs one of them is a one-line error naming it. A recipe that
    names them resumes the same way."""
    train(dataset, tmp_path / "run", _tiny_cfg(epochs=1), progress=False)
    weights = tmp_path / "run" / "weights.pt"
    ckpt = torch.load(weights, weights_only=True)
    old = {**ckpt, "window": 1.0, "zoom": 0.0, "config": {**ckpt["config"], "in_channels": 3},
           "flips_decoding": {"empty_threshold": 0.9}}
    torch.save(old, tmp_path / "old.pt")
    crops = np.stack([cv2.cvtColor(cv2.imread(str(s.image)), cv2.COLOR_BGR2RGB)
                      for s in read_manifest(dataset, "val")])
    new, was = (GraspDetector(w, precision="fp32").detect(crops)
                for w in (weights, tmp_path / "old.pt"))
    assert new == was
    for change, named in ((dict(window=0.7), "window 0.7"), (dict(zoom=0.5), "zoom 0.5"),
                          (dict(config={**ckpt["config"], "in_channels": 4}), "in_channels 4")):
        torch.save({**ckpt, **change}, tmp_path / "gone.pt")
        with pytest.raises(ValueError, match=named) as e:
            GraspDetector(tmp_path / "gone.pt")
        assert "\n" not in str(e.value)
    cfg = _tiny_cfg(epochs=1)
    recipe = cfg.to_dict()
    older = {**recipe, "window": 1.0, "zoom": 0.0, "zoom_share": 0.5, "heights": False,
             "offset_repeat": 1, "compile_model": True,
             "loss": {**recipe["loss"], "region_positive": 0.0, "region_softmax": 0.0}}
    assert TrainConfig.from_dict(older) == cfg
    for key, value in (("window", 0.7), ("offset_repeat", 3), ("heights", True)):
        with pytest.raises(ValueError, match=f"{key} {value}"):
            TrainConfig.from_dict({**recipe, key: value})
    with pytest.raises(ValueError, match="loss.region_softmax 0.5"):
        TrainConfig.from_dict({**recipe, "loss": {**recipe["loss"], "region_softmax": 0.5}})
    with pytest.raises(ValueError, match="target must be one of"):
        TrainConfig.from_dict({**recipe, "target": "peak"})


def test_score_detections_counts():
    from transplanter.perception.decoding import Candidate, Detection

    truth = (30.0, 30.0, 0.5, 20.0)
    labels = [
        {"grasp": np.array(truth), "wall_distance_mm": np.nan},
        {"grasp": np.array(truth), "wall_distance_mm": np.nan},
        {"grasp": np.full(4, np.nan), "wall_distance_mm": np.nan},
        {"grasp": np.full(4, np.nan), "wall_distance_mm": np.nan},
    ]
    good = Candidate(30.0, 30.0, 0.5 + math.radians(29), 20.0, 0.9)
    bad_angle = Candidate(30.0, 30.0, 0.5 + math.radians(31), 20.0, 0.9)
    dets = [Detection((good,), 0.1, False), Detection((bad_angle,), 0.1, False),
            Detection((good,), 0.9, True), Detection((good,), 0.2, False)]
    r = score_detections(dets, labels, [False, False, True, True])
    assert r["accuracy"]["0.25"] == 0.5
    assert r["empty_precision"] == 1.0 and r["empty_recall"] == 0.5
    assert r["edge_accuracy"] is None


def test_truth_figures_count_the_clear_best_grasps():
    """truth_clear: best candidates collision-free on the ground truth, of all seedlings (one
    called empty counts as not clear); truth_clear_region: those that are region hits too."""
    from transplanter.perception.decoding import Candidate, Detection
    from transplanter.perception.evaluate import best_grasps

    label = {"grasp": np.array([30.0, 30.0, 0.5, 20.0]), "wall_distance_mm": np.nan}
    empty = {"grasp": np.full(4, np.nan), "wall_distance_mm": np.nan}
    hit = Candidate(30.0, 30.0, 0.5, 20.0, 0.9)
    miss = Candidate(80.0, 80.0, 0.5, 20.0, 0.9)
    dets = [Detection((hit,), 0.1, False), Detection((hit,), 0.1, False),
            Detection((miss,), 0.1, False), Detection((hit,), 0.9, True),
            Detection((hit,), 0.9, True)]
    labels, empties = [label] * 4 + [empty], [False] * 4 + [True]
    assert best_grasps(dets) == [hit.grasp, hit.grasp, miss.grasp, None, None]
    # Hit and clear, hit but a finger on a leaf, missed but clear, called empty, empty cell.
    r = score_detections(dets, labels, empties, clear=[True, False, True, None, None])
    assert r["accuracy"]["0.25"] == 0.5
    assert r["truth_clear"] == 0.5 and r["truth_clear_region"] == 0.25
    plain = score_detections(dets, labels, empties)
    assert plain["truth_clear"] is None and plain["truth_clear_region"] is None


def test_empty_threshold_calibration():
    from transplanter.perception.decoding import Detection
    from transplanter.perception.evaluate import (
        calibrate_empty_threshold,
        with_empty_threshold,
    )

    peaks = [0.05, 0.1, 0.3, 0.35, 0.4, 0.02]
    empties = [True, True, False, False, False, True]
    dets = [Detection((), 1.0 - p, p < 0.5) for p in peaks]
    t = calibrate_empty_threshold(dets, empties)
    assert 0.1 < t < 0.3
    assert [d.empty for d in with_empty_threshold(dets, t)] == empties
    assert calibrate_empty_threshold(dets, [False] * 6) == 0.5


def test_facts_sheet_of_a_warm_started_run(dataset, tmp_path, tiny_variant):
    """model_card: compact weights, the evaluation and the facts sheet in OUT, the training
    time counting the run the warm start began from; never into the shipped folder."""
    from transplanter.perception.model_card import SHIPPED_FOLDER, run_minutes, write_model_card

    train(dataset, tmp_path / "first", _tiny_cfg(epochs=1), progress=False)
    train(dataset, tmp_path / "run", _tiny_cfg(epochs=1, init=str(tmp_path / "first" /
                                                                   "weights.pt")),
          progress=False)
    sheet = write_model_card(tmp_path / "run", [dataset], tmp_path / "ship", speed_repeats=0)
    assert sheet == tmp_path / "ship" / "FACTS.md"
    text = sheet.read_text()
    assert "| 1 |" in text and "Jaccard threshold" in text
    shipped = torch.load(tmp_path / "ship" / "weights.pt", weights_only=True)
    assert shipped["stored_dtype"] == "bfloat16"
    result = json.loads((tmp_path / "ship" / "evaluation.json").read_text())
    assert set(result) >= {"accuracy", "edge_accuracy", "empty_precision", "empty_recall",
                           "params", "flops", "images_per_s", "held_out"}
    seconds = [sum(h["seconds"] for h in json.loads((tmp_path / r / "history.json")
                                                        .read_text())) for r in ("first", "run")]
    assert run_minutes(tmp_path / "run") == pytest.approx(sum(seconds) / 60.0)
    assert f"with the runs it began from: {sum(seconds) / 60.0:.1f} min" in text
    (tmp_path / "first" / "history.json").unlink()  # the chain leaves the files at hand
    assert run_minutes(tmp_path / "run") is None
    with pytest.raises(ValueError, match="overwrite the shipped weights"):
        write_model_card(tmp_path / "run", [dataset], SHIPPED_FOLDER, speed_repeats=0)


def test_train_and_evaluate_commands(dataset, tmp_path, capsys):
    from transplanter.cli import main as cli_main

    run = tmp_path / "run"
    argv = ["train", "--data", str(dataset), "--out", str(run), "--batch-size", "4",
            "--epochs", "1", "--minutes", "60", "--clock", "cpu", "--no-progress"]
    assert cli_main(argv) == 0
    recipe = json.loads((run / "train_config.json").read_text())
    assert recipe["budget_clock"] == "cpu" and recipe["minutes"] == 60
    assert cli_main(argv) == 2  # refuses to overwrite the run
    assert "--resume" in capsys.readouterr().err
    assert cli_main(["evaluate", "--data", str(dataset), "--weights", str(run / "weights.pt"),
                     "--json", "--speed-repeats", "0"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["accuracy"]) == {"0.25", "0.30", "0.35", "0.40"}
    # A hand-written folder records no world: the truth check says so instead of failing.
    assert result["truth_clear"] is None and "no world config" in result["truth_note"]
    from transplanter.perception.detector import build_model, load_checkpoint

    model = build_model(load_checkpoint(run / "weights.pt"))
    assert result["params"] == count_parameters(model)
    assert result["flops"] == count_flops(model, 350)
    assert cli_main(["evaluate", "--data", str(dataset), "--weights",
                     str(tmp_path / "none.pt")]) == 2


def test_accuracy_thresholds_just_below_and_above():
    from transplanter.perception.decoding import Candidate, Detection

    # Same angle and size, shifted across the jaw (jaw = w / 2 = 20 px): IoU = (20 - d) / (20 + d).
    truth = (100.0, 100.0, 0.0, 40.0)
    labels = [{"grasp": np.array(truth), "wall_distance_mm": np.nan}]
    for iou, expected in ((0.32, [1.0, 1.0, 0.0, 0.0]), (0.24, [0.0, 0.0, 0.0, 0.0]),
                          (0.26, [1.0, 0.0, 0.0, 0.0])):
        d = 20.0 * (1 - iou) / (1 + iou)
        det = Detection((Candidate(100.0, 100.0 + d, 0.0, 40.0, 0.9),), 0.1, False)
        r = score_detections([det], labels, [False])
        assert [r["accuracy"][k] for k in ("0.25", "0.30", "0.35", "0.40")] == expected, iou


def test_region_protocol_counts_any_grasp_of_the_region():
    """A prediction on a region pixel far from the reference misses the reference protocol and
    hits the region protocol; one off every region pixel misses both."""
    from transplanter.perception.decoding import Candidate, Detection

    region = np.zeros((100, 100), bool)
    region[50, 20:81] = True  # a strip of clear grasp centres along u
    label = {"grasp": np.array([20.0, 50.0, 0.0, 16.0]), "region": region,
             "angle": np.where(region, 0.0, np.nan).astype(np.float32),
             "width": np.where(region, 16.0, 0.0).astype(np.float32),
             "wall_distance_mm": np.nan}
    on_strip = Detection((Candidate(70.0, 50.0, 0.0, 16.0, 0.9),), 0.1, False)
    off_strip = Detection((Candidate(70.0, 62.0, 0.0, 16.0, 0.9),), 0.1, False)
    r = score_detections([on_strip, off_strip], [label, label], [False, False])
    assert r["accuracy"]["0.25"] == 0.0
    assert r["accuracy_region"]["0.25"] == 0.5
    assert r["accuracy_region"]["0.40"] == 0.5  # the same rectangle as a region grasp: IoU 1


def test_precision_follows_the_cpu(monkeypatch):
    from transplanter.perception import precision

    monkeypatch.setattr(precision, "cpu_bf16_units", lambda: [])
    assert precision.resolve_precision("auto") == "fp32"
    monkeypatch.setattr(precision, "cpu_bf16_units", lambda: ["amx_bf16"])
    assert precision.resolve_precision("auto") == "bf16"
    assert precision.resolve_precision("fp32") == "fp32"
    with pytest.raises(ValueError, match="auto, fp32, bf16"):
        precision.resolve_precision("fp16")


def test_warm_start_begins_from_the_given_weights(dataset, tmp_path, tiny_variant):
    """--init: a run with lr 0 ends with exactly the weights it started from."""
    train(dataset, tmp_path / "first", _tiny_cfg(epochs=1), progress=False)
    init = tmp_path / "first" / "weights.pt"
    train(dataset, tmp_path / "warm", _tiny_cfg(epochs=1, lr=0.0, init=str(init)),
          progress=False)
    a = torch.load(init, weights_only=True)["model"]
    b = torch.load(tmp_path / "warm" / "checkpoint.pt", weights_only=True)["model"]
    for k, v in a.items():
        if "running" not in k and "num_batches" not in k:  # BatchNorm statistics move
            assert torch.equal(v, b[k]), k
    with pytest.raises(ValueError, match="not found"):
        train(dataset, tmp_path / "bad", _tiny_cfg(init=str(tmp_path / "none.pt")),
              progress=False)


def test_frozen_warm_start_keeps_the_early_backbone_and_trains_the_rest(dataset, tmp_path,
                                                                        tiny_variant):
    """--freeze s8: the blocks up to stride 8 end exactly as the init had them, batch norm
    statistics included; every later block and the heads move."""
    from transplanter.perception.mobilenet import STAGE_ENDS

    train(dataset, tmp_path / "first", _tiny_cfg(epochs=1), progress=False)
    init = tmp_path / "first" / "weights.pt"
    train(dataset, tmp_path / "frozen", _tiny_cfg(epochs=1, init=str(init), freeze="s8"),
          progress=False)
    a = torch.load(init, weights_only=True)["model"]
    b = torch.load(tmp_path / "frozen" / "checkpoint.pt", weights_only=True)["model"]
    fixed = {f"backbone.features.{i}." for i in range(STAGE_ENDS["s8"] + 1)}
    frozen = [k for k in a if any(k.startswith(p) for p in fixed)]
    assert frozen and all(torch.equal(a[k], b[k]) for k in frozen)
    later = [k for k in a if k.endswith("weight") and k not in frozen]
    moved = [k for k in later if not torch.equal(a[k], b[k])]
    assert len(moved) > 0.9 * len(later)
    with pytest.raises(ValueError, match="warm start"):
        _tiny_cfg(freeze="s8")
    with pytest.raises(ValueError, match="s2"):
        _tiny_cfg(init=str(init), freeze="s64")


def _with_shifts(root, offsets_mm: dict[int, float]):
    """Move the stem base of each labelled sample i of a write_dataset folder offsets_mm[i] mm
    (along x) from its reference grasp point (0 mm for the others): the oracle's shift."""
    for s in read_manifest(root, "all"):
        if s.empty:
            continue
        with np.load(s.label) as z:
            arrays = dict(z)
        frame = CropFrame.from_dict(json.loads(str(arrays["crop_frame"])))
        x, y, _, _ = frame.grasp_to_tray(*arrays["grasp"])
        i = int(s.sample_id[1:])
        arrays["stem_xy_mm"] = 1e3 * np.array([x, y]) - [offsets_mm.get(i, 0.0), 0.0]
        np.savez(s.label, **arrays)
    return root


def test_shifted_repeat_draws_the_shifted_crops_more_often(tmp_path, tiny_variant):
    """--shifted-repeat K: a crop whose reference grasp lies SHIFT_MM or more from the stem
    base comes K times an epoch (each copy augmented its own way), every other crop once."""
    root = _with_shifts(write_dataset(tmp_path / "ds"), {0: 5.0, 1: 0.5 * SHIFT_MM, 2: 2.0})
    ds = GraspDataset(root, "train", 48, encoding.AugmentConfig(), seed=0)
    shifts = ds.shifts_mm()
    assert shifts[0] == pytest.approx(5.0, abs=1e-6) and shifts[2] == pytest.approx(2.0, abs=1e-6)
    assert shifts[1] == pytest.approx(0.5 * SHIFT_MM, abs=1e-6) and np.isnan(shifts[3])  # empty
    assert math.isnan(shift_mm({"grasp": np.full(4, np.nan)}))
    n = len(ds)
    assert np.array_equal(ds.epoch_pool(1), np.arange(n))
    pool = ds.epoch_pool(3)
    counts = np.bincount(pool % n, minlength=n)
    assert counts.tolist() == [3, 1, 3] + [1] * (n - 3)
    copy = int(pool[pool % n == 0].max())
    a, b = ds[0], ds[copy]
    assert a["index"] == b["index"] == 0 and not torch.equal(a["image"], b["image"])
    entry = train(root, tmp_path / "run", _tiny_cfg(epochs=1, shifted_repeat=3), progress=False)
    assert entry["images"] == (n + 4) // 4 * 4  # 8 crops and two shifted ones twice more
    with pytest.raises(ValueError, match="shifted_repeat must be >= 1"):
        _tiny_cfg(shifted_repeat=0)
    with pytest.raises(ValueError, match="whole number"):
        _tiny_cfg(shifted_repeat=1.5)
    # Labels without the stem base (e.g. a Cornell conversion) cannot say which are shifted.
    for s in read_manifest(root, "train"):
        with np.load(s.label) as z:
            arrays = {k: z[k] for k in z.files if k != "stem_xy_mm"}
        np.savez(s.label, **arrays)
    with pytest.raises(ValueError, match="stem base"):
        GraspDataset(root, "train", 48).epoch_pool(2)


def test_folder_repeat_weighs_a_training_folder_up(tmp_path, tiny_variant, capsys):
    """--folder-repeat: each folder's crops come its count times an epoch, times
    --shifted-repeat for a shifted one; one count per folder, whole and >= 1."""
    a = _with_shifts(write_dataset(tmp_path / "a"), {})
    b = _with_shifts(write_dataset(tmp_path / "b", n_train=4, seed=1), {0: 3.0})
    ds = GraspDataset([a, b], "train", 48)
    n = len(ds)
    assert n == 12 and ds.folder.tolist() == [0] * 8 + [1] * 4
    counts = np.bincount(ds.epoch_pool(2, (1, 3)) % n, minlength=n)
    assert counts.tolist() == [1] * 8 + [6, 3, 3, 3]
    with pytest.raises(ValueError, match="2 dataset folders"):
        ds.epoch_pool(1, (1, 2, 3))
    entry = train([a, b], tmp_path / "run", _tiny_cfg(epochs=1, folder_repeat=(1, 2)),
                  progress=False)
    assert entry["images"] == 16  # 8 + 2 x 4 crops
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert TrainConfig.from_dict(ckpt["train_config"]).folder_repeat == (1, 2)
    with pytest.raises(ValueError, match="one per folder"):
        train([a, b], tmp_path / "bad", _tiny_cfg(epochs=1, folder_repeat=(2,)), progress=False)
    for bad in ((1, 0), 2, (1.5,)):
        with pytest.raises(ValueError, match="whole numbers >= 1"):
            _tiny_cfg(folder_repeat=bad)
    assert _tiny_cfg(folder_repeat=[1, 2]).folder_repeat == (1, 2)
    from transplanter.cli import main
    from transplanter.perception.model_card import _recipe

    rc = main(["train", "--data", str(a), str(b), "--out", str(tmp_path / "cli"),
               "--folder-repeat", "2", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "one per folder" in err
    assert not (tmp_path / "cli").exists()
    text = _recipe(ckpt["train_config"], [Path("data/a"), Path("data/b")])
    assert "`data/a` x1, `data/b` x2" in text


def test_empty_repeat_draws_the_empty_cells_more_often(tmp_path, tiny_variant):
    """--empty-repeat K: each crop of an empty cell comes K times an epoch (each copy augmented
    its own way), times its folder's count; the recipe says so; whole and >= 1."""
    root = write_dataset(tmp_path / "ds")  # training crops 3 and 7 are empty
    ds = GraspDataset(root, "train", 48, encoding.AugmentConfig(), seed=0)
    n = len(ds)
    assert [s.empty for s in ds.samples] == [i % 4 == 3 for i in range(n)]
    counts = np.bincount(ds.epoch_pool(empty_repeat=3) % n, minlength=n)
    assert counts.tolist() == [1, 1, 1, 3, 1, 1, 1, 3]
    counts = np.bincount(ds.epoch_pool(1, (2,), empty_repeat=3) % n, minlength=n)
    assert counts.tolist() == [2, 2, 2, 6, 2, 2, 2, 6]
    pool = ds.epoch_pool(empty_repeat=3)
    a, b = ds[3], ds[int(pool[pool % n == 3].max())]
    assert a["index"] == b["index"] == 3 and not torch.equal(a["image"], b["image"])
    entry = train(root, tmp_path / "run", _tiny_cfg(epochs=1, empty_repeat=3), progress=False)
    assert entry["images"] == 12  # 8 crops and the two empty ones twice more
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    from transplanter.perception.model_card import _recipe

    assert "each crop of an empty cell 3 times an epoch" in _recipe(ckpt["train_config"], [root])
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="empty_repeat must be"):
            _tiny_cfg(empty_repeat=bad)


def test_edge_accuracy_counts_the_stems_near_a_wall():
    """The edge line scores the seedlings whose stem base stands within EDGE_MM of a wall (in
    mm, whatever the crop's resolution), the others not at all."""
    from transplanter.perception.decoding import Candidate, Detection

    truth = np.array([30.0, 30.0, 0.5, 20.0])
    labels = [{"grasp": truth, "wall_distance_mm": np.float32(d)}
              for d in (0.5 * EDGE_MM, 0.9 * EDGE_MM, EDGE_MM, 3 * EDGE_MM)]
    hit = Candidate(30.0, 30.0, 0.5, 20.0, 0.9)
    miss = Candidate(80.0, 80.0, 0.5, 20.0, 0.9)
    dets = [Detection((c,), 0.1, False) for c in (hit, miss, miss, miss)]
    r = score_detections(dets, labels, [False] * 4)
    assert r["counts"]["edge"] == 2 and r["edge_accuracy"] == 0.5
    assert r["accuracy"]["0.25"] == 0.25


def _with_centre_offsets(root, offsets_mm: dict[int, float]):
    """Put the stem base of each labelled sample i of a write_dataset folder offsets_mm[i] mm
    (along x) from its crop's centre on the tray (0 mm for the others)."""
    for s in read_manifest(root, "all"):
        if s.empty:
            continue
        with np.load(s.label) as z:
            arrays = dict(z)
        frame = CropFrame.from_dict(json.loads(str(arrays["crop_frame"])))
        c = 0.5 * (frame.size - 1)
        x, y = frame.to_tray(np.array([c, c]))[:2]
        arrays["stem_xy_mm"] = 1e3 * np.array([x, y]) + [offsets_mm.get(int(s.sample_id[1:]),
                                                                         0.0), 0.0]
        np.savez(s.label, **arrays)
    return root


def test_off_centre_accuracy_counts_the_other_stems_far_from_the_centre(tmp_path):
    """The off-centre line scores the seedlings whose stem base stands OFF_CENTRE_MM or more
    from the cell's centre, the edge seedlings apart (they have their own line)."""
    from transplanter.perception.decoding import Candidate, Detection

    ids = [int(s.sample_id[1:]) for s in read_manifest(write_dataset(tmp_path / "ds"), "all")
           if not s.empty][:5]
    offsets = dict(zip(ids, (0.0, 0.5 * OFF_CENTRE_MM, OFF_CENTRE_MM, 4.0, 6.0), strict=True))
    root = _with_centre_offsets(tmp_path / "ds", offsets)
    samples = {int(s.sample_id[1:]): s for s in read_manifest(root, "all")}
    labels = [load_label(samples[i].label) for i in ids]
    for lab, wall in zip(labels, (3.0, 3.0, 3.0, 3.0, 0.5), strict=True):
        lab["wall_distance_mm"] = np.float32(wall * EDGE_MM)  # the last at a wall, 6 mm off
    hits = (False, True, True, False, True)
    dets = []
    for lab, ok in zip(labels, hits, strict=True):
        u, v, phi, w = (float(x) for x in lab["grasp"])
        dets.append(Detection((Candidate(u if ok else u + 3 * w, v, phi, w, 0.9),), 0.1, False))
    r = score_detections(dets, labels, [False] * 5)
    assert r["counts"]["off_centre"] == 2 and r["off_centre_accuracy"] == 0.5
    assert r["counts"]["edge"] == 1 and r["edge_accuracy"] == 1.0
    assert r["accuracy"]["0.25"] == 0.6


def test_train_cli_offers_the_freeze_stages_training_takes():
    """`transplanter train --freeze` lists its choices without importing torch; they must be
    the stages perception.train accepts."""
    from transplanter.cli import build_parser
    from transplanter.perception.train import FREEZE_STAGES, SCHEDULES

    parser = build_parser()
    train_parser = parser._subparsers._group_actions[0].choices["train"]
    freeze = next(a for a in train_parser._actions if a.dest == "freeze")
    assert tuple(freeze.choices) == FREEZE_STAGES
    schedule = next(a for a in train_parser._actions if a.dest == "schedule")
    assert tuple(schedule.choices) == SCHEDULES


def test_weights_record_their_view_and_evaluate_refuses_another(tmp_path, tiny_variant):
    """A run on top-view folders (dataset.json "view": "top") writes weights that say so, the
    detector follows them, and a camera-view folder is refused by evaluation, as is a join of
    folders of two views."""
    import json

    from transplanter.perception.data import dataset_view

    top = write_dataset(tmp_path / "top", n_train=4, n_val=2, seed=1)
    (top / "dataset.json").write_text(json.dumps({"view": "top"}))
    camera = write_dataset(tmp_path / "camera", n_train=4, n_val=0, seed=2)
    assert dataset_view(top) == "top" and dataset_view(camera) == "camera"
    with pytest.raises(ValueError, match="different views"):
        dataset_view([top, camera])
    train(top, tmp_path / "run", _tiny_cfg(epochs=1), progress=False)
    weights = tmp_path / "run" / "weights.pt"
    assert torch.load(weights, weights_only=True)["view"] == "top"
    detector = GraspDetector(weights)
    assert detector.view == "top"
    assert evaluate_split(detector, top, "val", progress=False)["counts"]["cells"] == 2
    with pytest.raises(ValueError, match="camera-view crops but the weights were trained on "
                       "top-view"):
        evaluate_split(detector, camera, "all", progress=False)


def test_training_on_several_folders_and_evaluating_a_held_out_set(tmp_path, tiny_variant,
                                                                   capsys):
    from transplanter.cli import main as cli_main

    a = write_dataset(tmp_path / "a", n_train=4, n_val=2, seed=1)
    b = write_dataset(tmp_path / "b", n_train=4, n_val=2, seed=2)
    assert len(GraspDataset([a, b], "train", 48)) == 8
    train([a, b], tmp_path / "run", _tiny_cfg(epochs=1), progress=False)
    record = torch.load(tmp_path / "run" / "weights.pt", weights_only=True)
    assert len(record["data_dir"]) == 2
    assert not any(p.startswith("/") for p in record["data_dir"])  # no machine path
    held_out = write_dataset(tmp_path / "held", n_train=6, n_val=0, seed=3)
    assert cli_main(["evaluate", "--data", str(held_out), "--weights",
                     str(tmp_path / "run" / "weights.pt"), "--speed-repeats", "0"]) == 0
    out = capsys.readouterr().out
    assert "no val split: scoring all" in out and "split all" in out


def test_several_folders_are_scored_cell_by_cell_and_each_on_its_own(tmp_path, monkeypatch,
                                                                      capsys):
    """evaluate_folders: the figures of all the folders' cells at once (3 of 4 seedlings, not
    the mean of the folders' 67 and 100 %; the empty calls counted together), each folder's
    own in "held_out"; a folder whose truth cannot be checked leaves the pooled truth figures
    unknown and says why. The command prints a row a folder and one of all of them."""
    from transplanter.cli import main as cli_main
    from transplanter.perception import evaluate as ev
    from transplanter.perception.decoding import Candidate, Detection

    truth = (30.0, 30.0, 0.5, 20.0)
    seedling = {"grasp": np.array(truth), "wall_distance_mm": np.nan}
    empty = {"grasp": np.full(4, np.nan), "wall_distance_mm": np.nan}
    hit = Detection((Candidate(*truth, 0.9),), 0.1, False)
    miss = Detection((Candidate(90.0, 90.0, 0.5, 20.0, 0.9),), 0.1, False)
    called = Detection((), 0.9, True)
    a, b = (write_dataset(tmp_path / n, n_train=4, n_val=0) for n in ("a", "b"))
    cells = {a: ([hit, hit, miss, called], [seedling] * 3 + [empty], [False] * 3 + [True]),
             b: ([hit, called, miss], [seedling, empty, empty], [False, True, True])}
    monkeypatch.setattr(ev, "detect_split", lambda det, d, *rest: cells[Path(d)])

    def truth_check(d, samples, labels, grasps):
        if Path(d) == b:
            raise ValueError("no world config")
        return [g is not None for g in grasps]

    r = ev.evaluate_folders(None, [a, b], "all", progress=False, truth=truth_check)
    assert r["counts"]["seedlings"] == 4 and r["accuracy"]["0.25"] == 0.75
    assert (r["empty_precision"], r["empty_recall"]) == (1.0, pytest.approx(2 / 3))
    assert r["truth_clear"] is None and "no world config" in r["truth_note"]
    held = r["held_out"]
    assert [h["accuracy"]["0.25"] for h in held.values()] == pytest.approx([2 / 3, 1.0])
    assert held[next(iter(held))]["truth_clear"] == 1.0
    assert all(h["split"] == "all" and h["tray_type"] is None for h in held.values())
    one = ev.evaluate_folders(None, [a], "all", progress=False)
    assert one["accuracy"] == next(iter(held.values()))["accuracy"]
    table = ev.folder_table(r)
    assert table.count("\n") == 4 and "| all |  | 4 | 75.00% |" in table

    class Shipped:  # what evaluate() reads of a detector beside the cells
        view, empty_threshold, width_calibration, precision, input_size = ("camera", 0.5, None,
                                                                            "fp32", 48)
        trained_labels, backend = "physical", "torch fp32"
        model = LRGN(LRGNConfig(**TINY))

    monkeypatch.setattr(ev, "open_detector", lambda *args, **kw: Shipped())
    assert cli_main(["evaluate", "--data", str(a), str(b), "--weights", "w.pt",
                     "--speed-repeats", "0", "--no-truth"]) == 0
    out = capsys.readouterr().out
    assert "| all |" in out and "all 2 folders, split all: cells 7 (seedlings 4" in out


def test_learning_rate_schedules():
    from transplanter.perception.train import lr_at

    step = TrainConfig(lr=1e-3, lr_step_epochs=8, lr_gamma=0.5, epochs=40)
    assert [lr_at(step, e) for e in (0, 7, 8, 16)] == [1e-3, 1e-3, 5e-4, 2.5e-4]
    cos = TrainConfig(lr=1e-3, lr_min=1e-5, schedule="cosine", epochs=11)
    assert lr_at(cos, 0) == pytest.approx(1e-3) and lr_at(cos, 10) == pytest.approx(1e-5)
    assert lr_at(cos, 5) == pytest.approx(0.5 * (1e-3 + 1e-5))
    longer = replace(cos, epochs=21)  # resumed with more epochs: the same curve, stretched
    assert lr_at(longer, 10) == pytest.approx(lr_at(cos, 5))
    # cosine-batch: one epoch of 5 batches anneals from lr at the first to lr_min at the last.
    batch = replace(cos, schedule="cosine-batch", epochs=1)
    assert [lr_at(batch, 0, s, 5) for s in (0, 2, 4)] == pytest.approx(
        [1e-3, 0.5 * (1e-3 + 1e-5), 1e-5])
    two = replace(batch, epochs=2)  # two epochs: the middle of the curve at the epoch boundary
    assert lr_at(two, 1, 0, 5) < lr_at(two, 0, 4, 5) < lr_at(two, 0, 0, 5)
    assert lr_at(two, 1, 4, 5) == pytest.approx(1e-5) and lr_at(two, 0, 4, 5) > 4e-4
    with pytest.raises(ValueError, match="schedule"):
        TrainConfig(schedule="linear")


def test_cosine_batch_anneals_inside_the_epoch(dataset, tmp_path, tiny_variant):
    """One epoch of two batches: the first at lr, the last (which the history keeps) at
    lr_min, as the optimiser's saved state says too."""
    train(dataset, tmp_path / "run", _tiny_cfg(epochs=1, schedule="cosine-batch", lr=1e-3,
                                                lr_min=1e-4), progress=False)
    history = json.loads((tmp_path / "run" / "history.json").read_text())
    assert history[0]["lr"] == pytest.approx(1e-4)
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert ckpt["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-4)


def test_a_time_budget_stops_inside_an_epoch_and_keeps_the_best(dataset, tmp_path,
                                                               tiny_variant):
    """A budget reached by the first batch ends the run there: that epoch, cut short, is
    validated and its weights kept; resuming the spent run trains nothing more."""
    run = tmp_path / "run"
    cfg = _tiny_cfg(epochs=5, val_every=3, minutes=1e-9)
    entry = train(dataset, run, cfg, progress=False)
    steps = len(read_manifest(dataset, "train")) // cfg.batch_size
    assert steps > 1
    assert entry["epoch"] == 1 and entry["batches"] == 1 and entry["epoch_batches"] == steps
    assert entry["images"] == cfg.batch_size
    assert "val" in entry
    assert torch.load(run / "weights.pt", weights_only=True)["epoch"] == 1
    before = torch.load(run / "checkpoint.pt", weights_only=True)
    again = train(dataset, run, resume=True, progress=False)
    after = torch.load(run / "checkpoint.pt", weights_only=True)
    assert again["epoch"] == 1 and after["epoch"] == before["epoch"] == 1
    for k, v in before["model"].items():
        assert torch.equal(v, after["model"][k]), k
    with pytest.raises(ValueError, match="minutes must be >= 0"):
        _tiny_cfg(minutes=-1.0)


def test_a_cpu_budget_reads_the_cpu_clock(dataset, tmp_path, tiny_variant, monkeypatch):
    """budget_clock "cpu" spends the budget on the process's CPU clock, not the wall's: with a
    clock that each batch advances by 10 s, a budget 5 s past a whole epoch ends the run after
    the next epoch's first batch, and the history keeps each epoch's CPU seconds beside its
    (far fewer) wall seconds."""
    import transplanter.perception.train as train_module

    cpu = {"s": 0.0}
    step = train_module.train_step

    def ten_seconds_a_batch(*args, **kwargs):
        cpu["s"] += 10.0
        return step(*args, **kwargs)

    monkeypatch.setattr(train_module, "train_step", ten_seconds_a_batch)
    monkeypatch.setitem(train_module.BUDGET_CLOCKS, "cpu", (lambda: cpu["s"], "cpu_seconds"))
    steps = len(read_manifest(dataset, "train")) // 4
    cfg = _tiny_cfg(epochs=5, val_every=5, minutes=(10 * steps + 5) / 60, budget_clock="cpu")
    run = tmp_path / "run"
    entry = train(dataset, run, cfg, progress=False)
    history = json.loads((run / "history.json").read_text())
    assert [h["batches"] for h in history] == [steps, 1]
    assert [h["cpu_seconds"] for h in history] == pytest.approx([10.0 * steps, 10.0])
    assert entry["seconds"] < 10.0
    with pytest.raises(ValueError, match="budget_clock must be one of"):
        _tiny_cfg(budget_clock="gpu")
