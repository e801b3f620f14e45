"""The rectangle metric: angle and Jaccard thresholds, the pi symmetry, exact areas."""

import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from planning.rectangle import grasp_correct, grasp_rectangle, jaccard, max_jaccard


def test_identical_rectangles_have_jaccard_one():
    g = (100.0, 120.0, 0.7, 40.0)
    assert jaccard(g, g) == pytest.approx(1.0, abs=1e-12)


def test_rectangle_has_length_w_along_phi_and_jaw_across():
    corners = grasp_rectangle(10.0, 20.0, math.radians(90.0), 40.0)
    # phi = 90 deg points up on screen, i.e. -v: the long side runs along v.
    assert np.ptp(corners[:, 1]) == pytest.approx(40.0)
    assert np.ptp(corners[:, 0]) == pytest.approx(20.0)  # default jaw w / 2
    assert Polygon(grasp_rectangle(0, 0, 0.3, 40.0, jaw=6.0)).area == pytest.approx(240.0)


def test_shifted_rectangle_jaccard_is_exact():
    # Same angle, shift d along the closing line: J = (L - d) / (L + d).
    length, d = 40.0, 7.0
    a = (50.0, 50.0, 0.0, length)
    b = (50.0 + d, 50.0, 0.0, length)
    assert jaccard(a, b) == pytest.approx((length - d) / (length + d), rel=1e-12)


def _shift_for(j: float, length: float) -> float:
    return length * (1.0 - j) / (1.0 + j)


@pytest.mark.parametrize("phi", [0.0, 1.1])
def test_jaccard_just_below_and_above_threshold(phi):
    length = 40.0
    d = np.array([math.cos(phi), -math.sin(phi)])
    truth = (60.0, 60.0, phi, length)

    def shifted(j):
        s = _shift_for(j, length) * d
        return (60.0 + s[0], 60.0 + s[1], phi, length)

    assert jaccard(truth, shifted(0.251)) == pytest.approx(0.251, abs=1e-9)
    assert grasp_correct(shifted(0.251), [truth])
    assert not grasp_correct(shifted(0.249), [truth])
    assert grasp_correct(shifted(0.301), [truth], jaccard_threshold=0.30)
    assert not grasp_correct(shifted(0.299), [truth], jaccard_threshold=0.30)


def test_angle_29_is_correct_and_31_is_not():
    truth = (60.0, 60.0, math.radians(10.0), 40.0)
    assert grasp_correct((60.0, 60.0, math.radians(39.0), 40.0), [truth])
    assert not grasp_correct((60.0, 60.0, math.radians(41.0), 40.0), [truth])
    # The rectangles still overlap well at 31 degrees: the angle alone rejects it.
    assert jaccard((60.0, 60.0, math.radians(41.0), 40.0), truth) > 0.5


def test_pi_symmetry_179_vs_1_degree():
    pred = (60.0, 60.0, math.radians(179.0), 40.0)
    truth = (60.0, 60.0, math.radians(1.0), 40.0)
    assert grasp_correct(pred, [truth])
    assert jaccard(pred, truth) > 0.9
    # phi + pi is the same rectangle.
    assert jaccard(truth, (60.0, 60.0, math.radians(181.0), 40.0)) == pytest.approx(1.0)
    assert grasp_correct((60.0, 60.0, math.radians(-150.0), 40.0), [(60, 60, math.radians(40), 40)])


def test_any_truth_suffices_and_empty_truths_fail():
    pred = (60.0, 60.0, 0.0, 40.0)
    far = (200.0, 200.0, 0.0, 40.0)
    assert not grasp_correct(pred, [])
    assert not grasp_correct(pred, [far])
    assert grasp_correct(pred, [far, pred])
    assert max_jaccard(pred, [far, pred]) == pytest.approx(1.0)
    assert max_jaccard(pred, [far]) == 0.0


def test_disjoint_and_degenerate():
    assert jaccard((0, 0, 0, 10), (100, 0, 0, 10)) == 0.0
    assert jaccard((0, 0, 0, 0), (0, 0, 0, 0)) == 0.0


def test_fixed_jaw_changes_the_index():
    # Shift across the closing line: with a narrow jaw the overlap vanishes sooner.
    a, b = (50.0, 50.0, 0.0, 40.0), (50.0, 57.0, 0.0, 40.0)
    assert jaccard(a, b) == pytest.approx(13.0 / 27.0)  # jaw 20: overlap 13 of 27
    assert jaccard(a, b, jaw=6.0) == 0.0
