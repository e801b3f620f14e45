"""Can LRGN fit its own training crops? A few trays trained on many times, scored on themselves.

    .venv/bin/python benchmarks/bench_fit.py [--data data/train-128-top] [--trays 0 1]
        [--val-tray 2] [--subset data/fit-128] [--init models/lrgn/weights.pt] [--epochs 40]
        [--out runs/fit] [--arms init recipe unfrozen noaug exact] [--window F]

The crops of --trays of a training folder (256 on 128 cells) become the training split of a
small folder (--subset: links to the folder's images and labels, a manifest of its own), one
more tray its validation split. Each arm warm-starts from --init and trains --epochs passes
over those crops (128 px, batch 32, the graded target, cosine to 1e-5; what it changes is in
ARMS), then both splits are scored at Jaccard 0.25 against the reference grasp and against
any grasp of the label's region, the training crops also split into seedlings whose reference
grasp is at the stem base and those the oracle shifted (data.SHIFT_MM). A network that scores
on crops it saw forty times no better than on a tray it never saw underfits: more crops of the
same kind will not lift it; what it can fit has to change (the recipe, the input, the
target). The region term's training loss of the first and last epoch says how far the map
moved. Arms resume: a finished run is scored again, an interrupted one continued.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from results_page import provenance, table  # noqa: E402

from planning.atomic import write_text_atomic  # noqa: E402
from transplanter.perception.data import SHIFT_MM, shift_mm  # noqa: E402
from transplanter.perception.detector import GraspDetector  # noqa: E402
from transplanter.perception.encoding import AugmentConfig, check_window  # noqa: E402
from transplanter.perception.evaluate import detect_split, score_detections  # noqa: E402
from transplanter.perception.train import PRESETS, TrainConfig, train  # noqa: E402

NO_AUGMENT = AugmentConfig(hflip=0.0, vflip=0.0, rot90=False, rotation_deg=0.0,
                           scale=(1.0, 1.0), shift=0.0, brightness=0.0, contrast=0.0,
                           saturation=0.0)

EXACT_AUGMENT = AugmentConfig(rotation_deg=0.0, scale=(1.0, 1.0), shift=0.0)
"""The augmentations that move no pixel off the grid: flips, quarter turns, colour jitter."""

RECIPE = dict(batch_size=32, lr=3e-4, schedule="cosine-batch", precision="auto",
              target="quality", freeze="s8")
"""The shipped weights' recipe (the cpu preset with these; models/lrgn/MODEL_CARD.md), less
its folders and repeats."""

ARMS = {
    "init": ("the --init weights, not trained", None),
    "recipe": ("the recipe: backbone fixed up to s8, augmented, lr 3e-4", {}),
    "unfrozen": ("nothing fixed, lr 5e-4 (recipe)", dict(freeze="", lr=5e-4)),
    "noaug": ("no augmentation (unfrozen)", dict(freeze="", lr=5e-4, augment=NO_AUGMENT)),
    "exact": ("flips, quarter turns and colour only: no rotation, zoom or shift (unfrozen)",
              dict(freeze="", lr=5e-4, augment=EXACT_AUGMENT)),
    "exact-lr2e-3": ("four times the learning rate, 2e-3 (exact)",
                     dict(freeze="", lr=2e-3, augment=EXACT_AUGMENT)),
    "softmax": ("+ the region map's pixel-softmax cross-entropy, weight 1 (recipe)",
                dict(loss=replace(PRESETS["cpu"].loss, region_softmax=1.0))),
    "region-led": ("angle and width terms 1000 times lighter: the shared layers follow the "
                   "region map (recipe)",
                   dict(loss=replace(PRESETS["cpu"].loss, angle=0.01, width=0.005))),
    "peak": ("the graded target scaled to 1 at each crop's highest pixel (data.TARGETS; recipe)",
             dict(target="peak")),
}


def arm_config(arm: str, init: str, epochs: int, window: float = 1.0) -> TrainConfig | None:
    """The arm's recipe (None: the init weights scored as they are), seeing `window` of each
    crop (TrainConfig.window); validated only at the end, so that weights.pt is the last
    epoch's model."""
    overrides = ARMS[arm][1]
    if overrides is None:
        return None
    return replace(PRESETS["cpu"], **{**RECIPE, **overrides}, init=init, epochs=epochs,
                   val_every=epochs, window=window)


