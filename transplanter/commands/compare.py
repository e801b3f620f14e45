"""`transplanter compare`: the headline table: five ways to pick the same trays.

fixed (a conventional machine: cell centre, angle 0, a fixed opening, no verification), lrgn
without verification, lrgn + depth verification, lrgn + truth verification, and the oracle
(ground-truth grasps, truth verification) run on the same N trays (seeds S, S+1, ...); one row
per method: damage rate, pick success rate, skipped seedlings and seedlings per hour, pooled over
the trays. Without the LRGN weights the lrgn rows are reported as missing and the rest run. A
scenario whose head has several grippers compares them on that head (transplanter.system.
simulate).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from transplanter.cli import UsageError

METHODS = (
    ("fixed", "fixed", "off"),
    ("lrgn, no verification", "lrgn", "off"),
    ("lrgn + depth verification", "lrgn", "depth"),
    ("lrgn + truth verification", "lrgn", "truth"),
    ("oracle", "oracle", "truth"),
)
"""(row name, perception mode, verify mode) of the comparison."""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "compare", help="fixed / lrgn / lrgn + verification / oracle on the same trays",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", type=Path, help="scenario YAML (default: the built-in one)")
    p.add_argument("--tray-type", type=int, help="cells of the source tray")
    p.add_argument("--trays", type=int, default=1, help="how many trays (seeds S, S+1, ...)")
    p.add_argument("--seed", type=int, default=0, help="the first tray's seed")
    p.add_argument("--max-cells", type=int, help="visit only the first N cells of each tray")
    p.add_argument("--report", type=Path, help="write the table as JSON")
    p.add_argument("--force", action="store_true", help="overwrite an existing report")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def pooled(reports: list[dict]) -> dict:
    """Damage rate, success rate, skipped and seedlings per hour pooled over tray reports."""
    planted = sum(r["summary"]["cells"] - r["summary"]["empty"] for r in reports)
    picked = sum(r["summary"]["picked"] for r in reports)
    damaged = sum(r["summary"]["damaged"] for r in reports)
    skipped = sum(r["summary"]["skipped"] for r in reports)
    hours = sum(r["summary"]["picked"] / r["summary"]["seedlings_per_hour"]
                for r in reports if r["summary"]["seedlings_per_hour"] > 0)
    return {
        "trays": len(reports),
        "seedlings": planted,
        "damage_rate": damaged / planted if planted else 0.0,
        "success_rate": picked / planted if planted else 0.0,
        "damaged": damaged,
        "skipped": skipped,
        "seedlings_per_hour": picked / hours if hours > 0 else 0.0,
    }


def table(rows: list[tuple[str, dict | None]], note: str) -> str:
    head = (f"{'method':<28}{'damage rate':>12}{'success':>10}{'skipped':>9}"
            f"{'seedlings/h':>13}")
    lines = [note, head, "-" * len(head)]
    for name, r in rows:
        if r is None:
            lines.append(f"{name:<28}{'(no LRGN weights)':>44}")
            continue
        lines.append(f"{name:<28}{100 * r['damage_rate']:>11.2f}%{100 * r['success_rate']:>9.1f}%"
                     f"{r['skipped']:>9d}{r['seedlings_per_hour']:>13.0f}")
    return "\n".join(lines)


def run(args) -> int:
    from transplanter.commands.simulate import check_outputs, load

    check_outputs((args.report,), args.force)
    if args.trays < 1:
        raise UsageError(f"--trays {args.trays}: must be >= 1")
    args.perception = args.verify = None
    base = load(args)
    from planning.atomic import write_text_atomic
    from transplanter.report import build_report
    from transplanter.system import simulate

    have_weights = base.perception.weights_path().is_file()
    rows = []
    for name, perception, verify in METHODS:
        if perception == "lrgn" and not have_weights:
            rows.append((name, None))
            continue
        reports = []
        for k in range(args.trays):
            scenario = base.with_overrides(seed=args.seed + k, perception=perception,
                                           verify=verify)
            print(f"{name}: tray {k + 1}/{args.trays} (seed {args.seed + k})", flush=True)
            reports.append(build_report(simulate(scenario, progress=not args.no_progress)))
        rows.append((name, pooled(reports)))
    note = (f"{base.world.tray_type}-cell trays x {args.trays} (seeds {args.seed}-"
            f"{args.seed + args.trays - 1})"
            + (f", a head of {base.head.grippers} grippers" if base.head.multi else ""))
    if not have_weights:
        note += f"; LRGN weights {base.perception.weights_path()} missing: lrgn rows skipped"
    print(table(rows, note))
    if args.report is not None:
        write_text_atomic(args.report, json.dumps(
            {"note": note, "rows": [{"method": n, **(r or {"missing": "no LRGN weights"})}
                                    for n, r in rows]}, indent=1) + "\n")
    return 0
