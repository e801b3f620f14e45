"""Inference without the network: crops -> the network's input, its maps -> ranked grasps.

One implementation, in numpy and OpenCV, for every backend that runs the forward pass
(`Detector`: detector.GraspDetector runs it in torch, onnx_model.OnnxDetector in onnxruntime;
onnx_model.open_detector picks one by the weights file), so that the torch weights and their
ONNX export decode alike; this module imports no torch.

Input: each uint8 RGB crop resized to the network input size S (encoding.resize_image) and
normalised (encoding.normalise_images), float32 (B, S, S, 3). Output: the network's logit
maps by name, float32, whose sigmoids are the probabilities the decoding reads: region
(B, 1, S, S), width (B, 1, S, S) and angle (B, K, s, s), at S or at the angle head's own
resolution s (LRGN's S / 4), which the decoding resizes as the network's own bilinear
upsampling would (F.interpolate, align_corners False), only at the pixels it reads.

Decoding, as in the paper (Section 2.5): the region map is smoothed lightly (Gaussian, sigma
SIGMA_INPUT_PX network input px) and its peaks are the grasp centres; at each centre the angle
is the best of the K/2 two-finger angle classes (the probabilities of bins k and k + K/2 are
added, since both encode one grasp, and summed over a small window around the peak) and the
width is the width map times omega where that class is most confident. The top few peaks
(non-maximum suppression over a window) are returned best first for the verifier to choose
from. A cell is called empty when its highest smoothed region probability is below the
weights' `empty_threshold`.

Width calibration (a decoding step, like the empty threshold): the network reads an opening in
crop pixels, but a crop is 1.5 cell pitches wide, so a pixel is twice as many millimetres on a
32-cell tray as on a 128-cell one, and the head, which cannot see the scale, opens too wide on
the large cells. Weights may carry a `WidthCalibration`, the median label / predicted opening
on their validation crops for each crop side (mm); `detect` multiplies each opening by it at
the crop's side (`crop_side_mm` of its CropFrame), interpolated between the calibrated sides
and constant beyond them. Crops passed without their sides keep the raw openings.

The decoding constants come from the weights' header (a checkpoint's plain-data entries,
detector.py, or an ONNX file's metadata, onnx_model.py): "input_size", "empty_threshold",
"width_calibration", "sigma_input_px", "view", "labels". A header may also hold "window" (1)
and "zoom" (0), accepted at those values only: weights that need a window or a fine pass are
refused (REMOVED_DECODING).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from transplanter.perception import encoding

SIGMA_INPUT_PX = 2.0
"""Smoothing (Gaussian sigma, network input px) of the region map before its peaks are taken:
the paper's 2 px, at the network's resolution, so that a peak sits in the middle of its region
blob rather than at its sharpest pixel."""

REMOVED_DECODING = {"window": 1.0, "zoom": 0.0}
"""Header keys of decodings this detector does not have (a centred window of the crop, a
second pass at a finer scale), each with the one value it still reads: the whole crop, one
pass."""


def crop_side_mm(frame) -> float:
    """A crop's side on its plane (mm): its CropFrame's scale at the centre times its size."""
    return 1e3 * frame.metres_per_pixel() * frame.size


@dataclass(frozen=True)
class WidthCalibration:
    """Opening factors by crop side (module docstring): `factor[i]` (label / predicted opening,
    median over `seedlings[i]` validation seedlings) at crop side `side_mm[i]` (increasing)."""

    side_mm: tuple[float, ...]
    factor: tuple[float, ...]
    seedlings: tuple[int, ...]

    def __post_init__(self):
        n = len(self.side_mm)
        if n == 0 or len(self.factor) != n or len(self.seedlings) != n:
            raise ValueError(f"a width calibration needs as many factors and counts as sides "
                             f"(at least one), got {len(self.side_mm)} / {len(self.factor)} / "
                             f"{len(self.seedlings)}")
        if not np.isfinite(self.side_mm).all() or any(
                b <= a for a, b in zip(self.side_mm, self.side_mm[1:], strict=False)):
            raise ValueError(f"width calibration sides must be finite and increase, got "
                             f"{self.side_mm}")
        if not all(0.0 < f < 10.0 for f in self.factor):
            raise ValueError(f"width calibration factors must lie in (0, 10), got {self.factor}")

    def factor_at(self, side_mm) -> np.ndarray:
        """The factor at crop side(s) side_mm: linear between the calibrated sides, the end
        factors beyond them."""
        return np.interp(side_mm, self.side_mm, self.factor)

    def to_dict(self) -> dict:
        return {"side_mm": list(map(float, self.side_mm)), "factor": list(map(float, self.factor)),
                "seedlings": list(map(int, self.seedlings))}

    @staticmethod
    def from_dict(d: dict | None) -> WidthCalibration | None:
        """The calibration of a header's "width_calibration" entry (None: none)."""
        if d is None:
            return None
        try:
            return WidthCalibration(tuple(map(float, d["side_mm"])), tuple(map(float, d["factor"])),
                                    tuple(map(int, d["seedlings"])))
        except KeyError as e:
            raise ValueError(f"bad width_calibration entry in checkpoint: missing key {e}") from e
        except (TypeError, ValueError) as e:
            raise ValueError(f"bad width_calibration entry in checkpoint: {e}") from e

    def describe(self) -> str:
        """One line: each side with its factor and count."""
        return ", ".join(f"x{f:.3f} at {s:.1f} mm ({n} seedlings)"
                         for s, f, n in zip(self.side_mm, self.factor, self.seedlings, strict=True))


