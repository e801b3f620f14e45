"""A pick checked after it happens: the tray and the fingers after each outcome of a lift
(sim.pick_outcome), read back from rendered depth images by the machine's checks
(planning.pick_check): the head camera over the cell, the gripper camera under the fingers."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planning.depth_model import box_mesh
from planning.gripper import gripper_geometry
from planning.pick import INSERTION_DEPTHS
from planning.pick_check import MIN_SEEN, cell_after_lift, plug_in_gripper
from planning.world_model import MeshPart, moved_parts
from sim.camera import (
    GripperCameraConfig,
    HeadCameraConfig,
    gripper_camera_model,
    head_camera_model,
)
from sim.faults import FaultConfig, FaultSampler
from sim.meshes import mesh_problems, signed_volume
from sim.pick_outcome import (
    LIFTED_KINDS,
    REMNANT_FRACTION,
    after_lift,
    around,
    split_frustum,
)
from sim.world import WorldConfig, grow_tray

SEED = 4
OVERHUNG = (4, 3)
"""A cell of the seed-4 128-cell tray over whose centre a neighbour's leaf reaches."""
CELLS = (OVERHUNG, (2, 5), (5, 9))
EXPECTED = {"held": "lifted", "slipped": "plug left", "broken": "substrate left"}


@pytest.fixture(scope="module")
def scene():
    from sim.renderer import TrayRenderer

    tray = grow_tray(seed=SEED)
    return tray, TrayRenderer(tray)


def _head_view(renderer, world, cell):
    cfg = HeadCameraConfig()
    c = world.cell(*cell)
    camera = head_camera_model(cfg, *c.centre[:2])
    renderer.set_world(world)
    return renderer.render_depth(camera, cfg), camera


def test_after_lift_takes_what_each_outcome_lifts_and_leaves_the_rest():
    world = grow_tray(seed=SEED).world_model()
    key = OVERHUNG
    cell = world.cell(*key)
    assert not cell.empty
    mine = [p for p in world.parts if p.cell == key and p.kind in LIFTED_KINDS]
    others = [p for p in world.parts if not (p.cell == key and p.kind in LIFTED_KINDS)]
    assert {p.kind for p in mine} == set(LIFTED_KINDS)

    held = after_lift(world, key, "held")
    assert [p.name for p in held.lifted] == [p.name for p in mine]
    assert all(a is b for a, b in zip(held.world.parts, others, strict=True))
    emptied = held.world.cell(*key)
    assert emptied.empty and emptied.canopy_top_z is None
    assert emptied.substrate_z == -cell.depth
    assert any(p.kind == "wall" and p.cell == key for p in held.world.parts)
    assert all(a is b for a, b in zip(held.world.cells, world.cells, strict=True)
               if (a.row, a.col) != key)
    dropped = after_lift(world, key, "dropped")
    assert [p.name for p in dropped.world.parts] == [p.name for p in held.world.parts]
    assert [p.name for p in dropped.lifted] == [p.name for p in held.lifted]

    slipped = after_lift(world, key, "slipped")
    assert slipped.world is world and slipped.lifted == ()

    broken = after_lift(world, key, "broken")
    plug = next(p for p in mine if p.kind == "plug")
    remnant = next(p for p in broken.world.parts if p.name == f"{plug.name}/remnant")
    upper = next(p for p in broken.lifted if p.kind == "plug")
    for part in (remnant, upper):
        assert mesh_problems(part.vertices, part.faces) == []
    assert math.isclose(signed_volume(remnant.vertices, remnant.faces)
                        + signed_volume(upper.vertices, upper.faces),
                        signed_volume(plug.vertices, plug.faces), rel_tol=1e-9)
    bottom, top = plug.vertices[:, 2].min(), plug.vertices[:, 2].max()
    cut = remnant.vertices[:, 2].max()
    assert math.isclose(cut, upper.vertices[:, 2].min(), abs_tol=1e-12)
    assert math.isclose((cut - bottom) / (top - bottom), REMNANT_FRACTION, rel_tol=1e-9)
    assert broken.world.cell(*key).substrate_z == cut and broken.world.cell(*key).empty
    assert {p.name for p in broken.lifted} == {p.name for p in mine}
    assert len(broken.world.parts) == len(others) + 1

    near = around(broken.world, key)
    assert {p.cell for p in near.parts} == {(key[0] + dr, key[1] + dc) for dr in (-1, 0, 1)
                                            for dc in (-1, 0, 1)}
    assert sum(p.kind == "wall" for p in near.parts) == 9 and near.cells == broken.world.cells
    with pytest.raises(ValueError, match="cell \\(8, 0\\) is outside"):
        around(world, (8, 0))
    with pytest.raises(ValueError, match="pick outcome 'lost' is not one of held"):
        after_lift(world, key, "lost")
    leaf = next(p for p in mine if p.kind == "leaf")
    with pytest.raises(ValueError, match="not a frustum"):
        split_frustum(leaf, 0.01)
    with pytest.raises(ValueError, match="strictly between"):
        split_frustum(plug, top + 0.001)


