"""The grasp verifier: FCL models of a tray and the swept volumes of a pick, checked in advance.

`GraspVerifier(world)` builds python-fcl models once: a BVHModel of the triangles of every leaf,
stem, plug and wall of the world model (tray frame T, metres), all in one broadphase manager
(DynamicAABBTree). A grasp g = [x, y, phi, w] (planning.grasp.TrayGrasp, on the substrate
surface of its cell) is executed as planning.motion plans it: travel with the tool point (TCP,
at the finger tips) at `safe_height`, descend vertically with constant x, y, phi, w to
`pick.insertion_depth` (planning.pick) below the substrate, close, lift. The verifier checks,
and reports separately:

1. approach: each finger blade's swept volume from the safe height down to the insertion depth
   (a vertical translation of a box sweeps exactly a taller box), against the leaves and stems.
2. closing: at insertion depth both blades slide inward by `closing_stroke`, from the opening w
   to `closed_width(w) = max(w - 2 closing_stroke, 0)` (planning.motion closes to the same
   width), then lift the plug. One box per finger (across from the closed to the open inner
   face, up from the tips at insertion depth to the blade's top at the safe height) must keep
   `closing_clearance` from every stem (no pinch) and leaf (a leaning stem's bud, a drooping
   cotyledon, a neighbour's leaf over the gap).
3. landing: the blade sections at the substrate surface and at the tip depth lie inside the
   cell's tapered cross-section at least `pick.wall_margin` from its sides, and the blade sweeps
   keep that margin from the wall meshes; the tips stay above the cell bottom.
4. palm: the palm's swept volume over the descent keeps `palm_clearance` from every leaf and
   stem, and the palm's lower face at insertion depth is `palm_clearance` above the canopy top.

Signed clearances (m), the smallest over all sweeps of one grasp, per kind: a sweep grown by
`clearance_range` collects the parts near it and FCL's box-mesh distance is taken to each,
exact when apart (the tests cross-check it by dense point sampling) and reported up to
`clearance_range` ("at least"). When a box and a mesh intersect, the penetration is the depth
of the deepest point of the part inside the box (over the vertices and centroids of its
triangles clipped to the box; for a dense mesh such as a depth height field, over its vertices
inside the box), reported negated; FCL's own penetration depths are unusable here
(docs/DESIGN.md, library facts).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import fcl
import numpy as np

from planning.grasp import TrayGrasp
from planning.gripper import GripperGeometry, gripper_geometry
from planning.pick import PickContract
from planning.world_model import CellGeometry, MeshPart, WorldModel

CHECKS = ("approach", "closing", "landing", "palm")
"""The four checks of a grasp, in the order of the pick."""

CLEARANCE_KINDS = ("leaf", "stem", "wall")
"""The kinds of a verdict's clearance map."""


@dataclass(frozen=True)
class VerifierConfig:
    """How a pick is executed and how much room it needs. Metres, tray frame."""

    pick: PickContract = field(default_factory=PickContract)  # insertion, leaf and wall room
    safe_height: float = 0.10  # tip height (tray z) of the travel between cells, above any canopy
    closing_stroke: float = 0.0003  # how far each blade slides inward to squeeze the plug
    closing_clearance: float = 0.0001  # least distance of the closing stroke to a stem or leaf
    stem_clearance: float = 0.0005  # least distance from a finger sweep to any stem (no pinch)
    palm_clearance: float = 0.005  # least distance from the palm to leaves, stems, canopy top
    clearance_range: float = 0.005  # clearances are exact up to here, reported as this beyond

    def __post_init__(self) -> None:
        for name in (
            "closing_stroke",
            "closing_clearance",
            "stem_clearance",
            "palm_clearance",
            "clearance_range",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"VerifierConfig.{name} must be a finite value >= 0, got {value}")
        largest = max(self.pick.leaf_clearance, self.stem_clearance, self.pick.wall_margin,
                      self.palm_clearance, self.closing_clearance)
        if self.clearance_range < largest:
            raise ValueError(f"VerifierConfig.clearance_range ({self.clearance_range}) must be at "
                             f"least the largest clearance asked for ({largest})")
        if not math.isfinite(self.safe_height):
            raise ValueError(f"VerifierConfig.safe_height must be finite, got {self.safe_height}")

    def blade_clearance(self) -> float:
        """The largest clearance (m) a finger blade is held to: to a leaf, to a stem, or over
        its closing stroke."""
        return max(self.pick.leaf_clearance, self.stem_clearance,
                   self.closing_clearance + self.closing_stroke)

    def widened(self, error: float) -> VerifierConfig:
        """This config for a world model whose surfaces may lie up to `error` (m) inside the
        true ones: every clearance to a leaf or stem (the blades' sweeps, their closing stroke,
        the palm) grown by it, so that what it accepts keeps this config's clearances against
        the truth; a negative error shrinks them (not below 0), e.g. to what a verify mode
        guarantees (planning.verification.kept_config)."""
        if error == 0.0:
            return self

        def grown(value: float) -> float:
            return max(value + error, 0.0)

        pick = replace(self.pick, leaf_clearance=grown(self.pick.leaf_clearance))
        return replace(self, pick=pick, stem_clearance=grown(self.stem_clearance),
                       closing_clearance=grown(self.closing_clearance),
                       palm_clearance=grown(self.palm_clearance),
                       clearance_range=max(self.clearance_range + max(error, 0.0),
                                           self.pick.wall_margin))

    def closed_width(self, w: float) -> float:
        """Opening (m) between the blade inner faces after closing from the opening w."""
        return max(w - 2.0 * self.closing_stroke, 0.0)


