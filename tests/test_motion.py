"""The Ruckig pick-and-place motion: limits, continuity, the vertical two-speed approach, errors."""

import math
from dataclasses import replace

import numpy as np
import pytest

from planning.gripper import JOINT_NAMES, joint_limits
from planning.motion import (
    BREAKDOWN,
    CellHeights,
    JointTrajectory,
    MotionConfig,
    breakdown,
    check_vertical_approach,
    concatenate,
    motion_config_from_dict,
    nearest_symmetric_angle,
    plan_captures,
    plan_move,
    plan_pick_and_place,
)
from planning.world_model import CellGeometry

P_WT = (0.0, 0.0, 0.05)  # the tray 50 mm above the table, as in the default scene
CELL = CellHeights(substrate_z=-0.004, canopy_top_z=0.062)  # a 58 mm tall seedling
START = np.array([0.60, 0.0, 0.17, 0.0, 0.0125, 0.0125])  # above the default place pose
DT = 1e-3


def _plan(grasp=(0.05, -0.03, 0.4, 0.024), cell=CELL, start=START, config=None, place=0):
    return plan_pick_and_place(grasp, cell, start, place, config or MotionConfig(), p_WT=P_WT)


def _limits(config):
    axes = config.axis_limits()
    return (np.array([a.velocity for a in axes]), np.array([a.acceleration for a in axes]),
            np.array([a.jerk for a in axes]))


def _samples(traj, dt=DT):
    ts = np.arange(0.0, traj.duration + 0.5 * dt, dt)
    return (ts, *traj.sample_many(ts))


SLOW = MotionConfig(x_velocity=0.5, x_acceleration=3.0, x_jerk=50.0, y_velocity=0.4,
                    y_acceleration=2.0, y_jerk=30.0, z_velocity=0.4, z_acceleration=4.0,
                    z_jerk=60.0, phi_velocity=3.0, phi_acceleration=20.0, phi_jerk=300.0,
                    finger_velocity=0.05, finger_acceleration=1.0, finger_jerk=20.0, v1=0.25)
CASES = [
    ((0.05, -0.03, 0.4, 0.024), MotionConfig(), START),
    ((-0.25, 0.12, 2.9, 0.030), MotionConfig(), START),
    ((0.20, -0.12, -1.2, 0.018), SLOW, np.array([0.0, 0.0, 0.25, 3.0, 0.0, 0.0])),
]


@pytest.mark.parametrize("grasp,config,start", CASES)
def test_sampled_velocity_acceleration_jerk_within_limits(grasp, config, start):
    traj = _plan(grasp, start=start, config=config)
    vmax, amax, jmax = _limits(config)
    ts, q, qd, qdd = _samples(traj)
    assert np.all(np.abs(qd) <= vmax * (1 + 1e-6) + 1e-9)
    assert np.all(np.abs(qdd) <= amax * (1 + 1e-6) + 1e-9)
    # Acceleration is continuous and piecewise linear: its difference quotient is a mean jerk.
    jerk = np.diff(qdd, axis=0) / np.diff(ts)[:, None]
    assert np.all(np.abs(jerk) <= jmax * (1 + 1e-4) + 1e-6)
    # Every axis that moves uses its limits somewhere (the limits are not just loose bounds).
    assert np.max(np.abs(qd[:, 0])) > 0.5 * vmax[0]
    # Each segment keeps its own speed caps (V1, V2, the lift speed on z).
    caps = {"fast_descent": config.v1, "slow_descent": config.v2, "lift": config.lift_speed,
            "place_descent": config.v1}
    for seg in traj.segments:
        assert seg.max_velocity[2] == pytest.approx(caps.get(seg.name, config.z_velocity))
        ts_seg = np.linspace(0.0, seg.duration, 200)
        qd_seg = np.array([seg.at(t)[1] for t in ts_seg])
        assert np.all(np.abs(qd_seg) <= seg.max_velocity * (1 + 1e-6) + 1e-9), seg.name
    # Positions stay inside the URDF limits.
    for i, lim in enumerate(joint_limits()):
        assert lim.lower - 1e-9 <= q[:, i].min() and q[:, i].max() <= lim.upper + 1e-9


