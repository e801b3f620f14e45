"""Grasps from photographs the training camera never took, against the trays' own labels.

Held-out trays (dataset seed 2000, the model card's held-out seed; labels with its 4 mm
regions) are rendered by the simulator and photographed:

* by the training camera, through the system's pipeline (its colour and depth drawn straight
  down: the top view the shipped weights were trained on) -- the nominal figure -- and as a
  photograph through `transplanter detect`'s (transplanter.photo: the tray found in the image,
  rectified, no depth);
* by other cameras, through detect's pipeline only (the system's needs the camera's pose):
  other heights (farther, with a longer lens: nearer a top view), a tilt, other
  resolutions, JPEG quality 70, the tray turned and shifted in the frame, other lights;
* with an appearance training never saw (white or grey tray plastic, another substrate colour,
  more leaf-colour variation, yellower leaves), through both pipelines.

Every detection is scored by the evaluate metric (transplanter.perception.evaluate, both
protocols, Jaccard 0.25) against the labels of the nominal crops: a photograph's grasp is
taken to the tray frame by its own crop's frame and into the nominal crop by the label's. Where
detect cannot find the tray's outline, the row uses the true corners (as `--corners` by hand)
and says so. "vs photo" is the change against the training camera's photograph in the same
run.

    .venv/bin/python benchmarks/bench_photo.py [--tray-type 128] [--trays 2] \\
        [--results docs/results.md]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from results_page import machine, provenance, publish, table
from tqdm import tqdm

from sim.camera import CameraConfig, camera_model, photo_camera
from sim.crops import crop_frames, cut_view_crops
from sim.dataset import tray_seed
from sim.labels import dense_labels
from sim.renderer import TrayRenderer
from sim.scene import SceneConfig
from sim.trays import tray_standard
from sim.world import grow_tray
from sim.world_config import WorldConfig
from transplanter.perception.decoding import Candidate, Detection
from transplanter.perception.detector import GraspDetector
from transplanter.perception.evaluate import score_detections
from transplanter.photo import detect_photo
from transplanter.scenario import PerceptionConfig

HELD_OUT_SEED = 2000
"""The dataset seed of the model card's held-out trays (no training folder grows from it)."""

LABEL_REGION_RADIUS = 0.004
"""The held-out labels' region radius (m), models/lrgn/dataset.yaml's."""


@dataclass(frozen=True)
class Condition:
    """One row: a photograph camera (photo_camera's arguments; None: the training camera's),
    scene (lights) and world (appearance) overrides, a JPEG quality (None: PNG), and whether
    the system's top-view pipeline runs too."""

    name: str
    camera: dict | None = None
    scene: dict = field(default_factory=dict)
    world: dict = field(default_factory=dict)
    jpeg: int | None = None
    system: bool = False


NOMINAL = CameraConfig()
LENS = dict(width=NOMINAL.width, height=NOMINAL.height, fov_y_deg=NOMINAL.fov_y_deg,
            height_above_tray=NOMINAL.height_above_tray)
CONDITIONS = (
    Condition("training camera", system=True),
    Condition("camera 0.45 m high", camera=LENS | {"height_above_tray": 0.45}),
    Condition("camera 0.65 m high", camera=LENS | {"height_above_tray": 0.65}),
    Condition("camera 2 m high, a 4x longer lens",
              camera=LENS | {"height_above_tray": 2.0, "fov_y_deg": 10.64}),
    Condition("camera 4 m high, an 8x longer lens",
              camera=LENS | {"height_above_tray": 4.0, "fov_y_deg": 5.33}),
    Condition("tilted 3 deg", camera=LENS | {"tilt_deg": 3.0}),
    Condition("1920 x 1080", camera=LENS | {"width": 1920, "height": 1080}),
    Condition("1280 x 720", camera=LENS | {"width": 1280, "height": 720}),
    Condition("JPEG quality 70", jpeg=70),
    Condition("turned 15 deg, shifted 25 mm (0.6 m)",
              camera=LENS | {"height_above_tray": 0.6, "yaw_deg": 15.0,
                             "shift": (0.025, -0.01)}),
    Condition("dimmer light (0.6)", scene={"head_light": 0.6, "fill_light": 0.3}),
    Condition("warm light", scene={"light_rgb": (1.0, 0.85, 0.65)}),
    Condition("no side lights", scene={"fill_light": 0.0}),
    Condition("white tray", world={"tray_rgba": (0.92, 0.92, 0.90, 1.0)}, system=True),
    Condition("grey tray", world={"tray_rgba": (0.45, 0.45, 0.47, 1.0)}, system=True),
    Condition("light substrate", world={"substrate_rgba": (0.50, 0.40, 0.28, 1.0)},
              system=True),
    Condition("leaf colour variation 0.25", world={"colour_variation": 0.25}, system=True),
    Condition("yellower leaves", world={"leaf_rgba": (0.40, 0.55, 0.14, 1.0)}, system=True),
)


