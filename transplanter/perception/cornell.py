"""The Cornell grasp dataset (Jiang, Moseson, Saxena 2011) for users who have a local copy.

Files, per image number NNNN (in any sub-folder of the root, e.g. 01/ ... 10/):
  pcdNNNNr.png      the 640 x 480 RGB image
  pcdNNNNcpos.txt   positive grasp rectangles: 4 lines "x y" per rectangle (x = column,
                    y = row, pixels); a rectangle with any "NaN" corner is dropped
The first edge (corner 0 -> 1) of a rectangle lies along the closing direction (its length is the
opening w), the second (1 -> 2) across it (the jaw), as read by GG-CNN and GR-ConvNet. Angles
follow planning/frames.py: phi = atan2(-dv, du) of the first edge, in [0, pi).

Splits (as in the grasp literature): image-wise (images shuffled) and object-wise (objects
shuffled, all images of an object on the same side). Object ids come from the dataset's
z.txt mapping (whitespace separated: image number, object id, ...) in the root.

`convert` writes a dataset folder in the layout of `transplanter dataset` (data.py): a square
crop around the image centre, dense labels drawn from the rectangles as GG-CNN does (each
rectangle's middle third along the closing direction is the region, with its angle and opening),
and all rectangles of an image as the truths `grasps` (N, 4) of evaluate.py.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from planning.atomic import atomic_path, write_bytes_atomic
from planning.label_file import label_bytes
from transplanter.perception.data import load_image

SPLITS = ("image", "object")
_IMAGE_RE = re.compile(r"pcd(\d{4})r\.png$")


@dataclass(frozen=True)
class Rectangle:
    """A Cornell grasp rectangle in image pixels: centre (u, v), closing angle phi (rad,
    [0, pi)), opening w (first edge, px) and jaw (second edge, px)."""

    u: float
    v: float
    phi: float
    w: float
    jaw: float

    @property
    def grasp(self) -> tuple[float, float, float, float]:
        return (self.u, self.v, self.phi, self.w)


def parse_rectangles(text: str, source: str = "cpos.txt") -> list[Rectangle]:
    """Rectangles of a pcdNNNNcpos.txt text; groups of 4 corners with a NaN are dropped."""
    pts = []
    for n, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2:
            raise ValueError(f"{source}:{n}: expected 'x y', got {line.strip()!r}")
        try:
            pts.append((float(parts[0]), float(parts[1])))
        except ValueError as e:
            raise ValueError(f"{source}:{n}: not a number pair: {line.strip()!r}") from e
    if len(pts) % 4:
        raise ValueError(f"{source}: {len(pts)} corner lines is not a multiple of 4")
    rects = []
    for i in range(0, len(pts), 4):
        c = np.array(pts[i:i + 4])
        if not np.all(np.isfinite(c)):
            continue
        du, dv = c[1] - c[0]
        u, v = c.mean(axis=0)
        phi = math.atan2(-dv, du) % math.pi
        rects.append(Rectangle(float(u), float(v), phi, float(math.hypot(du, dv)),
                               float(np.linalg.norm(c[2] - c[1]))))
    return rects


@dataclass(frozen=True)
class CornellImage:
    number: int
    image: Path
    cpos: Path


def find_images(root: str | Path) -> list[CornellImage]:
    """Every pcdNNNNr.png under root that has its pcdNNNNcpos.txt, by image number."""
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"Cornell folder {root} not found")
    out = []
    for png in sorted(root.rglob("pcd*r.png")):
        m = _IMAGE_RE.search(png.name)
        cpos = png.with_name(f"pcd{m.group(1)}cpos.txt") if m else None
        if m and cpos.is_file():
            out.append(CornellImage(int(m.group(1)), png, cpos))
    if not out:
        raise ValueError(f"no pcdNNNNr.png with pcdNNNNcpos.txt under {root}")
    return sorted(out, key=lambda c: c.number)


def read_object_ids(root: str | Path) -> dict[int, int]:
    """Image number -> object id from root/z.txt."""
    path = Path(root) / "z.txt"
    if not path.is_file():
        raise ValueError(f"object-wise split needs {path} (image number, object id per line)")
    ids = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.split()
        if len(parts) < 2:
            continue
        try:
            ids[int(parts[0])] = int(parts[1])
        except ValueError as e:
            raise ValueError(f"{path}:{n}: expected 'image_number object_id ...'") from e
    return ids


def split_images(images: list[CornellImage], kind: str = "image", val_fraction: float = 0.1,
                 seed: int = 0, object_ids: dict[int, int] | None = None) -> dict[int, str]:
    """Image number -> "train" / "val" for an image-wise or object-wise split."""
    if kind not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {kind!r}")
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
    rng = np.random.default_rng(seed)
    if kind == "image":
        keys = [im.number for im in images]
        key_of = {k: k for k in keys}
    else:
        if object_ids is None:
            raise ValueError("an object-wise split needs object ids")
        missing = [im.number for im in images if im.number not in object_ids]
        if missing:
            raise ValueError(f"no object id for image {missing[0]}")
        key_of = {im.number: object_ids[im.number] for im in images}
        keys = sorted(set(key_of.values()))
    order = rng.permutation(len(keys))
    n_val = max(1, int(round(val_fraction * len(keys))))
    val_keys = {keys[i] for i in order[:n_val]}
    return {im.number: "val" if key_of[im.number] in val_keys else "train" for im in images}


def dense_labels(rects: list[Rectangle], shape: tuple[int, int]):
    """(region bool, angle rad NaN outside, width px NaN outside) maps of shape (H, W) from
    rectangles: each rectangle's middle third along the closing direction, later ones on top."""
    region = np.zeros(shape, bool)
    angle = np.full(shape, np.nan, np.float32)
    width = np.full(shape, np.nan, np.float32)
    for r in rects:
        d = np.array([math.cos(r.phi), -math.sin(r.phi)])
        n = np.array([-d[1], d[0]])
        a, b = d * r.w / 6.0, n * r.jaw / 2.0
        c = np.array([r.u, r.v])
        poly = np.stack([c - a - b, c + a - b, c + a + b, c - a + b])
        mask = np.zeros(shape, np.uint8)
        cv2.fillConvexPoly(mask, np.round(poly).astype(np.int32), 1)
        m = mask.astype(bool)
        region |= m
        angle[m] = r.phi
        width[m] = r.w
    return region, angle, width


