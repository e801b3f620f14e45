"""The pick-and-place motion: jerk-limited Ruckig segments over the gantry, wrist and fingers.

Joint space is planning.gripper.JOINT_NAMES: (x, y, z) the tool point (TCP, finger-tip centre)
in the world frame W (m), phi the wrist (grasp) angle (rad), and the two finger joints, each half
the opening w (m). Heights in MotionConfig are TCP heights in the tray frame T; the tray sits at
X_WT = translation p_WT (no rotation), so a tray point p_T is the TCP position p_WT + p_T.

One pick and place is a chain of state-to-state Ruckig segments (the community edition plans no
intermediate waypoints offline; a segment may end at a non-zero velocity):

  rise (only when the start is below the safe height) -> [travel_to_view -> capture ->
  (capture_travel -> capture)*] (stops at the safe height where the head camera takes its
  views, when the verifier needs them) ->
  travel (at the safe height to above the
  cell, rotating to phi and opening to w on the way) -> fast_descent (up to V1, arriving at E =
  canopy top + e_height with z velocity -V2, no stop) -> slow_descent (up to V2 down to the
  insertion depth) -> close -> grip_dwell -> lift (vertical, at lift_speed until the plug has
  left the cell, then lift_free at full speed to the carry height) -> carry (to
  above the place pose) -> place_descent -> open -> release_dwell -> place_rise.

`breakdown(traj)` sums the phases into the cycle's parts (BREAKDOWN: captures, travel, v1, v2,
grip, lift, carry, place, rise), which add up to the trajectory's duration.

Below the source cell's canopy top x, y and phi never move and w moves only while z stands still
(the grip): by segment design, and checked on the result (`check_vertical_approach`). Ruckig
ignores position limits, so every segment's position extrema are checked against the URDF.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
import ruckig

from planning.config import check_positive, from_dict, require
from planning.config import to_dict as _config_to_dict
from planning.gripper import JOINT_NAMES, JointLimit, joint_limits
from planning.pick import PickContract
from planning.world_model import CellGeometry

X, Y, Z, PHI, FL, FR = range(6)
_TOL = 1e-9  # m or rad: what counts as "did not move" and as "on the limit"


@dataclass(frozen=True)
class AxisLimits:
    """Kinematic limits of one axis: m/s, m/s^2, m/s^3 (rad/s, rad/s^2, rad/s^3 for phi)."""

    velocity: float
    acceleration: float
    jerk: float


PlacePose = tuple[float, float, float, float]
"""A place pose in the world: TCP (x, y, z) in m where the plug is released, wrist angle phi."""

_AXES = ("x", "y", "z", "phi", "finger")


@dataclass(frozen=True)
class MotionConfig:
    """Limits and set points of the pick-and-place motion (SI units; heights are TCP, tray frame).

    The axis limits are those of a belt-driven transplanter gantry carrying a light gripper head:
    toothed-belt linear axes are rated for up to 5 m/s and 50 m/s^2 (e.g. Festo's EGC-TB-KF
    data sheet); the gantry's own URDF caps x and y at 1.5 m/s and z at 1.0 m/s, and 15 m/s^2
    (1.5 g, with jerk 300 m/s^3) keeps a plug held by two blades' friction well within its grip.
    Fingers 120 mm long, so at the safe height the palm is far above every leaf and the tips
    clear the tallest canopy.
    """

    x_velocity: float = 1.5  # gantry x maximum speed (m/s)
    x_acceleration: float = 15.0  # gantry x maximum acceleration (m/s^2)
    x_jerk: float = 300.0  # gantry x maximum jerk (m/s^3)
    y_velocity: float = 1.5  # gantry y maximum speed (m/s)
    y_acceleration: float = 15.0  # gantry y maximum acceleration (m/s^2)
    y_jerk: float = 300.0  # gantry y maximum jerk (m/s^3)
    z_velocity: float = 1.0  # gantry z (vertical) maximum speed (m/s)
    z_acceleration: float = 15.0  # gantry z maximum acceleration (m/s^2)
    z_jerk: float = 300.0  # gantry z maximum jerk (m/s^3)
    phi_velocity: float = 10.0  # wrist rotation maximum speed (rad/s)
    phi_acceleration: float = 100.0  # wrist rotation maximum acceleration (rad/s^2)
    phi_jerk: float = 2000.0  # wrist rotation maximum jerk (rad/s^3)
    finger_velocity: float = 0.2  # each finger joint (half the opening) maximum speed (m/s)
    finger_acceleration: float = 4.0  # each finger joint maximum acceleration (m/s^2)
    finger_jerk: float = 100.0  # each finger joint maximum jerk (m/s^3)
    safe_height: float = 0.10  # TCP height for travel over the tray: tips above every canopy
    v1: float = 1.0  # fast descent speed V1 down to point E (m/s; docs/results.md, the sweep)
    v2: float = 0.1  # slow approach speed V2 from E to the insertion depth (m/s)
    e_height: float = 0.005  # point E: where V1 hands over to V2, this far above the canopy top
    fast_clearance: float = 0.0005  # a grasp whose verified finger sweeps keep at least this far
    # (m) from every leaf and stem descends at V1 through the canopy: its point E is e_height
    # above the substrate instead (the tips still enter the substrate at V2); 0: never
    # The insertion depth of the grip: by default the 128-cell standard's (a scenario gives the
    # motion its source tray's contract, transplanter.scenario.Scenario.contract).
    pick: PickContract = field(default_factory=lambda: PickContract().for_tray(128))
    closed_opening: float = 0.010  # opening between the fingers' inner faces when gripping
    lift_height: float = 0.12  # TCP height while carrying: the hanging plug clears every canopy
    lift_speed: float = 0.2  # maximum z speed pulling the plug out of the cell (m/s)
    lift_clear_margin: float = 0.005  # once the plug's bottom is this far above the rim (m), the
    # lift goes on at z_velocity (lift_free; the whole lift is slow when the depth is unknown)
    place_poses_W: tuple[PlacePose, ...] = ((0.60, 0.0, 0.08, 0.0),)  # release poses, world
    release_opening: float = 0.025  # opening the fingers open to at the place pose
    grip_dwell: float = 0.10  # standstill after closing, before the lift (s, may be 0)
    release_dwell: float = 0.05  # standstill after opening, before the rise (s, may be 0)

    def __post_init__(self) -> None:
        check_positive(self, " ".join(f"{a}_{k}" for a in _AXES
                                      for k in ("velocity", "acceleration", "jerk")))
        check_positive(
            self,
            "safe_height v1 v2 e_height closed_opening lift_height lift_speed "
            "release_opening",
        )
        require(self.v2 <= self.v1, "v2", f"must not exceed v1 = {self.v1}, got {self.v2}")
        require(math.isfinite(self.fast_clearance) and self.fast_clearance >= 0.0,
                "fast_clearance", f"must be >= 0 m (0: never), got {self.fast_clearance}")
        require(self.v1 <= self.z_velocity, "v1",
                f"must not exceed z_velocity = {self.z_velocity}, got {self.v1}")
        require(self.lift_speed <= self.z_velocity, "lift_speed",
                f"must not exceed z_velocity = {self.z_velocity}, got {self.lift_speed}")
        require(math.isfinite(self.lift_clear_margin) and self.lift_clear_margin >= 0.0,
                "lift_clear_margin", f"must be >= 0 m, got {self.lift_clear_margin}")
        require(self.lift_height >= self.safe_height, "lift_height",
                f"must be at least safe_height = {self.safe_height}, got {self.lift_height}")
        require(self.grip_dwell >= 0, "grip_dwell", f"must be >= 0, got {self.grip_dwell}")
        require(self.release_dwell >= 0, "release_dwell",
                f"must be >= 0, got {self.release_dwell}")
        require(len(self.place_poses_W) > 0, "place_poses_W", "needs at least one pose")
        for i, pose in enumerate(self.place_poses_W):
            require(len(pose) == 4 and all(math.isfinite(v) for v in pose),
                    f"place_poses_W[{i}]", f"must be 4 finite numbers (x, y, z, phi), got {pose}")

    def axis_limits(self) -> tuple[AxisLimits, ...]:
        """The limits in JOINT_NAMES order (the finger limits twice)."""
        axes = [AxisLimits(*(getattr(self, f"{a}_{k}") for k in ("velocity", "acceleration",
                                                                   "jerk"))) for a in _AXES]
        return (*axes, axes[-1])

    def to_dict(self) -> dict:
        """Plain YAML/JSON-ready dict (motion_config_from_dict reads it back)."""
        return _config_to_dict(self)


def motion_config_from_dict(d: dict | None) -> MotionConfig:
    """A MotionConfig from a mapping (missing keys keep their defaults).

    Raises ValueError naming the field for an unknown key, a wrong type or a value <= 0."""
    return from_dict(MotionConfig, d)


class CellHeights(NamedTuple):
    """The heights of one cell the motion needs: tray frame z (m) of the substrate surface and of
    the highest point of the seedling (the canopy top), and the cell's depth (m; None: unknown),
    which ends the slow part of the lift once the plug has left the cell."""

    substrate_z: float
    canopy_top_z: float
    depth: float | None = None

    @staticmethod
    def from_cell(cell: CellGeometry) -> CellHeights:
        """The heights of a non-empty CellGeometry."""
        if cell.canopy_top_z is None:
            raise ValueError(f"cell ({cell.row}, {cell.col}) is empty: it has no canopy to pick")
        return CellHeights(float(cell.substrate_z), float(cell.canopy_top_z), float(cell.depth))

    @staticmethod
    def approach(cell: CellGeometry, config: MotionConfig) -> CellHeights:
        """The heights a pick in `cell` is planned on: its canopy top, or where none is known (a
        cell that looks empty) the highest from which point E (e_height above it) stays below
        config.safe_height, so that the slow approach starts as high as allowed."""
        if cell.canopy_top_z is not None:
            return CellHeights.from_cell(cell)
        return CellHeights(float(cell.substrate_z), config.safe_height - config.e_height - 1e-3,
                           float(cell.depth))


@dataclass(frozen=True)
class Segment:
    """One state-to-state piece of a trajectory, JOINT_NAMES order.

    name: the phase; t_start, duration: s; q_start, qd_start, q_end, qd_end: the boundary states
    (accelerations are zero there); max_velocity: the per-joint speed limits this segment was
    planned with; trajectory: the Ruckig trajectory (local time from 0), or None for a
    standstill at q_end."""

    name: str
    t_start: float
    duration: float
    q_start: np.ndarray
    qd_start: np.ndarray
    q_end: np.ndarray
    qd_end: np.ndarray
    max_velocity: np.ndarray
    trajectory: ruckig.Trajectory | None = field(default=None, repr=False)

    @property
    def t_end(self) -> float:
        return self.t_start + self.duration

    def at(self, t_local: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at local time t_local in [0, duration]."""
        if self.trajectory is None:
            z = np.zeros_like(self.q_end)
            return self.q_end.copy(), z, z.copy()
        q, qd, qdd = self.trajectory.at_time(t_local)
        return np.array(q), np.array(qd), np.array(qdd)

    def position_extrema(self) -> tuple[np.ndarray, np.ndarray]:
        """(6,) minimum and (6,) maximum position of every joint over the segment."""
        if self.trajectory is None:
            return self.q_end.copy(), self.q_end.copy()
        ext = self.trajectory.position_extrema
        return np.array([b.min for b in ext]), np.array([b.max for b in ext])


