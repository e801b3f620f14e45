"""The head executed in Drake: a HeadPlanner's loads tracked by PD-controlled gripper modules.

`simulate_head(planner, truth, X_WT)` builds one diagram for a tray the head planner has
planned (transplanter.head_planner; its perception and planning ran before, as plain Python):

* the plant and SceneGraph: one model instance per gripper of models/urdf/head_gripper.urdf
  (sim.scene.add_head: each module's joints are its TCP in the world, its stroke, its rotation
  and its fingers, PD-controlled by the URDF's gains as the gantry's), the table, the source
  tray's walls and substrate;
* `HeadPlayback`, the loads back to back: each gripper's grip (the cell it holds from the end
  of its load's close to the start of its open, or of its reject_open for a plug it lets go
  over the reject bin; the destination round of the load), and each
  gripper's desired state (planning.head.HeadJoints.tcp of the head's joints) sampled at the
  plant's steps into a TrajectorySource (`add_desired_states`), so that no Python runs for
  it at a step;
* one SeedlingCarrier a gripper (transplanter.carry) carrying the seedlings of the cells it
  picks, each grip doing what the scenario's pick faults draw for its cell and attempt (the
  very draw the planner's pick sensor made), its reject bin the one under it; and one holding
  the seedlings nobody picks when Meshcat shows them; with no Meshcat
  the grippers' carriers stay out of the diagram and are replayed on the log after the run;
* a VectorLogSink of the plant's state (every gripper's executed state), and a
  MeshcatVisualizer when a Meshcat is given (the head, the tray and the carried plants).

The run is audited on the EXECUTED states of every gripper (transplanter.damage.
audit_grippers) with the seedlings where the carriers' events put them.

`simulate_tray(scenario)` is the head's whole tray as transplanter.system.simulate is the gantry
gripper's (and what simulate runs for a scenario whose head has several grippers): the tray
grown and photographed once (sim.renderer), perceived (transplanter.tray_perception), planned
(HeadPlanner), executed and audited here, returned as a transplanter.system.TrayRun with the
planned loads, so that the report, tune, faults and compare read it as any run. The scenario's
faults act as in transplanter.system: the photograph through the overhead camera as it truly
stands and the lights as they are, both cameras' images degraded, the tray moved and its
seedlings leaning after the photograph (the truth the head meets and the audit checks), the
picks slipping, dropping or breaking as drawn; every pick is checked after its lift
(transplanter.pick_sensor, as transplanter.system's).
"""

from __future__ import annotations

import bisect
import functools
import math
import time
import weakref
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import BsplineBasis
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantValueSource,
    Demultiplexer,
    LogVectorOutput,
    TrajectorySource,
)
from pydrake.trajectories import BsplineTrajectory

from planning.head_motion import REJECT, rest_q
from planning.motion import concatenate
from planning.world_model import WorldModel
from sim.camera import camera_model
from sim.faults import FaultSampler, lit_scene, tray_displacement, true_camera
from sim.renderer import TrayRenderer
from sim.scene import add_head, add_table, add_tray
from sim.world import grow_tray
from transplanter.carry import CarrierState, GripCommand, SeedlingCarrier, tray_wide
from transplanter.damage import Damage, DamageAudit, audit_grippers, label_records, margin_audit
from transplanter.head_camera import head_sensor
from transplanter.head_planner import HeadPlanner
from transplanter.lifetime import MortalLeafSystem, release
from transplanter.pick_sensor import PickSensor
from transplanter.scenario import Scenario
from transplanter.tray_perception import TrayPerception, make_detector
from transplanter.tray_planner import TrayTruth, cell_order, park_q, source_tray
from transplanter.tray_run import TrayRun, presences


