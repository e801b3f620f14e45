"""`transplanter detect` on photographs of a rendered 32-cell tray: one from the training
camera, one taken off its pose (another resolution and lens, the tray turned and shifted in
the frame, the camera tilted); corners by hand, EXIF orientation, and each refusal."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from planning.tray_photo import apply_homography, order_corners
from sim.camera import photo_camera
from sim.crops import cut_crops
from sim.renderer import TrayRenderer
from sim.trays import tray_standard
from sim.world import grow_tray
from sim.world_config import WorldConfig
from transplanter.cli import main as cli_main
from transplanter.perception.detector import GraspDetector
from transplanter.photo import bare_tray, detect_photo, read_photo

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "models" / "lrgn" / "weights.pt"
SEED = 90210  # not a seed of the training data
OFF_POSE = dict(width=2400, height=1600, fov_y_deg=46.0, height_above_tray=0.5, tilt_deg=2.0,
                yaw_deg=12.0, shift=(0.015, -0.01))
STANDARD = tray_standard(32)
RIM_CORNERS = 0.5 * np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]) * [
    STANDARD.length, STANDARD.width, 0]


@pytest.fixture(scope="module")
def scene():
    """The tray, its nominal renderer and photograph, and an off-pose camera's photograph."""
    world = grow_tray(WorldConfig(tray_type=32), SEED)
    nominal = TrayRenderer(world)
    camera = photo_camera(**OFF_POSE)
    off = TrayRenderer(world, camera=camera)
    return {"world": world, "camera": nominal.camera,
            "photo": nominal.render(depth=False, label=False).rgb,
            "off_camera": camera, "off_photo": off.render(depth=False, label=False).rgb}


@pytest.fixture(scope="module")
def detector():
    return GraspDetector(SHIPPED, precision="fp32")


def cell_centres():
    return np.array([STANDARD.cell_centre(r, c) for r in range(STANDARD.rows)
                     for c in range(STANDARD.cols)])


def test_off_pose_photo_finds_every_cell_and_the_nominal_grasps(scene, detector):
    camera = scene["off_camera"]
    result = detect_photo(scene["off_photo"], 32, detector,
                          camera_height=OFF_POSE["height_above_tray"])
    assert not result.corners_given
    centres = cell_centres()
    truth = camera.project(np.c_[centres, np.zeros(len(centres))])
    found = apply_homography(result.view.H, centres)
    error_mm = 1e3 * np.linalg.norm(found - truth, axis=1) / camera.pixels_per_metre(0.0)
    assert error_mm.max() < 1.0
    # The nominal pipeline: the training camera's crops of the same tray, cut by sim.crops.
    crops = cut_crops(scene["photo"], scene["camera"], bare_tray(STANDARD))
    nominal = detector.detect_cells(crops)
    matched = seedlings = 0
    for crop, det, cell in zip(crops, nominal, result.cells, strict=True):
        assert (cell.row, cell.col) == (crop.row, crop.col)
        assert cell.empty == det.empty
        if cell.empty:
            continue
        seedlings += 1
        # Where two region peaks are nearly equal the best may swap: a match is the photo's
        # best grasp within 3 mm and 15 degrees of one of the nominal candidates.
        for cand in det.candidates:
            x, y, phi, _ = crop.frame.grasp_to_tray(*cand.grasp)
            turn = abs((math.degrees(phi) - cell.angle_deg + 90.0) % 180.0 - 90.0)
            if math.hypot(1e3 * x - cell.x_mm, 1e3 * y - cell.y_mm) < 3.0 and turn < 15.0:
                matched += 1
                break
        # The grasp's photograph pixel is where the camera sees its tray point.
        seen = camera.project(np.array([cell.x_mm, cell.y_mm, 1e3 * crops[0].frame.plane_z])
                              / 1e3)
        assert math.hypot(seen[0] - cell.u_px, seen[1] - cell.v_px) < 0.5e-3 * \
            camera.pixels_per_metre(0.0)
    # A wrong geometry (a cell off by a few mm, a turned frame) matches almost none; the
    # network itself sees the leaves from another angle, which moves a few of its grasps.
    assert seedlings >= 25 and matched >= 0.8 * seedlings


