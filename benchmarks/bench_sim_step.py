"""The simulation's real-time factor against the plant's time step, and what the damage audit sees.

    .venv/bin/python benchmarks/bench_sim_step.py [--tray-type 128] [--seeds 0 1 2]
        [--steps 0.002 0.005 0.01] [--perception fixed] [--verify off]
        [--system-seeds 0] [--repeats 3] [--results docs/results.md]

Two tables, each row one whole-tray simulation at one plant step (the planner and the plug
carrier update and the audit samples the executed state once a step: between steps the discrete
plant's state does not change).

1. The audit (`--perception`, `--verify`; default the unverified fixed-pose baseline, where the
   audit has the most to see), per seed: the damaged seedlings and the
   median of their deepest penetrations, whether they are exactly the first step's (the same
   cells), the largest difference of a seedling's deepest penetration from the first step's
   (the audit takes depths at a few of the colliding samples), the largest lateral deviation of
   the executed tool point from the grasp point over the descents (from the start of the V1
   descent, just after the travel, to the lift) and the picks.
2. The default system (the built-in scenario: LRGN perception, truth verification), per
   `--system-seeds` seed, median of `--repeats` runs: the real-time factor (simulated s / wall s
   of Simulator.AdvanceTo, the planner's work inside it), that wall time and the planner's part
   of it, its ratio to the first step's, the damaged seedlings, the picks, the pick cycle and
   the lateral deviation over the descents (here the PD tracking error: nothing touches).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys

import numpy as np

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from bench_system import scenario_of as scenario  # noqa: E402
from results_page import provenance, table, write_section  # noqa: E402

from transplanter.report import build_report  # noqa: E402
from transplanter.scenario import Scenario  # noqa: E402
from transplanter.system import simulate  # noqa: E402


def lateral_deviation(run) -> float:
    """The largest |executed xy - grasp xy| (m) over every executed pick's descent and grip."""
    p_WT = np.asarray(run.scenario.world.p_WT, dtype=float)
    worst = 0.0
    for r in run.records:
        if r.t_start is None:
            continue
        b = r.breakdown
        t0 = r.t_lift - b["v1"] - b["v2"] - b["grip"]
        m = (run.times >= t0) & (run.times <= r.t_lift)
        goal = p_WT[:2] + (r.grasp.x, r.grasp.y)
        if m.any():
            worst = max(worst, float(np.abs(run.states[m, :2] - goal).max()))
    return worst


def at_step(sc: Scenario, step: float) -> Scenario:
    """`sc` with the plant stepping, the planner and the carrier updating and the audit sampling
    every `step` s."""
    return sc.with_overrides(scene={"time_step": step}, control_period=step, audit_period=step)


def audit_rows(args) -> list[tuple]:
    rows, reference = [], {}
    for step in args.steps:
        for seed in args.seeds:
            sc = at_step(scenario(args.tray_type, seed, args.perception, args.verify), step)
            run = simulate(sc, progress=False)
            damage = {c: d.depth for c, d in run.damage.items()}
            ref = reference.setdefault(seed, damage)
            same_cells = set(ref) == set(damage)
            worst = max((abs(ref[c] - damage[c]) for c in ref), default=0.0) if same_cells else None
            picked = sum(r.outcome == "picked" for r in run.records)
            rows.append((f"{1e3 * step:g} ms", seed, f"{run.sim_time_s / run.sim_wall_s:.1f}",
                         f"{run.sim_wall_s:.1f}", len(damage),
                         f"{1e3 * np.median(list(damage.values())):.2f}" if damage else "-",
                         "yes" if same_cells else "NO",
                         "-" if worst is None else f"{1e3 * worst:.3f}",
                         f"{1e3 * lateral_deviation(run):.3f}", picked))
            print(" | ".join(str(c) for c in rows[-1]), flush=True)
    return rows


def system_rows(args) -> list[tuple]:
    rows, first = [], {}
    for step in args.steps:
        for seed in args.system_seeds:
            sc = at_step(scenario(args.tray_type, seed, "lrgn", "truth"), step)
            runs = [simulate(sc, progress=False) for _ in range(args.repeats)]
            wall = statistics.median(r.sim_wall_s for r in runs)
            plan = statistics.median(r.planner.planning_time_s for r in runs)
            run = runs[0]
            s = build_report(run)["summary"]
            base = first.setdefault(seed, wall)
            rows.append((f"{1e3 * step:g} ms", seed, f"{run.sim_time_s / wall:.1f}",
                         f"{wall:.1f}", f"{plan:.1f}", f"{base / wall:.2f}",
                         len(run.damage), s["picked"], f"{s['cycle_time_s']:.3f}",
                         f"{1e3 * lateral_deviation(run):.3f}"))
            print(" | ".join(str(c) for c in rows[-1]), flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tray-type", type=int, default=128)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=float, nargs="+", default=[0.002, 0.005, 0.01])
    ap.add_argument("--perception", default="fixed")
    ap.add_argument("--verify", default="off")
    ap.add_argument("--system-seeds", type=int, nargs="*", default=[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--results", help="rewrite the 'sim_step' section of this results page")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    audit = table(("plant step", "seed", "real-time factor", "simulation wall s", "damaged",
                   "median depth (mm)", "the first step's damaged seedlings",
                   "largest depth difference (mm)",
                   "max lateral deviation (mm)", "picked"), audit_rows(args))
    text = [f"The audit ({args.perception} perception, verification {args.verify}):", audit]
    if args.system_seeds:
        text += [f"The default system (LRGN, truth verification; median of {args.repeats}):",
                 table(("plant step", "seed", "real-time factor", "simulation wall s",
                        "planning s", "speed-up vs the first step", "damaged", "picked",
                        "s per pick", "max lateral deviation (mm)"), system_rows(args))]
    print("\n\n".join(text))
    if args.results:
        command = ["python", "benchmarks/bench_sim_step.py", "--tray-type", str(args.tray_type),
                   "--seeds", *map(str, args.seeds), "--steps", *map(str, args.steps),
                   "--perception", args.perception, "--verify", args.verify,
                   "--system-seeds", *map(str, args.system_seeds),
                   "--repeats", str(args.repeats)]
        write_section(args.results, "sim_step", "\n\n".join([provenance(command), *text]))
        print(f"results: {args.results} (section sim_step)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
