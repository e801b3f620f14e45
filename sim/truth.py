"""Predicted grasps of a dataset folder's cells checked against the ground truth of its trays.

A dataset folder (sim.dataset) records each tray's seed and world config, so its trays can be
grown again (`grow_tray` is a pure function of both) and a grasp predicted for one of its crops
tested the way the oracle tests its own: `sim.labels.grasp_clear`, the exact blade-footprint
test against every leaf and stem triangle of the cell and its neighbours (with
`pick.leaf_clearance`) and the tapered cell's walls at the finger tips (`pick.wall_margin`).
The rectangle metric (planning.rectangle) accepts a grasp that overlaps a labelled one enough;
this says whether the fingers, where that grasp puts them, would touch the seedling.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sim.labels import grasp_clear
from sim.world import TrayWorld, grow_tray
from sim.world_config import world_config_from_dict

STEM_TOLERANCE_MM = 1e-3
"""How far (mm) a regrown stem base may lie from the one a label recorded: farther, the folder
was grown by another world model and its trays cannot be checked."""


class DatasetTruth:
    """The trays of a dataset folder grown again from their recorded seeds (each tray once)."""

    def __init__(self, data_dir: str | Path) -> None:
        self.dir = Path(data_dir)
        try:
            have = json.loads((self.dir / "dataset.json").read_text())
            self.config = world_config_from_dict(have["world"])
        except (OSError, ValueError, KeyError) as e:
            raise ValueError(f"{self.dir}: no world config to grow its trays again ({e})"
                             ) from None
        self.worlds: dict[int, TrayWorld] = {}

    def world(self, tray: int) -> TrayWorld:
        if tray not in self.worlds:
            path = self.dir / "trays" / f"t{tray:04d}.json"
            try:
                seed = int(json.loads(path.read_text())["seed"])
            except (OSError, ValueError, KeyError) as e:
                raise ValueError(f"{path}: no tray seed to grow it again ({e})") from None
            self.worlds[tray] = grow_tray(self.config, seed)
        return self.worlds[tray]

    def clear(self, tray: int, row: int, col: int, grasp: Sequence[float],
              stem_xy_mm: Sequence[float]) -> bool:
        """Whether the tray-frame grasp (x, y, phi, w; m, rad) is collision-free in cell (row,
        col) of tray `tray`, whose label recorded its stem base at stem_xy_mm (tray frame, mm);
        ValueError when the regrown seedling is not that one."""
        world = self.world(tray)
        seedling = world.seedling(row, col)
        stem = None if seedling is None else 1e3 * seedling.stem_base[:2]
        if stem is None or np.hypot(*(stem - np.asarray(stem_xy_mm, float))) > STEM_TOLERANCE_MM:
            raise ValueError(f"{self.dir}: tray {tray} grows differently with this code (cell "
                             f"{row},{col}: its label's stem base is not the regrown one); "
                             "render a new dataset to check grasps on the ground truth")
        return grasp_clear(world, row, col, tuple(float(g) for g in grasp))

    def crop_grasp_clear(self, sample, label: dict, grasp: Sequence[float]) -> bool:
        """`clear` of a grasp (u, v, phi, w) in the crop px of a manifest sample (.tray, .row,
        .col) and its load_label dict (crop_frame, stem_xy_mm)."""
        tray_grasp = label["crop_frame"].grasp_to_tray(*(float(g) for g in grasp))
        return self.clear(sample.tray, sample.row, sample.col, tray_grasp, label["stem_xy_mm"])


def best_grasps_clear(data_dir, samples, labels: Sequence[dict],
                      grasps: Sequence[Sequence[float] | None]) -> list[bool | None]:
    """For each cell of a dataset folder (its manifest samples, with .tray/.row/.col/.empty,
    their load_label dicts, and a grasp (u, v, phi, w) in crop px or None for each): whether
    the grasp is collision-free on the ground truth (DatasetTruth.clear, through the label's
    crop_frame), None for an empty cell or a cell without a grasp."""
    truth = DatasetTruth(data_dir)
    out: list[bool | None] = []
    for sample, label, grasp in zip(samples, labels, grasps, strict=True):
        if sample.empty or grasp is None or not all(map(math.isfinite, grasp)):
            out.append(None)
            continue
        out.append(truth.crop_grasp_clear(sample, label, grasp))
    return out
