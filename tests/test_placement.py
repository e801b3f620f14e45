"""Finger placement (planning.placement): the raster of small obstacle triangles, non-square
cell sections, and grasp refinement on a world model, checked against the verifier."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.grasp import angle_distance
from planning.placement import (
    GraspRefiner,
    RefineConfig,
    raster,
    wall_clearance,
)
from planning.verifier import GraspVerifier, VerifierConfig
from planning.world_model import MeshPart
from sim.labels import grasp_clear, oracle_grasp
from sim.world import WorldConfig, grow_tray


def _inside(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(k,) bool: which xy points lie in the triangle (3, 2) (either orientation)."""
    def cross(a, b, p):
        return (b[0] - a[0]) * (p[:, 1] - a[1]) - (b[1] - a[1]) * (p[:, 0] - a[0])

    d = np.stack([cross(tri[i], tri[(i + 1) % 3], points) for i in range(3)])
    return (d >= -1e-15).all(axis=0) | (d <= 1e-15).all(axis=0)


def test_raster_covers_every_small_triangle_and_keeps_large_ones():
    rng = np.random.default_rng(0)
    cell = 0.0002
    # A height field's triangles: two per 0.05 mm grid quad over 2 x 2 mm, jittered.
    g = np.arange(40) * 5e-5
    p0 = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 1, 2)
    quad = np.array([[0, 0], [5e-5, 0], [5e-5, 5e-5], [0, 5e-5]])
    small = np.concatenate([p0 + quad[[0, 1, 2]], p0 + quad[[0, 2, 3]]])
    small = small + rng.uniform(-1e-5, 1e-5, small.shape)  # extent < cell
    large = np.array([[[0.0, 0.0], [0.004, 0.0], [0.0, 0.004]]])
    out = raster(np.concatenate([small, large]), cell)
    assert len(out) < len(small) / 10  # a dense field's squares are far fewer than its triangles
    assert any(np.allclose(t, large[0]) for t in out)
    # Points sampled in each small triangle lie in some output triangle.
    w = rng.dirichlet(np.ones(3), size=(len(small), 5))
    pts = np.einsum("nkj,njd->nkd", w, small).reshape(-1, 2)
    covered = np.zeros(len(pts), bool)
    for t in out:
        covered |= _inside(pts, t)
    assert covered.all()
    # No square lies farther than one grid cell from the triangles it stands for.
    squares = out[~np.array([np.allclose(t, large[0]) for t in out])]
    lo, hi = squares.min(axis=1), squares.max(axis=1)
    assert (lo > small.min(axis=(0, 1)) - cell - 1e-12).all()
    assert (hi < small.max(axis=(0, 1)) + cell + 1e-12).all()
    assert raster(small, 0.0) is small


def test_wall_clearance_of_a_non_square_section():
    """A blade at the centre, closing along x: limited by the short side along y."""
    centre = np.zeros(2)
    u0, u1 = np.array([0.002]), np.array([0.003])
    square = wall_clearance(np.zeros((1, 2)), centre, 0.0, u0, u1, 0.0015, 0.010)
    assert square[0, 0] == pytest.approx(0.010 - 0.003)
    rect = wall_clearance(np.zeros((1, 2)), centre, 0.0, u0, u1, 0.0015, np.array([0.010, 0.002]))
    assert rect[0, 0] == pytest.approx(0.002 - 0.0015)
    both = wall_clearance(np.zeros((1, 2)), centre, 0.0, u0, u1, 0.0015, np.array([0.01, 0.01]))
    assert both[0, 0] == square[0, 0]


@pytest.fixture(scope="module")
def tray():
    world = grow_tray(WorldConfig(tray_type=128), 0)
    return world, world.world_model()


