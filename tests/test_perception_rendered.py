"""The detector on cells rendered by the simulator (one tray of the default 128-cell type, from
a seed that training never uses), with an untrained network and with the shipped weights."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from transplanter.cli import main as cli_main
from transplanter.perception.data import load_image, read_manifest
from transplanter.perception.detector import GraspDetector
from transplanter.perception.evaluate import evaluate_split
from transplanter.perception.lrgn import LRGN, LRGNConfig
from transplanter.perception.onnx_model import weights_view
from transplanter.perception.train import PRESETS, weights_dict

SHIPPED = Path(__file__).resolve().parent.parent / "models" / "lrgn" / "weights.pt"
TEST_SEED = 90210  # not a seed of the training data (models/lrgn/MODEL_CARD.md)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """One fresh tray, its crops in the view the shipped weights were trained on."""
    out = tmp_path_factory.mktemp("rendered") / "ds"
    view = weights_view(SHIPPED)
    assert cli_main(["dataset", "--out", str(out), "--trays", "1", "--tray-type", "128",
                     "--seed", str(TEST_SEED), "--view", view]) == 0
    return out


def test_untrained_detector_on_rendered_cells(rendered, tmp_path):
    samples = read_manifest(rendered)[:6]
    crops = np.stack([load_image(s.image) for s in samples])
    assert crops.shape == (6, 350, 350, 3)
    torch.manual_seed(0)
    model = LRGN(LRGNConfig.named("lrgn"))
    torch.save(weights_dict(model, PRESETS["cpu"]), tmp_path / "w.pt")
    det = GraspDetector(tmp_path / "w.pt", precision="bf16", candidates=4)
    assert det.input_size == PRESETS["cpu"].input_size
    for d in det.detect(crops):
        assert 1 <= len(d.candidates) <= 4
        for c in d.candidates:
            assert -1.0 <= c.u <= 350.0 and -1.0 <= c.v <= 350.0
            assert 0.0 <= c.phi < math.pi and c.w >= 0.0


def test_shipped_weights_grasp_rendered_cells_as_the_model_card_claims(rendered):
    # The card's figure comes from other held-out trays (`make data`'s 128-cell folder); one
    # fresh tray of ~122 seedlings must agree within its sampling noise (2.5 sigma of a binomial
    # is <= 0.12).
    held_out = json.loads((SHIPPED.parent / "evaluation.json").read_text())["held_out"]
    claimed = held_out["data/test-128-top-r40"]["accuracy"]["0.25"]
    r = evaluate_split(GraspDetector(SHIPPED, precision="bf16"), rendered, "all",
                       progress=False)
    assert r["accuracy"]["0.25"] >= claimed - 0.12
    assert r["counts"]["seedlings"] >= 100
