"""The grasps a label's region holds, as the `region` protocol of evaluate counts them: each is
one the ground-truth FCL verifier accepts, and the region reaches the collision-free placements
a few millimetres from the oracle's point."""

from __future__ import annotations

import numpy as np
import pytest

from planning.verifier import GraspVerifier
from sim.labels import QUALITY_RADIUS, dense_labels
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


def _quality_cells(world, n=24):
    for c in [c for c in world.cells if c.seedling is not None][:n]:
        crop = crop_of(world, c.row, c.col)
        yield c, crop, dense_labels(world, c.row, c.col, crop)


def test_quality_map_peaks_where_the_oracle_grasps(world):
    """The graded target's peak is the oracle's point (found by another search: the branch and
    bound of planning.placement), also where the oracle moved the grasp off the stem base, and
    it is zero beyond QUALITY_RADIUS."""
    near = shifted = unshifted_peaks = 0
    counted = 0
    for c, crop, lab in _quality_cells(world):
        q = lab["quality"].astype(float)
        assert lab["quality"].dtype == np.float16 and 0.0 <= q.min() and q.max() <= 1.0
        if not lab["region_clear"]:
            continue
        counted += 1
        stem = c.seedling.stem_base[:2]
        bb, aa = np.nonzero(q > 0)
        xy = crop.to_tray(np.stack([aa, bb], axis=-1).astype(float))
        assert np.hypot(*(xy - stem).T).max() <= QUALITY_RADIUS + 2 * crop.metres_per_pixel()
        b, a = np.unravel_index(int(np.argmax(q)), q.shape)
        peak = crop.to_tray(np.array([a, b], float))
        x, y = crop.grasp_to_tray(*lab["grasp"])[:2]
        near += np.hypot(peak[0] - x, peak[1] - y) <= 1e-3
        if np.hypot(x - stem[0], y - stem[1]) > 1e-3:
            shifted += 1
        else:
            unshifted_peaks += q.max() >= 0.9
    assert counted >= 20 and shifted >= 3
    assert near >= 0.9 * counted
    assert unshifted_peaks == counted - shifted


def test_sampled_quality_grasps_pass_the_truth_verifier(world):
    """Where the graded target is positive, the oracle grasp moved there is collision-free (the
    map is tested on a 2-pixel grid, so a few edge pixels of it may not be)."""
    verifier = GraspVerifier(world.world_model())
    rng = np.random.default_rng(1)
    ok = total = 0
    for c, crop, lab in _quality_cells(world, 12):
        if not lab["region_clear"]:
            continue
        _, _, phi, w = crop.grasp_to_tray(*lab["grasp"])
        bb, aa = np.nonzero(lab["quality"] > 0)
        for k in rng.choice(len(aa), size=min(6, len(aa)), replace=False):
            x, y = crop.to_tray(np.array([aa[k], bb[k]], float))
            ok += verifier.verify((x, y, phi, w), (c.row, c.col)).ok
            total += 1
    assert total >= 50 and ok >= 0.95 * total
