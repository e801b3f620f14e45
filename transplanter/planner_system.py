"""The planner LeafSystem: cell by cell, the first verified candidate, planned and executed.

`PlannerSystem` visits the cells in the scenario's order (serpentine by default). When the gantry
is at rest at the end of the previous pick (a periodic unrestricted update every
`control_period` checks), it takes the next cell's ranked candidates from the perception output
and, unless the cell was perceived empty, verifies them in rank order with planning.verifier's
GraspVerifier (on the ground-truth or the depth-perceived world model, or not at all with
`verify: off`) and plans the first verified one with planning.motion.plan_pick_and_place. Right
after the verifier rejects a candidate, its refinements are verified (scenario `refine`,
planning.placement.GraspRefiner: the nearest finger placements, within 6 mm and 30 degrees,
whose blades miss every leaf and stem of the verifier's own model: the truth, the overhead depth
model, or that candidate's head captures with the tray camera's survey around them); a detector
that found the seedling but not quite the grasp still gets it picked. With head captures the
survey also screens the candidates: one whose blades meet a leaf seen from above is refined
without being captured. A cell left without a verified grasp is refined once more, a little
wider (refine.retry_shift) and with head captures the survey taken more boldly
(refine.retry_slack). A cell without a verified, reachable grasp is skipped
and its reason recorded (nothing unverified is executed unless verification is off). The
trajectory starts at the update's time. With `verify: depth` and the head camera
(depth_source head) each candidate is verified on its own two head captures
(planning.head_depth.HeadDepthVerifier), and its motion is planned on the soil level and
canopy top measured in them.

The fingers close by the verifier's `closing_stroke` per blade (to `closed_width(w)`, the width
the verifier checked) and reopen to w at the place pose, so the release and the rise retrace the
verified approach. The release pose puts the plug bottom `place_clearance` above the destination
cell's bottom, with the wrist angle of the grip (the square plug stays aligned with the cells).

Outputs: `desired_state` (12,) = (q, qd) of the trajectory at the context time, for the plant's
desired-state input (PD tracking); `grip` (carry.GripCommand): the seedling between the closed
fingers, from the end of `close` to the start of `open`. State (abstract, a PlannerState): the
next cell, the current trajectory and its start time, the per-cell CellRecords, the verifier, and
the time spent planning. When every cell is done and the last trajectory has ended the update
returns ReachedTermination, which ends the one Simulator.AdvanceTo of the tray.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from planning.grasp import TrayGrasp
from planning.gripper import joint_limits
from planning.head_depth import HeadDepthVerifier
from planning.motion import (
    CellHeights,
    PickPlaceTrajectory,
    nearest_symmetric_angle,
    plan_pick_and_place,
)
from planning.placement import GraspRefiner
from planning.verifier import GraspVerifier, Verdict
from planning.world_model import WorldModel
from sim.trays import tray_standard
from transplanter.carry import GripCommand
from transplanter.perception_system import PerceptionResult
from transplanter.scenario import Scenario

SKIP_KINDS = ("perceived empty", "no candidate", "not verified", "unreachable")
"""Why a seedling is left in the tray: the detector called its cell empty; it gave no candidate;
no candidate passed the verifier; every verified candidate was out of the gantry's reach."""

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
    pose (x, y, z m, phi rad, world) and the destination round."""

    row: int
    col: int
    empty: bool
    outcome: str
    reason: str | None = None
    skip: str | None = None  # why a seedling was left: one of SKIP_KINDS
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

    def __deepcopy__(self, memo):
        return self


@dataclass(frozen=True)
class PlannerState:
    """The planner's state (see the module docstring). Immutable: updates make a new one."""

    next_index: int = 0
    traj: PickPlaceTrajectory | None = None
    t_start: float = 0.0
    cell: tuple[int, int] | None = None
    hold: tuple[float, float] = (0.0, 0.0)  # (close end, open start) of traj, local time (s)
    carrying: bool = False  # the current trajectory carries a seedling
    q_rest: tuple[float, ...] = ()
    records: tuple[CellRecord, ...] = ()
    n_placed: int = 0
    round: int = 0
    verifier: GraspVerifier | HeadDepthVerifier | None = None
    refiner: GraspRefiner | None = None  # make_refiner(verifier)
    planning_time_s: float = 0.0
    done: bool = False

    def __deepcopy__(self, memo):
        return self


