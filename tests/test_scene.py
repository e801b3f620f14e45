"""The Drake scene: OBJ export, camera agreement with CameraModel.project, bodies, lighting.

One hand-made world (a 4 x 8 grid with a few box-shaped parts at known places) is rendered once
per module; the real grown trays are exercised in tests/test_crops.py and tests/test_dataset.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planning.world_model import CellGeometry, MeshPart, WorldModel
from sim.camera import CameraConfig, camera_model
from sim.obj import corner_normals, mesh_to_obj
from sim.renderer import MERGED_KINDS, TrayRenderer
from sim.scene import PART_LABEL_OFFSET, SceneConfig, add_tray_scene, render_scene

X_WT = np.array([0.0, 0.0, 0.05])


def box_mesh(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """A closed box (8 shared vertices, faces counter-clockwise seen from outside)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array(
        [[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    )
    f = np.array(
        [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
         [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]]
    )
    return v, f


def sheet(lo, hi, z, down: bool) -> tuple[np.ndarray, np.ndarray]:
    """A horizontal rectangle at height z whose faces point down (-z) or up."""
    v = np.array([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z]])
    f = np.array([[0, 2, 1], [0, 3, 2]]) if down else np.array([[0, 1, 2], [0, 2, 3]])
    return v, f


# A raised marker box whose top face is a 20 x 12 mm rectangle at z = 30 mm, off-centre at +x, +y
# so that a flipped axis would show.
MARKER_LO = np.array([0.150, 0.080, 0.0])
MARKER_HI = np.array([0.170, 0.092, 0.030])


# Small 8 x 8 mm squares at z = 30 mm scattered over the tray, at random sub-pixel positions.
DOTS = np.random.default_rng(0).uniform([-0.25, -0.12], [0.25, 0.12], size=(12, 2))


def toy_world(rows=4, cols=8, pitch=(0.0675, 0.070)) -> WorldModel:
    pitch = np.array(pitch)
    opening = pitch - 0.006
    sub_z = -0.006
    cells, parts = [], []
    for r in range(rows):
        for c in range(cols):
            centre = np.array([(c - (cols - 1) / 2) * pitch[0], (r - (rows - 1) / 2) * pitch[1]])
            if (r, c) in ((0, 0), (2, 5)):
                base = np.r_[centre, sub_z]
                v, f = box_mesh(np.r_[centre - opening / 2, -0.05], np.r_[centre + opening / 2,
                                                                          sub_z + 0.001])
                parts.append(MeshPart("plug", f"r{r}c{c}/plug", (r, c), v, f, (0.4, 0.25, 0.1, 1)))
                v, f = box_mesh(base - [0.001, 0.001, 0], base + [0.001, 0.001, 0.04])
                parts.append(MeshPart("stem", f"r{r}c{c}/stem", (r, c), v, f, (0.5, 0.7, 0.3, 1)))
                cells.append(CellGeometry(r, c, centre, opening, opening / 2, 0.05, sub_z, base,
                                          0.0, sub_z + 0.04))
            else:
                cells.append(CellGeometry(r, c, centre, opening, opening / 2, 0.05, sub_z))
    length, width = cols * pitch[0], rows * pitch[1]
    v, f = box_mesh([-length / 2, -width / 2, sub_z - 0.002], [length / 2, width / 2, sub_z])
    parts.append(MeshPart("substrate", "substrate", None, v, f, (0.3, 0.2, 0.12, 1)))
    v, f = box_mesh(MARKER_LO, MARKER_HI)
    parts.append(MeshPart("wall", "marker", None, v, f, (0.9, 0.1, 0.1, 1)))
    v, f = sheet([-0.20, 0.03], [-0.17, 0.05], 0.02, down=True)
    parts.append(MeshPart("leaf", "sheet_down", None, v, f, (0.2, 0.6, 0.2, 1)))
    v, f = sheet([-0.10, 0.03], [-0.07, 0.05], 0.02, down=False)
    parts.append(MeshPart("leaf", "sheet_up", None, v, f, (0.2, 0.6, 0.2, 1)))
    for k, centre in enumerate(DOTS):
        v, f = sheet(centre - 0.004, centre + 0.004, 0.03, down=False)
        parts.append(MeshPart("leaf", f"dot{k}", None, v, f, (1.0, 1.0, 1.0, 1)))
    return WorldModel(rows * cols, rows, cols, pitch, tuple(cells), tuple(parts))


def label_of(world: WorldModel, name: str) -> int:
    return PART_LABEL_OFFSET + [p.name for p in world.parts].index(name)


@pytest.fixture(scope="module")
def rendered():
    world = toy_world()
    renderer = TrayRenderer(world, X_WT=X_WT)
    return world, renderer, renderer.render()


def test_obj_has_normals_and_sharp_box_edges():
    v, f = box_mesh([0, 0, 0], [1, 2, 3])
    text = mesh_to_obj(v, f)
    assert text.count("\nv ") == 8 and text.count("\nf ") == 12 and "\nvn " in text
    n, index = corner_normals(v, f)
    # Every corner normal of a box equals its face's normal (creases are kept sharp).
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    face_n /= np.linalg.norm(face_n, axis=1)[:, None]
    assert np.allclose(n[index], face_n[:, None, :])
    two = mesh_to_obj(v, f, double_sided=True)
    assert two.count("\nf ") == 24 and two.count("\nvn ") == 2 * text.count("\nvn ")
    with pytest.raises(ValueError, match="face indices"):
        mesh_to_obj(v, f + 10)


def test_obj_smooth_normals_on_a_gentle_bend():
    # Two triangles folded by 20 degrees share smooth normals at the shared edge.
    a = np.radians(20.0)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 2, np.sin(a)], [1, 2, np.sin(a)]])
    f = np.array([[0, 1, 3], [0, 3, 2], [2, 3, 5], [2, 5, 4]])
    n, index = corner_normals(v, f)
    assert index[1, 2] == index[2, 0] == 2  # vertex 2 has one normal on both sides of the bend
    assert 0.0 < np.degrees(np.arccos(n[2] @ [0, 0, 1])) < 20.0


