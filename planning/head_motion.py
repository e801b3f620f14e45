"""The motion of one load of a head: jerk-limited Ruckig segments over every joint of the head.

A load (planning.head: the grippers over one tray column's cells) is one chain of state-to-state
segments over the head's joint vector (planning.head.HeadJoints), each segment time-synchronised
over every joint, with the phases of a single pick (planning.motion):

  rise (from below the safe height) -> [travel_to_view -> capture -> (capture_travel ->
  capture)*] (the head camera's views of the load's cells) -> travel (carriage over the column,
  the rail at the pick pitch, each gripper trimmed to its grasp point, turned to its angle and
  opened to its opening; a gripper left out of the load turns to 0 and re-centres) ->
  fast_descent (each picking gripper's stroke down to its own point E, arriving there at -V2)
  -> slow_descent (each to its insertion depth) -> close -> grip_dwell -> lift, lift_free (every
  stroke by the same amount, so that the grippers and the plants they hold keep their places
  relative to each other: slowly until the deepest plug has left its cell, then to the carry
  height, the grippers that stay up with them) -> carry (the carriage over the destination
  column, the rail spread to its pitch) -> place_descent -> open -> release_dwell -> place_rise
  (the grippers that released, back to the carry height).

With one gripper the joint vector is the gantry's and the chain is planning.motion's
plan_pick_and_place (same segments, same times: tests/test_head.py). Every segment is checked
against the joint limits; every phase that moves a gripper sideways stays at the safe height,
and below its cell's canopy top a gripper's TCP and angle stand still (check_head_approach);
the travel and the carry are sampled for two grippers' bodies meeting (planning.head.
footprints_meet), a ValueError naming them (GrippersMeet).

Frames taken passing (a head of several, head.flying_speed > 0): the head does not stop for
its cameras. Each move to a camera stop (the views before the travel, the checks after the
lift) ends there with the carriage passing at flying_speed along x towards what comes next and
every other joint at rest, the frame taken at that instant; no capture dwell (the move to a
view is named capture_travel, the first travel_to_view; the checks' moves are named check and
gripper_check, for their captures). LoadInfo.views counts a load's stops either way.

Blends (a head of several, head.blend): where a stop between two phases keeps nothing safe, the
head does not stop. The free lift runs into the carry and the carry into the place descent
(_blended_carry): every stroke moves alike from the lift to the descent, so that the grippers
and the plants they hold keep their heights relative to each other, and none moves sideways
below its height in the stopping carry (the carry's exact position extrema); into the place
descent only when every gripper releases, where a gripper that stays up would otherwise sink
relative to its neighbours' plants. A load's rise after its release ends at the carry height
still rising (rise_on), and the next load's travel starts from there: sideways from the carry
height on, as after a stop there. Whatever fails those checks or a joint limit is planned with
the stops instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planning.gripper import JointLimit
from planning.head import HeadConfig, HeadJoints, HeadLayout, ViewStop, footprints_meet
from planning.motion import (
    AxisLimits,
    CellHeights,
    JointTrajectory,
    MotionConfig,
    _capture_stops,
    _Planner,
    nearest_symmetric_angle,
)

_TOL = 1e-9
SAMPLE_DT = 0.01
"""Seconds between the samples of a travel or carry checked for grippers meeting."""


class GrippersMeet(ValueError):
    """Two grippers' bodies would come too close in a segment: the pair (i, k), i < k."""

    def __init__(self, message: str, pair: tuple[int, int]) -> None:
        super().__init__(message)
        self.pair = pair


@dataclass(frozen=True)
class Grip:
    """What one gripper of a load does (world frame, m and rad): its grasp (x, y TCP, phi, w
    the opening), the heights of its cell (tray frame, planning.motion.CellHeights), the
    verified clearance of its sweeps (None: unknown; planning.motion's fast approach), the
    opening it closes to, and its release pose (x, y, z TCP, phi)."""

    grasp: tuple[float, float, float, float]
    heights: CellHeights
    place: tuple[float, float, float, float]
    closed: float
    clearance: float | None = None


PLACE, EMPTY, REJECT = "place", "empty", "reject"
"""What a picking gripper does after its load's checks (plan_load's `after`): releases at its
place; holds nothing (its plug stayed in its cell or fell) and opens where it stands, up; holds
a broken plug, up, and opens it over the reject bin."""


