"""The full system with depth verification from the gantry-head camera: no ground truth in the
verifier, zero executed damage, and nearly every seedling picked."""

from __future__ import annotations

import numpy as np
import pytest

from transplanter.report import build_report
from transplanter.scenario import default_scenario
from transplanter.system import simulate


def test_head_depth_verification_picks_without_damage():
    scenario = default_scenario(tray_type=32, seed=0, perception="oracle", verify="depth")
    assert scenario.depth_source == "head"
    run = simulate(scenario, progress=False)
    s = build_report(run)["summary"]
    assert s["damaged"] == 0 and not run.damage
    assert s["success_rate"] >= 0.97, [r.reason for r in run.records if r.skip]
    # Every executed grasp audited against the truth keeps what depth verification guarantees.
    picked = [(r.row, r.col) for r in run.records if r.outcome == "picked"]
    assert sorted(run.margin.verdicts) == sorted(picked)
    assert run.margin.breaches == () and s["margin_breaches"] == []
    assert 0.0 < s["closest_mm"] < 5.0
    # The verifier saw depth images only: two head captures per grasp it checked (none for
    # those whose blades leave the cell or that the survey screened out), no model of the
    # whole tray; the refiner also had the tray camera's survey.
    verifier = run.planner.selector.verifier
    tried = sum(r.tried for r in run.records)
    assert run.perception.obstacles is None and run.perception.survey is not None
    assert run.perception.head is not None and verifier.captures % 2 == 0
    assert 0 < verifier.captures <= 2 * (tried - verifier.rejected_unseen)
    for r in run.records:
        if r.outcome == "picked":
            assert set(r.clearance) == {"leaf", "stem", "wall"}
    # Every view is a stop of the gantry, in the cycle: each executed pick's breakdown holds
    # its views' dwell and adds up to its cycle time; the summary's parts total the cells'.
    dwell = scenario.head_camera.capture_dwell
    executed = [r for r in run.records if r.t_start is not None]
    views = len(run.planner.head.stops_W)  # registration's and verification's
    assert views == len(run.perception.head.stops_W) + verifier.captures
    assert sum(r.breakdown["captures"] for r in run.records if r.breakdown) >= views * dwell
    for r in executed:
        assert abs(sum(r.breakdown.values()) - r.cycle_time) < 1e-9
        assert r.breakdown["captures"] >= 2 * dwell
        assert abs(r.insertion_z - (r.soil_z - scenario.contract.insertion_depth)) < 1e-9
    totals = s["breakdown_s"]
    for part, total in totals.items():
        assert abs(total - sum(r.breakdown[part] for r in run.records if r.breakdown)) < 1e-3
    assert s["real_time_factor"] > 0
    # The place check keeps the destination filled: at most two of its cells left empty.
    indices = [r.place_index for r in executed]
    assert indices == sorted(set(indices)) and indices[-1] + 1 - len(indices) <= 2


def test_survey_screens_candidates_and_a_bolder_retry_saves_a_cell():
    """The fixed-pose candidate (cell centre, angle 0) of cell (3, 1) of seed 4, head
    verification: the survey screens it out and finds no refinement at survey_slack, so without
    the bolder retry the cell is left; the retry (retry_slack, retry_shift) proposes on the
    survey again and its grasp passes the head captures and the truth. (A fixed candidate keeps
    the test off the shipped weights, which change.)"""
    from dataclasses import replace

    from planning.verifier import GraspVerifier
    from sim.camera import camera_model
    from sim.renderer import TrayRenderer
    from sim.world import grow_tray
    from transplanter.head_camera import head_sensor
    from transplanter.tray_perception import TrayPerception
    from transplanter.tray_planner import TrayPlanner, park_q, source_tray

    rc = (3, 1)
    base = default_scenario(tray_type=128, seed=4, perception="fixed", verify="depth")
    tray = grow_tray(base.world_config(), base.seed)
    truth = tray.world_model()
    image = TrayRenderer(tray, camera_config=base.camera).render(depth=True, label=False)
    records = {}
    plain = replace(base.refine, retry_slack=base.refine.survey_slack,
                    retry_shift=base.refine.max_shift)  # the retry repeats the first search
    for name, refine in (("plain", plain), ("retry", base.refine)):
        scenario = base.with_overrides(refine=refine)
        sensor = head_sensor(scenario, truth, tray.X_WT)
        result = TrayPerception(scenario, tray, camera_model(scenario.camera), cells=(rc,),
                                head_sensor=sensor).perceive(image.rgb, image.depth)
        planner = TrayPlanner(scenario, source_tray(scenario, truth), tray.X_WT[:3, 3], result,
                              head_sensor=sensor)
        attempts = list(planner.make_selector().attempts(rc, result.candidates[rc]))
        assert any(v.reasons[0].startswith("screen:") for _, v, _ in attempts if not v.ok)
        records[name] = planner.plan_cell(rc, park_q(scenario), 0.0)[0]
    assert records["plain"].skip == "not verified" and records["plain"].grasp is None
    picked = records["retry"]
    assert picked.grasp is not None and picked.skip is None and picked.refined
    assert min(picked.clearance.values()) > 0
    assert GraspVerifier(truth, config=base.verifier_config()).verify(picked.grasp, rc).ok