class JointTrajectory:
    """A chain of Segments: the desired joint state at any time t (s, from the start).

    Cheap to sample (a bisection and one Ruckig evaluation), so it can feed a simulator's
    desired-state port at every step."""

    def __init__(self, segments: Sequence[Segment]) -> None:
        if not segments:
            raise ValueError("a trajectory needs at least one segment")
        self.segments = tuple(segments)
        self._starts = [s.t_start for s in self.segments]

    @property
    def duration(self) -> float:
        """Total time (s)."""
        return self.segments[-1].t_end

    @property
    def phases(self) -> list[tuple[str, float, float]]:
        """(name, t_start, t_end) of every segment, in order (s)."""
        return [(s.name, s.t_start, s.t_end) for s in self.segments]

    def phase_durations(self) -> dict[str, float]:
        """Duration (s) of every phase by name (a name that occurs twice adds up)."""
        out: dict[str, float] = {}
        for s in self.segments:
            out[s.name] = out.get(s.name, 0.0) + s.duration
        return out

    def phase(self, name: str) -> Segment:
        """The first segment called `name`."""
        for s in self.segments:
            if s.name == name:
                return s
        raise ValueError(f"no phase {name!r}; phases: {', '.join(s.name for s in self.segments)}")

    @property
    def start_q(self) -> np.ndarray:
        return self.segments[0].q_start.copy()

    @property
    def end_q(self) -> np.ndarray:
        """The final joint position (at rest): the start state of the next plan."""
        return self.segments[-1].q_end.copy()

    def _segment_at(self, t: float) -> tuple[Segment, float]:
        t = min(max(t, 0.0), self.duration)
        i = max(bisect.bisect_right(self._starts, t) - 1, 0)
        seg = self.segments[i]
        return seg, min(t - seg.t_start, seg.duration)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd), each (6,) in JOINT_NAMES order, at time t (s; clamped to the duration,
        so before the start and after the end the trajectory rests at its end points)."""
        seg, tl = self._segment_at(float(t))
        q, qd, qdd = seg.at(tl)
        if t < 0.0 or t > self.duration:
            qd[:] = 0.0
            qdd[:] = 0.0
        return q, qd, qdd

    def sample_many(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd), each (N, dof), at the N times ts (s), clamped as in sample()."""
        ts = np.asarray(ts, dtype=float).reshape(-1)
        out = np.zeros((3, ts.size, self.segments[0].q_end.size))
        for k, t in enumerate(ts):
            seg, tl = self._segment_at(float(t))
            if seg.trajectory is None:
                out[0, k] = seg.q_end
            elif 0.0 <= t <= self.duration:
                out[:, k] = seg.trajectory.at_time(tl)
            else:
                out[0, k] = seg.trajectory.at_time(tl)[0]
        return out[0], out[1], out[2]


