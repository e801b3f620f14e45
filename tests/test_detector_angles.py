"""The detector hands the verifier the network's next-best angles at each region peak; its
inference network computes what the network computes, and the angle maps at the heads'
resolution decode as the network's upsampled ones."""

import numpy as np
import pytest
import torch

from transplanter.perception import encoding
from transplanter.perception.detector import GraspDetector, PackedConv2d, inference_network
from transplanter.perception.grconvnet import GRConvNet
from transplanter.perception.lrgn import LRGN, LRGNConfig


def _logits(size=32, k=120):
    """Logit maps of these probabilities (0: minus infinity)."""
    region = np.zeros((1, 1, size, size), np.float32)
    region[0, 0, 10, 12] = 1.0
    angle = np.zeros((1, k, size, size), np.float32)
    angle[0, 7, 10, 12] = 0.9  # best class
    angle[0, 7 + k // 2, 10, 12] = 0.05  # the same two-finger grasp
    angle[0, 40, 10, 12] = 0.5  # second best
    angle[0, 20, 10, 12] = 0.2  # third
    width = np.full((1, 1, size, size), 0.1, np.float32)
    with np.errstate(divide="ignore"):
        return {name: np.log(p) - np.log1p(-p)
                for name, p in (("region", region), ("angle", angle), ("width", width))}


def test_angles_per_peak_ranks_the_angle_classes():
    det = GraspDetector.from_model(LRGN(LRGNConfig.named("baseline")), input_size=32,
                                   precision="fp32", candidates=1, sigma_input_px=0.5)
    det.angles_per_peak = 3
    (d,) = det.decode(_logits(), crop_size=32)
    phis = [c.phi for c in d.candidates]
    expected = [encoding.bin_angle(kb, 120) for kb in (7, 40, 20)]
    assert np.allclose(phis, expected)
    assert {(c.u, c.v) for c in d.candidates} == {(12.0, 10.0)}
    assert np.allclose([c.w for c in d.candidates], 0.1 * encoding.WIDTH_SCALE)
    det.angles_per_peak = 1
    (d,) = det.decode(_logits(), crop_size=32)
    assert len(d.candidates) == 1 and np.isclose(d.candidates[0].phi, expected[0])


def _network_with_batch_statistics(model):
    """model in eval mode with random batch-norm statistics and affine parameters (a fresh
    network's are the identity, which folding would leave unchanged)."""
    gen = torch.Generator().manual_seed(1)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(0.2 * torch.randn(m.num_features, generator=gen))
            m.running_var.copy_(0.5 + torch.rand(m.num_features, generator=gen))
            m.weight.data.copy_(1.0 + 0.2 * torch.randn(m.num_features, generator=gen))
            m.bias.data.copy_(0.1 * torch.randn(m.num_features, generator=gen))
    return model.eval()


@pytest.mark.parametrize("network", ["lrgn", "grconvnet"])
def test_the_inference_network_computes_what_the_network_computes(network):
    torch.manual_seed(0)
    model = _network_with_batch_statistics(
        LRGN(LRGNConfig.named("baseline")) if network == "lrgn" else GRConvNet())
    x = torch.randn(3, 3, 64, 64).contiguous(memory_format=torch.channels_last)  # batch 3:
    # the convolutions are packed for batch 1
    for precision, tolerance in (("fp32", 1e-4), ("bf16", 0.1)):
        net = inference_network(model, precision, input_size=64)
        assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
        assert any(isinstance(m, PackedConv2d) for m in net.modules())
        with torch.no_grad(), torch.autocast("cpu", torch.bfloat16,
                                             enabled=precision == "bf16"):
            want, got = model(x, dense_angle=False), net(x, dense_angle=False)
        for key in want:
            scale = float(want[key].float().abs().max())
            assert float((want[key].float() - got[key].float()).abs().max()) < tolerance * scale
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # not folded


def test_angles_at_the_heads_resolution_decode_as_the_upsampled_ones():
    torch.manual_seed(0)
    model = _network_with_batch_statistics(LRGN(LRGNConfig.named("baseline")))
    det = GraspDetector.from_model(model, input_size=64, precision="fp32", candidates=3)
    det.angles_per_peak = 2
    x = torch.randn(3, 3, 64, 64)
    with torch.no_grad():
        dense, coarse = model(x), model(x, dense_angle=False)
    assert coarse["angle"].shape[-1] == 16 and dense["angle"].shape[-1] == 64
    a, b = (det.decode({k: v.numpy() for k, v in maps.items()}, crop_size=100)
            for maps in (dense, coarse))
    assert sum(len(d.candidates) for d in a) >= 6
    for da, db in zip(a, b, strict=True):
        assert [(c.u, c.v, c.phi) for c in da.candidates] == [
            (c.u, c.v, c.phi) for c in db.candidates]
        assert np.allclose([c.w for c in da.candidates], [c.w for c in db.candidates],
                           atol=1e-3)


def test_a_cpu_without_onednns_packed_convolutions_keeps_the_plain_network(monkeypatch):
    """Where oneDNN's packed convolution fails (a CPU or build without it), the inference
    network is the folded one, unpacked, and still computes what the network computes."""
    from transplanter.perception import detector

    def unsupported(self, x):
        raise RuntimeError("mkldnn convolution not supported on this CPU")

    monkeypatch.setattr(detector.PackedConv2d, "forward", unsupported)
    torch.manual_seed(0)
    model = _network_with_batch_statistics(LRGN(LRGNConfig.named("baseline")))
    net = inference_network(model, "fp32", input_size=64)
    assert not any(isinstance(m, PackedConv2d) for m in net.modules())
    x = torch.randn(1, 3, 64, 64).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        want, got = model(x, dense_angle=False), net(x, dense_angle=False)
    for key in want:
        assert torch.allclose(want[key], got[key], rtol=1e-4, atol=1e-4 * float(
            want[key].abs().max()))
