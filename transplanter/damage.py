"""The damage audit: the EXECUTED gripper states against the true leaf and stem meshes, with FCL.

Damage is measured on what the simulated gantry did, not on the plan: the plant's gantry state
is logged every `audit_period` along the simulation (a VectorLogSink), and at every sample both
finger blades and the palm (boxes of planning.gripper's URDF dimensions; TCP p_WG = q[0:3] in the
world, wrist angle q[3], the left blade's inner face at +q[4] and the right one's at -q[5] along
the wrist x axis) are tested against the ground-truth leaf and stem meshes of every seedling
where it is at that time:

* in the source tray from t = 0 until its own lift starts (the seedling being gripped counts
  while the fingers descend and close around it; its plug is meant to be entered);
* not while it is held (it moves rigidly with the fingers);
* at its release pose from the release until its destination tray is conveyed away (the fingers
  reopen and rise around it, and later picks place plugs beside it).

A seedling is damaged when any element penetrates any of its leaves or stems at any sample; the
record keeps the deepest penetration (m), the part, the element, the time and the cell being
picked then. The depth is the verifier's definition (planning.verifier: the deepest point of
the part's triangles inside the box), so the audit and the verifier measure alike.

Speed: a sample-by-seedling bounding-box test (numpy, vectorised) leaves only the pairs that
can touch; those get a boolean FCL box-mesh collide (a few microseconds) per part, and only a
collision gets the depth computation. A whole 128-cell tray audits in seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import fcl
import numpy as np

from planning.gripper import GripperGeometry, gripper_geometry
from planning.verifier import _clip_depth
from planning.world_model import MeshPart, WorldModel

DAMAGE_KINDS = ("leaf", "stem")
"""The part kinds whose penetration is damage."""


@dataclass(frozen=True)
class Damage:
    """The worst penetration of one seedling: its cell (row, col), the part kind and name, the
    depth (m, > 0), the gripper element, the time (s) and the cell being picked then."""

    cell: tuple[int, int]
    kind: str
    part: str
    depth: float
    element: str
    t: float
    during: tuple[int, int] | None


@dataclass(frozen=True)
class Presence:
    """A seedling at one place for a while: its mesh frame M at X_WM (4x4, world) for times
    t0 <= t < t1 (s). The meshes' vertices are given in M (the source tray frame)."""

    cell: tuple[int, int]
    t0: float
    t1: float
    X_WM: np.ndarray


def _bvh(vertices: np.ndarray, faces: np.ndarray) -> fcl.BVHModel:
    m = fcl.BVHModel()
    m.beginModel(len(vertices), len(faces))
    m.addSubModel(np.ascontiguousarray(vertices, dtype=np.float64),
                  np.ascontiguousarray(faces, dtype=np.int32))
    m.endModel()
    return m


class _Part:
    def __init__(self, part: MeshPart):
        self.part = part
        self.vertices = np.asarray(part.vertices, dtype=float)
        self.triangles = self.vertices[np.asarray(part.faces)]
        self.object = fcl.CollisionObject(_bvh(self.vertices, part.faces), fcl.Transform())


