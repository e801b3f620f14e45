"""The simulated source tray: a plug tray of procedurally grown seedlings, as plain geometry.

`grow_tray(config, seed)` is a pure function: the same (config, seed) gives identical arrays.
Each cell draws from its own generator `np.random.default_rng((seed, row, col))`, so cells are
independent of each other and of the tray size. Everything is in the tray frame T (origin at the
centre of the top rim, x along the columns, y along the rows, z up; planning.frames), metres and
radians; the tray sits in the world at X_WT (translation `p_WT`, no rotation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planning.world_model import CellGeometry, MeshPart, WorldModel
from sim import meshes
from sim.appearance import drawn_appearance
from sim.seedling import Seedling, grow_seedling
from sim.trays import TrayStandard, tray_standard
from sim.world_config import WorldConfig, X_WT_of


@dataclass(frozen=True)
class CellContents:
    """Everything grown in one cell: the substrate height, the seedling (None when empty) and
    the cell's own meshes (wall, plug, substrate), tray frame, metres."""

    row: int
    col: int
    substrate_z: float
    seedling: Seedling | None
    parts: tuple[MeshPart, ...]


def _rect_loop(centre: np.ndarray, half: np.ndarray, z: float) -> np.ndarray:
    cx, cy = float(centre[0]), float(centre[1])
    hx, hy = float(half[0]), float(half[1])
    return np.array([[cx - hx, cy - hy, z], [cx + hx, cy - hy, z],
                     [cx + hx, cy + hy, z], [cx - hx, cy + hy, z]])


def _wall_mesh(tray: TrayStandard, centre: np.ndarray) -> meshes.Mesh:
    """The sheet around one cell: the tapered cup wall (real thickness) and the flat deck
    between this opening and the pitch boundary, as two closed solids."""
    out = tray.sheet / math.cos(tray.taper)  # horizontal wall thickness of the tilted sheet
    top, bottom = 0.5 * tray.top_opening, 0.5 * tray.bottom
    cup = meshes.loft_ring([
        meshes.square_loop(centre, top, 0.0),
        meshes.square_loop(centre, bottom, -tray.depth),
        meshes.square_loop(centre, bottom + out, -tray.depth),
        meshes.square_loop(centre, top + out, 0.0),
    ])
    half_pitch = 0.5 * np.asarray(tray.pitch)
    deck = meshes.loft_ring([
        meshes.square_loop(centre, top, 0.0),
        meshes.square_loop(centre, top, -tray.sheet),
        _rect_loop(centre, half_pitch, -tray.sheet),
        _rect_loop(centre, half_pitch, 0.0),
    ])
    return meshes.merge([cup, deck])


def _stem_base(rng: np.random.Generator, config: WorldConfig, centre: np.ndarray,
               half: float) -> np.ndarray:
    """(2,) stem base xy: a normal offset from the cell centre, or for an edge seedling a
    point a few mm from a random wall; `half` is the inner half-side at the substrate."""
    limit = half - config.edge_wall_distance_range[1]
    offset = np.clip(rng.normal(0.0, config.stem_offset_sigma, 2), -limit, limit)
    if rng.uniform() < config.edge_seedling_fraction:
        axis = int(rng.integers(2))
        sign = 1.0 if rng.uniform() < 0.5 else -1.0
        lo, hi = config.edge_wall_distance_range
        offset[axis] = sign * (half - float(rng.uniform(lo, hi)))
    return centre + offset


def grow_cell(config: WorldConfig, tray: TrayStandard, seed: int, row: int, col: int
              ) -> CellContents:
    """One cell of the tray (a pure function of config, seed, row and col)."""
    rng = np.random.default_rng((seed, row, col))
    centre = tray.cell_centre(row, col)
    name = f"r{row}c{col}"
    lo, hi = config.substrate_depth_range
    substrate_z = -float(rng.uniform(lo, hi))
    half_s = tray.inner_half_side(substrate_z)
    soil = config.substrate_rgba
    inset = 1e-4  # keep the plug's faces off the wall's so renderers do not z-fight
    plug = meshes.frustum(
        meshes.square_loop(centre, 0.5 * tray.bottom - inset, -tray.depth + inset),
        meshes.square_loop(centre, half_s - inset, substrate_z),
    )
    n = 5
    g = np.linspace(-(half_s - inset), half_s - inset, n)
    surface = np.empty((n, n, 3))
    surface[..., 0] = centre[0] + g[:, None]
    surface[..., 1] = centre[1] + g[None, :]
    # Loose peat: small bumps, never below the plug's flat top so the surface is what shows.
    bumps = rng.uniform(0.0, 4e-4, (n, n))
    bumps[[0, -1], :] = 0.0
    bumps[:, [0, -1]] = 0.0
    surface[..., 2] = substrate_z + bumps
    parts = [
        MeshPart("wall", f"{name}/wall", (row, col), *_wall_mesh(tray, centre), config.tray_rgba),
        MeshPart("plug", f"{name}/plug", (row, col), *plug,
                 (0.8 * soil[0], 0.8 * soil[1], 0.8 * soil[2], soil[3])),
        MeshPart("substrate", f"{name}/substrate", (row, col), *meshes.grid_surface(surface),
                 soil),
    ]
    seedling = None
    if rng.uniform() >= config.empty_fraction:
        base = _stem_base(rng, config, centre, half_s)
        seedling = grow_seedling(rng, config, np.array([base[0], base[1], substrate_z]))
        parts += [
            MeshPart(p.kind, f"{name}/{p.suffix}", (row, col), p.vertices, p.faces, p.rgba)
            for p in seedling.parts
        ]
    return CellContents(row, col, substrate_z, seedling, tuple(parts))


