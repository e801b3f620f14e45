"""How a tray of seedlings is drawn: WorldConfig, the plain-data config sim.world grows from.

Every field has a default; the stock fields (sim.stock) and the pick contract's insertion depth
(planning.pick) left None are the tray standard's (`WorldConfig.resolved`). Tray frame T,
metres and radians; the tray sits in the world at X_WT (translation `p_WT`, no rotation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from planning import config as config_io
from planning.config import require
from planning.pick import PickContract
from sim.appearance import APPEARANCES
from sim.stock import STOCK_FIELDS, stock_of
from sim.trays import TRAY_TYPES, tray_standard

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
    appearance: str = "fixed"  # fixed: the colours above; random: each tray's own, drawn from
    #                            its seed (sim.appearance: plastic, substrate, leaves)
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
        require(self.appearance in APPEARANCES, "appearance",
                f"must be one of {', '.join(APPEARANCES)}, got {self.appearance!r}")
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
