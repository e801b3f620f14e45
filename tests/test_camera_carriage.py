"""The camera carriage (head.camera_carriage, planning.camera_carriage): a second carriage takes
a head's views while the head is away, never nearer the head than head.carriage_gap."""

from __future__ import annotations

import numpy as np
import pytest

from planning.camera_carriage import (
    DT,
    FRAMES,
    CameraCarriage,
    Run,
    carriage_x,
    frame_times,
    place_run,
)
from planning.head import HeadConfig, HeadJoints, ViewStop
from planning.head_motion import plan_carriage_views
from transplanter.scenario import default_scenario

GAP = 0.10
P_WT = (0.0, 0.0, 0.05)


def four_head():
    """A head of four over a 128-cell tray's rows, its camera carriage on the -x side."""
    sc = default_scenario(tray_type=128, head={"grippers": 4, "camera_carriage": True},
                          destination={"place_poses_W": [[0.34, (i - 1.5) * 0.05, 0.025, 0]
                                                         for i in range(4)]})
    return sc, HeadJoints(4), sc.head_layout()


def carriage(sc, joints, layout) -> CameraCarriage:
    return CameraCarriage(joints, layout, sc.head, sc.motion, p_WT=P_WT, capture_dwell=0.05,
                          side=1.0, y=0.0)


def head_moves(car: CameraCarriage, xs_times: list[tuple[float, float]]) -> list[Run]:
    """A 'head' (the carriage's own kinematics, its x limits those of the head's rails) that
    moves its carriage to each x at each start time (s)."""
    runs, q = [], car.q0.copy()
    q[0] = xs_times[0][0]
    for x, t in xs_times[1:]:
        traj = plan_carriage_views(car.joints, car.layout, q, [], 0.0, car.motion, car.head,
                                   p_WT=P_WT, park_x=x, limits=car.joints.limits(car.head))
        runs.append(Run(t, traj))
        q = traj.end_q
    return runs


def one_view(car: CameraCarriage, head_x: float):
    """The carriage's run of one view at x = 0.15 (slot 0's camera), then out of the way of a
    head at head_x; and its frames' times."""
    layout = car.layout
    stop = ViewStop((0.15, 0.0), {0: (0.15, layout.slot_offset(0, layout.pick_pitch))})
    run = car.plan([stop], car.park_x(head_x))
    return run, frame_times(run, FRAMES)


def test_a_run_is_placed_after_the_head_has_left_and_before_it_starts_its_load():
    sc, joints, layout = four_head()
    car = carriage(sc, joints, layout)
    # The head stands over x = 0.20 until t = 0.5, goes to the pots at 0.50 and comes back
    # for its load at t = 2.0.
    head = head_moves(car, [(0.20, 0.0), (0.50, 0.5), (0.18, 2.0)])
    run, frames = one_view(car, 0.18)
    assert len(frames) == 1 and run.info.views == 1

    def timeline(wait):
        ts = DT * np.arange(int(4.0 / DT))
        moved = head[:-1] + [Run(head[-1].t_start + (wait or 0.0), head[-1].traj)]
        return carriage_x(moved, 0.20, ts), head[-1].t_start + (wait or 0.0)

    placed = place_run(run, frames, t_free=0.0, frames_after=0.3, t0=0.0, head=timeline,
                       carriage_before=np.array([car.q0[0]]), side=1.0, gap=GAP,
                       speed=car.speed, waits=[None, 0.5, 1.0])
    assert placed is not None and placed.wait is None  # no wait: the head is away long enough
    frame = placed.t_start + frames[0]
    assert 0.3 <= frame <= 2.0
    # Sampled finely, the two never come nearer than the gap.
    ts = np.arange(0.0, 4.0, 0.001)
    gap = carriage_x(head, 0.20, ts) - carriage_x([Run(placed.t_start, run)], car.q0[0], ts)
    assert gap.min() >= GAP
    # While the head stands over 0.20 the view at 0.15 cannot be taken: the frame waits for
    # it to leave (it is 50 mm from the view, less than the gap).
    leaves = ts[carriage_x(head, 0.20, ts) > 0.15 + GAP][0]
    assert frame > leaves


