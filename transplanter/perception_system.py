"""The perception LeafSystem: at t = 0 it images the tray and stores per-cell grasp candidates.

`PerceptionSystem` has an initialization event (run by Simulator.Initialize) that reads the
RgbdSensor's colour image (and, for depth verification, its depth image), cuts the per-cell
crops (sim.crops, the paper's Figure 2), runs the mode's perception and stores a
`PerceptionResult` in its abstract state; its output port `candidates` is that result.

Modes (transplanter.scenario.PERCEPTION_MODES):
* lrgn: transplanter.perception.detector.GraspDetector on the 350 x 350 crops; each candidate's
  crop-pixel grasp becomes a tray-frame grasp through the crop's CropFrame (paper Eq. 2/4). A
  cell the detector calls empty gets no candidates, unless the tray camera's survey of its
  depth image (planning.depth_model.survey_model, in every verify mode; with head depth
  verification the refiner's own, below) shows a surface standing near its centre
  (`central_surface`) or one low over its soil, its stem (`stem_surface`): its candidates are
  then tried like any others, and verification decides.
* oracle: the ground-truth ranked grasps of sim.labels (perfect perception); empty cells known.
* fixed: a conventional machine: the cell centre, angle 0 and a fixed opening
  (`fixed_opening`); it knows which cells are empty (the presence sensor such machines carry),
  so that it is compared with the others on the same seedlings.
For `verify: depth` the verifier sees no ground truth, only depth images
(transplanter.scenario.DEPTH_SOURCES):
* depth_source head (the default): the result carries `head_capture`, the gantry-head depth
  camera that planning.head_depth.HeadDepthVerifier asks for two images per grasp, centred over
  the fingers, rendered (depth only) by a sim.renderer.TrayRenderer of the tray as it stands at
  t = 0: conservative, since picking only removes obstacles, and it lets the full system drop
  its own renderer after t = 0. The gantry is not in that scene (a head camera on the carriage
  does not see the gripper hanging beside its view). With refinement on, the result also
  carries `survey` (planning.depth_model.survey_model of the tray camera's depth image: the
  surfaces seen from above, where the refiner looks for placements).
* depth_source overhead: the obstacle model is built here from the tray camera's one depth image
  (planning.depth_model.depth_world_model).
The colour image is read only when a mode needs it, so oracle and fixed runs with truth
verification render nothing at t = 0.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from planning.depth_model import depth_world_model, survey_model
from planning.frames import CameraModel, moved_camera
from planning.grasp import ImageGrasp, TrayGrasp
from planning.gripper import gripper_geometry
from planning.registration import (
    Registration,
    RegistrationConfig,
    cross_pattern,
    depth_points,
    ground_sample,
    locate,
    register,
    target_parts,
)
from planning.world_model import WorldModel, moved_parts
from sim.camera import head_camera_model
from sim.faults import FaultSampler, true_camera
from sim.labels import oracle_candidates
from sim.trays import tray_standard
from transplanter.scenario import Scenario

STEM_WALL_GAP = 0.0005
"""How far (m) inside a cell's top opening a low surface must lie to count as its stem
(stem_surface): the survey may place an edge up to a grid step outward, and the walls' own
surfaces are never obstacles there."""


@dataclass(frozen=True)
class PerceptionResult:
    """What perception saw at t = 0: per cell (row, col) the ranked tray-frame candidates
    (TrayGrasp: x, y m, phi rad, w m), whether the cell was perceived empty, the obstacle world
    model of the overhead depth image for depth verification (None otherwise), the perception
    time (s, crops + detector + depth model; the render is the camera's), and for head depth
    verification the head camera's capture (a HeadCapture) and the tray camera's survey of the
    surfaces it sees (planning.depth_model.survey_model: where the refiner looks for placements;
    None without refinement), both None otherwise. With registration on
    (planning.registration): `overhead`, the tray camera's registration on its photograph (the
    crops and depth models use the camera it corrects), `registration`, the head camera's of
    the tray before the first pick (None without a head camera), and `stopped`, the one-line
    reason the tray may not be picked (None: go on); for lrgn, `exposure`, what the exposure
    correction measured on the tray's deck (None when it is off)."""

    candidates: dict[tuple[int, int], tuple[TrayGrasp, ...]]
    perceived_empty: dict[tuple[int, int], bool]
    obstacles: WorldModel | None = None
    time_s: float = 0.0
    head_capture: HeadCapture | None = None
    survey: WorldModel | None = None
    overhead: Registration | None = None
    registration: Registration | None = None
    stopped: str | None = None
    exposure: object | None = None  # transplanter.perception.exposure.Exposure (lrgn)

    def __deepcopy__(self, memo):  # immutable once made: copies of the Context may share it
        return self


