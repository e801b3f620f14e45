"""One process transplanting many trays in a row: its resident memory after each.

    .venv/bin/python benchmarks/bench_memory.py [--trays 20] [--tray-type 32] [--seed 0]
        [--verify depth] [--results docs/results.md]

Each tray is built and run as `transplanter simulate` does (transplanter.system.simulate: the
diagram released after its run, transplanter.lifetime) with LRGN perception and the given
verify mode, seeds SEED, SEED + 1, ...; after each the garbage is collected and the process's
resident set size (VmRSS of /proc/self/status) read. The table gives it per tray and its growth
since the first tray, the figure that must stay within 100 MB.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from results_page import provenance, publish, table  # noqa: E402

from transplanter.scenario import default_scenario  # noqa: E402
from transplanter.system import simulate  # noqa: E402


def resident_mb() -> float:
    """This process's resident set size (MB)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status")


def main(argv=None) -> int:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trays", type=int, default=20)
    ap.add_argument("--tray-type", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--verify", default="depth", choices=("off", "truth", "depth"))
    ap.add_argument("--results", help="rewrite the 'memory' section of this results page")
    args = ap.parse_args(argv)
    if args.trays < 2:
        sys.exit("bench_memory: --trays must be >= 2 (growth is measured from the first tray)")
    start = resident_mb()
    rows = []
    for k in tqdm(range(args.trays), desc="trays", unit="tray"):
        t0 = time.perf_counter()
        scenario = default_scenario(tray_type=args.tray_type, seed=args.seed + k,
                                    verify=args.verify)
        run = simulate(scenario, progress=False)
        picked = sum(r.outcome == "picked" for r in run.records)
        del run
        gc.collect()
        rows.append((k + 1, args.seed + k, picked, resident_mb(), time.perf_counter() - t0))
    first = rows[0][3]
    body = [provenance(["benchmarks/bench_memory.py", *(argv or sys.argv[1:])]),
            f"Resident before the first tray: {start:.0f} MB.", "",
            table(["tray", "seed", "picked", "resident (MB)", "since the first (MB)",
                   "wall (s)"],
                  [(k, s, p, f"{m:.0f}", f"{m - first:+.0f}", f"{t:.1f}")
                   for k, s, p, m, t in rows]),
            "", f"Largest growth since the first tray: "
            f"{max(m for *_, m, _ in rows) - first:+.0f} MB over {args.trays} trays."]
    publish("\n".join(body), args.results, "memory")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
