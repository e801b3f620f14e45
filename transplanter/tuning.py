"""Approach-speed tuning: sweep the approach settings over the full system and recommend one.

A grid (YAML: a setting name -> a list of values, SI units) names values of the fast descent
speed `v1`, the slow speed `v2`, the switch height `e_height` of point E above the canopy top,
and any axis limit of planning.motion.MotionConfig by its field name (`z_acceleration`,
`z_jerk`, ...; TUNABLE lists them). The sweep is the product of the lists, plus the base
scenario's own setting (the defaults), so that every recommendation is compared with them. A
combination MotionConfig refuses (v2 above v1, v1 above z_velocity, ...) is reported and left out.

Every setting runs the full system (transplanter.system.simulate: PD-tracked gantry, so the
executed states deviate from the plan) on the same trays (seeds seed, seed + 1, ...), and these
metrics are measured from the EXECUTED gantry states (the audit log of every `audit_period`):

* cycle_time_s: mean pick cycle time (s) of the picks; seedlings_per_hour: picked seedlings per
  hour of picking (the report's definition, pooled over the trays), for one gripper head;
* max_lateral_mm: the largest horizontal distance of the TCP (the finger-tip centre) from the
  planned grasp point while the tips are below the picked cell's canopy top (the descent
  through the canopy, the grip and the lift out of it): overshoot of the travel or a swinging
  axis shows here;
* entry_speed_m_s: the largest TCP downward speed when the tips cross the substrate surface
  (interpolated between samples): what hits the plug;
* min_clearance_mm: the smallest FCL distance of the executed finger blades and palm to any leaf
  of the tray (planning.verifier.GraspVerifier.pose_clearance on the ground-truth meshes)
  over every approach (from a pick's start until the tips reach the bottom of the descent; the
  closing stroke that follows is not an approach setting's doing), capped at CLEARANCE_RANGE;
  negative is a penetration;
* damage_rate, success_rate: from transplanter.report (damaged / non-empty, picked / non-empty).

`sweep(...)` runs the settings on a local process pool or a Ray cluster (Ray is an optional
extra, imported only there; a remote cluster's nodes need this package installed), writes
DIR/results.csv atomically after each finished setting (rows keyed by the setting values, so a
rerun skips them) and DIR/sweep.json (what was swept: tray type, seed, trays, base scenario; a
rerun with different ones is refused). `recommend(...)` chooses the fastest admissible setting;
`plot_pareto` and `plot_profile` draw DIR/pareto.png and DIR/profile.png.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from planning.atomic import atomic_path, write_text_atomic
from planning.motion import MotionConfig

SETTING_COLUMNS = ("v1", "v2", "e_height")
"""The approach settings every results row names (m/s, m/s, m)."""

AXIS_LIMITS = tuple(f"{axis}_{kind}" for axis in ("x", "y", "z", "phi", "finger")
                    for kind in ("velocity", "acceleration", "jerk"))
"""MotionConfig's per-axis limit fields (SI: m/s, m/s^2, m/s^3; rad/s... for phi)."""

TUNABLE = SETTING_COLUMNS + AXIS_LIMITS
"""Every setting name a grid may sweep."""

METRIC_COLUMNS = ("cycle_time_s", "seedlings_per_hour", "max_lateral_mm", "entry_speed_m_s",
                  "min_clearance_mm", "damage_rate", "success_rate")
"""The measured columns of a results row (see the module docstring)."""

CLEARANCE_RANGE = 0.010
"""Leaf clearances (m) are exact up to this and read as this beyond ("at least 10 mm")."""

COMMERCIAL_PICK_TIME_S = 2.5
"""Time per pick of one gripper of the fastest commercial lines (Visser Pic-O-Mat: 35,000
plants/h with 24 grippers)."""

DEFAULT_MAX_ENTRY_SPEED = 0.1
"""Default limit (m/s) of the finger speed entering the substrate: twice the default slow speed
V2 = 0.05 m/s. The slow approach exists so the blades part the loose peat of the plug rather
than ram it (a fast blade compacts and cracks the plug and jolts the root ball); the limit is an
engineering guard against the gantry still moving at its fast speed at the surface, configurable
(--max-entry-speed), not a measured property of the substrate."""

