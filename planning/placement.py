"""Finger placement: the collision-free two-finger grasp nearest an anchor, searched exactly.

The fingers (planning.gripper: blades `finger_thickness` along the closing direction and
`finger_width` across it, inner faces at +-w/2 from the grasp point) descend vertically from
above the canopy to the insertion depth below the substrate. A vertical sweep of a box is a
taller box, and every leaf and stem lies between the substrate and the canopy top, so a blade is
collision-free exactly when its footprint (a rectangle in xy) misses the xy projection of every
leaf and stem triangle near it. Here that test is exact: in the grasp frame (u along phi, v
across) each triangle is clipped to the blade's v band, which leaves an interval of u, and a
blade collides iff its u interval overlaps one of them. The blades must also fit, with a wall
margin, inside the tapered cell at the depth of their tips.

`PlacementSearch` scores (angle offset, shift along v) combinations around an anchor (a point
and a closing direction) in order of how far they depart from it, and for each one every pair
of finger positions on a GRID_STEP grid: cost = (centre offset along u)^2 + (shift)^2 (both in
SIGMA_POSITION) + (angle offset / SIGMA_ANGLE)^2, minus capped gains for wall and leaf
clearance, plus STRADDLE_PENALTY when the anchor point is not between the fingers. `ranked`
finds the best combinations by branch and bound on the fixed part of the cost. Two users:

* the oracle (sim.labels): anchored at the true stem base, perpendicular to the cotyledon axis,
  on the ground-truth triangles: the paper's labelling principles, made geometric;
* grasp refinement (`GraspRefiner`): anchored at a detector's candidate, on the verifier's own
  world model (the ground truth, or what a depth camera saw), within RefineConfig's bounds
  (6 mm along the closing direction, 5 mm across it, 30 degrees). A detector that found the
  stem and the cotyledon axis but is a few mm or degrees off, or opens too wide or too narrow,
  has its grasp moved to the nearest placement whose blades miss what the model holds (the
  palm is not searched: the verifier checks it against the canopy top). The refined grasp is
  verified (planning.verifier) like any other before it is executed.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planning.config import require
from planning.grasp import TrayGrasp, wrap_grasp_angle
from planning.gripper import GripperGeometry, gripper_geometry
from planning.pick import PickContract
from planning.verifier import VerifierConfig
from planning.world_model import WorldModel

Grasp = tuple[float, float, float, float]

GRID_STEP = 0.0002
"""Spacing (m) of the finger positions tried along the closing direction."""

ANGLE_OFFSETS = np.radians([0.0, 5.0, -5.0, 10.0, -10.0, 15.0, -15.0, 20.0, -20.0, 30.0, -30.0,
                            45.0, -45.0, 90.0])
"""Departures (rad) from the anchor's closing direction that a search may take."""

V_SHIFTS = 1e-3 * np.array([0.0, 1.0, -1.0, 2.0, -2.0, 3.0, -3.0, 4.0, -4.0, 5.0, -5.0,
                            6.0, -6.0, 8.0, -8.0])
"""Shifts (m) of the grasp point across the closing direction (for the oracle: along the
cotyledon axis)."""

SIGMA_POSITION = 0.001  # m: 1 mm away from the anchor point costs 1
SIGMA_ANGLE = math.radians(1.0)  # rad: 5 degrees off the anchor's angle cost as much as 5 mm
WALL_GAIN_CAP = 0.0015  # m: wall clearance beyond this earns nothing more
LEAF_GAIN_CAP = 0.001  # m: leaf / stem clearance beyond this earns nothing more
GAIN_SCALE = 0.001  # m: 1 mm of (capped) clearance earns 1
PENALTY = 1.0e4  # per blade that collides or leaves the cell (the last-resort ranking)
WALL_WEIGHT = 10.0  # a blade outside the cell counts as this many colliding blades
STRADDLE_PENALTY = 2.0  # when the anchor point is not between the fingers


def to_grasp_frame(xy: np.ndarray, origin: np.ndarray, phi: float) -> np.ndarray:
    """Tray xy (..., 2) -> (u, v): u along phi, v across it, relative to `origin`."""
    d = np.asarray(xy) - origin
    c, s = math.cos(phi), math.sin(phi)
    return np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], axis=-1)


