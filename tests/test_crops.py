"""Per-cell crops of a rendered 32-cell tray: geometry, round trips, and what the pixels show."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sim.crops import crop_frames, cut_crops
from sim.renderer import TrayRenderer
from sim.scene import PART_LABEL_OFFSET
from sim.trays import tray_standard
from sim.world import WorldConfig, grow_tray


@pytest.fixture(scope="module")
def tray():
    world = grow_tray(WorldConfig(tray_type=32), seed=5)
    renderer = TrayRenderer(world)
    images = renderer.render(depth=False)
    model = world.world_model()
    crops = cut_crops(images.rgb, renderer.camera, model)
    labels = cut_crops(images.label, renderer.camera, model, interpolation=cv2.INTER_NEAREST)
    return world, model, renderer.camera, images, crops, labels


def test_one_square_crop_per_cell_centred_on_the_cell(tray):
    _, model, camera, _, crops, _ = tray
    assert [(c.row, c.col) for c in crops] == [(r, c) for r in range(4) for c in range(8)]
    for crop in crops:
        assert crop.image.shape == (350, 350, 3) and crop.image.dtype == np.uint8
        frame = crop.frame
        cell = model.cell(crop.row, crop.col)
        assert frame.plane_z == pytest.approx(cell.substrate_z)
        # The cell centre lands at the crop centre (to half a full-image pixel after rounding).
        ab = frame.to_crop(np.asarray(cell.centre))
        assert np.all(np.abs(ab - 174.5) <= 0.5 * frame.scale + 1e-9)
        # The side is 1.5 pitches: one whole cell plus half a neighbour on each side.
        side_m = frame.side_px / camera.pixels_per_metre(cell.substrate_z)
        assert side_m == pytest.approx(1.5 * max(model.pitch), abs=2e-4)


def test_round_trips_tray_point_and_angle(tray):
    _, model, _, _, crops, _ = tray
    rng = np.random.default_rng(0)
    for crop in crops:
        cell = model.cell(crop.row, crop.col)
        xy = cell.centre + rng.uniform(-0.04, 0.04, size=(50, 2))
        back = crop.frame.to_tray(crop.frame.to_crop(xy))
        assert np.abs(back - xy).max() < 0.5e-3
        for phi in rng.uniform(-math.pi, math.pi, size=5):
            g = crop.frame.grasp_to_crop(*xy[0], phi, 0.012)
            x, y, phi2, w = crop.frame.grasp_to_tray(*g)
            assert math.hypot(x - xy[0, 0], y - xy[0, 1]) < 0.5e-3 and abs(w - 0.012) < 0.5e-3
            d = math.remainder(phi2 - phi, 2 * math.pi)
            assert abs(math.degrees(d)) < 0.5
            # The default camera keeps tray angles: image angle = tray angle.
            assert abs(math.degrees(math.remainder(g[2] - phi, 2 * math.pi))) < 0.5


def test_crop_pixel_of_a_projected_mesh_point_shows_that_part(tray):
    _, model, camera, images, crops, labels = tray
    label_of = {p.name: PART_LABEL_OFFSET + k for k, p in enumerate(model.parts)}
    checked = 0
    for crop, label_crop in zip(crops, labels, strict=True):
        cell = model.cell(crop.row, crop.col)
        if cell.empty:
            continue
        for part in model.parts:
            if part.cell != (crop.row, crop.col) or part.kind != "leaf":
                continue
            uv = np.round(camera.project(part.vertices)).astype(int)
            want = label_of[part.name]
            for p, (u, v) in zip(part.vertices, uv, strict=True):
                window = images.label[v - 3 : v + 4, u - 3 : u + 4]
                if window.shape != (7, 7) or not np.all(window == want):
                    continue  # hidden under another leaf or at an edge: not a clean sample
                a, b = np.round(crop.frame.image_to_crop(camera.project(p))).astype(int)
                if not (0 <= a < 350 and 0 <= b < 350):
                    continue  # a leaf tip overhanging beyond the crop
                assert label_crop.image[b, a] == want
                r, g, bl = crop.image[b, a].astype(int)
                assert g > r and g > bl  # a leaf is green in the colour crop too
                checked += 1
                break
    assert checked >= 20


def test_crops_of_a_bare_tray_standard_use_the_rim_plane(tray):
    _, _, camera, _, _, _ = tray
    frames = crop_frames(camera, tray_standard(128))
    assert len(frames) == 128 and all(f.plane_z == 0.0 for _, _, f in frames)
    _, _, f = frames[0]
    centre = tray_standard(128).cell_centre(0, 0)
    assert f.to_tray(np.array([174.5, 174.5])) == pytest.approx(centre, abs=0.2e-3)


def test_bad_crop_input(tray):
    _, model, camera, images, _, _ = tray
    with pytest.raises(ValueError, match="camera"):
        cut_crops(images.rgb[:100], camera, model)
    with pytest.raises(ValueError, match="margin"):
        cut_crops(images.rgb, camera, model, margin=0.0)