@dataclass(frozen=True)
class Clearance:
    """The nearest part of one kind: signed distance (m, negative = penetration estimate), which
    part, and which gripper element ("left finger", "right finger", "palm")."""

    distance: float
    part: str | None = None
    element: str | None = None


@dataclass
class Verdict:
    """The answer for one grasp: ok, the reasons of a rejection (one line each), the signed
    clearances (m) to leaves, stems and walls over all sweeps (negative: penetration; capped at
    VerifierConfig.clearance_range, meaning "at least"; inf when the world has no part of a
    kind), the pass/fail of each check in CHECKS, the nearest part of each kind, and the
    least signed distance (m) of the descent's own sweeps (the blades' approach and the palm,
    what passes the canopy on the way down; not the closing stroke, made at rest at the grip)
    to a leaf or stem, capped as the clearances are."""

    ok: bool
    reasons: list[str]
    clearance: dict[str, float]
    checks: dict[str, bool]
    grasp: TrayGrasp
    cell: tuple[int, int]
    nearest: dict[str, Clearance] = field(default_factory=dict)
    descent: float = math.inf


_TOL = 1e-7
"""Tolerance (m) of the clearance comparisons: a grasp placed exactly at a margin passes."""

_DENSE = 64
"""Above this many triangles near a box, a penetration is measured at the mesh's vertices."""

_ONE_CONTACT = fcl.CollisionRequest(num_max_contacts=1, enable_contact=False)


def _mm(x: float) -> str:
    return f"{x * 1e3:.1f} mm"


def _bvh(part: MeshPart) -> fcl.BVHModel:
    verts = np.ascontiguousarray(part.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(part.faces, dtype=np.int32)
    if verts.ndim != 2 or verts.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"part {part.name!r}: vertices must be (N, 3) and faces (M, 3)")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(verts)):
        raise ValueError(f"part {part.name!r}: a face indexes a vertex that does not exist")
    m = fcl.BVHModel()
    m.beginModel(len(verts), len(faces))
    m.addSubModel(verts, faces)
    m.endModel()
    return m


