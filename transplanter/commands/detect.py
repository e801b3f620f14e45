"""`transplanter detect`: a grasp for every cell of a user's photograph of a tray."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "detect",
        help="grasps for every cell of a photograph of a tray (JSON, CSV, overlay)",
        description="Find the tray in a photograph taken from roughly above (PNG or JPEG, any "
        "size, EXIF orientation applied), or take its four corners from --corners; rectify it "
        "to the tray standard's geometry, check the standard's cell grid against the "
        "photograph's, cut every cell as the network's weights expect and write each cell's "
        "grasp (its point in photograph pixels and in tray mm, angle, opening, confidence, "
        "empty) to grasps.json and grasps.csv, with overlay.png (the photograph with the "
        "grid and grasps) and crops.png (the crops with theirs).",
    )
    p.add_argument("--image", required=True, help="the photograph (PNG or JPEG)")
    p.add_argument("--tray-type", required=True, type=int,
                   help="cells per tray: 32, 50, 72, 128, 200 or 288")
    p.add_argument("--corners", default=None,
                   help="the tray's four outer corners by hand, x1,y1,...,x4,y4 in photograph "
                   "pixels, any order (default: found)")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--weights", default=None,
                        help="weights.pt of `transplanter train` (default: the shipped "
                        "models/lrgn/weights.pt)")
    source.add_argument("--onnx", default=None,
                        help="an .onnx file of `transplanter export`, run in onnxruntime")
    p.add_argument("--camera-height", type=float, default=500.0,
                   help="the lens's height above the tray's rim in mm, for the substrate's "
                   "parallax below the rim (default 500, the light box's)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite an earlier detect's files")
    p.set_defaults(func=run)


def run(args) -> int:
    import math
    from pathlib import Path

    from sim.trays import TRAY_TYPES
    from transplanter.cli import UsageError
    from transplanter.photo import OUTPUTS, parse_corners, read_photo

    if args.tray_type not in TRAY_TYPES:
        raise UsageError(f"--tray-type {args.tray_type}: unknown tray type; use one of "
                         + ", ".join(map(str, TRAY_TYPES)))
    if not (math.isfinite(args.camera_height) and 100.0 <= args.camera_height <= 10000.0):
        raise UsageError(f"--camera-height {args.camera_height}: must lie in [100, 10000] mm")
    corners = parse_corners(args.corners) if args.corners is not None else None
    out = Path(args.out)
    existing = [name for name in OUTPUTS if (out / name).exists()]
    if existing and not args.force:
        raise UsageError(f"{out} already holds {', '.join(existing)}; pass --force to "
                         "overwrite or choose another --out")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a folder")
    photo = read_photo(args.image)

    from transplanter.perception.onnx_model import open_detector
    from transplanter.photo import detect_photo, write_outputs
    from transplanter.scenario import PerceptionConfig

    weights = args.onnx or args.weights or PerceptionConfig().weights_path()
    if args.onnx and not args.onnx.lower().endswith(".onnx"):
        raise UsageError(f"--onnx {args.onnx}: the file name must end in .onnx (a checkpoint "
                         "goes to --weights)")
    detector = open_detector(weights)
    result = detect_photo(photo, args.tray_type, detector, corners,
                          camera_height=1e-3 * args.camera_height)
    paths = write_outputs(out, photo, result, str(args.image), detector.backend)
    empty = sum(c.empty for c in result.cells)
    print(f"transplanter detect: a {args.tray_type}-cell tray in {args.image} "
          f"({photo.shape[1]} x {photo.shape[0]} px), corners "
          f"{'given' if result.corners_given else 'found'}, grid checked "
          f"({result.scores[args.tray_type]:.0f} grey levels)")
    print(f"  cells      {len(result.cells)} ({empty} called empty), {detector.backend}")
    for path in paths:
        print(f"  wrote      {path}")
    if detector.view == "top":
        print("  note       these weights were trained on top views (colour and depth drawn "
              "straight down); a photograph has no depth, so raised leaves are drawn where the "
              "camera sees them, and its grasps are less accurate the nearer the camera: take "
              "it from farther with a longer lens (docs/results.md, \"Grasps from a "
              "photograph\")")
    return 0