@pytest.mark.parametrize("grasp,config,start", CASES)
def test_position_and_velocity_continuous_across_joins(grasp, config, start):
    traj = _plan(grasp, start=start, config=config)
    segs = traj.segments
    assert segs[0].q_start == pytest.approx(start, abs=1e-12)
    for a, b in zip(segs[:-1], segs[1:], strict=True):
        assert b.t_start == pytest.approx(a.t_end, abs=1e-12)
        qa, qda, qdda = a.at(a.duration)
        qb, qdb, qddb = b.at(0.0)
        assert np.max(np.abs(qa - qb)) < 1e-8, (a.name, b.name)
        assert np.max(np.abs(qda - qdb)) < 1e-8, (a.name, b.name)
        assert np.max(np.abs(qdda - qddb)) < 1e-6, (a.name, b.name)
        # Sampling just around the join through the trajectory agrees too.
        vmax, amax, _ = _limits(config)
        eps = 1e-7
        q0, qd0, _ = traj.sample(a.t_end - eps)
        q1, qd1, _ = traj.sample(a.t_end + eps)
        assert np.all(np.abs(q1 - q0) <= 2 * eps * vmax + 1e-9)
        assert np.all(np.abs(qd1 - qd0) <= 2 * eps * amax + 1e-8)
    q_end, qd_end, _ = traj.sample(traj.duration)
    assert np.all(np.abs(qd_end) < 1e-9)


@pytest.mark.parametrize("grasp,config,start", CASES)
def test_vertical_approach_below_the_canopy(grasp, config, start):
    traj = _plan(grasp, start=start, config=config)
    canopy_W = P_WT[2] + CELL.canopy_top_z
    ts, q, qd, _ = _samples(traj, dt=2e-4)
    below = q[:, 2] < canopy_W
    assert below.sum() > 100  # the fingers do go down into the cell
    # Only the source cell goes below its canopy: the grasp x, y and the phi used there.
    src = below & (ts < traj.phase("lift").t_end)
    for i in (0, 1, 3):
        assert np.ptp(q[src, i]) < 1e-9, JOINT_NAMES[i]
    assert q[src, 0] == pytest.approx(P_WT[0] + grasp[0], abs=1e-9)
    assert q[src, 1] == pytest.approx(P_WT[1] + grasp[1], abs=1e-9)
    assert math.cos(2 * (q[src, 3][0] - grasp[2])) == pytest.approx(1.0, abs=1e-12)
    # The opening changes below the canopy only while z stands still (closing at the grip).
    w = q[:, 4] + q[:, 5]
    idx = np.flatnonzero(below[:-1] & below[1:])
    changing = idx[np.abs(np.diff(w)[idx]) > 1e-12]
    assert changing.size > 0
    assert np.all(np.abs(q[changing + 1, 2] - q[changing, 2]) < 1e-8)
    assert np.all(np.abs(qd[changing + 1, 2]) < 1e-9)
    # On the way down the opening is the grasp's w; it reaches the closed opening at the grip.
    down = below & (ts < traj.phase("close").t_start)
    assert w[down] == pytest.approx(grasp[3], abs=1e-9)
    # x, y and phi move only at or above the safe travel height.
    moving = np.any(np.abs(qd[:, [0, 1, 3]]) > 1e-9, axis=1)
    assert q[moving, 2].min() >= P_WT[2] + config.safe_height - 1e-9


@pytest.mark.parametrize("v1", [0.3, 0.05])
def test_two_speed_approach(v1):
    config = MotionConfig(v1=v1, v2=0.05)
    traj = _plan(config=config)
    z_e = traj.info.z_e
    assert z_e == pytest.approx(P_WT[2] + CELL.canopy_top_z + config.e_height)
    t0, t1 = traj.phase("fast_descent").t_start, traj.phase("slow_descent").t_end
    ts, q, qd, _ = _samples(traj, dt=2e-4)
    approach = (ts >= t0) & (ts <= t1)
    assert np.all(qd[approach, 2] <= 1e-12)  # only down
    low = approach & (q[:, 2] < z_e - 1e-9)
    assert np.all(np.abs(qd[low, 2]) <= config.v2 + 1e-9)
    high = approach & (q[:, 2] > z_e + 1e-9)
    if v1 > config.v2:
        assert np.abs(qd[high, 2]).max() > config.v2 + 0.1
        assert np.abs(qd[high, 2]).max() <= v1 + 1e-9
    else:
        assert np.abs(qd[high, 2]).max() <= config.v2 + 1e-9
    # No stop at E: the descent arrives there at -V2 and goes on at -V2.
    t_e = traj.phase("fast_descent").t_end
    for t in (t_e - 1e-6, t_e, t_e + 1e-6):
        q_e, qd_e, _ = traj.sample(t)
        assert qd_e[2] == pytest.approx(-config.v2, abs=1e-5)
    assert traj.sample(t_e)[0][2] == pytest.approx(z_e, abs=1e-9)
    # Before the grip the fingers are at the insertion depth.
    q_grip = traj.sample(traj.phase("close").t_start)[0]
    assert q_grip[2] == pytest.approx(P_WT[2] + CELL.substrate_z - config.pick.insertion_depth)


