"""The head: several grippers on the gantry carriage picking a column of a tray in one descent.

Plain data and geometry (no Drake). A head of N grippers stands along the tray's short side
(world y, the tray's rows: 8 cells of a 128-cell tray) on a variable-pitch rail: its carriage
stands at (x_c, y_c) and the rail spreads the N gripper slots along y at pitch p, slot i at
y_c + (i - (N - 1) / 2) p. Each gripper has a trim stage (its TCP within `trim` of its slot
along x and y, so that it reaches its own LRGN grasp point), its own vertical stroke (its tips'
height: a gripper over an empty or rejected cell stays up while the others descend), its own
rotation and two fingers. Gripper i's TCP in the world is

    p_WG_i = (x_c + dx_i, y_c + (i - (N - 1) / 2) p + dy_i, z_i),   R_WG_i = RotZ(phi_i),

its finger inner faces at x_G = +-w_i / 2, as planning.gripper's single gripper. A head of one
gripper is the gantry gripper alone (no rail, no trim): today's machine.

Why slimmer bodies: the gantry gripper's palm is 60 mm across its closing direction, against a
128-cell tray's 35 mm row pitch. The head's modules (models/urdf/head_gripper.urdf) keep its
blades in a 30 x 12 mm palm and open to 28 mm, so that each stays within `body_radius`
(16.3 mm) of its axis at any angle and opening: two neighbours 35 mm apart never meet, whatever
their grasps' angles. Where the row pitch is smaller than the two bodies (200 and 288 cells), the
slots take every other row (HeadLayout.step, with the reason), and a column takes two passes.

Frames: world W (m, rad) for the head's joints and poses; the tray frame T for grasps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from shapely import Polygon, unary_union
from shapely.affinity import rotate, translate

from planning.config import check_positive, require
from planning.gripper import (
    HEAD_URDF_PATH,
    JOINT_NAMES,
    URDF_PATH,
    GripperGeometry,
    JointLimit,
    gripper_geometry,
    joint_limits,
)


@dataclass(frozen=True)
class HeadConfig:
    """A scenario's `head`: how many grippers the carriage carries and how its rail moves
    (SI units). One gripper is today's machine; the rest of the section then does not apply."""

    grippers: int = 1  # grippers on the carriage along the tray's short side (1: the gantry's)
    pitch_range: tuple[float, float] = (0.033, 0.060)  # slot pitch the rail reaches (m)
    trim: float = 0.008  # each gripper's TCP within this (m) of its slot along x and y
    gripper_clearance: float = 0.001  # least distance between two grippers' blades and palms (m)
    rail_velocity: float = 0.5  # pitch change speed (m/s of pitch)
    rail_acceleration: float = 5.0  # pitch change acceleration (m/s^2)
    rail_jerk: float = 100.0  # pitch change jerk (m/s^3)
    trim_velocity: float = 0.2  # trim stage speed along x and y (m/s)
    trim_acceleration: float = 4.0  # trim stage acceleration (m/s^2)
    trim_jerk: float = 100.0  # trim stage jerk (m/s^3)
    blend: bool = True  # the lift runs into the carry and the carry into the place descent
    # without stopping, where every stroke stays at least as high as in the stops' motion
    # (planning.head_motion); False: each stops before the next begins
    flying_speed: float = 0.25  # the carriage's speed (m/s) along x as a head of several
    # passes its camera stops (the views of its grasps, the checks after the lift), every other
    # joint at rest: frames taken on the fly, as a placement machine's vision centres a part
    # without stopping (a 0.4 ms strobed exposure smears 0.1 mm, a pixel of the head camera
    # on the rim, half one of the gripper camera's); 0: it stops for each, held its
    # capture_dwell, as the one gripper always does
    max_tries: int = 8  # grasps tried for one cell of a load (with depth verification each a
    # pair of camera views the whole head waits for): a cell none of them gets is skipped, its
    # gripper stays up; 0: every grasp the selector proposes (the gantry gripper's: no limit)
    camera_carriage: bool = False  # a second carriage on the gantry's x rails, on the far side
    # of the tray from the destination, with a camera per gripper slot on a rail and trims like
    # the head's, takes every view of each load (registration's too) while the head is away
    # (the head keeps its own cameras for the checks after the lift); the columns are then
    # picked from the destination's side outward
    carriage_gap: float = 0.10  # least distance (m) along x between the head's carriage and the
    # camera carriage, room for both carriages' modules (trims, bodies) and the head cameras
    # beside the wrists; at least the two modules' trims and bodies

    def __post_init__(self) -> None:
        require(not isinstance(self.grippers, bool) and 1 <= self.grippers <= 16,
                "head.grippers", f"must be an integer in [1, 16], got {self.grippers}")
        lo, hi = self.pitch_range
        require(0.0 < lo <= hi, "head.pitch_range",
                f"must be (smallest, largest) pitch with 0 < smallest <= largest m, got "
                f"{self.pitch_range}")
        require(math.isfinite(self.trim) and self.trim >= 0.0, "head.trim",
                f"must be >= 0 m, got {self.trim}")
        require(math.isfinite(self.gripper_clearance) and self.gripper_clearance >= 0.0,
                "head.gripper_clearance", f"must be >= 0 m, got {self.gripper_clearance}")
        check_positive(self, "rail_velocity rail_acceleration rail_jerk trim_velocity "
                             "trim_acceleration trim_jerk")
        require(math.isfinite(self.flying_speed) and self.flying_speed >= 0.0,
                "head.flying_speed", f"must be >= 0 m/s (0: stop), got {self.flying_speed}")
        require(isinstance(self.blend, bool), "head.blend",
                f"must be true or false, got {self.blend!r}")
        require(not isinstance(self.max_tries, bool) and isinstance(self.max_tries, int)
                and self.max_tries >= 0, "head.max_tries",
                f"must be an integer >= 0 (0: no limit), got {self.max_tries}")
        require(isinstance(self.camera_carriage, bool), "head.camera_carriage",
                f"must be true or false, got {self.camera_carriage!r}")
        require(not self.camera_carriage or self.grippers > 1, "head.camera_carriage",
                "needs a head of several grippers (head.grippers > 1)")
        reach = 2.0 * (self.trim + body_radius(self.gripper())) if self.camera_carriage else 0.0
        require(math.isfinite(self.carriage_gap) and self.carriage_gap >= reach,
                "head.carriage_gap", f"must be at least {reach:.4f} m (two modules' trims and "
                f"bodies), got {self.carriage_gap}")

    @property
    def multi(self) -> bool:
        """Whether this is a head of several grippers (not the gantry gripper alone)."""
        return self.grippers > 1

    def gripper(self) -> GripperGeometry:
        """The geometry of each of its grippers: the gantry gripper's alone, the head module's
        (models/urdf/head_gripper.urdf) on a head of several."""
        return gripper_geometry(HEAD_URDF_PATH if self.multi else URDF_PATH)


