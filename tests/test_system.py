"""The full system end to end: a 32-cell tray with the oracle, verification against damage, the
fixed baseline's damage, empty cells, the report schema and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.trays import tray_standard
from transplanter.cli import main
from transplanter.report import CELL_KEYS, SUMMARY_KEYS, build_report
from transplanter.scenario import Scenario
from transplanter.system import simulate


def scenario(tray_type: int, perception: str, verify: str, seed: int = 0, max_cells: int = 0,
             **world) -> Scenario:
    return Scenario().with_overrides(tray_type=tray_type, perception=perception, verify=verify,
                                     seed=seed, max_cells=max_cells, world=world)


@pytest.fixture(scope="module")
def oracle_run():
    """A whole 32-cell tray with a quarter of the cells empty, oracle perception, truth
    verification."""
    return simulate(scenario(32, "oracle", "truth", seed=3, empty_fraction=0.25), progress=False)


def test_oracle_tray_end_to_end(oracle_run):
    report = build_report(oracle_run)
    s = report["summary"]
    assert s["cells"] == 32
    assert 0 < s["empty"] < 32
    assert s["damaged"] == 0
    assert s["success_rate"] >= 0.97
    assert s["picked"] + s["skipped"] + s["empty"] == 32
    # One AdvanceTo ran every pick: the simulated time covers all of them, back to back.
    executed = [r for r in oracle_run.records if r.t_start is not None]
    assert len(executed) == s["picked"]
    for a, b in zip(executed, executed[1:], strict=False):
        assert b.t_start >= a.t_end - 1e-9
    assert oracle_run.sim_time_s >= executed[-1].t_end
    assert s["cycle_time_s"] > 0 and s["seedlings_per_hour"] > 0
    # Truth verification takes no views: no camera stops; the parts add up to each cycle, and
    # the report holds the heights the motion used (an audit can replay it).
    assert s["breakdown_s"]["captures"] == 0.0
    by_cell = {(c["row"], c["col"]): c for c in report["cells"]}
    for r in executed:
        assert abs(sum(r.breakdown.values()) - r.cycle_time) < 1e-9
        cell = by_cell[(r.row, r.col)]
        assert cell["soil_z_mm"] == round(1e3 * r.soil_z, 3)
        assert cell["insertion_z_mm"] < cell["soil_z_mm"] < cell["canopy_top_z_mm"]


def test_empty_cells_are_skipped(oracle_run):
    empties = [r for r in oracle_run.records if r.empty]
    assert empties
    for r in empties:
        assert r.outcome == "empty" and r.t_start is None and r.grasp is None


def test_executed_states_follow_the_plan_into_the_cell(oracle_run):
    """The PD-tracked gantry descends vertically at the grasp point: x, y within 0.1 mm."""
    p_WT = np.asarray(oracle_run.scenario.world.p_WT)
    for r in oracle_run.records:
        if r.outcome != "picked":
            continue
        m = (oracle_run.times >= r.t_start) & (oracle_run.times < r.t_lift)
        q = oracle_run.states[m]
        low = q[:, 2] < p_WT[2] + 0.02  # the tips below 20 mm above the rim
        assert low.any()
        assert np.abs(q[low, 0] - (p_WT[0] + r.grasp.x)).max() < 1e-4
        assert np.abs(q[low, 1] - (p_WT[1] + r.grasp.y)).max() < 1e-4


def test_plugs_are_released_into_destination_cells(oracle_run):
    s = oracle_run.scenario
    dest = tray_standard(s.destination_tray_type())
    p_WD = np.asarray(s.destination.p_WD)
    releases = [e for e in oracle_run.carrier.events if e.kind == "release"]
    picked = [r for r in oracle_run.records if r.outcome == "picked"]
    assert [e.cell for e in releases] == [(r.row, r.col) for r in picked]
    # Places go in the destination's order; a cell whose place check failed is left empty.
    indices = [r.place_index for r in picked]
    assert indices == sorted(set(indices)) and indices[0] == 0
    for e, rec in zip(releases, picked, strict=True):
        cell = oracle_run.world.cell(*e.cell)
        plug_bottom_M = np.array([cell.centre[0], cell.centre[1], -cell.depth, 1.0])
        p = (e.X @ plug_bottom_M)[:3] - p_WD
        r, c = divmod(rec.place_index % dest.cells, dest.cols)
        assert np.allclose(p[:2], dest.cell_centre(r, c), atol=1e-3)
        assert -dest.depth < p[2] < -dest.depth + 0.005


def test_report_schema(oracle_run, tmp_path):
    report = build_report(oracle_run)
    assert tuple(report["summary"]) == SUMMARY_KEYS
    assert len(report["cells"]) == 32
    for cell in report["cells"]:
        assert tuple(cell) == CELL_KEYS
        if cell["outcome"] == "picked":
            assert set(cell["grasp"]) == {"x_mm", "y_mm", "phi_deg", "w_mm"}
            assert set(cell["clearance_mm"]) == {"leaf", "stem", "wall"}
            assert cell["time_s"] > 0
    json.loads(json.dumps(report, allow_nan=False))


def test_verification_removes_the_fixed_baselines_damage():
    """The conventional machine (cell centre, angle 0, a fixed opening) damages seedlings; the
    same candidates through the truth verifier damage none: without refinement the rejected
    ones are left, with it they are picked with refined grasps."""
    unverified = simulate(scenario(128, "fixed", "off", seed=0, max_cells=5), progress=False)
    assert len(unverified.damage) > 0
    d = next(iter(unverified.damage.values()))
    assert d.kind in ("leaf", "stem") and d.depth > 0
    base = scenario(128, "fixed", "truth", seed=0, max_cells=5)
    plain = simulate(base.with_overrides(refine={"enabled": False}), progress=False)
    assert plain.damage == {}
    skipped = {(r.row, r.col) for r in plain.records
               if r.outcome == "skipped" and r.skip == "not verified"}
    assert skipped
    refined = simulate(base, progress=False)
    assert refined.damage == {}
    assert all(r.outcome == "picked" and r.refined for r in refined.records
               if (r.row, r.col) in skipped)


def test_dense_tray_with_its_own_stock_and_contract():
    """A 288-cell tray in the full system: its younger stock, the fingers 8 mm into the soil
    (the standard's contract, in the executed motion), every seedling picked, zero damage."""
    run = simulate(scenario(288, "oracle", "truth", seed=5, max_cells=10), progress=False)
    assert run.world.tray_type == 288 and run.damage == {}
    picks = [r for r in run.records if not r.empty]
    assert len(picks) >= 8 and all(r.outcome == "picked" for r in picks)
    for r in picks:
        assert r.insertion_z == pytest.approx(r.soil_z - 0.008, abs=1e-9)
        assert r.canopy_top_z - r.soil_z < 0.045  # the 288-cell stock: crowns up to 42 mm


def test_default_step_audit_sees_the_damage_of_2_ms():
    """The default plant step (planner, carrier and audit on it) finds the damaged seedlings
    that 2 ms steps find on the unverified fixed baseline, at nearly the same depths."""

    from transplanter.scenario import DEFAULT_TIME_STEP

    base = scenario(128, "fixed", "off", seed=1, max_cells=8)
    assert base.scene.time_step == base.control_period == base.audit_period == DEFAULT_TIME_STEP
    fine = base.with_overrides(scene={"time_step": 0.002}, control_period=0.002,
                               audit_period=0.002)
    coarse_damage = simulate(base, progress=False).damage
    fine_damage = simulate(fine, progress=False).damage
    assert len(fine_damage) >= 3
    assert set(coarse_damage) == set(fine_damage)
    for cell, d in fine_damage.items():
        assert abs(coarse_damage[cell].depth - d.depth) < 0.15 * d.depth + 5e-5


@pytest.mark.parametrize("seed", [1, 2])
def test_zero_damage_with_verification(seed):
    run = simulate(scenario(128, "oracle", "truth", seed=seed, max_cells=3), progress=False)
    assert run.damage == {}
    assert all(r.outcome in ("picked", "empty") for r in run.records)


def test_command_line_report_and_no_overwrite(tmp_path, capsys):
    path = tmp_path / "scenario.yaml"
    path.write_text("world: {tray_type: 32}\nperception: {mode: oracle}\nmax_cells: 1\n")
    out = tmp_path / "report.json"
    args = ["simulate", "--scenario", str(path), "--report", str(out), "--no-progress"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "picked" in printed and "seedlings per hour" in printed
    report = json.loads(out.read_text())
    assert report["summary"]["cells"] == 1
    before = out.read_text()
    assert main(args) == 2
    assert "--force" in capsys.readouterr().err
    assert out.read_text() == before


@pytest.mark.parametrize("text, field", [
    ("pick: {insertion_depth: 0.05}\n", "pick.insertion_depth"),
    ("motion: {z_velocity: 0}\n", "motion.z_velocity"),
    ("perception: {mode: magic}\n", "perception.mode"),
    ("wrold: {}\n", "wrold"),
    ("seed: one\n", "seed"),
    ("refine: {count: 0}\n", "refine.count"),
    ("refine: {reach: -0.001}\n", "refine.reach"),
])
def test_command_line_bad_scenario(tmp_path, capsys, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["simulate", "--scenario", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert field in err and len(err.splitlines()) == 1


def test_lrgn_candidates_are_executed_only_when_verified(tmp_path):
    """lrgn wiring with a real (untrained, fp32) LRGN checkpoint: the camera image is cut into
    crops, the detector's grasps become tray grasps, and only verified ones are executed."""
    torch = pytest.importorskip("torch")
    from transplanter.perception.detector import CHECKPOINT_FORMAT
    from transplanter.perception.lrgn import LRGN, LRGNConfig

    torch.manual_seed(0)
    model = LRGN(LRGNConfig())
    weights = tmp_path / "untrained.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "config": model.config.to_dict(),
                "input_size": 96, "empty_threshold": 0.0, "model": model.state_dict()}, weights)
    run = simulate(scenario(32, "lrgn", "truth", seed=0, max_cells=2).with_overrides(
        weights=str(weights), perception={"precision": "fp32"}), progress=False)
    assert set(run.perception.candidates) == {(0, 0), (0, 1)}
    assert run.damage == {}
    for r in run.records:
        assert r.outcome in ("picked", "skipped", "empty")
        if r.t_start is not None:
            assert r.clearance is not None and min(r.clearance.values()) > 0


def test_refined_grasps_are_verified_and_pick_more():
    """The shipped LRGN on the default tray's first 8 cells: refining the candidates the truth
    verifier rejects (planning.placement) picks more seedlings, each refined grasp executed
    only after it passed the verifier, and damages none."""
    base = scenario(128, "lrgn", "truth", seed=0, max_cells=8)
    runs = {enabled: simulate(base.with_overrides(refine={"enabled": enabled}), progress=False)
            for enabled in (False, True)}
    picked = {k: sum(r.outcome == "picked" for r in run.records) for k, run in runs.items()}
    assert picked[True] > picked[False]
    refined = [r for r in runs[True].records if r.refined]
    assert refined and not any(r.refined for r in runs[False].records)
    for r in refined:
        assert r.outcome == "picked" and min(r.clearance.values()) > 0
    assert runs[True].damage == {} and runs[False].damage == {}


def pick_fault_run(max_cells: int = 4, **faults):
    """A 128-cell tray's first cells (oracle, truth verification), every pick checked after the
    lift, under the pick faults given (sim.faults.FaultConfig's rates)."""
    from dataclasses import replace

    from sim.faults import FaultConfig
    from transplanter.scenario import default_scenario

    sc = replace(default_scenario(seed=1, perception="oracle", verify="truth"),
                 max_cells=max_cells, faults=FaultConfig(**faults))
    return simulate(sc, progress=False)


def destination_releases(run):
    """The carrier's releases that put a plug into a destination cell."""
    s = run.scenario
    dest = tray_standard(s.destination_tray_type())
    p_WD = np.asarray(s.destination.p_WD)
    out = []
    for e in run.carrier.events:
        if e.kind == "release":
            cell = run.world.cell(*e.cell)
            p = (e.X @ np.array([*cell.centre[:2], -cell.depth, 1.0]))[:3] - p_WD
            if (abs(p[0]) < dest.length / 2 and abs(p[1]) < dest.width / 2
                    and -dest.depth < p[2] < 0.0):
                out.append(e.cell)
    return out


def test_a_slipped_grip_is_noticed_retried_and_left():
    run = pick_fault_run(3, slip_rate=1.0)
    retries = run.scenario.pick_check.retries
    assert [r.outcome for r in run.records] == ["slipped"] * 3
    assert all(r.attempts == 1 + retries and r.place_index is None for r in run.records)
    assert {e.kind for e in run.carrier.events} == {"slip"}  # every plug stayed in its cell
    assert not destination_releases(run) and not run.damage
    report = build_report(run)
    assert report["summary"]["picked"] == 0
    assert {c["outcome"] for c in report["cells"]} == {"slipped"}


def test_a_dropped_plug_is_noticed_and_the_next_pick_fills_its_place():
    from sim.faults import FaultConfig, FaultSampler

    # seed 2 at a drop rate of 0.5: the first pick drops, the next three hold.
    faults = dict(seed=2, drop_rate=0.5)
    sampler = FaultSampler(FaultConfig(**faults))
    assert [sampler.pick_outcome((0, c), 0) for c in range(4)] == ["dropped"] + ["held"] * 3
    run = pick_fault_run(4, **faults)
    assert [r.outcome for r in run.records] == ["dropped", "picked", "picked", "picked"]
    assert run.records[0].place_index is None
    assert [r.place_index for r in run.records[1:]] == [0, 1, 2]  # no gap
    assert [e.kind for e in run.carrier.events if e.cell == (0, 0)] == ["attach", "drop"]
    picked = [(r.row, r.col) for r in run.records if r.outcome == "picked"]
    assert destination_releases(run) == picked
    assert build_report(run)["summary"]["picked"] == len(picked) and not run.damage


def test_a_broken_plug_is_noticed_and_not_placed():
    run = pick_fault_run(3, break_rate=1.0)
    assert [r.outcome for r in run.records] == ["broken"] * 3
    assert all(r.attempts == 1 and r.place_index is None for r in run.records)
    assert [e.kind for e in run.carrier.events] == ["attach", "reject"] * 3
    assert not destination_releases(run) and not run.damage


def test_a_perfect_machine_checks_every_pick_and_places_it():
    run = pick_fault_run(3)
    assert [r.outcome for r in run.records] == ["picked"] * 3
    assert all(r.attempts == 1 and r.breakdown["checks"] > 0.0 for r in run.records)
    assert destination_releases(run) == [(r.row, r.col) for r in run.records]
    # Its motion runs in three steps (to the stop over the cell, to the gripper camera, the
    # place), each started at the planner's next update: at most a control period later.
    wait = 3 * run.scenario.control_period
    for r in run.records:
        assert 0.0 <= r.t_end - r.t_start - sum(r.breakdown.values()) <= wait + 1e-9
