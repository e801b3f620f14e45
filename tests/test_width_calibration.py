"""Width calibration: the opening factor by crop side, calibrated on validation detections,
carried by the weights and applied by the detector at each crop's side."""

import math

import numpy as np
import pytest
import torch
from test_perception import TINY, write_dataset

from transplanter.cli import main as cli_main
from transplanter.perception.decoding import (
    SIGMA_INPUT_PX,
    Candidate,
    Detection,
    WidthCalibration,
    crop_side_mm,
)
from transplanter.perception.detector import GraspDetector, load_checkpoint
from transplanter.perception.evaluate import (
    WIDTH_MIN_SEEDLINGS,
    calibrate_width,
    calibrated_validation,
    detect_split,
    label_sides_mm,
    score_detections,
    with_empty_threshold,
    with_width_calibration,
)
from transplanter.perception.lrgn import LRGN, LRGNConfig
from transplanter.perception.train import TrainConfig, save_atomic, weights_dict


def _label(w: float) -> dict:
    return {"grasp": np.array([50.0, 50.0, 0.3, w])}


def _detection(u: float, phi: float, w: float) -> Detection:
    return Detection((Candidate(u, 50.0, phi, w, 0.9),), 0.1, False)


def test_calibrate_width_takes_the_median_ratio_of_matched_seedlings_per_side():
    dets, labels, sides = [], [], []
    rng = np.random.default_rng(0)
    for side, factor, n in ((52.5, 1.0, 12), (105.0, 0.8, 15), (70.0, 0.5, 3)):
        for _ in range(n):
            w = float(rng.uniform(20, 40))
            labels.append(_label(w))
            dets.append(_detection(50.0 + rng.uniform(-2, 2), 0.3, w / factor))
            sides.append(side + rng.uniform(-0.5, 0.5))
    # Candidates elsewhere (off centre, off angle) or none must not count.
    for det in (_detection(90.0, 0.3, 500.0), _detection(50.0, 0.3 + math.radians(40), 500.0),
                Detection((), 0.9, True)):
        dets.append(det)
        labels.append(_label(30.0))
        sides.append(105.0)
    cal = calibrate_width(dets, labels, sides)
    assert cal.seedlings == (12, 15)  # the 70 mm group has fewer than WIDTH_MIN_SEEDLINGS
    assert WIDTH_MIN_SEEDLINGS > 3
    assert cal.side_mm[0] == pytest.approx(52.5, abs=0.5)
    assert cal.side_mm[1] == pytest.approx(105.0, abs=0.5)
    assert cal.factor == pytest.approx((1.0, 0.8))
    assert calibrate_width(dets[:5], labels[:5], sides[:5]) is None


def test_factor_interpolates_between_sides_and_holds_beyond_them():
    cal = WidthCalibration((50.0, 100.0), (1.0, 0.8), (20, 20))
    assert cal.factor_at([40.0, 50.0, 75.0, 100.0, 140.0]) == pytest.approx(
        [1.0, 1.0, 0.9, 0.8, 0.8])
    assert WidthCalibration.from_dict(cal.to_dict()) == cal
    assert WidthCalibration.from_dict(None) is None
    scaled = with_width_calibration([_detection(50.0, 0.3, 40.0)], [75.0], cal)
    assert scaled[0].best.w == pytest.approx(36.0)
    assert with_width_calibration([_detection(50.0, 0.3, 40.0)], None, cal)[0].best.w == 40.0
    for bad in (((100.0, 50.0), (1.0, 1.0), (1, 1)), ((50.0,), (1.0, 2.0), (1,)),
                ((50.0,), (0.0,), (1,)), ((), (), ())):
        with pytest.raises(ValueError):
            WidthCalibration(*bad)
    with pytest.raises(ValueError, match="bad width_calibration"):
        WidthCalibration.from_dict({"side_mm": [50.0]})


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("wc"), n_train=4, n_val=8)


def _weights(path, calibration: dict | None, **extra):
    torch.manual_seed(0)
    model = LRGN(LRGNConfig(**TINY))
    with torch.no_grad():  # a fresh network's maps are flat: make them depend on the image
        for p in model.parameters():
            p.add_(0.2 * torch.randn_like(p))
    save_atomic(weights_dict(model, TrainConfig(input_size=48),
                             {"width_calibration": calibration, "view": "camera", **extra}),
                path)
    return path


def test_detector_scales_openings_at_each_crops_side(data, tmp_path):
    """Weights with a calibration open by its factor at the crop's side (read from the label's
    crop frame), the same weights with width_calibration=False by the network's own reading."""
    sides = label_sides_mm(detect_split(GraspDetector(_weights(tmp_path / "raw.pt", None)),
                                        data, "val", progress=False)[1])
    side = sides[0]
    assert np.allclose(sides, side) and side > 0
    w = _weights(tmp_path / "cal.pt", WidthCalibration((side - 10, side + 10), (0.9, 0.5),
                                                        (20, 20)).to_dict())
    calibrated = detect_split(GraspDetector(w), data, "val", progress=False)[0]
    raw = detect_split(GraspDetector(w, width_calibration=False), data, "val", progress=False)[0]
    pairs = [(c.best.w, r.best.w) for c, r in zip(calibrated, raw, strict=True) if c.best]
    assert pairs and all(c == pytest.approx(0.7 * r, rel=1e-4) for c, r in pairs)
    assert [c.best.u for c in calibrated] == [r.best.u for r in raw]
    det = GraspDetector(w)
    crops = np.zeros((2, 48, 48, 3), np.uint8)
    assert det.detect(crops)[0].best.w == pytest.approx(det.detect(crops, [1.0, 1.0])[0].best.w
                                                        / 0.9, rel=1e-4)
    with pytest.raises(ValueError, match="one finite crop side per crop"):
        det.detect(crops, [50.0])


