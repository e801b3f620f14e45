"""`transplanter dataset`: render N trays into labelled 350 x 350 per-cell crops (sim.dataset)."""

from __future__ import annotations

from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "dataset",
        help="render trays into a labelled per-cell grasp dataset",
        description="Render N simulated trays and write per-cell crops (images/*.png), dense "
        "grasp labels (labels/*.npz: the oracle's physical labels and, beside them, the paper's "
        "labels drawn from the image), manifest.csv (train/val split 8:2 by tray) and one record "
        "per tray (trays/*.json). Resumes an interrupted run in the same folder; refuses a "
        "folder that holds a dataset of other settings.",
    )
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--trays", type=int, default=10, help="number of trays (default 10)")
    p.add_argument("--tray-type", type=int, default=None,
                   help="cells per tray: 32, 50, 72, 128, 200 or 288 (default: the scenario's, "
                   "128)")
    p.add_argument("--seed", type=int, default=None,
                   help="dataset seed; tray i grows from a seed derived from (seed, i) "
                   "(default: the scenario's, 0)")
    p.add_argument("--scenario", default=None,
                   help="scenario YAML: its world, camera, scene and perception crop settings "
                   "are used")
    p.add_argument("--view", choices=("camera", "top"), default="camera",
                   help="what the crops show: camera, the tray camera's image (default), or "
                   "top, its colour and depth re-projected straight down (planning/ortho.py), "
                   "where a leaf is drawn over the point it stands above")
    p.add_argument("--appearance", choices=("fixed", "random"), default=None,
                   help="the trays' colours: fixed, the world config's (default: the "
                   "scenario's world.appearance, fixed), or random, each tray's plastic "
                   "(black, white or grey), substrate and leaf colours drawn from its seed "
                   "(sim/appearance.py; the labels are the same either way)")
    p.add_argument("--preview", action="store_true",
                   help="also write preview.png: crops with their labels drawn")
    p.add_argument("--relabel", action="store_true",
                   help="label the trays already in --out again with this code, keeping their "
                   "images (a build does this itself for trays labelled by code with fewer "
                   "label keys); resumable; only --out is used")
    p.set_defaults(func=run)


def run(args) -> int:
    from sim.trays import TRAY_TYPES
    from transplanter.cli import UsageError
    from transplanter.scenario import default_scenario, load_scenario

    if args.relabel:
        return relabel(Path(args.out))
    if args.trays < 1:
        raise UsageError(f"--trays {args.trays}: must be >= 1")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be >= 0")
    if args.tray_type is not None and args.tray_type not in TRAY_TYPES:
        raise UsageError(
            f"--tray-type {args.tray_type}: unknown tray type; use one of "
            + ", ".join(map(str, TRAY_TYPES))
        )
    base = load_scenario(args.scenario) if args.scenario else default_scenario()
    scenario = base.with_overrides(tray_type=args.tray_type, seed=args.seed)
    if args.appearance is not None:
        scenario = scenario.with_overrides(world={"appearance": args.appearance})

    import time

    from sim.dataset import DatasetSpec, build_dataset

    spec = DatasetSpec(
        seed=scenario.seed,
        world=scenario.world_config(),
        camera=scenario.camera,
        scene=scenario.scene,
        crop_size=scenario.perception.crop_size,
        crop_margin=scenario.perception.crop_margin,
        view=args.view,
    )
    t0 = time.perf_counter()
    summary = build_dataset(Path(args.out), args.trays, spec, preview=args.preview)
    wall = time.perf_counter() - t0
    print(
        f"{summary.out}: {summary.samples} samples ({summary.empty} empty) from "
        f"{summary.trays} trays of {spec.world.tray_type} cells, seed {spec.seed}, "
        f"{spec.view} view, {spec.world.appearance} appearance; "
        f"rendered {summary.rendered}, repaired {summary.repaired}, skipped {summary.skipped} "
        f"(complete), labelled again {summary.relabelled} in {wall:.1f} s"
    )
    print(f"  manifest: {summary.out / 'manifest.csv'}")
    if args.preview:
        print(f"  preview:  {summary.out / 'preview.png'}")
    return 0


def relabel(out) -> int:
    import time

    from sim.dataset import relabel_dataset
    from transplanter.cli import UsageError

    if not (out / "dataset.json").is_file():
        raise UsageError(f"--out {out}: no dataset.json there; --relabel needs a dataset folder")
    t0 = time.perf_counter()
    done, skipped = relabel_dataset(out)
    print(f"{out}: relabelled {done} trays, skipped {skipped} (done before) in "
          f"{time.perf_counter() - t0:.1f} s")
    return 0
