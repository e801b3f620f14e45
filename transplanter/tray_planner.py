"""The tray planner: cell by cell, the grasp the selection policy chooses, planned for the motion.

`TrayPlanner` is the plain policy of one tray's run (no Drake; the PlannerSystem calls it, tests
and benchmarks call it without a diagram). Made from the scenario, the tray as the machine
knows it and perception's result, it visits the cells in the scenario's order (`cell_order`,
serpentine by default); `plan_next(q, t)` plans the next cell that gets a motion: it hands the
cell's ranked candidates to the tray's planning.selection.GraspSelector (its verifier from the
scenario's verify mode by planning.verification.make_verifier, its refine section and the
perception's survey), which returns the first verified grasp that planning.motion can plan,
or why the cell is skipped. The motion is planned on the soil level and canopy top of the model
the grasp was checked on; grasps are chosen in the frame the machine believes the tray in (its
head camera's registration, X_NB) and moved by it into the nominal frame for the motion.

The fingers close by the verifier's `closing_stroke` per blade (to `closed_width(w)`, the width
the verifier checked) and reopen to w at the place pose. The release pose puts the plug bottom
`place_clearance` above the destination cell's bottom, with the wrist angle of the grip (the
square plug stays aligned with the cells). With verification on, the place is checked before it
is planned (planning.place_check: the fingers' and the plug's columns against the destination's
walls and the plants released in it so far, as the verifier's model showed each); a rejected
place moves on to the next destination cell (left empty), and a grasp with no acceptable place
within one tray's worth of cells is not chosen.

The planner knows the tray as a machine does: its cells and walls, and what perception saw. The
ground truth reaches it only as the world model of a mode that stands in for a perfect sensor
(TrayTruth: the truth verifier's world, and the world unverified grasps are planned on), never
as which cells hold a seedling: the records say what the machine did, and the audit labels
their outcomes (transplanter.damage.label_records).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from planning.grasp import TrayGrasp
from planning.gripper import joint_limits
from planning.motion import (
    CellHeights,
    JointTrajectory,
    PickPlaceTrajectory,
    breakdown,
    concatenate,
    nearest_symmetric_angle,
    plan_captures,
    plan_move,
    plan_pick_and_place,
    split_after,
)
from planning.pick_check import cell_after_lift, plug_in_gripper
from planning.place_check import HeldPlug, PlaceChecker, moved_plant
from planning.selection import GraspSelector, Unplannable
from planning.verification import make_verifier
from planning.verifier import Verdict
from planning.world_model import CellGeometry, WorldModel, known_tray, moved, moved_parts
from sim.camera import gripper_camera_model
from sim.trays import tray_standard
from sim.world import grow_tray
from sim.world_config import WorldConfig
from transplanter.head_camera import HeadBelief, HeadCamera, SimulatedHeadCamera
from transplanter.scenario import Order, Scenario
from transplanter.tray_perception import PerceptionResult


def cell_order(rows: int, cols: int, order: Order, max_cells: int = 0
               ) -> tuple[tuple[int, int], ...]:
    """The (row, col) visiting order: "serpentine" (row 0 along +x, row 1 back, ...) or
    "row-major"; the first `max_cells` of it (0: all)."""
    cells = []
    for r in range(rows):
        cols_r = range(cols) if order == "row-major" or r % 2 == 0 else range(cols - 1, -1, -1)
        cells.extend((r, c) for c in cols_r)
    return tuple(cells[:max_cells] if max_cells else cells)


@dataclass(frozen=True)
class CellRecord:
    """What the machine did in one cell. reason, skip: why no seedling was picked there (one
    line; one of planning.selection.SKIP_KINDS), None when a pick ran; grasp: the executed
    tray-frame grasp (None when nothing ran); clearance: the verifier's signed clearances (m)
    of that grasp {leaf, stem, wall} (None with verification off); tried: grasps checked
    (candidates and refinements: verified, or with head captures screened out by the survey);
    refined: the executed grasp is a refinement of a rejected candidate; times in s of simulated
    time: t_start, t_lift (lift begins: the seedling leaves the tray), t_release (the fingers
    have opened at the place pose), t_end; cycle_time: the pick's cycle time; place: the release
    pose (x, y, z m, phi rad, world), the destination round and the place's index in the
    destination's order; place_clearance: the place check's signed clearances (m) {leaf, stem,
    wall} (None with verification off); breakdown: seconds of what ran for this cell by part of
    the cycle (planning.motion.BREAKDOWN; a skipped cell's head-camera stops only), None when
    nothing ran; insertion_z, e_z, soil_z, canopy_top_z: the tray-frame heights (m) the
    executed motion used: the tips at the grip, point E (V1 -> V2), the substrate surface and
    the canopy top of the model the grasp was checked on. empty, outcome: the audit's labels
    from the ground truth (transplanter.damage.label_records: whether the cell holds no
    seedling, and transplanter.damage.OUTCOMES); None as the planner records a cell. check:
    what the pick's check after the lift found (PICK_CHECKS; None: not checked), attempts: the
    picks made in the cell. gripper, load: the head's gripper slot that picked it and the
    index of its load (transplanter.head_planner; None for the gantry gripper's picks)."""

    row: int
    col: int
    reason: str | None = None
    skip: str | None = None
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
    check: str | None = None
    attempts: int = 0
    gripper: int | None = None
    load: int | None = None
    empty: bool | None = None
    outcome: str | None = None


PICK_CHECKS = ("picked", "slipped", "dropped", "broken")
"""What a checked pick came to: placed; its plug left in the cell after every retry (or not
seen to rise and not in the gripper); lifted, then not in the gripper; broken, its substrate
left in the cell (the part lifted let go at the reject point)."""

HELD_ON = float("inf")
"""A Step's hold end when the plug stays held into the next Step."""


@dataclass(frozen=True)
class Step:
    """What the gantry does next: `traj` from time t_start (s), a pick and place or a skipped
    cell's head-camera stops; for a pick, the cell picked and the window (close end, open
    start) of traj's local time in which its plug is held between the fingers."""

    traj: JointTrajectory
    t_start: float
    cell: tuple[int, int] | None = None
    hold: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class TrayTruth:
    """The ground truth a simulation lends the modes that stand in for a perfect sensor: the
    tray as it stands (`world`, its frame T) and where it stands in the nominal frame N
    (`X_NT`, sim.faults' tray fault). The truth verifier sees it in the frame the machine
    believes the tray in (`as_believed`); unverified grasps are planned on `world`."""

    world: WorldModel
    X_NT: np.ndarray = field(default_factory=lambda: np.eye(4))

    def as_believed(self, X_NB: np.ndarray) -> WorldModel:
        """The truth in the frame the machine believes the tray in (X_NB (4, 4): that frame in
        the nominal one)."""
        return moved(self.world, np.linalg.inv(X_NB) @ self.X_NT)


def park_q(scenario: Scenario) -> np.ndarray:
    """The gantry's joint vector at rest when imaging: TCP at scene.park_tcp_W, wrist 0, fingers
    fully open (sim.scene.add_gantry's defaults)."""
    lim = joint_limits()
    return np.array([*scenario.scene.park_tcp_W, 0.0, lim[4].upper, lim[5].upper])


def source_tray(scenario: Scenario, world: WorldModel) -> WorldModel:
    """What the machine knows of the source tray before it looks: the cells and walls of
    `world` (planning.world_model.known_tray), its soil at the deepest fill the scenario
    allows."""
    return known_tray(world, -scenario.world.substrate_depth_range[1])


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

    def pose(self, i: int, phi: float, plug: HeldPlug) -> tuple[float, float, float, float]:
        """The release pose (x, y, z, phi) world of the i-th pick gripped at wrist angle phi
        holding `plug` (its offset from the TCP and its bottom's depth below the tips, the
        numbers the place check uses): the TCP keeps its offset from the plug's centre (no
        rotation in the carry), so that the plug lands centred in the destination cell."""
        j = i % self.count
        if self.explicit:
            return tuple(float(v) for v in self.explicit[j])
        x, y = self.xy(i)
        x, y = x - plug.offset[0], y - plug.offset[1]
        z = (self.p_WD[2] - self.tray.depth + self.scenario.destination.place_clearance
             + plug.below_tips)
        return x, y, float(z), float(phi)


class PlaceChecks:
    """The place checks of one tray's run (planning.place_check): every release of `schedule`
    is checked against the destination (frame D: the world less p_WD; at explicit poses the
    plants released there and no walls) and the plants released in its current round."""

    def __init__(self, scenario: Scenario, schedule: PlaceSchedule):
        self.schedule = schedule
        world = (destination_world(scenario) if not schedule.explicit else
                 WorldModel(0, 0, 0, np.ones(2), ()))
        self.lift_D = (float(scenario.world.p_WT[2]) + scenario.motion.lift_height
                       - schedule.p_WD[2])
        cfg = scenario.verifier_config()
        gripper = scenario.head.gripper()
        self.current = PlaceChecker(world, cfg, self.lift_D, gripper)  # this round's plants
        self.empty = PlaceChecker(world, cfg, self.lift_D, gripper)  # a destination brought in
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


@dataclass(frozen=True)
class Place:
    """A release the place search chose: its pose (x, y, z, phi world), its index in the
    destination's order and the place check's Verdict (None with verification off)."""

    pose: tuple[float, float, float, float]
    index: int
    verdict: Verdict | None


@dataclass(frozen=True)
class PlannedPick:
    """What the planner made of a grasp the selector accepted: its trajectory, its release and
    the heights it was planned on."""

    traj: PickPlaceTrajectory
    place: Place
    heights: CellHeights
    grasp: TrayGrasp
    cell: CellGeometry
    verdict: Verdict | None


@dataclass
class PendingPick:
    """A checked pick under way: its record's index, the plan of its current attempt (0 the
    first), the rest of that attempt's motion after the stop now reached ("cell": over the
    cell after the lift; "gripper": over the gripper camera), the cell check's state, the
    gantry state at the grip and the seconds run so far by part of the cycle."""

    index: int
    planned: PlannedPick
    rest: JointTrajectory
    stage: str
    q_grip: np.ndarray
    attempt: int = 0
    state: str | None = None
    seconds: dict[str, float] = field(default_factory=dict)


class TrayPlanner:
    """The plan of one tray's run (see the module docstring); it keeps the records, the next
    cell, the destination's places and the head camera's log as it goes.

    tray: the source tray as the machine knows it (source_tray: cells and walls); p_WT: where
    the machine believes the tray's origin (its nominal pose, world); perception: what the
    tray's perception saw; truth: the TrayTruth the truth verifier and unverified planning
    need (verify truth or off); head_sensor: the simulated head camera head depth verification
    asks for images (its belief from perception.head); pick_sensor: the simulated sensors
    (transplanter.pick_sensor.PickSensor) each pick is checked with after its lift (None: picks
    are not checked)."""

    def __init__(self, scenario: Scenario, tray: WorldModel, p_WT, perception: PerceptionResult,
                 *, truth: TrayTruth | None = None,
                 head_sensor: SimulatedHeadCamera | None = None, pick_sensor=None):
        t0 = time.perf_counter()
        if scenario.verify in ("truth", "off") and truth is None:
            raise ValueError(f"verify {scenario.verify}: the planner needs the TrayTruth it "
                             f"plans on")
        self.scenario = scenario
        self.tray = tray
        self.p_WT = np.asarray(p_WT, dtype=float)
        self.perception = perception
        self.truth = truth
        self.motion = scenario.motion_config()
        self.order = cell_order(tray.rows, tray.cols, scenario.order, scenario.max_cells)
        self.places = PlaceSchedule(scenario)
        belief = perception.head
        self.X_NB = np.eye(4) if belief is None else np.asarray(belief.X_NB, dtype=float)
        X_WN = np.eye(4)
        X_WN[:3, 3] = self.p_WT
        self.head = (None if belief is None or head_sensor is None else
                     HeadCamera(scenario, X_WN, head_sensor, belief))
        self.pick_sensor = pick_sensor
        self.check_head = None if pick_sensor is None else HeadCamera(
            scenario, X_WN, pick_sensor.head, belief or HeadBelief())
        self.pending: PendingPick | None = None
        stopped = perception.stopped is not None
        self.selector = None if stopped else self.make_selector()
        self.checks = (None if stopped or scenario.verify == "off" else
                       PlaceChecks(scenario, self.places))
        self.records: list[CellRecord] = []
        self.next_index = 0  # the next cell of `order`
        self.n_placed = 0  # the index of the next place in the destination's order
        self.round = 0  # full destination trays conveyed away
        self.planning_time_s = time.perf_counter() - t0

    def make_selector(self) -> GraspSelector:
        """The tray's GraspSelector: the verifier of the scenario's verify mode (the truth
        verifier sees the truth as the machine believes the tray; a head depth verifier knows
        the tray's cells and walls, not its plants, and asks the head camera for its images),
        its refine section and perception's survey; unverified grasps are planned on the
        truth."""
        sc, p = self.scenario, self.perception
        world = self.tray if self.truth is None else (
            self.truth.as_believed(self.X_NB) if sc.verify == "truth" else self.truth.world)
        verifier = make_verifier(
            sc.verify, world, sc.verifier_config(), depth_source=sc.depth_source,
            obstacles=p.obstacles, capture=None if self.head is None else self.head.capture,
            camera_at=None if self.head is None else self.head.camera_at,
            soil_range=sc.world.substrate_depth_range, gripper=sc.head.gripper())
        return GraspSelector(verifier, sc.refine, survey=p.survey,
                             world=self.truth.world if sc.verify == "off" else None)

    def plan_next(self, q: np.ndarray, t: float) -> Step | None:
        """The next Step from the rest state q (6,) at time t (s): the cells in order are
        planned (and recorded) until one gets a motion; None when none is left. A tray that
        perception stopped gets every cell recorded with the reason and, when registration
        took views, the gantry's stops for them."""
        t0 = time.perf_counter()
        try:
            if self.perception.stopped is not None:
                return None if self.next_index else self._stop(q, t)
            if self.pending is not None:
                step = self._checked(q, t)
                if step is not None:
                    return step
            traj = rec = None
            while self.next_index < len(self.order) and traj is None:
                rc = self.order[self.next_index]
                self.next_index += 1
                rec, traj = self.plan_cell(rc, q, t, first=not self.records)
                self.records.append(rec)
            if traj is None:
                return None
            if not isinstance(traj, PickPlaceTrajectory):
                return Step(traj, t)
            if self.pick_sensor is not None:
                self.pending = PendingPick(len(self.records) - 1, self._planned, traj, "cell",
                                           traj.phase("close").q_end)
                return self._attempt(traj, t)
            self._placed(self._planned)
            return Step(traj, t, (rec.row, rec.col),
                        (traj.phase("close").t_end, traj.phase("open").t_start))
        finally:
            self.planning_time_s += time.perf_counter() - t0

    def _stop(self, q: np.ndarray, t: float) -> Step | None:
        why = self.perception.stopped
        self.records = [CellRecord(r, c, reason=why, skip="tray stopped") for r, c in self.order]
        self.next_index = len(self.order)
        stops = () if self.perception.head is None else self.perception.head.stops_W
        if not stops:
            return None
        traj = plan_captures(q, list(stops), self.scenario.head_camera.capture_dwell,
                             self.motion, p_WT=self.p_WT)
        self.records[0] = replace(self.records[0], breakdown=breakdown(traj))
        return Step(traj, t)

    def plan_cell(self, rc: tuple[int, int], q: np.ndarray, t: float, first: bool = False
                  ) -> tuple[CellRecord, JointTrajectory | None]:
        """(CellRecord, trajectory or None) of cell rc: the selector's grasp from its
        candidates, planned from the rest state q (6,), starting at time t (s), released at the
        next place that passes the place check, after the stops for the head-camera views its
        selection took (the `first` cell's also those registration took). A cell without a
        grasp whose selection took views gets those stops alone."""
        first_view = 0 if self.head is None or first else len(self.head.stops_W)
        plan = functools.partial(self.plan_grasp, q=q, first_view=first_view)
        p = self.perception
        choice = self.selector.select(rc, p.candidates.get(rc, ()), plan,
                                      p.perceived_empty.get(rc, False))
        if choice.grasp is None:
            rec = CellRecord(rc[0], rc[1], reason=choice.reason, skip=choice.skip,
                             tried=choice.tried)
            stops = self.stops(first_view)
            if not stops:
                return rec, None
            try:
                views = plan_captures(q, stops, self.scenario.head_camera.capture_dwell,
                                      self.motion, p_WT=self.p_WT)
            except ValueError:  # no stop is reachable: the views could not have been taken
                return rec, None
            return replace(rec, breakdown=breakdown(views)), views
        planned: PlannedPick = choice.plan
        traj, place = planned.traj, planned.place
        self._planned = planned
        return CellRecord(
            rc[0], rc[1],
            grasp=choice.grasp,
            clearance=None if choice.verdict is None else dict(choice.verdict.clearance),
            tried=choice.tried,
            refined=choice.refined,
            t_start=t,
            t_lift=t + traj.phase("lift").t_start,
            t_release=t + traj.phase("open").t_end,
            t_end=t + traj.duration,
            cycle_time=traj.pick_cycle_time,
            place=place.pose,
            round=place.index // self.places.count,
            place_index=place.index,
            place_clearance=None if place.verdict is None else dict(place.verdict.clearance),
            breakdown=breakdown(traj),
            insertion_z=traj.info.z_insert - self.p_WT[2],
            soil_z=planned.heights.substrate_z,
            canopy_top_z=planned.heights.canopy_top_z,
            e_z=traj.info.z_e - self.p_WT[2],
            attempts=1,
        ), traj

    def _placed(self, planned: PlannedPick) -> None:
        """The plug of `planned` goes to its place: the destination's next place is the one
        after it, and the place checks see the plant there (as the machine knows it)."""
        place, traj, rc = planned.place, planned.traj, (planned.cell.row, planned.cell.col)
        if place.verdict is not None:  # the plant, as the machine knows it, is in the destination
            self.checks.placed(place.index, self.released_plant(planned.grasp, rc, place.pose,
                                                                traj.info.z_insert))
        self.n_placed = place.index + 1
        self.round = place.index // self.places.count

    def released_plant(self, grasp: TrayGrasp, rc: tuple[int, int], pose: Sequence[float],
                       z_insert_W: float) -> list:
        """The leaf and stem parts (destination frame D) of cell rc's plant, as the machine
        knows it, once released at `pose` (x, y, z TCP world) having been gripped by `grasp`
        (the believed tray frame) with the tips at world height z_insert_W."""
        g = grasp.moved(self.X_NB)
        shift = (np.asarray(pose[:3]) - self.places.p_WD
                 - (g.x, g.y, z_insert_W - self.p_WT[2]))
        plant = moved_parts(self.selector.plant_parts(grasp, rc), self.X_NB)
        return moved_plant(plant, shift, f"placed_r{rc[0]}c{rc[1]}")

    def _attempt(self, traj: PickPlaceTrajectory, t: float) -> Step:
        """The pending pick's attempt `traj` from time t up to the stop over the cell."""
        p = self.pending
        head, p.rest = split_after(traj, "check")
        p.stage, p.q_grip = "cell", traj.phase("close").q_end
        rec = self.records[p.index]
        self.records[p.index] = replace(rec, t_lift=t + traj.phase("lift").t_start)
        return self._run(head, t, traj.phase("close").t_end)

    def _run(self, traj: JointTrajectory, t: float, hold_start: float = 0.0,
             hold_end: float = HELD_ON) -> Step:
        """The pending pick's Step of `traj` from t, its seconds counted."""
        p = self.pending
        for part, sec in breakdown(traj).items():
            p.seconds[part] = p.seconds.get(part, 0.0) + sec
        rec = self.records[p.index]
        return Step(traj, t, (rec.row, rec.col), (hold_start, hold_end))

    def _finish(self, check: str, t_end: float, placed: bool) -> None:
        """The pending pick ends as `check` (PICK_CHECKS) at t_end (s); `placed`: released at
        its place. Its cycle time is the seconds its motion ran (the steps start at the
        planner's updates, up to a control period after the previous one ended)."""
        p = self.pending
        rec = self.records[p.index]
        rec = replace(rec, check=check, attempts=p.attempt + 1, t_end=t_end,
                      cycle_time=sum(p.seconds.values()), breakdown=dict(p.seconds))
        if not placed:
            rec = replace(rec, t_release=None, place=None, place_index=None,
                          place_clearance=None)
        self.records[p.index] = rec
        self.pending = None

    def _checked(self, q: np.ndarray, t: float) -> Step | None:
        """The pending pick's next Step after the stop reached at the rest state q (6,) at time
        t (s), by what that stop's camera shows (see PICK_CHECKS), or None when the pick has
        ended without more motion."""
        p, sensor = self.pending, self.pick_sensor
        planned = p.planned
        cell = planned.cell
        if p.stage == "cell":
            sensor.lift((cell.row, cell.col), p.attempt)
            camera = self.check_head.camera_at(*cell.centre[:2])
            # An emptied cell shows its bottom or, through its open bottom, the table's top
            # (world z = 0) where that stands higher.
            check = cell_after_lift(self.check_head.capture(camera), camera, cell,
                                    planned.heights.substrate_z,
                                    max(-cell.depth, -float(self.p_WT[2])))
            p.state = check.state
            if check.state == "plug left":
                if p.attempt < self.scenario.pick_check.retries:
                    try:
                        again = self.plan_grasp(planned.grasp, cell, planned.verdict, q=q,
                                                first_view=len(self.stops(0)))
                    except ValueError:
                        again = None
                    if isinstance(again, PlannedPick):
                        p.attempt += 1
                        p.planned = again
                        return self._attempt(again.traj, t)
                self._finish("slipped", t, False)
                return None
            if check.state == "substrate left":
                reject = self._reject(q, planned.grasp.w)
                step = self._run(reject, t, 0.0, reject.phase("open").t_start)
                self._finish("broken", t + reject.duration, False)
                return step
            head, p.rest = split_after(p.rest, "gripper_check")
            p.stage = "gripper"
            return self._run(head, t)
        expected = self.p_WT[2] - cell.depth + (q[2] - p.q_grip[2])
        camera = gripper_camera_model(self.scenario.pick_check.gripper_camera)
        if plug_in_gripper(sensor.gripper_view(p.q_grip, q, (cell.row, cell.col)), camera,
                           expected):
            self._placed(planned)
            step = self._run(p.rest, t, 0.0, p.rest.phase("open").t_start)
            self.records[p.index] = replace(self.records[p.index],
                                            t_release=t + p.rest.phase("open").t_end)
            self._finish("picked", t + p.rest.duration, True)
            return step
        self._finish("dropped" if p.state == "lifted" else "slipped", t, False)
        return None

    def _reject(self, q: np.ndarray, w: float) -> JointTrajectory:
        """From the rest state q (6,) to the reject point at the same height, opening to w (m)
        there (a broken plug let go off every tray)."""
        x, y = self.scenario.pick_check.reject_W
        there = np.r_[x, y, q[2:]]
        opened = np.r_[there[:4], 0.5 * w, 0.5 * w]
        return concatenate([plan_move(q, there, self.motion, name="carry"),
                            plan_move(there, opened, self.motion, name="open")])
    def stops(self, first_view: int) -> list[tuple[float, float]]:
        """The gantry's (x, y) world of the head-camera views taken from the `first_view`-th
        on (none without a head camera)."""
        return [] if self.head is None else list(self.head.stops_W[first_view:])

    def plan_grasp(self, grasp: TrayGrasp, cell: CellGeometry, verdict: Verdict | None, *,
                   q: np.ndarray, first_view: int) -> PlannedPick | Unplannable:
        """The PlannedPick of a grasp checked on `cell` (its Verdict, or None unverified), from
        the rest state q after the stops for the views from the `first_view`-th on: released at
        the first place that passes the place check (find_place), or Unplannable when none
        does; planning.motion's ValueError when the motion is out of reach."""
        heights = CellHeights.approach(cell, self.motion)
        clearance = None if verdict is None else min(verdict.clearance["leaf"],
                                                     verdict.clearance["stem"])
        plug = HeldPlug.of_cell(cell, grasp, heights.substrate_z, self.motion.pick.insertion_depth)
        checked = grasp
        grasp = grasp.moved(self.X_NB)
        # The wrist angle the plan will use at the grip (phi or phi + pi, nearer the start).
        phi = nearest_symmetric_angle(grasp.phi, float(q[3]), joint_limits()[3])
        place = self.find_place(grasp.w, phi, plug)
        if isinstance(place, Unplannable):
            return place
        config = replace(self.motion, release_opening=grasp.w,
                         closed_opening=self.scenario.verifier_config().closed_width(grasp.w))
        stops = {}
        if self.check_head is not None:
            gripper = self.scenario.pick_check.gripper_camera
            stops = dict(
                check_stop=self.check_head.stop_for(self.check_head.camera_at(*cell.centre[:2])),
                gripper_stop=(gripper.position_W[0] - plug.offset[0],
                              gripper.position_W[1] - plug.offset[1]),
                check_dwell=self.scenario.head_camera.capture_dwell,
                gripper_dwell=gripper.capture_dwell)
        traj = plan_pick_and_place(grasp, heights, q, place.pose, config, p_WT=self.p_WT,
                                   captures=self.stops(first_view),
                                   capture_dwell=self.scenario.head_camera.capture_dwell,
                                   clearance=clearance, **stops)
        return PlannedPick(traj, place, heights, checked, cell, verdict)

    def find_place(self, w: float, phi: float, plug: HeldPlug) -> Place | Unplannable:
        """The first release from the next one on (at most one destination's worth) that passes
        the place check, opening to w (m) at wrist angle phi (rad) holding `plug`; the next one
        unchecked with verification off; Unplannable with the first rejection's reason when
        none passes."""
        first = None
        for index in range(self.n_placed, self.n_placed + self.places.count):
            pose = self.places.pose(index, phi, plug)
            verdict = None if self.checks is None else self.checks.check(index, pose, w, plug)
            if verdict is None or verdict.ok:
                return Place(pose, index, verdict)
            first = first or verdict.reasons[0]
        return Unplannable(f"place: no destination cell of {self.places.count} passes the "
                           f"place check ({first})")
