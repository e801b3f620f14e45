"""The perception study: training levers compared on one fixed budget, then scored held out.

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/study_perception.py --out runs/study
        [--arms base r40 ...] [--card models/lrgn/MODEL_CARD.md]

Every arm trains the same number of images (8 epochs of 96 batches of 16 = 12,288 crops, about
15 minutes at the cpu preset's speed on two AMX cores), with the cpu preset, seed 0 and a cosine
schedule, and changes one thing against the arm it names as its reference; then it is scored on
the held-out folders of `make data` (dataset seed 2000, 4 mm label regions) under both
protocols. Warm arms start from the shipped weights (how the long run will start); the two
scratch arms compare LRGN with GR-ConvNet (perception/grconvnet.py), the control that tells
whether our labels are learnable at all. Each arm's run folder is OUT/ARM; an arm with a
study.json is done and skipped, an interrupted one resumes from its checkpoint, so the study
continues across sessions. Time is measured as it ran (the machine may have been shared), the
budget is counted in images, so the comparison holds either way.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from results_page import provenance, table, write_section  # noqa: E402

from planning.atomic import write_text_atomic  # noqa: E402
from transplanter.perception.detector import GraspDetector  # noqa: E402
from transplanter.perception.evaluate import evaluate_split  # noqa: E402
from transplanter.perception.loss import LossWeights  # noqa: E402
from transplanter.perception.train import PRESETS, train  # noqa: E402

EPOCHS, BATCHES = 8, 96  # the budget: EPOCHS x BATCHES batches of the preset's 16 crops
SHIPPED = "models/lrgn/weights.pt"
CAMERA = "runs/long-1/weights.pt"  # the camera-view weights the top-view arms start from (shipped
# until 2026-12-17; the model card's recipe, step 1)
R40 = ["data/train-128-r40"]
MIXED = ["data/train-128-r40", "data/train-72-r40", "data/train-50-r40", "data/train-32-r40"]
S3000 = ["data/train-128-r15-s3000"]  # relabelled: `transplanter dataset --out D --relabel`
TEST = ["data/test-128-r40", "data/test-72-r40", "data/test-50-r40", "data/test-32-r40"]
TOP = ["data/train-128-s3000-top"]  # `transplanter dataset ... --seed 3000 --view top`
TEST_TOP = [f"data/test-{n}-top-r40" for n in (128, 72, 50, 32)]  # `make data-top`

# name: (lever against the reference arm, reference arm, data, TrainConfig overrides)
ARMS = {
    "base": ("1.5 mm grasp discs (the shipped weights' labels)", "-", ["data/train-128-r15"],
             dict(init=SHIPPED, lr=5e-4)),
    "r40": ("4 mm grasp discs", "base", R40, dict(init=SHIPPED, lr=5e-4)),
    "r40-160px": ("input 160 px", "r40", R40, dict(init=SHIPPED, lr=5e-4, input_size=160)),
    "r40-mixed": ("four tray standards", "r40", MIXED, dict(init=SHIPPED, lr=5e-4)),
    "base-positive": ("region loss weighted to its labelled pixels (region_positive 0.05)",
                      "base", ["data/train-128-r15"],
                      dict(init=SHIPPED, lr=5e-4,
                           loss=LossWeights(mask="support", region_positive=0.05))),
    "s3000": ("60 new trays, warm from the long run's weights", "base", S3000,
              dict(init=SHIPPED, lr=5e-4)),
    "s3000-quality": ("graded quality target", "s3000", S3000,
                      dict(init=SHIPPED, lr=5e-4, target="quality")),
    "s3000-freeze-s8": ("backbone fixed up to stride 8 (1.2x faster steps)", "s3000", S3000,
                        dict(init=SHIPPED, lr=5e-4, freeze="s8")),
    "s3000-top": ("top-view crops (the camera's colour and depth re-projected straight down; "
                  "scored on top-view test trays)", "s3000", TOP, dict(init=CAMERA, lr=5e-4)),
    "s3000-top-quality": ("graded quality target", "s3000-top", TOP,
                          dict(init=CAMERA, lr=5e-4, target="quality")),
    "s3000-top-shifted3": ("shifted labels 3 times an epoch (`--shifted-repeat 3`: the crops "
                           "whose reference grasp the oracle moved off the stem base)",
                           "s3000-top", TOP, dict(init=CAMERA, lr=5e-4, shifted_repeat=3)),
    "scratch-lrgn": ("from scratch", "r40", R40, dict(lr=1e-3)),
    "scratch-grconvnet": ("GR-ConvNet instead of LRGN", "scratch-lrgn", R40,
                          dict(lr=1e-3, variant="grconvnet")),
}


def tests_of(name: str) -> list[str]:
    """The held-out folders (128, 72, 50, 32 cells) of an arm: those of its crops' view."""
    return TEST_TOP if ARMS[name][2] is TOP else TEST


