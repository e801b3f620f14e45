"""The full system with depth verification from the gantry-head camera: no ground truth in the
verifier, zero executed damage, and nearly every seedling picked."""

from __future__ import annotations

from transplanter.report import build_report
from transplanter.scenario import default_scenario
from transplanter.system import simulate


def test_head_depth_verification_picks_without_damage():
    scenario = default_scenario(tray_type=32, seed=0, perception="oracle", verify="depth")
    assert scenario.depth_source == "head"
    run = simulate(scenario, progress=False)
    s = build_report(run)["summary"]
    assert s["damaged"] == 0 and not run.damage
    assert s["success_rate"] >= 0.97, [r.reason for r in run.records if r.skip]
    # The verifier saw depth images only: two head captures per grasp it checked (none for
    # those whose blades leave the cell or that the survey screened out), no model of the
    # whole tray; the refiner also had the tray camera's survey.
    head = run.perception.head_capture
    tried = sum(r.tried for r in run.records)
    assert run.perception.obstacles is None and run.perception.survey is not None
    unseen = run.planner.verifier.rejected_unseen
    assert head is not None and head.captures % 2 == 0
    assert 0 < head.captures <= 2 * (tried - unseen)
    for r in run.records:
        if r.outcome == "picked":
            assert set(r.clearance) == {"leaf", "stem", "wall"}