def convert(root: str | Path, out: str | Path, split: str = "image", crop: int = 350,
            val_fraction: float = 0.1, seed: int = 0) -> int:
    """Write a dataset folder (data.py layout) from a Cornell copy; returns the image count."""
    images = find_images(root)
    ids = read_object_ids(root) if split == "object" else None
    splits = split_images(images, split, val_fraction, seed, ids)
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(exist_ok=True)
    rows = []
    for im in images:
        rgb = load_image(im.image)
        h, w = rgb.shape[:2]
        if crop > min(h, w):
            raise ValueError(f"crop {crop} px is larger than image {im.image} ({w} x {h})")
        v0, u0 = (h - crop) // 2, (w - crop) // 2
        rects = [Rectangle(r.u - u0, r.v - v0, r.phi, r.w, r.jaw)
                 for r in parse_rectangles(im.cpos.read_text(), str(im.cpos))]
        region, angle, width = dense_labels(rects, (crop, crop))
        sid = f"pcd{im.number:04d}"
        with atomic_path(out / "images" / f"{sid}.png") as tmp:
            cv2.imwrite(str(tmp), cv2.cvtColor(rgb[v0:v0 + crop, u0:u0 + crop],
                                               cv2.COLOR_RGB2BGR))
        grasps = np.array([r.grasp for r in rects], np.float64).reshape(-1, 4)
        write_bytes_atomic(out / "labels" / f"{sid}.npz", label_bytes({
            "region": region, "angle": angle, "width": width, "grasps": grasps,
            "grasp": grasps[0] if len(grasps) else np.full(4, np.nan)}))
        rows.append({"sample_id": sid, "tray": 0, "row": 0, "col": 0, "empty": 0,
                     "split": splits[im.number], "image": f"images/{sid}.png",
                     "label": f"labels/{sid}.npz"})
    with atomic_path(out / "manifest.csv") as tmp:
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    return len(rows)
