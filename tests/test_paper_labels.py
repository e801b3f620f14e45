"""The paper's labels (sim.paper_labels): drawn from what the crop shows, checked by geometry
computed here independently of the module."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planning.frames import CameraModel, CropFrame
from planning.gripper import gripper_geometry
from planning.label_file import label_bytes, read_label
from sim.paper_labels import PAPER_WIDTH_SHARE, paper_grasp, paper_labels
from sim.seedling import Seedling
from sim.world import WorldConfig, grow_tray

GRIPPER = gripper_geometry()
ROW, COL = 1, 2


def top_crop(world, row, col, size=350):
    """A crop of 1.5 pitches around the cell in an image from straight above."""
    camera = CameraModel.looking_down(2048, 2048, math.radians(40.0), 0.5)
    cell = world.contents(row, col)
    centre = world.tray.cell_centre(row, col)
    uv = camera.project(np.array([centre[0], centre[1], cell.substrate_z]))
    side = 1.5 * world.tray.pitch.max() * camera.pixels_per_metre(cell.substrate_z)
    return CropFrame(camera, uv[0] - 0.5 * side + 0.5, uv[1] - 0.5 * side + 0.5, side, size,
                     cell.substrate_z)


def with_hand_made_seedling(world, crown_offset, tips_direction_deg, tip_reach=0.012):
    """The world with cell (ROW, COL)'s seedling replaced by one whose stem leaves the
    substrate at the cell's centre and leans so that its crown stands `crown_offset` (2,) m off
    it, 30 mm up, with cotyledon tips `tip_reach` m either side of the crown along
    `tips_direction_deg` (not symmetric about the stem base, as a leaning seedling's are not)."""
    cell = world.contents(ROW, COL)
    base = np.array([*world.tray.cell_centre(ROW, COL), cell.substrate_z])
    crown = base + np.array([crown_offset[0], crown_offset[1], 0.03])
    a = math.radians(tips_direction_deg)
    d = tip_reach * np.array([math.cos(a), math.sin(a), 0.0])
    seedling = Seedling(stem_base=base, crown=crown, stem_radius=0.0008,
                        cotyledon_tips=np.stack([crown - d, crown + d]), leaf_axis=a % math.pi,
                        canopy_top_z=float(crown[2]), parts=())
    cells = list(world.cells)
    cells[ROW * world.tray.cols + COL] = replace(cell, seedling=seedling)
    world.cells = tuple(cells)
    return world


@pytest.fixture
def world():
    return grow_tray(WorldConfig(tray_type=128), 3)


def blade_corners(x, y, phi, w):
    """(8, 2) the corners of both blade sections of a tray grasp."""
    t, half = GRIPPER.finger_thickness, 0.5 * GRIPPER.finger_width
    eu = np.array([math.cos(phi), math.sin(phi)])
    ev = np.array([-eu[1], eu[0]])
    out = []
    for u0, u1 in ((0.5 * w, 0.5 * w + t), (-0.5 * w - t, -0.5 * w)):
        for u in (u0, u1):
            for v in (-half, half):
                out.append(np.array([x, y]) + u * eu + v * ev)
    return np.array(out)


def test_the_paper_label_of_a_leaning_seedling_lies_at_its_crown_not_its_stem_base(world):
    world = with_hand_made_seedling(world, (0.003, -0.002), 30.0)
    crop = top_crop(world, ROW, COL)
    u, v, phi_px, w_px = paper_grasp(world, ROW, COL, crop, top=True)
    x, y, phi, w = crop.grasp_to_tray(u, v, phi_px, w_px)
    s = world.seedling(ROW, COL)
    assert math.hypot(x - s.crown[0], y - s.crown[1]) < 2e-4
    assert math.hypot(x - s.stem_base[0], y - s.stem_base[1]) > 3e-3
    # The closing direction is perpendicular to the line through the cotyledon tips.
    tips = s.cotyledon_tips[1, :2] - s.cotyledon_tips[0, :2]
    assert abs(math.cos(phi) * tips[0] + math.sin(phi) * tips[1]) < 1e-3 * np.hypot(*tips)
    # The paper's opening, its share of the cell's opening, with both blades off the rim.
    assert w == pytest.approx(PAPER_WIDTH_SHARE * world.tray.top_opening)
    centre = world.tray.cell_centre(ROW, COL)
    room = 0.5 * world.tray.top_opening - world.config.pick.wall_margin
    assert np.abs(blade_corners(x, y, phi, w) - centre).max() <= room + 1e-6


def test_a_crown_over_the_wall_moves_the_least_that_keeps_the_blades_in(world):
    world = with_hand_made_seedling(world, (0.012, 0.0), 90.0)  # closes along x, toward a wall
    crop = top_crop(world, ROW, COL)
    x, y, phi, w = crop.grasp_to_tray(*paper_grasp(world, ROW, COL, crop, top=True))
    s = world.seedling(ROW, COL)
    centre = world.tray.cell_centre(ROW, COL)
    room = 0.5 * world.tray.top_opening - world.config.pick.wall_margin
    assert np.abs(blade_corners(x, y, phi, w) - centre).max() <= room + 1e-5
    # Moved along x only (the crown's y fits), and no farther than it had to: 0.2 mm more
    # toward the crown puts a blade within the wall margin.
    assert abs(y - s.crown[1]) < 2e-4 and x < s.crown[0] - 1e-3
    assert np.abs(blade_corners(x + 2e-4, y, phi, w) - centre).max() > room


def test_the_paper_region_is_the_disc_around_its_point_with_its_angle_and_opening(world):
    world = with_hand_made_seedling(world, (-0.002, 0.001), 120.0)
    crop = top_crop(world, ROW, COL)
    labels = paper_labels(world, ROW, COL, crop, top=True)
    u, v, phi_px, w_px = labels["paper_grasp"]
    region = labels["paper_region"]
    bb, aa = np.nonzero(np.ones_like(region))
    xy = crop.to_tray(np.stack([aa, bb], axis=-1).astype(float))
    d = np.hypot(*(xy - crop.to_tray(np.array([u, v]))).T).reshape(region.shape)
    radius = world.config.label_region_radius
    assert region[d <= radius - 1e-5].all() and not region[d > radius + 1e-5].any()
    assert np.allclose(labels["paper_angle"][region], phi_px)
    assert np.isnan(labels["paper_angle"][~region]).all()
    assert np.allclose(labels["paper_width"][region], w_px)


def test_an_empty_cell_has_no_paper_label():
    world = grow_tray(WorldConfig(tray_type=32, empty_fraction=1.0), 0)
    labels = paper_labels(world, 0, 0, top_crop(world, 0, 0), top=True)
    assert not labels["paper_region"].any() and np.isnan(labels["paper_grasp"]).all()


def test_one_rendering_holds_both_label_sets_and_read_label_gives_either(tmp_path):
    from sim.dataset import DatasetSpec, build_dataset

    spec = DatasetSpec(seed=3, world=WorldConfig(tray_type=32), view="top")
    out = tmp_path / "ds"
    build_dataset(out, 1, spec, progress=False)
    path = next((out / "labels").glob("*.npz"))
    physical, paper = read_label(path), read_label(path, labels="paper")
    assert not any(k.startswith("paper_") for k in paper)
    assert "quality" in physical and "quality" not in paper
    raw = dict(np.load(path))
    assert np.array_equal(paper["grasp"], raw["paper_grasp"])
    assert np.array_equal(physical["grasp"], raw["grasp"])
    assert np.array_equal(paper["crop_frame"].to_dict()["camera"],
                          physical["crop_frame"].to_dict()["camera"])
    with pytest.raises(ValueError, match="labels 'drawn'"):
        read_label(path, labels="drawn")


def test_a_folder_labelled_before_the_paper_labels_is_labelled_again_images_kept(tmp_path):
    import json

    from sim.dataset import LABEL_KEYS, DatasetSpec, build_dataset

    spec = DatasetSpec(seed=3, world=WorldConfig(tray_type=32), view="top")
    out = tmp_path / "ds"
    build_dataset(out, 1, spec, progress=False)
    record_path = out / "trays" / "t0000.json"
    record = json.loads(record_path.read_text())
    old_keys = [k for k in LABEL_KEYS if not k.startswith("paper_")]
    record["label_keys"] = old_keys
    record_path.write_text(json.dumps(record))
    image = next((out / "images").glob("*.png"))
    stamp = image.stat().st_mtime_ns
    summary = build_dataset(out, 1, spec, progress=False)
    assert (summary.rendered, summary.skipped, summary.relabelled) == (0, 1, 1)
    assert json.loads(record_path.read_text())["label_keys"] == list(LABEL_KEYS)
    assert image.stat().st_mtime_ns == stamp


def hand_folder(root, n=4, size=64):
    """A dataset folder of n seedling crops whose physical and paper labels differ: the
    physical grasp and region at (20, 32), the paper's at (44, 32), both closing along u."""
    import csv
    import json

    import cv2

    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    camera = CameraModel.looking_down(640, 480, math.radians(60), 0.5)
    frame = CropFrame(camera, 100.0, 100.0, 2.0 * size, size, 0.0)
    yy, xx = np.mgrid[:size, :size]
    rows = []
    for i in range(n):
        sid = f"s{i:04d}"
        cv2.imwrite(str(root / "images" / f"{sid}.png"), np.full((size, size, 3), 90, np.uint8))
        arrays = {}
        for prefix, u in (("", 20.0), ("paper_", 44.0)):
            region = (xx - u) ** 2 + (yy - 32.0) ** 2 <= 9.0
            arrays |= {f"{prefix}region": region,
                       f"{prefix}angle": np.where(region, 0.0, np.nan).astype(np.float32),
                       f"{prefix}width": np.where(region, 16.0, 0.0).astype(np.float32),
                       f"{prefix}grasp": np.array([u, 32.0, 0.0, 16.0])}
        arrays |= {"wall_distance_mm": np.float64(10.0), "stem_xy_mm": np.zeros(2),
                   "crop_frame": frame, "region_clear": np.bool_(True),
                   "quality": arrays["region"].astype(np.float16)}
        (root / "labels" / f"{sid}.npz").write_bytes(label_bytes(arrays))
        rows.append(dict(sample_id=sid, tray=0, row=i, col=0, empty=0, split="train",
                         image=f"images/{sid}.png", label=f"labels/{sid}.npz"))
    with (root / "manifest.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (root / "dataset.json").write_text(json.dumps({"view": "top"}))
    return root


def test_evaluate_scores_each_protocol_against_its_own_labels_and_names_it(tmp_path,
                                                                           monkeypatch):
    from transplanter.perception import evaluate as ev
    from transplanter.perception.decoding import Candidate, Detection

    folder = hand_folder(tmp_path / "ds")
    at_physical = Detection((Candidate(20.0, 32.0, 0.0, 16.0, 0.9),), 0.1, False)
    labels = ev.split_labels(folder, "all", "physical")
    monkeypatch.setattr(ev, "detect_split",
                        lambda det, d, s, b, p, protocol: ([at_physical] * 4, labels, [False] * 4))
    r = ev.evaluate_folders(None, [folder], "all", progress=False,
                            protocols=("physical", "paper"))
    assert r["protocol"] == "physical" and r["accuracy_region"]["0.25"] == 1.0
    paper = r["protocols"]["paper"]
    assert paper["protocol"] == "paper" and paper["accuracy_region"]["0.25"] == 0.0
    text = "\n".join(ev.protocol_lines(r) + ev.protocol_lines(paper))
    assert "physical protocol: the oracle's" in text and "paper protocol: the paper's" in text


def test_evaluate_refuses_a_protocol_the_labels_lack(tmp_path, capsys):
    from transplanter.cli import main as cli_main

    folder = hand_folder(tmp_path / "ds")
    for path in (folder / "labels").glob("*.npz"):
        arrays = dict(np.load(path))
        path.write_bytes(label_bytes({k: v for k, v in arrays.items()
                                      if not k.startswith("paper_")}))
    assert cli_main(["evaluate", "--data", str(folder), "--weights", str(tmp_path / "w.pt"),
                     "--protocol", "paper"]) == 2
    err = capsys.readouterr().err
    assert "no paper labels" in err and "--relabel" in err and "Traceback" not in err


def test_training_on_the_paper_labels_takes_their_targets(tmp_path):
    from transplanter.perception.data import GraspDataset
    from transplanter.perception.train import TrainConfig

    folder = hand_folder(tmp_path / "ds")
    physical = GraspDataset(folder, "train", input_size=64).decoded(0)
    paper = GraspDataset(folder, "train", input_size=64, labels="paper").decoded(0)
    raw = dict(np.load(folder / "labels" / "s0000.npz"))
    assert np.array_equal(paper["region"], raw["paper_region"])
    assert np.array_equal(physical["region"], raw["region"])
    assert paper["grasp"][0] == 44.0 and physical["grasp"][0] == 20.0
    with pytest.raises(ValueError, match="paper's labels have none"):
        TrainConfig(labels="paper", target="quality")
    with pytest.raises(ValueError, match="labels must be one of"):
        TrainConfig(labels="hand")