def wall_clearance(origins: np.ndarray, centre: np.ndarray, phi: float, u0: np.ndarray,
                   u1: np.ndarray, half_v: float, limit) -> np.ndarray:
    """Clearance (m) between blade rectangles (u in [u0, u1] (G,), v in +-half_v, grasp frame
    at phi) around each of K origins (K, 2) and the rectangle of half-sides `limit` (a number,
    or (2,) along x and y) around `centre` -> (K, G); negative: outside."""
    c, s = math.cos(phi), math.sin(phi)
    d = np.atleast_2d(np.asarray(origins, dtype=float)) - centre
    dx, dy = d[:, :1], d[:, 1:]
    # Corners at u in {u0, u1}, v = +-half_v: |x| peaks at the worse u plus half_v |sin|.
    x = np.maximum(np.abs(dx + u0 * c), np.abs(dx + u1 * c)) + half_v * abs(s)
    y = np.maximum(np.abs(dy + u0 * s), np.abs(dy + u1 * s)) + half_v * abs(c)
    lx, ly = np.broadcast_to(np.asarray(limit, dtype=float), (2,))
    return np.minimum(lx - x, ly - y)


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


def blades_gap(triangles: np.ndarray, grasp: Sequence[float], clearance: float,
               gripper: GripperGeometry, xy: np.ndarray | None = None, v_step: float = 0.0
               ) -> np.ndarray:
    """The blades-clear test: the least gap (m) between either blade of the tray grasp (x, y m,
    phi rad, w m), moved to each tray point xy (k, 2) with the same phi and w (default: where it
    is), and the triangles (n, 3, 2) (xy projections of leaves and stems, tray frame) -> (k,);
    exact whenever it is >= clearance (the blades are clear), below clearance otherwise. The
    points' offsets across the closing direction are grouped in steps of `v_step` m (0: exact,
    one group per point) and each group is tested with the blade band widened by half a step,
    so the answer errs only toward "not clear"."""
    x, y, phi, w = (float(v) for v in grasp)
    t, half_v = gripper.finger_thickness, 0.5 * gripper.finger_width
    origin = np.array([x, y])
    tri_uv = to_grasp_frame(triangles, origin, phi)
    moved = origin[None] if xy is None else np.asarray(xy, dtype=float).reshape(-1, 2)
    uv = to_grasp_frame(moved, origin, phi)
    if v_step > 0:
        keys, group = np.unique(np.round(uv[:, 1] / v_step).astype(int), return_inverse=True)
        v = keys * v_step
    else:
        v, group = uv[:, 1], np.arange(len(uv))
    band = half_v + clearance + 0.5 * v_step
    lo, hi = band_intervals_many(tri_uv, v - band, v + band)
    du = uv[:, 0]
    gap_p = blade_gaps(lo, hi, du + 0.5 * w, du + 0.5 * w + t, clearance, group)
    gap_m = blade_gaps(lo, hi, du - 0.5 * w - t, du - 0.5 * w, clearance, group)
    return np.minimum(gap_p, gap_m)


@dataclass(frozen=True)
class Blades:
    """What a search needs of the gripper and the cell: blade thickness t and half-width half_v,
    the opening range [w_min, w_max], the leaf / stem clearance, the wall margin, the cell's
    centre (2,) and the half-sides `limit` (a number or (2,)) of its section at the tip depth."""

    t: float
    half_v: float
    w_min: float
    w_max: float
    clearance: float
    margin: float
    centre: np.ndarray
    limit: float | np.ndarray


@dataclass(frozen=True)
class _AngleBatch:
    """Per-blade results for one angle offset and every shift of the search (rows) and every
    inner-face position of the grid (columns): wall and leaf clearances (m)."""

    phi: float
    wall_p: np.ndarray
    wall_m: np.ndarray
    leaf_p: np.ndarray
    leaf_m: np.ndarray


@dataclass(frozen=True)
class Scored:
    """One combination's best grasp (x, y, phi, w) in the tray frame, its cost, and whether its
    blades miss every obstacle and fit the cell."""

    cost: float
    grasp: Grasp
    feasible: bool


