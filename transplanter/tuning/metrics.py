"""Executed-state metrics of a tuning run: what one setting does on the trays.

Measured from the EXECUTED gantry states of transplanter.system.simulate (the audit log of
every `audit_period`; the PD-tracked gantry deviates from the plan), one row per setting:

* cycle_time_s: mean pick cycle time (s) of the picks; seedlings_per_hour: picked seedlings per
  hour of picking (the report's definition, pooled over the trays), for one gripper head;
* max_lateral_mm: the largest horizontal distance of the TCP (the finger-tip centre) from the
  planned grasp point while the tips are below the picked cell's canopy top (the descent
  through the canopy, the grip and the lift out of it): overshoot of the travel or a swinging
  axis shows here;
* entry_speed_m_s: the largest TCP downward speed when the tips cross the substrate surface
  (interpolated between samples): what hits the plug;
* min_clearance_mm: the smallest FCL distance of the executed finger blades and palm to any leaf
  of the tray (planning.verifier.GraspVerifier.pose_clearance on the ground-truth meshes)
  over every approach (from a pick's start until the tips reach the bottom of the descent; the
  closing stroke that follows is not an approach setting's doing), capped at CLEARANCE_RANGE;
  negative is a penetration;
* damage_rate, success_rate: from transplanter.report (damaged / non-empty, picked / non-empty).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planning.motion import BREAKDOWN

METRIC_COLUMNS = ("cycle_time_s", "seedlings_per_hour", "max_lateral_mm", "entry_speed_m_s",
                  "min_clearance_mm", "damage_rate", "success_rate")
"""The measured columns of a results row (see the module docstring)."""

CLEARANCE_RANGE = 0.010
"""Leaf clearances (m) are exact up to this and read as this beyond ("at least 10 mm")."""


@dataclass(frozen=True)
class PickMetrics:
    """Executed-state metrics of one pick (SI): cell (row, col); max_lateral (m), entry_speed
    (m/s, downward), min_clearance (m, capped at CLEARANCE_RANGE) as in the module docstring;
    cycle_time (s, the planned cycle the planner waits for)."""

    cell: tuple[int, int]
    max_lateral: float
    entry_speed: float
    min_clearance: float
    cycle_time: float


@dataclass(frozen=True)
class TrayMetrics:
    """The picks' metrics of one tray and its report counts."""

    picks: tuple[PickMetrics, ...]
    planted: int
    picked: int
    damaged: int
    span_s: float  # from the first pick's start to the last pick's end (s)


def _first_run(mask: np.ndarray) -> slice:
    """The first contiguous run of True in mask (an empty slice when there is none)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return slice(0, 0)
    start = idx[0]
    gaps = np.flatnonzero(~mask[start:])
    return slice(start, start + (gaps[0] if gaps.size else mask.size - start))


def _entry_speed(z: np.ndarray, vz: np.ndarray, surface: float) -> float:
    """|vz| (m/s) at the first downward crossing of z = surface, interpolated (nan if none)."""
    below = z < surface
    cross = np.flatnonzero(~below[:-1] & below[1:])
    if cross.size == 0:
        return math.nan
    i = cross[0]
    s = (z[i] - surface) / (z[i] - z[i + 1])
    return float(abs(vz[i] + s * (vz[i + 1] - vz[i])))


BOTTOM_TOL = 1e-4
"""m: the tips are at the bottom of the descent within this of its lowest executed height."""

CLEARANCE_STRIDE = 8
"""min_leaf_clearance evaluates every this many samples first, then only those a bound allows
to be closer than the minimum found."""


def _motion_bound(q: np.ndarray, i: np.ndarray, j: np.ndarray, reach: float) -> np.ndarray:
    """An upper bound (m) on how far any point of the gripper moves between states q[i] and q[j]
    (tray-frame joint vectors): the TCP's displacement, the rotation about the vertical through
    the TCP times the farthest point's radius `reach`, and the larger finger joint change."""
    d = q[j] - q[i]
    return (np.linalg.norm(d[:, :3], axis=1) + reach * np.abs(d[:, 3])
            + np.abs(d[:, 4:6]).max(axis=1))


