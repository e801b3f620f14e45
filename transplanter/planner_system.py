"""The planner LeafSystem: cell by cell, the grasp the selection policy chooses, planned and run.

`PlannerSystem` visits the cells in the scenario's order (serpentine by default). When the gantry
is at rest at the end of the previous pick (a periodic unrestricted update every
`control_period` checks), it takes the next cell's ranked candidates from the perception output
and hands them to the tray's planning.selection.GraspSelector (made at the first update from
the scenario's verify mode with planning.verification.make_verifier, its refine section and the
perception's survey), which returns the first verified grasp that planning.motion can plan, or
why the cell is skipped. The trajectory starts at the update's time; the motion is planned on
the soil level and canopy top of the model the grasp was checked on.

The fingers close by the verifier's `closing_stroke` per blade (to `closed_width(w)`, the width
the verifier checked) and reopen to w at the place pose. The release pose puts the plug bottom
`place_clearance` above the destination cell's bottom, with the wrist angle of the grip (the
square plug stays aligned with the cells). With verification on, the place is checked before it
is planned (planning.place_check: the fingers' and the plug's columns against the destination's
walls and the plants released in it so far, as the verifier's model showed each); a rejected
place moves on to the next destination cell (left empty), and a grasp with no acceptable place
within one tray's worth of cells is not chosen.

Outputs: `desired_state` (12,) = (q, qd) of the trajectory at the context time, for the plant's
desired-state input (PD tracking); `grip` (carry.GripCommand): the seedling between the closed
fingers, from the end of `close` to the start of `open`. State (abstract, a PlannerState): the
next cell, the current trajectory and its start time, the per-cell CellRecords, the selector,
and the time spent planning. When every cell is done and the last trajectory has ended the
update returns ReachedTermination, which ends the one Simulator.AdvanceTo of the tray.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from planning.grasp import TrayGrasp
from planning.gripper import joint_limits
from planning.motion import (
    CellHeights,
    JointTrajectory,
    PickPlaceTrajectory,
    breakdown,
    nearest_symmetric_angle,
    plan_captures,
    plan_pick_and_place,
)
from planning.place_check import HeldPlug, PlaceChecker, moved_plant
from planning.selection import GraspSelector
from planning.verification import make_verifier
from planning.verifier import Verdict
from planning.world_model import CellGeometry, WorldModel, moved, moved_parts
from sim.trays import tray_standard
from sim.world import WorldConfig, grow_tray
from transplanter.carry import GripCommand
from transplanter.perception_system import PerceptionResult
from transplanter.scenario import Scenario

PROGRESS_PERIOD = 0.5
"""Simulated seconds between progress reports."""

OUTCOMES = ("picked", "skipped", "empty")
"""picked: a seedling taken to the destination; skipped: a seedling left in the tray (the reason
is recorded); empty: a cell that holds no seedling (an air pick is recorded when perception
thought otherwise)."""


def cell_order(rows: int, cols: int, order: str, max_cells: int = 0) -> tuple[tuple[int, int], ...]:
    """The (row, col) visiting order: "serpentine" (row 0 along +x, row 1 back, ...) or
    "row-major"; the first `max_cells` of it (0: all)."""
    cells = []
    for r in range(rows):
        cols_r = range(cols) if order == "row-major" or r % 2 == 0 else range(cols - 1, -1, -1)
        cells.extend((r, c) for c in cols_r)
    return tuple(cells[:max_cells] if max_cells else cells)


@dataclass(frozen=True)
class CellRecord:
    """The outcome of one cell (see OUTCOMES). grasp: the executed tray-frame grasp (None when
    nothing ran); clearance: the verifier's signed clearances (m) of that grasp {leaf, stem, wall}
    (None with verification off); tried: grasps checked (candidates and refinements: verified,
    or with head captures screened out by the survey);
    refined: the executed grasp is a refinement of a rejected candidate; times in s of simulated
    time: t_start, t_lift (lift begins: the seedling leaves the tray), t_release (the fingers
    have opened at the place pose), t_end; cycle_time: the pick's cycle time; place: the release
    pose (x, y, z m, phi rad, world), the destination round and the place's index in the
    destination's order; place_clearance: the place check's signed clearances (m) {leaf, stem,
    wall} (None with verification off); breakdown: seconds of what ran
    for this cell by part of the cycle (planning.motion.BREAKDOWN; a skipped cell's head-camera
    stops only), None when nothing ran; insertion_z, e_z, soil_z, canopy_top_z: the tray-frame
    heights (m) the executed motion used: the tips at the grip, point E (V1 -> V2), the
    substrate surface and the canopy top of the model the grasp was checked on."""

    row: int
    col: int
    empty: bool
    outcome: str
    reason: str | None = None
    skip: str | None = None  # why a seedling was left: one of planning.selection.SKIP_KINDS
    grasp: TrayGrasp | None = None
    clearance: dict[str, float] | None = None
    tried: int = 0
    refined: bool = False
    t_start: float | None = None
    t_lift: float | None = None
    t_release: float | None = None
    t_end: float | None = None
    cycle_time: float | None = None
    place: tuple[float, float, float, float] | None = None
    round: int = 0
    place_index: int | None = None
    place_clearance: dict[str, float] | None = None
    breakdown: dict[str, float] | None = None
    insertion_z: float | None = None
    e_z: float | None = None
    soil_z: float | None = None
    canopy_top_z: float | None = None

    def __deepcopy__(self, memo):
        return self


@dataclass(frozen=True)
class PlannerState:
    """The planner's state (see the module docstring). Immutable: updates make a new one."""

    next_index: int = 0
    traj: JointTrajectory | None = None  # a pick and place, or a skipped cell's camera stops
    t_start: float = 0.0
    cell: tuple[int, int] | None = None
    hold: tuple[float, float] = (0.0, 0.0)  # (close end, open start) of traj, local time (s)
    carrying: bool = False  # the current trajectory carries a seedling
    q_rest: tuple[float, ...] = ()
    records: tuple[CellRecord, ...] = ()
    n_placed: int = 0  # the index of the next place in the destination's order
    round: int = 0
    selector: GraspSelector | None = None  # the tray's selection policy (make_selector)
    place_checks: PlaceChecks | None = None  # the tray's place checks (make_place_checks)
    planning_time_s: float = 0.0
    done: bool = False

    def __deepcopy__(self, memo):
        return self


