"""LRGN's accuracy on held-out dataset folders, under both protocols, for one or more weights.

    .venv/bin/python benchmarks/bench_heldout.py --weights models/lrgn/weights.pt [OTHER ...]
        --data data/test-128-r40 data/test-72-r40 data/test-50-r40 data/test-32-r40 [--flips]
        [--flips-only] [--raw-width] [--sigma-input-px S] [--one-pass]

One row per weights and folder: the tray type, seedlings, accuracy at Jaccard 0.25 and 0.40
against the label's reference grasp and against any grasp of its region (the paper's
pixel-level reading; perception/evaluate.py), edge-cell accuracy and the empty-cell precision
and recall, and with two or more folders a row "all" of their seedlings and cells together
(accuracies weighted by seedlings, empty calls counted together); "clear": the seedlings whose
best candidate is collision-free on the ground truth (each tray grown again from its seed and
the grasp tested by the oracle's blade test, sim.truth), "region 0.25 + clear": a region hit
that is also collision-free. Every cell of each folder
is scored (held-out folders are grown from seeds no training used). With --flips each weights
file is scored a second time with its maps averaged over each crop's four flips
(GraspDetector flips; the rows marked "flips", or "flips, single-pass constants" for weights
that carry no constants calibrated on flips: `transplanter calibrate --flips`), with
--flips-only with flip averaging only; with --raw-width once more without the
weights' width calibration (the rows marked "raw width"); with --one-pass, weights trained
with a fine pass (`train --zoom`) once more decoded in their first pass alone ("one pass").
Each weights file is scored on the folders of the view it was trained on (camera or top-view
crops: `transplanter dataset --view`), so one run compares weights of both views on the same
trays.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from results_page import provenance, table, write_section  # noqa: E402

from sim.truth import best_grasps_clear  # noqa: E402
from transplanter.perception.data import dataset_view  # noqa: E402
from transplanter.perception.detector import GraspDetector, checkpoint_zoom  # noqa: E402
from transplanter.perception.detector import load_checkpoint as detector_checkpoint  # noqa: E402
from transplanter.perception.evaluate import evaluate_split  # noqa: E402

HEADER = ("weights", "tray", "seedlings", "ref 0.25", "ref 0.40", "region 0.25", "region 0.40",
          "edge (ref / region)", "off-centre (ref / region)", "empty P", "empty R", "clear",
          "region 0.25 + clear")
GROUPS = ("edge", "off_centre")
"""evaluate.score_detections' seedling groups with accuracies of their own: the stems within
data.EDGE_MM of a wall, and the others data.OFF_CENTRE_MM or more from the cell's centre."""


def pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def row(weights: str, data: Path, r: dict) -> tuple:
    meta = data / "dataset.json"
    tray = json.loads(meta.read_text()).get("tray_type", "?") if meta.is_file() else "?"
    tray = f"{tray} ({dataset_view(data)} view)"
    a, g = r["accuracy"], r["accuracy_region"]
    return (weights, tray, r["counts"]["seedlings"], pct(a["0.25"]), pct(a["0.40"]),
            pct(g["0.25"]), pct(g["0.40"]),
            *(both(r.get(f"{k}_accuracy"), r.get(f"{k}_accuracy_region")) for k in GROUPS),
            pct(r["empty_precision"]), pct(r["empty_recall"]), pct(r.get("truth_clear")),
            pct(r.get("truth_clear_region")))


def both(ref, region) -> str:
    """A group's two accuracies in one cell, "ref / region"."""
    return "n/a" if ref is None else f"{100 * ref:.1f} / {100 * region:.1f} %"


