"""The registrations run before planning (planning.registration), on the machine's cameras.

`register_overhead` locates the photographed tray's deck in the tray camera's depth image and
`corrected_camera` turns that into the camera's measured pose; `check_head_camera` measures the
head camera's calibration error on the table's calibration target (the one feature not on the
tray) and corrects it; `register_head` locates the tray as it stands now in four head-camera
views and makes that the machine's belief (HeadCamera.X_NB). Each failure is a one-line reason
that stops the tray. Tray frame T (nominal frame N for the head camera), metres.
"""

from __future__ import annotations

import numpy as np

from planning.frames import CameraModel, moved_camera
from planning.registration import (
    Registration,
    RegistrationConfig,
    cross_pattern,
    depth_points,
    ground_sample,
    locate,
    register,
)
from planning.world_model import WorldModel
from transplanter.head_camera import HeadCamera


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


def check_head_camera(head: HeadCamera, config: RegistrationConfig) -> str | None:
    """The head camera's calibration checked on the table's calibration target (the one
    feature not on the tray): one view centred where the calibration puts the target's cross;
    the shift it shows is the camera's error, corrected (head.correction) when it exceeds the
    deadband. The one-line reason to stop the tray, or None."""
    X_NW = np.linalg.inv(head.X_WN)
    x, y, z = X_NW[:3, :3] @ np.asarray(config.target_W) + X_NW[:3, 3]
    camera = head.camera_at(x, y)
    points = depth_points(head.capture(camera), camera)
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


def register_head(head: HeadCamera, world: WorldModel, config: RegistrationConfig
                  ) -> Registration:
    """The tray as it stands now, registered from head-camera views of its four corner deck
    crossings (taken before the first pick); when found within the limits and moved by more
    than the deadband, it becomes the machine's belief of the tray (head.X_NB), which every
    later capture and the plan use."""

    def view(xy: np.ndarray) -> np.ndarray:
        camera = head.camera_at(*xy)
        return depth_points(head.capture(camera), camera)

    camera = head.camera_at(0.0, 0.0)
    reg = register(view, world, config, search=config.head_search,
                   resolution=1.5 * ground_sample(camera), max_offset=config.max_offset,
                   max_residual=config.max_residual, what="head camera")
    if reg.stopped is None and reg.offset > config.deadband:
        head.X_NB = head.X_NB @ reg.X
    return reg