def test_the_head_camera_reads_each_outcome_in_rendered_cells(scene):
    """Each outcome of three cells of a grown 128-cell tray, one with a neighbour's leaf over
    part of the view, rendered by the head camera over the cell and read against the cell's
    soil; a noisy camera with dropouts reads the same."""
    tray, renderer = scene
    world = tray.world_model()
    noisy = FaultSampler(FaultConfig(depth_noise=0.0005, depth_dropout=0.2))
    for key in CELLS:
        cell = world.cell(*key)
        assert not cell.empty
        for outcome, state in EXPECTED.items():
            depth, camera = _head_view(renderer, after_lift(world, key, outcome).world, key)
            check = cell_after_lift(depth, camera, cell, cell.substrate_z)
            assert check.state == state, (key, outcome, check)
            assert cell_after_lift(noisy.depth(depth), camera, cell,
                                   cell.substrate_z).state == state, (key, outcome)
            if key == OVERHUNG and outcome == "held":  # the leaf hides part of the floor
                assert check.seen < 0.8, check
                near, _ = _head_view(renderer, around(after_lift(world, key, outcome).world,
                                                      key), key)
                assert np.array_equal(near, depth)  # the cells around show all the view does
    with pytest.raises(ValueError, match="does not match the camera's 128 x 128"):
        cell_after_lift(depth[:64], camera, cell, cell.substrate_z)


def test_a_leaf_over_most_of_the_view_leaves_the_cell_unknown(scene):
    """A flat leaf 20 mm above the rim over an emptied cell, its edge moved across the view:
    covering less than half of it the cell still reads lifted, covering nine tenths unknown."""
    tray, renderer = scene
    world = tray.world_model()
    key = (2, 5)
    cell = world.cell(*key)
    after = after_lift(world, key, "held").world
    states = {}
    for edge in (-0.001, 0.0045):
        lo = np.array([cell.centre[0] - 0.03, cell.centre[1] - 0.03, 0.02])
        hi = np.array([cell.centre[0] + edge, cell.centre[1] + 0.03, 0.0203])
        leaf = MeshPart("leaf", "test/leaf", None, *box_mesh(lo, hi))
        depth, camera = _head_view(renderer, replace(after, parts=after.parts + (leaf,)), key)
        states[edge] = cell_after_lift(depth, camera, cell, cell.substrate_z)
    half, most = states[-0.001], states[0.0045]
    assert half.state == "lifted" and 0.3 < half.seen < 0.7, half
    assert most.state == "unknown" and most.seen < MIN_SEEN and math.isnan(most.floor_z), most