class HeadCapture:
    """The gantry-head depth camera of a scenario over a tray as it stands after the photograph
    (the world the fingers meet): `camera_at(x, y)` is its CameraModel centred over the tray
    point (x, y) m of the machine's tray frame (sim.camera.head_camera_model), `capture(camera)`
    its depth image there (H, W) float32 m along the optical axis, rendered by a
    sim.renderer.TrayRenderer of that tray and the table's calibration target (depth only),
    with the scenario's depth faults. Where the camera really stands: the machine moves it over
    the point as it believes the tray lies (`X_NB`, the believed tray in the nominal frame N:
    the identity until registration) and the camera stands beside the wrist where its
    calibration puts it, off by the scenario's head-camera error less the measured `correction`
    (register_head). `captures` counts the verification images, `registration_captures` the
    registration's; `stops_W` holds the gantry's world (x, y) m of every view, in order (the
    gantry stops for each: planning.motion's capture phases), `time_s` the seconds spent
    rendering."""

    def __init__(self, scenario: Scenario, world: WorldModel, X_WN: np.ndarray,
                 X_NT: np.ndarray | None = None, sampler=None):
        from sim.renderer import TrayRenderer

        self.config = scenario.head_camera
        self.faults = scenario.faults
        self.sampler = sampler or FaultSampler(scenario.faults)
        self.X_WN = np.asarray(X_WN, dtype=float)
        self.X_NT = np.eye(4) if X_NT is None else np.asarray(X_NT, dtype=float)
        X_WT = self.X_WN @ self.X_NT
        target = moved_parts(target_parts(scenario.registration), np.linalg.inv(X_WT))
        self.renderer = TrayRenderer(replace(world, parts=world.parts + target), X_WT,
                                     camera_config=scenario.camera, config=scenario.scene)
        self.X_NB = np.eye(4)
        self.correction = np.zeros(2)
        self.captures = 0
        self.registration_captures = 0
        self.stops_W: list[tuple[float, float]] = []
        self.time_s = 0.0

    def camera_at(self, x: float, y: float) -> CameraModel:
        return head_camera_model(self.config, x, y)

    def capture(self, camera: CameraModel, registration: bool = False) -> np.ndarray:
        t0 = time.perf_counter()
        believed_N = moved_camera(camera, self.X_NB)
        error = np.asarray(self.faults.head_camera_translation, float)
        error[:2] -= self.correction
        real_N = true_camera(believed_N, error, self.faults.head_camera_rotation_deg)
        real_T = moved_camera(real_N, np.linalg.inv(self.X_NT))
        depth = self.sampler.depth(self.renderer.render_depth(real_T, self.config))
        if registration:
            self.registration_captures += 1
        else:
            self.captures += 1
        p_W = self.X_WN @ np.append(believed_N.p_TC, 1.0)
        mount = np.asarray(self.config.mount_offset) + self.correction
        self.stops_W.append((float(p_W[0] - mount[0]), float(p_W[1] - mount[1])))
        self.time_s += time.perf_counter() - t0
        return depth

    def __deepcopy__(self, memo):  # the renderer is shared: the tray it shows never changes
        return self


