"""The per-tray report: the summary table `transplanter simulate` prints and its JSON file.

JSON schema (millimetres and degrees here only; the code is SI):

    {"summary": {"cells", "empty", "picked", "skipped", "damaged", "damage_rate",
                 "false_accepts", "margin_breaches", "closest_mm", "success_rate",
                 "cycle_time_s", "seedlings_per_hour", "planning_cells_per_s", "breakdown_s",
                 "real_time_factor"},
     "cells": [{"row", "col", "empty", "outcome", "grasp", "clearance_mm", "damage", "time_s",
                "refined", "tried", "breakdown_s", "insertion_z_mm", "e_z_mm", "soil_z_mm",
                "canopy_top_z_mm", "place_index", "place_clearance_mm", "gripper", "load"}],
     "loads": [{"index", "col", "rows", "grippers", "time_s", "camera_stops",
                "carriage_stops", "breakdown_s"}],
     "skipped_by_reason": {kind: count}, "skip_reasons": [{"row", "col", "reason"}],
     "timing": {...}, "run": {...}, "faults": {key: level}, "registration": {"stopped",
     "tray_camera", "head_camera", "head_camera_correction_mm", "exposure"}, "scenario": {...}}

* cells: the visited cells; empty: those that hold no seedling (ground truth); picked: seedlings
  taken to the destination; skipped: seedlings left in the tray (kinds in skipped_by_reason);
  damaged: seedlings whose leaf or stem a gripper element penetrated at an executed state
  (transplanter.damage); damage_rate = damaged / non-empty; false_accepts: executed grasps the
  truth verifier rejects with the contract's clearances, margin_breaches: the cells whose
  executed grasp missed what the verify mode guarantees (planning.verification.KEPT_SHORTFALL),
  closest_mm: the closest an executed blade came to a leaf or stem (transplanter.damage.
  margin_audit); success_rate = picked / non-empty;
  cycle_time_s: mean pick cycle time of the executed picks (s); seedlings_per_hour: picked per
  hour of simulated time from the first pick's start to the last pick's end, for one gripper
  head; planning_cells_per_s: visited cells / (perception + verification + motion planning time);
  breakdown_s: the simulated seconds of every cell's motion by part of the cycle
  (planning.motion.BREAKDOWN: captures, travel, v1, v2, grip, lift, carry, place, rise; the
  head-camera stops of skipped cells included); real_time_factor: simulated s / the wall s of
  the simulation (Simulator.AdvanceTo).
* a cell: outcome picked, skipped, empty, or a pick its check found slipped, dropped or broken
  (transplanter.damage.OUTCOMES); grasp: the executed grasp
  {x_mm, y_mm, phi_deg, w_mm} in the tray frame or null; clearance_mm: the verifier's signed
  clearances {leaf, stem, wall} of that grasp (null with verification off); damage: null or
  {kind, part, depth_mm, element, time_s, during: [row, col] of the pick that caused it};
  time_s: the pick's cycle time (s), null when nothing ran; refined: the executed grasp is a
  refinement of a rejected candidate (planning.placement); tried: grasps checked in the cell
  (verified, or screened out by the survey); breakdown_s: that cell's motion by part of the
  cycle (its parts add up to time_s for a pick), null when nothing ran; insertion_z_mm,
  e_z_mm, soil_z_mm, canopy_top_z_mm: the tray-frame heights the executed motion used (the tips
  at the grip, point E where V1 hands over to V2, the substrate surface, the canopy top of the
  model the grasp was checked on);
  place_index: the release's index in the destination's order (cells a rejected place skipped
  stay empty), place_clearance_mm: the place check's signed clearances {leaf, stem, wall} to the
  destination's walls and the plants released before (null with verification off).
  gripper, load: the head's gripper slot that picked the cell and the index of its load (null
  for the gantry gripper's picks: transplanter.head_planner).
  The summary table also counts the picks made with a refined grasp.
* loads: a head of several grippers' descents in order (empty for the gantry gripper): its
  column, the source row under each gripper slot (null: none), the slots that picked, its
  cycle (s from rest to rest), its camera stops and its cycle by part (BREAKDOWN; they add up
  to time_s); the summary's seedlings_per_hour is then the head's.
* faults: the scenario's faults that differ from a perfect machine (sim.faults); registration:
  what the registrations measured (offset_mm, yaw_deg, residual_mm, stopped) by the tray camera
  on its photograph and by the head camera before the first pick, the head camera's corrected
  calibration error [x, y] mm, the exposure correction (gains, noise in grey levels, smoothed)
  and `stopped`, the one-line reason the tray was stopped before any pick (null: it was not).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np

from planning.atomic import write_text_atomic
from planning.motion import BREAKDOWN, breakdown

SUMMARY_KEYS = ("cells", "empty", "picked", "skipped", "damaged", "damage_rate", "false_accepts",
                "margin_breaches", "closest_mm", "success_rate", "cycle_time_s",
                "seedlings_per_hour", "planning_cells_per_s", "breakdown_s", "real_time_factor")
CELL_KEYS = ("row", "col", "empty", "outcome", "grasp", "clearance_mm", "damage", "time_s",
             "refined", "tried", "breakdown_s", "insertion_z_mm", "e_z_mm", "soil_z_mm",
             "canopy_top_z_mm", "place_index", "place_clearance_mm", "gripper", "load")
LOAD_KEYS = ("index", "col", "rows", "grippers", "time_s", "camera_stops", "carriage_stops",
             "breakdown_s")


def _mm(x: float | None) -> float | None:
    return round(1e3 * float(x), 3) if x is not None and math.isfinite(x) else None


def _mm_map(d: dict[str, float] | None) -> dict[str, float | None] | None:
    return None if d is None else {k: _mm(v) for k, v in d.items()}


def _seconds(parts: dict[str, float] | None) -> dict[str, float] | None:
    return None if parts is None else {k: round(v, 4) for k, v in parts.items()}


def _grasp(g) -> dict | None:
    if g is None:
        return None
    return {"x_mm": _mm(g.x), "y_mm": _mm(g.y), "phi_deg": round(math.degrees(g.phi), 2),
            "w_mm": _mm(g.w)}


def _damage(d) -> dict | None:
    if d is None:
        return None
    return {"kind": d.kind, "part": d.part, "depth_mm": _mm(d.depth), "element": d.element,
            "time_s": round(d.t, 4), "during": None if d.during is None else list(d.during)}


def build_report(run) -> dict:
    """The report dict of a transplanter.system.TrayRun (schema in the module docstring)."""
    records = sorted(run.records, key=lambda r: (r.row, r.col))
    visited = {(r.row, r.col) for r in records}
    n = len(records)
    empty = sum(r.empty for r in records)
    planted = n - empty
    picked = sum(r.outcome == "picked" for r in records)
    skipped = sum(r.outcome == "skipped" for r in records)
    damaged = sum(1 for c in run.damage if c in visited)
    executed = [r for r in records if r.t_start is not None]
    cycle = sum(r.cycle_time for r in executed) / len(executed) if executed else None
    span = (max(r.t_end for r in executed) - min(r.t_start for r in executed)) if executed else 0
    planning_s = run.perception.time_s + run.planner.planning_time_s
    summary = {
        "cells": n,
        "empty": empty,
        "picked": picked,
        "skipped": skipped,
        "damaged": damaged,
        "damage_rate": damaged / planted if planted else 0.0,
        "false_accepts": run.margin.false_accepts,
        "margin_breaches": [list(c) for c in run.margin.breaches],
        "closest_mm": None if run.margin.closest == float("inf") else
        round(1e3 * run.margin.closest, 3),
        "success_rate": picked / planted if planted else 0.0,
        "cycle_time_s": cycle,
        "seedlings_per_hour": 3600.0 * picked / span if span > 0 else 0.0,
        "planning_cells_per_s": n / planning_s if planning_s > 0 else None,
        "breakdown_s": {k: round(sum((r.breakdown or {}).get(k, 0.0) for r in records), 4)
                        for k in BREAKDOWN},
        "real_time_factor": run.sim_time_s / run.sim_wall_s if run.sim_wall_s > 0 else None,
    }
    cells = []
    for r in records:
        clearance = _mm_map(r.clearance)
        cells.append({
            "row": r.row, "col": r.col, "empty": bool(r.empty), "outcome": r.outcome,
            "grasp": _grasp(r.grasp), "clearance_mm": clearance,
            "damage": _damage(run.damage.get((r.row, r.col))),
            "time_s": None if r.cycle_time is None else round(r.cycle_time, 4),
            "refined": bool(r.refined), "tried": int(r.tried),
            "breakdown_s": _seconds(r.breakdown), "insertion_z_mm": _mm(r.insertion_z),
            "e_z_mm": _mm(r.e_z),
            "soil_z_mm": _mm(r.soil_z), "canopy_top_z_mm": _mm(r.canopy_top_z),
            "place_index": r.place_index, "place_clearance_mm": _mm_map(r.place_clearance),
            "gripper": r.gripper, "load": r.load,
        })
    loads = [{"index": ld.index, "col": ld.load.col, "rows": list(ld.load.rows),
              "grippers": sorted(ld.picks), "time_s": round(ld.traj.duration, 4),
              "camera_stops": ld.traj.info.views,
              "carriage_stops": 0 if ld.views is None else ld.views.traj.info.views,
              "breakdown_s": _seconds(breakdown(ld.traj))} for ld in run.loads]
    s = run.scenario
    return {
        "summary": summary,
        "cells": cells,
        "loads": loads,
        "skipped_by_reason": dict(Counter(r.skip for r in records if r.outcome == "skipped")),
        "skip_reasons": [{"row": r.row, "col": r.col, "reason": r.reason}
                         for r in records if r.outcome == "skipped"],
        "damage_outside_visited": [_damage(d) | {"cell": list(c)}
                                   for c, d in sorted(run.damage.items()) if c not in visited],
        "timing": {"wall_s": run.wall_time_s, "simulated_s": run.sim_time_s,
                   "simulation_wall_s": run.sim_wall_s, "audit_wall_s": run.audit_wall_s,
                   "build_wall_s": run.build_wall_s, "perception_s": run.perception.time_s,
                   "planning_s": run.planner.planning_time_s},
        "run": {"tray_type": s.world.tray_type, "seed": s.seed, "perception": s.perception.mode,
                "verify": s.verify, "grippers": s.head.grippers},
        "faults": {k: list(v) if isinstance(v, tuple) else v
                   for k, v in s.faults.active().items()},
        "registration": _registration(run.perception),
        "scenario": s.to_dict(),
    }


def _registration(p) -> dict:
    """What registration and the exposure correction measured (mm, deg), and the stop."""

    def one(reg):
        if reg is None:
            return None
        finite = np.isfinite(reg.offset)
        return {"offset_mm": _mm(reg.offset) if finite else None,
                "yaw_deg": round(float(reg.yaw_deg), 4),
                "residual_mm": _mm(reg.residual) if np.isfinite(reg.residual) else None,
                "stopped": reg.stopped}

    head = p.head
    e = p.exposure
    return {"stopped": p.stopped, "tray_camera": one(p.overhead), "head_camera": one(
        p.registration), "head_camera_correction_mm": None if head is None else [
        round(1e3 * float(v), 3) for v in head.correction],
        "exposure": None if e is None else {"gains": [round(float(v), 3) for v in e.gains],
                                            "noise": round(float(e.noise), 2),
                                            "smoothed": e.smoothed}}


def summary_table(report: dict) -> str:
    """The summary as a few aligned lines of text."""
    s, run, timing = report["summary"], report["run"], report["timing"]
    reasons = ", ".join(f"{k} {v}" for k, v in sorted(report["skipped_by_reason"].items()))
    refined = sum(c["refined"] and c["outcome"] == "picked" for c in report["cells"])
    cycle = "-" if s["cycle_time_s"] is None else f"{s['cycle_time_s']:.2f} s"
    planning = ("-" if s["planning_cells_per_s"] is None
                else f"{s['planning_cells_per_s']:.1f} cells/s")
    rows = [
        ("cells", f"{s['cells']}"),
        ("empty", f"{s['empty']}"),
        ("picked", f"{s['picked']}  (success rate {100 * s['success_rate']:.1f} %; "
                   f"{refined} with a refined grasp)"),
        ("skipped", f"{s['skipped']}" + (f"  ({reasons})" if reasons else "")),
        ("damaged", f"{s['damaged']}  (damage rate {100 * s['damage_rate']:.2f} %)"),
        ("mean pick cycle", cycle + _parts(report["cells"])),
        ("seedlings per hour", f"{s['seedlings_per_hour']:.0f}  (" + (
            "one gripper head" if run["grippers"] == 1
            else f"a head of {run['grippers']} grippers") + ")"),
        ("planning throughput", f"{planning}  (perception + verification + motion)"),
        ("wall time", f"{timing['wall_s']:.1f} s  (simulated {timing['simulated_s']:.1f} s; "
                      f"real-time factor {_factor(s['real_time_factor'])})"),
    ]
    if report["loads"]:
        rows.insert(6, ("mean load cycle", _load_parts(report["loads"])))
    reg = report["registration"]
    if reg["head_camera"] is not None and reg["head_camera"]["offset_mm"] is not None:
        h = reg["head_camera"]
        rows.append(("tray registered", f"{h['offset_mm']:.2f} mm, {h['yaw_deg']:.2f} deg from "
                     f"its place (head camera)"))
    if report["faults"]:
        rows.append(("faults", ", ".join(f"{k} {v}" for k, v in report["faults"].items())))
    if reg["stopped"]:
        rows.append(("TRAY STOPPED", reg["stopped"]))
    head = (f"{run['tray_type']}-cell tray, seed {run['seed']}, perception {run['perception']}, "
            f"verify {run['verify']}")
    width = max(len(k) for k, _ in rows)
    return "\n".join([head] + [f"  {k:<{width}}  {v}" for k, v in rows])


def _parts(cells: list[dict]) -> str:
    """'  (captures 0.41, travel 1.02, ...)': the mean seconds of each part over the executed
    picks (so they add up to the mean cycle), and the camera stops of cells left without a pick
    apart."""
    picks = [c["breakdown_s"] for c in cells if c["time_s"] is not None]
    if not picks:
        return ""
    means = {k: sum(b[k] for b in picks) / len(picks) for k in picks[0]}
    text = ", ".join(f"{k} {v:.2f}" for k, v in means.items() if v > 0)
    stops = sum(c["breakdown_s"]["captures"] for c in cells
                if c["time_s"] is None and c["breakdown_s"] is not None)
    return f"  ({text}" + (f"; and {stops:.1f} s of camera stops in cells not picked)" if stops
                           else ")")


def _load_parts(loads: list[dict]) -> str:
    """'3.12 s over 16 loads, 2.4 camera stops a load  (captures 0.41, ...)': the mean of each
    part over the loads (they add up to the mean load cycle)."""
    n = len(loads)
    means = {k: sum(ld["breakdown_s"][k] for ld in loads) / n for k in loads[0]["breakdown_s"]}
    stops = sum(ld["camera_stops"] for ld in loads) / n
    carried = sum(ld["carriage_stops"] for ld in loads) / n
    by = f" (and {carried:.1f} by the camera carriage)" if carried else ""
    return (f"{sum(ld['time_s'] for ld in loads) / n:.2f} s over {n} loads, {stops:.1f} camera "
            f"stops a load{by}  ("
            + ", ".join(f"{k} {v:.2f}" for k, v in means.items() if v > 0) + ")")


def _factor(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def write_report(report: dict, path: str | Path) -> None:
    """Write the report as JSON, atomically."""
    write_text_atomic(path, json.dumps(report, indent=1, allow_nan=False) + "\n")
