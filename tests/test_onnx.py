"""The shipped weights exported to ONNX: the same maps and decoded grasps in onnxruntime as
in torch on a held-out 32-cell tray, detection and `evaluate` on the file in a process where
torch cannot be imported (the same grasps and scores as the weights in torch), and the
export's refusals."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest

from transplanter.cli import main as cli_main
from transplanter.perception.data import load_image, read_manifest
from transplanter.perception.detector import GraspDetector, load_checkpoint
from transplanter.perception.onnx_model import (
    METADATA_KEY,
    ONNX_OPSET,
    OnnxDetector,
    OnnxNetwork,
    open_detector,
)

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "models" / "lrgn" / "weights.pt"
TEST_SEED = 90210  # not a seed of the training data (models/lrgn/MODEL_CARD.md)
MAP_TOLERANCE = 1e-4  # sigmoid probabilities: fp32 in both, only the kernels differ


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("onnx") / "lrgn.onnx"
    assert cli_main(["export", "--onnx", str(out), "--weights", str(SHIPPED)]) == 0
    return out


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "ds"
    assert cli_main(["dataset", "--out", str(out), "--trays", "1", "--tray-type", "32",
                     "--seed", str(TEST_SEED), "--view", "top"]) == 0
    return out


def test_export_writes_a_dynamic_batch_graph_with_the_decoding_constants(exported):
    graph = onnx.load(str(exported))
    onnx.checker.check_model(graph)
    assert graph.opset_import[0].version == ONNX_OPSET
    batch = graph.graph.input[0].type.tensor_type.shape.dim[0]
    assert batch.dim_param and not batch.dim_value  # symbolic: any batch
    header = json.loads({p.key: p.value for p in graph.metadata_props}[METADATA_KEY])
    ckpt = load_checkpoint(SHIPPED)
    for key in ("view", "input_size", "empty_threshold", "width_calibration"):
        assert header[key] == ckpt[key]


def test_onnx_maps_and_grasps_match_torch_on_held_out_crops(exported, held_out):
    samples = read_manifest(held_out)
    crops = np.stack([load_image(s.image) for s in samples])
    torch_det = GraspDetector(SHIPPED, precision="fp32")
    onnx_det = open_detector(exported)
    assert isinstance(onnx_det, OnnxDetector) and onnx_det.view == torch_det.view
    a, b = torch_det.predict_maps(crops), onnx_det.predict_maps(crops)
    for key in a:
        assert a[key].shape == b[key].shape
        assert float(np.abs(a[key] - b[key]).max()) < MAP_TOLERANCE, key
    sides = [100.0] * len(crops)
    assert_same_grasps(grasps(torch_det.detect(crops, sides)),
                       grasps(onnx_det.detect(crops, sides)))


def grasps(detections) -> list:
    """Each detection as plain data: its empty call and its candidates' (u, v, phi, w)."""
    return [[d.empty, [list(c.grasp) for c in d.candidates]] for d in detections]


def assert_same_grasps(a: list, b: list) -> None:
    """The same empty calls and candidates: the same centres, angles and openings (1e-3 px)."""
    assert len(a) == len(b) and a
    for (empty_a, cands_a), (empty_b, cands_b) in zip(a, b, strict=True):
        assert empty_a == empty_b
        assert len(cands_a) == len(cands_b)
        for (ua, va, pa, wa), (ub, vb, pb, wb) in zip(cands_a, cands_b, strict=True):
            assert (ua, va) == (ub, vb)
            assert math.isclose(pa, pb) and abs(wa - wb) < 1e-3


# A process in which `import torch` fails: it detects on the held-out crops with the ONNX file
# and scores them with `transplanter evaluate`, then says whether any torch module loaded.
WITHOUT_TORCH = """
import json, sys
sys.modules["torch"] = None  # import torch raises ImportError from here on
import numpy as np
from transplanter.cli import main
from transplanter.perception.data import load_image, read_manifest
from transplanter.perception.onnx_model import open_detector
onnx, data, out = sys.argv[1:]
crops = np.stack([load_image(s.image) for s in read_manifest(data)])
detections = open_detector(onnx).detect(crops, [100.0] * len(crops))
rc = main(["evaluate", "--data", data, "--weights", onnx, "--no-truth", "--speed-repeats", "0",
           "--json"])
loaded = sorted(m for m, v in sys.modules.items() if m.split(".")[0] == "torch" and v)
json.dump({"grasps": [[d.empty, [list(c.grasp) for c in d.candidates]] for d in detections],
           "evaluate_rc": rc, "torch_modules": loaded}, open(out, "w"))
"""


def test_onnx_detect_and_evaluate_run_without_torch(exported, held_out, tmp_path, capsys):
    out = tmp_path / "child.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, "-c", WITHOUT_TORCH, str(exported), str(held_out),
                          str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    child = json.loads(out.read_text())
    assert child["evaluate_rc"] == 0 and child["torch_modules"] == []
    crops = np.stack([load_image(s.image) for s in read_manifest(held_out)])
    torch_det = GraspDetector(SHIPPED, precision="fp32")
    assert_same_grasps(grasps(torch_det.detect(crops, [100.0] * len(crops))), child["grasps"])
    scored = json.loads(run.stdout[run.stdout.index("{"):])
    assert scored["backend"] == "onnxruntime" and scored["params"] is None
    assert cli_main(["evaluate", "--data", str(held_out), "--weights", str(SHIPPED),
                     "--no-truth", "--speed-repeats", "0", "--json", "--precision",
                     "fp32"]) == 0
    reference = json.loads(capsys.readouterr().out)
    for key in ("accuracy", "accuracy_region", "counts", "empty_threshold"):
        assert scored[key] == reference[key], key


def test_onnx_runs_any_batch(exported):
    net = OnnxNetwork(exported)
    size = net.header["input_size"]
    for batch in (1, 3):
        maps = net(np.zeros((batch, 3, size, size), np.float32))
        assert maps["region"].shape == (batch, 1, size, size)
        assert maps["angle"].shape[0] == batch


def test_export_refusals(exported, tmp_path, capsys):
    assert cli_main(["export", "--onnx", str(exported)]) == 2
    assert "--force" in capsys.readouterr().err
    assert cli_main(["export", "--onnx", str(tmp_path / "x.pt")]) == 2
    assert ".onnx" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert cli_main(["export", "--onnx", str(tmp_path / "y.onnx"), "--weights", str(bad)]) == 2
    assert "not a readable PyTorch checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "y.onnx").exists()
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"junk")
    with pytest.raises(ValueError, match="not a readable ONNX file"):
        open_detector(junk)
    with pytest.raises(ValueError, match="onnxruntime"):
        open_detector(exported, precision="bf16")