def register_overhead(depth: np.ndarray, camera: CameraModel, world: WorldModel,
                      config: RegistrationConfig) -> Registration:
    """The tray as the tray camera photographed it, registered (planning.registration) in its
    depth image: overhead_crossings deck crossings next to each corner, each in the sub-image
    of the crossing grown by overhead_search and 8 mm, at its pixels' size; X is the
    photographed tray in the frame the camera's calibration shows it in (corrected_camera turns
    it into the camera's pose)."""
    margin = config.overhead_search + 0.008
    resolution = ground_sample(camera)

    def view(xy: np.ndarray) -> np.ndarray | None:
        corners = np.array([[xy[0] + sx * margin, xy[1] + sy * margin, 0.0]
                            for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)])
        uv = camera.project(corners)
        u0, v0 = np.maximum(np.floor(uv.min(axis=0)).astype(int), 0)
        u1 = min(int(np.ceil(uv[:, 0].max())) + 1, camera.width)
        v1 = min(int(np.ceil(uv[:, 1].max())) + 1, camera.height)
        if u1 <= u0 or v1 <= v0:
            return None
        return depth_points(depth, camera, (u0, v0, u1, v1))

    return register(view, world, config, search=config.overhead_search, resolution=resolution,
                    max_offset=config.overhead_max_offset,
                    max_residual=config.overhead_max_residual, what="tray camera",
                    plane_search=config.overhead_plane_search,
                    per_corner=config.overhead_crossings,
                    max_tilt_deg=config.overhead_max_tilt_deg)


def corrected_camera(camera: CameraModel, registration: Registration,
                     deadband: float = 0.0) -> CameraModel:
    """The tray camera's pose as its registration measured it: the model under which the
    photographed deck lies where the tray's geometry puts it (X_TC' = X^-1 X_TC); `camera`
    itself when the registration moved nothing by more than `deadband` m."""
    if registration.stopped is not None or registration.offset <= deadband:
        return camera
    return moved_camera(camera, np.linalg.inv(registration.X))


def check_head_camera(head: HeadCapture, config: RegistrationConfig) -> str | None:
    """The head camera's calibration checked on the table's calibration target (the one
    feature not on the tray): one view centred where the calibration puts the target's cross;
    the shift it shows is the camera's error, corrected (head.correction) when it exceeds the
    deadband. The one-line reason to stop the tray, or None."""
    X_NW = np.linalg.inv(head.X_WN)
    x, y, z = X_NW[:3, :3] @ np.asarray(config.target_W) + X_NW[:3, 3]
    camera = head.camera_at(x, y)
    points = depth_points(head.capture(camera, registration=True), camera)
    found = locate(points, cross_pattern((x, y), config.target_arm), z, (x, y),
                   config.head_search, 1.5 * ground_sample(camera, z), config.tolerance)
    if found is None or found.score < config.min_score:
        return (f"head camera check: the calibration target was not found where the camera's "
                f"calibration puts it (world {1e3 * config.target_W[0]:.0f}, "
                f"{1e3 * config.target_W[1]:.0f} mm): the camera is more than about "
                f"{1e3 * config.head_search:.0f} mm off or the target is hidden; recalibrate "
                f"the head camera; the tray is stopped")
    error = -found.shift  # the target seen moved opposite to the camera
    size = float(np.linalg.norm(error))
    if size > config.max_calibration_error:
        return (f"head camera check: the calibration target appears {1e3 * size:.2f} mm from "
                f"where the camera's calibration puts it (at most "
                f"{1e3 * config.max_calibration_error:.1f} mm is corrected): recalibrate the "
                f"head camera; the tray is stopped")
    if size > config.deadband:
        head.correction = error
    return None


def register_head(head: HeadCapture, world: WorldModel, config: RegistrationConfig
                  ) -> Registration:
    """The tray as it stands now, registered from head-camera views of its four corner deck
    crossings (taken before the first pick); when found within the limits and moved by more
    than the deadband, it becomes the machine's belief of the tray (head.X_NB), which every
    later capture and the plan use."""

    def view(xy: np.ndarray) -> np.ndarray:
        camera = head.camera_at(*xy)
        return depth_points(head.capture(camera, registration=True), camera)

    camera = head.camera_at(0.0, 0.0)
    reg = register(view, world, config, search=config.head_search,
                   resolution=1.5 * ground_sample(camera), max_offset=config.max_offset,
                   max_residual=config.max_residual, what="head camera")
    if reg.stopped is None and reg.offset > config.deadband:
        head.X_NB = head.X_NB @ reg.X
    return reg


