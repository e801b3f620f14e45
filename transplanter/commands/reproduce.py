"""`transplanter reproduce`: the paper's Tables 3, 5 and 6 regenerated (transplanter.paper_tables).

Table 3: GG-CNN2, GR-ConvNet and LRGN; Table 5: LRGN's ablation (the backbone with the heads,
+ DRM, + PAG, + DGFM, + MAM); Table 6: the attention module (EMA, CBAM, ECA, MAM). Every arm
trains the same recipe (the --preset's, its loss not compiled) from the same seed on the
--data folders for --minutes of training (CPU minutes: the process's CPU time, so a shared
machine gives every arm the same work; --clock wall for elapsed minutes, e.g. on a GPU), keeps
its best validated epoch and is scored on every cell of the --test folders (held out); an arm
that several of the --table tables have trains once.
DIR gets table<N>.md (printed too) with parameters, FLOPs, images/s (batch 1 and 16) and
accuracy at J 0.25 (region and reference, with standard errors) beside the paper's figures.
A rerun skips the finished arms and resumes an interrupted one from its checkpoint.
`python -m transplanter.commands.reproduce ARGS` runs the command alone, on a machine with the
perception's packages only (tools/device_train.sh, TABLE=N).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from transplanter.cli import UsageError
from transplanter.commands.tune import add_executor_arguments, check_executor_arguments


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reproduce", help="regenerate the paper's Table 3, 5 or 6: every arm trained under "
        "one budget, scored held out, beside the paper's figures", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--table", type=int, choices=(3, 5, 6), required=True, nargs="+",
                   help="3: grasp networks, 5: LRGN's ablation, 6: attention modules (several: "
                   "their shared arms train once)")
    p.add_argument("--data", required=True, nargs="+", help="training dataset folder(s) (their "
                   "train and val splits, as `train --data`)")
    p.add_argument("--test", required=True, nargs="+",
                   help="held-out dataset folder(s), every cell of which is scored")
    p.add_argument("--out", type=Path, required=True, help="the results folder DIR")
    p.add_argument("--minutes", type=float, default=15.0,
                   help="training budget of every arm, in minutes of training on --clock "
                   "(default 15)")
    p.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                   help="what --minutes counts: cpu (the process's CPU time over its threads, "
                   "the default: the same work on a shared machine) or wall (elapsed: a GPU)")
    p.add_argument("--labels", choices=("paper", "physical"), default="paper",
                   help="the label set trained on and the protocol scored: paper (the paper's "
                   "hand-labelling principles, the default: the tables are the paper's) or "
                   "physical (the machine's collision-free grasps)")
    p.add_argument("--preset", choices=("cpu", "paper"), default="cpu",
                   help="the training recipe every arm shares (train --preset; default cpu)")
    p.add_argument("--epochs", type=int, default=200,
                   help="most epochs an arm trains (default 200: the budget ends it first)")
    p.add_argument("--input-size", type=int, metavar="PX",
                   help="override the preset's network input")
    p.add_argument("--batch-size", type=int, help="override the preset's batch size")
    p.add_argument("--seed", type=int, default=0, help="every arm's seed (default 0)")
    p.add_argument("--device", default="cpu", help="torch device of training and timing "
                   "(default cpu)")
    p.add_argument("--speed-repeats", type=int, default=3,
                   help="timed repeats per images/s figure (0 skips timing; default 3)")
    add_executor_arguments(p, "arms trained at once (default 1: one after another, in this "
                           "process)")
    p.add_argument("--force", action="store_true",
                   help="train the arms again where DIR holds another reproduction")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    if not args.minutes > 0:
        raise UsageError(f"--minutes must be > 0, got {args.minutes:g}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.epochs < 1:
        raise UsageError(f"--epochs must be >= 1, got {args.epochs}")
    if args.speed_repeats < 0:
        raise UsageError(f"--speed-repeats must be >= 0, got {args.speed_repeats}")
    check_executor_arguments(args)

    from dataclasses import replace

    from transplanter.paper_tables import reproduce
    from transplanter.perception.train import PRESETS

    overrides = {"input_size": args.input_size, "batch_size": args.batch_size}
    # The loss is not compiled: its first compiles cost more of a CPU budget (the first arm of
    # a process the most) than its slightly faster steps give back within a budget.
    recipe = replace(PRESETS[args.preset], minutes=args.minutes, epochs=args.epochs,
                     seed=args.seed, compile_loss=False, budget_clock=args.clock,
                     **{k: v for k, v in overrides.items() if v is not None})
    texts = reproduce(args.table, args.data, args.test, args.out, recipe, labels=args.labels,
                     workers=args.workers, executor=args.executor, address=args.address,
                     device=args.device, speed_repeats=args.speed_repeats, force=args.force,
                     progress=not args.no_progress, log=print)
    for table, text in texts.items():
        print(text, end="")
        print(f"table: {args.out / f'table{table}.md'}")
    return 0


if __name__ == "__main__":
    from transplanter.cli import main

    sys.exit(main(["reproduce", *sys.argv[1:]], commands=("reproduce",)))
