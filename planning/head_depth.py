"""Grasp verification on the gantry-head camera's depth images, without ground truth.

`HeadDepthVerifier` takes, for each grasp it checks, two captures of the gantry-head camera
(sim.camera.HeadCameraConfig), each looking straight down with its optical axis inside one
finger's footprint, and `grasp_depth_model` turns them into a WorldModel around that grasp's
blades (the height fields of planning.depth_model), which planning.verifier.GraspVerifier
checks. From there every occlusion shadow falls away from the finger, so grasps that hug a stem
are not rejected for the soil hidden beside it (the argument is in grasp_depth_model). Tray
frame T, metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from scipy import ndimage

from planning.depth_model import (
    DepthModelConfig,
    box_mesh,
    height_field,
    obstacle_quads,
    quad_mesh,
)
from planning.frames import CameraModel
from planning.grasp import TrayGrasp
from planning.gripper import GripperGeometry, gripper_geometry
from planning.verifier import GraspVerifier, Verdict, VerifierConfig
from planning.world_model import CellGeometry, MeshPart, WorldModel


def finger_view_points(grasp: Sequence[float], gripper: GripperGeometry | None = None
                       ) -> np.ndarray:
    """(2, 2) tray-frame points (x, y) m over which the head camera is centred for a grasp
    (x, y m, phi rad, w m): the centres of the left (+ closing direction, as in
    planning.verifier) and the right finger blade's footprint at the opening w."""
    g = gripper_geometry() if gripper is None else gripper
    x, y, phi, w = (float(v) for v in grasp)
    off = 0.5 * w + 0.5 * g.finger_thickness
    d = np.array([math.cos(phi), math.sin(phi)]) * off
    return np.array([[x, y] + d, [x, y] - d])


HEAD_DEPTH_CONFIG = DepthModelConfig(block=1, dilate=1, surface_tolerance=0.0006)
"""The depth model of head captures: every pixel a grid point (0.1 mm at the default 128 x 128
head camera), obstacles grown by one pixel (a leaf edge may reach up to the next pixel's ray),
anything 0.6 mm above the soil an obstacle (the peat's bumps reach 0.4 mm). Its surfaces may
lie nearer than the captures show them (the margin table of benchmarks/bench_depth.py), but
its surface_error stays 0: growing the clearances by that error would reject the oracle's
grasps, which keep the contract exactly, so the executed grasps are checked against the
truth instead (the fault sweep's false accepts; verification.KEPT_SHORTFALL). A finer head
camera rejects fewer of the oracle's grasps at a higher cost per grasp (figures in
docs/results.md, "Depth verification against the truth")."""


FINGER_SIDES = (("left", 1.0), ("right", -1.0))
"""The fingers in the order of finger_view_points and of a grasp model's captures: name and the
side of the closing axis (+1: along +phi) they sit on."""


