"""benchmarks/bench_misses.py: a shifted reference grasp's offset split along the closing
direction and the cotyledon axis, and a cell's distance from the camera's axis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.frames import CameraModel, CropFrame
from transplanter.perception.data import shift_mm


@pytest.fixture
def bench(benchmark_module):
    return benchmark_module("bench_misses")


def _label(phi_deg: float, along_mm: float, across_mm: float):
    camera = CameraModel.looking_down(640, 480, math.radians(60), 0.5)
    frame = CropFrame(camera, 100.0, 60.0, 128.0, 128, 0.0)
    grasp = np.array([70.0, 50.0, math.radians(phi_deg), 30.0])
    x, y, phi, w = frame.grasp_to_tray(*grasp)
    d = along_mm * np.array([math.cos(phi), math.sin(phi)]) + across_mm * np.array(
        [-math.sin(phi), math.cos(phi)])
    stem = 1e3 * np.array([x, y]) - d
    return {"grasp": grasp, "crop_frame": frame, "stem_xy_mm": stem}, 1e3 * w, frame


@pytest.mark.parametrize("phi_deg", [0.0, 30.0, 120.0])
def test_offset_parts_split_the_offset(bench, phi_deg):
    label, w_mm, _ = _label(phi_deg, 2.0, -1.0)
    along, across, opening = bench.offset_parts(label)
    assert along == pytest.approx(2.0, abs=1e-6) and across == pytest.approx(1.0, abs=1e-6)
    assert opening == pytest.approx(w_mm) and shift_mm(label) == pytest.approx(5 ** 0.5)


def test_axis_distance_is_from_the_principal_point(bench):
    camera = CameraModel.looking_down(640, 480, math.radians(60), 0.5)
    for du, dv, expected in ((0.0, 0.0, 0.0), (30.0, -40.0, 50.0)):
        # A 128 px crop at full resolution whose centre pixel lies (du, dv) from (cx, cy).
        frame = CropFrame(camera, camera.cx - 64.0 + du, camera.cy - 64.0 + dv, 128.0, 128, 0.0)
        label = {"crop_frame": frame}
        assert bench.axis_distance_px(label) == pytest.approx(expected, abs=1e-9)


def test_point_figures_measure_from_the_stem_and_the_quality_peak(bench):
    label, _, frame = _label(0.0, 0.0, 0.0)  # the stem under the grasp point (70, 50)
    q = np.zeros((128, 128))
    q[50, 80] = 0.6  # the clear placement nearest the stem base: 10 px along u
    q[50, 79:90] = np.maximum(q[50, 79:90], 0.3)
    label["quality"] = q
    mm_px = 1e3 * frame.metres_per_pixel()

    class Cand:
        grasp = (80.0, 50.0, 0.0, 30.0)

    stem_mm, peak_mm, inside = bench.point_figures(Cand, label)
    assert stem_mm == pytest.approx(10 * mm_px, rel=1e-3) and peak_mm == pytest.approx(0.0)
    assert inside
    Cand.grasp = (70.0, 50.0, 0.0, 30.0)  # at the stem base, where the grasp is not clear
    stem_mm, peak_mm, inside = bench.point_figures(Cand, label)
    assert stem_mm == pytest.approx(0.0, abs=1e-6) and not inside
    assert peak_mm == pytest.approx(10 * mm_px, rel=1e-3)
    label["quality"] = np.zeros((128, 128))  # no clear placement (or no map): no figures
    assert bench.point_figures(Cand, label) is None


def test_the_quality_peak_row_puts_the_labels_grasp_at_the_peak(bench):
    label, _, _ = _label(0.0, 0.0, 0.0)
    q = np.zeros((128, 128))
    q[50:52, 80:82] = 0.6  # a 2 px block: its centre (80.5, 50.5)
    label["quality"] = q

    class Cand:
        grasp = (10.0, 10.0, 1.0, 12.0)

    u, v, phi, w = bench.substituted(Cand, label, "quality peak", 40.0)
    assert (u, v) == (80.5, 50.5) and (phi, w) == tuple(label["grasp"][2:])
    del label["quality"]  # no map: the label's own grasp
    assert bench.substituted(Cand, label, "quality peak", 40.0) == tuple(label["grasp"])


def test_mirror_clear_reflects_the_grasp_point_through_the_stem(bench):
    label, _, frame = _label(0.0, 0.0, 0.0)  # the stem under the grasp point (70, 50)
    stem = frame.to_crop(1e-3 * label["stem_xy_mm"]).ravel()
    label["grasp"] = np.array([stem[0] + 8.0, stem[1] - 3.0, 0.0, 30.0])  # shifted (8, -3) px
    q = np.zeros((128, 128))
    mu, mv = int(round(stem[0] - 8.0)), int(round(stem[1] + 3.0))
    label["quality"] = q
    assert bench.mirror_clear(label) is False
    q[mv, mu] = 0.4  # the mirrored placement clear: a tie
    assert bench.mirror_clear(label) is True
    label["grasp"] = np.array([stem[0] + 200.0, stem[1], 0.0, 30.0])  # mirror outside the crop
    assert bench.mirror_clear(label) is None
    assert bench.mirror_clear({k: v for k, v in label.items() if k != "quality"}) is None


def test_first_clear_takes_the_first_accepted_candidate_in_the_network_order(bench):
    from transplanter.perception.detector import Candidate, Detection

    def det(us, empty=False):
        return Detection(tuple(Candidate(u=u, v=0.0, phi=0.0, w=10.0, score=1.0) for u in us),
                         0.1, empty)

    seedlings = [(det([1.0, 2.0, 3.0]), {}, "a"), (det([1.0, 5.0]), {}, "b"),
                 (det([2.0], empty=True), {}, "c"), (det([]), {}, "d")]
    seen = []

    def clear(sample, label, grasp):  # accepts even u; records what it was asked
        seen.append((sample, grasp[0]))
        return grasp[0] % 2 == 0

    picks = bench.first_clear(seedlings, clear)
    assert [None if p is None else p.u for p in picks] == [2.0, None, None, None]
    # Stops at the first accepted candidate; never asks about a cell called empty.
    assert seen == [("a", 1.0), ("a", 2.0), ("b", 1.0), ("b", 5.0)]


def test_centre_pull_is_the_error_toward_the_cells_centre(bench):
    """centre_pull_mm: the best point's error along the line from the label's grasp point
    (70, 50) to the crop's centre (63.5, 63.5): + toward it, - away, 0 across; the stem
    under the grasp point stands that line's length from the centre (centre_offset_mm)."""
    from transplanter.perception.data import centre_offset_mm

    label, _, frame = _label(0.0, 0.0, 0.0)
    mm_px = 1e3 * frame.metres_per_pixel()
    line = np.array([63.5 - 70.0, 63.5 - 50.0])
    unit = line / np.hypot(*line)
    across = np.array([-unit[1], unit[0]])

    class Cand:
        grasp = (70.0, 50.0, 0.0, 30.0)

    for step, expected in ((5.0 * unit, 5.0), (-3.0 * unit, -3.0), (4.0 * across, 0.0),
                           (2.0 * unit + 7.0 * across, 2.0)):
        Cand.grasp = (70.0 + step[0], 50.0 + step[1], 0.0, 30.0)
        assert bench.centre_pull_mm(Cand, label) == pytest.approx(expected * mm_px, abs=1e-6)
    assert centre_offset_mm(label) == pytest.approx(np.hypot(*line) * mm_px, rel=1e-6)
    centred = dict(label, grasp=np.array([63.5, 63.5, 0.0, 30.0]))
    assert bench.centre_pull_mm(Cand, centred) == 0.0
    assert math.isnan(centre_offset_mm({"grasp": label["grasp"]}))