@pytest.mark.parametrize("verify", ["depth", "truth"])
def test_the_survey_overrules_an_empty_call_over_a_standing_seedling(verify):
    """Seed 2, cells (1, 11) and (6, 7), each holding a seedling whose heart the tray camera's
    survey sees near the cell's centre: with the detector made to call every cell empty (an
    empty threshold above any peak, so the test does not hang on one network's mistakes), the
    survey (central_fraction) overrules the call in either verify mode (with truth
    verification the survey only decides presence), their candidates are tried and a verified
    grasp picks each; without it (and without the stem check, stem_height 0) they stay
    empty."""

    from sim.camera import camera_model
    from sim.renderer import TrayRenderer
    from sim.world import grow_tray
    from transplanter.head_camera import head_sensor
    from transplanter.tray_perception import TrayPerception, make_detector
    from transplanter.tray_planner import TrayPlanner, TrayTruth, park_q, source_tray

    cells = ((1, 11), (6, 7))
    base = default_scenario(tray_type=128, seed=2, perception="lrgn", verify=verify)
    tray = grow_tray(base.world_config(), base.seed)
    truth = tray.world_model()
    assert not any(truth.cell(*rc).empty for rc in cells)
    image = TrayRenderer(tray, camera_config=base.camera).render(depth=True, label=False)
    detector = make_detector(base)
    detector.empty_threshold = 1.1  # every cell is called empty by the network
    results = {}
    for fraction in (0.0, base.perception.central_fraction):
        scenario = base.with_overrides(perception={
            "central_fraction": fraction,
            "stem_height": base.perception.stem_height if fraction else 0.0})
        sensor = head_sensor(scenario, truth, tray.X_WT)
        perception = TrayPerception(scenario, tray, camera_model(scenario.camera), detector,
                                    cells=cells, head_sensor=sensor)
        results[fraction] = (scenario, sensor, perception.perceive(image.rgb, image.depth))
    assert all(results[0.0][2].perceived_empty[rc] for rc in cells)
    scenario, sensor, result = results[base.perception.central_fraction]
    assert (result.survey is None) == (verify == "truth")  # the refiner's survey: depth only
    planner = TrayPlanner(scenario, source_tray(scenario, truth), tray.X_WT[:3, 3], result,
                          truth=TrayTruth(truth) if verify == "truth" else None,
                          head_sensor=sensor)
    for rc in cells:
        assert not result.perceived_empty[rc] and result.candidates[rc]
        record, _ = planner.plan_cell(rc, park_q(scenario), 0.0)
        assert record.grasp is not None and min(record.clearance.values()) > 0


