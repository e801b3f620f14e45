"""Typed loading of plain-data configs (dataclasses) from YAML-style dicts.

In the style of Drake's `ApplyCameraConfig` family: a config is a dataclass whose every field
has a default; `from_dict` fills it from a mapping and names the offending field of an unknown
key, a wrong type or an impossible value (`field: message`) in a one-line ValueError.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ValueError as e:
                errors.append(str(e))
        raise ValueError(errors[0] if errors else f"{where}: must not be null")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ValueError(f"{where}: expected a mapping of {tp.__name__} fields, got {value!r}")
        return from_dict(tp, value, prefix=f"{where}.")
    if origin in (tuple, list):
        if not isinstance(value, list | tuple):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ValueError(f"{where}: expected {len(args)} values, got {len(value)}")
            pairs = enumerate(zip(value, args, strict=True))
            items = [_coerce(v, a, f"{where}[{i}]") for i, (v, a) in pairs]
        else:
            item_tp = args[0] if args else Any
            items = [_coerce(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{where}: expected a mapping, got {value!r}")
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: Mapping[str, Any] | None, prefix: str = "") -> T:
    """Build dataclass `cls` from `data`; missing keys keep their defaults.

    Raises ValueError naming the field for an unknown key or a wrong type. The dataclass's own
    `__post_init__` validates values (and should name the field too)."""
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ValueError(f"{prefix.rstrip('.') or cls.__name__}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(
            f"{prefix}{unknown[0]}: unknown key; allowed: {', '.join(sorted(fields))}"
        )
    kwargs = {k: _coerce(v, hints[k], f"{prefix}{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ValueError as e:
        msg = str(e)
        raise ValueError(msg if msg.startswith(prefix) else f"{prefix}{msg}") from None


def to_dict(config: Any) -> dict:
    """Plain YAML/JSON-ready dict of a config dataclass (tuples become lists)."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        if hasattr(v, "tolist"):
            return v.tolist()
        return v

    return plain(config)


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Load a config dataclass from a YAML file (yaml.safe_load), errors naming the file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e.__class__.__name__})") from None
    try:
        return from_dict(cls, data)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def require(condition: bool, field: str, message: str) -> None:
    """Raise `ValueError("field: message")` unless condition holds (for __post_init__)."""
    if not condition:
        raise ValueError(f"{field}: {message}")


@functools.cache
def _choices(cls: type) -> dict[str, tuple]:
    """{field: its allowed values} of the fields of dataclass `cls` typed as a Literal."""
    hints = typing.get_type_hints(cls)
    return {f.name: typing.get_args(hints[f.name]) for f in dataclasses.fields(cls)
            if typing.get_origin(hints[f.name]) is typing.Literal}


def require_choices(config: Any) -> None:
    """Require every field of dataclass `config` typed as a Literal (a mode) to hold one of its
    values: `ValueError("field: must be one of a, b, got 'c'")` (for __post_init__)."""
    for name, allowed in _choices(type(config)).items():
        value = getattr(config, name)
        require(value in allowed, name,
                f"must be one of {', '.join(map(str, allowed))}, got {value!r}")


def check_positive(config: Any, names: str) -> None:
    """Require every listed field (space-separated names) of `config` to be > 0."""
    for name in names.split():
        value = getattr(config, name)
        require(value > 0, name, f"must be > 0, got {value}")