def test_phases_and_cycle_time_chain():
    first = _plan(start=np.array([0.0, 0.0, 0.03, 0.0, 0.0, 0.0]))
    names = [p[0] for p in first.phases]
    assert names == ["rise", "travel", "fast_descent", "slow_descent", "close", "grip_dwell",
                     "lift", "carry", "place_descent", "open", "release_dwell", "place_rise"]
    durations = first.phase_durations()
    assert durations["grip_dwell"] == pytest.approx(0.10)
    assert sum(durations.values()) == pytest.approx(first.duration)
    # The rise from the low start is vertical.
    lo, hi = first.phase("rise").position_extrema()
    assert np.all((hi - lo)[[0, 1, 3, 4, 5]] < 1e-12)
    # The next pick starts where this one ended, above the place pose at the carry height.
    x, y, z, phi = MotionConfig().place_poses_W[0]
    end = first.end_q
    assert end[:3] == pytest.approx([x, y, P_WT[2] + MotionConfig().lift_height])
    second = _plan(grasp=(-0.1, 0.05, 1.0, 0.02), start=end)
    assert "rise" not in [p[0] for p in second.phases]
    assert second.pick_cycle_time == pytest.approx(second.duration)
    # Steady state: the same pick planned again from its own end takes the same time.
    again = _plan(grasp=(-0.1, 0.05, 1.0, 0.02), start=second.end_q)
    assert again.pick_cycle_time == pytest.approx(second.pick_cycle_time, rel=1e-9)
    # Closing width and release width.
    q_grip = second.sample(second.phase("grip_dwell").t_start)[0]
    assert q_grip[4] + q_grip[5] == pytest.approx(MotionConfig().closed_opening)
    assert second.end_q[4] + second.end_q[5] == pytest.approx(MotionConfig().release_opening)


def test_sample_clamps_and_vectorised_agrees():
    traj = _plan()
    q, qd, qdd = traj.sample(-1.0)
    assert q == pytest.approx(START) and not qd.any() and not qdd.any()
    q, qd, _ = traj.sample(traj.duration + 3.0)
    assert q == pytest.approx(traj.end_q) and not qd.any()
    ts = np.linspace(-0.5, traj.duration + 0.5, 333)
    qs, qds, qdds = traj.sample_many(ts)
    assert qs.shape == (333, 6)
    for k in range(0, 333, 17):
        q, qd, qdd = traj.sample(ts[k])
        assert np.array_equal(q, qs[k]) and np.array_equal(qd, qds[k])
        assert np.array_equal(qdd, qdds[k])


def test_phi_symmetry_choice():
    lim = joint_limits()[3]
    assert nearest_symmetric_angle(3.0, 0.0, lim) == pytest.approx(3.0 - math.pi)
    assert nearest_symmetric_angle(0.1, 3.0, lim) == pytest.approx(0.1 + math.pi)
    assert nearest_symmetric_angle(0.5, 3.4, lim) == pytest.approx(0.5)  # 0.5 + pi: beyond
    assert nearest_symmetric_angle(-1.0, -1.1, lim) == pytest.approx(-1.0)
    traj = _plan(grasp=(0.0, 0.0, 2.8, 0.02))
    q = traj.sample(traj.phase("travel").t_end)[0]
    assert q[3] == pytest.approx(2.8 - math.pi)
    assert traj.info.phi == pytest.approx(2.8 - math.pi)
    start = START.copy()
    start[3] = 2.5
    traj = _plan(grasp=(0.0, 0.0, -0.5, 0.02), start=start)
    assert traj.info.phi == pytest.approx(-0.5 + math.pi)
    narrow = [lim.__class__(lim.name, -0.2, 0.2, lim.velocity, lim.effort)]
    with pytest.raises(ValueError, match="wrist_rotation"):
        nearest_symmetric_angle(1.2, 0.0, narrow[0])


