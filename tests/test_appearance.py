"""Appearance randomisation: each tray's plastic, substrate and leaf colours drawn from its seed,
the same for the same seed, other for others, and never a change to what grows or its labels."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim.appearance import PLASTICS, drawn_appearance
from sim.camera import camera_model
from sim.dataset import DatasetSpec, label_tray, tray_seed
from sim.world import grow_tray
from sim.world_config import WorldConfig, world_config_from_dict

FIXED = WorldConfig(tray_type=32)
RANDOM = dataclasses.replace(FIXED, appearance="random")


def test_each_seed_draws_its_own_colours_and_the_same_seed_the_same():
    drawn = [grow_tray(RANDOM, seed).config for seed in range(12)]
    trays = {c.tray_rgba for c in drawn}
    assert len(trays) == 12  # every tray its own plastic (the brightness is drawn too)
    plastics = {min(PLASTICS, key=lambda p: np.abs(np.subtract(c.tray_rgba[:3],
                                                                PLASTICS[p])).sum())
                for c in drawn}
    assert plastics == set(PLASTICS)  # black, white and grey trays among twelve
    assert len({c.substrate_rgba for c in drawn}) == 12
    assert len({c.leaf_rgba for c in drawn}) == 12
    assert grow_tray(RANDOM, 3).config == drawn[3]
    assert grow_tray(FIXED, 3).config.tray_rgba == FIXED.tray_rgba  # fixed: the config's
    assert drawn_appearance(FIXED, 3) is FIXED


def test_appearance_changes_no_geometry_and_no_label():
    seed = tray_seed(7, 0)
    fixed, random = grow_tray(FIXED, seed), grow_tray(RANDOM, seed)
    assert fixed.config.tray_rgba != random.config.tray_rgba
    parts = [(p.name, p.vertices) for p in fixed.world_model().parts]
    assert parts and len(parts) == len(random.world_model().parts)
    for (name, v), p in zip(parts, random.world_model().parts, strict=True):
        assert name == p.name and np.array_equal(v, p.vertices)
    camera = camera_model()
    labels = [label_tray(DatasetSpec(seed=7, world=w, view="top"), 0, camera)
              for w in (FIXED, RANDOM)]
    assert [f[:3] for f in labels[0]] == [f[:3] for f in labels[1]]  # the same npz bytes


def test_appearance_is_a_world_key_with_one_line_refusals():
    assert world_config_from_dict({"appearance": "random"}).appearance == "random"
    with pytest.raises(ValueError, match="appearance: must be one of fixed, random"):
        world_config_from_dict({"appearance": "glossy"})
