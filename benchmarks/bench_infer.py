"""Inference speed of LRGN and GR-ConvNet side by side: torch fp32, torch bf16 (only where the
CPU has bf16 matrix units: transplanter.perception.precision), and onnxruntime on the ONNX
export (transplanter export --onnx), at batch 1 and 16.

Each figure is whole GraspDetector.detect calls on 350 x 350 uint8 crops (resize to the
weights' input size, the forward pass, the decoding), the median of --repeats timed calls
(round-robin over the rows, each after a warm-up call): images per second and the latency of
one call. LRGN is the shipped weights;
GR-ConvNet an untrained network of the same input size (the speed does not depend on the
weights). The ratio column is LRGN's images/s over GR-ConvNet's in the same backend and batch,
measured in the same run; the paper's 113 images/s (LRGN on an RTX 3080, its Table 4) is the
GPU reference row. Both backends get --threads threads.

    .venv/bin/python benchmarks/bench_infer.py [--repeats 5] [--threads 2] \
        [--results docs/results.md]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

import torch
from results_page import machine, provenance, publish, table
from tqdm import tqdm

from transplanter.perception.detector import GraspDetector, build_model, load_checkpoint
from transplanter.perception.evaluate import detect_seconds
from transplanter.perception.grconvnet import GRConvNet
from transplanter.perception.onnx_model import OnnxDetector, export_onnx
from transplanter.perception.precision import cpu_bf16_units, fast_bf16
from transplanter.perception.train import PRESETS, weights_dict

SHIPPED = Path(__file__).resolve().parents[1] / "models" / "lrgn" / "weights.pt"
PAPER_GPU_IMAGES_PER_S = 113.0
"""LRGN on an RTX 3080 (Yuan et al. 2025, Table 4): the GPU reference row."""
BATCHES = (1, 16)
CROP = 350


def detectors(weights: dict[str, Path], onnx: dict[str, Path], threads: int):
    """(network, backend, detector) of every row."""
    for name in weights:
        yield name, "torch fp32", GraspDetector(weights[name], precision="fp32")
        if fast_bf16("cpu"):
            yield name, "torch bf16", GraspDetector(weights[name], precision="bf16")
        yield name, "onnxruntime", OnnxDetector(onnx[name], threads)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed calls per figure (median)")
    ap.add_argument("--threads", type=int, default=2, help="threads of torch and onnxruntime")
    ap.add_argument("--results", default=None,
                    help="rewrite the results page's section 'infer' (docs/results.md)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        size = int(load_checkpoint(SHIPPED).get("input_size", 350))
        torch.manual_seed(0)
        gr = tmp / "grconvnet.pt"
        torch.save(weights_dict(GRConvNet(), PRESETS["cpu"]) | {"input_size": size}, gr)
        weights = {"LRGN": SHIPPED, "GR-ConvNet": gr}
        onnx = {name: tmp / f"{name}.onnx" for name in weights}
        for name, path in weights.items():
            ckpt = load_checkpoint(path)
            export_onnx(ckpt, build_model(ckpt, path), onnx[name])
        dets = {(name, backend): det for name, backend, det in
                detectors(weights, onnx, args.threads)}
        # Round-robin over the rows, so that a slow spell of the shared machine falls on all
        # of them alike; each call is timed after a warm-up call of its own.
        times = {(key, b): [] for key in dets for b in BATCHES}
        for _ in tqdm(range(max(1, args.repeats)), desc="rounds", unit="round"):
            for key, det in dets.items():
                for b in BATCHES:
                    times[(key, b)].append(detect_seconds(det, b, 1, CROP))
        rows = {key: {b: statistics.median(times[(key, b)]) for b in BATCHES} for key in dets}
    units = " ".join(cpu_bf16_units()) or "no bf16 matrix units"
    out = []
    for (name, backend), t in rows.items():
        ratio = ""
        if name == "LRGN" and ("GR-ConvNet", backend) in rows:
            g = rows[("GR-ConvNet", backend)]
            ratio = ", ".join(f"{g[b] / t[b]:.2f}" for b in BATCHES)
        out.append((name, backend, f"{1 / t[1]:.1f}", f"{1e3 * t[1]:.1f}", f"{16 / t[16]:.1f}",
                    f"{1e3 * t[16]:.0f}", ratio))
    out.append(("LRGN (paper)", "RTX 3080 GPU", f"{PAPER_GPU_IMAGES_PER_S:.0f}",
                f"{1e3 / PAPER_GPU_IMAGES_PER_S:.1f}", "", "", ""))
    text = "\n".join([
        provenance(["python", "benchmarks/bench_infer.py", *sys.argv[1:]]),
        f"{machine()} ({units}), {args.threads} threads each; {CROP} x {CROP} crops at the "
        f"{size} px network input; median of {args.repeats} calls; latency: one detect call.",
        "",
        table(("network", "backend", "batch 1 images/s", "batch 1 latency (ms)",
               "batch 16 images/s", "batch 16 latency (ms)", "LRGN / GR-ConvNet (b1, b16)"),
              out)])
    publish(text, args.results, "infer")

if __name__ == "__main__":
    main()