class PlacementSearch:
    """The search around one anchor: point `base` (2,) and closing direction `phi0` (rad), on
    obstacle triangles (n, 3, 2) projected to xy (tray frame), for the blades and cell of
    `blades`; finger positions within `reach` (m) of the anchor along the closing direction;
    `shifts` (m): the shifts across it that combinations may take; `max_offset` (m): how far
    along the closing direction the grasp centre may lie from the (shifted) anchor."""

    def __init__(self, triangles: np.ndarray, base: np.ndarray, phi0: float, blades: Blades,
                 reach: float, shifts: np.ndarray = V_SHIFTS,
                 max_offset: float = math.inf) -> None:
        self.b = blades
        self.max_offset = float(max_offset)
        self.shifts = np.asarray(shifts, dtype=float)
        self.base = np.asarray(base, dtype=float)[:2].copy()
        self.phi0 = float(phi0)
        self.triangles = triangles
        self.grid = np.arange(-reach, reach + 1e-9, GRID_STEP)
        self.batches: dict[float, _AngleBatch] = {}

    def batch(self, d_phi: float) -> _AngleBatch:
        if d_phi not in self.batches:
            bl = self.b
            phi = self.phi0 + d_phi
            ev = np.array([-math.sin(phi), math.cos(phi)])
            origins = self.base[None, :] + self.shifts[:, None] * ev[None, :]
            g, t = self.grid, bl.t
            args = (bl.centre, phi)
            wall_p = wall_clearance(origins, *args, g, g + t, bl.half_v, bl.limit)
            wall_m = wall_clearance(origins, *args, g - t, g, bl.half_v, bl.limit)
            tri_uv = to_grasp_frame(self.triangles, self.base, phi)
            band = bl.half_v + bl.clearance
            lo, hi = band_intervals_many(tri_uv, self.shifts - band, self.shifts + band)
            leaf_p = blade_gaps(lo, hi, g, g + t, bl.clearance)
            leaf_m = blade_gaps(lo, hi, g - t, g, bl.clearance)
            self.batches[d_phi] = _AngleBatch(phi, wall_p, wall_m, leaf_p, leaf_m)
        return self.batches[d_phi]

    def score(self, d_phi: float, shift: float, mode: str = "clear") -> Scored | None:
        """Best finger pair for one (angle offset, shift along v) combination, or None.

        mode "clear": only pairs whose blades miss every leaf and stem and fit the cell;
        "inside": pairs that fit the cell, PENALTY per blade that touches a leaf or stem;
        "any": every pair, penalised also (WALL_WEIGHT times) for leaving the cell."""
        bt, bl = self.batch(d_phi), self.b
        k = int(np.flatnonzero(self.shifts == shift)[0])
        g = self.grid
        wall_p, wall_m = bt.wall_p[k], bt.wall_m[k]
        in_p, in_m = wall_p >= bl.margin, wall_m >= bl.margin
        if mode != "any" and not (in_p.any() and in_m.any()):
            return None
        clear_p, clear_m = bt.leaf_p[k], bt.leaf_m[k]
        # Blades in the tray sheet are worse than blades brushing a leaf.
        bad_p = (clear_p < bl.clearance) + WALL_WEIGHT * ~in_p
        bad_m = (clear_m < bl.clearance) + WALL_WEIGHT * ~in_m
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
        cost = (c**2 / SIGMA_POSITION**2 + prior(d_phi, shift) - gain + PENALTY * bad
                + STRADDLE_PENALTY * ((P <= 0.0) | (M >= 0.0)))
        ok = (w >= bl.w_min) & (w <= bl.w_max) & (np.abs(c) <= self.max_offset + 1e-12)
        cost = np.where(ok, cost, np.inf)
        best = int(np.argmin(cost))
        if not np.isfinite(cost.flat[best]):
            return None
        i, j = divmod(best, cost.shape[1])
        phi = bt.phi
        origin = self.base + shift * np.array([-math.sin(phi), math.cos(phi)])
        xy = origin + c[i, j] * np.array([math.cos(phi), math.sin(phi)])
        grasp = (float(xy[0]), float(xy[1]), wrap_grasp_angle(phi), float(w[i, j]))
        return Scored(float(cost[i, j]), grasp, bool(bad[i, j] == 0))


def prior(d_phi: float, shift: float) -> float:
    """The part of the cost fixed by the combination (a lower bound once gains are added)."""
    return (shift / SIGMA_POSITION) ** 2 + (d_phi / SIGMA_ANGLE) ** 2


