"""Inference: `GraspDetector` turns cell crops into ranked grasp candidates and an empty score.

As in the paper (Section 2.5): the region map is smoothed lightly (Gaussian, sigma 2 network
input px: SIGMA_INPUT_PX)
and its peaks are the grasp centres; at each centre the angle is the best of the K/2 two-finger
angle classes (the probabilities of bins k and k + K/2 are added, since both encode one grasp,
and summed over a small window around the peak) and the width is the width map times omega
where that class is most confident. The top few peaks (non-maximum suppression over a
window) are returned best first for the verifier to choose from. A cell is called empty when its
highest smoothed region probability is below the checkpoint's `empty_threshold`.

Width calibration (a decoding step, like the empty threshold): the network reads an opening in
crop pixels, but a crop is 1.5 cell pitches wide, so a pixel is twice as many millimetres on a
32-cell tray as on a 128-cell one and the head, which cannot see the scale, opens too wide on
the large cells (models/lrgn/MODEL_CARD.md). Weights may carry a `WidthCalibration`, the median
label / predicted opening on their validation crops for each crop side (mm); `detect` multiplies
each opening by it at the crop's side (`crop_side_mm` of its CropFrame), interpolated between
the calibrated sides and constant beyond them. Crops passed without their sides keep the raw
openings.

Coarse to fine (weights trained with `train --zoom F`, checkpoint "zoom": F): the whole crop
gives the empty call and a first grasp; a second pass then sees the square of F of the crop's
side centred at that grasp (encoding.zoom_affine), F times finer, and its candidates come first,
followed by the first pass's others that lie outside the suppression window of every one of
them. Why: at 128 px a 128-cell crop's 1/8 feature map is 3.3 mm a cell, and most misses are
the grasp point placed 1-6 mm off (models/lrgn/MODEL_CARD.md); the fine pass reads the same
seedling at twice the resolution for one more forward pass of a crop.

With `flips=True` (test-time augmentation, a decoding choice) the maps are the mean of the
network's maps of the crop and of its horizontal, vertical and double flips, each flipped back;
the angle classes move with the flip (phi -> pi - phi, -phi, phi + pi: `flip_classes`). Four
forward passes per crop instead of one. The averaged maps peak lower and more evenly than one
pass's, so the decoding constants of one pass do not fit them: weights calibrated with flips
(`transplanter calibrate --flips`) carry a second set, "flips_decoding", which a detector with
flips uses (`GraspDetector.decoding` says which set it decodes with).

Checkpoints (written by train.py) are dicts loaded with torch.load(weights_only=True):
{"format": CHECKPOINT_FORMAT, "arch": "lrgn" (absent in older files) or "grconvnet",
 "config": the network config's to_dict(), "input_size": int, "window": the centred fraction of
 each crop's side that is resized to the input (absent: 1, the whole crop; encoding.window_px:
 the detector cuts every crop to it and returns candidates in the whole crop's pixels),
 "empty_threshold": float,
 "width_calibration": WidthCalibration.to_dict() (absent: none), "sigma_input_px": float (the
 smoothing the empty threshold was calibrated with; absent: LEGACY_SIGMA_CROP_PX crop px),
 "zoom": the fine pass's window fraction (absent or 0: one pass),
 "flips_decoding": {"empty_threshold", "width_calibration", "sigma_input_px", "val",
 "calibrated_on"} (the same constants calibrated on the flip-averaged maps; absent: a detector
 with flips decodes with the single-pass ones), "model": state_dict,
 ...training state...}.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from transplanter.perception import encoding
from transplanter.perception.grconvnet import ARCHITECTURE as ARCHITECTURE_GRCONVNET
from transplanter.perception.grconvnet import GRConvNet, GRConvNetConfig
from transplanter.perception.lrgn import LRGN, LRGNConfig, normalise
from transplanter.perception.precision import resolve_precision
from transplanter.perception.shards import join_shards

CHECKPOINT_FORMAT = "transplanter-lrgn-1"

LEGACY_SIGMA_CROP_PX = 2.0
"""The smoothing (Gaussian sigma, crop px) of checkpoints without "sigma_input_px", which
their empty threshold was calibrated with (`transplanter calibrate` moves them to
SIGMA_INPUT_PX)."""

SIGMA_INPUT_PX = 2.0
"""Smoothing (Gaussian sigma, network input px) of the region map before its peaks are taken:
the paper's 2 px, at the network's resolution. On the validation crops of the six top-view
training folders the weights shipped on 2026-12-17 scored 66.7 / 79.6 % (reference / region)
with it against 65.5 / 78.6 % with 0.73 input px (2 px of the 350 px crops, what the detector
used before): the peak then sits in the middle of the region blob rather than at its sharpest
pixel (models/lrgn/MODEL_CARD.md)."""


def flip_classes(k: int, dims: tuple[int, ...]) -> torch.Tensor:
    """Index (k,): the angle class of a flipped crop that holds class i of the crop itself
    (class i at angle 2 pi i / k; image angles, planning/frames.py): flipping u (dim -1) maps
    phi -> pi - phi, flipping v (dim -2) phi -> -phi, both phi -> phi + pi."""
    i = torch.arange(k)
    if -1 in dims:
        i = (k // 2 - i) % k
    if -2 in dims:
        i = (-i) % k
    return i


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
        """The calibration of a checkpoint's "width_calibration" entry (None: none)."""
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