def make_subset(data: Path, trays: list[int], val_tray: int, subset: Path) -> None:
    """Write the small folder: links to data's images, labels, trays and dataset.json, and a
    manifest of the cells of `trays` (split train) and of `val_tray` (split val). An existing
    folder is kept if its manifest is the one this would write, else refused."""
    with open(data / "manifest.csv", newline="") as f:
        reader = csv.DictReader(f)
        fields, rows = reader.fieldnames, list(reader)
    chosen = []
    for r in rows:
        tray = int(r["tray"])
        if tray in trays or tray == val_tray:
            chosen.append({**r, "split": "val" if tray == val_tray else "train"})
    found = {int(r["tray"]) for r in chosen}
    missing = sorted((set(trays) | {val_tray}) - found)
    if missing:
        have = sorted({int(r["tray"]) for r in rows})
        raise ValueError(f"{data} has no tray {missing[0]} (it has trays {have[0]}-{have[-1]})")
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(chosen)
    text = out.getvalue()
    if subset.exists():
        manifest = subset / "manifest.csv"
        if not manifest.is_file() or manifest.read_text() != text:
            raise ValueError(f"{subset} exists and is not this subset of {data}: pass another "
                             "--subset")
        return
    subset.mkdir(parents=True)
    for name in ("images", "labels", "trays", "dataset.json"):
        (subset / name).symlink_to(os.path.relpath(data / name, subset))
    write_text_atomic(subset / "manifest.csv", text)


def trained(run: Path, subset: Path, cfg: TrainConfig, epochs: int) -> Path:
    """The arm's weights.pt, after training or resuming it as needed."""
    history = run / "history.json"
    if history.is_file() and len(json.loads(history.read_text())) >= epochs:
        return run / "weights.pt"
    resume = (run / "checkpoint.pt").is_file()
    train(str(subset), str(run), None if resume else cfg, resume=resume, epochs=epochs)
    return run / "weights.pt"


def pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def scores(weights: Path, subset: Path) -> dict:
    """Reference / region accuracy at 0.25 of both splits, and of the training split's
    stem-base and shifted seedlings."""
    detector = GraspDetector(weights)
    out = {}
    for split in ("train", "val"):
        dets, labels, empties = detect_split(detector, subset, split, progress=False)
        groups = {split: [True] * len(dets)}
        if split == "train":
            shifted = [None if e else shift_mm(lab) >= SHIFT_MM
                       for lab, e in zip(labels, empties, strict=True)]
            groups["stem base"] = [s is False for s in shifted]
            groups["shifted"] = [s is True for s in shifted]
        for name, keep in groups.items():
            sel = [i for i, k in enumerate(keep) if k]
            r = score_detections([dets[i] for i in sel], [labels[i] for i in sel],
                                 [empties[i] for i in sel])
            out[name] = (r["accuracy"]["0.25"], r["accuracy_region"]["0.25"])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/train-128-top"),
                    help="a training folder of `transplanter dataset`")
    ap.add_argument("--trays", type=int, nargs="+", default=[0, 1],
                    help="its trays to train on (default 0 1)")
    ap.add_argument("--val-tray", type=int, default=2, help="its tray held back (default 2)")
    ap.add_argument("--subset", type=Path, default=Path("data/fit-128"),
                    help="the small folder to write (default data/fit-128)")
    ap.add_argument("--init", default="models/lrgn/weights.pt", help="warm start of every arm")
    ap.add_argument("--epochs", type=int, default=40, help="passes over the crops (default 40)")
    ap.add_argument("--out", type=Path, default=Path("runs/fit"), help="one run folder an arm")
    ap.add_argument("--arms", nargs="+", default=list(ARMS), help=f"of {list(ARMS)}")
    ap.add_argument("--window", type=float, default=1.0,
                    help="the trained arms see this centred fraction of each crop (train "
                    "--window; default 1); give an --init trained at the same window")
    args = ap.parse_args(argv)
    unknown = [a for a in args.arms if a not in ARMS]
    if unknown:
        print(f"bench_fit: unknown arm {unknown[0]!r}; choose from {list(ARMS)}", file=sys.stderr)
        return 2
    if not (args.data / "manifest.csv").is_file():
        print(f"bench_fit: {args.data} is not a dataset folder (make data-top)", file=sys.stderr)
        return 2
    if not Path(args.init).is_file():
        print(f"bench_fit: --init {args.init} is not a file", file=sys.stderr)
        return 2
    try:
        check_window(args.window)
    except ValueError as e:
        print(f"bench_fit: --{e}", file=sys.stderr)
        return 2
    if args.epochs < 1:
        print(f"bench_fit: --epochs must be >= 1, got {args.epochs}", file=sys.stderr)
        return 2
    try:
        make_subset(args.data, args.trays, args.val_tray, args.subset)
    except ValueError as e:
        print(f"bench_fit: {e}", file=sys.stderr)
        return 2
    rows = []
    for arm in args.arms:
        change, cfg = ARMS[arm][0], arm_config(arm, args.init, args.epochs, args.window)
        region = ("-", "-")
        if cfg is None:
            weights = Path(args.init)
        else:
            run = args.out / arm
            weights = trained(run, args.subset, cfg, args.epochs)
            history = json.loads((run / "history.json").read_text())
            region = (f"{history[0]['train_region']:.5f}", f"{history[-1]['train_region']:.5f}")
        s = scores(weights, args.subset)
        rows.append((arm, change, *(f"{pct(s[g][0])} / {pct(s[g][1])}"
                                    for g in ("train", "stem base", "shifted", "val")), *region))
    print(provenance(sys.argv))
    print(table(("arm", "change", "training crops ref / region", "stem base", "shifted",
                 "held-back tray", "region term, first epoch", "last epoch"), rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
