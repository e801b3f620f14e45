"""The LRGN loss (paper Section 2.5): sigmoid + binary cross-entropy on each head, weighted
1 L_region + 10 L_angle + 5 L_width (AFFGA-Net's public code uses 1 / 10 / 1).

With `mask="all"` every term is the mean over all pixels (and, for the angle, all K channels),
as in AFFGA-Net: the angle and width targets are zero outside the grasp region, so the heads
also learn to stay silent there. With `mask="region"` the angle and width terms are the mean
over the labelled region pixels only. Why: a seedling's region is ~0.2% of a crop, so in the
all-pixel mean the two positive angle bins of a region pixel weigh ~1e-5 of the term and the
heads first learn only to stay silent; inference reads the angle and width at the region peak
only, so the region mean trains exactly what is used, in far fewer steps.
With `mask="support"` each of the two terms is the region mean PLUS the same mean over the
seedling's skeleton (stem and cotyledon axis as the camera sees them, sim.labels.
seedling_support), where the targets are the reference grasp's angle and width. Why: the angle
is set by the cotyledons, which the camera's oblique view of a tray's outer cells shows up to
~30 mm from the grasp point, and trained from scratch on the region pixels alone the angle
term can stay at its uniform prior.
The logits may be bfloat16 (autocast); the loss is computed in float32. With masks "region"
and "support" the angle logits may come at the heads' own resolution (LRGN dense_angle=False):
they are then upsampled only at the labelled pixels (`upsampled_at`, the same bilinear
values as F.interpolate), which gives the same loss without the (B, K, H, W) map.

Targets come in the compact form of data.py: region (B, H, W) 0/1, angle_bin (B, H, W) the bin
of the grasp angle (-1 outside the region), width (B, H, W) = width_px / omega. The angle term
equals BCE against the K-channel encoding of encoding.encode (1 at the bins of phi and phi + pi)
but gathers the two labelled logits instead of building the (B, K, H, W) one-hot tensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

LOSS_MASKS = ("all", "region", "support")


@dataclass(frozen=True)
class LossWeights:
    """Weights of the three BCE terms."""

    region: float = 1.0  # L_reg
    angle: float = 10.0  # L_ang
    width: float = 5.0  # L_wid (AFFGA-Net's code: 1.0)
    mask: str = "all"  # angle and width terms: "all" (AFFGA-Net), "region" or "support"

    def __post_init__(self):
        if self.mask not in LOSS_MASKS:
            raise ValueError(f"loss mask must be one of {LOSS_MASKS}, got {self.mask!r}")
        for name in ("region", "angle", "width"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"loss weight {name} must be > 0, got {getattr(self, name)}")


def bce_with_logits(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean of BCE(sigmoid(logits), target) = softplus(x) - t x, in float32 (the value of
    F.binary_cross_entropy_with_logits; this form is several times faster on the CPU)."""
    x = logits.float()
    return F.softplus(x).mean() - (target * x).mean()


