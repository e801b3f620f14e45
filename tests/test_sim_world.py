"""The simulated plug-tray world: tray standards, config, determinism, geometry sanity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.world_model import PART_KINDS
from sim.labels import oracle_grasp
from sim.meshes import mesh_problems, signed_volume
from sim.trays import TRAY_TYPES, tray_standard
from sim.world import grow_tray
from sim.world_config import X_WT_DEFAULT, WorldConfig, world_config_from_dict


@pytest.fixture(scope="module")
def tray128():
    return grow_tray(WorldConfig(), seed=3)


@pytest.mark.parametrize("cells", TRAY_TYPES)
def test_tray_standards_fill_the_sheet_and_agree_with_their_taper(cells):
    t = tray_standard(cells)
    assert t.rows * t.cols == cells
    assert t.cols > t.rows  # columns run along the long side x
    assert t.pitch[0] * t.cols == pytest.approx(0.54)
    assert t.pitch[1] * t.rows == pytest.approx(0.28)
    assert 8.0 <= t.taper_deg <= 11.0
    assert 0.0006 <= t.sheet <= 0.0012
    assert t.bottom == pytest.approx(t.top_opening - 2 * t.depth * math.tan(t.taper))
    # The openings plus two sheets fit in the pitch: neighbouring cells do not overlap.
    assert t.top_opening + 2 * t.sheet < t.pitch.min()
    c00 = t.cell_centre(0, 0)
    assert c00[0] < 0 and c00[1] < 0
    assert t.cell_centre(t.rows - 1, t.cols - 1) == pytest.approx(-c00)
    assert t.inner_half_side(-t.depth) == pytest.approx(0.5 * t.bottom)
    with pytest.raises(ValueError, match="outside"):
        t.cell_centre(t.rows, 0)


def test_unknown_tray_type_lists_the_valid_ones():
    with pytest.raises(ValueError, match="32, 50, 72, 128, 200, 288"):
        tray_standard(100)
    with pytest.raises(ValueError, match="tray_type.*32, 50, 72, 128, 200, 288"):
        world_config_from_dict({"tray_type": 64})


@pytest.mark.parametrize(
    "data, field",
    [
        ({"empty_fraction": -0.1}, "empty_fraction"),
        ({"empty_fraction": 1.5}, "empty_fraction"),
        ({"stem_height_range": [0.07, 0.04]}, "stem_height_range"),
        ({"stem_diameter_range": [-0.001, 0.002]}, "stem_diameter_range"),
        ({"stem_tilt_max": -0.1}, "stem_tilt_max"),
        ({"leaf_thickness": 0.0}, "leaf_thickness"),
        ({"leaf_rgba": [0.2, 0.5, 1.4, 1.0]}, "leaf_rgba"),
        ({"substrate_depth_range": [0.003, 0.04]}, "substrate_depth_range"),
        ({"tray_type": "128"}, "tray_type"),
        ({"p_WT": [0.0, 0.0]}, "p_WT"),
        ({"stem_hieght_range": [0.04, 0.07]}, "stem_hieght_range"),
    ],
)
def test_bad_config_names_the_field(data, field):
    with pytest.raises(ValueError, match=f"^{field}: "):
        world_config_from_dict(data)


def test_config_round_trips_and_defaults_are_documented():
    cfg = world_config_from_dict({"tray_type": 32, "empty_fraction": 0.1})
    assert cfg.tray_type == 32 and cfg.empty_fraction == 0.1
    assert world_config_from_dict(cfg.to_dict()) == cfg
    assert world_config_from_dict(None) == WorldConfig()
    assert tuple(WorldConfig().p_WT) == tuple(X_WT_DEFAULT[:3, 3]) == (0.0, 0.0, 0.05)
    assert np.allclose(grow_tray(WorldConfig(p_WT=(0.1, 0.0, 0.02)), 0).X_WT[:3, 3],
                       [0.1, 0.0, 0.02])
    source = open(WorldConfig.__module__.replace(".", "/") + ".py").read()
    for name in WorldConfig.__dataclass_fields__:
        line = next(ln for ln in source.splitlines() if ln.strip().startswith(f"{name}:"))
        assert "#" in line, f"field {name} has no comment"


def test_seed_must_be_a_non_negative_integer():
    with pytest.raises(ValueError, match="seed"):
        grow_tray(WorldConfig(), -1)


def _arrays(world):
    wm = world.world_model()
    out = [np.concatenate([p.vertices.ravel() for p in wm.parts]),
           np.concatenate([p.faces.ravel() for p in wm.parts]).astype(float),
           np.array([c for p in wm.parts for c in p.rgba])]
    for cell in wm.cells:
        out.append(np.array([cell.substrate_z, cell.leaf_axis if cell.leaf_axis is not None
                             else -1.0]))
    return out


def test_same_seed_gives_identical_arrays_and_another_seed_differs():
    cfg = WorldConfig(tray_type=72)
    a, b, c = grow_tray(cfg, 11), grow_tray(cfg, 11), grow_tray(cfg, 12)
    assert all(np.array_equal(x, y) for x, y in zip(_arrays(a), _arrays(b), strict=True))
    assert [p.name for p in a.world_model().parts] == [p.name for p in b.world_model().parts]
    assert oracle_grasp(a, 2, 3) == oracle_grasp(b, 2, 3)
    assert not np.array_equal(_arrays(a)[0][:1000], _arrays(c)[0][:1000])


def test_cells_are_independent_of_each_other():
    # Each cell draws from its own generator: emptying other cells (a different empty
    # fraction) leaves every cell that grows a seedling in both worlds exactly the same.
    a = grow_tray(WorldConfig(tray_type=50, empty_fraction=0.0), 5)
    b = grow_tray(WorldConfig(tray_type=50, empty_fraction=0.5), 5)
    same = 0
    for ca, cb in zip(a.cells, b.cells, strict=True):
        assert ca.substrate_z == cb.substrate_z
        if cb.seedling is not None:
            same += 1
            assert all(np.array_equal(p.vertices, q.vertices)
                       for p, q in zip(ca.parts, cb.parts, strict=True))
    assert 10 < same < 40


def test_world_model_parts_are_valid_meshes(tray128):
    wm = tray128.world_model()
    names = [p.name for p in wm.parts]
    assert len(set(names)) == len(names)
    kinds = {p.kind for p in wm.parts}
    assert kinds == set(PART_KINDS)
    for p in wm.parts:
        problems = mesh_problems(p.vertices, p.faces, closed=p.kind != "substrate")
        assert not problems, f"{p.name}: {problems}"
        assert p.cell is not None and p.name.startswith(f"r{p.cell[0]}c{p.cell[1]}/")
        assert all(0.0 <= c <= 1.0 for c in p.rgba)
    leaf_names = {p.name.split("/")[1] for p in wm.parts_of("leaf")}
    assert {"cotyledon0", "cotyledon1", "bud"} <= leaf_names
    # Leaves are thin solids: positive volume, about leaf_thickness times their area.
    cot = next(p for p in wm.parts if p.name.endswith("cotyledon0"))
    area = 0.5 * np.abs(np.cross(cot.vertices[cot.faces[:, 1]] - cot.vertices[cot.faces[:, 0]],
                                 cot.vertices[cot.faces[:, 2]] - cot.vertices[cot.faces[:, 0]])
                        )[:, 2].sum()
    assert signed_volume(cot.vertices, cot.faces) == pytest.approx(
        0.5 * area * tray128.config.leaf_thickness, rel=0.2)


def test_walls_have_the_sheet_thickness_and_taper(tray128):
    t = tray128.tray
    wall = next(p for p in tray128.world_model().parts if p.name == "r0c0/wall")
    centre = t.cell_centre(0, 0)
    v = wall.vertices
    # Inner faces of the cup: the smallest |x - cx| at the rim and at the bottom.
    rim = v[np.isclose(v[:, 2], 0.0)]
    foot = v[np.isclose(v[:, 2], -t.depth)]
    assert np.abs(rim[:, 0] - centre[0]).min() == pytest.approx(0.5 * t.top_opening)
    assert np.abs(foot[:, 0] - centre[0]).min() == pytest.approx(0.5 * t.bottom)
    outer_foot = np.abs(foot[:, 0] - centre[0]).max()
    assert (outer_foot - 0.5 * t.bottom) * math.cos(t.taper) == pytest.approx(t.sheet)


def test_empty_cells_follow_the_empty_fraction():
    empty = total = 0
    for seed in range(3):
        wm = grow_tray(WorldConfig(), seed).world_model()
        empty += sum(c.empty for c in wm.cells)
        total += len(wm.cells)
    assert 0.02 < empty / total < 0.09  # 5% of 384 cells: binomial sd ~1.1%
    none = grow_tray(WorldConfig(tray_type=32, empty_fraction=1.0), 0).world_model()
    assert all(c.empty for c in none.cells) and not none.parts_of("leaf")


@pytest.mark.parametrize("cells", TRAY_TYPES)
def test_every_stem_base_is_inside_its_cell_opening(cells):
    world = grow_tray(WorldConfig(tray_type=cells), 1)
    t = world.tray
    n = 0
    for cell in world.world_model().cells:
        if cell.empty:
            continue
        n += 1
        s = world.seedling(cell.row, cell.col)
        half = t.inner_half_side(cell.substrate_z)
        offset = np.abs(cell.stem_base[:2] - cell.centre)
        assert offset.max() + s.stem_radius < half
        assert cell.stem_base[2] == pytest.approx(cell.substrate_z)
        assert -0.5 * t.depth < cell.substrate_z < 0.0
        assert 0.0 <= cell.leaf_axis < math.pi
        # the crown stands at least 7/8 of the standard's shortest stem above the soil
        assert cell.canopy_top_z > cell.substrate_z + 0.875 * world.config.stem_height_range[0]
    assert n > 0.8 * cells


def test_seedling_dimensions_follow_the_config(tray128):
    cfg = tray128.config
    heights, tilts, lengths, near_wall = [], [], [], 0
    for cell in tray128.cells:
        s = cell.seedling
        if s is None:
            continue
        rise = s.crown - s.stem_base
        heights.append(rise[2])
        tilts.append(math.atan2(np.hypot(rise[0], rise[1]), rise[2]))
        lengths.append(np.linalg.norm(s.cotyledon_tips[0] - s.crown))
        half = tray128.tray.inner_half_side(cell.substrate_z)
        near_wall += half - np.abs(s.stem_base[:2] - tray128.tray.cell_centre(cell.row,
                                                                            cell.col)).max() < 0.005
        # The cotyledon tips lie on either side of the crown (opposite leaves).
        a, b = s.cotyledon_tips[0] - s.crown, s.cotyledon_tips[1] - s.crown
        assert a[:2] @ b[:2] < 0
    assert cfg.stem_height_range[0] <= min(heights) and max(heights) <= cfg.stem_height_range[1]
    assert max(tilts) <= cfg.stem_tilt_max + 1e-9 and max(tilts) > 0.5 * cfg.stem_tilt_max
    assert 0.010 < min(lengths) and max(lengths) < 0.027
    assert near_wall >= 3  # the paper's hard case: some stems within a few mm of the wall


def test_leaves_overhang_the_neighbouring_cells(tray128):
    """In a 128-cell tray the crown is wider than a cell: leaves reach 5-20 mm past the
    cell boundary (half the pitch from the centre)."""
    t = tray128.tray
    overhang = []
    for cell in tray128.cells:
        s = cell.seedling
        if s is None:
            continue
        centre = t.cell_centre(cell.row, cell.col)
        leaves = [p for p in cell.parts if p.kind == "leaf"]
        d = np.concatenate([np.abs(p.vertices[:, :2] - centre) - 0.5 * t.pitch for p in leaves])
        overhang.append(d.max())
    overhang = np.array(overhang)
    assert np.median(overhang) > 0.003
    assert np.percentile(overhang, 90) > 0.005
    assert overhang.max() < 0.025


def test_mesh_checks_catch_broken_meshes():
    from sim.meshes import ellipsoid, frustum, square_loop

    v, f = ellipsoid(np.zeros(3), np.array([0.01, 0.02, 0.03]))
    assert mesh_problems(v, f) == []
    # An 80-face icosphere holds 87% of its sphere.
    assert signed_volume(v, f) == pytest.approx(0.87 * 4 / 3 * math.pi * 6e-6, rel=0.02)
    assert any("inward" in p for p in mesh_problems(v, f[:, ::-1].copy()))
    flipped = f.copy()
    flipped[0] = flipped[0, ::-1]
    assert any("winding" in p for p in mesh_problems(v, flipped))
    assert any("not closed" in p for p in mesh_problems(v, f[1:].copy()))
    degenerate = np.concatenate([f, np.array([[0, 0, 1]], np.int32)])
    assert any("area" in p for p in mesh_problems(v, degenerate))
    assert any("range" in p for p in mesh_problems(v, f + np.int32(len(v))))
    assert any("float64" in p for p in mesh_problems(v.astype(np.float32), f))
    bv, bf = frustum(square_loop(np.zeros(2), 0.01, -0.02), square_loop(np.zeros(2), 0.015, 0.0))
    # A tapered box: (h / 3) (A1 + A2 + sqrt(A1 A2)).
    a1, a2 = 0.02**2, 0.03**2
    assert signed_volume(bv, bf) == pytest.approx(0.02 / 3 * (a1 + a2 + math.sqrt(a1 * a2)))
