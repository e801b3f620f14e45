"""Evaluation of a detector (decoding.Detector: torch or ONNX) on a dataset split: the paper's
Table 4 metrics and more.

* Two protocols, both at t = 0.25 / 0.30 / 0.35 / 0.40, by the rectangle metric of
  planning.rectangle (angle within 30 degrees modulo pi, Jaccard index strictly above t):
  - accuracy[t] ("reference", strict): the fraction of non-empty cells whose best candidate
    matches the label's one reference grasp (u, v, phi, w) in crop pixels (the oracle's grasp),
    or one of `grasps` (N, 4) where a label has them (Cornell);
  - accuracy_region[t] ("region", the paper's pixel-level reading): the best candidate matches
    ANY grasp the label holds: the reference or the grasp of any pixel of its region (that
    pixel as centre, with the region's angle and width there), where the label's region is
    collision-free (region_clear; sim.labels); elsewhere the reference alone.
  A non-empty cell that the detector calls empty counts as a failure in both.
* edge_accuracy (edge_accuracy_region): the same at 0.25 on the edge seedlings, whose stem
  base stands within data.EDGE_MM (5 mm) of a cell wall (data.is_edge);
  off_centre_accuracy (off_centre_accuracy_region): on the other seedlings whose stem base
  stands data.OFF_CENTRE_MM (3 mm) or more from the cell's centre (data.centre_offset_mm),
  where the network's point is pulled toward the centre.
* empty_precision / empty_recall: of the cells called empty, the fraction that are; of the
  empty cells, the fraction called empty (None when there is nothing to divide by). A cell is
  called empty when its peak region probability is below the weights' empty_threshold, which
  training calibrates on its validation split (calibrate_empty_threshold).
* truth_clear (with a truth check: sim.truth, handed in by the caller): the fraction of
  non-empty cells whose best candidate is collision-free on the ground truth, the tray grown
  again from its recorded seed and the grasp tested by the oracle's own blade test (leaf and
  stem clearance, the cell's walls); truth_clear_region: both that and a region hit at 0.25.
  The rectangle metric accepts a grasp that overlaps a labelled one enough, which may still put
  a finger on a leaf; this is what the full system's verifier would find.
* Openings: the weights' width calibration (decoding.WidthCalibration) applies at each crop's
  side, read from its label's crop_frame; calibrate_width makes one from a validation split.
* params, flops (FlopCounterMode, one 350 x 350 crop, None for a network whose input sides
  must be multiples of 4, GG-CNN2 and GR-ConvNet; a multiply-add is 2 FLOPs) and
  images_per_s (full detect() calls at batch 1 and 16, fp32 and bf16, median of repeats);
  for an ONNX file (onnx_model) no parameter or FLOP count, and onnxruntime's speed: its
  evaluation imports no torch.
* Several folders (e.g. the held-out trays of each tray standard): every figure above over
  all their cells at once, and each folder's own in "held_out".
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from planning.grasp import angle_distance
from planning.rectangle import ANGLE_THRESHOLD, PAPER_THRESHOLDS, max_jaccard
from transplanter.perception.data import (
    EDGE_MM,
    OFF_CENTRE_MM,
    centre_offset_mm,
    dataset_tray_type,
    dataset_view,
    has_labels,
    is_edge,
    load_image,
    load_label,
    portable_path,
    read_manifest,
)
from transplanter.perception.decoding import (
    Detection,
    Detector,
    WidthCalibration,
    crop_side_mm,
    width_factors,
)
from transplanter.perception.onnx_model import OnnxDetector, open_detector


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


PROTOCOLS = ("reference", "region")
"""The two accuracy protocols (module docstring): key suffixes "" and "_region"."""

PROTOCOL_LABELS = {
    "physical": "the oracle's collision-free grasp at the stem base (what the machine needs)",
    "paper": "the paper's labels drawn from the image: crown, cotyledon tips, a near-constant "
             "opening (its 98.83 % is on these terms)",
}
"""The label protocols evaluate scores (planning.label_file.LABEL_SETS), each named for what
it measures."""


def reference_truths(label: dict) -> np.ndarray:
    """(N, 4) the label's reference grasps (u, v, phi, w) in crop px (Cornell: all of them)."""
    truths = np.asarray(label["grasps"] if "grasps" in label else label["grasp"],
                        dtype=float).reshape(-1, 4)
    return truths[np.isfinite(truths).all(axis=1)]


