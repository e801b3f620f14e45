"""Ship a trained run: copy its weights into models/lrgn/ and write the model card from facts.

    .venv/bin/python -m transplanter.perception.model_card --run RUN --test DIR [--out models/lrgn]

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
from transplanter.perception.detector import load_checkpoint
from transplanter.perception.evaluate import evaluate, format_report


def _dataset_facts(data_dir: Path) -> dict:
    meta_path = data_dir / "dataset.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    rows = (data_dir / "manifest.csv").read_text().splitlines()[1:]
    return {"dir": str(data_dir), "seed": meta.get("seed"), "tray_type": meta.get("tray_type"),
            "cells": len(rows), "trays": len({r.split(",")[1] for r in rows})}


def compact_weights(ckpt: dict) -> dict:
    """The checkpoint with its float32 parameters stored as bfloat16 (half the file: the
    shipped file stays under 50 MB). Inference already runs in bfloat16 on the CPU; the fp32 path
    loads them back into float32 (load_state_dict casts). Batch-norm statistics stay float32."""
    model = {k: v.to(torch.bfloat16) if v.dtype == torch.float32 and "running_" not in k else v
             for k, v in ckpt["model"].items()}
    return {**ckpt, "model": model, "stored_dtype": "bfloat16"}


def write_model_card(run: Path, test_dir: Path, out: Path, speed_repeats: int = 3) -> Path:
    """Copy RUN/weights.pt to OUT/weights.pt, evaluate it on TEST_DIR, write OUT/MODEL_CARD.md
    and OUT/evaluation.json; returns the card's path."""
    weights = run / "weights.pt"
    ckpt = load_checkpoint(weights)
    cfg = json.loads((run / "train_config.json").read_text())
    history = json.loads((run / "history.json").read_text())
    data_dir = Path(ckpt.get("data_dir", "")) if ckpt.get("data_dir") else None
    train_facts = _dataset_facts(data_dir) if data_dir and data_dir.is_dir() else None
    test_facts = _dataset_facts(test_dir)
    if train_facts and train_facts["seed"] is not None and \
            train_facts["seed"] == test_facts["seed"]:
        raise ValueError(f"test dataset {test_dir} has the training seed {test_facts['seed']}")
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "weights.pt") as tmp:
        torch.save(compact_weights(ckpt), tmp)
    result = evaluate(out / "weights.pt", test_dir, "all", speed_repeats, progress=True)
    write_text_atomic(out / "evaluation.json", json.dumps(result, indent=2) + "\n")
    minutes = sum(h["seconds"] for h in history) / 60.0
    val_rows = [
        f"| {h['epoch']} | {h['train_loss']:.4f} | {100 * h['val']['accuracy']['0.25']:.2f}% |"
        for h in history if h.get("val") and h["val"]["accuracy"]["0.25"] is not None
    ]
    lines = [
        "# LRGN weights (transplanter)",
        "",
        "LRGN (Yuan et al., Agronomy 2025, 15(6), 1376) as built in "
        "`transplanter/perception/lrgn.py`, trained on simulated plug-tray cells.",
        "",
        "## Data",
        "",
        f"- Training: `{train_facts['dir']}`, {train_facts['trays']} trays of "
        f"{train_facts['tray_type']} cells, dataset seed {train_facts['seed']}, "
        f"{train_facts['cells']} cells (train/val split by tray, 8:2)."
        if train_facts else "- Training: (dataset folder not recorded in the checkpoint)",
        f"- Held-out test: `{test_facts['dir']}`, {test_facts['trays']} trays of "
        f"{test_facts['tray_type']} cells, dataset seed {test_facts['seed']} (never used for "
        f"training), {test_facts['cells']} cells, all scored.",
        "",
        "## Recipe",
        "",
        f"`transplanter train` with: variant {cfg['variant']}, input {cfg['input_size']} px, "
        f"batch {cfg['batch_size']}, Adam lr {cfg['lr']}, lr x{cfg['lr_gamma']} every "
        f"{cfg['lr_step_epochs']} epochs, {cfg['epochs']} epochs, precision {cfg['precision']}, "
        f"loss weights {cfg['loss']}, seed {cfg['seed']}. Best validation epoch: "
        f"{ckpt.get('epoch')}; empty threshold {ckpt.get('empty_threshold'):.3f} (calibrated "
        "on validation).",
        f"Training time: {minutes:.1f} min over {len(history)} epochs on this machine's CPU.",
        "",
        "| epoch | train loss | val accuracy@0.25 |",
        "|---|---|---|",
        *val_rows,
        "",
        "## Evaluation on the held-out test trays",
        "",
        f"`transplanter evaluate --data {test_dir} --weights {out / 'weights.pt'} --split all`:",
        "",
        "```",
        format_report(result),
        "```",
        "",
        "Accuracy: the rectangle metric of planning/rectangle.py (angle < 30 deg modulo pi, "
        "Jaccard > threshold, jaw = w/2) of the best candidate against the label's reference "
        "grasp; a seedling called empty counts as a miss. The paper's headline: 98.83% at 0.25.",
        "",
    ]
    card = out / "MODEL_CARD.md"
    write_text_atomic(card, "\n".join(lines))
    return card


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, type=Path, help="run folder of `transplanter train`")
    ap.add_argument("--test", required=True, type=Path, help="held-out dataset folder")
    ap.add_argument("--out", type=Path, default=Path("models/lrgn"))
    ap.add_argument("--speed-repeats", type=int, default=3)
    args = ap.parse_args(argv)
    print(write_model_card(args.run, args.test, args.out, args.speed_repeats))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