def test_corners_by_hand_and_exif_orientation_through_the_cli(scene, tmp_path, capsys):
    camera = scene["off_camera"]
    corners = camera.project(RIM_CORNERS)
    photo = tmp_path / "tray.png"
    cv2.imwrite(str(photo), cv2.cvtColor(scene["off_photo"], cv2.COLOR_RGB2BGR))
    given = ",".join(f"{v:.2f}" for v in corners[[2, 0, 3, 1]].ravel())  # any order
    assert cli_main(["detect", "--image", str(photo), "--tray-type", "32", "--corners", given,
                     "--out", str(tmp_path / "hand")]) == 0
    report = json.loads((tmp_path / "hand" / "grasps.json").read_text())
    assert report["corners"] == "given" and len(report["cells"]) == 32
    assert np.allclose(report["corners_px"], corners, atol=0.01)
    rows = list(csv.DictReader((tmp_path / "hand" / "grasps.csv").open()))
    assert [(int(r["row"]), int(r["col"])) for r in rows] == [
        (c["row"], c["col"]) for c in report["cells"]]
    full = [r for r in rows if r["empty"] == "False"]
    assert full and all(abs(float(r["x_mm"])) < 270 and abs(float(r["y_mm"])) < 140
                        for r in full)
    for name in ("overlay.png", "crops.png"):
        assert cv2.imread(str(tmp_path / "hand" / name)) is not None
    # The same photograph stored on its side with an EXIF orientation (6: turn it 90 degrees
    # clockwise to view) reads upright again: the corners found match the upright truth.
    turned = tmp_path / "turned.jpg"
    image = Image.fromarray(np.ascontiguousarray(np.rot90(scene["off_photo"], 1)))
    exif = image.getexif()
    exif[0x0112] = 6
    image.save(turned, quality=95, exif=exif)
    upright = read_photo(turned)
    assert upright.shape == scene["off_photo"].shape
    assert cli_main(["detect", "--image", str(turned), "--tray-type", "32",
                     "--out", str(tmp_path / "exif")]) == 0
    found = np.array(json.loads((tmp_path / "exif" / "grasps.json").read_text())["corners_px"])
    assert np.abs(found - corners).max() < 2.0
    capsys.readouterr()


# `transplanter detect` in a process in which `import torch` fails.
DETECT_WITHOUT_TORCH = """
import sys
sys.modules["torch"] = None
from transplanter.cli import main
sys.exit(main(["detect", *sys.argv[1:]]))
"""


def test_onnx_detect_runs_without_torch_and_finds_the_torch_grasps(scene, detector, tmp_path):
    photo = tmp_path / "tray.png"
    cv2.imwrite(str(photo), cv2.cvtColor(scene["off_photo"], cv2.COLOR_RGB2BGR))
    onnx = tmp_path / "lrgn.onnx"
    assert cli_main(["export", "--onnx", str(onnx), "--weights", str(SHIPPED)]) == 0
    args = ["--image", str(photo), "--tray-type", "32"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, "-c", DETECT_WITHOUT_TORCH, *args, "--onnx", str(onnx),
                          "--out", str(tmp_path / "onnx")], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "onnxruntime" in run.stdout
    cells = json.loads((tmp_path / "onnx" / "grasps.json").read_text())["cells"]
    torch_cells = detect_photo(read_photo(photo), 32, detector).cells  # fp32, as onnxruntime
    assert len(cells) == len(torch_cells) == 32 and any(not c["empty"] for c in cells)
    for c, t in zip(cells, torch_cells, strict=True):
        assert (c["row"], c["col"], c["empty"]) == (t.row, t.col, t.empty)
        if not t.empty:
            assert math.isclose(c["x_mm"], t.x_mm, abs_tol=1e-6)
            assert math.isclose(c["y_mm"], t.y_mm, abs_tol=1e-6)
            assert math.isclose(c["angle_deg"], t.angle_deg, abs_tol=1e-6)
            assert math.isclose(c["opening_mm"], t.opening_mm, abs_tol=0.01)