def region_truths(label: dict) -> np.ndarray:
    """(N, 4) every grasp the label holds: the reference grasps and, for each region pixel
    (u, v), the grasp (u, v, angle, width) read there (a label without a region, or whose
    region is not collision-free, region_clear False: the reference grasps)."""
    if "region" not in label or not bool(label.get("region_clear", True)):
        return reference_truths(label)
    v, u = np.nonzero(np.asarray(label["region"], dtype=bool))
    dense = np.stack([u, v, label["angle"][v, u], label["width"][v, u]], axis=1).astype(float)
    return np.concatenate([reference_truths(label), dense[np.isfinite(dense).all(axis=1)]])


def best_jaccard(pred, truths: np.ndarray) -> float:
    """max_jaccard of pred over the truths (N, 4), skipping those whose rectangles cannot
    meet (centres farther apart than the two half-diagonals, at jaw = w / 2) or whose angle is
    off by 30 degrees or more."""
    if len(truths) == 0:
        return 0.0
    reach = 0.5 * np.hypot(1.0, 0.5) * (abs(pred[3]) + np.abs(truths[:, 3]))
    near = np.hypot(truths[:, 0] - pred[0], truths[:, 1] - pred[1]) < reach
    near &= np.array([angle_distance(pred[2], a) for a in truths[:, 2]]) < ANGLE_THRESHOLD
    return max_jaccard(pred, [tuple(t) for t in truths[near]])


def score_detections(detections, labels: Iterable[dict], empties: Iterable[bool],
                     thresholds=PAPER_THRESHOLDS, clear: Iterable[bool | None] | None = None
                     ) -> dict:
    """Accuracy under both protocols, edge accuracy and empty precision/recall of detections
    against labels (load_label dicts) and the manifest's empty flags; with `clear` (one entry
    a cell: whether its best candidate is collision-free on the ground truth, None where it
    has none: `best_grasps`, sim.truth) also truth_clear and truth_clear_region; see the
    module docstring."""
    correct = {p: {t: 0 for t in thresholds} for p in PROTOCOLS}
    group_ok = {g: {p: 0 for p in PROTOCOLS} for g in ("edge", "off_centre")}
    group_n = {g: 0 for g in group_ok}
    n_full = 0
    tp = called_empty = n_empty = 0
    n_clear = n_clear_region = 0
    detections = list(detections)
    checked = clear is not None
    clear = [None] * len(detections) if clear is None else list(clear)
    for det, label, empty, ok in zip(detections, labels, empties, clear, strict=True):
        called_empty += det.empty
        if empty:
            n_empty += 1
            tp += det.empty
            continue
        n_full += 1
        group = ("edge" if is_edge(label) else
                 "off_centre" if centre_offset_mm(label) >= OFF_CENTRE_MM else None)
        if group is not None:
            group_n[group] += 1
        found = not det.empty and det.best is not None
        mj = {}
        for p, truths in (("reference", reference_truths), ("region", region_truths)):
            mj[p] = best_jaccard(det.best.grasp, truths(label)) if found else 0.0
            for t in thresholds:
                correct[p][t] += bool(mj[p] > t)
            if group is not None:
                group_ok[group][p] += bool(mj[p] > thresholds[0])
        n_clear += bool(found and ok)
        n_clear_region += bool(found and ok and mj["region"] > thresholds[0])
    return {
        "accuracy": {f"{t:.2f}": _ratio(correct["reference"][t], n_full) for t in thresholds},
        "accuracy_region": {f"{t:.2f}": _ratio(correct["region"][t], n_full)
                            for t in thresholds},
        **{f"{g}_accuracy{suffix}": _ratio(group_ok[g][p], group_n[g])
           for g in group_ok for p, suffix in (("reference", ""), ("region", "_region"))},
        "empty_precision": _ratio(tp, called_empty),
        "empty_recall": _ratio(tp, n_empty),
        "truth_clear": _ratio(n_clear, n_full) if checked else None,
        "truth_clear_region": _ratio(n_clear_region, n_full) if checked else None,
        "counts": {"cells": n_full + n_empty, "seedlings": n_full, **group_n,
                   "empty": n_empty, "called_empty": called_empty, "empty_found": tp},
    }


