"""Grasp representations of the paper (Yuan et al. 2025, Eq. 1-4) and their conversions.

* ImageGrasp (u, v, phi, w): a grasp in an image (a 350 x 350 cell crop or the full tray image):
  centre (u, v) in pixels, angle phi in radians in the image-angle convention of planning.frames
  (counter-clockwise on screen from +u, the direction of the line through both fingers), opening
  w in pixels (the distance between the finger inner faces, Eq. 1).
* TrayGrasp (x, y, phi, w): the planar grasp g = [x, y, phi, w] in the tray frame T (Eq. 4):
  the tool point (x, y) in metres on the landing plane, the closing direction phi in radians
  measured from +x_T toward +y_T, the opening w in metres.

The image -> tray map is the paper's Eq. 2 (pixel -> plane point), applied to the two finger
points separately so that the angle and width follow the exact transform (planning.frames).
A two-finger grasp is symmetric under phi -> phi + pi: compare angles with `angle_distance`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from planning.frames import CameraModel, CropFrame, image_angle, image_direction


def wrap_grasp_angle(phi: float) -> float:
    """The two-finger grasp angle phi (rad) wrapped into [0, pi) (phi and phi + pi are equal)."""
    a = math.fmod(phi, math.pi)
    if a < 0.0:
        a += math.pi
    # fmod of a value just below a multiple of pi can round up to pi itself.
    return 0.0 if a >= math.pi else a


def angle_distance(a: float, b: float) -> float:
    """The difference (rad, in [0, pi/2]) between two two-finger grasp angles, modulo pi."""
    d = wrap_grasp_angle(a - b)
    return min(d, math.pi - d)


class ImageGrasp(NamedTuple):
    """A grasp in image pixels: centre (u, v), angle phi (rad, image convention), opening w (px)."""

    u: float
    v: float
    phi: float
    w: float

    def to_tray(self, crop: CropFrame) -> TrayGrasp:
        """This crop-pixel grasp as a tray-frame grasp on the crop's plane (paper Eq. 4)."""
        return TrayGrasp(*crop.grasp_to_tray(self.u, self.v, self.phi, self.w))

    def to_tray_through_camera(self, camera: CameraModel, plane_z: float) -> TrayGrasp:
        """This full-image grasp as a tray grasp on the plane z = plane_z (m, tray frame)."""
        d = image_direction(self.phi) * (0.5 * self.w)
        c = np.array([self.u, self.v], dtype=float)
        pts = camera.backproject(np.stack([c, c - d, c + d]), plane_z)[:, :2]
        dx, dy = pts[2] - pts[1]
        return TrayGrasp(
            float(pts[0, 0]), float(pts[0, 1]), math.atan2(dy, dx), float(math.hypot(dx, dy))
        )

    @property
    def finger_points(self) -> np.ndarray:
        """(2, 2) pixel positions (u, v) of the two finger centres of the opening line."""
        d = image_direction(self.phi) * (0.5 * self.w)
        c = np.array([self.u, self.v], dtype=float)
        return np.stack([c - d, c + d])


class TrayGrasp(NamedTuple):
    """The grasp g = [x, y, phi, w]: tool point (x, y) m and closing angle phi (rad) in the tray
    frame T, opening w (m) between the finger inner faces."""

    x: float
    y: float
    phi: float
    w: float

    def to_image(self, crop: CropFrame) -> ImageGrasp:
        """This grasp in the crop's pixels (inverse of ImageGrasp.to_tray)."""
        return ImageGrasp(*crop.grasp_to_crop(self.x, self.y, self.phi, self.w))

    def to_image_through_camera(self, camera: CameraModel, plane_z: float) -> ImageGrasp:
        """This grasp, lying on the plane z = plane_z, in the camera's full-image pixels."""
        d = np.array([math.cos(self.phi), math.sin(self.phi)]) * (0.5 * self.w)
        c = np.array([self.x, self.y], dtype=float)
        xy = np.stack([c, c - d, c + d])
        uv = camera.project(np.concatenate([xy, np.full((3, 1), plane_z)], axis=1))
        du, dv = uv[2] - uv[1]
        return ImageGrasp(float(uv[0, 0]), float(uv[0, 1]), image_angle(du, dv), math.hypot(du, dv))

    def moved(self, X: np.ndarray) -> TrayGrasp:
        """This grasp in another frame: X (4, 4) is the pose of T in it, a turn about z and a
        shift (the point moves, phi turns by the yaw, w stays)."""
        X = np.asarray(X, dtype=float)
        if np.allclose(X, np.eye(4)):
            return self
        x, y = X[:2, :2] @ [self.x, self.y] + X[:2, 3]
        return TrayGrasp(float(x), float(y), self.phi + math.atan2(X[1, 0], X[0, 0]), self.w)

    @property
    def finger_points(self) -> np.ndarray:
        """(2, 2) tray-frame (x, y) of the two points at +-w/2 along phi (the inner faces)."""
        d = np.array([math.cos(self.phi), math.sin(self.phi)]) * (0.5 * self.w)
        c = np.array([self.x, self.y], dtype=float)
        return np.stack([c - d, c + d])

    def wrapped(self) -> TrayGrasp:
        """The same grasp with phi in [0, pi)."""
        return TrayGrasp(self.x, self.y, wrap_grasp_angle(self.phi), self.w)