DEFAULT_MIN_CLEARANCE_MARGIN = 0.0004
"""Default least executed leaf clearance (m) of a recommended setting. The verifier plans every
approach at least 0.5 mm from any leaf (planning.verifier.VerifierConfig.leaf_clearance), so
every pick's clearance is set by its grasp far more than by the speed; a recommended setting may
lose at most 0.1 mm of those 0.5 mm to the executed motion's tracking error."""

SPEED_TOL = 1e-6
"""m/s: an entry speed this close above the limit meets it (a V2 equal to the limit is executed
within about 1e-9 m/s of it)."""

RESULTS = "results.csv"
META = "sweep.json"
PROFILES = "profiles"


# -- the grid -------------------------------------------------------------------------------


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
            if v <= 0:
                raise ValueError(f"{where}: {name}: {v!r} must be > 0 (SI units)")
            if float(v) not in out:  # a repeated value is the same setting
                out.append(float(v))
        axes[name] = tuple(out)
    return Grid(axes)


def load_grid(path: str | Path) -> Grid:
    """Load a Grid from a YAML file (errors as parse_grid, naming the file)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"grid file {path} not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e.__class__.__name__}); expected a mapping "
                         f"of setting name -> list of values; allowed names: {_allowed()}"
                         ) from None
    return parse_grid(data, str(path))


# -- settings and their keys ----------------------------------------------------------------


def apply_setting(scenario, setting: Mapping[str, float]):
    """The scenario with the setting's MotionConfig fields replaced (validated as a YAML
    scenario: ValueError naming the field, e.g. `motion.v2: must not exceed v1 = ...`)."""
    from transplanter.scenario import scenario_from_dict

    data = scenario.to_dict()
    data["motion"].update({k: float(v) for k, v in setting.items()})
    return scenario_from_dict(data)


def full_setting(motion: MotionConfig, setting: Mapping[str, float]) -> dict[str, float]:
    """Every TUNABLE value of `motion` with the setting's values applied."""
    out = {name: float(getattr(motion, name)) for name in TUNABLE}
    out.update({k: float(v) for k, v in setting.items()})
    return out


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


def _key_id(key: tuple[float, ...]) -> str:
    return hashlib.sha1(repr(key).encode()).hexdigest()[:12]


# -- metrics of one executed tray -----------------------------------------------------------


@dataclass(frozen=True)
class PickMetrics:
    """Executed-state metrics of one pick (SI): cell (row, col); max_lateral (m), entry_speed
    (m/s, downward), min_clearance (m, capped at CLEARANCE_RANGE) as in the module docstring;
    cycle_time (s, the planned cycle the planner waits for)."""

    cell: tuple[int, int]
    max_lateral: float
    entry_speed: float
    min_clearance: float
    cycle_time: float


@dataclass(frozen=True)
class TrayMetrics:
    """The picks' metrics of one tray and its report counts."""

    picks: tuple[PickMetrics, ...]
    planted: int
    picked: int
    damaged: int
    span_s: float  # from the first pick's start to the last pick's end (s)


def _first_run(mask: np.ndarray) -> slice:
    """The first contiguous run of True in mask (an empty slice when there is none)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return slice(0, 0)
    start = idx[0]
    gaps = np.flatnonzero(~mask[start:])
    return slice(start, start + (gaps[0] if gaps.size else mask.size - start))


def _entry_speed(z: np.ndarray, vz: np.ndarray, surface: float) -> float:
    """|vz| (m/s) at the first downward crossing of z = surface, interpolated (nan if none)."""
    below = z < surface
    cross = np.flatnonzero(~below[:-1] & below[1:])
    if cross.size == 0:
        return math.nan
    i = cross[0]
    s = (z[i] - surface) / (z[i] - z[i + 1])
    return float(abs(vz[i] + s * (vz[i + 1] - vz[i])))


BOTTOM_TOL = 1e-4
"""m: the tips are at the bottom of the descent within this of its lowest executed height."""

CLEARANCE_STRIDE = 8
"""min_leaf_clearance evaluates every this many samples first, then only those a bound allows
to be closer than the minimum found."""


def _motion_bound(q: np.ndarray, i: np.ndarray, j: np.ndarray, reach: float) -> np.ndarray:
    """An upper bound (m) on how far any point of the gripper moves between states q[i] and q[j]
    (tray-frame joint vectors): the TCP's displacement, the rotation about the vertical through
    the TCP times the farthest point's radius `reach`, and the larger finger joint change."""
    d = q[j] - q[i]
    return (np.linalg.norm(d[:, :3], axis=1) + reach * np.abs(d[:, 3])
            + np.abs(d[:, 4:6]).max(axis=1))