def best_grasps(detections) -> list:
    """Each detection's best candidate's grasp (u, v, phi, w), None where it calls the cell
    empty or has no candidate: what a truth check (sim.truth.best_grasps_clear) tests."""
    return [None if d.empty or d.best is None else d.best.grasp for d in detections]


def detect_split(detector: Detector, data_dir, split: str = "val",
                 batch_size: int = 16, progress: bool = True, labels: str = "physical"):
    """Detections, labels (load_label dicts of label set `labels`) and manifest empty flags of
    every cell of a split."""
    samples = read_manifest(data_dir, split)
    if not samples:
        raise ValueError(f"{data_dir}: no samples in split {split!r}")
    view = dataset_view(data_dir)
    if view != detector.view:
        raise ValueError(f"{data_dir} holds {view}-view crops but the weights were trained on "
                         f"{detector.view}-view crops: render it with `transplanter dataset "
                         f"--view {detector.view}`")
    detections, dicts = [], []
    bar = tqdm(total=len(samples), desc=f"evaluate {split}", unit="img", disable=not progress,
               leave=False)
    for i in range(0, len(samples), batch_size):
        chunk = samples[i:i + batch_size]
        crops = np.stack([load_image(s.image) for s in chunk])
        part = [load_label(s.label, labels=labels) for s in chunk]
        detections += detector.detect(crops, label_sides_mm(part))
        dicts += part
        bar.update(len(chunk))
    bar.close()
    return detections, dicts, [s.empty for s in samples]


def detect_splits(detector: Detector, data_dirs, split: str = "val",
                  progress: bool = True, labels: str = "physical"):
    """detect_split over several folders, joined: detections, labels and empty flags."""
    dets, labels_out, empties = [], [], []
    for d in data_dirs:
        part = detect_split(detector, d, split, progress=progress, labels=labels)
        dets, labels_out, empties = dets + part[0], labels_out + part[1], empties + part[2]
    return dets, labels_out, empties


def split_labels(data_dir, split: str, labels: str) -> list[dict]:
    """The load_label dicts of label set `labels` of every cell of a split, in manifest order."""
    return [load_label(s.label, labels=labels) for s in read_manifest(data_dir, split)]


def label_sides_mm(labels: list[dict]) -> list[float] | None:
    """Each label's crop side (mm, from its crop_frame); None when a label has no frame
    (Cornell)."""
    if not all(label.get("crop_frame") is not None for label in labels):
        return None
    return [crop_side_mm(label["crop_frame"]) for label in labels]


WIDTH_MIN_SEEDLINGS = 10
"""Fewest matched seedlings a crop side needs for calibrate_width to give it a factor."""

WIDTH_SIDE_GAP_MM = 2.0
"""Crop sides closer than this (mm) are one tray standard to calibrate_width."""


def calibrate_width(detections: list[Detection], labels: list[dict],
                    sides_mm: list[float]) -> WidthCalibration | None:
    """A WidthCalibration from raw detections (decoded without one) of a validation split: the
    crops are grouped by side (sides within WIDTH_SIDE_GAP_MM of the next are one group, one
    tray standard), and a group's factor is the median label / predicted opening over its
    seedlings whose best candidate is where the reference grasp is (centre within half the
    label's opening, angle within the metric's 30 degrees), so that the ratio compares the
    openings of the same grasp (whatever the empty threshold says: it is calibrated beside this).
    Groups with fewer than WIDTH_MIN_SEEDLINGS such seedlings get no factor of their own (their
    sides are then interpolated from their neighbours'); None when no group has enough."""
    rows = []
    for det, label, side in zip(detections, labels, sides_mm, strict=True):
        truth = reference_truths(label)
        if det.best is None or len(truth) == 0:  # empty-called crops keep their candidates
            continue
        u, v, phi, w = det.best.grasp
        tu, tv, tphi, tw = truth[0]
        if (w > 0 and tw > 0 and math.hypot(u - tu, v - tv) < 0.5 * tw
                and angle_distance(phi, tphi) < ANGLE_THRESHOLD):
            rows.append((float(side), tw / w))
    rows.sort()
    groups: list[list[tuple[float, float]]] = []
    for row in rows:
        if groups and row[0] - groups[-1][-1][0] < WIDTH_SIDE_GAP_MM:
            groups[-1].append(row)
        else:
            groups.append([row])
    kept = [g for g in groups if len(g) >= WIDTH_MIN_SEEDLINGS]
    if not kept:
        return None
    return WidthCalibration(tuple(float(np.median([r[0] for r in g])) for g in kept),
                            tuple(float(np.median([r[1] for r in g])) for g in kept),
                            tuple(len(g) for g in kept))