@dataclass(frozen=True)
class LoadChecks:
    """The stops at which a load's picks are checked after the lift (planning.pick_check), at
    the carry height: `cell`, where the picking grippers' head cameras look into their emptied
    cells; `gripper`, where the plugs they hold stand over the gripper cameras (none: no
    gripper holds one after the cell check), each a ViewStop (one gripper: its carriage is the
    TCP's world (x, y) m), held cell_dwell and gripper_dwell s."""

    cell: tuple[ViewStop, ...]
    gripper: tuple[ViewStop, ...]
    cell_dwell: float
    gripper_dwell: float


@dataclass(frozen=True)
class LoadInfo:
    """What a load's plan aimed at: per slot the wrist angle at the grip, the TCP heights of
    the grip and point E (world, m; None for a gripper that stays up), the carry height, the
    camera views before it."""

    phi: tuple[float | None, ...]
    z_insert: tuple[float | None, ...]
    z_e: tuple[float | None, ...]
    z_carry: float
    views: int = 0  # the camera stops (or passes, planning.head's HeadConfig.flying_speed)


class LoadTrajectory(JointTrajectory):
    """One load (see the module docstring) with its LoadInfo."""

    def __init__(self, segments, info: LoadInfo, joints: HeadJoints) -> None:
        super().__init__(segments)
        self.info = info
        self.joints = joints

    @property
    def pick_cycle_time(self) -> float:
        """Time (s) from the start to the end of the rise after the release: the load's cycle
        (its whole duration)."""
        return self.duration


def axis_limits(joints: HeadJoints, motion: MotionConfig, head: HeadConfig
                ) -> tuple[AxisLimits, ...]:
    """The kinematic limits of every head joint: the gantry's axes for the carriage, the rail's
    for the pitch, the trim stage's, the motion's z, wrist and finger limits for each gripper."""
    axes = motion.axis_limits()
    if joints.n == 1:
        return axes
    rail = AxisLimits(head.rail_velocity, head.rail_acceleration, head.rail_jerk)
    trim = AxisLimits(head.trim_velocity, head.trim_acceleration, head.trim_jerk)
    return (axes[0], axes[1], rail) + (trim, trim, *axes[2:]) * joints.n


def rest_q(joints: HeadJoints, layout: HeadLayout | None, tcp: Sequence[float]) -> np.ndarray:
    """The head at rest with its carriage (or its one gripper) at the TCP joints `tcp` (x, y, z,
    phi, finger, finger: every gripper at that height and angle, untrimmed, open as far as
    that or its own fingers go; the rail at the pick pitch)."""
    tcp = np.asarray(tcp, dtype=float)
    if joints.n == 1:
        return tcp.copy()
    q = np.zeros(joints.size)
    q[:2] = tcp[:2]
    q[2] = layout.pick_pitch
    for i in range(joints.n):
        q[joints.index(i, "z"):joints.index(i, "z") + 4] = tcp[2:]
    upper = np.array([lim.upper for lim in joints.limits(layout.config)])
    return np.minimum(q, upper)


class _Head:
    """A _Planner over a head's joints with the head's named targets."""

    def __init__(self, q0, joints: HeadJoints, layout: HeadLayout | None, motion: MotionConfig,
                 head: HeadConfig, qd0=None, limits: Sequence[JointLimit] | None = None):
        self.j, self.layout = joints, layout
        self.p = _Planner(q0, motion, joints.limits(head) if limits is None else limits,
                          axis_limits(joints, motion, head))
        if qd0 is not None:
            self.p.qd = np.asarray(qd0, dtype=float).copy()
        self.z_axes = [joints.index(i, "z") for i in range(joints.n)]

    def set(self, q: np.ndarray, i: int, what: str, value: float) -> None:
        q[self.j.index(i, what)] = value

    def opening(self, q: np.ndarray, i: int, w: float) -> None:
        self.set(q, i, "finger_left", 0.5 * w)
        self.set(q, i, "finger_right", 0.5 * w)

    def carriage(self, q: np.ndarray, x: float, y: float, pitch: float | None) -> None:
        q[0], q[1] = x, y
        if self.j.n > 1:
            q[2] = pitch

    def trim(self, q: np.ndarray, i: int, x: float, y: float, carriage_y: float, pitch: float
             ) -> None:
        """Gripper i's trim so that its TCP stands at world (x, y), the carriage's x and y
        being q[0] and carriage_y at rail pitch `pitch` (nothing with one gripper)."""
        if self.j.n > 1:
            self.set(q, i, "trim_x", x - q[0])
            self.set(q, i, "trim_y", y - carriage_y - self.layout.slot_offset(i, pitch))


