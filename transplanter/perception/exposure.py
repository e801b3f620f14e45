"""Exposure and white balance of the tray camera's image, against the tray's own deck.

LRGN was trained under the light box's lights; dimmer, brighter or warmer lights (an ageing
lamp, a door left open) shift every colour it sees, and its accuracy falls fast outside the
brightness range its training jittered (docs/results.md, "Perception under faults"). The tray
itself carries a reference: the deck, the flat black sheet between the cell openings, whose
place in the image the camera model and the tray's geometry give (planning.registration's
deck pattern) and whose colour under the light box is known (`PerceptionConfig.deck_rgb`). The
renderer, as a camera's linear response, scales each channel by its light, so per-channel gains
that bring the deck back to its reference undo a change of light (`correct_exposure`); noise,
estimated on the same flat deck, is smoothed above a level. A deck too dark to measure, or
gains beyond MAX_GAIN, stop the tray with one line instead of guessing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planning.frames import CameraModel
from planning.registration import deck_pattern
from planning.world_model import WorldModel

MAX_GAIN = 6.0
"""The largest channel gain corrected; beyond it the light is too far from the light box's."""

MIN_DECK_PIXELS = 2000
"""The fewest deck pixels (of the sampled grid) a measurement needs."""


@dataclass(frozen=True)
class Exposure:
    """What correct_exposure measured and did: the deck's colour (3,) grey levels (the median
    per channel), the gains (3,) applied (ones: none), the noise (sigma, grey
    levels) seen on the deck, whether the image was smoothed, and `stopped`: None, or the
    one-line reason the image cannot be trusted."""

    deck: np.ndarray
    gains: np.ndarray
    noise: float
    smoothed: bool
    stopped: str | None = None


def deck_pixels(camera: CameraModel, world: WorldModel, step: int = 4
                ) -> tuple[np.ndarray, np.ndarray]:
    """(v, u) pixel indices, every `step` pixels, whose ray meets the rim plane on the tray's
    deck (planning.registration.deck_pattern), at least 1 mm inside its edges."""
    vv, uu = np.mgrid[0:camera.height:step, 0:camera.width:step]
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(float)
    xy = camera.backproject(uv, 0.0)[:, :2]
    on = deck_pattern(world)
    inside = np.ones(len(xy), dtype=bool)
    for dx, dy in ((0.0, 0.0), (0.001, 0.0), (-0.001, 0.0), (0.0, 0.001), (0.0, -0.001)):
        inside &= on(xy[:, 0] + dx, xy[:, 1] + dy)
    return vv.ravel()[inside], uu.ravel()[inside]


def correct_exposure(rgb: np.ndarray, camera: CameraModel, world: WorldModel,
                     reference: tuple[float, float, float], *, tolerance: float = 0.06,
                     denoise_above: float = 6.0, blur: float = 1.5
                     ) -> tuple[np.ndarray, Exposure]:
    """The colour image (H, W, 3) uint8 corrected to the light box's light, and what was done:
    per-channel gains reference / deck colour (applied only when one differs from 1 by more
    than `tolerance`, more than a grey level of the dark deck; the image is left as it is
    otherwise), then a Gaussian blur of `blur` px
    when the deck's noise exceeds `denoise_above` grey levels (0: never). A deck too dark to
    read (a channel under 2 grey levels), too few deck pixels in view or a gain above MAX_GAIN:
    the image as it is and a `stopped` reason."""
    import cv2

    v, u = deck_pixels(camera, world)
    px = np.asarray(rgb)[v, u].astype(np.float64)
    if len(px) < MIN_DECK_PIXELS:
        return rgb, Exposure(np.full(3, np.nan), np.ones(3), 0.0, False,
                             f"tray camera exposure: only {len(px)} pixels of the tray's deck "
                             f"in view (at least {MIN_DECK_PIXELS}): the tray is not where the "
                             f"camera looks; the tray is stopped")
    deck = np.median(px, axis=0)  # leaves over the deck and sensor noise are outliers
    # The deck is flat: differences of neighbouring deck pixels are noise (MAD, Gaussian).
    diffs = px[1:] - px[:-1]
    noise = float(1.4826 * np.median(np.abs(diffs - np.median(diffs, axis=0))) / np.sqrt(2.0))
    ref = np.asarray(reference, dtype=np.float64)
    if np.any(deck < 2.0) or np.any(ref / np.maximum(deck, 1e-9) > MAX_GAIN):
        return rgb, Exposure(deck, np.ones(3), noise, False,
                             f"tray camera exposure: the deck reads ({deck[0]:.0f}, "
                             f"{deck[1]:.0f}, {deck[2]:.0f}) grey levels against "
                             f"({ref[0]:.0f}, {ref[1]:.0f}, {ref[2]:.0f}) under the light "
                             f"box: more than {MAX_GAIN:g} times too dark in a channel; check "
                             f"the lights; the tray is stopped")
    gains = ref / deck
    out = np.asarray(rgb)
    if np.any(np.abs(gains - 1.0) > tolerance):
        out = np.clip(out.astype(np.float32) * gains.astype(np.float32), 0, 255).astype(np.uint8)
    else:
        gains = np.ones(3)
    smoothed = bool(denoise_above > 0.0 and noise > denoise_above)
    if smoothed:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=blur, sigmaY=blur)
    return np.ascontiguousarray(out), Exposure(deck, gains, noise, smoothed)
