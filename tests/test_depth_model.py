"""The depth world model: obstacles from a depth image, verified like the truth, never accepting a
grasp the truth rejects."""

import math

import numpy as np
import pytest

from planning.depth_model import DepthModelConfig, depth_world_model
from planning.frames import CameraModel
from planning.grasp import TrayGrasp
from planning.verifier import GraspVerifier
from planning.world_model import CellGeometry, WorldModel

PITCH, OPENING, BOTTOM, DEPTH, SUBSTRATE_Z = 0.034, 0.030, 0.016, 0.045, -0.005
LEAF_Z = 0.045


def _centre(r, c):
    return np.array([(c - 1) * PITCH, (r - 1) * PITCH, 0.0])


def _tray():
    cells = tuple(
        CellGeometry(row=r, col=c, centre=_centre(r, c), opening=np.array([OPENING] * 2),
                     bottom=np.array([BOTTOM] * 2), depth=DEPTH, substrate_z=SUBSTRATE_Z)
        for r in range(3) for c in range(3))
    return WorldModel(tray_type=9, rows=3, cols=3, pitch=np.array([PITCH, PITCH]), cells=cells)


def _leaf_rect():
    """The one 'leaf' of the scene: a 6 x 36 mm plate along y over cell (1, 1), at LEAF_Z."""
    return np.array([-0.003, -0.018]), np.array([0.003, 0.018])


def _render(camera: CameraModel) -> np.ndarray:
    """Depth (along the optical axis) of a scene of horizontal rectangles: each cell's substrate
    inside its opening, the rim plane z = 0 elsewhere on the tray, the leaf plate on top."""
    v, u = np.mgrid[0:camera.height, 0:camera.width].astype(float)
    ray_C = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy,
                      np.ones_like(u)], axis=-1)
    ray_T = ray_C @ camera.R_TC.T

    def hit(z):  # tray point where each ray meets the plane z, and the depth there
        s = (z - camera.p_TC[2]) / ray_T[..., 2]
        return camera.p_TC[:2] + s[..., None] * ray_T[..., :2], s  # depth = s (ray_C z = 1)

    depth = np.full(u.shape, np.inf)
    xy, s = hit(0.0)
    on_tray = np.all(np.abs(xy) <= 1.5 * PITCH, axis=-1)
    depth[on_tray] = s[on_tray]
    xy, s = hit(SUBSTRATE_Z)
    for r in range(3):
        for c in range(3):
            inside = np.all(np.abs(xy - _centre(r, c)[:2]) <= 0.5 * OPENING - 0.001, axis=-1)
            depth[inside] = s[inside]
    lo, hi = _leaf_rect()
    xy, s = hit(LEAF_Z)
    plate = np.all((xy >= lo) & (xy <= hi), axis=-1)
    depth[plate] = np.minimum(depth[plate], s[plate])
    return depth.astype(np.float32)


@pytest.fixture(scope="module")
def synthetic():
    camera = CameraModel.looking_down(480, 480, math.radians(20.0), 0.5)
    tray = _tray()
    return camera, tray, depth_world_model(_render(camera), camera, tray,
                                           DepthModelConfig(block=1))


def test_substrate_is_measured_and_is_no_obstacle(synthetic):
    _, _, world = synthetic
    assert all(c.substrate_z == pytest.approx(SUBSTRATE_Z, abs=1e-6) for c in world.cells)
    # Only the leaf is an obstacle: no tile of a cell far from it, and the canopy top is the
    # leaf's height around it.
    names = {p.name for p in world.parts if p.kind == "leaf"}
    assert "depth/r1c1" in names and not any("unseen" in n for n in names)
    assert world.cell(1, 1).canopy_top_z == pytest.approx(LEAF_Z, abs=1e-4)
    assert world.cell(0, 0).canopy_top_z is not None  # a neighbour of the leaf's tile
    leaf = [p for p in world.parts if p.name == "depth/r1c1"][0]
    assert leaf.vertices[:, 2].max() == pytest.approx(LEAF_Z, abs=1e-4)


