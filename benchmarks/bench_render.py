"""Render + crop + label throughput of whole trays (cells per second), 32- and 128-cell trays.

For each tray type and repeat (a new seed each time) it times: growing the tray (sim.world),
loading its geometry into the reusable TrayRenderer (sim.renderer), rendering the tray camera's
colour image (sim.camera.CameraConfig), cutting the 350 x 350 crops (sim.crops) and computing
every cell's dense labels (sim.labels). The baseline, measured in the same run, builds a fresh
Drake diagram per tray (add_tray_scene: plant + SceneGraph + RgbdSensor) and renders it, as a
one-off render would.
Two more columns say what top-view crops (`transplanter dataset --view top`, planning.ortho)
add to a tray: the depth image, and the top view's crops over the camera's.
"pipelined" is how `transplanter dataset` runs a tray: the labels (and their npz encoding) in a
second process (sim.dataset.LabelWorker) while this one grows, loads, renders and crops; the
"serial" total is the sum of the stages in one process, the baseline it is compared with.
Target: a whole 128-cell tray in under 2 s.

    .venv/bin/python benchmarks/bench_render.py [--repeats 3] [--trays 32 128]
        [--results docs/results.md]
"""

from __future__ import annotations

import argparse
import statistics
import time

from results_page import provenance, publish, table

from sim.crops import cut_crops, cut_view_crops
from sim.dataset import DatasetSpec, LabelWorker, tray_seed
from sim.labels import dense_labels
from sim.renderer import TrayRenderer
from sim.scene import add_tray_scene, render_scene
from sim.world import WorldConfig, grow_tray

STAGES = ("grow", "load", "render", "crop", "label")
TOP = ("depth", "top crop")
"""What top-view crops add (not in the serial total): rendering the depth image as well, and
sim.crops.cut_view_crops "top" (planning.ortho) instead of the camera's crops."""


def time_reusable(renderer: TrayRenderer, tray_type: int, seed: int) -> dict[str, float]:
    t = [time.perf_counter()]
    world = grow_tray(WorldConfig(tray_type=tray_type), seed)
    model = world.world_model()
    t.append(time.perf_counter())
    renderer.set_world(world)
    t.append(time.perf_counter())
    rgb = renderer.render(depth=False, label=False).rgb
    t.append(time.perf_counter())
    crops = cut_crops(rgb, renderer.camera, model)
    t.append(time.perf_counter())
    for c in crops:
        dense_labels(world, c.row, c.col, c.frame)
    t.append(time.perf_counter())
    out = {name: t[k + 1] - t[k] for k, name in enumerate(STAGES)}
    t0 = time.perf_counter()
    shot = renderer.render(depth=True, label=False)
    t1 = time.perf_counter()
    cut_view_crops("top", shot.rgb, shot.depth, renderer.camera, model)
    out["depth"] = t1 - t0 - out["render"]
    out["top crop"] = time.perf_counter() - t1 - out["crop"]
    return out


def time_pipelined(renderer: TrayRenderer, worker: LabelWorker, tray: int) -> float:
    """Wall seconds for tray `tray` of the worker's spec: labels in the worker process, grow +
    load + render + crop here, until both halves are done."""
    t0 = time.perf_counter()
    worker.submit(tray)
    world = grow_tray(worker.spec.world, tray_seed(worker.spec.seed, tray))
    model = world.world_model()
    renderer.set_world(world)
    rgb = renderer.render(depth=False, label=False).rgb
    crops = cut_crops(rgb, renderer.camera, model)
    files = worker.result(tray)
    if len(files) != len(crops):
        raise RuntimeError(f"{len(crops)} crops but {len(files)} label files")
    return time.perf_counter() - t0


def time_fresh_diagram(tray_type: int, seed: int) -> float:
    """Seconds to grow a tray, build its full scene diagram and render the colour image."""
    from pydrake.systems.framework import DiagramBuilder

    t0 = time.perf_counter()
    world = grow_tray(WorldConfig(tray_type=tray_type), seed)
    builder = DiagramBuilder()
    scene = add_tray_scene(builder, world)
    diagram = builder.Build()
    render_scene(scene, diagram.CreateDefaultContext())
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="trays per type (median)")
    parser.add_argument("--trays", type=int, nargs="+", default=[32, 128], help="tray types")
    parser.add_argument("--results", help="rewrite the 'render' section of this results page")
    args = parser.parse_args()

    renderer = TrayRenderer()
    renderer.set_world(grow_tray(WorldConfig(tray_type=32), 999))
    renderer.render(depth=False, label=False)  # the first render sets up the GL context
    header = (["tray"] + [f"{s} s" for s in STAGES]
              + ["serial s", "pipelined s", "cells/s", "serial / pipelined", "render-only s",
                 "fresh s", "fresh / reusable"] + [f"+{s} s" for s in TOP])
    rows = []
    for tray_type in args.trays:
        runs = [time_reusable(renderer, tray_type, seed) for seed in range(args.repeats)]
        med = {s: statistics.median(r[s] for r in runs) for s in STAGES + TOP}
        total = statistics.median(sum(r[s] for s in STAGES) for r in runs)
        scene_s = statistics.median(r["grow"] + r["load"] + r["render"] for r in runs)
        spec = DatasetSpec(seed=0, world=WorldConfig(tray_type=tray_type))
        with LabelWorker(spec, renderer.camera) as worker:
            time_pipelined(renderer, worker, args.repeats)  # starts the worker process
            pipe = statistics.median(time_pipelined(renderer, worker, k)
                                     for k in range(args.repeats))
        fresh = statistics.median(time_fresh_diagram(tray_type, seed)
                                  for seed in range(args.repeats))
        rows.append([tray_type] + [f"{med[s]:.2f}" for s in STAGES]
                    + [f"{total:.2f}", f"{pipe:.2f}", f"{tray_type / pipe:.1f}",
                       f"{total / pipe:.2f}", f"{scene_s:.2f}", f"{fresh:.2f}",
                       f"{fresh / scene_s:.2f}"] + [f"{med[s]:.2f}" for s in TOP])
    command = ["python", "benchmarks/bench_render.py", "--repeats", str(args.repeats),
               "--trays", *map(str, args.trays)]
    publish("\n\n".join([
        provenance(command),
        f"Median of {args.repeats} trays per type; cells/s from the pipelined time; "
        "render-only: grow + load + render with the reusable TrayRenderer; fresh: grow + a new "
        "add_tray_scene diagram + render; +depth, +top crop: what top-view crops cost over the "
        "camera's, not in the totals.",
        table(header, rows)]), args.results, "render")


if __name__ == "__main__":
    main()