def test_a_head_that_comes_back_too_soon_waits_and_one_that_never_leaves_takes_no_run():
    sc, joints, layout = four_head()
    car = carriage(sc, joints, layout)
    run, frames = one_view(car, 0.18)

    def comes_back(at: float):
        head = head_moves(car, [(0.20, 0.0), (0.50, 0.1), (0.18, at)])

        def timeline(wait):
            moved = head[:-1] + [Run(head[-1].t_start + (wait or 0.0), head[-1].traj)]
            ts = DT * np.arange(int((moved[-1].t_end + 0.5) / DT))
            return carriage_x(moved, 0.20, ts), moved[-1].t_start
        return timeline

    kw = dict(t_free=0.0, frames_after=0.0, t0=0.0, carriage_before=np.array([car.q0[0]]),
              side=1.0, gap=GAP, speed=car.speed)
    # Back 0.35 s after leaving: too soon for the carriage's 0.6 m to the view and back.
    placed = place_run(run, frames, head=comes_back(0.45), waits=[None, 0.4, 0.8, 1.6], **kw)
    assert placed is not None and placed.wait in (0.4, 0.8, 1.6)
    assert place_run(run, frames, head=comes_back(0.45), waits=[None], **kw) is None
    # A head that stays over 0.20: the view at 0.15 is never free.
    stay = head_moves(car, [(0.20, 0.0), (0.21, 0.1)])

    def stays(wait):
        ts = DT * np.arange(int(5.0 / DT))
        return carriage_x(stay, 0.20, ts), 4.0 + (wait or 0.0)
    assert place_run(run, frames, head=stays, waits=[None, 1.0], **kw) is None


def test_a_carriage_in_the_heads_way_must_leave_before_the_head_comes():
    sc, joints, layout = four_head()
    car = carriage(sc, joints, layout)
    # Parked at 0.15 (its earlier runs' end); the head away at 0.60 until t = 1, over 0.22
    # (0.07 m from the parked carriage: too near) from about 1.3 s, away again from 2 s.
    head = head_moves(car, [(0.60, 0.0), (0.22, 1.0), (0.60, 2.0)])
    run, frames = one_view(car, 0.22)

    def timeline(wait):
        ts = DT * np.arange(int(4.0 / DT))
        return carriage_x(head, 0.60, ts), 3.5  # no frame after 3.5 s (its load's start)

    kw = dict(frames=frames, frames_after=0.0, t0=0.0, head=timeline,
              carriage_before=np.array([0.15]), side=1.0, gap=GAP, speed=car.speed,
              waits=[None])
    placed = place_run(run, t_free=0.0, **kw)
    assert placed is not None
    ts = np.arange(0.0, 4.0, 0.001)
    x_car = np.where(ts < placed.t_start, 0.15,
                     carriage_x([Run(placed.t_start, run)], 0.15, ts))
    assert np.min(carriage_x(head, 0.60, ts) - x_car) >= GAP
    assert placed.t_start + run.duration < 1.3
    # Busy (standing at 0.15) until the head has come: no start is left, not even once the
    # head has gone again (the carriage stood in its way).
    assert place_run(run, t_free=1.5, **kw) is None


def test_a_wait_the_head_cannot_make_is_skipped_and_a_head_with_no_load_bounds_nothing():
    sc, joints, layout = four_head()
    car = carriage(sc, joints, layout)
    run = car.plan([], 0.0)  # out of the way only
    away = head_moves(car, [(0.60, 0.0), (0.61, 0.1)])

    def timeline(wait):
        ts = DT * np.arange(int(3.0 / DT))
        if wait is None:
            return ts * 0.0, -np.inf  # it cannot go on moving
        return carriage_x(away, 0.60, ts), np.inf  # no load: nothing bounds the frames

    placed = place_run(run, [], t_free=0.2, frames_after=0.0, t0=0.0, head=timeline,
                       carriage_before=car.q0[:1], side=1.0, gap=GAP, speed=car.speed,
                       waits=[None, 0.0])
    assert placed is not None and placed.wait == 0.0
    assert placed.t_start == pytest.approx(0.2)