def body_radius(gripper: GripperGeometry) -> float:
    """The largest distance (m) from the TCP axis of any point of the blades (at the largest
    opening) and the palm: the radius of the disc the gripper stays in at any angle."""
    outer = 0.5 * gripper.max_opening + gripper.finger_thickness
    blade = math.hypot(outer, 0.5 * gripper.finger_width)
    palm = math.hypot(0.5 * gripper.palm_size[0], 0.5 * gripper.palm_size[1])
    return max(blade, palm)


def footprint(x: float, y: float, phi: float, w: float, gripper: GripperGeometry) -> Polygon:
    """The xy footprint (world or tray frame, m) of a gripper with its TCP at (x, y), angle phi
    (rad) and opening w (m): its two blade sections and its palm (the parts are vertical boxes,
    so two grippers' bodies meet only where their footprints do)."""
    t, hw = gripper.finger_thickness, 0.5 * gripper.finger_width
    a, b = 0.5 * w, 0.5 * w + t
    px, py = 0.5 * gripper.palm_size[0], 0.5 * gripper.palm_size[1]
    parts = [Polygon([(a, -hw), (b, -hw), (b, hw), (a, hw)]),
             Polygon([(-b, -hw), (-a, -hw), (-a, hw), (-b, hw)]),
             Polygon([(-px, -py), (px, -py), (px, py), (-px, py)])]
    shape = rotate(unary_union(parts), phi, origin=(0.0, 0.0), use_radians=True)
    return translate(shape, x, y)


