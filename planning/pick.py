"""The pick contract: what every pick keeps to, one number per idea.

The oracle's labels (sim.world / sim.labels), the verifier (planning.verifier), refinement
(planning.placement) and the motion (planning.motion) all read these numbers from one
`PickContract`, so that what is planned is what is checked and what is labelled. Metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planning.config import require


@dataclass(frozen=True)
class PickContract:
    """The numbers a pick keeps to (metres, tray frame)."""

    insertion_depth: float = 0.025  # finger tips this far below the substrate surface at the grip
    leaf_clearance: float = 0.0005  # least distance from a finger blade to any leaf (and stem)
    wall_margin: float = 0.001  # least horizontal distance from a finger blade to a cell wall
    min_opening: float = 0.004  # smallest opening between the finger inner faces

    def __post_init__(self) -> None:
        for name in ("insertion_depth", "min_opening"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0.0, name, f"must be > 0 m, got {value}")
        for name in ("leaf_clearance", "wall_margin"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, name, f"must be >= 0 m, got {value}")