def min_leaf_clearance(verifier, q_T: np.ndarray, stride: int = CLEARANCE_STRIDE) -> float:
    """The smallest signed leaf clearance (m, capped at the verifier's clearance_range) of the
    gripper over the states q_T (N, 6): TCP x, y, z in the TRAY frame, wrist angle, the finger
    joints (the opening is their sum), each by GraspVerifier.pose_clearance.

    Exact, and cheaper than every sample: a clearance changes by no more than the gripper
    moves (a distance to fixed meshes is 1-Lipschitz in a rigid motion; so is the verifier's
    penetration depth, up to its clipping of triangles), so after every `stride`-th sample a
    sample j is evaluated only when the bound d_i - motion(i, j) from its evaluated neighbours
    i falls below the smallest clearance found so far; every skipped sample is provably no
    closer than the result."""
    cap = verifier.config.clearance_range
    n = len(q_T)
    if n == 0:
        return cap
    g = verifier.gripper
    max_w = float(q_T[:, 4:6].sum(axis=1).max())
    reach = max(math.hypot(0.5 * max_w + g.finger_thickness, 0.5 * g.finger_width),
                math.hypot(0.5 * g.palm_size[0], 0.5 * g.palm_size[1]))

    def at(k: int) -> float:
        q = q_T[k]
        d = verifier.pose_clearance(q[0], q[1], q[2], q[3], q[4] + q[5],
                                    kinds=("leaf",))["leaf"].distance
        return min(d, cap)

    coarse = np.unique(np.r_[np.arange(0, n, stride), n - 1])
    d = {int(k): at(int(k)) for k in coarse}
    best = min(d.values())
    rest = np.setdiff1d(np.arange(n), coarse)
    if rest.size:
        pos = np.searchsorted(coarse, rest)
        prev, nxt = coarse[pos - 1], coarse[np.minimum(pos, coarse.size - 1)]
        dc = np.array([d[int(k)] for k in coarse])
        lower = np.maximum(dc[pos - 1] - _motion_bound(q_T, prev, rest, reach),
                           dc[np.minimum(pos, coarse.size - 1)]
                           - _motion_bound(q_T, nxt, rest, reach))
        for k in rest[np.argsort(lower)]:  # the likeliest minima first: best falls fastest
            if lower[np.searchsorted(rest, k)] >= best:
                break
            best = min(best, at(int(k)))
    return float(best)


def pick_metrics(run, record, verifier) -> PickMetrics:
    """The executed-state metrics of one picked CellRecord of a TrayRun (run.times, run.states:
    TCP x, y, z in the world, wrist angle, the finger joints, then velocities). `verifier`: a
    GraspVerifier over the run's ground truth (clearance_range CLEARANCE_RANGE)."""
    p_WT = np.asarray(run.scenario.world.p_WT, dtype=float)
    cell = run.world.cell(record.row, record.col)
    t, x = run.times, run.states
    window = (t >= record.t_start) & (t < record.t_release)
    i0 = int(np.argmax(window))
    tw, xw = t[window], x[window]
    canopy_W = p_WT[2] + float(cell.canopy_top_z)
    dip = _first_run(xw[:, 2] < canopy_W)
    goal = p_WT[:2] + np.array([record.grasp.x, record.grasp.y])
    lateral = np.hypot(xw[dip, 0] - goal[0], xw[dip, 1] - goal[1])
    max_lateral = float(lateral.max()) if lateral.size else 0.0
    before_lift = tw < record.t_lift
    entry = _entry_speed(xw[before_lift, 2], xw[before_lift, 8],
                         p_WT[2] + float(cell.substrate_z))
    # The approach ends where the tips first reach the bottom of the descent: the closing
    # stroke there is the verifier's closing check (planned 0.1 mm from leaves), which the
    # approach settings do not move.
    z = xw[before_lift, 2]
    bottom = int(np.argmax(z <= z.min() + BOTTOM_TOL))
    approach = np.arange(len(tw)) <= bottom
    # Only samples whose tips are low enough to come within range of a leaf need FCL.
    highest = max(c.canopy_top_z for c in run.world.cells if c.canopy_top_z is not None)
    near = approach & (xw[:, 2] < p_WT[2] + highest + CLEARANCE_RANGE)
    q_T = x[i0 + np.flatnonzero(near), :6].copy()
    q_T[:, :3] -= p_WT
    clearance = min_leaf_clearance(verifier, q_T)
    return PickMetrics((record.row, record.col), max_lateral, entry, float(clearance),
                       float(record.cycle_time))


