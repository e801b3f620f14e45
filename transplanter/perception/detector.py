"""The torch backend of inference: `GraspDetector` runs LRGN (or a baseline) in torch and
decodes its maps with decoding.Detector (candidates, empty score, width calibration: the one
decoder every backend shares); and the checkpoints it reads.

Checkpoints (written by train.py) are dicts loaded with torch.load(weights_only=True):
{"format": CHECKPOINT_FORMAT, "arch": "lrgn" (absent: "lrgn") or one of BASELINES,
 "config": the network config's to_dict(), "input_size": int, "empty_threshold": float,
 "width_calibration": WidthCalibration.to_dict() (absent: none), "sigma_input_px": float (the
 smoothing the empty threshold was calibrated with; absent: SIGMA_INPUT_PX), "view": the crops
 it was trained on (absent: "camera"), "model": state_dict, ...training state...}: its
plain-data entries are the header decoding.Detector reads. A checkpoint may also hold "window"
(1) and "zoom" (0), which are accepted at those values only (decoding.REMOVED_DECODING).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from transplanter.perception.decoding import (
    SIGMA_INPUT_PX,
    Detector,
    check_decoding,
)
from transplanter.perception.ggcnn2 import ARCHITECTURE as ARCHITECTURE_GGCNN2
from transplanter.perception.ggcnn2 import GGCNN2, GGCNN2Config
from transplanter.perception.grconvnet import ARCHITECTURE as ARCHITECTURE_GRCONVNET
from transplanter.perception.grconvnet import GRConvNet, GRConvNetConfig
from transplanter.perception.lrgn import LRGN, LRGNConfig
from transplanter.perception.mobilenet import DepthwiseConv2d
from transplanter.perception.precision import resolve_precision
from transplanter.perception.shards import join_shards

CHECKPOINT_FORMAT = "transplanter-lrgn-1"

BASELINES = {ARCHITECTURE_GRCONVNET: (GRConvNet, GRConvNetConfig),
             ARCHITECTURE_GGCNN2: (GGCNN2, GGCNN2Config)}
"""The paper's baseline networks (its Table 3) by their checkpoint `arch` (and `train
--variant`): each one's class and config. LRGN itself is "lrgn"."""


def load_checkpoint(path: str | Path) -> dict:
    """A checkpoint dict (see the module docstring) from a file, or from a folder of its
    shards (shards.py); a missing, corrupt or foreign file, or one that asks for a removed
    decoding (check_decoding), raises a one-line ValueError."""
    path = Path(path)
    if path.is_dir():
        ckpt = join_shards(path)
        if ckpt.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: its shards do not hold an LRGN checkpoint")
        return check_decoding(ckpt, path)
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
    return check_decoding(ckpt, path)


def network(arch: str, config: dict) -> nn.Module:
    """An untrained network of a checkpoint's `arch` ("lrgn", the shipped network, or one of
    BASELINES) with its config dict."""
    if arch == "lrgn":
        return LRGN(LRGNConfig.from_dict(config))
    if arch in BASELINES:
        cls, config_cls = BASELINES[arch]
        return cls(config_cls.from_dict(config))
    raise ValueError(f"unknown network architecture {arch!r}; known: lrgn, "
                     f"{', '.join(BASELINES)}")


def architecture(model: nn.Module) -> str:
    """A network's checkpoint `arch` (see network)."""
    return next((arch for arch, (cls, _) in BASELINES.items() if isinstance(model, cls)), "lrgn")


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


class PackedConv2d(nn.Module):
    """A Conv2d (zero padding) for inference on the CPU, run by oneDNN on weights reordered once
    into the blocked layout it picks for inputs of `shape` (B, C, H, W; other batches run as
    fast), in `dtype` (its input cast to it, as CPU autocast casts a convolution's): the same
    products and sums as the Conv2d. Why: PyTorch's convolution reorders the weights on every
    call, which costs about as much as a batch-1 convolution of LRGN's small maps (8 x 8 and
    16 x 16), and gives small batch-1 fp32 convolutions (under 20,480 input values) its native
    im2col kernels, slower than oneDNN's (docs/experiments.md). `fuse` takes the ReLU or ReLU6 that
    follows it into the convolution (oneDNN's post-op: the same clamp, one pass fewer)."""

    def __init__(self, conv: nn.Conv2d, dtype: torch.dtype, shape: list[int]):
        super().__init__()
        self.dtype = dtype
        self.conv = (list(conv.padding), list(conv.stride), list(conv.dilation), conv.groups)
        self.packed = torch._C._nn.mkldnn_reorder_conv2d_weight(
            conv.weight.detach().to(dtype).to_mkldnn(), *self.conv, shape)
        self.bias = None if conv.bias is None else conv.bias.detach().to(dtype)
        self.activation: tuple[str, list[float]] = ("none", [])

    def fuse(self, activation: nn.Module) -> bool:
        """Whether `activation` (the module after this one) is now applied here: a ReLU or a
        ReLU6."""
        if type(activation) is nn.ReLU:
            self.activation = ("relu", [])
        elif type(activation) is nn.ReLU6:
            self.activation = ("hardtanh", [0.0, 6.0])
        else:
            return False
        return True

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.ops.mkldnn._convolution_pointwise(x.to(self.dtype), self.packed, self.bias,
                                                       *self.conv, *self.activation, "")


def folded_network(model: nn.Module) -> nn.Module:
    """A copy of `model` in eval mode, without gradients, with every BatchNorm2d that follows a
    convolution in a Sequential folded into it (torch.nn.utils.fusion): what its eval mode
    computes, up to float rounding, in fewer operations."""
    net = copy.deepcopy(model).eval().requires_grad_(False)
    for seq in net.modules():
        if not isinstance(seq, nn.Sequential):
            continue
        names = list(seq._modules)
        for a, b in zip(names, names[1:], strict=False):
            conv, bn = seq._modules[a], seq._modules[b]
            if isinstance(bn, nn.BatchNorm2d) and isinstance(conv, (nn.Conv2d, nn.ConvTranspose2d)):
                seq._modules[a] = fuse_conv_bn_eval(conv, bn,
                                                    transpose=isinstance(conv, nn.ConvTranspose2d))
                seq._modules[b] = nn.Identity()
    return net


def inference_network(model: nn.Module, precision: str = "fp32",
                      input_size: int | None = None) -> nn.Module:
    """folded_network of `model`, channels_last, made cheaper for its device and precision
    without changing what it computes beyond float rounding: in "bf16" the weights and biases
    of the convolutions that CPU autocast runs in bf16 (all but the depthwise ones,
    mobilenet.DepthwiseConv2d, which it keeps in fp32) stored in bf16, which autocast would
    otherwise cast again on every call; with the input size (px) on a CPU whose oneDNN runs the
    precision, every dense Conv2d (not 1 x 1 x C depthwise) a PackedConv2d in the precision
    autocast runs it in, packed for the inputs it meets at batch 1, with the ReLU or ReLU6
    after it in a Sequential."""
    net = folded_network(model).to(memory_format=torch.channels_last)
    dense = [m for m in net.modules() if type(m) is nn.Conv2d and m.groups == 1
             and m.padding_mode == "zeros"]
    shapes: dict[nn.Module, list[int]] = {}
    if (input_size and dense and next(net.parameters()).device.type == "cpu"
            and torch.backends.mkldnn.is_available()
            and (precision != "bf16" or torch.ops.mkldnn._is_mkldnn_bf16_supported())):
        def record(conv, args):
            shapes[conv] = list(args[0].shape)

        hooks = [m.register_forward_pre_hook(record) for m in dense]
        with torch.inference_mode():
            net(torch.zeros(1, 3, input_size, input_size).contiguous(
                memory_format=torch.channels_last), dense_angle=False)
        for h in hooks:
            h.remove()
    if precision == "bf16":
        for m in net.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)) and not isinstance(
                    m, DepthwiseConv2d):
                m.to(torch.bfloat16)
    if not shapes:
        return net
    plain = copy.deepcopy(net)
    try:  # oneDNN's private operators: a CPU or build that lacks them keeps the plain network
        for seq in list(net.modules()):
            for name, m in seq.named_children():
                if m in shapes:
                    setattr(seq, name, PackedConv2d(m, m.weight.dtype, shapes[m]))
            if isinstance(seq, nn.Sequential):  # conv (batch norm folded away) activation
                layers = [(n, m) for n, m in seq.named_children()
                          if not isinstance(m, nn.Identity)]
                for (_, conv), (name, act) in zip(layers, layers[1:], strict=False):
                    if isinstance(conv, PackedConv2d) and conv.fuse(act):
                        setattr(seq, name, nn.Identity())
        with torch.inference_mode(), torch.autocast("cpu", torch.bfloat16,
                                                    enabled=precision == "bf16"):
            net(torch.zeros(1, 3, input_size, input_size).contiguous(
                memory_format=torch.channels_last), dense_angle=False)
    except RuntimeError:
        return plain
    return net


class GraspDetector(Detector):
    """decoding.Detector on a network in torch: `model` the network as trained (eval mode),
    `network` its inference_network, which runs the forward pass.

    weights_path: a checkpoint of `transplanter train` (or a folder of its shards); device:
    torch device string; precision: "auto" (bf16 where the device runs it fast, else fp32:
    precision.py), "fp32" or "bf16" (bfloat16 autocast); decoding: Detector's options.
    """

    def __init__(self, weights_path: str | Path, device: str = "cpu", precision: str = "auto",
                 **decoding):
        ckpt = load_checkpoint(weights_path)
        super().__init__(ckpt, weights_path, **decoding)
        self._set_model(build_model(ckpt, weights_path), device, precision)

    @classmethod
    def from_model(cls, model: nn.Module, input_size: int, device: str = "cpu",
                   precision: str = "auto", sigma_input_px: float = SIGMA_INPUT_PX,
                   empty_threshold: float = 0.5, **decoding) -> GraspDetector:
        """A detector around a model in memory (used for validation during training), decoded
        with these constants (camera view, no width calibration); the model is put in eval
        mode."""
        det = cls.__new__(cls)
        Detector.__init__(det, {"input_size": input_size, "sigma_input_px": sigma_input_px,
                                "empty_threshold": empty_threshold}, "model", **decoding)
        det._set_model(model, device, precision)
        return det

    def _set_model(self, model: nn.Module, device: str, precision: str) -> None:
        self.device = torch.device(device)
        self.model = model.eval().to(self.device)
        self.precision = precision

    @property
    def precision(self) -> str:
        """"fp32" or "bf16" (bfloat16 autocast); set to one of precision.PRECISIONS, it
        prepares `network` for it."""
        return self._precision

    @precision.setter
    def precision(self, precision: str) -> None:
        self._precision = resolve_precision(precision, self.device)
        self.network = inference_network(self.model, self._precision, self.input_size)

    @property
    def backend(self) -> str:
        return f"torch {self.precision}"

    def _forward(self, x: np.ndarray) -> dict[str, np.ndarray]:
        # (B, S, S, 3) seen as (B, 3, S, S): channels_last strides, no copy
        t = torch.from_numpy(x).permute(0, 3, 1, 2).to(self.device)
        with torch.inference_mode(), torch.autocast(self.device.type, dtype=torch.bfloat16,
                                                    enabled=self.precision == "bf16"):
            # the angle logits at the head's resolution: the decoding resizes what it reads
            out = self.network(t, dense_angle=False)
        return {k: v.float().cpu().numpy() for k, v in out.items()}
