"""Do the crops show what the labels say? The plant under the labelled fingers, per crop view.

    .venv/bin/python benchmarks/bench_views.py --data data/test-128-r40 data/test-128-top-r40
        [--results docs/results.md models/lrgn/MODEL_CARD.md] [--png runs/views.png]

Every reference grasp of a dataset is clear by the truth: its two blade footprints (the
gripper's finger_thickness along the closing direction, finger_width across it, inner faces at
+-w/2) miss the xy projection of every leaf and stem (planning.placement). A crop consistent
with its labels therefore shows no plant under them. For each folder this counts the seedlings
whose reference grasp has more than 5 % plant-coloured pixels (green over red and blue by 20
grey levels) under its worse blade: in the tray camera's crops the perspective draws a raised
leaf up to centimetres from the point it stands above (planning/ortho.py), in the top view it
does not. --png draws the first crops of each folder with the footprints over them.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np
from results_page import provenance, table, write_section

from planning.frames import image_direction
from planning.gripper import gripper_geometry
from transplanter.perception.data import dataset_view, load_image, load_label, read_manifest

COVER = 0.05
"""A blade footprint with more than this fraction of plant pixels counts as drawn on a plant."""


def plant_mask(rgb: np.ndarray) -> np.ndarray:
    """Leaf and stem pixels of a crop: green above red and blue by 20 grey levels."""
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    return (g > r + 20) & (g > b + 20)


def blade_polygons(grasp, metres_per_px: float) -> list[np.ndarray]:
    """The two blade footprints (4, 2) in crop pixels of an image grasp (u, v, phi, w)."""
    gripper = gripper_geometry()
    u, v, phi, w = (float(x) for x in grasp)
    t = gripper.finger_thickness / metres_per_px
    half = 0.5 * gripper.finger_width / metres_per_px
    d = image_direction(phi)
    n = np.array([-d[1], d[0]])
    out = []
    for s in (1.0, -1.0):
        a0, a1 = s * 0.5 * w, s * (0.5 * w + t)
        out.append(np.array([[u, v] + a * d + b * n for a in (a0, a1) for b in (-half, half)])
                   [[0, 1, 3, 2]])
    return out


def cover(mask: np.ndarray, polygon: np.ndarray) -> float:
    """The fraction of `mask` pixels inside a polygon (0 when it covers no pixel)."""
    inside = np.zeros(mask.shape, np.uint8)
    cv2.fillConvexPoly(inside, np.rint(polygon).astype(np.int32), 1)
    return float(mask[inside.astype(bool)].mean()) if inside.any() else 0.0


def measure(data_dir) -> dict:
    """{"view", "seedlings", "on_plant" (count), "mean_cover"} over a folder's seedlings."""
    covers = []
    for s in read_manifest(data_dir, "all"):
        if s.empty:
            continue
        label = load_label(s.label)
        if not np.isfinite(label["grasp"]).all():
            continue
        mask = plant_mask(load_image(s.image))
        mpp = label["crop_frame"].metres_per_pixel()
        covers.append(max(cover(mask, p) for p in blade_polygons(label["grasp"], mpp)))
    c = np.array(covers)
    return {"view": dataset_view(data_dir), "seedlings": len(c),
            "on_plant": int((c > COVER).sum()), "mean_cover": float(c.mean()) if len(c) else
            math.nan}


def picture(folders: list[str], path: Path, per_folder: int = 4) -> None:
    """A row of crops per folder, the reference grasp's blades drawn in red."""
    rows = []
    for d in folders:
        tiles = []
        for s in read_manifest(d, "all"):
            label = load_label(s.label)
            if s.empty or not np.isfinite(label["grasp"]).all():
                continue
            img = cv2.cvtColor(load_image(s.image), cv2.COLOR_RGB2BGR)
            for p in blade_polygons(label["grasp"], label["crop_frame"].metres_per_pixel()):
                cv2.polylines(img, [np.rint(p).astype(np.int32)], True, (0, 0, 255), 2)
            tiles.append(img)
            if len(tiles) == per_folder:
                break
        rows.append(np.hstack(tiles))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack(rows))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", nargs="+", required=True, help="dataset folders")
    ap.add_argument("--results", nargs="+", default=[],
                    help="rewrite the 'views' section of these pages")
    ap.add_argument("--png", help="write the crops with the reference blades drawn here")
    args = ap.parse_args(argv)
    for d in args.data:
        if not (Path(d) / "manifest.csv").is_file():
            print(f"bench_views: {d} is not a dataset folder (make data / make data-top)",
                  file=sys.stderr)
            return 2
    rows = []
    for d in args.data:
        r = measure(d)
        rows.append((f"`{d}`", r["view"], r["seedlings"],
                     f"{r['on_plant']} ({100 * r['on_plant'] / max(r['seedlings'], 1):.1f} %)",
                     f"{100 * r['mean_cover']:.1f} %"))
    text = "\n\n".join([
        provenance(["python", "benchmarks/bench_views.py", "--data", *args.data]),
        table(("folder", "view", "seedlings", f"reference blades on plant (> {100 * COVER:.0f} "
               "% of a blade)", "mean plant under the worse blade"), rows)])
    print(text)
    for page in args.results:
        write_section(page, "views", text)
        print(f"results: {page} (section views)")
    if args.png:
        picture(args.data, Path(args.png))
        print(f"picture: {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