def concatenate(trajectories: Sequence[JointTrajectory]) -> JointTrajectory:
    """One trajectory that runs the given ones back to back (e.g. home, then picks), each starting
    where the previous one ended (checked to 1e-9 m or rad; all of them start and end at rest)."""
    if not trajectories:
        raise ValueError("concatenate needs at least one trajectory")
    segments: list[Segment] = []
    t = 0.0
    for k, traj in enumerate(trajectories):
        if segments and np.max(np.abs(traj.start_q - segments[-1].q_end)) > _TOL:
            raise ValueError(f"trajectory {k} starts at {traj.start_q}, not where trajectory "
                             f"{k - 1} ends ({segments[-1].q_end})")
        segments += [replace(s, t_start=t + s.t_start) for s in traj.segments]
        t = segments[-1].t_end
    return JointTrajectory(segments)


def split_after(traj: JointTrajectory, phase: str) -> tuple[JointTrajectory, JointTrajectory]:
    """`traj` cut at the end of its phase `phase`: (the part up to it, the rest), each timed
    from 0 (the rest starts where the first part ends, at rest after a dwell)."""
    ends = [i + 1 for i, s in enumerate(traj.segments) if s.name == phase]
    if not ends:
        raise ValueError(f"split_after: the trajectory has no phase {phase!r}")
    k = ends[-1]
    t = traj.segments[k - 1].t_end
    return (JointTrajectory(traj.segments[:k]),
            JointTrajectory([replace(s, t_start=s.t_start - t) for s in traj.segments[k:]]))