def pooled(weights: str, results: list[dict]) -> tuple:
    """The row of every seedling and cell of several folders' results (evaluate_split) at
    once: accuracies weighted by their seedlings, the empty calls counted together."""
    n = sum(r["counts"]["seedlings"] for r in results)

    def mean(key, t=None):
        if not n or any(r.get(key) is None for r in results):
            return None
        return sum((r[key] if t is None else r[key][t]) * r["counts"]["seedlings"]
                   for r in results) / n

    def count(key):
        return sum(r["counts"][key] for r in results)

    def group(key):
        m = sum(r["counts"].get(key, 0) for r in results)
        if not m:
            return "n/a"
        ok = [sum((r.get(f"{key}_accuracy{s}") or 0.0) * r["counts"].get(key, 0)
                  for r in results) / m for s in ("", "_region")]
        return both(*ok)

    found = count("empty_found")
    return (weights, "all", n, pct(mean("accuracy", "0.25")), pct(mean("accuracy", "0.40")),
            pct(mean("accuracy_region", "0.25")), pct(mean("accuracy_region", "0.40")),
            *(group(k) for k in GROUPS),
            pct(found / count("called_empty") if count("called_empty") else None),
            pct(found / count("empty") if count("empty") else None),
            pct(mean("truth_clear")), pct(mean("truth_clear_region")))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", nargs="+", required=True, help="weights files or shard folders")
    ap.add_argument("--data", nargs="+", required=True, type=Path, help="held-out folders")
    ap.add_argument("--flips", action="store_true",
                    help="also score each weights file with flip averaging")
    ap.add_argument("--flips-only", action="store_true",
                    help="score each weights file with flip averaging only (the single-pass "
                    "rows left out)")
    ap.add_argument("--raw-width", action="store_true",
                    help="also score each weights file without its width calibration (the "
                    "network's own openings; rows marked \"raw width\")")
    ap.add_argument("--one-pass", action="store_true",
                    help="also score weights trained with a fine pass (train --zoom) in their "
                    "first pass alone (rows marked \"one pass\")")
    ap.add_argument("--sigma-input-px", type=float,
                    help="smooth the region map by this sigma (network input px) instead of the "
                    "weights' (GraspDetector sigma_input_px; 0.73 is what the detector used "
                    "before SIGMA_INPUT_PX)")
    ap.add_argument("--input-size", type=int,
                    help="resize the crops to this many px instead of the size the weights were "
                    "trained at (the network is fully convolutional)")
    ap.add_argument("--results", help="rewrite the 'heldout' section of this results page")
    args = ap.parse_args(argv)
    rows = []
    for w in args.weights:
        passes = (True,) if args.flips_only else (False, True) if args.flips else (False,)
        for flips, raw, one in [(f, r, o) for f in passes
                                for r in ((False, True) if args.raw_width else (False,))
                                for o in ((False, True) if args.one_pass else (False,))]:
            try:
                detector = GraspDetector(w, flips=flips, input_size=args.input_size,
                                         width_calibration=not raw,
                                         sigma_input_px=args.sigma_input_px, zoom=not one)
            except ValueError as e:
                print(f"bench_heldout: {e}", file=sys.stderr)
                return 2
            if one and not checkpoint_zoom(detector_checkpoint(w)):
                continue  # one pass already: no second row
            name = w + ((" (flips)" if detector.decoding == "flips" else
                         " (flips, single-pass constants)") if flips else "") + (
                " (raw width)" if raw else "")
            if one:
                name += " (one pass)"
            if args.input_size is not None:
                name += f" (input {args.input_size} px)"
            if args.sigma_input_px is not None:
                name += f" (sigma {args.sigma_input_px:g} px)"
            mine = [d for d in args.data if dataset_view(d) == detector.view]
            if not mine:
                print(f"bench_heldout: {w} was trained on {detector.view}-view crops and no "
                      "--data folder holds them", file=sys.stderr)
                return 2
            results = []
            for d in mine:
                results.append(evaluate_split(detector, d, "all", progress=False,
                                              truth=best_grasps_clear))
                if results[-1].get("truth_note"):
                    print(f"bench_heldout: {results[-1]['truth_note']}", file=sys.stderr)
                rows.append(row(name, d, results[-1]))
                print(" | ".join(str(c) for c in rows[-1]), flush=True)
            if len(results) > 1:
                rows.append(pooled(name, results))
    text = table(HEADER, rows)
    print(text)
    if args.results:
        write_section(args.results, "heldout", "\n\n".join([
            provenance(["python", "benchmarks/bench_heldout.py", "--weights", *args.weights,
                        "--data", *map(str, args.data), *(["--flips"] if args.flips else []),
                        *(["--flips-only"] if args.flips_only else []),
                        *(["--raw-width"] if args.raw_width else []),
                        *(["--sigma-input-px", str(args.sigma_input_px)]
                          if args.sigma_input_px is not None else []),
                        *(["--input-size", str(args.input_size)] if args.input_size else [])]),
            text]))
        print(f"results: {args.results} (section heldout)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
