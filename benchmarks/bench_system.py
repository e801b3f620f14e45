"""Planning throughput of the full system: perception + verification + motion, cells per second.

Runs the plain steps the diagram's systems run (transplanter.tray_perception.TrayPerception,
then transplanter.tray_planner.TrayPlanner.plan_next: planning.selection's GraspSelector, the
verifier on the ranked candidates and the refinements of those it rejects, planning.motion for
the first verified one; with verify depth the head camera's two captures per grasp are rendered
and counted) over a whole tray without simulating it, for several perception / verify modes,
and prints the median of the repeats, the seedlings planned and the ratio against the baseline
measured in the same run: fixed perception without verification (motion planning alone). The
target: at least 10 cells per second (the fastest commercial lines place about 10 plants per
second).

    .venv/bin/python benchmarks/bench_system.py [--tray-type 128] [--seed 0] [--repeats 3]
        [--results docs/results.md]

`--results PAGE` also rewrites the page's "system" section with this run's table.

lrgn rows run only when the shipped weights exist (their time includes the detector on every
crop; the renders of the tray camera are the camera's and are not counted, the head captures
are).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
from results_page import provenance, table, write_section

from sim.world import grow_tray
from transplanter.scenario import Scenario
from transplanter.tray_planner import CellRecord, TrayPlanner

MODES = (("fixed", "off"), ("fixed", "truth"), ("oracle", "truth"), ("oracle", "depth"),
         ("lrgn", "off"), ("lrgn", "truth"), ("lrgn", "depth"))


def scenario_of(tray_type: int, seed: int, perception: str, verify: str,
                weights: str | None = None) -> Scenario:
    """The default scenario on a tray_type tray grown from seed, with these perception and
    verify modes (and LRGN weights file, when given)."""
    return Scenario().with_overrides(tray_type=tray_type, seed=seed, perception=perception,
                                     verify=verify, weights=weights)


def plan_records(scenario: Scenario, rgb: np.ndarray | None, depth: np.ndarray | None = None,
                 tray_world=None) -> tuple[float, tuple[CellRecord, ...], TrayPlanner]:
    """(seconds, CellRecords in the planning order labelled by the audit, the TrayPlanner after
    the tray: its places, its belief X_NB) of perceiving and planning every cell of the tray
    (grown from the scenario, or tray_world when given) from the tray camera's colour image rgb
    and depth image, each step starting where the last one ended (the trajectories run back to
    back, not simulated)."""
    from sim.camera import camera_model
    from transplanter.damage import label_records
    from transplanter.head_camera import head_sensor
    from transplanter.tray_perception import TrayPerception, make_detector
    from transplanter.tray_planner import TrayTruth, cell_order, park_q, source_tray

    if tray_world is None:
        tray_world = grow_tray(scenario.world_config(), scenario.seed)
    truth = tray_world.world_model()
    detector = make_detector(scenario) if scenario.perception.mode == "lrgn" else None
    sensor = head_sensor(scenario, truth, tray_world.X_WT)
    tray = source_tray(scenario, truth)
    perception = TrayPerception(scenario, tray_world, camera_model(scenario.camera), detector,
                                cells=cell_order(tray.rows, tray.cols, scenario.order,
                                                 scenario.max_cells), head_sensor=sensor)
    t0 = time.perf_counter()
    # As the diagram does: the depth image up front for depth verification, else only when
    # perception asks for it (registration, the survey of cells LRGN calls empty).
    result = perception.perceive(rgb, depth if scenario.verify == "depth" else None,
                                 depth_later=lambda: depth)
    planner = TrayPlanner(scenario, tray, tray_world.X_WT[:3, 3], result,
                          truth=TrayTruth(truth) if scenario.verify != "depth" else None,
                          head_sensor=sensor)
    q, t = park_q(scenario), 0.0
    while (step := planner.plan_next(q, t)) is not None:
        q, t = step.traj.end_q, t + step.traj.duration
    return time.perf_counter() - t0, label_records(planner.records, truth), planner


def plan_tray(scenario: Scenario, rgb: np.ndarray | None, depth: np.ndarray | None = None
              ) -> tuple[float, int, int]:
    """(seconds, cells, planned) of `plan_records`."""
    secs, records, planner = plan_records(scenario, rgb, depth)
    return secs, len(records), planner.n_placed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tray-type", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--results", type=Path, help="rewrite the 'system' section of this page")
    args = ap.parse_args()
    base = scenario_of(args.tray_type, args.seed, "fixed", "off")
    have_weights = base.perception.weights_path().is_file()
    from sim.renderer import TrayRenderer

    image = TrayRenderer(grow_tray(base.world_config(), args.seed),
                         camera_config=base.camera).render(depth=True, label=False)
    rgb = image.rgb if have_weights else None
    rows = []
    for perception, verify in MODES:
        if perception == "lrgn" and not have_weights:
            rows.append((perception, verify, None, 0, 0))
            continue
        s = scenario_of(args.tray_type, args.seed, perception, verify)
        runs = [plan_tray(s, rgb, image.depth) for _ in range(args.repeats)]
        secs = statistics.median(r[0] for r in runs)
        rows.append((perception, verify, secs, runs[0][1], runs[0][2]))
    baseline = rows[0][3] / rows[0][2]
    print(f"planning throughput, {args.tray_type}-cell tray, seed {args.seed}, "
          f"median of {args.repeats}")
    print(f"{'perception':<11}{'verify':<8}{'cells':>6}{'planned':>9}{'time s':>9}"
          f"{'cells/s':>9}{'vs fixed/off':>14}")
    for perception, verify, secs, cells, planned in rows:
        if secs is None:
            print(f"{perception:<11}{verify:<8}{'(no LRGN weights)':>47}")
            continue
        rate = cells / secs
        print(f"{perception:<11}{verify:<8}{cells:>6}{planned:>9}{secs:>9.3f}{rate:>9.1f}"
              f"{rate / baseline:>13.2f}x")
    if args.results is not None:
        write_section(args.results, "system", results_section(args, rows, baseline))
        print(f"results: {args.results} (section system)")


def results_section(args, rows, baseline: float) -> str:
    """The results page's section: provenance and the cells/s table of the rows."""
    command = ["python", "benchmarks/bench_system.py", "--tray-type", str(args.tray_type),
               "--seed", str(args.seed), "--repeats", str(args.repeats)]
    lines = []
    for perception, verify, secs, cells, planned in rows:
        if secs is None:
            lines.append((perception, verify, "(no LRGN weights)", "", ""))
            continue
        rate = cells / secs
        lines.append((perception, verify, f"{planned} / {cells}",
                      f"{rate:.0f}" if rate >= 100 else f"{rate:.1f}",
                      f"{rate / baseline:.3g}x"))
    return (f"{provenance(command)} Median of {args.repeats}; vs fixed / off: against motion "
            f"planning alone, measured in the same run.\n\n"
            + table(("perception", "verify", "planned / cells", "cells/s", "vs fixed / off"),
                    lines))


if __name__ == "__main__":
    main()
