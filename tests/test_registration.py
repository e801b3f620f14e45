"""Registration (planning.registration): a known pattern located in a view, a rigid motion
fitted to located points, and the one-line refusals; the dropout fill of depth images."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from planning.depth_model import DepthModelConfig, denoised, depth_noise, fill_dropouts
from planning.registration import (
    RegistrationConfig,
    cross_pattern,
    deck_crossings,
    deck_pattern,
    fit_rigid,
    fit_robust,
    locate,
    register,
)
from sim.world import grow_tray


def _plane_points(pattern, centre, half, step, z_on=0.0, z_off=-0.01):
    """A synthetic view: a grid of points, on the plane where the pattern is, below elsewhere."""
    g = np.arange(-half, half + 1e-12, step)
    x, y = np.meshgrid(centre[0] + g, centre[1] + g)
    z = np.where(pattern(x, y), z_on, z_off)
    return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)


@pytest.mark.parametrize("shift", [(0.0, 0.0), (0.0023, -0.0011), (-0.004, 0.0031)])
def test_locate_finds_a_shifted_cross(shift):
    centre = np.array([0.1, -0.05])
    seen = cross_pattern(centre + shift, (0.004, 0.03))
    points = _plane_points(seen, centre, 0.0065, 0.0001)
    found = locate(points, cross_pattern(centre, (0.004, 0.03)), 0.0, centre, 0.008, 0.00015,
                   0.001)
    assert found is not None and found.score > 0.9
    assert np.allclose(found.shift, shift, atol=1e-4)


def test_locate_ignores_what_hides_the_plane_and_refuses_what_lies_beyond_the_search():
    centre = np.zeros(2)
    seen = cross_pattern((0.002, 0.001), (0.004, 0.03))
    points = _plane_points(seen, centre, 0.0065, 0.0001)
    # A leaf 20 mm above hides a third of the view: no evidence against the cross there.
    hidden = points[:, 0] > 0.0022
    points[hidden, 2] = 0.02
    found = locate(points, cross_pattern(centre, (0.004, 0.03)), 0.0, centre, 0.008, 0.00015,
                   0.001)
    assert found.score > 0.9 and np.allclose(found.shift, (0.002, 0.001), atol=1.5e-4)
    # The cross 12 mm off, looked for within 5 mm: the best match is at the search's edge.
    far = _plane_points(cross_pattern((0.012, 0.0), (0.004, 0.03)), centre, 0.0065, 0.0001)
    beyond = locate(far, cross_pattern(centre, (0.004, 0.03)), 0.0, centre, 0.005, 0.00015,
                    0.001)
    assert beyond is not None and beyond.score == -1.0
    # Nothing on the plane: nothing to register against.
    assert locate(far + [0, 0, 0.05], cross_pattern(centre, (0.004, 0.03)), 0.0, centre, 0.005,
                  0.00015, 0.001) is None


def test_a_tilted_plane_is_found_with_the_plane_search():
    centre = np.zeros(2)
    pattern = cross_pattern(centre, (0.004, 0.03))
    points = _plane_points(pattern, centre, 0.0065, 0.0001, z_on=-0.004, z_off=-0.02)
    assert locate(points, pattern, 0.0, centre, 0.005, 0.00015, 0.001) is None
    found = locate(points, pattern, 0.0, centre, 0.005, 0.00015, 0.001, plane_search=0.006)
    assert found.score > 0.9 and np.allclose(found.shift, 0.0, atol=1e-4)


def test_the_plane_search_ignores_a_plane_seen_on_a_few_points():
    centre = np.zeros(2)
    pattern = cross_pattern(centre, (0.004, 0.03))
    points = _plane_points(pattern, centre, 0.0065, 0.0001, z_on=0.0, z_off=-0.005)
    # Leaves' shadows leave a third of the deck's pixels without a deck reading.
    lost = np.random.default_rng(0).random(len(points)) < 0.35
    points[lost, 2] = -0.005
    # Deep in one cell, 7 mm below the deck, a few points shaped like the cross 2 mm off, the
    # rest of that patch deeper: on that plane the pattern matches them perfectly.
    g = np.arange(-0.001, 0.00101, 0.0001)
    patch = np.array([(0.004 + x, 0.004 + y) for x in g for y in g])
    shifted = cross_pattern((0.002, 0.002), (0.004, 0.03))(patch[:, 0], patch[:, 1])
    patch = np.column_stack([patch, np.where(shifted, -0.007, -0.0095)])
    view = np.vstack([points, patch])
    found = locate(view, pattern, 0.0, centre, 0.005, 0.00015, 0.001, plane_search=0.008)
    assert found.score > 0.8 and np.allclose(found.shift, 0.0, atol=1e-4)
    # Every plane competing on its score alone takes the patch.
    blind = locate(view, pattern, 0.0, centre, 0.005, 0.00015, 0.001, plane_search=0.008,
                   plane_share=0.0)
    assert blind.score > found.score and not np.allclose(blind.shift, 0.0, atol=1e-3)


def test_fit_robust_leaves_out_a_corner_spare_never_a_corner_last():
    rng = np.random.default_rng(1)
    a = rng.uniform(-0.25, 0.25, (8, 2))
    corner = np.repeat(np.arange(4), 2)
    b = a + (0.002, -0.001)
    b[3] += (0.003, 0.002)  # one crossing of corner 1 mislocated by 3.6 mm
    X, residual, kept = fit_robust(a, b, corner, 0.0005)
    assert residual < 1e-9 and kept.sum() == 7 and not kept[3]
    assert np.allclose(X[:2, 3], (0.002, -0.001), atol=1e-9)
    # A scale error (a camera too high) moves every corner: it stays in the residual.
    scaled = 1.01 * a
    _, residual, kept = fit_robust(a, scaled, corner, 0.0005)
    assert residual > 0.0005 and set(corner[kept]) == {0, 1, 2, 3}


def test_fit_rigid_recovers_a_motion_and_reports_disagreement():
    rng = np.random.default_rng(0)
    a = rng.uniform(-0.25, 0.25, (4, 2))
    yaw = math.radians(0.7)
    R = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    b = a @ R.T + (0.003, -0.002)
    X, residual = fit_rigid(a, b)
    assert residual < 1e-9
    assert math.isclose(math.atan2(X[1, 0], X[0, 0]), yaw, abs_tol=1e-9)
    assert np.allclose(X[:2, 3], (0.003, -0.002), atol=1e-9)
    b[2] += (0.002, 0.0)  # one view off by 2 mm
    assert fit_rigid(a, b)[1] > 0.001


def _deck_view(world, X_true, slope=0.0):
    """A view function that sees the deck of `world` moved by X_true (4 x 4, believed frame),
    as points: on the deck at z = slope * y (flat by default), soil 10 mm below elsewhere."""
    on = deck_pattern(world)
    X_inv = np.linalg.inv(X_true)

    def view(xy):
        g = np.arange(-0.0065, 0.0066, 0.0001)
        x, y = np.meshgrid(xy[0] + g, xy[1] + g)
        p = np.stack([x.ravel(), y.ravel()], axis=1)
        q = p @ X_inv[:2, :2].T + X_inv[:2, 3]  # where each point lies on the true tray
        z = np.where(on(q[:, 0], q[:, 1]), 0.0, -0.01) + slope * p[:, 1]
        return np.column_stack([p, z])

    return view


def test_register_finds_a_moved_tray_and_stops_one_beyond_its_limits():
    world = grow_tray(seed=0).world_model()
    crossings = deck_crossings(world)
    assert crossings.shape == (4, 2)
    assert np.all(deck_pattern(world)(crossings[:, 0], crossings[:, 1]))
    cfg = RegistrationConfig()
    yaw = math.radians(0.4)
    X = np.eye(4)
    X[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    X[:2, 3] = (0.003, -0.002)
    kw = dict(search=cfg.head_search, resolution=0.00015, max_offset=cfg.max_offset,
              max_residual=cfg.max_residual, what="test camera")
    reg = register(_deck_view(world, X), world, cfg, **kw)
    assert reg.stopped is None
    assert math.isclose(reg.yaw_deg, 0.4, abs_tol=0.02)
    assert np.allclose(reg.X[:2, 3], (0.003, -0.002), atol=2e-4)
    # 7 mm along x: found (within the 8 mm search), but beyond the 6 mm limit.
    X[:2, :2] = np.eye(2)
    X[:2, 3] = (0.007, 0.0)
    far = register(_deck_view(world, X), world, cfg, **kw)
    assert far.stopped is not None and re.search(r"lies 7\.[01] mm", far.stopped)
    assert far.stopped.endswith("the tray is stopped")
    # A view that sees nothing: stopped, naming the corner.
    blind = register(lambda xy: None, world, cfg, **kw)
    assert blind.stopped is not None and "corner 1 of 4" in blind.stopped


@pytest.mark.parametrize("tilt_deg", [0.5, 2.0])
def test_a_deck_seen_tilted_stops_the_tray_beyond_the_tilt_limit(tilt_deg):
    world = grow_tray(seed=0).world_model()
    cfg = RegistrationConfig()
    view = _deck_view(world, np.eye(4), slope=math.tan(math.radians(tilt_deg)))
    reg = register(view, world, cfg, search=cfg.head_search, resolution=0.00015,
                   max_offset=cfg.max_offset, max_residual=cfg.max_residual, what="test camera",
                   plane_search=cfg.overhead_plane_search, per_corner=2,
                   max_tilt_deg=cfg.overhead_max_tilt_deg)
    # The heights come in steps of the tolerance (1.2 mm over the crossings' 233 mm in y).
    assert math.isclose(reg.tilt_deg, tilt_deg, abs_tol=0.35)
    if tilt_deg < cfg.overhead_max_tilt_deg:
        assert reg.stopped is None
    else:
        assert reg.stopped is not None and "tilted" in reg.stopped


def test_a_hidden_crossing_is_replaced_by_its_corner_spare():
    world = grow_tray(seed=0).world_model()
    X = np.eye(4)
    X[:2, 3] = (0.002, 0.001)
    seen = _deck_view(world, X)
    hidden = deck_crossings(world)[2]  # corner 3's first crossing under a leaf

    def view(xy):
        points = seen(xy)
        if np.allclose(xy, hidden):
            points[:, 2] = 0.02
        return points

    cfg = RegistrationConfig()
    kw = dict(search=cfg.head_search, resolution=0.00015, max_offset=cfg.max_offset,
              max_residual=cfg.max_residual, what="test camera")
    alone = register(view, world, cfg, **kw)
    assert alone.stopped is not None and "corner 3 of 4" in alone.stopped
    spared = register(view, world, cfg, per_corner=2, **kw)
    assert spared.stopped is None and spared.used == 7
    assert np.allclose(spared.X[:2, 3], (0.002, 0.001), atol=2e-4)
    # Every crossing of a corner hidden: stopped, naming it.
    none = register(lambda xy: None if xy[0] > 0 and xy[1] < 0 else seen(xy), world, cfg,
                    per_corner=2, **kw)
    assert none.stopped is not None and "corner 2 of 4" in none.stopped


def test_the_tray_camera_registers_a_dense_tray_whose_leaves_hide_a_crossing(monkeypatch):
    """Seed 106's 288-cell tray: a leaf's flat patch over corner 1's crossing matched the deck
    perfectly on 85 points, 3 mm off, and stopped the fault-free tray."""
    from dataclasses import replace

    from sim.renderer import TrayRenderer
    from transplanter.scenario import Scenario
    from transplanter.tray_registration import register_overhead

    sc = Scenario()
    tray = grow_tray(replace(sc.world, tray_type=288), 106)
    renderer = TrayRenderer(tray, camera_config=sc.camera, config=sc.scene)
    depth = renderer.render(depth=True, label=False).depth
    reg = register_overhead(depth, renderer.camera, tray.world_model(), sc.registration)
    assert reg.stopped is None and reg.offset < 0.0005 and reg.residual < 0.0005
    # The crossings near the corners only, each plane on its score alone: stopped.
    old = replace(sc.registration, overhead_crossings=1, plane_share=1e-9)
    monkeypatch.setattr("planning.registration.PLANE_SCORE_SHARE", 1.0)
    assert register_overhead(depth, renderer.camera, tray.world_model(), old).stopped


def test_dropouts_are_filled_with_the_nearest_reading_never_the_background():
    depth = np.full((20, 20), 0.30)
    depth[5:15, 5:15] = 0.20  # a leaf nearer the camera
    holed = depth.copy()
    holed[8:11, 8:11] = 0.0  # no return inside the leaf
    holed[0, 0] = np.nan
    filled = fill_dropouts(holed)
    assert np.allclose(filled[8:11, 8:11], 0.20) and filled[0, 0] == 0.30
    beyond = depth.copy()
    beyond[:, :] = np.inf  # nothing within range stays nothing
    assert np.all(np.isposinf(fill_dropouts(beyond)))


def test_depth_noise_is_measured_and_filtered_only_when_present():
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:64, 0:64]
    plane = 0.25 + 0.0005 * xx + 0.0002 * yy  # a sloped, clean surface
    assert depth_noise(plane) < 1e-9
    cfg = DepthModelConfig()
    same, left = denoised(plane, cfg)
    assert same is plane and left < 1e-9
    noisy = plane + rng.normal(0.0, 0.0005, plane.shape)
    assert math.isclose(depth_noise(noisy), 0.0005, rel_tol=0.15)
    filtered, left = denoised(noisy, cfg)
    assert np.std(filtered[4:-4, 4:-4] - plane[4:-4, 4:-4]) < 0.4 * np.std(noisy - plane)
    assert math.isclose(left, 0.0005 * math.sqrt(math.pi / 2) / 5, rel_tol=0.2)