BREAKDOWN = {
    "captures": ("capture_travel", "capture", "view_wait"),  # head-camera stops before the
    #                                   pick (or the head waiting for the camera carriage's)
    "travel": ("rise", "travel_to_view", "travel"),  # from the previous release to above the
    #                                                  cell (the return leg, by a first view)
    "v1": ("fast_descent",),  # down to point E at up to V1
    "v2": ("slow_descent",),  # from E to the insertion depth at up to V2
    "grip": ("close", "grip_dwell"),
    "lift": ("lift", "lift_free"),
    "checks": ("check_travel", "check", "gripper_travel", "gripper_check"),  # the pick checked
    #                                   after the lift: over the cell, over the gripper camera
    "carry": ("carry", "reject_travel"),  # to the place (and a broken plug's to the reject
    #                                       bin)
    "place": ("place_descent", "open", "release_dwell", "reject_open"),
    "rise": ("place_rise",),  # after the release, back to the carry height
}
"""The parts of a pick cycle and the trajectory phases each is made of."""

_PART_OF = {phase: part for part, phases in BREAKDOWN.items() for phase in phases}


def breakdown(traj: JointTrajectory) -> dict[str, float]:
    """Seconds of `traj` spent in each part of BREAKDOWN (every key, 0 when absent); they add
    up to traj.duration. A phase no part names is a ValueError."""
    out = dict.fromkeys(BREAKDOWN, 0.0)
    for seg in traj.segments:
        if seg.name not in _PART_OF:
            raise ValueError(f"phase {seg.name!r} belongs to no part of the cycle breakdown")
        out[_PART_OF[seg.name]] += seg.duration
    return out


@dataclass(frozen=True)
class PickInfo:
    """What a pick-and-place plan aimed at (world frame W, m and rad).

    phi: the wrist angle used at the grasp (the grasp's phi or phi + pi, whichever is nearer);
    z_insert, z_e, z_safe, z_carry: TCP heights of the grip, point E, travel and carrying;
    canopy_top_z: the source cell's canopy top; place: the release pose (x, y, z, phi used)."""

    phi: float
    z_insert: float
    z_e: float
    z_safe: float
    z_carry: float
    canopy_top_z: float
    place: tuple[float, float, float, float]