def _perturbed(world, rng):
    """(cell, grasp) pairs: each non-empty cell's oracle grasp moved 1.5-3 mm along its closing
    direction, turned 8 degrees and opened 40% wider or narrower, the errors a detector makes."""
    out = []
    for r in range(world.tray.rows):
        for c in range(world.tray.cols):
            g = oracle_grasp(world, r, c)
            if g is None:
                continue
            x, y, phi, w = g
            d = rng.choice([-1.0, 1.0]) * rng.uniform(0.0015, 0.003)
            out.append(((r, c), (x + d * math.cos(phi), y + d * math.sin(phi),
                                 phi + math.radians(8.0), w * rng.choice([0.6, 1.4]))))
    return out


def test_refinement_finds_verified_grasps_near_a_rejected_candidate(tray):
    world, truth = tray
    config = VerifierConfig()
    verifier = GraspVerifier(truth, config=config)
    refine = RefineConfig()
    refiner = GraspRefiner.for_verifier(truth, config, refine)
    rejected = saved = 0
    for rc, g in _perturbed(world, np.random.default_rng(1)):
        if verifier.verify(g, rc).ok:
            continue
        rejected += 1
        found = refiner.refine(g, rc)
        assert len(found) <= refine.count
        for f in found:
            # Near the candidate, distinct from it, and clear by the oracle's own exact test.
            # In the refined grasp's frame: its centre along, its shift across the closing line.
            dx, dy = f.x - g[0], f.y - g[1]
            along = dx * math.cos(f.phi) + dy * math.sin(f.phi)
            across = -dx * math.sin(f.phi) + dy * math.cos(f.phi)
            assert abs(along) <= refine.reach + 1e-9 and abs(across) <= refine.max_shift + 1e-9
            assert math.degrees(angle_distance(f.phi, g[2])) <= 30.0 + 1e-6
            assert abs(f.x - g[0]) + abs(f.y - g[1]) + abs(f.w - g[3]) > 1e-6
            assert grasp_clear(world, *rc, tuple(f))
        saved += bool(found) and verifier.verify(found[0], rc).ok
    assert rejected >= 40
    assert saved >= 0.8 * rejected


def test_refinement_excludes_what_was_tried_and_gives_up_when_blocked(tray):
    world, truth = tray
    config = VerifierConfig()
    refiner = GraspRefiner.for_verifier(truth, config)
    rc, g = _perturbed(world, np.random.default_rng(2))[0]
    first = refiner.refine(g, rc)
    assert first
    again = refiner.refine(g, rc, exclude=first[:1])
    assert all(abs(a.x - first[0].x) + abs(a.y - first[0].y) + abs(a.w - first[0].w) > 1e-4
               or abs(a.phi - first[0].phi) > 1e-3 for a in again)
    # A model that has seen a slab over the whole cell has no placement left.
    cell = truth.cell(*rc)
    x0, y0 = cell.centre[:2] - 0.02
    x1, y1 = cell.centre[:2] + 0.02
    corners = np.array([[x0, y0, 0.01], [x1, y0, 0.01], [x1, y1, 0.01], [x0, y1, 0.01]])
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    slab = MeshPart("leaf", "slab", rc, corners, faces)
    refiner.see(type(truth)(truth.tray_type, truth.rows, truth.cols, truth.pitch, truth.cells,
                            (slab,)))
    assert refiner.refine(g, rc) == []


def test_clear_agrees_with_the_verifiers_finger_checks(tray):
    """GraspRefiner.clear (the survey's screen of candidates with head captures) on the truth:
    a grasp it calls clear passes the verifier's approach and closing checks, and it calls
    nearly every grasp that passes them clear (the raster makes it a little stricter)."""
    world, truth = tray
    config = VerifierConfig()
    verifier = GraspVerifier(truth, config=config)
    refiner = GraspRefiner.for_verifier(truth, config)
    pairs = _perturbed(world, np.random.default_rng(3))
    grasps = pairs + [(rc, oracle_grasp(world, *rc)) for rc, _ in pairs]
    passed = clear = agree = 0
    for rc, g in grasps:
        v = verifier.verify(g, rc)
        fingers = v.checks["approach"] and v.checks["closing"]
        c = refiner.clear(g)
        assert fingers or not c, (rc, g, v.reasons)
        passed += fingers
        clear += c
        agree += c == fingers
    # A few may disagree: a blade just over the verifier's clearance from a leaf (the counts
    # are in docs/results.md, "Counts the tests check").
    assert passed > 100 and len(grasps) - passed > 50
    assert agree >= 0.97 * len(grasps)