def combos(angles: np.ndarray, shifts: np.ndarray) -> list[tuple[float, float]]:
    """Every (angle offset, shift) combination, in order of its fixed cost."""
    return sorted(((float(a), float(s)) for a in angles for s in shifts), key=lambda c: prior(*c))


COMBOS = combos(ANGLE_OFFSETS, V_SHIFTS)
"""The oracle's combinations, in order of their fixed cost."""


def feasible_ranked(search: PlacementSearch, count: int,
                    combos: Sequence[tuple[float, float]] = COMBOS) -> list[Scored]:
    """The collision-free combinations' best grasps, best first, evaluated in order of their
    fixed cost until none left can beat the best (branch and bound) and `count` are known."""
    max_gain = (WALL_GAIN_CAP + LEAF_GAIN_CAP) / GAIN_SCALE
    scored: list[Scored] = []
    best = math.inf
    for d_phi, shift in combos:
        if prior(d_phi, shift) - max_gain > best and len(scored) >= count:
            break
        s = search.score(d_phi, shift)
        if s is not None:
            scored.append(s)
            best = min(best, s.cost)
    scored.sort(key=lambda s: s.cost)
    return scored


def ranked(search: PlacementSearch, count: int) -> list[Scored]:
    """`feasible_ranked`; when no combination has a collision-free grasp, the grasps that fit
    the cell ranked with penalties for touching leaves (at the anchor's angle if any fits), and
    when none fits, all grasps (the last resort)."""
    scored = feasible_ranked(search, count)
    # Last resorts keep the anchor's angle when any such grasp fits the cell.
    straight = [c for c in COMBOS if c[0] == 0.0]
    for mode, combos in (("inside", straight), ("inside", COMBOS), ("any", COMBOS)):
        if not scored:
            scored = [s for c in combos if (s := search.score(*c, mode)) is not None]
    scored.sort(key=lambda s: s.cost)
    return scored


def distinct(a: Grasp, b: Grasp) -> bool:
    """Whether two tray grasps differ by more than 0.5 mm in place or opening or 0.06 degrees."""
    d_phi = abs(wrap_grasp_angle(a[2] - b[2]))
    d_phi = min(d_phi, math.pi - d_phi)
    return math.hypot(a[0] - b[0], a[1] - b[1]) > 5e-4 or d_phi > 1e-3 or abs(a[3] - b[3]) > 5e-4


# -- refinement on a world model ------------------------------------------------------------

REFINE_ANGLE_STEP = math.radians(5.0)
"""Spacing (rad) of the angle offsets refinement tries."""

REFINE_SHIFT_STEP = 0.0005
"""Spacing (m) of the shifts across the closing direction refinement tries."""


@dataclass(frozen=True)
class RefineConfig:
    """Whether and how far the planner refines a candidate the verifier rejected. Metres,
    radians. The defaults keep a refined grasp within the rectangle metric's 30 degrees of the
    candidate and within a fifth of a 128-cell opening of its point. With head-camera
    verification the refiner proposes on the tray camera's survey (planning.depth_model.
    survey_model), which may place a leaf edge a grid step (0.36 mm) outward, so it asks the
    blades `survey_slack` less clearance than the verifier, and in a cell still without a
    verified grasp once more `retry_slack` less (for at most `count` grasps there): the head
    captures of each proposal still decide. That retry (in every verify mode) also lets the
    grasp centre shift up to `retry_shift` across the closing direction: a wider retry saves
    cells the first search leaves, such as one whose only placements lie far across the
    candidates' line (docs/results.md, "Ten trays in the full system")."""

    enabled: bool = True  # refine rejected candidates (planning.placement.GraspRefiner)
    reach: float = 0.006  # the grasp centre moves at most this far along the closing direction
    max_shift: float = 0.005  # ... and at most this far across it
    max_angle: float = math.radians(30.0)  # the closing direction turns at most this far
    count: int = 3  # refined grasps tried per rejected candidate, best first
    raster_cell: float = 0.0002  # smaller obstacle triangles count as grid squares this size (m)
    survey_slack: float = 0.0001  # with head captures: clearance asked less this (m) (see above)
    retry_slack: float = 0.0003  # ... and, in a cell left without a verified grasp, this (m)
    retry_shift: float = 0.007  # a cell left without a verified grasp: max_shift once more (m)

    def shifts(self) -> np.ndarray:
        """The shifts (m) across the closing direction, REFINE_SHIFT_STEP apart."""
        n = int(math.floor(self.max_shift / REFINE_SHIFT_STEP + 1e-9))
        return REFINE_SHIFT_STEP * np.arange(-n, n + 1)

    def combos(self) -> list[tuple[float, float]]:
        """The (angle offset, shift) combinations, in order of their fixed cost."""
        n = int(math.floor(self.max_angle / REFINE_ANGLE_STEP + 1e-9))
        return combos(REFINE_ANGLE_STEP * np.arange(-n, n + 1), self.shifts())

    def __post_init__(self) -> None:
        for name in ("reach", "max_shift", "max_angle", "raster_cell",
                     "survey_slack", "retry_slack", "retry_shift"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, name,
                    f"must be a finite value >= 0, got {value}")
        require(self.count >= 1, "count", f"must be >= 1, got {self.count}")


