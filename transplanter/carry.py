"""The plug attachment: the seedlings as a SceneGraph geometry source, carried kinematically.

`SeedlingCarrier` registers every seedling (its plug, stem and leaves: the WorldModel parts of
its cell other than the wall and the substrate surface) on one SceneGraph frame of its own. Its
pose output (a FramePoseVector) puts each seedling's mesh frame M (the source tray frame T at
the seedling's initial pose: the meshes keep their tray-frame vertices) at

* X_WM = X_WT while it stands in the source tray;
* X_WM = X_WG(q) X_GM while it is held, where G is the wrist (TCP) frame of the executed gantry
  state q (p_WG = q[0:3], R_WG = RotZ(q[3]); planning.gripper) and X_GM = X_WG^-1 X_WM is latched
  when the fingers have closed on it;
* X_WM = X_WG X_GM latched when the fingers open at the place pose; it stays there (and moves by
  the destination's conveyor step when its tray is full and conveyed away).

Which seedling is held comes from the planner's `grip` output (GripCommand: the cell the fingers
close on; a cell that holds no seedling leaves nothing between them; what the grip does is
`outcome(cell, attempt)`, sim.faults.FaultSampler.pick_outcome: a slipped grip leaves the
plug in its cell, a dropped plug falls out of view, FALLEN_Z under its tray, once the wrist
has moved DROP_TRAVEL sideways, a broken one's seedling rises with the fingers; one let go
over the reject bin, `bin_W`, falls into it, out of view), latched in this
system's State by a periodic unrestricted update (a few numbers: the held cell, X_GM and the
destination round; the events and the placed seedlings go to its log, transplanter.
context_log); the planner holds the wrist still across both transitions, so the latching
period does not move the plug. A carrier that moves no geometry can instead be `replay`ed
outside the diagram on the gantry states logged at its updates. The camera's copy of
the seedlings (perception role) is anchored at the tray pose and registered only when an image
is taken (`camera`), as they were photographed (`photographed`: before any seedling leaned,
sim.faults); the moving frames carry the illustration copy only, registered when a
visualizer is attached (`illustrate`): moving geometry costs SceneGraph time at every plant step
(docs/results.md). Why kinematic and not floating bodies: docs/DESIGN.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import FramePoseVector, GeometryFrame, GeometryInstance
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import EventStatus

from planning.world_model import MeshPart, WorldModel
from sim.scene import geometry_instance
from transplanter.context_log import declare_log, log_of
from transplanter.lifetime import MortalLeafSystem

SEEDLING_KINDS = ("plug", "stem", "leaf")
"""The part kinds that travel with a plug (walls and substrate surfaces stay in the tray)."""


class GripCommand(NamedTuple):
    """What the planner asks of the carrier now: the (row, col) of the seedling held between the
    fingers (None when none is), and the destination round (how many full destination trays have
    been conveyed away). A tuple: the planner makes one at every step."""

    held: tuple[int, int] | None = None
    round: int = 0


@dataclass(frozen=True)
class CarrierEvent:
    """One latched transition of a seedling: kind "attach", "slip" (the fingers closed and rose
    without it), "drop" (it fell during the carry), "reject" (let go over the reject bin),
    "release" or "convey"; time t (s); X_WM
    (4x4, world) the seedling's mesh-frame pose from then on (the grip pose X_GM for
    "attach")."""

    cell: tuple[int, int]
    kind: str
    t: float
    X: np.ndarray


@dataclass
class CarrierLog:
    """What the carrier has done so far (its log in the Context): every event in order, and the
    placed seedlings {cell: (X_WM at release, round placed)}."""

    events: list[CarrierEvent] = field(default_factory=list)
    placed: dict[tuple[int, int], tuple[np.ndarray, int]] = field(default_factory=dict)


@dataclass(frozen=True)
class CarrierState:
    """The carrier's knowledge at a time: the held seedling and X_GM (4x4) or None, the placed
    seedlings (cell, X_WM at release, round placed), the current round, and every event."""

    held: tuple[int, int] | None = None
    X_GM: np.ndarray | None = None
    placed: tuple[tuple[tuple[int, int], np.ndarray, int], ...] = ()
    round: int = 0
    events: tuple[CarrierEvent, ...] = ()


_HELD, _ROUND, _X_GM, _GRIP, _DROPS, _XY = (slice(0, 2), 2, slice(3, 19), slice(19, 21), 21,
                                           slice(22, 24))
"""The carrier's State vector: the held cell (row, col; -1, -1 when none), the destination
round, X_GM (16 numbers, row-major; zeros when none is held), the cell the fingers closed on
(-1, -1: open or an air pick), whether the held plug will drop and the wrist's (x, y) m at the
grip."""

DROP_TRAVEL = 0.005
"""A plug that drops (sim.faults' drop_rate) falls once the wrist has moved this far (m)
sideways from where it gripped: at the start of the carry."""

FALLEN_Z = -1.0
"""A dropped or rejected plug lies this far (m) below its tray's frame: under the table (on
the floor, in the reject bin), out of every view."""

BIN_RADIUS = 0.02
"""A plug let go with the wrist within this (m) of the reject bin's centre falls into it."""


