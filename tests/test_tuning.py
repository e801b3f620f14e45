"""Approach-speed tuning: grid parsing, the product, resume, the results schema, the
recommendation, the executed-state metrics on a real run, and the Ray executor."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from planning.motion import MotionConfig
from transplanter import tuning
from transplanter.cli import main
from transplanter.scenario import default_scenario, scenario_from_dict
from transplanter.tuning import metrics

# -- the grid -------------------------------------------------------------------------------


def test_grid_product_in_file_order(tmp_path):
    path = tmp_path / "grid.yaml"
    path.write_text("v1: [0.3, 0.6]\nv2: [0.05, 0.1, 0.2]\nz_jerk: [150]\n")
    grid = tuning.load_grid(path)
    settings = grid.settings()
    assert len(settings) == 6
    assert settings[0] == {"v1": 0.3, "v2": 0.05, "z_jerk": 150.0}
    assert settings[1] == {"v1": 0.3, "v2": 0.1, "z_jerk": 150.0}
    assert settings[-1] == {"v1": 0.6, "v2": 0.2, "z_jerk": 150.0}
    assert len({tuple(s.items()) for s in settings}) == 6


def test_grid_repeated_value_is_one_setting():
    assert tuning.parse_grid({"v2": [0.1, 0.1, 0.2]}).axes == {"v2": (0.1, 0.2)}


def test_a_grid_may_stop_the_heads_camera_passes():
    # flying_speed 0: the head stops for its cameras; a negative speed is refused
    assert tuning.parse_grid({"flying_speed": [0, 0.25]}).axes == {"flying_speed": (0.0, 0.25)}
    with pytest.raises(ValueError, match="flying_speed.*>= 0"):
        tuning.parse_grid({"flying_speed": [-0.1]})


@pytest.mark.parametrize("text, words", [
    ("v3: [0.1]\n", ["'v3'", "allowed", "v1", "z_jerk"]),
    ("v2: []\n", ["v2", "non-empty list", "allowed"]),
    ("v2: 0.1\n", ["v2", "list"]),
    ("v2: [0.1, fast]\n", ["v2", "'fast'", "not a finite number"]),
    ("v2: [true]\n", ["v2", "True"]),
    ("v2: [-0.1]\n", ["v2", "> 0"]),
    ("", ["empty", "allowed", "e_height"]),
    ("v2: [0.1\n", ["not valid YAML", "allowed"]),
    ("- 0.1\n- 0.2\n", ["expected a mapping", "allowed"]),
])
def test_grid_errors_name_the_key_and_the_allowed_names(tmp_path, text, words):
    path = tmp_path / "grid.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as e:
        tuning.load_grid(path)
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_grid_missing_file(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        tuning.load_grid(tmp_path / "nope.yaml")


def test_cli_bad_grid_is_one_line(tmp_path, capsys):
    grid = tmp_path / "grid.yaml"
    grid.write_text("speed: [1]\n")
    assert main(["tune", "--grid", str(grid), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'speed'" in err and "e_height" in err


def test_apply_setting_names_the_refused_field():
    base = default_scenario(tray_type=32)
    assert tuning.apply_setting(base, {"v2": 0.05}).motion.v2 == 0.05
    with pytest.raises(ValueError, match=r"motion\.v2: must not exceed v1"):
        tuning.apply_setting(base, {"v2": 1.5})


# -- results, keys and folders --------------------------------------------------------------


def _row(motion: MotionConfig, **values) -> dict:
    setting = {k: v for k, v in values.items() if k in tuning.TUNABLE}
    row = tuning.full_setting(motion, setting)
    metrics = dict(cycle_time_s=5.0, seedlings_per_hour=700.0, max_lateral_mm=0.0,
                   entry_speed_m_s=0.05, min_clearance_mm=0.8, damage_rate=0.0, success_rate=1.0)
    metrics.update({k: v for k, v in values.items() if k in tuning.METRIC_COLUMNS})
    return row | metrics


def test_results_round_trip_with_a_swept_axis_limit(tmp_path):
    motion = MotionConfig()
    rows = [_row(motion, v2=0.1, z_jerk=400.0), _row(motion, v2=0.2, seedlings_per_hour=800.0)]
    path = tmp_path / "results.csv"
    tuning.write_results(path, rows, motion)
    with path.open() as f:
        header = next(csv.reader(f))
    assert header == ["v1", "v2", "e_height", "z_jerk", *tuning.METRIC_COLUMNS]
    back = tuning.read_results(path, motion)
    assert set(back) == {tuning.setting_key(r) for r in rows}
    second = back[tuning.setting_key(rows[1])]
    assert second["z_jerk"] == motion.z_jerk and second["seedlings_per_hour"] == 800.0
    # Without the extra column the rows still key by every tunable (the base's values).
    tuning.write_results(path, rows[1:], motion)
    with path.open() as f:
        assert next(csv.reader(f)) == ["v1", "v2", "e_height", *tuning.METRIC_COLUMNS]
    # A swept axis gets its column even when its only value is the base's.
    tuning.write_results(path, rows[1:], motion, swept=("v2", "x_jerk"))
    with path.open() as f:
        assert next(csv.reader(f)) == ["v1", "v2", "e_height", "x_jerk", *tuning.METRIC_COLUMNS]
    # The per-cell approach is a setting like the axis limits: its rows stay apart.
    per_cell = [_row(motion, fast_clearance=0.0), _row(motion, fast_clearance=0.002)]
    tuning.write_results(path, per_cell, motion, swept=("fast_clearance",))
    with path.open() as f:
        assert next(csv.reader(f))[3] == "fast_clearance"
    assert set(tuning.read_results(path, motion)) == {tuning.setting_key(r) for r in per_cell}


def test_folder_of_another_sweep_is_refused(tmp_path):
    base = default_scenario(tray_type=32)
    meta = tuning.sweep_meta(base, trays=1, seed=0)
    tuning.check_meta(tmp_path, meta)  # an empty folder is fine
    (tmp_path / tuning.META).write_text(__import__("json").dumps(meta))
    tuning.check_meta(tmp_path, tuning.sweep_meta(base.with_overrides(seed=5), 1, 0))
    with pytest.raises(ValueError, match="seed = 0, not 3"):
        tuning.check_meta(tmp_path, tuning.sweep_meta(base, trays=1, seed=3))
    with pytest.raises(ValueError, match="trays = 1, not 2"):
        tuning.check_meta(tmp_path, tuning.sweep_meta(base, trays=2, seed=0))
    with pytest.raises(ValueError, match="tray_type = 32, not 128"):
        tuning.check_meta(tmp_path, tuning.sweep_meta(default_scenario(), trays=1, seed=0))
    other = tuning.apply_setting(base, {"v2": 0.05})
    with pytest.raises(ValueError, match=r"scenario\.motion\.v2 differs"):
        tuning.check_meta(tmp_path, tuning.sweep_meta(other, trays=1, seed=0))


# -- the recommendation ---------------------------------------------------------------------


def test_recommend_fastest_admissible():
    m = MotionConfig()
    default = _row(m, seedlings_per_hour=600.0)
    rows = [
        default,
        _row(m, v2=0.1, seedlings_per_hour=750.0, entry_speed_m_s=0.1),  # the limit itself
        _row(m, v2=0.2, seedlings_per_hour=850.0, entry_speed_m_s=0.2),  # too fast an entry
        _row(m, v1=0.6, seedlings_per_hour=900.0, damage_rate=0.01),  # damaging
        _row(m, v1=0.6, v2=0.1, seedlings_per_hour=800.0, min_clearance_mm=0.3),  # too close
        _row(m, e_height=0.005, seedlings_per_hour=950.0, success_rate=0.9),  # skips more
    ]
    rec = tuning.recommend(rows, default_key=tuning.setting_key(default))
    assert rec.best["v2"] == 0.1 and rec.best["seedlings_per_hour"] == 750.0
    assert rec.default is not None and rec.default["seedlings_per_hour"] == 600.0
    assert rec.rejected == {"damage": 1, "entry speed above 0.1 m/s": 1,
                            "leaf clearance below 0.5 mm": 1,
                            "lower success rate than the default": 1}
    text = tuning.recommendation_text(rec)
    assert "+25 %" in text and "1440 seedlings/h" in text and "0.52 x" in text
    # A head's rate is measured against the mark of all its grippers.
    assert "1440 seedlings/h per gripper, 11520 for 8 grippers: the recommended setting " \
           "reaches 0.07 x" in tuning.recommendation_text(rec, grippers=8)
    # A looser entry limit admits the faster one.
    assert tuning.recommend(rows, max_entry_speed=0.25,
                            default_key=tuning.setting_key(default)).best["v2"] == 0.2


def test_recommend_ties_and_none():
    m = MotionConfig()
    a = _row(m, v2=0.1, min_clearance_mm=0.6)
    b = _row(m, v2=0.2, min_clearance_mm=0.9)
    assert tuning.recommend([a, b]).best["v2"] == 0.2  # same speed: the larger clearance
    rec = tuning.recommend([_row(m, damage_rate=0.5)])
    assert rec.best is None and rec.rejected == {"damage": 1}
    assert "no setting meets them (damage: 1)" in tuning.recommendation_text(rec)


def test_pareto_front():
    pts = np.array([[1.0, 5.0], [2.0, 4.0], [1.5, 3.0], [0.5, 6.0], [2.0, 1.0]])
    assert tuning.pareto_front(pts).tolist() == [3, 0, 1]


# -- the metrics on real executed states ----------------------------------------------------


def _tiny(cells: int, **motion) -> object:
    data = default_scenario(tray_type=32, perception="oracle", verify="truth").to_dict()
    data["max_cells"] = cells
    data["motion"].update(motion)
    return scenario_from_dict(data)


def test_entry_speed_and_first_run_helpers():
    z = np.array([0.05, 0.04, 0.03, 0.02, 0.03])
    vz = np.array([-0.1, -0.1, -0.3, -0.5, 0.2])
    assert metrics._entry_speed(z, vz, 0.025) == pytest.approx(0.4)
    assert math.isnan(metrics._entry_speed(z, vz, 0.01))
    assert metrics._first_run(np.array([0, 1, 1, 0, 1], bool)) == slice(1, 3)
    assert metrics._first_run(np.zeros(3, bool)) == slice(0, 0)


@pytest.fixture(scope="module")
def tiny_run():
    from transplanter.system import simulate

    return simulate(_tiny(2, v2=0.08), progress=False)


def test_metrics_of_a_real_run(tiny_run):
    m = tuning.tray_metrics(tiny_run)
    assert len(m.picks) == m.picked == 2 and m.damaged == 0
    for p in m.picks:
        # PD tracking of a vertical approach: below the canopy the tool point deviates a few
        # hundredths of a mm sideways at most (10 ms steps, the canopy passed at V1), a small
        # part of the 0.5 mm leaf clearance, and the tips enter the substrate at V2.
        assert p.max_lateral < 1e-4
        assert p.entry_speed == pytest.approx(0.08, rel=0.01)
        # The verifier planned >= 0.5 mm from every leaf; the executed fingers keep it.
        assert 0.0004 < p.min_clearance <= tuning.CLEARANCE_RANGE
        assert p.cycle_time > 1.0
    row = tuning.aggregate([m])
    assert set(row) == set(tuning.METRIC_COLUMNS)
    assert row["success_rate"] == 1.0 and row["damage_rate"] == 0.0
    assert 3600.0 / row["seedlings_per_hour"] >= row["cycle_time_s"] * 0.99
    prof = tuning.pick_profile(tiny_run, tiny_run.records[1])
    assert prof["t"][0] == pytest.approx(0.0, abs=0.003) and prof["z"].shape == prof["vz"].shape
    assert prof["substrate"] < prof["z_e"] < prof["z"].max() and prof["substrate"] < prof[
        "canopy_top"]
    rec = tiny_run.records[1]
    assert prof["z_e"] == pytest.approx(tiny_run.scenario.world.p_WT[2] + rec.e_z)
    assert abs(sum(prof["part_s"]) - rec.cycle_time) < 1e-9
    # The executed descent passes V2 downward between E and the substrate (after the sample at
    # the hand-over from V1; the PD-tracked speed within 5 % of the plan's at 10 ms steps).
    through = (prof["z"] < min(prof["canopy_top"], prof["z_e"])) & (prof["z"] > prof["substrate"])
    descent = through & (prof["t"] < prof["t"][np.argmin(prof["z"])])
    assert descent.sum() >= 4
    assert np.allclose(-prof["vz"][descent][1:], 0.08, rtol=0.05)


def test_min_clearance_skipping_is_exact(tiny_run):
    # The bound-based skipping gives the same minimum as evaluating every sample.
    from planning.verifier import GraspVerifier, VerifierConfig

    verifier = GraspVerifier(tiny_run.world,
                             config=VerifierConfig(clearance_range=tuning.CLEARANCE_RANGE))
    r = tiny_run.records[0]
    p_WT = np.asarray(tiny_run.scenario.world.p_WT)
    near = ((tiny_run.times >= r.t_start) & (tiny_run.times < r.t_lift)
            & (tiny_run.states[:, 2] < p_WT[2] + 0.08))
    q_T = tiny_run.states[near, :6].copy()
    q_T[:, :3] -= p_WT
    assert 50 < len(q_T)
    full = tuning.min_leaf_clearance(verifier, q_T, stride=1)
    assert tuning.min_leaf_clearance(verifier, q_T) == full
    assert tuning.min_leaf_clearance(verifier, q_T, stride=20) == full
    assert full < tuning.CLEARANCE_RANGE


def test_metrics_see_a_lateral_offset(tiny_run):
    # The metrics can fail: the same run with the executed gantry 2 mm off along y.
    from dataclasses import replace

    states = tiny_run.states.copy()
    states[:, 1] += 0.002
    p = tuning.tray_metrics(replace(tiny_run, states=states)).picks[0]
    assert p.max_lateral == pytest.approx(0.002, abs=1e-5)
    assert p.entry_speed == pytest.approx(0.08, rel=0.01)
    # The clearance is measured at the executed (moved) states, not the planned ones.
    assert abs(p.min_clearance - tuning.tray_metrics(tiny_run).picks[0].min_clearance) > 1e-5


# -- the sweep: CLI, files, resume, Ray -----------------------------------------------------


def test_sweep_cli_files_and_resume(tmp_path, capsys):
    scenario = tmp_path / "sc.yaml"
    scenario.write_text("max_cells: 1\n")
    grid = tmp_path / "grid.yaml"
    grid.write_text("v2: [0.05]\n")  # the default is 0.1
    out = tmp_path / "out"
    argv = ["tune", "--tray-type", "32", "--scenario", str(scenario), "--grid", str(grid),
            "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "2 settings: 0 finished before, 2 to run" in printed
    assert "recommended  v1 1, v2 0.1" in printed and "default      v1 1, v2 0.1" in printed
    assert "2.5 s per pick" in printed
    for name in ("results.csv", "pareto.png", "profile.png", "sweep.json"):
        assert (out / name).stat().st_size > 0
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["v1", "v2", "e_height", *tuning.METRIC_COLUMNS]
    assert sorted(float(r["v2"]) for r in rows) == [0.05, 0.1]
    assert all(float(r["success_rate"]) == 1.0 for r in rows)
    fast = next(r for r in rows if float(r["v2"]) == 0.1)
    slow = next(r for r in rows if float(r["v2"]) == 0.05)
    assert float(fast["cycle_time_s"]) < float(slow["cycle_time_s"])
    # The PD-tracked speed as the tips cross the soil (10 ms steps) is within 2 % of V2.
    assert float(fast["entry_speed_m_s"]) == pytest.approx(0.1, rel=0.02)

    # A rerun with two more values runs only those (on a pool of two local processes) and
    # keeps the others' rows.
    base = _tiny(1)
    grown = tuning.parse_grid({"v2": [0.05, 0.07, 0.09]})
    result = tuning.sweep(base, grown, out, workers=2, progress=False)
    assert sorted(result.rows[k]["v2"] for k in result.ran) == [0.07, 0.09]
    assert len(result.rows) == 4
    assert len(tuning.read_results(out / "results.csv", base.motion)) == 4
    # A rerun of another seed into the same folder is refused.
    with pytest.raises(ValueError, match="seed = 0, not 1"):
        tuning.sweep(base, grown, out, seed=1, progress=False)


def test_ray_executor_runs_the_sweep(tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        base = _tiny(1)
        result = tuning.sweep(base, tuning.parse_grid({"v2": [0.1]}), tmp_path,
                              executor="ray", progress=False)
    finally:
        ray.shutdown()
    assert len(result.ran) == 1 and result.ran[0] == result.default_key
    row = result.rows[result.default_key]
    assert row["success_rate"] == 1.0 and row["entry_speed_m_s"] == pytest.approx(0.1, rel=0.02)
    assert tuning.load_profile(tmp_path, result.default_key) is not None


def test_a_sweep_folder_written_before_a_section_existed_still_resumes(tmp_path):
    """A stored sweep.json without a section added since (here faults and registration, at
    their defaults) is the same sweep; a changed field is still refused, named."""
    import json

    from transplanter.scenario import Scenario
    from transplanter.tuning.results import META, check_meta, sweep_meta

    meta = sweep_meta(Scenario(), 1, 0)
    old = json.loads(json.dumps(meta))
    del old["scenario"]["faults"], old["scenario"]["registration"]
    (tmp_path / META).write_text(json.dumps(old))
    check_meta(tmp_path, meta)
    old["scenario"]["motion"]["v1"] = 0.5
    (tmp_path / META).write_text(json.dumps(old))
    with pytest.raises(ValueError, match="scenario.motion.v1 differs"):
        check_meta(tmp_path, meta)
