"""GR-ConvNet, the perception study's control network: its size, outputs, training through
`transplanter train` and loading by the detector from the checkpoint's `arch`."""

from __future__ import annotations

import math

import pytest
import torch
from test_perception import write_dataset

from transplanter.perception.detector import GraspDetector, build_model, load_checkpoint
from transplanter.perception.grconvnet import GRConvNet, GRConvNetConfig
from transplanter.perception.lrgn import count_parameters
from transplanter.perception.train import TrainConfig, train, weights_dict


def test_size_outputs_and_prior():
    model = GRConvNet()
    assert 1.8e6 < count_parameters(model) < 2.0e6  # Kumra et al.: 1.9 M
    with torch.no_grad():
        out = model(torch.zeros(2, 3, 64, 64))
    assert out["region"].shape == (2, 1, 64, 64)
    assert out["angle"].shape == (2, 120, 64, 64)
    assert out["width"].shape == (2, 1, 64, 64)
    bias = model.angle_head.bias.detach()
    assert torch.allclose(torch.sigmoid(bias), torch.full_like(bias, 0.01))
    with pytest.raises(ValueError, match="multiples of 4"):
        model(torch.zeros(1, 3, 62, 62))
    with pytest.raises(ValueError, match="unknown GRConvNetConfig fields"):
        GRConvNetConfig.from_dict({"channels": 32, "drm": True})


def test_trained_by_train_and_loaded_by_the_detector(tmp_path):
    data = write_dataset(tmp_path / "ds")
    cfg = TrainConfig(variant="grconvnet", epochs=2, batch_size=4, input_size=48, val_every=1,
                      lr=1e-3)
    last = train(data, tmp_path / "run", cfg, progress=False)
    assert math.isfinite(last["train_loss"]) and "val" in last
    ckpt = load_checkpoint(tmp_path / "run" / "weights.pt")
    assert ckpt["arch"] == "grconvnet"
    assert isinstance(build_model(ckpt), GRConvNet)
    detector = GraspDetector(tmp_path / "run" / "weights.pt")
    dets = detector.detect(torch.zeros(2, 64, 64, 3, dtype=torch.uint8).numpy())
    assert len(dets) == 2
    # An LRGN warm start cannot go into GR-ConvNet, nor an unknown architecture load.
    with pytest.raises(ValueError, match="not the one this run trains"):
        train(data, tmp_path / "warm", TrainConfig(epochs=1, batch_size=4, input_size=48,
                                                   init=str(tmp_path / "run" / "weights.pt")),
              progress=False)
    bad = {**weights_dict(GRConvNet(), cfg), "arch": "resnet"}
    with pytest.raises(ValueError, match="unknown network architecture 'resnet'"):
        build_model(bad)
    with pytest.raises(ValueError, match="--imagenet"):
        TrainConfig(variant="grconvnet", imagenet="mobilenet.pth")