def plan_load(joints: HeadJoints, layout: HeadLayout | None, start_q: Sequence[float],
              grips: Sequence[Grip | None], carriage_pick: Sequence[float],
              carriage_place: Sequence[float], motion: MotionConfig, head: HeadConfig, *,
              p_WT: Sequence[float], captures: Sequence[Sequence[float]] = (),
              capture_dwell: float = 0.0, start_qd: Sequence[float] | None = None,
              rise_on: bool = False, checks: LoadChecks | None = None,
              after: dict[int, str] | None = None,
              reject: Sequence[float] | None = None, wait: float = 0.0) -> LoadTrajectory:
    """The load of `grips` (one per slot, None: that gripper stays up) from the head at
    start_q (joints.size,), moving at start_qd (default at rest: the previous load's rise going
    on, `rise_on`): the carriage at world (x, y) carriage_pick over the cells (the
    grippers trimmed from there to their grasp points, the rail at layout.pick_pitch), then at
    carriage_place over the destination (the rail at layout.dest_pitch); captures: the camera
    stops before the travel, capture_dwell s each: with one gripper its TCP's (x, y) world at
    each (the head camera beside it), with several planning.head.ViewStops (a camera beside
    each gripper's TCP).
    With one gripper carriage_pick and carriage_place are its grasp point and release point.
    rise_on (a head of several, head.blend): the rise after the release ends at the carry height
    still rising, for the next load's travel to go on from (come_to_rest ends the last load).
    checks: the stops after the lift at which the picks are checked (LoadChecks: check_travel,
    check, gripper_travel, gripper_check; no blend into the carry then); after: what each
    picking gripper does once checked ({slot: PLACE, EMPTY or REJECT}, default PLACE): only
    those that PLACE descend and release, those EMPTY open with them at the carry height, and
    after the release the carriage moves to world (x, y) `reject` (reject_travel), where those
    that REJECT open (reject_open).
    wait: seconds the head stands at start_q (at rest) before anything moves (view_wait: the
    camera carriage taking the load's views, head.camera_carriage).
    ValueError naming the joint, the phase or the grippers for a motion out of reach, a point E
    not below the safe height, or two grippers that would meet."""
    g = _Head(np.asarray(start_q, dtype=float), joints, layout, motion, head, start_qd)
    p, j = g.p, joints
    if wait > 0.0:
        if np.any(p.qd):
            raise ValueError("plan_load: a head that waits starts at rest")
        p.dwell("view_wait", wait)
    picking = [i for i, grip in enumerate(grips) if grip is not None]
    if not picking:
        raise ValueError("plan_load: no gripper of the load picks")
    p_WT = np.asarray(p_WT, dtype=float).reshape(3)
    z_off = float(p_WT[2])
    z_safe, z_carry = z_off + motion.safe_height, z_off + motion.lift_height
    if motion.pick.insertion_depth is None:
        raise ValueError("motion.pick.insertion_depth is left to the tray standard")
    pitch_pick = None if layout is None else layout.pick_pitch
    pitch_place = None if layout is None else layout.dest_pitch

    z_ins, z_e, phis = [None] * j.n, [None] * j.n, [None] * j.n
    for i in picking:
        grip = grips[i]
        h = grip.heights
        if h.canopy_top_z + motion.e_height >= motion.safe_height:
            raise ValueError(f"gripper {i}: point E (canopy top {h.canopy_top_z:.4f} m + "
                             f"e_height {motion.e_height:.4f} m) is not below safe_height "
                             f"{motion.safe_height:.4f} m")
        if not grip.closed < grip.grasp[3]:
            raise ValueError(f"gripper {i}: opening {grip.grasp[3]:.4f} m must exceed the "
                             f"closed opening {grip.closed:.4f} m")
        fast = (motion.fast_clearance > 0.0 and grip.clearance is not None
                and grip.clearance >= motion.fast_clearance)
        z_e[i] = z_off + (h.substrate_z if fast else h.canopy_top_z) + motion.e_height
        z_ins[i] = z_off + h.substrate_z - motion.pick.insertion_depth
        phis[i] = nearest_symmetric_angle(grip.grasp[2], float(p.q[j.index(i, "phi")]),
                                          p.limits[j.index(i, "phi")])

    views = _views(g, captures, z_safe, capture_dwell, head,
                   {i: (phis[i], grips[i].grasp[3]) for i in picking}, then_x=carriage_pick[0])
    target = p.q.copy()
    g.carriage(target, *carriage_pick[:2], pitch_pick)
    for i in range(j.n):
        self_z = j.index(i, "z")
        target[self_z] = z_safe
        grip = grips[i]
        if grip is None:
            if j.n > 1:  # a gripper left out turns square and re-centres on its slot
                g.set(target, i, "phi", nearest_symmetric_angle(
                    0.0, float(p.q[j.index(i, "phi")]), p.limits[j.index(i, "phi")]))
                g.set(target, i, "trim_x", 0.0)
                g.set(target, i, "trim_y", 0.0)
            continue
        g.trim(target, i, p_WT[0] + grip.grasp[0], p_WT[1] + grip.grasp[1], carriage_pick[1],
               pitch_pick or 0.0)
        g.set(target, i, "phi", phis[i])
        g.opening(target, i, grip.grasp[3])
    _move_apart(g, "travel", target, head)

    down = np.zeros(j.size)
    target = p.q.copy()
    for i in picking:
        target[j.index(i, "z")] = z_e[i]
        down[j.index(i, "z")] = -motion.v2
    p.move("fast_descent", target, target_qd=down, z_speed=motion.v1, z_axes=g.z_axes)
    lo = p.segments[-1].position_extrema()[0]
    for i in picking:
        if lo[j.index(i, "z")] < z_e[i] - _TOL:
            raise ValueError(f"fast_descent: gripper {i} passes below its point E "
                             f"(z = {z_e[i]:.4f} m)")
    target = p.q.copy()
    for i in picking:
        target[j.index(i, "z")] = z_ins[i]
    p.move("slow_descent", target, z_speed=motion.v2, z_axes=g.z_axes)
    target = p.q.copy()
    for i in picking:
        g.opening(target, i, grips[i].closed)
    p.move("close", target)
    p.dwell("grip_dwell", motion.grip_dwell)

    # Every stroke rises by the same amount: slowly until the deepest plug (its bottom the
    # cell's, at the grip) is lift_clear_margin above its rim, then freely until the lowest
    # picking gripper reaches the carry height.
    depths = [grips[i].heights.depth for i in picking]
    rise_slow = (None if any(d is None for d in depths)
                 else max(depths) + motion.lift_clear_margin)
    lowest = min(z_ins[i] for i in picking)
    if rise_slow is not None and lowest + rise_slow < z_carry - _TOL:
        up = np.zeros(j.size)
        up[g.z_axes] = motion.lift_speed
        p.move("lift", p.q + _on(g.z_axes, rise_slow, j.size), target_qd=up,
               z_speed=motion.lift_speed, z_axes=g.z_axes)
        lift_free = p.q + _on(g.z_axes, z_carry - lowest - rise_slow, j.size)
    else:
        p.move("lift", p.q + _on(g.z_axes, z_carry - lowest, j.size), z_speed=motion.lift_speed,
               z_axes=g.z_axes)
        lift_free = None

    if checks is not None:
        if lift_free is not None:
            p.move("lift_free", lift_free)
            lift_free = None
        route = [(stop, travel, dwell, seconds, pitch)
                 for stops, travel, dwell, seconds, pitch in (
                     (checks.cell, "check_travel", "check", checks.cell_dwell, pitch_pick),
                     (checks.gripper, "gripper_travel", "gripper_check",
                      checks.gripper_dwell, pitch_place))
                 for stop in stops]
        for k, (stop, travel, dwell, seconds, pitch) in enumerate(route):
            target = p.q.copy()
            g.carriage(target, *stop.carriage, pitch)
            for i, (x, y) in stop.tcp.items():
                g.trim(target, i, x, y, stop.carriage[1], pitch or 0.0)
            ahead = route[k + 1][0].carriage[0] if k + 1 < len(route) else carriage_place[0]
            qd = _passing(g, head, stop.carriage[0], ahead)
            # Passing: the move is named for its capture (the frames taken at its end).
            p.move(travel if qd is None else dwell, target, target_qd=qd)
            check_meeting(p.segments[-1], j, layout, head)
            if qd is None:
                p.dwell(dwell, seconds)
    fate = {i: (after or {}).get(i, PLACE) for i in picking}
    placing = [i for i in picking if fate[i] == PLACE]
    opening = [i for i in picking if fate[i] != REJECT]
    rejecting = [i for i in picking if fate[i] == REJECT]
    if rejecting and reject is None:
        raise ValueError(f"plan_load: grippers {rejecting} reject their plugs, no reject point")

    target = lift_free.copy() if lift_free is not None else p.q.copy()
    g.carriage(target, *carriage_place[:2], pitch_place)
    for i in picking:
        place = grips[i].place
        if place[2] > z_carry + _TOL:
            raise ValueError(f"gripper {i}: place pose z = {place[2]:.4f} m lies above "
                             f"the carry height {z_carry:.4f} m")
        g.trim(target, i, place[0], place[1], carriage_place[1], pitch_place or 0.0)
        g.set(target, i, "phi", nearest_symmetric_angle(place[3], phis[i],
                                                        p.limits[j.index(i, "phi")]))
    place = target.copy()
    for i in placing:
        place[j.index(i, "z")] = grips[i].place[2]
    if not placing:  # nothing to release: the empty grippers open where they stand
        target = p.q.copy()
        for i in opening:
            g.opening(target, i, grips[i].grasp[3])
        if opening:
            p.move("open", target)
    elif not (head.blend and j.n > 1 and lift_free is not None
              and _blended_carry(g, lift_free, target, place, len(picking) == j.n, head)):
        if lift_free is not None:
            p.move("lift_free", lift_free)
        p.move("carry", target)
        check_meeting(p.segments[-1], j, layout, head)
        p.move("place_descent", place, z_speed=motion.v1, z_axes=g.z_axes)
    if placing:
        target = p.q.copy()
        for i in opening:
            g.opening(target, i, grips[i].grasp[3])
        p.move("open", target)
        p.dwell("release_dwell", motion.release_dwell)
        # Only the grippers that released rise back to the carry height: those that stayed
        # up stay above the destination's plants until the next travel.
        target = p.q.copy()
        for i in placing:
            target[j.index(i, "z")] = z_carry
        p.move("place_rise", target, target_qd=_rising(
            g, target, placing, rise_on and head.blend and not rejecting))
    if rejecting:  # the carriage alone moves: the grippers keep their places to each other
        target = p.q.copy()
        g.carriage(target, *reject[:2], pitch_place)
        p.move("reject_travel", target)
        target = p.q.copy()
        for i in rejecting:
            g.opening(target, i, grips[i].grasp[3])
        p.move("reject_open", target)

    traj = LoadTrajectory(p.segments, LoadInfo(tuple(phis), tuple(z_ins), tuple(z_e),
                                               z_carry, views), j)
    canopy = [None if grips[i] is None else z_off + grips[i].heights.canopy_top_z
              for i in range(j.n)]
    check_head_approach(traj, j, canopy, z_safe)
    return traj


