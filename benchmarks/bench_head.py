"""What a head of N grippers picks, and how fast: N = 1, 2, 4, 8 on the same trays.

    .venv/bin/python benchmarks/bench_head.py [--grippers 1 2 4 8] [--seeds 201 202]
        [--tray-type 128] [--perception lrgn] [--verify depth] [--results docs/results.md]
        [--camera-carriage] [--motion-only | --what-if]

Each tray (grown from its seed, photographed once by the tray camera) is perceived once and then
planned by transplanter.head_planner.HeadPlanner for every head size: its loads back to back,
each gripper's grasp verified by the verify mode (depth: the head camera's captures, every stop
counted in its load; a head of several takes its frames passing, head.flying_speed), every pick
checked after its lift (the cell, then the plug in the gripper camera's view:
transplanter.pick_sensor; the checks' stops or passes counted in its load), released into
a pot row of N pots 50 mm apart beside the tray (a
conveyor brings the next row; one gripper releases into one pot). The plan is then executed by
the head's PD-controlled modules in Drake (transplanter.head_system) and audited there.

Columns: seedlings (non-empty cells); picked (placed) and their share; damaged (seedlings a
gripper's blade or palm penetrates at the EXECUTED states, every gripper audited); false
accepts (executed grasps the truth verifier rejects); loads; picks with a refined grasp;
deferred (cells a load refused and a later load of their own picked); the mean load cycle;
seedlings per hour (picked per hour from the first load's start to the last load's end), per
gripper, and against N = 1 measured in the same run; the simulation's real-time factor. A
second table says where a load's time goes: the mean seconds per load of each part of the cycle
(planning.motion.BREAKDOWN; travel is the return from the last release to the cell, by the
camera stops; the rail's spread to the destination's pitch moves within the carry and back
within the travel, so it takes no time of its own) and the camera stops per load. The
planning and the simulation are deterministic: one run each, no repeats.

--camera-carriage measures every head of several grippers a second time with its camera
carriage (head.camera_carriage: a second carriage takes the views of each load's grasps while
the head is away, the columns picked from the pots outward): its rows' views column says so,
and the breakdown's captures are then the head's waits for them (carriage stops / load: the
carriage's views).

--motion-only measures what the head's motion alone costs, the floor under any verification: a
full tray (every cell, in the loads that cover it) picked at the cell centres (angle 0, a 12 mm
opening) with no camera stop, each load planned from the last one's end
(planning.head_motion), once with every grasp clear enough of its leaves to pass the canopy at
V1 (fast_clearance), once with none, and at V1 with every pick checked after its lift (every
check passing), the head stopping for the checks' frames and (several grippers) taking them
passing (head.flying_speed); its section of the results page is "head-motion". --what-if
measures that checked floor (frames passing) of the largest head under faster process speeds
than the tuned ones (WHAT_IF: V2, the lift, the carriage's acceleration): what the commercial
mark would need of them; section "head-what-if".
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
from results_page import provenance, publish, table  # noqa: E402
from tqdm import tqdm  # noqa: E402

from planning.head import HeadJoints, ViewStop  # noqa: E402
from planning.head_motion import (  # noqa: E402
    Grip,
    LoadChecks,
    come_to_rest,
    plan_load,
    rest_q,
)
from planning.motion import BREAKDOWN, CellHeights, breakdown  # noqa: E402
from sim.world import grow_tray  # noqa: E402
from transplanter.damage import label_records, margin_audit  # noqa: E402
from transplanter.head_system import perceive_tray, plan_tray, simulate_head  # noqa: E402
from transplanter.scenario import Scenario  # noqa: E402
from transplanter.tray_planner import park_q  # noqa: E402

HEADER = ("grippers", "views", "trays", "seedlings", "picked", "picked %", "damaged",
          "false accepts", "loads", "refined", "deferred", "load cycle s", "seedlings/h",
          "per gripper /h", "vs N = 1", "real-time factor")
PARTS = tuple(BREAKDOWN)
BREAKDOWN_HEADER = ("grippers", "views", "loads", "camera stops / load",
                    "carriage stops / load",
                    *(f"{k} s" for k in PARTS), "load cycle s")
POT_PITCH = 0.05
"""Pot row pitch (m): within the rail's reach, wider than a 128-cell plant's crown."""
POT_X = 0.34
"""The pot row's x (m, world): beside the source tray's +x end (at 0.27 m), as a transplanter's
conveyor runs along the tray."""
POT_Z = 0.025
"""The tips' height (m, world) at the release: the plants stand in the pots as high as in the
source tray (rim at 0.05 m), below the travel height."""


def scenario_of(args, seed: int, n: int, carriage: bool = False) -> Scenario:
    pots = [[POT_X, (i - 0.5 * (n - 1)) * POT_PITCH, POT_Z, 0.0] for i in range(n)]
    return Scenario().with_overrides(tray_type=args.tray_type, seed=seed,
                                     perception=args.perception, verify=args.verify,
                                     head={"grippers": n, "camera_carriage": carriage},
                                     destination={"place_poses_W": pots})


def machines(args) -> list[tuple[int, bool]]:
    """(grippers, camera carriage) of every machine the run measures: each head size, and with
    --camera-carriage each of several grippers again with its camera carriage."""
    return [(n, False) for n in args.grippers] + (
        [(n, True) for n in args.grippers if n > 1] if args.camera_carriage else [])


def run(args, seed: int, bar) -> dict[tuple[int, bool], dict]:
    """{(N, camera carriage): counts} of one tray planned by each machine."""
    seen = perceive_tray(scenario_of(args, seed, 1))
    truth, result = seen.truth, seen.result
    out = {}
    for n, carriage in machines(args):
        sc = scenario_of(args, seed, n, carriage)
        planner = plan_tray(sc, seen)
        loads = planner.planned
        records = label_records(planner.records, truth)
        executed = simulate_head(planner, truth, seen.X_WT)
        X_NB = np.eye(4) if result.head is None else result.head.X_NB
        margin = margin_audit(truth, records, X_NB, sc.verifier_config(), sc.verify,
                              planner.gripper)
        span = loads[-1].t_start + loads[-1].traj.duration - loads[0].t_start if loads else 0.0
        parts = {k: sum(breakdown(ld.traj)[k] for ld in loads) for k in PARTS}
        runs = planner.carriage.runs if carriage else ()
        out[n, carriage] = dict(
            **parts, stops=sum(ld.traj.info.views for ld in loads),
            carriage_stops=sum(r.traj.info.views for r in runs),
            seedlings=sum(not r.empty for r in records),
            picked=sum(r.outcome == "picked" for r in records),
            damaged=len(executed.damage), false=margin.false_accepts, loads=len(loads),
            refined=sum(r.refined and r.outcome == "picked" for r in records),
            deferred=len(planner.deferrals), span=span, sim_s=executed.sim_time_s,
            wall_s=executed.sim_wall_s)
        bar.update(1)
    if seen.sensor is not None:
        seen.sensor.close()
    return out


FLOOR_PARTS = tuple(k for k in PARTS if k != "captures")  # no camera stop before a load
MOTION_HEADER = ("grippers", "approach", "loads", "mean load s", "fastest s", "slowest s",
                 *(f"{k} s" for k in FLOOR_PARTS), "seedlings/h (full tray)")


def motion_floor(args, seed: int, n: int, clear: bool, checked: bool = False,
                 flying: float | None = None, motion: dict | None = None) -> dict:
    """The motion alone of a full tray by a head of n (see the module docstring): the load
    durations (s, the first from the park pose left out) and their parts summed; `checked`:
    with the stops of every pick's checks after its lift (transplanter.head_planner's: the
    head cameras over the grasp points, the plugs over the gripper cameras); flying: the
    head's flying_speed (None: the scenario's); motion: MotionConfig fields changed."""
    sc = scenario_of(args, seed, n)
    if flying is not None:
        sc = sc.with_overrides(head={"flying_speed": flying})
    if motion:
        sc = sc.with_overrides(motion=motion)
    truth = grow_tray(sc.world_config(), seed).world_model()
    p_WT = np.asarray(sc.world.p_WT, dtype=float)
    motion, cfg = sc.motion_config(), sc.verifier_config()
    layout = sc.head_layout()
    planner_layout = layout if n > 1 else None  # one gripper plans as the gantry
    joints = HeadJoints(n)
    clearance = motion.fast_clearance if clear else None
    q, qd = rest_q(joints, planner_layout, park_q(sc)), None
    durations, parts = [], dict.fromkeys(PARTS, 0.0)
    loads = layout.loads(truth.rows, truth.cols)
    for k, load in enumerate(loads):
        grips = [None] * n
        for slot, row, col in load.cells():
            c = truth.cell(row, col)
            x, y = (float(v) for v in c.centre[:2])
            pot = sc.destination.place_poses_W[slot]
            grips[slot] = Grip((x, y, 0.0, 0.012), CellHeights.approach(c, motion),
                               (pot[0], pot[1], pot[2], 0.0), cfg.closed_width(0.012),
                               clearance)
        slot, row, col = load.cells()[0]
        c0 = truth.cell(row, col).centre
        if n == 1:
            at_pick = (p_WT[0] + c0[0], p_WT[1] + c0[1])
            at_place = sc.destination.place_poses_W[0][:2]
        else:
            at_pick = (p_WT[0] + c0[0], p_WT[1] + c0[1] - layout.slot_offset(
                slot, layout.pick_pitch))
            at_place = (POT_X, 0.0)
        checks = floor_checks(sc, grips, at_pick, at_place, p_WT) if checked else None
        traj = plan_load(joints, planner_layout, q, grips, at_pick, at_place, motion, sc.head,
                         p_WT=p_WT, start_qd=qd, rise_on=n > 1, checks=checks)
        if k == len(loads) - 1:
            traj = come_to_rest(traj, motion, sc.head)
        q, qd = traj.end_q, traj.segments[-1].qd_end
        if k:
            durations.append(traj.duration)
            for part, v in breakdown(traj).items():
                if part in parts:
                    parts[part] += v
    return {"durations": durations, "parts": parts, "cells": sum(
        len(ld.cells()) for ld in layout.loads(truth.rows, truth.cols)[1:])}


def floor_checks(sc: Scenario, grips, at_pick, at_place, p_WT) -> LoadChecks:
    """The check stops of a load of grips at their cell centres (HeadPlanner._checks): every
    TCP where its head camera (mount_offset beside it) looks at its grasp point, then every
    plug over a gripper camera of the row centred at pick_check's."""
    mount = np.asarray(sc.head_camera.mount_offset, dtype=float)
    camera = np.asarray(sc.pick_check.gripper_camera.position_W[:2], dtype=float)
    picking = {i: grip for i, grip in enumerate(grips) if grip is not None}
    view = {i: tuple(p_WT[:2] + grip.grasp[:2] - mount) for i, grip in picking.items()}
    if len(grips) == 1:
        cell, gripper = ViewStop(view[0], {}), ViewStop(tuple(camera), {})
    else:
        cell = ViewStop(tuple(np.asarray(at_pick) - mount), view)
        shift = camera - np.asarray(at_place)
        gripper = ViewStop(tuple(camera), {i: tuple(np.asarray(grip.place[:2]) + shift)
                                           for i, grip in picking.items()})
    return LoadChecks((cell,), (gripper,), sc.head_camera.capture_dwell,
                      sc.pick_check.gripper_camera.capture_dwell)


