"""Faults of a real machine, simulated: what the machine sees and believes, and picks that fail.

A `FaultConfig` (a scenario's `faults:` section) says how the machine's sensors and its belief
differ from the world the damage audit measures, and how often a pick goes wrong:

* calibration: the overhead and the head camera stand where their calibration does not put
  them (`true_camera`: the camera's real pose; the machine keeps the calibrated CameraModel);
* depth images: Gaussian noise along the ray and dropout, pixels with no return that read 0
  as a real sensor's do (`degrade_depth`; planning.depth_model fills them conservatively);
* the colour image: the light box's lights dimmer or brighter and of another colour
  temperature (`lit_scene`: the SceneConfig the camera renders with), sensor noise and blur
  (`degrade_color`);
* the world moves after the photograph: the tray is pushed (`tray_displacement`, tray frame)
  and seedlings lean (`lean_world`), so the photograph shows the tray as it stood, the head
  camera's captures and the fingers meet it as it stands;
* picks fail: a grip slips and leaves its plug, a plug drops during the carry, a plug breaks
  and leaves part of its substrate (`FaultSampler.pick_outcome`; sim.pick_outcome: the tray and
  the fingers after each).

The random faults draw from `FaultConfig.seed` (`FaultSampler`), so a faulty run is as
reproducible as a perfect one. SI units (m, s), angles in degrees (a config a person edits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from planning.config import require
from planning.frames import CameraModel
from planning.world_model import WorldModel
from sim.scene import SceneConfig

LEAN_KINDS = ("leaf", "stem")
"""The part kinds a leaning seedling tilts (its plug stays in the soil)."""

LUMINANCE = (0.2126, 0.7152, 0.0722)
"""Rec. 709 luminance of linear (r, g, b)."""

WHITE_K = 6500.0
"""The light box's colour temperature (K): lights of this temperature are white (1, 1, 1)."""

PICK_FAULTS = {"slipped": "slip_rate", "dropped": "drop_rate", "broken": "break_rate"}
"""The failed outcomes of a pick attempt (sim.pick_outcome.PICK_OUTCOMES) and their rates."""

PICK_STREAM = 17
"""The pick outcomes' entropy word beside the seed (the other draws spawn from [seed, 16])."""


def _vector(value, n: int, name: str) -> None:
    require(len(value) == n and all(math.isfinite(float(v)) for v in value), name,
            f"must be {n} finite numbers, got {value}")


@dataclass(frozen=True)
class FaultConfig:
    """The faults of one run (see the module docstring); every default is a perfect machine."""

    seed: int = 0  # draws of the random faults: noise, dropout, which seedlings lean and where
    camera_translation: tuple[float, float, float] = (0.0, 0.0, 0.0)  # overhead camera: true
    # position minus the calibrated one, tray frame (m)
    camera_rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # overhead camera: true
    # orientation's error, rotations about the tray's x, y, z axes at the optical centre (deg)
    head_camera_translation: tuple[float, float, float] = (0.0, 0.0, 0.0)  # head camera, as
    # camera_translation (m): where it stands beside the wrist minus its calibrated mount
    head_camera_rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # head camera (deg)
    depth_noise: float = 0.0  # both depth images: Gaussian sigma along each ray (m)
    depth_dropout: float = 0.0  # both depth images: fraction of pixels with no return (read 0)
    tray_offset: tuple[float, float] = (0.0, 0.0)  # the tray moves after the photograph:
    # x, y in the tray frame (m)
    tray_yaw_deg: float = 0.0  # ... and turns about its centre's vertical (deg)
    light_intensity: float = 1.0  # overhead image: every light's intensity times this
    light_temperature: float = WHITE_K  # overhead image: the lights' colour temperature (K)
    image_noise: float = 0.0  # overhead colour image: Gaussian sigma (grey levels of 255)
    image_blur: float = 0.0  # overhead colour image: Gaussian blur sigma (px)
    lean_deg: float = 0.0  # seedlings lean after the photograph by this (deg) about the stem
    # base, each in a random direction
    lean_fraction: float = 1.0  # ... this fraction of the seedlings (drawn from seed)
    slip_rate: float = 0.0  # probability per pick attempt that the grip slips: the plug stays
    # in its cell, the fingers lift empty
    drop_rate: float = 0.0  # ... that the plug drops during the carry, before the place
    break_rate: float = 0.0  # ... that the plug breaks: the seedling rises with the upper part
    # of its plug, the rest of the substrate stays in the cell

    def __post_init__(self) -> None:
        require(not isinstance(self.seed, bool) and self.seed >= 0, "seed",
                f"must be a non-negative integer, got {self.seed}")
        for name in ("camera_translation", "camera_rotation_deg", "head_camera_translation",
                     "head_camera_rotation_deg"):
            _vector(getattr(self, name), 3, name)
        _vector(self.tray_offset, 2, "tray_offset")
        for name in ("depth_noise", "image_noise", "image_blur", "lean_deg"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, name, f"must be >= 0, got {value}")
        require(0.0 <= self.depth_dropout < 1.0, "depth_dropout",
                f"must lie in [0, 1), got {self.depth_dropout}")
        require(0.0 <= self.lean_fraction <= 1.0, "lean_fraction",
                f"must lie in [0, 1], got {self.lean_fraction}")
        for name in PICK_FAULTS.values():
            value = getattr(self, name)
            require(0.0 <= value <= 1.0, name,
                    f"must be a probability per pick attempt in [0, 1], got {value}")
        total = sum(getattr(self, name) for name in PICK_FAULTS.values())
        require(total <= 1.0, "slip_rate + drop_rate + break_rate",
                f"must not exceed 1 (one outcome per pick attempt), got {total:g}")
        require(math.isfinite(self.tray_yaw_deg) and abs(self.tray_yaw_deg) <= 45.0,
                "tray_yaw_deg", f"must lie in [-45, 45] deg, got {self.tray_yaw_deg}")
        require(math.isfinite(self.light_intensity) and self.light_intensity > 0.0,
                "light_intensity", f"must be > 0 (1: the light box's), got "
                f"{self.light_intensity}")
        require(1000.0 <= self.light_temperature <= 25000.0, "light_temperature",
                f"must lie in [1000, 25000] K, got {self.light_temperature}")

    @property
    def perfect(self) -> bool:
        """Whether no fault is set (the seed aside)."""
        return replace(self, seed=0) == FaultConfig()

    def active(self) -> dict[str, object]:
        """{key: value} of the faults that differ from a perfect machine."""
        perfect = FaultConfig()
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name != "seed" and getattr(self, f.name) != getattr(perfect, f.name)}


