"""Typed config loading: unknown keys, wrong types and impossible values name the field."""

from dataclasses import dataclass, field

import pytest

from planning.config import check_positive, from_dict, load_yaml, to_dict


@dataclass
class Inner:
    speed: float = 0.3  # m/s
    names: tuple[str, ...] = ("a",)

    def __post_init__(self):
        check_positive(self, "speed")


@dataclass
class Outer:
    cells: int = 128  # tray type
    inner: Inner = field(default_factory=Inner)
    place: tuple[float, float, float] = (0.6, 0.0, 0.1)
    label: str | None = None


def test_defaults_and_values():
    c = from_dict(Outer, {"cells": 32, "inner": {"speed": 1}, "place": [1, 2, 3]})
    assert c.cells == 32 and c.inner.speed == 1.0 and isinstance(c.inner.speed, float)
    assert c.place == (1.0, 2.0, 3.0) and c.label is None
    assert from_dict(Outer, to_dict(c)) == c


@pytest.mark.parametrize(
    "data, message",
    [
        ({"cell": 3}, "cell: unknown key; allowed: cells, inner, label, place"),
        ({"cells": "many"}, "cells: expected an integer"),
        ({"cells": True}, "cells: expected an integer"),
        ({"inner": {"speed": -1.0}}, "inner.speed: must be > 0"),
        ({"inner": {"sped": 1.0}}, "inner.sped: unknown key"),
        ({"place": [1, 2]}, "place: expected 3 values"),
        ({"inner": 5}, "inner: expected a mapping"),
    ],
)
def test_errors_name_the_field(data, message):
    with pytest.raises(ValueError) as e:
        from_dict(Outer, data)
    assert str(e.value).startswith(message)


def test_yaml_errors_name_the_file(tmp_path):
    bad = tmp_path / "s.yaml"
    bad.write_text("cells: [1, 2\n")
    with pytest.raises(ValueError, match="s.yaml: not valid YAML"):
        load_yaml(Outer, bad)
    bad.write_text("inner:\n  speed: 0\n")
    with pytest.raises(ValueError, match=r"s.yaml: inner.speed: must be > 0"):
        load_yaml(Outer, bad)