def test_grasps_on_the_depth_model(synthetic):
    _, _, world = synthetic
    ver = GraspVerifier(world)
    # Across the leaf (blades along x, 4 mm from the plate's edges): accepted.
    ok = ver.verify(TrayGrasp(0.0, 0.0, 0.0, 0.014), (1, 1))
    assert ok.ok, ok.reasons
    assert 0.002 < ok.clearance["leaf"] < 0.0037  # inflated by about a pixel, never larger
    # Along the leaf: the fingers come down through it.
    bad = ver.verify(TrayGrasp(0.0, 0.0, math.pi / 2, 0.014), (1, 1))
    assert not bad.ok
    assert any(r.startswith("approach: left finger hits leaf depth/r1c1") for r in bad.reasons)
    # An empty cell: nothing to hit.
    assert ver.verify(TrayGrasp(*_centre(0, 2)[:2], 0.0, 0.014), (0, 2)).ok


def test_cells_out_of_view_are_never_verified():
    camera = CameraModel.looking_down(480, 480, math.radians(20.0), 0.5)
    narrow = CameraModel(camera.width, camera.height, camera.fx * 1.6, camera.fy * 1.6,
                         camera.cx, camera.cy, camera.R_TC, camera.p_TC)
    world = depth_world_model(_render(narrow), narrow, _tray(), DepthModelConfig(block=1))
    unseen = {p.cell for p in world.parts if p.name.startswith("depth/unseen/")}
    assert (0, 0) in unseen and (1, 1) not in unseen
    v = GraspVerifier(world).verify(TrayGrasp(*_centre(0, 0)[:2], 0.0, 0.014), (0, 0))
    assert not v.ok and any("depth/unseen/r0c0" in r for r in v.reasons)


def test_bad_input():
    camera = CameraModel.looking_down(48, 48, math.radians(20.0), 0.5)
    with pytest.raises(ValueError, match="does not match the camera"):
        depth_world_model(np.zeros((10, 10), np.float32), camera, _tray())
    with pytest.raises(ValueError, match="block"):
        DepthModelConfig(block=0)


def test_depth_never_accepts_what_truth_rejects_on_a_grown_tray():
    from sim.labels import oracle_candidates
    from sim.renderer import TrayRenderer
    from sim.world import grow_tray

    tray = grow_tray(seed=3)
    truth = tray.world_model()
    image = TrayRenderer(tray).render(depth=True, label=False)
    depth = depth_world_model(image.depth, image.camera, truth)
    for got, want in zip(depth.cells, truth.cells, strict=True):
        assert got.substrate_z == pytest.approx(want.substrate_z, abs=5e-4)
    vt, vd = GraspVerifier(truth), GraspVerifier(depth)
    rng = np.random.default_rng(0)
    counts = {"truth_ok": 0, "truth_reject": 0}
    for cell in truth.cells:
        if cell.empty:
            continue
        rc = (cell.row, cell.col)
        grasps = oracle_candidates(tray, *rc)[:1]
        for _ in range(2):
            x, y = cell.stem_base[:2] + rng.normal(0.0, 0.002, 2)
            grasps.append((x, y, rng.uniform(0.0, math.pi), rng.uniform(0.004, 0.02)))
        for g in grasps:
            t, d = vt.verify(g, rc), vd.verify(g, rc)
            counts["truth_ok" if t.ok else "truth_reject"] += 1
            assert t.ok or not d.ok, (rc, g, t.reasons)
    assert counts["truth_reject"] > 30 and counts["truth_ok"] > 30


# -- the gantry-head camera ---------------------------------------------------------------------