def test_grid_runs_are_the_exact_union_of_their_squares():
    """grid_runs (the raster's and the survey's rectangles): each run of squares along x in a
    row (and a group) is one rectangle, whose area is its squares' and which hold every point
    of them; repeated squares merge; heights are the run's highest; groups never merge."""
    from planning.placement import grid_runs

    rng = np.random.default_rng(0)
    cell = 0.0002
    keys = rng.integers(0, 12, size=(150, 2))
    heights = rng.uniform(0.0, 0.05, len(keys))
    groups = rng.integers(0, 2, len(keys))
    tri, top, group = grid_runs(keys, cell, heights, groups)
    unique = {(int(g), int(x), int(y)) for g, (x, y) in zip(groups, keys, strict=True)}
    area = 0.5 * np.abs((tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
                        - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0]))
    assert area.sum() == pytest.approx(len(unique) * cell**2)  # no overlap, nothing missing
    assert len(tri) // 2 < len(unique)  # runs merge squares
    for (g, x, y) in unique:  # the square's centre is in a rectangle of its group
        centre = (np.array([[x, y]]) + 0.5) * cell
        hit = [k for k in range(len(tri)) if group[k] == g and _inside(centre, tri[k])[0]]
        assert hit
        same = [h for h, gg, kk in zip(heights, groups, keys, strict=True)
                if gg == g and kk[1] == y]
        assert max(top[k] for k in hit) <= max(same) + 1e-12
    lone = np.array([[0, 0], [1, 0], [3, 0], [3, 0]])
    tri, top, group = grid_runs(lone, cell, np.array([1.0, 2.0, 3.0, 4.0]))
    assert len(tri) == 4 and group is None  # [0, 1] and [3] (twice) are two runs
    assert top.tolist() == [2.0, 4.0, 2.0, 4.0]
    assert tri[:, :, 0].max() == pytest.approx(4 * cell)


def test_a_wider_refiner_searches_farther_across_on_the_same_triangles(tray):
    """GraspRefiner.with_config (the planner's last-resort retry): the same triangles, the new
    bounds: its grasps stay within the wider shift and are clear by the oracle's exact test, and
    it saves every rejected grasp the narrow one saves and more."""
    world, truth = tray
    config = VerifierConfig()
    verifier = GraspVerifier(truth, config=config)
    narrow = GraspRefiner.for_verifier(truth, config, RefineConfig(max_shift=0.002))
    wide = narrow.with_config(RefineConfig(max_shift=0.005))
    assert wide.triangles is narrow.triangles and narrow.config.max_shift == 0.002
    saved = {"narrow": 0, "wide": 0}
    rng = np.random.default_rng(4)
    for rc, (x, y, phi, w) in _perturbed(world, rng):
        # Also moved 2.5-4 mm across the closing direction: beyond the narrow search.
        d = rng.choice([-1.0, 1.0]) * rng.uniform(0.0025, 0.004)
        g = (x - d * math.sin(phi), y + d * math.cos(phi), phi, w)
        if verifier.verify(g, rc).ok:
            continue
        for name, refiner in (("narrow", narrow), ("wide", wide)):
            found = refiner.refine(g, rc)
            for f in found:
                across = -(f.x - g[0]) * math.sin(f.phi) + (f.y - g[1]) * math.cos(f.phi)
                assert abs(across) <= refiner.config.max_shift + 1e-9
                assert grasp_clear(world, *rc, tuple(f))
            saved[name] += bool(found)
    assert saved["wide"] > saved["narrow"] > 0, saved  # counts: docs/results.md
