"""`transplanter faults`: the full system under one fault at a time, against the truth.

The grid YAML maps a fault (a key of a scenario's `faults:` section, sim.faults.FaultConfig) to
the levels to run, in its units (m, deg, K, grey levels, px):

    tray_offset: [0.002, 0.005, 0.010]   # the tray moves after the photograph (m along x;
                                         # [x, y] for another direction)
    camera_rotation_deg: [0.5, 1.0]      # overhead camera about the tray's x axis
    head_camera_translation: [0.0005, 0.001, 0.003]
    depth_noise: [0.0001, 0.0003]        # both depth cameras (m)
    lean_deg: [5, 10, 20]                # seedlings lean after the photograph

Every level runs the whole system with that one fault (and the perfect machine once), on the
same trays (seeds SEED, SEED + 1, ...); DIR/faults.csv gets one row per level: picked,
skipped, damaged (the damage audit of the executed states against the true tray), false
accepts (executed grasps the truth verifier rejects, margins included), the closest an
executed grasp came to a leaf or stem (truth, mm) and trays stopped by registration, with the
reason; DIR/faults.png plots damage and picks against each fault's level. A rerun skips the
finished levels. The printed envelope is, per fault, the largest level with no damage.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from transplanter.cli import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "faults", help="sweep faults (calibration, noise, lights, a moved tray) and measure "
        "damage and picks against the truth", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--grid", type=Path, required=True, help="the fault grid YAML (see above)")
    p.add_argument("--out", type=Path, required=True, help="the results folder DIR")
    p.add_argument("--scenario", type=Path, help="base scenario YAML (default: the built-in one)")
    p.add_argument("--tray-type", type=int, help="cells of the source tray (default: the "
                   "scenario's, 128 in the built-in one)")
    p.add_argument("--trays", type=int, default=1, help="trays per level (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first tray (default 0)")
    p.add_argument("--max-cells", type=int, help="visit only the first N cells of each tray "
                   "(default: the scenario's, all)")
    p.add_argument("--perception", choices=("lrgn", "oracle", "fixed"), default="lrgn",
                   help="perception mode (default lrgn)")
    p.add_argument("--verify", choices=("depth", "truth", "off"), default="depth",
                   help="verification mode (default depth: the head camera)")
    p.add_argument("--no-registration", action="store_true",
                   help="run without registration (to see what it prevents)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local process pool (default) or a Ray cluster")
    p.add_argument("--address", help="Ray cluster address (with --executor ray)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.trays < 1:
        raise UsageError(f"--trays must be >= 1, got {args.trays}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.max_cells is not None and args.max_cells < 1:
        raise UsageError(f"--max-cells must be >= 1, got {args.max_cells}")
    if args.address is not None and args.executor != "ray":
        raise UsageError("--address is for --executor ray")
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} is a file; give a folder")

    from dataclasses import replace

    from transplanter import fault_sweep
    from transplanter.scenario import Scenario, load_scenario

    grid = fault_sweep.load_fault_grid(args.grid)
    base = load_scenario(args.scenario) if args.scenario else Scenario()
    base = base.with_overrides(tray_type=args.tray_type, seed=args.seed,
                               perception=args.perception, verify=args.verify)
    if args.max_cells is not None:
        base = replace(base, max_cells=args.max_cells)
    if args.no_registration:
        base = replace(base, registration=replace(base.registration, enabled=False))
    rows = fault_sweep.sweep_faults(base, grid, args.out, trays=args.trays, seed=args.seed,
                                    workers=args.workers, executor=args.executor,
                                    address=args.address, progress=not args.no_progress,
                                    log=print)
    print(fault_sweep.format_rows(rows))
    print("envelope (no executed grasp damaged a seedling up to):")
    for fault, e in fault_sweep.envelope(rows, grid).items():
        safe = "not even the smallest level" if e["safe"] is None else (
            f"{e['safe']:g} ({100 * e['picked']:.0f} % picked)")
        print(f"  {fault}: {safe}" + (f"; beyond: {e['beyond']}" if e["beyond"] else ""))
    print(f"results: {args.out / fault_sweep.RESULTS}")
    print(f"plot:    {args.out / 'faults.png'}")
    return 0