def test_order_corners_follows_the_tray_frame():
    # A tray turned 100 degrees on screen: +x points down the photograph.
    a = math.radians(100.0)
    d = np.array([math.cos(a), -math.sin(a)])
    n = np.array([-d[1], d[0]]) * -1.0  # +y, a quarter turn counter-clockwise on screen
    c = np.array([500.0, 400.0])
    quad = np.array([c - 270 * d - 140 * n, c + 270 * d - 140 * n, c + 270 * d + 140 * n,
                     c - 270 * d + 140 * n])
    ordered = order_corners(quad[[3, 1, 0, 2]])
    first_long = ordered[1] - ordered[0]
    assert np.linalg.norm(first_long) == pytest.approx(540.0)
    assert first_long[1] > 0  # toward the bottom of the photograph
    with pytest.raises(ValueError, match="convex"):
        order_corners([[0, 0], [10, 0], [1, 1], [0, 10]])


def test_refusals(scene, tmp_path, capsys):
    photo = tmp_path / "tray.png"
    cv2.imwrite(str(photo), cv2.cvtColor(scene["photo"], cv2.COLOR_RGB2BGR))

    def refused(*args):
        assert cli_main(["detect", *args]) == 2
        return capsys.readouterr().err.strip()

    out = ["--out", str(tmp_path / "out")]
    err = refused("--image", str(photo), "--tray-type", "128", *out)
    assert "does not fit the photographed grid, which is 4 x 8" in err and "--tray-type 32" \
        in err
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((600, 900, 3), 230, np.uint8))
    assert "no tray found" in refused("--image", str(blank), "--tray-type", "32", *out)
    junk = tmp_path / "junk.jpg"
    junk.write_bytes(b"not an image")
    assert "not a readable PNG or JPEG" in refused("--image", str(junk), "--tray-type", "32",
                                                   *out)
    assert "not found" in refused("--image", str(tmp_path / "none.png"), "--tray-type", "32",
                                  *out)
    assert "unknown tray type" in refused("--image", str(photo), "--tray-type", "64", *out)
    assert "8 finite numbers" in refused("--image", str(photo), "--tray-type", "32",
                                         "--corners", "1,2,3", *out)
    assert not (tmp_path / "out").exists()  # nothing written by a refusal
    assert cli_main(["detect", "--image", str(photo), "--tray-type", "32", *out]) == 0
    capsys.readouterr()
    before = (tmp_path / "out" / "grasps.json").read_bytes()
    assert "--force" in refused("--image", str(photo), "--tray-type", "32", *out)
    assert (tmp_path / "out" / "grasps.json").read_bytes() == before


def test_the_grid_is_the_finer_of_nested_layouts(scene):
    # Every wall and centre of a 32-cell layout is one of a 288-cell tray's: the grid check
    # must still call a 288-cell tray 288 and a 32-cell one 32.
    from planning.tray_photo import RectifiedView, find_tray_corners, rim_homography
    from transplanter.photo import found_layout, grid_scores

    fine = TrayRenderer(grow_tray(WorldConfig(tray_type=288), SEED)).render(
        depth=False, label=False).rgb
    for photo, cells in ((fine, 288), (scene["photo"], 32)):
        H = rim_homography(find_tray_corners(photo), STANDARD.length, STANDARD.width)
        view = RectifiedView.of(H, (photo.shape[1], photo.shape[0]), STANDARD.length,
                                STANDARD.width, 0.5)
        scores = grid_scores(view.warp(photo), view, STANDARD.length, STANDARD.width)
        assert found_layout(scores) == cells
        assert scores[cells] > 0.85 * max(scores.values())