def test_images_types_and_sizes(rendered):
    _, renderer, out = rendered
    cfg = CameraConfig()
    assert out.rgb.shape == (cfg.height, cfg.width, 3) and out.rgb.dtype == np.uint8
    assert out.depth.shape == (cfg.height, cfg.width) and out.depth.dtype == np.float32
    assert out.label.shape == (cfg.height, cfg.width)
    # Scale on the rim plane: about 5.5 px/mm, the whole 540 x 280 mm tray in view.
    cam = renderer.camera
    assert 5.3e3 < cam.pixels_per_metre(0.0) < 5.8e3
    corners = cam.project(np.array([[-0.27, -0.14, 0.0], [0.27, 0.14, 0.0]]))
    assert np.all(corners >= 0) and np.all(corners[:, 0] < cam.width)
    assert np.all(corners[:, 1] < cam.height)


def test_render_agrees_with_camera_model_projection(rendered):
    world, renderer, out = rendered
    cam = renderer.camera
    mask = out.label == label_of(world, "marker")
    assert mask.any()
    # Pixels whose centres fall inside the projected box are drawn. The marker lies at +x, +y:
    # it appears right of and above the image centre, its top face bounds it on the far sides
    # (+u, -v) and, seen in perspective, its inner side faces' bottom edges on the near sides.
    top = np.array([[x, y, MARKER_HI[2]] for x in (MARKER_LO[0], MARKER_HI[0])
                    for y in (MARKER_LO[1], MARKER_HI[1])])
    uv = cam.project(top)
    uv_bottom = cam.project(np.array([MARKER_LO[0], MARKER_LO[1], MARKER_LO[2]]))
    vs, us = np.nonzero(mask)
    assert uv[:, 0].min() > cam.cx and uv[:, 1].max() < cam.cy
    assert abs(us.max() - uv[:, 0].max()) < 1.0
    assert abs(vs.min() - uv[:, 1].min()) < 1.0
    assert abs(us.min() - uv_bottom[0]) < 1.0
    assert abs(vs.max() - uv_bottom[1]) < 1.0
    # Depth along the optical axis at the centre of the top face: camera height - 30 mm.
    u_c, v_c = np.round(uv.mean(axis=0)).astype(int)
    assert out.depth[v_c, u_c] == pytest.approx(cam.p_TC[2] - MARKER_HI[2], abs=1e-4)
    # And the colour image shows the red marker there.
    r, g, b = out.rgb[v_c, u_c].astype(int)
    assert r > 150 and g < 60 and b < 60


