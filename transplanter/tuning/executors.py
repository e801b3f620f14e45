"""Running a sweep: each setting a picklable task, on a local process pool or a Ray cluster.

Every setting runs the full system on the same trays (seeds seed, seed + 1, ...); Ray is an
optional extra, imported only here (a remote cluster's nodes need this package installed).
Results are recorded in the folder (transplanter.tuning.results) after each finished setting.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planning.atomic import atomic_path, write_text_atomic
from transplanter.tuning.grid import Grid, apply_setting, full_setting, setting_key, setting_label
from transplanter.tuning.metrics import aggregate, pick_profile, tray_metrics
from transplanter.tuning.results import (
    META,
    PROFILES,
    RESULTS,
    check_meta,
    profile_path,
    read_results,
    sweep_meta,
    write_results,
)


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


EXECUTORS = ("local", "ray")


def check_sweep(executor: str, trays: int, workers: int) -> None:
    """ValueError for an unknown executor or fewer than one tray or worker."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor {executor!r}: allowed {', '.join(EXECUTORS)}")
    if trays < 1 or workers < 1:
        raise ValueError(f"trays and workers must be >= 1, got {trays} and {workers}")


@dataclass
class SweepResult:
    """The finished sweep: every row (TUNABLE + METRIC columns) of the folder keyed by
    setting_key, the keys run now (the others were found finished), the settings the scenario
    refused ({label: error}), and the default setting's key."""

    rows: dict[tuple[float, ...], dict[str, float]]
    ran: list[tuple[float, ...]]
    refused: dict[str, str]
    default_key: tuple[float, ...]
    swept: tuple[str, ...] = field(default=())


def executor_map(tasks: list[dict], executor: str, workers: int, address: str | None,
                 run: Callable[[Mapping], dict] = run_setting) -> Iterable[dict]:
    """Yield run(task) of every task as each finishes (run: a top-level function, so a process
    pool or Ray can ship it; run_setting by default): on Ray, or on `workers` local processes,
    a fresh one per task (a single task runs here)."""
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
        remote = ray.remote(num_cpus=1)(run)
        pending = [remote.remote(t) for t in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    elif len(tasks) <= 1:
        for t in tasks:
            yield run(t)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # spawn, not fork: Drake and VTK hold threads and GL state a fork would copy broken.
        # Each worker runs many tasks: a run releases its diagram (transplanter.lifetime), so
        # its memory stays flat (benchmarks/bench_memory.py).
        with ProcessPoolExecutor(min(workers, len(tasks)),
                                 mp_context=multiprocessing.get_context("spawn")) as ex:
            for fut in as_completed([ex.submit(run, t) for t in tasks]):
                yield fut.result()


def sweep(base, grid: Grid, out_dir: str | Path, *, trays: int = 1, seed: int = 0,
          workers: int = 1, executor: str = "local", address: str | None = None,
          progress: bool = True, log: Callable[[str], None] | None = None) -> SweepResult:
    """Run every setting of the grid (and the base scenario's own) that out_dir does not hold
    yet on the trays seed, seed + 1, ..., seed + trays - 1 of the base scenario, writing
    out_dir/results.csv after each and a profile per setting (out_dir/profiles/*.npz).
    ValueError for a folder of another sweep, an unknown executor, or no runnable setting."""
    from tqdm import tqdm

    check_sweep(executor, trays, workers)
    out_dir = Path(out_dir)
    meta = sweep_meta(base, trays, seed)
    check_meta(out_dir, meta)
    settings, refused = [], {}
    default_key = setting_key(full_setting(base, {}))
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
    rows = read_results(out_dir / RESULTS, base)
    todo: dict[tuple[float, ...], dict] = {}
    for s in settings:
        key = setting_key(full_setting(base, s))
        if key not in rows and key not in todo:
            todo[key] = s
    total = len({setting_key(full_setting(base, s)) for s in settings})
    if log is not None:
        log(f"{total} settings: {total - len(todo)} finished before, {len(todo)} to run"
            + (f"; {len(refused)} refused by the scenario" if refused else ""))
    scenario = base.to_dict()
    tasks = [{"scenario": scenario, "setting": s, "seeds": [seed + i for i in range(trays)]}
             for s in todo.values()]
    ran = []
    bar = tqdm(total=total, initial=total - len(todo), unit="setting", desc="tuning",
               disable=not progress)
    for result in executor_map(tasks, executor, workers, address):
        full = full_setting(base, result["setting"])
        key = setting_key(full)
        rows[key] = full | result["metrics"]
        ran.append(key)
        if result["profile"] is not None:
            (out_dir / PROFILES).mkdir(exist_ok=True)
            with atomic_path(profile_path(out_dir, key)) as tmp:
                np.savez(tmp, **result["profile"])
        write_results(out_dir / RESULTS, rows.values(), base, tuple(grid.axes))
        bar.update(1)
    bar.close()
    return SweepResult(rows, ran, refused, default_key, tuple(grid.axes))
