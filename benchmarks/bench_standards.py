"""Every tray standard through the whole system: oracle acceptance, picks, damage, speed.

    .venv/bin/python benchmarks/bench_standards.py [--standards 32 50 72 128 200 288]
        [--seed 7] [--verify truth depth] [--perception lrgn] [--results docs/results.md]

One row per standard (seed SEED, a seed no development used): the seedlings, how many oracle
grasps the truth verifier accepts (`transplanter verify --all`'s check), and for each verify
mode a whole-tray `simulate` with the perception given: seedlings picked, damaged, planning
throughput (cells/s: perception + verification + motion planning) and the run's wall time.
A tray of the first standard (seed SEED + 1) is simulated in each mode before the table, so
that the process's one-time costs (imports, the first network inference and depth survey) fall
on no standard's figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from bench_system import scenario_of as scenario  # noqa: E402
from results_page import provenance, table, write_section  # noqa: E402

from planning.verifier import GraspVerifier  # noqa: E402
from sim.labels import oracle_grasp  # noqa: E402
from sim.world import grow_tray  # noqa: E402
from transplanter.report import build_report  # noqa: E402
from transplanter.scenario import Scenario  # noqa: E402
from transplanter.system import simulate  # noqa: E402


def oracle_acceptance(sc: Scenario) -> tuple[int, int]:
    """(seedlings, oracle grasps the truth verifier accepts) of the scenario's tray."""
    world = grow_tray(sc.world_config(), sc.seed)
    truth = world.world_model()
    verifier = GraspVerifier(truth, config=sc.verifier_config())
    seedlings = accepted = 0
    for cell in truth.cells:
        if cell.empty:
            continue
        seedlings += 1
        grasp = oracle_grasp(world, cell.row, cell.col)
        accepted += grasp is not None and verifier.verify(grasp, (cell.row, cell.col)).ok
    return seedlings, accepted


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--standards", type=int, nargs="+", default=[32, 50, 72, 128, 200, 288])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--perception", default="lrgn")
    ap.add_argument("--verify", nargs="+", default=["truth", "depth"])
    ap.add_argument("--results", help="rewrite the 'standards' section of this results page")
    args = ap.parse_args(argv)
    header = ["standard", "seedlings", "oracle accepted"]
    for mode in args.verify:
        header += [f"picked ({mode})", f"damaged ({mode})", f"cells/s ({mode})",
                   f"wall s ({mode})"]
    # One warm-up tray per mode first (the first standard, another seed): the process's
    # one-time costs (imports, the first network inference and depth survey, kernel set-up)
    # are not a tray's, and would fall on whichever standard ran first.
    for mode in args.verify:
        simulate(scenario(args.standards[0], args.seed + 1, args.perception, mode),
                 progress=False)
    rows = []
    for tray_type in args.standards:
        base = scenario(tray_type, args.seed, args.perception, args.verify[0])
        seedlings, accepted = oracle_acceptance(base)
        row = [tray_type, seedlings, f"{accepted} ({100 * accepted / max(seedlings, 1):.1f} %)"]
        for mode in args.verify:
            t0 = time.perf_counter()
            s = build_report(simulate(scenario(tray_type, args.seed, args.perception, mode),
                                      progress=False))["summary"]
            cells_s = s["planning_cells_per_s"]
            row += [f"{s['picked']} ({100 * s['success_rate']:.1f} %)", s["damaged"],
                    "-" if cells_s is None else f"{cells_s:.1f}",
                    f"{time.perf_counter() - t0:.0f}"]
        rows.append(row)
        print(" | ".join(str(c) for c in row), flush=True)
    text = table(header, rows)
    print(text)
    if args.results:
        command = ["python", "benchmarks/bench_standards.py", "--standards",
                   *map(str, args.standards), "--seed", str(args.seed), "--perception",
                   args.perception, "--verify", *args.verify]
        write_section(args.results, "standards", "\n\n".join([provenance(command), text]))
        print(f"results: {args.results} (section standards)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
