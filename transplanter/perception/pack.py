"""A compact copy of dataset folders at the network's input size, to train on another machine.

    .venv/bin/python -m transplanter.perception.pack --data D1 [D2 ...] --out .pack/NAME
        [--labels physical|paper] [--input-size 350] [--quality 90] [--max-mib 60]

The copy is itself a dataset folder (perception.data reads it as it reads `transplanter
dataset` output): manifest.csv with the sources' splits, images/<id>.webp (the crop resized to
the input size, lossy WebP: fewer bytes than JPEG for a smaller error, docs/experiments.md),
labels/<id>.npz (one label set, planning.label_file: the physical set under its names, with
the graded `quality` map where the source has one, or the paper's under PAPER_KEYS, which
only a `labels="paper"` read takes; the dense maps resized nearest neighbour, `quality`
bilinear; the reference grasp in the input's pixels; crop_frame with size = the input size,
so pixels still map to the tray) and pack.json (sources, label set, input
size, counts). Sample ids are prefixed with their source folder's index, which the manifest's
`source` column holds too (`train --folder-repeat` and the device job's count the packed
folders one by one, in pack.json's "sources" order). A copy larger than --max-mib is refused
with the size it would have.
It needs only numpy, opencv and torch to read, not Drake or the simulator.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import sys
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from planning.atomic import write_bytes_atomic, write_text_atomic
from planning.label_file import LABEL_SETS, PAPER_KEYS, label_bytes
from transplanter.perception.data import GraspDataset, dataset_view, has_labels, load_label

PAPER_NAMES = {v: k for k, v in PAPER_KEYS.items()}
"""The paper label set's keys in a label file, by the physical names a paper read gives them."""


def _label_bytes(d: dict, label: dict, size: int, labels: str) -> bytes:
    """The label file of decoded sample d (GraspDataset.decoded of label set `labels`) and its
    source label: that set only, the paper's under PAPER_KEYS."""
    frame = (dataclasses.replace(label["crop_frame"], size=size) if "crop_frame" in label
             else None)
    arrays = {
        "region": d["region"],
        "angle": d["angle"].astype(np.float32),
        "width": np.where(d["region"], d["width"], 0.0).astype(np.float32),
        "grasp": d["grasp_in"],
        "wall_distance_mm": np.float64(label.get("wall_distance_mm", np.nan)),
        "stem_xy_mm": np.asarray(label.get("stem_xy_mm", [np.nan, np.nan]), np.float64),
        "empty": np.bool_(d["empty"]),
    }
    if labels == "physical":
        arrays["region_clear"] = np.bool_(label.get("region_clear", True))
        if d["quality"] is not None:
            arrays["quality"] = d["quality"].astype(np.float16)
    else:
        arrays = {PAPER_NAMES.get(k, k): v for k, v in arrays.items()}
    if d["support"] is not None:
        arrays["support"] = d["support"]
    if frame is not None:
        arrays["crop_frame"] = frame
    return label_bytes(arrays)


def pack(data_dirs: list, out: Path, input_size: int, quality: int = 90,
         max_mib: float = 60.0, progress: bool = True, labels: str = "physical") -> dict:
    """Write the compact copy of data_dirs, label set `labels` (planning.label_file
    .LABEL_SETS), into out (see the module docstring); returns the pack.json record. Refuses
    an existing non-empty out, a source without that label set and a copy over max_mib."""
    out = Path(out)
    if labels not in LABEL_SETS:
        raise ValueError(f"--labels {labels!r}: must be one of {', '.join(LABEL_SETS)}")
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} exists and is not empty: choose a new --out")
    if not 1 <= quality <= 100:
        raise ValueError(f"--quality {quality}: must be 1-100")
    missing = [str(d) for d in data_dirs if not has_labels(d, labels)]
    if missing:
        raise ValueError(f"{', '.join(missing)}: no {labels} labels to pack (label again with "
                         "`transplanter dataset --out DIR --relabel`)")
    view = dataset_view(data_dirs)
    blobs: list[tuple[str, bytes, bytes]] = []
    rows = []
    total = 0
    for k, d in enumerate(map(Path, data_dirs)):
        ds = GraspDataset(d, "all", input_size, labels=labels)
        if labels == "physical" and ds.labels_have("quality"):  # for target "quality"
            ds = GraspDataset(d, "all", input_size, target="quality")
        samples = ds.samples
        for i in tqdm(range(len(ds)), desc=f"pack {d.name}", unit="crop", disable=not progress,
                      leave=False):
            s = samples[i]
            item = ds.decoded(i)
            ok, image = cv2.imencode(".webp", cv2.cvtColor(item["image"], cv2.COLOR_RGB2BGR),
                                     [cv2.IMWRITE_WEBP_QUALITY, quality])
            if not ok:
                raise ValueError(f"{s.image}: cannot encode as WebP")
            lab = _label_bytes(item, load_label(s.label), input_size, labels)
            sid = f"d{k}_{s.sample_id}"
            blobs.append((sid, image.tobytes(), lab))
            total += len(blobs[-1][1]) + len(lab)
            rows.append({"sample_id": sid, "tray": 1000 * k + s.tray, "row": s.row,
                         "col": s.col, "empty": int(s.empty), "split": s.split,
                         "image": f"images/{sid}.webp", "label": f"labels/{sid}.npz",
                         "source": k})
    mib = total / 2**20
    if mib > max_mib:
        raise ValueError(f"the pack would hold {mib:.1f} MiB, over --max-mib {max_mib:g}: pack "
                         "fewer folders, a smaller --input-size or a lower --quality")
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(exist_ok=True)
    for sid, image, lab in blobs:
        write_bytes_atomic(out / "images" / f"{sid}.webp", image)
        write_bytes_atomic(out / "labels" / f"{sid}.npz", lab)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(out / "manifest.csv", text.getvalue())
    record = {"sources": [Path(d).name for d in data_dirs], "view": view, "labels": labels,
              "input_size": input_size,
              "quality": quality, "samples": len(rows), "mib": round(mib, 2),
              "train": sum(r["split"] == "train" for r in rows),
              "val": sum(r["split"] == "val" for r in rows)}
    write_text_atomic(out / "pack.json", json.dumps(record, indent=2) + "\n")
    return record


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, nargs="+", help="dataset folders")
    ap.add_argument("--out", required=True, type=Path, help="new folder for the pack")
    ap.add_argument("--input-size", type=int, default=350, help="crop side in the pack (px)")
    ap.add_argument("--labels", choices=LABEL_SETS, default="physical",
                    help="the one label set packed: the one the job trains on (default physical)")
    ap.add_argument("--quality", type=int, default=90, help="WebP quality (default 90)")
    ap.add_argument("--max-mib", type=float, default=60.0, help="largest pack (default 60)")
    args = ap.parse_args(argv)
    try:
        record = pack(args.data, args.out, args.input_size, args.quality, args.max_mib,
                      labels=args.labels)
    except ValueError as e:
        print(f"pack: error: {e}", file=sys.stderr)
        return 2
    print(f"{args.out}: {record['samples']} crops ({record['train']} train, {record['val']} "
          f"val) at {record['input_size']} px, {record['labels']} labels, {record['mib']} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