def with_width_calibration(detections: list[Detection], sides_mm,
                           calibration: WidthCalibration | None) -> list[Detection]:
    """Raw detections with `calibration` applied at the crop sides sides_mm, as a detector
    holding it decodes them (unchanged when either is None)."""
    if calibration is None or sides_mm is None:
        return list(detections)
    factors = width_factors(calibration, len(detections), sides_mm)
    return [replace(d, candidates=tuple(replace(c, w=c.w * float(f)) for c in d.candidates))
            for d, f in zip(detections, factors, strict=True)]


TruthCheck = Callable[..., list]
"""(data_dir, samples, labels, grasps) -> one bool or None a cell: whether each best grasp
(`best_grasps`) is collision-free on the ground truth (sim.truth.best_grasps_clear; this
package imports no simulator, so the caller hands it in). ValueError: it cannot be checked."""


def truth_check(truth: TruthCheck | None, data_dir, split: str, labels: list[dict],
                detections) -> tuple[list | None, str | None]:
    """(each cell's truth_clear entry, None) from `truth` (see TruthCheck), or (None, why it
    could not be checked); (None, None) without a truth check."""
    if truth is None:
        return None, None
    try:
        return truth(data_dir, read_manifest(data_dir, split), labels,
                     best_grasps(detections)), None
    except ValueError as e:
        return None, str(e)


def evaluate_split(detector: Detector, data_dir, split: str = "val",
                   batch_size: int = 16, progress: bool = True,
                   truth: TruthCheck | None = None) -> dict:
    """score_detections over every cell of a split of a dataset folder; with `truth`, also
    the ground-truth figures (truth_clear, truth_clear_region), or "truth_note" saying why
    they could not be had (evaluate_folders of the one folder)."""
    return evaluate_folders(detector, [data_dir], split, batch_size, progress, truth)


def evaluate_folders(detector: Detector, data_dirs, split: str | None = "val",
                     batch_size: int = 16, progress: bool = True,
                     truth: TruthCheck | None = None,
                     protocols: tuple[str, ...] = ("physical",)) -> dict:
    """evaluate_split over the cells of several folders at once (split None: each folder's
    val split where it has one, else all of its cells), and in "held_out" each folder's own
    (by its portable path: its "split", "tray_type" and score_detections' figures). The truth
    figures of all the folders are None when one of them could not be checked. protocols: the
    label sets scored (PROTOCOL_LABELS), one detection each crop: the first's figures are the
    result's own, named by "protocol"; each further one's whole result is in
    "protocols"[name]."""
    parts: dict[str, list] = {p: [] for p in protocols}
    held: dict[str, dict] = {p: {} for p in protocols}
    for d in data_dirs:
        s = split or ("val" if read_manifest(d, "val") else "all")
        detections, labels, empties = detect_split(detector, d, s, batch_size, progress,
                                                   protocols[0])
        clear, note = truth_check(truth, d, s, labels, detections)
        for p in protocols:
            labs = labels if p == protocols[0] else split_labels(d, s, p)
            r = score_detections(detections, labs, empties, clear=clear)
            if note is not None:
                r["truth_note"] = note
            held[p][portable_path(d)] = {"split": s, "tray_type": dataset_tray_type(d), **r}
            parts[p].append((detections, labs, empties, clear, note))
    results = {p: _joined(parts[p], held[p]) for p in protocols}
    result = results[protocols[0]]
    result["protocol"] = protocols[0]
    result["protocols"] = {p: {**results[p], "protocol": p} for p in protocols[1:]}
    return result


