"""Ground-truth grasps of a cell (the oracle) and the dense per-crop labels made from them.

The paper's labelling principles, made geometric:
1. the grasp point as close as possible to the seedling centre (the stem base);
2. the closing direction phi perpendicular to the line joining the two cotyledons;
3. the finger landing points as far as possible from the cell walls.

The fingers (planning.gripper: blades `finger_thickness` along the closing direction and
`finger_width` across it, inner faces at +-w/2 from the grasp point) descend vertically from
above the canopy to `grasp_insertion_depth` below the substrate. A vertical sweep of a box is a
taller box, and every leaf and stem lies between the substrate and the canopy top, so a blade is
collision-free exactly when its footprint (a rectangle in xy) misses the xy projection of every
leaf and stem triangle of this cell and its neighbours. Here that test is exact: in the grasp
frame (u along phi, v across) each triangle is clipped to the blade's v band, which leaves an
interval of u, and a blade collides iff its u interval overlaps one of them. The blades must
also fit, with `grasp_wall_margin`, inside the tapered cell at the depth of their tips.

The search scores (angle offset, shift along v) combinations in order of how far they depart
from principles 1-2, and for each one every pair of finger positions on a 0.2 mm grid; a grasp
that collides or leaves the cell is kept only as a penalised last resort, so the oracle is the
principled grasp whenever a collision-free one exists near it.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from planning.frames import CropFrame
from planning.grasp import wrap_grasp_angle
from planning.gripper import gripper_geometry

if TYPE_CHECKING:
    from sim.world import TrayWorld

Grasp = tuple[float, float, float, float]

GRID_STEP = 0.0002
"""Spacing (m) of the finger positions the oracle tries along the closing direction."""

ANGLE_OFFSETS = np.radians([0.0, 5.0, -5.0, 10.0, -10.0, 15.0, -15.0, 20.0, -20.0, 30.0, -30.0,
                            45.0, -45.0, 90.0])
"""Departures (rad) from the perpendicular to the cotyledon axis that the oracle may take."""

V_SHIFTS = 1e-3 * np.array([0.0, 1.0, -1.0, 2.0, -2.0, 3.0, -3.0, 4.0, -4.0, 5.0, -5.0,
                            6.0, -6.0, 8.0, -8.0])
"""Shifts (m) of the grasp point across the closing direction (along the cotyledon axis)."""

SIGMA_POSITION = 0.001  # m: 1 mm away from the stem base costs 1
SIGMA_ANGLE = math.radians(1.0)  # rad: 5 degrees off the perpendicular cost as much as 5 mm
WALL_GAIN_CAP = 0.0015  # m: wall clearance beyond this earns nothing more
LEAF_GAIN_CAP = 0.001  # m: leaf / stem clearance beyond this earns nothing more
GAIN_SCALE = 0.001  # m: 1 mm of (capped) clearance earns 1
PENALTY = 1.0e4  # per blade that collides or leaves the cell (the last-resort ranking)
WALL_WEIGHT = 10.0  # a blade outside the cell counts as this many colliding blades
STRADDLE_PENALTY = 2.0  # when the stem base is not between the fingers
MAX_CANDIDATES = 8


@dataclass(frozen=True)
class CellObstacles:
    """What the blades must miss around one cell: the xy projections (n, 3, 2) of every leaf and
    stem triangle of the cell and its neighbours near the opening, tray frame, metres."""

    triangles: np.ndarray


def tip_half_side(world: TrayWorld, row: int, col: int) -> float:
    """Inner half-side (m) of the cell at the depth of the inserted finger tips."""
    z_tip = world.contents(row, col).substrate_z - world.config.grasp_insertion_depth
    return world.tray.inner_half_side(z_tip)


_OBSTACLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def cell_obstacles(world: TrayWorld, row: int, col: int) -> CellObstacles:
    """Leaf and stem triangles (projected to xy) of the cell and its 8 neighbours that reach
    into the square a blade must stay in (the cell's section at the finger tips): the only
    ones a blade that fits the cell can touch. Kept for as long as the world lives."""
    per_world = _OBSTACLES.setdefault(world, {})
    if (row, col) not in per_world:
        per_world[(row, col)] = _cell_obstacles(world, row, col)
    return per_world[(row, col)]


def _cell_obstacles(world: TrayWorld, row: int, col: int) -> CellObstacles:
    tray = world.tray
    centre = tray.cell_centre(row, col)
    half = tip_half_side(world, row, col) + 1e-4
    tris = []
    for cell in [world.contents(row, col), *world.neighbours(row, col)]:
        t = world.leaf_and_stem_triangles(cell.row, cell.col)[:, :, :2]
        lo, hi = t.min(axis=1), t.max(axis=1)
        tris.append(t[((lo < centre + half) & (hi > centre - half)).all(axis=1)])
    triangles = np.concatenate(tris)
    return CellObstacles(triangles=triangles)


def to_grasp_frame(xy: np.ndarray, origin: np.ndarray, phi: float) -> np.ndarray:
    """Tray xy (..., 2) -> (u, v): u along phi, v across it, relative to `origin`."""
    d = np.asarray(xy) - origin
    c, s = math.cos(phi), math.sin(phi)
    return np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], axis=-1)


def _wall_clearance(origin: np.ndarray, centre: np.ndarray, phi: float, u0: np.ndarray,
                    u1: np.ndarray, half_v: float, limit: float) -> np.ndarray:
    """Clearance (m) between blade rectangles (u in [u0, u1], v in +-half_v around `origin`
    (2,) or one origin per rectangle (k, 2), grasp frame at phi) and a square of half-side
    `limit` around `centre`; negative: outside."""
    c, s = math.cos(phi), math.sin(phi)
    d = np.atleast_2d(np.asarray(origin, dtype=float) - centre)
    dx, dy = d[:, 0], d[:, 1]
    # Corners at u in {u0, u1}, v = +-half_v: |x| peaks at the worse u plus half_v |sin|.
    x = np.maximum(np.abs(dx + u0 * c), np.abs(dx + u1 * c)) + half_v * abs(s)
    y = np.maximum(np.abs(dy + u0 * s), np.abs(dy + u1 * s)) + half_v * abs(c)
    return limit - np.maximum(x, y)


@dataclass(frozen=True)
class _Scored:
    cost: float
    grasp: Grasp
    feasible: bool


def band_intervals_many(tri_uv: np.ndarray, v0: np.ndarray, v1: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Exact u extent of each triangle (n, 3, 2 as u, v) clipped to each of K bands
    v0_k <= v <= v1_k: (lo, hi) each (K, m) for the m triangles that meet any band, +inf /
    -inf where a triangle misses a band.
    The clipped triangle's u extent is spanned by its vertices inside the band and the points
    where its edges cross the band's two lines."""
    v0, v1 = np.asarray(v0)[:, None], np.asarray(v1)[:, None]
    V_all = tri_uv[..., 1]
    tri_uv = tri_uv[(V_all.max(axis=1) >= v0.min()) & (V_all.min(axis=1) <= v1.max())]
    U = [tri_uv[None, :, k, 0] for k in range(3)]
    V = [tri_uv[None, :, k, 1] for k in range(3)]
    shape = (len(v0), len(tri_uv))
    lo, hi = np.full(shape, np.inf), np.full(shape, -np.inf)

    def take(u: np.ndarray, ok: np.ndarray) -> None:
        np.minimum(lo, np.where(ok, u, np.inf), out=lo)
        np.maximum(hi, np.where(ok, u, -np.inf), out=hi)

    for k in range(3):
        take(U[k], (V[k] >= v0) & (V[k] <= v1))
        ua, va, ub, vb = U[k], V[k], U[(k + 1) % 3], V[(k + 1) % 3]
        dv = vb - va
        safe = np.where(dv == 0.0, 1.0, dv)
        for line in (v0, v1):
            t = (line - va) / safe
            take(ua + t * (ub - ua), (dv != 0.0) & (t >= 0.0) & (t <= 1.0))
    return lo, hi


_FAR = 1.0  # m: stands in for "no interval" (far beyond any cell)


def blade_gaps(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, b: np.ndarray,
               clearance: float, rows: np.ndarray | None = None) -> np.ndarray:
    """Gap (m) between blades spanning u in [a_j, b_j] (G,) and the nearest interval of each
    of K rows (lo, hi (K, n), +-inf for none) -> (K, G); or, with `rows` (G,), only blade j
    against row rows[j] -> (G,). Exact whenever it is >= clearance (the blade is clear),
    below clearance otherwise.

    Sorted by lo with a running maximum of hi, the intervals that start before b + clearance
    all end before a - clearance exactly when the blade is clear; the first interval starting
    after gives the gap on the other side."""
    K, n = lo.shape
    shape = (K, len(a)) if rows is None else (len(a),)
    if n == 0:
        return np.full(shape, _FAR)
    order = np.argsort(lo, axis=1)
    lo_s = np.minimum(np.take_along_axis(lo, order, axis=1), _FAR)
    hi_run = np.maximum.accumulate(np.take_along_axis(hi, order, axis=1), axis=1)
    # Rows side by side in one sorted array, 4 _FAR apart.
    r = np.broadcast_to(np.arange(K)[:, None], shape) if rows is None else rows
    query = b + clearance + 4.0 * _FAR * r
    idx = np.searchsorted((lo_s + 4.0 * _FAR * np.arange(K)[:, None]).ravel(), query) - n * r
    left = np.where(idx > 0, hi_run[r, np.maximum(idx - 1, 0)], -np.inf)
    right = np.where(idx < n, lo_s[r, np.minimum(idx, n - 1)], _FAR)
    return np.minimum(a - left, right - b)


def _wall_clearance_many(origins: np.ndarray, centre: np.ndarray, phi: float, u0: np.ndarray,
                         u1: np.ndarray, half_v: float, limit: float) -> np.ndarray:
    """`_wall_clearance` for K origins (K, 2) and G blades (u0, u1 (G,)) -> (K, G)."""
    c, s = math.cos(phi), math.sin(phi)
    d = origins - centre
    dx, dy = d[:, :1], d[:, 1:]
    x = np.maximum(np.abs(dx + u0 * c), np.abs(dx + u1 * c)) + half_v * abs(s)
    y = np.maximum(np.abs(dy + u0 * s), np.abs(dy + u1 * s)) + half_v * abs(c)
    return limit - np.maximum(x, y)


@dataclass(frozen=True)
class _AngleBatch:
    """Per-blade results for one angle offset and every shift in V_SHIFTS (rows) and every
    inner-face position of the grid (columns): wall and leaf clearances (m)."""

    phi: float
    wall_p: np.ndarray
    wall_m: np.ndarray
    leaf_p: np.ndarray
    leaf_m: np.ndarray


class _CellSearch:
    """The oracle's search for one non-empty cell."""

    def __init__(self, world: TrayWorld, row: int, col: int) -> None:
        cfg = world.config
        seedling = world.seedling(row, col)
        assert seedling is not None
        gripper = gripper_geometry()
        self.t = gripper.finger_thickness
        self.half_v = 0.5 * gripper.finger_width
        self.w_max = gripper.max_opening
        self.w_min = cfg.grasp_min_opening
        self.clearance = cfg.grasp_leaf_clearance
        self.margin = cfg.grasp_wall_margin
        tray = world.tray
        self.centre = tray.cell_centre(row, col)
        self.limit = tip_half_side(world, row, col)
        self.base = seedling.stem_base[:2].copy()
        self.phi0 = seedling.leaf_axis + 0.5 * math.pi
        self.triangles = cell_obstacles(world, row, col).triangles
        reach = 0.5 * tray.top_opening
        self.grid = np.arange(-reach, reach + 1e-9, GRID_STEP)
        self.batches: dict[float, _AngleBatch] = {}

    def batch(self, d_phi: float) -> _AngleBatch:
        if d_phi not in self.batches:
            phi = self.phi0 + d_phi
            ev = np.array([-math.sin(phi), math.cos(phi)])
            origins = self.base[None, :] + V_SHIFTS[:, None] * ev[None, :]
            g, t = self.grid, self.t
            args = (self.centre, phi)
            wall_p = _wall_clearance_many(origins, *args, g, g + t, self.half_v, self.limit)
            wall_m = _wall_clearance_many(origins, *args, g - t, g, self.half_v, self.limit)
            tri_uv = to_grasp_frame(self.triangles, self.base, phi)
            band = self.half_v + self.clearance
            lo, hi = band_intervals_many(tri_uv, V_SHIFTS - band, V_SHIFTS + band)
            leaf_p = blade_gaps(lo, hi, g, g + t, self.clearance)
            leaf_m = blade_gaps(lo, hi, g - t, g, self.clearance)
            self.batches[d_phi] = _AngleBatch(phi, wall_p, wall_m, leaf_p, leaf_m)
        return self.batches[d_phi]

    def score(self, d_phi: float, shift: float, mode: str = "clear") -> _Scored | None:
        """Best finger pair for one (angle offset, shift along v) combination, or None.

        mode "clear": only pairs whose blades miss every leaf and stem and fit the cell;
        "inside": pairs that fit the cell, PENALTY per blade that touches a leaf or stem;
        "any": every pair, penalised also (WALL_WEIGHT times) for leaving the cell."""
        bt = self.batch(d_phi)
        k = int(np.flatnonzero(V_SHIFTS == shift)[0])
        g = self.grid
        wall_p, wall_m = bt.wall_p[k], bt.wall_m[k]
        in_p, in_m = wall_p >= self.margin, wall_m >= self.margin
        if mode != "any" and not (in_p.any() and in_m.any()):
            return None
        clear_p, clear_m = bt.leaf_p[k], bt.leaf_m[k]
        # Blades in the tray sheet are worse than blades brushing a leaf.
        bad_p = (clear_p < self.clearance) + WALL_WEIGHT * ~in_p
        bad_m = (clear_m < self.clearance) + WALL_WEIGHT * ~in_m
        if mode == "any":
            ip, im = np.arange(len(g)), np.arange(len(g))
        elif mode == "inside":
            ip, im = np.flatnonzero(in_p), np.flatnonzero(in_m)
        else:
            ip, im = np.flatnonzero(bad_p == 0), np.flatnonzero(bad_m == 0)
            if len(ip) == 0 or len(im) == 0:
                return None
        P, M = g[ip][:, None], g[im][None, :]
        w = P - M
        c = 0.5 * (P + M)
        bad = bad_p[ip][:, None] + bad_m[im][None, :]
        gain = (np.minimum(np.minimum(wall_p[ip][:, None], wall_m[im][None, :]), WALL_GAIN_CAP)
                + np.minimum(np.minimum(clear_p[ip][:, None], clear_m[im][None, :]),
                             LEAF_GAIN_CAP)) / GAIN_SCALE
        cost = (c**2 / SIGMA_POSITION**2 + _prior(d_phi, shift) - gain + PENALTY * bad
                + STRADDLE_PENALTY * ((P <= 0.0) | (M >= 0.0)))
        cost = np.where((w >= self.w_min) & (w <= self.w_max), cost, np.inf)
        best = int(np.argmin(cost))
        if not np.isfinite(cost.flat[best]):
            return None
        i, j = divmod(best, cost.shape[1])
        phi = bt.phi
        origin = self.base + shift * np.array([-math.sin(phi), math.cos(phi)])
        xy = origin + c[i, j] * np.array([math.cos(phi), math.sin(phi)])
        grasp = (float(xy[0]), float(xy[1]), wrap_grasp_angle(phi), float(w[i, j]))
        return _Scored(float(cost[i, j]), grasp, bool(bad[i, j] == 0))


def _prior(d_phi: float, shift: float) -> float:
    """The part of the cost fixed by the combination (a lower bound once gains are added)."""
    return (shift / SIGMA_POSITION) ** 2 + (d_phi / SIGMA_ANGLE) ** 2


COMBOS = sorted(
    ((float(a), float(s)) for a in ANGLE_OFFSETS for s in V_SHIFTS), key=lambda c: _prior(*c)
)
"""Every (angle offset, shift) combination, in order of its fixed cost."""


def _ranked(search: _CellSearch, count: int) -> list[_Scored]:
    """Scored combinations, best first, evaluated in order of their fixed cost until none left
    can beat the best (branch and bound) and `count` feasible ones are known. When no
    combination has a collision-free grasp, the grasps that fit the cell are ranked with
    penalties for touching leaves (perpendicular ones if any fits), and when none fits, all
    grasps (the last resort)."""
    max_gain = (WALL_GAIN_CAP + LEAF_GAIN_CAP) / GAIN_SCALE
    scored: list[_Scored] = []
    best = math.inf
    for d_phi, shift in COMBOS:
        if _prior(d_phi, shift) - max_gain > best and len(scored) >= count:
            break
        s = search.score(d_phi, shift)
        if s is not None:
            scored.append(s)
            best = min(best, s.cost)
    # Last resorts keep the perpendicular angle when any such grasp fits the cell.
    perpendicular = [c for c in COMBOS if c[0] == 0.0]
    for mode, combos in (("inside", perpendicular), ("inside", COMBOS), ("any", COMBOS)):
        if not scored:
            scored = [s for c in combos if (s := search.score(*c, mode)) is not None]
    scored.sort(key=lambda s: s.cost)
    return scored


def oracle_grasp(world: TrayWorld, row: int, col: int) -> Grasp | None:
    """The ground-truth grasp (x, y, phi, w) of a cell (tray frame; m, rad with phi in [0, pi);
    w between the finger inner faces), None for an empty cell: the lowest-cost grasp over all
    combinations of angle offset and shift (exact, by branch and bound on the fixed cost)."""
    if world.seedling(row, col) is None:
        return None
    return _ranked(_CellSearch(world, row, col), 1)[0].grasp


def oracle_candidates(world: TrayWorld, row: int, col: int) -> list[Grasp]:
    """Ranked ground-truth grasps of a cell, best first ([0] is `oracle_grasp`), empty for an
    empty cell: the best grasps of further combinations (angle offsets, shifts along the
    cotyledon axis), collision-free ones first, then (when fewer than MAX_CANDIDATES are) the
    least-offending ones, for a verifier to fall back on."""
    first = world.oracle_grasp(row, col)
    if first is None:
        return []
    out: list[Grasp] = [first]
    search = _CellSearch(world, row, col)
    ranked = _ranked(search, MAX_CANDIDATES)
    if len(ranked) < MAX_CANDIDATES:
        # Too few collision-free grasps: pad with the least-offending ones near the principles
        # (a verifier with another model of the world may still accept one).
        soft = [s for c in COMBOS[: 2 * MAX_CANDIDATES]
                if (s := search.score(*c, "inside")) is not None and not s.feasible]
        ranked += sorted(soft, key=lambda s: s.cost)
    for s in ranked:
        if all(_distinct(s.grasp, g) for g in out):
            out.append(s.grasp)
        if len(out) == MAX_CANDIDATES:
            break
    return out


def _distinct(a: Grasp, b: Grasp) -> bool:
    d_phi = abs(wrap_grasp_angle(a[2] - b[2]))
    d_phi = min(d_phi, math.pi - d_phi)
    return math.hypot(a[0] - b[0], a[1] - b[1]) > 5e-4 or d_phi > 1e-3 or abs(a[3] - b[3]) > 5e-4


def grasp_clear(world: TrayWorld, row: int, col: int, grasp: Grasp) -> bool:
    """Whether a tray grasp's blades miss every leaf and stem around the cell (by at least
    `grasp_leaf_clearance`) and fit inside the tapered cell at the tips with
    `grasp_wall_margin`: the oracle's own exact test."""
    x, y, phi, w = grasp
    return bool(shifted_grasps_clear(world, row, col, grasp, np.array([[x, y]]), 0.0)[0])


def shifted_grasps_clear(world: TrayWorld, row: int, col: int, grasp: Grasp, xy: np.ndarray,
                         v_step: float = 1e-4) -> np.ndarray:
    """`grasp_clear` of the grasp moved to each tray point xy (k, 2) with the same phi and w
    -> (k,) bool. The points' offsets across the closing direction are grouped in steps of
    `v_step` m (0: exact, one group per point) and each group is tested with the blade band
    widened by half a step, so the answer errs only toward "not clear"."""
    cfg = world.config
    gripper = gripper_geometry()
    t, half_v = gripper.finger_thickness, 0.5 * gripper.finger_width
    centre = world.tray.cell_centre(row, col)
    limit = tip_half_side(world, row, col)
    x, y, phi, w = grasp
    origin = np.array([x, y])
    tri_uv = to_grasp_frame(cell_obstacles(world, row, col).triangles, origin, phi)
    moved = np.asarray(xy, dtype=float).reshape(-1, 2)
    uv = to_grasp_frame(moved, origin, phi)
    if v_step > 0:
        keys, group = np.unique(np.round(uv[:, 1] / v_step).astype(int), return_inverse=True)
        v = keys * v_step
    else:
        v, group = uv[:, 1], np.arange(len(uv))
    band = half_v + cfg.grasp_leaf_clearance + 0.5 * v_step
    lo, hi = band_intervals_many(tri_uv, v - band, v + band)
    du = uv[:, 0]
    cl = cfg.grasp_leaf_clearance
    gap_p = blade_gaps(lo, hi, du + 0.5 * w, du + 0.5 * w + t, cl, group)
    gap_m = blade_gaps(lo, hi, du - 0.5 * w - t, du - 0.5 * w, cl, group)
    ok = (gap_p >= cl) & (gap_m >= cl)
    for inner0, inner1 in ((0.5 * w, 0.5 * w + t), (-0.5 * w - t, -0.5 * w)):
        clear = _wall_clearance(moved, centre, phi, np.array([inner0]), np.array([inner1]),
                                half_v, limit)
        ok &= clear >= cfg.grasp_wall_margin
    return ok


def wall_distance(world: TrayWorld, row: int, col: int) -> float:
    """Distance (m) from the stem base to the nearest inner wall at the substrate surface; NaN
    for an empty cell."""
    seedling = world.seedling(row, col)
    if seedling is None:
        return math.nan
    cell = world.contents(row, col)
    half = world.tray.inner_half_side(cell.substrate_z)
    offset = np.abs(seedling.stem_base[:2] - world.tray.cell_centre(row, col))
    return float(half - offset.max())


def dense_labels(world: TrayWorld, row: int, col: int, crop: CropFrame) -> dict:
    """AFFGA-style dense labels of one cell crop, from the oracle grasp.

    region: (size, size) bool, the crop pixels whose tray point (on the crop's plane) is within
    `label_region_radius` of the oracle grasp point and from which the oracle grasp (same phi,
    w) is still collision-free (the whole disc when even the oracle is a last resort); angle:
    (size, size) float32 image angle of the grasp in radians, stored in [0, pi) (phi and
    phi + pi are the same two-finger grasp), NaN outside the region; width: (size, size) float32
    opening in crop pixels, 0 outside the region. Metadata: stem_xy_mm (2,) stem base in the
    tray frame; leaf_axis_deg, the cotyledon line's direction in the tray frame, [0, 180);
    wall_distance_mm, stem base to the nearest wall at the substrate; grasp (4,) the oracle
    grasp (u, v, phi, w) in crop pixels / radians; support: (size, size) bool, the seedling's
    skeleton in the image (see `seedling_support`). Empty cell: no region, no support, NaN
    metadata."""
    size = crop.size
    region = np.zeros((size, size), bool)
    angle = np.full((size, size), np.nan, np.float32)
    width = np.zeros((size, size), np.float32)
    seedling = world.seedling(row, col)
    grasp = world.oracle_grasp(row, col)
    if seedling is None or grasp is None:
        nan2 = np.full(2, np.nan)
        return {"region": region, "angle": angle, "width": width, "stem_xy_mm": nan2,
                "leaf_axis_deg": np.float64(np.nan), "wall_distance_mm": np.float64(np.nan),
                "grasp": np.full(4, np.nan), "support": np.zeros((size, size), bool)}
    x, y, phi, w = grasp
    u, v, phi_px, w_px = crop.grasp_to_crop(x, y, phi, w)
    radius = world.config.label_region_radius
    # Only pixels near the grasp point can be in the region: map a window around it.
    r_px = radius / crop.metres_per_pixel(np.array([u, v])) + 2.0
    a0, a1 = max(int(math.floor(u - r_px)), 0), min(int(math.ceil(u + r_px)) + 1, size)
    b0, b1 = max(int(math.floor(v - r_px)), 0), min(int(math.ceil(v + r_px)) + 1, size)
    if a0 < a1 and b0 < b1:
        aa, bb = np.meshgrid(np.arange(a0, a1), np.arange(b0, b1))
        xy = crop.to_tray(np.stack([aa, bb], axis=-1).astype(float))
        disc = np.hypot(xy[..., 0] - x, xy[..., 1] - y) <= radius
        inside = disc.copy()
        if disc.any() and grasp_clear(world, row, col, grasp):
            pts = xy[disc]
            inside[disc] = shifted_grasps_clear(world, row, col, grasp, pts)
        region[b0:b1, a0:a1] = inside
    angle[region] = wrap_grasp_angle(phi_px)
    width[region] = w_px
    return {
        "region": region,
        "angle": angle,
        "width": width,
        "stem_xy_mm": 1e3 * seedling.stem_base[:2].astype(float),
        "leaf_axis_deg": np.float64(math.degrees(seedling.leaf_axis)),
        "wall_distance_mm": np.float64(1e3 * wall_distance(world, row, col)),
        "grasp": np.array([u, v, phi_px, w_px]),
        "support": seedling_support(seedling, crop, (u, v)),
    }


SUPPORT_RADIUS = 0.002
"""Half-width (m) of the band around a seedling's skeleton that `seedling_support` marks."""


def seedling_support(seedling, crop: CropFrame, grasp_ab, radius: float = SUPPORT_RADIUS
                     ) -> np.ndarray:
    """(size, size) bool: the crop pixels within ~`radius` of the seedling's skeleton as the
    camera sees it: grasp point (crop pixels `grasp_ab`) -> stem base, the stem (stem base ->
    crown) and the cotyledon axis (crown -> each cotyledon tip), projected from 3-D. Why: the
    grasp angle is set by the cotyledons, which the camera's oblique view of a tray's outer
    cells shows up to ~30 mm from the stem base; angle and width targets along this band
    (loss.py, mask "support") let a network learn the angle where it is visible and carry it
    down the stem to the grasp point, instead of from the few region pixels alone."""
    size = crop.size
    points = np.vstack([seedling.stem_base, seedling.crown, seedling.cotyledon_tips])
    ab = np.vstack([np.asarray(grasp_ab, float)[None], crop.image_to_crop(
        crop.camera.project(points))])
    thickness = max(int(round(2.0 * radius / crop.metres_per_pixel())), 1)
    canvas = np.zeros((size, size), np.uint8)
    if not np.isfinite(ab).all():
        return canvas.astype(bool)
    pts = np.rint(ab).astype(np.int32)
    for a, b in ((0, 1), (1, 2), (2, 3), (2, 4)):
        cv2.line(canvas, tuple(int(c) for c in pts[a]), tuple(int(c) for c in pts[b]), 1,
                 thickness, lineType=cv2.LINE_8)
    return canvas.astype(bool)
