"""The world model: plain data that `sim` produces and `planning` consumes (no Drake, no torch).

Everything is in the tray frame T (planning.frames), in metres. A world model is either the
ground truth of a simulated tray (sim.world.TrayWorld.world_model()) or one perceived from a depth
image (planning.verifier builds that one); the verifier treats both alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

PART_KINDS = ("leaf", "stem", "plug", "wall", "substrate")
"""leaf: cotyledons, true leaves and the heart bud (damage when touched); stem: the hypocotyl
(damage when touched or pinched); plug: the substrate plug of one cell (the fingers are meant to
enter it); wall: the tray's sheet (a collision, not damage); substrate: the visible top surface."""


@dataclass(frozen=True)
class MeshPart:
    """One triangle mesh of the world, in the tray frame.

    kind: one of PART_KINDS; name: unique, e.g. "r3c5/cotyledon0"; cell: (row, col) of the cell
    the part belongs to (the seedling's own cell), or None for tray-wide parts such as the walls;
    vertices: (N, 3) float64 metres; faces: (M, 3) int32 vertex indices, counter-clockwise seen
    from outside; rgba: colour for rendering, components in [0, 1].
    """

    kind: str
    name: str
    cell: tuple[int, int] | None
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)

    def __post_init__(self) -> None:
        if self.kind not in PART_KINDS:
            raise ValueError(f"part kind {self.kind!r} is not one of {', '.join(PART_KINDS)}")


def section_half_sides(opening, bottom, depth, z):
    """Inner half-sides (m) of a tapered cell's section at height z (m, tray frame: 0 at the rim,
    -depth at the bottom, clamped to that range), from its inner sides at the rim (`opening`)
    and at the bottom (`bottom`); scalars, or arrays that broadcast ((n, 2) sides with (n, 1)
    depths and heights for n cells)."""
    depth = np.asarray(depth, dtype=float)
    safe = np.where(depth > 0, depth, 1.0)
    frac = np.where(depth > 0, np.clip(-np.asarray(z, dtype=float) / safe, 0.0, 1.0), 0.0)
    opening = np.asarray(opening, dtype=float)
    return 0.5 * (opening + (np.asarray(bottom, dtype=float) - opening) * frac)


@dataclass(frozen=True)
class CellGeometry:
    """One cell of the tray and what grows in it, tray frame, metres.

    centre: (2,) centre of the top opening; opening: (2,) inner side lengths of the top opening
    along x and y; bottom: (2,) inner side lengths at the bottom; depth: rim to bottom;
    substrate_z: height of the substrate surface (negative: below the rim);
    stem_base: (3,) where the stem leaves the substrate, None for an empty cell;
    leaf_axis: direction (radians, tray frame, in [0, pi)) of the line joining the cotyledon tips,
    None for an empty cell; canopy_top_z: highest point of the seedling, None for an empty cell.
    """

    row: int
    col: int
    centre: np.ndarray
    opening: np.ndarray
    bottom: np.ndarray
    depth: float
    substrate_z: float
    stem_base: np.ndarray | None = None
    leaf_axis: float | None = None
    canopy_top_z: float | None = None

    @property
    def empty(self) -> bool:
        return self.stem_base is None

    def half_sides(self, z: float) -> np.ndarray:
        """(2,) inner half-sides (m) along x and y of this cell's section at height z (m, tray
        frame; section_half_sides)."""
        return section_half_sides(self.opening, self.bottom, self.depth, z)


@dataclass(frozen=True)
class WorldModel:
    """A whole tray: its cells and every mesh part, tray frame, metres.

    tray_type: number of cells (32, 50, 72, 128, 200, 288); rows, cols: the grid (rows along y,
    cols along x, cell (0, 0) at the -x, -y corner); pitch: (2,) cell pitch along x and y.
    """

    tray_type: int
    rows: int
    cols: int
    pitch: np.ndarray
    cells: tuple[CellGeometry, ...]
    parts: tuple[MeshPart, ...] = field(default=())

    def cell(self, row: int, col: int) -> CellGeometry:
        if not (0 <= row < self.rows and 0 <= col < self.cols):
            raise ValueError(
                f"cell ({row}, {col}) is outside the {self.rows} x {self.cols} tray "
                f"(rows 0-{self.rows - 1}, cols 0-{self.cols - 1})"
            )
        return self.cells[row * self.cols + col]

    def parts_of(self, kind: str) -> list[MeshPart]:
        return [p for p in self.parts if p.kind == kind]

    def cell_under(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) integer arrays of the cells whose pitch rectangles hold the tray points
        xy (..., 2) m; points beyond the tray get indices outside 0..rows-1, 0..cols-1."""
        xy = np.asarray(xy, dtype=float)
        col = np.floor(xy[..., 0] / self.pitch[0] + 0.5 * self.cols)
        row = np.floor(xy[..., 1] / self.pitch[1] + 0.5 * self.rows)
        return row.astype(int), col.astype(int)


def known_tray(truth: WorldModel, substrate_z: float) -> WorldModel:
    """What a machine knows of a tray before it looks: the cells (centres, openings, bottoms,
    depths) and walls of `truth`, no plant, and every cell's soil at the nominal level
    `substrate_z` (m, tray frame; a depth model measures the real one and uses this only where
    it sees no soil)."""
    cells = tuple(replace(c, substrate_z=substrate_z, stem_base=None, leaf_axis=None,
                          canopy_top_z=None) for c in truth.cells)
    return replace(truth, cells=cells, parts=tuple(truth.parts_of("wall")))


def moved(world: WorldModel, X: np.ndarray) -> WorldModel:
    """`world` expressed in another frame: X (4, 4) is the pose of the world's frame in the new
    one, a turn about z and a shift (a tray's motion on its table). Every part's vertices,
    cell centres and stem bases move with it and leaf axes turn; the cells' openings stay
    axis-aligned (their sides turn by the yaw, a fraction of a millimetre over a cell for a
    degree: the walls themselves are parts and move exactly)."""
    X = np.asarray(X, dtype=float)
    if np.allclose(X, np.eye(4)):
        return world
    R, t = X[:3, :3], X[:3, 3]
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))

    def point(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        q = R @ np.pad(p, (0, 3 - len(p))) + t
        return q[:len(p)] if len(p) < 3 else q

    cells = tuple(replace(
        c, centre=point(c.centre),
        stem_base=None if c.stem_base is None else point(c.stem_base),
        leaf_axis=None if c.leaf_axis is None else float((c.leaf_axis + yaw) % np.pi))
        for c in world.cells)
    return replace(world, cells=cells, parts=moved_parts(world.parts, X))


def moved_parts(parts, X: np.ndarray) -> tuple[MeshPart, ...]:
    """The mesh parts with their vertices in another frame: X (4, 4) the pose of theirs in
    it."""
    X = np.asarray(X, dtype=float)
    return tuple(replace(p, vertices=np.asarray(p.vertices, dtype=float) @ X[:3, :3].T
                         + X[:3, 3]) for p in parts)
