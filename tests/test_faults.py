"""Faults (sim.faults) change what the machine sees and believes, never the truth the audit
measures; registration picks a tray moved inside its limits without damage and stops one
moved beyond them, or one seen by a miscalibrated head camera, with one line; the fault sweep's
grid, envelope and exposure correction."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planning.config import to_dict
from sim.camera import X_TC_matrix, camera_model
from sim.faults import (
    LUMINANCE,
    FaultConfig,
    FaultSampler,
    degrade_color,
    lean_world,
    lit_scene,
    pose_error,
    tray_displacement,
    true_camera,
)
from sim.scene import SceneConfig
from sim.world import grow_tray
from transplanter.fault_sweep import (
    FAULT_KEYS,
    envelope,
    fault_config,
    parse_fault_grid,
)
from transplanter.scenario import default_scenario, scenario_from_dict

SOME_LEVEL = {
    "camera_translation": (0.001, 0.0, 0.0), "camera_rotation_deg": (0.5, 0.0, 0.0),
    "head_camera_translation": (0.0005, 0.0, 0.0), "head_camera_rotation_deg": (0.2, 0.0, 0.0),
    "depth_noise": 0.0002, "depth_dropout": 0.05, "tray_offset": (0.003, 0.0),
    "tray_yaw_deg": 0.5, "light_intensity": 0.7, "light_temperature": 4000.0,
    "image_noise": 4.0, "image_blur": 1.0, "lean_deg": 8.0, "lean_fraction": 0.5,
    "slip_rate": 0.1, "drop_rate": 0.05, "break_rate": 0.02,
}


def test_every_fault_is_a_documented_scenario_key_with_a_perfect_default():
    assert set(FAULT_KEYS) == set(SOME_LEVEL)
    sc = default_scenario()
    assert sc.faults.perfect and sc.faults.active() == {}
    for key, value in SOME_LEVEL.items():
        data = sc.to_dict()
        data["faults"][key] = list(value) if isinstance(value, tuple) else value
        faulty = scenario_from_dict(data).faults
        assert faulty.active() == {key: value}, key
    with pytest.raises(ValueError, match="faults.depth_dropout"):
        scenario_from_dict({"faults": {"depth_dropout": 1.5}})
    with pytest.raises(ValueError, match="faults.tray_offset"):
        scenario_from_dict({"faults": {"tray_offset": [0.1]}})


def test_pose_errors_move_the_camera_not_its_intrinsics():
    cam = camera_model()
    real = true_camera(cam, (0.001, -0.002, 0.0005), (0.0, 0.0, 0.0))
    assert np.allclose(real.p_TC - cam.p_TC, (0.001, -0.002, 0.0005))
    assert np.allclose(real.R_TC, cam.R_TC) and real.fx == cam.fx and real.width == cam.width
    tilted = true_camera(cam, (0, 0, 0), (1.0, 0.0, 0.0))
    # One degree about x moves the image of the tray's centre by about 0.5 m x tan(1 deg).
    shift = np.linalg.norm(tilted.project(np.zeros((1, 3))) - cam.project(np.zeros((1, 3))))
    assert math.isclose(shift * 0.5 / cam.fx, 0.5 * math.tan(math.radians(1.0)), rel_tol=0.02)
    E = pose_error((0, 0, 0), (0, 0, 90))
    assert np.allclose(E[:3, :3] @ [1, 0, 0], [0, 1, 0])
    D = tray_displacement((0.002, 0.001), 90.0)
    assert np.allclose(D @ [0.01, 0, 0, 1], [0.002, 0.011, 0, 1])


def test_depth_and_colour_faults_degrade_images_as_specified():
    rng = np.random.default_rng(0)
    depth = np.full((200, 200), 0.25, np.float32)
    depth[:10] = np.inf
    s = FaultSampler(FaultConfig(depth_noise=0.001, depth_dropout=0.1))
    out = s.depth(depth)
    finite = np.isfinite(out) & (out > 0)
    assert math.isclose(np.std(out[finite] - 0.25), 0.001, rel_tol=0.05)
    assert math.isclose(np.mean(out == 0.0), 0.1, abs_tol=0.01)
    assert np.all(np.isinf(out[:10][out[:10] != 0]))  # nothing within range stays so
    perfect = FaultSampler(FaultConfig())
    assert perfect.depth(depth) is depth
    img = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    assert perfect.color(img) is img
    noisy = degrade_color(img, 8.0, 0.0, rng)
    assert 6.0 < np.std(noisy.astype(float) - img) < 9.0
    blurred = degrade_color(img, 0.0, 2.0, rng)
    assert np.std(blurred.astype(float)) < 0.5 * np.std(img.astype(float))


def test_lights_scale_and_keep_their_luminance_across_colour_temperatures():
    base = SceneConfig()
    assert lit_scene(base, FaultConfig()) is base
    dim = lit_scene(base, FaultConfig(light_intensity=0.5))
    assert dim.head_light == 0.5 * base.head_light and dim.light_rgb == (1.0, 1.0, 1.0)
    warm = lit_scene(base, FaultConfig(light_temperature=3000.0))
    r, g, b = warm.light_rgb
    assert r > g > b and max(warm.light_rgb) == 1.0
    assert math.isclose(warm.head_light * float(np.dot(LUMINANCE, warm.light_rgb)),
                        base.head_light, rel_tol=1e-9)
    cool = lit_scene(base, FaultConfig(light_temperature=9000.0)).light_rgb
    assert cool[2] > cool[0]


def test_leaning_moves_only_the_chosen_seedlings_leaves_and_stems():
    world = grow_tray(seed=2).world_model()
    leaned = lean_world(world, 10.0, 0.5, np.random.default_rng(3))
    moved_cells = set()
    for a, b in zip(world.parts, leaned.parts, strict=True):
        assert a.name == b.name and a.kind == b.kind
        if not np.array_equal(a.vertices, b.vertices):
            assert a.kind in ("leaf", "stem")
            moved_cells.add(a.cell)
            soil = world.cell(*a.cell).substrate_z
            buried = a.vertices[:, 2] <= soil  # the stem bends at the soil; in it, it stays
            assert np.array_equal(a.vertices[buried], b.vertices[buried])
    planted = [c for c in world.cells if not c.empty]
    assert 0.3 * len(planted) < len(moved_cells) < 0.7 * len(planted)
    for c in world.cells:
        if (c.row, c.col) in moved_cells:
            # The base stays; the top swings 10 degrees about it.
            stems = [p for p in leaned.parts if p.cell == (c.row, c.col) and p.kind == "stem"]
            base = np.array([*c.stem_base[:2], c.substrate_z])
            lowest = min(np.min(np.linalg.norm(p.vertices - base, axis=1)) for p in stems)
            assert lowest < 0.002
    assert lean_world(world, 0.0, 1.0, np.random.default_rng(0)) is world


def test_pick_outcomes_are_drawn_per_cell_and_attempt_at_their_rates():
    """A pure function of (seed, cell, attempt), whatever was drawn before; over 40,000 draws
    each rate within 4 sigma; a perfect machine always holds; the other draws do not move."""
    rates = {"slipped": 0.10, "dropped": 0.05, "broken": 0.02}
    config = FaultConfig(seed=7, slip_rate=0.10, drop_rate=0.05, break_rate=0.02,
                         depth_noise=0.001)
    keys = [((r, c), a) for r in range(10) for c in range(20) for a in range(200)]
    a, b = FaultSampler(config), FaultSampler(config)
    drawn = [a.pick_outcome(*k) for k in keys]
    assert [b.pick_outcome(*k) for k in reversed(keys)] == drawn[::-1]
    other = FaultSampler(replace(config, seed=8))
    assert [other.pick_outcome(*k) for k in keys[:200]] != drawn[:200]
    n = len(keys)
    for outcome, rate in rates.items():
        count = drawn.count(outcome)
        assert abs(count - rate * n) < 4.0 * math.sqrt(n * rate * (1 - rate)), (outcome, count)
    assert drawn.count("held") + sum(drawn.count(o) for o in rates) == n
    image = np.full((32, 32), 0.25, np.float32)
    fresh = FaultSampler(config)  # the depth noise draws as if no pick were drawn
    assert np.array_equal(a.depth(image), fresh.depth(image))
    perfect = FaultSampler(FaultConfig(seed=7))
    assert {perfect.pick_outcome(*k) for k in keys[:500]} == {"held"}
    certain = FaultSampler(FaultConfig(break_rate=1.0))
    assert {certain.pick_outcome(*k) for k in keys[:500]} == {"broken"}
    with pytest.raises(ValueError, match="attempt -1 must be non-negative"):
        a.pick_outcome((0, 0), -1)
    for bad, match in (({"slip_rate": 1.5}, "slip_rate: must be a probability per pick "
                        "attempt in \\[0, 1\\], got 1.5"),
                       ({"drop_rate": -0.1}, "drop_rate: must be a probability"),
                       ({"break_rate": float("nan")}, "break_rate: must be a probability"),
                       ({"slip_rate": 0.6, "drop_rate": 0.3, "break_rate": 0.2},
                        "slip_rate \\+ drop_rate \\+ break_rate: must not exceed 1 .*got 1.1")):
        with pytest.raises(ValueError, match=match):
            FaultConfig(**bad)
    with pytest.raises(ValueError, match="faults.break_rate: must be a probability"):
        scenario_from_dict({"faults": {"break_rate": 2}})


_BUILT: dict = {}


@pytest.mark.parametrize("key", sorted(SOME_LEVEL))
def test_a_fault_changes_what_the_machine_sees_never_the_truth(key):
    """Built, not run: the world the audit measures is the grown tray (leaning seedlings
    aside), where the tray fault puts it; the machine's camera model is the calibrated one."""
    from transplanter.system import build_system

    base = default_scenario(tray_type=32, perception="oracle", verify="depth", max_cells=2)
    if "perfect" not in _BUILT:
        _BUILT["perfect"] = build_system(base)
    perfect = _BUILT["perfect"]
    faulty = build_system(base.with_overrides(faults=fault_config(key, SOME_LEVEL[key])))
    believed, calibrated = faulty.scene.camera, perfect.scene.camera  # what the machine believes
    assert np.array_equal(X_TC_matrix(believed), X_TC_matrix(calibrated))
    assert believed.fx == calibrated.fx and believed.width == calibrated.width
    grown = faulty.tray_world.world_model()
    assert to_dict(grown.cells[0]) == to_dict(perfect.truth.cells[0])
    for a, b in zip(grown.parts, faulty.truth.parts, strict=True):
        if key != "lean_deg" or a.kind not in ("leaf", "stem"):
            assert np.array_equal(a.vertices, b.vertices), (key, a.name)
    X = tray_displacement(faulty.scenario.faults.tray_offset,
                          faulty.scenario.faults.tray_yaw_deg)
    assert np.allclose(faulty.X_WT, perfect.X_WT @ X)
    assert (not np.allclose(faulty.X_WT, perfect.X_WT)) == (key in ("tray_offset",
                                                                    "tray_yaw_deg"))
    sensor = faulty.scene.sensor
    X_WB = sensor.GetX_PB(sensor.CreateDefaultContext()).GetAsMatrix4()
    # The camera photographed the tray before it moved: it stands where the tray moved it, off
    # by its own calibration error.
    f = faulty.scenario.faults
    real = true_camera(perfect.scene.camera, f.camera_translation, f.camera_rotation_deg)
    assert np.allclose(X_WB, faulty.X_WT @ X_TC_matrix(real))
    faulty.close()  # a diagram is freed only once released (transplanter.lifetime)


