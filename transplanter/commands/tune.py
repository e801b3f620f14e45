"""`transplanter tune`: sweep the approach settings over the full system and recommend one.

The grid YAML maps a setting name to a list of values in SI units (m/s, m, m/s^2, m/s^3):

    v1: [0.3, 0.6]            # fast descent speed down to point E (m/s)
    v2: [0.05, 0.1, 0.2]      # slow speed from E into the substrate (m/s)
    e_height: [0.005, 0.01]   # point E above the canopy top (m)
    z_jerk: [200, 400]        # any MotionConfig axis limit by its field name
    rail_velocity: [0.3, 0.5] # the head's rail and trim limits (HeadConfig's names)
    flying_speed: [0, 0.25]   # the head's carriage past its camera stops (0: it stops)

The sweep is the product of the lists plus the scenario's own setting (the default). Each
setting runs the whole system (PD-tracked gantry, or a scenario's head of several grippers,
transplanter.head_system; perception oracle and truth verification by default, so the sweep
isolates the motion) on the same trays (seeds SEED, SEED + 1, ...) and is
measured on the executed states (transplanter.tuning). DIR gets results.csv (rewritten after
every setting; a rerun skips the finished ones), pareto.png and profile.png, and the
recommendation is printed: the fastest setting with zero damage, an entry speed at most
--max-entry-speed and a leaf clearance at least --min-clearance-margin.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from transplanter.cli import UsageError

PERCEPTION = ("oracle", "lrgn", "fixed")
VERIFY = ("truth", "depth", "off")


def register(subparsers) -> None:
    from transplanter.tuning import DEFAULT_MAX_ENTRY_SPEED, DEFAULT_MIN_CLEARANCE_MARGIN

    p = subparsers.add_parser(
        "tune", help="sweep approach speeds (V1, V2, E, axis limits) and recommend the fastest "
        "undamaging one", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_sweep_arguments(p, "setting")
    p.add_argument("--perception", choices=PERCEPTION, default="oracle",
                   help="perception mode (default oracle: the sweep isolates the motion)")
    p.add_argument("--verify", choices=VERIFY, default="truth",
                   help="verification mode (default truth)")
    p.add_argument("--max-entry-speed", type=float, default=DEFAULT_MAX_ENTRY_SPEED,
                   help=f"largest finger speed into the substrate of a recommended setting "
                   f"(m/s, default {DEFAULT_MAX_ENTRY_SPEED:g}: twice the default V2)")
    p.add_argument("--min-clearance-margin", type=float,
                   help="least executed leaf clearance of a recommended setting (m, default: "
                   "the base scenario's pick.leaf_clearance, the clearance every approach is "
                   f"verified with; {DEFAULT_MIN_CLEARANCE_MARGIN:g} in the built-in one)")
    p.set_defaults(func=run)


def add_sweep_arguments(p, per: str) -> None:
    """The arguments every sweep command takes (tune, faults): grid, out, scenario, tray type,
    trays (per `per`), seed and the executor's."""
    p.add_argument("--grid", type=Path, required=True, help="the grid YAML (see above)")
    p.add_argument("--out", type=Path, required=True, help="the results folder DIR")
    p.add_argument("--scenario", type=Path, help="base scenario YAML (default: the built-in one)")
    p.add_argument("--tray-type", type=int, help="cells of the source tray (default: the "
                   "scenario's, 128 in the built-in one)")
    p.add_argument("--trays", type=int, default=1, help=f"trays per {per} (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first tray (default 0)")
    add_executor_arguments(p, "local worker processes (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_executor_arguments(p, workers: str) -> None:
    """--workers (its help: `workers`), --executor and --address: where a command's tasks run
    (transplanter.tuning.executors)."""
    p.add_argument("--workers", type=int, default=1, help=workers)
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local process pool (default) or a Ray cluster")
    p.add_argument("--address", help="Ray cluster address (with --executor ray; default: "
                   "start a local Ray with --workers CPUs)")


def check_sweep_arguments(args) -> None:
    """UsageError, one line, for a sweep's impossible trays, seed, workers, address or out."""
    if args.trays < 1:
        raise UsageError(f"--trays must be >= 1, got {args.trays}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    check_executor_arguments(args)


def check_executor_arguments(args) -> None:
    """UsageError, one line, for impossible workers, an address without Ray, or an --out that
    is a file."""
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.address is not None and args.executor != "ray":
        raise UsageError("--address is for --executor ray")
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} is a file; give a folder")


def run(args) -> int:
    check_sweep_arguments(args)
    if not args.max_entry_speed > 0:
        raise UsageError(f"--max-entry-speed must be > 0 m/s, got {args.max_entry_speed}")
    if args.min_clearance_margin is not None and not args.min_clearance_margin >= 0:
        raise UsageError(f"--min-clearance-margin must be >= 0 m, got "
                         f"{args.min_clearance_margin}")

    from transplanter import tuning
    from transplanter.scenario import Scenario, load_scenario

    grid = tuning.load_grid(args.grid)
    base = load_scenario(args.scenario) if args.scenario else Scenario()
    base = base.with_overrides(tray_type=args.tray_type, seed=args.seed,
                               perception=args.perception, verify=args.verify)
    result = tuning.sweep(base, grid, args.out, trays=args.trays, seed=args.seed,
                          workers=args.workers, executor=args.executor, address=args.address,
                          progress=not args.no_progress, log=print)
    for label, error in result.refused.items():
        print(f"left out ({label}): {error}")
    rows = list(result.rows.values())
    margin = (base.pick.leaf_clearance if args.min_clearance_margin is None
              else args.min_clearance_margin)
    rec = tuning.recommend(rows, max_entry_speed=args.max_entry_speed,
                           min_clearance_margin=margin,
                           default_key=result.default_key)
    names = list(tuning.SETTING_COLUMNS) + [n for n in result.swept
                                            if n not in tuning.SETTING_COLUMNS]
    tuning.plot_pareto(rows, args.out / "pareto.png", rec, names, base.head.grippers)
    print(tuning.recommendation_text(rec, names, base.head.grippers))
    print(f"results: {args.out / tuning.RESULTS}")
    print(f"pareto:  {args.out / 'pareto.png'}")
    if rec.best is not None:
        profile = tuning.load_profile(args.out, tuning.setting_key(rec.best))
        if profile is None:
            print("profile: the recommended setting's pick profile is missing (no pick ran)")
        else:
            title = "recommended: " + tuning.setting_label({n: rec.best[n] for n in names})
            tuning.plot_profile(profile, args.out / "profile.png", title)
            print(f"profile: {args.out / 'profile.png'}")
    return 0