def screened(grasp: TrayGrasp, cell: tuple[int, int]) -> Verdict:
    """The rejection of a candidate that the tray camera's survey shows meeting a leaf or stem
    (not verified: no capture was taken for it)."""
    return Verdict(False, ["screen: a blade meets a surface the tray camera's survey shows"],
                   {}, {}, TrayGrasp(*grasp), cell)


def known_tray(truth: WorldModel, substrate_z: float) -> WorldModel:
    """What a machine knows of a tray before it looks: the tray standard's cells (centres,
    openings, bottoms, depths) and walls of `truth`, no plant, and every cell's soil at the
    nominal level `substrate_z` (m, tray frame; a depth model measures the real one and uses
    this only where it sees no soil)."""
    cells = tuple(replace(c, substrate_z=substrate_z, stem_base=None, leaf_axis=None,
                          canopy_top_z=None) for c in truth.cells)
    return replace(truth, cells=cells, parts=tuple(truth.parts_of("wall")))


def park_q(scenario: Scenario) -> np.ndarray:
    """The gantry's joint vector at rest when imaging: TCP at scene.park_tcp_W, wrist 0, fingers
    fully open (sim.scene.add_gantry's defaults)."""
    lim = joint_limits()
    return np.array([*scenario.scene.park_tcp_W, 0.0, lim[4].upper, lim[5].upper])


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

    def xy(self, i: int) -> tuple[float, float]:
        j = i % self.count
        if self.explicit:
            return float(self.explicit[j][0]), float(self.explicit[j][1])
        r, c = divmod(j, self.tray.cols)
        centre = self.tray.cell_centre(r, c)
        return float(self.p_WD[0] + centre[0]), float(self.p_WD[1] + centre[1])

    def pose(self, i: int, phi: float, source_depth: float, substrate_z: float,
             offset: tuple[float, float] = (0.0, 0.0)
             ) -> tuple[tuple[float, float, float, float], int]:
        """(release pose (x, y, z, phi) world, round) of the i-th pick gripped at wrist angle
        phi, `offset` (m) from its plug's centre (grasp point minus cell centre, tray frame),
        from a cell of depth source_depth with its substrate at substrate_z (tray frame): the
        TCP keeps its offset so that the plug lands centred in the destination cell."""
        j, rnd = i % self.count, i // self.count
        if self.explicit:
            return tuple(float(v) for v in self.explicit[j]), rnd
        x, y = self.xy(i)
        x, y = x + offset[0], y + offset[1]  # no rotation in the carry: the offset is kept
        m = self.scenario.motion
        plug_below_tcp = source_depth + substrate_z - m.insertion_depth
        z = (self.p_WD[2] - self.tray.depth + self.scenario.destination.place_clearance
             + plug_below_tcp)
        return (x, y, float(z), float(phi)), rnd