def _rot_z(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class _Sweep:
    """A box in the wrist frame G rotated by phi: centre (x_G, y_G, z_T) and size, with a name."""

    check: str
    element: str
    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    kinds: tuple[str, ...]


def clip_depth(tris: np.ndarray, half: np.ndarray) -> float:
    """Deepest point (m) inside the box |q_i| <= half_i of the triangles (k, 3, 3) given in the
    box frame: the largest min_i(half_i - |q_i|) over the vertices and centroids of the triangles
    clipped to the box (Sutherland-Hodgman, all triangles at once), 0 when nothing lies inside."""
    lo, hi = tris.min(axis=1), tris.max(axis=1)
    tris = tris[np.all((hi >= -half) & (lo <= half), axis=1)]
    k = len(tris)
    if k == 0:
        return 0.0
    if k > _DENSE:
        # A dense mesh (a depth height field): its vertices sample the intersection finely
        # enough, and clipping hundreds of triangles would cost far more.
        deepest = float(np.max(np.min(half - np.abs(tris.reshape(-1, 3)), axis=1)))
        if deepest > 0.0:
            return deepest
    size = 9  # a triangle clipped by the 6 faces of a box has at most 9 corners
    poly = np.zeros((k, size, 3))
    poly[:, :3] = tris
    n = np.full(k, 3)
    rows = np.arange(k)[:, None]
    slots = np.arange(size)[None, :]
    for axis in range(3):
        for sign in (1.0, -1.0):
            valid = slots < n[:, None]
            nxt = poly[rows, (slots + 1) % np.maximum(n, 1)[:, None]]
            da = half[axis] - sign * poly[..., axis]
            db = half[axis] - sign * nxt[..., axis]
            keep = valid & (da >= 0.0)
            cross = valid & ((da >= 0.0) != (db >= 0.0))
            t = da / np.where(cross, da - db, 1.0)
            inter = poly + (nxt - poly) * t[..., None]
            cand = np.stack([poly, inter], axis=2).reshape(k, 2 * size, 3)
            mask = np.stack([keep, cross], axis=2).reshape(k, 2 * size)
            order = np.argsort(~mask, axis=1, kind="stable")[:, :size]
            poly = np.take_along_axis(cand, order[..., None], axis=1)
            n = np.minimum(mask.sum(axis=1), size)
    valid = slots < n[:, None]
    centroid = (poly * valid[..., None]).sum(axis=1) / np.maximum(n, 1)[:, None]
    pts = np.concatenate([poly[valid], centroid[n > 0]])
    if len(pts) == 0:
        return 0.0
    return max(0.0, float(np.max(np.min(half - np.abs(pts), axis=1))))


class GraspVerifier:
    """FCL checks of grasps against one world model (truth from sim, or perceived from depth).

    The FCL models are built once in the constructor; every query runs through one broadphase
    manager (DynamicAABBTree) of all parts: a box grown by `clearance_range` finds the parts near
    a sweep, then FCL's exact box-mesh distance is taken to each of them."""

    def __init__(
        self,
        world: WorldModel,
        gripper: GripperGeometry | None = None,
        config: VerifierConfig | None = None,
    ) -> None:
        self.world = world
        self.gripper = gripper_geometry() if gripper is None else gripper
        config = VerifierConfig() if config is None else config
        # An insertion depth left to the standard is the world's tray standard's.
        self.config = replace(config, pick=config.pick.for_tray(world.tray_type))
        self._parts: list[MeshPart] = []
        self._objects: list[fcl.CollisionObject] = []
        # Keep the geometries alive: the manager holds raw pointers to them.
        self._geoms: list[fcl.BVHModel] = []
        self._index: dict[int, int] = {}
        self._kinds: set[str] = set()
        self._triangles: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        self.add_parts(world.parts)
        self._manager.setup()

    # -- geometry of one pick -------------------------------------------------------------

    def add_parts(self, parts: Iterable[MeshPart]) -> None:
        """Add parts to the model (the world's, then e.g. the plants placed in a destination tray,
        one by one): the broadphase manager is updated, not rebuilt. Substrate surfaces are left
        out: the fingers are meant to enter the substrate."""
        new = []
        for part in parts:
            if part.kind == "substrate" or len(part.faces) == 0:
                continue
            geom = _bvh(part)
            self._index[id(geom)] = len(self._parts)
            self._parts.append(part)
            self._geoms.append(geom)
            obj = fcl.CollisionObject(geom, fcl.Transform())
            self._objects.append(obj)
            new.append(obj)
            self._kinds.add(part.kind)
        if new:
            self._manager.registerObjects(new)
            self._manager.update()

    def _sweeps(self, grasp: TrayGrasp, z_ins: float) -> list[_Sweep]:
        """The finger and palm sweeps of a grasp whose tips go down to z_ins (tray frame, m)."""
        g, cfg = self.gripper, self.config
        t, fw, length = g.finger_thickness, g.finger_width, g.finger_length
        z_top = max(cfg.safe_height, z_ins) + length
        wc = cfg.closed_width(grasp.w)
        sweeps = []
        for side, element in ((1.0, "left finger"), (-1.0, "right finger")):
            inner, outer = 0.5 * wc, 0.5 * grasp.w + t
            sweeps.append(
                _Sweep(
                    "closing",
                    element,
                    (side * 0.5 * (inner + outer), 0.0, 0.5 * (z_ins + z_top)),
                    (outer - inner, fw, z_top - z_ins),
                    ("leaf", "stem", "wall"),
                )
            )
            sweeps.append(
                _Sweep(
                    "approach",
                    element,
                    (side * (0.5 * grasp.w + 0.5 * t), 0.0, 0.5 * (z_ins + z_top)),
                    (t, fw, z_top - z_ins),
                    ("leaf", "stem", "wall"),
                )
            )
        px, py, pz = g.palm_size
        palm_low = z_ins + g.palm_bottom
        palm_high = max(cfg.safe_height, z_ins) + g.palm_bottom + pz
        sweeps.append(
            _Sweep(
                "palm",
                "palm",
                (0.0, 0.0, 0.5 * (palm_low + palm_high)),
                (px, py, palm_high - palm_low),
                ("leaf", "stem"),
            )
        )
        return sweeps

    def _near(self, size: tuple[float, float, float], R: np.ndarray, p: np.ndarray) -> set[int]:
        """Indices of the parts that may lie within clearance_range of the box (size, rotation
        R, centre p, tray frame): a superset, found through the broadphase manager."""
        half = 0.5 * np.asarray(size)
        reach = self.config.clearance_range
        # The broadphase query is the axis-aligned box around the grown sweep: FCL bounds a
        # rotated object by a cube of its bounding-sphere radius, which for a 250 mm tall blade
        # sweep would take in most of the tray.
        grown = fcl.CollisionObject(
            fcl.Box(*(2.0 * (np.abs(R) @ (half + reach)))), fcl.Transform(p)
        )
        near: set[int] = set()

        def narrow(o1: fcl.CollisionObject, o2: fcl.CollisionObject, _: object) -> bool:
            # One contact per pair is enough to name the part (the default callback would
            # collect every triangle's contact).
            result = fcl.CollisionResult()
            if fcl.collide(o1, o2, _ONE_CONTACT, result):
                for c in result.contacts[:1]:
                    i = self._index.get(id(c.o1), self._index.get(id(c.o2)))
                    if i is not None:
                        near.add(i)
            return False

        self._manager.collide(grown, None, narrow)
        return near

    def _box_query(
        self,
        size: tuple[float, float, float],
        R: np.ndarray,
        p: np.ndarray,
        kinds: Iterable[str],
        near: set[int] | None = None,
    ) -> dict[str, list[tuple[float, str]]]:
        """Parts of `kinds` within clearance_range of the box (size, rotation R, centre p, tray
        frame): kind -> [(signed distance m, part name)], nearest first. `near`: candidates
        from _near of a box that contains this one grown by the same range."""
        if near is None:
            near = self._near(size, R, p)
        reach = self.config.clearance_range
        half = 0.5 * np.asarray(size)
        box = fcl.CollisionObject(fcl.Box(*size), fcl.Transform(R, p))
        out: dict[str, list[tuple[float, str]]] = {k: [] for k in kinds}
        for i in near:
            part = self._parts[i]
            if part.kind not in out:
                continue
            d = fcl.distance(box, self._objects[i], fcl.DistanceRequest(), fcl.DistanceResult())
            if d >= reach:
                continue
            if d <= 0.0:  # python-fcl returns -1 for a BVHModel in collision
                d = -clip_depth((self._triangles_near(i, p, np.abs(R) @ half) - p) @ R, half)
            out[part.kind].append((float(d), part.name))
        for hits in out.values():
            hits.sort()
        return out

    def box_clearance(self, size: tuple[float, float, float], R: np.ndarray, p: np.ndarray,
                      kinds: Iterable[str]) -> dict[str, list[tuple[float, str]]]:
        """Parts of `kinds` within clearance_range of a box (size m, rotation R, centre p, tray
        frame): kind -> [(signed distance m, part name)], nearest first (negative: the depth of
        the deepest point inside the box)."""
        return self._box_query(tuple(size), np.asarray(R, dtype=float), np.asarray(p, float),
                               kinds)

    def _triangles_near(self, i: int, centre: np.ndarray, extent: np.ndarray) -> np.ndarray:
        """The triangles (k, 3, 3) of part i whose tray-frame bounding boxes meet the box
        centre +- extent (m)."""
        cached = self._triangles.get(i)
        if cached is None:
            part = self._parts[i]
            tris = np.asarray(part.vertices, dtype=float)[np.asarray(part.faces)]
            cached = (tris, tris.min(axis=1), tris.max(axis=1))
            self._triangles[i] = cached
        tris, lo, hi = cached
        meets = np.all((hi >= centre - extent) & (lo <= centre + extent), axis=1)
        return tris[meets]

    # -- the checks ---------------------------------------------------------------------

    def cell_at(self, x: float, y: float) -> tuple[int, int]:
        """The (row, col) of the cell whose pitch rectangle holds the tray point (x, y) m."""
        w = self.world
        row, col = (int(i) for i in w.cell_under(np.array([x, y])))
        if not (0 <= row < w.rows and 0 <= col < w.cols):
            raise ValueError(
                f"grasp point ({_mm(x)}, {_mm(y)}) is outside the {w.rows} x {w.cols} tray"
            )
        return row, col

    def verify(self, grasp: Sequence[float], cell: tuple[int, int] | None = None,
               tip_z: float | None = None) -> Verdict:
        """Check one tray-frame grasp (x, y m, phi rad, w m) for the cell (row, col) (default:
        the cell under the grasp point) and return its Verdict. tip_z: the tips' lowest height
        (tray frame, m; default: the cell's substrate less pick.insertion_depth), e.g. a place's
        release height (planning.place_check). A world without cells (places at explicit poses:
        plants, no tray) has no landing check and its cell is (-1, -1)."""
        grasp = TrayGrasp(*(float(v) for v in grasp))
        if not all(math.isfinite(v) for v in grasp):
            raise ValueError(f"grasp {tuple(grasp)} has a non-finite value")
        if grasp.w < 0.0:
            raise ValueError(f"grasp opening w must be >= 0 m, got {grasp.w}")
        cfg, g = self.config, self.gripper
        if not self.world.cells:
            rc, geo = (-1, -1), None
        else:
            rc = self.cell_at(grasp.x, grasp.y) if cell is None else (int(cell[0]), int(cell[1]))
            geo = self.world.cell(*rc)
        z_ins = (geo.substrate_z - cfg.pick.insertion_depth) if tip_z is None else float(tip_z)
        reasons: list[str] = []
        checks = dict.fromkeys(CHECKS, True)
        reach = cfg.clearance_range
        nearest = {
            k: Clearance(reach if k in self._kinds else math.inf) for k in CLEARANCE_KINDS
        }
        limits = {"leaf": cfg.pick.leaf_clearance, "stem": cfg.stem_clearance,
                  "wall": cfg.pick.wall_margin}
        # wall_margin is horizontal (as the landing check's); FCL measures normal to the wall,
        # which is tilted by the taper.
        cos_taper = 1.0
        if geo is not None:
            taper = float(np.max(np.asarray(geo.opening) - np.asarray(geo.bottom)))
            slope = 0.5 * taper / geo.depth
            cos_taper = math.cos(math.atan(slope))

        def fail(check: str, text: str) -> None:
            checks[check] = False
            reasons.append(f"{check}: {text}")

        if grasp.w > g.max_opening + 1e-12:
            fail("approach", f"opening {_mm(grasp.w)} exceeds the gripper's {_mm(g.max_opening)}")

        R = _rot_z(grasp.phi)
        p0 = np.array([grasp.x, grasp.y, 0.0])
        near_of: dict[str, set[int]] = {}
        descent = min(reach if k in self._kinds else math.inf for k in ("leaf", "stem"))
        for sw in self._sweeps(grasp, z_ins):
            p = p0 + R @ np.array(sw.centre)
            if sw.check == "closing":
                near_of[sw.element] = self._near(sw.size, R, p)
            # A finger's closing sweep contains its approach sweep: one broadphase for both.
            near = near_of.get(sw.element)
            for kind, hits in self._box_query(sw.size, R, p, sw.kinds, near).items():
                if not hits:
                    continue
                d, name = hits[0]
                if sw.check != "closing" and kind in ("leaf", "stem"):
                    descent = min(descent, d)
                if d < nearest[kind].distance:
                    nearest[kind] = Clearance(d, name, sw.element)
                need = (cfg.palm_clearance if sw.check == "palm"
                        else cfg.closing_clearance if sw.check == "closing" and kind != "wall"
                        else limits[kind])
                if kind == "wall":
                    need *= cos_taper
                check = "landing" if kind == "wall" else sw.check
                inside = [n for dd, n in hits if dd < 0.0]
                if inside:
                    fail(check, f"{sw.element} hits {kind} {', '.join(inside)} "
                                f"({sw.check} sweep, penetration {_mm(-d)})")
                elif d < need - _TOL:
                    fail(check, f"{sw.element} {_mm(d)} from {kind} {name} "
                                f"({sw.check} sweep, needs {_mm(need)})")

        if geo is not None:
            wall_geo = self._landing(grasp, geo, z_ins, fail)
            if wall_geo < nearest["wall"].distance:
                nearest["wall"] = Clearance(wall_geo, f"r{rc[0]}c{rc[1]}/opening", "finger")

        if geo is not None and geo.canopy_top_z is not None:
            gap = z_ins + g.palm_bottom - geo.canopy_top_z
            if gap < cfg.palm_clearance - _TOL:
                fail("palm", f"palm bottom {_mm(gap)} above the canopy top of "
                             f"r{rc[0]}c{rc[1]} (needs {_mm(cfg.palm_clearance)})")
        return Verdict(
            ok=not reasons,
            reasons=reasons,
            clearance={k: nearest[k].distance for k in CLEARANCE_KINDS},
            checks=checks,
            grasp=grasp,
            cell=rc,
            nearest=nearest,
            descent=descent,
        )

    def _landing(self, grasp: TrayGrasp, geo: CellGeometry, z_ins: float, fail) -> float:
        """Check the blade sections against the cell's tapered cross-section at the substrate and
        at the tips (z_ins); return the smallest signed distance (m) of a blade corner to a
        side."""
        g, cfg = self.gripper, self.config
        if z_ins < -geo.depth:
            fail("landing", f"tips {_mm(-geo.depth - z_ins)} below the cell bottom "
                            f"(insertion depth {_mm(cfg.pick.insertion_depth)})")
        R = _rot_z(grasp.phi)[:2, :2]
        t, hw = g.finger_thickness, 0.5 * g.finger_width
        worst = math.inf
        for side, element in ((1.0, "left finger"), (-1.0, "right finger")):
            a, b = side * 0.5 * grasp.w, side * (0.5 * grasp.w + t)
            corners = np.array([[a, -hw], [a, hw], [b, -hw], [b, hw]]) @ R.T
            corners += np.array([grasp.x, grasp.y]) - geo.centre[:2]
            for z, where in ((geo.substrate_z, "substrate"), (z_ins, "tip depth")):
                half = geo.half_sides(z)
                inside = float(np.min(half[None, :] - np.abs(corners)))
                worst = min(worst, inside)
                if inside < cfg.pick.wall_margin - _TOL:
                    state = "outside" if inside < 0 else "within the wall margin of"
                    fail("landing", f"{element} {_mm(abs(inside))} {state} the cell opening "
                                    f"at the {where} (needs {_mm(cfg.pick.wall_margin)} inside)")
        return worst

    def grasp_model(self, grasp: Sequence[float], cell: tuple[int, int]) -> None:
        """None: every grasp is checked on `world` (planning.verification.Verifier)."""
        return None

    def verify_tray(self, grasps: dict[tuple[int, int], Sequence[float]]) -> dict:
        """Verdicts for a whole tray: {(row, col): TrayGrasp} -> {(row, col): Verdict}, all
        through the same broadphase manager built once for the tray."""
        return {rc: self.verify(g, rc) for rc, g in grasps.items()}

    def pose_clearance(
        self, x: float, y: float, z: float, phi: float, w: float,
        kinds: Iterable[str] = ("leaf", "stem", "plug", "wall"),
    ) -> dict[str, Clearance]:
        """Signed clearance of the gripper at one pose (TCP x, y, z m in the tray frame, angle phi
        rad, opening w m): both blades and the palm against every part of each kind, capped at
        clearance_range (inf for a kind the world lacks). For the damage audit of executed
        states: negative = penetration (the deepest point inside a blade), with the part's name."""
        g = self.gripper
        R = _rot_z(phi)
        blade = (g.finger_thickness, g.finger_width, g.finger_length)
        off = 0.5 * w + 0.5 * g.finger_thickness
        elements = [
            ("left finger", (off, 0.0, 0.5 * g.finger_length), blade),
            ("right finger", (-off, 0.0, 0.5 * g.finger_length), blade),
            ("palm", (0.0, 0.0, g.palm_bottom + 0.5 * g.palm_size[2]), g.palm_size),
        ]
        kinds = tuple(kinds)
        reach = self.config.clearance_range
        out = {k: Clearance(reach if k in self._kinds else math.inf) for k in kinds}
        for element, c, size in elements:
            p = np.array([x, y, z]) + R @ np.array(c)
            for kind, hits in self._box_query(tuple(size), R, p, kinds).items():
                if hits and hits[0][0] < out[kind].distance:
                    out[kind] = Clearance(hits[0][0], hits[0][1], element)
        return out