class PickPlaceTrajectory(JointTrajectory):
    """One pick and place (see the module docstring for its phases)."""

    def __init__(self, segments: Sequence[Segment], info: PickInfo) -> None:
        super().__init__(segments)
        self.info = info

    @property
    def pick_cycle_time(self) -> float:
        """Time (s) from leaving the start state (at rest) to being ready for the next pick: at
        rest above the place pose after releasing the plug (the end of place_rise, which is the
        whole trajectory). Planned from the end state of a previous pick (start_q = end_q of the
        last plan), this is the steady-state time per plant of one gripper."""
        return self.phase("place_rise").t_end


def _limit_error(seg: str, i: int, value: float, lim: JointLimit,
                 verb: str = "would reach") -> ValueError:
    side, bound = ("lower", lim.lower) if value < lim.lower else ("upper", lim.upper)
    unit = "rad" if lim.name.endswith(("phi", "rotation")) else "m"
    return ValueError(
        f"{seg}: {lim.name} {verb} {value:.4f} {unit}, beyond its {side} limit "
        f"{bound:.4f} {unit} (allowed [{lim.lower:.4f}, {lim.upper:.4f}])"
    )


def _check_in_limits(seg: str, q: np.ndarray, limits: Sequence[JointLimit],
                     verb: str = "would reach") -> None:
    for i, lim in enumerate(limits):
        if not (lim.lower - _TOL <= q[i] <= lim.upper + _TOL):
            raise _limit_error(seg, i, float(q[i]), lim, verb)


def _check_config_against_urdf(config: MotionConfig, limits: Sequence[JointLimit]) -> None:
    for name, axis, lim in zip(_AXES, config.axis_limits()[:5], limits[:5], strict=True):
        require(axis.velocity <= lim.velocity + _TOL, f"{name}_velocity",
                f"{axis.velocity} exceeds the URDF velocity limit {lim.velocity} of {lim.name}")


class _Planner:
    """Chains Ruckig segments from a start state, checking every one against the joint limits:
    the gantry's six joints, or the `axes` (kinematic limits per joint) of another joint
    vector (a head of several grippers, planning.head_motion)."""

    def __init__(self, q0: np.ndarray, config: MotionConfig, limits: Sequence[JointLimit],
                 axes: Sequence[AxisLimits] | None = None):
        self.config = config
        self.limits = limits
        self.n = len(limits)
        self.otg = ruckig.Ruckig(self.n)
        self.inp = ruckig.InputParameter(self.n)
        axes = config.axis_limits() if axes is None else tuple(axes)
        self.vmax = np.array([a.velocity for a in axes])
        self.inp.max_acceleration = [a.acceleration for a in axes]
        self.inp.max_jerk = [a.jerk for a in axes]
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(self.n)
        self.t = 0.0
        self.segments: list[Segment] = []

    def move(self, name: str, target: np.ndarray, target_qd: np.ndarray | None = None,
             z_speed: float | None = None, z_axes: Sequence[int] = (Z,)) -> None:
        """Append a segment to `target` (arriving at target_qd, default rest); z_speed caps the
        velocity of the vertical joints `z_axes` in this segment."""
        target = np.asarray(target, dtype=float)
        target_qd = (np.zeros(self.n) if target_qd is None
                     else np.asarray(target_qd, dtype=float))
        _check_in_limits(f"{name} target", target, self.limits)
        vmax = self.vmax.copy()
        if z_speed is not None:
            vmax[list(z_axes)] = z_speed
        inp = self.inp
        inp.current_position = self.q.tolist()
        inp.current_velocity = self.qd.tolist()
        inp.current_acceleration = [0.0] * self.n
        inp.target_position = target.tolist()
        inp.target_velocity = target_qd.tolist()
        inp.target_acceleration = [0.0] * self.n
        inp.max_velocity = vmax.tolist()
        traj = ruckig.Trajectory(self.n)
        try:
            result = self.otg.calculate(inp, traj)
        except ruckig.RuckigError as e:
            raise ValueError(f"{name}: Ruckig rejected the segment: {e}") from None
        if result != ruckig.Result.Working:
            raise ValueError(f"{name}: Ruckig found no trajectory ({result})")
        seg = Segment(name, self.t, traj.duration, self.q.copy(), self.qd.copy(), target.copy(),
                      target_qd.copy(), vmax, traj)
        lo, hi = seg.position_extrema()
        for i, lim in enumerate(self.limits):
            if lo[i] < lim.lower - _TOL:
                raise _limit_error(name, i, float(lo[i]), lim)
            if hi[i] > lim.upper + _TOL:
                raise _limit_error(name, i, float(hi[i]), lim)
        self._append(seg)

    def dwell(self, name: str, duration: float) -> None:
        z = np.zeros(self.n)
        self._append(Segment(name, self.t, duration, self.q.copy(), z, self.q.copy(), z,
                             self.vmax.copy()))

    def _append(self, seg: Segment) -> None:
        self.segments.append(seg)
        self.q, self.qd, self.t = seg.q_end.copy(), seg.qd_end.copy(), seg.t_end

    def with_(self, **axes: float) -> np.ndarray:
        """The current position with some axes replaced (x, y, z, phi, w = the opening)."""
        q = self.q.copy()
        for k, v in axes.items():
            if k == "w":
                q[FL] = q[FR] = 0.5 * v
            else:
                q[{"x": X, "y": Y, "z": Z, "phi": PHI}[k]] = v
        return q