def checkpoint_view(ckpt: dict) -> str:
    """The view (planning.ortho.VIEWS) of the crops a checkpoint's network was trained on:
    "camera" for checkpoints written before views."""
    return str(ckpt.get("view", "camera"))


def checkpoint_window(ckpt: dict, path: str | Path = "checkpoint") -> float:
    """The centred fraction of each crop's side a checkpoint's network was trained to see
    (TrainConfig.window): 1.0, the whole crop, for checkpoints written before windows; one
    outside (0, 1] is a one-line ValueError."""
    window = ckpt.get("window", 1.0)
    try:
        return encoding.check_window(window)
    except ValueError as e:
        raise ValueError(f"{path}: bad window {window!r} in checkpoint: must be a fraction of "
                         "the crop's side in (0, 1]") from e


def checkpoint_zoom(ckpt: dict, path: str | Path = "checkpoint") -> float:
    """The fine pass's window fraction of a checkpoint (TrainConfig.zoom): 0, one pass, for
    checkpoints without one; a bad value is a one-line ValueError."""
    try:
        return encoding.check_zoom(ckpt.get("zoom", 0.0), 0.5, 0.0)[0]
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: bad zoom {ckpt.get('zoom')!r} in checkpoint: must be 0 or "
                         "a fraction of the crop's side in (0, 1)") from e


def weights_view(path: str | Path) -> str:
    """checkpoint_view of a weights file (or shard folder)."""
    return checkpoint_view(load_checkpoint(path))


def load_checkpoint(path: str | Path) -> dict:
    """A checkpoint dict (see the module docstring) from a file, or from a folder of its
    shards (shards.py); a missing, corrupt or foreign file raises a one-line ValueError."""
    path = Path(path)
    if path.is_dir():
        ckpt = join_shards(path)
        if ckpt.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: its shards do not hold an LRGN checkpoint")
        return ckpt
    if not path.is_file():
        raise ValueError(f"weights file {path} not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types (pickle, zip, runtime) for a bad file
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{path} is not a readable PyTorch checkpoint ({first[:120]})") from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not an LRGN checkpoint (expected format "
                         f"{CHECKPOINT_FORMAT!r}, written by `transplanter train`)")
    return ckpt


