"""Ship a trained run: copy its weights into models/lrgn/ and write the model card from facts.

    .venv/bin/python -m transplanter.perception.model_card --run RUN --test DIR [DIR ...]
        [--out models/lrgn] [--prior-minutes M]

The card is assembled only from files: the training dataset's dataset.json (tray type, seed,
trays), RUN/train_config.json (the recipe), RUN/history.json (epochs, time, validation) and a
fresh `evaluate` of the weights on the held-out test dataset DIR (all its cells, every tray grown
from a seed the training set does not use).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from planning.atomic import atomic_path, write_text_atomic
from transplanter.perception.data import OFF_CENTRE_MM, source_folders
from transplanter.perception.detector import GraspDetector, WidthCalibration, load_checkpoint
from transplanter.perception.evaluate import evaluate, evaluate_split, format_report
from transplanter.perception.precision import describe_cpu
from transplanter.perception.train import portable_path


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
    """The training folders a checkpoint records (one string in older checkpoints)."""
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
    if cfg.get("window", 1.0) < 1.0:
        extras += f", the centred {cfg['window']:g} of each crop's side (window)"
    if cfg.get("zoom", 0.0):
        extras += (f", coarse to fine (zoom {cfg['zoom']:g}: {cfg.get('zoom_share', 0.5):g} of "
                   f"the crops seen as the square of that fraction of their side centred at the "
                   f"stem base, moved by {cfg.get('zoom_jitter_mm', 1.5):g} mm)")
    if cfg.get("freeze"):
        extras += f", backbone fixed up to {cfg['freeze']}"
    if cfg.get("shifted_repeat", 1) > 1:
        extras += (f", each crop with a shifted reference grasp {cfg['shifted_repeat']} times "
                   "an epoch")
    if cfg.get("empty_repeat", 1) > 1:
        extras += f", each crop of an empty cell {cfg['empty_repeat']} times an epoch"
    if cfg.get("offset_repeat", 1) > 1:
        extras += (f", each crop whose stem base stands {OFF_CENTRE_MM:g} mm or more from its "
                   f"cell's centre {cfg['offset_repeat']} times an epoch")
    if cfg.get("folder_repeat"):
        names = [f"`{d}`" for d in source_folders(data_dirs)]
        if len(names) != len(cfg["folder_repeat"]):  # the recorded folders are not here
            names = [f"folder {i + 1}" for i in range(len(cfg["folder_repeat"]))]
        extras += ", crops per epoch " + ", ".join(
            f"{d} x{r}" for d, r in zip(names, cfg["folder_repeat"], strict=True))
    return (f"variant {cfg['variant']}, input {cfg['input_size']} px, batch "
            f"{cfg['batch_size']}, Adam, {schedule}, {cfg['epochs']} epochs, precision "
            f"{cfg['precision']}, loss weights {cfg['loss']}, seed {cfg['seed']}{extras}")


def _heldout_row(facts: dict, r: dict) -> str:
    a, g = r["accuracy"], r["accuracy_region"]

    def pct(x):
        return "n/a" if x is None else f"{100 * x:.2f}%"

    return (f"| `{facts['dir']}` | {facts['tray_type']} | {r['counts']['seedlings']} | "
            f"{pct(a['0.25'])} | {pct(g['0.25'])} | {pct(a['0.40'])} | {pct(g['0.40'])} | "
            f"{pct(r['empty_precision'])} | {pct(r['empty_recall'])} |")


def write_model_card(run: Path, test_dirs: list[Path], out: Path, speed_repeats: int = 3,
                     prior_minutes: float | None = None) -> Path:
    """Copy RUN/weights.pt to OUT/weights.pt, evaluate it on every held-out folder (the first
    in full, with speed), write OUT/MODEL_CARD.md and OUT/evaluation.json (the first folder's
    figures, and "held_out": every folder's); returns the card's path. prior_minutes: the
    training time of the weights a warm-started run began from (0 for a run from scratch)."""
    test_dirs = [Path(d) for d in ([test_dirs] if isinstance(test_dirs, (str, Path))
                                   else test_dirs)]
    test_dir = test_dirs[0]
    weights = run / "weights.pt"
    ckpt = load_checkpoint(weights)
    cfg = json.loads((run / "train_config.json").read_text())
    history = json.loads((run / "history.json").read_text())
    train_facts = [_dataset_facts(d) for d in _data_dirs(ckpt) if d.is_dir()]
    all_test = [_dataset_facts(d) for d in test_dirs]
    test_facts = all_test[0]
    for f in train_facts:
        for t in all_test:
            if f["seed"] is not None and (f["seed"], f["tray_type"]) == (t["seed"],
                                                                          t["tray_type"]):
                raise ValueError(f"test dataset {t['dir']} has the training seed {f['seed']}")
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "weights.pt") as tmp:
        torch.save(compact_weights(ckpt), tmp)
    result = evaluate(out / "weights.pt", test_dir, "all", speed_repeats, progress=True)
    detector = GraspDetector(out / "weights.pt")
    held = {test_facts["dir"]: result, **{
        f["dir"]: evaluate_split(detector, d, "all", progress=True)
        for f, d in zip(all_test[1:], test_dirs[1:], strict=True)}}
    result["held_out"] = {k: {key: v[key] for key in ("accuracy", "accuracy_region", "counts",
                                                       "empty_precision", "empty_recall")}
                          for k, v in held.items()}
    write_text_atomic(out / "evaluation.json", json.dumps(result, indent=2) + "\n")
    minutes = sum(h["seconds"] for h in history) / 60.0
    if prior_minutes is None and not cfg.get("init"):
        prior_minutes = 0.0
    total = ("unknown (the warm start's own time is in its card)" if prior_minutes is None
             else f"{minutes + prior_minutes:.1f} min")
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
        "# LRGN weights (transplanter)",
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
        f"(ran in {', '.join(precisions)} on a CPU with {describe_cpu()}); in all, from "
        f"scratch: {total}.",
        "",
        "| epoch | train loss | val accuracy@0.25 (reference) | (region) |",
        "|---|---|---|---|",
        *val_rows,
        "",
        "## Evaluation on the held-out test trays",
        "",
        "| held-out folder | tray | seedlings | reference 0.25 | region 0.25 | reference 0.40 "
        "| region 0.40 | empty precision | empty recall |",
        "|---|---|---|---|---|---|---|---|---|",
        *[_heldout_row(t, held[t["dir"]]) for t in all_test],
        "",
        f"`transplanter evaluate --data {test_facts['dir']} --weights "
        f"{portable_path(out / 'weights.pt')}` (the folder is scored whole):",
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
    card = out / "MODEL_CARD.md"
    write_text_atomic(card, "\n".join(lines))
    return card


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
    ap.add_argument("--out", type=Path, default=Path("models/lrgn"))
    ap.add_argument("--speed-repeats", type=int, default=3)
    ap.add_argument("--prior-minutes", type=float, default=None,
                    help="training time (min) of the weights a warm-started run began from")
    args = ap.parse_args(argv)
    print(write_model_card(args.run, args.test, args.out, args.speed_repeats,
                           args.prior_minutes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