def main_motion(args) -> None:
    """The --motion-only tables (see the module docstring)."""
    rows = []
    approaches = (("V1 through the canopy", True, False, None),
                  ("V2 from above the canopy", False, False, None),
                  ("V1, every pick checked after its lift, the head stopping", True, True, 0.0),
                  ("V1, every pick checked after its lift, frames taken passing", True, True,
                   None))
    for n in args.grippers:
        for name, clear, checked, flying in approaches:
            if n == 1 and flying is None and checked:
                continue  # one gripper always stops (planning.head's flying_speed)
            runs = [motion_floor(args, seed, n, clear, checked, flying) for seed in args.seeds]
            d = [x for r in runs for x in r["durations"]]
            cells = sum(r["cells"] for r in runs)
            rows.append((n, name,
                         len(d), f"{np.mean(d):.2f}", f"{min(d):.2f}", f"{max(d):.2f}",
                         *(f"{sum(r['parts'][k] for r in runs) / len(d):.3f}"
                           for k in FLOOR_PARTS),
                         f"{3600 * cells / sum(d):.0f}"))
    text = "\n".join([
        f"The motion alone of full {args.tray_type}-cell trays (seeds "
        f"{', '.join(map(str, args.seeds))}; every cell at its centre, no camera stop, the "
        f"first load from the park pose left out), into pot rows {1e3 * POT_PITCH:.0f} mm "
        f"apart.", "", table(MOTION_HEADER, rows), "",
        provenance([Path(sys.executable).name, *sys.argv])])
    publish(text, args.results, "head-motion")


