"""The depth world models: what a real machine can know of a tray from depth images.

Two sources (transplanter.scenario.DEPTH_SOURCES):

* head (the full system's default): `HeadDepthVerifier` takes, for each grasp it checks, two
  captures of the gantry-head camera (sim.camera.HeadCameraConfig), each looking straight down
  with its optical axis inside one finger's footprint, and `grasp_depth_model` turns them into a
  WorldModel around that grasp's blades. From there every occlusion shadow falls away from the
  finger, so grasps that hug a stem are no longer rejected for the soil hidden beside it (the
  argument is in grasp_depth_model; figures in benchmarks/bench_depth.py).
* overhead ("the tray image"): `depth_world_model(depth, camera, tray)` turns one depth image
  of the whole tray into a WorldModel of every cell, as follows.

Both share the height-field construction. `depth_world_model(depth, camera, tray)` turns a depth
image (metres along the optical axis) into a WorldModel that planning.verifier checks exactly
like the ground truth:

* the tray's known geometry is kept from `tray` (a real machine knows its tray standard): the
  cells' centres, openings, bottoms and depths, and the wall meshes;
* each cell's substrate level is measured: a low percentile of the heights seen over the cell's
  bottom cross-section (the lowest visible surface there is the soil);
* everything standing above the known surfaces (the substrate inside a cell, the rim and deck
  elsewhere) is an obstacle of kind "leaf": a camera cannot tell a leaf from a stem, so both get
  the tighter of the two treatments;
* obstacles are height-field triangle meshes, one per cell tile, made from the image grid
  (pooled to `block` pixels). Every grid quad with an obstacle corner is kept, so the quads that
  join a leaf's edge to the soil behind it ("bridging" triangles at depth discontinuities) close
  volume the camera cannot see: whatever hides under or behind a leaf, a bud or a stem lies
  inside that sheet, and a vertical finger sweep that reaches it must cross the sheet.
  Seen obliquely, a 50 mm stem 0.2 m off the optical axis casts a 20 mm shadow on the soil, all
  of it solid here, so grasps that hug a stem are often rejected: that is the price of never
  accepting what the truth rejects (the false-reject rate is measured in
  benchmarks/bench_verify.py). `occlusion_reach` pulls each bridge in to that distance behind
  its occluding edge instead (a shadow's far end taken as empty): fewer false rejects, but a
  tilted stem hidden in a shadow is then missed; measured, it accepted grasps the truth rejects.
  The substrate itself is no obstacle (the fingers go into it), nor are the walls' own surfaces
  (they are the known walls).
* a cell whose column above the opening (up to `max_plant_height`) leaves the image cannot be
  verified from it: it gets a solid box "depth/unseen/r<row>c<col>" over its opening, so every
  grasp there is rejected (at the default camera this is the tray's outer columns, where leaves
  rise out of the field of view).

Conservative on purpose: each block takes the nearest depth of its pixels, and obstacle blocks
are grown by `dilate` blocks in the image (a min filter of their depth), so the model's
obstacles reach at least as far as the truth's. Tray frame T, metres (planning.frames).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from planning.frames import CameraModel
from planning.grasp import TrayGrasp
from planning.gripper import GripperGeometry, gripper_geometry
from planning.placement import grid_runs
from planning.verifier import GraspVerifier, Verdict, VerifierConfig
from planning.world_model import CellGeometry, MeshPart, WorldModel


@dataclass(frozen=True)
class DepthModelConfig:
    """How the depth image becomes obstacles. Metres unless stated."""

    block: int = 3  # pixels per grid step (min-pooled): about 0.55 mm at the default camera
    dilate: int = 1  # grid steps by which obstacles grow in the image (conservative margin)
    surface_tolerance: float = 0.001  # heights up to this above a known surface are that surface
    substrate_percentile: float = 2.0  # percentile of the heights in a cell taken as its soil
    substrate_inset: float = 0.001  # soil is measured this far inside the cell's cross-section
    occlusion_reach: float = math.inf  # unseen space behind an edge taken as solid (m)
    max_plant_height: float = 0.08  # no plant reaches higher above the rim (m): the view check
    head_reach: float = 0.001  # head captures: obstacles kept this far around each blade (m)
    collar_band: float = 0.001  # obstacles this low above the soil may be a stem's foot (m)
    collar_slope: float = 0.1  # lateral drift of a stem per height near the soil (see below)
    collar_depth: float = 0.004  # how deep a stem continues below the soil surface (m)

    def __post_init__(self) -> None:
        if self.block < 1 or self.dilate < 0:
            raise ValueError(f"DepthModelConfig: block must be >= 1 and dilate >= 0, got "
                             f"{self.block} and {self.dilate}")
        if not (0.0 <= self.substrate_percentile <= 100.0):
            raise ValueError("DepthModelConfig.substrate_percentile must lie in [0, 100]")
        if not self.occlusion_reach >= 0.0:
            raise ValueError("DepthModelConfig.occlusion_reach must be >= 0 (inf: the shadow)")
        if not (self.head_reach >= 0.0 and self.collar_band >= 0.0 and self.collar_slope >= 0.0
                and self.collar_depth >= 0.0):
            raise ValueError("DepthModelConfig: head_reach and the collar_* fields must be >= 0")
        if self.surface_tolerance < 0.0 or self.substrate_inset < 0.0:
            raise ValueError("DepthModelConfig: surface_tolerance and substrate_inset must be >= 0")


def _pool_min(depth: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest depth of each block x block tile and the tile centres (u, v) in pixels."""
    h, w = depth.shape
    hb, wb = -(-h // block), -(-w // block)
    padded = depth
    if (hb * block, wb * block) != (h, w):
        padded = np.full((hb * block, wb * block), np.inf, dtype=np.float64)
        padded[:h, :w] = depth
    # The minimum over the block's strided views (a reduction over the reshaped block axes
    # costs ten times as much).
    pooled = padded[::block, ::block].copy()
    for i in range(block):
        for j in range(block):
            if i or j:
                np.minimum(pooled, padded[i::block, j::block], out=pooled)
    # Centre of the pixels of each tile that lie inside the image.
    u = np.minimum(np.arange(wb) * block + 0.5 * (block - 1), w - 1)
    v = np.minimum(np.arange(hb) * block + 0.5 * (block - 1), h - 1)
    uu, vv = np.meshgrid(u, v)
    return pooled, uu, vv


def _points(camera: CameraModel, uu: np.ndarray, vv: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Tray-frame points (..., 3) of the pixels (uu, vv) at depth d along the optical axis."""
    ray_C = np.stack([(uu - camera.cx) / camera.fx, (vv - camera.cy) / camera.fy,
                      np.ones_like(uu)], axis=-1)
    return camera.p_TC + (d[..., None] * ray_C) @ np.asarray(camera.R_TC).T


def _cell_index(tray: WorldModel, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    col = np.clip(np.floor(xy[..., 0] / tray.pitch[0] + 0.5 * tray.cols), 0, tray.cols - 1)
    row = np.clip(np.floor(xy[..., 1] / tray.pitch[1] + 0.5 * tray.rows), 0, tray.rows - 1)
    return row.astype(int), col.astype(int)


def _clamp_bridges(p: np.ndarray, obstacle: np.ndarray, reach: float) -> np.ndarray:
    """Grid points (hb, wb, 3) with each background point next to an obstacle pulled, at its own
    height, to within `reach` (horizontally) of its highest obstacle neighbour: the bridge from an
    edge down to the soil then covers `reach` behind the edge, not the whole shadow."""
    if not math.isfinite(reach):
        return p
    hb, wb, _ = p.shape
    pad_p = np.pad(p, ((1, 1), (1, 1), (0, 0)), mode="edge")
    pad_o = np.pad(obstacle, 1, mode="constant", constant_values=False)
    best_z = np.full((hb, wb), -np.inf)
    best_xy = np.zeros((hb, wb, 2))
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if not (dr or dc):
                continue
            q = pad_p[1 + dr: 1 + dr + hb, 1 + dc: 1 + dc + wb]
            o = pad_o[1 + dr: 1 + dr + hb, 1 + dc: 1 + dc + wb]
            better = o & (q[..., 2] > best_z)
            best_z = np.where(better, q[..., 2], best_z)
            best_xy = np.where(better[..., None], q[..., :2], best_xy)
    bridge = ~obstacle & np.isfinite(best_z)
    offset = p[..., :2] - best_xy
    dist = np.linalg.norm(offset, axis=-1)
    scale = np.where(bridge & (dist > reach), reach / np.maximum(dist, 1e-12), 1.0)
    out = p.copy()
    out[..., :2] = best_xy + offset * scale[..., None]
    out[..., :2] = np.where(bridge[..., None], out[..., :2], p[..., :2])
    return out


def _box_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closed box between the corners lo and hi: 8 vertices, 12 outward triangles."""
    v = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1])
                  for x in (lo[0], hi[0])])
    f = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                  [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]], np.int32)
    return v, f