def test_out_of_reach_targets_are_clear_errors():
    with pytest.raises(ValueError, match=r"gantry_x would reach 1\.0000 m.*upper limit 0\.9500"):
        _plan(place=(1.0, 0.0, 0.08, 0.0))
    with pytest.raises(ValueError, match=r"gantry_y .*lower limit -0\.1800"):
        _plan(grasp=(0.0, -0.2, 0.0, 0.02))
    # A grasp deeper than the z travel: tips would go below z = 0.
    with pytest.raises(ValueError, match=r"slow_descent.*gantry_z would reach -0\.0300 m"):
        _plan(cell=CellHeights(-0.055, 0.02))
    with pytest.raises(ValueError, match="finger_left_slide"):
        _plan(grasp=(0.0, 0.0, 0.0, 0.05))  # wider than the 45 mm the fingers open
    with pytest.raises(ValueError, match="closed_opening"):
        _plan(grasp=(0.0, 0.0, 0.0, 0.008))
    with pytest.raises(ValueError, match="safe_height"):
        _plan(cell=CellHeights(-0.004, 0.095))
    with pytest.raises(ValueError, match="carry height"):
        _plan(place=(0.6, 0.0, 0.25, 0.0))
    with pytest.raises(ValueError, match="place index 3"):
        _plan(place=3)
    with pytest.raises(ValueError, match=r"place must be an index, a world pose"):
        _plan(place=(0.6, 0.0, 0.08))
    with pytest.raises(ValueError, match=r"start_q: gantry_z = 0\.4000 m, beyond its upper"):
        _plan(start=np.array([0.6, 0.0, 0.4, 0.0, 0.01, 0.01]))
    with pytest.raises(ValueError, match="start_q must be 6"):
        _plan(start=np.zeros(5))


@pytest.mark.parametrize(
    "d,field",
    [({"x_velocity": 0.0}, "x_velocity"), ({"finger_jerk": -1.0}, "finger_jerk"),
     ({"v2": 0.0}, "v2"), ({"v1": "fast"}, "v1"), ({"bogus": 1.0}, "bogus"),
     ({"v1": 0.1, "v2": 0.2}, "v2"), ({"v1": 1.1}, "v1"), ({"lift_height": 0.05}, "lift_height"),
     ({"lift_clear_margin": -0.001}, "lift_clear_margin"),
     ({"place_poses_W": []}, "place_poses_W"), ({"place_poses_W": [[1, 2, 3]]}, "place_poses_W"),
     ({"grip_dwell": -0.1}, "grip_dwell"), ({"safe_height": True}, "safe_height")],
)
def test_invalid_config_names_the_field(d, field):
    with pytest.raises(ValueError, match=field):
        motion_config_from_dict(d)


def test_config_round_trip_and_urdf_velocity_limit():
    config = motion_config_from_dict({"v2": 0.03, "place_poses_W": [[0.5, 0.1, 0.07, 1.0],
                                                                      [0.6, -0.1, 0.07, 0.0]]})
    assert config.v2 == 0.03 and config.place_poses_W[1] == (0.6, -0.1, 0.07, 0.0)
    assert motion_config_from_dict(config.to_dict()) == config
    traj = _plan(config=config, place=1)
    assert traj.end_q[:2] == pytest.approx([0.6, -0.1])
    # A place given as a joint vector: its x, y, z and phi.
    traj = _plan(place=np.array([0.5, 0.1, 0.09, 0.3, 0.0, 0.0]))
    q = traj.sample(traj.phase("open").t_start)[0]
    assert q[:4] == pytest.approx([0.5, 0.1, 0.09, 0.3])
    # A config faster than the URDF allows (gantry_x: 1.5 m/s) is refused at planning time.
    fast = motion_config_from_dict({"x_velocity": 2.0})
    with pytest.raises(ValueError, match=r"x_velocity.*1\.5.*gantry_x"):
        _plan(config=fast)