def grasp_depth_model(
    grasp: Sequence[float],
    cell: tuple[int, int],
    captures: Sequence[tuple[np.ndarray, CameraModel]],
    tray: WorldModel,
    config: DepthModelConfig | None = None,
    verifier_config: VerifierConfig | None = None,
    gripper: GripperGeometry | None = None,
) -> WorldModel:
    """The obstacle world of one grasp (x, y m, phi rad, w m) in `cell` (row, col), from two
    head-camera captures [(depth (H, W) m, camera), ...] whose optical axes stand over the left
    and the right finger (finger_view_points), on the known `tray` (its cells and walls).

    Each capture becomes a height field as in depth_world_model (pooling, growth, surfaces,
    bridges), and keeps the quads (with an obstacle corner) whose bounding box meets its own
    finger's region: the blade's footprint grown by `reach` (config.head_reach, at least the
    largest clearance a blade is held to), cut at the grasp's centre line on that finger's side
    (grasp frame: closing axis u, blade length v). Clearances to leaves and stems are therefore
    measured up to `reach` (HeadDepthVerifier reports a larger one as `reach`: "at least").
    Why this is sound (never accepts what the truth rejects):

    * The camera's optical axis A lies inside the finger's convex grown footprint K. Whatever
      hides behind a surface lies on the camera's ray through it, beyond it: from a point
      outside K's column such a ray only moves away from A, so it never enters K's column (if it
      did, the point, between A and the ray's continuation, would lie in the convex K). Every
      occlusion shadow falls away from the finger, and a hidden obstacle inside K's column lies
      under a seen surface inside that column.
    * A vertical sweep of K's column from the soil up to the travel height (safe_height, or
      max_plant_height if higher: in view, checked, else the grown footprint is a solid
      "depth/head/unseen/..." box) that contains a hidden obstacle therefore crosses the sheet
      of seen surfaces and bridges inside that column, which this capture's mesh holds; so a
      sweep that keeps `reach` from the mesh keeps it from the truth. Nothing stands above the
      travel height (the gantry would hit it between cells).
    * The other finger's capture adds obstacles only on its own side: more obstacles never
      accept more. Its shadows, which may fall toward this finger, are cut at the centre line
      (a blade with its margins stays on its side while w / 2 exceeds the margins).

    A stem goes on below the soil (its root collar, which the truth holds and no camera sees):
    the obstacle points of a capture's region at most `collar_band` above their cell's soil
    (a stem's foot) are grouped into connected blobs, and each blob's bounding rectangle in the
    grasp frame, grown by surface_tolerance x collar_slope (how far a stem drifts between the
    soil and the lowest height that reads as an obstacle), becomes a solid
    "depth/head/r<row>c<col>/<finger>/collar<i>" box from `collar_depth` below the soil up to the
    band. The verifier's sweeps are vertical prisms reaching below the soil, so a prism near the
    buried stem is near that box. The stem's drift over the 0.6 mm under the obstacle threshold
    is bounded by the crop: at most 10 degrees of tilt plus the bow of a short stem, a slope of
    0.3; the default collar_slope 0.1 covers the stems as grown and rejects fewer cells than 0.3
    (the check is in docs/results.md, "Depth verification against the truth"). Set 0.3 for the
    crop's worst case.

    The palm is checked against these meshes and the canopy top; what lies beside the fingers'
    regions under the palm is not seen, so the palm's lowest point over the descent, less
    palm_clearance, must lie above max_plant_height (no grown plant reaches the palm at the
    default insertion; docs/results.md gives the heights), else the palm's grown footprint is a
    solid "depth/head/unseen/.../palm" box. The target cell's substrate is the lower of the two
    captures' soil levels, its canopy top the highest obstacle either capture sees over the cell
    and its 8 neighbours; parts: the walls of those 9 cells and one "leaf" mesh
    "depth/head/r<row>c<col>/<finger>" per capture.
    """
    cfg = DepthModelConfig() if config is None else config
    vcfg = VerifierConfig() if verifier_config is None else verifier_config
    vcfg = replace(vcfg, pick=vcfg.pick.for_tray(tray.tray_type))
    g = gripper_geometry() if gripper is None else gripper
    if len(captures) != len(FINGER_SIDES):
        raise ValueError(f"grasp_depth_model needs {len(FINGER_SIDES)} captures (left, right "
                         f"finger), got {len(captures)}")
    # What must be in view: the blade grown by the largest clearance a finger is held to (the
    # verdict depends on nothing farther); clearances beyond it are measured as far as seen.
    margin = vcfg.blade_clearance()
    reach = max(cfg.head_reach, margin)
    view_top = max(cfg.max_plant_height, vcfg.safe_height)
    x, y, phi, w = (float(v) for v in grasp)
    r0, c0 = int(cell[0]), int(cell[1])
    tray.cell(r0, c0)  # a cell outside the tray is an error here
    k0 = r0 * tray.cols + c0
    near = {(r, c) for r in range(r0 - 1, r0 + 2) for c in range(c0 - 1, c0 + 2)}
    near_flat = np.array([r * tray.cols + c for r, c in near
                          if 0 <= r < tray.rows and 0 <= c < tray.cols])
    axis = np.array([math.cos(phi), math.sin(phi)])
    normal = np.array([-axis[1], axis[0]])
    t, hw = g.finger_thickness, 0.5 * g.finger_width
    u_lo, u_hi, v_hi = max(0.0, 0.5 * w - reach), 0.5 * w + t + reach, hw + reach
    parts = [p for p in tray.parts_of("wall") if p.cell is None or tuple(p.cell) in near]
    substrate = []
    top = -math.inf
    fields = []
    for (depth, camera), (name, side) in zip(captures, FINGER_SIDES, strict=True):
        hf = height_field(depth, camera, tray, cfg)
        fields.append(hf)
        substrate.append(float(hf.substrate[k0]))
        seen_near = hf.obstacle & np.isin(hf.flat, near_flat)
        if seen_near.any():
            top = max(top, float(np.max(hf.p[..., 2][seen_near])))
        quads = obstacle_quads(hf)
        pts = hf.p.reshape(-1, 3)
        rel = pts[:, :2] - np.array([x, y])
        su, sv = side * (rel @ axis), rel @ normal
        qu, qv = su[quads], sv[quads]
        meets = ((qu.max(axis=1) >= u_lo) & (qu.min(axis=1) <= u_hi)
                 & (qv.max(axis=1) >= -v_hi) & (qv.min(axis=1) <= v_hi))
        if meets.any():
            verts, faces, _ = quad_mesh(pts, quads[meets])
            parts.append(MeshPart("leaf", f"depth/head/r{r0}c{c0}/{name}", (r0, c0), verts, faces,
                                  (0.2, 0.7, 0.2, 1.0)))
        soil = hf.substrate[hf.flat]
        su_g, sv_g = su.reshape(soil.shape), sv.reshape(soil.shape)
        # A noisy image sees the stem only from hf.tolerance up: its foot's band grows as much.
        grow = hf.tolerance * cfg.collar_slope
        band = cfg.collar_band + hf.tolerance - cfg.surface_tolerance
        low = (hf.obstacle & (hf.p[..., 2] <= soil + band)
               & (su_g >= u_lo - grow) & (su_g <= u_hi + grow)
               & (np.abs(sv_g) <= v_hi + grow))
        blobs, _ = ndimage.label(low, structure=np.ones((3, 3), bool))
        for i, sl in enumerate(ndimage.find_objects(blobs)):
            mine = blobs[sl] == i + 1
            bu, bv = su_g[sl][mine], sv_g[sl][mine]
            z0 = float(np.min(soil[sl][mine]))
            lo_uv = np.array([bu.min() - grow, bv.min() - grow])
            hi_uv = np.array([bu.max() + grow, bv.max() + grow])
            v_box, f_box = box_mesh(np.array([*lo_uv, z0 - cfg.collar_depth]),
                                     np.array([*hi_uv, z0 + band]))
            xy = np.array([x, y]) + np.outer(side * v_box[:, 0], axis) + np.outer(v_box[:, 1],
                                                                                  normal)
            # A mirrored frame (side -1) turns the faces inside out: flip them back.
            f_box = f_box if side > 0 else f_box[:, ::-1]
            parts.append(MeshPart("leaf", f"depth/head/r{r0}c{c0}/{name}/collar{i}", (r0, c0),
                                  np.column_stack([xy, v_box[:, 2]]), f_box,
                                  (0.6, 0.4, 0.2, 1.0)))
    z_soil = min(substrate)
    for (_, camera), (name, side) in zip(captures, FINGER_SIDES, strict=True):
        # The finger's grown footprint (a rectangle in the grasp frame) from the soil up to the
        # tallest plant must be in view, or nothing can be said about it.
        corners = np.array([[x, y] + side * su_ * axis + sv_ * normal
                            for su_ in (0.5 * w - margin, 0.5 * w + t + margin)
                            for sv_ in (-hw - margin, hw + margin)])
        column = np.array([[*xy, z] for xy in corners for z in (z_soil, view_top)])
        if not camera.sees(column).all():
            lo = np.array([*corners.min(axis=0), z_soil + cfg.surface_tolerance])
            hi = np.array([*corners.max(axis=0), view_top])
            top = max(top, cfg.max_plant_height)
            parts.append(MeshPart("leaf", f"depth/head/unseen/r{r0}c{c0}/{name}", (r0, c0),
                                  *box_mesh(lo, hi), (1.0, 0.0, 0.0, 1.0)))
    palm_low = z_soil - vcfg.pick.insertion_depth + g.palm_bottom
    if palm_low - vcfg.palm_clearance <= cfg.max_plant_height:
        px, py = 0.5 * g.palm_size[0] + reach, 0.5 * g.palm_size[1] + reach
        corners = np.array([[x, y] + a * axis + b * normal for a in (-px, px) for b in (-py, py)])
        lo = np.array([*corners.min(axis=0), palm_low - vcfg.palm_clearance])
        hi = np.array([*corners.max(axis=0), cfg.max_plant_height])
        parts.append(MeshPart("leaf", f"depth/head/unseen/r{r0}c{c0}/palm", (r0, c0),
                              *box_mesh(lo, hi), (1.0, 0.0, 0.0, 1.0)))
    cells = []
    for k, c in enumerate(tray.cells):
        cells.append(CellGeometry(
            row=c.row, col=c.col, centre=np.asarray(c.centre), opening=c.opening,
            bottom=c.bottom, depth=c.depth,
            substrate_z=z_soil if k == k0 else float(fields[0].substrate[k]),
            canopy_top_z=(top if math.isfinite(top) else None) if k == k0 else None,
        ))
    return WorldModel(tray_type=tray.tray_type, rows=tray.rows, cols=tray.cols,
                      pitch=np.asarray(tray.pitch), cells=tuple(cells), parts=tuple(parts))