def _joined(parts: list, held: dict) -> dict:
    """evaluate_folders' result of one protocol from its folders' parts and held-out dicts."""
    if len(parts) == 1:
        result = {k: v for k, v in next(iter(held.values())).items() if k != "tray_type"}
    else:
        checked = all(p[3] is not None for p in parts)
        result = score_detections(*(sum((list(p[i]) for p in parts), []) for i in range(3)),
                                  clear=sum((p[3] for p in parts), []) if checked else None)
        notes = [f"{d}: {p[4]}" for d, p in zip(held, parts, strict=True) if p[4]]
        if notes:
            result["truth_note"] = "; ".join(notes)
        result["split"] = "/".join(sorted({h["split"] for h in held.values()}))
    result["held_out"] = held
    return result


def with_empty_threshold(detections: list[Detection], threshold: float) -> list[Detection]:
    """The detections re-decided with another empty threshold (on the peak probability)."""
    return [replace(d, empty=(1.0 - d.empty_score) < threshold) for d in detections]


def calibrate_empty_threshold(detections: list[Detection], empties: list[bool]) -> float:
    """The peak-probability threshold that classifies the most cells correctly as empty or not
    (midway in the widest gap among the best); 0.5 when the split has a single class."""
    peaks = np.array([1.0 - d.empty_score for d in detections])
    empty = np.asarray(empties, dtype=bool)
    if empty.all() or not empty.any():
        return 0.5
    cuts = np.unique(np.concatenate([[0.0], peaks, [1.0 + 1e-9]]))
    mids = (cuts[:-1] + cuts[1:]) / 2.0
    right = np.array([np.sum((peaks < t) == empty) for t in mids])
    best = np.flatnonzero(right == right.max())
    gaps = cuts[best + 1] - cuts[best]
    return float(mids[best[np.argmax(gaps)]])


def calibrated_validation(detections: list[Detection], labels: list[dict],
                          empties: list[bool]) -> dict:
    """The decoding constants calibrated on raw validation detections and the split scored
    with them: score_detections' dict plus "empty_threshold" (calibrate_empty_threshold) and
    "width_calibration" (calibrate_width's to_dict(), None without one)."""
    threshold = calibrate_empty_threshold(detections, empties)
    sides = label_sides_mm(labels)
    width = calibrate_width(detections, labels, sides) if sides is not None else None
    dets = with_width_calibration(with_empty_threshold(detections, threshold), sides, width)
    val = score_detections(dets, labels, empties)
    val["empty_threshold"] = threshold
    val["width_calibration"] = width.to_dict() if width is not None else None
    return val


def detect_seconds(detector: Detector, batch: int, repeats: int = 3,
                   crop_size: int = 350) -> float:
    """Median seconds of one detector.detect call on `batch` random uint8 crops (one warm-up
    call)."""
    crops = np.random.default_rng(0).integers(0, 256, (batch, crop_size, crop_size, 3),
                                              dtype=np.uint8)
    detector.detect(crops)
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        detector.detect(crops)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def images_per_second(detector: Detector, batch: int, repeats: int = 3,
                      crop_size: int = 350) -> float:
    """Median throughput of detector.detect on random uint8 crops (detect_seconds)."""
    return batch / detect_seconds(detector, batch, repeats, crop_size)


