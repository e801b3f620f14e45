"""The simulation's real-time factor against the plant's time step, and what the damage audit sees.

    .venv/bin/python benchmarks/bench_sim_step.py [--tray-type 128] [--seeds 0 1 2]
        [--steps 0.002 0.005] [--perception fixed] [--verify off] [--results docs/results.md]

For each time step (the first is the reference) and seed, one whole-tray simulation (the planner
updates and the audit samples once a step, or as the scenario asks where that is more often);
the table
gives the real-time factor (simulated s / wall s of Simulator.AdvanceTo), the damaged seedlings,
whether they are exactly the reference step's (same cells, and the deepest penetration within
0.05 mm), the largest lateral deviation of the executed tool point from the grasp point over the
descents (from E to the lift: where the leaves are), and the picks. The default mode is the
unverified fixed-pose baseline, where the audit has the most to see (about 60 % damaged).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace

import numpy as np

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from results_page import provenance, table, write_section  # noqa: E402

from planning.config import to_dict  # noqa: E402
from transplanter.scenario import Scenario, scenario_from_dict  # noqa: E402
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tray-type", type=int, default=128)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=float, nargs="+", default=[0.002, 0.005])
    ap.add_argument("--perception", default="fixed")
    ap.add_argument("--verify", default="off")
    ap.add_argument("--results", help="rewrite the 'sim_step' section of this results page")
    args = ap.parse_args(argv)
    rows, reference = [], {}
    for step in args.steps:
        for seed in args.seeds:
            data = to_dict(Scenario())
            data["world"]["tray_type"] = args.tray_type
            data["perception"]["mode"] = args.perception
            data.update(seed=seed, verify=args.verify)
            sc = scenario_from_dict(data)
            sc = replace(sc, scene=replace(sc.scene, time_step=step),
                         control_period=max(sc.control_period, step),
                         audit_period=min(sc.audit_period, step))
            run = simulate(sc, progress=False)
            damage = {c: d.depth for c, d in run.damage.items()}
            ref = reference.setdefault(seed, damage)
            same = set(ref) == set(damage) and all(abs(ref[c] - damage[c]) <= 5e-5 for c in ref)
            picked = sum(r.outcome == "picked" for r in run.records)
            rows.append((f"{1e3 * step:g} ms", seed, f"{run.sim_time_s / run.sim_wall_s:.1f}",
                         f"{run.sim_wall_s:.1f}", len(damage), "yes" if same else "NO",
                         f"{1e3 * lateral_deviation(run):.3f}", picked))
            print(" | ".join(str(c) for c in rows[-1]), flush=True)
    header = ("plant step", "seed", "real-time factor", "simulation wall s", "damaged",
              "same damage as the first step", "max lateral deviation (mm)", "picked")
    text = table(header, rows)
    print(text)
    if args.results:
        command = ["python", "benchmarks/bench_sim_step.py", "--tray-type", str(args.tray_type),
                   "--seeds", *map(str, args.seeds), "--steps", *map(str, args.steps),
                   "--perception", args.perception, "--verify", args.verify]
        write_section(args.results, "sim_step", "\n\n".join([provenance(command), text]))
        print(f"results: {args.results} (section sim_step)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