def tray_metrics(run) -> TrayMetrics:
    """The metrics of every pick of a TrayRun (transplanter.system) and its counts."""
    from planning.verifier import GraspVerifier, VerifierConfig
    from transplanter.report import build_report

    verifier = GraspVerifier(run.world, config=VerifierConfig(clearance_range=CLEARANCE_RANGE))
    picks = tuple(pick_metrics(run, r, verifier) for r in run.records if r.outcome == "picked")
    summary = build_report(run)["summary"]
    executed = [r for r in run.records if r.t_start is not None]
    span = (max(r.t_end for r in executed) - min(r.t_start for r in executed)) if executed else 0
    return TrayMetrics(picks, summary["cells"] - summary["empty"], summary["picked"],
                       summary["damaged"], float(span))


def aggregate(trays: Sequence[TrayMetrics]) -> dict[str, float]:
    """One results row's metrics (METRIC_COLUMNS; mm in the _mm columns) pooled over trays:
    cycle time the mean over all picks, seedlings per hour all picks over all picking time, the
    lateral deviation and entry speed the worst, the clearance the smallest, the rates pooled."""
    picks = [p for t in trays for p in t.picks]
    planted = sum(t.planted for t in trays)
    span = sum(t.span_s for t in trays)
    nan = math.nan
    entries = [p.entry_speed for p in picks if math.isfinite(p.entry_speed)]
    return {
        "cycle_time_s": float(np.mean([p.cycle_time for p in picks])) if picks else nan,
        "seedlings_per_hour": 3600.0 * sum(t.picked for t in trays) / span if span > 0 else 0.0,
        "max_lateral_mm": 1e3 * max(p.max_lateral for p in picks) if picks else nan,
        "entry_speed_m_s": max(entries) if entries else nan,
        "min_clearance_mm": 1e3 * min(p.min_clearance for p in picks) if picks else nan,
        "damage_rate": sum(t.damaged for t in trays) / planted if planted else 0.0,
        "success_rate": sum(t.picked for t in trays) / planted if planted else 0.0,
    }


def pick_profile(run, record) -> dict[str, np.ndarray | float]:
    """The executed TCP height and vertical speed over one pick, for profile.png: t (s from the
    pick's start), z (m, world), vz (m/s), and the marks (world heights m, speeds m/s): z_e (point
    E), canopy_top, substrate, v1, v2."""
    p_WT = np.asarray(run.scenario.world.p_WT, dtype=float)
    cell = run.world.cell(record.row, record.col)
    m = (run.times >= record.t_start) & (run.times <= record.t_end)
    motion = run.scenario.motion
    canopy = p_WT[2] + float(cell.canopy_top_z)
    return {"t": run.times[m] - record.t_start, "z": run.states[m, 2], "vz": run.states[m, 8],
            "z_e": canopy + motion.e_height, "canopy_top": canopy,
            "substrate": p_WT[2] + float(cell.substrate_z), "v1": motion.v1, "v2": motion.v2}


# -- one setting (a picklable task for a process pool or Ray) ------------------------------