def evaluate(weights, data_dirs, split: str | None = None, speed_repeats: int = 3,
             progress: bool = True, precision: str = "auto", width_calibration: bool = True,
             truth: TruthCheck | None = None, protocols: tuple[str, ...] | None = None
             ) -> dict:
    """Every figure of `transplanter evaluate` as one JSON-ready dict: evaluate_folders of one
    dataset folder or several (split None: each folder's validation split where it has one,
    else all of its cells, a held-out set), with the decoding constants, size and speed;
    width_calibration False: the raw openings; truth: the ground-truth check of the best
    grasps (evaluate_split); protocols: the label protocols scored (PROTOCOL_LABELS; None:
    both where every folder holds the paper's labels, else the physical one, and
    "protocol_note" says why). An asked protocol a folder lacks is a one-line ValueError."""
    dirs = [data_dirs] if isinstance(data_dirs, (str, Path)) else list(data_dirs)
    note = None
    if protocols is None:
        protocols = tuple(PROTOCOL_LABELS)
        if not all(has_labels(d, "paper") for d in dirs):
            protocols = ("physical",)
            note = ("paper protocol not scored: these labels hold the physical set only "
                    "(add the paper's with `transplanter dataset --out DIR --relabel`)")
    for p in protocols:
        if p not in PROTOCOL_LABELS:
            raise ValueError(f"protocol {p!r}: must be one of {', '.join(PROTOCOL_LABELS)}")
        missing = [str(d) for d in dirs if not has_labels(d, p)]
        if missing:
            raise ValueError(f"{', '.join(missing)}: no {p} labels: label again with "
                             "`transplanter dataset --out DIR --relabel`")
    detector = open_detector(weights, precision=precision, width_calibration=width_calibration)
    result = evaluate_folders(detector, dirs, split, progress=progress, truth=truth,
                              protocols=tuple(protocols))
    if note is not None:
        result["protocol_note"] = note
    result["trained_on"] = detector.trained_labels
    result["empty_threshold"] = detector.empty_threshold
    result["width_calibration"] = (detector.width_calibration.to_dict()
                                   if detector.width_calibration is not None else None)
    result["view"] = detector.view
    result["precision"] = detector.precision
    result["backend"] = detector.backend
    result.update(network_size(detector))
    result["input_size"] = detector.input_size
    speeds: dict[str, dict[str, float | None]] = {}
    onnx = isinstance(detector, OnnxDetector)
    for p in ("onnxruntime",) if onnx else ("fp32", "bf16"):
        if not onnx:
            detector.precision = p
        speeds[p] = {
            str(b): images_per_second(detector, b, speed_repeats) if speed_repeats > 0 else None
            for b in (1, 16)
        }
    result["images_per_s"] = speeds
    return result


def network_size(detector: Detector) -> dict:
    """evaluate's "cpu", "params", "flops" (at 350 x 350, None where the network's input sides
    must be multiples of 4) and "flops_at_input_size" of a detector: all but "cpu" None for
    an ONNX file, whose graph has no torch module to count (its batch norms are folded), and
    "cpu" then the platform's, not torch's bf16 units (an ONNX evaluation imports no torch)."""
    if isinstance(detector, OnnxDetector):
        return {"cpu": f"{platform.machine()}, {os.cpu_count()} cores", "params": None,
                "flops": None, "flops_at_input_size": None}
    from transplanter.perception.lrgn import count_flops, count_parameters
    from transplanter.perception.precision import describe_cpu

    try:
        flops = count_flops(detector.model, 350)
    except ValueError:  # its input sides must be multiples of 4 (the detector resizes to them)
        flops = None
    return {"cpu": describe_cpu(), "params": count_parameters(detector.model), "flops": flops,
            "flops_at_input_size": count_flops(detector.model, detector.input_size)}


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.2f}%"


FOLDER_HEADER = ("folder", "tray", "seedlings", "reference 0.25", "region 0.25",
                 "reference 0.40", "region 0.40", "empty precision", "empty recall",
                 "collision-free", "region 0.25 + collision-free")
"""The columns of folder_table."""


def folder_table(r: dict) -> str:
    """A Markdown table of an evaluate() result's folders (its "held_out"), one row each, and
    with two or more a row "all" of their cells together."""
    def row(name, tray, x):
        a, g = x["accuracy"], x["accuracy_region"]
        return (name, tray, x["counts"]["seedlings"], _pct(a["0.25"]), _pct(g["0.25"]),
                _pct(a["0.40"]), _pct(g["0.40"]), _pct(x["empty_precision"]),
                _pct(x["empty_recall"]), _pct(x.get("truth_clear")),
                _pct(x.get("truth_clear_region")))

    held = r.get("held_out", {})
    rows = [row(f"`{d}`", x.get("tray_type") or "?", x) for d, x in held.items()]
    if len(held) > 1:
        rows.append(row("all", "", r))
    lines = ["| " + " | ".join(FOLDER_HEADER) + " |", "|" + "---|" * len(FOLDER_HEADER)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in x) + " |" for x in rows])