def nearest_symmetric_angle(phi: float, current: float, lim: JointLimit) -> float:
    """phi + k pi (a two-finger grasp is symmetric under + pi) nearest to `current` (rad) within
    the wrist limits; ValueError when none is."""
    k0 = math.floor((current - phi) / math.pi)
    options = [phi + k * math.pi for k in range(k0 - 1, k0 + 3)]
    options = [a for a in options if lim.lower - _TOL <= a <= lim.upper + _TOL]
    if not options:
        raise ValueError(
            f"grasp angle {phi:.4f} rad has no equivalent phi + k pi within the {lim.name} "
            f"limits [{lim.lower:.4f}, {lim.upper:.4f}] rad"
        )
    return min(options, key=lambda a: abs(a - current))


def _check_start(q: np.ndarray, limits: Sequence[JointLimit]) -> np.ndarray:
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise ValueError(f"start_q must be 6 finite joint positions {JOINT_NAMES}, got {q}")
    _check_in_limits("start_q", q, limits, verb="=")
    return q


def plan_pick_and_place(
    grasp: Sequence[float],
    cell: CellHeights | Sequence[float],
    start_q: Sequence[float],
    place: int | Sequence[float] = 0,
    config: MotionConfig | None = None,
    *,
    p_WT: Sequence[float],
    limits: Sequence[JointLimit] | None = None,
    captures: Sequence[Sequence[float]] = (),
    capture_dwell: float = 0.0,
    clearance: float | None = None,
    check_stop: Sequence[float] | None = None,
    gripper_stop: Sequence[float] | None = None,
    check_dwell: float = 0.0,
    gripper_dwell: float = 0.0,
) -> PickPlaceTrajectory:
    """Plan one pick and place of a seedling (phases in the module docstring).

    grasp: (x, y, phi, w) in the tray frame (m, rad, m), e.g. a planning.grasp.TrayGrasp;
    cell: (substrate_z, canopy_top_z) of that cell, tray frame (m), e.g. CellHeights.from_cell;
    start_q: (6,) joint positions at rest (the end_q of the previous plan, or home);
    place: an index into config.place_poses_W, an explicit world pose (x, y, z, phi), or a (6,)
    joint vector whose x, y, z, phi are taken (its fingers are not: release_opening applies);
    p_WT: (3,) position of the tray frame in the world (m); limits: the joint limits (default:
    the URDF's); captures: world (x, y) TCP positions (m) where the gantry stops at the safe
    height for capture_dwell s each (head-camera views) before the travel; clearance: the
    verified distance (m) of the grasp's finger sweeps to the nearest leaf or stem (None:
    unknown), which moves point E down to the substrate when it is at least
    config.fast_clearance (MotionConfig); check_stop: the world (x, y) TCP position (m) where the
    gantry stops at the carry height for check_dwell s after the lift (the head camera over the
    emptied cell), gripper_stop: the world (x, y) where it then stops for gripper_dwell s (the
    held plug over the gripper camera), both before the carry (None: no stop). Raises ValueError
    naming the axis, value and limit for an out-of-reach target and naming the quantity for an
    inconsistent cell or grasp.
    """
    config = MotionConfig() if config is None else config
    limits = joint_limits() if limits is None else tuple(limits)
    _check_config_against_urdf(config, limits)
    q0 = _check_start(start_q, limits)
    x_T, y_T, phi_g, w = (float(v) for v in grasp)
    heights = CellHeights(*cell)
    substrate_z, canopy_top_z = float(heights.substrate_z), float(heights.canopy_top_z)
    depth = None if heights.depth is None else float(heights.depth)
    p_WT = np.asarray(p_WT, dtype=float).reshape(3)
    if isinstance(place, int | np.integer):
        if not 0 <= place < len(config.place_poses_W):
            raise ValueError(f"place index {place} is outside 0-{len(config.place_poses_W) - 1}"
                             " (config.place_poses_W)")
        place_pose = config.place_poses_W[int(place)]
    else:
        place_pose = tuple(float(v) for v in place)
        if len(place_pose) == 6:  # a joint vector: its TCP position and wrist angle
            place_pose = place_pose[:4]
        if len(place_pose) != 4 or not all(math.isfinite(v) for v in place_pose):
            raise ValueError(f"place must be an index, a world pose (x, y, z, phi) or a joint "
                             f"vector {JOINT_NAMES}, got {place}")

    if canopy_top_z < substrate_z:
        raise ValueError(f"canopy top z = {canopy_top_z:.4f} m lies below the substrate "
                         f"z = {substrate_z:.4f} m")
    if canopy_top_z + config.e_height >= config.safe_height:
        raise ValueError(
            f"point E (canopy top {canopy_top_z:.4f} m + e_height {config.e_height:.4f} m) is not "
            f"below safe_height {config.safe_height:.4f} m: raise safe_height"
        )
    if not config.closed_opening < w:
        raise ValueError(f"grasp opening w = {w:.4f} m must exceed closed_opening "
                         f"{config.closed_opening:.4f} m")
    if config.pick.insertion_depth is None:
        raise ValueError("motion.pick.insertion_depth is left to the tray standard: plan with "
                         "the contract for the tray (PickContract.for_tray, Scenario.contract)")
    z_off = p_WT[2]
    z_safe = z_off + config.safe_height
    z_carry = z_off + config.lift_height
    fast = (config.fast_clearance > 0.0 and clearance is not None
            and clearance >= config.fast_clearance)
    z_e = z_off + (substrate_z if fast else canopy_top_z) + config.e_height
    z_insert = z_off + substrate_z - config.pick.insertion_depth
    x_W, y_W = p_WT[0] + x_T, p_WT[1] + y_T
    if place_pose[2] > z_carry:
        raise ValueError(f"place pose z = {place_pose[2]:.4f} m lies above the carry height "
                         f"{z_carry:.4f} m (p_WT z + lift_height)")

    p = _Planner(q0, config, limits)
    phi = nearest_symmetric_angle(phi_g, q0[PHI], limits[PHI])
    _capture_stops(p, captures, z_safe, capture_dwell)
    p.move("travel", p.with_(x=x_W, y=y_W, z=z_safe, phi=phi, w=w))
    down_v2 = np.zeros(6)
    down_v2[Z] = -config.v2
    p.move("fast_descent", p.with_(z=z_e), target_qd=down_v2, z_speed=config.v1)
    p.move("slow_descent", p.with_(z=z_insert), z_speed=config.v2)
    p.move("close", p.with_(w=config.closed_opening))
    p.dwell("grip_dwell", config.grip_dwell)
    # The plug's bottom (the cell's, at the grip) leaves the rim lift_clear_margin below z_clear.
    z_clear = None if depth is None else z_insert + depth + config.lift_clear_margin
    if z_clear is not None and z_clear < z_carry - _TOL:
        up = np.zeros(6)
        up[Z] = config.lift_speed
        p.move("lift", p.with_(z=z_clear), target_qd=up, z_speed=config.lift_speed)
        p.move("lift_free", p.with_(z=z_carry))
    else:
        p.move("lift", p.with_(z=z_carry), z_speed=config.lift_speed)
    if check_stop is not None:
        p.move("check_travel", p.with_(x=float(check_stop[0]), y=float(check_stop[1])))
        p.dwell("check", check_dwell)
    if gripper_stop is not None:
        p.move("gripper_travel", p.with_(x=float(gripper_stop[0]), y=float(gripper_stop[1])))
        p.dwell("gripper_check", gripper_dwell)
    place_phi = nearest_symmetric_angle(place_pose[3], phi, limits[PHI])
    p.move("carry", p.with_(x=place_pose[0], y=place_pose[1], phi=place_phi))
    p.move("place_descent", p.with_(z=place_pose[2]), z_speed=config.v1)
    p.move("open", p.with_(w=config.release_opening))
    p.dwell("release_dwell", config.release_dwell)
    p.move("place_rise", p.with_(z=z_carry))

    info = PickInfo(phi, float(z_insert), float(z_e), float(z_safe), float(z_carry),
                    float(z_off + canopy_top_z),
                    (place_pose[0], place_pose[1], place_pose[2], place_phi))
    traj = PickPlaceTrajectory(p.segments, info)
    check_vertical_approach(traj, info.canopy_top_z, z_safe)
    # Ruckig may rise a little first when E is close below the start, but must never pass
    # below E faster than V2.
    if traj.phase("fast_descent").position_extrema()[0][Z] < z_e - _TOL:
        raise ValueError(f"fast_descent passes below point E (z = {z_e:.4f} m)")
    return traj