def test_the_carriage_gap_and_switch_are_checked():
    with pytest.raises(ValueError, match="head.camera_carriage.*several grippers"):
        HeadConfig(grippers=1, camera_carriage=True)
    with pytest.raises(ValueError, match="head.carriage_gap.*at least"):
        HeadConfig(grippers=4, camera_carriage=True, carriage_gap=0.02)
    with pytest.raises(ValueError, match="head.camera_carriage.*true or false"):
        HeadConfig(grippers=4, camera_carriage="yes")


def two_head(carriage: bool, pots_x: float = 0.34):
    """A head of two over the first two rows of a 128-cell tray with depth verification, its
    pot row at world x pots_x, its tray perceived and planned."""
    from transplanter.head_system import perceive_tray, plan_tray

    sc = default_scenario(tray_type=128, seed=11, perception="oracle", verify="depth",
                          head={"grippers": 2, "camera_carriage": carriage},
                          destination={"place_poses_W": [[pots_x, -0.025, 0.025, 0],
                                                         [pots_x, 0.025, 0.025, 0]]},
                          max_cells=32)
    seen = perceive_tray(sc)
    try:
        return plan_tray(sc, seen)
    finally:
        seen.sensor.close()


@pytest.fixture(scope="module")
def carried_and_not():
    """two_head with its camera carriage and without."""
    return {on: two_head(on) for on in (True, False)}


def kept_apart(planner) -> float:
    """The least side * (head x - carriage x) (m) over the planned tray, every millisecond."""
    from planning.head_motion import rest_q
    from transplanter.tray_planner import park_q

    car = planner.carriage
    end = max(p.t_start + p.traj.duration for p in planner.planned)
    ts = np.arange(0.0, end, 0.001)
    q0 = rest_q(planner.joints, planner.layout, park_q(planner.scenario))
    head = np.full(ts.shape, q0[0])
    for p in planner.planned:
        inside = ts >= p.t_start
        head[inside] = p.traj.sample_many(ts[inside] - p.t_start)[0][:, 0]
    return float(np.min(car.side * (head - np.array([car.state_at(t)[0] for t in ts]))))


def test_with_a_camera_carriage_the_head_takes_no_view_and_never_meets_it(carried_and_not):
    planner = carried_and_not[True]
    car = planner.carriage
    # The carriage takes every load's views but where a column lies so near the pot row that
    # it could not stand over it with the head over the pots: there the head takes them.
    pots_x = planner.scenario.destination.place_poses_W[0][0]
    g = planner.gripper  # a view stands over a finger, the trims between the stops
    reach = (planner.config.carriage_gap + 2 * car.speed * DT + planner.config.trim
             + 0.5 * g.max_opening + g.finger_thickness)
    for p in planner.planned:
        col_x = planner.base.tray.cell(0, p.load.col).centre[0] + planner.base.p_WT[0]
        if pots_x - col_x > reach:
            assert p.traj.info.views == 0 and p.views is not None and p.views.traj.info.views
    assert any(pots_x - planner.base.tray.cell(0, p.load.col).centre[0]
               - planner.base.p_WT[0] > reach for p in planner.planned)
    # The head took views itself only where the carriage could not: after a run that only
    # kept the carriage out of its way.
    for p in planner.planned:
        if p.traj.info.views:
            assert p.views is None
    # Its loads from the destination's side (+x) outward.
    cols = [p.load.col for p in planner.planned]
    assert cols[:16] == sorted(cols[:16], reverse=True)
    # Sampled every millisecond over the whole tray, never nearer than the gap.
    assert kept_apart(planner) >= planner.config.carriage_gap - 1e-9
    # Each load's views are taken after the load before has lifted its plants, and before the
    # load starts moving (after the head's wait for them).
    for prev, load in zip(planner.planned, planner.planned[1:], strict=False):
        if load.views is None:
            continue
        frames = [load.views.t_start + f for f in frame_times(load.views.traj, FRAMES)]
        lifted = prev.t_start + prev.traj.phase("lift").t_end
        waited = sum(s.duration for s in load.traj.segments if s.name == "view_wait")
        assert lifted <= min(frames) and max(frames) <= load.t_start + waited + 1e-9


