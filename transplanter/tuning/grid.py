"""The tuning grid: which approach settings a sweep runs, and a setting's identity.

A grid (YAML: a setting name -> a list of values, SI units) names values of the fast descent
speed `v1`, the slow speed `v2`, the switch height `e_height` of point E above the canopy top, the
per-cell approach `fast_clearance` (a grasp verified at least this far from every leaf and stem
descends at V1 down to e_height above the substrate; 0: never), any axis limit of
planning.motion.MotionConfig by its field name (`z_acceleration`, `z_jerk`, ...) and the head's
rail and trim-stage limits by their planning.head.HeadConfig names (`rail_velocity`,
`trim_acceleration`, ...), its `flying_speed` past its camera stops and its camera carriage's
`carriage_gap` (they move nothing on a one-gripper machine); TUNABLE lists them. The
sweep is the product of the lists, plus the base scenario's own setting (the defaults). A
setting is a {name: value} mapping applied to a scenario's MotionConfig and HeadConfig; its key
(setting_key) is its full TUNABLE tuple.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import yaml

from planning.head import HeadConfig

SETTING_COLUMNS = ("v1", "v2", "e_height")
"""The approach settings every results row names (m/s, m/s, m)."""

AXIS_LIMITS = tuple(f"{axis}_{kind}" for axis in ("x", "y", "z", "phi", "finger")
                    for kind in ("velocity", "acceleration", "jerk"))
"""MotionConfig's per-axis limit fields (SI: m/s, m/s^2, m/s^3; rad/s... for phi)."""

HEAD_LIMITS = tuple(f"{axis}_{kind}" for axis in ("rail", "trim")
                    for kind in ("velocity", "acceleration", "jerk")) + ("flying_speed",
                                                                         "carriage_gap")
"""HeadConfig's rail (pitch change) and trim-stage limit fields (SI: m/s, m/s^2, m/s^3), the
carriage's speed past its camera stops (m/s) and the least distance its camera carriage keeps
from it (m)."""

TUNABLE = SETTING_COLUMNS + ("fast_clearance",) + AXIS_LIMITS + HEAD_LIMITS
"""Every setting name a grid may sweep."""

ZERO_ALLOWED = ("fast_clearance", "flying_speed")
"""The settings for which 0 is a value (it switches the per-cell approach off; the head stops
for its cameras)."""


@dataclass(frozen=True)
class Grid:
    """The swept values: setting name (one of TUNABLE) -> its values, in the file's order."""

    axes: dict[str, tuple[float, ...]]

    def settings(self) -> list[dict[str, float]]:
        """The product of the axes: one {name: value} per combination (last axis fastest)."""
        names = list(self.axes)
        return [dict(zip(names, combo, strict=True))
                for combo in itertools.product(*(self.axes[n] for n in names))]


def _allowed() -> str:
    return ", ".join(TUNABLE)


def parse_grid(data: object, where: str = "grid") -> Grid:
    """A Grid from a parsed YAML mapping {name: [values]}. Raises ValueError naming the key and
    listing the allowed names for an unknown name, an empty list, a non-number or a value <= 0,
    and for an empty or non-mapping document."""
    if data is None or (isinstance(data, Mapping) and not data):
        raise ValueError(f"{where}: empty; map a setting name to a list of values, "
                         f"e.g. v2: [0.05, 0.1]; allowed names: {_allowed()}")
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a mapping of setting name -> list of values, got "
                         f"{type(data).__name__}; allowed names: {_allowed()}")
    axes: dict[str, tuple[float, ...]] = {}
    for name, values in data.items():
        if name not in TUNABLE:
            raise ValueError(f"{where}: {name!r} is not a setting; allowed: {_allowed()}")
        if not isinstance(values, list | tuple) or not values:
            raise ValueError(f"{where}: {name}: expected a non-empty list of numbers, got "
                             f"{values!r}; allowed names: {_allowed()}")
        out: list[float] = []
        for v in values:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{where}: {name}: {v!r} is not a finite number (SI units)")
            if v < 0 or (v == 0 and name not in ZERO_ALLOWED):
                bound = ">= 0 (0: off)" if name in ZERO_ALLOWED else "> 0"
                raise ValueError(f"{where}: {name}: {v!r} must be {bound} (SI units)")
            if float(v) not in out:  # a repeated value is the same setting
                out.append(float(v))
        axes[name] = tuple(out)
    return Grid(axes)


def read_grid_yaml(path: str | Path, expected: str) -> object:
    """The parsed YAML of a sweep's grid file (yaml.safe_load); ValueError naming the file for
    a missing file or invalid YAML, saying that a mapping of `expected` was wanted."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"grid file {path} not found")
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e.__class__.__name__}); expected a mapping "
                         f"of {expected}") from None


def load_grid(path: str | Path) -> Grid:
    """Load a Grid from a YAML file (errors as parse_grid, naming the file)."""
    data = read_grid_yaml(path, f"setting name -> list of values; allowed names: {_allowed()}")
    return parse_grid(data, str(path))


# -- settings and their keys ----------------------------------------------------------------


def apply_setting(scenario, setting: Mapping[str, float]):
    """The scenario with the setting's MotionConfig and HeadConfig fields replaced (validated as
    a YAML scenario: ValueError naming the field, e.g. `motion.v2: must not exceed v1 = ...`)."""
    head = {k: float(v) for k, v in setting.items() if k in HEAD_LIMITS}
    motion = {k: float(v) for k, v in setting.items() if k not in HEAD_LIMITS}
    return scenario.with_overrides(motion=motion, **({"head": head} if head else {}))


def base_values(base) -> dict[str, float]:
    """Every TUNABLE value of `base`: a scenario's (its motion's and head's) or a MotionConfig's
    (the head's defaults)."""
    motion, head = (base.motion, base.head) if hasattr(base, "motion") else (base, HeadConfig())
    return {name: float(getattr(head if name in HEAD_LIMITS else motion, name))
            for name in TUNABLE}


def full_setting(base, setting: Mapping[str, float]) -> dict[str, float]:
    """Every TUNABLE value of `base` (a scenario or a MotionConfig, base_values) with the
    setting's values applied."""
    return base_values(base) | {k: float(v) for k, v in setting.items()}


def setting_key(full: Mapping[str, float]) -> tuple[float, ...]:
    """The identity of a setting: its TUNABLE values (rounded to 1e-12 of their unit)."""
    return tuple(round(float(full[name]), 12) for name in TUNABLE)


def setting_label(setting: Mapping[str, float]) -> str:
    """A short human-readable name: v1 and v2 in m/s, e_height in mm, other limits in SI."""
    parts = []
    for name in TUNABLE:
        if name not in setting:
            continue
        v = setting[name]
        parts.append(f"{name} {1e3 * v:g} mm" if name == "e_height" else f"{name} {v:g}")
    return ", ".join(parts)
