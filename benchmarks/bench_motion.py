"""Ruckig pick-and-place motion: planning time per segment and per plan, sampling time, and the
pick cycle time of the default MotionConfig on cells of a 128-cell tray.

Baseline, measured in the same run: one rest-to-rest 6-DoF Ruckig calculation (the core of
plan_move). Times are medians of repeats on this machine; cycle times are steady state (each
pick planned from the end state of the previous one: at rest above the place pose).

    .venv/bin/python benchmarks/bench_motion.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import ruckig

from planning.motion import CellHeights, MotionConfig, plan_move, plan_pick_and_place

P_WT = (0.0, 0.0, 0.05)  # the tray 50 mm above the table, as in the default scene
# 128-cell tray (DESIGN.md): 8 rows x 16 cols, pitch 33.75 mm (x) x 35 mm (y), 540 x 280 mm.
ROWS, COLS, PITCH = 8, 16, (0.03375, 0.035)
# A 62 mm pepper seedling on a substrate 4 mm below the rim (tray frame, m).
CELL = CellHeights(substrate_z=-0.004, canopy_top_z=0.058)
GRASP_PHI, GRASP_W = 0.6, 0.024


def cell_centre(row: int, col: int) -> tuple[float, float]:
    """Tray-frame (x, y) of a 128-cell tray's cell, cell (0, 0) at the -x, -y corner."""
    return (col - 0.5 * (COLS - 1)) * PITCH[0], (row - 0.5 * (ROWS - 1)) * PITCH[1]


def median_time(fn, repeats: int, inner: int = 1) -> float:
    """Median over `repeats` of the mean time (s) of `inner` calls of fn."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times)


def steady_state_plan(grasp, config: MotionConfig):
    """The plan of `grasp` started from the end state of the same pick (steady state)."""
    start = np.array([*config.place_poses_W[0][:2], P_WT[2] + config.lift_height, 0.0,
                      0.5 * config.release_opening, 0.5 * config.release_opening])
    first = plan_pick_and_place(grasp, CELL, start, 0, config, p_WT=P_WT)
    return plan_pick_and_place(grasp, CELL, first.end_q, 0, config, p_WT=P_WT)


def ruckig_input(seg, config: MotionConfig) -> ruckig.InputParameter:
    """The Ruckig input the planner built for segment `seg`."""
    inp = ruckig.InputParameter(6)
    axes = config.axis_limits()
    inp.current_position = seg.q_start.tolist()
    inp.current_velocity = seg.qd_start.tolist()
    inp.current_acceleration = [0.0] * 6
    inp.target_position = seg.q_end.tolist()
    inp.target_velocity = seg.qd_end.tolist()
    inp.target_acceleration = [0.0] * 6
    inp.max_velocity = seg.max_velocity.tolist()
    inp.max_acceleration = [a.acceleration for a in axes]
    inp.max_jerk = [a.jerk for a in axes]
    return inp


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=21, help="timing repeats (median)")
    args = parser.parse_args()
    config = MotionConfig()
    otg = ruckig.Ruckig(6)
    out = ruckig.Trajectory(6)

    mid = (*cell_centre(3, 7), GRASP_PHI, GRASP_W)
    traj = steady_state_plan(mid, config)
    home = np.array([0.0, 0.0, 0.25, 0.0, 0.0, 0.0])
    base_inp = ruckig_input(plan_move(traj.end_q, home, config).segments[0], config)
    base = median_time(lambda: otg.calculate(base_inp, out), args.repeats, inner=200)

    print(f"Ruckig calculation per segment (median of {args.repeats} repeats)")
    print(f"{'segment':<16}{'time (us)':>11}{'x baseline':>12}{'duration (ms)':>15}")
    print(f"{'baseline move':<16}{base * 1e6:>11.2f}{1.0:>12.2f}{'':>15}")
    for seg in traj.segments:
        if seg.trajectory is None:
            continue
        inp = ruckig_input(seg, config)
        t = median_time(lambda inp=inp: otg.calculate(inp, out), args.repeats, inner=200)
        print(f"{seg.name:<16}{t * 1e6:>11.2f}{t / base:>12.2f}{seg.duration * 1e3:>15.1f}")

    start = traj.start_q
    t_plan = median_time(
        lambda: plan_pick_and_place(mid, CELL, start, 0, config, p_WT=P_WT), args.repeats, 20)
    t_sample = median_time(lambda: traj.sample(1.234), args.repeats, inner=2000)
    ts = np.linspace(0.0, traj.duration, 1000)
    t_many = median_time(lambda: traj.sample_many(ts), args.repeats, inner=5)
    print()
    print(f"{'operation':<34}{'time (us)':>11}{'x baseline':>12}")
    for name, t in [("plan_pick_and_place (with checks)", t_plan), ("sample(t)", t_sample),
                    ("sample_many, 1000 times", t_many)]:
        print(f"{name:<34}{t * 1e6:>11.1f}{t / base:>12.1f}")

    print()
    print("Pick cycle time, default MotionConfig, 128-cell tray, steady state (s)")
    print(f"{'cell (row, col)':<18}{'x, y (mm)':>16}{'cycle (s)':>11}{'plants/h':>10}")
    for rc in [(3, 15), (3, 7), (0, 0), (7, 0)]:
        x, y = cell_centre(*rc)
        tr = steady_state_plan((x, y, GRASP_PHI, GRASP_W), config)
        print(f"{str(rc):<18}{f'{x * 1e3:.0f}, {y * 1e3:.0f}':>16}{tr.pick_cycle_time:>11.3f}"
              f"{3600 / tr.pick_cycle_time:>10.0f}")

    print()
    print(f"Phases of the cell (3, 7) pick, {traj.pick_cycle_time:.3f} s in all")
    print(f"{'phase':<16}{'start (s)':>10}{'duration (s)':>14}")
    for name, t0, t1 in traj.phases:
        print(f"{name:<16}{t0:>10.3f}{t1 - t0:>14.3f}")

    print()
    print("Cycle time of cell (3, 7) against the slow approach speed V2")
    print(f"{'V2 (mm/s)':<12}{'cycle (s)':>11}{'slow_descent (s)':>18}")
    for v2 in (0.025, 0.05, 0.1, 0.2):
        cfg = MotionConfig(v2=v2)
        tr = steady_state_plan(mid, cfg)
        print(f"{v2 * 1e3:<12.0f}{tr.pick_cycle_time:>11.3f}"
              f"{tr.phase_durations()['slow_descent']:>18.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