def plan_head_captures(joints: HeadJoints, layout: HeadLayout | None, start_q: Sequence[float],
                       captures: Sequence[Sequence[float]], capture_dwell: float,
                       motion: MotionConfig, head: HeadConfig, *, p_WT: Sequence[float],
                       start_qd: Sequence[float] | None = None) -> LoadTrajectory:
    """The camera stops of a load that picks nothing (its views were taken, no grasp passed):
    from start_q (moving at start_qd, default at rest), as plan_load makes them (with one
    gripper planning.motion's plan_captures); its LoadInfo names no grip, the travel height
    as its carry height."""
    if not len(captures):
        raise ValueError("plan_head_captures needs at least one capture point")
    g = _Head(np.asarray(start_q, dtype=float), joints, layout, motion, head, start_qd)
    z_safe = float(np.asarray(p_WT, dtype=float).reshape(3)[2]) + motion.safe_height
    views = _views(g, captures, z_safe, capture_dwell, head)
    none = (None,) * joints.n
    return LoadTrajectory(g.p.segments, LoadInfo(none, none, none, z_safe, views), joints)


def plan_carriage_views(joints: HeadJoints, layout: HeadLayout, start_q: Sequence[float],
                        stops: Sequence[ViewStop], capture_dwell: float, motion: MotionConfig,
                        head: HeadConfig, *, p_WT: Sequence[float], park_x: float,
                        limits: Sequence[JointLimit]) -> LoadTrajectory:
    """The camera carriage's (head.camera_carriage) part in one load: a head of cameras (the
    head's joint vector, `limits` its joints', its strokes standing at the travel height, its
    wrists and fingers at rest) from rest at start_q through `stops` as a head takes its views
    (their frames taken passing towards what comes next), then its carriage to world x park_x
    m (carriage_park), out of the head's way; LoadInfo.views counts the stops."""
    g = _Head(np.asarray(start_q, dtype=float), joints, layout, motion, head, limits=limits)
    z_safe = float(np.asarray(p_WT, dtype=float).reshape(3)[2]) + motion.safe_height
    views = _views(g, stops, z_safe, capture_dwell, head, then_x=park_x) if len(stops) else 0
    target = g.p.q.copy()
    target[0] = park_x
    if abs(target[0] - g.p.q[0]) > _TOL or np.any(g.p.qd):
        g.p.move("carriage_park", target)
    elif not g.p.segments:  # it stays where it stands
        g.p.dwell("carriage_park", 0.0)
    none = (None,) * joints.n
    return LoadTrajectory(g.p.segments, LoadInfo(none, none, none, z_safe, views), joints)


