"""MobileNetV2 (Sandler et al., 2018) as a multi-scale feature extractor for dense prediction.

Written here because torchvision's wheel does not import beside the pinned torch. Module and
parameter names follow torchvision's `mobilenet_v2().features` exactly (`features.0.0.weight`,
`features.1.conv.0.0.weight`, `features.2.conv.3.running_mean`, ...), so a user's local copy of
torchvision's ImageNet weights (`mobilenet_v2-b0353104.pth` or `-7ebf99e0.pth`) loads offline with
`load_imagenet`. The last 1x1 convolution to 1280 channels (`features.18`) and the classifier are
left out: a grasp network reads the 320-channel stage.

`output_stride=16` replaces the stride of the last two stages by dilation 2 (as in DeepLabV3+'s
MobileNet), which keeps the deepest map at 1/16 of the input (22 x 22 for a 350 x 350 crop).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

# (expansion t, output channels c, repeats n, first stride s): Table 2 of the MobileNetV2 paper.
INVERTED_RESIDUAL_SETTING = (
    (1, 16, 1, 1),
    (6, 24, 2, 2),
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
)

STAGE_ENDS = {"s2": 1, "s4": 3, "s8": 6, "s16": 13, "s32": 17}
"""Index of the last `features` block of each stage, named by its nominal stride."""

STAGE_CHANNELS = {"s2": 16, "s4": 24, "s8": 32, "s16": 96, "s32": 320}
"""Output channels of each stage."""


class DepthwiseConv2d(nn.Conv2d):
    """A depthwise Conv2d (groups == channels) that runs in float32 inside CPU autocast.

    Why: oneDNN's bfloat16 depthwise kernels are slower than its float32 ones on the CPU, even
    with AMX, backward most of all (benchmarks/bench_train.py), and a depthwise layer has too
    few multiply-adds for bf16 to pay. The parameters are a plain Conv2d's, so checkpoints
    load either way."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.device.type == "cpu" and torch.is_autocast_enabled("cpu"):
            with torch.autocast("cpu", enabled=False):
                return super().forward(x.float())
        return super().forward(x)


class ConvBNReLU(nn.Sequential):
    """Conv2d (no bias) + BatchNorm2d + ReLU6, named 0/1/2 like torchvision's
    Conv2dNormActivation."""

    def __init__(self, cin: int, cout: int, kernel: int = 3, stride: int = 1, groups: int = 1,
                 dilation: int = 1):
        padding = (kernel - 1) // 2 * dilation
        conv = DepthwiseConv2d if groups > 1 and groups == cin == cout else nn.Conv2d
        super().__init__(
            conv(cin, cout, kernel, stride, padding, dilation=dilation, groups=groups,
                 bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU6(inplace=True),
        )


class InvertedResidual(nn.Module):
    """Expand (1x1) -> depthwise 3x3 -> project (1x1, linear), with a residual when shapes
    match. The layers sit in `self.conv` with torchvision's indices."""

    def __init__(self, cin: int, cout: int, stride: int, expand: int, dilation: int = 1):
        super().__init__()
        hidden = cin * expand
        self.use_residual = stride == 1 and cin == cout
        layers: list[nn.Module] = []
        if expand != 1:
            layers.append(ConvBNReLU(cin, hidden, kernel=1))
        layers += [
            ConvBNReLU(hidden, hidden, stride=stride, groups=hidden, dilation=dilation),
            nn.Conv2d(hidden, cout, 1, bias=False),
            nn.BatchNorm2d(cout),
        ]
        self.conv = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv(x)
        return x + y if self.use_residual else y


class MobileNetV2Features(nn.Module):
    """MobileNetV2 `features.0` ... `features.17`; `forward` returns a dict of stage outputs
    {"s2", "s4", "s8", "s16", "s32"} (channels in STAGE_CHANNELS). With output_stride=16 the
    "s32" stage has stride 16 (dilated)."""

    def __init__(self, output_stride: int = 16):
        super().__init__()
        if output_stride not in (16, 32):
            raise ValueError(f"output_stride must be 16 or 32, got {output_stride}")
        blocks: list[nn.Module] = [ConvBNReLU(3, 32, stride=2)]
        cin, stride_now, dilation = 32, 2, 1
        for t, c, n, s in INVERTED_RESIDUAL_SETTING:
            for i in range(n):
                stride = s if i == 0 else 1
                block_dilation = dilation
                if stride == 2 and stride_now * 2 > output_stride:
                    # Trade the stride for dilation to keep the map at 1/output_stride.
                    stride = 1
                    dilation *= 2
                    block_dilation = dilation // 2 if i == 0 else dilation
                stride_now *= stride
                blocks.append(InvertedResidual(cin, c, stride, t, block_dilation))
                cin = c
        self.features = nn.Sequential(*blocks)
        self.output_stride = output_stride

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Stage outputs of x (STAGE_ENDS names)."""
        out: dict[str, torch.Tensor] = {}
        ends = {v: k for k, v in STAGE_ENDS.items()}
        for i, block in enumerate(self.features):
            x = block(x)
            if i in ends:
                out[ends[i]] = x
        return out

    def freeze(self, stage: str) -> list[nn.Module]:
        """Fix the blocks up to and including `stage` (a STAGE_ENDS name): their parameters
        get no gradients; returns them, for the caller to keep in eval mode (their batch norm
        statistics fixed too) while the rest trains. Why: on a warm start the early, high-
        resolution blocks hold generic edge and texture filters, and their backward pass is the
        costliest of the network's (train.TrainConfig.freeze)."""
        if stage not in STAGE_ENDS:
            raise ValueError(f"freeze stage must be one of {sorted(STAGE_ENDS)}, got {stage!r}")
        blocks = list(self.features)[: STAGE_ENDS[stage] + 1]
        for block in blocks:
            block.requires_grad_(False)
        return blocks

    def load_imagenet(self, path: str | Path) -> None:
        """Load torchvision's ImageNet MobileNetV2 weights from a local file (a state dict,
        optionally wrapped under "state_dict"/"model"). Keys outside features.0-17 are ignored;
        a missing or misshapen backbone tensor raises ValueError."""
        try:
            state = torch.load(Path(path), map_location="cpu", weights_only=True)
        except (OSError, RuntimeError, EOFError) as e:
            raise ValueError(f"cannot read ImageNet weights {path}: {e}".splitlines()[0]) from e
        for key in ("state_dict", "model"):
            if isinstance(state, dict) and key in state and isinstance(state[key], dict):
                state = state[key]
        if not isinstance(state, dict):
            raise ValueError(f"{path} is not a state dict of MobileNetV2 weights")
        own = self.state_dict()
        wanted = {k: v for k, v in state.items() if k in own}
        missing = sorted(set(own) - set(wanted))
        if missing:
            raise ValueError(
                f"{path} lacks {len(missing)} MobileNetV2 backbone tensors (first: {missing[0]}); "
                "expected torchvision's mobilenet_v2 state dict"
            )
        for k, v in wanted.items():
            if tuple(v.shape) != tuple(own[k].shape):
                raise ValueError(
                    f"{path}: tensor {k} has shape {tuple(v.shape)}, expected {tuple(own[k].shape)}"
                )
        self.load_state_dict(wanted, strict=True)

