"""`transplanter export --onnx OUT`: LRGN weights as an ONNX file for onnxruntime."""

from __future__ import annotations


def register(subparsers) -> None:
    from transplanter.perception.onnx_model import ONNX_OPSET

    p = subparsers.add_parser(
        "export",
        help="export LRGN weights as an ONNX file (dynamic batch) for onnxruntime",
        description=f"Write the network of --weights as one ONNX graph (opset {ONNX_OPSET}, "
        "float32, dynamic batch; input 'image' (B, 3, S, S) ImageNet-normalised RGB at the "
        "weights' input size S, outputs the logit maps 'region', 'angle' (at the angle "
        "head's resolution, S / 4 for LRGN), 'width'; batch norms folded), with the "
        "weights' decoding constants (view, empty threshold, width calibration) in its "
        "metadata: `detect --onnx` and `evaluate --weights OUT` decode it as the weights.",
    )
    p.add_argument("--onnx", required=True, help="the .onnx file to write")
    p.add_argument("--weights", default=None,
                   help="weights.pt of `transplanter train` (default: the shipped "
                   "models/lrgn/weights.pt)")
    p.add_argument("--force", action="store_true", help="overwrite --onnx if it exists")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from transplanter.cli import UsageError
    from transplanter.perception.detector import build_model, load_checkpoint
    from transplanter.perception.onnx_model import ONNX_OPSET, export_onnx, is_onnx
    from transplanter.scenario import PerceptionConfig

    out = Path(args.onnx)
    if not is_onnx(out):
        raise UsageError(f"--onnx {out}: the file name must end in .onnx")
    if out.exists() and not args.force:
        raise UsageError(f"{out} exists; pass --force to overwrite it or choose another --onnx")
    weights = Path(args.weights) if args.weights else PerceptionConfig().weights_path()
    ckpt = load_checkpoint(weights)
    header = export_onnx(ckpt, build_model(ckpt, weights), out)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, opset {ONNX_OPSET}, "
          f"{header['arch']}, input (batch, 3, {header['input_size']}, "
          f"{header['input_size']}), {header.get('view', 'camera')} view) from {weights}")
    return 0
