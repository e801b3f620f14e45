"""benchmarks/bench_seen.py: the oracle's search on obstacles read from a crop's pixels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.frames import CameraModel
from planning.placement import ranked
from sim.crops import crop_frames
from sim.labels import cell_search, oracle_grasp
from sim.world import WorldConfig, grow_tray


@pytest.fixture
def bench(benchmark_module):
    return benchmark_module("bench_seen")


@pytest.fixture(scope="module")
def tray():
    world = grow_tray(WorldConfig(tray_type=32), 3)
    camera = CameraModel.looking_down(3072, 2048, math.radians(40.86), 0.5)
    frames = {(r, c): f for r, c, f in crop_frames(camera, world.tray)}
    return world, frames


def test_a_block_of_the_mask_becomes_its_square_on_the_tray(bench, tray):
    _, frames = tray
    frame = frames[(0, 0)]
    mask = np.zeros((frame.size, frame.size), bool)
    mask[20, 11] = True  # one pixel of the 2 x 2 block at columns 10-11, rows 20-21
    tris = bench.mask_triangles(mask, frame, step=2)
    assert tris.shape == (2, 3, 2)
    corners = frame.to_crop(tris.reshape(-1, 2))
    assert corners.min(axis=0) == pytest.approx([9.5, 19.5], abs=1e-6)
    assert corners.max(axis=0) == pytest.approx([11.5, 21.5], abs=1e-6)
    d1, d2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]).sum()
    assert area == pytest.approx(4 * frame.metres_per_pixel() ** 2, rel=1e-3)


def test_the_search_on_the_drawn_plant_finds_the_oracles_grasp(bench, tray):
    """The plant's footprint drawn into the crop and read back as obstacles gives the oracle's
    grasp (within a millimetre) for every cell (drawn transposed, 3 of 30 cells miss it)."""
    world, frames = tray
    near, cells = 0, 0
    for (row, col), frame in frames.items():
        if world.seedling(row, col) is None:
            continue
        cells += 1
        truth = oracle_grasp(world, row, col)
        plant = bench.plant_footprint(world, row, col, frame)
        got = ranked(cell_search(world, row, col, bench.mask_triangles(plant, frame)), 1)[0]
        near += math.dist(got.grasp[:2], truth[:2]) < 1e-3
    assert cells > 25 and near == cells


def test_green_mask_reads_chromaticity(bench):
    rgb = np.array([[[60, 130, 40], [76, 56, 38], [18, 18, 20]]], np.uint8)  # leaf, peat, tray
    assert bench.green_mask(rgb, 0.40).tolist() == [[True, False, False]]
