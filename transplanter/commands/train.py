"""`transplanter train`: train LRGN on a dataset folder (see transplanter.perception.train)."""

from __future__ import annotations

import argparse
from dataclasses import replace


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the LRGN grasp network on a rendered dataset",
        description="Train LRGN (Yuan et al. 2025) on DIR/manifest.csv. The run folder gets "
        "checkpoint.pt (exact resume), weights.pt (best validation epoch) and history.json. "
        "Started by `torchrun --nproc_per_node N -m transplanter.cli train ...`, it trains "
        "data-parallel on N processes with the same global batch (gloo on CPUs, nccl on GPUs; "
        "rank 0 writes the run folder).",
    )
    p.add_argument("--data", required=True, nargs="+",
                   help="dataset folder(s) written by `transplanter dataset` (several: their "
                   "train and val splits are joined, e.g. trays of several standards)")
    p.add_argument("--out", required=True, help="run folder (must be new unless --resume/--force)")
    p.add_argument("--preset", choices=("paper", "cpu"), default=None,
                   help="paper: Adam 1e-3, batch 16, 200 epochs, lr halved every 50, 350 px, "
                   "fp32; cpu: 128 px, batch 16, precision auto, 20 epochs, lr halved every 8, "
                   "angle and width losses on the grasp region and the seedling's skeleton "
                   "(default: cpu)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly "
                   "(from inside an epoch when it stopped there: --checkpoint-minutes)")
    p.add_argument("--force", action="store_true", help="start again in an existing --out")
    p.add_argument("--epochs", type=int, help="override the preset's number of epochs")
    p.add_argument("--seed", type=int, help="override the seed (default 0)")
    p.add_argument("--variant", help="LRGN variant: lrgn (default), baseline, +drm, +pag, "
                   "+dgfm, +mam, ema, cbam, eca; or a baseline of the paper's Table 3: "
                   "grconvnet (perception/grconvnet.py) or ggcnn2 (perception/ggcnn2.py)")
    p.add_argument("--minutes", type=float, metavar="M",
                   help="time budget: stop after the batch that reaches M minutes of training "
                   "(resumed parts included, validation not), validate the epoch it cuts short "
                   "as the last and keep the best validated weights as always (default: none)")
    p.add_argument("--clock", choices=("wall", "cpu"),
                   help="what --minutes counts: wall (elapsed, the default) or cpu (the "
                   "process's CPU time over its threads: the same work on a shared machine)")
    p.add_argument("--batch-size", type=int, help="override the preset's batch size (the "
                   "global batch: data-parallel, each process takes an equal part of it)")
    p.add_argument("--val-every", type=int, metavar="K",
                   help="validate every K epochs and after the last, keeping the best validated "
                   "epoch's weights (default: the preset's, 4 for cpu)")
    p.add_argument("--input-size", type=int, metavar="PX",
                   help="override the preset's network input (crops are resized to PX x PX)")
    p.add_argument("--imagenet", help="local torchvision MobileNetV2 ImageNet weights (.pth)")
    p.add_argument("--init", help="warm start: weights.pt of an earlier run (e.g. "
                   "models/lrgn/weights.pt) whose network this run starts from")
    p.add_argument("--lr", type=float, help="override the preset's learning rate")
    p.add_argument("--schedule", choices=("step", "cosine", "cosine-batch"),
                   help="learning-rate schedule: step (the presets'), cosine (to lr_min, one lr "
                   "an epoch) or cosine-batch (to lr_min, annealed across the batches: for short "
                   "warm-started runs)")
    p.add_argument("--target", choices=("region", "quality"),
                   help="what the region head learns: region, the label's binary grasp region "
                   "(default), or quality, its graded map (the clear placements near the stem "
                   "base; older datasets need `transplanter dataset --out DIR --relabel`)")
    p.add_argument("--labels", choices=("physical", "paper"),
                   help="which label set of the dataset the targets and validation come from: "
                   "physical, the oracle's collision-free grasp at the stem base (default: what "
                   "the machine needs), or paper, the paper's labels drawn from the image "
                   "(crown, cotyledon tips, a near-constant opening: sim/paper_labels.py)")
    # perception.train.FREEZE_STAGES, not imported here: torch loads only when a command runs
    # (a test in tests/test_perception.py holds the two equal).
    p.add_argument("--freeze", choices=("s2", "s4", "s8", "s16"),
                   help="warm starts: keep the backbone's blocks up to this stage (by stride) "
                   "fixed, batch norm statistics included (faster steps: "
                   "benchmarks/bench_train.py)")
    p.add_argument("--shifted-repeat", type=int, metavar="K",
                   help="each training crop whose reference grasp the oracle moved off the stem "
                   "base (by 1 mm or more) comes K times an epoch, each copy augmented its own "
                   "way (default 1)")
    p.add_argument("--empty-repeat", type=int, metavar="K",
                   help="each training crop of an empty cell comes K times an epoch, each copy "
                   "augmented its own way: the empty call's negatives weighed up (default 1)")
    p.add_argument("--folder-repeat", type=int, nargs="+", metavar="R",
                   help="one count per --data folder, in the same order (a pack's packed "
                   "folders one by one): its crops come that many times an epoch (e.g. to weigh "
                   "the small tray standards up; default 1)")
    p.add_argument("--checkpoint-minutes", type=float, default=10.0, metavar="M",
                   help="inside an epoch, write the checkpoint again every M minutes, so that "
                   "--resume continues an interrupted epoch from its last written batch "
                   "(default 10; 0: after every batch)")
    p.add_argument("--max-batches", type=int, help=argparse.SUPPRESS)
    p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda (default cpu)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from transplanter.cli import UsageError
    from transplanter.perception.train import PRESETS, torchrun_rank, train

    overrides = {
        "seed": args.seed,
        "variant": args.variant,
        "batch_size": args.batch_size,
        "val_every": args.val_every,
        "input_size": args.input_size,
        "minutes": args.minutes,
        "budget_clock": args.clock,
        "imagenet": args.imagenet,
        "init": args.init,
        "lr": args.lr,
        "schedule": args.schedule,
        "target": args.target,
        "labels": args.labels,
        "freeze": args.freeze,
        "shifted_repeat": args.shifted_repeat,
        "empty_repeat": args.empty_repeat,
        "folder_repeat": tuple(args.folder_repeat) if args.folder_repeat else None,
    }
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if not args.checkpoint_minutes >= 0.0:
        raise UsageError(f"--checkpoint-minutes must be >= 0 (0: after every batch), not "
                         f"{args.checkpoint_minutes:g}")
    if args.folder_repeat:
        from transplanter.perception.data import source_folders

        folders = source_folders(args.data)
        if len(args.folder_repeat) != len(folders):
            raise UsageError(f"--folder-repeat gives {len(args.folder_repeat)} counts for "
                             f"{len(folders)} dataset folders ({', '.join(folders)}): give one "
                             "per folder, in their order (a pack's packed folders one by one)")
    if args.resume:
        if overrides or args.preset is not None:
            raise UsageError("--resume continues the saved recipe: only --epochs may be given "
                             f"with it, not {', '.join(overrides) or '--preset'}")
        cfg = None
    else:
        cfg = replace(PRESETS[args.preset or "cpu"], **overrides)
    entry = train(args.data, args.out, cfg, resume=args.resume, force=args.force,
                  progress=not args.no_progress, max_batches=args.max_batches,
                  epochs=args.epochs, device=args.device,
                  checkpoint_s=60.0 * args.checkpoint_minutes)
    val = entry.get("val")
    msg = f"trained {entry.get('epoch', 0)} epochs into {args.out}"
    if val:
        msg += f"; val accuracy@0.25 {100 * (val['accuracy']['0.25'] or 0):.2f}%"
    if torchrun_rank()[0] == 0:  # data-parallel: one report, rank 0's (which validated)
        print(msg)
    return 0