def _run(faults: FaultConfig, cells: int = 4):
    from transplanter.system import simulate

    sc = default_scenario(seed=1, perception="oracle", verify="depth", max_cells=cells,
                          faults=faults)
    return simulate(sc, progress=False)


def test_a_tray_moved_inside_the_envelope_is_registered_and_picked_without_damage():
    from transplanter.fault_sweep import tray_outcome

    run = _run(FaultConfig(tray_offset=(0.003, -0.002), tray_yaw_deg=0.5))
    reg = run.perception.registration
    assert run.perception.stopped is None and reg.stopped is None
    assert math.isclose(reg.yaw_deg, 0.5, abs_tol=0.05)
    X_NB = run.perception.head.X_NB
    assert np.allclose(X_NB[:2, 3], (0.003, -0.002), atol=3e-4)
    out = tray_outcome(run)
    assert out["damaged"] == 0 and out["false_accepts"] == 0 and out["closest_mm"] > 0.0
    assert out["picked"] == out["seedlings"] > 0
    # The registration's views are stops of the first cell's motion.
    first = run.records[0]
    views = len(run.perception.head.stops_W)
    assert views == 5 and first.breakdown["captures"] >= (views + 2) * 0.05 - 1e-9


def test_a_tray_moved_beyond_the_envelope_stops_with_one_line_and_nothing_picked():
    run = _run(FaultConfig(tray_offset=(0.012, 0.0)))
    why = run.perception.stopped
    assert why is not None and why.startswith("tray registration (head camera)")
    assert why.endswith("the tray is stopped") and "\n" not in why
    assert all(r.outcome != "picked" for r in run.records)
    assert all(r.skip == "tray stopped" and r.reason == why for r in run.records if not r.empty)
    assert not run.damage


