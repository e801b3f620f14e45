"""The damage audit on hand-made cases: a blade through a known leaf, presence windows, poses."""

from __future__ import annotations

import math

import numpy as np

from planning.gripper import gripper_geometry
from planning.world_model import CellGeometry, MeshPart, WorldModel
from transplanter.damage import DamageAudit, Presence

P_WT = np.array([0.0, 0.0, 0.05])


def box_mesh(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1])
                  for x in (lo[0], hi[0])])
    f = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                  [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    return v, f


def world() -> WorldModel:
    """One cell with a flat 'leaf' slab: x 10-20 mm, y -5..5 mm, z 30-31 mm (tray frame)."""
    cell = CellGeometry(0, 0, np.zeros(2), np.array([0.03, 0.03]), np.array([0.02, 0.02]),
                        0.045, -0.005, np.array([0.0, 0.0, -0.005]), 0.0, 0.031)
    leaf = MeshPart("leaf", "r0c0/cotyledon0", (0, 0), *box_mesh([0.010, -0.005, 0.030],
                                                                   [0.020, 0.005, 0.031]))
    return WorldModel(1, 1, 1, np.array([0.03, 0.03]), (cell,), (leaf,))


def states(x_T: float, opening_half: float, z_T: float = 0.0) -> np.ndarray:
    """Three samples at t = 0, 1, 2 s: high above, at (x_T, 0, z_T), high above."""
    high = [P_WT[0], P_WT[1], 0.3, 0.0, opening_half, opening_half]
    low = [P_WT[0] + x_T, P_WT[1], P_WT[2] + z_T, 0.0, opening_half, opening_half]
    return np.array([high, low, high])


TIMES = np.array([0.0, 1.0, 2.0])
X_WT = np.eye(4)
X_WT[:3, 3] = P_WT


def test_blade_through_a_leaf_is_damage_with_its_depth():
    t = gripper_geometry().finger_thickness
    # Left blade's inner face at x = 11 mm: the blade spans 11 to 11 + t mm, inside the slab.
    audit = DamageAudit(world())
    out = audit.audit(TIMES, states(0.0, 0.011), [Presence((0, 0), 0.0, math.inf, X_WT)],
                      during=[(0.5, 1.5, (0, 0))])
    d = out[(0, 0)]
    assert d.kind == "leaf" and d.part == "r0c0/cotyledon0" and d.element == "left finger"
    assert d.t == 1.0 and d.during == (0, 0)
    assert abs(d.depth - 0.5 * t) < 1e-6  # the blade's centre plane is deepest: half its width


def test_clear_blades_and_absent_seedlings_are_not_damage():
    audit = DamageAudit(world())
    # Inner faces at +-4 mm: the left blade spans 4 to 4 + t mm, clear of the slab at 10 mm.
    assert audit.audit(TIMES, states(0.0, 0.004), [Presence((0, 0), 0.0, math.inf, X_WT)]) == {}
    # Penetrating, but the seedling left the tray (its lift) before the sample.
    assert audit.audit(TIMES, states(0.0, 0.011), [Presence((0, 0), 0.0, 0.5, X_WT)]) == {}
    # Below the slab: the blade's top (TCP + finger length) is under z = 30 mm.
    below = -gripper_geometry().finger_length - 0.001
    assert audit.audit(TIMES, states(0.0, 0.011, below),
                       [Presence((0, 0), 0.0, math.inf, X_WT)]) == {}


def test_placed_seedling_in_another_pose():
    """A seedling released 0.5 m along +x and turned 90 degrees: the audit takes its pose."""
    X = np.eye(4)
    X[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    X[:3, 3] = P_WT + [0.5, 0.0, 0.0]
    q = states(0.0, 0.011)
    q[1, 0] += 0.5
    q[1, 3] = 0.5 * math.pi  # the wrist turned with it: the left blade lies along +y now
    audit = DamageAudit(world())
    out = audit.audit(TIMES, q, [Presence((0, 0), 0.5, math.inf, X)])
    assert out[(0, 0)].element == "left finger"
    q[1, 3] = 0.0  # not turned: the blade at +x misses the turned slab (it lies along +y)
    assert audit.audit(TIMES, q, [Presence((0, 0), 0.5, math.inf, X)]) == {}
