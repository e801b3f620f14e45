"""Image <-> tray transforms: the pinhole camera over the tray and the per-cell CropFrame.

Conventions (written down once, here, and tested with round trips):

* Tray frame T: origin at the centre of the tray's top rim, x along the long side (columns),
  y along the short side (rows), z up. Metres.
* Camera frame C (Drake / OpenCV): z along the optical axis, x right in the image, y down.
  The default camera looks straight down with x_C = +x_T, y_C = -y_T, z_C = -z_T, so in every
  image the tray's +x points right and its +y points UP (row 0 is at the bottom of the image).
* Pixels (u, v): u = column index (right), v = row index (down); pixel centres are integers.
* Image angle phi (radians) of a direction (du, dv) is measured counter-clockwise as seen on the
  screen from the +u axis: phi = atan2(-dv, du). With the default camera an image angle equals
  the tray-frame angle of the same direction (measured from +x_T toward +y_T).
* A two-finger grasp angle is the direction of the line through both fingers (the closing
  direction); phi and phi + pi describe the same grasp (see planning.grasp.angle_distance).

The CropFrame is the planar transform of the paper's Eq. 2: a crop pixel and a plane height z
give a tray point, and back. For a camera whose optical axis is normal to the plane this map is a
similarity (rotation, uniform scale, translation), computed here exactly through the pinhole
model, so it also holds for tilted cameras, where it is a homography.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np


def rotation_looking_down() -> np.ndarray:
    """R_TC for a camera looking straight down with x_C = +x_T and y_C = -y_T."""
    return np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera as plain numbers: intrinsics in pixels and the pose X_TC in the tray frame.

    fx, fy, cx, cy: focal lengths and principal point (pixels); width, height: image size (px);
    R_TC (3x3) and p_TC (3,): orientation and position of the camera frame C in the tray frame T.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    R_TC: np.ndarray
    p_TC: np.ndarray

    @staticmethod
    def looking_down(
        width: int, height: int, fov_y: float, height_above_tray: float
    ) -> CameraModel:
        """A camera centred over the tray origin, `height_above_tray` metres up, vertical field
        of view `fov_y` radians, square pixels, principal point at the image centre."""
        f = 0.5 * height / math.tan(0.5 * fov_y)
        return CameraModel(
            width=width,
            height=height,
            fx=f,
            fy=f,
            cx=(width - 1) / 2.0,
            cy=(height - 1) / 2.0,
            R_TC=rotation_looking_down(),
            p_TC=np.array([0.0, 0.0, height_above_tray]),
        )

    @property
    def fov_y(self) -> float:
        """Vertical field of view in radians."""
        return 2.0 * math.atan(0.5 * self.height / self.fy)

    def project(self, p_T: np.ndarray) -> np.ndarray:
        """Tray-frame points (..., 3) in metres -> pixels (..., 2) as (u, v)."""
        p_T = np.asarray(p_T, dtype=float)
        p_C = (p_T - self.p_TC) @ self.R_TC  # R_CT @ (p - p_TC), row-vector form
        z = p_C[..., 2]
        u = self.fx * p_C[..., 0] / z + self.cx
        v = self.fy * p_C[..., 1] / z + self.cy
        return np.stack([u, v], axis=-1)

    def sees(self, p_T: np.ndarray) -> np.ndarray:
        """Tray-frame points (..., 3) -> bool (...): whether each projects inside the image
        (pixel centres at integers, so the image spans -0.5 .. width - 0.5)."""
        uv = self.project(p_T)
        return ((uv[..., 0] >= -0.5) & (uv[..., 0] <= self.width - 0.5)
                & (uv[..., 1] >= -0.5) & (uv[..., 1] <= self.height - 0.5))

    def backproject(self, uv: np.ndarray, plane_z: float) -> np.ndarray:
        """Pixels (..., 2) -> tray-frame points (..., 3) on the horizontal plane z = plane_z."""
        uv = np.asarray(uv, dtype=float)
        ray_C = np.stack(
            [
                (uv[..., 0] - self.cx) / self.fx,
                (uv[..., 1] - self.cy) / self.fy,
                np.ones(uv.shape[:-1]),
            ],
            axis=-1,
        )
        ray_T = ray_C @ self.R_TC.T
        s = (plane_z - self.p_TC[2]) / ray_T[..., 2]
        return self.p_TC + s[..., None] * ray_T

    def pixels_per_metre(self, plane_z: float = 0.0) -> float:
        """Image scale at the tray centre for the plane z = plane_z (pixels per metre)."""
        return self.fx / abs(self.p_TC[2] - plane_z)

    def to_dict(self) -> dict:
        """Plain numbers (lists) for JSON / npz metadata."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "R_TC": np.asarray(self.R_TC).tolist(),
            "p_TC": np.asarray(self.p_TC).tolist(),
        }

    @staticmethod
    def from_dict(d: dict) -> CameraModel:
        return CameraModel(
            width=int(d["width"]),
            height=int(d["height"]),
            fx=float(d["fx"]),
            fy=float(d["fy"]),
            cx=float(d["cx"]),
            cy=float(d["cy"]),
            R_TC=np.asarray(d["R_TC"], dtype=float),
            p_TC=np.asarray(d["p_TC"], dtype=float),
        )


