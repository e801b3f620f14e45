"""Oracle grasps and dense labels: the paper's labelling principles, checked independently."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.frames import CameraModel, CropFrame
from planning.grasp import angle_distance
from planning.gripper import gripper_geometry
from sim.labels import SUPPORT_RADIUS, dense_labels, grasp_clear, oracle_candidates, oracle_grasp
from sim.world import WorldConfig, grow_tray

GRIPPER = gripper_geometry()


def crop_of(world, row, col, size=350, margin=1.3):
    """A square crop centred on the cell in a 3072 x 2048 image from 0.5 m above the tray."""
    camera = CameraModel.looking_down(3072, 2048, math.radians(40.0), 0.5)
    cell = world.contents(row, col)
    centre = world.tray.cell_centre(row, col)
    uv = camera.project(np.array([centre[0], centre[1], cell.substrate_z]))
    side = margin * world.tray.pitch.max() * camera.pixels_per_metre(cell.substrate_z)
    return CropFrame(camera, uv[0] - 0.5 * side + 0.5, uv[1] - 0.5 * side + 0.5, side, size,
                     cell.substrate_z)


def _cell_points(cell, per_triangle, rng):
    pts = []
    for p in cell.parts:
        if p.kind not in ("leaf", "stem"):
            continue
        tri = p.vertices[p.faces]
        r = rng.uniform(size=(len(tri), per_triangle, 2))
        flip = r.sum(-1) > 1.0
        r[flip] = 1.0 - r[flip]
        e1, e2 = tri[:, None, 1] - tri[:, None, 0], tri[:, None, 2] - tri[:, None, 0]
        pts += [(tri[:, None, 0] + r[..., :1] * e1 + r[..., 1:] * e2).reshape(-1, 3), p.vertices]
    return np.concatenate(pts) if pts else np.zeros((0, 3))


_POINTS: dict = {}


def leaf_and_stem_points(world, row, col, per_triangle=8):
    """Random points on every leaf and stem triangle of the cell and its neighbours, plus the
    vertices, near the cell (a test independent of the oracle's exact interval method)."""
    key = id(world)
    if key not in _POINTS:
        rng = np.random.default_rng(0)
        _POINTS[key] = (world, [_cell_points(c, per_triangle, rng) for c in world.cells])
    cells = _POINTS[key][1]
    pts = np.concatenate([cells[c.row * world.tray.cols + c.col]
                          for c in [world.contents(row, col), *world.neighbours(row, col)]])
    centre = world.tray.cell_centre(row, col)
    return pts[(np.abs(pts[:, :2] - centre) <= 0.5 * world.tray.top_opening).all(axis=1)]


def blade_boxes_hit(world, row, col, grasp, points):
    """Number of points inside each blade's vertical swept box (from the insertion depth up)."""
    x, y, phi, w = grasp
    t, half = GRIPPER.finger_thickness, 0.5 * GRIPPER.finger_width
    d = points[:, :2] - [x, y]
    u = d[:, 0] * math.cos(phi) + d[:, 1] * math.sin(phi)
    v = -d[:, 0] * math.sin(phi) + d[:, 1] * math.cos(phi)
    z_tip = world.contents(row, col).substrate_z - world.config.pick.insertion_depth
    common = (points[:, 2] >= z_tip) & (np.abs(v) <= half)
    plus = common & (u >= 0.5 * w) & (u <= 0.5 * w + t)
    minus = common & (u <= -0.5 * w) & (u >= -0.5 * w - t)
    return int(plus.sum()), int(minus.sum())


def blade_corners(grasp):
    """(8, 2) xy corners of both blade sections of a tray grasp."""
    x, y, phi, w = grasp
    t, half = GRIPPER.finger_thickness, 0.5 * GRIPPER.finger_width
    eu = np.array([math.cos(phi), math.sin(phi)])
    ev = np.array([-eu[1], eu[0]])
    return np.array([[x, y] + u * eu + v * ev
                     for u in (0.5 * w, 0.5 * w + t, -0.5 * w, -0.5 * w - t)
                     for v in (-half, half)])


@pytest.fixture(scope="module")
def trays():
    return [grow_tray(WorldConfig(), seed) for seed in (0, 1, 2)]


def test_oracle_is_collision_free_for_97_percent_by_an_independent_point_test(trays):
    n = clear = 0
    for world in trays:
        for cell in world.cells:
            grasp = oracle_grasp(world, cell.row, cell.col)
            if grasp is None:
                assert cell.seedling is None
                continue
            n += 1
            pts = leaf_and_stem_points(world, cell.row, cell.col)
            hits = blade_boxes_hit(world, cell.row, cell.col, grasp, pts)
            clear += hits == (0, 0)
            # The oracle's own exact test never calls a grasp clear that the points refute.
            if grasp_clear(world, cell.row, cell.col, grasp):
                assert hits == (0, 0), (cell.row, cell.col, grasp)
    assert n > 330
    assert clear / n >= 0.97


def test_point_test_sees_a_grasp_through_the_stem(trays):
    world = trays[0]
    cell = next(c for c in world.cells if c.seedling is not None)
    s = cell.seedling
    # A blade placed right on the stem base must be reported by both tests.
    t = GRIPPER.finger_thickness
    phi = 0.3
    w = 6e-3
    centre = s.stem_base[:2] - (0.5 * w + 0.5 * t) * np.array([math.cos(phi), math.sin(phi)])
    grasp = (float(centre[0]), float(centre[1]), phi, w)
    pts = leaf_and_stem_points(world, cell.row, cell.col)
    assert blade_boxes_hit(world, cell.row, cell.col, grasp, pts)[0] > 0
    assert not grasp_clear(world, cell.row, cell.col, grasp)


def test_oracle_follows_the_labelling_principles(trays):
    cfg = trays[0].config
    perpendicular = n = 0
    for world in trays:
        tray = world.tray
        for cell in world.cells:
            grasp = oracle_grasp(world, cell.row, cell.col)
            if grasp is None:
                continue
            n += 1
            s = cell.seedling
            x, y, phi, w = grasp
            assert 0.0 <= phi < math.pi
            assert cfg.pick.min_opening <= w <= GRIPPER.max_opening
            perpendicular += angle_distance(phi, s.leaf_axis + 0.5 * math.pi) < math.radians(1.5)
            centre = tray.cell_centre(cell.row, cell.col)
            # Landing points (both blade sections at the substrate) inside the opening, and
            # the whole blade inside the tapered cell at its tip with the margin.
            half_s = tray.inner_half_side(cell.substrate_z)
            half_tip = tray.inner_half_side(cell.substrate_z - cfg.pick.insertion_depth)
            off = np.abs(blade_corners(grasp) - centre).max()
            if grasp_clear(world, cell.row, cell.col, grasp):
                assert off <= half_tip - cfg.pick.wall_margin + 1e-9
            assert off < half_s
            # The grasp point stays near the stem base (the seedling centre).
            assert math.hypot(x - s.stem_base[0], y - s.stem_base[1]) < 0.5 * tray.top_opening
    assert perpendicular / n >= 0.95


def test_oracle_is_centred_on_an_upright_centred_seedling():
    cfg = WorldConfig(tray_type=32, stem_tilt_max=0.0, stem_bow_max=0.0, stem_offset_sigma=0.0,
                      edge_seedling_fraction=0.0, empty_fraction=0.0, true_leaf_probability=0.0)
    world = grow_tray(cfg, 4)
    for cell in world.cells[:8]:
        s = cell.seedling
        x, y, phi, w = oracle_grasp(world, cell.row, cell.col)
        assert math.hypot(x - s.stem_base[0], y - s.stem_base[1]) < 4e-4
        assert angle_distance(phi, s.leaf_axis + 0.5 * math.pi) < 1e-9
        # Both blades clear the stem: the stem lies between the inner faces.
        assert 0.5 * w > s.stem_radius + cfg.pick.leaf_clearance


def test_candidates_start_with_the_oracle_and_are_distinct(trays):
    world = trays[1]
    cells = [c for c in world.cells if c.seedling is not None][:12]
    for cell in cells:
        cands = oracle_candidates(world, cell.row, cell.col)
        assert cands[0] == oracle_grasp(world, cell.row, cell.col)
        assert len(cands) >= 3
        for i in range(len(cands)):
            for j in range(i):
                a, b = cands[i], cands[j]
                assert (math.hypot(a[0] - b[0], a[1] - b[1]) > 1e-4
                        or angle_distance(a[2], b[2]) > 1e-4 or abs(a[3] - b[3]) > 1e-4)
    empty = next(c for c in world.cells if c.seedling is None)
    assert oracle_candidates(world, empty.row, empty.col) == []
    assert oracle_grasp(world, empty.row, empty.col) is None


@pytest.mark.parametrize("cells, clear_at_least", [(32, 19), (50, 19), (72, 19), (200, 12),
                                                   (288, 0)])
def test_oracle_works_on_every_tray_type(cells, clear_at_least):
    """Large cells leave the fingers room; in 200- and 288-cell trays default-sized seedlings
    (40-70 mm, crowns wider than two cells) usually cover the few mm a blade can use, and the
    oracle falls back to the least-offending grasp, still landing inside the opening."""
    world = grow_tray(WorldConfig(tray_type=cells), 7)
    sample = [c for c in world.cells if c.seedling is not None][:20]
    clear = 0
    for c in sample:
        grasp = oracle_grasp(world, c.row, c.col)
        clear += grasp_clear(world, c.row, c.col, grasp)
        off = np.abs(blade_corners(grasp) - world.tray.cell_centre(c.row, c.col)).max()
        assert off < world.tray.inner_half_side(c.substrate_z)
    assert clear >= clear_at_least


def test_dense_labels_of_a_cell(trays):
    world = trays[0]
    cell = next(c for c in world.cells if c.seedling is not None
                and grasp_clear(world, c.row, c.col, oracle_grasp(world, c.row, c.col))
                and angle_distance(oracle_grasp(world, c.row, c.col)[2],
                                   c.seedling.leaf_axis + 0.5 * math.pi) < 1e-6)
    crop = crop_of(world, cell.row, cell.col)
    lab = dense_labels(world, cell.row, cell.col, crop)
    region, angle, width = lab["region"], lab["angle"], lab["width"]
    assert region.shape == angle.shape == width.shape == (350, 350)
    assert region.dtype == bool and angle.dtype == np.float32 and width.dtype == np.float32
    assert region.sum() > 20
    assert np.isnan(angle[~region]).all() and (width[~region] == 0).all()
    assert (angle[region] >= 0).all() and (angle[region] < math.pi).all()
    x, y, phi, w = oracle_grasp(world, cell.row, cell.col)
    u, v, phi_px, w_px = lab["grasp"]
    assert (u, v, phi_px, w_px) == pytest.approx(crop.grasp_to_crop(x, y, phi, w))
    assert np.allclose(width[region], w_px)
    assert np.allclose(angle[region], phi_px % math.pi)
    # Looking straight down, the image angle is the tray angle: perpendicular to the cotyledons.
    assert angle_distance(float(angle[region][0]),
                          cell.seedling.leaf_axis + 0.5 * math.pi) < math.radians(1.5)
    assert w_px == pytest.approx(w / crop.metres_per_pixel(), rel=0.01)
    # The region surrounds the grasp point, within the configured radius on the tray.
    bb, aa = np.nonzero(region)
    xy = crop.to_tray(np.stack([aa, bb], axis=-1).astype(float))
    assert np.hypot(xy[:, 0] - x, xy[:, 1] - y).max() <= world.config.label_region_radius
    assert region[int(round(v)), int(round(u))]
    s = cell.seedling
    assert lab["stem_xy_mm"] == pytest.approx(1e3 * s.stem_base[:2])
    assert lab["leaf_axis_deg"] == pytest.approx(math.degrees(s.leaf_axis))
    assert 0.0 < lab["wall_distance_mm"] < 0.5 * world.tray.top_opening * 1e3
    # Every region pixel, taken as the grasp point, is itself collision-free.
    for a, b in list(zip(aa, bb, strict=True))[::25]:
        gx, gy = crop.to_tray(np.array([a, b], dtype=float))
        assert grasp_clear(world, cell.row, cell.col, (gx, gy, phi, w))


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    t = np.clip(((p - a) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * d), axis=1)


def test_support_is_the_seedling_skeleton_as_the_camera_sees_it(trays):
    world = trays[0]
    checked = 0
    for cell in [c for c in world.cells if c.seedling is not None][:12]:
        crop = crop_of(world, cell.row, cell.col)
        lab = dense_labels(world, cell.row, cell.col, crop)
        support = lab["support"]
        assert support.shape == (350, 350) and support.dtype == bool
        s = cell.seedling
        u, v = lab["grasp"][:2]
        pts = np.vstack([[u, v], crop.image_to_crop(crop.camera.project(
            np.vstack([s.stem_base, s.crown, s.cotyledon_tips])))])
        # It holds the grasp point and the projected crown (where inside the crop) ...
        for a, b in pts[[0, 2]]:
            if 0 <= a < 350 and 0 <= b < 350:
                assert support[int(round(b)), int(round(a))]
        # ... and nothing farther than the band's half-width from the skeleton's segments.
        bb, aa = np.nonzero(support)
        ab = np.stack([aa, bb], axis=-1).astype(float)
        dist = np.min([_segment_distance(ab, pts[i], pts[j])
                       for i, j in ((0, 1), (1, 2), (2, 3), (2, 4))], axis=0)
        assert dist.max() <= SUPPORT_RADIUS / crop.metres_per_pixel() + 2.5  # + rasterising
        assert support.sum() > 10 * max(lab["region"].sum(), 1)
        checked += 1
    assert checked == 12


def test_dense_labels_of_an_empty_cell(trays):
    world = trays[0]
    cell = next(c for c in world.cells if c.seedling is None)
    lab = dense_labels(world, cell.row, cell.col, crop_of(world, cell.row, cell.col))
    assert not lab["region"].any() and np.isnan(lab["angle"]).all()
    assert not lab["support"].any()
    assert np.isnan(lab["stem_xy_mm"]).all() and np.isnan(lab["leaf_axis_deg"])
    assert np.isnan(lab["wall_distance_mm"]) and np.isnan(lab["grasp"]).all()
