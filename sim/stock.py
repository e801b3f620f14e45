"""The seedling stock of each tray standard: the plants a nursery raises in that cell size.

Growers sow denser trays for younger, smaller transplants: a plug's root volume (and so the
days a seedling can stay in it) shrinks with the cell, and the leaves of a crowded tray must
not cover the neighbours' cells. The 128-cell stock is the paper's (Yuan et al. 2025: chili
pepper at the cotyledon stage, crown 40-70 mm high, cotyledons 15-25 mm), and the larger cells
(32-72) are given the same plants: they fit them with room to spare (raising older plants with
true leaves in them is the grower's choice, which a scenario can make). The 200- and 288-cell
stocks are the same plants sown and transplanted earlier: every length scaled a little below
the cell pitch (27 and 22.5 mm against the 128-cell tray's 33.75 mm: 0.8 and 0.67 of it; the
stock 0.75 and 0.6), a thinner hypocotyl, no true leaves yet, and straighter stems (a young
hypocotyl in a narrow cell leans less: a 10 degree lean moves a 42 mm crown 7 mm, a third of a
288-cell opening). The measured consequence (the truth verifier on the oracle's grasps, seeds
no development used): docs/results.md, "Tray standards".

`WorldConfig` leaves each of these fields None by default, meaning "the standard's"; a scenario
may set any of them, and `stock_warnings` names a field whose value cannot fit the tray.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from sim.trays import TRAY_TYPES, tray_standard

Range = tuple[float, float]


@dataclass(frozen=True)
class Stock:
    """One standard's seedlings (m, rad; ranges are uniform (low, high))."""

    stem_height_range: Range  # crown height above the substrate
    stem_diameter_range: Range  # hypocotyl diameter
    stem_tilt_max: float  # largest stem tilt from the vertical
    cotyledon_length_range: Range  # cotyledon length incl. petiole
    cotyledon_width_range: Range  # cotyledon width at its widest
    bud_diameter_range: Range  # heart bud diameter
    true_leaf_probability: float  # probability of 1-2 true leaves
    true_leaf_length_range: Range  # true leaf length


STOCK_FIELDS = tuple(f.name for f in fields(Stock))
"""The WorldConfig fields that default to the tray standard's stock."""

_PAPER = Stock(
    stem_height_range=(0.040, 0.070),
    stem_diameter_range=(0.0015, 0.0025),
    stem_tilt_max=math.radians(10.0),
    cotyledon_length_range=(0.015, 0.025),
    cotyledon_width_range=(0.005, 0.008),
    bud_diameter_range=(0.002, 0.004),
    true_leaf_probability=0.05,
    true_leaf_length_range=(0.015, 0.030),
)


def _younger(scale: float, stem_diameter: Range) -> Stock:
    """The paper's stock sown later: lengths times `scale`, no true leaves, 5 degrees of lean."""

    def s(r: Range) -> Range:
        return (round(r[0] * scale, 5), round(r[1] * scale, 5))

    return Stock(
        stem_height_range=s(_PAPER.stem_height_range),
        stem_diameter_range=stem_diameter,
        stem_tilt_max=math.radians(5.0),
        cotyledon_length_range=s(_PAPER.cotyledon_length_range),
        cotyledon_width_range=s(_PAPER.cotyledon_width_range),
        bud_diameter_range=s(_PAPER.bud_diameter_range),
        true_leaf_probability=0.0,
        true_leaf_length_range=s(_PAPER.true_leaf_length_range),
    )


STOCKS = {
    32: _PAPER,
    50: _PAPER,
    72: _PAPER,
    128: _PAPER,
    200: _younger(0.75, (0.0013, 0.0022)),
    288: _younger(0.6, (0.0012, 0.0020)),
}
"""The default stock of each tray standard (cells -> Stock)."""


def stock_of(tray_type: int) -> Stock:
    """The default stock of the `tray_type`-cell standard; ValueError listing the valid types."""
    if tray_type not in STOCKS:
        raise ValueError(f"unknown tray type {tray_type!r}; valid tray types: "
                         f"{', '.join(map(str, TRAY_TYPES))}")
    return STOCKS[tray_type]


def stock_warnings(config) -> list[str]:
    """One line for each stock field of a resolved WorldConfig whose value cannot fit its tray:
    cotyledons longer than the cell opening (they cover the neighbours' cells, where no finger
    placement stays free), a stem too thick for the opening the cell leaves the fingers at the
    tips, a crown leaning out of its cell."""
    tray = tray_standard(config.tray_type)
    out = []
    name = f"{config.tray_type}-cell tray"
    cot = config.cotyledon_length_range[1]
    if cot > tray.top_opening:
        out.append(f"world.cotyledon_length_range: cotyledons up to {1e3 * cot:.0f} mm are longer "
                   f"than the {name}'s {1e3 * tray.top_opening:.0f} mm cells; they cover the "
                   f"neighbours' cells (the standard's stock: up to "
                   f"{1e3 * stock_of(config.tray_type).cotyledon_length_range[1]:.0f} mm)")
    lean = config.stem_height_range[1] * math.tan(config.stem_tilt_max)
    if lean > 0.5 * tray.top_opening:
        out.append(f"world.stem_tilt_max: a {math.degrees(config.stem_tilt_max):.0f} degree lean "
                   f"moves the tallest crown {1e3 * lean:.0f} mm, out of the {name}'s "
                   f"{1e3 * tray.top_opening:.0f} mm cell")
    from planning.gripper import gripper_geometry

    g = gripper_geometry()
    pick = config.pick
    z_tip = -config.substrate_depth_range[1] - pick.insertion_depth
    room = 2.0 * tray.inner_half_side(z_tip) - 2.0 * (g.finger_thickness + pick.wall_margin)
    stem = config.stem_diameter_range[1]
    if stem + 2.0 * pick.leaf_clearance > room:
        out.append(f"world.stem_diameter_range: a {1e3 * stem:.1f} mm stem does not fit between "
                   f"the blades where the {name}'s cells leave them {1e3 * room:.1f} mm at the "
                   f"tips (pick.insertion_depth {1e3 * pick.insertion_depth:.0f} mm)")
    return out


def describe(config) -> str:
    """One line: the stock of a resolved WorldConfig and the fingers' depth in its plugs."""
    mm = 1e3

    def r(v: Range) -> str:
        return f"{mm * v[0]:g}-{mm * v[1]:g}"

    default = all(getattr(config, f) == getattr(stock_of(config.tray_type), f)
                  for f in STOCK_FIELDS)
    depth = config.pick.insertion_depth
    return (f"stock ({'the ' + str(config.tray_type) + '-cell standard' if default else 'custom'})"
            f": crown {r(config.stem_height_range)} mm, stem {r(config.stem_diameter_range)} mm, "
            f"cotyledons {r(config.cotyledon_length_range)} x {r(config.cotyledon_width_range)} "
            f"mm, true leaves {100 * config.true_leaf_probability:g} %, lean <= "
            f"{math.degrees(config.stem_tilt_max):.0f} deg; fingers {mm * depth:g} mm into the "
            f"soil")
