"""GR-ConvNet (Kumra et al., IROS 2020), a baseline of the paper's comparison (Table 3).

Not the shipped network: `train --variant grconvnet` trains it on the same labels and recipe
as LRGN, which tells whether the labels are learnable apart from LRGN's design. Built from
the paper's description: a 9x9 stem and two stride-2 4x4 convolutions to 1/4 resolution, five
residual blocks, two stride-2 transposed convolutions and a 9x9 one
back to full resolution. Its outputs are ours rather than its own cos/sin maps, so that loss,
decoding and metric are shared with LRGN: forward returns the same dict of logits,
{"region": (B, 1, H, W), "angle": (B, K, H, W), "width": (B, 1, H, W)}, from 1x1 heads at full
resolution (dense_angle is accepted and changes nothing).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

ARCHITECTURE = "grconvnet"
"""The checkpoint's `arch` field for this network (LRGN's checkpoints have none or "lrgn")."""


@dataclass(frozen=True)
class GRConvNetConfig:
    """Architecture of the control network (plain data, stored in its checkpoints)."""

    channels: int = 32  # stem channels; x2 and x4 after the two stride-2 convolutions
    residual_blocks: int = 5
    angle_classes: int = 120  # K, as LRGN's
    dropout: float = 0.1  # dropout before the heads (GR-ConvNet's dropout option)
    prior: float = 0.01  # initial sigmoid output of every head

    def __post_init__(self):
        if self.channels < 1 or self.residual_blocks < 0:
            raise ValueError(f"GR-ConvNet needs channels >= 1 and residual_blocks >= 0, got "
                             f"{self.channels} and {self.residual_blocks}")
        if self.angle_classes % 2:
            raise ValueError(f"angle_classes must be even, got {self.angle_classes}")

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> GRConvNetConfig:
        unknown = sorted(set(d) - {f.name for f in fields(GRConvNetConfig)})
        if unknown:
            raise ValueError(f"unknown GRConvNetConfig fields {unknown}")
        return GRConvNetConfig(**d)


def conv_bn_relu(cin: int, cout: int, kernel: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, kernel, stride, padding=(kernel - stride + 1) // 2,
                                   bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


def up_bn_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class ResidualBlock(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=1, bias=False), nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, padding=1, bias=False), nn.BatchNorm2d(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(x + self.body(x))


class GRConvNet(nn.Module):
    """The control network; input sides must be multiples of 4."""

    def __init__(self, config: GRConvNetConfig | None = None):
        super().__init__()
        self.config = config = config or GRConvNetConfig()
        c = config.channels
        self.encoder = nn.Sequential(conv_bn_relu(3, c, 9), conv_bn_relu(c, 2 * c, 4, 2),
                                     conv_bn_relu(2 * c, 4 * c, 4, 2))
        self.residual = nn.Sequential(*[ResidualBlock(4 * c)
                                        for _ in range(config.residual_blocks)])
        self.decoder = nn.Sequential(up_bn_relu(4 * c, 2 * c), up_bn_relu(2 * c, c),
                                     conv_bn_relu(c, c, 9))
        self.dropout = nn.Dropout2d(config.dropout)
        self.region_head = nn.Conv2d(c, 1, 1)
        self.angle_head = nn.Conv2d(c, config.angle_classes, 1)
        self.width_head = nn.Conv2d(c, 1, 1)
        bias = math.log(config.prior / (1.0 - config.prior))
        for head in (self.region_head, self.angle_head, self.width_head):
            nn.init.constant_(head.bias, bias)

    def forward(self, x: torch.Tensor, dense_angle: bool = True) -> dict[str, torch.Tensor]:
        if x.shape[-1] % 4 or x.shape[-2] % 4:
            raise ValueError(f"GR-ConvNet input sides must be multiples of 4, got "
                             f"{tuple(x.shape[-2:])}")
        y = self.dropout(self.decoder(self.residual(self.encoder(x))))
        return {"region": self.region_head(y), "angle": self.angle_head(y),
                "width": self.width_head(y)}
