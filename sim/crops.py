"""Per-cell crops of the tray image (the paper's Figure 2), each with its CropFrame.

Each crop is a square of the full image centred on the projection of the cell's centre on the
plane z = plane_z (tray frame, by default the cell's substrate surface), whose side is the
larger cell pitch times `margin` (so the neighbours' overhanging leaves appear, as in real
trays), resized to `size` x `size` with cv2.INTER_AREA. The window is cut at whole pixels (the
CropFrame records the exact corner), so the crop follows planning.frames.CropFrame's
pixel-centre convention exactly; where the window leaves the image the border pixels repeat.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from planning.frames import CameraModel, CropFrame
from planning.ortho import VIEWS, cut_top, frames_bounds, top_view
from planning.world_model import WorldModel

TOP_VIEW_PAD = 0.01
"""Margin (m) of the top view around the tray points the crops show."""

TOP_VIEW_DENSITY = 0.9
"""Top-view bins per camera pixel at the substrate: a little coarser than the camera, so that
nearly every bin of the ground gets a point."""


@dataclass(frozen=True)
class Crop:
    """One cell's crop: row, col of the cell; image (size, size[, C]); its CropFrame."""

    row: int
    col: int
    image: np.ndarray
    frame: CropFrame


def cell_centres(tray) -> tuple[np.ndarray, np.ndarray]:
    """(rows*cols, 2) cell centres (tray frame, metres) in row-major order and the (2,) pitch,
    of a planning WorldModel or a sim.trays.TrayStandard."""
    if isinstance(tray, WorldModel):
        return np.array([c.centre for c in tray.cells], dtype=float), np.asarray(tray.pitch)
    centres = [tray.cell_centre(r, c) for r in range(tray.rows) for c in range(tray.cols)]
    return np.array(centres, dtype=float), np.asarray(tray.pitch, dtype=float)


def default_plane_z(tray) -> np.ndarray:
    """(rows*cols,) crop plane heights: each cell's own substrate surface for a WorldModel (where
    the fingers land), the rim (0) for a bare tray standard."""
    if isinstance(tray, WorldModel):
        return np.array([c.substrate_z for c in tray.cells], dtype=float)
    return np.zeros(tray.rows * tray.cols)


def crop_frames(
    camera: CameraModel,
    tray,
    size: int = 350,
    margin: float = 1.5,
    plane_z: float | None = None,
) -> list[tuple[int, int, CropFrame]]:
    """(row, col, CropFrame) of every cell in row-major order (see the module docstring);
    plane_z: one height for every cell (tray frame, m), default default_plane_z(tray)."""
    if size <= 0:
        raise ValueError(f"crop size {size}: must be > 0 px")
    if margin <= 0.0:
        raise ValueError(f"crop margin {margin}: must be > 0 (1.5: half a neighbour each side)")
    centres, pitch = cell_centres(tray)
    z = default_plane_z(tray) if plane_z is None else np.full(len(centres), float(plane_z))
    uv = camera.project(np.concatenate([centres, z[:, None]], axis=1))
    frames = []
    for k in range(len(centres)):
        row, col = divmod(k, tray.cols)
        side_px = float(round(margin * float(pitch.max()) * camera.pixels_per_metre(z[k])))
        # The window [u0 - 0.5, u0 + side - 0.5] (pixel edges) is centred on the projection.
        u0, v0 = np.round(uv[k] - 0.5 * side_px + 0.5)
        frames.append((row, col, CropFrame(camera, float(u0), float(v0), side_px, size, z[k])))
    return frames


def cut(image: np.ndarray, frame: CropFrame, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
    """The crop of `image` (H, W[, C]) described by `frame`, resized to frame.size."""
    u0, v0, side = int(frame.u0), int(frame.v0), int(frame.side_px)
    h, w = image.shape[:2]
    pad = max(0, -u0, -v0, u0 + side - w, v0 + side - h)
    if pad:
        image = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    window = image[v0 + pad : v0 + pad + side, u0 + pad : u0 + pad + side]
    if side == frame.size:
        return np.ascontiguousarray(window)
    return cv2.resize(window, (frame.size, frame.size), interpolation=interpolation)


def cut_crops(
    image: np.ndarray,
    camera: CameraModel,
    tray,
    size: int = 350,
    margin: float = 1.5,
    plane_z: float | None = None,
    interpolation: int = cv2.INTER_AREA,
) -> list[Crop]:
    """Every cell's crop of the tray image `image` (H, W[, C], seen by `camera`), row-major.

    tray: a WorldModel or a sim.trays.TrayStandard (its cell grid and pitch); plane_z: the plane
    (tray frame, m) the CropFrames map to, default each cell's substrate surface
    (default_plane_z). Cut label images with interpolation=cv2.INTER_NEAREST."""
    if image.shape[:2] != (camera.height, camera.width):
        raise ValueError(
            f"image is {image.shape[1]} x {image.shape[0]} px but the camera's is "
            f"{camera.width} x {camera.height}"
        )
    frames = crop_frames(camera, tray, size, margin, plane_z)
    h, w = image.shape[:2]
    pad = max(
        max(0, -int(f.u0), -int(f.v0), int(f.u0 + f.side_px) - w, int(f.v0 + f.side_px) - h)
        for _, _, f in frames
    )
    if pad:  # pad once for all cells rather than per crop
        image = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    crops = []
    for row, col, frame in frames:
        u0, v0, side = int(frame.u0) + pad, int(frame.v0) + pad, int(frame.side_px)
        window = image[v0 : v0 + side, u0 : u0 + side]
        if side == size:
            out = np.ascontiguousarray(window)
        else:
            out = cv2.resize(window, (size, size), interpolation=interpolation)
        crops.append(Crop(row, col, out, frame))
    return crops


def cut_view_crops(view: str, rgb: np.ndarray, depth: np.ndarray | None, camera: CameraModel,
                   tray, size: int = 350, margin: float = 1.5) -> list[Crop]:
    """Every cell's crop as `view` (VIEWS) shows it, row-major, on cut_crops' CropFrames:
    "camera" cuts the image itself (depth unused), "top" the top view of its colour and depth
    (planning.ortho.top_view), whose crop pixel (a, b) shows the column above
    frame.to_tray((a, b))."""
    if view not in VIEWS:
        raise ValueError(f"crop view {view!r}: must be one of {', '.join(VIEWS)}")
    if view == "camera":
        return cut_crops(rgb, camera, tray, size, margin)
    if depth is None:
        raise ValueError("crop view 'top' needs the camera's depth image")
    frames = crop_frames(camera, tray, size, margin)
    ppm = TOP_VIEW_DENSITY * camera.pixels_per_metre(float(np.median(
        [f.plane_z for _, _, f in frames])))
    seen = top_view(rgb, depth, camera, frames_bounds([f for _, _, f in frames], TOP_VIEW_PAD),
                    ppm)
    return [Crop(row, col, cut_top(seen, frame), frame) for row, col, frame in frames]
