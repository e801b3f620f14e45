"""Where LRGN's misses come from, on a held-out dataset folder: shifted labels, and each part of
the grasp in turn replaced by the label's.

    .venv/bin/python benchmarks/bench_misses.py --weights models/lrgn/weights.pt
        --data data/test-128-r40 [--png runs/misses.png]

The oracle (sim.labels) anchors its grasp at the stem base, and moves it (along the closing
direction, or along the cotyledon axis) when the fingers there would touch a leaf or a stem or
not fit the cell; the label's reference grasp then lies a few millimetres from the stem. Table 1
scores the best candidate (Jaccard 0.25, both protocols of perception/evaluate.py, and "clear":
collision-free on the ground truth, sim.truth) on the seedlings whose reference grasp lies
within SHIFT_MM of the stem base and on the others, and a line scores the first of the
network's candidates the ground truth accepts (how far choosing among them by clearance, as
a verifier does, moves the two protocols); the next table says where the best
candidate's point lies for the same groups: its distance to the stem base and to the label's
quality peak (the clear placement nearest the stem base, sim.labels.quality_map), and how often
it lies among the placements from which the label's grasp is collision-free; a line
splits the shifted references' offsets into their parts along the closing direction and along
the cotyledon axis, another counts the shifted references whose mirror image through the stem
base is clear as well (a tie the oracle broke by its search order); Table 2 scores both groups
by the cell's distance from the camera's axis (where the leaves' parallax in the image is least
and most); Table 2b scores them by how far the stem base stands from the cell's centre, with
the edge seedlings (stem base within data.EDGE_MM of a wall) on a row of their own, and the
best point's pull toward the centre: its error's part along the line from the label's grasp
point to the cell's centre (positive: the point lies short of the grasp, toward the centre).
Table 2c scores them by the stem's lean (how far its crown, where the cotyledons and the heart
bud meet, stands from its base; each tray grown again): from above the crown shows and the
base hides under it. A line scores the seedlings whose crown lies outside the tray camera's
image (its field of view, in perspective, at the crown's height) against the others. With
--survey each tray is rendered again and Table 2d scores them by whether the tray camera's
survey (the one the empty check reads, transplanter.perception_system) shows the stem low over
the soil, and by lean; it says how far the base it shows lies from the true one, and how the
best candidate scores moved onto it (its angle and opening kept).
Table 3 replaces the candidate's point, angle or width by the label's (or the width
by a constant) and scores again: how much each part costs; its last row puts the label's own
grasp at its quality peak, the ceiling of the graded target (`train --target quality`). --png
draws the shifted labels the network missed: the label's grasp rectangle green, the network's
red, the stem base a blue dot, the label's region tinted.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from results_page import table  # noqa: E402

from planning.atomic import write_bytes_atomic  # noqa: E402
from planning.rectangle import grasp_rectangle  # noqa: E402
from sim.dataset import crop_grid, png_bytes  # noqa: E402
from sim.truth import DatasetTruth, best_grasps_clear  # noqa: E402
from transplanter.perception.data import (  # noqa: E402
    EDGE_MM,
    OFF_CENTRE_MM,
    SHIFT_MM,
    centre_offset_mm,
    is_edge,
    load_image,
    read_manifest,
    shift_mm,
)
from transplanter.perception.detector import GraspDetector  # noqa: E402
from transplanter.perception.evaluate import (  # noqa: E402
    best_grasps,
    best_jaccard,
    detect_split,
    reference_truths,
    region_truths,
)


def offset_parts(label: dict) -> tuple[float, float, float]:
    """(|offset| along the closing direction, |offset| along the cotyledon axis, opening w),
    mm, tray frame: the reference grasp point against the stem base."""
    u, v, phi, w = label["grasp"]
    x, y, phi_t, w_t = label["crop_frame"].grasp_to_tray(u, v, phi, w)
    d = np.array([1e3 * x, 1e3 * y]) - label["stem_xy_mm"]
    along = abs(float(d @ [np.cos(phi_t), np.sin(phi_t)]))
    across = abs(float(d @ [-np.sin(phi_t), np.cos(phi_t)]))
    return along, across, 1e3 * w_t


def axis_distance_px(label: dict) -> float:
    """Distance (full-image px) of the crop's centre from the tray camera's principal point: how
    far from straight below the camera the cell lies (its leaves' parallax grows with it)."""
    f = label["crop_frame"]
    c = f.crop_to_image(np.array([0.5 * f.size, 0.5 * f.size]))
    return float(np.hypot(c[0] - f.camera.cx, c[1] - f.camera.cy))


def hit(grasp, label: dict) -> tuple[bool, bool]:
    """(reference, region) hits of one grasp at Jaccard 0.25."""
    return (best_jaccard(grasp, reference_truths(label)) > 0.25,
            best_jaccard(grasp, region_truths(label)) > 0.25)


def quality_peak(label: dict) -> np.ndarray | None:
    """(u, v) crop px of the label's quality peak (the centre of its block of highest values:
    sim.labels.quality_map, the clear placement nearest the stem base), None for a label
    without a map or with no clear placement in it."""
    q = np.asarray(label.get("quality", np.zeros((0, 0))), dtype=float)
    if q.size == 0 or q.max() <= 0.0:
        return None
    return np.argwhere(q >= q.max()).mean(axis=0)[::-1].astype(float)


def stem_px(label: dict) -> np.ndarray:
    """(u, v) crop px of the label's stem base."""
    return label["crop_frame"].to_crop(1e-3 * np.asarray(label["stem_xy_mm"], float)).ravel()


def mirror_clear(label: dict) -> bool | None:
    """Whether the placement mirrored through the stem base (the reference grasp point
    reflected through it, in the crop) is among the label's clear placements (quality > 0):
    a tie the oracle would have broken by its search order, which no network could learn; None
    for a label without a quality map or whose mirror lies outside the crop."""
    q = np.asarray(label.get("quality", np.zeros((0, 0))), dtype=float)
    if q.size == 0 or "stem_xy_mm" not in label:
        return None
    mu, mv = np.rint(2.0 * stem_px(label) - np.asarray(label["grasp"][:2], float)).astype(int)
    if not (0 <= mv < q.shape[0] and 0 <= mu < q.shape[1]):
        return None
    return bool(q[mv, mu] > 0.0)


def point_figures(cand, label: dict) -> tuple[float, float, bool] | None:
    """(mm from the stem base, mm from the label's quality peak, inside the label's quality
    support) of the candidate's grasp point, tray frame; None for a label without a quality
    map (`quality_peak`; the support: the placements near the stem base from which the
    label's grasp is collision-free)."""
    peak_uv = quality_peak(label)
    if peak_uv is None:
        return None
    q = np.asarray(label["quality"], dtype=float)
    frame = label["crop_frame"]
    u, v = cand.grasp[:2]
    peak = frame.to_tray(peak_uv[None])[0]
    xy = frame.to_tray(np.array([[u, v]], dtype=float))[0]
    stem = 1e-3 * np.asarray(label["stem_xy_mm"], dtype=float)
    iv, iu = int(round(v)), int(round(u))
    inside = bool(0 <= iv < q.shape[0] and 0 <= iu < q.shape[1] and q[iv, iu] > 0.0)
    return 1e3 * float(np.hypot(*(xy - stem))), 1e3 * float(np.hypot(*(xy - peak))), inside


def centre_pull_mm(cand, label: dict) -> float:
    """The part (mm) of the candidate's grasp-point error (against the label's reference grasp
    point) along the direction from that point to the crop's centre, the cell's: positive
    when the candidate falls short of the grasp, toward the centre; 0 for a grasp at the
    centre."""
    frame = label["crop_frame"]
    g = np.asarray(label["grasp"][:2], dtype=float)
    to_centre = np.full(2, 0.5 * (frame.size - 1)) - g
    n = float(np.hypot(*to_centre))
    if n < 1e-9:
        return 0.0
    err = np.asarray(cand.grasp[:2], dtype=float) - g
    return 1e3 * frame.metres_per_pixel() * float(err @ to_centre) / n


OFFSET_BINS_MM = (0.0, 2.0, OFF_CENTRE_MM, 4.0, 6.0, math.inf)
"""Table 2b's bins of the stem base's distance from the cell's centre (mm)."""


LEAN_BINS_MM = (0.0, 1.0, 2.0, 3.0, 5.0, 8.0, math.inf)
"""Table 2c's bins of the stem's lean: how far (mm, xy) its crown stands from its base."""


def grown_seedlings(data_dir, samples) -> list | None:
    """Each sample's seedling (sim.seedling), from its tray grown again (sim.truth.DatasetTruth);
    None when the folder's trays cannot be."""
    try:
        truth = DatasetTruth(data_dir)
        return [truth.world(s.tray).seedling(s.row, s.col) for s in samples]
    except ValueError:
        return None


def stem_leans_mm(grown) -> np.ndarray:
    """Each grown seedling's stem lean (mm): the crown's horizontal distance from the stem base."""
    return np.array([1e3 * float(np.hypot(*(g.crown[:2] - g.stem_base[:2]))) for g in grown])


BASE_BAND = 0.004
"""The seen stem base (seen_bases): the centre of the surfaces within this (m) of the lowest
one of those within the stem height of a cell's soil."""

SURVEY_LEAN_BINS_MM = (0.0, 3.0, 6.0, math.inf)
"""Table 2d's bins of the stem's lean."""


def seen_bases(data_dir: Path, samples, height: float | None = None) -> list:
    """Each sample's stem base as the tray camera's survey shows it: the (x, y) tray frame (m)
    centre of its lowest surfaces (BASE_BAND) among those within `height` (default the
    scenario's perception.stem_height) of its soil inside its opening
    (planning.empty_cells.cell_surfaces); None where it shows none. Each tray is
    grown again from its recorded seed and rendered as the folder's dataset.json renders it."""
    import json

    from planning.depth_model import survey_model
    from planning.empty_cells import cell_surfaces
    from sim.renderer import TrayRenderer
    from transplanter.scenario import PerceptionConfig, scenario_from_dict

    height = PerceptionConfig().stem_height if height is None else height
    have = json.loads((Path(data_dir) / "dataset.json").read_text())
    sc = scenario_from_dict({"camera": have["camera"], "scene": have["scene"]})
    truth = DatasetTruth(data_dir)
    renderer = TrayRenderer(camera_config=sc.camera, config=sc.scene)
    surveys, out = {}, []
    for s in samples:
        if s.tray not in surveys:
            world = truth.world(s.tray)
            renderer.set_world(world)
            shot = renderer.render(depth=True, label=False)
            surveys[s.tray] = survey_model(shot.depth, renderer.camera, world.world_model())
        survey = surveys[s.tray]
        pts = cell_surfaces(survey, (s.row, s.col))
        low = pts[pts[:, 2] <= survey.cell(s.row, s.col).substrate_z + height]
        out.append(low[low[:, 2] <= low[:, 2].min() + BASE_BAND, :2].mean(axis=0)
                   if len(low) else None)
    return out


def moved_onto(grasp, label: dict, xy) -> tuple[float, float, float, float]:
    """The crop-px grasp (u, v, phi, w) with its centre moved onto the tray point xy (m), its
    angle and opening kept."""
    frame = label["crop_frame"]
    _, _, phi, w = frame.grasp_to_tray(*grasp)
    return frame.grasp_to_crop(float(xy[0]), float(xy[1]), phi, w)


def first_clear(seedlings, clear) -> list:
    """Each seedling's first candidate (of its Detection, best first) that clear(sample, label,
    grasp in crop px) accepts, None where none is or the cell is called empty: what a verifier
    on the ground truth would pick from the network's list."""
    out = []
    for det, label, sample in seedlings:
        cands = () if det.empty else det.candidates
        out.append(next((c for c in cands if clear(sample, label, c.grasp)), None))
    return out


def pct(hits: list[bool]) -> str:
    return f"{100 * np.mean(hits):.1f} %" if hits else "n/a"


def substituted(cand, label: dict, part: str, width: float) -> tuple:
    """The candidate's grasp with the label's point, angle or width (or a constant width);
    "quality peak": the label's own angle and width at its quality peak (its point when the
    label has no map), what a network that learnt the quality target exactly would give."""
    u, v, phi, w = cand.grasp
    gu, gv, gphi, gw = label["grasp"]
    if part == "quality peak":
        peak = quality_peak(label)
        return (gu, gv, gphi, gw) if peak is None else (*peak, gphi, gw)
    return {"none": (u, v, phi, w), "point": (gu, gv, phi, w), "angle": (u, v, gphi, w),
            "width": (u, v, phi, gw), "point + width": (gu, gv, phi, gw),
            "angle + width": (u, v, gphi, gw), "constant width": (u, v, phi, width)}[part]


def draw(image: np.ndarray, label: dict, cand) -> np.ndarray:
    out = image.copy()
    region = np.asarray(label["region"], bool)
    out[region] = (0.6 * out[region] + 0.4 * np.array([60, 200, 60])).astype(np.uint8)
    for grasp, colour in ((label["grasp"], (0, 200, 0)), (cand.grasp, (230, 30, 30))):
        pts = np.rint(grasp_rectangle(*grasp)).astype(np.int32)
        cv2.polylines(out, [pts], True, colour, 2, cv2.LINE_AA)
    stem = np.rint(stem_px(label))
    cv2.circle(out, (int(stem.ravel()[0]), int(stem.ravel()[1])), 5, (40, 60, 255), -1)
    return out


def survey_table(data_dir: Path, seedlings, grown, leans: np.ndarray, scored, found) -> None:
    """Table 2d (see the module docstring) and its two lines."""
    bases = seen_bases(data_dir, [s for _, _, s in seedlings])
    seen = np.array([b is not None for b in bases])
    rows = []
    for name, mask in (("shows the stem", seen), ("does not", ~seen)):
        for lo, hi in zip(SURVEY_LEAN_BINS_MM[:-1], SURVEY_LEAN_BINS_MM[1:], strict=True):
            idx = np.flatnonzero(mask & (leans >= lo) & (leans < hi))
            rows.append((name, f"{lo:g}-{hi:g} mm" if math.isfinite(hi) else f"{lo:g} mm or more",
                         len(idx), pct([scored[i][0] for i in idx]),
                         pct([scored[i][1] for i in idx])))
    print(table(("the survey", "stem's lean", "seedlings", "reference 0.25", "region 0.25"), rows))
    errors = [1e3 * float(np.hypot(*(b - g.stem_base[:2])))
              for b, g in zip(bases, grown, strict=True) if b is not None]
    if errors:
        print(f"the stem base the survey shows, from the true one: median {np.median(errors):.2f}"
              f" mm, 90th percentile {np.percentile(errors, 90):.2f} mm ({len(errors)} of "
              f"{len(bases)} seedlings)")
    moved = [hit(moved_onto(d.best.grasp, lab, b), lab) if ok and b is not None else sc
             for (d, lab, _), ok, b, sc in zip(seedlings, found, bases, scored, strict=True)]
    far = np.flatnonzero(seen & (leans >= SURVEY_LEAN_BINS_MM[-2]))
    print(f"the best candidate moved onto the stem base the survey shows (angle and opening "
          f"kept): reference {pct([m[0] for m in moved])}, region {pct([m[1] for m in moved])} "
          f"(as predicted {pct([c[0] for c in scored])}, {pct([c[1] for c in scored])}); those "
          f"leaning {SURVEY_LEAN_BINS_MM[-2]:g} mm or more with the stem shown: "
          f"{pct([moved[i][0] for i in far])}, {pct([moved[i][1] for i in far])}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default="models/lrgn/weights.pt")
    ap.add_argument("--data", type=Path, required=True, help="a held-out dataset folder")
    ap.add_argument("--png", type=Path, help="write the missed shifted labels here (PNG)")
    ap.add_argument("--tiles", type=int, default=12, help="crops in the PNG (default 12)")
    ap.add_argument("--survey", action="store_true",
                    help="render each tray again: Table 2d (the stem base the survey shows)")
    args = ap.parse_args(argv)
    if not (args.data / "manifest.csv").is_file():
        print(f"bench_misses: {args.data} is not a dataset folder (make data)", file=sys.stderr)
        return 2
    if args.png is not None and args.png.suffix.lower() != ".png":
        print(f"bench_misses: --png must name a .png file, got {args.png}", file=sys.stderr)
        return 2
    detections, labels, empties = detect_split(GraspDetector(args.weights), args.data, "all",
                                               progress=True)
    samples = read_manifest(args.data, "all")
    try:
        clear_all = best_grasps_clear(args.data, samples, labels, best_grasps(detections))
    except ValueError as e:
        print(f"bench_misses: {e}", file=sys.stderr)
        clear_all = [None] * len(samples)
    clear = [bool(c) for c, e in zip(clear_all, empties, strict=True) if not e]
    checked = any(c is not None for c in clear_all)
    seedlings = [(d, lab, s) for d, lab, s, e in zip(detections, labels, samples, empties,
                                                     strict=True) if not e]
    shifts = np.array([shift_mm(lab) for _, lab, _ in seedlings])
    found = [not d.empty and d.best is not None for d, _, _ in seedlings]
    scored = [hit(d.best.grasp, lab) if ok else (False, False)
              for (d, lab, _), ok in zip(seedlings, found, strict=True)]
    groups = (("all", np.ones(len(seedlings), bool)),
              (f"reference within {SHIFT_MM:g} mm of the stem base", shifts < SHIFT_MM),
              ("shifted by the oracle", shifts >= SHIFT_MM))
    rows1 = [(name, int(sel.sum()), f"{np.median(shifts[sel]):.1f}" if sel.any() else "n/a",
              pct([scored[i][0] for i in np.flatnonzero(sel)]),
              pct([scored[i][1] for i in np.flatnonzero(sel)]),
              pct([clear[i] for i in np.flatnonzero(sel)]) if checked else "n/a")
             for name, sel in groups]
    print(f"{args.weights} on {args.data} ({len(seedlings)} seedlings, "
          f"{len(seedlings) - sum(found)} called empty):")
    print(table(("seedlings", "count", "median shift (mm)", "reference 0.25", "region 0.25",
                 "clear"), rows1))
    if checked:
        picks = first_clear(seedlings, DatasetTruth(args.data).crop_grasp_clear)
        some = [i for i, c in enumerate(picks) if c is not None]
        got = [hit(picks[i].grasp, seedlings[i][1]) for i in some]
        most = max(len(d.candidates) for d, _, _ in seedlings)
        print(f"on the {len(some)} seedlings one of whose {most} "
              f"candidates (at most) the truth accepts, the first such (what a verifier on the "
              f"ground truth picks) scores reference {pct([g[0] for g in got])}, region "
              f"{pct([g[1] for g in got])}; their best candidate "
              f"{pct([scored[i][0] for i in some])}, {pct([scored[i][1] for i in some])}; "
              f"no candidate is clear for {len(picks) - len(some)}")
    points = [point_figures(d.best, lab) if ok else None
              for (d, lab, _), ok in zip(seedlings, found, strict=True)]
    rows_p = []
    for name, sel in groups:
        got = [points[i] for i in np.flatnonzero(sel) if points[i] is not None]
        if got:
            stem_mm, peak_mm, inside = zip(*got, strict=True)
            rows_p.append((name, len(got), f"{np.median(stem_mm):.2f}",
                           f"{np.median(peak_mm):.2f}", f"{np.percentile(peak_mm, 75):.2f}",
                           pct(list(inside))))
    if rows_p:
        print(table(("best candidate's point", "seedlings", "to the stem base (mm, median)",
                     "to the label's quality peak (median)", "(75th percentile)",
                     "inside the label's clear placements"), rows_p))
    parts = np.array([offset_parts(lab) for _, lab, _ in seedlings])[shifts >= SHIFT_MM]
    if len(parts):
        along, across, opening = parts.T
        print(f"shifted references: offset along the closing direction {np.median(along):.1f} "
              f"mm, along the cotyledon axis {np.median(across):.1f} mm (medians); mostly along "
              f"the closing direction {100 * np.mean(along > across):.0f} %; opening "
              f"{np.median(opening):.1f} mm; the stem outside the fingers "
              f"{100 * np.mean(along > 0.5 * opening):.0f} %")
    mirrors = [mirror_clear(lab) for (_, lab, _), sh in zip(seedlings, shifts, strict=True)
               if sh >= SHIFT_MM]
    if any(m is not None for m in mirrors):
        print(f"shifted references whose placement mirrored through the stem base is clear too "
              f"(a tie): {sum(m is True for m in mirrors)} of "
              f"{sum(m is not None for m in mirrors)}")
    ratios = [d.best.grasp[3] / lab["grasp"][3]
              for (d, lab, _), ok in zip(seedlings, found, strict=True) if ok]
    if ratios:
        lo, mid, hi = np.percentile(ratios, [10, 50, 90])
        print(f"opening, predicted / label (the best candidate): {lo:.2f} / {mid:.2f} / "
              f"{hi:.2f} (10th / 50th / 90th percentile); label opening "
              f"{np.median([offset_parts(lab)[2] for _, lab, _ in seedlings]):.1f} mm (median); "
              f"a crop pixel {1e3 * seedlings[0][1]['crop_frame'].metres_per_pixel():.3f} mm "
              "(the first crop)")
    axis = np.array([axis_distance_px(lab) for _, lab, _ in seedlings])
    edges = np.quantile(axis, [0.0, 0.25, 0.5, 0.75, 1.0])
    rows3 = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (axis >= lo) & (axis <= hi)
        rows3.append((f"{lo:.0f}-{hi:.0f}", int((sel & (shifts < SHIFT_MM)).sum()),
                      pct([scored[i][0] for i in np.flatnonzero(sel & (shifts < SHIFT_MM))]),
                      int((sel & (shifts >= SHIFT_MM)).sum()),
                      pct([scored[i][0] for i in np.flatnonzero(sel & (shifts >= SHIFT_MM))])))
    print(table(("cell's distance from the camera axis (px)", "at the stem base", "reference 0.25",
                 "shifted", "reference 0.25"), rows3))
    offsets = np.array([centre_offset_mm(lab) for _, lab, _ in seedlings])
    edge = np.array([is_edge(lab) for _, lab, _ in seedlings], bool)
    bins = [(f"{lo:g}-{hi:g} mm from the centre" if math.isfinite(hi) else f"{lo:g} mm or more",
             (offsets >= lo) & (offsets < hi) & ~edge)
            for lo, hi in zip(OFFSET_BINS_MM[:-1], OFFSET_BINS_MM[1:], strict=True)]
    rows4 = []
    for name, sel in [*bins, (f"edge seedlings (within {EDGE_MM:g} mm of a wall)", edge)]:
        idx = np.flatnonzero(sel)
        pulls = [centre_pull_mm(seedlings[i][0].best, seedlings[i][1]) for i in idx if found[i]]
        rows4.append((name, len(idx), int((shifts[idx] < SHIFT_MM).sum()),
                      pct([scored[i][0] for i in idx]), pct([scored[i][1] for i in idx]),
                      f"{np.median(pulls):+.2f}" if pulls else "n/a"))
    print(table(("stem base", "seedlings", "at the stem base", "reference 0.25", "region 0.25",
                 "pull toward the centre (mm, median)"), rows4))
    grown = grown_seedlings(args.data, [s for _, _, s in seedlings])
    if grown is not None:
        seen = np.array([lab["crop_frame"].camera.sees(g.crown)  # the label's camera
                         for (_, lab, _), g in zip(seedlings, grown, strict=True)])
        print(f"crowns outside the tray camera's image: {int((~seen).sum())} of {len(seen)} "
              f"seedlings, reference {pct([scored[i][0] for i in np.flatnonzero(~seen)])}, "
              f"region {pct([scored[i][1] for i in np.flatnonzero(~seen)])} (the others: "
              f"{pct([scored[i][0] for i in np.flatnonzero(seen)])}, "
              f"{pct([scored[i][1] for i in np.flatnonzero(seen)])})")
        leans = stem_leans_mm(grown)
        rows5 = []
        for lo, hi in zip(LEAN_BINS_MM[:-1], LEAN_BINS_MM[1:], strict=True):
            idx = np.flatnonzero((leans >= lo) & (leans < hi))
            at = [i for i in idx if shifts[i] < SHIFT_MM and points[i] is not None]
            rows5.append((f"{lo:g}-{hi:g} mm" if math.isfinite(hi) else f"{lo:g} mm or more",
                          len(idx), len(at), pct([scored[i][0] for i in idx]),
                          pct([scored[i][1] for i in idx]),
                          f"{np.median([points[i][0] for i in at]):.2f}" if at else "n/a"))
        print(table(("stem's lean (crown from stem base, mm)", "seedlings", "at the stem base",
                     "reference 0.25", "region 0.25",
                     "best point to the stem base, those at it (mm, median)"), rows5))
        if args.survey:
            survey_table(args.data, seedlings, grown, leans, scored, found)
    width = float(np.median([lab["grasp"][3] for _, lab, _ in seedlings]))
    rows2 = []
    for part in ("none", "point", "angle", "width", "point + width", "angle + width",
                 "constant width", "quality peak"):
        hits = [hit(substituted(d.best, lab, part, width), lab) if ok else (False, False)
                for (d, lab, _), ok in zip(seedlings, found, strict=True)]
        name = {"constant width": f"constant width {width:.0f} px (the labels' median)",
                "quality peak": "the label's angle and width at its quality peak (the quality "
                "target learnt exactly)", "none": "as predicted"}.get(part, f"label's {part}")
        rows2.append((name, pct([h[0] for h in hits]), pct([h[1] for h in hits])))
    print(table(("best candidate", "reference 0.25", "region 0.25"), rows2))
    if args.png is not None:
        misses = [draw(load_image(s.image), lab, d.best)
                  for (d, lab, s), ok, sh, sc in zip(seedlings, found, shifts, scored,
                                                      strict=True)
                  if ok and sh >= SHIFT_MM and not sc[0]][: args.tiles]
        if misses:
            write_bytes_atomic(args.png, png_bytes(crop_grid(misses, 4, tile=350)))
            print(f"bench_misses: {len(misses)} missed shifted labels drawn in {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
