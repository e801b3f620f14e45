"""The grasp network as an ONNX file, its forward pass in onnxruntime, and the detector of
any weights file.

`export_onnx` writes a checkpoint's network (LRGN or GR-ConvNet) as one ONNX graph, opset
ONNX_OPSET: input "image", float32 (B, 3, S, S) normalised as encoding.normalise_images does,
S the checkpoint's input_size, the batch B dynamic; outputs the network's logit maps "region"
(B, 1, S, S), "angle" (B, K, s, s) and "width" (B, 1, S, S), exactly as the torch module returns
them with dense_angle False (the angle at its head's resolution s: S / 4 for LRGN, S for
GR-ConvNet; decoding resizes it where it reads it), its batch norms folded. The checkpoint's
plain-data entries (view, input size, empty threshold, width calibration, smoothing, arch and
config, its validation record) travel in the file's metadata under
METADATA_KEY as JSON, so that `OnnxDetector` decodes an ONNX file as detector.GraspDetector
decodes the checkpoint: decoding.Detector's one decoder, only the forward pass runs in
onnxruntime (`OnnxNetwork`). Nothing here but export_onnx imports torch: `open_detector` of an
ONNX file runs with onnxruntime and numpy alone.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import numpy as np

from transplanter.perception.decoding import Detector, checkpoint_view

ONNX_OPSET = 17
"""The ONNX opset the export writes (onnxruntime runs it on every execution provider)."""

METADATA_KEY = "transplanter"
"""The metadata_props key of the checkpoint's header (JSON) in an exported file."""


OUTPUTS = ("region", "angle", "width")
"""The graph's outputs, in order: the network's logit maps."""


def is_onnx(path: str | Path) -> bool:
    """Whether a weights path names an ONNX file (by its suffix, .onnx)."""
    return Path(path).suffix.lower() == ".onnx"


def checkpoint_header(ckpt: dict) -> dict:
    """Every entry of a checkpoint that is plain data (JSON), the weights and any training
    state of tensors left out: whatever the detector reads of a checkpoint (view, input size,
    decoding constants, arch and config) travels with the graph."""
    header = {}
    for key, value in ckpt.items():
        try:
            json.dumps(value, allow_nan=False)
        except (TypeError, ValueError):
            continue
        header[key] = value
    return header


def export_onnx(ckpt: dict, model, out: str | Path, opset: int = ONNX_OPSET) -> dict:
    """Write `model`, the network of checkpoint `ckpt` (detector.load_checkpoint and
    build_model), to `out` (module docstring), its batch norms folded (detector.folded_network),
    atomically; the header it carries is returned."""
    import onnx
    import torch

    from planning.atomic import write_bytes_atomic
    from transplanter.perception.detector import folded_network

    model = folded_network(model.float())
    size = int(ckpt.get("input_size", 350))
    header = checkpoint_header(ckpt)
    header["input_size"] = size
    header.setdefault("arch", "lrgn")
    buffer = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        # The TorchScript exporter (dynamo=False) needs no onnxscript; PyTorch warns that it
        # is the older one, and its tracer that the input size becomes a constant, which it is.
        warnings.simplefilter("ignore")
        # dense_angle False: the angle logits at the head's resolution, as the torch
        # detector runs the network (decoding resizes what it reads).
        torch.onnx.export(model, (torch.zeros(1, 3, size, size),), buffer,
                          kwargs={"dense_angle": False},
                          input_names=["image"], output_names=list(OUTPUTS),
                          dynamic_axes={n: {0: "batch"} for n in ("image", *OUTPUTS)},
                          opset_version=opset, dynamo=False)
    graph = onnx.load_from_string(buffer.getvalue())
    entry = graph.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(header)
    graph.producer_name = "transplanter export"
    write_bytes_atomic(out, graph.SerializeToString())
    return header


class OnnxNetwork:
    """An exported network in an onnxruntime session (CPU): `header` holds the checkpoint's
    decoding constants (METADATA_KEY), `__call__` runs the forward pass of a float32 batch
    (B, 3, S, S) and returns its logit maps by name (OUTPUTS), float32 numpy arrays.

    threads: onnxruntime's intra-op threads (0: its default, every core)."""

    def __init__(self, path: str | Path, threads: int = 0):
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise ValueError(f"ONNX file {path} not found")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        # every graph optimisation (fusions, constant folding, the CPU's blocked layouts)
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            self.session = ort.InferenceSession(str(path), options,
                                                providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own types for a bad file
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise ValueError(f"{path} is not a readable ONNX file ({first[:120]})") from e
        meta = self.session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in meta:
            raise ValueError(f"{path} is not a grasp network exported by `transplanter export "
                             "--onnx` (no decoding constants in its metadata)")
        self.header = json.loads(meta[METADATA_KEY])
        self.path = path

    def __call__(self, x: np.ndarray) -> dict[str, np.ndarray]:
        x = np.ascontiguousarray(x, dtype=np.float32)
        return dict(zip(OUTPUTS, self.session.run(list(OUTPUTS), {"image": x}), strict=True))


class OnnxDetector(Detector):
    """decoding.Detector on an exported network (`OnnxNetwork`: onnxruntime, CPU, fp32):
    path the .onnx file, threads onnxruntime's intra-op threads (0: every core), decoding
    Detector's options."""

    def __init__(self, path: str | Path, threads: int = 0, **decoding):
        self.network = OnnxNetwork(path, threads)
        super().__init__(self.network.header, path, **decoding)

    @property
    def backend(self) -> str:
        return "onnxruntime"

    def _forward(self, x: np.ndarray) -> dict[str, np.ndarray]:
        return self.network(x.transpose(0, 3, 1, 2))


def open_detector(weights: str | Path, device: str = "cpu", precision: str = "auto",
                  threads: int = 0, **decoding) -> Detector:
    """The detector of a weights file: an ONNX export (.onnx: `OnnxDetector`, onnxruntime on
    the CPU in fp32 with `threads` intra-op threads, 0 every core; torch is never imported) or
    a checkpoint or shard folder of `transplanter train` (detector.GraspDetector on `device`
    in `precision`, with torch's threads); decoding: decoding.Detector's options. A bad file
    or an ONNX file asked for another device or precision is a one-line ValueError."""
    if is_onnx(weights):
        if device != "cpu" or precision not in ("auto", "fp32"):
            raise ValueError(f"an ONNX network runs on the CPU in fp32 (onnxruntime), not on "
                             f"{device} in {precision}")
        return OnnxDetector(weights, threads, **decoding)
    from transplanter.perception.detector import GraspDetector

    return GraspDetector(weights, device, precision, **decoding)


def weights_view(path: str | Path) -> str:
    """checkpoint_view of a weights file (or shard folder, or exported ONNX file)."""
    if is_onnx(path):
        return checkpoint_view(OnnxNetwork(path).header)
    from transplanter.perception.detector import load_checkpoint

    return checkpoint_view(load_checkpoint(path))
