"""The rectangle metric of the paper's Section 3.2 (after the Cornell grasp benchmark).

A grasp (u, v, phi, w) in image pixels is drawn as a rectangle centred at (u, v): `w` long along
the closing direction phi (image-angle convention of planning.frames) and `jaw` long across it.
A predicted grasp is correct when, for SOME ground-truth grasp, both hold:
  * the angle difference, with the two-finger symmetry phi ~ phi + pi, is below 30 degrees
    (strictly), and
  * the Jaccard index (intersection over union) of the two rectangles is strictly above the
    threshold (0.25 by default; the paper's Table 4 also uses 0.30, 0.35 and 0.40).
Areas are computed exactly (polygon intersection with shapely), not rasterised.

The jaw size. The paper does not state it. We use jaw = w / 2 by default, the convention of
GR-ConvNet and GG-CNN (their `Grasp.as_gr` draws length w and width w / 2), so that our figures
are comparable with the literature and the metric is scale-invariant: a crop resized by any
factor scores the same, which matters when crops of different tray types (pitch 22-70 mm) are
resized to 350 px. A fixed physical jaw (the 6 mm finger blade, a few tens of crop pixels) would
make the index hinge on sub-millimetre offsets across the closing line for narrow seedling grasps
and on nothing along it for wide ones. Every function takes `jaw` (pixels) to override it, e.g.
with the blade width in pixels; the same jaw is then used for prediction and truth.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from shapely.geometry import Polygon

from planning.grasp import angle_distance

JACCARD_THRESHOLD = 0.25
"""Default Jaccard threshold of the rectangle metric (the paper's headline figure)."""

ANGLE_THRESHOLD = math.radians(30.0)
"""Largest angle difference (exclusive) between a correct prediction and its truth, radians."""

PAPER_THRESHOLDS = (0.25, 0.30, 0.35, 0.40)
"""The Jaccard thresholds of the paper's Table 4."""


def _jaw(w: float, jaw: float | None) -> float:
    return 0.5 * w if jaw is None else float(jaw)


def grasp_rectangle(
    u: float, v: float, phi: float, w: float, jaw: float | None = None
) -> np.ndarray:
    """(4, 2) pixel corners (u, v) of the grasp rectangle, in order around its boundary.

    The rectangle is `w` long along the image direction of phi and `jaw` (default w / 2) across.
    """
    d = np.array([math.cos(phi), -math.sin(phi)])  # image direction of phi (v points down)
    n = np.array([-d[1], d[0]])
    a = 0.5 * w * d
    b = 0.5 * _jaw(w, jaw) * n
    c = np.array([u, v], dtype=float)
    return np.stack([c - a - b, c + a - b, c + a + b, c - a + b])


def _polygon(g: Sequence[float], jaw: float | None) -> Polygon:
    return Polygon(grasp_rectangle(*g[:4], jaw=jaw))


def jaccard(a: Sequence[float], b: Sequence[float], jaw: float | None = None) -> float:
    """Jaccard index (intersection area / union area, exact) of the rectangles of the grasps
    a = (u, v, phi, w) and b, in [0, 1]; 0 when both rectangles are degenerate."""
    pa, pb = _polygon(a, jaw), _polygon(b, jaw)
    inter = pa.intersection(pb).area
    union = pa.area + pb.area - inter
    return float(inter / union) if union > 0.0 else 0.0


def grasp_correct(
    pred: Sequence[float],
    truths: Iterable[Sequence[float]],
    jaccard_threshold: float = JACCARD_THRESHOLD,
    angle_threshold: float = ANGLE_THRESHOLD,
    jaw: float | None = None,
) -> bool:
    """True when the predicted grasp (u, v, phi, w) matches at least one truth (u, v, phi, w):
    angle difference (mod pi) < angle_threshold and Jaccard index > jaccard_threshold."""
    for t in truths:
        if angle_distance(pred[2], t[2]) >= angle_threshold:
            continue
        if jaccard(pred, t, jaw=jaw) > jaccard_threshold:
            return True
    return False


def max_jaccard(
    pred: Sequence[float],
    truths: Iterable[Sequence[float]],
    angle_threshold: float = ANGLE_THRESHOLD,
    jaw: float | None = None,
) -> float:
    """The largest Jaccard index between pred and the truths within the angle threshold (0 when
    none is): one number that answers grasp_correct for every Jaccard threshold at once."""
    best = 0.0
    for t in truths:
        if angle_distance(pred[2], t[2]) < angle_threshold:
            best = max(best, jaccard(pred, t, jaw=jaw))
    return best