def run_setting(task: Mapping) -> dict:
    """Run one setting on its trays: task = {"scenario": base scenario dict, "setting": {name:
    value}, "seeds": [seed, ...]}. Returns {"setting", "metrics" (aggregate), "profile" (of the
    second pick of the first tray, or its only one, or None)}. Top-level so a process pool or
    Ray can ship it."""
    from transplanter.scenario import scenario_from_dict
    from transplanter.system import simulate

    base = apply_setting(scenario_from_dict(task["scenario"]), task["setting"])
    trays, profile = [], None
    for seed in task["seeds"]:
        run = simulate(base.with_overrides(seed=int(seed)), progress=False)
        trays.append(tray_metrics(run))
        if profile is None:
            # The second pick: the first starts from the park pose, the others (steady state)
            # from the previous release.
            picked = [r for r in run.records if r.outcome == "picked"]
            profile = pick_profile(run, picked[min(1, len(picked) - 1)]) if picked else None
    return {"setting": dict(task["setting"]), "metrics": aggregate(trays), "profile": profile}


# -- the results folder ---------------------------------------------------------------------


def _fmt(v: float) -> str:
    return "nan" if not math.isfinite(v) else format(float(v), ".10g")


def read_results(path: Path, motion: MotionConfig) -> dict[tuple[float, ...], dict[str, float]]:
    """The rows of a results.csv keyed by setting_key (columns the file lacks take `motion`'s
    values: that axis was not swept then). Each row has every TUNABLE and METRIC column."""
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


def write_results(path: Path, rows: Iterable[Mapping[str, float]], motion: MotionConfig,
                  swept: Sequence[str] = ()) -> None:
    """Write the rows atomically: SETTING_COLUMNS, then every axis limit that is `swept` or
    differs from `motion` in some row (swept before), then METRIC_COLUMNS; rows sorted by
    setting."""
    rows = sorted(rows, key=lambda r: setting_key(r))
    extra = [n for n in AXIS_LIMITS if n in swept
             or any(round(r[n], 12) != round(getattr(motion, n), 12) for r in rows)]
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


def check_meta(out_dir: Path, meta: dict) -> None:
    """ValueError when out_dir already holds a sweep of other trays or another scenario."""
    path = out_dir / META
    if not path.is_file():
        if (out_dir / RESULTS).exists():
            raise ValueError(f"{out_dir} holds a {RESULTS} without its {META}; use another --out")
        return
    try:
        old = json.loads(path.read_text())
    except json.JSONDecodeError:
        raise ValueError(f"{path}: not valid JSON; use another --out") from None
    for key in ("tray_type", "seed", "trays", "perception", "verify"):
        if old.get(key) != meta[key]:
            raise ValueError(f"{out_dir} holds a sweep with {key} = {old.get(key)}, not "
                             f"{meta[key]}; use another --out (or the same {key})")
    diff = _first_difference(json.loads(json.dumps(old.get("scenario"))),
                             json.loads(json.dumps(meta["scenario"])))
    if diff:
        raise ValueError(f"{out_dir} holds a sweep of another scenario (scenario.{diff} "
                         f"differs); use another --out")


# -- the sweep ------------------------------------------------------------------------------


EXECUTORS = ("local", "ray")


@dataclass
class SweepResult:
    """The finished sweep: every row (TUNABLE + METRIC columns) of the folder keyed by
    setting_key, the keys run now (the others were found finished), the settings MotionConfig
    refused ({label: error}), and the default setting's key."""

    rows: dict[tuple[float, ...], dict[str, float]]
    ran: list[tuple[float, ...]]
    refused: dict[str, str]
    default_key: tuple[float, ...]
    swept: tuple[str, ...] = field(default=())