class HeadDepthVerifier:
    """Grasp verification on head-camera depth images, without ground truth.

    For each grasp it asks `capture` for two depth images from the gantry-head camera, centred
    over the left and the right finger (`camera_at(x, y)` gives the CameraModel there, e.g.
    sim.camera.head_camera_model), builds grasp_depth_model from them, and checks the grasp
    with a planning.verifier.GraspVerifier on that model. On a machine this is two short stops of
    the head over the landing points before the descent; the captures may come from any moment
    before the pick (an earlier image holds at least the obstacles of a later one: picking only
    removes plants). The models of the grasps verified are kept (`grasp_model`), so the motion
    is planned on the heights that were checked.

    tray: the known tray geometry (cells, walls); capture: CameraModel -> depth image (H, W) m
    along the optical axis; camera_at: (x, y) tray point (m) -> CameraModel; config, verifier
    config and gripper: as for depth_world_model and GraspVerifier; highest_soil: the highest
    soil level (m, tray z) a cell can have, if known: a grasp wider than the gripper opens, or
    whose blades leave the cell's tapered section even there (where it is widest), fails at any
    measured level, and is rejected before any capture is taken."""

    def __init__(
        self,
        tray: WorldModel,
        capture: Callable[[CameraModel], np.ndarray],
        camera_at: Callable[[float, float], CameraModel],
        config: DepthModelConfig | None = None,
        verifier_config: VerifierConfig | None = None,
        gripper: GripperGeometry | None = None,
        highest_soil: float | None = None,
    ) -> None:
        self.world = tray
        self.capture = capture
        self.camera_at = camera_at
        self.depth_config = HEAD_DEPTH_CONFIG if config is None else config
        config_v = VerifierConfig() if verifier_config is None else verifier_config
        self.config = replace(config_v, pick=config_v.pick.for_tray(tray.tray_type)).widened(
            self.depth_config.surface_error)
        self.gripper = gripper_geometry() if gripper is None else gripper
        self.captures = 0  # depth images taken so far
        self.rejected_unseen = 0  # grasps the pre-check rejected, without a capture
        self._models: dict[tuple, WorldModel] = {}
        # The cells alone (no part), their soil at the highest level: the landing pre-check.
        soil = tray.cells if highest_soil is None else tuple(
            replace(c, substrate_z=float(highest_soil)) for c in tray.cells)
        self._cells_only = GraspVerifier(replace(tray, cells=soil, parts=()), self.gripper,
                                         self.config)
        self._precheck = highest_soil is not None

    def grasp_model(self, grasp: Sequence[float], cell: tuple[int, int]) -> WorldModel:
        """The grasp's obstacle world (grasp_depth_model of its two captures), made once."""
        key = ((int(cell[0]), int(cell[1])), tuple(float(v) for v in grasp))
        world = self._models.get(key)
        if world is None:
            captures = []
            for x, y in finger_view_points(key[1], self.gripper):
                camera = self.camera_at(float(x), float(y))
                captures.append((self.capture(camera), camera))
                self.captures += 1
            world = grasp_depth_model(key[1], key[0], captures, self.world, self.depth_config,
                                      self.config, self.gripper)
            self._models[key] = world
        return world

    def verify(self, grasp: Sequence[float], cell: tuple[int, int] | None = None) -> Verdict:
        """The Verdict of one tray-frame grasp (x, y m, phi rad, w m) for cell (row, col)
        (default: the cell under the grasp point) on its head-capture model."""
        grasp = TrayGrasp(*(float(v) for v in grasp))
        if not all(math.isfinite(v) for v in grasp):
            raise ValueError(f"grasp {tuple(grasp)} has a non-finite value")
        if cell is None:
            cell = self._cells_only.cell_at(grasp.x, grasp.y)
        if self._precheck:  # no part: only the opening and the landing can fail here
            geometric = self._cells_only.verify(grasp, cell)
            if not geometric.ok:
                self.rejected_unseen += 1
                return geometric
        world = self.grasp_model(grasp, cell)
        verdict = GraspVerifier(world, self.gripper, self.config).verify(grasp, cell)
        # Obstacles (all of kind leaf: a camera cannot tell a stem) are modelled only up to
        # `reach` around the blades: a larger clearance reads as that reach ("at least").
        reach = max(self.depth_config.head_reach, self.config.blade_clearance())
        if verdict.clearance["leaf"] > reach:
            verdict.clearance["leaf"] = reach
        return replace(verdict, descent=min(verdict.descent, reach))

    def verify_tray(self, grasps: dict[tuple[int, int], Sequence[float]]) -> dict:
        """{(row, col): grasp} -> {(row, col): Verdict}."""
        return {rc: self.verify(g, rc) for rc, g in grasps.items()}
