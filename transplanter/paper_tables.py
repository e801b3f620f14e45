"""`transplanter reproduce`: the paper's Tables 3, 5 and 6 regenerated, arm by arm under one
training budget, on the tuning executors, with the paper's figures beside ours.

Table 3 compares grasp networks (GG-CNN2, GR-ConvNet, LRGN), Table 5 is LRGN's ablation (the
MobileNetV2 backbone with the heads alone, then + DRM, + PAG, + DGFM, + MAM, cumulatively) and
Table 6 the attention module before the heads (EMA, CBAM, ECA, MAM). Every arm trains the same
recipe (a train preset, its epochs a ceiling) on the same folders from the same seed for the same
minutes of training (TrainConfig.minutes, on its budget_clock: CPU time by default, so that arms
trained while the machine was shared get the same work), keeps its best validated epoch as
`train` does, and is
scored on the held-out folders, every cell of them (perception.evaluate), at J 0.25 under both
protocols (region, the paper's reading; reference), with its parameters and FLOPs
(FlopCounterMode, a multiply-add counted as 2) and, once every arm has trained, its images/s at
batch 1 and 16, one arm at a time so that the arms do not share the machine while timed.

The output folder DIR holds reproduce.json (the recipe, budget, data and label set its arms
share: a rerun with another is refused; the tables of one recipe share a folder, and an arm two
tables have trains once), arms/<arm>/run (the arm's `train` run folder: an
interrupted arm resumes from its checkpoint), arms/<arm>/result.json (a finished arm, which a
rerun skips) and table<N>.md (written atomically, and printed). Arms run in this process
(executor local, one worker) or as tasks of transplanter.tuning.executors (a local process pool,
or Ray, whose workers must see DIR at the same path).
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from planning.atomic import write_text_atomic

LABELS = ("paper", "physical")
"""The label sets an arm trains and is scored on (TrainConfig.labels, evaluate's protocols)."""


@dataclass(frozen=True)
class Arm:
    """One row: its name in the table, the `train --variant` it trains, and the paper's
    figures for it (None: not known here)."""

    name: str
    variant: str
    paper_accuracy: float | None = None  # J 0.25, as a fraction
    paper_params_m: float | None = None  # millions
    paper_flops_g: float | None = None  # G, as the paper prints them


# The paper's figures known here are those of LRGN itself: 98.83 % at J 0.25 on its dataset,
# 12.67 M parameters and "16,758 M FLOPs" (most likely multiply-adds: docs/DESIGN.md). Its
# other rows are not quoted in this repository, so they stay unknown (n/a), never guessed.
_LRGN = dict(paper_accuracy=0.9883, paper_params_m=12.67, paper_flops_g=16.758)


@dataclass(frozen=True)
class Table:
    """One of the paper's tables: its title, its rows and the arm the paper proposes (its
    best)."""

    title: str
    arms: tuple[Arm, ...]
    proposed: str  # the name of the paper's arm, LRGN in each table's form


TABLES = {
    3: Table("LRGN against other grasp networks",
             (Arm("GG-CNN2", "ggcnn2"), Arm("GR-ConvNet", "grconvnet"),
              Arm("LRGN", "lrgn", **_LRGN)),
             "LRGN"),
    5: Table("LRGN's ablation (each module added to the one above)",
             (Arm("MobileNetV2 + heads", "baseline"), Arm("+ DRM", "+drm"), Arm("+ PAG", "+pag"),
              Arm("+ DGFM", "+dgfm"), Arm("+ MAM (LRGN)", "+mam", **_LRGN)),
             "+ MAM (LRGN)"),
    6: Table("the attention module before the heads",
             (Arm("EMA", "ema"), Arm("CBAM", "cbam"), Arm("ECA", "eca"),
              Arm("MAM (LRGN)", "lrgn", **_LRGN)),
             "MAM (LRGN)"),
}

EXECUTORS = ("local", "ray")
"""Where the arms run: transplanter.tuning.executors' (not imported unless needed)."""
META = "reproduce.json"
RESULT = "result.json"
CHECKPOINT_S = 120.0
"""An arm's checkpoint inside an epoch, every this many seconds (an interruption loses less)."""


SAME_NETWORK = {"+mam": "lrgn"}
"""Variants that build the same network as another (LRGNConfig.named): one arm trains for all."""


def arm_folder(out: Path, arm: Arm) -> Path:
    """DIR/arms/<the network the arm's variant builds, as a file name>: an arm of several
    tables (LRGN in 3, 5 and 6) is trained once for all of them."""
    variant = SAME_NETWORK.get(arm.variant, arm.variant)
    return Path(out) / "arms" / variant.replace("+", "plus-")


def label_options(labels: str) -> tuple[dict, dict]:
    """(TrainConfig fields, evaluate keywords) that select the label set `labels` (LABELS):
    TrainConfig.labels and evaluate's protocols (the one scored first, whose figures the
    result's top level holds), each left out at its default, where "physical" is what the
    result holds first, as `train` leaves out the options it is not given."""
    if labels not in LABELS:
        raise ValueError(f"labels {labels!r}: allowed {', '.join(LABELS)}")
    return ({}, {}) if labels == "physical" else ({"labels": labels}, {"protocols": (labels,)})


def run_arm(task: Mapping) -> dict:
    """Train one arm (task: "run" its train folder, "recipe" a TrainConfig dict, "data" and
    "test" folders, "labels", "device", "threads" (0: torch's own), "progress") and score its
    best weights on every cell of the test folders; a run folder with a checkpoint resumes
    (a spent budget trains nothing more). Returns {"evaluation": evaluate's dict, "history":
    the run's epochs}. Top-level so a process pool or Ray can ship it."""
    import torch

    from transplanter.perception.evaluate import evaluate
    from transplanter.perception.train import TrainConfig, train

    if task["threads"]:
        torch.set_num_threads(int(task["threads"]))
    run = Path(task["run"])
    resume = (run / "checkpoint.pt").is_file()
    cfg = None if resume else TrainConfig.from_dict(task["recipe"])
    train(task["data"], run, cfg, resume=resume, force=not resume, progress=task["progress"],
          device=task["device"], checkpoint_s=CHECKPOINT_S)
    _, protocol = label_options(task["labels"])
    evaluation = evaluate(run / "weights.pt", task["test"], "all", speed_repeats=0,
                          progress=False, **protocol)
    return {"variant": task["variant"], "evaluation": evaluation,
            "history": json.loads((run / "history.json").read_text())}


def speeds(weights: Path, repeats: int, device: str) -> dict:
    """images/s of detect() on 350 px crops at batch 1 and 16 (evaluate.images_per_second,
    median of `repeats`) at the precision the detector picks on `device`."""
    from transplanter.perception.detector import GraspDetector
    from transplanter.perception.evaluate import images_per_second

    detector = GraspDetector(weights, device=device)
    return {"precision": detector.precision, "repeats": repeats,
            **{str(b): images_per_second(detector, b, repeats) for b in (1, 16)}}


def check_meta(out: Path, meta: dict, force: bool) -> None:
    """Refuse (ValueError) a folder that holds arms of another recipe, data, test folders or
    label set, unless force, which removes them."""
    path = out / META
    if not path.is_file():
        return
    old = json.loads(path.read_text())
    if old == meta:
        return
    if not force:
        was, now = old.get("recipe", {}), meta["recipe"]
        changed = sorted({k for k in set(old) | set(meta) if k != "recipe"
                          and old.get(k) != meta.get(k)}
                         | {k for k in set(was) | set(now) if was.get(k) != now.get(k)})
        raise ValueError(f"{out} holds a reproduction with other {', '.join(changed)}: give "
                         "another --out, or --force to train its arms again")
    shutil.rmtree(out / "arms", ignore_errors=True)


def reproduce(tables, data, test, out, recipe, *, labels: str = "paper", workers: int = 1,
              executor: str = "local", address: str | None = None, device: str = "cpu",
              speed_repeats: int = 3, force: bool = False, progress: bool = True,
              log: Callable[[str], None] | None = None) -> dict[int, str]:
    """Train and score every arm of the paper's Tables `tables` (TABLES; an arm two tables share
    trains once) that `out` does not hold finished yet, each with `recipe` (a TrainConfig whose
    variant is the arm's and whose minutes on its budget_clock are the budget) on the dataset
    folders `data`, scored on the folders `test`; then time the arms not yet timed and write
    out/table<N>.md for each table (module docstring). Returns {table: its Markdown}."""
    from tqdm import tqdm

    from transplanter.perception.data import portable_path, read_manifest

    tables = [tables] if isinstance(tables, int) else list(dict.fromkeys(tables))
    for table in tables:
        if table not in TABLES:
            raise ValueError(f"--table {table}: the paper's tables here are "
                             f"{', '.join(map(str, TABLES))}")
    if not recipe.minutes > 0:
        raise ValueError(f"every arm needs the same time budget: minutes must be > 0, got "
                         f"{recipe.minutes:g}")
    if executor not in EXECUTORS or workers < 1:
        raise ValueError(f"executor {executor!r} with {workers} workers: allowed "
                         f"{', '.join(EXECUTORS)}, workers >= 1")
    train_fields, _ = label_options(labels)
    data, test, out = [str(d) for d in data], [str(d) for d in test], Path(out)
    for d in test:  # a missing or foreign folder stops here, before any training
        if not (Path(d) / "manifest.csv").is_file() or not read_manifest(d):
            raise ValueError(f"--test {d}: not a dataset folder with samples (one written by "
                             "`transplanter dataset`)")
    base = {**recipe.to_dict(), **train_fields}
    base.pop("variant")
    meta = {"data": [portable_path(d) for d in data],
            "test": [portable_path(d) for d in test], "labels": labels, "recipe": base}
    check_meta(out, meta, force)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / META, json.dumps(meta, indent=1) + "\n")

    arms = list({arm_folder(out, a): a for t in tables for a in TABLES[t].arms}.values())
    results = {arm_folder(out, a): read_result(out, a) for a in arms}
    todo = [a for a in arms if results[arm_folder(out, a)] is None]
    here = executor == "local" and workers == 1
    if log is not None:
        unit = "CPU min" if recipe.budget_clock == "cpu" else "min"
        log(f"table {', '.join(map(str, tables))}: {len(arms) - len(todo)} arms finished "
            f"before, {len(todo)} to train, {recipe.minutes:g} {unit} each")
    tasks = [{"run": str(arm_folder(out, a) / "run"), "variant": a.variant,
              "recipe": {**base, "variant": a.variant}, "data": data, "test": test,
              "labels": labels, "device": device, "progress": progress and here,
              "threads": 0 if here else max(1, (os.cpu_count() or 1) // workers)}
             for a in todo]
    by_variant = {a.variant: a for a in todo}
    bar = tqdm(total=len(arms), initial=len(arms) - len(todo), unit="arm",
               desc=f"table {', '.join(map(str, tables))}", disable=not progress)
    if here:  # the tuning executors (and the planning packages they import) not needed
        done = map(run_arm, tasks)
    else:
        from transplanter.tuning.executors import executor_map

        done = executor_map(tasks, executor, workers, address, run=run_arm)
    for result in done:
        arm = by_variant[result["variant"]]
        results[arm_folder(out, arm)] = result
        write_result(out, arm, result)
        bar.update(1)
        bar.set_postfix(last=arm.name)
    bar.close()
    for arm in arms:  # timed after training, one at a time, in this process
        result = results[arm_folder(out, arm)]
        if "images_per_s" not in result and speed_repeats > 0:
            result["images_per_s"] = speeds(arm_folder(out, arm) / "run" / "weights.pt",
                                            speed_repeats, device)
            write_result(out, arm, result)
    texts = {}
    for table in tables:
        named = {a.name: results[arm_folder(out, a)] for a in TABLES[table].arms}
        texts[table] = format_table(table, named, recipe, labels)
        write_text_atomic(out / f"table{table}.md", texts[table])
    return texts


def read_result(out: Path, arm: Arm) -> dict | None:
    path = arm_folder(out, arm) / RESULT
    return json.loads(path.read_text()) if path.is_file() else None


def write_result(out: Path, arm: Arm, result: dict) -> None:
    write_text_atomic(arm_folder(out, arm) / RESULT,
                      json.dumps(result, allow_nan=False, default=float) + "\n")


def standard_error(p: float, n: int) -> float:
    """One binomial standard error of an accuracy p over n seedlings, sqrt(p (1 - p) / n)."""
    return math.sqrt(p * (1.0 - p) / n) if n else math.nan


def _pct(x: float | None, se: float | None = None) -> str:
    if x is None:
        return "n/a"
    return f"{100 * x:.2f}" + ("" if se is None else f" ± {100 * se:.2f}")


def _num(x: float | None, digits: int = 2) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


HEADER = ("arm", "params (M)", "paper", "GFLOPs at 350 px", "at the input", "paper",
          "images/s, batch 1", "batch 16", "region J 0.25 (%)", "paper", "reference J 0.25 (%)",
          "epochs trained")


def row_accuracy(result: dict) -> tuple[float, float, int]:
    """(region accuracy at J 0.25, its standard error, seedlings) of an arm's result."""
    ev = result["evaluation"]
    n = int(ev["counts"]["seedlings"])
    p = ev["accuracy_region"]["0.25"] or 0.0
    return p, standard_error(p, n), n


def epochs_trained(history: list[dict]) -> float:
    """Epochs of a run's history, an epoch its budget cut short counted by its share."""
    return sum(h.get("batches", 1) / h.get("epoch_batches", 1) for h in history)


def ranking_sentence(spec: Table, results: dict) -> str:
    """Where our order departs from the paper's: the paper proposes spec.proposed as its best;
    ours ranks by region accuracy at J 0.25, differences with their standard error (unpaired,
    so conservative: the arms are scored on the same seedlings)."""
    proposed = next(a for a in spec.arms if a.name == spec.proposed)
    # A tie with the paper's arm is no departure from its order: it ranks first among equals.
    ranked = sorted(spec.arms, key=lambda a: (-row_accuracy(results[a.name])[0],
                                              a != proposed))
    top = ranked[0]

    def gap(a: Arm, b: Arm) -> str:
        (pa, sa, _), (pb, sb, _) = row_accuracy(results[a.name]), row_accuracy(results[b.name])
        if pa == pb:
            return f"level with {b.name}"
        se = math.hypot(sa, sb)
        z = (pa - pb) / se if se > 0 else math.inf
        return (f"{100 * (pa - pb):.2f} points ahead of {b.name} (± {100 * se:.2f}, "
                f"{z:.1f} standard errors{': within noise' if z < 2 else ''})")

    known = [a.name for a in spec.arms if a.paper_accuracy is not None]
    tail = (f" The paper's accuracy is known here only for {', '.join(known)}, so no other "
            "pair can be compared with its order.")
    if top == proposed:
        return (f"As in the paper, {proposed.name} ranks first here, "
                f"{gap(proposed, ranked[1])}." + tail)
    return (f"Unlike the paper, which proposes {proposed.name} as the best, {top.name} ranks "
            f"first here, {gap(top, proposed)}." + tail)


def budget_phrase(recipe) -> str:
    """How long each arm trained, in words: the budget and the clock it was read on."""
    if recipe.budget_clock == "cpu":
        return (f"{recipe.minutes:g} CPU minutes (this process's CPU time over all its threads, "
                "its batches; validation aside: the same work wherever the machine was shared)")
    return f"{recipe.minutes:g} min (elapsed, its batches; validation aside)"


def format_table(table: int, results: dict, recipe, labels: str) -> str:
    """The Markdown of a finished table: a paragraph on how it was made, the rows, and the
    ranking sentence."""
    from transplanter.perception.precision import describe_cpu

    spec = TABLES[table]
    rows = []
    for arm in spec.arms:
        r = results[arm.name]
        ev = r["evaluation"]
        p, se, _ = row_accuracy(r)
        speed = r.get("images_per_s", {})
        rows.append((arm.name, _num(ev["params"] / 1e6), _num(arm.paper_params_m),
                     _num(ev["flops"] and ev["flops"] / 1e9),
                     _num(ev["flops_at_input_size"] / 1e9),
                     _num(arm.paper_flops_g), _num(speed.get("1"), 1), _num(speed.get("16"), 1),
                     _pct(p, se), _pct(arm.paper_accuracy), _pct(ev["accuracy"]["0.25"]),
                     f"{epochs_trained(r['history']):.1f}"))
    first = results[spec.arms[0].name]["evaluation"]
    n = first["counts"]["seedlings"]
    folders = len(first.get("held_out", {})) or 1
    trained_in = "/".join(sorted({h["precision"] for a in spec.arms
                                  for h in results[a.name]["history"]}))
    timed = next((results[a.name]["images_per_s"] for a in spec.arms
                  if "images_per_s" in results[a.name]), None)
    lines = [
        f"# Table {table}: {spec.title}, regenerated",
        "",
        f"Every arm trained {budget_phrase(recipe)} from seed "
        f"{recipe.seed}: Adam lr {recipe.lr:g}, batch {recipe.batch_size}, input "
        f"{recipe.input_size} px, {trained_in} precision, at most {recipe.epochs} epochs, "
        f"on the {labels} labels; its best validated epoch scored on every cell of {folders} "
        f"held-out folder(s), {n} seedlings, under the {labels} protocol. Accuracy ± one "
        "standard error, sqrt(p (1 - p) / n). FLOPs: FlopCounterMode, a multiply-add counted as "
        "2 (the paper's count of LRGN is most likely multiply-adds). images/s: "
        + (f"detect() on 350 px crops, median of {timed['repeats']} after training, one arm "
           f"at a time, {timed['precision']}" if timed else "not timed")
        + f"; CPU: {os.cpu_count()} cores, {describe_cpu()}. Paper: Yuan et al. (2025); n/a "
        "where its figure is not known here.",
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "---|" * len(HEADER),
        *("| " + " | ".join(row) + " |" for row in rows),
        "",
        ranking_sentence(spec, results),
    ]
    return "\n".join(lines) + "\n"

