"""The detector hands the verifier the network's next-best angles at each region peak."""

import numpy as np

from transplanter.perception import encoding
from transplanter.perception.detector import GraspDetector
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