class TrayWorld:
    """A grown tray: the cells' contents and their ground-truth geometry, tray frame, metres.

    A pure function of (config, seed). `world_model()` gives the plain-data WorldModel that
    planning consumes; sim.labels gives its ground-truth grasps (the oracle)."""

    def __init__(self, config: WorldConfig, seed: int) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        # the stock and the pick of its standard where left open, the colours of its appearance
        config = drawn_appearance(config.resolved(), seed)
        self.config = config
        self.seed = int(seed)
        self.tray = tray_standard(config.tray_type)
        self.cells = tuple(
            grow_cell(config, self.tray, self.seed, r, c)
            for r in range(self.tray.rows)
            for c in range(self.tray.cols)
        )
        self._world_model: WorldModel | None = None
        self._triangles: dict[tuple[int, int], np.ndarray] = {}

    @property
    def X_WT(self) -> np.ndarray:
        """Pose of the tray frame in the world, 4 x 4 homogeneous matrix."""
        return X_WT_of(self.config)

    def contents(self, row: int, col: int) -> CellContents:
        """What grows in cell (row, col); ValueError for a cell outside the tray."""
        self.tray.cell_centre(row, col)  # validates the indices
        return self.cells[row * self.tray.cols + col]

    def seedling(self, row: int, col: int) -> Seedling | None:
        return self.contents(row, col).seedling

    def leaf_and_stem_triangles(self, row: int, col: int) -> np.ndarray:
        """(n, 3, 3) every leaf and stem triangle of the seedling in (row, col) (tray frame,
        m; empty for an empty cell): what a finger must not touch."""
        key = (row, col)
        if key not in self._triangles:
            parts = [p for p in self.contents(row, col).parts if p.kind in ("leaf", "stem")]
            self._triangles[key] = (
                np.concatenate([p.vertices[p.faces] for p in parts]) if parts
                else np.zeros((0, 3, 3))
            )
        return self._triangles[key]

    def neighbours(self, row: int, col: int) -> list[CellContents]:
        """The up to 8 cells around (row, col) (not the cell itself)."""
        out = []
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = row + dr, col + dc
                if (dr or dc) and 0 <= r < self.tray.rows and 0 <= c < self.tray.cols:
                    out.append(self.cells[r * self.tray.cols + c])
        return out

    def world_model(self) -> WorldModel:
        """The plain-data world for planning: every cell and every mesh part, tray frame."""
        if self._world_model is None:
            self._world_model = self._build_world_model()
        return self._world_model

    def _build_world_model(self) -> WorldModel:
        tray = self.tray
        cells = []
        parts: list[MeshPart] = []
        for cell in self.cells:
            s = cell.seedling
            cells.append(
                CellGeometry(
                    row=cell.row,
                    col=cell.col,
                    centre=tray.cell_centre(cell.row, cell.col),
                    opening=np.array([tray.top_opening, tray.top_opening]),
                    bottom=np.array([tray.bottom, tray.bottom]),
                    depth=tray.depth,
                    substrate_z=cell.substrate_z,
                    stem_base=None if s is None else s.stem_base.copy(),
                    leaf_axis=None if s is None else s.leaf_axis,
                    canopy_top_z=None if s is None else s.canopy_top_z,
                )
            )
            parts.extend(cell.parts)
        return WorldModel(
            tray_type=tray.cells,
            rows=tray.rows,
            cols=tray.cols,
            pitch=np.asarray(tray.pitch, dtype=float).copy(),
            cells=tuple(cells),
            parts=tuple(parts),
        )


def grow_tray(config: WorldConfig | None = None, seed: int = 0) -> TrayWorld:
    """Grow the tray of `config` (default WorldConfig()) from `seed` (a pure function)."""
    return TrayWorld(WorldConfig() if config is None else config, seed)