def min_leaf_clearance(verifier, q_T: np.ndarray, stride: int = CLEARANCE_STRIDE) -> float:
    """The smallest signed leaf clearance (m, capped at the verifier's clearance_range) of the
    gripper over the states q_T (N, 6): TCP x, y, z in the TRAY frame, wrist angle, the finger
    joints (the opening is their sum), each by GraspVerifier.pose_clearance.

    Exact, and cheaper than every sample: a clearance changes by no more than the gripper
    moves (a distance to fixed meshes is 1-Lipschitz in a rigid motion; so is the verifier's
    penetration depth, up to its clipping of triangles), so after every `stride`-th sample a
    sample j is evaluated only when the bound d_i - motion(i, j) from its evaluated neighbours
    i falls below the smallest clearance found so far; every skipped sample is provably no
    closer than the result."""
    cap = verifier.config.clearance_range
    n = len(q_T)
    if n == 0:
        return cap
    g = verifier.gripper
    max_w = float(q_T[:, 4:6].sum(axis=1).max())
    reach = max(math.hypot(0.5 * max_w + g.finger_thickness, 0.5 * g.finger_width),
                math.hypot(0.5 * g.palm_size[0], 0.5 * g.palm_size[1]))

    def at(k: int) -> float:
        q = q_T[k]
        d = verifier.pose_clearance(q[0], q[1], q[2], q[3], q[4] + q[5],
                                    kinds=("leaf",))["leaf"].distance
        return min(d, cap)

    coarse = np.unique(np.r_[np.arange(0, n, stride), n - 1])
    d = {int(k): at(int(k)) for k in coarse}
    best = min(d.values())
    rest = np.setdiff1d(np.arange(n), coarse)
    if rest.size:
        pos = np.searchsorted(coarse, rest)
        prev, nxt = coarse[pos - 1], coarse[np.minimum(pos, coarse.size - 1)]
        dc = np.array([d[int(k)] for k in coarse])
        lower = np.maximum(dc[pos - 1] - _motion_bound(q_T, prev, rest, reach),
                           dc[np.minimum(pos, coarse.size - 1)]
                           - _motion_bound(q_T, nxt, rest, reach))
        for k in rest[np.argsort(lower)]:  # the likeliest minima first: best falls fastest
            if lower[np.searchsorted(rest, k)] >= best:
                break
            best = min(best, at(int(k)))
    return float(best)


def pick_metrics(run, record, verifier) -> PickMetrics:
    """The executed-state metrics of one picked CellRecord of a TrayRun (run.times, the states
    of the gripper that picked it, run.states_of: TCP x, y, z in the world, wrist angle, the
    finger joints, then velocities). `verifier`: a
    GraspVerifier over the run's ground truth (clearance_range CLEARANCE_RANGE)."""
    p_WT = np.asarray(run.scenario.world.p_WT, dtype=float)
    cell = run.world.cell(record.row, record.col)
    t, x = run.times, run.states_of(record)
    window = (t >= record.t_start) & (t < record.t_release)
    i0 = int(np.argmax(window))
    tw, xw = t[window], x[window]
    canopy_W = p_WT[2] + float(cell.canopy_top_z)
    dip = _first_run(xw[:, 2] < canopy_W)
    goal = p_WT[:2] + np.array([record.grasp.x, record.grasp.y])
    lateral = np.hypot(xw[dip, 0] - goal[0], xw[dip, 1] - goal[1])
    max_lateral = float(lateral.max()) if lateral.size else 0.0
    before_lift = tw < record.t_lift
    entry = _entry_speed(xw[before_lift, 2], xw[before_lift, 8],
                         p_WT[2] + float(cell.substrate_z))
    # The approach ends where the tips first reach the bottom of the descent: the closing
    # stroke there is the verifier's closing check (planned 0.1 mm from leaves), which the
    # approach settings do not move.
    z = xw[before_lift, 2]
    bottom = int(np.argmax(z <= z.min() + BOTTOM_TOL))
    approach = np.arange(len(tw)) <= bottom
    # Only samples whose tips are low enough to come within range of a leaf need FCL.
    highest = max(c.canopy_top_z for c in run.world.cells if c.canopy_top_z is not None)
    near = approach & (xw[:, 2] < p_WT[2] + highest + CLEARANCE_RANGE)
    q_T = x[i0 + np.flatnonzero(near), :6].copy()
    q_T[:, :3] -= p_WT
    clearance = min_leaf_clearance(verifier, q_T)
    return PickMetrics((record.row, record.col), max_lateral, entry, float(clearance),
                       float(record.cycle_time))


