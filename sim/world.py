"""The simulated source tray: a plug tray of procedurally grown seedlings, as plain geometry.

`grow_tray(config, seed)` is a pure function: the same (config, seed) gives identical arrays.
Each cell draws from its own generator `np.random.default_rng((seed, row, col))`, so cells are
independent of each other and of the tray size. Everything is in the tray frame T (origin at the
centre of the top rim, x along the columns, y along the rows, z up; planning.frames), metres and
radians; the tray sits in the world at X_WT (translation `p_WT`, no rotation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from planning import config as config_io
from planning.config import require
from planning.pick import PickContract
from planning.world_model import CellGeometry, MeshPart, WorldModel
from sim import meshes
from sim.seedling import Seedling, grow_seedling
from sim.stock import STOCK_FIELDS, stock_of
from sim.trays import TRAY_TYPES, TrayStandard, tray_standard

P_WT_DEFAULT = (0.0, 0.0, 0.05)
"""Position (m) of the source tray frame T in the world: the rim 50 mm above the table."""

X_WT_DEFAULT = np.array(
    [[1.0, 0.0, 0.0, P_WT_DEFAULT[0]],
     [0.0, 1.0, 0.0, P_WT_DEFAULT[1]],
     [0.0, 0.0, 1.0, P_WT_DEFAULT[2]],
     [0.0, 0.0, 0.0, 1.0]]
)
"""Default pose of the tray in the world as a 4 x 4 homogeneous matrix (no rotation)."""

Range = tuple[float, float]
RGBA = tuple[float, float, float, float]


@dataclass
class WorldConfig:
    """How a tray of seedlings is drawn. SI units (m, rad); ranges are (low, high) of uniform
    distributions unless the comment says otherwise."""

    tray_type: int = 128  # number of cells: 32, 50, 72, 128, 200 or 288
    p_WT: tuple[float, float, float] = P_WT_DEFAULT  # tray frame origin in the world (m)
    empty_fraction: float = 0.05  # probability that a cell has no seedling (germination 95%)
    substrate_depth_range: Range = (0.003, 0.006)  # substrate surface below the rim (m)
    # The stock (sim.stock): None is the tray standard's (sim.stock.STOCKS).
    stem_height_range: Range | None = None  # crown height above the substrate (m)
    stem_diameter_range: Range | None = None  # hypocotyl diameter (m)
    stem_tilt_max: float | None = None  # largest stem tilt from the vertical (rad)
    stem_tilt_exponent: float = 1.5  # tilt = max * U^exponent: >1 makes small tilts commoner
    stem_bow_max: float = 0.0015  # largest sideways bow of the stem at mid-height (m)
    stem_offset_sigma: float = 0.002  # std of the stem base offset from the centre, per axis (m)
    edge_seedling_fraction: float = 0.08  # fraction of seedlings placed close to a wall
    edge_wall_distance_range: Range = (0.002, 0.004)  # their stem base to wall at the substrate (m)
    cotyledon_length_range: Range | None = None  # cotyledon length incl. petiole (m)
    cotyledon_width_range: Range | None = None  # cotyledon width at its widest (m)
    cotyledon_opposite_jitter: float = math.radians(6.0)  # std of each cotyledon's yaw (rad)
    cotyledon_elevation_range: Range = (0.15, 0.6)  # midrib angle above horizontal at base (rad)
    cotyledon_droop_range: Range = (0.3, 1.0)  # fall of the midrib angle from base to tip (rad)
    cotyledon_curl_range: Range = (-0.2, 0.5)  # edge rise / half-width (negative: edges down)
    cotyledon_petiole_range: Range = (0.18, 0.28)  # fraction of the length that is petiole
    bud_diameter_range: Range | None = None  # heart bud diameter (m)
    true_leaf_probability: float | None = None  # probability of 1-2 true leaves (older stock)
    true_leaf_length_range: Range | None = None  # true leaf length (m)
    true_leaf_width_ratio_range: Range = (0.4, 0.55)  # true leaf width / length
    true_leaf_elevation_range: Range = (0.5, 0.9)  # true leaves stand more upright (rad)
    leaf_thickness: float = 0.0003  # leaf blade thickness (m)
    colour_variation: float = 0.08  # relative std of each RGB channel between plants
    leaf_rgba: RGBA = (0.24, 0.52, 0.16, 1.0)  # mean cotyledon / leaf colour
    stem_rgba: RGBA = (0.42, 0.50, 0.24, 1.0)  # mean hypocotyl colour
    bud_rgba: RGBA = (0.34, 0.60, 0.20, 1.0)  # mean heart bud colour
    substrate_rgba: RGBA = (0.30, 0.22, 0.15, 1.0)  # peat substrate colour
    tray_rgba: RGBA = (0.07, 0.07, 0.08, 1.0)  # black tray plastic
    pick: PickContract = field(default_factory=PickContract)  # the oracle's grasps keep to it
    # (insertion_depth None: the standard's, planning.pick.INSERTION_DEPTHS)
    label_region_radius: float = 0.0015  # labels: graspable region around the oracle point (m)

    def __post_init__(self) -> None:
        require(
            self.tray_type in TRAY_TYPES, "tray_type",
            f"must be one of {', '.join(map(str, TRAY_TYPES))}, got {self.tray_type}",
        )
        if not self.is_resolved():
            self.resolved()  # validates the values the tray will be grown with
            return
        require(
            len(self.p_WT) == 3 and all(math.isfinite(float(v)) for v in self.p_WT),
            "p_WT", f"must be 3 finite numbers, got {self.p_WT}",
        )
        for name in ("empty_fraction", "edge_seedling_fraction", "true_leaf_probability"):
            value = getattr(self, name)
            require(0.0 <= value <= 1.0, name, f"must be a probability in [0, 1], got {value}")
        for name in ("stem_tilt_max", "stem_bow_max", "stem_offset_sigma",
                     "cotyledon_opposite_jitter", "colour_variation"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, name, f"must be >= 0, got {value}")
        for name in ("stem_tilt_exponent", "leaf_thickness", "label_region_radius"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0.0, name, f"must be > 0, got {value}")
        require(self.stem_tilt_max < math.radians(45.0), "stem_tilt_max",
                f"must be below 45 degrees (0.785 rad), got {self.stem_tilt_max}")
        positive_ranges = ("substrate_depth_range", "stem_height_range", "stem_diameter_range",
                           "edge_wall_distance_range", "cotyledon_length_range",
                           "cotyledon_width_range", "bud_diameter_range",
                           "true_leaf_length_range", "true_leaf_width_ratio_range")
        signed_ranges = ("cotyledon_elevation_range", "cotyledon_droop_range",
                         "cotyledon_curl_range", "true_leaf_elevation_range")
        for name in positive_ranges + signed_ranges + ("cotyledon_petiole_range",):
            lo, hi = getattr(self, name)
            require(math.isfinite(lo) and math.isfinite(hi) and lo <= hi, name,
                    f"must be (low, high) with low <= high, got {(lo, hi)}")
            if name in positive_ranges:
                require(lo > 0.0, name, f"must be positive, got {(lo, hi)}")
        lo, hi = self.cotyledon_petiole_range
        require(0.0 <= lo and hi < 0.6, "cotyledon_petiole_range",
                f"must lie in [0, 0.6), got {(lo, hi)}")
        for name in ("cotyledon_elevation_range", "true_leaf_elevation_range"):
            lo, hi = getattr(self, name)
            require(-0.5 * math.pi < lo and hi < 0.5 * math.pi, name,
                    f"must lie within (-pi/2, pi/2), got {(lo, hi)}")
        for name in ("leaf_rgba", "stem_rgba", "bud_rgba", "substrate_rgba", "tray_rgba"):
            rgba = getattr(self, name)
            require(len(rgba) == 4 and all(0.0 <= c <= 1.0 for c in rgba), name,
                    f"must be 4 components in [0, 1], got {rgba}")
        tray = tray_standard(self.tray_type)
        require(self.substrate_depth_range[1] < 0.5 * tray.depth, "substrate_depth_range",
                f"must stay above half the cell depth ({0.5 * tray.depth:.4f} m), "
                f"got {self.substrate_depth_range}")
        half = tray.inner_half_side(-self.substrate_depth_range[1])
        lo, hi = self.edge_wall_distance_range
        require(0.5 * self.stem_diameter_range[1] < lo and hi < 0.5 * half,
                "edge_wall_distance_range",
                f"must lie between the largest stem radius ({0.5 * self.stem_diameter_range[1]} m)"
                f" and half the cell's half-side ({0.5 * half:.4f} m for a {self.tray_type}-cell"
                f" tray), got {self.edge_wall_distance_range}")

    def is_resolved(self) -> bool:
        """Whether every stock field and the pick's insertion depth are set."""
        return (all(getattr(self, f) is not None for f in STOCK_FIELDS)
                and self.pick.insertion_depth is not None)

    def resolved(self) -> WorldConfig:
        """This config with the stock fields left None and the pick's insertion depth set to
        the tray standard's (sim.stock, planning.pick); itself when nothing is left."""
        if self.is_resolved():
            return self
        stock = stock_of(self.tray_type)
        given = {f: getattr(self, f) for f in STOCK_FIELDS}
        return replace(self, **{f: getattr(stock, f) if v is None else v
                                for f, v in given.items()},
                       pick=self.pick.for_tray(self.tray_type))

    def to_dict(self) -> dict:
        """Plain YAML/JSON-ready dict (tuples become lists); world_config_from_dict inverts it."""
        return config_io.to_dict(self)