def grid_runs(keys: np.ndarray, cell: float, heights: np.ndarray | None = None,
              groups: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The union of the grid squares `keys` ((n, 2) integer indices along x and y, repeats
    allowed) of a grid of `cell` (m) as rectangles, two triangles each ((2 m, 3, 2), xy m):
    each run of squares side by side along x in one row of the grid (and of one of `groups`
    (n,), if given) is one rectangle. Also, per triangle (2 m,): the highest of its run's
    `heights` (n,) and its run's group (None where not given)."""
    g = np.zeros(len(keys), np.int64) if groups is None else np.asarray(groups)
    order = np.lexsort((keys[:, 0], keys[:, 1], g))
    keys, g = keys[order], g[order]
    new_run = np.ones(len(keys), bool)
    new_run[1:] = ((g[1:] != g[:-1]) | (keys[1:, 1] != keys[:-1, 1])
                   | (keys[1:, 0] > keys[:-1, 0] + 1))
    first = np.flatnonzero(new_run)
    last = np.append(first[1:] - 1, len(keys) - 1)
    x0, x1 = keys[first, 0] * cell, (keys[last, 0] + 1) * cell
    y0, y1 = keys[first, 1] * cell, (keys[first, 1] + 1) * cell
    corners = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1), np.stack([x1, y1], 1),
                        np.stack([x0, y1], 1)], axis=1)
    triangles = np.concatenate([corners[:, [0, 1, 2]], corners[:, [0, 2, 3]]])
    top = None
    if heights is not None:
        top = np.maximum.reduceat(np.asarray(heights)[order], first)
        top = np.concatenate([top, top])
    group = None if groups is None else np.concatenate([g[first], g[first]])
    return triangles, top, group