def _passing(g: _Head, head: HeadConfig, x: float, ahead: float | None) -> np.ndarray | None:
    """The joint velocities a head of several passes a camera stop at, carriage x `x`, on its
    way to x `ahead`: head.flying_speed along x towards it, every other joint at rest; None
    (a stop) with one gripper, flying_speed 0, or nothing ahead."""
    if g.j.n == 1 or head.flying_speed <= 0.0 or ahead is None or abs(ahead - x) <= _TOL:
        return None
    qd = np.zeros(g.j.size)
    qd[0] = math.copysign(head.flying_speed, ahead - x)
    return qd


def _views(g: _Head, captures, z_safe: float, dwell: float, head: HeadConfig,
           grasps: dict[int, tuple[float, float]] | None = None,
           then_x: float | None = None) -> int:
    """The camera stops before a load: with one gripper planning.motion's (the TCP at each
    (x, y)); with several each a ViewStop (the carriage there, the grippers whose cameras take
    a view trimmed to them, the others re-centred on the way to the first stop and then left
    as they are), every travel checked for grippers meeting.
    The picking grippers (`grasps`: {slot: (wrist angle rad, opening m) at the grip}) turn and
    open to their grasps on the way where that keeps every pair of bodies apart over the
    travel (the cameras ride beside the wrists: turning moves no view), so that only the
    trims and the carriage move after the last stop; elsewhere every gripper stands square to
    the rail. Every stroke comes to the travel height on the way to the first stop.
    With head.flying_speed the head passes each stop on its way to the next (then_x: the
    carriage's x after the last, None: it stops there), the frames taken passing: the moves
    end at the stops (each named capture_travel, the first travel_to_view), no dwell.
    Returns the number of stops."""
    if g.j.n == 1:
        _capture_stops(g.p, captures, z_safe, dwell)
        return len(captures)
    p = g.p
    if dwell < 0 or not np.isfinite(dwell):
        raise ValueError(f"capture_dwell must be a finite value >= 0 s, got {dwell}")
    if min(p.q[g.z_axes]) < z_safe - _TOL:
        target = p.q.copy()
        target[g.z_axes] = np.maximum(target[g.z_axes], z_safe)
        p.move("rise", target, z_axes=g.z_axes)
    pitch = g.layout.pick_pitch
    for k, stop in enumerate(captures):
        name = "capture_travel" if k else "travel_to_view"
        target = p.q.copy()
        # Every stroke at the travel height from the first stop on: one a load left up over
        # the destination comes down on the way rather than after the last view.
        target[g.z_axes] = z_safe
        g.carriage(target, *stop.carriage, pitch)
        for i in range(g.j.n):
            x, y = stop.tcp.get(i, (None, None))
            if x is None and not k:  # takes no view here: re-centred on the way to the first
                g.set(target, i, "trim_x", 0.0)
                g.set(target, i, "trim_y", 0.0)
            elif x is not None:  # (later, one that takes none keeps its trims: they are slow)
                g.trim(target, i, x, y, stop.carriage[1], pitch)
        turned = target.copy()
        for i, (phi, w) in (grasps or {}).items():
            g.set(turned, i, "phi", phi)
            g.opening(turned, i, w)
        ahead = captures[k + 1].carriage[0] if k + 1 < len(captures) else then_x
        qd = _passing(g, head, stop.carriage[0], ahead)
        if not grasps or not _move_checked(g, name, turned, head, qd):
            for i in range(g.j.n):
                # Square to the rail (the palm's 12 mm across it), no two trimmed bodies meet.
                phi = g.j.index(i, "phi")
                target[phi] = nearest_symmetric_angle(0.0, float(p.q[phi]), p.limits[phi])
            _move_apart(g, name, target, head, qd)
        if qd is None:
            p.dwell("capture", dwell)
    return len(captures)


