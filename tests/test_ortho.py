"""The top view (planning.ortho): surfaces drawn over the tray point they stand above."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from planning.frames import CameraModel, CropFrame
from planning.ortho import (
    cut_top,
    fill_nearest,
    frames_bounds,
    lift,
    occlusion_fringe,
    top_view,
)

GROUND, LEAF = (120, 80, 40), (40, 200, 40)
H = 0.5  # camera height above the ground (m)


def scene(patch, h):
    """A camera 0.5 m over the ground with a horizontal square patch (x0, y0, x1, y1) at
    height h: its colour and depth images, exact per pixel."""
    cam = CameraModel.looking_down(400, 300, math.radians(40.0), H)
    uv = np.stack(np.meshgrid(np.arange(cam.width), np.arange(cam.height)), axis=-1)
    at_h = cam.backproject(uv.astype(float), h)
    x0, y0, x1, y1 = patch
    on = ((at_h[..., 0] >= x0) & (at_h[..., 0] <= x1) & (at_h[..., 1] >= y0)
          & (at_h[..., 1] <= y1))
    rgb = np.where(on[..., None], np.array(LEAF, np.uint8), np.array(GROUND, np.uint8))
    depth = np.where(on, H - h, H).astype(np.float32)  # along the optical axis (down)
    return cam, rgb.astype(np.uint8), depth


def test_lift_returns_the_points_the_depth_image_holds():
    cam, _, depth = scene((0.05, 0.02, 0.07, 0.04), 0.05)
    x, y, z = lift(depth, cam)
    u, v = 50, 200
    expect = cam.backproject(np.array([[u, v]], float), H - depth[v, u])[0]
    assert (x[v, u], y[v, u], z[v, u]) == pytest.approx(tuple(expect), abs=1e-6)
    with pytest.raises(ValueError, match="camera's is 400 x 300"):
        lift(depth[:10], cam)


def test_a_raised_leaf_is_drawn_over_where_it_stands_not_where_the_camera_sees_it():
    """A leaf 5 cm up, 0.1 m off the camera axis: the camera draws it ~1.1 cm farther out;
    the top view draws it over its own footprint, and the ground where the camera drew it."""
    patch, h = (0.09, -0.01, 0.11, 0.01), 0.05
    cam, rgb, depth = scene(patch, h)
    centre = np.array([[0.1, 0.0, 0.0]])
    u, v = cam.project(centre)[0]
    side = 120.0
    frame = CropFrame(cam, float(round(u - side / 2)), float(round(v - side / 2)), side, 120,
                      0.0)
    view = top_view(rgb, depth, cam, frames_bounds([frame], 0.005),
                    0.9 * cam.pixels_per_metre(0.0))
    crop = cut_top(view, frame)

    def colour_at(x, y, image):
        a, b = np.rint(frame.to_crop(np.array([x, y]))).astype(int)
        return tuple(int(c) for c in image[b, a])

    assert colour_at(0.1, 0.0, crop) == LEAF  # over its own footprint
    assert colour_at(0.1, 0.0075, crop) == LEAF
    # Where the camera draws the leaf's outer edge (x 0.11 at 5 cm: ~0.122 on the ground).
    seen_x = 0.11 * H / (H - h)
    assert colour_at(seen_x - 0.0015, 0.0, crop) == GROUND
    assert colour_at(0.112, 0.0, crop) == GROUND  # hidden ground next to the leaf: not leaf
    camera_crop = rgb[int(frame.v0):int(frame.v0 + side), int(frame.u0):int(frame.u0 + side)]
    assert colour_at(seen_x - 0.0015, 0.0, camera_crop) == LEAF
    # Heights: the patch's bins hold 5 cm, the ground's 0.
    j, i = np.rint(view.grid(np.array([0.1, 0.0]))[::-1]).astype(int)
    assert view.height[j, i] == pytest.approx(h, abs=1e-4)


def test_the_blended_edge_of_a_raised_leaf_draws_no_ghost_on_the_ground():
    """The colour image blends a leaf's edge into the ground beyond it while the depth image
    gives the ground there: those pixels (the far side of the occluding edge) are left out, so
    neither they nor the hidden ground filled from them are drawn leaf-coloured on the ground
    where the camera saw the edge."""
    patch, h = (0.09, -0.01, 0.11, 0.01), 0.05
    cam, rgb, depth = scene(patch, h)
    on = np.all(rgb == LEAF, axis=-1)
    bled = cv2.dilate(on.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~on
    rgb[bled] = (np.array(LEAF) + np.array(GROUND)) // 2  # the edge pixels' blend
    assert occlusion_fringe(depth)[bled].all() and not occlusion_fringe(depth)[on].any()
    bounds = (0.08, -0.02, 0.14, 0.02)
    view = top_view(rgb, depth, cam, bounds, 0.9 * cam.pixels_per_metre(0.0))
    xs = (np.arange(view.image.shape[1]) + 0.5) / view.ppm + view.x0
    greenish = view.image[..., 1].astype(int) > view.image[..., 0].astype(int) + 20
    off_leaf = xs[None, :] > patch[2] + 0.001  # the ground beyond the leaf's outer edge
    assert greenish[:, (xs > 0.095) & (xs < 0.105)].all(axis=1).any()  # the leaf is drawn
    assert not (greenish & off_leaf).any()


def test_unseen_bins_take_the_nearest_source_colour():
    image = np.zeros((5, 5, 3), np.uint8)
    image[0, 0] = (10, 20, 30)
    image[4, 4] = (200, 100, 50)
    image[2, 2] = (1, 2, 3)  # seen, but not a source (a leaf): kept, never copied
    source = np.zeros((5, 5), bool)
    source[0, 0] = source[4, 4] = True
    holes = ~source
    holes[2, 2] = False
    out = fill_nearest(image, holes, source)
    assert tuple(out[1, 1]) == (10, 20, 30) and tuple(out[3, 4]) == (200, 100, 50)
    assert tuple(out[0, 0]) == (10, 20, 30) and tuple(out[2, 2]) == (1, 2, 3)
    assert tuple(out[2, 3]) in ((10, 20, 30), (200, 100, 50))


def test_top_view_refuses_mismatched_images_and_empty_bounds():
    cam, rgb, depth = scene((0.0, 0.0, 0.01, 0.01), 0.02)
    with pytest.raises(ValueError, match="differ"):
        top_view(rgb[:-1], depth, cam, (0, 0, 0.1, 0.1), 1000.0)
    with pytest.raises(ValueError, match="x_max > x_min"):
        top_view(rgb, depth, cam, (0.1, 0, 0.1, 0.1), 1000.0)
