"""`transplanter simulate`: transplant one whole tray in the full Drake system and report it.

With no arguments it runs the built-in default scenario (a 128-cell tray, LRGN perception, truth
verification); a scenario whose `head:` has several grippers runs the head
(transplanter.head_system). Prints the summary table (transplanter.report); `--report` writes
the JSON report, `--meshcat` serves Meshcat on localhost and prints its URL, `--record` writes
the whole cycle as a self-contained HTML recording, `--timeline` (a head of several grippers)
a PNG of its carriage's x over the tray beside its camera carriage's. Existing output files
are kept unless --force.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from transplanter.cli import UsageError

PERCEPTION = ("lrgn", "oracle", "fixed")  # transplanter.scenario.PerceptionMode (not imported:
VERIFY = ("truth", "depth", "off")  # planning.verification.VerifyMode; --help stays fast)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="transplant one tray in the full Drake system and report it",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", type=Path, help="scenario YAML (default: the built-in one)")
    p.add_argument("--tray-type", type=int, help="cells of the source tray (32, 50, 72, 128, ...)")
    p.add_argument("--seed", type=int, help="the tray's seed")
    p.add_argument("--perception", choices=PERCEPTION, help="perception mode")
    p.add_argument("--verify", choices=VERIFY, help="verification mode")
    p.add_argument("--max-cells", type=int, help="visit only the first N cells of the order")
    p.add_argument("--meshcat", action="store_true", help="serve Meshcat on localhost")
    p.add_argument("--record", type=Path, help="write a self-contained HTML recording")
    p.add_argument("--report", type=Path, help="write the JSON report")
    p.add_argument("--timeline", type=Path,
                   help="a head of several grippers: write a PNG of its carriage's x over the "
                        "tray (and its camera carriage's)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def check_outputs(paths, force: bool) -> None:
    """UsageError when an output exists (without force) or names a folder."""
    for path in paths:
        if path is None:
            continue
        if path.is_dir():
            raise UsageError(f"{path} is a folder; give a file name")
        if path.exists() and not force:
            raise UsageError(f"{path} exists; pass --force to overwrite it")


def load(args) -> object:
    """The scenario of the arguments: the file (or the default) with the overrides."""
    from transplanter.scenario import Scenario, load_scenario

    scenario = load_scenario(args.scenario) if args.scenario else Scenario()
    return scenario.with_overrides(tray_type=args.tray_type, seed=args.seed,
                                   perception=args.perception, verify=args.verify,
                                   max_cells=getattr(args, "max_cells", None))


def run(args) -> int:
    check_outputs((args.report, args.record, args.timeline), args.force)
    if args.record is not None and args.record.suffix.lower() not in (".html", ".htm"):
        raise UsageError(f"--record {args.record}: the recording is HTML; name it *.html")
    if args.timeline is not None and args.timeline.suffix.lower() != ".png":
        raise UsageError(f"--timeline {args.timeline}: the timeline is a PNG; name it *.png")
    scenario = load(args)
    if args.timeline is not None and not scenario.head.multi:
        raise UsageError("--timeline draws a head of several grippers; the scenario's "
                         "head.grippers is 1")

    from planning.atomic import write_text_atomic
    from sim.stock import describe, stock_warnings
    from transplanter.report import build_report, summary_table, write_report
    from transplanter.system import make_meshcat, simulate

    grown = scenario.world_config().resolved()
    print(f"{grown.tray_type}-cell tray, {describe(grown)}", flush=True)
    for line in stock_warnings(grown):
        print(f"warning: {line}", file=sys.stderr, flush=True)
    meshcat = make_meshcat() if (args.meshcat or args.record) else None
    if meshcat is not None and args.meshcat:
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    result = simulate(scenario, meshcat, progress=not args.no_progress,
                      record=args.record is not None)
    report = build_report(result)
    print(summary_table(report))
    if args.report is not None:
        write_report(report, args.report)
        print(f"report: {args.report}")
    if args.record is not None:
        write_text_atomic(args.record, meshcat.StaticHtml())
        print(f"recording: {args.record}")
    if args.timeline is not None:
        from transplanter.head_timeline import write_timeline

        s = report["summary"]
        write_timeline(result.planner, args.timeline,
                       f"{scenario.head.grippers} grippers, seed {scenario.seed}: "
                       f"{s['picked']} picked, {s['seedlings_per_hour']:,.0f} seedlings/h")
        print(f"timeline: {args.timeline}")
    return 0