def test_a_head_camera_off_its_calibration_is_corrected_or_stops_the_tray():
    small = _run(FaultConfig(head_camera_translation=(0.001, -0.0005, 0.0)), cells=2)
    assert small.perception.stopped is None
    assert np.allclose(small.perception.head.correction, (0.001, -0.0005), atol=1e-4)
    assert not small.damage
    large = _run(FaultConfig(head_camera_translation=(0.003, 0.0, 0.0)), cells=2)
    assert large.perception.stopped.startswith("head camera check")
    assert "recalibrate" in large.perception.stopped


def test_fault_grid_levels_and_errors():
    grid = parse_fault_grid({"tray_offset": [0.002, [0.001, 0.003]], "lean_deg": [5, 5, 10]})
    assert grid.levels["tray_offset"] == (0.002, (0.001, 0.003))
    assert grid.levels["lean_deg"] == (5.0, 10.0)
    assert fault_config("tray_offset", 0.002).tray_offset == (0.002, 0.0)
    assert fault_config("camera_rotation_deg", 1.0).camera_rotation_deg == (1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="'wobble' is not a fault; allowed: .*tray_offset"):
        parse_fault_grid({"wobble": [1]})
    with pytest.raises(ValueError, match="depth_dropout: level 2"):
        parse_fault_grid({"depth_dropout": [2]})
    with pytest.raises(ValueError, match="lean_deg: .* must be one number"):
        parse_fault_grid({"lean_deg": [[1, 2]]})
    with pytest.raises(ValueError, match="non-empty list"):
        parse_fault_grid({"lean_deg": []})
    assert parse_fault_grid({"slip_rate": [0.05, 0.1]}).levels["slip_rate"] == (0.05, 0.1)
    assert fault_config("drop_rate", 0.1).active() == {"drop_rate": 0.1}
    with pytest.raises(ValueError, match="break_rate: level 1.5: break_rate: must be a prob"):
        parse_fault_grid({"break_rate": [1.5]})


