"""The pick contract: what every pick keeps to, one number per idea.

The oracle's labels (sim.world / sim.labels), the verifier (planning.verifier), refinement
(planning.placement) and the motion (planning.motion) all read these numbers from one
`PickContract`, so that what is planned is what is checked and what is labelled. Metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from planning.config import require

INSERTION_DEPTHS = {32: 0.025, 50: 0.025, 72: 0.025, 128: 0.025, 200: 0.020, 288: 0.008}
"""The finger tips' depth below the substrate surface at the grip (m) by tray standard (cells),
where a contract leaves it to the standard. The 20 mm cells of a 288-cell tray taper to 8.8 mm
at the bottom: 25 mm into their soil the blades could open 5.8 mm at most and would close on
the bud and the petioles, so the fingers take the top of the (smaller, younger) plug there,
and a little less of the 200-cell tray's 24 mm cells (docs/results.md, "Tray standards")."""


@dataclass(frozen=True)
class PickContract:
    """The numbers a pick keeps to (metres, tray frame). `insertion_depth` None: the tray
    standard's (INSERTION_DEPTHS; `for_tray` resolves it)."""

    insertion_depth: float | None = None  # tips this far below the substrate surface at the grip
    leaf_clearance: float = 0.0005  # least distance from a finger blade to any leaf (and stem)
    wall_margin: float = 0.001  # least horizontal distance from a finger blade to a cell wall
    min_opening: float = 0.004  # smallest opening between the finger inner faces

    def __post_init__(self) -> None:
        for name in ("insertion_depth", "min_opening"):
            value = getattr(self, name)
            if value is None and name == "insertion_depth":
                continue
            require(math.isfinite(value) and value > 0.0, name, f"must be > 0 m, got {value}")
        for name in ("leaf_clearance", "wall_margin"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, name, f"must be >= 0 m, got {value}")

    def for_tray(self, tray_type: int) -> PickContract:
        """This contract with the insertion depth of the `tray_type`-cell standard where it
        leaves it to the standard (itself otherwise); a world of no listed standard (a
        hand-made one) takes the 128-cell standard's."""
        if self.insertion_depth is not None:
            return self
        return replace(self, insertion_depth=INSERTION_DEPTHS.get(tray_type, INSERTION_DEPTHS[128]))
