"""When the camera carriage takes a load's views, and how long the head waits for them.

The camera carriage (planning.head's HeadConfig.camera_carriage) runs on the gantry's x rails
on the far side of the tray from the destination: side +1 when the destination lies towards
+x (the carriage then always stands at lower x than the head), -1 otherwise. The two never
come closer along x than head.carriage_gap. Each of the carriage's runs (its views of one load,
then its move out of the way, planning.head_motion.plan_carriage_views) is placed in time
against the head's motion, which is sampled every DT s; a run's place must keep:

* its first frame after the previous load's lift (the cells as the views see them are the
  cells the head will find: the load before has left them),
* its last frame before the head starts the load (the head's trims and angles come from the
  verified grasps),
* the gap to the head at every instant from the previous load's start to this load's end,
  before, during and after the run (between two samples each carriage moves at most its axis
  speed times DT: the gap is asked with that much more, needed_gap).

`place_run` finds the earliest such start, trying the head's waits before its load shortest
first, or None. World frame, metres and seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from planning.head import HeadConfig, HeadJoints, HeadLayout, ViewStop
from planning.head_motion import plan_carriage_views
from planning.motion import JointTrajectory, MotionConfig

DT = 0.005
"""Seconds between the samples at which the two carriages' separation is checked."""


@dataclass(frozen=True)
class Run:
    """One trajectory of a carriage placed in time: it starts at t_start (s)."""

    t_start: float
    traj: JointTrajectory

    @property
    def t_end(self) -> float:
        return self.t_start + self.traj.duration


def carriage_x(runs: Sequence[Run], x0: float, ts: np.ndarray) -> np.ndarray:
    """The carriage's world x (m) at the sorted times ts (s) of a machine that makes `runs`
    (in time order, none overlapping the next), at rest at x0 before the first and at each
    run's end after it."""
    ts = np.asarray(ts, dtype=float)
    out = np.full(ts.shape, float(x0))
    for run in runs:
        after = ts >= run.t_end
        out[after] = run.traj.end_q[0]
        inside = (ts >= run.t_start) & ~after
        if inside.any():
            out[inside] = run.traj.sample_many(ts[inside] - run.t_start)[0][:, 0]
    return out


def frame_times(traj: JointTrajectory, names: Sequence[str]) -> list[float]:
    """The local times (s) at which `traj` takes its frames: the end of each move to a camera
    stop (passing) or each capture dwell (stopping), among the phases `names`."""
    return [s.t_end for s in traj.segments if s.name in names]


@dataclass(frozen=True)
class Placement:
    """Where a run goes: its start (s) and the head's wait (s) before its load (None: the head
    does not stop before it, its previous load's rise running on into the load's travel)."""

    t_start: float
    wait: float | None


def needed_gap(gap: float, speed: float) -> float:
    """The separation (m) asked at the samples for `gap` between two carriages each moving at
    up to `speed` m/s: what either covers in a sample on top."""
    return gap + 2.0 * speed * DT


def place_run(traj: JointTrajectory, frames: Sequence[float], *, t_free: float,
              frames_after: float, t0: float,
              head: Callable[[float | None], tuple[np.ndarray, float]],
              carriage_before: np.ndarray, side: float, gap: float, speed: float,
              waits: Sequence[float | None]) -> Placement | None:
    """The earliest placement of the carriage's run `traj` (its frames at local times
    `frames`, s) for the first of `waits` (the head's wait, s, or None: no stop; the shortest
    first) that has one. head(wait) gives the head's carriage x (m) every DT s from t0 (s) to
    the end of its load, with that wait, and when its load starts (s; inf: the head has no
    load, -inf: it cannot wait so). The run starts at or after t_free; its first frame comes
    at or after frames_after, its last at or before the load's start; and from t0 to the
    load's end every sample keeps side * (head x - carriage x) at least needed_gap(gap,
    speed) (speed: the faster carriage's axis speed, m/s), the carriage at carriage_before
    (its x every DT s from t0, as its earlier runs leave it) before the run and at the run's
    end after it. None: no wait of `waits` has one."""
    need = needed_gap(gap, speed)
    x_run = traj.sample_many(np.arange(0.0, traj.duration + DT, DT))[0][:, 0]
    n = x_run.size
    first, last = (min(frames), max(frames)) if len(frames) else (0.0, 0.0)
    for wait in waits:
        x_head, t_load = head(wait)
        if t_load == -math.inf or x_head.size <= n:
            continue
        margin = side * x_head
        # Before the run the carriage is where its earlier runs leave it; after it at its end.
        x_before = np.resize(carriage_before, margin.size)
        x_before[carriage_before.size:] = carriage_before[-1]
        before = np.minimum.accumulate(margin - side * x_before)
        after = np.minimum.accumulate((margin - side * float(traj.end_q[0]))[::-1])[::-1]
        k_lo = max(0, math.ceil((max(t_free, frames_after - first) - t0) / DT - 1e-9))
        k_hi = margin.size - n - 1
        if math.isfinite(t_load):
            k_hi = min(k_hi, math.floor((t_load - last - t0) / DT + 1e-9))
        if k_hi < k_lo:
            continue
        ks = np.arange(k_lo, k_hi + 1)
        during = (np.lib.stride_tricks.sliding_window_view(margin, n)[ks]
                  - side * x_run).min(axis=1)
        clear_before = np.where(ks > 0, before[np.maximum(ks - 1, 0)], math.inf) >= need
        fits = clear_before & (after[ks + n] >= need) & (during >= need)
        if fits.any():
            return Placement(t0 + DT * int(ks[np.argmax(fits)]), wait)
    return None


