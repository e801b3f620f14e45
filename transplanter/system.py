"""The full system: one Drake diagram that transplants a whole tray, built from a Scenario.

`build_system(scenario)` grows the tray (sim.world) and adds to one DiagramBuilder:

* the plant and SceneGraph (sim.scene.add_tray_scene): the gantry + gripper of
  models/urdf/gantry_gripper.urdf with PD-controlled actuators (its drake:controller_gains)
  tracking a desired state, gravity compensated (SceneConfig.gantry_gravity), a SAP-family
  discrete solver; the table and the source tray's walls and substrate. The plant is given only
  the tray-wide parts of the world, so it keeps 6 degrees of freedom: the seedlings are the
  SeedlingCarrier's geometry (transplanter.carry, the kinematic plug attachment, and why);
* the destination: a tray (by default 50 cells, at +x beside the source; sim.scene.add_tray with
  a prefix, welded, empty) whose cells are the release poses, or the scenario's explicit poses;
* the RgbdSensor over the source tray (in add_tray_scene);
* PerceptionSystem (transplanter.perception_system), PlannerSystem
  (transplanter.planner_system), SeedlingCarrier, a VectorLogSink of the executed gantry state
  for the damage audit, and a MeshcatVisualizer when a Meshcat is given;
* for head depth verification, the simulated head camera (transplanter.head_camera) both
  perception (registration) and the planner (verification) aim.

The machine's systems get the tray as a machine knows it (its cells and walls); the ground
truth goes to the simulation's side (the plant, the carrier, the head camera's renders, the
audit) and, as a world model, to the modes that stand in for a perfect sensor (truth
verification, unverified planning: transplanter.tray_planner.TrayTruth).

`run_system(system)` runs the whole tray in ONE Simulator.AdvanceTo (the planner ends it when the
last pick is done), audits the executed states and labels the planner's records with what the
cells held (transplanter.damage) and returns a TrayRun.

The camera images the tray once, at t = 0 (the perception system's initialization event, run by
Simulator.Initialize), and only when a mode needs an image (lrgn perception, depth
verification). Right after, the renderer is removed from the simulation's Context: otherwise
SceneGraph pushes the poses of all moving perception geometry into VTK at every plant step (many
times the plant's own step, docs/results.md), for images nobody takes. The seedlings the camera
sees are the carrier's anchored copy (transplanter.carry).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from planning.world_model import WorldModel
from sim.camera import camera_model
from sim.faults import FaultSampler, lit_scene, tray_displacement, true_camera
from sim.scene import PART_LABEL_OFFSET, add_tray, add_tray_scene
from sim.world import grow_tray
from transplanter.carry import SeedlingCarrier, tray_wide
from transplanter.damage import DamageAudit, label_records, margin_audit
from transplanter.head_camera import head_sensor
from transplanter.lifetime import release
from transplanter.perception_system import PerceptionSystem
from transplanter.pick_sensor import PickSensor
from transplanter.planner_system import PlannerSystem
from transplanter.scenario import Scenario
from transplanter.tray_perception import TrayPerception, make_detector
from transplanter.tray_planner import (
    TrayTruth,
    destination_world,
    source_tray,
)
from transplanter.tray_run import TrayRun, presences

MAX_PICK_TIME = 20.0
"""Upper bound (s) of simulated time per cell for the AdvanceTo target; the planner's
termination ends the run long before."""


@dataclass
class TransplanterSystem:
    """Handles of one built diagram (build_system). `close()` (or leaving a `with` block)
    releases the diagram (transplanter.lifetime), so that it is freed with its last reference;
    the handles are unusable afterwards."""

    scenario: Scenario
    tray_world: object  # sim.world.TrayWorld
    diagram: object
    scene: object  # sim.scene.TrayScene
    perception: PerceptionSystem
    planner: PlannerSystem
    carrier: SeedlingCarrier
    logger: object  # VectorLogSink of the gantry state
    meshcat: Meshcat | None = None
    visualizer: object | None = None
    part_labels: dict[int, str] = field(default_factory=dict)
    build_time_s: float = 0.0
    truth: WorldModel | None = None  # the tray as it stands (after the scenario's faults)
    X_WT: np.ndarray | None = None  # where it stands (4, 4)
    sensors: tuple = ()  # the simulated sensors with renderers of their own (closed by close)

    def close(self) -> None:
        """Release the diagram, close the simulated sensors' renderers (a TrayRun keeps its
        planner, which refers to them) and drop the handles into the diagram (a second call
        does nothing)."""
        if self.diagram is not None:
            release(self.diagram)
        for sensor in self.sensors:
            sensor.close()
        self.diagram = self.scene = self.perception = self.planner = None
        self.carrier = self.logger = self.visualizer = None
        self.sensors = ()

    def __enter__(self) -> TransplanterSystem:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def build_system(scenario: Scenario, meshcat: Meshcat | None = None) -> TransplanterSystem:
    """Build the diagram of `scenario` (see the module docstring). lrgn perception loads its
    detector here (ValueError naming the weights file when it is missing)."""
    t0 = time.perf_counter()
    detector = make_detector(scenario) if scenario.perception.mode == "lrgn" else None
    tray_world = grow_tray(scenario.world_config(), scenario.seed)
    faults = scenario.faults
    photographed = tray_world.world_model()  # the tray as the camera saw it
    truth = FaultSampler(faults).lean(photographed)  # ... as the fingers meet it
    sampler = FaultSampler(faults)  # the cameras' noise, drawn in the order they image
    X_NT = tray_displacement(faults.tray_offset, faults.tray_yaw_deg)  # moved since the photo
    X_WT = tray_world.X_WT @ X_NT  # the truth: where the tray stands
    builder = DiagramBuilder()
    plant_world = tray_wide(truth)
    # The photograph was taken before the tray moved: a camera moved with the tray sees it so.
    camera = camera_model(scenario.camera)
    scene = add_tray_scene(builder, plant_world, X_WT, scenario.camera,
                           lit_scene(scenario.scene, faults), finalize=False,
                           sensor_camera=true_camera(camera, faults.camera_translation,
                                                     faults.camera_rotation_deg))
    plant, scene_graph = scene.plant, scene.scene_graph
    part_labels = dict(scene.part_labels)

    X_WD = np.eye(4)
    X_WD[:3, 3] = scenario.destination.p_WD
    dest_offset = PART_LABEL_OFFSET + len(plant_world.parts)
    if not scenario.destination.place_poses_W:
        _, _, dest_labels = add_tray(plant, destination_world(scenario), X_WD, scenario.scene,
                                     label_offset=dest_offset, prefix="destination_")
        part_labels.update(dest_labels)
    plant.Finalize()

    carrier = builder.AddNamedSystem("seedling_carrier", SeedlingCarrier(
        scene_graph, truth, X_WT, dest_offset + 10000, scenario.control_period,
        scenario.destination.conveyor_step_W, illustrate=meshcat is not None,
        camera=scenario.perception.mode == "lrgn" or scenario.verify == "depth",
        photographed=photographed, outcome=sampler.pick_outcome,
        bin_W=scenario.pick_check.reject_W))
    part_labels.update(carrier.part_labels)
    if carrier.frames:
        builder.Connect(carrier.get_output_port(),
                        scene_graph.get_source_pose_port(carrier.source_id))
    gantry_state = plant.get_state_output_port(scene.gantry)
    builder.Connect(gantry_state, carrier.gantry_state_port)

    head = head_sensor(scenario, truth, tray_world.X_WT, X_NT, sampler)
    pick_sensor = PickSensor(scenario, truth, tray_world.X_WT, X_NT, FaultSampler(faults))
    planner = PlannerSystem(
        scenario, source_tray(scenario, photographed), tray_world.X_WT[:3, 3],
        truth=TrayTruth(truth, X_NT) if scenario.verify in ("truth", "off") else None,
        head_sensor=head, pick_sensor=pick_sensor)
    perception = builder.AddNamedSystem("perception", PerceptionSystem(TrayPerception(
        scenario, tray_world, scene.camera, detector, cells=planner.order, head_sensor=head),
        sampler))
    builder.Connect(scene.sensor.color_image_output_port(), perception.color_port)
    builder.Connect(scene.sensor.depth_image_32F_output_port(), perception.depth_port)

    builder.AddNamedSystem("planner", planner)
    builder.Connect(perception.GetOutputPort("candidates"), planner.candidates_port)
    builder.Connect(planner.GetOutputPort("desired_state"),
                    plant.get_desired_state_input_port(scene.gantry))
    builder.Connect(planner.GetOutputPort("grip"), carrier.grip_port)

    logger = LogVectorOutput(gantry_state, builder, scenario.audit_period)
    visualizer = None
    if meshcat is not None:
        # Look at both trays from the front (-y), a little above them.
        meshcat.SetCameraPose(camera_in_world=[0.30, -0.75, 0.55],
                              target_in_world=[0.30, 0.0, 0.05])
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat,
            MeshcatVisualizerParams(publish_period=scenario.meshcat_period,
                                    role=Role.kIllustration))
    diagram = builder.Build()
    diagram.set_name("transplanter")
    return TransplanterSystem(scenario, tray_world, diagram, scene, perception, planner, carrier,
                              logger, meshcat, visualizer, part_labels,
                              time.perf_counter() - t0, truth, X_WT,
                              tuple(x for x in (head, pick_sensor) if x is not None))


def run_system(system: TransplanterSystem, progress: bool = True,
               record: bool = False) -> TrayRun:
    """Simulate the whole tray in one AdvanceTo, audit it, and return the TrayRun. `record`
    starts a Meshcat recording (system.meshcat) before and publishes it after the run."""
    from tqdm import tqdm

    t_wall = time.perf_counter()
    scenario = system.scenario
    diagram = system.diagram
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    planner_ctx = system.planner.GetMyContextFromRoot(context)
    n_cells = len(system.planner.order)
    bar = tqdm(total=n_cells, unit="cell", desc="transplanting", disable=not progress,
               leave=False)

    def progress(done: int) -> None:
        if done != bar.n:
            bar.update(done - bar.n)

    system.planner.progress = progress
    if record and system.visualizer is not None:
        system.visualizer.StartRecording(False)  # recorded frames only: faster
    simulator.Initialize()
    sg_ctx = system.scene.scene_graph.GetMyMutableContextFromRoot(context)
    system.scene.scene_graph.RemoveRenderer(sg_ctx, scenario.camera.renderer_name)
    t_sim = time.perf_counter()
    simulator.AdvanceTo(MAX_PICK_TIME * n_cells + 10.0)
    sim_wall = time.perf_counter() - t_sim
    bar.update(n_cells - bar.n)
    bar.close()
    if record and system.visualizer is not None:
        system.visualizer.StopRecording()
        system.visualizer.PublishRecording()

    planner = system.planner.tray_planner(planner_ctx)
    carrier_state = system.carrier.carrier_state(system.carrier.GetMyContextFromRoot(context))
    perception = system.perception.result(system.perception.GetMyContextFromRoot(context))
    log = system.logger.FindLog(context)
    times, states = np.array(log.sample_times()), np.array(log.data()).T
    t_audit = time.perf_counter()
    truth = system.truth
    records = label_records(planner.records, truth)
    audit = DamageAudit(truth)
    during = [(r.t_start, r.t_end, (r.row, r.col)) for r in records if r.t_start is not None]
    damage = audit.audit(times, states[:, :6],
                         presences(records, carrier_state, system.X_WT, context.get_time()),
                         during)
    # The believed tray frame B in the true one T: X_TN X_NB, where X_WT = X_WN X_NT.
    X_NB = np.eye(4) if perception.head is None else perception.head.X_NB
    X_TB = np.linalg.inv(system.X_WT) @ system.tray_world.X_WT @ X_NB
    margin = margin_audit(truth, records, X_TB, scenario.verifier_config(), scenario.verify)
    audit_wall = time.perf_counter() - t_audit
    return TrayRun(
        scenario=scenario, world=truth, records=records, damage=damage, margin=margin,
        perception=perception,
        planner=planner, carrier=carrier_state, times=times, states=states,
        sim_time_s=context.get_time(),
        wall_time_s=time.perf_counter() - t_wall + system.build_time_s,
        sim_wall_s=sim_wall, audit_wall_s=audit_wall, build_wall_s=system.build_time_s,
    )


def make_meshcat() -> Meshcat:
    """A Meshcat server on localhost only (never every interface), on a free port."""
    from pydrake.geometry import MeshcatParams

    return Meshcat(MeshcatParams(host="localhost", port=0))


def simulate(scenario: Scenario, meshcat: Meshcat | None = None, progress: bool = True,
             record: bool = False) -> TrayRun:
    """Build and run the scenario's tray (build_system + run_system), then release its
    diagram; a head of several grippers runs transplanter.head_system.simulate_tray (its
    planner plans before the simulation, its progress bar over the loads)."""
    if scenario.head.multi:
        from transplanter.head_system import simulate_tray

        return simulate_tray(scenario, meshcat, record, progress)
    with build_system(scenario, meshcat) as system:
        return run_system(system, progress=progress, record=record)