def park_q(scenario: Scenario) -> np.ndarray:
    """The gantry's joint vector at rest when imaging: TCP at scene.park_tcp_W, wrist 0, fingers
    fully open (sim.scene.add_gantry's defaults)."""
    lim = joint_limits()
    return np.array([*scenario.scene.park_tcp_W, 0.0, lim[4].upper, lim[5].upper])


def destination_world(scenario: Scenario) -> WorldModel:
    """The destination tray in its frame D: the walls of an empty tray of destination.tray_type
    cells, their part names prefixed "destination/" (SceneGraph names must differ from the
    source tray's)."""
    config = WorldConfig(tray_type=scenario.destination_tray_type(), empty_fraction=1.0)
    dest = grow_tray(config, 0).world_model()
    walls = tuple(replace(p, name=f"destination/{p.name}") for p in dest.parts if p.kind == "wall")
    return replace(dest, parts=walls)


class PlaceSchedule:
    """The release poses of successive picks (world frame): the destination tray's cells in
    row-major order, or the scenario's explicit list, used in turn; `round` counts how often the
    list has been used up (a full destination tray is conveyed away)."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        dest = scenario.destination
        self.explicit = tuple(dest.place_poses_W)
        self.tray = tray_standard(scenario.destination_tray_type())
        self.p_WD = np.asarray(dest.p_WD, dtype=float)
        self.count = len(self.explicit) or self.tray.cells
        lim = joint_limits()
        for i in range(self.count):
            x, y = self.xy(i)
            for axis, v, jl in (("x", x, lim[0]), ("y", y, lim[1])):
                if not jl.lower <= v <= jl.upper:
                    raise ValueError(
                        f"destination: place {i} at {axis} = {v:.3f} m is outside the gantry's "
                        f"{axis} travel [{jl.lower}, {jl.upper}] m")

    def cell(self, i: int) -> tuple[int, int] | None:
        """The destination cell (row, col) of the i-th place, None at explicit poses."""
        return None if self.explicit else divmod(i % self.count, self.tray.cols)

    def xy(self, i: int) -> tuple[float, float]:
        j = i % self.count
        if self.explicit:
            return float(self.explicit[j][0]), float(self.explicit[j][1])
        r, c = divmod(j, self.tray.cols)
        centre = self.tray.cell_centre(r, c)
        return float(self.p_WD[0] + centre[0]), float(self.p_WD[1] + centre[1])

    def pose(self, i: int, phi: float, plug: HeldPlug
             ) -> tuple[tuple[float, float, float, float], int]:
        """(release pose (x, y, z, phi) world, round) of the i-th pick gripped at wrist angle
        phi holding `plug` (its offset from the TCP and its bottom's depth below the tips, the
        numbers the place check uses): the TCP keeps its offset from the plug's centre (no
        rotation in the carry), so that the plug lands centred in the destination cell."""
        j, rnd = i % self.count, i // self.count
        if self.explicit:
            return tuple(float(v) for v in self.explicit[j]), rnd
        x, y = self.xy(i)
        x, y = x - plug.offset[0], y - plug.offset[1]
        z = (self.p_WD[2] - self.tray.depth + self.scenario.destination.place_clearance
             + plug.below_tips)
        return (x, y, float(z), float(phi)), rnd


class PlaceChecks:
    """The place checks of one tray's run (planning.place_check), made at the first update and
    kept in the PlannerState: every release of `schedule` is checked against the destination
    (frame D: the world less p_WD; at explicit poses the plants released there and no walls)
    and the plants released in its current round."""

    def __init__(self, scenario: Scenario, schedule: PlaceSchedule):
        self.schedule = schedule
        world = (destination_world(scenario) if not schedule.explicit else
                 WorldModel(0, 0, 0, np.ones(2), ()))
        lift_D = float(scenario.world.p_WT[2]) + scenario.motion.lift_height - schedule.p_WD[2]
        cfg = scenario.verifier_config()
        self.current = PlaceChecker(world, cfg, lift_D)  # the current round's plants
        self.empty = PlaceChecker(world, cfg, lift_D)  # a destination just brought in
        self.round = 0

    def check(self, i: int, place: Sequence[float], w: float, plug: HeldPlug) -> Verdict:
        """The check of releasing at the i-th place pose `place` (x, y, z, phi world), opening
        to w, holding `plug` (in a later round than the current one: into an empty tray)."""
        sch = self.schedule
        checker = self.current if i // sch.count <= self.round else self.empty
        x, y, z = (float(place[k]) - sch.p_WD[k] for k in range(3))
        return checker.verify((x, y, float(place[3]), w), z, plug, sch.cell(i))

    def placed(self, i: int, parts) -> None:
        """The i-th place was made with a plant of these parts (frame D)."""
        if i // self.schedule.count > self.round:  # the full tray has been conveyed away
            self.round = i // self.schedule.count
            self.current.clear()
        self.current.placed(parts)

    def __deepcopy__(self, memo):
        # Grows in place along the run, as the selector's caches do: a Context cloned in the
        # middle of a run would share the plants released so far (the system never clones).
        return self


class PlannerSystem(LeafSystem):
    """See the module docstring. Input `candidates` (PerceptionResult). Outputs `desired_state`
    (12,) and `grip` (GripCommand). `truth`: the ground-truth WorldModel of the source tray (as
    it stands, tray frame); p_WT: where the machine believes the tray's origin (its nominal
    pose); X_NT: where the tray truly stands in that nominal frame (sim.faults' tray fault; for
    the truth verifier only, default the identity)."""

    def __init__(self, scenario: Scenario, truth: WorldModel, p_WT, X_NT=None):
        super().__init__()
        self.scenario = scenario
        self.truth = truth
        self.p_WT = np.asarray(p_WT, dtype=float)
        self.X_NT = np.eye(4) if X_NT is None else np.asarray(X_NT, dtype=float)
        self.order = cell_order(truth.rows, truth.cols, scenario.order, scenario.max_cells)
        self.places = PlaceSchedule(scenario)
        self.source_depth = tray_standard(truth.tray_type).depth
        self.candidates_port = self.DeclareAbstractInputPort(
            "candidates", AbstractValue.Make(PerceptionResult({}, {})))
        initial = PlannerState(q_rest=tuple(park_q(scenario)))
        self._index = self.DeclareAbstractState(AbstractValue.Make(initial))
        ticket = {self.abstract_state_ticket(self._index), self.time_ticket()}
        self.DeclareVectorOutputPort("desired_state", BasicVector(12), self._calc_desired,
                                     prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort("grip", lambda: AbstractValue.Make(GripCommand()),
                                       self._calc_grip, prerequisites_of_calc=ticket)
        self.DeclarePeriodicUnrestrictedUpdateEvent(scenario.control_period, 0.0, self._update)
        self.progress = None  # a callable(cells done) for a progress bar (a side effect only)
        self.DeclarePeriodicPublishEvent(PROGRESS_PERIOD, 0.0, self._publish_progress)

    def _publish_progress(self, context):
        if self.progress is not None:
            self.progress(self.planner_state(context).next_index)
        return EventStatus.Succeeded()

    def planner_state(self, context) -> PlannerState:
        """The PlannerState in this system's `context`."""
        return context.get_abstract_state(self._index).get_value()

    # -- outputs ------------------------------------------------------------------------

    def _calc_desired(self, context, output) -> None:
        s = self.planner_state(context)
        if s.traj is None:
            output.SetFromVector(np.concatenate([s.q_rest, np.zeros(6)]))
            return
        q, qd, _ = s.traj.sample(context.get_time() - s.t_start)
        output.SetFromVector(np.concatenate([q, qd]))

    def _calc_grip(self, context, output) -> None:
        s = self.planner_state(context)
        held = None
        if s.traj is not None and s.carrying:
            tl = context.get_time() - s.t_start
            if s.hold[0] <= tl < s.hold[1]:
                held = s.cell
        output.set_value(GripCommand(held, s.round))

    # -- the update ---------------------------------------------------------------------

    def _update(self, context, state):
        s = self.planner_state(context)
        t = context.get_time()
        if s.traj is not None and t < s.t_start + s.traj.duration - 1e-9:
            return EventStatus.DidNothing()
        if s.done:
            return EventStatus.ReachedTermination(self, "every cell is done")
        perception: PerceptionResult = self.candidates_port.Eval(context)
        if perception.stopped is not None and s.next_index == 0:
            return self._stop(s, perception, state, t)
        t0 = time.perf_counter()
        selector = s.selector if s.selector is not None else self.make_selector(perception)
        checks = s.place_checks if s.place_checks is not None else self.make_place_checks()
        q = np.array(s.traj.end_q if s.traj is not None else s.q_rest)
        records = list(s.records)
        k, traj, rec = s.next_index, None, None
        while k < len(self.order) and traj is None:
            rc = self.order[k]
            k += 1
            rec, traj = self.plan_cell(rc, perception, selector, q, t, s.n_placed, checks,
                                       first=not records)
            records.append(rec)
        done = traj is None
        pick = isinstance(traj, PickPlaceTrajectory)
        new = PlannerState(
            next_index=k,
            traj=traj,
            t_start=t,
            cell=(rec.row, rec.col) if pick else None,
            hold=(traj.phase("close").t_end, traj.phase("open").t_start) if pick else (0.0, 0.0),
            carrying=pick and not rec.empty,
            q_rest=tuple(q),
            records=tuple(records),
            n_placed=rec.place_index + 1 if pick else s.n_placed,
            round=rec.round if pick else s.round,
            selector=selector,
            place_checks=checks,
            planning_time_s=s.planning_time_s + time.perf_counter() - t0,
            done=done,
        )
        state.get_mutable_abstract_state(self._index).set_value(new)
        if done:
            return EventStatus.ReachedTermination(self, "every cell is done")
        return EventStatus.Succeeded()

    def _stop(self, s: PlannerState, perception: PerceptionResult, state, t: float):
        """The tray stopped before its first pick (perception.stopped: registration refused
        it): every cell recorded with the reason, no grasp tried; the gantry makes the views
        registration took, then parks."""
        head = perception.head_capture
        records, traj = [], None
        for rc in self.order:
            empty = self.truth.cell(*rc).empty
            records.append(CellRecord(rc[0], rc[1], empty, "empty" if empty else "skipped",
                                      reason=perception.stopped, skip="tray stopped"))
        q = np.array(s.q_rest)
        if head is not None and head.stops_W:
            traj = plan_captures(q, list(head.stops_W), self.scenario.head_camera.capture_dwell,
                                 self.scenario.motion_config(), p_WT=self.p_WT)
            records[0] = replace(records[0], breakdown=breakdown(traj))
        state.get_mutable_abstract_state(self._index).set_value(replace(
            s, next_index=len(self.order), traj=traj, t_start=t, records=tuple(records),
            done=traj is None))
        if traj is None:
            return EventStatus.ReachedTermination(self, "the tray was stopped")
        return EventStatus.Succeeded()

    def belief(self, perception: PerceptionResult) -> np.ndarray:
        """(4, 4) X_NB: where the machine believes the tray stands in its nominal frame N (the
        head camera's registration; the identity without one)."""
        head = perception.head_capture
        return np.eye(4) if head is None else head.X_NB

    def make_selector(self, perception: PerceptionResult) -> GraspSelector:
        """The tray's GraspSelector: the verifier of the scenario's verify mode (a head depth
        verifier knows the tray's cells and walls, not its plants, and asks perception's head
        camera for its images), its refine section and perception's survey; unverified grasps
        are planned on the truth."""
        sc = self.scenario
        head = perception.head_capture
        # The truth verifier sees the tray as it stands, in the frame the machine believes it
        # in; the others know the tray's cells and walls as the machine believes them.
        world = self.truth
        if sc.verify == "truth":
            world = moved(self.truth, np.linalg.inv(self.belief(perception)) @ self.X_NT)
        verifier = make_verifier(
            sc.verify, world, sc.verifier_config(), depth_source=sc.depth_source,
            obstacles=perception.obstacles, capture=None if head is None else head.capture,
            camera_at=None if head is None else head.camera_at,
            soil_range=sc.world.substrate_depth_range)
        return GraspSelector(verifier, sc.refine, survey=perception.survey, world=self.truth)

    def make_place_checks(self) -> PlaceChecks | None:
        """The tray's place checks, None with verification off (nothing is checked then)."""
        return None if self.scenario.verify == "off" else PlaceChecks(self.scenario, self.places)

    def plan_cell(self, rc: tuple[int, int], perception: PerceptionResult,
                  selector: GraspSelector, q: np.ndarray, t: float, n_placed: int,
                  checks: PlaceChecks | None = None, first: bool = False
                  ) -> tuple[CellRecord, JointTrajectory | None]:
        """(CellRecord, trajectory or None) of cell rc: the selector's grasp from its
        candidates, planned from the rest state q (6,), starting at time t (s), released at
        the n_placed-th place pose or a later one that passes `checks` (None: no place check),
        after the stops for the head-camera views its selection took (the `first` cell's also
        those registration took). A cell without a grasp whose selection took views gets those
        stops alone. Grasps are chosen in the frame the machine believes the tray in and moved
        into the nominal one (belief) for the motion."""
        truth_cell = self.truth.cell(*rc)
        base = CellRecord(rc[0], rc[1], truth_cell.empty,
                          "empty" if truth_cell.empty else "skipped")
        head = perception.head_capture
        first_view = 0 if head is None or first else len(head.stops_W)
        X_NB = self.belief(perception)

        def stops() -> list[tuple[float, float]]:
            """The gantry's (x, y) world for the views taken in this cell so far."""
            return [] if head is None else list(head.stops_W[first_view:])

        def plan(grasp: TrayGrasp, cell: CellGeometry, verdict: Verdict | None):
            heights = CellHeights.approach(cell, self.scenario.motion_config())
            clear = None if verdict is None else min(verdict.clearance["leaf"],
                                                     verdict.clearance["stem"])
            return self._plan(grasp, cell, heights, q, n_placed, stops(), clear, checks,
                              X_NB), heights

        choice = selector.select(rc, perception.candidates.get(rc, ()), plan,
                                 perception.perceived_empty.get(rc, False))
        if choice.grasp is None:
            if not truth_cell.empty:  # a seedling left in the tray
                base = replace(base, reason=choice.reason, skip=choice.skip, tried=choice.tried)
            elif choice.skip not in ("perceived empty", "no candidate"):
                base = replace(base, reason=choice.reason, tried=choice.tried)
            if not stops():
                return base, None
            try:
                views = plan_captures(q, stops(), self.scenario.head_camera.capture_dwell,
                                      self.scenario.motion_config(), p_WT=self.p_WT)
            except ValueError:  # no stop is reachable: the views could not have been taken
                return base, None
            return replace(base, breakdown=breakdown(views)), views
        (traj, place, index, verdict), heights = choice.plan
        rnd = index // self.places.count
        if verdict is not None:  # the plant, as the machine knows it, is in the destination
            g = choice.grasp.moved(X_NB)
            shift = (np.asarray(place[:3]) - self.places.p_WD
                     - (g.x, g.y, traj.info.z_insert - self.p_WT[2]))
            plant = moved_parts(selector.plant_parts(choice.grasp, rc), X_NB)
            checks.placed(index, moved_plant(plant, shift, f"placed_r{rc[0]}c{rc[1]}"))
        return replace(
            base,
            outcome="empty" if truth_cell.empty else "picked",
            grasp=choice.grasp,
            clearance=None if choice.verdict is None else dict(choice.verdict.clearance),
            tried=choice.tried,
            refined=choice.refined,
            t_start=t,
            t_lift=t + traj.phase("lift").t_start,
            t_release=t + traj.phase("open").t_end,
            t_end=t + traj.duration,
            cycle_time=traj.pick_cycle_time,
            place=place,
            round=rnd,
            place_index=index,
            place_clearance=None if verdict is None else dict(verdict.clearance),
            breakdown=breakdown(traj),
            insertion_z=traj.info.z_insert - self.p_WT[2],
            soil_z=heights.substrate_z,
            canopy_top_z=heights.canopy_top_z,
            e_z=traj.info.z_e - self.p_WT[2],
        ), traj

    def _plan(self, grasp: TrayGrasp, cell: CellGeometry, heights: CellHeights, q: np.ndarray,
              n_placed: int, stops: list[tuple[float, float]], clearance: float | None,
              checks: PlaceChecks | None, X_NB: np.ndarray | None = None):
        """(trajectory, release pose, place index, place Verdict or None) of a grasp checked on
        `cell` (its verified leaf and stem clearance, m, or None: MotionConfig.fast_clearance),
        from the rest state q, after the camera stops: the first place from the
        n_placed-th on (at most one destination's worth) that passes the place check; a
        ValueError when none does or the motion is out of reach. X_NB: the believed tray in the
        nominal frame (the grasp is moved by it for the motion; default: the identity)."""
        m = self.scenario.motion_config()
        plug = HeldPlug.of_cell(cell, grasp, heights.substrate_z, m.pick.insertion_depth)
        grasp = grasp.moved(np.eye(4) if X_NB is None else X_NB)
        closed = self.scenario.verifier_config().closed_width(grasp.w)
        config = replace(m, closed_opening=closed, release_opening=grasp.w)
        # The wrist angle the plan will use at the grip (phi or phi + pi, nearer the start).
        phi = nearest_symmetric_angle(grasp.phi, float(q[3]), joint_limits()[3])
        first = None
        for index in range(n_placed, n_placed + self.places.count):
            place, _ = self.places.pose(index, phi, plug)
            if checks is None:
                verdict = None
                break
            verdict = checks.check(index, place, grasp.w, plug)
            if verdict.ok:
                break
            first = first or verdict.reasons[0]
        else:
            raise ValueError(f"place: no destination cell of {self.places.count} passes the "
                             f"place check ({first})")
        traj = plan_pick_and_place(grasp, heights, q, place, config, p_WT=self.p_WT,
                                   captures=stops,
                                   capture_dwell=self.scenario.head_camera.capture_dwell,
                                   clearance=clearance)
        return traj, place, index, verdict
