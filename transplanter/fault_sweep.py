"""The fault sweep: the full system under one fault at a time, measured against the truth.

A fault grid (YAML) maps a fault of sim.faults.FaultConfig to the levels to run, in the
config's units:

    tray_offset: [0.002, 0.005, 0.010]      # m; a number is the size along x, [x, y] any offset
    tray_yaw_deg: [0.5, 1.0, 2.0]            # deg
    camera_rotation_deg: [0.5, 1.0]          # deg about the tray's x axis; [rx, ry, rz] any
    head_camera_translation: [0.0005, 0.001, 0.003]
    depth_noise: [0.0001, 0.0003]            # m
    light_intensity: [0.5, 2.0]

Each level runs the whole system (transplanter.system) with that one fault set, on the same
trays (seeds seed, seed + 1, ...), and so does the perfect machine (the baseline row). Per level
the sweep counts, over its trays: seedlings, picked, skipped, damaged (the damage audit of the
executed states against the true, moved and leaning, tray), false accepts (picks whose executed
grasp the truth verifier rejects, its margins included: the grasp moved from the frame the
machine believed the tray in to the frame it truly stood in, its tips at the height the
executed motion took them to), the closest any executed grasp
came to a leaf or stem, and trays stopped (registration refused them, with the reason).
DIR/faults.csv is rewritten after each level (a rerun skips the finished ones) and
DIR/faults.png plots damage and picks against each fault's level. `envelope` reads the rows:
per fault the largest level up to which no executed grasp damaged a seedling.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from planning.atomic import write_text_atomic
from sim.faults import FaultConfig

RESULTS = "faults.csv"
COLUMNS = ("fault", "level", "trays", "seedlings", "picked", "skipped", "damaged",
           "false_accepts", "stopped", "closest_mm", "registered_mm", "reason")
"""A row of faults.csv: the fault and its level (as written in the grid; "none" for the perfect
machine), the counts over its trays, the closest an executed grasp came to a leaf or stem by
the truth verifier (mm; its margin is the pick contract's leaf clearance, 0 or less is
contact), the largest tray shift registration measured (mm) and the first stop's reason (empty
when none stopped)."""

BASELINE = ("none", "0")
"""The (fault, level) of the perfect machine's row."""


def _vector_sizes() -> dict[str, int]:
    perfect = FaultConfig()
    return {f.name: len(getattr(perfect, f.name)) for f in fields(FaultConfig)
            if isinstance(getattr(perfect, f.name), tuple)}


FAULT_KEYS = tuple(f.name for f in fields(FaultConfig) if f.name != "seed")
"""Every fault a grid may sweep (sim.faults.FaultConfig's fields)."""

VECTOR_SIZES = _vector_sizes()
"""The vector-valued faults and their sizes (a number in a grid is the first component)."""

Level = float | tuple[float, ...]


@dataclass(frozen=True)
class FaultGrid:
    """The swept levels: fault name (one of FAULT_KEYS) -> its levels, in the file's order."""

    levels: dict[str, tuple[Level, ...]]

    def settings(self) -> list[tuple[str, Level]]:
        return [(name, level) for name, levels in self.levels.items() for level in levels]


def level_label(level: Level) -> str:
    """A level as the grid wrote it: 0.005, or [0.003, 0.004]."""
    if isinstance(level, tuple):
        return "[" + ", ".join(f"{v:g}" for v in level) + "]"
    return f"{level:g}"


def level_size(fault: str, level: Level) -> float:
    """The level as one number for a plot and the envelope: its norm for a vector."""
    return float(np.linalg.norm(level)) if isinstance(level, tuple) else float(level)


