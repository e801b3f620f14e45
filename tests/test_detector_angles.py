"""The detector hands the verifier the network's next-best angles at each region peak."""

import numpy as np
import torch

from transplanter.perception import encoding
from transplanter.perception.detector import GraspDetector
from transplanter.perception.lrgn import LRGN, LRGNConfig


def _maps(size=32, k=120):
    region = torch.zeros(1, 1, size, size)
    region[0, 0, 10, 12] = 1.0
    angle = torch.zeros(1, k, size, size)
    angle[0, 7, 10, 12] = 0.9  # best class
    angle[0, 7 + k // 2, 10, 12] = 0.05  # the same two-finger grasp
    angle[0, 40, 10, 12] = 0.5  # second best
    angle[0, 20, 10, 12] = 0.2  # third
    width = torch.full((1, 1, size, size), 0.1)
    return {"region": region, "angle": angle, "width": width}


def test_angles_per_peak_ranks_the_angle_classes():
    det = GraspDetector.from_model(LRGN(LRGNConfig.named("baseline")), input_size=32,
                                   precision="fp32", candidates=1, sigma_input_px=0.5)
    det.angles_per_peak = 3
    (d,) = det.decode(_maps(), crop_size=32)
    phis = [c.phi for c in d.candidates]
    expected = [encoding.bin_angle(kb, 120) for kb in (7, 40, 20)]
    assert np.allclose(phis, expected)
    assert {(c.u, c.v) for c in d.candidates} == {(12.0, 10.0)}
    det.angles_per_peak = 1
    (d,) = det.decode(_maps(), crop_size=32)
    assert len(d.candidates) == 1 and np.isclose(d.candidates[0].phi, expected[0])


def test_flipped_maps_are_flip_equivariant():
    """With flips, the maps of a mirrored crop are the crop's maps mirrored, the angle classes
    carried to the mirrored angles (computed here from the angles: pi - phi for a horizontal
    mirror, -phi for a vertical one), and differ from a single pass."""
    torch.manual_seed(0)
    model = LRGN(LRGNConfig.named("baseline"))
    with torch.no_grad():  # a fresh network's maps are flat: make them depend on the image
        for p in model.parameters():
            p.add_(0.2 * torch.randn_like(p))
    det = GraspDetector.from_model(model, input_size=32, precision="fp32")
    rng = np.random.default_rng(0)
    crop = rng.integers(0, 255, (1, 32, 32, 3), dtype=np.uint8)
    single = det.predict_maps(crop)
    det.flips = True
    maps = det.predict_maps(crop)
    for name in ("region", "angle", "width"):
        assert maps[name].std() > 0.05 and not torch.allclose(maps[name], single[name],
                                                               atol=1e-3)
    k = maps["angle"].shape[1]
    phi = 2 * np.pi * np.arange(k) / k
    for axis, mirrored_phi in ((2, np.pi - phi), (1, -phi)):
        mirrored = det.predict_maps(np.ascontiguousarray(np.flip(crop, axis=axis)))
        dim = -1 if axis == 2 else -2
        for name in ("region", "width"):
            assert torch.allclose(mirrored[name].flip(dim), maps[name], atol=1e-5)
        # Class i of the crop is class angle_bin(mirrored phi_i) of the mirrored crop.
        j = torch.from_numpy(encoding.angle_bin(mirrored_phi, k))
        assert torch.allclose(mirrored["angle"].flip(dim)[:, j], maps["angle"], atol=1e-5)
