"""How much of each label the crop's own pixels determine: the oracle on what the crop shows.

    .venv/bin/python benchmarks/bench_seen.py --data data/test-128-top-r40 [MORE ...]
        [--green 0.36 0.40 0.45] [--weights models/lrgn/weights.pt]

The oracle (sim.labels) searches its grasp on the true leaf and stem triangles of the cell and
its neighbours. Here the same search (sim.labels.cell_search: anchored at the true stem base,
perpendicular to the true cotyledon axis, the same blades, walls and clearances) runs on
obstacles read from the crop instead: every crop pixel whose green chromaticity g / (r + g + b)
exceeds --green (leaves and stems are green, substrate, tray and table are not), as a square of
its own. Its grasp is scored against the label like a network's (Jaccard 0.25, both protocols
of perception/evaluate.py), on the seedlings whose reference grasp lies at the stem base
(within data.SHIFT_MM) and on those the oracle shifted. Where the pixels draw the plant as it
stands (planning.ortho's top view), this approaches 100 %; where they draw what is not there
(the occluding-edge ghosts the top view drew before TOP_VIEW_VERSION 2) or miss what is, it
falls: the part of the label no network can read from the image. A second table compares the
green pixels with the plant's footprint (the true triangles drawn into the crop): green pixels
more than 1 mm from any leaf or stem, and plant pixels that are not green, each as a share of
the plant's pixels. With --weights the search is also anchored at the network's best candidate
(its point and closing direction) instead of the truth: how much a search on the crop's pixels
adds to the network's grasp.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from results_page import table  # noqa: E402
from tqdm import tqdm  # noqa: E402

from planning.placement import ranked  # noqa: E402
from sim.labels import cell_search  # noqa: E402
from sim.truth import DatasetTruth  # noqa: E402
from transplanter.perception.data import (  # noqa: E402
    SHIFT_MM,
    load_image,
    load_label,
    read_manifest,
    shift_mm,
)
from transplanter.perception.evaluate import (  # noqa: E402
    best_jaccard,
    detect_split,
    reference_truths,
    region_truths,
)

PIXEL_STEP = 2
"""Crop pixels per side of each obstacle square (2: 0.3 mm on a 128-cell crop)."""

NEAR_MM = 1.0
"""A green pixel within this distance (mm) of the plant's footprint counts as on the plant."""


def green_mask(rgb: np.ndarray, green: float) -> np.ndarray:
    """(H, W) bool: the pixels whose green chromaticity g / (r + g + b) exceeds `green`."""
    im = rgb.astype(np.float32)
    return im[..., 1] / (im.sum(axis=-1) + 1e-6) > green