def test_plan_move_and_the_check_can_fail():
    home = np.array([0.0, 0.0, 0.25, 0.0, 0.0, 0.0])
    traj = plan_move(START, home)
    assert isinstance(traj, JointTrajectory)
    assert traj.sample(traj.duration)[0] == pytest.approx(home)
    vmax, amax, _ = _limits(MotionConfig())
    _, _, qd, qdd = _samples(traj)
    assert np.all(np.abs(qd) <= vmax + 1e-9) and np.all(np.abs(qdd) <= amax + 1e-9)
    with pytest.raises(ValueError, match="gantry_z"):
        plan_move(START, np.array([0.0, 0.0, 0.35, 0.0, 0.0, 0.0]))
    # A diagonal move down into the tray is not a vertical approach: the check says so.
    dive = plan_move(np.array([0.1, 0.0, 0.2, 0.0, 0.01, 0.01]),
                     np.array([0.0, 0.0, 0.03, 0.0, 0.01, 0.01]))
    with pytest.raises(ValueError, match="gantry_x move while the TCP is below the canopy"):
        check_vertical_approach(dive, canopy_top_z_W=0.1, safe_z_W=0.15)
    with pytest.raises(ValueError, match="below the safe travel height"):
        check_vertical_approach(dive, canopy_top_z_W=0.01, safe_z_W=0.15)


def test_cell_heights_from_cell():
    kw = dict(row=1, col=2, centre=np.zeros(2), opening=np.full(2, 0.03),
              bottom=np.full(2, 0.015), depth=0.045, substrate_z=-0.004)
    full = CellGeometry(**kw, stem_base=np.array([0.0, 0.0, -0.004]), leaf_axis=0.3,
                        canopy_top_z=0.06)
    assert CellHeights.from_cell(full) == (-0.004, 0.06, 0.045)
    with pytest.raises(ValueError, match=r"cell \(1, 2\) is empty"):
        CellHeights.from_cell(CellGeometry(**kw))


def test_concatenate_runs_back_to_back():
    home = np.array([0.0, 0.0, 0.25, 0.0, 0.0, 0.0])
    to_start = plan_move(home, START)
    pick = _plan()
    back = plan_move(pick.end_q, home)
    run = concatenate([to_start, pick, back])
    assert run.duration == pytest.approx(to_start.duration + pick.duration + back.duration)
    assert len(run.segments) == len(pick.segments) + 2
    t = to_start.duration + 1.0
    for a, b in zip(run.sample(t), pick.sample(1.0), strict=True):
        assert a == pytest.approx(b, abs=1e-9)
    assert run.end_q == pytest.approx(home)
    with pytest.raises(ValueError, match="trajectory 1 starts at"):
        concatenate([to_start, plan_move(home, START)])


def test_the_breakdown_sums_to_the_cycle_and_the_camera_stops_are_where_asked():
    """Head-camera stops before the pick: the gantry rests at each point at the safe height for
    the dwell, the pick follows unchanged, and the parts of the cycle add up to its time."""
    stops = [(0.02, -0.05), (0.07, -0.01)]
    plain = _plan()
    traj = plan_pick_and_place((0.05, -0.03, 0.4, 0.024), CELL, START, 0, MotionConfig(),
                               p_WT=P_WT, captures=stops, capture_dwell=0.04)
    parts = breakdown(traj)
    assert set(parts) == set(BREAKDOWN)
    assert math.isclose(sum(parts.values()), traj.duration, abs_tol=1e-9)
    assert math.isclose(traj.pick_cycle_time, traj.duration, abs_tol=1e-9)
    names = [n for n, _, _ in traj.phases]
    assert names[:4] == ["travel_to_view", "capture", "capture_travel", "capture"]
    z_safe = P_WT[2] + MotionConfig().safe_height
    for (x, y), seg in zip(stops, [s for s in traj.segments if s.name == "capture"], strict=True):
        assert seg.duration == 0.04
        assert np.allclose(seg.q_end[:3], (x, y, z_safe), atol=1e-9)
    assert parts["captures"] > 2 * 0.04
    # Without stops the captures part is 0 and the rest of the pick is the plain plan's.
    plain_parts = breakdown(plain)
    assert plain_parts["captures"] == 0.0
    for k in ("v1", "v2", "grip", "lift", "carry", "place", "rise"):
        assert math.isclose(parts[k], plain_parts[k], rel_tol=1e-6, abs_tol=1e-9), k
    alone = plan_captures(START, stops, 0.04, p_WT=P_WT)
    # Alone, the first leg is the return (travel); the rest is the camera's.
    alone_parts = breakdown(alone)
    assert math.isclose(alone_parts["captures"] + alone_parts["travel"], alone.duration,
                        abs_tol=1e-9)
    assert alone_parts["captures"] > 2 * 0.04 and alone_parts["travel"] > 0
    assert np.allclose(alone.end_q[:3], (*stops[-1], z_safe), atol=1e-9)
    with pytest.raises(ValueError, match="gantry_y"):
        plan_captures(START, [(0.0, 0.5)], 0.04, p_WT=P_WT)
    with pytest.raises(ValueError, match="capture_dwell"):
        plan_captures(START, stops, -1.0, p_WT=P_WT)
    odd = JointTrajectory([plain.segments[0].__class__(
        "wiggle", 0.0, 1.0, START, np.zeros(6), START, np.zeros(6), np.ones(6))])
    with pytest.raises(ValueError, match="wiggle"):
        breakdown(odd)