BLEND_ROOM = 0.5
"""The share of the strokes' room above their carry heights (to the module's upper limit) a
blended lift may overshoot by: the speed it keeps into the carry is sqrt(BLEND_ROOM * a * room)
(its overshoot at most half the room at the z acceleration a, its jerk taking the rest)."""


def _rising(g: _Head, top: np.ndarray, strokes: Sequence[int], on: bool) -> np.ndarray | None:
    """The joint velocities a rise to `top` ends at: `strokes`' z still rising at the blend's
    speed (BLEND_ROOM of their room to the upper limit) when `on` on a head of several, else
    None (at rest)."""
    if not on or g.j.n == 1:
        return None
    z = [g.j.index(i, "z") for i in strokes]
    qd = np.zeros(g.j.size)
    qd[z] = _blend_speed(g.p, z, top)
    return qd


def _blend_speed(p, z: Sequence[int], top: np.ndarray) -> float:
    """The z speed (m/s) strokes z may keep at heights `top` (joints): BLEND_ROOM of their
    least room to the module's upper limit at the z acceleration, at most the z velocity."""
    room = float(min(p.limits[k].upper - top[k] for k in z))
    return min(p.config.z_velocity,
               math.sqrt(max(BLEND_ROOM * p.config.z_acceleration * room, 0.0)))