def _labelled_logits(x: torch.Tensor, angle_bin: torch.Tensor):
    """(sum of the two labelled logits (B, H, W), region mask (B, H, W) float) of angle logits x
    (B, K, H, W) for angle_bin (B, H, W), int64, -1 outside the region: a two-finger grasp
    labels the bins of phi and phi + pi."""
    k = x.shape[1]
    k1 = angle_bin.clamp_min(0)
    k2 = (k1 + k // 2) % k
    picked = x.gather(1, k1[:, None]) + x.gather(1, k2[:, None])
    return picked[:, 0], (angle_bin >= 0).float()


def angle_bce(logits: torch.Tensor, angle_bin: torch.Tensor) -> torch.Tensor:
    """Mean BCE of angle logits (B, K, H, W) against the two-hot encoding of angle_bin over all
    pixels and channels."""
    x = logits.float()
    picked, inside = _labelled_logits(x, angle_bin)
    return F.softplus(x).mean() - (picked * inside).sum() / x.numel()


def region_bce(logits: torch.Tensor, target: torch.Tensor, inside: torch.Tensor) -> torch.Tensor:
    """Mean BCE of logits (B, H, W) against target over the pixels where inside (B, H, W) is 1
    (0 when no pixel is inside)."""
    x = logits.float()
    per_pixel = F.softplus(x) - target * x
    return (per_pixel * inside).sum() / inside.sum().clamp_min(1.0)


def region_angle_bce(logits: torch.Tensor, angle_bin: torch.Tensor) -> torch.Tensor:
    """Mean over region pixels (angle_bin >= 0) of the K-channel BCE against the two-hot
    encoding of angle_bin (0 when no pixel is inside)."""
    x = logits.float()
    picked, inside = _labelled_logits(x, angle_bin)
    per_pixel = (F.softplus(x).sum(1) - picked) / x.shape[1]
    return (per_pixel * inside).sum() / inside.sum().clamp_min(1.0)


def upsampled_at(logits: torch.Tensor, size: tuple[int, int], b: torch.Tensor, v: torch.Tensor,
                 u: torch.Tensor) -> torch.Tensor:
    """(N, K) float32: the values that F.interpolate(logits (B, K, h, w), size, "bilinear",
    align_corners=False) takes at the N pixels (b, v, u) of the (H, W) = size grid."""
    x = logits.float().permute(0, 2, 3, 1)  # (B, h, w, K)
    h, w = x.shape[1], x.shape[2]

    def corners(i: torch.Tensor, n_in: int, n_out: int):
        src = ((i.float() + 0.5) * (n_in / n_out) - 0.5).clamp_min(0.0)
        i0 = src.floor().long().clamp_max(n_in - 1)
        i1 = (i0 + 1).clamp_max(n_in - 1)
        return i0, i1, (src - i0.float())[:, None]

    y0, y1, fy = corners(v, h, size[0])
    x0, x1, fx = corners(u, w, size[1])
    top = x[b, y0, x0] * (1 - fx) + x[b, y0, x1] * fx
    bottom = x[b, y1, x0] * (1 - fx) + x[b, y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def sparse_angle_bce(logits: torch.Tensor, angle_bin: torch.Tensor) -> torch.Tensor:
    """region_angle_bce of the full-size upsampling of low-resolution angle logits (B, K, h, w)
    against angle_bin (B, H, W), computed at the labelled pixels only."""
    b, v, u = torch.nonzero(angle_bin >= 0, as_tuple=True)
    if b.numel() == 0:
        return logits.float().sum() * 0.0
    x = upsampled_at(logits, angle_bin.shape[-2:], b, v, u)
    k = x.shape[1]
    k1 = angle_bin[b, v, u]
    k2 = (k1 + k // 2) % k
    picked = x.gather(1, k1[:, None])[:, 0] + x.gather(1, k2[:, None])[:, 0]
    return ((F.softplus(x).sum(1) - picked) / k).mean()


def grasp_loss(outputs: dict[str, torch.Tensor], region: torch.Tensor, angle_bin: torch.Tensor,
               width: torch.Tensor, weights: LossWeights = LossWeights(),
               support_bin: torch.Tensor | None = None,
               support_width: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """outputs: logits {"region" (B,1,H,W), "angle" (B,K,H,W), "width" (B,1,H,W)}; compact
    targets as in the module docstring; support_bin / support_width (B, H, W): the targets on
    the skeleton (data.py), needed by mask "support". Returns {"loss": the weighted total,
    "region", "angle", "width": the unweighted terms}."""
    sparse = outputs["angle"].shape[-2:] != region.shape[-2:]
    if sparse and weights.mask == "all":
        raise ValueError('loss mask "all" needs the angle logits at full size (dense_angle)')
    angle_term = sparse_angle_bce if sparse else region_angle_bce
    if weights.mask in ("region", "support"):
        inside = (angle_bin >= 0).float()
        angle = angle_term(outputs["angle"], angle_bin)
        width_term = region_bce(outputs["width"][:, 0], width, inside)
        if weights.mask == "support":
            if support_bin is None or support_width is None:
                raise ValueError('loss mask "support" needs support_bin and support_width')
            angle = angle + angle_term(outputs["angle"], support_bin)
            width_term = width_term + region_bce(outputs["width"][:, 0], support_width,
                                                 (support_bin >= 0).float())
    else:
        angle = angle_bce(outputs["angle"], angle_bin)
        width_term = bce_with_logits(outputs["width"][:, 0], width)
    terms = {
        "region": bce_with_logits(outputs["region"][:, 0], region),
        "angle": angle,
        "width": width_term,
    }
    total = (weights.region * terms["region"] + weights.angle * terms["angle"]
             + weights.width * terms["width"])
    return {"loss": total, **terms}