def width_factors(calibration: WidthCalibration | None, n: int, sides_mm=None) -> np.ndarray:
    """(n,) the opening factor of each of n crops with sides sides_mm (module docstring): 1
    without a calibration or without the sides."""
    if sides_mm is None or calibration is None:
        return np.ones(n)
    sides = np.asarray(sides_mm, dtype=float).reshape(-1)
    if sides.shape != (n,) or not np.isfinite(sides).all():
        raise ValueError(f"sides_mm must hold one finite crop side per crop ({n} crops), "
                         f"got {sides.size} values, {int(np.isfinite(sides).sum())} finite")
    return calibration.factor_at(sides)


@dataclass(frozen=True)
class Candidate:
    """One grasp candidate in crop pixels: centre (u, v), angle phi (rad, image convention of
    planning.frames, in [0, pi)), opening w (px), and its smoothed region probability."""

    u: float
    v: float
    phi: float
    w: float
    score: float

    @property
    def grasp(self) -> tuple[float, float, float, float]:
        """(u, v, phi, w) as planning.rectangle and planning.grasp.ImageGrasp take it."""
        return (self.u, self.v, self.phi, self.w)


@dataclass(frozen=True)
class Detection:
    """Result for one crop: candidates best first, the empty-cell score (1 - the highest
    smoothed region probability) and the decision `empty`."""

    candidates: tuple[Candidate, ...]
    empty_score: float
    empty: bool

    @property
    def best(self) -> Candidate | None:
        return self.candidates[0] if self.candidates else None


def checkpoint_view(header: dict) -> str:
    """The view (planning.ortho.VIEWS) of the crops a header's network was trained on:
    "camera" for one without a "view"."""
    return str(header.get("view", "camera"))


def check_decoding(header: dict, path: str | Path = "checkpoint") -> dict:
    """header itself, when it asks for no decoding this detector lacks (REMOVED_DECODING);
    else a one-line ValueError naming it."""
    for key, value in REMOVED_DECODING.items():
        got = header.get(key, value)
        if isinstance(got, bool) or not isinstance(got, (int, float)) or float(got) != value:
            raise ValueError(f"{path}: these weights were trained with {key} {got!r}, a "
                             f"decoding this version no longer has (only {key} {value:g}): "
                             "train them again")
    return header


def gaussian_kernel(sigma: float) -> np.ndarray:
    """(2r + 1,) float32 normalised Gaussian taps, r = ceil(3 sigma) (at least 1)."""
    r = max(1, int(math.ceil(3 * sigma)))
    k = np.exp(-0.5 * (np.arange(-r, r + 1, dtype=np.float64) / sigma) ** 2)
    return (k / k.sum()).astype(np.float32)