def test_crop_side_is_the_same_at_any_stored_size():
    """The side is physical: a 350 px crop and its 128 px copy in a GPU pack (pack.py keeps the
    window and changes the size) have one side, here 100 px of a camera at 0.5 m with a 60 deg
    vertical field over 480 px (1.2 mm a camera px at the centre)."""
    from dataclasses import replace

    from planning.frames import CameraModel, CropFrame

    camera = CameraModel.looking_down(640, 480, math.radians(60), 0.5)
    frame = CropFrame(camera, 270.0, 190.0, 100.0, 350, 0.0)
    side = 100 * 2 * 0.5 * math.tan(math.radians(30)) / 480 * 1e3
    assert crop_side_mm(frame) == pytest.approx(side, rel=1e-3)
    assert crop_side_mm(replace(frame, size=128)) == pytest.approx(crop_side_mm(frame))


def test_calibrated_validation_scores_with_the_openings_it_calibrated():
    """Predicted openings twice the label's miss under the metric (Jaccard 0.25); the
    calibration halves them and they hit, seedlings whose detections came marked empty (by a
    default threshold) included."""
    from planning.frames import CameraModel, CropFrame

    frame = CropFrame(CameraModel.looking_down(640, 480, math.radians(60), 0.5), 270.0, 190.0,
                      100.0, 100, 0.0)
    dets = [Detection((Candidate(50.0, 50.0, 0.3, 60.0, 0.9),), 0.1 if i % 2 else 0.9, False)
            for i in range(12)] + [Detection((), 0.99, True)]
    labels = [dict(_label(30.0), crop_frame=frame) for _ in range(12)] + [{"grasp": np.full(
        4, np.nan), "crop_frame": frame}]
    empties = [False] * 12 + [True]
    val = calibrated_validation(dets, labels, empties)
    raw = score_detections(with_empty_threshold(dets, val["empty_threshold"]), labels, empties)
    assert WidthCalibration.from_dict(val["width_calibration"]).factor == (0.5,)
    assert val["width_calibration"]["seedlings"] == [12]
    assert raw["accuracy"]["0.25"] == 0.0 and val["accuracy"]["0.40"] == 1.0
    assert val["empty_recall"] == 1.0 and val["empty_precision"] == 1.0


def test_calibrated_validation_reports_both_constants():
    dets = [_detection(50.0, 0.3, 40.0) for _ in range(12)] + [
        Detection((), 0.95, True) for _ in range(2)]
    labels = [dict(_label(30.0), crop_frame=None) for _ in range(14)]
    val = calibrated_validation(dets, labels, [False] * 12 + [True] * 2)
    assert val["width_calibration"] is None  # crop_frame None is no frame: sides unknown
    assert 0.05 < val["empty_threshold"] < 0.9


def test_calibrate_command_writes_new_weights_and_keeps_the_old(data, tmp_path, capsys):
    src = _weights(tmp_path / "w.pt", None)
    before = src.read_bytes()
    out = tmp_path / "cal.pt"
    argv = ["calibrate", "--weights", str(src), "--data", str(data), "--out", str(out),
            "--no-progress"]
    assert cli_main(argv) == 0
    assert "empty threshold" in capsys.readouterr().out
    ckpt = load_checkpoint(out)
    assert ckpt["calibrated_on"] == [data.name]  # no machine path in weights
    assert set(ckpt["val"]["accuracy"]) == {"0.25", "0.30", "0.35", "0.40"}
    assert "width_calibration" in ckpt and src.read_bytes() == before
    assert ckpt["sigma_input_px"] == SIGMA_INPUT_PX  # the smoothing its threshold is for
    assert cli_main(argv) == 2  # out exists
    assert "--force" in capsys.readouterr().err
    assert cli_main(argv[:5] + ["--out", str(src), "--force", "--no-progress"]) == 0
    assert load_checkpoint(src)["calibrated_on"] == [data.name]


def test_smoothing_comes_from_the_checkpoint_unless_given(tmp_path):
    # Weights that do not record it are decoded with the paper's smoothing.
    assert GraspDetector(_weights(tmp_path / "a.pt", None)).sigma_input_px == SIGMA_INPUT_PX
    w = _weights(tmp_path / "b.pt", None, sigma_input_px=3.0)
    assert GraspDetector(w).sigma_input_px == 3.0
    assert GraspDetector(w, sigma_input_px=1.0).sigma_input_px == 1.0
    with pytest.raises(ValueError, match="sigma_input_px must be > 0"):
        GraspDetector(w, sigma_input_px=0.0)


def test_evaluate_names_the_openings_it_scored_with(data, tmp_path, capsys):
    cal = WidthCalibration((50.0, 100.0), (0.9, 0.5), (20, 20))
    w = _weights(tmp_path / "cal.pt", cal.to_dict())
    base = ["evaluate", "--data", str(data), "--weights", str(w), "--speed-repeats", "0"]
    assert cli_main(base) == 0
    assert f"openings: {cal.describe()}" in capsys.readouterr().out
    assert cli_main(base + ["--raw-width"]) == 0
    assert "openings: raw (no width calibration)" in capsys.readouterr().out