def test_pixel_centres_inside_a_projected_square_are_drawn(rendered):
    # The rasterisation rule, with CameraModel's integer pixel centres: the first drawn column is
    # ceil(u_min), the last floor(u_max) (same for rows); so the image agrees with
    # CameraModel.project to well under a pixel everywhere in the view.
    world, renderer, out = rendered
    for k in range(len(DOTS)):
        part = world.parts[label_of(world, f"dot{k}") - PART_LABEL_OFFSET]
        uv = renderer.camera.project(part.vertices)
        vs, us = np.nonzero(out.label == label_of(world, f"dot{k}"))
        for drawn_lo, drawn_hi, lo, hi in ((us.min(), us.max(), *np.sort(uv[:, 0])[[0, -1]]),
                                           (vs.min(), vs.max(), *np.sort(uv[:, 1])[[0, -1]])):
            assert 0.0 <= drawn_lo - lo < 1.0 and -1.0 < drawn_hi - hi <= 0.0


def test_leaf_sheets_render_from_both_sides(rendered):
    world, _, out = rendered
    down = out.label == label_of(world, "sheet_down")
    up = out.label == label_of(world, "sheet_up")
    assert down.sum() > 1000 and up.sum() > 1000
    assert np.allclose(out.rgb[down].mean(axis=0), out.rgb[up].mean(axis=0), atol=8)


def test_gantry_parked_outside_the_view(rendered):
    _, renderer, out = rendered
    labels = set(np.unique(out.label).tolist())
    part_labels = set(renderer.part_labels)
    from pydrake.geometry import RenderLabel

    from sim.scene import TABLE_LABEL

    # Only tray parts, the table and the background are seen: no gantry geometry.
    assert labels <= part_labels | {TABLE_LABEL, int(RenderLabel.kEmpty)}


def test_lighting_is_bright_and_even(rendered):
    world, _, out = rendered
    sub = out.label == label_of(world, "substrate")
    colours = out.rgb[sub].astype(float)
    # A light box: the flat substrate has one colour, brown (r > g > b), not dark.
    assert colours.std(axis=0).max() < 2.0
    r, g, b = colours.mean(axis=0)
    assert r > g > b and r > 60


def test_one_body_per_seedling_welded_or_free():
    from pydrake.systems.framework import DiagramBuilder

    world = toy_world()
    for free in (False, True):
        builder = DiagramBuilder()
        scene = add_tray_scene(builder, world, X_WT=X_WT, config=SceneConfig(free_seedlings=free))
        plant = scene.plant
        assert set(scene.seedling_bodies) == {(0, 0), (2, 5)}
        body = scene.seedling_bodies[(2, 5)]
        assert body.is_floating_base_body() == free
        assert body.default_mass() > 0.0
        # Its frame sits at the cell centre on the substrate surface, in the world.
        context = plant.CreateDefaultContext()
        cell = world.cell(2, 5)
        p_WB = plant.EvalBodyPoseInWorld(context, body).translation()
        assert np.allclose(p_WB, np.r_[cell.centre, cell.substrate_z] + X_WT)
        # The gantry is parked at the configured TCP position (joint positions = TCP in W).
        q = plant.GetPositions(context, scene.gantry)
        assert np.allclose(q[:3], SceneConfig().park_tcp_W)


