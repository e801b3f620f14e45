"""The planner LeafSystem: the tray planner's steps, run as the gantry's desired state.

`PlannerSystem` moves data between its ports, its Context and the plain tray planner
(transplanter.tray_planner.TrayPlanner). A periodic unrestricted update every `control_period`
checks whether the current step's trajectory has ended; when it has (or at t = 0), the update
makes the tray's TrayPlanner from the perception result on its input (once), asks it for the
next Step from the rest state, and starts that step's trajectory at the update's time. When no
step is left the update returns ReachedTermination, which ends the one Simulator.AdvanceTo of
the tray.

Outputs: `desired_state` (12,) = (q, qd) of the current trajectory at the context time (at rest
before the first and after the last), for the plant's desired-state input (PD tracking);
`grip` (carry.GripCommand): the cell picked while its plug is held between the fingers (from the
end of `close` to the start of `open`) and the destination round. State (a vector, copied at
every step for a few bytes; what the update's check and the outputs read at every step): the
current step's index in the log (-1: none), whether the tray is done, the destination round,
the step's start time, duration and hold window, the cell it picks (-1, -1: none) and the rest
state q (6,). Log (transplanter.context_log): the steps so far and the tray's TrayPlanner,
which keeps the records.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus

from planning.world_model import WorldModel
from transplanter.carry import GripCommand
from transplanter.context_log import declare_log, log_of
from transplanter.head_camera import SimulatedHeadCamera
from transplanter.lifetime import MortalLeafSystem
from transplanter.scenario import Scenario
from transplanter.tray_perception import PerceptionResult
from transplanter.tray_planner import Step, TrayPlanner, TrayTruth, cell_order, park_q

PROGRESS_PERIOD = 0.5
"""Simulated seconds between progress reports."""

_STEP, _DONE, _ROUND, _T_START, _DURATION, _HOLD_START, _HOLD_END, _ROW, _COL = range(9)
_Q = slice(9, 15)
"""The State vector (see the module docstring)."""


@dataclass
class PlannerLog:
    """The planner's log in the Context: the tray's TrayPlanner (made at the first update) and
    every Step it planned, in order."""

    planner: TrayPlanner | None = None
    steps: list[Step] = field(default_factory=list)


class PlannerSystem(MortalLeafSystem):
    """See the module docstring. Input `candidates` (PerceptionResult). Outputs `desired_state`
    (12,) and `grip` (GripCommand). The tray planner's arguments: tray, the source tray as the
    machine knows it; p_WT, where the machine believes the tray's origin (its nominal pose);
    truth, the TrayTruth of the modes that need one (verify truth or off); head_sensor, the
    simulated head camera (head depth verification); pick_sensor, the simulated sensors each pick
    is checked with after its lift (transplanter.pick_sensor)."""

    def __init__(self, scenario: Scenario, tray: WorldModel, p_WT,
                 truth: TrayTruth | None = None,
                 head_sensor: SimulatedHeadCamera | None = None, pick_sensor=None):
        super().__init__()
        self.scenario = scenario
        self.make_planner = functools.partial(TrayPlanner, scenario, tray, p_WT, truth=truth,
                                              head_sensor=head_sensor, pick_sensor=pick_sensor)
        self.order = cell_order(tray.rows, tray.cols, scenario.order, scenario.max_cells)
        self.candidates_port = self.DeclareAbstractInputPort(
            "candidates", AbstractValue.Make(PerceptionResult({}, {})))
        self._index = self.DeclareDiscreteState(self._vector(None, False, 0, park_q(scenario)))
        self._log = declare_log(self, "planner log", PlannerLog)
        ticket = {self.discrete_state_ticket(self._index), self.time_ticket()}
        self.DeclareVectorOutputPort("desired_state", BasicVector(12), self._calc_desired,
                                     prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort("grip", lambda: AbstractValue.Make(GripCommand()),
                                       self._calc_grip, prerequisites_of_calc=ticket)
        self.DeclarePeriodicUnrestrictedUpdateEvent(scenario.control_period, 0.0, self._update)
        self.progress = None  # a callable(cells done) for a progress bar (a side effect only)
        self.DeclarePeriodicPublishEvent(PROGRESS_PERIOD, 0.0, self._publish_progress)

    def tray_planner(self, context) -> TrayPlanner | None:
        """The TrayPlanner in this system's `context` (None before the first update)."""
        return log_of(self, self._log, context).planner

    @staticmethod
    def _vector(step: Step | None, done: bool, rnd: int, q, index: int = -1) -> np.ndarray:
        """The State vector of `step` (the log's index-th; None: at rest at q)."""
        if step is None:
            return np.r_[-1.0, done, rnd, 0.0, 0.0, 0.0, 0.0, -1.0, -1.0, q]
        cell = (-1.0, -1.0) if step.cell is None else step.cell
        return np.r_[index, done, rnd, step.t_start, step.traj.duration, step.hold, cell, q]

    @staticmethod
    def _state(context) -> list[float]:
        """The State vector in `context` (its numbers, copied)."""
        return context.get_discrete_state_vector().get_value().tolist()

    def _publish_progress(self, context):
        planner = self.tray_planner(context)
        if self.progress is not None:
            self.progress(0 if planner is None else planner.next_index)
        return EventStatus.Succeeded()

    def _calc_desired(self, context, output) -> None:
        x = self._state(context)
        if x[_STEP] < 0:
            output.SetFromVector(np.r_[x[_Q], np.zeros(6)])
            return
        traj = log_of(self, self._log, context).steps[int(x[_STEP])].traj
        q, qd, _ = traj.sample(context.get_time() - x[_T_START])
        output.SetFromVector(np.concatenate([q, qd]))

    def _calc_grip(self, context, output) -> None:
        x = self._state(context)
        held = None
        if x[_ROW] >= 0 and x[_HOLD_START] <= context.get_time() - x[_T_START] < x[_HOLD_END]:
            held = (int(x[_ROW]), int(x[_COL]))
        output.set_value(GripCommand(held, int(x[_ROUND])))

    def _update(self, context, state):
        x = self._state(context)
        t = context.get_time()
        if x[_STEP] >= 0 and t < x[_T_START] + x[_DURATION] - 1e-9:
            return EventStatus.DidNothing()
        if x[_DONE]:
            return EventStatus.ReachedTermination(self, "every cell is done")
        log = log_of(self, self._log, context)
        if log.planner is None:
            log.planner = self.make_planner(self.candidates_port.Eval(context))
        q = log.steps[int(x[_STEP])].traj.end_q if x[_STEP] >= 0 else np.array(x[_Q])
        step = log.planner.plan_next(q, t)
        if step is not None:
            log.steps.append(step)
        state.get_mutable_discrete_state(self._index).SetFromVector(
            self._vector(step, step is None, log.planner.round, q, len(log.steps) - 1))
        if step is None:
            return EventStatus.ReachedTermination(self, "every cell is done")
        return EventStatus.Succeeded()
