"""sim.truth: predicted grasps of a dataset folder's crops checked on its trays grown again."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from planning.frames import CameraModel
from sim.crops import crop_frames
from sim.labels import dense_labels, grasp_clear, oracle_grasp
from sim.truth import DatasetTruth, best_grasps_clear
from sim.world import WorldConfig, grow_tray

SEED = 4242


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A dataset folder's records (dataset.json with the world, one tray record with its seed)
    and, for the cells of its first two rows, their labels and manifest-like samples."""
    out = tmp_path_factory.mktemp("truth")
    config = WorldConfig(tray_type=72)
    (out / "trays").mkdir()
    (out / "dataset.json").write_text(json.dumps({"world": config.to_dict()}))
    (out / "trays" / "t0003.json").write_text(json.dumps({"seed": SEED}))
    world = grow_tray(config, SEED)
    camera = CameraModel.looking_down(3072, 2048, math.radians(40.0), 0.5)
    samples, labels = [], []
    for row, col, frame in crop_frames(camera, world.tray)[: 2 * world.tray.cols]:
        lab = dense_labels(world, row, col, frame, "top")
        lab["crop_frame"] = frame
        labels.append(lab)
        samples.append(SimpleNamespace(tray=3, row=row, col=col,
                                       empty=world.seedling(row, col) is None))
    return out, world, samples, labels


def test_the_oracle_grasps_pass_and_grasps_on_the_stem_fail(folder):
    out, world, samples, labels = folder
    # The label's own grasp, read back from crop px: as clear as the oracle finds it.
    refs = [None if s.empty else tuple(lab["grasp"]) for s, lab in
            zip(samples, labels, strict=True)]
    got = best_grasps_clear(out, samples, labels, refs)
    want = [None if s.empty else grasp_clear(world, s.row, s.col,
                                             oracle_grasp(world, s.row, s.col))
            for s in samples]
    assert got == want
    assert sum(bool(g) for g in got) >= 0.8 * sum(g is not None for g in got)
    # Fingers closing along the cotyledons, centred on the stem at an opening of 1 mm: the
    # blades cut through both cotyledons (and the stem between them) of every seedling.
    through = []
    for s, lab in zip(samples, labels, strict=True):
        if s.empty:
            through.append(None)
            continue
        seedling = world.seedling(s.row, s.col)
        x, y = seedling.stem_base[:2]
        g = lab["crop_frame"].grasp_to_crop(float(x), float(y), float(seedling.leaf_axis), 0.001)
        through.append(tuple(g))
    assert not any(best_grasps_clear(out, samples, labels, through))
    assert best_grasps_clear(out, samples, labels, [None] * len(samples)) == [None] * len(samples)


def test_a_folder_that_grows_other_seedlings_is_refused(folder, tmp_path):
    out, world, samples, labels = folder
    truth = DatasetTruth(out)
    s = next(s for s in samples if not s.empty)
    lab = labels[samples.index(s)]
    grasp = oracle_grasp(world, s.row, s.col)
    assert truth.clear(s.tray, s.row, s.col, grasp, lab["stem_xy_mm"]) == grasp_clear(
        world, s.row, s.col, grasp)
    with pytest.raises(ValueError, match="grows differently"):
        truth.clear(s.tray, s.row, s.col, grasp, np.asarray(lab["stem_xy_mm"]) + 0.5)
    with pytest.raises(ValueError, match="no tray seed"):
        truth.clear(7, s.row, s.col, grasp, lab["stem_xy_mm"])
    with pytest.raises(ValueError, match="no world config"):
        DatasetTruth(tmp_path)
