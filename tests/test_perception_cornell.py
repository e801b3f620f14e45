"""Cornell grasp dataset loader, on small files written here in its format."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from transplanter.perception.cornell import (
    convert,
    dense_labels,
    find_images,
    parse_rectangles,
    split_images,
)
from transplanter.perception.data import GraspDataset, load_label, read_manifest

CPOS = """253.0 319.7
309.0 324.0
307.0 350.0
251.0 345.7
NaN NaN
300.0 300.0
300.0 320.0
280.0 320.0
100.0 100.0
100.0 140.0
110.0 140.0
110.0 100.0
"""


def test_parse_rectangles_drops_nan_and_reads_geometry():
    rects = parse_rectangles(CPOS)
    assert len(rects) == 2
    a, b = rects
    assert a.u == pytest.approx(280.0, abs=0.01) and a.v == pytest.approx(334.85, abs=0.01)
    # First edge (253, 319.7) -> (309, 324): du = 56, dv = 4.3 -> phi = atan2(-4.3, 56) mod pi.
    assert a.phi == pytest.approx(math.atan2(-4.3, 56.0) % math.pi)
    assert a.w == pytest.approx(math.hypot(56.0, 4.3)) and a.jaw == pytest.approx(26.0, abs=0.5)
    # Second: the first edge points down the image (dv = +40): image angle -90 deg = 90 mod pi.
    assert b.phi == pytest.approx(math.pi / 2) and b.w == pytest.approx(40.0)
    with pytest.raises(ValueError, match="multiple of 4"):
        parse_rectangles("1 2\n3 4\n")
    with pytest.raises(ValueError, match="not a number"):
        parse_rectangles("1 x\n1 2\n1 2\n1 2\n")


def test_dense_labels_cover_the_middle_third():
    (r,) = parse_rectangles("10 50\n70 50\n70 60\n10 60\n")  # horizontal, w 60, jaw 10
    region, angle, width = dense_labels([r], (100, 100))
    assert region[55, 40] and not region[55, 15] and not region[30, 40]
    assert angle[55, 40] == pytest.approx(0.0) and width[55, 40] == pytest.approx(60.0)
    assert np.isnan(angle[0, 0])


def _write_cornell(root, n=6):
    rng = np.random.default_rng(0)
    for i in range(n):
        folder = root / f"{1 + i // 3:02d}"
        folder.mkdir(parents=True, exist_ok=True)
        num = 100 + i
        img = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
        cv2.imwrite(str(folder / f"pcd{num:04d}r.png"), img)
        (folder / f"pcd{num:04d}cpos.txt").write_text(CPOS)
    (root / "z.txt").write_text("".join(f"{100 + i} {i // 2} object\n" for i in range(n)))


def test_splits_and_conversion(tmp_path):
    root = tmp_path / "cornell"
    _write_cornell(root)
    images = find_images(root)
    assert [im.number for im in images] == list(range(100, 106))
    image_wise = split_images(images, "image", 0.34, seed=1)
    assert sum(s == "val" for s in image_wise.values()) == 2
    objects = {100 + i: i // 2 for i in range(6)}
    object_wise = split_images(images, "object", 0.34, seed=1, object_ids=objects)
    for obj in range(3):
        sides = {object_wise[k] for k, o in objects.items() if o == obj}
        assert len(sides) == 1  # every image of an object on one side
    with pytest.raises(ValueError, match="split"):
        split_images(images, "scene")
    n = convert(root, tmp_path / "ds", split="object", crop=350, val_fraction=0.34)
    assert n == 6
    rows = read_manifest(tmp_path / "ds")
    assert len(rows) == 6 and {r.split for r in rows} == {"train", "val"}
    label = load_label(rows[0].label)
    assert label["grasps"].shape == (2, 4) and label["region"].shape == (350, 350)
    # The crop is centred: (640 - 350) / 2 = 145 columns and 65 rows are cut off.
    assert label["grasps"][0][0] == pytest.approx(280.0 - 145, abs=0.01)
    item = GraspDataset(tmp_path / "ds", "train", 64)[0]
    assert item["region"].sum() > 0