def test_a_cell_open_onto_a_higher_table_reads_lifted_with_its_floor_given():
    """A 32-cell tray's 55 mm cells reach below the table 50 mm under the rim: an emptied one
    shows the table 5 mm above its bottom, lifted only once the check is told that floor."""
    from sim.renderer import TrayRenderer

    tray = grow_tray(WorldConfig(tray_type=32), seed=1)
    world = tray.world_model()
    renderer = TrayRenderer(tray)
    key = (1, 1)
    cell = world.cell(*key)
    table_z = -renderer.X_WT[2, 3]
    assert table_z > -cell.depth + 0.003
    depth, camera = _head_view(renderer, after_lift(world, key, "held").world, key)
    assert cell_after_lift(depth, camera, cell, cell.substrate_z).state == "substrate left"
    check = cell_after_lift(depth, camera, cell, cell.substrate_z,
                            empty_z=max(-cell.depth, table_z))
    assert check.state == "lifted" and math.isclose(check.floor_z, table_z, abs_tol=1e-4)


def _blades(tcp: np.ndarray, phi: float, opening: float) -> list[MeshPart]:
    """The two finger blades (planning.gripper's sizes) closed to `opening` around the tool
    point tcp (3,), their tips at its height, the closing axis at angle phi."""
    g = gripper_geometry()
    c, s = math.cos(phi), math.sin(phi)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out = []
    for side in (1.0, -1.0):
        centre = side * (0.5 * opening + 0.5 * g.finger_thickness)
        v, f = box_mesh(np.array([centre - 0.5 * g.finger_thickness, -0.5 * g.finger_width, 0]),
                        np.array([centre + 0.5 * g.finger_thickness, 0.5 * g.finger_width,
                                  g.finger_length]))
        out.append(MeshPart("wall", f"test/blade{side:+.0f}", None, v @ R.T + tcp, f))
    return out


def test_the_gripper_camera_sees_a_held_plug_and_not_an_empty_or_broken_one(scene):
    """The fingers stopped at the carry height over the gripper camera with the plug's centre
    over it, after each outcome of a grown cell's pick at its stem: the held plug's
    bottom lies where the grip put it; fingers that lost it (slipped or dropped) show only their
    tips, 16 mm higher, and a broken plug its torn bottom, higher still."""
    tray, renderer = scene
    world = tray.world_model()
    cfg = GripperCameraConfig()
    camera = gripper_camera_model(cfg, renderer.X_WT)
    assert np.allclose(camera.project(camera.p_TC + [0.001, 0.002, 0.1]),
                       [camera.cx + 0.01 * camera.fx, camera.cy + 0.02 * camera.fy])
    key = OVERHUNG
    cell = world.cell(*key)
    x, y = cell.stem_base[:2]  # the fingers close on the stem's foot, along the leaf axis
    phi = cell.leaf_axis
    tip_z = cell.substrate_z - INSERTION_DEPTHS[128]  # tray frame, at the grip
    carry_z = 0.12  # the tool point's height at the stop (planning.motion's lift_height)
    rise = np.array([*(camera.p_TC[:2] - cell.centre[:2]), carry_z - tip_z])
    X = np.eye(4)
    X[:3, 3] = rise
    expected = -cell.depth + rise[2]
    blades = _blades(np.array([x, y, tip_z]) + rise, phi, 0.010)
    seen = {}
    for outcome in ("held", "slipped", "broken"):
        lift = after_lift(world, key, outcome)
        parts = lift.world.parts + moved_parts(lift.lifted, X) + tuple(blades)
        renderer.set_world(replace(lift.world, parts=parts))
        seen[outcome] = renderer.render_depth(camera, cfg)
    assert plug_in_gripper(seen["held"], camera, expected)
    assert plug_in_gripper(seen["held"], camera, expected + 0.002)
    assert not plug_in_gripper(seen["held"], camera, expected - 0.005)
    assert not plug_in_gripper(seen["slipped"], camera, expected)
    assert not plug_in_gripper(seen["broken"], camera, expected)
    assert plug_in_gripper(FaultSampler(FaultConfig(depth_noise=0.0005, depth_dropout=0.3))
                           .depth(seen["held"]), camera, expected)
    with pytest.raises(ValueError, match="radius 0.0: must be > 0 m"):
        plug_in_gripper(seen["held"], camera, expected, radius=0.0)
    with pytest.raises(ValueError, match="gripper camera position_W"):
        GripperCameraConfig(position_W=(0.3, 0.0))