def _executor_map(tasks: list[dict], executor: str, workers: int, address: str | None
                  ) -> Iterable[dict]:
    """Yield run_setting's result of every task as each finishes."""
    if executor == "ray":
        try:
            import ray
        except ImportError:
            raise ValueError("--executor ray needs Ray, an optional extra: pip install ray "
                             "(or the project's [ray] extra)") from None
        if not ray.is_initialized():
            if address is None:
                ray.init(num_cpus=workers, include_dashboard=False)
            else:
                ray.init(address=address)
        remote = ray.remote(num_cpus=1)(run_setting)
        pending = [remote.remote(t) for t in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    elif workers <= 1:
        for t in tasks:
            yield run_setting(t)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # spawn, not fork: Drake and VTK hold threads and GL state a fork would copy broken.
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            for fut in as_completed([ex.submit(run_setting, t) for t in tasks]):
                yield fut.result()


def sweep(base, grid: Grid, out_dir: str | Path, *, trays: int = 1, seed: int = 0,
          workers: int = 1, executor: str = "local", address: str | None = None,
          progress: bool = True, log: Callable[[str], None] | None = None) -> SweepResult:
    """Run every setting of the grid (and the base scenario's own) that out_dir does not hold
    yet on the trays seed, seed + 1, ..., seed + trays - 1 of the base scenario, writing
    out_dir/results.csv after each and a profile per setting (out_dir/profiles/*.npz).
    ValueError for a folder of another sweep, an unknown executor, or no runnable setting."""
    from tqdm import tqdm

    if executor not in EXECUTORS:
        raise ValueError(f"executor {executor!r}: allowed {', '.join(EXECUTORS)}")
    if trays < 1 or workers < 1:
        raise ValueError(f"trays and workers must be >= 1, got {trays} and {workers}")
    out_dir = Path(out_dir)
    meta = sweep_meta(base, trays, seed)
    check_meta(out_dir, meta)
    motion = base.motion
    settings, refused = [], {}
    default_key = setting_key(full_setting(motion, {}))
    for s in grid.settings() + [{}]:
        try:
            apply_setting(base, s)
        except ValueError as e:
            refused[setting_label(s)] = str(e)
            continue
        settings.append(s)
    if not any(s for s in settings):
        first = next(iter(refused.items()), None)
        raise ValueError("no setting of the grid is a valid motion"
                         + (f" ({first[0]}: {first[1]})" if first else ""))
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / META, json.dumps(meta, indent=1) + "\n")
    rows = read_results(out_dir / RESULTS, motion)
    todo: dict[tuple[float, ...], dict] = {}
    for s in settings:
        key = setting_key(full_setting(motion, s))
        if key not in rows and key not in todo:
            todo[key] = s
    total = len({setting_key(full_setting(motion, s)) for s in settings})
    if log is not None:
        log(f"{total} settings: {total - len(todo)} finished before, {len(todo)} to run"
            + (f"; {len(refused)} refused by MotionConfig" if refused else ""))
    scenario = base.to_dict()
    tasks = [{"scenario": scenario, "setting": s, "seeds": [seed + i for i in range(trays)]}
             for s in todo.values()]
    ran = []
    bar = tqdm(total=total, initial=total - len(todo), unit="setting", desc="tuning",
               disable=not progress)
    for result in _executor_map(tasks, executor, workers, address):
        full = full_setting(motion, result["setting"])
        key = setting_key(full)
        rows[key] = full | result["metrics"]
        ran.append(key)
        if result["profile"] is not None:
            (out_dir / PROFILES).mkdir(exist_ok=True)
            with atomic_path(out_dir / PROFILES / f"{_key_id(key)}.npz") as tmp:
                np.savez(tmp, **result["profile"])
        write_results(out_dir / RESULTS, rows.values(), motion, tuple(grid.axes))
        bar.update(1)
    bar.close()
    return SweepResult(rows, ran, refused, default_key, tuple(grid.axes))


def load_profile(out_dir: str | Path, key: tuple[float, ...]) -> dict | None:
    """The saved pick profile of a setting (pick_profile's dict), or None."""
    path = Path(out_dir) / PROFILES / f"{_key_id(key)}.npz"
    if not path.is_file():
        return None
    with np.load(path) as d:
        return {k: (d[k] if d[k].ndim else float(d[k])) for k in d.files}


# -- the recommendation ---------------------------------------------------------------------


@dataclass(frozen=True)
class Recommendation:
    """The fastest admissible setting (None when none is) and the default's row; rejected:
    {reason: how many settings}; limits: (max entry speed m/s, min clearance m, min success)."""

    best: dict[str, float] | None
    default: dict[str, float] | None
    rejected: dict[str, int]
    limits: tuple[float, float, float]