def fault_config(fault: str, level: Level, seed: int = 0) -> FaultConfig:
    """The FaultConfig with this one fault at this level (a number for a vector fault is its
    first component); ValueError naming the fault for a level FaultConfig refuses."""
    if fault not in FAULT_KEYS:
        raise ValueError(f"{fault!r} is not a fault; allowed: {', '.join(FAULT_KEYS)}")
    value: object = level
    if fault in VECTOR_SIZES:
        n = VECTOR_SIZES[fault]
        value = (float(level),) + (0.0,) * (n - 1) if not isinstance(level, tuple) else level
        if len(value) != n:
            raise ValueError(f"{fault}: {level_label(level)} must be a number or {n} numbers")
    elif isinstance(level, tuple):
        raise ValueError(f"{fault}: {level_label(level)} must be one number")
    try:
        return FaultConfig(seed=seed, **{fault: value})
    except ValueError as e:
        raise ValueError(f"{fault}: level {level_label(level)}: {e}") from None


def parse_fault_grid(data: object, where: str = "grid") -> FaultGrid:
    """A FaultGrid from a parsed YAML mapping {fault: [levels]}; ValueError naming the key (and
    listing the faults) for an unknown fault, an empty list, a non-number or a level the fault
    refuses."""
    allowed = ", ".join(FAULT_KEYS)
    if not isinstance(data, Mapping) or not data:
        raise ValueError(f"{where}: expected a mapping of fault -> list of levels, e.g. "
                         f"tray_offset: [0.002, 0.005]; faults: {allowed}")
    levels: dict[str, tuple[Level, ...]] = {}
    for name, values in data.items():
        if name not in FAULT_KEYS:
            raise ValueError(f"{where}: {name!r} is not a fault; allowed: {allowed}")
        if not isinstance(values, list) or not values:
            raise ValueError(f"{where}: {name}: expected a non-empty list of levels, got "
                             f"{values!r}")
        out: list[Level] = []
        for v in values:
            items = v if isinstance(v, list) else [v]
            if not items or any(isinstance(x, bool) or not isinstance(x, int | float)
                                or not math.isfinite(x) for x in items):
                raise ValueError(f"{where}: {name}: {v!r} is not a finite number or a list of "
                                 f"them")
            level: Level = tuple(float(x) for x in v) if isinstance(v, list) else float(v)
            try:
                fault_config(name, level)
            except ValueError as e:
                raise ValueError(f"{where}: {e}") from None
            if level not in out:
                out.append(level)
        levels[name] = tuple(out)
    return FaultGrid(levels)


def load_fault_grid(path: str | Path) -> FaultGrid:
    """Load a FaultGrid from a YAML file (errors as parse_fault_grid, naming the file)."""
    from transplanter.tuning.grid import read_grid_yaml

    return parse_fault_grid(read_grid_yaml(path, "fault -> list of levels"), str(path))


def with_fault(base, fault: str | None, level: Level | None):
    """The scenario `base` with one fault at one level (None: the perfect machine), the fault
    seed its tray's seed (so each tray draws its own noise)."""
    if fault is None:
        return base.with_overrides(faults=FaultConfig(seed=base.seed))
    return base.with_overrides(faults=fault_config(fault, level, seed=base.seed))


def tray_outcome(run) -> dict[str, float | str]:
    """One tray's counts (COLUMNS' numbers) from a TrayRun (its margin audit's executed
    grasps: transplanter.damage.margin_audit)."""
    false, closest = run.margin.false_accepts, run.margin.closest
    seedlings = sum(not r.empty for r in run.records)
    picked = sum(r.outcome == "picked" for r in run.records)
    reg = run.perception.registration
    return {"seedlings": seedlings, "picked": picked, "skipped": seedlings - picked,
            "damaged": len(run.damage), "false_accepts": false,
            "stopped": int(run.perception.stopped is not None),
            "closest_mm": 1e3 * closest,
            "registered_mm": 0.0 if reg is None or not math.isfinite(reg.offset)
            else 1e3 * reg.offset, "reason": run.perception.stopped or ""}