def footprints_meet(poses: Sequence[Sequence[float] | None], gripper: GripperGeometry,
                    clearance: float) -> list[tuple[int, int, float]]:
    """(i, j, distance m) of every pair of grippers whose footprints (poses (x, y, phi, w) of
    `footprint`, None for a gripper left out) come closer than `clearance` (0: they overlap)."""
    r = body_radius(gripper)
    shapes = [None if p is None else (p, footprint(*p, gripper)) for p in poses]
    out = []
    for i, a in enumerate(shapes):
        for j in range(i + 1, len(shapes)):
            b = shapes[j]
            if a is None or b is None:
                continue
            if math.hypot(a[0][0] - b[0][0], a[0][1] - b[0][1]) >= 2.0 * r + clearance:
                continue
            d = float(a[1].distance(b[1]))
            if d < clearance:
                out.append((i, j, d))
    return out


@dataclass(frozen=True)
class Load:
    """One descent of the head: the tray column `col` and, per gripper slot, the source row it
    is over (None: no cell under it)."""

    col: int
    rows: tuple[int | None, ...]

    def cells(self) -> list[tuple[int, int, int]]:
        """(slot, row, col) of the slots over a cell."""
        return [(i, r, self.col) for i, r in enumerate(self.rows) if r is not None]


class HeadLayout:
    """The head of `config` over a source tray whose rows lie `row_pitch` apart (m, along y)
    and a destination whose rows lie `dest_pitch` apart: the slot step (rows between the cells
    of two neighbouring slots), the pitch at the pick and at the place, and the loads that
    cover the tray. ValueError, naming head.pitch_range, when the rail reaches neither."""

    def __init__(self, config: HeadConfig, row_pitch: float, dest_pitch: float):
        self.config = config
        self.n = config.grippers
        self.gripper = config.gripper()
        self.radius = body_radius(self.gripper)
        need = 2.0 * self.radius + config.gripper_clearance
        lo, hi = config.pitch_range
        self.step = max(1, math.ceil((max(need, lo) - 1e-9) / row_pitch))
        self.pick_pitch = self.step * row_pitch
        self.reason = None if self.step == 1 else (
            f"{'every other row' if self.step == 2 else f'one row in {self.step}'}: two "
            f"grippers need {1e3 * need:.1f} mm (bodies of "
            f"{1e3 * self.radius:.1f} mm radius and {1e3 * config.gripper_clearance:.1f} mm "
            f"apart; the rail's smallest pitch {1e3 * lo:.1f} mm) and the rows are "
            f"{1e3 * row_pitch:.2f} mm apart")
        self.dest_pitch = dest_pitch
        if self.n > 1:
            for what, p in (("the pick", self.pick_pitch), ("the destination", dest_pitch)):
                if not lo - 1e-9 <= p <= hi + 1e-9:
                    raise ValueError(
                        f"head.pitch_range: the rail reaches {1e3 * lo:.1f}-{1e3 * hi:.1f} mm, "
                        f"{what} needs {1e3 * p:.2f} mm")
            require(dest_pitch >= need - 1e-9, "destination.tray_type",
                    f"its rows are {1e3 * dest_pitch:.2f} mm apart, closer than two head "
                    f"grippers ({1e3 * need:.1f} mm)")

    def slot_offset(self, i: int, pitch: float) -> float:
        """Slot i's y (m) from the carriage's at rail pitch `pitch` (m)."""
        return (i - 0.5 * (self.n - 1)) * pitch

    def loads(self, rows: int, cols: int) -> list[Load]:
        """The loads that cover a rows x cols tray, column by column along +x; within a column
        the rows of one residue modulo `step` in blocks of N (the last block may be short)."""
        out = []
        for col in range(cols):
            for start in range(self.step):
                picked = list(range(start, rows, self.step))
                for k in range(0, len(picked), self.n):
                    block = picked[k:k + self.n]
                    out.append(Load(col, tuple(block) + (None,) * (self.n - len(block))))
        return out