def test_stem_leans_are_the_crowns_distance_from_the_base(bench, tmp_path):
    """Each sample's lean from its tray grown again; a folder that cannot be grown: None."""
    import json
    from types import SimpleNamespace

    from sim.world import WorldConfig, grow_tray

    config = WorldConfig(tray_type=32)
    (tmp_path / "trays").mkdir()
    (tmp_path / "dataset.json").write_text(json.dumps({"world": config.to_dict()}))
    (tmp_path / "trays" / "t0000.json").write_text(json.dumps({"seed": 11}))
    world = grow_tray(config, 11)
    cells = [(r, c) for r in range(world.tray.rows) for c in range(world.tray.cols)
             if world.seedling(r, c) is not None][:6]
    samples = [SimpleNamespace(tray=0, row=r, col=c) for r, c in cells]
    leans = bench.stem_leans_mm(bench.grown_seedlings(tmp_path, samples))
    for (r, c), lean in zip(cells, leans, strict=True):
        s = world.seedling(r, c)
        height = s.crown[2] - s.stem_base[2]
        assert 0.0 <= lean <= 1e3 * height * math.tan(config.resolved().stem_tilt_max) + 1e-9
        assert lean == pytest.approx(1e3 * math.dist(s.crown[:2], s.stem_base[:2]))
    assert len(set(np.round(leans, 6))) == len(cells)  # one per seedling, not one for all
    assert bench.grown_seedlings(tmp_path / "nowhere", samples) is None


def test_moved_onto_keeps_the_angle_and_opening(bench):
    label, _, frame = _label(30.0, 2.0, -1.0)
    x, y, phi, w = frame.grasp_to_tray(*label["grasp"])
    same = bench.moved_onto(label["grasp"], label, (x, y))
    assert np.allclose(same, label["grasp"], atol=1e-6)
    moved = bench.moved_onto(label["grasp"], label, (x + 0.001, y))
    assert moved[2:] == pytest.approx(label["grasp"][2:], abs=1e-6)
    assert np.hypot(*(np.asarray(moved[:2]) - label["grasp"][:2])) > 0.0
    assert frame.grasp_to_tray(*moved)[0] == pytest.approx(x + 0.001, abs=1e-9)