def run_fault(task: Mapping) -> dict:
    """Run one level on its trays: task = {"scenario": base scenario dict, "fault": name or
    None, "level": level or None, "seeds": [...]}. Returns the row (COLUMNS). Top-level so a
    process pool or Ray can ship it."""
    from transplanter.scenario import scenario_from_dict
    from transplanter.system import simulate

    base = scenario_from_dict(task["scenario"])
    level = task["level"]
    level = tuple(level) if isinstance(level, list) else level
    totals: dict[str, float | str] = {c: 0 for c in COLUMNS[3:-3]}
    registered, reason, closest = 0.0, "", math.inf
    for seed in task["seeds"]:
        run = simulate(with_fault(base.with_overrides(seed=int(seed)), task["fault"], level),
                       progress=False)
        out = tray_outcome(run)
        for c in totals:
            totals[c] += out[c]
        registered = max(registered, float(out["registered_mm"]))
        closest = min(closest, float(out["closest_mm"]))
        reason = reason or str(out["reason"])
    fault, label = (BASELINE if task["fault"] is None
                    else (task["fault"], level_label(level)))
    return {"fault": fault, "level": label, "trays": len(task["seeds"]), **totals,
            "closest_mm": round(closest, 3), "registered_mm": round(registered, 3),
            "reason": reason}


def read_rows(path: Path) -> dict[tuple[str, str], dict]:
    """The rows of a faults.csv, keyed by (fault, level label); {} when there is none."""
    if not path.is_file():
        return {}
    rows = {}
    with path.open(newline="") as fh:
        for r in csv.DictReader(fh):
            for c in COLUMNS[2:-1]:
                r[c] = float(r[c])
            rows[(r["fault"], r["level"])] = r
    return rows


def write_rows(path: Path, rows: Sequence[Mapping]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for r in rows:
        writer.writerow([f"{r[c]:g}" if isinstance(r[c], float) else r[c] for c in COLUMNS])
    write_text_atomic(path, buf.getvalue())


def sweep_faults(base, grid: FaultGrid, out_dir: str | Path, *, trays: int = 1, seed: int = 0,
                 workers: int = 1, executor: str = "local", address: str | None = None,
                 progress: bool = True, log: Callable[[str], None] | None = None
                 ) -> list[dict]:
    """Run the perfect machine and every level of the grid that out_dir does not hold yet on
    the trays seed, ..., seed + trays - 1 of `base`, writing out_dir/faults.csv after each and
    out_dir/faults.png at the end; the rows in grid order (the baseline first). ValueError for
    a folder of another sweep (transplanter.tuning.results.check_meta)."""
    from tqdm import tqdm

    from transplanter.tuning.executors import check_sweep, executor_map
    from transplanter.tuning.results import META, check_meta, sweep_meta

    check_sweep(executor, trays, workers)
    out_dir = Path(out_dir)
    meta = sweep_meta(base, trays, seed)
    check_meta(out_dir, meta, RESULTS)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / META, json.dumps(meta, indent=1) + "\n")
    rows = read_rows(out_dir / RESULTS)
    wanted = [(None, None)] + grid.settings()
    keys = [BASELINE if f is None else (f, level_label(v)) for f, v in wanted]
    scenario = base.to_dict()
    tasks = [{"scenario": scenario, "fault": f, "level": list(v) if isinstance(v, tuple) else v,
              "seeds": [seed + i for i in range(trays)]}
             for (f, v), key in zip(wanted, keys, strict=True) if key not in rows]
    if log is not None:
        log(f"{len(keys)} levels (the perfect machine's included): {len(keys) - len(tasks)} "
            f"finished before, {len(tasks)} to run on {trays} tray(s) each")
    bar = tqdm(total=len(keys), initial=len(keys) - len(tasks), unit="level", desc="faults",
               disable=not progress)
    for row in executor_map(tasks, executor, workers, address, run_fault):
        rows[(row["fault"], row["level"])] = row
        write_rows(out_dir / RESULTS, [rows[k] for k in keys if k in rows])
        bar.update(1)
    bar.close()
    ordered = [rows[k] for k in keys]
    plot_faults(ordered, out_dir / "faults.png", grid)
    return ordered