def test_plant_scene_camera_sees_what_the_renderer_draws(rendered):
    from pydrake.systems.framework import DiagramBuilder

    world, _, out = rendered
    builder = DiagramBuilder()
    scene = add_tray_scene(builder, world, X_WT=X_WT)
    diagram = builder.Build()
    images = render_scene(scene, diagram.CreateDefaultContext())
    # The renderer draws the walls, plugs and substrates merged per kind and colour, under the
    # label of each group's first part; every other part keeps its own label.
    group_label = {}
    for k, part in enumerate(world.parts):
        if part.kind in MERGED_KINDS:
            first = next(j for j, p in enumerate(world.parts)
                         if p.kind == part.kind and p.rgba == part.rgba)
            group_label[PART_LABEL_OFFSET + k] = PART_LABEL_OFFSET + first
    assert group_label and len(set(group_label.values())) < len(group_label)
    expected = images.label.copy()
    for label, merged in group_label.items():
        expected[images.label == label] = merged
    assert np.array_equal(expected, out.label)
    assert np.abs(images.rgb.astype(int) - out.rgb).max() <= 1
    assert np.allclose(images.depth, out.depth, atol=1e-5)


def test_renderer_swaps_trays_deterministically(rendered):
    world, renderer, out = rendered
    other = toy_world(rows=2, cols=4, pitch=(0.135, 0.14))
    renderer.set_world(other, X_WT)
    swapped = renderer.render(depth=False, label=False).rgb
    assert not np.array_equal(swapped, out.rgb)
    renderer.set_world(world, X_WT)
    assert np.array_equal(renderer.render(depth=False, label=False).rgb, out.rgb)
    # Showing the same tray again keeps every mesh: nothing is registered anew.
    shown = dict(renderer._shown)
    renderer.set_world(world, X_WT)
    assert renderer._shown == shown
    # A tray that differs in one plug keeps the other meshes and redraws only that group.
    parts = list(world.parts)
    k = next(j for j, p in enumerate(parts) if p.kind == "plug")
    parts[k] = dataclasses.replace(parts[k], vertices=parts[k].vertices + [0.0, 0.0, -0.002])
    renderer.set_world(dataclasses.replace(world, parts=tuple(parts)), X_WT)
    assert len(set(renderer._shown.values()) - set(shown.values())) == 1
    assert len(set(renderer._shown.values()) & set(shown.values())) == len(shown) - 1
    renderer.set_world(world, X_WT)


def test_camera_model_matches_config():
    cfg = CameraConfig(width=640, height=480, fov_y_deg=40.0, height_above_tray=0.4)
    cam = camera_model(cfg)
    assert (cam.width, cam.height) == (640, 480)
    assert cam.cx == pytest.approx(319.5) and cam.cy == pytest.approx(239.5)
    assert np.degrees(cam.fov_y) == pytest.approx(40.0)
    assert cam.p_TC[2] == pytest.approx(0.4)
    with pytest.raises(ValueError, match="fov_y_deg"):
        CameraConfig(fov_y_deg=0.0)


@pytest.mark.parametrize("tray_type", [32, 128, 200, 288])
def test_tray_camera_sees_every_leaf_and_stem_of_the_tray(tray_type):
    """The default tray camera's image holds every vertex of every seedling's leaves and stem
    (sim.camera: the paper's 3072 columns end inside the tray's ends at a crown's height, and
    there the tallest end-column seedlings' leaves fell outside the image)."""
    from sim.world import WorldConfig, grow_tray

    world = grow_tray(WorldConfig(tray_type=tray_type), seed=11)
    points = np.vstack([world.leaf_and_stem_triangles(r, c).reshape(-1, 3)
                        for r in range(world.tray.rows) for c in range(world.tray.cols)
                        if world.seedling(r, c) is not None])
    wide = camera_model()
    assert wide.sees(points).all()
    # The paper's sensor at the same field of view and pixels a millimetre does not.
    paper = camera_model(dataclasses.replace(CameraConfig(), width=3072))
    assert paper.fx == pytest.approx(wide.fx)
    assert not paper.sees(points).all()
