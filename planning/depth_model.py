"""The depth world model: what a real machine can know of a tray from one overhead depth image.

`depth_world_model(depth, camera, tray)` turns a depth image (metres along the optical axis) into
a WorldModel that planning.verifier checks exactly like the ground truth:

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
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from planning.frames import CameraModel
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

    def __post_init__(self) -> None:
        if self.block < 1 or self.dilate < 0:
            raise ValueError(f"DepthModelConfig: block must be >= 1 and dilate >= 0, got "
                             f"{self.block} and {self.dilate}")
        if not (0.0 <= self.substrate_percentile <= 100.0):
            raise ValueError("DepthModelConfig.substrate_percentile must lie in [0, 100]")
        if not self.occlusion_reach >= 0.0:
            raise ValueError("DepthModelConfig.occlusion_reach must be >= 0 (inf: the shadow)")
        if self.surface_tolerance < 0.0 or self.substrate_inset < 0.0:
            raise ValueError("DepthModelConfig: surface_tolerance and substrate_inset must be >= 0")


def _pool_min(depth: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest depth of each block x block tile and the tile centres (u, v) in pixels."""
    h, w = depth.shape
    hb, wb = -(-h // block), -(-w // block)
    padded = np.full((hb * block, wb * block), np.inf, dtype=np.float64)
    padded[:h, :w] = depth
    pooled = padded.reshape(hb, block, wb, block).min(axis=(1, 3))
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


def _half_section(cell: CellGeometry, z: float) -> np.ndarray:
    """(2,) half side lengths of the cell's tapered cross-section at height z."""
    frac = min(max(-z / cell.depth, 0.0), 1.0) if cell.depth > 0 else 0.0
    return 0.5 * (np.asarray(cell.opening) + (np.asarray(cell.bottom)
                                              - np.asarray(cell.opening)) * frac)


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
    centre = np.array([c.centre[:2] for c in tray.cells])
    flat = rows * tray.cols + cols
    half_bottom = np.array([0.5 * np.asarray(c.bottom) for c in tray.cells])
    inside = np.all(np.abs(p[..., :2] - centre[flat]) <= half_bottom[flat] - cfg.substrate_inset,
                    axis=-1)
    f, z = flat[inside], p[..., 2][inside]
    order = np.lexsort((z, f))
    f, z = f[order], z[order]
    start = np.searchsorted(f, np.arange(n_cells), side="left")
    count = np.searchsorted(f, np.arange(n_cells), side="right") - start
    pick = start + np.floor(cfg.substrate_percentile / 100.0 * np.maximum(count - 1, 0)).astype(int)
    substrate = np.array([
        float(z[pick[k]]) if count[k] else cell.substrate_z for k, cell in enumerate(tray.cells)
    ])
    half_sub = np.array([_half_section(c, substrate[k]) for k, c in enumerate(tray.cells)])
    rim_z = max((float(np.max(q.vertices[:, 2])) for q in tray.parts_of("wall")), default=0.0)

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
    unseen = _unseen_cells(camera, tray, substrate, cfg)

    # Grid quads with an obstacle corner, two triangles each, grouped by the cell of corner 0.
    hb, wb = pooled.shape
    idx = np.arange(hb * wb).reshape(hb, wb)
    a, b, c, e = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    ob = obstacle.ravel()
    keep = ob[a] | ob[b] | ob[c] | ob[e]
    a, b, c, e = a[keep], b[keep], c[keep], e[keep]
    owner = flat.ravel()[a]
    verts_all = p.reshape(-1, 3)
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
        sel = owner == k
        quads = np.stack([a[sel], b[sel], c[sel], e[sel]], axis=1)
        used, inverse = np.unique(quads, return_inverse=True)
        q = inverse.reshape(-1, 4).astype(np.int32)
        faces = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
        verts = verts_all[used]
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