def test_presence_survey_of_a_few_cells_decides_as_the_whole_image_survey():
    """The survey of only the image region over one cell (presence_survey) finds a central
    surface and a stem exactly where the whole image's survey does, on every cell of a 32-cell
    tray with empty cells."""
    from planning.depth_model import survey_model
    from planning.empty_cells import central_surface, presence_survey, stem_surface
    from sim.camera import camera_model
    from sim.renderer import TrayRenderer
    from sim.world import grow_tray
    from transplanter.scenario import scenario_from_dict

    data = default_scenario(tray_type=32, seed=4).to_dict()
    data["world"]["empty_fraction"] = 0.3
    sc = scenario_from_dict(data)
    tray = grow_tray(sc.world_config(), sc.seed)
    truth = tray.world_model()
    depth = TrayRenderer(tray, camera_config=sc.camera).render(depth=True, label=False).depth
    camera = camera_model(sc.camera)
    whole = survey_model(depth, camera, truth)
    fraction, height = sc.perception.central_fraction, sc.perception.stem_height
    decisions, stems = {}, {}
    for cell in truth.cells:
        rc = (cell.row, cell.col)
        decisions[rc] = central_surface(whole, rc, fraction)
        stems[rc] = stem_surface(whole, rc, height)
        part = presence_survey(depth, camera, truth, [rc])
        assert central_surface(part, rc, fraction) == decisions[rc]
        assert stem_surface(part, rc, height) == stems[rc]
    assert any(decisions.values()) and not all(decisions.values())
    assert all(decisions[(c.row, c.col)] for c in truth.cells if not c.empty)
    assert any(stems.values()) and not any(stems[(c.row, c.col)] for c in truth.cells if c.empty)


def test_top_view_weights_see_the_top_view_of_the_tray_camera():
    """Weights trained on top-view crops (their view "top") get the top view of the tray
    camera's colour and depth (sim.crops.cut_view_crops), the depth rendered for them when the
    verifier did not need it; camera-view weights get the camera's crops."""

    from sim.camera import camera_model
    from sim.crops import cut_view_crops
    from sim.renderer import TrayRenderer
    from sim.world import grow_tray
    from transplanter.tray_perception import TrayPerception, make_detector

    cells = ((2, 3), (5, 9))

    scenario = default_scenario(tray_type=128, seed=3, perception="lrgn", verify="truth")
    # Without registration (which reads the depth image itself) and truth verification, only
    # the top view asks for the depth image.
    scenario = scenario.with_overrides(registration={"enabled": False})
    tray = grow_tray(scenario.world_config(), scenario.seed)
    image = TrayRenderer(tray, camera_config=scenario.camera).render(depth=True, label=False)
    camera = camera_model(scenario.camera)
    detector = make_detector(scenario)
    seen = []
    detect = detector.detect
    detector.detect = lambda crops, sides_mm=None: seen.append(crops) or detect(crops, sides_mm)
    asked = []

    def depth_later():
        asked.append(True)
        return image.depth

    for view in ("top", "camera"):
        detector.view = view
        TrayPerception(scenario, tray, camera, detector, cells=cells).perceive(
            image.rgb, None, depth_later=depth_later)
        want = {(c.row, c.col): c.image for c in cut_view_crops(
            view, image.rgb, image.depth, camera, tray.world_model(), 350, 1.5)}
        assert all(np.array_equal(got, want[rc]) for got, rc in zip(seen[-1], cells,
                                                                     strict=True))
    assert asked == [True]  # only the top view needed the depth image
    assert not np.array_equal(seen[0][0], seen[1][0])


def test_stem_check_finds_a_corner_seedling_the_central_check_cannot():
    """The held-out 32-cell tray 1 of dataset seed 2000 (`make data`): the seedling in cell
    (3, 7) stands 2.4 mm from the wall at the tray's end, its heart far from the cell's centre,
    so central_surface misses it (the network calls that cell empty); the tray camera's survey
    shows its stem low over the soil (stem_surface), and no empty cell of the tray shows any
    surface that low."""
    from planning.depth_model import survey_model
    from planning.empty_cells import central_surface, stem_surface
    from sim.camera import camera_model
    from sim.dataset import tray_seed
    from sim.renderer import TrayRenderer
    from sim.world import grow_tray
    from transplanter.scenario import load_scenario

    sc = load_scenario("models/lrgn/dataset.yaml").with_overrides(tray_type=32)
    tray = grow_tray(sc.world_config(), tray_seed(2000, 1))
    truth = tray.world_model()
    depth = TrayRenderer(tray, camera_config=sc.camera).render(depth=True, label=False).depth
    survey = survey_model(depth, camera_model(sc.camera), truth)
    p = sc.perception
    corner = (3, 7)
    assert not truth.cell(*corner).empty
    assert not central_surface(survey, corner, p.central_fraction)
    assert stem_surface(survey, corner, p.stem_height)
    empties = [(c.row, c.col) for c in truth.cells if c.empty]
    assert empties and not any(stem_surface(survey, rc, p.stem_height) for rc in empties)
