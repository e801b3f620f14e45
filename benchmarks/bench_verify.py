"""Grasp verification speed and the depth model's verdicts against the truth.

Prints two tables:
1. time to verify one grasp and one whole tray (median of repeats), truth and depth models,
   with the time to build each model, against a baseline measured in the same run: FCL's bare
   box-mesh distance query through the broadphase (what one sweep check cannot be faster than);
2. depth vs truth verdicts over many grasps (each cell's oracle candidates and random grasps
   around its stem): false accepts (truth rejects, depth accepts: must be 0) and the
   false-reject rate (truth accepts, depth rejects), for the default conservative model and for
   a model that takes a shadow's far end as empty.

Usage: .venv/bin/python benchmarks/bench_verify.py [--tray-type 128] [--trays 2] [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import fcl
import numpy as np
from tqdm import tqdm

from planning.depth_model import DepthModelConfig, depth_world_model
from planning.verifier import GraspVerifier
from sim.labels import oracle_candidates, oracle_grasp
from sim.renderer import TrayRenderer
from sim.world import WorldConfig, grow_tray


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def _timing(truth, image, grasps, repeats: int) -> tuple[float, list[tuple]]:
    """Bare FCL baseline (s) and rows (model, build s, per grasp s, per tray s, grasps)."""
    ver_truth, build_truth = _timed(lambda: GraspVerifier(truth))
    depth, build_model = _timed(lambda: depth_world_model(image.depth, image.camera, truth))
    ver_depth, build_depth = _timed(lambda: GraspVerifier(depth))
    x, y = grasps[next(iter(grasps))][:2]
    blade = fcl.CollisionObject(fcl.Box(0.002, 0.006, 0.25),
                                fcl.Transform(np.array([x, y, 0.095])))

    def bare() -> None:
        for _ in range(100):
            data = fcl.DistanceData(fcl.DistanceRequest(), fcl.DistanceResult())
            ver_truth._manager.distance(blade, data, fcl.defaultDistanceCallback)

    t_bare = _median_time(bare, repeats) / 100
    rows = []
    for name, ver, build in (("truth", ver_truth, build_truth),
                             ("depth", ver_depth, build_model + build_depth)):
        t_tray = _median_time(lambda v=ver: v.verify_tray(grasps), repeats)
        rows.append((name, build, t_tray / len(grasps), t_tray, len(grasps)))
    return t_bare, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tray-type", type=int, default=128)
    ap.add_argument("--trays", type=int, default=2, help="trays for the verdict comparison")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--random-grasps", type=int, default=6, help="random grasps per cell")
    args = ap.parse_args()

    config = WorldConfig(tray_type=args.tray_type)
    renderer = None
    verdicts: dict[str, dict] = {"default": {}, "reach 0": {}}
    rng = np.random.default_rng(0)
    for seed in tqdm(range(args.trays), desc="trays"):
        tray = grow_tray(config, seed)
        truth = tray.world_model()
        if renderer is None:
            renderer = TrayRenderer(tray)
        else:
            renderer.set_world(tray)
        image = renderer.render(depth=True, label=False)
        grasps = {(c.row, c.col): oracle_grasp(tray, c.row, c.col) for c in truth.cells}
        grasps = {rc: g for rc, g in grasps.items() if g is not None}
        if seed == 0:
            t_bare, timing_rows = _timing(truth, image, grasps, args.repeats)
        ver_truth = GraspVerifier(truth)
        ver_depth = {
            "default": GraspVerifier(depth_world_model(image.depth, image.camera, truth)),
            "reach 0": GraspVerifier(depth_world_model(
                image.depth, image.camera, truth, DepthModelConfig(occlusion_reach=0.0))),
        }
        for cell in truth.cells:
            if cell.empty:
                continue
            rc = (cell.row, cell.col)
            cands = list(oracle_candidates(tray, *rc))
            for _ in range(args.random_grasps):
                x, y = cell.stem_base[:2] + rng.normal(0.0, 0.002, 2)
                cands.append((x, y, rng.uniform(0.0, math.pi), rng.uniform(0.004, 0.02)))
            for g in cands:
                t_ok = ver_truth.verify(g, rc).ok
                for name, ver in ver_depth.items():
                    key = (t_ok, ver.verify(g, rc).ok)
                    verdicts[name][key] = verdicts[name].get(key, 0) + 1

    print(f"\nVerification time, {args.tray_type}-cell tray, median of {args.repeats} "
          f"(baseline: one bare FCL broadphase distance query of a blade sweep = "
          f"{t_bare * 1e6:.1f} us)")
    print(f"{'model':8} {'build (s)':>10} {'per grasp (ms)':>15} {'per tray (ms)':>14} "
          f"{'grasps':>7} {'x baseline':>11}")
    for name, build, per, tray_t, n in timing_rows:
        print(f"{name:8} {build:10.2f} {per * 1e3:15.3f} {tray_t * 1e3:14.1f} {n:7d} "
              f"{per / t_bare:11.1f}")

    print(f"\nDepth vs truth verdicts over {args.trays} trays (oracle candidates + "
          f"{args.random_grasps} random grasps per cell)")
    print(f"{'depth model':12} {'grasps':>7} {'truth ok':>9} {'false acc.':>11} "
          f"{'false rej. rate':>16}")
    for name, conf in verdicts.items():
        total = sum(conf.values())
        t_ok = conf.get((True, True), 0) + conf.get((True, False), 0)
        fa = conf.get((False, True), 0)
        fr = conf.get((True, False), 0) / max(t_ok, 1)
        print(f"{name:12} {total:7d} {t_ok:9d} {fa:11d} {fr:16.1%}")


if __name__ == "__main__":
    main()
