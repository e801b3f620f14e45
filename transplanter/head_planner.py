"""The plan of one tray by a head (planning.head): loads, each gripper's grasp, verified together.

`HeadPlanner` is plain Python (no Drake), made as a TrayPlanner is. It plans the tray load by
load (planning.head.HeadLayout.loads: a column's cells along the short side, one per gripper
slot; with one gripper the cells in the scenario's order, one a load). For each slot over a cell,
in slot order, the tray's GraspSelector (transplanter.tray_planner: the verifier of the verify
mode checks the head gripper's own blades and palm against every leaf and stem of the tray, the
neighbours' seedlings included) chooses the first verified grasp that fits the load:

* its trim stage reaches the grasp point from the gripper's slot;
* its footprint (blades and palm) keeps head.gripper_clearance from the footprints of the
  grasps already chosen for the load: two grippers whose blades would meet are refused, and
  the selector goes on to the next candidate or refinement;
* its release passes the place check (planning.place_check) at its destination cell: the
  load's destination column, the row of its slot (one gripper: the next place, as today).

The first two depend on the grasp's geometry alone and are asked before it is verified (the
selector's `fits`): a grasp they refuse costs no camera view and no try of head.max_tries. A
slot whose every grasp met one neighbour's chosen grasp is chosen again with that neighbour's
set aside, and the neighbour after it (`_give_way`: its own grasp where it still fits, else its
next); where the neighbour then has none, both keep what they had and the cell waits. A
slot left without a grasp (perceived empty, no candidate, nothing verified in head.max_tries
grasps: with depth verification every grasp tried is a pair of views the whole head waits for)
stays up. Then the load is checked whole: every held plant against every other gripper's
blades and palm over the carry (the rail's spread moves them sideways relative to each other),
every release against the plants the same load releases beside it, and the load's motion
(planning.head_motion: reach, grippers meeting); where two grippers cannot go together, one of
the pair stays up (`_yielder`: the one whose descent is the slower, then the one whose cell
took more tries), its cell deferred. Deferred cells, and cells whose every grasp the load's
geometry refused, are picked after the tray's loads, each in a load of its own, released into
a destination cell an earlier load left empty where one is left in the current destination
tray.

A head gripper passes its cell's canopy at V1 where the descent's own sweeps (its blades'
approach and its palm: Verdict.descent) keep motion.fast_clearance from every leaf and stem:
its closing stroke, made at rest at the grip, does not decide its descent's speed. One gripper
keeps TrayPlanner's rule (the least clearance of all its sweeps). Each load's rise after its
release runs on into the next load's travel (planning.head_motion's rise_on); the tray's last
load comes to rest.

With a pick sensor (transplanter.pick_sensor) every pick is checked after its lift as the
one-gripper machine checks it (planning.pick_check), the checks of a load's grippers at once:
at the carry height the head puts each picking gripper's head camera over its grasp point
(one carriage move: the grippers and the plants they hold keep their places relative to each
other; one gripper: over its cell's centre, as TrayPlanner), then, for the grippers the
cell check saw lift their plugs, with each held plug over a gripper camera (a row of them on
the table, laid out as the load's releases are, centred on pick_check.gripper_camera's
position; one gripper: that camera); a head of several passes both without stopping, as it
passes its views' stops (head.flying_speed, planning.head_motion). What the checks show
decides the rest of the load, planned again from the same start (the same motion up to the
check): a plug left in its cell ("plug left") is picked again with the same grasp in a load of
its own after the tray's loads (one gripper: the next load), up to pick_check.retries times,
then recorded "slipped"; a plug broken ("substrate left") is held up over the release and let
go over the reject bin (a head: a trough at pick_check.reject_W, one bin under each gripper at
the destination's pitch), recorded "broken"; a plug lifted but not in the gripper camera's view
is recorded "dropped"; those grippers stay up over the release, and their places are left free
for later loads.

With a camera carriage (head.camera_carriage) the views of a load's grasps are taken by the
carriage while the head is away (planning.camera_carriage places its runs in time; the head
waits for them where it must, view_wait, and takes them itself where the carriage cannot), the
loads ordered from the destination's side outward; the head's own cameras take the checks.

The records (transplanter.tray_planner.CellRecord) give each pick its gripper slot and load;
its cycle_time and breakdown are its load's shared by the load's picks (they add up to the
tray's time; a cell picked again: both attempts'). transplanter.head_system executes the loads
in Drake. A load of one gripper is planned exactly as TrayPlanner plans a pick, checked or not
(tests/test_head.py).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from planning.camera_carriage import (
    DT,
    FRAMES,
    CameraCarriage,
    Run,
    carriage_x,
    frame_times,
    place_run,
)
from planning.grasp import TrayGrasp
from planning.head import HeadJoints, Load, ViewStop, camera_stops, footprints_meet
from planning.head_motion import (
    EMPTY,
    PLACE,
    REJECT,
    Grip,
    GrippersMeet,
    LoadChecks,
    LoadTrajectory,
    come_to_rest,
    plan_head_captures,
    plan_load,
)
from planning.motion import CellHeights, breakdown, nearest_symmetric_angle
from planning.pick_check import cell_after_lift, plug_in_gripper
from planning.place_check import HeldPlug, PlaceChecker
from planning.selection import Selection, Unplannable
from planning.verifier import GraspVerifier, Verdict
from planning.world_model import CellGeometry, WorldModel
from sim.camera import gripper_camera_model
from sim.trays import tray_standard
from transplanter.head_camera import SimulatedHeadCamera
from transplanter.scenario import Scenario
from transplanter.tray_perception import PerceptionResult
from transplanter.tray_planner import CellRecord, Place, TrayPlanner, TrayTruth


@dataclass(frozen=True)
class GripperPick:
    """One gripper's share of a load: its slot, the cell (as checked), the chosen grasp (the
    believed tray frame) and its Verdict, the heights it is planned on, the plug it holds, its
    release and the Selection that chose it."""

    slot: int
    cell: CellGeometry
    grasp: TrayGrasp
    verdict: Verdict | None
    heights: CellHeights
    plug: HeldPlug
    place: Place
    selection: Selection


@dataclass(frozen=True)
class PlannedLoad:
    """A load as planned: its index, the Load (column and rows), the picks by slot, its
    trajectory and its start time (s); what each pick's gripper did after its checks ({slot:
    planning.head_motion's PLACE, EMPTY or REJECT}; PLACE unchecked), the attempt (0 the
    first) each slot's pick is of its cell, and the camera carriage's run that took its views
    (head.camera_carriage; None: the head took them, or there were none)."""

    index: int
    load: Load
    picks: dict[int, GripperPick]
    traj: LoadTrajectory | None
    t_start: float
    after: dict[int, str] = field(default_factory=dict)
    attempts: dict[int, int] = field(default_factory=dict)
    views: Run | None = None


WAIT_STEP, WAIT_MAX = 0.02, 6.0
"""The head's waits (s) for its camera carriage tried before a load: every WAIT_STEP up to
WAIT_MAX, beyond which it takes the load's views itself."""

