"""The head camera: the simulated sensor (its true calibration error) apart from the machine's
HeadCamera (the correction it applies, its views' stops, the belief it hands on)."""

from __future__ import annotations

import numpy as np

from sim.world import grow_tray
from transplanter.head_camera import HeadCamera, head_sensor
from transplanter.scenario import default_scenario


def test_a_correction_of_the_true_error_sees_what_a_perfect_camera_sees():
    base = default_scenario(tray_type=32, seed=3, perception="oracle", verify="depth")
    off = base.with_overrides(faults={"head_camera_translation": [0.001, 0.0, 0.0]})
    assert head_sensor(base.with_overrides(verify="truth"), None, np.eye(4)) is None
    tray = grow_tray(base.world_config(), base.seed)
    world = tray.world_model()
    perfect = HeadCamera(base, tray.X_WT, head_sensor(base, world, tray.X_WT))
    head = HeadCamera(off, tray.X_WT, head_sensor(off, world, tray.X_WT))
    cell = next(c for c in world.cells if not c.empty)
    camera = head.camera_at(float(cell.centre[0]), float(cell.centre[1]))
    handed_on = head.belief()
    seen_off = head.capture(camera)
    assert handed_on.stops_W == () and len(head.stops_W) == 1  # the belief is a copy
    head.correction = np.array([0.001, 0.0])
    seen = head.capture(camera)
    assert np.array_equal(seen, perfect.capture(camera)) and not np.array_equal(seen, seen_off)
    # Each view is a stop of the gantry: the camera over the point, the wrist beside it by the
    # mount offset, and by the correction the machine applies.
    mount = np.asarray(base.head_camera.mount_offset)[:2]
    over = tray.X_WT[:2, 3] + cell.centre[:2]
    assert np.allclose(head.stops_W[0], over - mount)
    assert np.allclose(head.stops_W[1], over - mount - (0.001, 0.0))
    assert head.belief().stops_W == tuple(head.stops_W)