def X_WG_of(q: np.ndarray) -> np.ndarray:
    """The 4x4 wrist (TCP) pose in the world of a gantry joint vector q (JOINT_NAMES order)."""
    c, s = np.cos(q[3]), np.sin(q[3])
    X = np.eye(4)
    X[:2, :2] = [[c, -s], [s, c]]
    X[:3, 3] = q[:3]
    return X


def seedling_parts(world: WorldModel) -> dict[tuple[int, int], list[tuple[int, MeshPart]]]:
    """{(row, col): [(index in world.parts, part), ...]} of the parts that travel with a plug."""
    out: dict[tuple[int, int], list[tuple[int, MeshPart]]] = {}
    for k, part in enumerate(world.parts):
        if part.cell is not None and part.kind in SEEDLING_KINDS:
            out.setdefault(tuple(part.cell), []).append((k, part))
    return out


def tray_wide(world: WorldModel) -> WorldModel:
    """The world model without the parts that travel with a plug (walls, substrate surfaces and
    parts of no cell): what the plant welds to the world."""
    keep = tuple(p for p in world.parts if p.cell is None or p.kind not in SEEDLING_KINDS)
    return replace(world, parts=keep)


class SeedlingCarrier(MortalLeafSystem):
    """The seedlings' geometry source (see the module docstring).

    Inputs: `gantry_state` (12,) = (q, v) of the gantry in planning.gripper.JOINT_NAMES order;
    `grip` (GripCommand). Output: `geometry_pose` (FramePoseVector) for
    scene_graph.get_source_pose_port(source_id). State: the FramePoseVector of the seedlings
    that are not held (abstract) and the vector _HELD, _ROUND, _X_GM; log: a CarrierLog."""

    def __init__(self, scene_graph, world: WorldModel, X_WT: np.ndarray, label_offset: int,
                 period: float, conveyor_step_W=(0.0, 0.0, 0.0), illustrate: bool = True,
                 camera: bool = True, photographed: WorldModel | None = None,
                 outcome=None, bin_W=None, name: str = "seedling_carrier"):
        super().__init__()
        self.outcome = outcome or (lambda cell, attempt: "held")
        self.bin_W = None if bin_W is None else np.asarray(bin_W, dtype=float)
        self.source_id = scene_graph.RegisterSource(name)
        self.X_WT = np.asarray(X_WT, dtype=float)
        self.conveyor_step_W = np.asarray(conveyor_step_W, dtype=float)
        self.frames: dict[tuple[int, int], object] = {}
        self.part_labels: dict[int, str] = {}
        X_WT_rt = RigidTransform(self.X_WT)
        label = label_offset
        seen = seedling_parts(world if photographed is None else photographed)
        self.seedlings = {(c.row, c.col) for c in world.cells if not c.empty}
        for cell, parts in sorted(seedling_parts(world).items()):
            frame = None
            if illustrate:
                frame = scene_graph.RegisterFrame(
                    self.source_id, GeometryFrame(f"seedling_r{cell[0]}c{cell[1]}"))
                self.frames[cell] = frame
            if not (camera or illustrate):
                continue
            for (_, part), (_, as_seen) in zip(parts, seen[cell], strict=True):
                full = geometry_instance(part, X_WT_rt, label, False)
                if camera:  # the camera's copy: anchored at the tray pose, as photographed
                    shown = full if as_seen is part else geometry_instance(
                        as_seen, X_WT_rt, label, False)
                    camera_copy = GeometryInstance(X_WT_rt, shown.shape(), shown.name())
                    camera_copy.set_perception_properties(shown.perception_properties())
                    scene_graph.RegisterAnchoredGeometry(self.source_id, camera_copy)
                    self.part_labels[label] = part.name
                label += 1
                if frame is not None:
                    moving = GeometryInstance(RigidTransform(), full.shape(), full.name())
                    moving.set_illustration_properties(full.illustration_properties())
                    scene_graph.RegisterGeometry(self.source_id, frame, moving)
        poses = FramePoseVector()
        for frame in self.frames.values():
            poses.set_value(frame, X_WT_rt)
        self._poses_index = self.DeclareAbstractState(AbstractValue.Make(poses))
        self._grip_index = self.DeclareDiscreteState(
            np.r_[-1.0, -1.0, np.zeros(17), -1.0, -1.0, np.zeros(3)])
        self._log = declare_log(self, "carrier log", CarrierLog)
        self.gantry_state_port = self.DeclareVectorInputPort("gantry_state", 12)
        self.grip_port = self.DeclareAbstractInputPort(
            "grip", AbstractValue.Make(GripCommand()))
        self.pose_port = self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc_poses,
            prerequisites_of_calc={self.all_state_ticket(),
                                   self.gantry_state_port.ticket()})
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    @staticmethod
    def _held(context) -> tuple[tuple[int, int] | None, list[float], int]:
        """(held cell or None, the State vector's numbers (copied), round) in `context`."""
        x = context.get_discrete_state_vector().get_value().tolist()
        return (None if x[0] < 0 else (int(x[0]), int(x[1]))), x, int(x[_ROUND])

    @staticmethod
    def _X_GM(x: list[float]) -> np.ndarray:
        """X_GM (4, 4) of the State vector's numbers x."""
        return np.reshape(x[_X_GM], (4, 4))

    def carrier_state(self, context) -> CarrierState:
        """The CarrierState in this system's `context`: its State and its log."""
        held, x, rnd = self._held(context)
        log: CarrierLog = log_of(self, self._log, context)
        return CarrierState(held, None if held is None else self._X_GM(x),
                            tuple((c, X, r) for c, (X, r) in log.placed.items()), rnd,
                            tuple(log.events))

    def replay(self, context, samples) -> None:
        """This carrier's update run on its own `context` (a CreateDefaultContext of it, outside
        any diagram) at each of `samples`, (t s, gantry_state (12,), GripCommand) in time order:
        the events a diagram would latch at those update times, where nothing else reads the
        carrier (no `illustrate`: it moves no geometry) and the samples hold every update at
        which its grip changes (an update at which it does not does nothing)."""
        for t, x, grip in samples:
            context.SetTime(t)
            self.gantry_state_port.FixValue(context, x)
            self.grip_port.FixValue(context, AbstractValue.Make(grip))
            self._update(context, context.get_mutable_state())

    def _calc_poses(self, context, output) -> None:
        output.SetFrom(context.get_abstract_state(self._poses_index))
        held, x, _ = self._held(context)
        if held is not None and self.frames:
            q = self.gantry_state_port.Eval(context)
            X_WG = RigidTransform(RotationMatrix.MakeZRotation(q[3]), q[:3])
            output.get_mutable_value().set_value(self.frames[held],
                                                 X_WG @ RigidTransform(self._X_GM(x)))

    def _set(self, poses, cell, X_WM: np.ndarray) -> None:
        if cell in self.frames:
            poses.set_value(self.frames[cell], RigidTransform(X_WM))

    def _over_bin(self, X_WG: np.ndarray) -> bool:
        return self.bin_W is not None and np.hypot(*(X_WG[:2, 3] - self.bin_W)) <= BIN_RADIUS

    def _update(self, context, state):
        held, x, rnd = self._held(context)
        grip: GripCommand = self.grip_port.Eval(context)
        if grip.held not in self.seedlings:  # an air pick: no plant between the fingers
            grip = GripCommand(None, grip.round)
        gripped = None if x[_GRIP][0] < 0 else (int(x[_GRIP][0]), int(x[_GRIP][1]))
        if grip.held == gripped and grip.round == rnd and not x[_DROPS]:
            return EventStatus.DidNothing()
        X_GM = None if held is None else self._X_GM(x)
        t = context.get_time()
        poses = state.get_mutable_abstract_state(self._poses_index).get_mutable_value()
        X_WG = X_WG_of(np.asarray(self.gantry_state_port.Eval(context)[:6]))
        log: CarrierLog = log_of(self, self._log, context)
        drops, xy = bool(x[_DROPS]), x[_XY]
        if drops and np.hypot(*(X_WG[:2, 3] - xy)) > DROP_TRAVEL:
            X_WM = self.X_WT.copy()
            X_WM[2, 3] += FALLEN_Z
            self._set(poses, held, X_WM)
            log.events.append(CarrierEvent(held, "drop", t, X_WM))
            held, X_GM, drops = None, None, False
        if gripped is not None and grip.held != gripped:  # the fingers open
            if held is not None and self._over_bin(X_WG):
                X_WM = self.X_WT.copy()
                X_WM[2, 3] += FALLEN_Z
                self._set(poses, held, X_WM)
                log.events.append(CarrierEvent(held, "reject", t, X_WM))
            elif held is not None:
                X_WM = X_WG @ X_GM
                log.placed[held] = (X_WM, rnd)
                self._set(poses, held, X_WM)
                log.events.append(CarrierEvent(held, "release", t, X_WM))
            held, X_GM, drops, gripped = None, None, False, None
        if grip.round != rnd:
            for cell, (X_WM, r) in log.placed.items():
                X = X_WM.copy()
                X[:3, 3] += self.conveyor_step_W * (grip.round - r)
                self._set(poses, cell, X)
                if r == rnd:  # this round's plugs leave with their tray now
                    log.events.append(CarrierEvent(cell, "convey", t, X))
        if grip.held is not None and grip.held != gripped:  # the fingers close
            gripped = grip.held
            attempt = sum(e.cell == gripped and e.kind in ("attach", "slip") for e in log.events)
            outcome = self.outcome(gripped, attempt)
            if outcome == "slipped":  # the plug stays in its cell
                log.events.append(CarrierEvent(gripped, "slip", t, self.X_WT))
            else:  # held, dropped (later) or broken (the seedling with the plug's upper part)
                held = gripped
                X_GM = np.linalg.inv(X_WG) @ self.X_WT  # every plug is picked from the tray
                log.events.append(CarrierEvent(held, "attach", t, X_GM))
                drops, xy = outcome == "dropped", X_WG[:2, 3]
        state.get_mutable_discrete_state(self._grip_index).SetFromVector(np.r_[
            (-1.0, -1.0) if held is None else held, grip.round,
            np.zeros(16) if X_GM is None else X_GM.ravel(),
            (-1.0, -1.0) if gripped is None else gripped, drops, xy])
        return EventStatus.Succeeded()
