"""Which floating-point precision LRGN runs in: chosen from what the hardware runs fast.

bfloat16 autocast is several times faster than fp32 on CPUs with AMX tiles or AVX512-BF16
(matrix units that multiply bf16 natively) and several times slower on CPUs without them
(there bf16 is emulated). "auto" picks bf16 only where the device has such units: on a CPU,
AMX or AVX512-BF16 as PyTorch detects them at run time; on CUDA, a GPU that supports bf16.
"fp32" and "bf16" force one.
"""

from __future__ import annotations

import torch

PRECISIONS = ("auto", "fp32", "bf16")


def cpu_bf16_units() -> list[str]:
    """The bf16 matrix units of this CPU that PyTorch detects: a sublist of
    ["amx_bf16", "avx512_bf16"] (the /proc/cpuinfo flag names)."""
    units = []
    if torch.cpu._is_amx_tile_supported():
        units.append("amx_bf16")
    if torch.cpu._is_avx512_bf16_supported():
        units.append("avx512_bf16")
    return units


def fast_bf16(device: str | torch.device = "cpu") -> bool:
    """Whether bf16 autocast is the fast choice on this device."""
    dev = torch.device(device)
    if dev.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return bool(cpu_bf16_units())


def resolve_precision(precision: str, device: str | torch.device = "cpu") -> str:
    """"fp32" or "bf16" for a requested precision (one of PRECISIONS) on a device."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision == "auto":
        return "bf16" if fast_bf16(device) else "fp32"
    return precision


def describe_cpu() -> str:
    """One line naming the CPU's bf16 units, for reports ("amx_bf16 avx512_bf16" or "no
    bf16 matrix units")."""
    units = cpu_bf16_units()
    return " ".join(units) if units else "no bf16 matrix units"
