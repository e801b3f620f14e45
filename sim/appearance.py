"""A tray's appearance drawn from its seed: the plastic, the substrate and the leaves' colours.

WorldConfig.appearance "fixed" draws every tray in the config's own colours; "random" (training
with appearance randomisation, so that the network does not learn one tray's look) gives each
tray its own, a pure function of its seed drawn from a stream of its own (APPEARANCE_STREAM),
apart from the streams the cells grow from: the geometry, and so every label, is the same
whatever the appearance.

Per tray: the plastic one of PLASTICS (black, white or grey, equally likely), its brightness
times U(0.85, 1.15); the substrate between SUBSTRATES (wet peat to light coir); the leaves'
mean colour between LEAVES (dark green to yellow-green) with the stem and bud moved by the same
factors, and their variation between plants (colour_variation) in COLOUR_VARIATION.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

APPEARANCES = ("fixed", "random")

APPEARANCE_STREAM = 0xA77EA1
"""The second entry of the appearance generator's seed (seed, APPEARANCE_STREAM): the cells grow
from (seed, row, col) (sim.world.grow_cell), so the draws share nothing with theirs."""

PLASTICS = {"black": (0.07, 0.07, 0.08), "white": (0.92, 0.92, 0.90),
            "grey": (0.45, 0.45, 0.47)}
"""Tray plastic colours (linear RGB) of the random appearance."""

SUBSTRATES = ((0.20, 0.15, 0.10), (0.52, 0.42, 0.30))
"""The substrate's colour range (linear RGB): wet peat to light coir."""

LEAVES = ((0.18, 0.46, 0.14), (0.42, 0.56, 0.14))
"""The leaves' mean colour range (linear RGB): dark green to yellow-green."""

COLOUR_VARIATION = (0.05, 0.14)
"""The range of the relative colour variation between the plants of one tray."""


def drawn_appearance(config, seed: int):
    """`config` (a sim.world_config.WorldConfig) with the colours tray `seed` is drawn in: its
    own for appearance "fixed", else those the module docstring describes."""
    if config.appearance == "fixed":
        return config
    rng = np.random.default_rng((int(seed), APPEARANCE_STREAM))
    plastic = np.array(PLASTICS[list(PLASTICS)[rng.integers(len(PLASTICS))]])
    plastic = np.clip(plastic * rng.uniform(0.85, 1.15), 0.0, 1.0)
    substrate = _between(SUBSTRATES, rng.uniform())
    leaf = _between(LEAVES, rng.uniform())
    factor = leaf / np.array(config.leaf_rgba[:3])
    return replace(config, tray_rgba=_rgba(plastic), substrate_rgba=_rgba(substrate),
                   leaf_rgba=_rgba(leaf),
                   stem_rgba=_rgba(np.array(config.stem_rgba[:3]) * factor),
                   bud_rgba=_rgba(np.array(config.bud_rgba[:3]) * factor),
                   colour_variation=float(rng.uniform(*COLOUR_VARIATION)))


def _between(ends, t: float) -> np.ndarray:
    lo, hi = (np.asarray(e, dtype=float) for e in ends)
    return lo + t * (hi - lo)


def _rgba(rgb: np.ndarray) -> tuple[float, float, float, float]:
    r, g, b = np.clip(rgb, 0.0, 1.0)
    return (float(r), float(g), float(b), 1.0)