def fixed_opening(scenario: Scenario) -> float:
    """The fixed mode's opening w (m): `fixed_opening_fraction` x the cell's top opening, capped
    so that both blades fit the tapered cell at the tip depth with the verifier's wall margin
    (the deepest substrate plus the insertion depth)."""
    tray = tray_standard(scenario.world.tray_type)
    g = gripper_geometry()
    z_tip = -scenario.world.substrate_depth_range[1] - scenario.contract.insertion_depth
    fit = 2.0 * tray.inner_half_side(z_tip) - 2.0 * g.finger_thickness \
        - 2.0 * scenario.contract.wall_margin
    return min(scenario.perception.fixed_opening_fraction * tray.top_opening, fit)


def presence_survey(depth: np.ndarray, camera: CameraModel, world: WorldModel,
                    cells: Sequence[tuple[int, int]]) -> WorldModel:
    """The tray camera's survey (planning.depth_model.survey_model) of only the part of its
    depth image over `cells` (row, col) and half an opening around each: the image cropped to
    their bounding box (at the survey's pooling blocks) with the camera moved to match, so that
    checking a few cells costs a few cells' pixels, not the whole image's."""
    from planning.depth_model import SURVEY_DEPTH_CONFIG

    block = SURVEY_DEPTH_CONFIG.block
    corners = []
    for rc in cells:
        geo = world.cell(*rc)
        x, y = geo.centre[0], geo.centre[1]
        ox, oy = geo.opening[0], geo.opening[1]
        for sx, sy, z in itertools.product((-1.0, 1.0), (-1.0, 1.0), (0.0, -float(geo.depth))):
            corners.append([x + sx * ox, y + sy * oy, z])
    uv = camera.project(np.array(corners))
    u0 = max(int(np.floor(uv[:, 0].min())) // block * block, 0)
    v0 = max(int(np.floor(uv[:, 1].min())) // block * block, 0)
    u1 = min(int(np.ceil(uv[:, 0].max())) + 1, camera.width)
    v1 = min(int(np.ceil(uv[:, 1].max())) + 1, camera.height)
    cropped = replace(camera, width=u1 - u0, height=v1 - v0, cx=camera.cx - u0,
                      cy=camera.cy - v0)
    return survey_model(np.ascontiguousarray(depth[v0:v1, u0:u1]), cropped, world)


def central_surface(survey: WorldModel, cell: tuple[int, int], fraction: float) -> bool:
    """Whether the survey (planning.depth_model.survey_model) shows a surface of `cell` (row,
    col) within `fraction` x its opening (the smaller side) of its centre, horizontally: a
    seedling's heart stands over its stem, while the leaves neighbours lay over a cell stay
    nearer its sides (an empty cell overruled costs an air pick, not a seedling; how often
    either happens: docs/results.md)."""
    geo = survey.cell(*cell)
    radius = fraction * float(np.min(geo.opening))
    centre = np.asarray(geo.centre, dtype=float)[:2]
    for part in survey.parts:
        if part.kind != "leaf" or part.cell is None or tuple(part.cell) != tuple(cell):
            continue
        tri = np.asarray(part.vertices)[np.asarray(part.faces)][:, :, :2]
        # Distance from the centre to each triangle's bounding box (a rectangle's own).
        gap = np.maximum(np.maximum(tri.min(axis=1) - centre, centre - tri.max(axis=1)), 0.0)
        if np.any(np.hypot(gap[:, 0], gap[:, 1]) < radius):
            return True
    return False


def cell_surfaces(survey: WorldModel, cell: tuple[int, int],
                  wall_gap: float = STEM_WALL_GAP) -> np.ndarray:
    """(n, 3) the centres (tray frame, m) of the survey's surface triangles of `cell` (row, col)
    that lie at least `wall_gap` inside its top opening."""
    geo = survey.cell(*cell)
    centre, half = np.asarray(geo.centre, float)[:2], 0.5 * np.asarray(geo.opening, float)
    found = [np.zeros((0, 3))]
    for part in survey.parts:
        if part.kind != "leaf" or part.cell is None or tuple(part.cell) != tuple(cell):
            continue
        tri = np.asarray(part.vertices)[np.asarray(part.faces)].mean(axis=1)
        found.append(tri[np.all(np.abs(tri[:, :2] - centre) <= half - wall_gap, axis=1)])
    return np.concatenate(found)


def lowest_surface(survey: WorldModel, cell: tuple[int, int],
                   wall_gap: float = STEM_WALL_GAP) -> float:
    """Height (m) above its measured soil of the lowest surface the survey shows of `cell`
    (row, col) at least `wall_gap` inside its top opening (cell_surfaces); inf where it shows
    none."""
    z = cell_surfaces(survey, cell, wall_gap)[:, 2]
    return float(z.min()) - survey.cell(*cell).substrate_z if len(z) else math.inf


def stem_surface(survey: WorldModel, cell: tuple[int, int], height: float) -> bool:
    """Whether the survey shows a surface of `cell` (row, col) no higher than `height` above
    its measured soil inside its top opening (lowest_surface): a seedling's own stem, wherever
    in the cell it stands (a stem beside a wall too, whose heart `central_surface` does not
    reach). The leaves that neighbours lay over a cell stand far higher: over 7,384 cells of
    six standards the lowest surface seen over an empty cell was 29 mm above its soil (288
    cells; 32 mm in 200 cells, 39 mm in 128), while a seedling's stem shows below 12 mm in
    about half of the cells (benchmarks/bench_empty.py; docs/results.md, "Empty cells")."""
    return height > 0.0 and lowest_surface(survey, cell) <= height


def overrules_empty(survey: WorldModel | None, cell: tuple[int, int], p) -> bool:
    """Whether the survey overrules the detector's "empty" for `cell` under the perception
    config `p` (transplanter.scenario.PerceptionConfig): a surface near its centre
    (central_surface, p.central_fraction) or a low one that is its stem (stem_surface,
    p.stem_height)."""
    return survey is not None and (central_surface(survey, cell, p.central_fraction)
                                   or stem_surface(survey, cell, p.stem_height))


def survey_overrules(p) -> bool:
    """Whether the perception config `p` lets a survey overrule empty calls at all."""
    return p.central_fraction > 0 or p.stem_height > 0


def _empty_result(world: WorldModel) -> dict:
    return {(c.row, c.col): () for c in world.cells}


class PerceptionSystem(LeafSystem):
    """See the module docstring. Inputs `color_image` (ImageRgba8U) and `depth_image`
    (ImageDepth32F) from the RgbdSensor; output `candidates` (PerceptionResult).

    tray_world: the sim.world.TrayWorld (for the oracle and the cell grid: the tray as it was
    photographed); camera: the sensor's CameraModel as calibrated (tray frame); detector: a
    GraspDetector for lrgn mode (None otherwise); cells: the (row, col) to perceive (default
    all; the planner's visiting order); truth: the tray as it stands after the photograph (the
    head camera's world; default the photographed one) and X_NT (4, 4) where it stands in its
    nominal frame (default the identity): sim.faults' tray and leaning faults."""

    def __init__(self, scenario: Scenario, tray_world, camera: CameraModel, detector=None,
                 cells: tuple[tuple[int, int], ...] | None = None,
                 truth: WorldModel | None = None, X_NT: np.ndarray | None = None):
        super().__init__()
        self.scenario = scenario
        self.tray_world = tray_world
        self.world = tray_world.world_model()
        self.camera = camera
        self.detector = detector
        self.sampler = FaultSampler(scenario.faults)
        every = tuple((c.row, c.col) for c in self.world.cells)
        self.cells = set(every if cells is None else cells)
        mode = scenario.perception.mode
        if mode == "lrgn" and detector is None:
            raise ValueError("perception mode lrgn needs a GraspDetector")
        self.head = (HeadCapture(scenario, self.world if truth is None else truth,
                                 tray_world.X_WT, X_NT, self.sampler)
                     if scenario.verify == "depth" and scenario.depth_source == "head" else None)
        self.color_port = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U()))
        self.depth_port = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F()))
        empty = PerceptionResult(_empty_result(self.world), {})
        self._index = self.DeclareAbstractState(AbstractValue.Make(empty))
        self.DeclareAbstractOutputPort(
            "candidates", lambda: AbstractValue.Make(empty), self._calc_candidates,
            prerequisites_of_calc={self.abstract_state_ticket(self._index)})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._perceive)

    def result(self, context) -> PerceptionResult:
        """The PerceptionResult in this system's `context`."""
        return context.get_abstract_state(self._index).get_value()

    def _calc_candidates(self, context, output) -> None:
        output.set_value(self.result(context))

    def _perceive(self, context, state):
        mode, verify = self.scenario.perception.mode, self.scenario.verify
        rgb = depth = None
        if mode == "lrgn":
            rgb = self.sampler.color(
                np.ascontiguousarray(self.color_port.Eval(context).data[:, :, :3]))
        def read_depth():
            return self.sampler.depth(np.array(self.depth_port.Eval(context).data[:, :, 0]))

        if verify == "depth" and (self.scenario.depth_source == "overhead"
                                  or self.scenario.refine.enabled):
            depth = read_depth()
        # Otherwise the depth image is rendered only when the detector calls a cell empty.
        result = self.perceive(rgb, depth, depth_later=read_depth)
        state.get_mutable_abstract_state(self._index).set_value(result)
        return EventStatus.Succeeded()

    def perceive(self, rgb: np.ndarray | None = None, depth: np.ndarray | None = None,
                 depth_later=None) -> PerceptionResult:
        """The PerceptionResult of the colour image rgb (H, W, 3) uint8 (lrgn mode) and the
        tray camera's depth image (H, W) m (depth verification: the overhead model, or the
        refiner's survey with head captures); oracle and fixed need no colour image.
        `depth_later`: a callable giving the depth image, called only where LRGN calls a cell
        empty and `depth` is None (the survey's overrule)."""
        t0 = time.perf_counter()
        sc = self.scenario
        mode = sc.perception.mode
        obstacles = survey = overhead = registration = stopped = None
        rendering: list[float] = []  # seconds of depth rendering asked for here (not counted)
        camera = self.camera

        def fetch_depth():
            """The depth image: as given, else rendered now (once) by depth_later, else None."""
            nonlocal depth
            if depth is None and depth_later is not None:
                t_render = time.perf_counter()  # the camera's time, not perception's
                depth = depth_later()
                rendering.append(time.perf_counter() - t_render)
            return depth

        if sc.registration.enabled and (mode == "lrgn" or sc.verify == "depth"):
            if fetch_depth() is None:
                raise ValueError("registration needs the tray camera's depth image")
            overhead = register_overhead(depth, camera, self.world, sc.registration)
            stopped = overhead.stopped
            camera = corrected_camera(camera, overhead, sc.registration.overhead_deadband)
        if self.head is not None and sc.registration.enabled and stopped is None:
            stopped = check_head_camera(self.head, sc.registration)
            if stopped is None:
                registration = register_head(self.head, self.world, sc.registration)
                stopped = registration.stopped
        if stopped is not None:
            return PerceptionResult(_empty_result(self.world), {}, None,
                                    time.perf_counter() - t0 - sum(rendering), self.head, None,
                                    overhead, registration, stopped)
        if sc.verify == "depth" and self.head is None:
            if depth is None:
                raise ValueError("verify depth (overhead) needs the tray camera's depth image")
            obstacles = depth_world_model(depth, camera, self.world)
        elif self.head is not None and sc.refine.enabled:
            if depth is None:
                raise ValueError("verify depth (head) with refinement needs the tray camera's "
                                 "depth image (the refiner's survey)")
            survey = survey_model(depth, camera, self.world)
        exposure = None
        if mode == "lrgn":
            if rgb is None:
                raise ValueError("perception lrgn needs the colour image")
            if sc.perception.exposure:
                from transplanter.perception.exposure import correct_exposure

                rgb, exposure = correct_exposure(rgb, camera, self.world, sc.perception.deck_rgb,
                                                 denoise_above=sc.perception.denoise_above)
                if exposure.stopped is not None:
                    return PerceptionResult(_empty_result(self.world), {}, None,
                                            time.perf_counter() - t0 - sum(rendering),
                                            self.head, None, overhead, registration,
                                            exposure.stopped, exposure)
            def presence(cells):  # the survey that may overrule the detector's "empty"
                if survey is not None:
                    return survey
                image = fetch_depth()
                return None if image is None else presence_survey(image, camera,
                                                                  self.world, cells)
            if self.detector.view == "top":
                fetch_depth()
            candidates, empty = self._lrgn(rgb, presence, camera, depth)
        elif mode == "oracle":
            candidates, empty = self._oracle()
        else:
            candidates, empty = self._fixed()
        return PerceptionResult(candidates, empty, obstacles,
                                time.perf_counter() - t0 - sum(rendering), self.head, survey,
                                overhead, registration, None, exposure)

    def _cells(self):
        return [c for c in self.world.cells if (c.row, c.col) in self.cells]

    def _oracle(self):
        candidates, empty = {}, {}
        for cell in self._cells():
            rc = (cell.row, cell.col)
            empty[rc] = cell.empty
            candidates[rc] = tuple(TrayGrasp(*g) for g in
                                   oracle_candidates(self.tray_world, *rc)[
                                       :self.scenario.perception.candidates])
        return candidates, empty

    def _fixed(self):
        w = fixed_opening(self.scenario)
        candidates, empty = {}, {}
        for cell in self._cells():
            rc = (cell.row, cell.col)
            empty[rc] = cell.empty
            candidates[rc] = () if cell.empty else (
                TrayGrasp(float(cell.centre[0]), float(cell.centre[1]), 0.0, w),)
        return candidates, empty

    def _lrgn(self, rgb: np.ndarray, presence=None, camera: CameraModel | None = None,
              depth: np.ndarray | None = None):
        """Candidates and empty calls; `presence`: a callable(cells) giving a survey of (at
        least) the cells the detector called empty, or None (no overrule); `camera`: the tray
        camera as registered (default: as calibrated); `depth`: its depth image, which weights
        trained on top-view crops need (sim.crops.cut_view_crops)."""
        from sim.crops import cut_view_crops

        p = self.scenario.perception
        camera = camera or self.camera
        crops = [c for c in cut_view_crops(self.detector.view, rgb, depth, camera, self.world,
                                           p.crop_size, p.crop_margin)
                 if (c.row, c.col) in self.cells]
        detections = self.detector.detect_cells(crops)
        called = [(c.row, c.col) for c, d in zip(crops, detections, strict=True) if d.empty]
        survey = presence(called) if presence and called and survey_overrules(p) else None
        candidates, empty = {}, {}
        for crop, det in zip(crops, detections, strict=True):
            rc = (crop.row, crop.col)
            empty[rc] = bool(det.empty) and not overrules_empty(survey, rc, p)
            grasps = []
            if not empty[rc]:
                for cand in det.candidates:  # p.candidates peaks x p.angles_per_peak angles
                    g = ImageGrasp(cand.u, cand.v, cand.phi, cand.w).to_tray(crop.frame)
                    if all(math.isfinite(v) for v in g):
                        grasps.append(g)
            candidates[rc] = tuple(grasps)
        return candidates, empty


def make_detector(scenario: Scenario):
    """The GraspDetector of the scenario's lrgn weights; ValueError with what to do when the
    weights file is missing."""
    path = scenario.perception.weights_path()
    if not path.is_file():
        raise ValueError(
            f"perception lrgn: weights {path} not found (train them with `transplanter train` "
            f"and set perception.weights, or use --perception oracle or fixed)")
    from transplanter.perception.detector import GraspDetector

    return GraspDetector(path, precision=scenario.perception.precision,
                         candidates=scenario.perception.candidates,
                         angles_per_peak=scenario.perception.angles_per_peak)
