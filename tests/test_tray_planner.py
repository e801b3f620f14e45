"""The plain tray planner (transplanter.tray_planner) without a diagram, the audit's labels of
what it recorded, and the thin systems around it: their State a few numbers."""

from __future__ import annotations

import numpy as np
import pytest

from planning.grasp import TrayGrasp
from planning.place_check import HeldPlug
from planning.selection import Unplannable
from sim.camera import camera_model
from sim.world import grow_tray
from transplanter.damage import label_records
from transplanter.scenario import default_scenario
from transplanter.tray_perception import TrayPerception
from transplanter.tray_planner import (
    CellRecord,
    Place,
    TrayPlanner,
    TrayTruth,
    park_q,
    source_tray,
)

SCENARIO = dict(tray_type=32, seed=3, perception="oracle", verify="truth")


@pytest.fixture(scope="module")
def planned():
    """A 32-cell tray's first six cells perceived (oracle) and planned (truth verification)
    without a diagram, each step from where the last one ended."""
    sc = default_scenario(**SCENARIO, max_cells=6)
    tray = grow_tray(sc.world_config(), sc.seed)
    truth = tray.world_model()
    result = TrayPerception(sc, tray, camera_model(sc.camera), cells=None).perceive()
    planner = TrayPlanner(sc, source_tray(sc, truth), tray.X_WT[:3, 3], result,
                          truth=TrayTruth(truth))
    q, t, steps = park_q(sc), 0.0, []
    while (step := planner.plan_next(q, t)) is not None:
        steps.append(step)
        q, t = step.traj.end_q, t + step.traj.duration
    return sc, truth, planner, steps


def test_the_planner_records_what_it_did_and_the_audit_labels_the_outcome(planned):
    _, truth, planner, steps = planned
    records = planner.records
    assert [(r.row, r.col) for r in records] == list(planner.order)
    assert all(r.empty is None and r.outcome is None for r in records)  # not the planner's
    labelled = label_records(records, truth)
    for r in labelled:
        assert r.empty == truth.cell(r.row, r.col).empty
        assert r.outcome == ("empty" if r.empty else "picked" if r.grasp else "skipped")
    picks = [r for r in records if r.grasp is not None]
    assert len(picks) == len(steps) and [s.cell for s in steps] == [(r.row, r.col) for r in picks]
    assert [r.place_index for r in picks] == list(range(len(picks)))
    assert planner.n_placed == len(picks) and planner.next_index == len(planner.order)


def test_outcomes_come_from_the_truth_not_from_the_record():
    world = grow_tray(default_scenario(**SCENARIO).world_config(), 3).world_model()
    empty = next((c.row, c.col) for c in world.cells if c.empty)
    full = [(c.row, c.col) for c in world.cells if not c.empty][:2]
    g = TrayGrasp(0.0, 0.0, 0.0, 0.01)
    records = [CellRecord(*full[0], grasp=g, t_start=0.0),
               CellRecord(*full[1], reason="no candidate", skip="no candidate"),
               CellRecord(*empty, grasp=g, t_start=3.0)]  # an air pick
    labelled = label_records(records, world)
    assert [(r.empty, r.outcome) for r in labelled] == [
        (False, "picked"), (False, "skipped"), (True, "empty")]
    assert labelled[1].skip == "no candidate" and labelled[2].grasp == g  # what the machine did


def test_the_truth_reaches_the_planner_only_where_a_mode_stands_in_for_a_sensor(planned):
    sc, truth, planner, _ = planned
    result = planner.perception
    with pytest.raises(ValueError, match="^verify truth: the planner needs the TrayTruth"):
        TrayPlanner(sc, source_tray(sc, truth), planner.p_WT, result)
    known = source_tray(sc, truth)  # what the machine knows: cells and walls, no plant
    assert {p.kind for p in known.parts} == {"wall"}
    assert all(c.stem_base is None and c.canopy_top_z is None for c in known.cells)
    from transplanter.system import build_system

    for verify in ("depth", "truth"):
        system = build_system(sc.with_overrides(verify=verify, max_cells=1))
        given = system.planner.make_planner.keywords["truth"]
        assert (given is None) == (verify == "depth")
        assert system.planner.make_planner.args[1] == source_tray(system.scenario,
                                                                  system.tray_world.world_model())
        # The State of both systems that update at every step is a few numbers.
        context = system.diagram.CreateDefaultContext()
        planner = system.planner.GetMyContextFromRoot(context)
        carrier = system.carrier.GetMyContextFromRoot(context)
        assert planner.num_abstract_states() == 0 and planner.num_discrete_state_groups() == 1
        assert carrier.num_abstract_states() == 1  # its FramePoseVector
        del context, planner, carrier
        system.close()


def test_a_grasp_no_destination_cell_takes_is_unplannable(planned):
    _, truth, planner, _ = planned
    rc = next((c.row, c.col) for c in truth.cells if not c.empty)
    cell = truth.cell(*rc)
    grasp = (float(cell.stem_base[0]), float(cell.stem_base[1]), 0.0, 0.008)
    plug = HeldPlug.of_cell(cell, grasp, cell.substrate_z, 0.025)
    found = planner.find_place(0.008, 0.0, plug)
    assert isinstance(found, Place) and found.index == planner.n_placed and found.verdict.ok
    big = HeldPlug((0.045, 0.045), (0.04, 0.04), plug.height, plug.below_tips, plug.offset)
    refused = planner.find_place(0.008, 0.0, big)
    assert isinstance(refused, Unplannable)
    assert refused.reason.startswith(f"place: no destination cell of {planner.places.count} "
                                     f"passes the place check (")
    assert np.isfinite(found.pose).all()