def mask_triangles(mask: np.ndarray, frame, step: int = PIXEL_STEP) -> np.ndarray:
    """The mask (crop px) as tray-frame obstacle triangles (n, 3, 2): each `step` x `step` block
    with any pixel set becomes a square, two triangles, through the crop's CropFrame."""
    side = mask.shape[0] // step * step
    blocks = mask[:side, :side].reshape(side // step, step, side // step, step).any(axis=(1, 3))
    b, a = np.nonzero(blocks)
    a0, b0 = a * step - 0.5, b * step - 0.5
    a1, b1 = a0 + step, b0 + step
    corners = np.stack([np.stack(p, axis=-1) for p in ((a0, b0), (a1, b0), (a1, b1), (a0, b1))],
                       axis=1)
    xy = frame.to_tray(corners)
    return np.concatenate([xy[:, [0, 1, 2]], xy[:, [0, 2, 3]]])


def plant_footprint(world, row: int, col: int, frame) -> np.ndarray:
    """(size, size) bool: the crop pixels under a leaf or stem of the cell or its neighbours."""
    out = np.zeros((frame.size, frame.size), np.uint8)
    for cell in [world.contents(row, col), *world.neighbours(row, col)]:
        for tri in frame.to_crop(world.leaf_and_stem_triangles(cell.row, cell.col)[..., :2]):
            cv2.fillConvexPoly(out, np.rint(tri).astype(np.int32), 1)
    return out.astype(bool)


def scored(grasp_crop, label: dict) -> tuple[bool, bool]:
    return (best_jaccard(grasp_crop, reference_truths(label)) > 0.25,
            best_jaccard(grasp_crop, region_truths(label)) > 0.25)


def pct(hits) -> str:
    return f"{100.0 * np.mean(hits):.1f} %" if len(hits) else "n/a"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", nargs="+", type=Path, required=True, help="dataset folders")
    ap.add_argument("--green", nargs="+", type=float, default=[0.40],
                    help="green chromaticity thresholds (default 0.40)")
    ap.add_argument("--weights", help="also anchor the search at these weights' best candidate")
    args = ap.parse_args(argv)
    for d in args.data:
        if not (d / "manifest.csv").is_file():
            print(f"bench_seen: {d} is not a dataset folder (make data-top)", file=sys.stderr)
            return 2
    if not all(0.0 < g < 1.0 for g in args.green):
        print(f"bench_seen: --green must lie between 0 and 1, got {args.green}", file=sys.stderr)
        return 2
    detector = None
    if args.weights:
        from transplanter.perception.detector import GraspDetector
        detector = GraspDetector(args.weights)
    rows = {g: [] for g in args.green}  # (shifted, ref, region, net ref, net region)
    masks = {g: [] for g in args.green}  # (stray, missed) shares of the plant's pixels
    for d in args.data:
        truth = DatasetTruth(d)
        samples = read_manifest(d, "all")
        dets = (detect_split(detector, d, "all", progress=False)[0] if detector
                else [None] * len(samples))
        for s, det in tqdm(list(zip(samples, dets, strict=True)), desc=d.name, unit="cell"):
            if s.empty:
                continue
            label = load_label(s.label)
            frame, world = label["crop_frame"], truth.world(s.tray)
            rgb = load_image(s.image)
            plant = plant_footprint(world, s.row, s.col, frame)
            near_px = int(round(NEAR_MM / (1e3 * frame.metres_per_pixel())))
            near = cv2.dilate(plant.astype(np.uint8),
                              np.ones((2 * near_px + 1,) * 2, np.uint8)).astype(bool)
            for g in args.green:
                mask = green_mask(rgb, g)
                area = max(int(plant.sum()), 1)
                masks[g].append(((mask & ~near).sum() / area, (plant & ~mask).sum() / area))
                tris = mask_triangles(mask, frame)
                seen = ranked(cell_search(world, s.row, s.col, tris), 1)[0].grasp
                row = [shift_mm(label) >= SHIFT_MM, *scored(frame.grasp_to_crop(*seen), label)]
                if det is not None:
                    if det.empty or det.best is None:
                        row += [False, False]
                    else:
                        x, y, phi, _ = frame.grasp_to_tray(*map(float, det.best.grasp))
                        net = ranked(cell_search(world, s.row, s.col, tris, (x, y), phi),
                                     1)[0].grasp
                        row += list(scored(frame.grasp_to_crop(*net), label))
                rows[g].append(row)
    header = ["green >", "seedlings", "reference 0.25", "region 0.25"]
    if detector:
        header += ["anchored at the network: reference", "region"]
    out = []
    for g in args.green:
        a = np.array(rows[g], dtype=bool)
        for name, sel in (("all", np.ones(len(a), bool)), ("at the stem base", ~a[:, 0]),
                          ("shifted by the oracle", a[:, 0])):
            cells = [f"{g:g} {name}", int(sel.sum()), pct(a[sel, 1]), pct(a[sel, 2])]
            if detector:
                cells += [pct(a[sel, 3]), pct(a[sel, 4])]
            out.append(cells)
    folders = ", ".join(d.as_posix() for d in args.data)
    print(f"the oracle's search on the crop's green pixels ({folders}):")
    print(table(header, out))
    print(table(["green >", "green off the plant (share of its pixels)",
                 "plant not green (share)"],
                [(f"{g:g}", f"{100 * np.mean([m[0] for m in masks[g]]):.1f} %",
                  f"{100 * np.mean([m[1] for m in masks[g]]):.1f} %") for g in args.green]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