def smooth(maps: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of float32 (B, H, W) maps, edges replicated."""
    k = gaussian_kernel(sigma)
    return np.stack([cv2.sepFilter2D(m, -1, k, k, borderType=cv2.BORDER_REPLICATE)
                     for m in np.asarray(maps, np.float32)])


def sigmoid(x: np.ndarray) -> np.ndarray:
    """The logistic function of float32 logits, float32, without overflow warnings."""
    x = np.asarray(x, np.float32)
    return np.exp(-np.logaddexp(np.float32(0.0), -x))


def local_peaks(region: np.ndarray, r: int) -> np.ndarray:
    """(H, W) bool: the pixels of a (H, W) map equal to the maximum of their (2r + 1)^2
    window (inside the map)."""
    # cv2.dilate ignores the pixels beyond the border, as a max pool padded with -inf does.
    return region == cv2.dilate(region, np.ones((2 * r + 1, 2 * r + 1), np.uint8))


def bilinear_weights(out: np.ndarray, size: int, src: int) -> tuple[int, np.ndarray]:
    """(first, W): the weights W (len(out), n) of source pixels first .. first + n - 1 that
    give the pixels `out` of a line of `src` px resized bilinearly to `size` px (F.interpolate,
    align_corners False: source position (i + 0.5) src / size - 0.5, clamped at 0)."""
    pos = np.maximum((np.asarray(out, np.float64) + 0.5) * (src / size) - 0.5, 0.0)
    i0 = np.floor(pos).astype(np.int64)
    i1 = np.minimum(i0 + 1, src - 1)
    first = int(i0.min())
    weights = np.zeros((len(pos), int(i1.max()) - first + 1))
    rows = np.arange(len(pos))
    np.add.at(weights, (rows, i0 - first), 1.0 - (pos - i0))
    np.add.at(weights, (rows, i1 - first), pos - i0)
    return first, weights


def top_indices(scores: np.ndarray, n: int) -> np.ndarray:
    """The indices of the n largest of a 1-D array, largest first, ties by lower index."""
    n = min(n, scores.size)
    part = np.argpartition(-scores, n - 1)[:n]
    return part[np.lexsort((part, -scores[part]))]


class Detector(ABC):
    """Grasp detection on square RGB crops: the decoding (module docstring) around a forward
    pass its subclass runs (`_forward`).

    header: the weights' plain-data entries (module docstring); source: where they came from,
    for messages; candidates: how many peaks to return; nms_px: half-size of the suppression
    window (crop px); sigma_input_px: smoothing of the region map (network input px; None: the
    header's, which its empty threshold was calibrated with); empty_threshold: overrides the
    header's; batch_size: crops a forward pass; angles_per_peak: angle classes returned at each
    peak, best first; width_calibration: False ignores the weights' width calibration (raw
    openings, e.g. to calibrate or to compare).
    """

    precision = "fp32"
    """The forward pass's floating-point precision ("fp32" or "bf16")."""

    def __init__(self, header: dict, source: str | Path = "checkpoint", candidates: int = 5,
                 nms_px: float = 10.0, sigma_input_px: float | None = None,
                 empty_threshold: float | None = None, batch_size: int = 16,
                 angles_per_peak: int = 1, width_calibration: bool = True):
        if candidates < 1 or angles_per_peak < 1:
            raise ValueError(f"candidates and angles_per_peak must be >= 1, got {candidates} "
                             f"and {angles_per_peak}")
        check_decoding(header, source)
        sigma = header.get("sigma_input_px", SIGMA_INPUT_PX) if sigma_input_px is None \
            else sigma_input_px
        if not float(sigma) > 0:
            raise ValueError(f"sigma_input_px must be > 0, got {sigma}")
        try:
            calibration = WidthCalibration.from_dict(header.get("width_calibration"))
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from e
        self.input_size = int(header.get("input_size", 350))
        self.empty_threshold = float(header.get("empty_threshold", 0.5)
                                     if empty_threshold is None else empty_threshold)
        self.sigma_input_px = float(sigma)
        self.candidates = candidates
        self.nms_px = nms_px
        self.batch_size = batch_size
        self.angles_per_peak = angles_per_peak
        self.view = checkpoint_view(header)  # the crops it was trained on (planning.ortho.VIEWS)
        self.trained_labels = str(header.get("labels", "physical"))  # its label set
        self.width_calibration = calibration if width_calibration else None

    @property
    @abstractmethod
    def backend(self) -> str:
        """What runs the forward pass, e.g. "onnxruntime" or "torch fp32"."""

    @abstractmethod
    def _forward(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """The logit maps (module docstring) of normalised float32 inputs (B, S, S, 3)."""

    def logit_maps(self, crops: np.ndarray) -> dict[str, np.ndarray]:
        """The network's logit maps (module docstring), float32, for uint8 crops (B, H, W, 3),
        run batch_size crops a forward pass."""
        crops = self._check(crops)
        x = encoding.normalise_images(
            np.stack([encoding.resize_image(c, self.input_size) for c in crops]))
        outs = [self._forward(x[i:i + self.batch_size])
                for i in range(0, len(x), self.batch_size)]
        return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}

    def predict_maps(self, crops: np.ndarray) -> dict[str, np.ndarray]:
        """Sigmoid maps for uint8 crops (B, H, W, 3), float32: region (B, 1, S, S), width
        (B, 1, S, S) (width / omega), angle (B, K, s, s) at its resolution s (module
        docstring)."""
        return {k: sigmoid(v) for k, v in self.logit_maps(crops).items()}

    def detect(self, crops: np.ndarray, sides_mm=None) -> list[Detection]:
        """Ranked candidates (crop pixels) and the empty decision for each crop of a uint8
        batch (B, H, W, 3), H == W (e.g. the 350 x 350 cell crops); sides_mm: each crop's side
        (`crop_side_mm` of its frame), for the width calibration (None: raw openings)."""
        crops = self._check(crops)
        return self.decode(self.logit_maps(crops), crops.shape[1], sides_mm)

    def detect_cells(self, crops) -> list[Detection]:
        """detect of cell crops that carry their frames (sim.crops: `.image`, `.frame`), each at
        its own side."""
        return self.detect(np.stack([c.image for c in crops]),
                           [crop_side_mm(c.frame) for c in crops])

    def decode(self, logits: dict[str, np.ndarray], crop_size: int,
               sides_mm=None) -> list[Detection]:
        """Detections from logit maps at the input size (see logit_maps) of crops of crop_size
        px; sides_mm as in detect. The sigmoid is taken where the decoding reads a map: the
        whole region map, the angle and width maps in the windows of the peaks."""
        region_maps = smooth(sigmoid(np.asarray(logits["region"])[:, 0]), self.sigma_input_px)
        n, size, _ = region_maps.shape
        factors = width_factors(self.width_calibration, n, sides_mm)
        A = encoding.resize_affine(crop_size, self.input_size)
        s = 1.0 / float(A[0, 0])  # crop px per input px
        r = max(1, int(round(self.nms_px / s)))
        k = logits["angle"].shape[1]
        out = []
        for b in range(n):
            region = region_maps[b]
            peak = float(region.max())
            scores = np.where(local_peaks(region, r), region, 0.0).reshape(-1)
            cands = []
            for j, flat in enumerate(top_indices(scores, self.candidates)):
                score = float(scores[flat])
                if j > 0 and score <= 0.0:
                    break
                v, u = divmod(int(flat), size)
                for kb, w in self._angle_width(logits["angle"][b], logits["width"][b, 0], v, u,
                                               r // 2, self.angles_per_peak):
                    cands.append(Candidate(
                        u=(u - float(A[0, 2])) * s,
                        v=(v - float(A[1, 2])) * s,
                        phi=float(encoding.bin_angle(kb, k)),
                        w=w * s * float(factors[b]),
                        score=score if score > 0 else peak,
                    ))
            out.append(Detection(tuple(cands), 1.0 - peak, peak < self.empty_threshold))
        return out

    @staticmethod
    def _angle_width(angle: np.ndarray, width: np.ndarray, v: int, u: int, r: int,
                     n: int = 1) -> list[tuple[int, float]]:
        """The n best two-finger angle classes, best first, each with its width (input px),
        for a peak at (u, v) of the angle and width logit maps (K, s, s) and (S, S): the angle
        logits resized to S in a (2r+1)^2 window (module docstring), the probabilities of bins
        k and k + K/2 added and summed over the window (the angle head's region may sit a pixel
        or two beside the smoothed region peak), a width read where, in that window, its class
        is most confident. More than one class hands the verifier the network's next-best
        angles at the same point when the best one collides."""
        h, w = width.shape
        half = angle.shape[0] // 2
        v0, v1, u0, u1 = max(v - r, 0), min(v + r + 1, h), max(u - r, 0), min(u + r + 1, w)
        if angle.shape[1:] == (h, w):
            logits = angle[:, v0:v1, u0:u1]
        else:
            first_v, rows = bilinear_weights(np.arange(v0, v1), h, angle.shape[1])
            first_u, cols = bilinear_weights(np.arange(u0, u1), w, angle.shape[2])
            logits = rows @ angle[:, first_v:first_v + rows.shape[1],
                                  first_u:first_u + cols.shape[1]] @ cols.T
        win = sigmoid(logits[:half]) + sigmoid(logits[half:])
        out = []
        for kb in top_indices(win.sum(axis=(1, 2)), n):
            dv, du = divmod(int(np.argmax(win[kb])), u1 - u0)
            out.append((int(kb), float(sigmoid(width[v0 + dv, u0 + du])) * encoding.WIDTH_SCALE))
        return out

    @staticmethod
    def _check(crops: np.ndarray) -> np.ndarray:
        crops = np.asarray(crops)
        if crops.ndim == 3:
            crops = crops[None]
        if crops.ndim != 4 or crops.shape[-1] != 3 or crops.shape[1] != crops.shape[2]:
            raise ValueError(f"crops must be uint8 (B, H, H, 3) RGB, got shape {crops.shape}")
        if crops.dtype != np.uint8:
            raise ValueError(f"crops must be uint8, got {crops.dtype}")
        return crops

