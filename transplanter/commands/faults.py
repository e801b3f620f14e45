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

from transplanter.cli import UsageError
from transplanter.commands.tune import add_sweep_arguments, check_sweep_arguments


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "faults", help="sweep faults (calibration, noise, lights, a moved tray) and measure "
        "damage and picks against the truth", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_sweep_arguments(p, "level")
    p.add_argument("--max-cells", type=int, help="visit only the first N cells of each tray "
                   "(default: the scenario's, all)")
    p.add_argument("--perception", choices=("lrgn", "oracle", "fixed"), default="lrgn",
                   help="perception mode (default lrgn)")
    p.add_argument("--verify", choices=("depth", "truth", "off"), default="depth",
                   help="verification mode (default depth: the head camera)")
    p.add_argument("--no-registration", action="store_true",
                   help="run without registration (to see what it prevents)")
    p.set_defaults(func=run)


def run(args) -> int:
    check_sweep_arguments(args)
    if args.max_cells is not None and args.max_cells < 1:
        raise UsageError(f"--max-cells must be >= 1, got {args.max_cells}")

    from transplanter import fault_sweep
    from transplanter.scenario import Scenario, load_scenario

    grid = fault_sweep.load_fault_grid(args.grid)
    base = load_scenario(args.scenario) if args.scenario else Scenario()
    base = base.with_overrides(tray_type=args.tray_type, seed=args.seed,
                               perception=args.perception, verify=args.verify,
                               max_cells=args.max_cells,
                               **({"registration": {"enabled": False}}
                                  if args.no_registration else {}))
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