def element_boxes(q: np.ndarray, gripper: GripperGeometry
                  ) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """The gripper's boxes at N gantry states q (N, >= 6): (names, centres (N, E, 3) world,
    half sizes (E, 3) in the wrist frame, wrist angles (N,))."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    t, fw, length = gripper.finger_thickness, gripper.finger_width, gripper.finger_length
    px, py, pz = gripper.palm_size
    local = np.zeros((q.shape[0], 3, 3))
    local[:, 0] = np.stack([q[:, 4] + 0.5 * t, np.zeros(len(q)), np.full(len(q), 0.5 * length)], 1)
    local[:, 1] = np.stack([-(q[:, 5] + 0.5 * t), np.zeros(len(q)),
                            np.full(len(q), 0.5 * length)], 1)
    local[:, 2] = [0.0, 0.0, gripper.palm_bottom + 0.5 * pz]
    c, s = np.cos(q[:, 3]), np.sin(q[:, 3])
    centres = np.empty_like(local)
    centres[..., 0] = q[:, None, 0] + c[:, None] * local[..., 0] - s[:, None] * local[..., 1]
    centres[..., 1] = q[:, None, 1] + s[:, None] * local[..., 0] + c[:, None] * local[..., 1]
    centres[..., 2] = q[:, None, 2] + local[..., 2]
    half = 0.5 * np.array([[t, fw, length], [t, fw, length], [px, py, pz]])
    return ["left finger", "right finger", "palm"], centres, half, q[:, 3]


class DamageAudit:
    """FCL models of every seedling's leaves and stems (ground truth, source tray frame)."""

    def __init__(self, world: WorldModel, gripper: GripperGeometry | None = None):
        self.gripper = gripper_geometry() if gripper is None else gripper
        self.parts: dict[tuple[int, int], list[_Part]] = {}
        for part in world.parts:
            if part.cell is not None and part.kind in DAMAGE_KINDS and len(part.faces):
                self.parts.setdefault(tuple(part.cell), []).append(_Part(part))

    def audit(self, times: np.ndarray, q: np.ndarray, presences: Sequence[Presence],
              during: Sequence[tuple[float, float, tuple[int, int]]] = ()
              ) -> dict[tuple[int, int], Damage]:
        """The damaged seedlings {cell: Damage} over the samples (times (N,) s, q (N, >= 6)
        gantry states) for the seedlings' presences; `during`: (t0, t1, cell) of each pick, to
        name the cell being picked at a damage."""
        times = np.asarray(times, dtype=float)
        names, centres, half, phi = element_boxes(q, self.gripper)
        c, s = np.abs(np.cos(phi)), np.abs(np.sin(phi))
        # World AABB half extents of each element: |R| h for a rotation about z.
        ext = np.empty(centres.shape)
        ext[..., 0] = c[:, None] * half[None, :, 0] + s[:, None] * half[None, :, 1]
        ext[..., 1] = s[:, None] * half[None, :, 0] + c[:, None] * half[None, :, 1]
        ext[..., 2] = half[None, :, 2]
        lo, hi = centres - ext, centres + ext
        lo_all, hi_all = lo.min(axis=1), hi.max(axis=1)
        boxes = [fcl.Box(*(2.0 * h)) for h in half]
        worst: dict[tuple[int, int], Damage] = {}
        request = fcl.CollisionRequest()
        for pres in presences:
            parts = self.parts.get(pres.cell)
            if not parts:
                continue
            i0, i1 = np.searchsorted(times, [pres.t0, pres.t1], side="left")
            if i1 <= i0:
                continue
            R_WM, p_WM = pres.X_WM[:3, :3], pres.X_WM[:3, 3]
            world_v = [p.vertices @ R_WM.T + p_WM for p in parts]
            s_lo = np.min([v.min(axis=0) for v in world_v], axis=0)
            s_hi = np.max([v.max(axis=0) for v in world_v], axis=0)
            near = np.all((lo_all[i0:i1] <= s_hi) & (hi_all[i0:i1] >= s_lo), axis=1)
            idx = np.nonzero(near)[0] + i0
            if idx.size == 0:
                continue
            X_MW = np.linalg.inv(pres.X_WM)
            for part, v in zip(parts, world_v, strict=True):
                p_lo, p_hi = v.min(axis=0), v.max(axis=0)
                hit = np.all((lo[idx] <= p_hi) & (hi[idx] >= p_lo), axis=2)  # (n, E)
                for k, e in zip(*np.nonzero(hit), strict=True):
                    i = idx[k]
                    R_WB = _rot_z(phi[i])
                    R_MB = X_MW[:3, :3] @ R_WB
                    p_MB = X_MW[:3, :3] @ centres[i, e] + X_MW[:3, 3]
                    box = fcl.CollisionObject(boxes[e], fcl.Transform(R_MB, p_MB))
                    if not fcl.collide(box, part.object, request, fcl.CollisionResult()):
                        continue
                    depth = _clip_depth((part.triangles - p_MB) @ R_MB, half[e])
                    if depth <= 0.0:
                        continue
                    old = worst.get(pres.cell)
                    if old is None or depth > old.depth:
                        t = float(times[i])
                        worst[pres.cell] = Damage(pres.cell, part.part.kind, part.part.name,
                                                  float(depth), names[e], t, _during(during, t))
        return worst


def _rot_z(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _during(during, t: float) -> tuple[int, int] | None:
    for t0, t1, cell in during:
        if t0 <= t < t1:
            return cell
    return None