@dataclass(frozen=True)
class HeadJoints:
    """The joint vector of a head of n grippers (world frame, m and rad): with one gripper
    planning.gripper.JOINT_NAMES (the gantry); with several the carriage (x, y), the rail's
    pitch, then per gripper its trim (x, y), its stroke z (its TCP height), its angle and its
    two fingers (half the opening each)."""

    n: int

    PER_GRIPPER = ("trim_x", "trim_y", "z", "phi", "finger_left", "finger_right")

    @property
    def names(self) -> tuple[str, ...]:
        if self.n == 1:
            return JOINT_NAMES
        return ("carriage_x", "carriage_y", "rail_pitch") + tuple(
            f"gripper{i}_{k}" for i in range(self.n) for k in self.PER_GRIPPER)

    @property
    def size(self) -> int:
        return 6 if self.n == 1 else 3 + 6 * self.n

    def index(self, i: int, what: str) -> int:
        """The index of gripper i's joint `what` (one of PER_GRIPPER, or x / y / pitch of the
        carriage, which gripper 0 of a one-gripper head owns)."""
        if self.n == 1:
            return {"x": 0, "y": 1, "trim_x": 0, "trim_y": 1, "z": 2, "phi": 3,
                    "finger_left": 4, "finger_right": 5}[what]
        if what in ("x", "y", "pitch"):
            return ("x", "y", "pitch").index(what)
        return 3 + 6 * i + self.PER_GRIPPER.index(what)

    def tcp(self, q: np.ndarray, i: int, layout: HeadLayout | None) -> np.ndarray:
        """Gripper i's joint vector in JOINT_NAMES order (its TCP x, y, z world, phi and its
        fingers) at head joints q (size,) or (T, size)."""
        q = np.asarray(q, dtype=float)
        if self.n == 1:
            return q
        k = 3 + 6 * i
        x = q[..., 0] + q[..., k]
        y = q[..., 1] + (i - 0.5 * (self.n - 1)) * q[..., 2] + q[..., k + 1]
        return np.stack([x, y, q[..., k + 2], q[..., k + 3], q[..., k + 4], q[..., k + 5]],
                        axis=-1)

    def tcps(self, q: np.ndarray) -> np.ndarray:
        """(n, 6): every gripper's tcp(q, i) at once, at head joints (or joint velocities) q
        (size,) (the map is linear)."""
        q = np.asarray(q, dtype=float)
        if self.n == 1:
            return q.reshape(1, 6).copy()
        per = q[3:].reshape(self.n, 6).copy()
        per[:, 0] += q[0]
        per[:, 1] += q[1] + (np.arange(self.n) - 0.5 * (self.n - 1)) * q[2]
        return per

    def limits(self, config: HeadConfig | None = None) -> tuple[JointLimit, ...]:
        """The position (and URDF speed) limits of every joint: the gantry's, the head
        module's stroke, angle and fingers, the rail's pitch range and the trim."""
        if self.n == 1:
            return joint_limits()
        gantry, module = joint_limits(), joint_limits(HEAD_URDF_PATH)
        cfg = config or HeadConfig(grippers=self.n)
        out = [JointLimit("carriage_x", *_bounds(gantry[0])),
               JointLimit("carriage_y", *_bounds(gantry[1])),
               JointLimit("rail_pitch", *cfg.pitch_range, cfg.rail_velocity, 0.0)]
        for i in range(self.n):
            out += [JointLimit(f"gripper{i}_trim_x", -cfg.trim, cfg.trim, cfg.trim_velocity, 0.0),
                    JointLimit(f"gripper{i}_trim_y", -cfg.trim, cfg.trim, cfg.trim_velocity, 0.0)]
            out += [JointLimit(f"gripper{i}_{k}", *_bounds(module[j]))
                    for k, j in zip(self.PER_GRIPPER[2:], range(2, 6), strict=True)]
        return tuple(out)


def _bounds(lim: JointLimit) -> tuple[float, float, float, float]:
    return lim.lower, lim.upper, lim.velocity, lim.effort