def moved_detection(det: Detection, crop_frame, label_frame) -> Detection:
    """det (in crop_frame's pixels) with every candidate in label_frame's pixels, through the
    tray frame."""
    cands = []
    for c in det.candidates:
        u, v, phi, w = label_frame.grasp_to_crop(*crop_frame.grasp_to_tray(*c.grasp))
        cands.append(Candidate(u, v, phi % np.pi, w, c.score))
    return replace(det, candidates=tuple(cands))


def true_corners(camera, standard) -> np.ndarray:
    """The tray's rim corners seen by `camera` (photograph px), as a user would click them."""
    h = 0.5 * np.array([standard.length, standard.width])
    return camera.project(np.array([[-h[0], -h[1], 0], [h[0], -h[1], 0], [h[0], h[1], 0],
                                    [-h[0], h[1], 0]]))


def jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise OSError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tray-type", type=int, default=128)
    ap.add_argument("--trays", type=int, default=2)
    ap.add_argument("--weights", default=None, help="default: the shipped weights")
    ap.add_argument("--results", default=None,
                    help="rewrite the results page's section 'photo' (docs/results.md)")
    args = ap.parse_args()
    weights = args.weights or PerceptionConfig().weights_path()
    detector = GraspDetector(weights)
    standard = tray_standard(args.tray_type)
    base = WorldConfig(tray_type=args.tray_type, label_region_radius=LABEL_REGION_RADIUS)
    seeds = [tray_seed(HELD_OUT_SEED, i) for i in range(args.trays)]
    nominal_camera = camera_model(NOMINAL)
    worlds = [grow_tray(base, s) for s in seeds]
    frames = [crop_frames(nominal_camera, w.world_model()) for w in worlds]
    labels, empties = [], []
    for w, fr in zip(tqdm(worlds, desc="labels", unit="tray"), frames, strict=True):
        for row, col, frame in fr:
            label = dense_labels(w, row, col, frame, detector.view)
            labels.append(label | {"crop_frame": frame})
            empties.append(w.seedling(row, col) is None)
    rows, photo_ref = [], None
    for cond in tqdm(CONDITIONS, desc="conditions", unit="row"):
        renderer = None
        photo_dets, system_dets, given = [], [], 0
        for seed, fr in zip(seeds, frames, strict=True):
            world = grow_tray(replace(base, **cond.world), seed)
            camera = photo_camera(**cond.camera) if cond.camera else None
            if renderer is None:
                reach = (camera.p_TC[2] if camera else 0.0) + 1.0  # clipping beyond the table
                lens = replace(NOMINAL, far=max(NOMINAL.far, reach),
                               depth_max=max(NOMINAL.depth_max, reach))
                renderer = TrayRenderer(world, camera_config=lens,
                                        config=SceneConfig(**cond.scene), camera=camera)
            else:
                renderer.set_world(world)
            shot = renderer.render(depth=cond.system, label=False)
            photo = jpeg(shot.rgb, cond.jpeg) if cond.jpeg else shot.rgb
            try:
                result = detect_photo(photo, args.tray_type, detector,
                                      camera_height=renderer.camera.p_TC[2])
            except ValueError:
                given += 1
                result = detect_photo(photo, args.tray_type, detector,
                                      true_corners(renderer.camera, standard),
                                      camera_height=renderer.camera.p_TC[2])
            photo_dets += [moved_detection(d, c.frame, f) for d, c, (_, _, f) in
                           zip(result.detections, result.crops, fr, strict=True)]
            if cond.system:
                crops = cut_view_crops(detector.view, shot.rgb, shot.depth, renderer.camera,
                                       world.world_model())
                system_dets += detector.detect_cells(crops)
        photo_score = score_detections(photo_dets, labels, empties)
        system_score = score_detections(system_dets, labels, empties) if cond.system else None
        if photo_ref is None:
            photo_ref = photo_score
        rows.append((cond, given, photo_score, system_score))
    text = [provenance(["python", "benchmarks/bench_photo.py", *sys.argv[1:]]),
            f"{machine()}; {args.trays} held-out {args.tray_type}-cell trays (dataset seed "
            f"{HELD_OUT_SEED}), {photo_ref['counts']['seedlings']} seedlings; "
            f"{detector.backend}; Jaccard 0.25, the label's reference grasp / any grasp of its "
            "region.", ""]

    def pct(x):
        return "n/a" if x is None else f"{100 * x:.1f} %"

    out = []
    for cond, given, p, s in rows:
        delta = 100 * (p["accuracy_region"]["0.25"] - photo_ref["accuracy_region"]["0.25"])
        out.append((cond.name, "found" if not given else f"given on {given} of {args.trays}",
                    pct(s["accuracy"]["0.25"]) if s else "",
                    pct(s["accuracy_region"]["0.25"]) if s else "",
                    pct(p["accuracy"]["0.25"]), pct(p["accuracy_region"]["0.25"]),
                    f"{delta:+.1f}", pct(p["empty_recall"])))
    text.append(table(("photograph", "outline", "system top view: reference", "region",
                       "detect: reference", "region", "vs photo (points)",
                       "detect: empty recall"), out))
    publish("\n".join(text), args.results, "photo")


if __name__ == "__main__":
    main()
