"""`transplanter calibrate`: the decoding constants of LRGN weights, again, from validation."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate trained weights' empty threshold and width calibration on validation",
        description="Detect every validation crop of the --data folders with the weights' raw "
        "openings, calibrate the empty-cell threshold and the opening factor of each crop "
        "side (the median label / predicted opening; the network cannot see a crop's scale), "
        "as `transplanter train` does after each validated epoch, and write the weights with "
        "them to --out. Use it on weights trained before width calibration existed.",
    )
    p.add_argument("--weights", required=True, help="weights.pt of `transplanter train`")
    p.add_argument("--data", required=True, nargs="+",
                   help="dataset folder(s) with a val split (the folders the weights were "
                   "trained on)")
    p.add_argument("--out", required=True, help="weights file to write")
    p.add_argument("--force", action="store_true",
                   help="replace --out if it exists (it may be --weights itself)")
    p.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto",
                   help="inference precision (default auto: bf16 where the CPU runs it fast)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from transplanter.perception.decoding import WidthCalibration
    from transplanter.perception.train import calibrate

    val = calibrate(args.weights, args.data, args.out, force=args.force,
                    precision=args.precision, progress=not args.no_progress)
    width = WidthCalibration.from_dict(val["width_calibration"])
    print(f"empty threshold {val['empty_threshold']:.3f}; openings "
          + (width.describe() if width is not None else "not calibrated (too few seedlings "
             "found where their reference grasp is, or crops without frames)"))
    print(f"validation with them (in-sample: calibrated on these crops): "
          f"{val['counts']['seedlings']} seedlings, accuracy@0.25 "
          f"{100 * (val['accuracy']['0.25'] or 0):.2f}% reference, "
          f"{100 * (val['accuracy_region']['0.25'] or 0):.2f}% region; wrote {args.out}")
    return 0