FRAMES = ("travel_to_view", "capture_travel", "capture")
"""The phases of a carriage run whose ends are frames (frame_times): the moves to its stops
when it passes them, its capture dwells when it stops."""


class CameraCarriage:
    """The camera carriage of a head of several grippers (see the module docstring): the head's
    joint vector (a camera where each gripper's TCP would be, its strokes at the travel height,
    wrists and fingers at rest), its x rails running carriage_gap further out at its end than
    the head's, `side` as above; at rest at the end of its rails until its first run. `runs`
    holds its runs in time order."""

    def __init__(self, joints: HeadJoints, layout: HeadLayout, head: HeadConfig,
                 motion: MotionConfig, *, p_WT, capture_dwell: float, side: float, y: float):
        self.joints, self.layout, self.head, self.motion = joints, layout, head, motion
        self.p_WT = np.asarray(p_WT, dtype=float).reshape(3)
        self.capture_dwell, self.side = capture_dwell, side
        limits = list(joints.limits(head))
        x = limits[0]
        shift = -side * head.carriage_gap
        limits[0] = replace(x, lower=x.lower + shift, upper=x.upper + shift)
        self.limits = tuple(limits)
        self.speed = motion.x_velocity
        q = np.zeros(joints.size)
        q[0] = limits[0].lower if side > 0 else limits[0].upper
        q[1], q[2] = y, layout.pick_pitch
        for i in range(joints.n):
            q[joints.index(i, "z")] = self.p_WT[2] + motion.safe_height
        self.q0 = q
        self.runs: list[Run] = []

    @property
    def q(self) -> np.ndarray:
        """Where the carriage stands after its last run (at rest)."""
        return self.runs[-1].traj.end_q if self.runs else self.q0.copy()

    @property
    def t_free(self) -> float:
        """When its last run ends (s)."""
        return self.runs[-1].t_end if self.runs else 0.0

    def park_x(self, head_x: float) -> float:
        """The x (m) out of the way of a head whose carriage comes no nearer the carriage's
        side than x head_x (within its rails' reach)."""
        x = head_x - self.side * (needed_gap(self.head.carriage_gap, self.speed) + 1e-4)
        return min(max(x, self.limits[0].lower), self.limits[0].upper)

    def plan(self, stops: Sequence[ViewStop], park_x: float) -> JointTrajectory:
        """Its next run from where it stands: the stops' views, then out to park_x."""
        return plan_carriage_views(self.joints, self.layout, self.q, stops, self.capture_dwell,
                                   self.motion, self.head, p_WT=self.p_WT, park_x=park_x,
                                   limits=self.limits)

    def state_at(self, t: float) -> np.ndarray:
        """Its joint vector at time t (s): in a run, or at rest where the last before t left
        it."""
        q = self.q0
        for run in self.runs:
            if t < run.t_start:
                break
            if t <= run.t_end:
                return run.traj.sample(t - run.t_start)[0]
            q = run.traj.end_q
        return q.copy()

    def x_at(self, ts: np.ndarray) -> np.ndarray:
        """Its carriage x (m) at the sorted times ts (s)."""
        return carriage_x(self.runs, float(self.q0[0]), ts)
