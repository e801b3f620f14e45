"""A trained run's weights, compacted, with their facts sheet: what `make weights` ends with.

    .venv/bin/python -m transplanter.perception.model_card --run RUN --test DIR [DIR ...]
        --out OUT

OUT receives weights.pt (RUN/weights.pt with its parameters in bfloat16: compact_weights),
evaluation.json (`transplanter evaluate`'s figures on the held-out folders DIR, every cell of
each, their trays grown from seeds the training set does not use) and FACTS.md, assembled only
from files: the training folders' dataset.json (tray type, seed, trays), RUN/train_config.json
(the recipe), RUN/history.json (epochs, time, validation) and that evaluation. The training
time counts the runs a warm start began from where their folders are at hand (the folder of
the --init weights with its history.json). models/lrgn/MODEL_CARD.md, the shipped weights'
card, is written by hand from such a sheet.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from planning.atomic import atomic_path, write_text_atomic
from transplanter.perception.data import portable_path, source_folders
from transplanter.perception.decoding import WidthCalibration
from transplanter.perception.detector import load_checkpoint
from transplanter.perception.evaluate import evaluate, folder_table, format_report
from transplanter.perception.precision import describe_cpu

SHIPPED_FOLDER = Path(__file__).resolve().parents[2] / "models" / "lrgn"
"""The shipped weights and their hand-written card, which this never writes into."""


def _dataset_facts(data_dir: Path) -> dict:
    meta_path = data_dir / "dataset.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    rows = (data_dir / "manifest.csv").read_text().splitlines()[1:]
    return {"dir": portable_path(data_dir), "seed": meta.get("seed"),
            "tray_type": meta.get("tray_type"), "cells": len(rows),
            "view": meta.get("view", "camera"),
            "trays": len({r.split(",")[1] for r in rows})}


def compact_weights(ckpt: dict) -> dict:
    """The checkpoint with its float32 parameters stored as bfloat16 (half the file: the
    shipped file stays under 50 MB). Inference already runs in bfloat16 on the CPU; the fp32 path
    loads them back into float32 (load_state_dict casts). Batch-norm statistics stay float32."""
    model = {k: v.to(torch.bfloat16) if v.dtype == torch.float32 and "running_" not in k else v
             for k, v in ckpt["model"].items()}
    return {**ckpt, "model": model, "stored_dtype": "bfloat16"}


def _data_dirs(ckpt: dict) -> list[Path]:
    """The training folders a checkpoint records (a list, or one string)."""
    dirs = ckpt.get("data_dir") or []
    return [Path(d) for d in ([dirs] if isinstance(dirs, str) else dirs)]


def _recipe(cfg: dict, data_dirs: list[Path]) -> str:
    """The recipe line of a run's train_config (data_dirs: the folders it trained on, in the
    order given, which folder_repeat follows)."""
    if cfg.get("schedule", "step") == "cosine":
        schedule = f"cosine lr {cfg['lr']} to {cfg.get('lr_min')} (one lr an epoch)"
    elif cfg.get("schedule") == "cosine-batch":
        schedule = f"cosine lr {cfg['lr']} to {cfg.get('lr_min')} across the batches"
    else:
        schedule = f"lr {cfg['lr']} x{cfg['lr_gamma']} every {cfg['lr_step_epochs']} epochs"
    extras = f", warm start from `{cfg['init']}`" if cfg.get("init") else ""
    if cfg.get("target", "region") != "region":
        extras += f", region head trained toward the {cfg['target']} map"
    if cfg.get("freeze"):
        extras += f", backbone fixed up to {cfg['freeze']}"
    if cfg.get("shifted_repeat", 1) > 1:
        extras += (f", each crop with a shifted reference grasp {cfg['shifted_repeat']} times "
                   "an epoch")
    if cfg.get("empty_repeat", 1) > 1:
        extras += f", each crop of an empty cell {cfg['empty_repeat']} times an epoch"
    if cfg.get("folder_repeat"):
        names = [f"`{d}`" for d in source_folders(data_dirs)]
        if len(names) != len(cfg["folder_repeat"]):  # the recorded folders are not here
            names = [f"folder {i + 1}" for i in range(len(cfg["folder_repeat"]))]
        extras += ", crops per epoch " + ", ".join(
            f"{d} x{r}" for d, r in zip(names, cfg["folder_repeat"], strict=True))
    return (f"variant {cfg['variant']}, input {cfg['input_size']} px, batch "
            f"{cfg['batch_size']}, Adam, {schedule}, {cfg['epochs']} epochs, precision "
            f"{cfg['precision']}, loss weights {cfg['loss']}, seed {cfg['seed']}{extras}")


def run_minutes(run: Path, seen: frozenset = frozenset()) -> float | None:
    """Training minutes of RUN (its history.json) and of the runs its warm start began from
    (train_config.json's init, when that weights file lies in a run folder with a history);
    None when the chain leaves the files at hand."""
    try:
        history = json.loads((run / "history.json").read_text())
        cfg = json.loads((run / "train_config.json").read_text())
    except (OSError, ValueError):
        return None
    minutes = sum(h["seconds"] for h in history) / 60.0
    if not cfg.get("init"):
        return minutes
    start = Path(cfg["init"]).parent
    if start.resolve() in seen or start.resolve() == run.resolve():
        return None
    before = run_minutes(start, seen | {run.resolve()})
    return None if before is None else minutes + before


def write_model_card(run: Path, test_dirs: list[Path], out: Path,
                     speed_repeats: int = 3) -> Path:
    """Write OUT/weights.pt, OUT/evaluation.json and OUT/FACTS.md as the module docstring
    says; returns the sheet's path. OUT the shipped folder (models/lrgn), or a held-out folder
    grown from a training folder's seed and tray standard, is a one-line ValueError."""
    if Path(out).resolve() == SHIPPED_FOLDER:
        raise ValueError(f"--out {out} would overwrite the shipped weights: choose another "
                         "folder (e.g. runs/weights)")
    test_dirs = [Path(d) for d in ([test_dirs] if isinstance(test_dirs, (str, Path))
                                   else test_dirs)]
    weights = run / "weights.pt"
    ckpt = load_checkpoint(weights)
    cfg = json.loads((run / "train_config.json").read_text())
    history = json.loads((run / "history.json").read_text())
    train_facts = [_dataset_facts(d) for d in _data_dirs(ckpt) if d.is_dir()]
    all_test = [_dataset_facts(d) for d in test_dirs]
    for f in train_facts:
        for t in all_test:
            if f["seed"] is not None and (f["seed"], f["tray_type"]) == (t["seed"],
                                                                          t["tray_type"]):
                raise ValueError(f"test dataset {t['dir']} has the training seed {f['seed']}")
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "weights.pt") as tmp:
        torch.save(compact_weights(ckpt), tmp)
    result = evaluate(out / "weights.pt", test_dirs, "all", speed_repeats, progress=True)
    write_text_atomic(out / "evaluation.json", json.dumps(result, indent=2) + "\n")
    minutes = sum(h["seconds"] for h in history) / 60.0
    total = run_minutes(run)
    precisions = sorted({h.get("precision", cfg["precision"]) for h in history})
    val_rows = [
        f"| {h['epoch']} | {h['train_loss']:.4f} | {100 * h['val']['accuracy']['0.25']:.2f}% "
        f"| {100 * (h['val'].get('accuracy_region', {}).get('0.25') or 0):.2f}% |"
        for h in history if h.get("val") and h["val"]["accuracy"]["0.25"] is not None
    ]
    train_lines = [
        f"- Training: `{f['dir']}`, {f['trays']} trays of {f['tray_type']} cells, dataset seed "
        f"{f['seed']}, {f['cells']} cells, {f['view']}-view crops (train/val split by tray, "
        "8:2)." for f in train_facts
    ] or ["- Training: (dataset folders not found)"]
    lines = [
        "# LRGN weights: facts of a training run",
        "",
        "LRGN (Yuan et al., Agronomy 2025, 15(6), 1376) as built in "
        "`transplanter/perception/lrgn.py`, trained on simulated plug-tray cells.",
        "",
        "## Data",
        "",
        *train_lines,
        *[f"- Held-out test: `{t['dir']}`, {t['trays']} trays of {t['tray_type']} cells, "
          f"dataset seed {t['seed']} (never used for training), {t['cells']} cells, "
          f"{t['view']}-view crops, all scored." for t in all_test],
        "",
        "## Recipe",
        "",
        f"`transplanter train` with: {_recipe(cfg, _data_dirs(ckpt))}. Best validation epoch: "
        f"{ckpt.get('epoch')}; empty threshold {ckpt.get('empty_threshold'):.3f} (calibrated "
        "on validation); openings " + _width_line(ckpt) + ".",
        f"Training time: {minutes:.1f} min over {len(history)} epochs of this run "
        f"(ran in {', '.join(precisions)} on a CPU with {describe_cpu()}); with the runs it "
        "began from: "
        + ("unknown (their run folders are not at hand)" if total is None
           else f"{total:.1f} min") + ".",
        "",
        "| epoch | train loss | val accuracy@0.25 (reference) | (region) |",
        "|---|---|---|---|",
        *val_rows,
        "",
        "## Evaluation on the held-out test trays",
        "",
        folder_table(result),
        "",
        "`transplanter evaluate --weights " + portable_path(out / "weights.pt") + " --data "
        + " ".join(t["dir"] for t in all_test) + "`:",
        "",
        "```",
        format_report(result),
        "```",
        "",
        "Accuracy: the rectangle metric of planning/rectangle.py (angle < 30 deg modulo pi, "
        "Jaccard > threshold, jaw = w/2) of the best candidate against the label's reference "
        "grasp (reference), or against any grasp of the label's region (region, the paper's "
        "pixel-level reading); a seedling called empty counts as a miss. The paper's "
        "headline: 98.83% at 0.25.",
        "",
    ]
    sheet = out / "FACTS.md"
    write_text_atomic(sheet, "\n".join(lines))
    return sheet


def _width_line(ckpt: dict) -> str:
    """The card's words for a checkpoint's width calibration."""
    width = WidthCalibration.from_dict(ckpt.get("width_calibration"))
    if width is None:
        return "raw (no width calibration)"
    return (f"calibrated on validation, by crop side ({width.describe()}; "
            "perception/detector.py)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, type=Path, help="run folder of `transplanter train`")
    ap.add_argument("--test", required=True, type=Path, nargs="+",
                    help="held-out dataset folders (the first is reported in full)")
    ap.add_argument("--out", required=True, type=Path,
                    help="folder for weights.pt, evaluation.json and FACTS.md")
    ap.add_argument("--speed-repeats", type=int, default=3)
    args = ap.parse_args(argv)
    try:
        print(write_model_card(args.run, args.test, args.out, args.speed_repeats))
    except ValueError as e:
        ap.exit(2, f"model_card: error: {e}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
