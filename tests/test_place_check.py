"""The place checked like the pick (planning.place_check): the fingers' and the plug's columns
against the destination's walls and the plants released in it; and in the full system a
release that would land on a placed plant is moved on, never executed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planning.config import to_dict
from planning.place_check import HeldPlug, PlaceChecker, moved_plant
from planning.verifier import VerifierConfig
from sim.labels import oracle_grasp
from sim.world import WorldConfig, grow_tray
from transplanter.scenario import Scenario, scenario_from_dict
from transplanter.system import simulate

LIFT_D = 0.12  # the carry's TCP height in the destination frame (m)


@pytest.fixture(scope="module")
def source():
    world = grow_tray(WorldConfig(tray_type=128), 0)
    truth = world.world_model()
    rc = next((c.row, c.col) for c in truth.cells if not c.empty)
    return world, truth, rc


@pytest.fixture(scope="module")
def destination():
    dest = grow_tray(WorldConfig(tray_type=50, empty_fraction=1.0), 0).world_model()
    return replace(dest, parts=tuple(p for p in dest.parts if p.kind == "wall"))


def _release(truth, rc, grasp, dest, dest_rc):
    """(place (x, y, phi, w) in D, tip z in D, plug, shift T -> D of the plant) for releasing
    the plant of source cell rc gripped at `grasp` centred in destination cell dest_rc, its
    plug bottom 2 mm above the cell bottom (as the tray planner places it)."""
    depth = VerifierConfig().pick.for_tray(truth.tray_type).insertion_depth
    cell = truth.cell(*rc)
    plug = HeldPlug.of_cell(cell, grasp, cell.substrate_z, depth)
    target = dest.cell(*dest_rc)
    x, y = target.centre[0] - plug.offset[0], target.centre[1] - plug.offset[1]
    tip_z = -target.depth + 0.002 + plug.below_tips
    z_ins = cell.substrate_z - depth
    shift = np.array([x - grasp[0], y - grasp[1], tip_z - z_ins])
    return (x, y, grasp[2], grasp[3]), tip_z, plug, shift


def test_places_into_free_cells_pass_and_onto_a_placed_plant_fail(source, destination):
    world, truth, rc = source
    grasp = oracle_grasp(world, *rc)
    checker = PlaceChecker(destination, VerifierConfig(), LIFT_D)
    place, tip_z, plug, shift = _release(truth, rc, grasp, destination, (0, 0))
    first = checker.verify(place, tip_z, plug, (0, 0))
    assert first.ok, first.reasons
    assert first.clearance["wall"] > VerifierConfig().pick.wall_margin
    checker.placed(moved_plant([p for p in truth.parts if p.cell == rc], shift, "placed"))
    # The same cell again: fingers and plug come down on the released plant.
    again = checker.verify(place, tip_z, plug, (0, 0))
    assert not again.ok
    assert any("placed" in r for r in again.reasons), again.reasons
    assert min(again.clearance["leaf"], again.clearance["stem"]) < 0
    # The far corner of the destination is free; an emptied destination takes the first again.
    far = _release(truth, rc, grasp, destination, (4, 9))
    assert checker.verify(far[0], far[1], far[2], (4, 9)).ok
    checker.clear()
    assert checker.verify(place, tip_z, plug, (0, 0)).ok


def test_blades_in_the_wall_and_a_plug_too_big_fail(source, destination):
    world, truth, rc = source
    grasp = oracle_grasp(world, *rc)
    checker = PlaceChecker(destination, VerifierConfig(), LIFT_D)
    place, tip_z, plug, _ = _release(truth, rc, grasp, destination, (2, 3))
    pitch = destination.pitch[0]
    wall = checker.verify((place[0] + 0.5 * pitch, *place[1:]), tip_z, plug, (2, 3))
    assert not wall.ok and not wall.checks["landing"]
    big = replace(plug, top_half=(0.03, 0.03), bottom_half=(0.028, 0.028))
    fat = checker.verify(place, tip_z, big, (2, 3))
    assert not fat.ok and any(r.startswith("plug: its side") for r in fat.reasons)
    # A plug of the destination's own standard fits its cell, with no room to spare.
    own = destination.cell(2, 3)
    snug = HeldPlug.of_cell(own, (own.centre[0], own.centre[1], 0.0, 0.02), -0.004, 0.025)
    z = -own.depth + 0.002 + snug.below_tips
    assert checker.verify((own.centre[0], own.centre[1], 0.0, 0.02), z, snug, (2, 3)).ok


def test_explicit_poses_check_the_plants_released_there(source):
    from planning.world_model import WorldModel

    world, truth, rc = source
    grasp = oracle_grasp(world, *rc)
    checker = PlaceChecker(WorldModel(0, 0, 0, np.ones(2), ()), VerifierConfig(), LIFT_D)
    place, tip_z, plug, shift = _release(truth, rc, grasp, grow_tray(
        WorldConfig(tray_type=50, empty_fraction=1.0), 0).world_model(), (1, 1))
    assert checker.verify(place, tip_z, plug).ok
    checker.placed(moved_plant([p for p in truth.parts if p.cell == rc], shift, "placed"))
    assert not checker.verify(place, tip_z, plug).ok
    assert checker.verify((place[0] + 0.1, *place[1:]), tip_z, plug).ok


def test_a_release_onto_a_placed_plant_is_never_executed():
    """Two explicit release poses at one spot: the second pick would come down on the first
    plant, so its place moves on to the next round (the conveyor takes the first away), and so
    on; nothing is damaged. Without verification the poses are used in turn."""
    pose = [0.60, 0.0, 0.05, 0.0]
    run = simulate(Scenario().with_overrides(
        tray_type=32, perception="oracle", verify="truth", seed=0, max_cells=3,
        destination={"place_poses_W": [pose, pose]}), progress=False)
    picks = [r for r in run.records if r.t_start is not None]
    assert len(picks) == 3 and run.damage == {}
    assert [r.place_index for r in picks] == [0, 2, 4]
    assert [r.round for r in picks] == [0, 1, 2]
    for r in picks:
        assert r.place_clearance is not None and min(r.place_clearance.values()) > 0


def test_the_planners_checks_skip_an_occupied_cell_and_start_over_with_each_tray(source):
    """PlaceChecks over the default 50-cell destination: a plant released at place 0 blocks
    place 0 (and is seen, at a finite clearance, from place 1); place 50, in the next tray,
    is free until a plant is released there, which empties the first tray's record."""
    from transplanter.tray_planner import PlaceChecks, PlaceSchedule

    world, truth, rc = source
    grasp = oracle_grasp(world, *rc)
    sc = scenario_from_dict(to_dict(Scenario()))
    schedule = PlaceSchedule(sc)
    checks = PlaceChecks(sc, schedule)
    cell = truth.cell(*rc)
    plug = HeldPlug.of_cell(cell, grasp, cell.substrate_z, sc.contract.insertion_depth)
    z_ins = cell.substrate_z - sc.contract.insertion_depth

    def release(i):
        place = schedule.pose(i, grasp[2], plug)
        shift = np.asarray(place[:3]) - schedule.p_WD - (grasp[0], grasp[1], z_ins)
        return place, moved_plant([p for p in truth.parts if p.cell == rc], shift, f"p{i}")

    def ok(i):
        place, _ = release(i)
        return checks.check(i, place, grasp[3], plug)

    assert ok(0).ok
    checks.placed(0, release(0)[1])
    assert not ok(0).ok
    beside = ok(1)
    assert beside.ok and beside.clearance["leaf"] == sc.verifier_config().clearance_range
    assert ok(schedule.count).ok  # the next tray is empty
    checks.placed(schedule.count, release(schedule.count)[1])
    assert checks.round == 1
    assert not ok(schedule.count).ok
    assert ok(schedule.count + 1).ok and ok(0 + 2 * schedule.count).ok
    # The plant of place 0 went with the first tray: place 51's record holds only place 50's.
    assert checks.current.count == 1
