"""Perception of one tray at t = 0: per-cell grasp candidates, empty calls and the registrations.

`TrayPerception.perceive` is plain Python: the PerceptionSystem calls it once, at its
initialization, with the tray camera's images; tests and benchmarks call it without a diagram.
It cuts the per-cell crops (sim.crops, the paper's Figure 2), runs the mode's perception and
returns a `PerceptionResult`.

Modes (transplanter.scenario.PerceptionMode):
* lrgn: transplanter.perception.detector.GraspDetector on the 350 x 350 crops; each candidate's
  crop-pixel grasp becomes a tray-frame grasp through the crop's CropFrame (paper Eq. 2/4). A
  cell the detector calls empty gets no candidates, unless the tray camera's survey of its
  depth image (planning.depth_model.survey_model, in every verify mode; with head depth
  verification the refiner's own, below) overrules the call (planning.empty_cells): its
  candidates are then tried like any others, and verification decides.
* oracle: the ground-truth ranked grasps of sim.labels (perfect perception); empty cells known.
* fixed: a conventional machine: the cell centre, angle 0 and a fixed opening
  (`fixed_opening`); it knows which cells are empty (the presence sensor such machines carry),
  so that it is compared with the others on the same seedlings.
For `verify: depth` the verifier sees no ground truth, only depth images
(planning.verification.DepthSource):
* depth_source head (the default): the head camera (transplanter.head_camera) checks its
  calibration and registers the tray before the first pick (transplanter.tray_registration);
  the result carries what the machine then believes (`head`, a HeadBelief). With refinement on,
  it also carries `survey` (planning.depth_model.survey_model of the tray camera's depth
  image: the surfaces seen from above, where the refiner looks for placements).
* depth_source overhead: the obstacle model is built here from the tray camera's one depth image
  (planning.depth_model.depth_world_model).
The colour image is needed only for lrgn, the depth image only where a mode or registration
reads it (`depth_later` renders it on demand).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planning.depth_model import depth_world_model, survey_model
from planning.empty_cells import overrules_empty, presence_survey, survey_overrules
from planning.frames import CameraModel
from planning.grasp import ImageGrasp, TrayGrasp
from planning.gripper import gripper_geometry
from planning.registration import Registration
from planning.world_model import WorldModel
from sim.labels import oracle_candidates
from sim.trays import tray_standard
from transplanter.head_camera import (
    HeadBelief,
    HeadCamera,
    SimulatedHeadCamera,
    uses_head_camera,
)
from transplanter.scenario import Scenario
from transplanter.tray_registration import (
    check_head_camera,
    corrected_camera,
    register_head,
    register_overhead,
)


@dataclass(frozen=True)
class PerceptionResult:
    """What perception saw at t = 0: per cell (row, col) the ranked tray-frame candidates
    (TrayGrasp: x, y m, phi rad, w m), whether the cell was perceived empty, the obstacle world
    model of the overhead depth image for depth verification (None otherwise), the perception
    time (s, crops + detector + depth model; the renders are the cameras'), and for head depth
    verification what the machine believes of its head camera and the tray (`head`, a
    HeadBelief) and the tray camera's survey of the surfaces it sees (planning.depth_model.
    survey_model: where the refiner looks for placements; None without refinement), both None
    otherwise. With registration on (planning.registration): `overhead`, the tray camera's
    registration on its photograph (the crops and depth models use the camera it corrects),
    `registration`, the head camera's of the tray before the first pick (None without a head
    camera), and `stopped`, the one-line reason the tray may not be picked (None: go on); for
    lrgn, `exposure`, what the exposure correction measured on the tray's deck (None when it
    is off)."""

    candidates: dict[tuple[int, int], tuple[TrayGrasp, ...]]
    perceived_empty: dict[tuple[int, int], bool]
    obstacles: WorldModel | None = None
    time_s: float = 0.0
    head: HeadBelief | None = None
    survey: WorldModel | None = None
    overhead: Registration | None = None
    registration: Registration | None = None
    stopped: str | None = None
    exposure: object | None = None  # transplanter.perception.exposure.Exposure (lrgn)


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


def make_detector(scenario: Scenario):
    """The detector of the scenario's lrgn weights (a checkpoint, or its ONNX export:
    onnx_model.open_detector); ValueError with what to do when the weights file is missing."""
    path = scenario.perception.weights_path()
    if not path.is_file():
        raise ValueError(
            f"perception lrgn: weights {path} not found (train them with `transplanter train` "
            f"and set perception.weights, or use --perception oracle or fixed)")
    from transplanter.perception.onnx_model import open_detector

    return open_detector(path, precision=scenario.perception.precision,
                         candidates=scenario.perception.candidates,
                         angles_per_peak=scenario.perception.angles_per_peak)


class DepthImage:
    """The tray camera's depth image (H, W) m: as given, else rendered by `later` when first
    asked for (`get`; None without either); render_s: the seconds rendering took (the
    camera's, not perception's)."""

    def __init__(self, image: np.ndarray | None = None,
                 later: Callable[[], np.ndarray] | None = None):
        self.image = image
        self.later = later
        self.render_s = 0.0

    def get(self) -> np.ndarray | None:
        if self.image is None and self.later is not None:
            t0 = time.perf_counter()
            self.image = self.later()
            self.render_s += time.perf_counter() - t0
        return self.image


class TrayPerception:
    """The perception of one tray (see the module docstring).

    tray_world: the sim.world.TrayWorld (the tray as it was photographed: the oracle's labels,
    and the cell grid the crops, depth models and registrations stand on, whose soil levels
    are the grown ones: crops are cut on each cell's soil plane); camera: the tray camera's
    CameraModel as calibrated (tray frame); detector: a GraspDetector for lrgn mode (None
    otherwise); cells: the (row, col) to perceive (default all; the planner's visiting order);
    head_sensor: the simulated head camera (transplanter.head_camera.head_sensor) for head
    depth verification, None otherwise."""

    def __init__(self, scenario: Scenario, tray_world, camera: CameraModel, detector=None,
                 cells: tuple[tuple[int, int], ...] | None = None,
                 head_sensor: SimulatedHeadCamera | None = None):
        if scenario.perception.mode == "lrgn" and detector is None:
            raise ValueError("perception mode lrgn needs a GraspDetector")
        if (head_sensor is not None) != uses_head_camera(scenario):
            raise ValueError("perception: a head camera (head_sensor) is needed by verify depth "
                             "with depth_source head, and by no other mode")
        self.scenario = scenario
        self.tray_world = tray_world
        self.world = tray_world.world_model()
        self.camera = camera
        self.detector = detector
        self.head_sensor = head_sensor
        every = tuple((c.row, c.col) for c in self.world.cells)
        self.cells = set(every if cells is None else cells)

    def nothing(self) -> PerceptionResult:
        """The result before anything is perceived: every cell without a candidate."""
        return PerceptionResult({(c.row, c.col): () for c in self.world.cells}, {})

    def perceive(self, rgb: np.ndarray | None = None, depth: np.ndarray | None = None,
                 depth_later: Callable[[], np.ndarray] | None = None) -> PerceptionResult:
        """The PerceptionResult of the colour image rgb (H, W, 3) uint8 (lrgn mode) and the
        tray camera's depth image (H, W) m (depth verification: the overhead model, or the
        refiner's survey with head captures); oracle and fixed need no colour image.
        `depth_later`: a callable giving the depth image, called only where it is needed and
        `depth` is None (registration, the survey's overrule, a top-view detector)."""
        t0 = time.perf_counter()
        sc = self.scenario
        image = DepthImage(depth, depth_later)
        head = (None if self.head_sensor is None else
                HeadCamera(sc, self.tray_world.X_WT, self.head_sensor))
        camera, overhead, registration, stopped = self._register(image, head)
        obstacles = survey = exposure = None
        candidates, empty = self.nothing().candidates, {}
        if stopped is None:
            obstacles, survey = self._depth_models(image.image, camera, head)
            if sc.perception.mode == "oracle":
                candidates, empty = self._oracle()
            elif sc.perception.mode == "fixed":
                candidates, empty = self._fixed()
            else:
                rgb, exposure = self._exposed(rgb, camera)
                if exposure is not None and exposure.stopped is not None:
                    obstacles = survey = None
                    stopped = exposure.stopped
                else:
                    if self.detector.view == "top":
                        image.get()
                    presence = functools.partial(self._presence, image=image, survey=survey,
                                                 camera=camera)
                    candidates, empty = self._lrgn(rgb, presence, camera, image.image)
        return PerceptionResult(candidates, empty, obstacles,
                                time.perf_counter() - t0 - image.render_s,
                                None if head is None else head.belief(), survey, overhead,
                                registration, stopped, exposure)

    def _register(self, image: DepthImage, head: HeadCamera | None):
        """(the tray camera as registered, its Registration, the head camera's, the reason to
        stop or None): registration on the photograph's depth image, then the head camera's
        check and the tray located by it (its belief set in `head`); nothing without
        registration (or for modes that read no depth)."""
        sc, camera = self.scenario, self.camera
        overhead = registration = stopped = None
        if sc.registration.enabled and (sc.perception.mode == "lrgn" or sc.verify == "depth"):
            if image.get() is None:
                raise ValueError("registration needs the tray camera's depth image")
            overhead = register_overhead(image.image, camera, self.world, sc.registration)
            stopped = overhead.stopped
            camera = corrected_camera(camera, overhead, sc.registration.overhead_deadband)
        if head is not None and sc.registration.enabled and stopped is None:
            stopped = check_head_camera(head, sc.registration)
            if stopped is None:
                registration = register_head(head, self.world, sc.registration)
                stopped = registration.stopped
        return camera, overhead, registration, stopped

    def _depth_models(self, depth: np.ndarray | None, camera: CameraModel,
                      head: HeadCamera | None) -> tuple[WorldModel | None, WorldModel | None]:
        """(the overhead obstacle model, the refiner's survey) of the depth image, each None
        where the verify mode needs none."""
        sc = self.scenario
        if sc.verify == "depth" and head is None:
            if depth is None:
                raise ValueError("verify depth (overhead) needs the tray camera's depth image")
            return depth_world_model(depth, camera, self.world), None
        if head is not None and sc.refine.enabled:
            if depth is None:
                raise ValueError("verify depth (head) with refinement needs the tray camera's "
                                 "depth image (the refiner's survey)")
            return None, survey_model(depth, camera, self.world)
        return None, None

    def _exposed(self, rgb: np.ndarray | None, camera: CameraModel):
        """(the colour image LRGN sees, the exposure correction's Exposure or None when it is
        off): corrected to the light box's light on the tray's deck
        (transplanter.perception.exposure)."""
        if rgb is None:
            raise ValueError("perception lrgn needs the colour image")
        p = self.scenario.perception
        if not p.exposure:
            return rgb, None
        from transplanter.perception.exposure import correct_exposure

        return correct_exposure(rgb, camera, self.world, p.deck_rgb,
                                denoise_above=p.denoise_above)

    def _presence(self, cells, *, image: DepthImage, survey: WorldModel | None,
                  camera: CameraModel) -> WorldModel | None:
        """The survey that may overrule the detector's "empty" for `cells`: the refiner's, else
        one of the depth image over those cells (presence_survey), None without the image."""
        if survey is not None:
            return survey
        depth = image.get()
        return None if depth is None else presence_survey(depth, camera, self.world, cells)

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

    def _lrgn(self, rgb: np.ndarray, presence, camera: CameraModel,
              depth: np.ndarray | None = None):
        """Candidates and empty calls; `presence`: a callable(cells) giving a survey of (at
        least) the cells the detector called empty, or None (no overrule); `camera`: the tray
        camera as registered; `depth`: its depth image, which weights trained on top-view crops
        need (sim.crops.cut_view_crops)."""
        from sim.crops import cut_view_crops

        p = self.scenario.perception
        crops = [c for c in cut_view_crops(self.detector.view, rgb, depth, camera, self.world,
                                           p.crop_size, p.crop_margin)
                 if (c.row, c.col) in self.cells]
        detections = self.detector.detect_cells(crops)
        called = [(c.row, c.col) for c, d in zip(crops, detections, strict=True) if d.empty]
        survey = presence(called) if called and survey_overrules(p) else None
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