def pose_error(translation, rotation_deg) -> np.ndarray:
    """(4, 4) the error E of a pose, applied on the left at the pose's own origin: the true pose
    of a frame calibrated at (R, p) is (R_E R, p + t) with R_E the rotations about x, y, z (deg,
    extrinsic, in that order) and t the translation (m)."""
    from scipy.spatial.transform import Rotation

    E = np.eye(4)
    E[:3, :3] = Rotation.from_euler("xyz", np.asarray(rotation_deg, float),
                                    degrees=True).as_matrix()
    E[:3, 3] = np.asarray(translation, float)
    return E


def true_camera(camera: CameraModel, translation, rotation_deg) -> CameraModel:
    """Where a camera calibrated as `camera` (tray frame) really stands (pose_error): the same
    intrinsics, orientation R_E R_TC, position p_TC + t."""
    E = pose_error(translation, rotation_deg)
    return replace(camera, R_TC=E[:3, :3] @ camera.R_TC, p_TC=camera.p_TC + E[:3, 3])


def tray_displacement(offset, yaw_deg: float) -> np.ndarray:
    """(4, 4) X_T0T1: the tray's pose after it moved (T1) in its frame before (T0), a turn of
    yaw_deg about the vertical through its centre (the frame origin) and a shift offset (x, y)
    m; X_WT1 = X_WT0 X_T0T1."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    X = np.eye(4)
    X[:2, :2] = [[c, -s], [s, c]]
    X[:2, 3] = np.asarray(offset, float)
    return X


def light_rgb(kelvin: float) -> tuple[float, float, float]:
    """The colour (r, g, b) in [0, 1], linear, of a light of colour temperature `kelvin`
    relative to the light box's WHITE_K (white): the Planckian locus (colour-science, Kang
    2002) in linear sRGB, divided by WHITE_K's, scaled so its largest component is 1."""
    if kelvin == WHITE_K:
        return (1.0, 1.0, 1.0)
    import colour

    def srgb(t: float) -> np.ndarray:
        xy = colour.temperature.CCT_to_xy(t, method="Kang 2002")
        return np.asarray(colour.XYZ_to_sRGB(colour.xy_to_XYZ(xy), apply_cctf_encoding=False))

    rgb = np.clip(srgb(kelvin) / srgb(WHITE_K), 0.0, None)
    return tuple(float(v) for v in rgb / rgb.max())


def lit_scene(scene: SceneConfig, config: FaultConfig) -> SceneConfig:
    """`scene` with the lights of `config`: the colour of light_temperature (light_rgb), every
    intensity times light_intensity and divided by that colour's luminance (Rec. 709 weights),
    so that a colour temperature changes the hue of the light, not its brightness."""
    if config.light_intensity == 1.0 and config.light_temperature == WHITE_K:
        return scene
    rgb = light_rgb(config.light_temperature)
    gain = config.light_intensity / float(np.dot(LUMINANCE, rgb))
    return replace(scene, head_light=scene.head_light * gain,
                   fill_light=scene.fill_light * gain, light_rgb=rgb)


def degrade_depth(depth: np.ndarray, sigma: float, dropout: float,
                  rng: np.random.Generator) -> np.ndarray:
    """A depth image (H, W) m as a noisy sensor gives it: Gaussian noise of `sigma` m on every
    reading (finite, > 0), then a `dropout` fraction of all pixels with no return (0)."""
    out = np.array(depth, dtype=np.float32)
    if sigma > 0.0:
        valid = np.isfinite(out) & (out > 0.0)
        out[valid] += rng.normal(0.0, sigma, int(valid.sum())).astype(np.float32)
    if dropout > 0.0:
        out[rng.random(out.shape) < dropout] = 0.0
    return out


