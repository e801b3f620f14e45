"""The gantry-head depth camera: the simulated sensor apart from what the machine believes.

`SimulatedHeadCamera` is the simulation's side: depth images (depth only) of the tray as it
stands after the photograph (the world the fingers meet) and of the table's calibration target,
rendered by one sim.renderer.TrayRenderer with the scenario's depth faults, by a camera that
stands where the machine aimed it, off by the head camera's true calibration error
(sim.faults) less the correction the machine applies. The gantry is not in that scene (a
camera on the carriage does not see the gripper hanging beside its view).

`HeadCamera` is the machine's side: where it believes the tray stands in its nominal frame N
(`X_NB`, the identity until registration), the calibration error it measured on the target and
corrects (`correction`, m), the camera model it aims at a tray point, and the log of its views:
`stops_W`, the gantry's world (x, y) m of every view in order (the gantry stops for each:
planning.motion's capture phases). `HeadBelief` is that knowledge frozen, as perception hands
it to the planner.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from planning.frames import CameraModel, moved_camera
from planning.registration import target_parts
from planning.world_model import WorldModel, moved_parts
from sim.camera import head_camera_model
from sim.faults import FaultSampler, true_camera
from transplanter.scenario import Scenario


class SimulatedHeadCamera:
    """The head camera as the simulation renders it (see the module docstring). world: the
    tray as it stands (its frame T); X_WN (4, 4): the tray's nominal pose in the world; X_NT:
    where it stands in that frame (sim.faults' tray fault; default the identity); sampler: the
    depth faults' noise (shared with the tray camera's images; default a new one)."""

    def __init__(self, scenario: Scenario, world: WorldModel, X_WN: np.ndarray,
                 X_NT: np.ndarray | None = None, sampler: FaultSampler | None = None):
        from sim.renderer import TrayRenderer

        self.config = scenario.head_camera
        self.faults = scenario.faults
        self.sampler = sampler or FaultSampler(scenario.faults)
        self.X_NT = np.eye(4) if X_NT is None else np.asarray(X_NT, dtype=float)
        X_WT = np.asarray(X_WN, dtype=float) @ self.X_NT
        self.X_WT = X_WT
        self.target = moved_parts(target_parts(scenario.registration), np.linalg.inv(X_WT))
        self.renderer = TrayRenderer(replace(world, parts=world.parts + self.target), X_WT,
                                     camera_config=scenario.camera, config=scenario.scene)

    def close(self) -> None:
        """Free the renderer (the run is over: nothing is rendered any more)."""
        self.renderer = None

    def show(self, world: WorldModel) -> None:
        """Render the tray as `world` (its frame T) from now on, with the calibration target."""
        self.renderer.set_world(replace(world, parts=world.parts + self.target), self.X_WT)

    def render(self, aimed_N: CameraModel, correction: np.ndarray) -> np.ndarray:
        """(H, W) float32 depth (m along the optical axis) seen by the camera the machine aims
        as `aimed_N` (its model in the nominal frame N) while it corrects its calibration by
        `correction` (x, y m): the camera stands off that pose by its true error less the
        correction."""
        error = np.asarray(self.faults.head_camera_translation, float)
        error[:2] -= correction
        real_N = true_camera(aimed_N, error, self.faults.head_camera_rotation_deg)
        real_T = moved_camera(real_N, np.linalg.inv(self.X_NT))
        return self.sampler.depth(self.renderer.render_depth(real_T, self.config))


def uses_head_camera(scenario: Scenario) -> bool:
    """Whether the scenario verifies with the head camera's depth images."""
    return scenario.verify == "depth" and scenario.depth_source == "head"


def head_sensor(scenario: Scenario, world: WorldModel, X_WN: np.ndarray,
                X_NT: np.ndarray | None = None, sampler: FaultSampler | None = None
                ) -> SimulatedHeadCamera | None:
    """The scenario's simulated head camera (SimulatedHeadCamera's arguments), None where it
    uses none (uses_head_camera)."""
    if not uses_head_camera(scenario):
        return None
    return SimulatedHeadCamera(scenario, world, X_WN, X_NT, sampler)


@dataclass(frozen=True)
class HeadBelief:
    """What the machine knows of its head camera once perception is done: X_NB (4, 4) the
    believed tray in the nominal frame, correction (x, y m) of the camera's calibration, and
    stops_W the gantry's world (x, y) m of the views taken so far (registration's)."""

    X_NB: np.ndarray = field(default_factory=lambda: np.eye(4))
    correction: np.ndarray = field(default_factory=lambda: np.zeros(2))
    stops_W: tuple[tuple[float, float], ...] = ()


class HeadCamera:
    """The machine's head camera (see the module docstring): its `sensor` aimed at tray points,
    what it believes (from `belief`, default the nominal tray and no correction) and the log of
    its views, which `capture` extends. X_WN (4, 4): the tray's nominal pose in the world."""

    def __init__(self, scenario: Scenario, X_WN: np.ndarray, sensor: SimulatedHeadCamera,
                 belief: HeadBelief | None = None):
        belief = belief or HeadBelief()
        self.config = scenario.head_camera
        self.X_WN = np.asarray(X_WN, dtype=float)
        self.sensor = sensor
        self.X_NB = np.array(belief.X_NB, dtype=float)
        self.correction = np.array(belief.correction, dtype=float)
        self.stops_W: list[tuple[float, float]] = list(belief.stops_W)

    def camera_at(self, x: float, y: float) -> CameraModel:
        """The camera model centred over the tray point (x, y) m of the machine's tray frame
        (sim.camera.head_camera_model)."""
        return head_camera_model(self.config, x, y)

    def capture(self, camera: CameraModel) -> np.ndarray:
        """The depth image (H, W) m of `camera` (a camera_at model): the machine aims it as it
        believes the tray lies and the camera beside the wrist where its corrected calibration
        puts it; the gantry's stop for it is logged."""
        depth = self.sensor.render(moved_camera(camera, self.X_NB), self.correction)
        self.stops_W.append(self.stop_for(camera))
        return depth

    def stop_for(self, camera: CameraModel) -> tuple[float, float]:
        """The gantry's world (x, y) m for a view of `camera` (a camera_at model)."""
        p_W = self.X_WN @ np.append(moved_camera(camera, self.X_NB).p_TC, 1.0)
        mount = np.asarray(self.config.mount_offset) + self.correction
        return float(p_W[0] - mount[0]), float(p_W[1] - mount[1])

    def belief(self) -> HeadBelief:
        """What it knows now, frozen."""
        return HeadBelief(self.X_NB.copy(), self.correction.copy(), tuple(self.stops_W))