def truth_lines(r: dict) -> list[str]:
    """format_report's lines on the ground-truth check (none when it was not asked for)."""
    if r.get("truth_note"):
        return [f"collision-free on the ground truth: not checked ({r['truth_note']})"]
    if r.get("truth_clear") is None:
        return []
    return [f"collision-free on the ground truth (the oracle's blade test on the trays grown "
            f"again): best candidate {100 * r['truth_clear']:.2f}% of seedlings; region hit "
            f"at J 0.25 and collision-free {100 * r['truth_clear_region']:.2f}%"]


def protocol_lines(r: dict) -> list[str]:
    """format_report's lines of one protocol's figures (all folders' cells together)."""
    pct = _pct
    c = r["counts"]
    held = r.get("held_out", {})
    name = r.get("protocol", "physical")
    lines = [f"{name} protocol: {PROTOCOL_LABELS[name]}"]
    lines += [folder_table(r), ""] if len(held) > 1 else []
    lines += [
        (f"all {len(held)} folders, " if len(held) > 1 else "")
        + f"split {r.get('split', '?')}: cells {c['cells']} (seedlings {c['seedlings']}, empty "
        f"{c['empty']}, edge {c['edge']})",
        "Jaccard threshold  reference  region",
    ]
    lines += [f"  {t:>8}          {pct(a):>9}  {pct(r['accuracy_region'][t]):>6}"
              for t, a in r["accuracy"].items()]
    lines += [
        "  (reference: the label's one reference grasp; region: any grasp of the label's "
        "region, the paper's pixel-level reading)",
        f"edge accuracy (stem base within {EDGE_MM:g} mm of a wall, J 0.25): "
        f"{pct(r['edge_accuracy'])} reference, {pct(r['edge_accuracy_region'])} region",
        f"off-centre accuracy (the {c.get('off_centre', 0)} other stems {OFF_CENTRE_MM:g} mm or "
        f"more from the cell's centre, J 0.25): {pct(r.get('off_centre_accuracy'))} reference, "
        f"{pct(r.get('off_centre_accuracy_region'))} region",
        *truth_lines(r),
        "",
    ]
    return lines


def format_report(r: dict) -> str:
    """A plain-text report of an evaluate() result: each protocol's figures (with several
    folders their table first, then all their cells together), then what the protocols share:
    empty cells, openings, size and speed."""
    pct = _pct
    lines = [f"weights trained on the {r.get('trained_on', 'physical')} labels; "
             f"{r.get('view', 'camera')}-view crops"]
    for part in (r, *r.get("protocols", {}).values()):
        lines += protocol_lines(part)
    if r.get("protocol_note"):
        lines += [r["protocol_note"]]
    lines += [
        f"empty cells: precision {pct(r['empty_precision'])}, recall {pct(r['empty_recall'])}"
        + (f" (threshold {r['empty_threshold']:.4f})" if "empty_threshold" in r else ""),
        "openings: " + (WidthCalibration.from_dict(r["width_calibration"]).describe()
                        if r.get("width_calibration") else "raw (no width calibration)"),
        (f"parameters {r['params'] / 1e6:.2f} M; FLOPs at 350 x 350 "
         + ("n/a (input sides must be multiples of 4)" if r["flops"] is None
            else f"{r['flops'] / 1e9:.2f} G")
         + f" (network input {r['input_size']} px: {r['flops_at_input_size'] / 1e9:.2f} G)"
         if r.get("params") is not None else
         f"network input {r['input_size']} px (an ONNX graph: parameters and FLOPs are "
         "counted on its checkpoint)"),
        f"images/s ({r.get('cpu', 'cpu?')}; detection ran in "
        f"{r.get('backend', r.get('precision', '?'))})   batch 1   batch 16",
    ]
    for p, s in r["images_per_s"].items():
        lines.append(f"  {p:<12} " + "  ".join(
            f"{'n/a' if s[b] is None else f'{s[b]:.2f}':>8}" for b in ("1", "16")))
    return "\n".join(lines)
