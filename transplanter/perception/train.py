"""Training LRGN on a dataset folder, with exact resume and reproducible runs.

A run folder RUN holds:
  checkpoint.pt  the full state after the last finished epoch (model, optimiser,
                 torch RNG state, epoch, history, best score), written atomically
  weights.pt     the model of the best validation epoch (what GraspDetector loads), with the
                 decoding constants calibrated on the validation split: the empty-cell
                 threshold and the width calibration (evaluate.calibrated_validation), and
                 the smoothing they hold for (sigma_input_px)
  history.json   per-epoch losses, learning rate, time and validation figures
A fixed seed fixes the initial weights, the sample order (a permutation drawn from
(seed, epoch)), the augmentations (drawn from (seed, epoch, index)) and dropout (the saved torch
RNG state), so `resume` continues an interrupted run exactly as if it had not stopped (a run
with a time budget, TrainConfig.minutes, stops wherever its budget ends).

Data-parallel: started by `torchrun --nproc_per_node N` (its RANK / WORLD_SIZE environment),
train runs on N processes (DistributedDataParallel, gloo on CPUs, nccl on GPUs). Each global
batch of batch_size crops is the one a single process takes, split into N equal slices, one a
rank, and the gradients are averaged, so the recipe and its schedule are the single process's;
only rank 0 validates and writes the run folder. What differs from one process: batch norm
normalises each rank's slice by its own statistics, and loss terms that average over labelled
pixels (masks "region", "support") average each slice's, not the batch's.

Presets:
  paper  Adam lr 1e-3, batch 16, 200 epochs, lr halved every 50 epochs, 350 px input, fp32
         (the paper's recipe, for a GPU).
  cpu    the same optimiser at 128 px input (the 350 px crops resized by 0.37), batch 16,
         bfloat16 autocast where the CPU runs it fast + channels_last and a compiled loss,
         20 epochs with the lr halved every 8, and angle / width targets along the
         seedling's skeleton as well as on the grasp region (LossWeights.mask = "support":
         loss.py says why). Why 128 px: a step costs about a seventh of one at 350 px (the
         pixels), while a 45 px grasp's 22 px jaw keeps ~8 input px and the grasp point's
         displacement from the cotyledons (up to ~30 mm, ~75 input px) stays inside the reach
         of the dilated module at 1/16.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from planning.atomic import atomic_path, write_text_atomic
from planning.label_file import LABEL_SETS
from transplanter.perception.data import (
    TARGETS,
    GraspDataset,
    dataset_view,
    portable_path,
    read_manifest,
)
from transplanter.perception.decoding import SIGMA_INPUT_PX
from transplanter.perception.detector import (
    BASELINES,
    CHECKPOINT_FORMAT,
    GraspDetector,
    architecture,
    build_model,
    load_checkpoint,
)
from transplanter.perception.encoding import AugmentConfig
from transplanter.perception.evaluate import calibrated_validation, detect_splits
from transplanter.perception.loss import LossWeights, grasp_loss
from transplanter.perception.lrgn import LRGN, LRGNConfig, normalise
from transplanter.perception.precision import PRECISIONS, resolve_precision

SCHEDULES = ("step", "cosine", "cosine-batch")
FREEZE_STAGES = ("s2", "s4", "s8", "s16")
"""Backbone stages a warm-started run may keep fixed (TrainConfig.freeze)."""
BUDGET_CLOCKS = {"wall": (time.perf_counter, "seconds"),
                 "cpu": (time.process_time, "cpu_seconds")}
"""TrainConfig.budget_clock: the clock the time budget reads, and the history key that keeps
each epoch's seconds on it."""
CHECKPOINT_S = 600.0
"""`train`'s default: the checkpoint is written again every 10 minutes inside an epoch, so an
interrupted epoch loses at most that much of its training."""