def test_envelope_is_the_largest_level_before_damage():
    grid = parse_fault_grid({"tray_offset": [0.002, 0.005, 0.01], "lean_deg": [5, 10]})

    def row(fault, level, damaged=0, stopped=0, picked=10):
        return {"fault": fault, "level": level, "seedlings": 10, "picked": picked,
                "damaged": damaged, "false_accepts": 0, "stopped": stopped}

    rows = [row("tray_offset", "0.002"), row("tray_offset", "0.005", picked=8),
            row("tray_offset", "0.01", stopped=1, picked=0),
            row("lean_deg", "5", damaged=1), row("lean_deg", "10", damaged=2)]
    env = envelope(rows, grid)
    assert env["tray_offset"]["safe"] == 0.01 and env["tray_offset"]["beyond"].startswith(
        "stopped")
    assert env["tray_offset"]["picked"] == 0.0
    assert env["lean_deg"]["safe"] is None and env["lean_deg"]["beyond"] == "damaged 1 of 10"


def test_exposure_correction_restores_a_dimmed_image_and_refuses_a_dark_one():
    from transplanter.perception.exposure import correct_exposure, deck_pixels

    world = grow_tray(seed=0).world_model()
    cam = camera_model()
    cam = replace(cam, width=768, height=512, fx=cam.fx / 4, fy=cam.fy / 4,
                  cx=(768 - 1) / 2, cy=(512 - 1) / 2)
    img = np.full((512, 768, 3), 180, np.uint8)
    v, u = deck_pixels(cam, world, step=1)
    img[v, u] = (22, 22, 25)
    same, e = correct_exposure(img, cam, world, (22.0, 22.0, 25.0))
    assert same is img or np.array_equal(same, img)
    assert np.array_equal(e.gains, np.ones(3)) and e.stopped is None
    warm = (img.astype(float) * (1.3, 0.8, 0.5)).astype(np.uint8)
    fixed, e = correct_exposure(warm, cam, world, (22.0, 22.0, 25.0))
    assert e.stopped is None and np.allclose(e.gains, (1 / 1.3, 1 / 0.8, 1 / 0.5), rtol=0.1)
    assert np.abs(fixed.astype(float) - img).mean() < 0.1 * np.abs(warm.astype(float) - img
                                                                   ).mean()
    dark = (img // 10).astype(np.uint8)
    kept, e = correct_exposure(dark, cam, world, (22.0, 22.0, 25.0))
    assert kept is dark and e.stopped.startswith("tray camera exposure") and "lights" in e.stopped
