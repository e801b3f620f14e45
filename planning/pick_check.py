"""A pick checked after it happens: the cell after the lift, and the plug in the gripper.

Two depth views tell whether a pick took its plug (sim.pick_outcome simulates what can go
wrong: a grip that slips, a plug that breaks or drops):

* `cell_after_lift`: the gantry-head camera (sim.camera.HeadCameraConfig) centred over the cell
  once the fingers have risen out of it. The plug's top was the cell's floor; after a good lift
  the floor is the cell's bottom (or, through its open bottom, the table below it), after a slip
  the soil where the pick measured it, after a break a remnant in between.
* `plug_in_gripper`: an upward camera under the fingers (sim.camera.GripperCameraConfig) before
  the place: a held plug shows its flat bottom where the grip put it.

Tray frame T (or any frame the camera model is posed in), metres; depth images (H, W) float32
metres along the optical axis, 0 where a pixel has no return, +inf beyond the camera's range.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planning.depth_model import pixel_points
from planning.frames import CameraModel
from planning.world_model import CellGeometry

CELL_STATES = ("lifted", "plug left", "substrate left", "unknown")
"""What cell_after_lift reads a cell as (CellCheck.state)."""

WALL_INSET = 0.001
"""Only rays that pass this far (m) inside the cell's bottom section are read: they stay inside
the tapered cell at every height, so they meet its floor, not a wall (a wall seen below the
soil would read as a remnant's height)."""

FLOOR_PERCENTILE = 25.0
"""The floor is the height below which this percent of the cell's readings lie: whatever stands
on the floor (a stem, a leaf reaching below the rim) is higher, so up to three quarters of the
readings may be on it; noise moves this percentile 0.67 sigma low (0.3 mm at 0.5 mm)."""

MIN_SEEN = 0.25
"""Below this fraction of the read rays reaching down into the cell (the rest end on leaves
above the rim), a few gaps between leaves would decide the floor: the state is "unknown", and
a hidden cell is never read as lifted."""

SOIL_TOLERANCE = 0.003
"""A floor less than this (m) below the soil the pick measured is the plug still in its cell:
the soil's own bumps (0.4 mm), its measured level's error and noise stay well within it."""

BOTTOM_TOLERANCE = 0.003
"""A floor less than this (m) above an emptied cell's floor is an emptied cell: crumbs of
substrate, no plug; a remnant between this and SOIL_TOLERANCE is a plug that broke."""


class CellCheck(NamedTuple):
    """cell_after_lift's reading: the state (one of CELL_STATES), the floor's height (m, the
    camera's frame; nan when unknown) and the fraction of read rays that reached into the
    cell."""

    state: str
    floor_z: float
    seen: float


def _points(depth: np.ndarray, camera: CameraModel
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pixels (H, W, 2) as (u, v), points (H, W, 3), read (H, W) bool) of a depth image: the
    surface each pixel sees and whether it returned a reading (0 or nan: none); a reading
    beyond the range (+inf) is a point at infinity along its ray (z = -inf or +inf for a camera
    looking down or up)."""
    d = np.asarray(depth, dtype=float)
    if d.shape != (camera.height, camera.width):
        raise ValueError(f"depth image of shape {d.shape} does not match the camera's "
                         f"{camera.height} x {camera.width} pixels")
    vv, uu = np.mgrid[0:camera.height, 0:camera.width].astype(float)
    read = ~np.isnan(d) & (d > 0.0)
    far = np.isinf(d)
    p = pixel_points(camera, uu, vv, np.where(far | ~read, 1.0, d))
    p[far, 2] = np.sign(camera.R_TC[2, 2]) * np.inf
    return np.stack([uu, vv], axis=-1), p, read


def cell_after_lift(depth: np.ndarray, camera: CameraModel, cell: CellGeometry,
                    soil_z: float, empty_z: float | None = None) -> CellCheck:
    """What a head-camera depth image taken over `cell` after the lift shows there: "lifted"
    (the floor within BOTTOM_TOLERANCE of `empty_z` or below it), "plug left" (within
    SOIL_TOLERANCE of `soil_z`, the soil level the pick measured, or above it), "substrate left"
    (in between: a plug that broke), or "unknown" (less than MIN_SEEN of the rays reach into the
    cell). empty_z: the height an emptied cell's floor reads at, its bottom (None: -cell.depth)
    or, where the cell is open below and what shows through it stands higher, that. The rays
    read are those passing WALL_INSET inside the cell's bottom section; the floor is the
    FLOOR_PERCENTILE of the heights they reach below the rim (z = 0), so a leaf over part of
    the view is left out rather than read. Camera and cell in one frame (tray frame), heights
    m."""
    uv, p, read = _points(depth, camera)
    at_bottom = camera.backproject(uv, -cell.depth)
    half = 0.5 * np.asarray(cell.bottom, dtype=float) - WALL_INSET
    inside = np.all(np.abs(at_bottom[..., :2] - np.asarray(cell.centre)[:2]) <= half, axis=-1)
    rays = inside & read
    below = rays & (p[..., 2] < 0.0)
    seen = float(below.sum() / rays.sum()) if rays.any() else 0.0
    if seen < MIN_SEEN:
        return CellCheck("unknown", float("nan"), seen)
    # "lower": a reading itself, so a ray that met nothing in range (-inf) never makes a nan.
    floor = float(np.percentile(p[..., 2][below], FLOOR_PERCENTILE, method="lower"))
    if floor >= soil_z - SOIL_TOLERANCE:
        state = "plug left"
    elif floor <= (-cell.depth if empty_z is None else empty_z) + BOTTOM_TOLERANCE:
        state = "lifted"
    else:
        state = "substrate left"
    return CellCheck(state, floor, seen)


PLUG_WINDOW = 0.002
"""The radius (m) of the disk, on the plane of the held plug's expected bottom around the
gripper camera's optical axis, that plug_in_gripper reads: inside the smallest plug's bottom
(8.8 mm square in 288 cells) with 2.4 mm to spare for centring the plug over the camera."""

PLUG_BOTTOM_TOLERANCE = 0.003
"""A surface within this (m) of the expected bottom is the plug's: a plug sagging or slid in
the blades by less is still held; a plug that broke lost far more than this of its bottom."""

PLUG_SEEN = 0.5
"""The fraction of the window's readings that must lie at the expected bottom."""


def plug_in_gripper(depth: np.ndarray, camera: CameraModel, expected_bottom: float,
                    radius: float = PLUG_WINDOW) -> bool:
    """Whether an upward-looking depth image (sim.camera.gripper_camera_model) of the fingers
    shows a held plug: at least PLUG_SEEN of the readings in the disk of `radius` (m) around the
    optical axis, on the plane z = expected_bottom, lie within PLUG_BOTTOM_TOLERANCE of that
    plane. expected_bottom: the height (m, the camera model's frame) the plug's bottom should
    be at, the bottom of its cell at the grip raised by as much as the fingers have risen since
    (the plug rides rigidly between the blades). No reading in the window is no plug."""
    if not radius > 0.0:
        raise ValueError(f"plug_in_gripper radius {radius}: must be > 0 m")
    uv, p, read = _points(depth, camera)
    on_plane = camera.backproject(uv, expected_bottom)
    axis = camera.backproject(np.array([camera.cx, camera.cy]), expected_bottom)
    window = read & (np.linalg.norm(on_plane[..., :2] - axis[:2], axis=-1) <= radius)
    if not window.any():
        return False
    at_bottom = window & (np.abs(p[..., 2] - expected_bottom) <= PLUG_BOTTOM_TOLERANCE)
    return bool(at_bottom.sum() >= PLUG_SEEN * window.sum())