ANY = object()
"""REMOVED_TRAINING's mark of a field that any value may leave (a knob of speed, not of what is
trained)."""
REMOVED_TRAINING = {"window": 1.0, "zoom": 0.0, "zoom_share": ANY, "zoom_jitter_mm": ANY,
                    "heights": False, "height_lr_factor": ANY, "offset_repeat": 1,
                    "compile_model": ANY, "loss.region_positive": 0.0,
                    "loss.region_softmax": 0.0}
"""Recipe fields this version does not train with, each with its inert value: a stored recipe
may name one only at that value (TrainConfig.from_dict)."""


@dataclass(frozen=True)
class TrainConfig:
    """One training recipe (plain data, stored in the checkpoint)."""

    variant: str = "lrgn"  # LRGNConfig.named variant (ablations: baseline, +drm, ...) or a
    #                        baseline of the paper's Table 3 ("grconvnet", "ggcnn2":
    #                        detector.BASELINES)
    epochs: int = 200  # passes over the training split (with repeats: over the epoch's pool)
    batch_size: int = 16  # crops per optimiser step
    lr: float = 1e-3  # Adam learning rate
    schedule: str = "step"  # "step" (x lr_gamma every lr_step_epochs), "cosine" (to lr_min, one
    #                         lr an epoch) or "cosine-batch" (to lr_min, a new lr each batch)
    lr_step_epochs: int = 50  # step schedule: the lr is multiplied by lr_gamma this often
    lr_gamma: float = 0.5  # step schedule: lr factor per step
    lr_min: float = 1e-5  # cosine schedule: the lr of the last epoch
    weight_decay: float = 0.0  # Adam L2 weight decay
    input_size: int = 350  # network input (crops are resized to input_size x input_size)
    precision: str = "fp32"  # "auto" (bf16 where the device runs it fast), "fp32" or "bf16"
    compile_loss: bool = False  # torch.compile the loss (a fused kernel, faster on CPU)
    init: str = ""  # warm start: a weights.pt of `transplanter train` whose model starts the run
    val_every: int = 5  # validate with the rectangle metric every this many epochs (and last)
    seed: int = 0  # seeds weights, sample order, augmentation and dropout
    imagenet: str = ""  # optional local torchvision MobileNetV2 ImageNet weights file
    target: str = "region"  # region head's target: "region" (binary) or "quality" (graded;
    #                         data.TARGETS)
    labels: str = "physical"  # the label set the targets and validation come from
    #                           (planning.label_file.LABEL_SETS): the oracle's physical grasps
    #                           or the paper's, drawn from the image
    freeze: str = ""  # warm starts: backbone blocks up to this stage ("s2", "s4", "s8", "s16")
    #                   stay fixed, batch norm statistics included (MobileNetV2Features.freeze)
    shifted_repeat: int = 1  # each training crop whose reference grasp the oracle moved off the
    #                          stem base (data.SHIFT_MM) comes this many times an epoch, each
    #                          copy augmented its own way (GraspDataset.epoch_pool)
    empty_repeat: int = 1  # each training crop of an empty cell comes this many times an epoch
    #                        (the empty call's negatives weighed up; GraspDataset.epoch_pool)
    minutes: float = 0.0  # time budget: training stops after the batch that reaches this
    #                       many minutes of training (its batches, resumed parts included; not
    #                       validation), the epoch it cuts short validated as the last (0: none)
    budget_clock: str = "wall"  # what `minutes` counts: "wall" (elapsed time) or "cpu" (this
    #                             process's CPU time over all its threads, data-loader workers
    #                             not counted): arms that share a machine get the same work
    folder_repeat: tuple = ()  # one count per training folder (data.source_folders: a pack's
    #                            packed folders one by one), in the order given: its crops
    #                            come that many times an epoch (e.g. to weigh a small tray
    #                            standard up); empty: once each
    loss: LossWeights = field(default_factory=LossWeights)  # weights of the three BCE terms
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # training augmentation

    def __post_init__(self):
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {self.target!r}")
        if self.labels not in LABEL_SETS:
            raise ValueError(f"labels must be one of {LABEL_SETS}, got {self.labels!r}")
        if self.labels == "paper" and self.target == "quality":
            raise ValueError("target 'quality' is the oracle's graded map, which the paper's "
                             "labels have none of: train them with target 'region'")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        for name in ("epochs", "batch_size", "lr_step_epochs", "input_size", "val_every",
                     "shifted_repeat", "empty_repeat"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (isinstance(self.minutes, (int, float)) and math.isfinite(self.minutes)
                and self.minutes >= 0):
            raise ValueError(f"minutes must be >= 0 (0: no time budget), got {self.minutes!r}")
        if self.budget_clock not in BUDGET_CLOCKS:
            raise ValueError(f"budget_clock must be one of {BUDGET_CLOCKS}, got "
                             f"{self.budget_clock!r}")
        for name in ("shifted_repeat", "empty_repeat"):
            if not isinstance(getattr(self, name), int):
                raise ValueError(f"{name} must be a whole number >= 1, got "
                                 f"{getattr(self, name)!r}")
        if (not isinstance(self.folder_repeat, (tuple, list))
                or not all(isinstance(r, int) and r >= 1 for r in self.folder_repeat)):
            raise ValueError(f"folder_repeat must be whole numbers >= 1, one per training "
                             f"folder (a pack's folders one by one), got {self.folder_repeat!r}")
        object.__setattr__(self, "folder_repeat", tuple(self.folder_repeat))
        if self.freeze and self.freeze not in FREEZE_STAGES:
            raise ValueError(f"freeze must be one of {FREEZE_STAGES} (or empty), got "
                             f"{self.freeze!r}")
        if self.variant not in BASELINES:
            LRGNConfig.named(self.variant)
        elif self.imagenet:
            raise ValueError(f"--imagenet loads MobileNetV2 weights, which {self.variant} has "
                             "none of")
        elif self.freeze:
            raise ValueError(f"--freeze fixes MobileNetV2 blocks, which {self.variant} has none "
                             "of")
        if self.freeze and not (self.init or self.imagenet):
            raise ValueError(f"freeze {self.freeze!r} keeps trained blocks fixed: it needs a warm "
                             "start (--init WEIGHTS or --imagenet FILE)")

    def to_dict(self) -> dict:
        return json.loads(json.dumps(asdict(self)))

    @staticmethod
    def from_dict(d: dict) -> TrainConfig:
        """The recipe of a to_dict(); a recipe that names a training path this version lacks
        (REMOVED_TRAINING) at anything but its inert value is a one-line ValueError."""
        d = dict(d)
        loss = dict(d.get("loss", {}))
        for key, inert in REMOVED_TRAINING.items():
            section, name = (loss, key.removeprefix("loss.")) if key.startswith("loss.") else (
                d, key)
            if name in section and inert is not ANY and section[name] != inert:
                raise ValueError(f"train_config: {key} {section[name]!r} names a training path "
                                 f"this version no longer has (only {key} {inert!r})")
            section.pop(name, None)
        known = {f.name for f in fields(TrainConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown TrainConfig fields {unknown}")
        if "loss" in d:
            d["loss"] = LossWeights(**loss)
        if "augment" in d:
            a = dict(d["augment"])
            a["scale"] = tuple(a.get("scale", AugmentConfig().scale))
            d["augment"] = AugmentConfig(**a)
        return TrainConfig(**d)


PRESETS = {
    "paper": TrainConfig(),
    "cpu": TrainConfig(epochs=20, batch_size=16, lr_step_epochs=8, input_size=128,
                       precision="auto", compile_loss=True, val_every=4,
                       loss=LossWeights(mask="support")),
}


def adam(model: nn.Module, cfg: TrainConfig, dev: torch.device,
         fused: bool = True) -> torch.optim.Adam:
    """The run's Adam; fused (one kernel over all parameters instead of a dozen small ops per
    tensor) on the CPU and CUDA, which torch supports there. Its state dict is the unfused
    one's, so checkpoints resume either way."""
    return torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay,
                            fused=True if fused and dev.type in ("cpu", "cuda") else None)


def make_model(cfg: TrainConfig) -> nn.Module:
    if cfg.variant in BASELINES:
        cls, config_cls = BASELINES[cfg.variant]
        return cls(config_cls())
    model = LRGN(LRGNConfig.named(cfg.variant))
    if cfg.imagenet:
        model.backbone.load_imagenet(cfg.imagenet)
    return model


def warm_start(model: nn.Module, path: str) -> None:
    """Load the network of a weights file of `transplanter train` into model (the warm start
    of TrainConfig.init); a file of another architecture is a one-line ValueError."""
    trained = build_model(load_checkpoint(path), path)
    if type(trained) is not type(model) or trained.config != model.config:
        raise ValueError(f"--init {path}: its network ({trained.config.to_dict()}) is not the "
                         "one this run trains")
    model.load_state_dict(trained.state_dict())


def train_mode(model: nn.Module, frozen: list[nn.Module]) -> None:
    """The network in training mode, but for its frozen blocks (TrainConfig.freeze), whose
    batch norm keeps its running statistics."""
    model.train()
    for block in frozen:
        block.eval()


def lr_at(cfg: TrainConfig, epoch: int, step: int = 0, steps: int = 1) -> float:
    """The learning rate of batch `step` of `steps` in epoch `epoch` (both from 0), in closed
    form, so a resumed run with more epochs stretches a cosine schedule instead of restarting
    it. "cosine" holds one lr an epoch (the last epoch at lr_min: with two epochs the second
    runs at the floor); "cosine-batch" anneals across the batches, from lr at the first to
    lr_min at the last, which suits short warm-started runs."""
    if cfg.schedule == "step":
        return cfg.lr * cfg.lr_gamma ** (epoch // cfg.lr_step_epochs)
    if cfg.schedule == "cosine-batch":  # the fraction of the run's batches done
        t = min((epoch * steps + step) / max(cfg.epochs * steps - 1, 1), 1.0)
    else:  # of its epochs
        t = min(epoch / max(cfg.epochs - 1, 1), 1.0)
    return cfg.lr_min + (cfg.lr - cfg.lr_min) * 0.5 * (1.0 + math.cos(math.pi * t))


def train_step(model, optimizer, loss_fn, batch: dict, cfg: TrainConfig, precision: str,
               dev: torch.device, dense_angle: bool | None = None) -> dict:
    """One optimiser step on a collated batch; returns the detached loss terms. The angle
    logits stay at the heads' resolution (dense_angle False, the default unless the loss mask
    is "all") and the loss samples them at the labelled pixels."""
    batch = {k: v.to(dev, non_blocking=True) for k, v in batch.items()}
    x = normalise(batch["image"])
    if dense_angle is None:
        dense_angle = cfg.loss.mask == "all"
    with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=precision == "bf16"):
        out = model(x, dense_angle=dense_angle)
    terms = loss_fn(out, batch["region"], batch["angle_bin"], batch["width"], cfg.loss,
                    batch["support_bin"], batch["support_width"])
    optimizer.zero_grad(set_to_none=True)
    terms["loss"].backward()
    optimizer.step()
    return {k: v.detach() for k, v in terms.items()}


def weights_dict(model: nn.Module, cfg: TrainConfig, extra: dict | None = None) -> dict:
    """The part of a checkpoint GraspDetector needs."""
    return {
        "format": CHECKPOINT_FORMAT,
        "arch": architecture(model),
        "config": model.config.to_dict(),
        "input_size": cfg.input_size,
        "labels": cfg.labels,
        "empty_threshold": 0.5,
        "model": model.state_dict(),
        **(extra or {}),
    }


def save_atomic(obj: dict, path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def epoch_order(seed: int, epoch: int, n: int) -> np.ndarray:
    """The sample order of one epoch (a permutation drawn from (seed, epoch))."""
    return np.random.default_rng([seed, epoch, 7919]).permutation(n)


def epoch_items(pool: np.ndarray, seed: int, epoch: int) -> np.ndarray:
    """The items of one epoch, in order: the pool (GraspDataset.epoch_pool) permuted by
    epoch_order (without repeats the pool is arange(n), and this is epoch_order itself)."""
    return pool[epoch_order(seed, epoch, len(pool))]


def batches(dataset, order: np.ndarray, steps: int, batch_size: int, workers: int = 0,
            first: int = 0, rank: int = 0, world: int = 1):
    """The collated batches of one epoch from its batch `first` on: slices first..steps-1 of
    `order`, in this process or in `workers` DataLoader processes (the items do not depend on
    which); data-parallel, rank `rank` of `world` takes its equal part of each."""
    part = batch_size // world
    index = [[int(i) for i in order[k * batch_size + rank * part:k * batch_size
                                    + (rank + 1) * part]]
             for k in range(first, steps)]
    if workers == 0:
        return (collate([dataset[i] for i in idx]) for idx in index)
    return torch.utils.data.DataLoader(dataset, batch_sampler=index, num_workers=workers,
                                       collate_fn=collate, pin_memory=torch.cuda.is_available())


def collate(items: list[dict]) -> dict:
    return {k: torch.stack([it[k] for it in items]) for k in TARGET_KEYS}


TARGET_KEYS = ("image", "region", "angle_bin", "width", "support_bin", "support_width")
"""The tensors of a GraspDataset item that a training step uses."""


def torchrun_rank() -> tuple[int, int, int]:
    """(rank, world size, local rank) of this process as torchrun's environment gives them
    (RANK, WORLD_SIZE, LOCAL_RANK); (0, 1, 0) outside torchrun."""
    env = os.environ
    return (int(env.get("RANK", 0)), int(env.get("WORLD_SIZE", 1)),
            int(env.get("LOCAL_RANK", 0)))


def agreed(values: list[float], world: int, op: str = "sum") -> list[float]:
    """values reduced over the ranks ("sum", "mean" or "max"; as given with one process), the
    same on every rank."""
    if world == 1:
        return list(values)
    import torch.distributed as dist

    t = torch.tensor(values, dtype=torch.float64)
    dist.all_reduce(t, op=dist.ReduceOp.MAX if op == "max" else dist.ReduceOp.SUM)
    return (t / world if op == "mean" else t).tolist()


def train(data_dir, run_dir, cfg: TrainConfig | None = None, resume: bool = False,
          force: bool = False, progress: bool = True, max_batches: int | None = None,
          epochs: int | None = None, device: str = "cpu", workers: int = 0,
          checkpoint_s: float | None = CHECKPOINT_S) -> dict:
    """Train on one dataset folder or a list of them (their splits are joined) a new run with
    `cfg` (default: the cpu preset), or resume one with its saved
    recipe (`cfg` must then be None); `epochs` overrides the length in both cases.
    max_batches limits the batches per epoch (for timing, short arms and tests; a resumed run
    keeps its saved limit unless given another); device: a torch device
    string ("cpu", "cuda"; under torchrun a rank's own GPU); workers: processes that
    decode and augment batches (0: in this process, with the decoded crops cached; more, on a
    machine with cores to spare: the same batches); checkpoint_s: inside an epoch, write the
    checkpoint again after a batch once this many seconds have passed since the last one, so an
    interrupted epoch resumes from its last written batch, exactly (None: at epoch ends only).
    Under torchrun, data-parallel (module docstring). Returns the last history entry."""
    run_dir = Path(run_dir)
    rank, world, local_rank = torchrun_rank()
    own_group = world > 1 and not _dist_initialized()
    if own_group:
        import torch.distributed as dist

        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    try:
        return _train(data_dir, run_dir, cfg, resume, force, progress and rank == 0,
                      max_batches, epochs, device, workers, checkpoint_s, rank, world,
                      local_rank)
    finally:
        if own_group:
            dist.destroy_process_group()


def _dist_initialized() -> bool:
    import torch.distributed as dist

    return dist.is_available() and dist.is_initialized()


def _train(data_dir, run_dir: Path, cfg, resume, force, progress, max_batches, epochs, device,
           workers, checkpoint_s, rank, world, local_rank) -> dict:
    """train's body on rank `rank` of `world` (1: one process)."""
    ckpt_path = run_dir / "checkpoint.pt"
    if resume and force:
        raise ValueError("--resume and --force exclude each other")
    if resume:
        if cfg is not None:
            raise ValueError("a resumed run keeps its saved recipe: only --epochs may change")
        if not ckpt_path.is_file():
            raise ValueError(f"cannot resume: {ckpt_path} not found")
    elif run_dir.exists() and any(run_dir.iterdir()) and not force:
        raise ValueError(f"run folder {run_dir} exists and is not empty: pass --resume to "
                         "continue it or --force to start it again")
    state = None
    if resume:
        state = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        if state.get("format") != CHECKPOINT_FORMAT or "optimizer" not in state:
            raise ValueError(f"{ckpt_path} is not a training checkpoint of `transplanter train`")
        cfg = TrainConfig.from_dict(state["train_config"])
    cfg = cfg or PRESETS["cpu"]
    if epochs is not None:
        cfg = replace(cfg, epochs=epochs)
    if cfg.batch_size % world:
        raise ValueError(f"batch size {cfg.batch_size} does not split into {world} equal parts "
                         "(one a data-parallel process)")
    if world > 1:
        import torch.distributed as dist

        # Every rank has read the folder as it was before rank 0 writes into it.
        dist.barrier()

    dev = torch.device(device)
    if world > 1 and dev.type == "cuda":
        dev = torch.device("cuda", local_rank)
        device = str(dev)
    torch.manual_seed(cfg.seed)
    precision = resolve_precision(cfg.precision, dev)
    model = make_model(cfg).to(dev).to(memory_format=torch.channels_last)
    optimizer = adam(model, cfg, dev)
    history: list[dict] = []
    best = -1.0
    start_epoch = start_step = 0
    if state is not None:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rng"])
        if dev.type == "cuda" and "cuda_rng" in state:
            torch.cuda.set_rng_state(state["cuda_rng"], dev)
        history = list(state["history"])
        best = float(state["best"])
        start_epoch = int(state["epoch"])
        start_step = int(state.get("step", 0))
        if max_batches is None:  # a run cut short keeps its length when resumed
            max_batches = state.get("max_batches")
    elif cfg.init:
        warm_start(model, cfg.init)
    frozen = model.backbone.freeze(cfg.freeze) if cfg.freeze else []
    net = model
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        net = DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda"
                                      else None)

    data_dirs = [data_dir] if isinstance(data_dir, (str, Path)) else list(data_dir)
    view = dataset_view(data_dirs)
    train_set = GraspDataset(data_dirs, "train", cfg.input_size, cfg.augment, cfg.seed,
                             model.config.angle_classes, cache=workers == 0, target=cfg.target,
                             labels=cfg.labels)
    if cfg.target == "quality" and not train_set.labels_have("quality"):
        raise ValueError(f"{', '.join(map(str, data_dirs))}: its labels have no 'quality' map, "
                         f"which target {cfg.target!r} trains on: add it with `transplanter "
                         "dataset --out DIR --relabel`")
    if cfg.loss.mask == "support" and not train_set.labels_have("support"):
        raise ValueError(f"{', '.join(map(str, data_dirs))}: its labels have no 'support' "
                         "mask, which the loss mask "
                         "'support' (the cpu preset) trains on: render the dataset again with "
                         "`transplanter dataset`, or choose a recipe with mask 'region' or 'all'")
    val_dirs = [d for d in data_dirs if read_manifest(d, "val")]
    has_val = bool(val_dirs)
    pool = train_set.epoch_pool(cfg.shifted_repeat, cfg.folder_repeat, cfg.empty_repeat)
    steps = len(pool) // cfg.batch_size
    if steps == 0:
        raise ValueError(f"{len(pool)} training samples are fewer than one batch of "
                         f"{cfg.batch_size}")
    if max_batches is not None:
        steps = min(steps, max_batches)
    loss_fn = torch.compile(grasp_loss) if cfg.compile_loss else grasp_loss
    data_path = [portable_path(d) for d in data_dirs]
    writer = rank == 0
    if writer:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_text_atomic(run_dir / "train_config.json", json.dumps(cfg.to_dict(), indent=2))
    budget_s = 60.0 * cfg.minutes

    if start_step >= steps:
        raise ValueError(f"cannot resume: {ckpt_path} stopped after batch {start_step} of an "
                         f"epoch, and this run has {steps} batches an epoch")
    clock, clock_key = BUDGET_CLOCKS[cfg.budget_clock]
    spent_s = sum(h.get(clock_key, h["seconds"]) for h in history)  # of the finished epochs
    if budget_s:  # the budget's seconds
        bar = tqdm(total=round(budget_s), initial=min(round(spent_s), round(budget_s)),
                   desc="train", disable=not progress, dynamic_ncols=True,
                   bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} s of the budget{postfix}")
    else:
        bar = tqdm(total=cfg.epochs * steps, initial=start_epoch * steps + start_step,
                   desc="train", unit="batch", disable=not progress, dynamic_ncols=True)
    entry: dict = history[-1] if history else {}

    def checkpoint(epochs_done: int, **partial) -> None:
        """The full state, atomically: after `epochs_done` epochs and, inside the next one,
        `partial` (its batches done, their loss sums and seconds)."""
        save_atomic(
            {
                **weights_dict(model, cfg, {"view": view}),
                "optimizer": optimizer.state_dict(),
                "torch_rng": torch.get_rng_state(),
                **({"cuda_rng": torch.cuda.get_rng_state(dev)} if dev.type == "cuda" else {}),
                "epoch": epochs_done,
                **partial,
                "max_batches": max_batches,
                "history": history,
                "best": best,
                "train_config": cfg.to_dict(),
            },
            ckpt_path,
        )

    for epoch in range(start_epoch, cfg.epochs):
        if budget_s and spent_s >= budget_s:  # a resumed run whose budget is spent
            break
        train_mode(model, frozen)
        train_set.set_epoch(epoch)
        order = epoch_items(pool, cfg.seed, epoch)
        sums = {"loss": 0.0, "region": 0.0, "angle": 0.0, "width": 0.0}
        first = 0
        done_s = done_b = 0.0  # the epoch's seconds (wall, budget clock) before this process
        if epoch == start_epoch and start_step:
            first, sums, done_s = start_step, dict(state["sums"]), float(state["epoch_seconds"])
            done_b = float(state.get("epoch_budget_seconds", done_s))
        t0 = saved = time.perf_counter()
        b0 = clock()
        out_of_time = False
        done = first
        for step, batch in enumerate(batches(train_set, order, steps, cfg.batch_size, workers,
                                             first, rank, world), start=first):
            lr = lr_at(cfg, epoch, step, steps)  # the history keeps the epoch's last
            for group in optimizer.param_groups:
                group["lr"] = lr
            terms = train_step(net, optimizer, loss_fn, batch, cfg, precision, dev)
            for k in sums:
                sums[k] += float(terms[k].detach())
            done = step + 1
            now = time.perf_counter()
            used = spent_s + done_b + clock() - b0  # of the budget, this epoch's batches included
            # The ranks agree on stopping and on a checkpoint (any rank's clock decides).
            stop, save = agreed([budget_s > 0 and used >= budget_s,
                                 checkpoint_s is not None and done < steps
                                 and now - saved >= checkpoint_s], world, "max")
            bar.update(min(round(used), bar.total) - bar.n if budget_s else 1)
            bar.set_postfix(epoch=epoch + 1, loss=f"{sums['loss'] / done:.4f}", lr=f"{lr:.2e}")
            if stop:
                out_of_time = True
                break
            if save:
                partial = dict(zip(sums, agreed(list(sums.values()), world, "mean"),
                                   strict=True))
                if writer:
                    checkpoint(epoch, step=done, sums=partial, epoch_seconds=done_s + now - t0,
                               epoch_budget_seconds=done_b + clock() - b0)
                saved = time.perf_counter()
        *totals, seconds, budget_seconds = agreed(
            [*sums.values(), done_s + time.perf_counter() - t0, done_b + clock() - b0], world,
            "mean")
        # batches: those trained, fewer than the epoch's epoch_batches where the budget ended it
        entry = {"epoch": epoch + 1, "lr": lr, "seconds": seconds,
                 **({clock_key: budget_seconds} if clock_key != "seconds" else {}),
                 "batches": done,
                 "epoch_batches": steps, "images": done * cfg.batch_size,
                 "precision": precision,
                 **{f"train_{k}": v / done for k, v in zip(sums, totals, strict=True)}}
        spent_s += budget_seconds
        last = epoch + 1 == cfg.epochs or out_of_time
        if writer and has_val and ((epoch + 1) % cfg.val_every == 0 or last):
            detector = GraspDetector.from_model(model, cfg.input_size, device=device,
                                                precision=precision)
            detector.view = view
            val = calibrated_validation(*detect_splits(detector, val_dirs, "val", False,
                                                       cfg.labels))
            threshold = val["empty_threshold"]
            entry["val"] = val
            score = val["accuracy"]["0.25"] or 0.0
            bar.write(f"epoch {epoch + 1}: val accuracy@0.25 {100 * score:.2f}%, empty "
                      f"threshold {threshold:.3f}, precision {val['empty_precision']}, "
                      f"recall {val['empty_recall']}")
            if score >= best:
                best = score
                save_atomic(weights_dict(model, cfg, {"val": val, "epoch": epoch + 1,
                                                      "empty_threshold": threshold,
                                                      "width_calibration":
                                                          val["width_calibration"],
                                                      "sigma_input_px":
                                                          detector.sigma_input_px,
                                                      "data_dir": data_path, "view": view}),
                            run_dir / "weights.pt")
            train_mode(model, frozen)
        elif writer and not has_val and last:
            save_atomic(weights_dict(model, cfg, {"epoch": epoch + 1, "data_dir": data_path,
                                                  "view": view}),
                        run_dir / "weights.pt")
        history.append(entry)
        if writer:
            checkpoint(epoch + 1)
            write_text_atomic(run_dir / "history.json", json.dumps(history, indent=2))
        if out_of_time:
            break
    bar.close()
    if not math.isfinite(entry.get("train_loss", 0.0)):
        raise ValueError("training diverged (non-finite loss)")
    return entry


def calibrate(weights, data_dirs, out, force: bool = False, precision: str = "auto",
              progress: bool = True) -> dict:
    """Calibrate the decoding constants of trained weights again on the validation splits of
    data_dirs, as training does after each validated epoch (evaluate.calibrated_validation:
    the empty threshold and the width calibration), and write the weights with them to `out`
    (atomically; an existing file only with force, `out` may then be `weights` itself), with
    the detector's smoothing (decoding.SIGMA_INPUT_PX), which the threshold depends on.
    Returns the validation dict scored with the new constants; the checkpoint's "val" becomes
    it and "calibrated_on" names the folders."""
    out = Path(out)
    if out.exists() and not force:
        raise ValueError(f"{out} exists: pass --force to replace it")
    ckpt = load_checkpoint(weights)
    detector = GraspDetector(weights, precision=precision, width_calibration=False,
                             sigma_input_px=SIGMA_INPUT_PX)
    val = calibrated_validation(*detect_splits(detector, data_dirs, "val", progress,
                                               detector.trained_labels))
    ckpt.update({"empty_threshold": val["empty_threshold"],
                 "width_calibration": val["width_calibration"], "val": val,
                 "sigma_input_px": detector.sigma_input_px,
                 "calibrated_on": [portable_path(d) for d in data_dirs]})
    out.parent.mkdir(parents=True, exist_ok=True)
    save_atomic(ckpt, out)
    return val