def degrade_color(rgb: np.ndarray, noise: float, blur: float,
                  rng: np.random.Generator) -> np.ndarray:
    """A colour image (H, W, 3) uint8 blurred (Gaussian, sigma `blur` px) and then noisy
    (Gaussian, sigma `noise` grey levels), clipped to [0, 255]."""
    import cv2

    out = np.asarray(rgb)
    if blur > 0.0:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=blur, sigmaY=blur)
    if noise > 0.0:
        out = np.clip(out.astype(np.float32) + rng.normal(0.0, noise, out.shape), 0, 255)
    return np.ascontiguousarray(out, dtype=np.uint8)


def lean_world(world: WorldModel, lean_deg: float, fraction: float,
               rng: np.random.Generator) -> WorldModel:
    """`world` with a `fraction` of its seedlings leaning `lean_deg` further, each about a
    horizontal axis of random direction through its stem base at the soil (tray frame): what
    stands above the soil turns, the stem in the soil, the plugs, walls and soil stay; each
    leaning cell's canopy_top_z follows its leaves."""
    if lean_deg == 0.0 or fraction == 0.0:
        return world
    from scipy.spatial.transform import Rotation

    planted = [c for c in world.cells if c.stem_base is not None]
    chosen = [c for c in planted if rng.random() < fraction]
    turns = {}
    for c in chosen:
        heading = rng.uniform(0.0, 2.0 * math.pi)  # the direction the top moves to
        axis = np.array([-math.sin(heading), math.cos(heading), 0.0])
        R = Rotation.from_rotvec(math.radians(lean_deg) * axis).as_matrix()
        base = np.array([c.stem_base[0], c.stem_base[1], c.substrate_z])
        turns[(c.row, c.col)] = (R, base)
    parts = []
    tops: dict[tuple[int, int], float] = {}
    for part in world.parts:
        turn = turns.get(None if part.cell is None else tuple(part.cell))
        if turn is not None and part.kind in LEAN_KINDS:
            R, base = turn
            v = np.asarray(part.vertices, dtype=float)
            above = v[:, 2] > base[2]  # the stem bends at the soil; what is in it stays
            v = v.copy()
            v[above] = (v[above] - base) @ R.T + base
            part = replace(part, vertices=v)
            key = tuple(part.cell)
            tops[key] = max(tops.get(key, -np.inf), float(part.vertices[:, 2].max()))
        parts.append(part)
    cells = tuple(replace(c, canopy_top_z=tops[(c.row, c.col)]) if (c.row, c.col) in tops
                  else c for c in world.cells)
    return replace(world, cells=cells, parts=tuple(parts))


class FaultSampler:
    """The random draws of one run's faults, one generator per use (so that, e.g., the number
    of head captures does not change the overhead image's noise): `depth(image)`,
    `color(image)` degrade an image as the config says; `lean(world)` leans its seedlings;
    `pick_outcome(cell, attempt)` says what a pick attempt does."""

    def __init__(self, config: FaultConfig):
        self.config = config
        seq = np.random.SeedSequence([config.seed, 16])
        self._depth, self._color, self._lean = (np.random.default_rng(s)
                                                for s in seq.spawn(3))

    def depth(self, image: np.ndarray) -> np.ndarray:
        c = self.config
        if c.depth_noise == 0.0 and c.depth_dropout == 0.0:
            return image
        return degrade_depth(image, c.depth_noise, c.depth_dropout, self._depth)

    def color(self, image: np.ndarray) -> np.ndarray:
        c = self.config
        if c.image_noise == 0.0 and c.image_blur == 0.0:
            return image
        return degrade_color(image, c.image_noise, c.image_blur, self._color)

    def lean(self, world: WorldModel) -> WorldModel:
        return lean_world(world, self.config.lean_deg, self.config.lean_fraction, self._lean)

    def pick_outcome(self, cell: tuple[int, int], attempt: int) -> str:
        """What pick attempt `attempt` (0 the first) of `cell` (row, col) does: "held",
        "slipped", "dropped" or "broken" (sim.pick_outcome), with the config's rates. A pure
        function of (seed, cell, attempt), drawn on a generator of its own: the order and
        number of picks change neither it nor any other draw."""
        row, col = (int(v) for v in cell)
        if min(row, col, int(attempt)) < 0 or isinstance(attempt, bool):
            raise ValueError(f"pick_outcome: cell {tuple(cell)} and attempt {attempt} must be "
                             "non-negative integers")
        c = self.config
        if c.slip_rate == c.drop_rate == c.break_rate == 0.0:
            return "held"
        u = np.random.default_rng([c.seed, PICK_STREAM, row, col, int(attempt)]).random()
        for outcome, name in PICK_FAULTS.items():
            u -= getattr(c, name)
            if u < 0.0:
                return outcome
        return "held"