def recommend(rows: Iterable[Mapping[str, float]], *,
              max_entry_speed: float = DEFAULT_MAX_ENTRY_SPEED,
              min_clearance_margin: float = DEFAULT_MIN_CLEARANCE_MARGIN,
              default_key: tuple[float, ...] | None = None) -> Recommendation:
    """The fastest (most seedlings per hour) setting with zero damage, an entry speed at most
    max_entry_speed (m/s), a minimum leaf clearance at least min_clearance_margin (m) and a
    success rate no lower than the default's (the row with setting_key == default_key, when
    present); ties go to the larger clearance, then the slower entry."""
    rows = [dict(r) for r in rows]
    default = next((r for r in rows if default_key is not None
                    and setting_key(r) == default_key), None)
    min_success = default["success_rate"] if default is not None else 0.0
    rejected: dict[str, int] = {}
    ok = []
    for r in rows:
        reasons = []
        if not r["damage_rate"] == 0.0:
            reasons.append("damage")
        if not r["entry_speed_m_s"] <= max_entry_speed + SPEED_TOL:
            reasons.append(f"entry speed above {max_entry_speed:g} m/s")
        if not r["min_clearance_mm"] >= 1e3 * min_clearance_margin - 1e-9:
            reasons.append(f"leaf clearance below {1e3 * min_clearance_margin:g} mm")
        if not r["success_rate"] >= min_success - 1e-12:
            reasons.append("lower success rate than the default")
        for reason in reasons:
            rejected[reason] = rejected.get(reason, 0) + 1
        if not reasons:
            ok.append(r)
    best = max(ok, key=lambda r: (r["seedlings_per_hour"], r["min_clearance_mm"],
                                  -r["entry_speed_m_s"]), default=None)
    return Recommendation(best, default, rejected,
                          (max_entry_speed, min_clearance_margin, min_success))


def _describe(r: Mapping[str, float], names: Sequence[str]) -> str:
    return (f"{setting_label({n: r[n] for n in names})}: {r['seedlings_per_hour']:.0f} "
            f"seedlings/h ({r['cycle_time_s']:.2f} s per pick), leaf clearance "
            f"{r['min_clearance_mm']:.2f} mm, entry {r['entry_speed_m_s']:.3f} m/s, lateral "
            f"{r['max_lateral_mm']:.3f} mm, damage {100 * r['damage_rate']:.1f} %, success "
            f"{100 * r['success_rate']:.1f} %")


def recommendation_text(rec: Recommendation, names: Sequence[str] = SETTING_COLUMNS) -> str:
    """The printed recommendation: the chosen setting vs the default and vs 2.5 s per pick."""
    speed, margin, success = rec.limits
    names = list(SETTING_COLUMNS) + [n for n in names if n not in SETTING_COLUMNS]
    lines = [f"criteria: zero damage, entry speed <= {speed:g} m/s, leaf clearance >= "
             f"{1e3 * margin:g} mm, success rate >= {100 * success:.1f} % (the default's)"]
    commercial = 3600.0 / COMMERCIAL_PICK_TIME_S
    if rec.best is None:
        why = ", ".join(f"{k}: {v}" for k, v in sorted(rec.rejected.items()))
        lines.append(f"no setting meets them ({why})")
    else:
        lines.append("recommended  " + _describe(rec.best, names))
    if rec.default is not None:
        lines.append("default      " + _describe(rec.default, names))
        if rec.best is not None and rec.default["seedlings_per_hour"] > 0:
            gain = rec.best["seedlings_per_hour"] / rec.default["seedlings_per_hour"] - 1.0
            lines.append(f"  {100 * gain:+.0f} % seedlings per hour over the default")
    if rec.best is not None:
        ratio = rec.best["seedlings_per_hour"] / commercial
        lines.append(f"commercial   {COMMERCIAL_PICK_TIME_S:g} s per pick = {commercial:.0f} "
                     f"seedlings/h per gripper: the recommended setting reaches {ratio:.2f} x")
    return "\n".join(lines)


