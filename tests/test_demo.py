"""`make demo` shows what a machine could do: its tray is verified with depth images (the
gantry-head camera and the tray camera's survey), not with the simulator's own meshes."""

from __future__ import annotations

import numpy as np

from transplanter.cli import build_parser
from transplanter.commands import simulate


def test_simulate_with_depth_verification_uses_the_head_camera_and_lrgn():
    """`transplanter simulate --verify depth` (what `make demo` runs) verifies with the
    gantry-head camera's depth images on LRGN's grasps, by default."""
    scenario = simulate.load(build_parser().parse_args(["simulate", "--verify", "depth"]))
    assert scenario.verify == "depth"
    assert scenario.depth_source == "head"
    assert scenario.perception.mode == "lrgn"


def test_demo_crops_show_the_view_the_shipped_weights_see(tmp_path, capsys):
    """crops.png holds the crops LRGN would see: by default in the view of the scenario's
    weights (the shipped ones), and --view camera cuts the photograph itself instead."""
    import cv2

    from transplanter.cli import main
    from transplanter.perception.onnx_model import weights_view
    from transplanter.scenario import default_scenario

    shipped = weights_view(default_scenario().perception.weights_path())
    other = "camera" if shipped == "top" else "top"
    pictures = {}
    for view, extra in ((shipped, []), (other, ["--view", other])):
        out = tmp_path / view
        assert main(["demo", "--out", str(out), "--tray-type", "32", *extra]) == 0
        assert f"{view} view" in capsys.readouterr().out
        pictures[view] = cv2.imread(str(out / "crops.png"))
    a, b = pictures[shipped], pictures[other]
    assert a.shape == b.shape
    assert float(np.mean(np.abs(a.astype(float) - b.astype(float)))) > 2.0
