"""The FCL grasp verifier on hand-built trays (known cases) and on grown trays, and its clearances
cross-checked against dense point sampling of the meshes."""

import math

import numpy as np
import pytest

from planning.grasp import TrayGrasp
from planning.gripper import gripper_geometry
from planning.pick import PickContract
from planning.placement import RefineConfig
from planning.selection import GraspSelector
from planning.verifier import GraspVerifier, VerifierConfig
from planning.world_model import CellGeometry, MeshPart, WorldModel

PITCH = 0.034
OPENING = 0.030
BOTTOM = 0.016
DEPTH = 0.045
SUBSTRATE_Z = -0.005


def box_mesh(lo, hi):
    """Closed box mesh between corners lo and hi (12 triangles)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array(
        [[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    )
    f = np.array(
        [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
         [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]], dtype=np.int32)
    return v, f


def quad_mesh(corners):
    """Two triangles of the quad with the (4, 3) corners in order."""
    return np.asarray(corners, float), np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)


def leaf(rc, name, x0, x1, y0, y1, z):
    v, f = quad_mesh([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])
    return MeshPart("leaf", f"r{rc[0]}c{rc[1]}/{name}", rc, v, f)


def cell_centre(r, c, rows=3, cols=3):
    return np.array([(c - 0.5 * (cols - 1)) * PITCH, (r - 0.5 * (rows - 1)) * PITCH, 0.0])


def wall_part(rows=3, cols=3):
    """The inner tapered faces of every cell (rim at z = 0 down to the bottom)."""
    verts, faces = [], []
    for r in range(rows):
        for c in range(cols):
            cx, cy, _ = cell_centre(r, c, rows, cols)
            a, b = 0.5 * OPENING, 0.5 * BOTTOM
            top = [[cx - a, cy - a, 0], [cx + a, cy - a, 0], [cx + a, cy + a, 0],
                   [cx - a, cy + a, 0]]
            bot = [[cx - b, cy - b, -DEPTH], [cx + b, cy - b, -DEPTH], [cx + b, cy + b, -DEPTH],
                   [cx - b, cy + b, -DEPTH]]
            for k in range(4):
                n = len(verts)
                verts += [top[k], top[(k + 1) % 4], bot[(k + 1) % 4], bot[k]]
                faces += [[n, n + 1, n + 2], [n, n + 2, n + 3]]
    return MeshPart("wall", "tray/walls", None, np.array(verts, float), np.array(faces, np.int32))


def seedling(rc, offset=(0.0, 0.0), axis=math.pi / 2, height=0.05, rows=3, cols=3,
             leaf_len=0.02, leaf_half_width=0.003):
    """A stem (2 mm box) and two flat cotyledons along `axis` at `height` above the substrate."""
    c = cell_centre(*rc, rows, cols)[:2] + np.asarray(offset)
    z_leaf = SUBSTRATE_Z + height
    parts = []
    v, f = box_mesh([c[0] - 0.001, c[1] - 0.001, SUBSTRATE_Z - 0.01], [c[0] + 0.001, c[1] + 0.001,
                                                                         z_leaf])
    parts.append(MeshPart("stem", f"r{rc[0]}c{rc[1]}/stem", rc, v, f))
    d = np.array([math.cos(axis), math.sin(axis)])
    n = np.array([-d[1], d[0]])
    for k, s in enumerate((1.0, -1.0)):
        a, b = c + s * 0.001 * d, c + s * leaf_len * d
        quad = [a - leaf_half_width * n, b - leaf_half_width * n, b + leaf_half_width * n,
                a + leaf_half_width * n]
        v, f = quad_mesh([[p[0], p[1], z_leaf] for p in quad])
        parts.append(MeshPart("leaf", f"r{rc[0]}c{rc[1]}/cotyledon{k}", rc, v, f))
    cellgeo = dict(stem_base=np.array([c[0], c[1], SUBSTRATE_Z]), leaf_axis=axis % math.pi,
                   canopy_top_z=z_leaf)
    return parts, cellgeo


def hand_world(seedlings, extra_parts=(), rows=3, cols=3, walls=True):
    """A rows x cols tray; seedlings: {(r, c): kwargs of seedling()}."""
    cells, parts = [], [wall_part(rows, cols)] if walls else []
    for r in range(rows):
        for c in range(cols):
            info = {}
            if (r, c) in seedlings:
                p, info = seedling((r, c), rows=rows, cols=cols, **seedlings[(r, c)])
                parts += p
            cells.append(CellGeometry(
                row=r, col=c, centre=cell_centre(r, c, rows, cols), opening=np.array([OPENING] * 2),
                bottom=np.array([BOTTOM] * 2), depth=DEPTH, substrate_z=SUBSTRATE_Z, **info))
    parts += list(extra_parts)
    return WorldModel(tray_type=rows * cols, rows=rows, cols=cols, pitch=np.array([PITCH, PITCH]),
                      cells=tuple(cells), parts=tuple(parts))


def centre_grasp(rc, phi=0.0, w=0.014, offset=(0.0, 0.0)):
    c = cell_centre(*rc)[:2] + np.asarray(offset)
    return TrayGrasp(float(c[0]), float(c[1]), phi, w)


@pytest.fixture(scope="module")
def clean_world():
    return hand_world({(r, c): {} for r in range(3) for c in range(3)})


def test_clean_cell_perpendicular_grasp_is_accepted(clean_world):
    ver = GraspVerifier(clean_world)
    v = ver.verify(centre_grasp((1, 1)), (1, 1))
    assert v.ok, v.reasons
    assert all(v.checks.values())
    # Closed by 0.3 mm a side, the inner faces stand 6.7 mm from the stem axis: 5.7 mm from the
    # stem's 1 mm half-width face and 3.7 mm from the edges of the 3 mm half-wide leaves.
    assert v.clearance["leaf"] == pytest.approx(0.0037, abs=1e-6)
    assert v.clearance["stem"] == pytest.approx(0.005)  # 5.7 mm, capped at clearance_range
    wide = GraspVerifier(clean_world, config=VerifierConfig(clearance_range=0.01))
    assert wide.verify(centre_grasp((1, 1)), (1, 1)).clearance["stem"] == pytest.approx(
        0.0057, abs=1e-6)
    assert 0.0 < v.clearance["wall"] < 0.015


def test_fingers_through_a_leaf_are_rejected_with_the_reason(clean_world):
    v = GraspVerifier(clean_world).verify(centre_grasp((1, 1), phi=math.pi / 2), (1, 1))
    assert not v.ok and not v.checks["approach"]
    assert any(r.startswith("approach: left finger hits leaf r1c1/cotyledon") for r in v.reasons)
    assert any(r.startswith("approach: right finger hits leaf r1c1/cotyledon") for r in v.reasons)
    # The leaf crosses the whole blade section: its deepest point lies half the (closing sweep's
    # 2 + 0.3 mm) thickness inside.
    assert v.clearance["leaf"] == pytest.approx(-0.00115, abs=1e-6)
    assert v.nearest["leaf"].part.startswith("r1c1/cotyledon")


def test_leaf_closer_than_the_clearance_is_rejected(clean_world):
    # The closed blades pass 3.7 mm from the leaf edges, the open ones 4 mm: asking 3.8 mm of
    # the closing stroke rejects the grasp on the closing check alone.
    ver = GraspVerifier(clean_world, config=VerifierConfig(closing_clearance=0.0038))
    v = ver.verify(centre_grasp((1, 1)), (1, 1))
    assert not v.ok and v.checks["approach"] and not v.checks["closing"]
    assert any(r.startswith("closing: left finger 3.7 mm from leaf r1c1/cotyledon")
               and "needs 3.8 mm" in r for r in v.reasons)
    # 4.5 mm of the approach rejects it on both.
    pick = PickContract(leaf_clearance=0.0045)
    v = GraspVerifier(clean_world, config=VerifierConfig(pick=pick)).verify(
        centre_grasp((1, 1)), (1, 1))
    assert not v.checks["approach"]
    assert any(r.startswith("approach: left finger 4.0 mm from leaf") for r in v.reasons)


def test_a_widened_config_keeps_the_clearances_against_surfaces_that_lie_nearer(clean_world):
    # The open blades pass 4.0 mm from the leaf edges: a contract of 3.8 mm accepts the grasp,
    # and the same contract widened by 0.3 mm (a model whose leaves may lie that much nearer)
    # rejects it on the approach, as a leaf 3.7 mm away would be.
    config = VerifierConfig(pick=PickContract(leaf_clearance=0.0038), clearance_range=0.005)
    grasp = centre_grasp((1, 1))
    assert GraspVerifier(clean_world, config=config).verify(grasp, (1, 1)).ok
    wide = config.widened(0.0003)
    assert wide.pick.leaf_clearance == pytest.approx(0.0041)
    assert wide.stem_clearance == pytest.approx(config.stem_clearance + 0.0003)
    assert wide.pick.wall_margin == config.pick.wall_margin  # walls are known, not seen
    v = GraspVerifier(clean_world, config=wide).verify(grasp, (1, 1))
    assert not v.checks["approach"] and any("needs 4.1 mm" in r for r in v.reasons)
    assert config.widened(0.0) is config


def test_the_margin_audit_holds_each_mode_to_what_it_guarantees(clean_world):
    from types import SimpleNamespace

    from planning.verification import KEPT_SHORTFALL, kept_config
    from transplanter.damage import margin_audit

    # The open blades pass 4.0 mm from the leaves: a contract asking 4.2 mm rejects the
    # executed grasp (a false accept), which the truth mode's guarantee counts as a breach and
    # depth's (0.4 mm short of the contract) does not.
    config = VerifierConfig(pick=PickContract(leaf_clearance=0.0042), clearance_range=0.006)
    grasp = centre_grasp((1, 1))
    record = SimpleNamespace(row=1, col=1, outcome="picked", grasp=grasp, insertion_z=None)
    for verify, breached in (("truth", True), ("depth", False)):
        margin = margin_audit(clean_world, [record], np.eye(4), config, verify)
        assert margin.false_accepts == 1
        assert margin.breaches == (((1, 1),) if breached else ())
    assert margin.closest == pytest.approx(0.0037, abs=2e-4)  # the closed blades' 3.7 mm
    assert kept_config(config, "depth").pick.leaf_clearance == pytest.approx(
        0.0042 - KEPT_SHORTFALL["depth"])
    assert kept_config(config, "depth").pick.wall_margin == pytest.approx(
        config.pick.wall_margin - KEPT_SHORTFALL["depth"])
    assert kept_config(config, "off").pick.leaf_clearance == 0.0


def test_the_head_verifier_grows_its_clearances_by_its_models_surface_error(clean_world):
    from dataclasses import replace

    from planning.head_depth import HEAD_DEPTH_CONFIG, HeadDepthVerifier

    contract = VerifierConfig()
    wary = replace(HEAD_DEPTH_CONFIG, surface_error=0.0003)
    ver = HeadDepthVerifier(clean_world, lambda camera: None, lambda x, y: None, config=wary,
                            verifier_config=contract)
    assert ver.config.pick.leaf_clearance == pytest.approx(
        contract.pick.leaf_clearance + 0.0003)
    plain = HeadDepthVerifier(clean_world, lambda camera: None, lambda x, y: None,
                              verifier_config=contract)
    assert plain.config.pick.leaf_clearance == contract.pick.leaf_clearance


def test_neighbours_overhanging_leaf():
    # Cell (1, 2)'s cotyledon points along -x and reaches 12 mm into cell (1, 1).
    world = hand_world({(1, 1): {}, (1, 2): {"axis": 0.0, "leaf_len": 0.045}})
    ver = GraspVerifier(world)
    v = ver.verify(centre_grasp((1, 1)), (1, 1))
    assert not v.ok
    assert any("hits leaf r1c2/cotyledon" in r for r in v.reasons)
    assert v.nearest["leaf"].part.startswith("r1c2/")
    # The same grasp without the neighbour passes.
    assert GraspVerifier(hand_world({(1, 1): {}})).verify(centre_grasp((1, 1)), (1, 1)).ok


def test_landing_on_the_wall():
    world = hand_world({(1, 1): {"offset": (0.006, 0.0)}})
    ver = GraspVerifier(world)
    # Grasp centred on the offset stem: the left blade's outer face at 6 + 7 + 2 = 15 mm from
    # the cell centre, on the opening's edge; below the substrate the taper closes in.
    v = ver.verify(centre_grasp((1, 1), offset=(0.006, 0.0)), (1, 1))
    assert not v.ok and not v.checks["landing"]
    assert v.checks["approach"] and v.checks["closing"]
    assert any(r.startswith("landing: left finger") for r in v.reasons)
    assert any("hits wall tray/walls" in r for r in v.reasons)
    assert v.clearance["wall"] < 0.0
    # Turned 90 degrees the blades stay far from the walls (and cross no leaf: the axis is x).
    world_x = hand_world({(1, 1): {"offset": (0.006, 0.0), "axis": 0.0}})
    v2 = GraspVerifier(world_x).verify(centre_grasp((1, 1), math.pi / 2, offset=(0.006, 0.0)),
                                        (1, 1))
    assert v2.ok, v2.reasons


def test_wall_clearance_matches_the_taper():
    world = hand_world({(1, 1): {"axis": 0.0}})
    v = GraspVerifier(world).verify(centre_grasp((1, 1), math.pi / 2), (1, 1))
    assert v.ok, v.reasons
    # Blade outer face at y = 7 + 2 = 9 mm; the wall at the tip depth (30 mm below the rim)
    # is at half-width 15 - (15 - 8) * 30 / 45 = 10.333 mm; corners +-3 mm in x are farther
    # inside along x. Distance along y from the outer face to the tapered wall plane:
    slope = (0.5 * OPENING - 0.5 * BOTTOM) / DEPTH
    z_tip = SUBSTRATE_Z - 0.025
    gap_y = 0.5 * OPENING - slope * (-z_tip) - 0.009
    assert v.clearance["wall"] == pytest.approx(gap_y * math.cos(math.atan(slope)), abs=1e-6)


def test_palm_below_the_canopy():
    # A 120 mm tall seedling: its leaves stand above the palm's lower face at insertion depth.
    world = hand_world({(1, 1): {"height": 0.12, "axis": 0.0, "leaf_len": 0.012}})
    v = GraspVerifier(world).verify(centre_grasp((1, 1), math.pi / 2), (1, 1))
    assert not v.ok and not v.checks["palm"]
    assert any(r.startswith("palm: palm bottom") for r in v.reasons)
    assert any(r.startswith("palm: palm hits leaf r1c1/") for r in v.reasons)
    # A deeper safe height does not help, a shorter seedling does.
    ok = GraspVerifier(hand_world({(1, 1): {"height": 0.07, "axis": 0.0, "leaf_len": 0.012}}))
    assert ok.verify(centre_grasp((1, 1), math.pi / 2), (1, 1)).ok


def test_closing_pinches_an_offset_stem():
    # Stem 4.2 mm off the grasp centre along the closing line: the open blade (inner face at
    # 7 mm) clears it by 1.8 mm, a 2 mm closing stroke (inner face at 5 mm) runs through it.
    world = hand_world({(1, 1): {"offset": (0.0042, 0.0), "axis": math.pi / 2,
                                 "leaf_half_width": 0.001}})
    ver = GraspVerifier(world, config=VerifierConfig(closing_stroke=0.002))
    v = ver.verify(centre_grasp((1, 1)), (1, 1))
    assert v.checks["approach"], v.reasons
    assert not v.checks["closing"]
    assert any(r.startswith("closing: left finger hits stem r1c1/stem") for r in v.reasons)
    # The default 0.3 mm stroke leaves 1.5 mm: accepted.
    assert GraspVerifier(world).verify(centre_grasp((1, 1)), (1, 1)).ok


def test_opening_beyond_the_gripper_and_bad_input(clean_world):
    ver = GraspVerifier(clean_world)
    v = ver.verify(centre_grasp((1, 1), w=0.05), (1, 1))
    assert not v.ok and any("exceeds the gripper" in r for r in v.reasons)
    with pytest.raises(ValueError, match="opening w"):
        ver.verify(centre_grasp((1, 1), w=-0.01), (1, 1))
    with pytest.raises(ValueError, match="non-finite"):
        ver.verify((float("nan"), 0.0, 0.0, 0.01), (1, 1))
    with pytest.raises(ValueError, match="outside the 3 x 3 tray"):
        ver.verify((0.5, 0.0, 0.0, 0.01))
    with pytest.raises(ValueError, match="outside the 3 x 3 tray"):
        ver.verify(centre_grasp((1, 1)), (5, 1))
    with pytest.raises(ValueError, match="insertion_depth"):
        VerifierConfig(pick=PickContract(insertion_depth=-0.01))


def test_cell_inferred_from_the_grasp_point(clean_world):
    v = GraspVerifier(clean_world).verify(centre_grasp((2, 0)))
    assert v.cell == (2, 0) and v.ok


def test_selection_without_refinement_takes_the_first_verified_or_none(clean_world):
    selector = GraspSelector(GraspVerifier(clean_world), RefineConfig(enabled=False))
    bad = centre_grasp((1, 1), phi=math.pi / 2)
    good = centre_grasp((1, 1), phi=0.1)
    s = selector.select((1, 1), [bad, good, bad], lambda g, cell, verdict: g)
    assert s.grasp == good and s.plan == good and s.verdict.ok and s.tried == 2
    s = selector.select((1, 1), [bad, bad], lambda g, cell, verdict: g)
    assert s.grasp is None and s.tried == 2 and s.skip == "not verified"


def test_verify_tray_matches_single_verifies(clean_world):
    ver = GraspVerifier(clean_world)
    grasps = {(r, c): centre_grasp((r, c), phi=0.3 * (r + c)) for r in range(3) for c in range(3)}
    tray = ver.verify_tray(grasps)
    assert set(tray) == set(grasps)
    for rc, g in grasps.items():
        single = ver.verify(g, rc)
        assert tray[rc].ok == single.ok and tray[rc].clearance == single.clearance


# -- independent reference: dense point sampling -------------------------------------------


def sample_triangles(v, f, spacing):
    """Points on the triangles of (v, f), no farther than about `spacing` apart."""
    pts = []
    for tri in v[f]:
        a, b, c = tri
        n = max(2, int(math.ceil(max(np.linalg.norm(b - a), np.linalg.norm(c - a),
                                     np.linalg.norm(c - b)) / spacing)) + 1)
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        s, t = i[keep] / n, j[keep] / n
        pts.append(a + s[:, None] * (b - a) + t[:, None] * (c - a))
    return np.concatenate(pts)


def point_box_distance(p, centre, R, size):
    """Exact distance from points p (N, 3) to the solid box (0 inside)."""
    q = (p - centre) @ R
    d = np.maximum(np.abs(q) - 0.5 * np.asarray(size), 0.0)
    return np.linalg.norm(d, axis=1)


def test_pose_clearance_matches_dense_sampling():
    rng = np.random.default_rng(7)
    g = gripper_geometry()
    # A curled, drooping leaf made of many triangles.
    s = np.linspace(0.0, 0.02, 21)
    t = np.linspace(-0.003, 0.003, 7)
    S, Tt = np.meshgrid(s, t, indexing="ij")
    x, y = S, Tt + 0.004 * (S / 0.02) ** 2
    z = 0.04 - 0.3 * S**2 / 0.02 + 2.0 * Tt**2 / 0.003
    v = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    faces = []
    for i in range(len(s) - 1):
        for j in range(len(t) - 1):
            a, b, c, d = i * 7 + j, (i + 1) * 7 + j, (i + 1) * 7 + j + 1, i * 7 + j + 1
            faces += [[a, b, c], [a, c, d]]
    f = np.array(faces, np.int32)
    part = MeshPart("leaf", "r1c1/curly", (1, 1), v, f)
    world = hand_world({}, extra_parts=[part], walls=False)
    ver = GraspVerifier(world, config=VerifierConfig(clearance_range=0.05))
    capped = GraspVerifier(world)  # default range: clearances beyond 5 mm read as 5 mm
    pts = sample_triangles(v, f, 8e-5)  # every surface point within ~0.05 mm of a sample
    checked = 0
    for _ in range(20):
        x0, y0 = rng.uniform(-0.01, 0.03), rng.uniform(-0.015, 0.02)
        z0, phi, w = rng.uniform(-0.08, 0.04), rng.uniform(0, math.pi), rng.uniform(0.004, 0.03)
        got = ver.pose_clearance(x0, y0, z0, phi, w, kinds=("leaf",))["leaf"].distance
        R = np.array([[math.cos(phi), -math.sin(phi), 0], [math.sin(phi), math.cos(phi), 0],
                      [0, 0, 1]])
        ref = math.inf
        for cx, cz, size in (
            (0.5 * w + 0.5 * g.finger_thickness, 0.5 * g.finger_length,
             (g.finger_thickness, g.finger_width, g.finger_length)),
            (-(0.5 * w + 0.5 * g.finger_thickness), 0.5 * g.finger_length,
             (g.finger_thickness, g.finger_width, g.finger_length)),
            (0.0, g.palm_bottom + 0.5 * g.palm_size[2], g.palm_size),
        ):
            centre = np.array([x0, y0, z0]) + R @ np.array([cx, 0.0, cz])
            ref = min(ref, point_box_distance(pts, centre, R, size).min())
        low = capped.pose_clearance(x0, y0, z0, phi, w, kinds=("leaf",))["leaf"].distance
        if ref > 1e-4:
            checked += 1
            assert got == pytest.approx(ref, abs=1e-4), (x0, y0, z0, phi, w)
            assert low == pytest.approx(min(ref, 0.005), abs=1e-4)
        else:
            assert got < 1e-4 and low < 1e-4
    assert checked >= 10


# -- grown trays and the command --------------------------------------------------------------


@pytest.fixture(scope="module")
def grown():
    from sim.world import grow_tray

    tray = grow_tray(seed=2)
    return tray, GraspVerifier(tray.world_model())


def test_oracle_grasps_of_a_grown_tray_are_mostly_accepted(grown):
    from sim.labels import oracle_grasp

    tray, ver = grown
    world = tray.world_model()
    grasps = {(c.row, c.col): oracle_grasp(tray, c.row, c.col) for c in world.cells
              if not c.empty}
    verdicts = ver.verify_tray(grasps)
    accepted = sum(v.ok for v in verdicts.values())
    assert accepted >= 0.9 * len(grasps)
    for v in verdicts.values():
        assert v.ok == (not v.reasons) and v.ok == all(v.checks.values())
        if v.ok:  # the closing stroke comes closest, and may come within closing_clearance
            assert v.clearance["leaf"] >= ver.config.closing_clearance - 1e-7
            assert v.clearance["stem"] >= ver.config.closing_clearance - 1e-7
            assert v.clearance["wall"] >= 0.0
    # Rotating every accepted oracle grasp by 90 degrees sends its fingers into the cotyledons
    # in most cells (the oracle closes across the cotyledon axis).
    turned = {rc: (g[0], g[1], g[2] + math.pi / 2, max(g[3], 0.008)) for rc, g in grasps.items()}
    rejected = sum(not v.ok for v in ver.verify_tray(turned).values())
    assert rejected >= 0.5 * len(grasps)


def test_verify_command_json_and_errors(capsys):
    import json

    from transplanter.cli import main

    assert main(["verify", "--seed", "2", "--cell", "3,5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (cell,) = out["cells"]
    assert cell["cell"] == [3, 5] and isinstance(cell["ok"], bool)
    assert set(cell["clearance_mm"]) == {"leaf", "stem", "wall"}
    assert isinstance(cell["reasons"], list)
    # A grasp given in mm and degrees: straight through the stem base.
    from sim.world import grow_tray

    base = grow_tray(seed=2).world_model().cell(3, 5).stem_base * 1e3
    assert main(["verify", "--seed", "2", "--cell", "3,5",
                 f"--grasp={base[0] + 4.0},{base[1]},0,6", "--json"]) == 0
    cell = json.loads(capsys.readouterr().out)["cells"][0]
    assert not cell["ok"] and cell["clearance_mm"]["stem"] < 0.0
    assert any("stem r3c5/stem" in r for r in cell["reasons"])
    # The same grasp as a separate argument: its negative X is a value, not an option.
    assert base[0] + 4.0 < 0.0
    assert main(["verify", "--seed", "2", "--cell", "3,5",
                 "--grasp", f"{base[0] + 4.0},{base[1]},0,6", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["cells"][0] == cell
    for argv, message in (
        (["verify", "--cell", "3"], "--cell '3': expected ROW,COL"),
        (["verify", "--cell", "9,1"], "outside the 8 x 16 tray"),
        (["verify", "--cell", "1,1", "--grasp", "1,2,3"], "expected X,Y,PHI,W"),
        (["verify", "--cell", "1,1", "--grasp", "1,2,3,-4"], "must be >= 0 mm"),
        (["verify", "--tray-type", "7", "--cell", "1,1"], "unknown tray type"),
        (["verify"], "give --cell"),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