def test_head_camera_model_agrees_with_the_render_to_a_pixel():
    """Over the web between two cells of an empty tray the rim (z = 0) reads the camera height;
    where it starts and ends along the centre row and column is where the head camera model
    projects the web's edges, within a pixel."""
    from sim.camera import HeadCameraConfig, head_camera_model
    from sim.renderer import TrayRenderer
    from sim.world import WorldConfig, grow_tray

    tray = grow_tray(WorldConfig(tray_type=128, empty_fraction=1.0), 0)
    world = tray.world_model()
    renderer = TrayRenderer(tray)
    cfg = HeadCameraConfig()
    a = world.cell(3, 5)
    for axis in (0, 1):
        edge0 = a.centre[axis] + 0.5 * a.opening[axis]
        web = world.pitch[axis] - a.opening[axis]
        centre = np.array([a.centre[0], a.centre[1]], dtype=float)
        centre[axis] = edge0 + 0.5 * web
        camera = head_camera_model(cfg, *centre)
        depth = renderer.render_depth(camera, cfg)
        rim = np.abs(depth - cfg.height_above_tray) < 1e-5
        line = rim[camera.height // 2] if axis == 0 else rim[:, camera.width // 2]
        on = np.flatnonzero(line)
        ends = []
        for x in (edge0, edge0 + web):
            p = np.array([centre[0], centre[1], 0.0])
            p[axis] = x
            ends.append(camera.project(p)[0 if axis == 0 else 1])
        lo, hi = sorted(ends)
        assert len(on) > 10
        assert abs(on.min() - lo) < 1.0 and abs(on.max() - hi) < 1.0, (axis, on.min(), on.max(),
                                                                        lo, hi)


def test_head_views_that_miss_a_finger_never_verify_it(synthetic):
    """Captures whose view does not hold a finger's landing zone put a solid box there."""
    from planning.head_depth import grasp_depth_model

    camera, tray, _ = synthetic
    grasp = (float(_centre(0, 2)[0]), float(_centre(0, 2)[1]), 0.0, 0.014)
    # Both images from the tray camera over the tray centre: the finger is not on its axis, but
    # in view, so the model is valid (shadows may reach it); then a camera looking elsewhere.
    depth = _render(camera)
    ok = grasp_depth_model(grasp, (0, 2), [(depth, camera)] * 2, tray)
    assert not any("unseen" in p.name for p in ok.parts)
    assert GraspVerifier(ok).verify(grasp, (0, 2)).ok
    away = CameraModel(camera.width, camera.height, camera.fx * 8, camera.fy * 8, camera.cx,
                       camera.cy, camera.R_TC, camera.p_TC)
    world = grasp_depth_model(grasp, (0, 2), [(_render(away), away)] * 2, tray)
    v = GraspVerifier(world).verify(grasp, (0, 2))
    assert not v.ok and any("depth/head/unseen/r0c2/left" in r for r in v.reasons)
    with pytest.raises(ValueError, match="2 captures"):
        grasp_depth_model(grasp, (0, 2), [(depth, camera)], tray)


def test_head_depth_never_accepts_what_truth_rejects_on_a_grown_tray():
    """Head captures rendered over each finger of the oracle candidates and of random grasps
    around the stems of a grown 128-cell tray: no false accept, few false rejects, and nearly
    every cell keeps a verified candidate (the planner's 5)."""
    from functools import partial

    from planning.head_depth import HeadDepthVerifier
    from sim.camera import HeadCameraConfig, head_camera_model
    from sim.labels import oracle_candidates
    from sim.renderer import TrayRenderer
    from sim.world import grow_tray

    tray = grow_tray(seed=3)
    truth = tray.world_model()
    renderer = TrayRenderer(tray)
    cfg = HeadCameraConfig()
    head = HeadDepthVerifier(truth, partial(renderer.render_depth, config=cfg),
                             partial(head_camera_model, cfg))
    vt = GraspVerifier(truth)
    rng = np.random.default_rng(1)
    counts = {"truth_ok": 0, "truth_reject": 0, "false_reject": 0, "cells": 0, "cells_ok": 0}
    for cell in [c for c in truth.cells if not c.empty][:24]:
        rc = (cell.row, cell.col)
        oracle = oracle_candidates(tray, *rc)[:5]
        grasps = list(oracle)
        for _ in range(3):
            x, y = cell.stem_base[:2] + rng.normal(0.0, 0.002, 2)
            grasps.append((x, y, rng.uniform(0.0, math.pi), rng.uniform(0.004, 0.02)))
        cell_ok = False
        for i, g in enumerate(grasps):
            t, d = vt.verify(g, rc), head.verify(g, rc)
            assert t.ok or not d.ok, (rc, g, t.reasons)
            counts["truth_ok" if t.ok else "truth_reject"] += 1
            counts["false_reject"] += t.ok and not d.ok
            cell_ok |= i < len(oracle) and d.ok
        counts["cells"] += 1
        counts["cells_ok"] += cell_ok
    assert counts["truth_reject"] > 10 and counts["truth_ok"] > 100
    # Bounds with room above what these cells give (docs/results.md, "Counts the tests check").
    assert counts["false_reject"] / counts["truth_ok"] < 0.2, counts
    assert counts["cells_ok"] >= counts["cells"] - 4, counts
    assert head.captures == 2 * (counts["truth_ok"] + counts["truth_reject"])


def test_survey_maps_the_surfaces_seen_without_growing_them(synthetic):
    """The tray camera's survey (the refiner's map with head captures): the leaf plate's top as
    seen, flat squares at its height within a grid block of its edges, in the cells under it and
    nowhere else; the soil is no obstacle and is measured."""
    from planning.depth_model import SURVEY_DEPTH_CONFIG, survey_model

    camera, tray, _ = synthetic
    survey = survey_model(_render(camera), camera, tray)
    parts = [p for p in survey.parts if p.kind == "leaf"]
    assert all(p.name == f"survey/r{p.cell[0]}c{p.cell[1]}" for p in parts)
    tris = {p.cell: p.vertices[p.faces] for p in parts}
    # Above the rim: the plate (36 mm along y over column 1: rows 0-2 at a 34 mm pitch). The
    # synthetic scene's 1 mm rim ring inside each opening stands at z = 0.
    plate = {rc: t[t[:, :, 2].min(axis=1) > 0.5 * LEAF_Z] for rc, t in tris.items()}
    plate = {rc: t for rc, t in plate.items() if len(t)}
    assert set(plate) == {(0, 1), (1, 1), (2, 1)}
    for t in tris.values():
        assert np.all(np.isclose(t[..., 2], LEAF_Z, atol=1e-4) | np.isclose(t[..., 2], 0.0,
                                                                          atol=1e-4))
    xy = np.concatenate(list(plate.values()))[:, :, :2]
    block = SURVEY_DEPTH_CONFIG.block * (camera.p_TC[2] - LEAF_Z) / camera.fx
    lo, hi = _leaf_rect()
    corners_lo, corners_hi = xy.reshape(-1, 2).min(axis=0), xy.reshape(-1, 2).max(axis=0)
    assert np.all(corners_lo > lo - 1.01 * block) and np.all(corners_hi < hi + 1.01 * block)
    assert np.all(corners_lo < lo + block) and np.all(corners_hi > hi - block)
    # The squares tile the plate: their area is the plate's, to a grid block around its edge.
    e1, e2 = xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    rim = 2.0 * float(np.sum(hi - lo)) * block
    assert abs(area - float(np.prod(hi - lo))) < rim
    assert all(c.substrate_z == pytest.approx(SUBSTRATE_Z, abs=1e-6) for c in survey.cells)


def test_head_verifier_rejects_blades_outside_the_cell_before_any_capture(synthetic):
    """With the highest soil level known, a grasp whose blades leave the cell's section is
    rejected without a capture, and the pre-check rejects only what the full check rejects."""
    from planning.head_depth import HeadDepthVerifier

    camera, tray, _ = synthetic
    taken = []

    def capture(cam):
        taken.append(cam)
        return _render(cam)

    def camera_at(x, y):
        return CameraModel(camera.width, camera.height, camera.fx, camera.fy, camera.cx,
                           camera.cy, camera.R_TC, np.array([x, y, camera.p_TC[2]]))

    head = HeadDepthVerifier(tray, capture, camera_at, highest_soil=SUBSTRATE_Z)
    full = HeadDepthVerifier(tray, capture, camera_at)
    c = _centre(0, 2)
    outside = (c[0] + 0.012, c[1], 0.0, 0.010)  # the right blade reaches 19 mm off centre
    v = head.verify(outside, (0, 2))
    assert not v.ok and not v.checks["landing"] and not taken and head.rejected_unseen == 1
    assert head.verify((c[0], c[1], 0.0, 0.014), (0, 2)).ok and len(taken) == 2
    rng = np.random.default_rng(0)
    rejected = 0
    for _ in range(16):
        g = (c[0] + rng.uniform(-0.005, 0.005), c[1] + rng.uniform(-0.005, 0.005),
             rng.uniform(0.0, math.pi), rng.uniform(0.004, 0.016))
        before = head.rejected_unseen
        ok = head.verify(g, (0, 2)).ok
        if head.rejected_unseen > before:
            rejected += 1
            assert not ok and not full.verify(g, (0, 2)).ok, g
        else:
            assert ok == full.verify(g, (0, 2)).ok, g
    assert 3 <= rejected <= 13, rejected  # both paths are taken (8 of the 16 pre-rejected)


def _flat_part(cell, lo, hi, z):
    """A survey 'leaf' part: the horizontal rectangle lo..hi (tray xy, m) at height z."""
    from planning.world_model import MeshPart

    v = np.array([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z]])
    return MeshPart("leaf", f"survey/r{cell[0]}c{cell[1]}", cell, v,
                    np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32))