def envelope(rows: Sequence[Mapping], grid: FaultGrid) -> dict[str, dict]:
    """Per fault of the grid: `safe`, the largest level (as one number, level_size) up to which
    every level damaged nothing (None: not even the smallest); `picked` the pick rate there;
    `beyond`, what the next level did ("damaged N of M"), or "stopped at the largest level"
    when the machine noticed, or None."""
    by_key = {(r["fault"], r["level"]): r for r in rows}
    out = {}
    for fault, levels in grid.levels.items():
        ordered = sorted(levels, key=lambda v: level_size(fault, v))
        safe, picked, beyond = None, None, None
        for level in ordered:
            r = by_key.get((fault, level_label(level)))
            if r is None:
                break
            if r["damaged"] > 0:
                beyond = f"damaged {int(r['damaged'])} of {int(r['seedlings'])}"
                break
            safe = level_size(fault, level)
            picked = r["picked"] / max(r["seedlings"], 1)
            beyond = None
        if beyond is None and safe is not None:
            r = by_key[(fault, level_label(ordered[-1]))]
            if r["stopped"]:
                beyond = "stopped at the largest level"
        out[fault] = {"safe": safe, "picked": picked, "beyond": beyond}
    return out


def format_rows(rows: Sequence[Mapping]) -> str:
    """The sweep as a text table (percentages of the seedlings)."""
    head = (f"{'fault':26s} {'level':>16s} {'picked':>8s} {'skipped':>8s} {'damaged':>8s} "
            f"{'false acc.':>10s} {'closest mm':>10s} {'stopped':>8s} {'reg. mm':>8s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        n = max(r["seedlings"], 1)
        lines.append(f"{r['fault']:26s} {r['level']:>16s} {100 * r['picked'] / n:7.1f}% "
                     f"{100 * r['skipped'] / n:7.1f}% {int(r['damaged']):8d} "
                     f"{int(r['false_accepts']):10d} {r['closest_mm']:10.2f} "
                     f"{int(r['stopped']):4d}/{int(r['trays']):<3d} "
                     f"{r['registered_mm']:8.2f}")
    reasons = {r["reason"] for r in rows if r["reason"]}
    lines += [f"stopped: {why}" for why in sorted(reasons)]
    return "\n".join(lines)


def plot_faults(rows: Sequence[Mapping], path: Path, grid: FaultGrid) -> None:
    """One panel per fault: picked and damaged (% of seedlings) against its level, stopped
    trays marked; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planning.atomic import atomic_path

    by_key = {(r["fault"], r["level"]): r for r in rows}
    base = by_key.get(BASELINE)
    names = list(grid.levels)
    cols = min(3, len(names))
    nrows = -(-len(names) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.2 * nrows), squeeze=False)
    for ax, fault in zip(axes.flat, names, strict=False):
        perfect = getattr(FaultConfig(), fault)  # the perfect machine's level of this fault
        pts = [(level_size(fault, perfect), base)] if base is not None else []
        pts += [(level_size(fault, v), by_key.get((fault, level_label(v))))
                for v in grid.levels[fault]]
        pts = sorted((x, r) for x, r in pts if r is not None)
        x = [p[0] for p in pts]
        n = [max(p[1]["seedlings"], 1) for p in pts]
        ax.plot(x, [100 * p[1]["picked"] / k for p, k in zip(pts, n, strict=True)], "o-",
                label="picked")
        ax.plot(x, [100 * p[1]["damaged"] / k for p, k in zip(pts, n, strict=True)], "s-",
                color="tab:red", label="damaged")
        for xi, (_, r) in zip(x, pts, strict=True):
            if r["stopped"]:
                ax.axvline(xi, color="0.6", ls=":", lw=1)
                ax.annotate("stopped", (xi, 50), rotation=90, fontsize=7, color="0.4")
        ax.set_title(fault, fontsize=9)
        ax.set_ylim(-3, 103)
        ax.set_ylabel("% of seedlings")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