def _unseen_cells(camera: CameraModel, tray: WorldModel, substrate: np.ndarray,
                  cfg: DepthModelConfig) -> list[int]:
    """Indices of the cells whose column above the opening, from the soil up to
    max_plant_height, leaves the image somewhere: what stands there may be out of view."""
    out = []
    for k, cell in enumerate(tray.cells):
        half = 0.5 * np.asarray(cell.opening) + 0.001
        corners = np.array([[cell.centre[0] + sx * half[0], cell.centre[1] + sy * half[1], z]
                            for sx in (-1, 1) for sy in (-1, 1)
                            for z in (substrate[k], cfg.max_plant_height)])
        uv = camera.project(corners)
        inside = ((uv[:, 0] >= -0.5) & (uv[:, 0] <= camera.width - 0.5)
                  & (uv[:, 1] >= -0.5) & (uv[:, 1] <= camera.height - 0.5))
        if not inside.all():
            out.append(k)
    return out


def _cell_arrays(tray: WorldModel) -> tuple[np.ndarray, ...]:
    """Per cell of `tray`: centres (n, 2), openings (n, 2), bottoms (n, 2), depths (n,) and
    soil levels (n,), m."""
    cells = tray.cells
    return (np.array([c.centre[:2] for c in cells], dtype=float),
            np.array([c.opening for c in cells], dtype=float),
            np.array([c.bottom for c in cells], dtype=float),
            np.array([c.depth for c in cells], dtype=float),
            np.array([c.substrate_z for c in cells], dtype=float))


