"""Grasp representations: angle wrapping, angle distance, conversions through crops and cameras."""

import math

import numpy as np
import pytest

from planning.frames import CameraModel, CropFrame
from planning.grasp import ImageGrasp, TrayGrasp, angle_distance, wrap_grasp_angle


def test_wrap_grasp_angle_range_and_symmetry():
    for phi in np.linspace(-10.0, 10.0, 401):
        a = wrap_grasp_angle(float(phi))
        assert 0.0 <= a < math.pi
        assert math.isclose(math.sin(2 * a), math.sin(2 * phi), abs_tol=1e-9)
        assert math.isclose(math.cos(2 * a), math.cos(2 * phi), abs_tol=1e-9)
    assert wrap_grasp_angle(math.pi) == 0.0
    assert wrap_grasp_angle(-1e-18) < math.pi


@pytest.mark.parametrize(
    "a,b,expected",
    [(179, 1, 2), (1, 179, 2), (0, 90, 90), (10, 190, 0), (-45, 45, 90), (30, -150, 0),
     (29, 0, 29), (350, 20, 30), (100, -100, 20)],
)
def test_angle_distance_degrees(a, b, expected):
    d = angle_distance(math.radians(a), math.radians(b))
    assert math.degrees(d) == pytest.approx(expected, abs=1e-9)
    assert 0.0 <= d <= math.pi / 2


def _crop():
    cam = CameraModel.looking_down(3072, 2048, math.radians(35.0), 0.5)
    p = cam.project(np.array([0.05, -0.03, -0.01]))
    return CropFrame(cam, u0=p[0] - 100.0, v0=p[1] - 100.0, side_px=200.0, size=350,
                     plane_z=-0.01)


def test_crop_round_trip():
    crop = _crop()
    g = TrayGrasp(0.052, -0.028, math.radians(37.0), 0.012)
    ig = g.to_image(crop)
    assert 0 <= ig.u < 350 and 0 <= ig.v < 350
    # Default camera: the image angle equals the tray angle.
    assert angle_distance(ig.phi, g.phi) < math.radians(0.01)
    back = ig.to_tray(crop)
    assert math.hypot(back.x - g.x, back.y - g.y) < 1e-6
    assert angle_distance(back.phi, g.phi) < 1e-6
    assert back.w == pytest.approx(g.w, rel=1e-6)
    # Opening in pixels follows the crop scale.
    assert ig.w == pytest.approx(g.w / crop.metres_per_pixel(), rel=1e-3)


def test_camera_round_trip_tilted():
    cam = CameraModel.looking_down(1200, 800, math.radians(40.0), 0.45)
    c, s = math.cos(0.2), math.sin(0.2)
    tilt = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    cam = CameraModel(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy,
                      cam.R_TC @ tilt, cam.p_TC + np.array([0.01, 0.05, 0.0]))
    g = TrayGrasp(-0.04, 0.02, 2.5, 0.02)
    back = g.to_image_through_camera(cam, -0.005).to_tray_through_camera(cam, -0.005)
    assert math.hypot(back.x - g.x, back.y - g.y) < 1e-9
    assert angle_distance(back.phi, g.phi) < 1e-9
    # Under perspective the image centre is not the midpoint of the projected finger points, so
    # the width comes back to within a few tenths of a micrometre only.
    assert back.w == pytest.approx(g.w, abs=1e-6)


def test_finger_points_and_wrapped():
    g = TrayGrasp(0.0, 0.0, math.pi / 2 + math.pi, 0.02)
    pts = g.finger_points
    assert np.allclose(np.abs(pts[:, 1]), 0.01) and np.allclose(pts[:, 0], 0.0, atol=1e-12)
    assert g.wrapped().phi == pytest.approx(math.pi / 2)
    ig = ImageGrasp(10.0, 10.0, 0.0, 4.0)
    assert np.allclose(ig.finger_points, [[8.0, 10.0], [12.0, 10.0]])