class PlannerSystem(LeafSystem):
    """See the module docstring. Input `candidates` (PerceptionResult). Outputs `desired_state`
    (12,) and `grip` (GripCommand). `truth`: the ground-truth WorldModel of the source tray."""

    def __init__(self, scenario: Scenario, truth: WorldModel, p_WT):
        super().__init__()
        self.scenario = scenario
        self.truth = truth
        self.p_WT = np.asarray(p_WT, dtype=float)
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
        t0 = time.perf_counter()
        verifier, refiner = s.verifier, s.refiner
        if verifier is None and self.scenario.verify != "off":
            verifier = self.make_verifier(perception)
            refiner = self.make_refiner(verifier)
        q = np.array(s.traj.end_q if s.traj is not None else s.q_rest)
        records = list(s.records)
        k, traj, rec = s.next_index, None, None
        while k < len(self.order) and traj is None:
            rc = self.order[k]
            k += 1
            rec, traj = self.plan_cell(rc, perception, verifier, q, t, s.n_placed, refiner)
            records.append(rec)
        done = traj is None
        new = PlannerState(
            next_index=k,
            traj=traj,
            t_start=t,
            cell=None if traj is None else (rec.row, rec.col),
            hold=(0.0, 0.0) if traj is None else (traj.phase("close").t_end,
                                                   traj.phase("open").t_start),
            carrying=traj is not None and not rec.empty,
            q_rest=tuple(q),
            records=tuple(records),
            n_placed=s.n_placed + (traj is not None),
            round=rec.round if traj is not None else s.round,
            verifier=verifier,
            refiner=refiner,
            planning_time_s=s.planning_time_s + time.perf_counter() - t0,
            done=done,
        )
        state.get_mutable_abstract_state(self._index).set_value(new)
        if done:
            return EventStatus.ReachedTermination(self, "every cell is done")
        return EventStatus.Succeeded()

    def make_verifier(self, perception: PerceptionResult
                      ) -> GraspVerifier | HeadDepthVerifier | None:
        """The verifier of the scenario's verify mode: a GraspVerifier on the ground truth or on
        the overhead depth model, a HeadDepthVerifier on the head camera's captures (verify
        depth, depth_source head: it knows the tray's cells and walls, not its plants), or None
        (off)."""
        if self.scenario.verify == "off":
            return None
        config = self.scenario.verifier_config()
        if self.scenario.verify == "depth" and self.scenario.depth_source == "head":
            head = perception.head_capture
            if head is None:
                raise ValueError("verify depth (head): perception produced no head camera")
            # Where no soil is seen the deepest fill is assumed: the tapered cell is narrowest
            # there, so the landing check is the stricter.
            fill = self.scenario.world.substrate_depth_range
            known = known_tray(self.truth, -fill[1])
            return HeadDepthVerifier(known, head.capture, head.camera_at, verifier_config=config,
                                     highest_soil=-fill[0])
        model = self.truth if self.scenario.verify == "truth" else perception.obstacles
        if model is None:
            raise ValueError("verify depth: perception produced no obstacle model")
        return GraspVerifier(model, config=config)

    def _heights(self, model: WorldModel, rc: tuple[int, int]) -> CellHeights:
        cell = model.cell(*rc)
        if cell.canopy_top_z is not None:
            return CellHeights.from_cell(cell)
        # No canopy seen (an empty-looking cell): start the slow approach as high as allowed.
        m = self.scenario.motion
        return CellHeights(float(cell.substrate_z), m.safe_height - m.e_height - 1e-3)

    def plan_cell(self, rc: tuple[int, int], perception: PerceptionResult,
                  verifier: GraspVerifier | HeadDepthVerifier | None, q: np.ndarray, t: float,
                  n_placed: int, refiner: GraspRefiner | None = None
                  ) -> tuple[CellRecord, PickPlaceTrajectory | None]:
        """(CellRecord, trajectory or None) of cell rc: its candidates verified in rank order
        (each rejected one followed by its refinements: `refiner`, make_refiner's for a
        GraspVerifier) and the first verified, reachable one planned from the rest state q (6,),
        starting at time t (s), released at the n_placed-th place pose."""
        truth_cell = self.truth.cell(*rc)
        base = CellRecord(rc[0], rc[1], truth_cell.empty,
                          "empty" if truth_cell.empty else "skipped")
        if perception.perceived_empty.get(rc, False):
            return (base if truth_cell.empty else
                    replace(base, reason="perceived empty", skip="perceived empty")), None
        candidates = perception.candidates.get(rc, ())
        if not candidates:
            if truth_cell.empty:
                return base, None
            return replace(base, reason="no candidate", skip="no candidate"), None
        model = verifier.world if verifier is not None else self.truth
        heights = self._heights(model, rc)
        first_reason, verified, n = None, 0, 0
        for cand, verdict, refined in self._checked(candidates, verifier, refiner, rc,
                                                    perception.survey):
            n += 1
            if verdict is not None:
                if not verdict.ok:
                    first_reason = first_reason or verdict.reasons[0]
                    continue
                cand = verdict.grasp
            verified += 1
            if isinstance(verifier, HeadDepthVerifier):  # the heights this grasp was checked on
                heights = self._heights(verifier.model(cand, rc), rc)
            try:
                traj, place, rnd = self._plan(TrayGrasp(*cand), truth_cell, heights, q, n_placed)
            except ValueError as e:
                first_reason = first_reason or f"motion: {e}"
                continue
            return replace(
                base,
                outcome="empty" if truth_cell.empty else "picked",
                grasp=TrayGrasp(*cand),
                clearance=None if verdict is None else dict(verdict.clearance),
                tried=n,
                refined=refined,
                t_start=t,
                t_lift=t + traj.phase("lift").t_start,
                t_release=t + traj.phase("open").t_end,
                t_end=t + traj.duration,
                cycle_time=traj.pick_cycle_time,
                place=place,
                round=rnd,
            ), traj
        what = "verified, reachable" if verifier is not None else "reachable"
        reason = f"no {what} candidate of {len(candidates)}: {first_reason}"
        if truth_cell.empty:  # nothing was there to leave behind
            return replace(base, reason=reason, tried=n), None
        return replace(base, reason=reason, skip="unreachable" if verified else "not verified",
                       tried=n), None

    def _checked(self, candidates, verifier, refiner, rc: tuple[int, int],
                 survey: WorldModel | None = None):
        """(grasp, Verdict or None, refined) in the order tried: each candidate in rank order
        (no verdict with verification off) and, right after one the verifier rejects, up to
        refine.count refinements of it (planning.placement.GraspRefiner), each verified like
        any candidate. A GraspVerifier's refiner (`refiner`) knows its whole world model.

        With a HeadDepthVerifier the tray camera's `survey` of the cell
        (planning.depth_model.survey_model; the head views show only the blades' surroundings)
        first screens each candidate: one whose blades meet a surface the survey shows, held to
        refine.survey_slack less clearance than the verifier (the survey may place an edge a
        grid step outward), is rejected without a capture ("screen: ...") and refined on the
        survey alone; another is verified on its head captures and, if rejected, refined on the
        survey and those captures. Each refiner also sees the captures of the refinements it
        proposes in turn (not those of the other candidates: each model is conservative about
        what its own views hide, and another view's hidden regions would block what this one
        sees). Without a survey (refinement off) each candidate is verified.

        When all that verified nothing, the refiner proposes once more, for at most
        refine.count more grasps, with shifts up to refine.retry_shift across the closing
        direction; with head captures on the survey alone, asking refine.retry_slack less
        clearance (a screened candidate clear at that slack first). No refinement is verified
        twice in a cell."""
        refine = self.scenario.refine
        head = isinstance(verifier, HeadDepthVerifier)
        around = None
        if head and survey is not None:
            # A blade that fits the cell lies over the cell's own section, so the refiner needs
            # only the surfaces seen over the cell (survey parts go by the cell under them).
            around = replace(survey, parts=tuple(p for p in survey.parts if p.cell == rc))
        if not head and verifier is not None and refiner is None and refine.enabled:
            refiner = self.make_refiner(verifier)
        screen = None if around is None else GraspRefiner.for_verifier(
            around, self.scenario.verifier_config(), refine, slack=refine.survey_slack)
        tried: list[TrayGrasp] = []  # refinements verified in this cell
        for cand in candidates:
            if verifier is None:
                yield cand, None, False
                continue
            if screen is not None and not screen.clear(cand):
                # The survey shows a leaf where a blade would go: no capture for it, and its
                # refinements are sought on the survey alone.
                yield cand, screened(cand, rc), False
                refiner = copy.copy(screen)  # see() rebinds its arrays: the screen keeps its own
            else:
                verdict = verifier.verify(cand, rc)
                yield cand, verdict, False
                if verdict.ok or not refine.enabled:
                    continue
                if screen is not None:
                    refiner = copy.copy(screen)
                    refiner.see(verifier.model(cand, rc))
                elif head:
                    refiner = GraspRefiner.for_verifier(verifier.model(cand, rc),
                                                        self.scenario.verifier_config(), refine)
            yield from self._refinements(refiner, cand, rc, verifier, tried, refine.count)
        if verifier is None or not refine.enabled or (head and screen is None):
            return
        # Nothing verified so far: once more, for at most refine.count grasps, with shifts up to
        # retry_shift across the closing direction, and with head captures the survey taken more
        # boldly (retry_slack; a screened candidate clear now comes first).
        wide = replace(refine, max_shift=refine.retry_shift)
        retry = (refiner.with_config(wide) if screen is None else GraspRefiner.for_verifier(
            around, self.scenario.verifier_config(), wide, slack=refine.retry_slack))
        budget = refine.count
        for cand in candidates:
            if budget <= 0:
                break
            if screen is not None and not screen.clear(cand) and retry.clear(cand):
                budget -= 1
                yield cand, verifier.verify(cand, rc), False
            for found in self._refinements(copy.copy(retry), cand, rc, verifier, tried, budget):
                budget -= 1
                yield found

    @staticmethod
    def _refinements(refiner: GraspRefiner, cand, rc: tuple[int, int], verifier, tried: list,
                     count: int):
        """(grasp, Verdict, True) for up to `count` refinements of `cand` by `refiner`, each
        distinct from those in `tried` (which it extends) and verified; with head captures the
        refiner sees each one's captures before it proposes the next."""
        for _ in range(count):
            found = refiner.refine(cand, rc, exclude=tried)
            if not found:
                break
            tried.append(found[0])
            yield found[0], verifier.verify(found[0], rc), True
            if isinstance(verifier, HeadDepthVerifier):
                refiner.see(verifier.model(found[0], rc))

    def make_refiner(self, verifier: GraspVerifier | HeadDepthVerifier | None
                     ) -> GraspRefiner | None:
        """The GraspRefiner of a GraspVerifier's world model (its triangles gathered once), or
        None: no verification, refinement off, or a HeadDepthVerifier (whose model is made per
        candidate, and so is its refiner)."""
        if not isinstance(verifier, GraspVerifier) or not self.scenario.refine.enabled:
            return None
        return GraspRefiner.for_verifier(verifier.world, self.scenario.verifier_config(),
                                         self.scenario.refine)

    def _plan(self, grasp: TrayGrasp, cell, heights: CellHeights, q: np.ndarray,
              n_placed: int):
        m = self.scenario.motion
        closed = self.scenario.verifier_config().closed_width(grasp.w)
        config = replace(m, closed_opening=closed, release_opening=grasp.w)
        # The wrist angle the plan will use at the grip (phi or phi + pi, nearer the start).
        phi = nearest_symmetric_angle(grasp.phi, float(q[3]), joint_limits()[3])
        centre = cell.centre
        place, rnd = self.places.pose(n_placed, phi, self.source_depth, heights.substrate_z,
                                      (grasp.x - centre[0], grasp.y - centre[1]))
        traj = plan_pick_and_place(grasp, heights, q, place, config, p_WT=self.p_WT)
        return traj, place, rnd