class HeadPlayback(MortalLeafSystem):
    """The planned loads of a head as a source (no input, no state: the plan is a parameter):
    outputs `grip{i}` (GripCommand) for each gripper i; `add_desired_states` adds the
    grippers' desired states beside it."""

    def __init__(self, planner: HeadPlanner):
        super().__init__()
        loads = planner.planned
        self.traj = concatenate([ld.traj for ld in loads])
        self.joints, self.layout = planner.joints, planner.layout
        self.starts = [ld.t_start for ld in loads]
        count = planner.base.places.count
        self.rounds = [min((p.place.index // count for p in ld.picks.values()), default=0)
                       for ld in loads]
        self.holds: list[list[tuple[float, float, tuple[int, int]]]] = [
            [] for _ in range(self.joints.n)]
        self.attempts: list[dict[tuple[int, int], list[int]]] = [{} for _ in range(self.joints.n)]
        for ld in (ld for ld in loads if ld.picks):  # a load of camera stops holds nothing
            close = ld.traj.phase("close").t_end
            for slot, pick in ld.picks.items():
                rc = (pick.cell.row, pick.cell.col)
                opened = ld.traj.phase("reject_open" if ld.after.get(slot) == REJECT
                                       else "open").t_start
                self.holds[slot].append((ld.t_start + close, ld.t_start + opened, rc))
                self.attempts[slot].setdefault(rc, []).append(ld.attempts.get(slot, 0))
        # A gripper's holds follow each other in time: the one that may hold at t is the last
        # to have started by t.
        self._hold_starts = [[t0 for t0, _, _ in holds] for holds in self.holds]
        me = weakref.ref(self)  # per-gripper callbacks, held weakly (transplanter.lifetime)
        for i in range(self.joints.n):
            self.DeclareAbstractOutputPort(f"grip{i}", lambda: AbstractValue.Make(GripCommand()),
                                           lambda c, o, i=i: me()._grip(c, o, i))

    @property
    def duration(self) -> float:
        return self.traj.duration

    def desired_states(self, time_step: float, t_end: float) -> BsplineTrajectory:
        """Every gripper's (q, qd) in JOINT_NAMES order, gripper after gripper (n * 12,),
        sampled at the plant's steps k * time_step up to t_end, each sample held from half a
        step before its step to half a step after (a B-spline of order 1: a zero-order hold
        kept as one column a step), so that its value at a step is the plan's there, where the
        discrete plant reads it."""
        ts = np.arange(int(np.ceil(t_end / time_step)) + 2) * time_step
        q, qd, _ = self.traj.sample_many(ts)
        x = np.hstack([np.hstack([self.joints.tcp(q, i, self.layout),
                                  self.joints.tcp(qd, i, self.layout)])
                       for i in range(self.joints.n)])
        knots = (np.arange(len(ts) + 1) - 0.5) * time_step
        return BsplineTrajectory(BsplineBasis(1, knots), [row[:, None] for row in x])

    def outcome(self, sampler: FaultSampler, i: int):
        """Gripper i's carrier's `outcome(cell, k)`: what the pick faults draw for the attempt
        (of the cell, over every gripper) that gripper i's k-th grip of the cell is."""
        return lambda cell, k: sampler.pick_outcome(cell, self.attempts[i][tuple(cell)][k])

    def grip(self, t: float, i: int) -> GripCommand:
        """Gripper i's GripCommand at time t (s)."""
        k = bisect.bisect_right(self._hold_starts[i], t) - 1
        held = self.holds[i][k][2] if k >= 0 and t < self.holds[i][k][1] else None
        k = max(bisect.bisect_right(self.starts, t) - 1, 0)
        return GripCommand(held, self.rounds[k] if self.rounds else 0)

    def _grip(self, context, output, i: int) -> None:
        output.set_value(self.grip(context.get_time(), i))


def add_desired_states(builder, playback: HeadPlayback, time_step: float, t_end: float):
    """A TrajectorySource of playback.desired_states (C++: nothing in Python at the plant's
    steps) and a Demultiplexer whose output i is gripper i's desired state (12,)."""
    states = playback.desired_states(time_step, t_end)
    source = builder.AddNamedSystem("head_desired_states", TrajectorySource(states))
    demux = builder.AddNamedSystem("head_desired_state_per_gripper",
                                   Demultiplexer(states.rows(), 12))
    builder.Connect(source.get_output_port(), demux.get_input_port())
    return demux


class _CarriageDrawing:
    """The camera carriage (head.camera_carriage) drawn in Meshcat at its planned states, a
    beam and a camera over each gripper slot (it moves nothing the plant meets: drawn, not
    simulated): live by a simulator monitor, and keyed into a recording."""

    PATH = "/camera_carriage"

    def __init__(self, meshcat: Meshcat, planner: HeadPlanner):
        from pydrake.geometry import Box, Rgba

        self.meshcat, self.planner = meshcat, planner
        sc = planner.scenario
        self.z = float(planner.base.p_WT[2]) + sc.head_camera.height_above_tray
        meshcat.SetObject(f"{self.PATH}/beam", Box(0.04, 0.50, 0.03), Rgba(0.35, 0.40, 0.50, 1))
        for i in range(planner.joints.n):
            meshcat.SetObject(f"{self.PATH}/camera{i}", Box(0.02, 0.02, 0.03),
                              Rgba(0.10, 0.10, 0.12, 1))
        self.set(0.0, meshcat.SetTransform)

    def poses(self, t: float):
        """(path, RigidTransform) of the beam and each camera at time t (s)."""
        from pydrake.math import RigidTransform

        car, j = self.planner.carriage, self.planner.joints
        q = car.state_at(t)
        yield f"{self.PATH}/beam", RigidTransform([q[0], q[1], self.z + 0.03])
        for i in range(j.n):  # its cameras on its modules' axes
            x, y = j.tcp(q, i, self.planner.layout)[:2]
            yield f"{self.PATH}/camera{i}", RigidTransform([x, y, self.z + 0.015])

    def set(self, t: float, setter) -> None:
        for path, X in self.poses(t):
            setter(path, X)

    def monitor(self, period: float):
        """A simulator monitor that moves the drawing every `period` s of simulated time."""
        from pydrake.systems.framework import EventStatus

        last = [-math.inf]

        def monitor(context):
            t = context.get_time()
            if t - last[0] >= period:
                last[0] = t
                self.set(t, self.meshcat.SetTransform)
            return EventStatus.DidNothing()

        return monitor

    def record(self, animation, until: float) -> None:
        """Key the drawing into `animation` (a MeshcatAnimation) at each of its frames to
        `until` s."""
        fps = animation.frames_per_second()
        for frame in range(int(until * fps) + 1):
            self.set(frame / fps, lambda path, X, k=frame: animation.SetTransform(k, path, X))


@dataclass
class HeadRun:
    """What one head run produced: the planner's records labelled by the audit, the damaged
    seedlings at the executed states, the executed samples (times (T,) s, per gripper its
    states (T, 12)), the largest horizontal error (m) of any gripper's TCP from its planned
    position while its tips are below the safe height (among the plants), timings (s): the
    simulated time and the wall time of the simulation, and the carriers' events in time
    order."""

    records: tuple
    damage: dict[tuple[int, int], Damage]
    times: np.ndarray
    states: list[np.ndarray]
    tracking_error: float
    sim_time_s: float
    sim_wall_s: float
    events: tuple = field(default=())

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.sim_wall_s if self.sim_wall_s > 0 else float("inf")


def simulate_head(planner: HeadPlanner, truth: WorldModel, X_WT: np.ndarray,
                  meshcat: Meshcat | None = None, record: bool = False) -> HeadRun:
    """Build, run and audit the diagram of a planned head (see the module docstring); `truth`
    the tray as it stands at X_WT (4, 4), the grips' outcomes drawn by the scenario's pick
    faults. `record` records the Meshcat animation."""
    sc = planner.scenario
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=sc.scene.time_step,
        discrete_contact_approximation=sc.scene.contact_approximation), builder)
    playback = builder.AddNamedSystem("head_playback", HeadPlayback(planner))
    j, layout = planner.joints, planner.layout
    start = playback.traj.start_q
    modules = add_head(plant, [j.tcp(start, i, layout) for i in range(j.n)], sc.scene)
    add_table(plant, sc.scene)
    add_tray(plant, tray_wide(truth), X_WT, sc.scene)
    plant.Finalize()
    until = playback.duration + 0.2
    desired = add_desired_states(builder, playback, sc.scene.time_step, until)
    show = meshcat is not None
    # Unseen, a carrier moves nothing the plant or a camera meets: it is replayed after the
    # run on the logged states (one Python call a grip change, not one a step), where the log
    # samples every one of its updates.
    replayed = not show and sc.audit_period == sc.control_period
    carriers, picked = [], set()
    sampler = FaultSampler(sc.faults)
    for i, module in enumerate(modules):
        cells = {cell for _, _, cell in playback.holds[i]}
        picked |= cells
        carrier = _carrier(None if replayed else builder, scene_graph, truth, X_WT, cells, i,
                           sc, show, playback.outcome(sampler, i), _bin(planner, i))
        if not replayed:
            builder.Connect(plant.get_state_output_port(module), carrier.gantry_state_port)
            builder.Connect(playback.GetOutputPort(f"grip{i}"), carrier.grip_port)
        builder.Connect(desired.get_output_port(i), plant.get_desired_state_input_port(module))
        carriers.append(carrier)
    if show:  # the seedlings nobody picks, where they stand
        rest = {(c.row, c.col) for c in truth.cells} - picked
        still = _carrier(builder, scene_graph, truth, X_WT, rest, j.n, sc, show)
        builder.Connect(plant.get_state_output_port(modules[0]), still.gantry_state_port)
        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(GripCommand())))
        builder.Connect(source.get_output_port(), still.grip_port)
        meshcat.SetCameraPose(camera_in_world=[0.30, -0.75, 0.55],
                              target_in_world=[0.30, 0.0, 0.05])
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat,
            MeshcatVisualizerParams(publish_period=sc.meshcat_period, role=Role.kIllustration))
    # One log of the whole plant's state (one event a sample, not one a gripper), cut into
    # each module's (q, v) by the plant's own index of its positions and velocities.
    logger = LogVectorOutput(plant.get_state_output_port(), builder, sc.audit_period)
    nq = plant.num_positions()
    rows = [np.r_[plant.GetPositionsFromArray(m, np.arange(nq)),
                  nq + plant.GetVelocitiesFromArray(m, np.arange(plant.num_velocities()))]
            .astype(int) for m in modules]
    diagram = builder.Build()
    try:
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        if show and record:
            visualizer.StartRecording(False)
        if show and planner.carriage is not None:
            draw = _CarriageDrawing(meshcat, planner)
            simulator.set_monitor(draw.monitor(sc.meshcat_period))
        simulator.Initialize()
        t0 = time.perf_counter()
        simulator.AdvanceTo(until)
        sim_wall = time.perf_counter() - t0
        if show and record:
            visualizer.StopRecording()
            if planner.carriage is not None:
                draw.record(visualizer.get_mutable_recording(), until)
            visualizer.PublishRecording()
        log = logger.FindLog(context)
        times = np.array(log.sample_times())
        data = np.asarray(log.data())
        states = [data[r].T for r in rows]
        t_end = context.get_time()
        if replayed:  # the updates at t_end are the next step's: AdvanceTo stopped before them
            contexts = [c.CreateDefaultContext() for c in carriers]
            for i, (c, own) in enumerate(zip(carriers, contexts, strict=True)):
                c.replay(own, _grip_changes(playback, i, times[times < t_end], states[i]))
        else:
            contexts = [c.GetMyContextFromRoot(context) for c in carriers]
        events = sorted((e for c, own in zip(carriers, contexts, strict=True)
                         for e in c.carrier_state(own).events), key=lambda e: e.t)
    finally:
        release(diagram, *carriers)  # the replayed carriers are in no diagram
    records = label_records(planner.records, truth)
    during = [(r.t_start, r.t_end, (r.row, r.col)) for r in records if r.t_start is not None]
    damage = audit_grippers(DamageAudit(truth, planner.gripper), times,
                            [s[:, :6] for s in states],
                            presences(records, CarrierState(events=tuple(events)), X_WT, t_end),
                            during)
    planned = playback.traj.sample_many(times)[0]
    z_safe = planner.base.p_WT[2] + planner.base.motion.safe_height - 1e-6
    error = 0.0
    for i, s in enumerate(states):
        low = s[:, 2] < z_safe  # among the plants: where the approach must be vertical
        if low.any():
            off = s[low, :2] - j.tcp(planned[low], i, layout)[:, :2]
            error = max(error, float(np.max(np.linalg.norm(off, axis=1))))
    return HeadRun(records, damage, times, states, error, float(t_end), sim_wall,
                   tuple(events))


