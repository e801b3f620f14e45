"""benchmarks/bench_loss_terms.py: each loss term's gradient on the trunk, the heads left out."""

from __future__ import annotations

import pytest
import torch

from transplanter.perception.loss import LossWeights
from transplanter.perception.lrgn import LRGN, LRGNConfig

TINY = dict(drm_channels=64, branch_channels=32, shallow_channels=16, fuse_channels=32,
            head_channels=16, dropout=0.0)


def _batch(b=2, size=32, k=120):
    torch.manual_seed(0)
    region = torch.zeros(b, size, size)
    region[:, 10:14, 12:16] = 0.8
    angle_bin = torch.full((b, size, size), -1, dtype=torch.int64)
    angle_bin[:, 10:14, 12:16] = 7
    support = torch.full((b, size, size), -1, dtype=torch.int64)
    support[:, 5:20, 14] = 7
    return {"image": torch.randint(0, 256, (b, size, size, 3), dtype=torch.uint8),
            "region": region, "angle_bin": angle_bin, "width": region * 0.3,
            "support_bin": support, "support_width": (support >= 0).float() * 0.3}


def test_the_norms_scale_with_their_weight_and_leave_the_heads_out(benchmark_module):
    bench = benchmark_module("bench_loss_terms")
    model = LRGN(LRGNConfig.named("lrgn", **TINY)).eval()
    batch = _batch()
    one = bench.trunk_norms(model, batch, LossWeights(mask="support"))
    fifty = bench.trunk_norms(model, batch, LossWeights(mask="support", region=50.0))
    assert fifty["region"][1] == pytest.approx(50.0 * one["region"][1], rel=1e-4)
    assert fifty["angle"] == pytest.approx(one["angle"], rel=1e-6)
    assert all(v > 0 for _, v in one.values())
    # The same norm by hand: backward of the angle term alone, summed over the non-head
    # parameters (the heads' own gradients would add to it).
    from transplanter.perception.loss import grasp_loss
    from transplanter.perception.lrgn import normalise

    model.zero_grad()
    out = model(normalise(batch["image"]), dense_angle=False)
    terms = grasp_loss(out, batch["region"], batch["angle_bin"], batch["width"],
                       LossWeights(mask="support"), batch["support_bin"], batch["support_width"])
    (10.0 * terms["angle"]).backward()
    sq = {True: 0.0, False: 0.0}
    for name, p in model.named_parameters():
        if p.grad is not None:
            sq[name.split(".")[0].endswith("_head")] += float((p.grad ** 2).sum())
    assert one["angle"][1] == pytest.approx(sq[False] ** 0.5, rel=1e-4)
    assert sq[True] > 0
