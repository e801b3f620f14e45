"""How much each term of the LRGN loss moves the shared layers: the gradient norm of each
weighted term on the network's trunk (everything but the three heads), on training batches.

    .venv/bin/python benchmarks/bench_loss_terms.py [--weights models/lrgn/weights.pt]
        [--data data/train-128-s3000-top] [--target quality] [--batches 3] [--batch-size 16]
        [--region-weights 1 50]

The heads each get their own term's gradient, and Adam scales each parameter's step, so what
the terms compete for is the trunk (backbone, DRM, PAG, DGFM, MAM). The region head's map sets
the grasp point, the part of the grasp that costs most (benchmarks/bench_misses.py), but its
term is a mean over all pixels of a map that is mostly background, while the angle and width
terms are means over the few labelled pixels. One row per term and region weight: the term's
value, its weighted gradient norm on the trunk (median over the batches) and its share of the
three. The angle and width weights are the recipe's (10 and 5); the backbone is fixed up to
stride 8 as in the shipped recipe (--freeze s8).
"""

from __future__ import annotations

import argparse
import os
import statistics
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from results_page import table  # noqa: E402

from transplanter.perception.data import GraspDataset  # noqa: E402
from transplanter.perception.loss import LossWeights, grasp_loss  # noqa: E402
from transplanter.perception.lrgn import normalise  # noqa: E402
from transplanter.perception.train import (  # noqa: E402
    PRESETS,
    collate,
    make_model,
    train_mode,
    warm_start,
)

TERMS = ("region", "angle", "width")


def trunk_norms(model, batch: dict, weights: LossWeights) -> dict[str, tuple[float, float]]:
    """{term: (value, gradient norm of the weighted term on the trunk's trainable
    parameters)} of one batch."""
    trunk = [p for n, p in model.named_parameters()
             if p.requires_grad and not n.split(".")[0].endswith("_head")]
    out = model(normalise(batch["image"]), dense_angle=False)
    terms = grasp_loss(out, batch["region"], batch["angle_bin"], batch["width"], weights,
                       batch["support_bin"], batch["support_width"])
    norms = {}
    for k in TERMS:
        grads = torch.autograd.grad(getattr(weights, k) * terms[k], trunk, retain_graph=True,
                                    allow_unused=True)
        sq = sum(float((g.float() ** 2).sum()) for g in grads if g is not None)
        norms[k] = (float(terms[k].detach()), sq ** 0.5)
    return norms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", type=Path, default=Path("models/lrgn/weights.pt"))
    ap.add_argument("--data", type=Path, default=Path("data/train-128-s3000-top"))
    ap.add_argument("--target", choices=("region", "quality"), default="quality")
    ap.add_argument("--batches", type=int, default=3)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--region-weights", type=float, nargs="+", default=[1.0, 50.0])
    args = ap.parse_args()
    if not args.weights.exists():
        ap.error(f"--weights {args.weights}: no such file")
    if not (args.data / "manifest.csv").is_file():
        ap.error(f"--data {args.data}: not a dataset folder (no manifest.csv; `make data-top` "
                 "renders the training folders)")
    torch.manual_seed(0)
    cfg = PRESETS["cpu"]
    model = make_model(cfg).to(memory_format=torch.channels_last)
    warm_start(model, str(args.weights))
    train_mode(model, model.backbone.freeze("s8"))
    data = GraspDataset(args.data, "train", cfg.input_size, cfg.augment, 0,
                        model.config.angle_classes, cache=False, target=args.target)
    rng = np.random.default_rng(0)
    batches = [collate([data[int(i)] for i in rng.choice(len(data), args.batch_size,
                                                         replace=False)])
               for _ in range(args.batches)]
    rows = []
    for rw in args.region_weights:
        weights = LossWeights(region=rw, angle=cfg.loss.angle, width=cfg.loss.width,
                              mask=cfg.loss.mask)
        per = [trunk_norms(model, b, weights) for b in batches]
        med = {k: (statistics.median(p[k][0] for p in per),
                   statistics.median(p[k][1] for p in per)) for k in TERMS}
        total = sum(v[1] for v in med.values())
        rows += [(f"{rw:g}", k, f"{getattr(weights, k):g}", f"{med[k][0]:.4f}",
                  f"{med[k][1]:.4g}", f"{100 * med[k][1] / total:.1f} %") for k in TERMS]
    print(f"`{args.weights}` on `{args.data}` (target {args.target}), median of "
          f"{args.batches} batches of {args.batch_size}:\n")
    print(table(("region weight", "term", "weight", "value", "trunk gradient norm", "share"),
                rows))


if __name__ == "__main__":
    main()