@dataclass
class PerceivedTray:
    """A tray grown from its scenario's seed and perceived once at t = 0: the TrayWorld, the
    truth (WorldModel: the seedlings as the fingers meet them) and where it stands X_WT
    (4, 4), the tray moved since the photograph X_NT (4, 4), the head camera's simulated
    sensor (None where none is used; close it after), the source tray as the machine knows it
    (as photographed) and the PerceptionResult."""

    tray_world: object  # sim.world.TrayWorld
    truth: WorldModel
    X_WT: np.ndarray
    X_NT: np.ndarray
    sensor: object
    tray: WorldModel
    result: object  # transplanter.tray_perception.PerceptionResult


def perceive_tray(scenario: Scenario) -> PerceivedTray:
    """Grow, photograph (the tray camera's colour and depth) and perceive the scenario's tray
    with its faults (as transplanter.system.build_system: see the module docstring; the lrgn
    detector loaded here, ValueError naming its weights when they are missing)."""
    faults = scenario.faults
    tray_world = grow_tray(scenario.world_config(), scenario.seed)
    photographed = tray_world.world_model()
    truth = FaultSampler(faults).lean(photographed)
    sampler = FaultSampler(faults)  # the cameras' noise, drawn in the order they image
    X_NT = tray_displacement(faults.tray_offset, faults.tray_yaw_deg)
    camera = true_camera(camera_model(scenario.camera), faults.camera_translation,
                         faults.camera_rotation_deg)

    @functools.cache
    def photo():  # rendered where a mode reads it (oracle perception, truth verify: none)
        return TrayRenderer(tray_world, camera_config=scenario.camera,
                            config=lit_scene(scenario.scene, faults), camera=camera).render(
            depth=True, label=False)

    detector = make_detector(scenario) if scenario.perception.mode == "lrgn" else None
    sensor = head_sensor(scenario, truth, tray_world.X_WT, X_NT, sampler)
    tray = source_tray(scenario, photographed)
    perception = TrayPerception(scenario, tray_world, camera_model(scenario.camera), detector,
                                cells=cell_order(tray.rows, tray.cols, scenario.order),
                                head_sensor=sensor)
    rgb = sampler.color(photo().rgb) if scenario.perception.mode == "lrgn" else None
    depth = functools.cache(lambda: sampler.depth(photo().depth))
    result = perception.perceive(rgb, depth() if scenario.verify == "depth" else None,
                                 depth_later=depth)
    return PerceivedTray(tray_world, truth, tray_world.X_WT @ X_NT, X_NT, sensor, tray, result)