SPREAD_STEP = 0.001
"""Steps (m) at which a gripper's boxes are checked along its shift relative to a held plant
(less than a blade's 2 mm thickness, so that the steps' boxes overlap)."""


class HeadPlanner:
    """The plan of one tray by the scenario's head (see the module docstring); arguments as
    TrayPlanner's (pick_sensor: the picks are checked after their lift, see the module
    docstring). `plan(q, t)` plans the whole tray from the head at rest at q (t: the start
    time, s) and returns the PlannedLoads; `records` then holds every visited cell's record in
    the order planned."""

    def __init__(self, scenario: Scenario, tray: WorldModel, p_WT, perception: PerceptionResult,
                 *, truth: TrayTruth | None = None,
                 head_sensor: SimulatedHeadCamera | None = None, pick_sensor=None):
        self.base = TrayPlanner(scenario, tray, p_WT, perception, truth=truth,
                                head_sensor=head_sensor, pick_sensor=pick_sensor)
        self.scenario = scenario
        self.config = scenario.head
        self.joints = HeadJoints(self.config.grippers)
        self.multi = self.config.multi
        self.layout = scenario.head_layout() if self.multi else None
        self.gripper = self.config.gripper()
        if self.multi and pick_sensor is not None:
            self._reject_reached(scenario.pick_check.reject_W)
        visit = set(self.base.order)
        self.carriage = None
        if self.multi:
            loads = [Load(ld.col, tuple(r if (r, ld.col) in visit else None for r in ld.rows))
                     for ld in self.layout.loads(tray.rows, tray.cols)]
            self.loads = [ld for ld in loads if ld.cells()]
            if self.config.camera_carriage:
                self.carriage = self._camera_carriage()
                # From the destination's side outward (within a column as they were), so
                # that the carriage always works behind the head.
                x_of = {c: float(tray.cell(0, c).centre[0]) for c in range(tray.cols)}
                self.loads.sort(key=lambda ld: -self.carriage.side * x_of[ld.col])
        else:
            self.loads = [Load(c, (r,)) for r, c in self.base.order]
        dest = tray_standard(scenario.destination_tray_type())
        self.dest = dest
        self.pots = bool(scenario.destination.place_poses_W)  # a pot row per load
        self.blocks_per_column = dest.rows // self.config.grippers
        self.next_block = 0
        self.free: list[tuple[int, int]] = []  # (place, slot) earlier loads left empty
        self.records: list[CellRecord] = []
        self.planned: list[PlannedLoad] = []
        self.deferred: list[tuple[int, int]] = []
        self.deferrals: list[tuple[tuple[int, int], str]] = []  # (cell, why) of every deferral
        self.qd = np.zeros(self.joints.size)  # the head's joint velocities where the next load
        # starts (a rise after a release going on: planning.head_motion's rise_on)
        self.attempts: dict[tuple[int, int], int] = {}  # picks made of a cell so far
        self.retry: dict[tuple[int, int], GripperPick] = {}  # cells to pick again: the pick
        # whose plug stayed in its cell
        self.record_of: dict[tuple[int, int], int] = {}  # each picked cell's index in records
        # (a later attempt's record merges into it)
        self.wait = 0.0  # the head's wait (s) for the camera carriage before the load planned
        self.views_run: Run | None = None  # the camera carriage's run with that load's views

    def _camera_carriage(self) -> CameraCarriage:
        """The head's camera carriage (head.camera_carriage), on the far side of the tray from
        the destination."""
        base = self.base
        side = 1.0 if base.places.xy(0)[0] >= float(base.p_WT[0]) else -1.0
        return CameraCarriage(self.joints, self.layout, self.config, base.motion,
                              p_WT=base.p_WT,
                              capture_dwell=self.scenario.head_camera.capture_dwell,
                              side=side, y=float(base.p_WT[1]))

    @property
    def planning_time_s(self) -> float:
        return self.base.planning_time_s

    # -- the tray -----------------------------------------------------------------------

    def plan(self, q: np.ndarray, t: float = 0.0, progress: bool = False
             ) -> list[PlannedLoad]:
        """Every load of the tray, then the deferred cells one by one (see the module
        docstring), from the head at rest at q (joints.size,) at time t (s); `progress` shows
        a bar over the loads."""
        from tqdm import tqdm

        t0, q0 = time.perf_counter(), q
        try:
            if self.base.perception.stopped is not None:
                why = self.base.perception.stopped
                self.records = [CellRecord(r, c, reason=why, skip="tray stopped")
                                for r, c in self.base.order]
                return []
            for load in tqdm(self.loads, unit="load", desc="planning the head's loads",
                             disable=not progress, leave=False):
                q, t = self._load(load, q, t, block=self._block())
                while not self.multi and self.deferred:  # one gripper picks again at once
                    rc = self.deferred.pop(0)
                    q, t = self._load(Load(rc[1], (rc[0],)), q, t, None)
            while self.deferred:
                q, t = self._refill(self.deferred.pop(0), q, t)
            self._come_to_rest()
            if self.carriage is not None:
                self._carriage_kept_apart(q0)
            return self.planned
        finally:
            self.base.planning_time_s += time.perf_counter() - t0

    def _block(self) -> list[int] | None:
        """The destination places (PlaceSchedule indices) of the next load's slots (None with
        one gripper: the next place, as TrayPlanner's)."""
        if not self.multi:
            return None
        d, n, count = self.dest, self.config.grippers, self.base.places.count
        b = self.next_block
        self.next_block += 1
        if self.pots:  # one pot row a load: slot i into pot i
            block = [b * count + i for i in range(n)]
        else:  # the destination tray's columns, N rows of one at a time
            rnd, k = divmod(b, self.blocks_per_column * d.cols)
            col, chunk = divmod(k, self.blocks_per_column)
            block = [rnd * count + (chunk * n + i) * d.cols + col for i in range(n)]
        # A destination conveyed away takes the places it had left with it.
        self.free = [(i, k) for i, k in self.free if i // count >= block[0] // count]
        return block

    def _refill(self, rc: tuple[int, int], q: np.ndarray, t: float):
        """A deferred cell picked in a load of its own: into the first destination place an
        earlier load left empty whose slot the carriage can stand over both it and the cell
        with (else a new load's place, by the slot that keeps the carriage nearest the middle
        of its travel)."""
        n, lay = self.config.grippers, self.layout
        y_cell = float(self.base.tray.cell(*rc).centre[1]) + self.base.p_WT[1]

        def reach(index: int, slot: int) -> float:
            y_place = self.base.places.xy(index)[1]
            return max(abs(y_cell - lay.slot_offset(slot, lay.pick_pitch)),
                       abs(y_place - lay.slot_offset(slot, lay.dest_pitch)))

        y_limit = self.joints.limits(self.config)[1].upper
        found = next(((index, slot) for index, slot in self.free
                      if reach(index, slot) <= y_limit), None)
        if found is not None:
            self.free.remove(found)
        else:
            block = self._block()
            slot = min(range(n), key=lambda k: reach(block[k], k))
            found = (block[slot], slot)
            self.free += [(index, k) for k, index in enumerate(block) if k != slot]
        index, slot = found
        rows = tuple(rc[0] if k == slot else None for k in range(n))
        q2, t2 = self._load(Load(rc[1], rows), q, t,
                            [index if k == slot else None for k in range(n)], refill=True)
        if not any(r.place_index == index for r in self.records):  # not placed: it stays free
            self.free.insert(0, found)
        return q2, t2

    # -- one load -----------------------------------------------------------------------

    def _load(self, load: Load, q: np.ndarray, t: float, block: list[int | None] | None,
              refill: bool = False) -> tuple[np.ndarray, float]:
        """Select, check and plan one load from rest at q at time t; its records appended;
        returns the rest state and time after it."""
        base = self.base
        first = not self.records and not self.planned
        head_cam = base.head
        first_view = 0 if head_cam is None or first else len(head_cam.stops_W)
        picks: dict[int, GripperPick] = {}
        outcome: dict[int, Selection] = {}
        seen = (lambda: 0) if head_cam is None else (lambda: len(head_cam.stops_W))
        views = {None: base.stops(first_view)}  # registration's (the first load's)
        blockers: dict[int, set[int]] = {}  # the grippers whose grasps refused a slot's
        retried: set[int] = set()  # slots that pick a cell again (its earlier grasp)

        def choose(slot: int, rc: tuple[int, int]) -> None:
            n0 = seen()
            plan = functools.partial(self._fit, load=load, slot=slot, picks=picks, q=q,
                                     block=block, first_view=first_view)
            p = base.perception
            blockers[slot] = set()
            if rc in self.retry:
                retried.add(slot)
            fits = (functools.partial(self._unfit, load=load, slot=slot, picks=picks,
                                      blockers=blockers[slot]) if self.multi else None)
            if rc in self.retry:
                choice = self._again(self.retry.pop(rc), plan)
            else:
                choice = base.selector.select(rc, p.candidates.get(rc, ()), plan,
                                              p.perceived_empty.get(rc, False),
                                              self.config.max_tries if self.multi else 0, fits)
            outcome[slot] = choice
            views[slot] = views.get(slot, []) + ([] if head_cam is None
                                                 else head_cam.stops_W[n0:seen()])
            if choice.grasp is not None:
                picks[slot] = replace(choice.plan, selection=choice)

        for slot, row, col in load.cells():
            choose(slot, (row, col))
        if self.multi:
            self._give_way(load, picks, outcome, {s: b for s, b in blockers.items()
                                                  if s not in retried}, choose)
            for slot, why in self._refused_together(picks).items():
                self._refuse(picks.pop(slot), outcome, f"load: {why}")
        stops = (base.stops(first_view) if not self.multi else [] if self.carriage else
                 self._stops(views))
        traj = self._motion_or_views(load, picks, q, stops, outcome)
        if self.carriage is not None:
            traj, t, stops = self._carriage_views(load, picks, q, t, views, stops, traj,
                                                  outcome)
        after: dict[int, str] = {}
        checks: dict[int, str] = {}
        if traj is not None and picks and base.pick_sensor is not None:
            traj, after, checks, again = self._check(load, picks, q, stops, traj)
        index = len(self.planned)
        attempts = {s: self.attempts.get((p.cell.row, p.cell.col), 0) for s, p in picks.items()}
        if traj is not None:
            self.planned.append(PlannedLoad(index, load, dict(picks), traj, t, after, attempts,
                                            self.views_run))
        share = breakdown(traj) if traj is not None else None
        n_picks = max(len(picks), 1)
        for slot, row, col in load.cells():
            choice = outcome[slot]
            if slot in picks:
                self._recorded(self._record(picks[slot], traj, t, index, n_picks, share,
                                            checks.get(slot)))
                if after.get(slot, PLACE) == PLACE:
                    self._placed(picks[slot], traj)
                    continue
                if self.multi and not refill:  # its place is left for a later load
                    self.free.append((block[slot], slot))
                self.attempts[(row, col)] = attempts[slot] + 1
                if (slot in again
                        and attempts[slot] < self.scenario.pick_check.retries):
                    self.retry[(row, col)] = picks[slot]
                    self.deferred.append((row, col))
                continue
            if self.multi and not refill:
                self.free.append((block[slot], slot))
                if choice.skip == "unreachable":  # not this load's: a later one of its own
                    self.deferred.append((row, col))
                    self.deferrals.append(((row, col), choice.reason))
                    continue
            self._recorded(CellRecord(row, col, reason=choice.reason, skip=choice.skip,
                                      tried=choice.tried))
        if traj is not None and not picks:  # the views of cells left without a grasp
            last = next((k for k in range(len(self.records) - 1, -1, -1)
                         if self.records[k].breakdown is None), None)
            if last is not None:
                self.records[last] = replace(self.records[last], breakdown=share)
        self.wait, self.views_run = 0.0, None
        if traj is None:
            return q, t
        self.qd = traj.segments[-1].qd_end.copy()
        return traj.end_q, t + traj.duration

    # -- the camera carriage ------------------------------------------------------------

    def _carriage_views(self, load: Load, picks: dict[int, GripperPick], q: np.ndarray,
                        t: float, views: dict, stops: list, traj: LoadTrajectory | None,
                        outcome: dict):
        """The camera carriage's run for the load's `views` (by slot; None: registration's),
        placed in time (planning.camera_carriage.place_run) against the head's previous load
        and this one (`traj`, planned from q at t with the head's own `stops`): where the head
        must wait for it, its previous load is brought to rest and the load waits (view_wait);
        where no wait up to WAIT_MAX lets the carriage take them (or its rails do not reach
        them), the head takes the views itself and the carriage only keeps out of its way.
        Returns (the load's trajectory, its start time, the head's stops)."""
        car = self.carriage
        cam = (self._on_axis(self._stops(views)) if any(len(v) for v in views.values())
               else [])
        if not cam and traj is None:
            return traj, t, stops
        prev = self.planned[-1] if self.planned else None
        t0 = t if prev is None else prev.t_start
        lifted = t0 if prev is None else prev.t_start + max(
            (sg.t_end for sg in prev.traj.segments if sg.name in ("lift", "lift_free")),
            default=0.0)
        rested = None if prev is None else come_to_rest(prev.traj, self.base.motion,
                                                         self.config)
        from_rest: list[LoadTrajectory | None] = []
        span = [0.0]  # the run being placed: how long it takes

        def head(wait):
            """The head's carriage x every DT s from t0 to its load's end, and its start."""
            done = [] if prev is None else [Run(prev.t_start, prev.traj if wait is None
                                                else rested)]
            start = t if not done else done[-1].t_end
            if traj is None:
                end = max(start, car.t_free) + 2.0 * span[0] + 1.0
                return self._sampled(done, q, t0, end), math.inf
            this = traj
            if wait is not None:
                if not from_rest:
                    from_rest.append(self._from_rest(load, picks, q, stops))
                this = from_rest[0]
                if this is None:
                    return np.zeros(0), -math.inf
                start += wait
            return self._sampled(done + [Run(start, this)], q, t0, start + this.duration), start

        # A load that picks nothing neither waits nor is planned again from rest.
        waits = ([None] if np.any(self.qd) or not picks else []) + (
            [k * WAIT_STEP for k in range(int(WAIT_MAX / WAIT_STEP) + 1)] if picks else [])

        def place(stops_cam: list[ViewStop]):
            before = car.x_at(t0 + DT * np.arange(int(max(car.t_free - t0, 0.0) / DT) + 2))
            try:
                planned = car.plan(stops_cam, self._park(traj, stops_cam))
            except ValueError:  # a view beyond its rails
                return None, None
            span[0] = planned.duration
            return planned, place_run(
                planned, frame_times(planned, FRAMES), t_free=car.t_free,
                frames_after=lifted if stops_cam else t0, t0=t0, head=head,
                carriage_before=before, side=car.side, gap=self.config.carriage_gap,
                speed=car.speed, waits=waits)

        run, placement = place(cam)
        if placement is None and cam:  # the head takes the views itself
            stops = self._stops(views)
            traj = self._motion_or_views(load, picks, q, stops, outcome)
            from_rest.clear()
            run, placement = place([])
        if placement is None:
            raise RuntimeError(f"the camera carriage cannot keep out of the head's way in the "
                               f"load of column {load.col}")
        car.runs.append(Run(placement.t_start, run))
        if cam and run.info.views:
            self.views_run = car.runs[-1]
        if placement.wait is not None:
            self._come_to_rest()
            if prev is not None:
                t = self.planned[-1].t_start + self.planned[-1].traj.duration
            self.wait = placement.wait
            traj = self._motion(load, picks, q, stops)
        return traj, t, stops

    def _park(self, traj: LoadTrajectory | None, stops_cam: list[ViewStop]) -> float:
        """Where the camera carriage waits after its run: out of the way of the head's whole
        load `traj` (and of its reject bin, where picks are checked), or, with no load, at
        its last stop (where it stands, with none)."""
        car = self.carriage
        if traj is None:
            return stops_cam[-1].carriage[0] if stops_cam else float(car.q[0])
        xs = traj.sample_many(np.arange(0.0, traj.duration + DT, DT))[0][:, 0]
        if self.base.pick_sensor is not None:
            xs = np.append(xs, self.scenario.pick_check.reject_W[0])
        nearest = float(xs[np.argmin(car.side * xs)])
        park = car.park_x(nearest)
        if not stops_cam and car.side * (park - car.q[0]) >= 0.0:  # already out of the way
            return float(car.q[0])
        return park

    def _on_axis(self, stops: list[ViewStop]) -> list[ViewStop]:
        """The head cameras' stops as the camera carriage takes them: its cameras stand on its
        modules' axes (no wrist beside them), so each stop moves by the head camera's mount
        offset (as calibrated)."""
        cam = self.base.head
        d = np.asarray(cam.config.mount_offset, dtype=float) + cam.correction

        def moved(xy) -> tuple[float, float]:
            return float(xy[0] + d[0]), float(xy[1] + d[1])

        return [ViewStop(moved(s.carriage), {i: moved(p) for i, p in s.tcp.items()})
                for s in stops]

    def _from_rest(self, load: Load, picks: dict[int, GripperPick], q: np.ndarray,
                   stops: list) -> LoadTrajectory | None:
        """The load planned from rest at q (None: it cannot be)."""
        try:
            return self._motion(load, picks, q, stops, start_qd=np.zeros(self.joints.size))
        except ValueError:
            return None

    def _sampled(self, runs: list[Run], q: np.ndarray, t0: float, end: float) -> np.ndarray:
        """The head's carriage x every DT s from t0 to end (s): at rest at q before `runs`."""
        return carriage_x(runs, float(q[0]), t0 + DT * np.arange(int((end - t0) / DT) + 2))

    def head_x(self, q0: np.ndarray, ts: np.ndarray) -> np.ndarray:
        """The head's carriage x (m, world) at the sorted times ts (s) of the planned tray, the
        head at rest at q0 before its first load."""
        return carriage_x([Run(p.t_start, p.traj) for p in self.planned], float(q0[0]), ts)

    def _carriage_kept_apart(self, q0: np.ndarray) -> None:
        """RuntimeError if the planned head (from rest at q0) and its camera carriage come
        closer along x than head.carriage_gap at any sample DT s apart over the tray (the
        placements keep them apart: this checks them)."""
        end = max([p.t_start + p.traj.duration for p in self.planned]
                  + [r.t_end for r in self.carriage.runs], default=0.0)
        ts = DT * np.arange(int(end / DT) + 2)
        margin = float(np.min(self.carriage.side * (self.head_x(q0, ts)
                                                     - self.carriage.x_at(ts))))
        if margin < self.config.carriage_gap - 1e-9:
            raise RuntimeError(f"the head and its camera carriage come {1e3 * margin:.1f} mm "
                               f"apart (head.carriage_gap {1e3 * self.config.carriage_gap:.0f} "
                               f"mm)")

    def _stops(self, views: dict) -> list[ViewStop]:
        """The head's camera stops that take `views` ({slot: [TCP (x, y)]}, planning.head)."""
        return camera_stops(views, self.layout, self._travel(1))

    def _motion_or_views(self, load: Load, picks: dict[int, GripperPick], q: np.ndarray,
                         stops: list, outcome: dict) -> LoadTrajectory | None:
        """The load of `picks` from q after the camera stops `stops` (a gripper that cannot go
        with the others refused, in turn, until the rest can), or where none picks its views
        alone (None: no stop is reachable, the views could not have been taken)."""
        while picks:
            try:
                return self._motion(load, picks, q, stops)
            except GrippersMeet as e:  # one of the two stays up
                self._refuse(picks.pop(self._yielder(picks, *e.pair)), outcome, f"motion: {e}")
            except ValueError as e:  # the last gripper of the load stays up
                self._refuse(picks.pop(max(picks)), outcome, f"motion: {e}")
        if not stops:
            return None
        try:
            return plan_head_captures(self.joints, self.layout, q, stops,
                                      self.scenario.head_camera.capture_dwell,
                                      self.base.motion, self.config, p_WT=self.base.p_WT,
                                      start_qd=self.qd)
        except ValueError:
            return None

    # -- the checks after the lift ------------------------------------------------------

    def _check(self, load: Load, picks: dict[int, GripperPick], q: np.ndarray, stops,
               traj: LoadTrajectory):
        """The load's picks checked after their lift (see the module docstring): (the load's
        trajectory, planned again from q where a check failed; {slot: EMPTY or REJECT} of the
        grippers that do not release; {slot: PICK_CHECKS} of every pick; the slots whose
        plug stayed in its cell)."""
        base, sensor, head = self.base, self.base.pick_sensor, self.base.check_head
        cells = {s: (p.cell.row, p.cell.col) for s, p in picks.items()}
        for rc in cells.values():  # the load's grippers lift together
            sensor.lift(rc, self.attempts.get(rc, 0))
        after, checks, states = {}, {}, {}
        for s, pick in picks.items():
            sensor.show(cells[s])
            camera = self._check_camera(pick)
            cell = pick.cell
            # An emptied cell shows its bottom or, through its open bottom, the table's top
            # (world z = 0) where that stands higher.
            states[s] = cell_after_lift(head.capture(camera), camera, cell,
                                        pick.heights.substrate_z,
                                        max(-cell.depth, -float(base.p_WT[2]))).state
            if states[s] == "plug left":
                after[s], checks[s] = EMPTY, "slipped"
            elif states[s] == "substrate left":
                after[s], checks[s] = REJECT, "broken"
        if after:
            traj = self._motion(load, picks, q, stops, after)
        if any(s not in after for s in picks):
            q_grip = traj.phase("close").q_end
            q_now = traj.phase("gripper_check").q_end
            lost = {}
            for s, pick in picks.items():
                if s in after:
                    continue
                grip, now = (self.joints.tcp(x, s, self.layout) for x in (q_grip, q_now))
                at = self._gripper_camera(pick, now)
                camera = gripper_camera_model(replace(
                    self.scenario.pick_check.gripper_camera, position_W=at))
                expected = base.p_WT[2] - pick.cell.depth + (now[2] - grip[2])
                if plug_in_gripper(sensor.gripper_view(grip, now, cells[s], at), camera,
                                   expected):
                    checks[s] = "picked"
                else:
                    lost[s] = "dropped" if states[s] == "lifted" else "slipped"
            if lost:  # planned again with the same stops: the gripper check has been made
                viewed = {s for s in picks if s not in after}
                after.update(dict.fromkeys(lost, EMPTY))
                checks.update(lost)
                traj = self._motion(load, picks, q, stops, after, viewed)
        return traj, after, checks, {s for s, state in states.items() if state == "plug left"}

    def _check_camera(self, pick: GripperPick):
        """The head camera's model (the machine's tray frame) for the check of `pick`'s cell
        after the lift: over the cell's centre with one gripper (as TrayPlanner's), over the
        grasp point on a head (its grippers' cameras reach their cells in one carriage move)."""
        at = pick.cell.centre[:2] if not self.multi else (pick.grasp.x, pick.grasp.y)
        return self.base.check_head.camera_at(*(float(v) for v in at))

    def _gripper_camera(self, pick: GripperPick, tcp: np.ndarray) -> tuple[float, float, float]:
        """The world position (m) of the gripper camera that sees `pick`'s plug with its
        gripper at `tcp` (its joint vector at the gripper check): under the plug's centre."""
        z = self.scenario.pick_check.gripper_camera.position_W[2]
        return (float(tcp[0] + pick.plug.offset[0]), float(tcp[1] + pick.plug.offset[1]),
                float(z))

    def _checks(self, load: Load, picks: dict[int, GripperPick], after: dict[int, str],
                viewed: set[int] | None = None) -> LoadChecks | None:
        """The stops of the load's checks (None without a pick sensor): the cell check's
        (camera_stops of each pick's check view), and the gripper check's for the slots
        `viewed` (None: those that release by `after`): one gripper over pick_check's gripper
        camera, a head with its releases' layout moved over the camera row centred there."""
        head = self.base.check_head
        if head is None:
            return None
        pc = self.scenario.pick_check
        at = np.asarray(pc.gripper_camera.position_W[:2], dtype=float)
        views = {s: [head.stop_for(self._check_camera(p))] for s, p in picks.items()}
        lifted = {s: p for s, p in picks.items()
                  if (after.get(s, PLACE) == PLACE if viewed is None else s in viewed)}
        if not self.multi:
            cells = tuple(ViewStop(v[0], {}) for v in views.values())
            grippers = tuple(ViewStop(tuple(at - p.plug.offset), {}) for p in lifted.values())
        else:
            cells = tuple(self._stops(views))
            shift = at - np.asarray(self._carriages(load, picks)[1])
            grippers = (ViewStop(tuple(at), {s: tuple(np.asarray(p.place.pose[:2]) + shift)
                                              for s, p in lifted.items()}),) if lifted else ()
        return LoadChecks(cells, grippers, self.scenario.head_camera.capture_dwell,
                          pc.gripper_camera.capture_dwell)

    def _again(self, pick: GripperPick, plan) -> Selection:
        """The Selection of a cell picked again after its plug stayed in it: the earlier
        pick's grasp and Verdict planned for this load (no view and no verification: the cell
        check showed the plug where it was), or why this load cannot take it (unreachable)."""
        prior = pick.selection
        try:
            planned = plan(pick.grasp, pick.cell, pick.verdict)
        except ValueError as e:
            planned = Unplannable(f"motion: {e}")
        if isinstance(planned, Unplannable):
            return Selection(tried=prior.tried, reason=planned.reason, skip="unreachable")
        return replace(prior, plan=planned)

    @staticmethod
    def _refuse(pick: GripperPick, outcome: dict, reason: str) -> None:
        """A chosen grasp the load cannot take: its gripper stays up ("unreachable": the cell
        goes to a later load of its own, or is skipped when it already is one)."""
        outcome[pick.slot] = Selection(tried=pick.selection.tried, reason=reason,
                                       skip="unreachable")

    def _fit(self, grasp: TrayGrasp, cell: CellGeometry, verdict: Verdict | None, *,
             load: Load, slot: int, picks: dict[int, GripperPick], q: np.ndarray,
             block: list[int | None] | None, first_view: int) -> GripperPick | Unplannable:
        """The GripperPick of a grasp the verifier accepted for `slot`, or why the load cannot
        take it (the selector then tries the next grasp); see the module docstring."""
        base = self.base
        heights = CellHeights.approach(cell, base.motion)
        plug = HeldPlug.of_cell(cell, grasp, heights.substrate_z, base.motion.pick.insertion_depth)
        g = grasp.moved(base.X_NB)
        phi0 = float(q[self.joints.index(slot, "phi")])
        phi = nearest_symmetric_angle(g.phi, phi0, self.joints.limits(self.config)[
            self.joints.index(slot, "phi")])
        if not self.multi:
            place = base.find_place(g.w, phi, plug)
            if isinstance(place, Unplannable):
                return place
            pick = GripperPick(slot, cell, grasp, verdict, heights, plug, place, None)
            self._motion(load, {slot: pick}, q, base.stops(first_view))  # ValueError: next
            return pick
        why = self._unfit(grasp, load=load, slot=slot, picks=picks)
        if why is not None:
            return Unplannable(why)
        index = block[slot]
        pose = base.places.pose(index, phi, plug)
        if self.pots:  # the plug centred over its pot, the gripper's angle kept (pots are round)
            x, y = base.places.xy(index)
            pose = (x - plug.offset[0], y - plug.offset[1], pose[2], phi)
        verdict_place = base.checks.check(index, pose, g.w, plug) if base.checks else None
        if verdict_place is not None and not verdict_place.ok:
            return Unplannable(f"place: {verdict_place.reasons[0]}")
        return GripperPick(slot, cell, grasp, verdict, heights, plug,
                           Place(pose, index, verdict_place), None)

    def _give_way(self, load: Load, picks: dict[int, GripperPick], outcome: dict,
                  blockers: dict[int, set[int]], choose) -> None:
        """A slot left without a grasp because every grasp it had met one neighbour's chosen
        grasp (blockers: {slot: the grippers whose grasps refused its}) is chosen again with
        that neighbour's grasp set aside, and then the neighbour beside it: its own grasp
        where that still fits, else its next (choose(slot, cell): the selection of _load).
        Where the neighbour then gets none, both go back to what they were: a cell deferred to
        a load of its own costs a whole load, the views of a second choice a stop or two."""
        for slot, row, col in load.cells():
            held = blockers.get(slot, set()) & set(picks)
            if slot in picks or len(held) != 1 or outcome[slot].skip != "unreachable":
                continue
            (k,) = held
            if k not in blockers:  # picks its cell again: its grasp is the one it had
                continue
            kept, kept_out = picks.pop(k), outcome[k]
            was = outcome[slot]
            choose(slot, (row, col))
            if slot in picks:
                if self._unfit(kept.grasp, load=load, slot=k, picks=picks) is None:
                    picks[k], outcome[k] = kept, kept_out
                    continue
                choose(k, (kept.cell.row, kept.cell.col))
                if k in picks:
                    continue
                picks.pop(slot)
            picks[k], outcome[k], outcome[slot] = kept, kept_out, was

    def _unfit(self, grasp: TrayGrasp, *, load: Load, slot: int,
               picks: dict[int, GripperPick], blockers: set[int] | None = None) -> str | None:
        """Why `slot` cannot take `grasp` (the believed tray frame) beside the grasps already
        chosen for the load, from the geometry alone (its trim's reach, its blades and palm
        meeting another gripper's: that gripper added to `blockers`), or None: asked before
        the grasp is verified, so that a grasp the load could not take costs no camera
        view."""
        base = self.base
        g = grasp.moved(base.X_NB)
        off = np.array([g.x, g.y]) - self._slot_xy(load, slot)
        if np.max(np.abs(off)) > self.config.trim + 1e-9:
            return (f"head: gripper {slot}'s trim stage reaches {1e3 * self.config.trim:.1f} "
                    f"mm, the grasp is {1e3 * float(np.max(np.abs(off))):.1f} mm from its slot")
        poses = [None] * self.joints.n
        for k, other in picks.items():
            o = other.grasp.moved(base.X_NB)
            poses[k] = (o.x, o.y, o.phi, o.w)
        poses[slot] = (g.x, g.y, g.phi, g.w)
        for i, k, d in footprints_meet(poses, self.gripper, self.config.gripper_clearance):
            if slot in (i, k):
                if blockers is not None:
                    blockers.add(k if i == slot else i)
                return (f"head: gripper {slot}'s blades would meet gripper "
                        f"{k if i == slot else i}'s ({1e3 * d:.2f} mm apart)")
        return None

    def _slot_xy(self, load: Load, slot: int) -> np.ndarray:
        """The tray-frame (x, y) of `slot` over the load's column (the nominal cell centres:
        the carriage lines the slots up with the column's rows)."""
        rows = [(i, r) for i, r in enumerate(load.rows) if r is not None]
        i0, r0 = rows[0]
        c0 = self.base.tray.cell(r0, load.col).centre
        dy = self.layout.slot_offset(slot, self.layout.pick_pitch) - self.layout.slot_offset(
            i0, self.layout.pick_pitch)
        return np.array([float(c0[0]), float(c0[1]) + dy])

    def _carriages(self, load: Load, picks: dict[int, GripperPick]):
        """The carriage's world (x, y) over the load's cells and over its destination cells."""
        base = self.base
        p_WT = base.p_WT
        if not self.multi:
            (pick,) = picks.values()
            g = pick.grasp.moved(base.X_NB)
            return (p_WT[0] + g.x, p_WT[1] + g.y), pick.place.pose[:2]
        slot = next(iter(sorted(picks)))
        sx, sy = self._slot_xy(load, slot)
        pick = (p_WT[0] + sx, p_WT[1] + sy - self.layout.slot_offset(slot, self.layout.pick_pitch))
        dx, dy = base.places.xy(picks[slot].place.index)
        place = (dx, dy - self.layout.slot_offset(slot, self.layout.dest_pitch))
        return pick, place

    def _travel(self, axis: int) -> tuple[float, float]:
        """The (lower, upper) world coordinate (m) the carriage reaches along x (axis 0) or y
        (1)."""
        lim = self.joints.limits(self.config)[axis]
        return lim.lower, lim.upper

    def _reject_reached(self, reject_W) -> None:
        """ValueError, naming pick_check.reject_W, when the carriage cannot stand over the
        reject bin at world (x, y) reject_W m: refused before the tray is planned, not at the
        first broken plug."""
        for axis, name in enumerate("xy"):
            lo, hi = self._travel(axis)
            if not lo <= reject_W[axis] <= hi:
                raise ValueError(f"pick_check.reject_W: ({reject_W[0]:g}, {reject_W[1]:g}) m lies "
                                 f"outside the head carriage's travel ({name} {lo:g} to {hi:g} m)")

    def _motion(self, load: Load, picks: dict[int, GripperPick], q: np.ndarray,
                stops, after: dict[int, str] | None = None, viewed: set[int] | None = None,
                start_qd: np.ndarray | None = None) -> LoadTrajectory:
        """The load of `picks` from q (moving at start_qd, default the previous load's end,
        self.qd; waiting self.wait s first) after the camera stops `stops` (plan_load),
        checked after the lift with a pick sensor (the stops of _checks(after, viewed)),
        `after` what each gripper does then (all PLACE by default)."""
        base = self.base
        cfg = self.scenario.verifier_config()
        grips = [None] * self.joints.n
        for slot, pick in picks.items():
            g = pick.grasp.moved(base.X_NB)
            grips[slot] = Grip(tuple(g), pick.heights, pick.place.pose, cfg.closed_width(g.w),
                               self._clearance(pick))
        at_pick, at_place = self._carriages(load, picks)
        return plan_load(self.joints, self.layout, q, grips, at_pick, at_place, base.motion,
                         self.config, p_WT=base.p_WT, captures=stops,
                         capture_dwell=self.scenario.head_camera.capture_dwell,
                         start_qd=self.qd if start_qd is None else start_qd,
                         rise_on=self.multi,
                         checks=self._checks(load, picks, after or {}, viewed), after=after,
                         reject=self.scenario.pick_check.reject_W, wait=self.wait)

    def _refused_together(self, picks: dict[int, GripperPick]) -> dict[int, str]:
        """{slot: why} of the grasps the load cannot take together (see the module docstring):
        the later slot of each offending pair."""
        base = self.base
        cfg = self.scenario.verifier_config()
        # Each held plant as the machine knows it (the believed tray frame), and each gripper's
        # blades and palm at its grip relative to it over the carry.
        plants = {s: GraspVerifier(_plants(base.selector.plant_parts(
            p.grasp, (p.cell.row, p.cell.col))), self.gripper, cfg) for s, p in picks.items()}
        refused: dict[int, str] = {}
        need = min(cfg.pick.leaf_clearance, cfg.stem_clearance)
        for i, held in plants.items():
            for k, other in picks.items():
                if k == i or k in refused or i in refused:
                    continue
                d = self._spread_clearance(picks[i], other, held)
                if d < need:
                    refused[self._yielder(picks, i, k)] = (
                        f"the carry moves gripper {k} {1e3 * d:.1f} mm past the plant "
                        f"gripper {i} holds (needs {1e3 * need:.1f} mm)")
        # Every release against the plants the load releases beside it: the blades' rise after
        # the release over its whole height; the plug's column only over the descent it makes
        # relative to them (the load's plants descend together).
        lift_D = base.checks.lift_D if base.checks else None
        for k, pick in picks.items():
            if k in refused or lift_D is None:
                continue
            mates = [i for i in picks if i != k and i not in refused]
            parts = [p for i in mates for p in base.released_plant(
                picks[i].grasp, (picks[i].cell.row, picks[i].cell.col), picks[i].place.pose,
                self._z_insert(picks[i]))]
            pose = np.asarray(pick.place.pose, dtype=float) - np.r_[base.places.p_WD, 0.0]
            place = (pose[0], pose[1], pose[3], pick.grasp.w)
            blades = GraspVerifier(_plants(parts), self.gripper,
                                   replace(cfg, safe_height=lift_D))
            rel = max((abs(self._descent(pick) - self._descent(picks[i])) for i in mates),
                      default=0.0)
            column = PlaceChecker(_plants(()), cfg, pose[2] + rel, self.gripper)
            column.placed(parts)
            for v in (blades.verify(place, tip_z=pose[2]),
                      column.verify(place, pose[2], pick.plug)):
                if not v.ok:
                    refused[k] = f"release beside the load's other plants: {v.reasons[0]}"
                    break
        return refused

    def _clearance(self, pick: GripperPick) -> float | None:
        """The verified clearance (m) that decides how fast `pick`'s gripper passes its canopy
        (planning.motion's fast approach; None: unverified): with one gripper the least of the
        Verdict's (as TrayPlanner's); on a head that of the descent's own sweeps (the blades
        and the palm on their way down, Verdict.descent): the closing stroke is made at rest
        at the grip, whatever the descent's speed."""
        v = pick.verdict
        if v is None:
            return None
        return v.descent if self.multi else min(v.clearance["leaf"], v.clearance["stem"])

    def _yielder(self, picks: dict[int, GripperPick], i: int, k: int) -> int:
        """Which of two grippers whose picks the load cannot take together stays up (its cell
        deferred to a load of its own): the one whose descent is the slower (its grasp passes
        the canopy at V2, which sets the load's descent), then the one whose cell took more
        grasps to verify (its own load tries without head.max_tries), then the later slot."""
        fast = self.base.motion.fast_clearance

        def cost(slot: int) -> tuple[bool, int, int]:
            clearance = self._clearance(picks[slot])
            return clearance is None or clearance < fast, picks[slot].selection.tried, slot

        return max((i, k), key=cost)

    def _descent(self, pick: GripperPick) -> float:
        """How far (m) `pick`'s gripper descends from its height after the load's lift to its
        release (the lift raises every gripper by the same amount: up to a constant)."""
        return self._z_insert(pick) - pick.place.pose[2]

    def _z_insert(self, pick: GripperPick) -> float:
        """The world height of the tips at the grip of `pick`."""
        return (self.base.p_WT[2] + pick.heights.substrate_z
                - self.base.motion.pick.insertion_depth)

    def _spread_clearance(self, holder: GripperPick, other: GripperPick,
                          plant: GraspVerifier) -> float:
        """The least distance (m) of `other`'s blades and palm, as they move relative to the
        plant `holder` holds from the grip to the release (sideways: the rail's spread and the
        trims; each box at SPREAD_STEP steps along that shift, less half a step), to that plant
        (the believed tray frame at the grip)."""
        base = self.base
        a, b = holder.grasp.moved(base.X_NB), other.grasp.moved(base.X_NB)
        shift = ((np.asarray(other.place.pose[:2]) - holder.place.pose[:2])
                 - (np.array([b.x, b.y]) - (a.x, a.y)))
        length = float(np.hypot(*shift))
        if length < 1e-9:
            return float("inf")  # no relative motion: the verifier checked it in place
        gr = self.gripper
        # The other gripper's tips at its own grip height, relative to the holder's plant.
        z0 = self._z_insert(other) - base.p_WT[2]
        c, s = np.cos(b.phi), np.sin(b.phi)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        off = 0.5 * self.scenario.verifier_config().closed_width(b.w) + 0.5 * gr.finger_thickness
        blade = (gr.finger_thickness, gr.finger_width, gr.finger_length)
        boxes = [(blade, (off, 0.0, 0.5 * gr.finger_length)),
                 (blade, (-off, 0.0, 0.5 * gr.finger_length)),
                 (gr.palm_size, (0.0, 0.0, gr.palm_bottom + 0.5 * gr.palm_size[2]))]
        steps = np.linspace(0.0, 1.0, int(np.ceil(length / SPREAD_STEP)) + 1)
        worst = float("inf")
        for size, centre in boxes:
            p0 = np.array([b.x, b.y, z0]) + R @ np.asarray(centre)
            for f in steps:
                p = p0 + np.r_[f * shift, 0.0]
                for hits in plant.box_clearance(size, R, p, ("leaf", "stem")).values():
                    if hits:
                        worst = min(worst, hits[0][0] - 0.5 * SPREAD_STEP)
        return worst

    def _come_to_rest(self) -> None:
        """The tray's last load ended at rest (planning.head_motion.come_to_rest: its rise
        brought to a stop), its picks' records timed with it."""
        if not self.planned or not np.any(self.qd):
            return
        last = self.planned[-1]
        traj = come_to_rest(last.traj, self.base.motion, self.config)
        self.planned[-1] = replace(last, traj=traj)
        self.qd = np.zeros(self.joints.size)
        # Each pick's share of what the stop adds (a record may hold an earlier attempt too).
        before, share = breakdown(last.traj), breakdown(traj)
        n_picks = max(len(last.picks), 1)
        self.records = [replace(
            r, t_end=last.t_start + traj.duration,
            cycle_time=r.cycle_time + (traj.duration - last.traj.duration) / n_picks,
            breakdown={k: r.breakdown.get(k, 0.0) + (v - before.get(k, 0.0)) / n_picks
                       for k, v in share.items()})
            if r.load == last.index and r.grasp is not None else r for r in self.records]

    # -- records ------------------------------------------------------------------------

    def _record(self, pick: GripperPick, traj: LoadTrajectory, t: float, load: int,
                n_picks: int, share: dict[str, float], check: str | None) -> CellRecord:
        """The record of `pick` in its load (check: what its check after the lift found,
        None: unchecked); a pick not placed has no release."""
        base = self.base
        choice = pick.selection
        i = pick.slot
        placed = check in (None, "picked")
        rec = CellRecord(
            pick.cell.row, pick.cell.col, grasp=pick.grasp,
            clearance=None if pick.verdict is None else dict(pick.verdict.clearance),
            tried=choice.tried, refined=choice.refined, t_start=t,
            t_lift=t + traj.phase("lift").t_start,
            t_release=t + traj.phase("open").t_end if placed else None,
            t_end=t + traj.duration, cycle_time=traj.pick_cycle_time / n_picks,
            place=tuple(pick.place.pose), round=pick.place.index // base.places.count,
            place_index=pick.place.index,
            place_clearance=None if pick.place.verdict is None else dict(
                pick.place.verdict.clearance),
            breakdown={k: v / n_picks for k, v in share.items()},
            insertion_z=traj.info.z_insert[i] - base.p_WT[2],
            soil_z=pick.heights.substrate_z, canopy_top_z=pick.heights.canopy_top_z,
            e_z=traj.info.z_e[i] - base.p_WT[2], attempts=1, gripper=i, load=load,
            check=check)
        if placed:
            return rec
        return replace(rec, place=None, place_index=None, place_clearance=None)

    def _recorded(self, rec: CellRecord) -> None:
        """`rec` added to the records, a cell's later attempt merged into its earlier record
        (from the first attempt's start, both attempts' seconds; one that got no pick leaves
        the earlier record as it is)."""
        rc = (rec.row, rec.col)
        k = self.record_of.get(rc)
        if k is None:
            if rec.grasp is not None:
                self.record_of[rc] = len(self.records)
            self.records.append(rec)
            return
        if rec.grasp is None:
            return
        old = self.records[k]
        self.records[k] = replace(
            rec, t_start=old.t_start, attempts=old.attempts + rec.attempts,
            cycle_time=old.cycle_time + rec.cycle_time,
            breakdown={p: old.breakdown.get(p, 0.0) + rec.breakdown.get(p, 0.0)
                       for p in {**old.breakdown, **rec.breakdown}})

    def _placed(self, pick: GripperPick, traj: LoadTrajectory) -> None:
        """The plant of `pick` is in the destination: the place checks see it from now on."""
        base = self.base
        if pick.place.verdict is not None:
            base.checks.placed(pick.place.index, base.released_plant(
                pick.grasp, (pick.cell.row, pick.cell.col), pick.place.pose,
                traj.info.z_insert[pick.slot]))
        base.n_placed = max(base.n_placed, pick.place.index + 1)


def _plants(parts) -> WorldModel:
    """A world of these plant parts alone (no tray, no cells)."""
    return WorldModel(0, 0, 0, np.ones(2), (), tuple(parts))