# -- the plots ------------------------------------------------------------------------------


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the Pareto-optimal points of (N, 2) (both columns maximised), by column 0."""
    idx = []
    for i, p in enumerate(points):
        dominated = np.any(np.all(points >= p, axis=1) & np.any(points > p, axis=1))
        if not dominated:
            idx.append(i)
    return np.array(sorted(idx, key=lambda i: points[i, 0]), dtype=int)


def _short(r: Mapping[str, float], names: Sequence[str]) -> str:
    return " ".join(f"{1e3 * r[n]:g}" if n == "e_height" else f"{r[n]:g}" for n in names)


def plot_pareto(rows: Sequence[Mapping[str, float]], path: str | Path,
                rec: Recommendation | None = None,
                names: Sequence[str] = SETTING_COLUMNS) -> None:
    """pareto.png: seedlings per hour against the minimum leaf clearance (mm), the Pareto front
    of the undamaging settings highlighted, damaging settings marked, the recommendation and the
    default ringed, each point labelled with its values of `names` (e_height in mm); written
    atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if math.isfinite(r["min_clearance_mm"])]
    pts = np.array([[r["min_clearance_mm"], r["seedlings_per_hour"]] for r in rows]).reshape(-1, 2)
    damaged = np.array([r["damage_rate"] > 0 for r in rows], dtype=bool)
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.scatter(pts[~damaged, 0], pts[~damaged, 1], c="tab:blue", label="no damage", zorder=3)
    if damaged.any():
        ax.scatter(pts[damaged, 0], pts[damaged, 1], c="tab:red", marker="x", s=60,
                   label="damaging", zorder=3)
    clean = np.flatnonzero(~damaged)
    if clean.size:
        front = clean[pareto_front(pts[clean])]
        ax.plot(pts[front, 0], pts[front, 1], "-o", c="tab:orange", mfc="none", ms=12,
                label="Pareto front (no damage)", zorder=2)
    for name, r, style in (("recommended", rec.best if rec else None, "*"),
                           ("default", rec.default if rec else None, "s")):
        if r is not None:
            ax.scatter([r["min_clearance_mm"]], [r["seedlings_per_hour"]], marker=style, s=220,
                       facecolors="none", edgecolors="k", label=name, zorder=4)
    # Settings often share a clearance (the grasps set it): alternate the labels' sides up
    # the plot so that neighbours do not print over each other.
    for n, i in enumerate(np.argsort(pts[:, 1], kind="stable")):
        side = 1 if n % 2 == 0 else -1
        ax.annotate(_short(rows[i], names), pts[i], fontsize=6, xytext=(6 * side, 0),
                    textcoords="offset points", ha="left" if side > 0 else "right",
                    va="center")
    ax.axhline(3600.0 / COMMERCIAL_PICK_TIME_S, c="grey", ls=":",
               label=f"{COMMERCIAL_PICK_TIME_S:g} s per pick (commercial)")
    if rec is not None:
        ax.axvline(1e3 * rec.limits[1], c="grey", ls="--", lw=0.8, label="clearance margin")
    ax.set_xlabel("minimum leaf clearance over the approach (mm, executed)")
    ax.set_ylabel("seedlings per hour (one head)")
    units = ", ".join("e_height (mm)" if n == "e_height" else n for n in names)
    ax.set_title(f"approach settings: speed against clearance (labels: {units})", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def plot_profile(profile: Mapping, path: str | Path, title: str = "") -> None:
    """profile.png: executed TCP height (mm, world) and downward speed (m/s) over one pick, with
    point E, the canopy top and the substrate surface, and V1 and V2, marked; atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(profile["t"])
    fig, (az, av) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    az.plot(t, 1e3 * np.asarray(profile["z"]), c="k", label="TCP z (executed)")
    for key, label, style, at, ha, va in (
            ("z_e", "E (V1 -> V2)", "--", t[0], "left", "bottom"),
            ("canopy_top", "canopy top", ":", t[-1], "right", "top"),
            ("substrate", "substrate surface", "-.", t[-1], "right", "bottom")):
        az.axhline(1e3 * profile[key], ls=style, c="tab:blue", lw=1)
        az.annotate(label, (at, 1e3 * profile[key]), fontsize=8, ha=ha, va=va)
    az.set_ylabel("z (mm, world)")
    az.grid(alpha=0.3)
    az.legend(fontsize=8, loc="upper center")
    av.plot(t, -np.asarray(profile["vz"]), c="k", label="downward speed (executed)")
    for key, label in (("v1", "V1"), ("v2", "V2")):
        av.axhline(profile[key], ls="--", c="tab:red", lw=1)
        av.annotate(label, (t[-1], profile[key]), fontsize=8, ha="right", va="bottom")
    av.set_xlabel("time from the pick's start (s)")
    av.set_ylabel("-vz (m/s)")
    av.grid(alpha=0.3)
    av.legend(fontsize=8, loc="upper center")
    if title:
        az.set_title(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