def tray_metrics(run) -> TrayMetrics:
    """The metrics of every pick of a TrayRun (transplanter.system) and its counts."""
    from planning.verifier import GraspVerifier, VerifierConfig
    from transplanter.report import build_report

    verifier = GraspVerifier(run.world, run.scenario.head.gripper(),
                             VerifierConfig(clearance_range=CLEARANCE_RANGE))
    picks = tuple(pick_metrics(run, r, verifier) for r in run.records if r.outcome == "picked")
    summary = build_report(run)["summary"]
    executed = [r for r in run.records if r.t_start is not None]
    span = (max(r.t_end for r in executed) - min(r.t_start for r in executed)) if executed else 0
    return TrayMetrics(picks, summary["cells"] - summary["empty"], summary["picked"],
                       summary["damaged"], float(span))


def aggregate(trays: Sequence[TrayMetrics]) -> dict[str, float]:
    """One results row's metrics (METRIC_COLUMNS; mm in the _mm columns) pooled over trays:
    cycle time the mean over all picks, seedlings per hour all picks over all picking time, the
    lateral deviation and entry speed the worst, the clearance the smallest, the rates pooled."""
    picks = [p for t in trays for p in t.picks]
    planted = sum(t.planted for t in trays)
    span = sum(t.span_s for t in trays)
    nan = math.nan
    entries = [p.entry_speed for p in picks if math.isfinite(p.entry_speed)]
    return {
        "cycle_time_s": float(np.mean([p.cycle_time for p in picks])) if picks else nan,
        "seedlings_per_hour": 3600.0 * sum(t.picked for t in trays) / span if span > 0 else 0.0,
        "max_lateral_mm": 1e3 * max(p.max_lateral for p in picks) if picks else nan,
        "entry_speed_m_s": max(entries) if entries else nan,
        "min_clearance_mm": 1e3 * min(p.min_clearance for p in picks) if picks else nan,
        "damage_rate": sum(t.damaged for t in trays) / planted if planted else 0.0,
        "success_rate": sum(t.picked for t in trays) / planted if planted else 0.0,
    }


def pick_profile(run, record) -> dict[str, np.ndarray | float]:
    """The executed TCP height and vertical speed over one pick, for profile.png: t (s from the
    pick's start), z (m, world), vz (m/s), and the marks (world heights m, speeds m/s): z_e (point
    E, where this pick's V1 handed over to V2), canopy_top, substrate, v1, v2; part_names and
    part_s, the seconds of each part of the cycle (planning.motion.BREAKDOWN, in the order they
    run)."""
    p_WT = np.asarray(run.scenario.world.p_WT, dtype=float)
    cell = run.world.cell(record.row, record.col)
    m = (run.times >= record.t_start) & (run.times <= record.t_end)
    motion = run.scenario.motion
    canopy = p_WT[2] + float(cell.canopy_top_z)
    x = run.states_of(record)
    return {"t": run.times[m] - record.t_start, "z": x[m, 2], "vz": x[m, 8],
            "z_e": (canopy + motion.e_height if record.e_z is None
                    else p_WT[2] + float(record.e_z)), "canopy_top": canopy,
            "substrate": p_WT[2] + float(cell.substrate_z), "v1": motion.v1, "v2": motion.v2,
            "part_names": np.array(list(BREAKDOWN)),
            "part_s": np.array([(record.breakdown or {}).get(k, 0.0) for k in BREAKDOWN])}