def check_vertical_approach(traj: JointTrajectory, canopy_top_z_W: float,
                            safe_z_W: float) -> None:
    """Check, exactly from every segment's position extrema, that the approach is vertical:

    1. in any segment that goes below the canopy top (world z, m), x, y and phi do not move, and
       the opening moves only while z stands still (the grip and the release);
    2. any segment that moves x, y or phi stays at or above the safe travel height safe_z_W.
    Raises ValueError naming the segment and the axis."""
    for seg in traj.segments:
        lo, hi = seg.position_extrema()
        span = hi - lo
        moves_xyphi = [JOINT_NAMES[i] for i in (X, Y, PHI) if span[i] > _TOL]
        if lo[Z] < canopy_top_z_W - _TOL:
            if moves_xyphi:
                raise ValueError(
                    f"{seg.name}: {', '.join(moves_xyphi)} move while the TCP is below the "
                    f"canopy top (z down to {lo[Z]:.4f} m < {canopy_top_z_W:.4f} m)"
                )
            if max(span[FL], span[FR]) > _TOL and span[Z] > _TOL:
                raise ValueError(f"{seg.name}: the opening changes while z moves below the "
                                 f"canopy top ({canopy_top_z_W:.4f} m)")
        if moves_xyphi and lo[Z] < safe_z_W - _TOL:
            raise ValueError(
                f"{seg.name}: {', '.join(moves_xyphi)} move below the safe travel height "
                f"(z down to {lo[Z]:.4f} m < {safe_z_W:.4f} m)"
            )


