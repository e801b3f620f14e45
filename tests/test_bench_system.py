"""benchmarks/bench_system.py plans a tray as the diagram does, LRGN with registration on."""

from __future__ import annotations

from sim.renderer import TrayRenderer
from sim.world import grow_tray
from transplanter.tray_planner import cell_order


def test_lrgn_without_depth_verification_gets_the_depth_image_registration_asks_for(
        benchmark_module):
    bench = benchmark_module("bench_system")
    base = bench.scenario_of(128, 0, "lrgn", "off")
    assert base.registration.enabled and base.perception.weights_path().is_file()
    scenario = base.with_overrides(max_cells=4)
    tray = grow_tray(scenario.world_config(), scenario.seed)
    image = TrayRenderer(tray, camera_config=scenario.camera).render(depth=True, label=False)
    _, cells, planned = bench.plan_tray(scenario, image.rgb, image.depth)
    seedlings = sum(tray.seedling(r, c) is not None
                    for r, c in cell_order(tray.tray.rows, tray.tray.cols, "serpentine", 4))
    assert cells == 4 and planned == seedlings > 0  # unverified: every seedling is planned


def test_plan_records_plans_as_the_diagram_does(benchmark_module):
    """The plain steps bench_system runs give the picks a simulated tray makes: the same cells
    picked with the same grasps, tries, heights and places (only the times differ, the diagram
    starting each step at its next control tick)."""
    from transplanter.system import simulate

    bench = benchmark_module("bench_system")
    scenario = bench.scenario_of(32, 3, "oracle", "depth").with_overrides(max_cells=5)
    tray = grow_tray(scenario.world_config(), scenario.seed)
    image = TrayRenderer(tray, camera_config=scenario.camera).render(depth=True, label=False)
    _, planned, _ = bench.plan_records(scenario, image.rgb, image.depth, tray)
    run = simulate(scenario, progress=False)
    assert [r.outcome for r in planned] == [r.outcome for r in run.records]
    assert any(r.outcome == "picked" for r in planned)
    for mine, ran in zip(planned, run.records, strict=True):
        assert (mine.grasp, mine.tried, mine.refined, mine.place_index, mine.insertion_z) == (
            ran.grasp, ran.tried, ran.refined, ran.place_index, ran.insertion_z)