def network(arch: str, config: dict) -> nn.Module:
    """An untrained network of a checkpoint's `arch` ("lrgn", the shipped network, or
    "grconvnet", the perception study's control) with its config dict."""
    if arch == "lrgn":
        return LRGN(LRGNConfig.from_dict(config))
    if arch == ARCHITECTURE_GRCONVNET:
        return GRConvNet(GRConvNetConfig.from_dict(config))
    raise ValueError(f"unknown network architecture {arch!r}; known: lrgn, "
                     f"{ARCHITECTURE_GRCONVNET}")


def build_model(ckpt: dict, path: str | Path = "checkpoint") -> nn.Module:
    """The network of a checkpoint, its weights loaded; a mismatch raises a one-line ValueError."""
    try:
        model = network(ckpt.get("arch", "lrgn"), ckpt["config"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: bad network config in checkpoint: {e}") from e
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except (KeyError, RuntimeError) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else "no model weights"
        raise ValueError(f"{path}: weights do not match the {ckpt.get('arch', 'lrgn')} "
                         f"architecture ({msg[:160]})") from e
    return model


def gaussian_kernel(sigma: float) -> torch.Tensor:
    r = max(1, int(math.ceil(3 * sigma)))
    x = torch.arange(-r, r + 1, dtype=torch.float32)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def smooth(maps: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (B, 1, H, W) maps (replicated edges)."""
    k = gaussian_kernel(sigma).to(maps.dtype)
    r = (k.numel() - 1) // 2
    x = F.pad(maps, (r, r, r, r), mode="replicate")
    x = F.conv2d(x, k.view(1, 1, 1, -1))
    return F.conv2d(x, k.view(1, 1, -1, 1))


class GraspDetector:
    """LRGN inference on square RGB crops.

    weights_path: a checkpoint of `transplanter train`; device: torch device string;
    precision: "auto" (bf16 where the device runs it fast, else fp32: precision.py), "fp32" or
    "bf16" (bfloat16 autocast);
    candidates: how many peaks to return; nms_px: half-size of the suppression window (crop px);
    sigma_input_px: smoothing of the region map (network input px; None: the checkpoint's, which
    its empty threshold was calibrated with; a checkpoint without one keeps
    LEGACY_SIGMA_CROP_PX crop px); empty_threshold: overrides the checkpoint's;
    flips: average the maps over the crop's flips (the module docstring), decoded with the
    checkpoint's "flips_decoding" constants where it has them; input_size: resize
    crops to this many px instead of the size the weights were trained at (the network is fully
    convolutional; for experiments); width_calibration: False ignores the weights' width
    calibration (raw openings, e.g. to calibrate or to compare); zoom: False decodes weights
    trained with a fine pass (checkpoint "zoom") in one pass.
    """

    def __init__(self, weights_path: str | Path, device: str = "cpu", precision: str = "auto",
                 candidates: int = 5, nms_px: float = 10.0, sigma_input_px: float | None = None,
                 empty_threshold: float | None = None, batch_size: int = 16,
                 angles_per_peak: int = 1, flips: bool = False, input_size: int | None = None,
                 width_calibration: bool = True, zoom: bool = True):
        if candidates < 1 or angles_per_peak < 1:
            raise ValueError(f"candidates and angles_per_peak must be >= 1, got {candidates} "
                             f"and {angles_per_peak}")
        if input_size is not None and input_size < 32:
            raise ValueError(f"input_size must be >= 32 px, got {input_size}")
        ckpt = load_checkpoint(weights_path)
        size = int(ckpt.get("input_size", 350)) if input_size is None else input_size
        decoding = "flips" if flips and ckpt.get("flips_decoding") else "single"
        consts = ckpt["flips_decoding"] if decoding == "flips" else ckpt
        self._setup(build_model(ckpt, weights_path), size, device,
                    precision, candidates, nms_px,
                    consts.get("sigma_input_px") if sigma_input_px is None else sigma_input_px,
                    float(consts.get("empty_threshold", 0.5) if empty_threshold is None
                          else empty_threshold), batch_size)
        self.angles_per_peak = angles_per_peak
        self.flips = flips
        self.decoding = decoding
        self.view = checkpoint_view(ckpt)
        self.window = checkpoint_window(ckpt, weights_path)
        self.zoom = checkpoint_zoom(ckpt, weights_path) if zoom else 0.0
        try:
            calibration = WidthCalibration.from_dict(consts.get("width_calibration"))
        except ValueError as e:
            raise ValueError(f"{weights_path}: {e}") from e
        self.width_calibration = calibration if width_calibration else None

    @classmethod
    def from_model(cls, model: LRGN, input_size: int, device: str = "cpu",
                   precision: str = "auto", candidates: int = 5, nms_px: float = 10.0,
                   sigma_input_px: float = SIGMA_INPUT_PX, empty_threshold: float = 0.5,
                   batch_size: int = 16, window: float = 1.0,
                   zoom: float = 0.0) -> GraspDetector:
        """A detector around a model in memory (used for validation during training); the
        model is put in eval mode."""
        det = cls.__new__(cls)
        det._setup(model, input_size, device, precision, candidates, nms_px, sigma_input_px,
                   empty_threshold, batch_size)
        det.window = encoding.check_window(window)
        det.zoom = encoding.check_zoom(zoom, 0.5, 0.0)[0]
        return det

    def _setup(self, model, input_size, device, precision, candidates, nms_px, sigma_input_px,
               empty_threshold, batch_size):
        self.model = model.eval().to(device).to(memory_format=torch.channels_last)
        self.input_size = input_size
        self.empty_threshold = empty_threshold
        self.device = torch.device(device)
        self.precision = resolve_precision(precision, device)
        self.candidates = candidates
        self.nms_px = nms_px
        if sigma_input_px is not None and not float(sigma_input_px) > 0:
            raise ValueError(f"sigma_input_px must be > 0, got {sigma_input_px}")
        self.sigma_input_px = None if sigma_input_px is None else float(sigma_input_px)
        self.batch_size = batch_size
        self.angles_per_peak = 1
        self.flips = False
        self.decoding = "single"
        """Which of the checkpoint's decoding constants (empty threshold, width calibration,
        smoothing) it decodes with: "single" (one pass's) or "flips" (calibrated on
        flip-averaged maps: flips on, and the checkpoint has them)."""
        self.view = "camera"  # the crops it was trained on (planning.ortho.VIEWS)
        self.window = 1.0
        """The centred fraction of each crop's side the network sees (its checkpoint's
        "window", encoding.window_px): the maps cover that window, candidates come back in the
        whole crop's pixels."""
        self.zoom = 0.0
        """The fine pass's fraction of the crop's side (module docstring); 0: one pass."""
        self.width_calibration: WidthCalibration | None = None
        self.config = self.model.config
        self.channels = getattr(self.config, "in_channels", 3)
        """Channels of the crops it takes: 3 (RGB), or 4 for weights trained with heights
        (RGB and the top view's height levels, data.load_crop)."""
        self.heights = self.channels == 4
        """Whether its crops carry the top view's heights (train --heights)."""

    @torch.no_grad()
    def predict_maps(self, crops: np.ndarray, centres=None) -> dict[str, torch.Tensor]:
        """Sigmoid maps at the network input size for uint8 crops (B, H, W, 3): region
        (B, 1, S, S), angle (B, K, S, S), width (B, 1, S, S) (width / omega), each over the
        crop's centred window (self.window), or with centres (B, 2) crop px over the fine
        pass's window centred at each (self.zoom: `fine_affines`)."""
        crops = self._check(crops)
        if centres is None:
            resized = np.stack([encoding.window_image(c, self.input_size, self.window)
                                for c in crops])
        else:
            resized = np.stack([encoding.zoom_image(c, self.input_size, self.zoom, centre)
                                for c, centre in zip(crops, centres, strict=True)])
        x = normalise(torch.from_numpy(resized)).to(self.device)
        if not self.flips:
            return self._maps(x)
        k = self.config.angle_classes
        total: dict[str, torch.Tensor] = {}
        for dims in ((), (-1,), (-2,), (-2, -1)):
            maps = self._maps(x.flip(dims) if dims else x)
            for name, m in maps.items():
                m = m.flip(dims) if dims else m
                if name == "angle":
                    m = m[:, flip_classes(k, dims)]
                total[name] = total[name] + m if name in total else m
        return {name: m / 4.0 for name, m in total.items()}

    def _maps(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Sigmoid maps of a normalised input batch x (B, 3, S, S), in batches."""
        outs = []
        for i in range(0, x.shape[0], self.batch_size):
            with torch.autocast(self.device.type, dtype=torch.bfloat16,
                                enabled=self.precision == "bf16"):
                o = self.model(x[i:i + self.batch_size])
            outs.append({k: torch.sigmoid(v.float()) for k, v in o.items()})
        return {k: torch.cat([o[k] for o in outs]) for k in outs[0]}

    def detect(self, crops: np.ndarray, sides_mm=None) -> list[Detection]:
        """Ranked candidates (crop pixels) and the empty decision for each crop of a uint8
        batch (B, H, W, 3), H == W (e.g. the 350 x 350 cell crops); sides_mm: each crop's side
        (`crop_side_mm` of its frame), for the width calibration (None: raw openings)."""
        crops = self._check(crops)
        maps = self.predict_maps(crops)
        coarse = self.decode(maps, crops.shape[1], sides_mm)
        return self._fine(crops, coarse, sides_mm) if self.zoom > 0.0 else coarse

    def fine_affines(self, crop_size: int, centres) -> np.ndarray:
        """(B, 2, 3) the fine pass's maps from crop px to input px, its windows centred at
        centres (B, 2) crop px (encoding.zoom_affine)."""
        return np.stack([encoding.zoom_affine(crop_size, self.input_size, self.zoom, c)
                         for c in np.asarray(centres, float).reshape(-1, 2)])

    def _fine(self, crops: np.ndarray, coarse: list[Detection], sides_mm) -> list[Detection]:
        """The fine pass (module docstring) over the crops the coarse pass found a seedling in:
        its candidates first, then the coarse ones outside their suppression windows."""
        idx = [i for i, d in enumerate(coarse) if not d.empty and d.best is not None]
        if not idx:
            return coarse
        centres = np.array([[coarse[i].best.u, coarse[i].best.v] for i in idx])
        maps = self.predict_maps(crops[idx], centres)
        sides = None if sides_mm is None else np.asarray(sides_mm, float).reshape(-1)[idx]
        fine = self.decode(maps, crops.shape[1], sides, self.fine_affines(crops.shape[1],
                                                                          centres))
        out = list(coarse)
        for i, d in zip(idx, fine, strict=True):
            far = [c for c in coarse[i].candidates
                   if all(max(abs(c.u - f.u), abs(c.v - f.v)) > self.nms_px
                          for f in d.candidates)]
            keep = self.candidates * self.angles_per_peak
            out[i] = Detection((d.candidates + tuple(far))[:keep], coarse[i].empty_score,
                               coarse[i].empty)
        return out

    def detect_cells(self, crops) -> list[Detection]:
        """detect of cell crops that carry their frames (sim.crops: `.image`, `.frame`, and
        `.height` for weights with heights: sim.crops.cut_view_crops(heights=True)), each at
        its own side."""
        if self.heights and any(getattr(c, "height", None) is None for c in crops):
            raise ValueError("these weights take the top view's heights: cut the crops with "
                             "sim.crops.cut_view_crops(..., heights=True)")
        images = [np.dstack([c.image, c.height]) if self.heights else c.image
                  for c in crops]
        return self.detect(np.stack(images), [crop_side_mm(c.frame) for c in crops])

    def decode(self, maps: dict[str, torch.Tensor], crop_size: int,
               sides_mm=None, affines=None) -> list[Detection]:
        """Detections from sigmoid maps at the input size (see predict_maps) of crops of
        crop_size px (the window's offset added back); sides_mm as in detect; affines
        (B, 2, 3): each crop's map from crop px to input px (None: the centred window's,
        encoding.window_affine), all of one scale."""
        n = maps["region"].shape[0]
        factors = width_factors(self.width_calibration, n, sides_mm)
        if affines is None:
            affines = np.repeat(encoding.window_affine(crop_size, self.input_size,
                                                       self.window)[None], n, axis=0)
        s = 1.0 / float(affines[0, 0, 0])  # crop px per input px
        sigma = (max(LEGACY_SIGMA_CROP_PX / s, 0.5) if self.sigma_input_px is None
                 else self.sigma_input_px)
        region = smooth(maps["region"], sigma)
        r = max(1, int(round(self.nms_px / s)))
        peaks = region == F.max_pool2d(region, 2 * r + 1, stride=1, padding=r)
        scores = torch.where(peaks, region, torch.zeros_like(region)).flatten(1)
        top = torch.topk(scores, self.candidates, dim=1)
        k = maps["angle"].shape[1]
        half = k // 2
        angle_pair = maps["angle"][:, :half] + maps["angle"][:, half:]
        size = self.input_size
        out = []
        for b in range(region.shape[0]):
            peak = float(region[b].max())
            cands = []
            for j, (score, flat) in enumerate(zip(top.values[b].tolist(), top.indices[b].tolist(),
                                                  strict=True)):
                if j > 0 and score <= 0.0:
                    break
                v, u = divmod(flat, size)
                for kb, w in self._angle_width(angle_pair[b], maps["width"][b, 0], v, u, r // 2,
                                               self.angles_per_peak):
                    cands.append(Candidate(
                        u=(u - float(affines[b, 0, 2])) * s,
                        v=(v - float(affines[b, 1, 2])) * s,
                        phi=float(encoding.bin_angle(kb, k)),
                        w=w * s * float(factors[b]),
                        score=float(score) if score > 0 else peak,
                    ))
            out.append(Detection(tuple(cands), 1.0 - peak, peak < self.empty_threshold))
        return out

    @staticmethod
    def _angle_width(angle_pair: torch.Tensor, width: torch.Tensor, v: int, u: int,
                     r: int, n: int = 1) -> list[tuple[int, float]]:
        """The n best two-finger angle classes, best first, each with its width (input px),
        for a peak at (u, v): the angle probabilities are summed over a (2r+1)^2 window (the
        angle head's region may sit a pixel or two beside the smoothed region peak), a width is
        read where, in that window, its class is most confident. More than one class hands the
        verifier the network's next-best angles at the same point when the best one collides."""
        h, w = width.shape
        v0, v1, u0, u1 = max(v - r, 0), min(v + r + 1, h), max(u - r, 0), min(u + r + 1, w)
        win = angle_pair[:, v0:v1, u0:u1]
        out = []
        for kb in torch.topk(win.sum(dim=(1, 2)), min(n, win.shape[0])).indices.tolist():
            dv, du = divmod(int(torch.argmax(win[kb])), u1 - u0)
            out.append((kb, float(width[v0 + dv, u0 + du]) * encoding.WIDTH_SCALE))
        return out

    def _check(self, crops: np.ndarray) -> np.ndarray:
        crops = np.asarray(crops)
        if crops.ndim == 3:
            crops = crops[None]
        what = "RGB + height levels" if self.heights else "RGB"
        if (crops.ndim != 4 or crops.shape[-1] != self.channels
                or crops.shape[1] != crops.shape[2]):
            raise ValueError(f"crops must be uint8 (B, H, H, {self.channels}) {what}, got shape "
                             f"{crops.shape}")
        if crops.dtype != np.uint8:
            raise ValueError(f"crops must be uint8, got {crops.dtype}")
        return crops