def plan_tray(scenario: Scenario, seen: PerceivedTray, progress: bool = False) -> HeadPlanner:
    """The HeadPlanner of the scenario's head over a perceived tray, its whole tray planned
    from the park pose, every pick checked after its lift (transplanter.pick_sensor on the
    truth; its `planned` loads and `records` filled; `progress`: a bar)."""
    truth = TrayTruth(seen.truth, seen.X_NT) if scenario.verify != "depth" else None
    sensor = PickSensor(scenario, seen.truth, seen.tray_world.X_WT, seen.X_NT,
                        FaultSampler(scenario.faults))
    try:
        planner = HeadPlanner(scenario, seen.tray, seen.tray_world.X_WT[:3, 3], seen.result,
                              truth=truth, head_sensor=seen.sensor, pick_sensor=sensor)
        planner.plan(rest_q(planner.joints, planner.layout, park_q(scenario)), 0.0, progress)
    finally:
        sensor.close()
    return planner


def simulate_tray(scenario: Scenario, meshcat: Meshcat | None = None,
                  record: bool = False, progress: bool = False) -> TrayRun:
    """The scenario's whole tray by its head (see the module docstring) as a TrayRun: its
    states those of gripper 0, every gripper's in gripper_states, its planned loads in loads;
    `progress` shows the planning's bar."""
    t0 = time.perf_counter()
    seen = perceive_tray(scenario)
    try:
        planner = plan_tray(scenario, seen, progress)
        build = time.perf_counter() - t0
        run = simulate_head(planner, seen.truth, seen.X_WT, meshcat, record)
    finally:
        if seen.sensor is not None:
            seen.sensor.close()
    t_audit = time.perf_counter()
    # The believed tray frame B in the true one T: X_TN X_NB (transplanter.system.run_system).
    X_NB = np.eye(4) if seen.result.head is None else seen.result.head.X_NB
    margin = margin_audit(seen.truth, run.records, np.linalg.inv(seen.X_NT) @ X_NB,
                          scenario.verifier_config(), scenario.verify, planner.gripper)
    audit = time.perf_counter() - t_audit
    return TrayRun(
        scenario=scenario, world=seen.truth, records=run.records, damage=run.damage,
        margin=margin, perception=seen.result, planner=planner,
        carrier=CarrierState(events=run.events), times=run.times, states=run.states[0],
        sim_time_s=run.sim_time_s, wall_time_s=time.perf_counter() - t0,
        sim_wall_s=run.sim_wall_s, audit_wall_s=audit, build_wall_s=build,
        gripper_states=tuple(run.states), loads=tuple(planner.planned))


