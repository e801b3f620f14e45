"""`transplanter demo`: render the default tray, cut and label its cells, write two pictures.

The first half of `make demo` (the second is `transplanter simulate`): the overhead image of
the built-in default tray (tray.png), every cell's crop with its ground-truth grasp label drawn
(crops.png, laid out like the tray: row 0 at the bottom; by default in the view the scenario's
LRGN weights were trained on, planning.ortho.VIEWS), and a one-screen summary.
"""

from __future__ import annotations

OUTPUTS = ("tray.png", "crops.png")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="render the default tray and its labelled cell crops",
        description="Render the built-in default tray (128 cells) with the overhead camera, cut "
        "it into per-cell crops with their ground-truth grasp labels, write tray.png and "
        "crops.png, and print a summary.",
    )
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--tray-type", type=int, default=None,
                   help="cells per tray: 32, 50, 72, 128, 200 or 288 (default 128)")
    p.add_argument("--seed", type=int, default=None, help="tray seed (default 0)")
    p.add_argument("--scenario", default=None, help="scenario YAML (world, camera, scene)")
    p.add_argument("--view", choices=("camera", "top"), default=None,
                   help="the crops of crops.png: camera (cut from the photograph) or top (its "
                   "colour and depth re-projected straight down); default: the view of the "
                   "scenario's LRGN weights, what the network sees")
    p.add_argument("--force", action="store_true", help="overwrite an earlier demo's files")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from sim.trays import TRAY_TYPES
    from transplanter.cli import UsageError
    from transplanter.scenario import default_scenario, load_scenario

    if args.tray_type is not None and args.tray_type not in TRAY_TYPES:
        raise UsageError(
            f"--tray-type {args.tray_type}: unknown tray type; use one of "
            + ", ".join(map(str, TRAY_TYPES))
        )
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be >= 0")
    out = Path(args.out)
    existing = [name for name in OUTPUTS if (out / name).exists()]
    if existing and not args.force:
        raise UsageError(
            f"{out} already holds {', '.join(existing)}; pass --force to overwrite or choose "
            "another --out"
        )
    base = load_scenario(args.scenario) if args.scenario else default_scenario()
    scenario = base.with_overrides(tray_type=args.tray_type, seed=args.seed)

    import time

    from planning.atomic import write_bytes_atomic
    from sim.crops import cut_view_crops
    from sim.dataset import check_writable, crop_grid, draw_labels, png_bytes
    from sim.labels import dense_labels
    from sim.renderer import TrayRenderer
    from sim.stock import describe, stock_warnings
    from sim.world import grow_tray

    check_writable(out)
    view = args.view
    if view is None:
        from transplanter.perception.onnx_model import weights_view

        view = weights_view(scenario.perception.weights_path())
    t0 = time.perf_counter()
    world = grow_tray(scenario.world_config(), scenario.seed)
    model = world.world_model()
    t1 = time.perf_counter()
    renderer = TrayRenderer(world, camera_config=scenario.camera, config=scenario.scene)
    t2 = time.perf_counter()
    frame = renderer.render(depth=view == "top", label=False)
    image = frame.rgb
    t3 = time.perf_counter()
    crops = cut_view_crops(view, image, frame.depth, renderer.camera, model,
                           scenario.perception.crop_size, scenario.perception.crop_margin)
    t4 = time.perf_counter()
    labelled = {
        (c.row, c.col): draw_labels(c.image, dense_labels(world, c.row, c.col, c.frame, view))
        for c in crops
    }
    t5 = time.perf_counter()
    # Lay the crops out as the tray appears in the image: row 0 (tray -y) at the bottom.
    tiles = [labelled[(r, c)] for r in reversed(range(model.rows)) for c in range(model.cols)]
    grid = crop_grid(tiles, model.cols, tile=max(96, min(175, 2000 // model.cols)))
    write_bytes_atomic(out / "tray.png", png_bytes(image))
    write_bytes_atomic(out / "crops.png", png_bytes(grid))

    empty = sum(c.empty for c in model.cells)
    cam = renderer.camera
    plane = float(sum(c.substrate_z for c in model.cells) / len(model.cells))
    print(f"transplanter demo: a {model.tray_type}-cell tray ({model.rows} x {model.cols}), "
          f"seed {scenario.seed}")
    print(f"  cells           {len(model.cells)} ({empty} empty, {len(model.cells) - empty} "
          "seedlings)")
    print(f"  {describe(world.config)}")
    for line in stock_warnings(world.config):
        print(f"  warning: {line}")
    print(f"  image           {cam.width} x {cam.height} px, "
          f"{cam.pixels_per_metre(0.0) / 1e3:.2f} px/mm at the rim, "
          f"{cam.pixels_per_metre(plane) / 1e3:.2f} px/mm on the substrate")
    print(f"  crops           {len(crops)} x {crops[0].image.shape[0]} px, side "
          f"{crops[0].frame.side_px:.0f} px = {scenario.perception.crop_margin:g} x pitch, "
          f"{view} view")
    print(f"  grow            {t1 - t0:6.2f} s")
    print(f"  scene + render  {t2 - t1:6.2f} s + {t3 - t2:.2f} s (RenderEngineVtk, headless"
          f"{', colour and depth' if view == 'top' else ''})")
    print(f"  crop + label    {t4 - t3:6.2f} s + {t5 - t4:.2f} s")
    for name, what in zip(OUTPUTS, ("overhead image of the tray",
                                    "every cell's crop, grasp label in green, region in blue"),
                          strict=True):
        print(f"  wrote           {out / name}  ({what})")
    return 0