@dataclass(frozen=True)
class _HeightField:
    """One depth image as a grid of tray-frame points: p (hb, wb, 3) after the conservative
    growth and the bridge rule; obstacle (hb, wb): the points above a known surface; flat
    (hb, wb): the cell index under each point; pooled (hb, wb): the grid's depths (m);
    substrate (n_cells,): each cell's measured soil height (the tray's where none was seen)."""

    p: np.ndarray
    obstacle: np.ndarray
    flat: np.ndarray
    pooled: np.ndarray
    substrate: np.ndarray


def _height_field(depth: np.ndarray, camera: CameraModel, tray: WorldModel,
                  cfg: DepthModelConfig) -> _HeightField:
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.shape != (camera.height, camera.width):
        raise ValueError(f"depth image of shape {depth.shape} does not match the camera's "
                         f"{camera.height} x {camera.width}")
    d = np.where(np.isfinite(depth) & (depth > 0.0), depth, np.inf).astype(np.float64)
    pooled, uu, vv = _pool_min(d, cfg.block)
    # Nothing seen: a ray to far below the tray (the table or beyond), never an obstacle.
    far = float(np.nanmax(np.where(np.isfinite(pooled), pooled, np.nan), initial=1.0)) + 1.0
    pooled = np.where(np.isfinite(pooled), pooled, far)
    p = _points(camera, uu, vv, pooled)
    rows, cols = _cell_index(tray, p[..., :2])

    # Per cell: the soil level, a low percentile of the heights seen over the cell's bottom
    # cross-section (always soil, whatever the fill level), and its cross-section there.
    n_cells = tray.rows * tray.cols
    centre, opening, bottom, cell_depth, nominal = _cell_arrays(tray)
    flat = rows * tray.cols + cols
    inside = np.all(np.abs(p[..., :2] - centre[flat])
                    <= 0.5 * bottom[flat] - cfg.substrate_inset, axis=-1)
    f, z = flat[inside], p[..., 2][inside]
    order = np.lexsort((z, f))
    f, z = f[order], z[order]
    start = np.searchsorted(f, np.arange(n_cells), side="left")
    count = np.searchsorted(f, np.arange(n_cells), side="right") - start
    pick = start + np.floor(cfg.substrate_percentile / 100.0 * np.maximum(count - 1, 0)).astype(int)
    substrate = np.where(count > 0, z[np.minimum(pick, len(z) - 1)] if len(z) else 0.0, nominal)
    # Each cell's tapered cross-section at its soil.
    frac = np.where(cell_depth > 0, np.clip(-substrate / np.where(cell_depth > 0, cell_depth, 1.0),
                                            0.0, 1.0), 0.0)
    half_sub = 0.5 * (opening + (bottom - opening) * frac[:, None])
    walls = tray.parts_of("wall")
    rim_z = float(np.max(np.concatenate([q.vertices[:, 2] for q in walls]))) if walls else 0.0

    def obstacle_mask(points: np.ndarray) -> np.ndarray:
        in_cell = np.all(np.abs(points[..., :2] - centre[flat]) <= half_sub[flat], axis=-1)
        surface = np.where(in_cell, substrate[flat], rim_z)
        return points[..., 2] > surface + cfg.surface_tolerance

    obstacle = obstacle_mask(p)
    if cfg.dilate > 0:
        grown = ndimage.grey_erosion(np.where(obstacle, pooled, far),
                                     size=(2 * cfg.dilate + 1,) * 2, mode="nearest")
        nearer = grown < pooled
        pooled = np.where(nearer, grown, pooled)
        p = _points(camera, uu, vv, pooled)
        obstacle = obstacle | nearer

    p = _clamp_bridges(p, obstacle, cfg.occlusion_reach)
    return _HeightField(p, obstacle, flat, pooled, substrate)