def test_stem_surface_sees_a_low_surface_inside_the_cell_and_not_a_high_one():
    """planning.empty_cells.stem_surface on a hand-made survey: a 2 mm square 8 mm above the soil,
    3 mm inside a wall of cell (1, 1), is a stem for a 12 mm stem height, not for 6 mm; a
    neighbour's leaf 30 mm above the soil of (0, 1) is none, nor a low square over the wall of
    (1, 0) (beyond the opening); overrules_empty takes either check."""
    from dataclasses import replace

    from planning.empty_cells import cell_surfaces, overrules_empty, stem_surface
    from transplanter.scenario import PerceptionConfig

    tray = _tray()
    edge = 0.5 * OPENING  # the wall's inner face at the rim, from a cell's centre
    c11, c01, c10 = (_centre(*rc)[:2] for rc in ((1, 1), (0, 1), (1, 0)))
    x = c11[0] + edge - 0.003
    parts = (_flat_part((1, 1), (x - 0.002, c11[1] - 0.001), (x, c11[1] + 0.001),
                        SUBSTRATE_Z + 0.008),
             _flat_part((0, 1), (c01[0] + edge - 0.006, c01[1]), (c01[0] + edge - 0.004,
                                                                  c01[1] + 0.002),
                        SUBSTRATE_Z + 0.030),
             _flat_part((1, 0), (c10[0] + edge - 0.0003, c10[1]), (c10[0] + edge + 0.001,
                                                                   c10[1] + 0.002),
                        SUBSTRATE_Z + 0.004))
    survey = replace(tray, parts=parts)
    assert stem_surface(survey, (1, 1), 0.012)
    assert not stem_surface(survey, (1, 1), 0.006) and not stem_surface(survey, (1, 1), 0.0)
    assert not stem_surface(survey, (0, 1), 0.012) and stem_surface(survey, (0, 1), 0.031)
    assert not stem_surface(survey, (1, 0), 0.012)
    assert not stem_surface(survey, (2, 2), 0.012)  # nothing seen there
    assert len(cell_surfaces(survey, (1, 1))) == 2 and len(cell_surfaces(survey, (1, 0))) == 0
    p = PerceptionConfig()
    assert overrules_empty(survey, (1, 1), p) and not overrules_empty(survey, (0, 1), p)
    assert not overrules_empty(survey, (1, 1), replace(p, stem_height=0.0))
    assert not overrules_empty(None, (1, 1), p)


def test_central_surface_sees_what_stands_over_a_cells_centre(synthetic):
    """planning.empty_cells.central_surface on the synthetic survey: the leaf plate stands over the
    centre of cell (1, 1); it reaches 16 mm from the centre of (0, 1), and (1, 0) holds only the
    scene's rim ring, 14 mm out."""
    from planning.depth_model import survey_model
    from planning.empty_cells import central_surface

    camera, tray, _ = synthetic
    survey = survey_model(_render(camera), camera, tray)
    assert central_surface(survey, (1, 1), 0.3)
    assert not central_surface(survey, (0, 1), 0.3) and not central_surface(survey, (1, 0), 0.3)
    assert central_surface(survey, (0, 1), 0.5)  # 15 mm: the rim ring is within it
    assert not central_surface(survey, (1, 1), 0.0)
