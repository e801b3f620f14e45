"""Approach-speed tuning: sweep the approach settings over the full system and recommend one.

The grid names the settings (`grid`), each runs the full system on the same trays
(`executors.sweep`, locally or on Ray), its executed states give one results row (`metrics`),
the rows live in a resumable folder (`results`), the fastest admissible one is recommended
(`recommendation`) and the sweep is drawn (`plots`). SI units throughout; mm only in the
results' _mm columns and in printed text.
"""

from transplanter.tuning.executors import EXECUTORS, SweepResult, run_setting, sweep
from transplanter.tuning.grid import (
    AXIS_LIMITS,
    SETTING_COLUMNS,
    TUNABLE,
    Grid,
    apply_setting,
    full_setting,
    load_grid,
    parse_grid,
    setting_key,
    setting_label,
)
from transplanter.tuning.metrics import (
    BOTTOM_TOL,
    CLEARANCE_RANGE,
    CLEARANCE_STRIDE,
    METRIC_COLUMNS,
    PickMetrics,
    TrayMetrics,
    aggregate,
    min_leaf_clearance,
    pick_metrics,
    pick_profile,
    tray_metrics,
)
from transplanter.tuning.plots import pareto_front, plot_pareto, plot_profile
from transplanter.tuning.recommendation import (
    COMMERCIAL_PICK_TIME_S,
    DEFAULT_MAX_ENTRY_SPEED,
    DEFAULT_MIN_CLEARANCE_MARGIN,
    SPEED_TOL,
    Recommendation,
    recommend,
    recommendation_text,
)
from transplanter.tuning.results import (
    META,
    PROFILES,
    RESULTS,
    check_meta,
    load_profile,
    profile_path,
    read_results,
    sweep_meta,
    write_results,
)

__all__ = [
    "AXIS_LIMITS", "BOTTOM_TOL", "CLEARANCE_RANGE", "CLEARANCE_STRIDE", "COMMERCIAL_PICK_TIME_S",
    "DEFAULT_MAX_ENTRY_SPEED", "DEFAULT_MIN_CLEARANCE_MARGIN", "EXECUTORS", "META",
    "METRIC_COLUMNS", "PROFILES", "RESULTS", "SETTING_COLUMNS", "SPEED_TOL", "TUNABLE", "Grid",
    "PickMetrics", "Recommendation", "SweepResult", "TrayMetrics", "aggregate", "apply_setting",
    "check_meta", "full_setting", "load_grid", "load_profile", "min_leaf_clearance",
    "pareto_front", "parse_grid", "pick_metrics", "pick_profile", "plot_pareto", "plot_profile",
    "profile_path", "read_results", "recommend", "recommendation_text", "run_setting",
    "setting_key", "setting_label", "sweep", "sweep_meta", "tray_metrics", "write_results",
]