def come_to_rest(traj: LoadTrajectory, motion: MotionConfig, head: HeadConfig) -> LoadTrajectory:
    """`traj` (a load whose rise goes on, plan_load's rise_on) ended at rest: its strokes
    brought to a stop where they rise and back down to their heights at its end (vertical
    only: no other joint moves)."""
    qd = traj.segments[-1].qd_end
    if not np.any(qd):
        return traj
    j = traj.joints
    g = _Head(traj.end_q, j, None, motion, head, qd)
    g.p.t = traj.duration
    g.p.move("place_rise", traj.end_q)
    return LoadTrajectory(list(traj.segments) + list(g.p.segments), traj.info, j)


def _blended_carry(g: _Head, lift_top: np.ndarray, carry: np.ndarray, place: np.ndarray,
                   into_place: bool, head: HeadConfig) -> bool:
    """The lift's free part, the carry and the place descent without a stop between them
    (True), where that keeps what the sequential ones keep (else nothing is added: False).

    The free lift ends at lift_top's heights still rising; the carry (to `carry`, the strokes
    at those heights) moves every stroke alike (the same boundary speeds, zero net travel), so
    the grippers and the plants they hold keep their heights relative to each other as they do
    in the sequential carry, and it ends still descending into the place descent (to `place`)
    when every gripper releases (`into_place`), else at rest there. Kept: no stroke moves
    sideways below its sequential carry height (the carry's exact position extrema), the
    joint limits and the grippers' bodies apart (check_meeting)."""
    p, j = g.p, g.j
    motion = p.config
    z = g.z_axes
    speed = _blend_speed(p, z, lift_top)
    if speed <= 1e-3:
        return False
    saved = (p.q.copy(), p.qd.copy(), p.t, len(p.segments))
    up, down = np.zeros(j.size), np.zeros(j.size)
    up[z] = speed
    down[z] = -min(speed, motion.v1) if into_place else 0.0
    try:
        p.move("lift_free", lift_top, target_qd=up)
        p.move("carry", carry, target_qd=down)
        lo = p.segments[-1].position_extrema()[0]
        if np.any(lo[z] < lift_top[z] - _TOL):
            raise ValueError("carry: a stroke dips below its carry height")
        check_meeting(p.segments[-1], j, g.layout, head)
        p.move("place_descent", place, z_speed=motion.v1, z_axes=z)
    except ValueError:
        p.q, p.qd, p.t = saved[0], saved[1], saved[2]
        del p.segments[saved[3]:]
        return False
    return True


def _on(axes: Sequence[int], value: float, size: int) -> np.ndarray:
    out = np.zeros(size)
    out[list(axes)] = value
    return out