def _obstacle_quads(hf: _HeightField) -> np.ndarray:
    """(n, 4) grid indices (row-major into hf.p) of the quads with an obstacle corner."""
    hb, wb = hf.obstacle.shape
    idx = np.arange(hb * wb).reshape(hb, wb)
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1)
    quads = quads.reshape(-1, 4)
    ob = hf.obstacle.ravel()
    return quads[ob[quads].any(axis=1)]


def _quad_mesh(points: np.ndarray, quads: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, used) of the grid quads (n, 4), two triangles each, unused points
    dropped; used: the indices into `points` of the vertices."""
    used, inverse = np.unique(quads, return_inverse=True)
    q = inverse.reshape(-1, 4).astype(np.int32)
    return points[used], np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]), used


def depth_world_model(
    depth: np.ndarray,
    camera: CameraModel,
    tray: WorldModel,
    config: DepthModelConfig | None = None,
) -> WorldModel:
    """The obstacle world seen in `depth` ((H, W) metres along the optical axis of `camera`; 0,
    NaN or inf where nothing was seen), on the known `tray` (its cells and wall parts; its
    seedling parts and per-cell seedling fields are not used, its substrate_z only where a cell
    shows no soil). Returns a WorldModel in the tray frame whose parts are the walls of `tray`
    and one "leaf" height-field mesh "depth/r<row>c<col>" per cell tile."""
    cfg = DepthModelConfig() if config is None else config
    hf = _height_field(depth, camera, tray, cfg)
    substrate = hf.substrate
    n_cells = tray.rows * tray.cols
    unseen = _unseen_cells(camera, tray, substrate, cfg)

    # Grid quads with an obstacle corner, two triangles each, grouped by the cell of corner 0.
    quads = _obstacle_quads(hf)
    owner = hf.flat.ravel()[quads[:, 0]]
    verts_all = hf.p.reshape(-1, 3)
    ob = hf.obstacle.ravel()
    parts = list(tray.parts_of("wall"))
    top = np.full(n_cells, -math.inf)
    for k in unseen:
        cell = tray.cells[k]
        half = 0.5 * np.asarray(cell.opening)
        lo = np.array([*(cell.centre[:2] - half), substrate[k] + cfg.surface_tolerance])
        hi = np.array([*(cell.centre[:2] + half), cfg.max_plant_height])
        top[k] = cfg.max_plant_height
        parts.append(MeshPart("leaf", f"depth/unseen/r{cell.row}c{cell.col}", (cell.row, cell.col),
                              *_box_mesh(lo, hi), (1.0, 0.0, 0.0, 1.0)))
    for k in np.unique(owner):
        verts, faces, used = _quad_mesh(verts_all, quads[owner == k])
        r, cc = divmod(int(k), tray.cols)
        top[k] = float(np.max(verts[ob[used], 2]))
        parts.append(MeshPart("leaf", f"depth/r{r}c{cc}", (r, cc), verts, faces,
                              (0.2, 0.7, 0.2, 1.0)))

    # A cell's canopy top: the highest obstacle of its tile and the 8 around it (perspective
    # moves a tall leaf's image into a neighbouring tile).
    top_grid = ndimage.maximum_filter(top.reshape(tray.rows, tray.cols), size=3, mode="nearest")
    cells = []
    for k, cell in enumerate(tray.cells):
        t = float(top_grid.flat[k])
        cells.append(CellGeometry(
            row=cell.row, col=cell.col, centre=np.asarray(cell.centre), opening=cell.opening,
            bottom=cell.bottom, depth=cell.depth, substrate_z=float(substrate[k]),
            canopy_top_z=t if math.isfinite(t) else None,
        ))
    cells = tuple(cells)
    return WorldModel(tray_type=tray.tray_type, rows=tray.rows, cols=tray.cols,
                      pitch=np.asarray(tray.pitch), cells=cells, parts=tuple(parts))


SURVEY_DEPTH_CONFIG = DepthModelConfig(block=2, dilate=0)
"""The survey's depth model (survey_model): 2 x 2 pixels a grid point (about 0.36 mm on the
tray at the default camera), nothing grown: a map of the surfaces seen, not a bound on them."""


def survey_model(
    depth: np.ndarray,
    camera: CameraModel,
    tray: WorldModel,
    config: DepthModelConfig | None = None,
) -> WorldModel:
    """The surfaces that `depth` ((H, W) metres along the optical axis of `camera`, the tray
    camera's one image) shows standing above the known surfaces of `tray` (its cells and walls,
    as for depth_world_model): each grid point above a known surface stands for the footprint
    of its block of pixels (a square block x depth / fx across), and their union, on a tray
    grid of half the smallest square, is one "leaf" part "survey/r<row>c<col>" per cell of
    flat rectangles (planning.placement.grid_runs: each run along x of grid squares whose
    centres lie in a footprint, at the highest height seen there). Soil levels are measured as
    in depth_world_model; the parts are the walls of `tray` and these.

    A map, not a verification model: no bridges close the shadows (what hides behind a stem is
    absent) and nothing is grown, so it may miss an obstacle and may place an edge up to a grid
    step outward. With head-camera verification the planner's refiner proposes placements on it
    (planning.placement.GraspRefiner; the head captures show only the blades' surroundings of
    the grasps tried), and every proposal is verified on its own head captures."""
    cfg = SURVEY_DEPTH_CONFIG if config is None else config
    hf = _height_field(depth, camera, tray, cfg)
    seen = hf.obstacle
    points, owner = hf.p[seen], hf.flat[seen]
    half = 0.5 * cfg.block * hf.pooled[seen] / camera.fx
    parts = list(tray.parts_of("wall"))
    if len(points) == 0:
        return replace(tray, cells=_soil_cells(tray, hf.substrate), parts=tuple(parts))
    # The squares' union on a grid of half the smallest square: a grid square belongs to it
    # when its centre lies in a square, and each run of them along x in a cell is one rectangle.
    step = float(np.min(half))
    reach = int(np.ceil(2.0 * float(np.max(half)) / step)) + 1
    i0 = np.ceil((points[:, :2] - half[:, None]) / step - 0.5).astype(np.int64)
    offsets = np.stack(np.meshgrid(np.arange(reach), np.arange(reach)), -1).reshape(-1, 2)
    keys = i0[:, None, :] + offsets[None]
    inside = np.all(np.abs((keys + 0.5) * step - points[:, None, :2])
                    <= half[:, None, None] + 1e-12, axis=-1)
    rows = np.nonzero(inside)[0]
    tri, top, cell = grid_runs(keys[inside], step, points[rows, 2], owner[rows])
    verts = np.concatenate([tri, np.repeat(top[:, None, None], 3, axis=1)], axis=2)
    order = np.argsort(cell, kind="stable")
    cells_seen, starts = np.unique(cell[order], return_index=True)
    for k, chunk in zip(cells_seen, np.split(order, starts[1:]), strict=True):
        r, c = divmod(int(k), tray.cols)
        faces = np.arange(3 * len(chunk), dtype=np.int32).reshape(-1, 3)
        parts.append(MeshPart("leaf", f"survey/r{r}c{c}", (r, c), verts[chunk].reshape(-1, 3),
                              faces, (0.2, 0.7, 0.2, 1.0)))
    return replace(tray, cells=_soil_cells(tray, hf.substrate), parts=tuple(parts))


def _soil_cells(tray: WorldModel, substrate: np.ndarray) -> tuple[CellGeometry, ...]:
    """The cells of `tray` with the measured soil levels `substrate` (n,) m and nothing known
    of their plants."""
    return tuple(replace(cell, substrate_z=float(substrate[k]), stem_base=None, leaf_axis=None,
                         canopy_top_z=None) for k, cell in enumerate(tray.cells))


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
anything 0.6 mm above the soil an obstacle (the peat's bumps reach 0.4 mm). A 256 x 256 camera
at every pixel rejects fewer of the oracle's grasps (7.3 % of those the truth accepts, against
16.2 %; benchmarks/bench_depth.py on 2 trays, no false accept in either) at twice the cost per
grasp; with the planner's refinement and survey this one picks 97.5-100 % of seeds 0-3."""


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
    0.3; the default collar_slope 0.1 covers the stems as grown (measured with a grid point
    every pixel: on 609 grasps of a 128-cell tray that the truth accepted, no head clearance
    exceeded the truth's by more than 0.004 mm, and none that the truth rejected was accepted),
    where 0.3 rejects 2% more cells (95.1% of seed 0's cells keep a verified oracle candidate,
    against 97.5%). Set 0.3 for the crop's worst case.

    The palm is checked against these meshes and the canopy top; what lies beside the fingers'
    regions under the palm is not seen, so the palm's lowest point over the descent, less
    palm_clearance, must lie above max_plant_height (no plant reaches it: the tallest of 719
    grown plants measured 82.6 mm above the rim, the palm's lower face stays above 89 mm at the
    default insertion), else the palm's grown footprint is a solid
    "depth/head/unseen/.../palm" box. The target cell's substrate is the lower of the two
    captures' soil levels, its canopy top the highest obstacle either capture sees over the cell
    and its 8 neighbours; parts: the walls of those 9 cells and one "leaf" mesh
    "depth/head/r<row>c<col>/<finger>" per capture.
    """
    cfg = DepthModelConfig() if config is None else config
    vcfg = VerifierConfig() if verifier_config is None else verifier_config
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
        hf = _height_field(depth, camera, tray, cfg)
        fields.append(hf)
        substrate.append(float(hf.substrate[k0]))
        seen_near = hf.obstacle & np.isin(hf.flat, near_flat)
        if seen_near.any():
            top = max(top, float(np.max(hf.p[..., 2][seen_near])))
        quads = _obstacle_quads(hf)
        pts = hf.p.reshape(-1, 3)
        rel = pts[:, :2] - np.array([x, y])
        su, sv = side * (rel @ axis), rel @ normal
        qu, qv = su[quads], sv[quads]
        meets = ((qu.max(axis=1) >= u_lo) & (qu.min(axis=1) <= u_hi)
                 & (qv.max(axis=1) >= -v_hi) & (qv.min(axis=1) <= v_hi))
        if meets.any():
            verts, faces, _ = _quad_mesh(pts, quads[meets])
            parts.append(MeshPart("leaf", f"depth/head/r{r0}c{c0}/{name}", (r0, c0), verts, faces,
                                  (0.2, 0.7, 0.2, 1.0)))
        soil = hf.substrate[hf.flat]
        su_g, sv_g = su.reshape(soil.shape), sv.reshape(soil.shape)
        grow = cfg.surface_tolerance * cfg.collar_slope
        low = (hf.obstacle & (hf.p[..., 2] <= soil + cfg.collar_band)
               & (su_g >= u_lo - grow) & (su_g <= u_hi + grow)
               & (np.abs(sv_g) <= v_hi + grow))
        blobs, _ = ndimage.label(low, structure=np.ones((3, 3), bool))
        for i, sl in enumerate(ndimage.find_objects(blobs)):
            mine = blobs[sl] == i + 1
            bu, bv = su_g[sl][mine], sv_g[sl][mine]
            z0 = float(np.min(soil[sl][mine]))
            lo_uv = np.array([bu.min() - grow, bv.min() - grow])
            hi_uv = np.array([bu.max() + grow, bv.max() + grow])
            v_box, f_box = _box_mesh(np.array([*lo_uv, z0 - cfg.collar_depth]),
                                     np.array([*hi_uv, z0 + cfg.collar_band]))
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
        uv = camera.project(column)
        inside = ((uv[:, 0] >= -0.5) & (uv[:, 0] <= camera.width - 0.5)
                  & (uv[:, 1] >= -0.5) & (uv[:, 1] <= camera.height - 0.5))
        if not inside.all():
            lo = np.array([*corners.min(axis=0), z_soil + cfg.surface_tolerance])
            hi = np.array([*corners.max(axis=0), view_top])
            top = max(top, cfg.max_plant_height)
            parts.append(MeshPart("leaf", f"depth/head/unseen/r{r0}c{c0}/{name}", (r0, c0),
                                  *_box_mesh(lo, hi), (1.0, 0.0, 0.0, 1.0)))
    palm_low = z_soil - vcfg.insertion_depth + g.palm_bottom
    if palm_low - vcfg.palm_clearance <= cfg.max_plant_height:
        px, py = 0.5 * g.palm_size[0] + reach, 0.5 * g.palm_size[1] + reach
        corners = np.array([[x, y] + a * axis + b * normal for a in (-px, px) for b in (-py, py)])
        lo = np.array([*corners.min(axis=0), palm_low - vcfg.palm_clearance])
        hi = np.array([*corners.max(axis=0), cfg.max_plant_height])
        parts.append(MeshPart("leaf", f"depth/head/unseen/r{r0}c{c0}/palm", (r0, c0),
                              *_box_mesh(lo, hi), (1.0, 0.0, 0.0, 1.0)))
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
    removes plants). The models of the grasps verified are kept (`model`), so the motion is
    planned on the heights that were checked.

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
        self.config = VerifierConfig() if verifier_config is None else verifier_config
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

    def model(self, grasp: Sequence[float], cell: tuple[int, int]) -> WorldModel:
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
        world = self.model(grasp, cell)
        verdict = GraspVerifier(world, self.gripper, self.config).verify(grasp, cell)
        # Obstacles (all of kind leaf: a camera cannot tell a stem) are modelled only up to
        # `reach` around the blades: a larger clearance reads as that reach ("at least").
        reach = max(self.depth_config.head_reach, self.config.blade_clearance())
        if verdict.clearance["leaf"] > reach:
            verdict.clearance["leaf"] = reach
        return verdict

    def verify_tray(self, grasps: dict[tuple[int, int], Sequence[float]]) -> dict:
        """{(row, col): grasp} -> {(row, col): Verdict}."""
        return {rc: self.verify(g, rc) for rc, g in grasps.items()}