def run_arm(name: str, out: Path, progress: bool) -> dict:
    """Train (or resume) and score one arm; its study.json when done."""
    lever, ref, data, overrides = ARMS[name]
    run = out / name
    done = run / "study.json"
    if done.is_file():
        return json.loads(done.read_text())
    cfg = replace(PRESETS["cpu"], epochs=EPOCHS, schedule="cosine", val_every=EPOCHS,
                  **overrides)
    resume = (run / "checkpoint.pt").is_file()
    train(data, run, None if resume else cfg, resume=resume, force=not resume,
          progress=progress, max_batches=BATCHES)
    history = json.loads((run / "history.json").read_text())
    detector = GraspDetector(run / "weights.pt")
    tests = {}
    for d in tests_of(name):
        r = evaluate_split(detector, d, "all", progress=False)
        tests[Path(d).name] = {k: r[k] for k in ("accuracy", "accuracy_region", "counts",
                                                 "empty_precision", "empty_recall")}
    result = {"arm": name, "lever": lever, "reference": ref, "data": data,
              "config": json.loads((run / "train_config.json").read_text()),
              "images": sum(h["images"] for h in history),
              "train_minutes": sum(h["seconds"] for h in history) / 60.0,
              "precision": history[-1]["precision"],
              "val_reference": history[-1]["val"]["accuracy"]["0.25"],
              "test": tests}
    write_text_atomic(done, json.dumps(result, indent=2))
    return result


def pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}"


HEADER = ("arm", "lever (against)", "images", "train min", "val ref", "128 ref / region",
          "72 region", "50 region", "32 region", "128 empty P / R")


def row(r: dict) -> tuple:
    t128, t72, t50, t32 = r["test"].values()  # in tests_of's order

    def region(t):
        return pct(t["accuracy_region"]["0.25"])

    return (r["arm"], f"{r['lever']} ({r['reference']})", r["images"],
            f"{r['train_minutes']:.1f} ({r['precision']})", pct(r["val_reference"]),
            f"{pct(t128['accuracy']['0.25'])} / {region(t128)}",
            region(t72), region(t50), region(t32),
            f"{pct(t128['empty_precision'])} / {pct(t128['empty_recall'])}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/study"), help="study folder")
    ap.add_argument("--arms", nargs="+", choices=list(ARMS), default=list(ARMS))
    ap.add_argument("--card", help="rewrite the 'study' section of this Markdown file "
                    "(e.g. models/lrgn/MODEL_CARD.md) with the finished arms")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    missing = [d for name in args.arms for d in ARMS[name][2] + tests_of(name)
               if not Path(d).is_dir()]
    if missing:
        print(f"study: dataset folders missing: {', '.join(sorted(set(missing)))} "
              "(render them with `make data` / `make data-top`)", file=sys.stderr)
        return 2
    for name in args.arms:
        print(" | ".join(str(c) for c in row(run_arm(name, args.out, not args.no_progress))),
              flush=True)
    # The table holds every finished arm of the study folder, run now or in an earlier session.
    done = [name for name in ARMS if (args.out / name / "study.json").is_file()]
    text = table(HEADER, [row(json.loads((args.out / name / "study.json").read_text()))
                          for name in done])
    print(text)
    if args.card:
        write_section(args.card, "study", "\n\n".join([
            provenance(["python", "benchmarks/study_perception.py", "--out", str(args.out),
                        "--arms", *done]), text]))
        print(f"study: {args.card} (section study)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