@pytest.mark.parametrize("clearance", [None, 0.001, 0.004])
def test_a_per_cell_approach_enters_the_substrate_at_v2(clearance):
    """fast_clearance 3 mm: a grasp verified 4 mm from every leaf descends at V1 through the
    canopy to e_height above the substrate; one verified 1 mm away, or of unknown clearance,
    switches above the canopy as before. Either way the tips never move faster than V2 below E,
    and so enter the substrate at V2 at most."""
    config = MotionConfig(v1=0.8, v2=0.1, e_height=0.005, fast_clearance=0.003)
    traj = plan_pick_and_place((0.05, -0.03, 0.4, 0.024), CELL, START, 0, config, p_WT=P_WT,
                               clearance=clearance)
    fast = clearance is not None and clearance >= 0.003
    top = CELL.substrate_z if fast else CELL.canopy_top_z
    assert traj.info.z_e == pytest.approx(P_WT[2] + top + 0.005)
    ts, q, qd, _ = _samples(traj)
    descent = ts < traj.phase("close").t_start
    below_e = descent & (q[:, 2] < traj.info.z_e - 1e-9)
    assert below_e.any()
    assert np.abs(qd[below_e, 2]).max() <= config.v2 * (1 + 1e-6) + 1e-9
    soil = P_WT[2] + CELL.substrate_z
    cross = np.flatnonzero(descent & (q[:, 2] <= soil))[0]
    assert abs(qd[cross, 2]) <= config.v2 + 1e-9
    slow = plan_pick_and_place((0.05, -0.03, 0.4, 0.024), CELL, START, 0,
                               replace(config, fast_clearance=0.0), p_WT=P_WT, clearance=0.004)
    assert (breakdown(traj)["v2"] < breakdown(slow)["v2"]) == fast
    with pytest.raises(ValueError, match="fast_clearance"):
        motion_config_from_dict({"fast_clearance": -0.001})


def test_the_lift_is_slow_only_until_the_plug_has_left_the_cell():
    """With the cell's depth known the lift runs at lift_speed until the plug's bottom is
    lift_clear_margin above the rim, then at full speed; without it, at lift_speed all the way."""
    config = MotionConfig()
    deep = CellHeights(CELL.substrate_z, CELL.canopy_top_z, 0.045)
    traj = _plan(cell=deep, config=config)
    ts, q, qd, _ = _samples(traj)
    lift = traj.phase("lift")
    z_ins = traj.info.z_insert
    assert lift.q_end[2] == pytest.approx(z_ins + 0.045 + config.lift_clear_margin)
    in_cell = (ts >= lift.t_start) & (ts <= lift.t_end)
    assert qd[in_cell, 2].max() <= config.lift_speed * (1 + 1e-6)
    free = traj.phase("lift_free")
    assert qd[(ts > free.t_start) & (ts < free.t_end), 2].max() > 2 * config.lift_speed
    assert breakdown(traj)["lift"] < breakdown(_plan(config=config))["lift"]
    assert "lift_free" not in [n for n, _, _ in _plan(config=config).phases]
