"""LRGN on this CPU: training-step and inference time, fp32 against bfloat16 autocast.

Prints one table: median seconds of `--repeats` timed runs (after one warm-up) of
  train step  forward + loss + backward + Adam step on a batch of random crops
  inference   forward + sigmoid on a batch (no grad)
for each input size, precision and (training) the eager or torch.compile'd loss; the ratio
column is the speed-up over the fp32 eager row of the same size and kind.

    .venv/bin/python benchmarks/bench_perception.py [--sizes 224 350] [--batch 8] [--repeats 3]
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import torch

from transplanter.perception.loss import grasp_loss
from transplanter.perception.lrgn import LRGN, count_flops, count_parameters


def median_time(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def train_step(model, opt, loss_fn, x, targets, precision: str) -> None:
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
        out = model(x)
    loss = loss_fn(out, *targets)["loss"]
    opt.zero_grad()
    loss.backward()
    opt.step()


@torch.no_grad()
def infer(model, x, precision: str) -> None:
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
        {k: torch.sigmoid(v.float()) for k, v in model(x).items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[224, 350])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.manual_seed(0)
    model = LRGN().to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), 1e-4)
    compiled = torch.compile(grasp_loss)
    print(f"LRGN: {count_parameters(model) / 1e6:.2f} M parameters, "
          f"{count_flops(model, 350) / 1e9:.2f} GFLOPs at 350 x 350; "
          f"{torch.get_num_threads()} threads, batch {args.batch}")
    print(f"{'kind':<11} {'size':>4} {'precision':<9} {'loss':<8} {'s/batch':>8} "
          f"{'img/s':>7} {'ratio':>6}")
    for size in args.sizes:
        b = args.batch
        x = torch.randn(b, 3, size, size).contiguous(memory_format=torch.channels_last)
        region = (torch.rand(b, size, size) > 0.98).float()
        angle_bin = torch.where(region > 0, torch.randint(0, 120, (b, size, size)), -1)
        width = region * 0.2
        base = None
        for precision, loss_name in (("fp32", "eager"), ("bf16", "eager"),
                                     ("bf16", "compiled")):
            loss_fn = compiled if loss_name == "compiled" else grasp_loss

            model.train()
            t = median_time(functools.partial(train_step, model, opt, loss_fn, x,
                                              (region, angle_bin, width), precision),
                            args.repeats)
            base = base or t
            print(f"{'train step':<11} {size:>4} {precision:<9} {loss_name:<8} {t:>8.3f} "
                  f"{b / t:>7.2f} {base / t:>6.2f}")
        base = None
        for precision in ("fp32", "bf16"):
            model.eval()
            t = median_time(functools.partial(infer, model, x, precision), args.repeats)
            base = base or t
            print(f"{'inference':<11} {size:>4} {precision:<9} {'-':<8} {t:>8.3f} "
                  f"{b / t:>7.2f} {base / t:>6.2f}")


if __name__ == "__main__":
    main()
