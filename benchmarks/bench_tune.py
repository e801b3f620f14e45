"""What the tuning metrics cost beside the run they measure.

One full-system run (oracle perception, truth verification) of the first CELLS cells of a tray,
then the executed-state metrics of transplanter.tuning (lateral deviation, entry speed and the
per-sample FCL leaf clearance) on it, REPEATS times. Prints the median wall time of each, per
pick, and the metrics' cost as a ratio of the run's (the baseline, measured in the same process).

    .venv/bin/python benchmarks/bench_tune.py [--tray-type 32] [--cells 4] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

from transplanter import tuning
from transplanter.scenario import default_scenario, scenario_from_dict
from transplanter.system import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tray-type", type=int, default=32)
    ap.add_argument("--cells", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    data = default_scenario(tray_type=args.tray_type, perception="oracle",
                            verify="truth").to_dict()
    data["max_cells"] = args.cells
    scenario = scenario_from_dict(data)

    run_s, metric_s = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        run = simulate(scenario, progress=False)
        run_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        metrics = tuning.tray_metrics(run)
        metric_s.append(time.perf_counter() - t0)
    picks = max(len(metrics.picks), 1)
    run_med, metric_med = statistics.median(run_s), statistics.median(metric_s)
    print(f"{args.tray_type}-cell tray, first {args.cells} cells, {picks} picks, median of "
          f"{args.repeats}")
    print(f"{'step':<34}{'wall s':>10}{'s / pick':>10}{'ratio':>8}")
    print(f"{'full-system run (baseline)':<34}{run_med:>10.2f}{run_med / picks:>10.3f}{1.0:>8.2f}")
    print(f"{'tuning metrics (executed states)':<34}{metric_med:>10.2f}"
          f"{metric_med / picks:>10.3f}{metric_med / run_med:>8.2f}")


if __name__ == "__main__":
    main()