def world_config_from_dict(d: dict | None) -> WorldConfig:
    """A WorldConfig from a mapping (missing keys keep defaults); ValueError "field: message"
    for an unknown key, a wrong type or an impossible value."""
    return config_io.from_dict(WorldConfig, d)


def X_WT_of(config: WorldConfig) -> np.ndarray:
    """The tray pose in the world of `config` as a 4 x 4 homogeneous matrix."""
    X = np.eye(4)
    X[:3, 3] = config.p_WT
    return X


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
    planning consumes; `oracle_grasp` / `oracle_candidates` give the ground-truth grasps that
    follow the paper's labelling principles (sim.labels)."""

    def __init__(self, config: WorldConfig, seed: int) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        config = config.resolved()  # the stock and the pick of its standard where left open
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
        self._oracle: dict[tuple[int, int], tuple[float, float, float, float] | None] = {}
        self._candidates: dict[tuple[int, int], list[tuple[float, float, float, float]]] = {}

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

    def oracle_candidates(self, row: int, col: int) -> list[tuple[float, float, float, float]]:
        """Ranked ground-truth grasps (x, y, phi, w) of a cell, tray frame, m / rad; empty list
        for an empty cell. [0] is the oracle grasp (sim.labels.oracle_candidates)."""
        from sim.labels import oracle_candidates

        key = (row, col)
        if key not in self._candidates:
            self._candidates[key] = oracle_candidates(self, row, col)
        return list(self._candidates[key])

    def oracle_grasp(self, row: int, col: int) -> tuple[float, float, float, float] | None:
        """The ground-truth grasp (x, y, phi, w) of a cell (tray frame, m / rad), None when the
        cell is empty (sim.labels.oracle_grasp)."""
        from sim.labels import oracle_grasp

        key = (row, col)
        if key not in self._oracle:
            self._oracle[key] = oracle_grasp(self, row, col)
        return self._oracle[key]


def grow_tray(config: WorldConfig | None = None, seed: int = 0) -> TrayWorld:
    """Grow the tray of `config` (default WorldConfig()) from `seed` (a pure function)."""
    return TrayWorld(WorldConfig() if config is None else config, seed)
