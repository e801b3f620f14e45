"""LRGN: the lightweight grasp network of Yuan et al. (Agronomy 2025, 15(6), 1376), Section 2.4.

One file, GR-ConvNet / GG-CNN style: the building blocks, then `LRGN` itself. The network maps an
RGB crop (B, 3, H, W), normalised as in `normalise`, to three logit maps at the input size:
region (B, 1, H, W), angle (B, K, H, W) with K = 120 classes of 3 degrees over 360 degrees, and
width (B, 1, H, W) scaled by 1/200 (see encoding.py). Sigmoids are applied by the loss and by the
detector, not here.

Wiring (our reading of the text; the reasons are in docs/DESIGN.md, the sizes in
docs/results.md):

    crop -> MobileNetV2 (output stride 16, mobilenet.py)
              s8  (1/8, 32 ch)  --1x1-> v_l --+
              s16 (1/16, 96 ch) --1x1-> v_h --+--> PAG --> shallow map S (1/8, 64 ch)
              s32 (1/16 dilated, 320 ch) --> DRM --> Fs, Fl (1/16, 1024 ch each)
                                              1x1 -> 256 ch each
    region branch: DGFM(S, Fs) -> MAM -> region head
    angle/width:   DGFM(S, Fl) -> MAM -> angle head, width head

* DRM (2.4.1): a 3x3 convolution to 1024 channels gives F, split into groups F1..F4 of 256;
  branch m convolves the SUM of its neighbouring groups (F1+F2, F1+F2+F3, F2+F3+F4, F3+F4) with
  a 3x3 convolution of dilation {1, 3, 5, 8} to 512 channels; cat(B1, B2) + F is Fs (small
  receptive field, for the region), cat(B3, B4) + F is Fl (large, for angle/width).
* PAG (2.4.2): PIDNet's pixel-attention-guided fusion of the 1/8 detail map v_l with the 1/16
  semantic map v_h, giving the shallow map both branches share.
* DGFM (2.4.3, Eq. 8-10): upsample the deep map, 3x3 convolutions to 256 channels on both,
  concatenate, GAP + GMP, 1x1 convolution, sigmoid, multiply into the shallow map, add it back
  (residual), concatenate shallow and deep (at 1/8).
* MAM (2.4.4, Eq. 11): F_M = F_I x CAM(F_I) x CA(F_I x CAM(F_I)) + alpha F_I, CAM the channel
  attention of CBAM, CA the coordinate attention of Hou et al. (2021), alpha learnable (1.0).
* Heads (2.4.5, after AFFGA-Net): two 3x3 convolutions, a 2x2 transposed convolution (1/8 ->
  1/4), a 1x1 convolution to the output channels, bilinear upsampling to the input size.

Ablations (`LRGNConfig.named`): "baseline" = MobileNetV2 + heads (deep map 1x1 to 256 channels,
concatenated with the 1/8 map), then cumulatively "+drm", "+pag", "+dgfm", "+mam" (= "lrgn", the
full network). "ema", "cbam", "eca" replace MAM by those attention modules (paper Table 6).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import torch
import torch.nn.functional as F
from torch import nn

from transplanter.perception.encoding import IMAGENET_MEAN, IMAGENET_STD
from transplanter.perception.mobilenet import STAGE_CHANNELS, MobileNetV2Features

ATTENTIONS = ("none", "mam", "ema", "cbam", "eca")


@dataclass(frozen=True)
class LRGNConfig:
    """Architecture of one LRGN variant (plain data, stored in every checkpoint)."""

    drm: bool = True  # dilated residual module on the deepest stage (else a 1x1 projection)
    pag: bool = True  # pixel-attention-guided fusion of the 1/8 and 1/16 backbone maps
    dgfm: bool = True  # gated fusion of shallow and deep maps (else plain concatenation)
    attention: str = "mam"  # refinement before the heads: one of ATTENTIONS
    angle_classes: int = 120  # K: angle bins over 360 degrees (3 degrees each)
    output_stride: int = 16  # backbone output stride: 16 (dilated last stages) or 32
    drm_channels: int = 1024  # channels of F in the DRM
    dilations: tuple[int, int, int, int] = (1, 3, 5, 8)  # DRM branch dilation rates
    branch_channels: int = 256  # Fs / Fl after their 1x1 reduction
    shallow_channels: int = 64  # the shared 1/8 shallow map
    fuse_channels: int = 256  # DGFM 3x3 output channels (per input)
    head_channels: int = 128  # channels inside each head
    dropout: float = 0.1  # dropout inside the heads (AFFGA-Net uses dropout in its heads)
    prior: float = 0.01  # initial sigmoid output of every head (bias initialisation)

    def __post_init__(self):
        if self.attention not in ATTENTIONS:
            raise ValueError(f"attention must be one of {ATTENTIONS}, got {self.attention!r}")
        if self.drm_channels % 4:
            raise ValueError(f"drm_channels must be a multiple of 4, got {self.drm_channels}")
        if self.angle_classes % 2:
            raise ValueError(f"angle_classes must be even, got {self.angle_classes}")
        if len(self.dilations) != 4:
            raise ValueError(f"dilations must have 4 rates, got {self.dilations}")

    VARIANTS = ("baseline", "+drm", "+pag", "+dgfm", "+mam", "lrgn", "ema", "cbam", "eca")

    @staticmethod
    def named(name: str, **overrides) -> LRGNConfig:
        """The paper's ablation steps (cumulative) and MAM alternatives, by name."""
        steps = {
            "baseline": dict(drm=False, pag=False, dgfm=False, attention="none"),
            "+drm": dict(drm=True, pag=False, dgfm=False, attention="none"),
            "+pag": dict(drm=True, pag=True, dgfm=False, attention="none"),
            "+dgfm": dict(drm=True, pag=True, dgfm=True, attention="none"),
            "+mam": dict(),
            "lrgn": dict(),
            "ema": dict(attention="ema"),
            "cbam": dict(attention="cbam"),
            "eca": dict(attention="eca"),
        }
        if name not in steps:
            raise ValueError(f"unknown LRGN variant {name!r}; choose from {LRGNConfig.VARIANTS}")
        return replace(LRGNConfig(), **steps[name], **overrides)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["dilations"] = list(self.dilations)
        return d

    @staticmethod
    def from_dict(d: dict) -> LRGNConfig:
        """The config of a to_dict(); a file may name in_channels, read at 3 (RGB) only."""
        d = dict(d)
        channels = d.pop("in_channels", 3)
        if channels != 3:
            raise ValueError(f"in_channels {channels!r}: this version of LRGN takes RGB crops "
                             "only (3 channels; the height channel is gone)")
        known = {f.name for f in fields(LRGNConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown LRGNConfig fields {unknown}")
        if "dilations" in d:
            d["dilations"] = tuple(int(r) for r in d["dilations"])
        return LRGNConfig(**d)


def conv_bn_relu(cin: int, cout: int, kernel: int = 3, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, padding=(kernel - 1) // 2 * dilation, dilation=dilation,
                  bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


def upsample_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=False)


class DRM(nn.Module):
    """Dilated residual module (2.4.1): (B, cin, h, w) -> Fs, Fl, each (B, channels, h, w)."""

    def __init__(self, cin: int, channels: int = 1024, dilations=(1, 3, 5, 8)):
        super().__init__()
        self.entry = conv_bn_relu(cin, channels, 3)
        g = channels // 4
        self.branches = nn.ModuleList(conv_bn_relu(g, channels // 2, 3, d) for d in dilations)
        self.groups = 4

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = self.entry(x)
        f1, f2, f3, f4 = torch.chunk(f, self.groups, dim=1)
        inputs = (f1 + f2, f1 + f2 + f3, f2 + f3 + f4, f3 + f4)
        b1, b2, b3, b4 = (branch(i) for branch, i in zip(self.branches, inputs, strict=True))
        fs = torch.cat([b1, b2], dim=1) + f
        fl = torch.cat([b3, b4], dim=1) + f
        return fs, fl


class PAG(nn.Module):
    """PIDNet's pixel-attention-guided fusion (2.4.2): v_l (B, C, H, W) detail map, v_h
    (B, C, h, w) semantic map -> sigma * up(v_h) + (1 - sigma) * v_l, with
    sigma = Sigmoid(sum_c f_l(v_l) * f_h(up(v_h)))."""

    def __init__(self, channels: int, mid_channels: int):
        super().__init__()
        self.f_l = nn.Sequential(nn.Conv2d(channels, mid_channels, 1, bias=False),
                                 nn.BatchNorm2d(mid_channels))
        self.f_h = nn.Sequential(nn.Conv2d(channels, mid_channels, 1, bias=False),
                                 nn.BatchNorm2d(mid_channels))

    def forward(self, v_l: torch.Tensor, v_h: torch.Tensor) -> torch.Tensor:
        v_h = upsample_to(v_h, v_l)
        sigma = torch.sigmoid((self.f_l(v_l) * self.f_h(v_h)).sum(dim=1, keepdim=True))
        return sigma * v_h + (1.0 - sigma) * v_l


class DGFM(nn.Module):
    """Dual-gated fusion (2.4.3, Eq. 8-10): shallow (B, cs, H, W), deep (B, cd, h, w) ->
    (B, 2 * channels, H, W) = cat(S * W + S, D) with S, D the 3x3-convolved shallow and
    upsampled deep maps and W = Sigmoid(Conv1x1(GAP(cat(S, D)) + GMP(cat(S, D))))."""

    def __init__(self, shallow_channels: int, deep_channels: int, channels: int = 256):
        super().__init__()
        self.shallow = conv_bn_relu(shallow_channels, channels, 3)
        self.deep = conv_bn_relu(deep_channels, channels, 3)
        self.gate = nn.Conv2d(2 * channels, channels, 1)

    def forward(self, shallow: torch.Tensor, deep: torch.Tensor) -> torch.Tensor:
        s = self.shallow(shallow)
        d = self.deep(upsample_to(deep, shallow))
        sd = torch.cat([s, d], dim=1)
        pooled = F.adaptive_avg_pool2d(sd, 1) + F.adaptive_max_pool2d(sd, 1)
        w = torch.sigmoid(self.gate(pooled))
        return torch.cat([s * w + s, d], dim=1)


class ChannelAttention(nn.Module):
    """CBAM's channel attention: weights (B, C, 1, 1) = Sigmoid(MLP(GAP x) + MLP(GMP x))."""

    def __init__(self, channels: int, reduction: int = 16):
        super().__init__()
        hidden = max(channels // reduction, 8)
        self.mlp = nn.Sequential(
            nn.Conv2d(channels, hidden, 1, bias=False),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, channels, 1, bias=False),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(
            self.mlp(F.adaptive_avg_pool2d(x, 1)) + self.mlp(F.adaptive_max_pool2d(x, 1))
        )


class CoordinateAttention(nn.Module):
    """Coordinate attention (Hou et al., CVPR 2021): weights a_h (B, C, H, 1) * a_w (B, C, 1, W)
    from direction-aware average pools along W and along H."""

    def __init__(self, channels: int, reduction: int = 32):
        super().__init__()
        mip = max(8, channels // reduction)
        self.reduce = nn.Sequential(
            nn.Conv2d(channels, mip, 1), nn.BatchNorm2d(mip), nn.Hardswish(inplace=True)
        )
        self.conv_h = nn.Conv2d(mip, channels, 1)
        self.conv_w = nn.Conv2d(mip, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        x_h = x.mean(dim=3, keepdim=True)  # (B, C, H, 1)
        x_w = x.mean(dim=2, keepdim=True).transpose(2, 3)  # (B, C, W, 1)
        y = self.reduce(torch.cat([x_h, x_w], dim=2))
        y_h, y_w = torch.split(y, [h, w], dim=2)
        return torch.sigmoid(self.conv_h(y_h)) * torch.sigmoid(self.conv_w(y_w.transpose(2, 3)))


class MAM(nn.Module):
    """Mixed attention module (2.4.4, Eq. 11): F_M = X x CA(X) + alpha F_I with
    X = F_I x CAM(F_I); shapes are preserved."""

    def __init__(self, channels: int):
        super().__init__()
        self.cam = ChannelAttention(channels)
        self.ca = CoordinateAttention(channels)
        self.alpha = nn.Parameter(torch.tensor(1.0))

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        x = f * self.cam(f)
        return x * self.ca(x) + self.alpha * f


class EMA(nn.Module):
    """Efficient multi-scale attention (Ouyang et al., ICASSP 2023), after the authors' code:
    channel groups, a coordinate-attention 1x1 path and a 3x3 path, cross-spatial learning."""

    def __init__(self, channels: int, groups: int = 8):
        super().__init__()
        if channels % groups:
            raise ValueError(f"EMA needs channels divisible by {groups}, got {channels}")
        self.groups = groups
        c = channels // groups
        self.gn = nn.GroupNorm(c, c)
        self.conv1x1 = nn.Conv2d(c, c, 1)
        self.conv3x3 = nn.Conv2d(c, c, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        g = x.reshape(b * self.groups, c // self.groups, h, w)
        x_h = g.mean(dim=3, keepdim=True)
        x_w = g.mean(dim=2, keepdim=True).transpose(2, 3)
        hw = self.conv1x1(torch.cat([x_h, x_w], dim=2))
        a_h, a_w = torch.split(hw, [h, w], dim=2)
        x1 = self.gn(g * a_h.sigmoid() * a_w.transpose(2, 3).sigmoid())
        x2 = self.conv3x3(g)
        n = b * self.groups
        w1 = torch.softmax(x1.mean(dim=(2, 3)).reshape(n, 1, -1), dim=-1)
        w2 = torch.softmax(x2.mean(dim=(2, 3)).reshape(n, 1, -1), dim=-1)
        weights = w1 @ x2.reshape(n, c // self.groups, -1) + w2 @ x1.reshape(
            n, c // self.groups, -1
        )
        return (g * weights.reshape(n, 1, h, w).sigmoid()).reshape(b, c, h, w)


class CBAM(nn.Module):
    """Convolutional block attention (Woo et al., 2018): channel then 7x7 spatial attention."""

    def __init__(self, channels: int):
        super().__init__()
        self.cam = ChannelAttention(channels)
        self.spatial = nn.Conv2d(2, 1, 7, padding=3, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x * self.cam(x)
        s = torch.cat([x.mean(dim=1, keepdim=True), x.amax(dim=1, keepdim=True)], dim=1)
        return x * torch.sigmoid(self.spatial(s))


class ECA(nn.Module):
    """Efficient channel attention (Wang et al., CVPR 2020): a 1-D convolution over the pooled
    channels with the adaptive kernel size k = |log2(C) / 2 + 1 / 2|, odd."""

    def __init__(self, channels: int):
        super().__init__()
        k = int(abs(math.log2(channels) / 2 + 0.5))
        k = k if k % 2 else k + 1
        self.conv = nn.Conv1d(1, 1, k, padding=k // 2, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.adaptive_avg_pool2d(x, 1).squeeze(-1).transpose(1, 2)  # (B, 1, C)
        y = torch.sigmoid(self.conv(y)).transpose(1, 2).unsqueeze(-1)  # (B, C, 1, 1)
        return x * y


def make_attention(name: str, channels: int) -> nn.Module:
    return {
        "none": nn.Identity,
        "mam": MAM,
        "ema": EMA,
        "cbam": CBAM,
        "eca": ECA,
    }[name](channels)


class Head(nn.Module):
    """AFFGA-Net head (2.4.5): 3x3 conv, 3x3 conv, 2x2 transposed conv (x2), 1x1 conv to
    `cout` logits, bilinear upsampling to `size`."""

    def __init__(self, cin: int, cout: int, channels: int = 128, dropout: float = 0.1,
                 prior: float = 0.01):
        super().__init__()
        out = nn.Conv2d(channels, cout, 1)
        # Start every sigmoid at `prior` (the prior-probability bias of Lin et al. 2017): the
        # targets are almost all zero, and from 0.5 the first epochs only learn that.
        nn.init.constant_(out.bias, math.log(prior / (1.0 - prior)))
        self.body = nn.Sequential(
            conv_bn_relu(cin, channels, 3),
            nn.Dropout2d(dropout),
            conv_bn_relu(channels, channels, 3),
            nn.ConvTranspose2d(channels, channels, 2, stride=2, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            out,
        )

    def forward(self, x: torch.Tensor, size: tuple[int, int] | None) -> torch.Tensor:
        """Logits upsampled to `size`, or at the body's own resolution (1/4) when size is
        None (the loss then samples them where it has labels: loss.upsampled_at)."""
        y = self.body(x)
        return y if size is None else F.interpolate(y, size=size, mode="bilinear",
                                                    align_corners=False)


class LRGN(nn.Module):
    """The grasp network (see the module docstring for the wiring).

    forward(x: (B, 3, H, W) float, normalised by `normalise`) -> dict of logits
    {"region": (B, 1, H, W), "angle": (B, K, H, W), "width": (B, 1, H, W)}; with
    dense_angle=False the angle logits stay at the heads' 1/4 resolution (B, K, H/4, W/4):
    training with a masked loss needs them only at labelled pixels, and upsampling all K
    channels is a large part of a training step.
    """

    def __init__(self, config: LRGNConfig | None = None):
        super().__init__()
        self.config = config = config or LRGNConfig()
        self.backbone = MobileNetV2Features(config.output_stride)
        c_s8, c_s16, c_s32 = STAGE_CHANNELS["s8"], STAGE_CHANNELS["s16"], STAGE_CHANNELS["s32"]
        sc = config.shallow_channels
        self.proj_l = conv_bn_relu(c_s8, sc, 1)
        self.proj_h = conv_bn_relu(c_s16, sc, 1) if config.pag else None
        self.pag = PAG(sc, sc // 2) if config.pag else None
        bc = config.branch_channels
        if config.drm:
            self.drm = DRM(c_s32, config.drm_channels, config.dilations)
            self.reduce_s = conv_bn_relu(config.drm_channels, bc, 1)
            self.reduce_l = conv_bn_relu(config.drm_channels, bc, 1)
            self.reduce = None
        else:
            self.drm = self.reduce_s = self.reduce_l = None
            self.reduce = conv_bn_relu(c_s32, bc, 1)
        if config.dgfm:
            self.fuse_s = DGFM(sc, bc, config.fuse_channels)
            self.fuse_l = DGFM(sc, bc, config.fuse_channels)
            fused = 2 * config.fuse_channels
        else:
            self.fuse_s = self.fuse_l = None
            fused = sc + bc
        self.att_s = make_attention(config.attention, fused)
        self.att_l = make_attention(config.attention, fused)
        hc, p, q = config.head_channels, config.dropout, config.prior
        self.region_head = Head(fused, 1, hc, p, q)
        self.angle_head = Head(fused, config.angle_classes, hc, p, q)
        self.width_head = Head(fused, 1, hc, p, q)

    def _fuse(self, module: DGFM | None, shallow: torch.Tensor, deep: torch.Tensor):
        if module is not None:
            return module(shallow, deep)
        return torch.cat([shallow, upsample_to(deep, shallow)], dim=1)

    def forward(self, x: torch.Tensor, dense_angle: bool = True) -> dict[str, torch.Tensor]:
        size = (x.shape[-2], x.shape[-1])
        feats = self.backbone(x)
        shallow = self.proj_l(feats["s8"])
        if self.pag is not None:
            shallow = self.pag(shallow, self.proj_h(feats["s16"]))
        if self.drm is not None:
            fs, fl = self.drm(feats["s32"])
            fs, fl = self.reduce_s(fs), self.reduce_l(fl)
        else:
            fs = fl = self.reduce(feats["s32"])
        ys = self.att_s(self._fuse(self.fuse_s, shallow, fs))
        yl = self.att_l(self._fuse(self.fuse_l, shallow, fl))
        return {
            "region": self.region_head(ys, size),
            "angle": self.angle_head(yl, size if dense_angle else None),
            "width": self.width_head(yl, size),
        }


def normalise(images: torch.Tensor) -> torch.Tensor:
    """uint8 RGB (B, H, W, 3) -> float (B, 3, H, W) with ImageNet mean/std, channels_last (on
    the tensor's device: training's; inference normalises with encoding.normalise_images)."""
    x = images.permute(0, 3, 1, 2).float().div_(255.0)
    mean = torch.tensor(IMAGENET_MEAN, dtype=x.dtype, device=x.device)
    std = torch.tensor(IMAGENET_STD, dtype=x.dtype, device=x.device)
    x = (x - mean.view(1, 3, 1, 1)) / std.view(1, 3, 1, 1)
    return x.contiguous(memory_format=torch.channels_last)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def count_flops(model: nn.Module, size: int = 350) -> int:
    """FLOPs of one forward pass on a (1, 3, size, size) input, counted by
    torch.utils.flop_counter.FlopCounterMode (a multiply-add counts as 2 FLOPs; convolutions,
    transposed convolutions and matrix products only)."""
    from torch.utils.flop_counter import FlopCounterMode

    was_training = model.training
    model.eval()
    try:
        with torch.no_grad(), FlopCounterMode(display=False) as counter:
            model(torch.zeros(1, 3, size, size))
    finally:
        model.train(was_training)
    return int(counter.get_total_flops())


__all__ = [
    "ATTENTIONS",
    "LRGN",
    "LRGNConfig",
    "DRM",
    "PAG",
    "DGFM",
    "MAM",
    "EMA",
    "CBAM",
    "ECA",
    "normalise",
    "count_parameters",
    "count_flops",
]
