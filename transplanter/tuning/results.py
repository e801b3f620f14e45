"""The results folder of a sweep: results.csv, sweep.json and the pick profiles.

DIR/results.csv holds one row per finished setting (its TUNABLE values, then METRIC_COLUMNS;
SI, mm in the _mm columns), rewritten atomically after each, so a rerun skips the settings it
holds; DIR/sweep.json says what was swept (tray type, seed, trays, modes, base scenario) and a
rerun with different ones is refused; DIR/profiles/<key>.npz holds one pick's executed profile
per setting.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from planning.atomic import write_text_atomic
from transplanter.tuning.grid import (
    SETTING_COLUMNS,
    TUNABLE,
    base_values,
    full_setting,
    setting_key,
)
from transplanter.tuning.metrics import METRIC_COLUMNS

RESULTS = "results.csv"
META = "sweep.json"
PROFILES = "profiles"


def _fmt(v: float) -> str:
    return "nan" if not math.isfinite(v) else format(float(v), ".10g")


def read_results(path: Path, motion) -> dict[tuple[float, ...], dict[str, float]]:
    """The rows of a results.csv keyed by setting_key (columns the file lacks take the values
    of `motion`, the sweep's scenario or MotionConfig: that axis was not swept then). Each row
    has every TUNABLE and METRIC column."""
    rows: dict[tuple[float, ...], dict[str, float]] = {}
    if not path.is_file():
        return rows
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        names = reader.fieldnames or ()
        missing = [c for c in SETTING_COLUMNS + METRIC_COLUMNS if c not in names]
        if missing:
            raise ValueError(f"{path}: not a tune results file (no column {missing[0]})")
        for line, raw in enumerate(reader, start=2):
            try:
                row = {k: float(v) for k, v in raw.items() if k in TUNABLE + METRIC_COLUMNS}
            except (TypeError, ValueError):
                raise ValueError(f"{path}: line {line} holds a non-number") from None
            full = full_setting(motion, {k: row[k] for k in TUNABLE if k in row})
            rows[setting_key(full)] = full | {k: row[k] for k in METRIC_COLUMNS}
    return rows


def write_results(path: Path, rows: Iterable[Mapping[str, float]], motion,
                  swept: Sequence[str] = ()) -> None:
    """Write the rows atomically: SETTING_COLUMNS, then every other TUNABLE setting (the
    per-cell approach, axis and head limits) that is `swept` or differs from `motion` (the
    sweep's scenario or MotionConfig) in some row (swept before), then METRIC_COLUMNS; rows
    sorted by setting."""
    rows = sorted(rows, key=lambda r: setting_key(r))
    base = base_values(motion)
    extra = [n for n in TUNABLE if n not in SETTING_COLUMNS and (
        n in swept or any(round(r[n], 12) != round(base[n], 12) for r in rows))]
    columns = list(SETTING_COLUMNS) + extra + list(METRIC_COLUMNS)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for r in rows:
        writer.writerow([_fmt(r[c]) for c in columns])
    write_text_atomic(path, buf.getvalue())


def sweep_meta(base, trays: int, seed: int) -> dict:
    """What a results folder holds a sweep of (sweep.json): tray type, seed, trays, modes and
    the base scenario (its seed left out: the trays' seeds are seed, seed + 1, ...)."""
    scenario = base.to_dict()
    scenario.pop("seed")
    return {"tray_type": base.world.tray_type, "seed": seed, "trays": trays,
            "perception": base.perception.mode, "verify": base.verify, "scenario": scenario}


def _first_difference(a: object, b: object, where: str = "") -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            d = _first_difference(a.get(k), b.get(k), f"{where}.{k}" if where else k)
            if d:
                return d
        return None
    return None if a == b else where or "value"


def _normalised(scenario: object) -> object:
    """A stored sweep's scenario read back through Scenario (seed left out, as sweep_meta
    writes it), so that a section or field added since, at its default, is no difference."""
    from transplanter.scenario import scenario_from_dict

    if not isinstance(scenario, dict):
        return scenario
    try:
        out = scenario_from_dict(scenario).to_dict()
    except ValueError:
        return scenario  # differs, and check_meta names where
    out.pop("seed")
    return out


def check_meta(out_dir: Path, meta: dict, results: str = RESULTS) -> None:
    """ValueError when out_dir already holds a sweep of other trays or another scenario (or a
    `results` file without the sweep's META)."""
    path = out_dir / META
    if not path.is_file():
        if (out_dir / results).exists():
            raise ValueError(f"{out_dir} holds a {results} without its {META}; use another --out")
        return
    try:
        old = json.loads(path.read_text())
    except json.JSONDecodeError:
        raise ValueError(f"{path}: not valid JSON; use another --out") from None
    for key in ("tray_type", "seed", "trays", "perception", "verify"):
        if old.get(key) != meta[key]:
            raise ValueError(f"{out_dir} holds a sweep with {key} = {old.get(key)}, not "
                             f"{meta[key]}; use another --out (or the same {key})")
    diff = _first_difference(json.loads(json.dumps(_normalised(old.get("scenario")))),
                             json.loads(json.dumps(meta["scenario"])))
    if diff:
        raise ValueError(f"{out_dir} holds a sweep of another scenario (scenario.{diff} "
                         f"differs); use another --out")


def profile_path(out_dir: str | Path, key: tuple[float, ...]) -> Path:
    """Where the pick profile of the setting with this setting_key is saved."""
    return Path(out_dir) / PROFILES / f"{_key_id(key)}.npz"


def _key_id(key: tuple[float, ...]) -> str:
    return hashlib.sha1(repr(key).encode()).hexdigest()[:12]


def load_profile(out_dir: str | Path, key: tuple[float, ...]) -> dict | None:
    """The saved pick profile of a setting (pick_profile's dict), or None."""
    path = profile_path(out_dir, key)
    if not path.is_file():
        return None
    with np.load(path) as d:
        return {k: (d[k] if d[k].ndim else float(d[k])) for k in d.files}