def _capture_stops(p: _Planner, captures: Sequence[Sequence[float]], z_safe: float,
                   dwell: float) -> None:
    """Rise to z_safe if below it, then stop at each capture point (x, y world) for `dwell` s."""
    if dwell < 0 or not math.isfinite(dwell):
        raise ValueError(f"capture_dwell must be a finite value >= 0 s, got {dwell}")
    if p.q[Z] < z_safe - _TOL:
        p.move("rise", p.with_(z=z_safe))
    for k, (x, y) in enumerate(captures):
        # The first leg is the return from the last release, to the first view.
        p.move("capture_travel" if k else "travel_to_view",
               p.with_(x=float(x), y=float(y), z=z_safe))
        p.dwell("capture", dwell)


def plan_captures(start_q: Sequence[float], captures: Sequence[Sequence[float]],
                  capture_dwell: float, config: MotionConfig | None = None, *,
                  p_WT: Sequence[float], limits: Sequence[JointLimit] | None = None
                  ) -> JointTrajectory:
    """The head-camera stops of a cell that gets no pick (its views were taken, no grasp
    passed): from rest at start_q, as plan_pick_and_place makes them before a pick."""
    config = MotionConfig() if config is None else config
    limits = joint_limits() if limits is None else tuple(limits)
    _check_config_against_urdf(config, limits)
    if not len(captures):
        raise ValueError("plan_captures needs at least one capture point")
    p = _Planner(_check_start(start_q, limits), config, limits)
    _capture_stops(p, captures, float(np.asarray(p_WT, dtype=float).reshape(3)[2])
                   + config.safe_height, capture_dwell)
    return JointTrajectory(p.segments)


def plan_move(q_from: Sequence[float], q_to: Sequence[float], config: MotionConfig | None = None,
              *, name: str = "move", limits: Sequence[JointLimit] | None = None) -> JointTrajectory:
    """A plain jerk-limited joint move from rest at q_from to rest at q_to (e.g. to home), all
    axes time-synchronised. No collision awareness: the caller picks collision-free end points
    (for example both above the safe height). Limits checked as in plan_pick_and_place."""
    config = MotionConfig() if config is None else config
    limits = joint_limits() if limits is None else tuple(limits)
    _check_config_against_urdf(config, limits)
    p = _Planner(_check_start(q_from, limits), config, limits)
    q_to = np.asarray(q_to, dtype=float).reshape(-1)
    if q_to.shape != (6,) or not np.all(np.isfinite(q_to)):
        raise ValueError(f"q_to must be 6 finite joint positions {JOINT_NAMES}, got {q_to}")
    p.move(name, q_to)
    return JointTrajectory(p.segments)
