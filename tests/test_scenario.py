"""The typed scenario: defaults, YAML round trip, overrides and field-naming errors."""

from __future__ import annotations

import pytest
import yaml

from planning.config import to_dict
from transplanter.scenario import (
    Scenario,
    default_scenario,
    load_scenario,
    scenario_from_dict,
)
from transplanter.tray_perception import fixed_opening, make_detector
from transplanter.tray_planner import cell_order


def test_default_is_a_128_cell_lrgn_tray():
    s = default_scenario()
    assert s.world.tray_type == 128
    assert s.perception.mode == "lrgn" and s.verify == "truth"
    assert s.destination_tray_type() == 50
    v = s.verifier_config()
    assert v.pick == s.motion_config().pick == s.world_config().pick == s.contract
    assert s.pick.insertion_depth is None and s.contract.insertion_depth == 0.025
    assert v.safe_height == s.motion.safe_height


def test_one_pick_contract_for_world_verifier_and_motion():
    s = scenario_from_dict({"pick": {"insertion_depth": 0.02, "leaf_clearance": 0.0007}})
    assert s.world_config().pick == s.verifier_config().pick == s.motion_config().pick == s.pick
    assert s.pick.insertion_depth == 0.02 and s.pick.leaf_clearance == 0.0007
    assert scenario_from_dict(s.to_dict()) == s
    assert all("pick" not in s.to_dict()[name] for name in ("world", "verifier", "motion"))
    # Changed to a standard of another insertion depth, the sections follow the contract.
    deep = default_scenario(tray_type=288)
    assert deep.contract.insertion_depth == 0.008 == deep.motion_config().pick.insertion_depth
    for section in ("world", "verifier", "motion"):
        with pytest.raises(ValueError, match=f"^{section}.pick: is set by pick"):
            scenario_from_dict({section: {"pick": {"wall_margin": 0.002}}})


def test_yaml_round_trip(tmp_path):
    s = default_scenario(tray_type=72, seed=4, perception="oracle", verify="off")
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(to_dict(s)))
    assert load_scenario(path) == s


def test_overrides_are_validated():
    assert default_scenario(tray_type=32).destination_tray_type() == 32  # larger plugs
    with pytest.raises(ValueError, match="world.tray_type"):
        default_scenario(tray_type=100)
    with pytest.raises(ValueError, match="perception.mode"):
        default_scenario(perception="camera")
    with pytest.raises(ValueError, match="^verify"):
        default_scenario(verify="maybe")


def test_with_overrides_is_the_one_builder():
    base = default_scenario(tray_type=32, seed=3, perception="oracle", verify="depth")
    s = base.with_overrides(max_cells=8, depth_source="overhead", refine={"count": 1},
                            faults=base.faults, control_period=0.02)
    assert (s.max_cells, s.depth_source, s.refine.count, s.control_period) == (
        8, "overhead", 1, 0.02)
    assert s.refine.retry_shift == base.refine.retry_shift  # the keys not named are kept
    assert s.world.tray_type == 32 and s.with_overrides() == s
    section = base.with_overrides(perception={"stem_height": 0.0})  # a section, not a mode
    assert section.perception.stem_height == 0.0 and section.perception.mode == "oracle"
    with pytest.raises(ValueError, match="^refine.retry_slack"):  # validated as a YAML file is
        base.with_overrides(refine={"retry_slack": -0.001})
    with pytest.raises(ValueError, match="^sede: unknown key"):
        base.with_overrides(sede=3)


def test_the_commands_offer_the_scenario_modes():
    from planning.verification import VERIFY_MODES
    from transplanter.commands import simulate
    from transplanter.scenario import PERCEPTION_MODES

    assert simulate.PERCEPTION == PERCEPTION_MODES and simulate.VERIFY == VERIFY_MODES


def test_modes_are_checked_however_a_scenario_is_made():
    with pytest.raises(ValueError, match="^verify: must be one of truth, depth, off, got 'maybe'"):
        Scenario(verify="maybe")
    with pytest.raises(ValueError, match="^depth_source: must be one of head, overhead"):
        Scenario(depth_source="side")
    with pytest.raises(ValueError, match="^perception.precision: must be one of auto, bf16, fp32"):
        scenario_from_dict({"perception": {"precision": "fp16"}})


@pytest.mark.parametrize("data, field", [
    ({"pick": {"insertion_depth": 0.045}}, "pick.insertion_depth"),  # deeper than the cell
    ({"pick": {"min_opening": 0.0}}, "pick.min_opening"),
    ({"motion": {"x_velocity": 0.0}}, "motion.x_velocity"),
    ({"motion": {"finger_jerk": -5.0}}, "motion.finger_jerk"),
    ({"motion": {"safe_height": 0.05, "lift_height": 0.2}}, "motion.safe_height"),
    ({"world": {"empty_fraction": 1.5}}, "world.empty_fraction"),
    ({"camera": {"width": "wide"}}, "camera.width"),
    ({"verifier": {"safe_height": 0.3}}, "verifier.safe_height"),
    ({"destination": {"tray_type": 99}}, "destination.tray_type"),
    ({"destination": {"p_WD": [0.6, 0.0]}}, "destination.p_WD"),
    ({"audit_period": 0}, "audit_period"),
    ({"control_period": 0.0001}, "control_period"),
    ({"max_cells": -1}, "max_cells"),
    ({"order": "random"}, "order"),
    ({"perception": {"fixed_opening_fraction": 0.0}}, "perception.fixed_opening_fraction"),
    ({"perception": {"central_fraction": 0.8}}, "perception.central_fraction"),
    ({"perception": {"stem_height": 0.04}}, "perception.stem_height"),
    ({"refine": {"retry_slack": -0.001}}, "refine.retry_slack"),
    ({"sede": 3}, "sede"),
])
def test_bad_scenarios_name_the_field(data, field):
    with pytest.raises(ValueError) as e:
        scenario_from_dict(data)
    msg = str(e.value)
    assert msg.startswith(field) and "\n" not in msg


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_scenario(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("world: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_scenario(bad)


def test_lrgn_without_weights_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="missing.pt not found.*--perception oracle"):
        make_detector(Scenario().with_overrides(weights=str(tmp_path / "missing.pt")))


def test_serpentine_order_and_limit():
    order = cell_order(2, 3, "serpentine")
    assert order == ((0, 0), (0, 1), (0, 2), (1, 2), (1, 1), (1, 0))
    assert cell_order(2, 3, "row-major", 4) == ((0, 0), (0, 1), (0, 2), (1, 0))


@pytest.mark.parametrize("tray_type", [32, 50, 72, 128, 200, 288])
def test_fixed_opening_fits_the_cell(tray_type):
    from planning.gripper import gripper_geometry
    from sim.trays import tray_standard

    s = default_scenario(tray_type=tray_type)
    w = fixed_opening(s)
    tray = tray_standard(tray_type)
    z_tip = -s.world.substrate_depth_range[1] - s.contract.insertion_depth
    assert 0 < w <= s.perception.fixed_opening_fraction * tray.top_opening
    assert w + 2 * gripper_geometry().finger_thickness < 2 * tray.inner_half_side(z_tip)