def _move_checked(g: _Head, name: str, target: np.ndarray, head: HeadConfig,
                  target_qd: np.ndarray | None = None) -> bool:
    """A sideways move straight to `target` (arriving at target_qd, default at rest) when no
    two grippers meet over it (True), else nothing (False)."""
    p = g.p
    saved = (p.q.copy(), p.qd.copy(), p.t, len(p.segments))
    p.move(name, target, target_qd=target_qd)
    try:
        check_meeting(p.segments[-1], g.j, g.layout, head)
        return True
    except ValueError:
        p.q, p.qd, p.t = saved[0], saved[1], saved[2]
        del p.segments[saved[3]:]
        return False


def _move_apart(g: _Head, name: str, target: np.ndarray, head: HeadConfig,
                target_qd: np.ndarray | None = None) -> None:
    """A sideways move of the head to `target` (arriving at target_qd, default at rest) at the
    safe height in which no two grippers meet: straight there, or where that would bring two
    together, in three moves (every gripper re-centred on its slot, where the bodies clear
    each other at any angle; then turned and opened; then trimmed). ValueError when even
    those meet."""
    p, j = g.p, g.j
    if _move_checked(g, name, target, head, target_qd):  # always with one gripper
        return
    trims = [j.index(i, k) for i in range(j.n) for k in ("trim_x", "trim_y")]
    turns = [j.index(i, k) for i in range(j.n) for k in ("phi", "finger_left", "finger_right")]
    centred = target.copy()
    centred[trims] = 0.0
    centred[turns] = p.q[turns]
    turned = centred.copy()
    turned[turns] = target[turns]
    for step, qd in ((centred, None), (turned, None), (target, target_qd)):
        p.move(name, step, target_qd=qd)
        check_meeting(p.segments[-1], j, g.layout, head)


def check_meeting(segment, joints: HeadJoints, layout: HeadLayout | None,
                  head: HeadConfig) -> None:
    """GrippersMeet (a ValueError) naming the grippers when two grippers' bodies come closer
    than head.gripper_clearance at a sample (every SAMPLE_DT s and the end) of `segment`."""
    if joints.n == 1:
        return
    ts = np.append(np.arange(0.0, segment.duration, SAMPLE_DT), segment.duration)
    for t in ts:
        q = segment.at(float(t))[0]
        poses = []
        for i in range(joints.n):
            x, y, _, phi, fl, fr = joints.tcp(q, i, layout)
            poses.append((x, y, phi, fl + fr))
        meet = footprints_meet(poses, layout.gripper, head.gripper_clearance)
        if meet:
            i, k, d = meet[0]
            raise GrippersMeet(f"{segment.name}: grippers {i} and {k} come {1e3 * d:.2f} mm "
                               f"apart at {segment.t_start + t:.3f} s (need "
                               f"{1e3 * head.gripper_clearance:.1f} mm)", (i, k))


def check_head_approach(traj: JointTrajectory, joints: HeadJoints,
                        canopy_top_W: Sequence[float | None], z_safe_W: float) -> None:
    """Per gripper, exactly from every segment's position extrema: where its stroke goes below
    its cell's canopy top (world z; None: it picks nothing), its TCP (carriage, rail, trim) and
    angle stand still and its opening moves only while its stroke does not; where it moves
    sideways it is at or above the safe height. ValueError naming the segment and gripper."""
    for seg in traj.segments:
        lo, hi = seg.position_extrema()
        span = hi - lo
        shared = [0, 1] + ([2] if joints.n > 1 else [])
        for i in range(joints.n):
            z = joints.index(i, "z")
            own = [joints.index(i, k) for k in ("trim_x", "trim_y", "phi")] if joints.n > 1 \
                else [joints.index(i, "phi")]
            moves = any(span[k] > _TOL for k in shared + own)
            fingers = max(span[joints.index(i, "finger_left")],
                          span[joints.index(i, "finger_right")]) > _TOL
            top = canopy_top_W[i]
            if top is not None and lo[z] < top - _TOL:
                if moves:
                    raise ValueError(f"{seg.name}: gripper {i} moves sideways or turns below "
                                     f"its canopy top ({top:.4f} m)")
                if fingers and span[z] > _TOL:
                    raise ValueError(f"{seg.name}: gripper {i}'s opening changes while it "
                                     f"moves below its canopy top")
            if moves and lo[z] < z_safe_W - _TOL:
                raise ValueError(f"{seg.name}: gripper {i} moves sideways below the safe "
                                 f"height (z down to {lo[z]:.4f} m < {z_safe_W:.4f} m)")
