"""benchmarks/bench_system.py plans a tray as the diagram does, LRGN with registration on."""

from __future__ import annotations

from planning.config import to_dict
from sim.renderer import TrayRenderer
from sim.world import grow_tray
from transplanter.scenario import scenario_from_dict


def test_lrgn_without_depth_verification_gets_the_depth_image_registration_asks_for(
        benchmark_module):
    bench = benchmark_module("bench_system")
    base = bench.scenario_of(128, 0, "lrgn", "off")
    assert base.registration.enabled and base.perception.weights_path().is_file()
    scenario = scenario_from_dict({**to_dict(base), "max_cells": 4})
    tray = grow_tray(scenario.world_config(), scenario.seed)
    image = TrayRenderer(tray, camera_config=scenario.camera).render(depth=True, label=False)
    _, cells, planned = bench.plan_tray(scenario, image.rgb, image.depth)
    seedlings = sum(tray.seedling(r, c) is not None
                    for r, c in bench.PlannerSystem(scenario, tray.world_model(),
                                                    tray.X_WT[:3, 3]).order)
    assert cells == 4 and planned == seedlings > 0  # unverified: every seedling is planned