def test_a_camera_carriage_makes_the_heads_picks_faster(carried_and_not):
    """Seconds of the head per seedling picked, with the carriage and without (the loads'
    order differs, so the picks may)."""
    per_pick = {}
    for on, planner in carried_and_not.items():
        picked = sum(r.grasp is not None for r in planner.records)
        assert picked > 0
        per_pick[on] = sum(p.traj.duration for p in planner.planned) / picked
    assert sum(p.traj.info.views for p in carried_and_not[False].planned) > 0
    assert per_pick[True] < per_pick[False]


def test_meshcat_draws_the_camera_carriage_at_its_planned_views(carried_and_not):
    from pydrake.geometry import Meshcat, MeshcatParams

    from transplanter.head_system import _CarriageDrawing

    planner = carried_and_not[True]
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    drawing = _CarriageDrawing(meshcat, planner)
    n = planner.joints.n
    assert all(meshcat.HasPath(f"/camera_carriage/camera{i}") for i in range(n))
    assert not meshcat.HasPath(f"/camera_carriage/camera{n}")
    # At each frame of a run one of its cameras stands where the machine's camera log says a
    # view was taken (the head camera's stop for it, moved by the mount offset: on axis), and
    # every view logged was taken so: by the carriage, or by the head's own cameras at its
    # frames where it took them itself.
    cam = planner.base.head
    mount = np.asarray(cam.config.mount_offset) + cam.correction
    taken = np.asarray(cam.stops_W) + mount
    seen = []
    for run in car_runs(planner):
        for seg in run.traj.segments:
            if seg.name not in FRAMES:
                continue
            poses = dict(drawing.poses(run.t_start + seg.t_end))
            at = np.array([poses[f"/camera_carriage/camera{i}"].translation()[:2]
                           for i in range(n)])
            assert np.linalg.norm(at[:, None] - taken[None], axis=2).min() < 1e-6
            seen += list(at)
    for p in planner.planned:
        seen += [planner.joints.tcp(seg.q_end, i, planner.layout)[:2] + mount
                 for seg in p.traj.segments if seg.name in FRAMES for i in range(n)]
    nearest = np.linalg.norm(taken[:, None] - np.array(seen)[None], axis=2).min(axis=1)
    assert np.all(nearest < 1e-6)


def car_runs(planner):
    return [r for r in planner.carriage.runs if r.traj.info.views]


def test_a_carriage_on_the_trays_plus_x_side_serves_pots_at_its_minus_x_end():
    """Pots beyond the tray's -x end: the carriage stands on the +x side (the head's park
    between it and the tray, so the head takes the first load's views itself), the loads go
    from -x outward, and the two never meet; the views near the pots its rails do not reach
    are the head's."""
    planner = two_head(True, pots_x=-0.32)
    car = planner.carriage
    assert car.side == -1.0
    cols = [p.load.col for p in planner.planned][:16]
    assert cols == sorted(cols)
    assert kept_apart(planner) >= planner.config.carriage_gap - 1e-9
    assert planner.planned[0].views is None and planner.planned[0].traj.info.views > 0
    carried = [p for p in planner.planned if p.views is not None]
    assert len(carried) >= len(planner.planned) // 2
    assert all(p.traj.info.views == 0 for p in carried)


def test_the_timeline_draws_both_carriages_and_simulate_refuses_it_for_one_gripper(
        carried_and_not, tmp_path, capsys):
    import cv2

    from transplanter.cli import main
    from transplanter.head_timeline import write_timeline

    out = tmp_path / "timeline.png"
    write_timeline(carried_and_not[True], out, "two grippers")
    image = cv2.imread(str(out))
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 1000
    # The two carriages' colours (matplotlib's blue and orange) are both drawn.
    b, g, r = (image[..., k].astype(int) for k in range(3))
    assert np.count_nonzero((b > 150) & (r < 80)) > 500  # the head's carriage
    assert np.count_nonzero((r > 220) & (b < 60) & (g > 100)) > 500  # the camera carriage
    assert [p.name for p in tmp_path.iterdir()] == ["timeline.png"]  # nothing left beside it
    for argv, message in ((["--timeline", str(tmp_path / "t.png")], "head.grippers is 1"),
                          (["--timeline", str(tmp_path / "t.jpg")], "name it *.png"),
                          (["--timeline", str(out)], "exists; pass --force")):
        assert main(["simulate", *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
