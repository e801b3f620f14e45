"""What one simulated tray produced (TrayRun), for transplanter.system's gantry and
transplanter.head_system's head alike, and where its seedlings were when (presences, for the
damage audit). Apart from both so that neither imports the other to share them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planning.world_model import WorldModel
from transplanter.carry import CarrierState
from transplanter.damage import Damage, Margin, Presence
from transplanter.scenario import Scenario
from transplanter.tray_perception import PerceptionResult
from transplanter.tray_planner import CellRecord, TrayPlanner


@dataclass
class TrayRun:
    """What one run produced: the per-cell records (in visiting order, labelled by the audit:
    transplanter.damage.label_records), the damaged seedlings, the margin (the executed grasps
    against the truth: transplanter.damage.Margin), the perception result, the tray
    planner after the run and the carrier's final state, the executed samples (times (N,) s,
    gantry states (N, 12)), and timings (s): wall time of the whole run, of the simulation, of
    the audit; the simulated time. A head of several grippers (transplanter.head_system) adds
    every gripper's states and its planned loads; `states` are then gripper 0's."""

    scenario: Scenario
    world: WorldModel
    records: tuple[CellRecord, ...]
    damage: dict[tuple[int, int], Damage]
    margin: Margin
    perception: PerceptionResult
    planner: TrayPlanner
    carrier: CarrierState
    times: np.ndarray
    states: np.ndarray
    sim_time_s: float
    wall_time_s: float
    sim_wall_s: float
    audit_wall_s: float
    build_wall_s: float
    gripper_states: tuple[np.ndarray, ...] = ()  # a head's: every gripper's states (N, 12)
    loads: tuple = ()  # a head's planned loads (transplanter.head_planner.PlannedLoad)

    def states_of(self, record: CellRecord) -> np.ndarray:
        """The executed states (N, 12) of the gripper that picked `record`."""
        if not self.gripper_states:
            return self.states
        return self.gripper_states[record.gripper or 0]


def presences(records, carrier: CarrierState, X_WT: np.ndarray, t_end: float) -> list[Presence]:
    """Where every seedling was, and when (for the damage audit), from the carrier's events: in
    the source tray until it rose with the fingers (a slipped grip leaves it there), where it
    fell from its drop on (or into the reject bin), at its release pose from the release until
    it is conveyed away."""
    out = []
    lifted = {}
    for ev in carrier.events:
        if ev.kind == "attach":
            lifted.setdefault(ev.cell, ev.t)
    for r in records:
        if not r.empty:
            out.append(Presence((r.row, r.col), 0.0, lifted.get((r.row, r.col), np.inf), X_WT))
    release = {}
    for ev in carrier.events:
        if ev.kind in ("drop", "reject"):
            out.append(Presence(ev.cell, ev.t, np.inf, ev.X))
        elif ev.kind == "release":
            release[ev.cell] = (ev.t, ev.X)
        elif ev.kind == "convey" and ev.cell in release:
            t0, X = release.pop(ev.cell)
            out.append(Presence(ev.cell, t0, ev.t, X))
    for cell, (t0, X) in release.items():
        out.append(Presence(cell, t0, np.inf, X))
    return out
