"""Dense grasp labels <-> network targets (AFFGA-Net style), and label-aware augmentation.

Dense labels (one crop, H x W pixels, image-angle convention of planning/frames.py: phi is
counter-clockwise on screen from +u, a two-finger grasp at phi equals one at phi + pi):
    region (H, W) bool    pixels where a grasp centre is good
    angle  (H, W) float   grasp angle phi (rad) there, NaN outside the region
    width  (H, W) float   finger opening (crop pixels) there, NaN outside the region

Targets (float32, what the loss compares the sigmoids of the logits with):
    region (1, H, W)  1 inside the region
    angle  (K, H, W)  inside the region, 1 at the bin of phi AND the bin of phi + pi
                      (K = 120 bins of 3 degrees over 360 degrees; bin k holds angles nearest
                      k * 360 / K degrees)
    width  (1, H, W)  width / omega inside the region (omega = 200 px)

Augmentations are one affine map A (2x3, pixel coordinates u right, v down) applied to the image
and to the label maps (nearest neighbour); the angle VALUES are transformed with it too: the grasp
direction d = (cos phi, -sin phi) becomes A d, so a horizontal flip maps phi -> pi - phi, a
vertical flip phi -> -phi, a counter-clockwise rotation by theta phi -> phi + theta, and the
width scales by |A d|.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

ANGLE_CLASSES = 120
WIDTH_SCALE = 200.0  # omega: width targets are width_px / omega

# ImageNet statistics: the backbone may start from torchvision's ImageNet weights.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def angle_bin(phi: np.ndarray | float, classes: int = ANGLE_CLASSES) -> np.ndarray:
    """Bin index (int) nearest to the angle phi (rad), bins of 2 pi / classes from 0."""
    step = 2.0 * math.pi / classes
    return np.mod(np.rint(np.mod(phi, 2.0 * math.pi) / step).astype(np.int64), classes)


def bin_angle(k: np.ndarray | int, classes: int = ANGLE_CLASSES) -> np.ndarray:
    """Grasp angle (rad, in [0, pi)) of bin k (a two-finger grasp: modulo pi)."""
    return np.mod(np.asarray(k, dtype=np.float64) * (2.0 * math.pi / classes), math.pi)


@dataclass(frozen=True)
class Targets:
    """Network targets of one crop (see the module docstring), float32 arrays."""

    region: np.ndarray  # (1, H, W)
    angle: np.ndarray  # (K, H, W)
    width: np.ndarray  # (1, H, W)


def encode(region: np.ndarray, angle: np.ndarray, width: np.ndarray,
           classes: int = ANGLE_CLASSES, omega: float = WIDTH_SCALE) -> Targets:
    """Dense labels (H, W) -> Targets. Pixels of the region need a finite angle and width."""
    region = np.asarray(region, dtype=bool)
    h, w = region.shape
    if angle.shape != (h, w) or width.shape != (h, w):
        raise ValueError(
            f"label maps must share the region's shape {(h, w)}, got angle {angle.shape} and "
            f"width {width.shape}"
        )
    if classes % 2:
        raise ValueError(f"angle classes must be even, got {classes}")
    vv, uu = np.nonzero(region)
    phi = angle[vv, uu]
    wid = width[vv, uu]
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(wid))):
        raise ValueError("region pixels must have finite angle and width labels")
    t_region = region.astype(np.float32)[None]
    t_angle = np.zeros((classes, h, w), np.float32)
    k = angle_bin(phi, classes)
    t_angle[k, vv, uu] = 1.0
    t_angle[(k + classes // 2) % classes, vv, uu] = 1.0
    t_width = np.zeros((1, h, w), np.float32)
    t_width[0, vv, uu] = wid / omega
    return Targets(t_region, t_angle, t_width)


def decode(targets: Targets, omega: float = WIDTH_SCALE, threshold: float = 0.5):
    """Targets (or sigmoid outputs of the same shapes) -> (region bool (H, W), angle (H, W)
    rad in [0, pi) NaN outside, width (H, W) px NaN outside)."""
    region = targets.region[0] > threshold
    k = np.argmax(targets.angle, axis=0)
    classes = targets.angle.shape[0]
    angle = np.where(region, bin_angle(k, classes), np.nan).astype(np.float32)
    width = np.where(region, targets.width[0] * omega, np.nan).astype(np.float32)
    return region, angle, width


# --- augmentation ---------------------------------------------------------------------------


@dataclass(frozen=True)
class AugmentConfig:
    """Random augmentation of training crops (applied after resizing to the network input)."""

    hflip: float = 0.5  # probability of a horizontal flip (u -> W - 1 - u)
    vflip: float = 0.5  # probability of a vertical flip
    rot90: bool = True  # rotate by a random multiple of 90 degrees (exact, no borders)
    rotation_deg: float = 10.0  # plus a uniform rotation in [-r, r] degrees about the centre
    scale: tuple[float, float] = (0.9, 1.1)  # uniform zoom range (about the centre)
    shift: float = 0.06  # translation (a shifted crop window), fraction of the side, each axis
    brightness: float = 0.2  # multiply RGB by 1 +- this
    contrast: float = 0.2  # blend with the mean grey by 1 +- this
    saturation: float = 0.2  # blend with the grey image by 1 +- this


def affine_compose(*mats: np.ndarray) -> np.ndarray:
    """Compose 2x3 affine maps, the first applied first."""
    out = np.eye(3)
    for m in mats:
        out = np.vstack([m, [0.0, 0.0, 1.0]]) @ out
    return out[:2]


def random_affine(rng: np.random.Generator, size: int, cfg: AugmentConfig) -> np.ndarray:
    """A random 2x3 pixel map (u, v) -> (u', v') for a size x size crop."""
    c = (size - 1) / 2.0
    mats = []
    if rng.random() < cfg.hflip:
        mats.append(np.array([[-1.0, 0.0, 2 * c], [0.0, 1.0, 0.0]]))
    if rng.random() < cfg.vflip:
        mats.append(np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 2 * c]]))
    theta = math.radians(rng.uniform(-cfg.rotation_deg, cfg.rotation_deg))
    if cfg.rot90:
        theta += rng.integers(4) * math.pi / 2
    s = rng.uniform(*cfg.scale)
    # getRotationMatrix2D: positive angles turn the image counter-clockwise on screen.
    mats.append(cv2.getRotationMatrix2D((c, c), math.degrees(theta), s))
    t = rng.uniform(-cfg.shift, cfg.shift, size=2) * size
    mats.append(np.array([[1.0, 0.0, t[0]], [0.0, 1.0, t[1]]]))
    return affine_compose(*mats)


def transform_angles(phi: np.ndarray, width: np.ndarray, A: np.ndarray):
    """Grasp angles (rad) and widths (px) under the linear part of the 2x3 map A."""
    d = np.stack([np.cos(phi), -np.sin(phi)])
    dd = np.tensordot(A[:, :2], d, axes=1)
    return np.arctan2(-dd[1], dd[0]), width * np.hypot(dd[0], dd[1])


def transform_grasp(grasp, A: np.ndarray) -> tuple[float, float, float, float]:
    """(u, v, phi, w) in pixels / rad through the 2x3 map A."""
    u, v, phi, w = grasp
    uu, vv = A @ np.array([u, v, 1.0])
    p, ww = transform_angles(np.array(phi), np.array(w), A)
    return float(uu), float(vv), float(p), float(ww)


def warp_labels(region, angle, width, A: np.ndarray, size: int):
    """Warp dense labels (H, W) with the 2x3 map A onto a size x size grid (nearest
    neighbour), transforming the angle and width values; pixels mapped from outside are empty."""
    inside = np.asarray(region, dtype=bool)
    a = np.where(inside, angle, 0.0).astype(np.float32)
    w = np.where(inside, width, 0.0).astype(np.float32)
    kw = dict(flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    # The region is warped as float32 like the values: cv2 rounds nearest-neighbour source
    # coordinates differently for uint8 images, which would pair region pixels with values
    # from outside it.
    r2 = cv2.warpAffine(inside.astype(np.float32), A, (size, size), **kw) > 0.5
    a2 = cv2.warpAffine(a, A, (size, size), **kw)
    w2 = cv2.warpAffine(w, A, (size, size), **kw)
    a2, w2 = transform_angles(a2, w2, A)
    return r2, np.where(r2, a2, np.nan).astype(np.float32), np.where(r2, w2, np.nan).astype(
        np.float32
    )


def warp_image(image: np.ndarray, A: np.ndarray, size: int) -> np.ndarray:
    """Warp an RGB uint8 image with the 2x3 map A (bilinear; edges replicated, not mirrored,
    so no unlabelled mirror image of a seedling appears)."""
    return cv2.warpAffine(image, A, (size, size), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


def jitter_colour(image: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray:
    """Brightness, contrast and saturation jitter of an RGB uint8 image (labels unchanged)."""
    x = image.astype(np.float32)
    x *= 1.0 + rng.uniform(-cfg.brightness, cfg.brightness)
    grey = x @ np.array([0.299, 0.587, 0.114], np.float32)
    c = 1.0 + rng.uniform(-cfg.contrast, cfg.contrast)
    x = (x - grey.mean()) * c + grey.mean()
    s = 1.0 + rng.uniform(-cfg.saturation, cfg.saturation)
    grey = x @ np.array([0.299, 0.587, 0.114], np.float32)
    x = (x - grey[..., None]) * s + grey[..., None]
    return np.clip(x + 0.5, 0, 255).astype(np.uint8)


def resize_affine(src: int, dst: int) -> np.ndarray:
    """The 2x3 map of cv2.resize from src x src to dst x dst pixels (pixel-centre convention)."""
    s = dst / src
    return np.array([[s, 0.0, 0.5 * s - 0.5], [0.0, s, 0.5 * s - 0.5]])


def normalise_images(images: np.ndarray) -> np.ndarray:
    """uint8 RGB (B, H, W, 3) -> float32 (B, H, W, 3) with ImageNet mean/std: what the network
    takes (lrgn.normalise computes the same on a torch tensor, channels first)."""
    x = np.asarray(images, np.float32) / np.float32(255.0)
    return (x - np.array(IMAGENET_MEAN, np.float32)) / np.array(IMAGENET_STD, np.float32)


def resize_image(image: np.ndarray, size: int) -> np.ndarray:
    """Resize an RGB crop to the network input (area averaging when shrinking)."""
    if image.shape[0] == size and image.shape[1] == size:
        return image
    interp = cv2.INTER_AREA if size < image.shape[0] else cv2.INTER_LINEAR
    return cv2.resize(image, (size, size), interpolation=interp)
