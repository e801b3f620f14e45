"""The grasps a label's region holds, as the `region` protocol of evaluate counts them: each is
one the ground-truth FCL verifier accepts, and the region reaches the collision-free placements
a few millimetres from the oracle's point."""

from __future__ import annotations

import numpy as np
import pytest

from planning.verifier import GraspVerifier
from sim.labels import dense_labels
from sim.world import WorldConfig, grow_tray
from tests.test_labels import crop_of


@pytest.fixture(scope="module")
def world():
    return grow_tray(WorldConfig(label_region_radius=0.004), 11)


def test_every_sampled_region_grasp_passes_the_truth_verifier(world):
    verifier = GraspVerifier(world.world_model())
    rng = np.random.default_rng(0)
    cells = [c for c in world.cells if c.seedling is not None][:16]
    checked = 0
    for c in cells:
        crop = crop_of(world, c.row, c.col)
        lab = dense_labels(world, c.row, c.col, crop)
        if not lab["region_clear"]:
            assert lab["region"].any()  # the disc of a last resort, not counted by `region`
            continue
        bb, aa = np.nonzero(lab["region"])
        for k in rng.choice(len(aa), size=min(6, len(aa)), replace=False):
            a, b = float(aa[k]), float(bb[k])
            grasp = crop.grasp_to_tray(a, b, float(lab["angle"][bb[k], aa[k]]),
                                       float(lab["width"][bb[k], aa[k]]))
            verdict = verifier.verify(grasp, (c.row, c.col))
            assert verdict.ok, (c.row, c.col, a, b, verdict.reasons)
            checked += 1
    assert checked >= 60


def test_a_wider_radius_holds_more_clear_placements(world):
    narrow = grow_tray(WorldConfig(), 11)
    wide_total = narrow_total = 0
    for c in [c for c in world.cells if c.seedling is not None][:12]:
        crop = crop_of(world, c.row, c.col)
        wide = dense_labels(world, c.row, c.col, crop)
        tight = dense_labels(narrow, c.row, c.col, crop)
        assert np.array_equal(wide["grasp"], tight["grasp"])  # the same reference grasp
        if wide["region_clear"]:
            assert not (tight["region"] & ~wide["region"]).any()
        wide_total += int(wide["region"].sum())
        narrow_total += int(tight["region"].sum())
    assert wide_total > 1.5 * narrow_total
