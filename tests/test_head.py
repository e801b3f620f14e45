"""The head of several grippers (planning.head, planning.head_motion, transplanter.head_planner):
its layout, its loads verified together, its motion, and the one-gripper head as today's
machine."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planning.grasp import TrayGrasp
from planning.head import HeadConfig, HeadJoints, HeadLayout, ViewStop, body_radius, footprints_meet
from planning.head_motion import (
    Grip,
    LoadChecks,
    plan_head_captures,
    plan_load,
    rest_q,
)
from planning.motion import CellHeights, MotionConfig, plan_pick_and_place
from sim.camera import camera_model
from sim.faults import FaultSampler
from sim.world import grow_tray
from transplanter.damage import label_records
from transplanter.head_planner import HeadPlanner
from transplanter.pick_sensor import PickSensor
from transplanter.scenario import default_scenario
from transplanter.tray_perception import PerceptionResult, TrayPerception
from transplanter.tray_planner import TrayPlanner, TrayTruth, park_q, source_tray


def pot_row(n: int, pitch: float = 0.05) -> list[list[float]]:
    """A destination pot row of n pots along +y beside the tray (TCP z 0.025 m at the release:
    the plants as high as in the source tray)."""
    return [[0.34, (i - 0.5 * (n - 1)) * pitch, 0.025, 0.0] for i in range(n)]


def test_head_modules_fit_the_128_cell_pitch_and_denser_trays_take_every_other_row():
    head = HeadConfig(grippers=8)
    gripper = head.gripper()
    assert 2 * body_radius(gripper) + head.gripper_clearance < 0.035 < 0.060  # 35 mm rows
    assert body_radius(HeadConfig().gripper()) > 0.0175  # today's palm does not fit
    layout = HeadLayout(head, 0.035, 0.05)
    assert layout.step == 1 and layout.reason is None and len(layout.loads(8, 16)) == 16
    dense = HeadLayout(HeadConfig(grippers=4), 0.028, 0.05)  # a 200-cell tray's rows
    assert dense.step == 2 and dense.reason.startswith("every other row")
    assert [ld.rows for ld in dense.loads(10, 1)] == [(0, 2, 4, 6), (8, None, None, None),
                                                       (1, 3, 5, 7), (9, None, None, None)]
    # At any angle two neighbours 35 mm apart never meet.
    for phi in np.linspace(0.0, math.pi, 7):
        assert not footprints_meet([(0.0, 0.0, phi, 0.028), (0.0, 0.035, -phi, 0.028)],
                                   gripper, head.gripper_clearance)
    with pytest.raises(ValueError, match=r"^head.grippers: 8 grippers release a load into one "
                                         r"destination column"):
        default_scenario(head={"grippers": 8})
    with pytest.raises(ValueError, match=r"^head.pitch_range: the rail reaches"):
        default_scenario(head={"grippers": 4, "pitch_range": [0.033, 0.045]})
    with pytest.raises(ValueError, match=r"^destination.place_poses_W: a head of 2 grippers "
                                         r"releases a load into a pot row"):
        default_scenario(head={"grippers": 2}, destination={"place_poses_W": [
            [0.34, 0.0, 0.025, 0.0], [0.36, 0.05, 0.025, 0.0]]})  # not one x
    assert default_scenario(head={"grippers": 2}, destination={
        "place_poses_W": pot_row(2, 0.055)}).head_layout().dest_pitch == pytest.approx(0.055)


def test_a_one_gripper_load_is_todays_pick_and_place():
    motion = MotionConfig()
    grasp, heights = (0.01, 0.02, 0.7, 0.012), CellHeights(-0.01, 0.05, 0.045)
    place, closed = (0.6, 0.05, 0.08, 0.7), 0.0114
    q0 = np.array([0.0, 0.0, 0.2, 0.0, 0.01, 0.01])
    today = plan_pick_and_place(
        grasp, heights, q0, place, dataclasses.replace(motion, release_opening=grasp[3],
                                                       closed_opening=closed),
        p_WT=(0.0, 0.0, 0.05), captures=[(0.05, 0.0)], capture_dwell=0.1, clearance=0.002)
    head = plan_load(HeadJoints(1), None, q0, [Grip(grasp, heights, place, closed, 0.002)],
                     grasp[:2], place[:2], motion, HeadConfig(), p_WT=(0.0, 0.0, 0.05),
                     captures=[(0.05, 0.0)], capture_dwell=0.1)
    assert [s.name for s in head.segments] == [s.name for s in today.segments]
    for a, b in zip(today.segments, head.segments, strict=True):
        assert b.duration == pytest.approx(a.duration, abs=1e-12)
        np.testing.assert_allclose(b.q_end, a.q_end, atol=1e-12)


def test_the_one_gripper_head_plans_todays_picks_and_cycle():
    sc = default_scenario(tray_type=32, seed=3, perception="oracle", verify="truth",
                          max_cells=6)
    tray = grow_tray(sc.world_config(), sc.seed)
    truth = tray.world_model()
    result = TrayPerception(sc, tray, camera_model(sc.camera), cells=None).perceive()
    today = TrayPlanner(sc, source_tray(sc, truth), tray.X_WT[:3, 3], result,
                        truth=TrayTruth(truth))
    q, t = park_q(sc), 0.0
    while (step := today.plan_next(q, t)) is not None:
        q, t = step.traj.end_q, t + step.traj.duration
    head = HeadPlanner(sc, source_tray(sc, truth), tray.X_WT[:3, 3], result,
                       truth=TrayTruth(truth))
    loads = head.plan(park_q(sc), 0.0)
    picks = [r for r in today.records if r.grasp is not None]
    assert len(loads) == len(picks) >= 4
    assert [r.load for r in head.records if r.grasp is not None] == list(range(len(picks)))
    assert [dataclasses.replace(r, gripper=None, load=None) for r in head.records] == list(
        today.records)


@pytest.fixture(scope="module")
def tray128():
    sc = default_scenario(tray_type=128, seed=11, perception="oracle", verify="truth")
    tray = grow_tray(sc.world_config(), sc.seed)
    return tray, tray.world_model()


def head_planner(tray128, n: int, candidates: dict, verify: str = "off", head=None,
                 pick_sensor=False, **kw) -> HeadPlanner:
    """A head of n grippers (and `head`'s other fields) over the 128-cell tray with these
    candidates alone (every other cell perceived empty), releasing into a pot row; each pick
    checked after its lift with `pick_sensor` (close it after planning)."""
    tray, truth = tray128
    sc = default_scenario(tray_type=128, seed=11, perception="oracle", verify=verify,
                          head={"grippers": n, **(head or {})},
                          destination={"place_poses_W": pot_row(n)}, **kw)
    cells = {(c.row, c.col) for c in truth.cells}
    result = PerceptionResult({rc: tuple(candidates.get(rc, ())) for rc in cells},
                              {rc: rc not in candidates for rc in cells})
    sensor = (PickSensor(sc, truth, tray.X_WT, np.eye(4), FaultSampler(sc.faults))
              if pick_sensor else None)
    return HeadPlanner(sc, source_tray(sc, truth), tray.X_WT[:3, 3], result,
                       truth=TrayTruth(truth), pick_sensor=sensor)


def centre(truth, rc, dx=0.0, dy=0.0, phi=0.0, w=0.012) -> TrayGrasp:
    c = truth.cell(*rc).centre
    return TrayGrasp(float(c[0]) + dx, float(c[1]) + dy, phi, w)


def plan(planner: HeadPlanner):
    q = rest_q(planner.joints, planner.layout, park_q(planner.scenario))
    return planner.plan(q, 0.0)


def test_two_grippers_whose_blades_would_meet_are_refused(tray128):
    _, truth = tray128
    # Both turned along the rail, trimmed 7 mm toward each other: their palms overlap.
    meet_a = centre(truth, (0, 0), dy=0.007, phi=math.pi / 2)
    meet_b = centre(truth, (1, 0), dy=-0.007, phi=math.pi / 2)
    square_b = centre(truth, (1, 0))
    planner = head_planner(tray128, 2, {(0, 0): [meet_a], (1, 0): [meet_b, square_b]})
    plan(planner)
    rec = {(r.row, r.col): r for r in planner.records}
    # The selector went on to the next candidate: both picked in one load.
    assert rec[(0, 0)].grasp == meet_a and rec[(1, 0)].grasp == square_b
    assert rec[(0, 0)].load == rec[(1, 0)].load == 0 and rec[(1, 0)].gripper == 1

    planner = head_planner(tray128, 2, {(0, 0): [meet_a], (1, 0): [meet_b]})
    loads = plan(planner)
    rec = {(r.row, r.col): r for r in planner.records}
    (cell, why), = planner.deferrals
    assert cell == (1, 0) and "gripper 1's blades would meet gripper 0's" in why
    # The refused cell is picked later, in a load of its own, with the grasp it was refused.
    assert rec[(1, 0)].grasp == meet_b and rec[(1, 0)].load == len(loads) - 1
    assert [sorted(ld.picks) for ld in loads] == [[0], [rec[(1, 0)].gripper]]


def test_a_gripper_whose_every_grasp_meets_its_neighbours_takes_it_by_the_neighbour_giving_way(
        tray128):
    _, truth = tray128
    meet_a = centre(truth, (0, 0), dy=0.007, phi=math.pi / 2)
    square_a = centre(truth, (0, 0))
    meet_b = centre(truth, (1, 0), dy=-0.007, phi=math.pi / 2)
    # Slot 0 takes its first grasp, which leaves slot 1's only grasp nothing to fit beside:
    # chosen again with slot 0's set aside, slot 1 takes it and slot 0 its second.
    planner = head_planner(tray128, 2, {(0, 0): [meet_a, square_a], (1, 0): [meet_b]})
    loads = plan(planner)
    rec = {(r.row, r.col): r for r in planner.records}
    assert rec[(0, 0)].grasp == square_a and rec[(1, 0)].grasp == meet_b
    assert [sorted(ld.picks) for ld in loads] == [[0, 1]] and not planner.deferrals
    # Where the neighbour has nothing else, it keeps its grasp and the cell waits (the
    # deferral of test_two_grippers_whose_blades_would_meet_are_refused).


def test_a_gripper_over_an_empty_cell_stays_up_while_the_others_pick(tray128):
    _, truth = tray128
    picks = {(r, 3): [centre(truth, (r, 3))] for r in (0, 1, 3)}  # row 2: perceived empty
    planner = head_planner(tray128, 4, picks)
    (load,) = plan(planner)
    assert sorted(load.picks) == [0, 1, 3]
    j, traj = planner.joints, load.traj
    z_safe = planner.base.p_WT[2] + planner.base.motion.safe_height
    ts = np.linspace(traj.phase("fast_descent").t_start, traj.phase("lift").t_start, 50)
    q = traj.sample_many(ts)[0]
    idle, picking = q[:, j.index(2, "z")], q[:, j.index(0, "z")]
    assert idle.min() >= z_safe - 1e-9  # stayed up
    assert picking.min() == pytest.approx(traj.info.z_insert[0])  # went down into its cell
    assert traj.info.z_insert[2] is None
    rec = {(r.row, r.col): r for r in planner.records}
    assert rec[(2, 3)].skip == "perceived empty" and rec[(2, 3)].grasp is None
    assert [rec[(r, 3)].gripper for r in (0, 1, 3)] == [0, 1, 3]


def overhanging_leaf(truth):
    """(cell, neighbour, point): a leaf of `cell`'s seedling that reaches over the cell after it
    in the same column, a point of it there (tray frame, its lowest above that cell)."""
    for c in truth.cells:
        nb = (c.row + 1, c.col)
        if c.row % 2 or c.row + 1 >= truth.rows or c.empty:
            continue
        geo = truth.cell(*nb)
        for p in truth.parts:
            if p.kind != "leaf" or p.cell is None or tuple(p.cell) != (c.row, c.col):
                continue
            v = np.asarray(p.vertices)
            inside = np.all(np.abs(v[:, :2] - geo.centre[:2]) < 0.25 * geo.opening, axis=1)
            if inside.any():
                return (c.row, c.col), nb, v[inside][np.argmin(v[inside][:, 2])]
    raise AssertionError("no leaf overhangs a neighbour in this tray")


def test_a_neighbours_leaf_under_a_second_grippers_blade_is_caught(tray128):
    _, truth = tray128
    cell, nb, point = overhanging_leaf(truth)
    w = 0.010
    # Gripper 1's left blade straight under the neighbour's leaf, its own cell's grasp.
    bad = TrayGrasp(float(point[0]) - 0.5 * w - 0.001, float(point[1]), 0.0, w)
    planner = head_planner(tray128, 2, {cell: [centre(truth, cell)], nb: [bad]}, verify="truth",
                           refine={"enabled": False})
    verdict = planner.base.selector.verifier.verify(bad, nb)
    assert not verdict.ok and any(f"r{cell[0]}c{cell[1]}/" in r for r in verdict.reasons)
    plan(planner)
    rec = {(r.row, r.col): r for r in planner.records}
    assert rec[nb].grasp is None and rec[nb].skip == "not verified"  # it stayed up


def test_a_cell_whose_first_max_tries_grasps_fail_is_skipped(tray128):
    _, truth = tray128
    cell, nb, point = overhanging_leaf(truth)
    w = 0.010
    # Five grasps of the neighbour, each with a blade under the leaf of `cell`'s seedling.
    bad = [TrayGrasp(float(point[0]) - 0.5 * w - 0.001, float(point[1]) + 2e-4 * k, 0.0, w)
           for k in range(5)]
    for limit, tried in ((3, 3), (0, 5)):
        planner = head_planner(tray128, 2, {cell: [centre(truth, cell)], nb: bad},
                               verify="truth", head={"max_tries": limit},
                               refine={"enabled": False})
        plan(planner)
        rec = {(r.row, r.col): r for r in planner.records}
        assert rec[nb].grasp is None and rec[nb].tried == tried
        assert rec[nb].skip == "not verified"
        assert ("in 3 tries (max_tries)" in rec[nb].reason) == bool(limit)


def test_the_heads_executed_picks_are_audited_per_gripper(tray128):
    from transplanter.head_system import simulate_head

    tray, truth = tray128
    cell, nb, point = overhanging_leaf(truth)
    w = 0.010
    bad = TrayGrasp(float(point[0]) - 0.5 * w - 0.001, float(point[1]), 0.0, w)
    planner = head_planner(tray128, 2, {cell: [centre(truth, cell)], nb: [bad]})
    plan(planner)
    run = simulate_head(planner, truth, tray.X_WT)
    slot = next(r.gripper for r in planner.records if (r.row, r.col) == nb)
    # The PD-tracked modules follow the plan among the plants, and the blade that was planned
    # through the neighbour's leaf damages it at the executed states.
    assert run.tracking_error < 0.001 and run.sim_time_s >= run.times[-1]
    assert cell in run.damage and run.damage[cell].element.startswith(f"gripper {slot} ")
    assert run.damage[cell].during in (cell, nb)
    assert len(run.states) == 2 and all(s.shape == (len(run.times), 12) for s in run.states)


def test_the_grippers_cameras_take_their_cells_views_at_once_where_the_trims_reach():
    from planning.head import camera_stops

    layout = HeadLayout(HeadConfig(grippers=4), 0.035, 0.05)
    slot_y = [layout.slot_offset(i, 0.035) for i in range(4)]
    views = {0: [(0.10, slot_y[0] + 0.002), (0.10, slot_y[0] - 0.002)],
             1: [(0.101, slot_y[1])],
             2: [(0.10 + 0.03, slot_y[2])],  # 30 mm along x from the others: out of trim reach
             None: [(0.0, 0.1)]}
    stops = camera_stops(views, layout, (-0.18, 0.18))
    taken = [(k, xy) for s in stops for k, xy in s.tcp.items()]
    assert sorted((k, tuple(xy)) for k, xy in taken if k is not None) == sorted(
        [(0, v) for v in views[0]] + [(1, views[1][0]), (2, views[2][0])]
        + [(min(range(4), key=lambda i: abs(0.1 - slot_y[i])), (0.0, 0.1))])
    # Registration's view alone, the first views of 0 and 1 together, 2's apart, 0's second.
    assert [sorted(s.tcp) for s in stops][1:] == [[0, 1], [2], [0]]
    for s in stops:  # every camera's TCP within the trims of its slot
        for k, (x, y) in s.tcp.items():
            assert abs(x - s.carriage[0]) <= 0.008 + 1e-12
            assert abs(y - s.carriage[1] - slot_y[k]) <= 0.008 + 1e-12


def test_registrations_views_are_taken_on_a_path_that_ends_by_the_loads_own():
    from planning.head import camera_stops

    layout = HeadLayout(HeadConfig(grippers=4), 0.035, 0.05)
    slot_y = [layout.slot_offset(i, 0.035) for i in range(4)]
    deck = [(-0.2, -0.1), (0.25, -0.1), (-0.2, 0.1), (0.25, 0.1)]  # as registration asks
    stops = camera_stops({None: deck, 0: [(-0.21, slot_y[0])]}, layout, (-0.18, 0.18))
    # One crossing of the tray, not three: the far end's views first, the load's after.
    reg = [xy for s in stops[:4] for xy in s.tcp.values()]
    assert sorted(reg) == sorted(deck) and [x for x, _ in reg] == [0.25, 0.25, -0.2, -0.2]
    assert list(stops[4].tcp) == [0]


def test_meshcat_shows_and_records_every_gripper_of_the_head(tray128):
    from pydrake.geometry import Meshcat, MeshcatParams

    from transplanter.head_system import simulate_head

    tray, truth = tray128
    planner = head_planner(tray128, 2, {(0, 5): [centre(truth, (0, 5))],
                                        (1, 5): [centre(truth, (1, 5))]})
    plan(planner)
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    simulate_head(planner, truth, tray.X_WT, meshcat=meshcat, record=True)
    assert all(meshcat.HasPath(f"/drake/visualizer/gripper{i}") for i in range(2))
    assert not meshcat.HasPath("/drake/visualizer/gripper2")
    assert len(meshcat.StaticHtml()) > 1_000_000  # the recording, meshes inline


def test_meshcat_shows_and_records_a_heads_camera_carriage(tray128):
    from pydrake.geometry import Meshcat, MeshcatParams

    from transplanter.head_system import simulate_head

    tray, truth = tray128
    planner = head_planner(tray128, 2, {(0, 5): [centre(truth, (0, 5))]},
                           head={"camera_carriage": True})
    plan(planner)
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    simulate_head(planner, truth, tray.X_WT, meshcat=meshcat, record=True)
    assert meshcat.HasPath("/camera_carriage/beam") and meshcat.HasPath(
        "/camera_carriage/camera1")
    assert not meshcat.HasPath("/camera_carriage/camera2")


def test_the_grippers_turn_to_their_grasps_on_the_way_to_their_views_where_they_clear():
    from planning.head import ViewStop

    head = HeadConfig(grippers=2)
    layout = HeadLayout(head, 0.035, 0.05)
    j, motion = HeadJoints(2), MotionConfig()
    heights = CellHeights(-0.01, 0.05, 0.045)
    slot_y = [layout.slot_offset(i, layout.pick_pitch) for i in range(2)]
    place = [(0.34, layout.slot_offset(i, 0.05), 0.025, 0.0) for i in range(2)]
    q0 = rest_q(j, layout, (0.30, 0.0, 0.2, 0.0, 0.01, 0.01))

    def load(phis, ws, apart=0.0):
        """Grasps `apart` (m) farther apart than the slots, views as much nearer."""
        side = (-1.0, 1.0)
        grips = [Grip((0.10, slot_y[i] + side[i] * apart, phis[i], ws[i]), heights, place[i],
                      0.008) for i in range(2)]
        views = [ViewStop((0.14, 0.0), {i: (0.14, slot_y[i] - side[i] * apart)
                                        for i in range(2)})]
        return plan_load(j, layout, q0, grips, (0.10, 0.0), (0.34, 0.0), motion, head,
                         p_WT=(0.0, 0.0, 0.05), captures=views, capture_dwell=0.05)

    turns = [j.index(i, k) for i in range(2) for k in ("phi", "finger_left")]
    # Square grasps clear each other turned: after the view only the carriage and trims move.
    traj = load((0.6, -0.6), (0.012, 0.012))
    at_view = traj.phase("travel_to_view").q_end
    np.testing.assert_allclose(at_view[turns], traj.phase("travel").q_end[turns], atol=1e-12)
    # Both turned along the rail and opened wide, 43 mm apart at their grasps: their palms
    # would meet at views 27 mm apart, where they stand square to the rail instead.
    assert footprints_meet([(0.14, y, math.pi / 2, 0.028) for y in (-0.0135, 0.0135)],
                           layout.gripper, head.gripper_clearance)
    traj = load((math.pi / 2, math.pi / 2), (0.028, 0.028), apart=0.004)
    at_view = traj.phase("travel_to_view").q_end
    assert [at_view[j.index(i, "phi")] % math.pi for i in range(2)] == [0.0, 0.0]


def test_simulate_runs_a_head_tray_and_its_report_gives_every_pick_its_gripper_and_load():
    from transplanter.report import LOAD_KEYS, build_report, summary_table
    from transplanter.system import simulate
    from transplanter.tuning import apply_setting, full_setting, tray_metrics

    sc = default_scenario(tray_type=128, seed=11, perception="oracle", verify="truth",
                          head={"grippers": 2}, destination={"place_poses_W": pot_row(2)},
                          max_cells=32)  # rows 0 and 1: 16 loads of two
    run = simulate(sc, progress=False)
    report = build_report(run)
    loads = report["loads"]
    assert len(loads) == len(run.loads) >= 16 and all(tuple(ld) == LOAD_KEYS for ld in loads)
    for ld in loads:  # every load's parts add up to its cycle, its picks name it
        assert sum(ld["breakdown_s"].values()) == pytest.approx(ld["time_s"], abs=1e-3)
        picked = sorted(c["gripper"] for c in report["cells"]
                        if c["load"] == ld["index"] and c["outcome"] == "picked")
        assert picked == ld["grippers"]
    picked = [c for c in report["cells"] if c["outcome"] == "picked"]
    assert picked and {c["gripper"] for c in picked} == {0, 1}
    span = sum(ld["time_s"] for ld in loads)
    assert report["summary"]["seedlings_per_hour"] == pytest.approx(3600 * len(picked) / span,
                                                                    rel=1e-5)
    assert report["summary"]["damaged"] == 0
    assert "a head of 2 grippers" in summary_table(report)
    # tune's metrics read each pick on the states of the gripper that made it: among the
    # plants every TCP stood over its own grasp (gripper 0's is 35 mm from gripper 1's)
    metrics = tray_metrics(run)
    assert len(metrics.picks) == len(picked) and metrics.damaged == 0
    assert max(p.max_lateral for p in metrics.picks) < 0.001
    assert min(p.min_clearance for p in metrics.picks) > 0.0
    slow = apply_setting(sc, {"rail_velocity": 0.2, "v2": 0.05, "flying_speed": 0.0})
    assert (slow.head.rail_velocity, slow.motion.v2, slow.head.trim_velocity) == (
        0.2, 0.05, sc.head.trim_velocity)
    assert slow.head.flying_speed == 0.0 < sc.head.flying_speed  # the head stops, a setting
    # a sweep keys its rows by every setting of its own scenario, the head's included
    assert full_setting(slow, {"v1": 0.8}) | {"v1": 1.0} == full_setting(slow, {})
    assert full_setting(slow, {})["rail_velocity"] == 0.2 != HeadConfig().rail_velocity
    # faults act on a head as on the gantry: with the tray moved 3 mm after the photograph (no
    # registration with oracle perception) the truth verifier refuses grasps it accepted on
    # the tray in place, the selector goes on to others, and nothing is damaged
    moved = simulate(sc.with_overrides(faults={"tray_offset": [0.003, 0.0]}), progress=False)
    assert sum(a.tried for a in moved.records) > sum(a.tried for a in run.records)
    assert not moved.damage
    # and the pick faults: every pick is checked after its lift, each cell reported once
    slips = simulate(sc.with_overrides(faults={"slip_rate": 0.3}), progress=False)
    cells = [(r.row, r.col) for r in slips.records]
    assert len(cells) == len(set(cells)) == len(run.records) and not slips.damage
    again = [r for r in slips.records if r.attempts == 2]
    assert again and {r.check for r in again} <= {"picked", "slipped"}
    assert all(r.check == "picked" for r in run.records if r.grasp is not None)


@pytest.mark.parametrize("name, carriage", [("head8", False), ("head8-carriage", True)])
def test_the_shipped_head_scenarios_are_the_benchmarks_machines(name, carriage):
    """scenarios/head8.yaml, the README's head, loads as eight grippers over the pot row of
    bench_head (pots 50 mm apart beside the tray, one a gripper); head8-carriage.yaml as the
    same head with its camera carriage."""
    from pathlib import Path

    from transplanter.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / f"{name}.yaml")
    assert sc.head.grippers == 8 and sc.head.camera_carriage is carriage
    assert np.allclose(np.asarray(sc.destination.place_poses_W), pot_row(8))


def test_of_two_grippers_a_load_cannot_take_together_the_slower_or_harder_one_stays_up(tray128):
    from planning.selection import Selection
    from transplanter.head_planner import GripperPick

    _, truth = tray128
    planner = head_planner(tray128, 2, {}, verify="truth")
    verifier = planner.base.selector.verifier
    fast = planner.base.motion.fast_clearance

    def pick(slot, tried, descent=None):
        rc = (slot, 0)
        grasp = centre(truth, rc)
        v = verifier.verify(grasp, rc)
        assert v.ok and v.descent >= fast
        if descent is not None:
            v = dataclasses.replace(v, descent=descent)
        return GripperPick(slot, truth.cell(*rc), grasp, v, None, None, None,
                           Selection(grasp=grasp, verdict=v, tried=tried))

    assert planner._yielder({0: pick(0, 1), 1: pick(1, 1)}, 0, 1) == 1  # alike: the later
    assert planner._yielder({0: pick(0, 3), 1: pick(1, 1)}, 0, 1) == 0  # harder to verify
    # A grasp that would pass its canopy at V2 stays up before one that took more tries.
    assert planner._yielder({0: pick(0, 1, 0.5 * fast), 1: pick(1, 3)}, 0, 1) == 0


def test_a_head_gripper_passes_its_canopy_at_v1_where_only_its_closing_stroke_nears_a_leaf(
        tray128):
    _, truth = tray128
    # Its closing stroke passes 0.47 mm from a leaf, its blades' descent more than 0.5 mm.
    near = centre(truth, (0, 2), dx=-0.001, phi=0.8, w=0.010)
    one = head_planner(tray128, 1, {(0, 2): [near]}, verify="truth")
    v = one.base.selector.verifier.verify(near, (0, 2))
    fast = one.base.motion.fast_clearance
    assert v.ok and min(v.clearance["leaf"], v.clearance["stem"]) < fast <= v.descent
    (load,) = plan(one)
    heights = CellHeights.from_cell(truth.cell(0, 2))
    e = one.base.motion.e_height
    z_off = one.base.p_WT[2]
    # One gripper keeps today's rule (the least clearance of all its sweeps): V2 from above
    # the canopy; on a head the descent's own sweeps decide: V1 down to the soil.
    assert load.traj.info.z_e[0] == pytest.approx(z_off + heights.canopy_top_z + e)
    two = head_planner(tray128, 2, {(0, 2): [near], (1, 2): [centre(truth, (1, 2))]},
                       verify="truth")
    (load,) = plan(two)
    assert sorted(load.picks) == [0, 1]
    assert load.traj.info.z_e[0] == pytest.approx(z_off + heights.substrate_z + e)


def small_head(n: int):
    """A head of n grippers over 35 mm rows into 50 mm pots: its config, layout, joints, the
    default motion and the slots' y at the pick pitch (m)."""
    head = HeadConfig(grippers=n)
    layout = HeadLayout(head, 0.035, 0.05)
    return (head, layout, HeadJoints(n), MotionConfig(),
            [layout.slot_offset(i, layout.pick_pitch) for i in range(n)])


def test_a_blended_carry_moves_sideways_only_where_the_stopping_one_does():
    head, layout, j, motion, slot_y = small_head(3)
    q0 = rest_q(j, layout, (0.30, 0.0, 0.2, 0.0, 0.01, 0.01))
    soils = (-0.004, -0.001, -0.006)

    def load(config, picking=(0, 1, 2)):
        grips = [Grip((0.10, slot_y[i], 0.0, 0.012), CellHeights(soils[i], 0.06, 0.045),
                      (0.34, layout.slot_offset(i, 0.05), 0.025, 0.0), 0.008, 0.002)
                 if i in picking else None for i in range(3)]
        return plan_load(j, layout, q0, grips, (0.10, 0.0), (0.34, 0.0), motion, config,
                         p_WT=(0.0, 0.0, 0.05))

    z = [j.index(i, "z") for i in range(3)]
    for picking in ((0, 1, 2), (0, 2)):
        stops = load(dataclasses.replace(head, blend=False), picking)
        blended = load(head, picking)
        assert blended.duration < stops.duration - 0.05
        carry_z = stops.phase("carry").q_start[z]  # the strokes' heights in the stopping carry
        seg = blended.phase("carry")
        assert np.all(seg.qd_start[z] > 0.0)  # still rising from the lift
        assert np.all(seg.position_extrema()[0][z] >= carry_z - 1e-9)
        # Every stroke alike: the grippers and their plants keep their relative heights.
        q = blended.sample_many(np.linspace(seg.t_start, seg.t_end, 40))[0][:, z]
        np.testing.assert_allclose(q - q[:, :1], np.broadcast_to(carry_z - carry_z[0], q.shape),
                                   atol=1e-9)
        # Into the place descent without a stop only when every gripper releases.
        assert (np.all(seg.qd_end[z] < 0.0)) == (len(picking) == 3)
        np.testing.assert_allclose(blended.end_q, stops.end_q, atol=1e-9)
    # The highest stroke 0.1 mm under its upper limit at the carry height: rising on into the
    # carry would pass the limit, so the load stops between them as before.
    low = dataclasses.replace(motion, lift_height=0.40 - 0.05 - 0.005 - 1e-4)
    grips = [Grip((0.10, slot_y[i], 0.0, 0.012), CellHeights(soils[i], 0.06, 0.045),
                  (0.34, layout.slot_offset(i, 0.05), 0.025, 0.0), 0.008, 0.002)
             for i in range(3)]
    a, b = (plan_load(j, layout, q0, grips, (0.10, 0.0), (0.34, 0.0), low, cfg,
                      p_WT=(0.0, 0.0, 0.05)) for cfg in (head, dataclasses.replace(
                          head, blend=False)))
    assert [s.name for s in a.segments] == [s.name for s in b.segments]
    assert a.duration == pytest.approx(b.duration, abs=1e-12)


def test_a_loads_rise_after_its_release_runs_into_the_next_loads_travel(tray128):
    _, truth = tray128
    picks = {(r, c): [centre(truth, (r, c))] for r in (0, 1) for c in (0, 1)}
    planner = head_planner(tray128, 2, picks)
    first, last = plan(planner)
    j, z_carry = planner.joints, first.traj.info.z_carry
    z = [j.index(i, "z") for i in range(2)]
    rise = first.traj.segments[-1]
    assert rise.name == "place_rise" and np.all(rise.qd_end[z] > 0.0)  # still rising
    np.testing.assert_allclose(rise.q_end[z], z_carry, atol=1e-12)
    travel = last.traj.segments[0]
    np.testing.assert_array_equal(travel.qd_start, rise.qd_end)
    # The travel starts sideways at the carry height and stays above the safe height.
    assert np.all(travel.position_extrema()[0][z] >= planner.base.p_WT[2]
                  + planner.base.motion.safe_height - 1e-9)
    # The tray's last load comes to rest, and its picks' records end with it.
    assert not np.any(last.traj.segments[-1].qd_end)
    assert last.traj.phase("place_rise").t_end < last.traj.duration
    ends = [r.t_end for r in planner.records if r.load == last.index]
    assert ends == pytest.approx([last.t_start + last.traj.duration] * 2)


def test_grasps_a_load_could_not_take_are_refused_before_verification(tray128):
    _, truth = tray128
    meet_a = centre(truth, (0, 0), dy=0.007, phi=math.pi / 2)
    meets = [centre(truth, (1, 0), dy=-0.007 + 1e-4 * k, phi=math.pi / 2) for k in range(3)]
    square_b = centre(truth, (1, 0))
    planner = head_planner(tray128, 2, {(0, 0): [meet_a], (1, 0): [*meets, square_b]},
                           head={"max_tries": 1})
    plan(planner)
    rec = {(r.row, r.col): r for r in planner.records}
    # The three grasps whose blades would meet gripper 0's were not tried against max_tries:
    # the fourth is taken in the same load.
    assert rec[(1, 0)].grasp == square_b and rec[(1, 0)].tried == 4
    assert rec[(0, 0)].load == rec[(1, 0)].load == 0 and not planner.deferrals
    # Left with those alone, the cell goes to a load of its own, where they fit.
    planner = head_planner(tray128, 2, {(0, 0): [meet_a], (1, 0): meets},
                           head={"max_tries": 1})
    loads = plan(planner)
    (cell, why), = planner.deferrals
    assert cell == (1, 0) and "fit: head: gripper 1's blades would meet gripper 0's" in why
    rec = {(r.row, r.col): r for r in planner.records}
    assert rec[(1, 0)].grasp == meets[0] and rec[(1, 0)].load == len(loads) - 1 == 1


def test_a_gripper_left_up_comes_to_the_travel_height_on_the_way_to_the_first_view():
    from planning.head import ViewStop

    head, layout, j, motion, slot_y = small_head(2)
    q0 = rest_q(j, layout, (0.34, 0.0, 0.17, 0.0, 0.01, 0.01))
    q0[j.index(1, "z")] = 0.30  # left up over the destination by the last load
    grips = [Grip((0.10, slot_y[i], 0.0, 0.012), CellHeights(-0.004, 0.06, 0.045),
                  (0.34, layout.slot_offset(i, 0.05), 0.025, 0.0), 0.008) for i in range(2)]
    views = [ViewStop((0.14, 0.0), {i: (0.14, slot_y[i]) for i in range(2)})]
    traj = plan_load(j, layout, q0, grips, (0.10, 0.0), (0.34, 0.0), motion, head,
                     p_WT=(0.0, 0.0, 0.05), captures=views, capture_dwell=0.05)
    z = [j.index(i, "z") for i in range(2)]
    np.testing.assert_allclose(traj.phase("travel_to_view").q_end[z], 0.05 + motion.safe_height,
                               atol=1e-12)
    # After the last view only the carriage, trims, wrists and fingers move to the grasps.
    travel = traj.phase("travel")
    np.testing.assert_allclose(travel.q_end[z], travel.q_start[z], atol=1e-12)


def test_between_camera_stops_the_carriage_takes_the_shared_step_and_the_trims_the_rest():
    from planning.head import camera_stops

    layout = HeadLayout(HeadConfig(grippers=3), 0.035, 0.05)
    slot_y = [layout.slot_offset(i, 0.035) for i in range(3)]
    # Slot 2's one view 14 mm along x from the others' first: the carriage stands between.
    views = {0: [(0.100, slot_y[0]), (0.101, slot_y[0])],
             1: [(0.100, slot_y[1]), (0.101, slot_y[1])], 2: [(0.114, slot_y[2])]}
    first, second = camera_stops(views, layout, (-0.18, 0.18))
    assert sorted(first.tcp) == [0, 1, 2] and sorted(second.tcp) == [0, 1]

    def trim(stop, i):
        return stop.tcp[i][0] - stop.carriage[0]

    # Both shared slots step 1 mm: the carriage does, their trims stay (-7 mm each).
    assert second.carriage[0] - first.carriage[0] == pytest.approx(0.001)
    for i in (0, 1):
        assert trim(second, i) == pytest.approx(trim(first, i)) == pytest.approx(-0.007)
    # Planned, slot 2's gripper (no view at the second stop) keeps its trims there.
    j, motion = HeadJoints(3), MotionConfig()
    grips = [Grip((0.100 + (0.014 if i == 2 else 0.0), slot_y[i], 0.0, 0.012),
                  CellHeights(-0.004, 0.06, 0.045), (0.34, layout.slot_offset(i, 0.05), 0.025,
                                                     0.0), 0.008) for i in range(3)]
    q0 = rest_q(j, layout, (0.34, 0.0, 0.17, 0.0, 0.01, 0.01))
    traj = plan_load(j, layout, q0, grips, (0.107, 0.0), (0.34, 0.0), motion,
                     layout.config, p_WT=(0.0, 0.0, 0.05), captures=[first, second],
                     capture_dwell=0.05)
    trims = [j.index(2, "trim_x"), j.index(2, "trim_y")]
    np.testing.assert_allclose(traj.phase("capture_travel").q_end[trims],
                               traj.phase("travel_to_view").q_end[trims], atol=1e-12)


def test_a_head_takes_its_camera_frames_passing_every_other_joint_at_rest():
    from planning.head import camera_stops

    layout = HeadLayout(HeadConfig(grippers=3), 0.035, 0.05)
    slot_y = [layout.slot_offset(i, 0.035) for i in range(3)]
    views = {0: [(0.100, slot_y[0]), (0.101, slot_y[0])],
             1: [(0.100, slot_y[1]), (0.101, slot_y[1])], 2: [(0.114, slot_y[2])]}
    stops = camera_stops(views, layout, (-0.18, 0.18))
    j, motion = HeadJoints(3), MotionConfig()
    grips = [Grip((0.100 + (0.014 if i == 2 else 0.0), slot_y[i], 0.0, 0.012),
                  CellHeights(-0.004, 0.06, 0.045), (0.34, layout.slot_offset(i, 0.05), 0.025,
                                                     0.0), 0.008) for i in range(3)]
    q0 = rest_q(j, layout, (0.34, 0.0, 0.17, 0.0, 0.01, 0.01))

    def load(flying: float):
        head = HeadConfig(grippers=3, flying_speed=flying)
        checks = LoadChecks((ViewStop((0.147, 0.0), {i: (0.14 + (0.014 if i == 2 else 0.0),
                                                         slot_y[i]) for i in range(3)}),),
                            (ViewStop((0.30, 0.0), {i: (0.30, layout.slot_offset(i, 0.05))
                                                    for i in range(3)}),), 0.05, 0.05)
        return plan_load(j, layout, q0, grips, (0.107, 0.0), (0.34, 0.0), motion, head,
                         p_WT=(0.0, 0.0, 0.05), captures=stops, capture_dwell=0.05,
                         checks=checks)

    stopping, passing = load(0.0), load(0.25)
    names = [s.name for s in passing.segments]
    assert "capture" not in names and "capture" in [s.name for s in stopping.segments]
    assert passing.info.views == stopping.info.views == len(stops) == 2
    # Each view's move ends with the cameras where the stop puts them, the carriage passing
    # at 0.25 m/s towards what comes next (the second view at +x, then the grasps at -x;
    # after the lift both checks towards the pots at +x), every other joint at rest.
    ends = [passing.phase("travel_to_view"), passing.phase("capture_travel"),
            passing.phase("check"), passing.phase("gripper_check")]
    for seg, stop, sign in zip(ends, (*stops, None, None), (1, -1, 1, 1), strict=True):
        assert seg.qd_end[0] == pytest.approx(0.25 * sign, abs=1e-12)
        np.testing.assert_allclose(seg.qd_end[1:], 0.0, atol=1e-12)
        if stop is not None:
            for i, (x, y) in stop.tcp.items():
                np.testing.assert_allclose(j.tcp(seg.q_end, i, layout)[:2], (x, y),
                                           atol=1e-9)
    # The same stops and grasps, the frames taken on the fly: a shorter load.
    assert passing.duration < stopping.duration - 0.1
    np.testing.assert_allclose(passing.end_q, stopping.end_q, atol=1e-12)
    # A load whose views found no grasp passes all but its last stop, and counts them all.
    only_views = plan_head_captures(j, layout, q0, stops, 0.05, motion, HeadConfig(grippers=3),
                                    p_WT=(0.0, 0.0, 0.05))
    assert [s.name for s in only_views.segments].count("capture") == 1
    assert only_views.info.views == len(stops)


def test_a_blend_that_would_carry_the_plants_lower_than_the_stopping_carry_is_refused():
    from planning.head_motion import _blended_carry, _Head

    head, layout, j, motion, slot_y = small_head(2)
    z = [j.index(i, "z") for i in range(2)]
    lift_top = rest_q(j, layout, (0.10, 0.0, 0.17, 0.0, 0.005, 0.005))
    start = lift_top.copy()
    start[z] -= 0.08  # the free lift's start
    g = _Head(start, j, layout, motion, head)
    carry = lift_top.copy()
    carry[0] = 0.34  # over the pots, the strokes 20 mm under their heights at the lift's end:
    carry[z] -= 0.02  # the held plants would pass over the next columns' canopies that low
    place = carry.copy()
    place[z] = 0.075
    assert not _blended_carry(g, lift_top, carry, place, True, head)
    assert g.p.segments == [] and np.array_equal(g.p.q, start)  # nothing added
    # At the lift's heights the same blend is taken, its carry no lower than they are.
    carry[z] += 0.02
    assert _blended_carry(g, lift_top, carry, place, True, head)
    seg = next(s for s in g.p.segments if s.name == "carry")
    assert np.all(seg.position_extrema()[0][z] >= lift_top[z] - 1e-9)


def test_the_unseen_carriers_replayed_on_the_log_latch_what_they_latch_in_the_diagram(tray128):
    import copy

    from transplanter.head_system import simulate_head

    tray, truth = tray128
    planner = head_planner(tray128, 2, {(0, 5): [centre(truth, (0, 5))],
                                        (1, 5): [centre(truth, (1, 5))]})
    plan(planner)
    replayed = simulate_head(planner, truth, tray.X_WT)
    # A log sampled more coarsely than the carriers' updates keeps them in the diagram.
    coarse = copy.copy(planner)
    coarse.scenario = dataclasses.replace(planner.scenario,
                                          audit_period=2 * planner.scenario.control_period)
    in_diagram = simulate_head(coarse, truth, tray.X_WT)
    assert len(in_diagram.times) < len(replayed.times)
    kinds = [(e.cell, e.kind, e.t) for e in replayed.events]
    assert {k for _, k, _ in kinds} >= {"attach", "release"}
    assert kinds == [(e.cell, e.kind, e.t) for e in in_diagram.events]
    for a, b in zip(replayed.events, in_diagram.events, strict=True):
        np.testing.assert_array_equal(a.X, b.X)


def checked(tray128, n: int, cells, faults: dict) -> HeadPlanner:
    """A head of n grippers that checks its picks of `cells` (at their centres) after the lift,
    its tray planned, under these pick faults."""
    _, truth = tray128
    planner = head_planner(tray128, n, {rc: [centre(truth, rc)] for rc in cells}, "truth",
                           pick_sensor=True, faults=faults)
    try:
        plan(planner)
    finally:
        planner.base.pick_sensor.close()
    return planner


def picks(planner: HeadPlanner) -> list:
    """The planner's records of the cells it picked (checked or not)."""
    return [r for r in planner.records if r.grasp is not None]


def test_a_heads_picks_are_checked_after_their_lift_and_a_failed_pick_is_handled(tray128):
    from transplanter.head_system import simulate_head

    tray, truth = tray128
    cells = [(2, 0), (3, 0)]  # two full cells of one column: one load of two
    assert not any(truth.cell(*rc).empty for rc in cells)
    held = checked(tray128, 2, cells, {})
    (load,) = held.planned
    names = [s.name for s in load.traj.segments]
    assert names.index("lift_free") < names.index("check") < names.index("gripper_check") < \
        names.index("carry")
    assert names.count("check") == names.count("gripper_check") == 1  # both grippers at once
    assert [r.check for r in picks(held)] == ["picked", "picked"]
    # The cameras' stops move the carriage alone: the grippers keep their places to each other.
    at = {s.name: s.q_end for s in load.traj.segments}
    tcp = [held.joints.tcps(at[k])[:, :2] for k in ("close", "check", "gripper_check",
                                                    "place_descent")]
    np.testing.assert_allclose(tcp[1][1] - tcp[1][0], tcp[0][1] - tcp[0][0], atol=1e-9)
    np.testing.assert_allclose(tcp[2][1] - tcp[2][0], tcp[3][1] - tcp[3][0], atol=1e-9)
    # Seed 4 at a 0.5 slip rate: (2, 0)'s first pick slips, (3, 0)'s holds, and so does the
    # second pick of (2, 0), in a load of its own after the tray's.
    one = checked(tray128, 2, cells, {"slip_rate": 0.5, "seed": 4})
    first, second = one.planned
    assert first.after == {0: "empty"} and second.attempts == {0: 1} and not second.after
    assert "place_descent" in [s.name for s in first.traj.segments]  # gripper 1 releases
    rec = {(r.row, r.col): r for r in picks(one)}
    assert len(rec) == 2 and len({(r.row, r.col) for r in one.records}) == len(one.records)
    assert rec[(2, 0)].attempts == 2 and rec[(3, 0)].attempts == 1
    assert rec[(2, 0)].check == rec[(3, 0)].check == "picked"
    assert rec[(2, 0)].load == 1 and rec[(2, 0)].t_start == first.t_start
    assert rec[(2, 0)].cycle_time == pytest.approx(
        first.traj.duration / 2 + second.traj.duration)
    # The load's motion up to the check is the same as without a failed check.
    up_to = names.index("check") + 1
    for a, b in zip(load.traj.segments[:up_to], first.traj.segments[:up_to], strict=True):
        assert a.name == b.name and a.duration == b.duration
        np.testing.assert_array_equal(a.q_end, b.q_end)
    # Every failure the checks catch, and what the executed head does with it: the plug left
    # in its cell (picked again, then reported), dropped (not in the gripper camera's view),
    # broken (let go over the reject bin); no release, the place left free.
    for rate, check, event, retried in (("slip_rate", "slipped", "slip", True),
                                        ("drop_rate", "dropped", "drop", False),
                                        ("break_rate", "broken", "reject", False)):
        planner = checked(tray128, 2, cells, {rate: 1.0})
        assert [r.check for r in picks(planner)] == [check, check]
        assert all(r.place is None and r.t_release is None for r in picks(planner))
        assert [r.attempts for r in picks(planner)] == [1 + retried] * 2
        assert len(planner.planned) == 1 + 2 * retried
        assert not any("place_descent" in [s.name for s in ld.traj.segments]
                       for ld in planner.planned)
        run = simulate_head(planner, truth, tray.X_WT)
        assert not run.damage
        assert [e.kind for e in run.events if e.cell == cells[0]][-1] == event
        assert [r.outcome for r in label_records(picks(planner), truth)] == [check, check]


def test_a_reject_bin_the_heads_carriage_cannot_reach_is_refused_before_planning(tray128):
    _, truth = tray128
    with pytest.raises(ValueError, match=r"pick_check.reject_W.*outside the head carriage"):
        head_planner(tray128, 2, {(2, 0): [centre(truth, (2, 0))]}, "truth", pick_sensor=True,
                     pick_check={"reject_W": (5.0, 0.15)})
    planner = head_planner(tray128, 2, {}, "truth", pick_sensor=True)  # the default bin
    planner.base.pick_sensor.close()


def test_the_one_gripper_head_checks_its_picks_as_todays_machine(tray128):
    sc = default_scenario(tray_type=32, seed=3, perception="oracle", verify="truth",
                          max_cells=4)
    tray = grow_tray(sc.world_config(), sc.seed)
    truth = tray.world_model()
    result = TrayPerception(sc, tray, camera_model(sc.camera), cells=None).perceive()

    def sensor():
        return PickSensor(sc, truth, tray.X_WT, np.eye(4), FaultSampler(sc.faults))

    today = TrayPlanner(sc, source_tray(sc, truth), tray.X_WT[:3, 3], result,
                        truth=TrayTruth(truth), pick_sensor=sensor())
    q, t = park_q(sc), 0.0
    while (step := today.plan_next(q, t)) is not None:
        q, t = step.traj.end_q, t + step.traj.duration
    head = HeadPlanner(sc, source_tray(sc, truth), tray.X_WT[:3, 3], result,
                       truth=TrayTruth(truth), pick_sensor=sensor())
    head.plan(park_q(sc), 0.0)
    picks = [r for r in today.records if r.grasp is not None]
    assert len(picks) >= 3 and all(r.check == "picked" for r in picks)
    assert "gripper_check" in [s.name for s in head.planned[0].traj.segments]
    # The same records, times alike to rounding (today's machine runs its pick in two steps).
    timed = ("t_start", "t_lift", "t_release", "t_end", "cycle_time")
    for a, b in zip(today.records, head.records, strict=True):
        b = dataclasses.replace(b, gripper=None, load=None)
        untimed = dict.fromkeys((*timed, "breakdown"))
        assert dataclasses.replace(b, **untimed) == dataclasses.replace(a, **untimed)
        if a.grasp is not None:
            for k in timed:
                assert getattr(b, k) == pytest.approx(getattr(a, k), abs=1e-9)
            assert b.breakdown == pytest.approx(a.breakdown, abs=1e-9)