def moved_camera(camera: CameraModel, X: np.ndarray) -> CameraModel:
    """`camera` posed in another frame: X (4, 4) is the pose of the camera's frame of reference
    in the new one (R_TC -> R_X R_TC, p_TC -> R_X p_TC + p_X); the intrinsics stay."""
    X = np.asarray(X, dtype=float)
    if np.allclose(X, np.eye(4)):
        return camera
    return replace(camera, R_TC=X[:3, :3] @ np.asarray(camera.R_TC),
                   p_TC=X[:3, :3] @ np.asarray(camera.p_TC) + X[:3, 3])


def image_angle(du: float, dv: float) -> float:
    """Image angle (rad, counter-clockwise on screen from +u) of the pixel direction (du, dv)."""
    return math.atan2(-dv, du)


def image_direction(phi: float) -> np.ndarray:
    """Unit pixel direction (du, dv) of the image angle phi (inverse of image_angle)."""
    return np.array([math.cos(phi), -math.sin(phi)])


@dataclass(frozen=True)
class CropFrame:
    """A square crop of the full tray image, resized to `size` x `size`, and its transforms.

    The crop covers the full-image square with top-left corner (u0, v0) and side `side_px`
    full-image pixels; crop pixel (a, b) is the full-image point (u0 + (a + 0.5) / s - 0.5,
    v0 + (b + 0.5) / s - 0.5) with s = size / side_px (pixel-centre convention of cv2.resize with
    INTER_AREA / INTER_LINEAR). Tray points are taken on the plane z = plane_z (metres, tray frame),
    by default the substrate surface in which the fingers land.
    """

    camera: CameraModel
    u0: float
    v0: float
    side_px: float
    size: int
    plane_z: float

    @property
    def scale(self) -> float:
        """Crop pixels per full-image pixel."""
        return self.size / self.side_px

    def crop_to_image(self, ab: np.ndarray) -> np.ndarray:
        ab = np.asarray(ab, dtype=float)
        return np.stack(
            [
                self.u0 + (ab[..., 0] + 0.5) / self.scale - 0.5,
                self.v0 + (ab[..., 1] + 0.5) / self.scale - 0.5,
            ],
            axis=-1,
        )

    def image_to_crop(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, dtype=float)
        return np.stack(
            [
                (uv[..., 0] - self.u0 + 0.5) * self.scale - 0.5,
                (uv[..., 1] - self.v0 + 0.5) * self.scale - 0.5,
            ],
            axis=-1,
        )

    def to_tray(self, ab: np.ndarray) -> np.ndarray:
        """Crop pixels (..., 2) -> tray-frame points (..., 2) (x, y) in metres on plane_z."""
        return self.camera.backproject(self.crop_to_image(ab), self.plane_z)[..., :2]

    def to_crop(self, xy: np.ndarray) -> np.ndarray:
        """Tray-frame points (..., 2) in metres on plane_z -> crop pixels (..., 2)."""
        xy = np.asarray(xy, dtype=float)
        p = np.concatenate([xy, np.full(xy.shape[:-1] + (1,), self.plane_z)], axis=-1)
        return self.image_to_crop(self.camera.project(p))

    def metres_per_pixel(self, ab: np.ndarray | None = None) -> float:
        """Local scale of the crop at crop pixel ab (default the crop centre), metres per pixel."""
        if ab is None:
            ab = np.array([(self.size - 1) / 2.0] * 2)
        ab = np.asarray(ab, dtype=float)
        p0 = self.to_tray(ab)
        p1 = self.to_tray(ab + np.array([1.0, 0.0]))
        p2 = self.to_tray(ab + np.array([0.0, 1.0]))
        return 0.5 * (np.linalg.norm(p1 - p0) + np.linalg.norm(p2 - p0))

    def grasp_to_tray(self, u: float, v: float, phi: float, w: float) -> tuple[float, ...]:
        """Image grasp (u, v px, phi rad, w px) -> tray grasp (x, y m, phi rad, w m), paper Eq. 4.

        The two finger points u +- w/2 along phi are mapped separately, so the angle and the
        width follow the exact (possibly non-similar) transform."""
        d = image_direction(phi) * (w / 2.0)
        c = np.array([u, v], dtype=float)
        ends = self.to_tray(np.stack([c - d, c + d]))
        centre = self.to_tray(c)
        dx, dy = ends[1] - ends[0]
        return float(centre[0]), float(centre[1]), math.atan2(dy, dx), float(math.hypot(dx, dy))

    def grasp_to_crop(self, x: float, y: float, phi: float, w: float) -> tuple[float, ...]:
        """Tray grasp (x, y m, phi rad, w m) -> image grasp (u, v px, phi rad, w px)."""
        d = np.array([math.cos(phi), math.sin(phi)]) * (w / 2.0)
        c = np.array([x, y], dtype=float)
        ends = self.to_crop(np.stack([c - d, c + d]))
        centre = self.to_crop(c)
        du, dv = ends[1] - ends[0]
        return (
            float(centre[0]),
            float(centre[1]),
            image_angle(du, dv),
            float(math.hypot(du, dv)),
        )

    def to_dict(self) -> dict:
        return {
            "camera": self.camera.to_dict(),
            "u0": self.u0,
            "v0": self.v0,
            "side_px": self.side_px,
            "size": self.size,
            "plane_z": self.plane_z,
        }

    @staticmethod
    def from_dict(d: dict) -> CropFrame:
        return CropFrame(
            camera=CameraModel.from_dict(d["camera"]),
            u0=float(d["u0"]),
            v0=float(d["v0"]),
            side_px=float(d["side_px"]),
            size=int(d["size"]),
            plane_z=float(d["plane_z"]),
        )
