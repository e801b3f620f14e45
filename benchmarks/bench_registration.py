"""Stops of a fault-free machine, and of one beyond the envelope, on every tray standard.

    .venv/bin/python benchmarks/bench_registration.py [--trays 50] [--seed 100]
        [--standards 32 50 72 128 200 288] [--beyond 3] [--cache runs/bench-registration.jsonl]
        [--results docs/results.md]

Each tray is built as `simulate` builds it (LRGN perception, head-camera depth verification)
and only its perception step runs (Simulator.Initialize: the photograph, the tray camera's
registration, the head camera's check on the calibration target, its registration of the tray,
the exposure check, LRGN on one cell): every check that may stop a tray before its first pick.
The first table counts the stops of TRAYS fault-free trays a standard (seeds SEED ...) and the
largest disagreement with one rigid motion (residual) and shift each camera's registration
measured; the second, for BEYOND trays a standard, how many trays each fault just beyond the
envelope stops (it must stop every one). Per-tray results are appended to CACHE, so a stopped
run resumes where it was.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from results_page import provenance, publish, table  # noqa: E402

from transplanter.fault_sweep import with_fault  # noqa: E402
from transplanter.scenario import default_scenario  # noqa: E402

BEYOND = (("tray_offset", 0.008), ("tray_yaw_deg", 2.0), ("camera_rotation_deg", 2.0),
          ("head_camera_translation", 0.002), ("head_camera_rotation_deg", 1.0))
"""The fault levels just beyond the envelope (docs/results.md, "Faults: the envelope")."""


def stop_checks(tray_type: int, seed: int, fault: str | None = None,
                level: float | None = None) -> dict:
    """The perception step's stop checks of one tray (the module docstring): why it stopped
    (None: it did not) and each registration's residual and largest shift (m; None where the
    check did not get that far)."""
    from pydrake.systems.analysis import Simulator

    from transplanter.system import build_system

    base = default_scenario(tray_type=tray_type, seed=seed, verify="depth", max_cells=1)
    scenario = with_fault(base, fault, level)
    with build_system(scenario) as system:
        simulator = Simulator(system.diagram)
        simulator.Initialize()
        result = system.perception.result(
            system.perception.GetMyContextFromRoot(simulator.get_context()))
        del simulator

    def measured(reg):
        finite = reg is not None and reg.residual != float("inf")
        return (reg.residual, reg.offset) if finite else (None, None)

    (tray_res, tray_off), (head_res, head_off) = (measured(result.overhead),
                                                  measured(result.registration))
    return dict(tray_type=tray_type, seed=seed, fault=fault, level=level,
                stopped=result.stopped, tray_residual=tray_res, tray_offset=tray_off,
                head_residual=head_res, head_offset=head_off)


def _mm(values) -> str:
    values = [v for v in values if v is not None]
    return f"{1e3 * max(values):.2f}" if values else "-"


def main(argv=None) -> int:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--standards", type=int, nargs="+", default=[32, 50, 72, 128, 200, 288])
    ap.add_argument("--trays", type=int, default=50, help="fault-free trays a standard")
    ap.add_argument("--seed", type=int, default=100, help="the first tray's seed")
    ap.add_argument("--beyond", type=int, default=3,
                    help="trays a standard for each fault beyond the envelope (0: none)")
    ap.add_argument("--cache", default="runs/bench-registration.jsonl",
                    help="per-tray results, appended (a rerun resumes)")
    ap.add_argument("--results", help="rewrite the 'registration' section of this page")
    args = ap.parse_args(argv)
    if args.trays < 1 or args.beyond < 0:
        sys.exit("bench_registration: --trays must be >= 1 and --beyond >= 0")
    cache = Path(args.cache)
    cache.parent.mkdir(parents=True, exist_ok=True)
    done = {}
    if cache.is_file():
        for line in cache.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:  # a line cut short by a stopped run: done again
                continue
            done[(row["tray_type"], row["seed"], row["fault"], row["level"])] = row
    tasks = [(t, args.seed + k, None, None) for t in args.standards for k in range(args.trays)]
    tasks += [(t, args.seed + args.trays + k, f, lv) for t in args.standards
              for f, lv in BEYOND for k in range(args.beyond)]
    for task in tqdm([t for t in tasks if t not in done], desc="trays", unit="tray"):
        row = stop_checks(*task)
        with cache.open("a") as f:
            f.write(json.dumps(row) + "\n")
        done[task] = row
        gc.collect()

    rows = []
    for t in args.standards:
        mine = [done[k] for k in tasks if k[0] == t and k[2] is None]
        stopped = [r for r in mine if r["stopped"]]
        rows.append([t, len(mine), len(stopped), _mm(r["tray_residual"] for r in mine),
                     _mm(r["tray_offset"] for r in mine), _mm(r["head_residual"] for r in mine),
                     _mm(r["head_offset"] for r in mine),
                     stopped[0]["stopped"] if stopped else ""])
    first = table(["standard", "fault-free trays", "stopped", "tray camera residual (mm)",
                   "tray camera shift (mm)", "head camera residual (mm)",
                   "head camera shift (mm)", "first stop"], rows)
    body = [provenance(["benchmarks/bench_registration.py", *(argv or sys.argv[1:])]), "",
            first]
    if args.beyond:
        rows = []
        for f, lv in BEYOND:
            row = [f"{f} {lv:g}"]
            for t in args.standards:
                mine = [done[k] for k in tasks if k[0] == t and k[2] == f]
                row.append(f"{sum(bool(r['stopped']) for r in mine)}/{len(mine)}")
            rows.append(row)
        body += ["", table(["fault beyond the envelope", *map(str, args.standards)], rows)]
    publish("\n".join(body), args.results, "registration")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