WHAT_IF = (("as built", {}),
           ("V2 0.2 m/s", {"v2": 0.2}),
           ("lift at 0.4 m/s", {"lift_speed": 0.4}),
           ("V2 0.2 m/s, lift at 0.4 m/s", {"v2": 0.2, "lift_speed": 0.4}),
           ("and the carriage's x and y at 30 m/s^2 (jerk 600 m/s^3)",
            {"v2": 0.2, "lift_speed": 0.4, "x_acceleration": 30.0, "y_acceleration": 30.0,
             "x_jerk": 600.0, "y_jerk": 600.0}))
"""The process speeds --what-if changes (MotionConfig fields): faster than the tuned ones,
with no model yet of what they do to a plug."""


def main_what_if(args) -> None:
    """The --what-if table: the checked floor (frames taken passing) of the largest head of
    --grippers under each of WHAT_IF's speeds."""
    n = max(args.grippers)
    rows = []
    for name, motion in tqdm(WHAT_IF, desc="speeds"):
        runs = [motion_floor(args, seed, n, True, True, None, motion) for seed in args.seeds]
        d = [x for r in runs for x in r["durations"]]
        cells = sum(r["cells"] for r in runs)
        rows.append((name, f"{np.mean(d):.2f}", f"{min(d):.2f}", f"{3600 * cells / sum(d):.0f}"))
    text = "\n".join([
        f"The checked floor of a head of {n} (its motion alone, every pick checked after its "
        f"lift, frames taken passing) on full {args.tray_type}-cell trays (seeds "
        f"{', '.join(map(str, args.seeds))}) under faster process speeds.", "",
        table(("speeds", "mean load s", "nearest column s", "seedlings/h (full tray)"), rows),
        "", provenance([Path(sys.executable).name, *sys.argv])])
    publish(text, args.results, "head-what-if")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grippers", type=int, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--seeds", type=int, nargs="+", default=[201, 202])
    ap.add_argument("--tray-type", type=int, default=128)
    ap.add_argument("--perception", default="lrgn")
    ap.add_argument("--verify", default="depth")
    ap.add_argument("--results", type=Path, help="rewrite the 'head' section of this page "
                    "('head-motion' with --motion-only, 'head-what-if' with --what-if)")
    ap.add_argument("--motion-only", action="store_true",
                    help="the floor of the head's motion alone (see the module docstring)")
    ap.add_argument("--camera-carriage", action="store_true",
                    help="each head of several grippers again with its camera carriage "
                         "(head.camera_carriage) taking its views")
    ap.add_argument("--what-if", action="store_true",
                    help="the checked floor under faster process speeds (WHAT_IF; section "
                         "'head-what-if')")
    args = ap.parse_args()
    if args.what_if:
        main_what_if(args)
        return
    if args.motion_only:
        main_motion(args)
        return
    totals = {m: {} for m in machines(args)}
    with tqdm(total=len(args.seeds) * len(totals), desc="trays x machines") as bar:
        for seed in args.seeds:
            for m, counts in run(args, seed, bar).items():
                for k, v in counts.items():
                    totals[m][k] = totals[m].get(k, 0) + v
    rate = {m: 3600.0 * t["picked"] / t["span"] if t["span"] else 0.0 for m, t in totals.items()}
    base = rate.get((1, False))
    views = {False: "head", True: "camera carriage"}
    rows = []
    for (n, carriage), t in totals.items():
        r = rate[n, carriage]
        rows.append((n, views[carriage], len(args.seeds), t["seedlings"], t["picked"],
                     f"{100 * t['picked'] / max(t['seedlings'], 1):.1f}", t["damaged"],
                     t["false"], t["loads"], t["refined"], t["deferred"],
                     f"{t['span'] / max(t['loads'], 1):.2f}", f"{r:.0f}", f"{r / n:.0f}",
                     "-" if not base else f"{r / base:.2f}", f"{t['sim_s'] / t['wall_s']:.1f}"))
    spent = [(n, views[carriage], t["loads"], f"{t['stops'] / max(t['loads'], 1):.1f}",
              f"{t['carriage_stops'] / max(t['loads'], 1):.1f}",
              *(f"{t[k] / max(t['loads'], 1):.3f}" for k in PARTS),
              f"{t['span'] / max(t['loads'], 1):.2f}") for (n, carriage), t in totals.items()]
    text = "\n".join([
        f"Heads of N grippers on {args.tray_type}-cell trays (seeds "
        f"{', '.join(map(str, args.seeds))}), perception {args.perception}, verify "
        f"{args.verify}, executed by the head in Drake, into pot rows {1e3 * POT_PITCH:.0f} mm "
        f"apart.",
        "", table(HEADER, rows), "", "Where a load's time goes (mean simulated s per load):", "",
        table(BREAKDOWN_HEADER, spent), "", provenance([Path(sys.executable).name, *sys.argv])])
    publish(text, args.results, "head")


if __name__ == "__main__":
    main()