@dataclass(frozen=True)
class ViewStop:
    """One stop of a head's cameras (one on each gripper, beside its TCP as the gantry's head
    camera is beside its TCP): the carriage at world (x, y) m and, for each gripper whose
    camera takes a view there, the world (x, y) its TCP stands at (the others untrimmed)."""

    carriage: tuple[float, float]
    tcp: dict[int, tuple[float, float]]


def camera_stops(views: dict[int | None, Sequence[Sequence[float]]], layout: HeadLayout,
                 carriage_y: tuple[float, float]) -> list[ViewStop]:
    """The stops that take `views` ({slot: [TCP (x, y) world of each view of its cell's
    grasps, in order]}; slot None: views any camera may take, each a stop of its own, taken by
    the gripper that keeps the carriage nearest the middle of its y range `carriage_y`, first,
    on a path that ends nearest the slots' first view) with
    every gripper's camera at once: the m-th view of every slot at one stop where the trims
    reach them all, else at a further stop (the grippers turn square to the rail for their
    views, planning.head_motion, where trimmed bodies clear each other)."""
    pitch = layout.pick_pitch
    mid = 0.5 * (carriage_y[0] + carriage_y[1])
    stops = []
    own = {k: list(v) for k, v in views.items() if k is not None and len(v)}
    for x, y in _chained(views.get(None, ()), own[min(own)][0] if own else None):
        slot = min(range(layout.n), key=lambda i: abs(y - layout.slot_offset(i, pitch) - mid))
        stops.append(ViewStop((float(x), float(y) - layout.slot_offset(slot, pitch)),
                              {slot: (float(x), float(y))}))
    for m in range(max((len(v) for v in own.values()), default=0)):
        group: dict[int, tuple[float, float]] = {}
        for slot, v in sorted(own.items()):
            if m >= len(v):
                continue
            target = (float(v[m][0]), float(v[m][1]))
            trial = {**group, slot: target}
            if group and _carriage(trial, layout) is None:
                stops.append(ViewStop(_carriage(group, layout, stops[-1] if stops else None),
                                      group))
                trial = {slot: target}
            group = trial
        if group:
            stops.append(ViewStop(_carriage(group, layout, stops[-1] if stops else None), group))
    return stops


def _chained(points: Sequence[Sequence[float]], end: Sequence[float] | None) -> list:
    """`points` (x, y) in the order a path through them takes that ends nearest `end` (None:
    as given): each, back from the end, the nearest of those left to the one after it."""
    rest = [tuple(p) for p in points]
    if end is None:
        return rest
    chain: list = []
    at = tuple(end)
    while rest:
        k = min(range(len(rest)), key=lambda i: math.dist(rest[i], at))
        at = rest.pop(k)
        chain.insert(0, at)
    return chain


def _carriage(tcp: dict[int, tuple[float, float]], layout: HeadLayout,
              after: ViewStop | None = None) -> tuple[float, float] | None:
    """The carriage's (x, y) that puts each slot's TCP at its target within the trims, None
    when no position does: the middle of what each allows, or, after the stop `after`, the
    allowed position that moves the trims of the slots both stops trim the least (the carriage
    steps by the middle of their steps: the carriage is the faster axis)."""
    trim, pitch = layout.config.trim, layout.pick_pitch
    xs = [x for x, _ in tcp.values()]
    ys = [y - layout.slot_offset(i, pitch) for i, (_, y) in tcp.items()]
    if max(xs) - min(xs) > 2.0 * trim + 1e-12 or max(ys) - min(ys) > 2.0 * trim + 1e-12:
        return None
    shared = [] if after is None else [i for i in tcp if i in after.tcp]
    if not shared:
        return 0.5 * (max(xs) + min(xs)), 0.5 * (max(ys) + min(ys))
    out = []
    for axis, values in ((0, xs), (1, ys)):
        steps = [tcp[i][axis] - after.tcp[i][axis] for i in shared]
        c = after.carriage[axis] + 0.5 * (max(steps) + min(steps))
        out.append(min(max(c, max(values) - trim), min(values) + trim))
    return out[0], out[1]
