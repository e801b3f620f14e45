"""Plug-tray standards as data: the six common layouts on a 540 x 280 mm sheet.

All lengths are metres, in the tray frame T (planning.frames): origin at the centre of the top
rim, x along the long side (columns), y along the short side (rows), z up; cell (0, 0) at the
-x, -y corner. A cell is a tapered square cup: its inner side is `top_opening` at the rim
(z = 0) and shrinks linearly with depth at the wall taper `taper_deg` down to `bottom` at
z = -depth. The sheet (wall) thickness is `sheet`.

Numbers follow the approximate standards of DESIGN.md. The bottom side is derived from the top
opening, the depth and the taper (8-11 degrees) so that the three agree; for the 50- and 72-cell
trays the table's "bottom ~22 / ~20 mm" would need 11-15 degrees, and the taper range wins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planning.world_model import section_half_sides

TRAY_TYPES = (32, 50, 72, 128, 200, 288)
"""The supported tray types (number of cells)."""


@dataclass(frozen=True)
class TrayStandard:
    """One tray layout, metres (degrees only in `taper_deg`).

    cells: number of cells; rows, cols: grid (rows along y, cols along x); pitch: (2,) cell
    pitch along x (between columns) and y (between rows); top_opening: inner side of the square
    opening at the rim; bottom: inner side at the bottom; depth: rim to bottom; sheet: wall
    thickness; taper_deg: wall angle from the vertical; length, width: the sheet's outer size
    along x and y.
    """

    cells: int
    rows: int
    cols: int
    pitch: np.ndarray = field(repr=False)
    top_opening: float
    bottom: float
    depth: float
    sheet: float
    taper_deg: float
    length: float = 0.54
    width: float = 0.28

    @property
    def taper(self) -> float:
        """Wall angle from the vertical, radians."""
        return math.radians(self.taper_deg)

    def cell_centre(self, row: int, col: int) -> np.ndarray:
        """(2,) x, y of the centre of cell (row, col)'s opening, tray frame, metres."""
        if not (0 <= row < self.rows and 0 <= col < self.cols):
            raise ValueError(
                f"cell ({row}, {col}) is outside the {self.rows} x {self.cols} tray "
                f"(rows 0-{self.rows - 1}, cols 0-{self.cols - 1})"
            )
        return np.array(
            [
                (col - 0.5 * (self.cols - 1)) * self.pitch[0],
                (row - 0.5 * (self.rows - 1)) * self.pitch[1],
            ]
        )

    def inner_half_side(self, z: float) -> float:
        """Half the inner side of a cell at height z (m, tray frame; 0 at the rim, -depth at
        the bottom, clamped to that range; planning.world_model.section_half_sides)."""
        return float(section_half_sides(self.top_opening, self.bottom, self.depth, z))


def _standard(cells: int, rows: int, cols: int, top_mm: float, depth_mm: float,
              sheet_mm: float, taper_deg: float) -> TrayStandard:
    top = top_mm * 1e-3
    depth = depth_mm * 1e-3
    return TrayStandard(
        cells=cells,
        rows=rows,
        cols=cols,
        pitch=np.array([0.54 / cols, 0.28 / rows]),
        top_opening=top,
        bottom=top - 2.0 * depth * math.tan(math.radians(taper_deg)),
        depth=depth,
        sheet=sheet_mm * 1e-3,
        taper_deg=taper_deg,
    )


_STANDARDS = {
    32: _standard(32, 4, 8, 60.0, 55.0, 1.2, 10.0),
    50: _standard(50, 5, 10, 49.0, 50.0, 1.0, 11.0),
    72: _standard(72, 6, 12, 38.5, 46.0, 1.0, 11.0),
    128: _standard(128, 8, 16, 30.0, 45.0, 0.8, 9.0),
    200: _standard(200, 10, 20, 24.0, 45.0, 0.7, 8.0),
    288: _standard(288, 12, 24, 20.0, 40.0, 0.6, 8.0),
}


def tray_standard(cells: int) -> TrayStandard:
    """The standard of the tray with `cells` cells; ValueError listing the valid types."""
    if isinstance(cells, bool) or cells not in _STANDARDS:
        raise ValueError(
            f"unknown tray type {cells!r}; valid tray types: {', '.join(map(str, TRAY_TYPES))}"
        )
    return _STANDARDS[cells]
