"""Round trips of the image <-> tray conventions in planning.frames."""

import math

import numpy as np
import pytest

from planning.frames import CameraModel, CropFrame, image_angle, image_direction


@pytest.fixture(scope="module")
def camera():
    return CameraModel.looking_down(3072, 2048, math.radians(41.0), 0.50)


def test_tray_axes_appear_right_and_up(camera):
    c = camera.project(np.array([0.0, 0.0, 0.0]))
    right = camera.project(np.array([0.01, 0.0, 0.0]))
    up = camera.project(np.array([0.0, 0.01, 0.0]))
    assert right[0] > c[0] and abs(right[1] - c[1]) < 1e-9
    assert up[1] < c[1] and abs(up[0] - c[0]) < 1e-9


def test_project_backproject_round_trip(camera):
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-0.27, 0.27, 200), rng.uniform(-0.14, 0.14, 200),
                         rng.uniform(-0.01, 0.07, 200)])
    for z in (-0.01, 0.0, 0.07):
        q = p.copy()
        q[:, 2] = z
        back = camera.backproject(camera.project(q), z)
        assert np.max(np.abs(back - q)) < 1e-9


def test_image_angle_inverse():
    for phi in np.linspace(-math.pi + 1e-3, math.pi, 37):
        du, dv = image_direction(phi)
        assert abs(image_angle(du, dv) - phi) < 1e-12


def test_crop_round_trip_point_and_grasp(camera):
    centre = camera.project(np.array([0.1, -0.05, -0.004]))
    side = 300.0
    crop = CropFrame(camera, u0=centre[0] - side / 2, v0=centre[1] - side / 2, side_px=side,
                     size=350, plane_z=-0.004)
    xy = np.array([[0.1, -0.05], [0.11, -0.04], [0.095, -0.06]])
    back = crop.to_tray(crop.to_crop(xy))
    assert np.max(np.abs(back - xy)) < 0.5e-3 * 1e-3  # far below the 0.5 mm requirement
    for phi in np.radians([0.0, 30.0, 89.0, 135.0, -170.0]):
        g = crop.grasp_to_crop(0.1, -0.05, phi, 0.012)
        x, y, phi2, w = crop.grasp_to_tray(*g)
        assert math.hypot(x - 0.1, y + 0.05) < 0.5e-3
        assert abs(math.remainder(phi2 - phi, 2 * math.pi)) < math.radians(0.5)
        assert abs(w - 0.012) < 1e-6
    # with the down-looking camera an image angle equals the tray angle
    assert abs(crop.grasp_to_crop(0.1, -0.05, 0.7, 0.01)[2] - 0.7) < 1e-9


def test_crop_scale_matches_camera(camera):
    crop = CropFrame(camera, 1000.0, 800.0, 175.0, 350, 0.0)
    expected = 1.0 / (camera.pixels_per_metre(0.0) * crop.scale)
    assert abs(crop.metres_per_pixel() - expected) / expected < 1e-3


def test_dict_round_trip(camera):
    crop = CropFrame(camera, 10.0, 20.0, 175.0, 350, -0.004)
    again = CropFrame.from_dict(crop.to_dict())
    assert np.allclose(again.to_crop(np.array([0.01, 0.02])), crop.to_crop(np.array([0.01, 0.02])))


def test_sees_follows_the_perspective_of_a_point_s_height():
    """A point over the edge of the image on the rim is in it there and out of it 6 cm higher,
    where the camera's cone is narrower; a camera higher up sees it at both heights."""
    for height_m in (0.50, 0.80):
        cam = CameraModel.looking_down(640, 480, math.radians(40.0), 0.50)
        half_x = 0.5 * 0.50 * cam.width / cam.fx  # the half width seen on the rim (m)
        pts = np.array([[0.0, 0.0, 0.05], [0.98 * half_x, 0.0, 0.0], [0.98 * half_x, 0.0, 0.06],
                        [-0.98 * half_x, 0.0, 0.06], [0.0, 2 * half_x, 0.0]])
        cam = CameraModel.looking_down(640, 480, math.radians(40.0), height_m)
        expected = ([True, True, False, False, False] if height_m == 0.50
                    else [True, True, True, True, False])
        assert cam.sees(pts).tolist() == expected
    assert cam.sees(pts).shape == (5,) and cam.sees(pts[0]).shape == ()