def _grip_changes(playback: HeadPlayback, i: int, times: np.ndarray, states: np.ndarray):
    """(t, gantry state, GripCommand) of gripper i at each of `times` (its logged `states`)
    at which its grip differs from the one before (the first: from none held in round 0)."""
    before = GripCommand()
    for t, x in zip(times, states, strict=False):
        grip = playback.grip(float(t), i)
        if grip != before:
            yield float(t), x, grip
        before = grip


def _bin(planner: HeadPlanner, i: int) -> tuple[float, float]:
    """The world (x, y) m of gripper i's reject bin: pick_check.reject_W with one gripper, on a
    head the bin of the trough there under gripper i at the destination's pitch (where the
    rail stands when the carriage reaches reject_W, planning.head_motion)."""
    x, y = planner.scenario.pick_check.reject_W
    if not planner.multi:
        return x, y
    return x, y + planner.layout.slot_offset(i, planner.layout.dest_pitch)


def _carrier(builder, scene_graph, truth: WorldModel, X_WT: np.ndarray, cells: set, i: int,
             scenario, show: bool, outcome=None, bin_W=None) -> SeedlingCarrier:
    """A SeedlingCarrier of the seedlings of `cells` alone (the i-th of the run's), added to
    `builder` (None: to no diagram, to be replayed); outcome and bin_W as SeedlingCarrier's."""
    parts = tuple(p for p in truth.parts if p.cell is not None and tuple(p.cell) in cells)
    carrier = SeedlingCarrier(
        scene_graph, replace(truth, parts=parts), X_WT, 1000 * (i + 1),
        scenario.control_period, scenario.destination.conveyor_step_W, illustrate=show,
        camera=False, outcome=outcome, bin_W=bin_W, name=f"seedling_carrier{i}")
    if builder is None:
        return carrier
    builder.AddNamedSystem(f"carrier{i}", carrier)
    if carrier.frames:
        builder.Connect(carrier.get_output_port(),
                        scene_graph.get_source_pose_port(carrier.source_id))
    return carrier
