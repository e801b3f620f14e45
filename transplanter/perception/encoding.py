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
    """Brightness, contrast and saturation jitter of an RGB uint8 image (labels unchanged);
    channels after the third (the height levels of data.load_crop) are left as they are."""
    if image.shape[-1] > 3:
        return np.concatenate([jitter_colour(image[..., :3], rng, cfg), image[..., 3:]], -1)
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


def check_window(window) -> float:
    """A window (the centred fraction of a crop's side the network sees: TrainConfig.window)
    as a float; anything but a number in (0, 1] is a one-line ValueError."""
    try:
        w = float(window)
    except (TypeError, ValueError):
        w = math.nan
    if isinstance(window, bool) or not 0.0 < w <= 1.0:
        raise ValueError(f"window must be in (0, 1] (a fraction of the crop's side), got "
                         f"{window!r}")
    return w


def window_px(src: int, window: float = 1.0) -> tuple[int, int]:
    """(offset, side) in pixels of the centred square that a window fraction of a src x src
    crop's side keeps (the network's view of the crop: TrainConfig.window)."""
    side = max(1, int(round(check_window(window) * src)))
    return (src - side) // 2, side


def window_affine(src: int, dst: int, window: float = 1.0) -> np.ndarray:
    """The 2x3 map from a src x src crop's pixels to the dst x dst network input of its
    centred window (window_px), as window_image cuts and resizes it."""
    offset, side = window_px(src, window)
    return affine_compose(np.array([[1.0, 0.0, -offset], [0.0, 1.0, -offset]]),
                          resize_affine(side, dst))


def check_zoom(zoom, share=0.5, jitter_mm=0.0) -> tuple[float, float, float]:
    """(zoom, share, jitter_mm) of the fine pass (data.GraspDataset, TrainConfig.zoom) as
    floats: zoom 0 (off) or a window fraction in (0, 1), share in (0, 1], jitter >= 0 mm;
    anything else is a one-line ValueError."""
    try:
        zoom, share, jitter = float(zoom), float(share), float(jitter_mm)
    except (TypeError, ValueError):
        raise ValueError(f"zoom, its share and its jitter must be numbers, got {zoom!r}, "
                         f"{share!r}, {jitter_mm!r}") from None
    if zoom != 0.0 and not 0.0 < zoom < 1.0:
        raise ValueError(f"zoom must be 0 (off) or a fraction of the crop's side in (0, 1), "
                         f"got {zoom!r}")
    if not 0.0 < share <= 1.0:
        raise ValueError(f"zoom share must be in (0, 1] (a fraction of the items), got {share!r}")
    if not (math.isfinite(jitter) and jitter >= 0.0):
        raise ValueError(f"zoom jitter must be >= 0 mm, got {jitter_mm!r}")
    return zoom, share, jitter


def zoom_source(src: int, dst: int, window: float) -> int:
    """The side (px) a src x src crop is first resized to (resize_image) when a window of it
    centred anywhere (`zoom_affine`) becomes a dst x dst input: dst over the window."""
    return max(dst, int(round(dst * src / window_px(src, window)[1])))


def _zoom_shift(src: int, dst: int, window: float, centre) -> tuple[int, np.ndarray]:
    """(zoom_source side hi, the 2x3 shift from the crop resized to hi px to the dst x dst
    input that puts `centre` (u, v) crop px in the input's middle); a centre that is not two
    finite numbers is a one-line ValueError (cv2 would crash on it)."""
    if np.shape(centre) != (2,) or not np.isfinite(np.asarray(centre, dtype=float)).all():
        raise ValueError(f"a zoom window's centre must be two finite crop px (u, v), got "
                         f"{centre!r}")
    hi = zoom_source(src, dst, window)
    s = hi / src
    cu, cv = (np.asarray(centre, dtype=float) + 0.5) * s - 0.5
    half = 0.5 * (dst - 1)
    return hi, np.array([[1.0, 0.0, half - cu], [0.0, 1.0, half - cv]])


def zoom_affine(src: int, dst: int, window: float, centre) -> np.ndarray:
    """The 2x3 map from a src x src crop's pixels to the dst x dst input of the square of
    window_px's side centred at `centre` (u, v) crop px: the crop resized to zoom_source px,
    then shifted so that the centre lands in the input's middle (the coarse-to-fine pass of
    detector.py, and its training items in data.py)."""
    hi, shift = _zoom_shift(src, dst, window, centre)
    return affine_compose(resize_affine(src, hi), shift)


def zoom_image(image: np.ndarray, size: int, window: float, centre,
               affine: np.ndarray | None = None, src: int | None = None) -> np.ndarray:
    """The window of a square RGB crop centred at `centre` (zoom_affine) as a size x size
    input: the crop resized once (area averaging, as resize_image), then shifted, and
    `affine` (a 2x3 map of the input, e.g. an augmentation) applied after; edges replicated.
    src: the crop's side when `image` is already the resized crop (zoom_source px)."""
    hi, shift = _zoom_shift(image.shape[0] if src is None else src, size, window, centre)
    if affine is not None:
        shift = affine_compose(shift, affine)
    return warp_image(resize_image(image, hi), shift, size)


def window_image(image: np.ndarray, size: int, window: float = 1.0) -> np.ndarray:
    """The centred window (window_px) of a square RGB crop, resized to the network input."""
    offset, side = window_px(image.shape[0], window)
    return resize_image(image[offset:offset + side, offset:offset + side], size)


def resize_image(image: np.ndarray, size: int) -> np.ndarray:
    """Resize an RGB crop to the network input (area averaging when shrinking)."""
    if image.shape[0] == size and image.shape[1] == size:
        return image
    interp = cv2.INTER_AREA if size < image.shape[0] else cv2.INTER_LINEAR
    return cv2.resize(image, (size, size), interpolation=interp)