def raster(triangles: np.ndarray, cell: float) -> np.ndarray:
    """Triangles (n, 3, 2) with those whose extent is below `cell` along both axes replaced by
    the squares of the grid of that size that their bounding boxes meet, merged into rectangles
    along the grid's rows (grid_runs): a superset of their area, one rectangle for the many
    triangles a depth height field has along a row of squares (a head capture: one every
    0.1 mm). cell 0 keeps every triangle."""
    if cell <= 0.0 or len(triangles) == 0:
        return triangles
    lo, hi = triangles.min(axis=1), triangles.max(axis=1)
    small = ((hi - lo) < cell).all(axis=1)
    if not small.any():
        return triangles
    # A small box meets at most 2 x 2 grid squares: those of its corners.
    i0 = np.floor(lo[small] / cell).astype(np.int64)
    i1 = np.floor(hi[small] / cell).astype(np.int64)
    base = i0.min(axis=0)
    span = int(i1[:, 1].max() - base[1]) + 1
    flat = np.unique(np.concatenate([(a - base[0]) * span + (b - base[1])
                                     for a in (i0[:, 0], i1[:, 0]) for b in (i0[:, 1], i1[:, 1])]))
    keys = np.stack([flat // span + base[0], flat % span + base[1]], axis=1)
    return np.concatenate([triangles[~small], grid_runs(keys, cell)[0]])


class GraspRefiner:
    """Refinement of detector candidates on a world model (see the module docstring): the xy
    projections of its leaf and stem triangles are gathered once; `see` adds those of another
    model of the same tray (a head capture's, which shows only the blades' surroundings).

    clearance: the blades' least distance to a leaf or stem; pick: the wall margin, the tips'
    depth below the substrate and the smallest opening (for_verifier takes both from a
    VerifierConfig). The cells' geometry is the first model's."""

    def __init__(self, world: WorldModel, clearance: float, pick: PickContract,
                 config: RefineConfig | None = None,
                 gripper: GripperGeometry | None = None) -> None:
        self.world = world
        self.config = config or RefineConfig()
        self.gripper = gripper or gripper_geometry()
        self.clearance = float(clearance)
        self.pick = pick.for_tray(world.tray_type)
        self.triangles = np.zeros((0, 3, 2))
        self._combos = self.config.combos()
        self.see(world)

    @classmethod
    def for_verifier(cls, world: WorldModel, verifier: VerifierConfig,
                     config: RefineConfig | None = None,
                     gripper: GripperGeometry | None = None,
                     slack: float = 0.0) -> GraspRefiner:
        """A refiner that holds the blades to what the verifier checks: its blade clearance
        (less `slack`, m: for a map that may place obstacles farther out than they are), wall
        margin and insertion depth."""
        return cls(world, max(verifier.blade_clearance() - slack, 0.0), verifier.pick, config,
                   gripper)

    def with_config(self, config: RefineConfig) -> GraspRefiner:
        """A refiner that knows the same triangles and searches with `config`."""
        other = copy.copy(self)
        other.config = config
        other._combos = config.combos()
        return other

    def see(self, world: WorldModel) -> None:
        """Add the leaf and stem triangles of another model of the tray (those smaller than
        config.raster_cell as the squares of that grid that hold them: `raster`)."""
        tris = [p.vertices[p.faces][:, :, :2] for p in world.parts
                if p.kind in ("leaf", "stem") and len(p.faces)]
        self.triangles = np.concatenate([self.triangles, *(raster(t, self.config.raster_cell)
                                                           for t in tris)])
        self.lo = self.triangles.min(axis=1)
        self.hi = self.triangles.max(axis=1)

    def clear(self, grasp: Sequence[float]) -> bool:
        """Whether both blades of the tray grasp (x, y, phi, w) keep the refiner's clearance
        from every leaf and stem triangle it knows (xy projections, as the search)."""
        gap = blades_gap(self.triangles, grasp, self.clearance, self.gripper)
        return bool(gap[0] >= self.clearance - 1e-12)

    def refine(self, grasp: Sequence[float], cell: tuple[int, int],
               exclude: Sequence[Sequence[float]] = ()) -> list[TrayGrasp]:
        """Up to config.count collision-free grasps near the tray grasp (x, y, phi, w) in cell
        (row, col), best first, each distinct from the grasp and from those in `exclude`;
        [] when none is near."""
        x, y, phi, w = (float(v) for v in grasp)
        geo = self.world.cell(*cell)
        cfg, g = self.config, self.gripper
        limit = geo.half_sides(geo.substrate_z - self.pick.insertion_depth)  # at the tips
        centre = np.asarray(geo.centre, dtype=float)[:2]
        # Only triangles over the cell's tip section can meet a blade that fits the cell.
        near = ((self.lo < centre + limit + 1e-4) & (self.hi > centre - limit - 1e-4)).all(axis=1)
        blades = Blades(g.finger_thickness, 0.5 * g.finger_width, self.pick.min_opening,
                        g.max_opening, self.clearance, self.pick.wall_margin, centre, limit)
        # A blade that fits the cell lies within this of the anchor along the closing direction.
        reach = float(np.hypot(*limit)) + math.hypot(x - centre[0], y - centre[1])
        search = PlacementSearch(self.triangles[near], np.array([x, y]), phi, blades, reach,
                                 cfg.shifts(), cfg.reach)
        seen = [(x, y, phi, w), *(tuple(float(v) for v in e) for e in exclude)]
        out: list[TrayGrasp] = []
        for s in feasible_ranked(search, cfg.count + len(exclude), self._combos):
            c = s.grasp
            if all(distinct(c, o) for o in seen):
                out.append(TrayGrasp(*c))
                seen.append(c)
            if len(out) == cfg.count:
                break
        return out
