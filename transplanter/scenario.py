"""The scenario of one full-system run: a typed tree of plain-data configs, loaded from YAML.

A scenario names everything `transplanter simulate` needs: how the tray is grown (sim.world), the
camera and the Drake scene (sim.camera, sim.scene), the pick-and-place motion (planning.motion),
the verifier's clearances (planning.verifier; its safe height is the motion's), the pick contract
(planning.pick: one for the oracle's labels, the verifier, refinement and the motion), the
perception and verification modes, the destination of the plugs, the cell order, the damage
audit, the faults of the machine (sim.faults: what it sees and believes wrong, never the truth
the audit measures) and the registration that notices them (planning.registration). Every
field has a default (the built-in default scenario is a 128-cell pepper tray); `load_scenario
(path)` reads a YAML file with planning.config, so an unknown key, a wrong type or an impossible
value is a one-line ValueError naming the field (e.g. `pick.insertion_depth: ...`).

SI units throughout (m, rad, s); the YAML is the same numbers a person can edit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, get_args

from planning.config import from_dict, load_yaml, require, require_choices, to_dict
from planning.head import HeadConfig, HeadLayout
from planning.motion import MotionConfig
from planning.pick import PickContract
from planning.placement import RefineConfig
from planning.registration import RegistrationConfig
from planning.verification import DepthSource, VerifyMode
from planning.verifier import VerifierConfig
from sim.camera import CameraConfig, GripperCameraConfig, HeadCameraConfig
from sim.faults import FaultConfig
from sim.scene import SceneConfig
from sim.trays import tray_standard
from sim.world_config import WorldConfig

REPO_ROOT = Path(__file__).resolve().parent.parent

DEFAULT_WEIGHTS = "models/lrgn/weights.pt"
"""The shipped LRGN weights (relative paths are taken from the repository root)."""

DEFAULT_TIME_STEP = 0.01
"""The plant's step (s) in a scenario, one planner and plug-carrier update and one damage-audit
sample (the discrete plant's state does not change between steps): the coarsest step at which
the audit still finds the damage a finer step finds, since the step count sets the simulation's
cost (docs/results.md, "The full system's simulation cost"; docs/experiments.md, "The plant's
time step")."""

PerceptionMode = Literal["lrgn", "oracle", "fixed"]
"""lrgn: the shipped network; oracle: the ground-truth labels (perfect perception); fixed: what a
conventional machine does (cell centre, angle 0, a fixed opening)."""

PERCEPTION_MODES: tuple[str, ...] = get_args(PerceptionMode)

Precision = Literal["auto", "bf16", "fp32"]
"""LRGN inference: auto (bf16 only where the CPU has AMX / AVX512-BF16), bf16 or fp32."""

Order = Literal["serpentine", "row-major"]
"""Cell order: serpentine (row 0 along +x, row 1 back along -x, ...) or row by row along +x."""

PICK_SECTIONS = ("world", "verifier", "motion")
"""The sections whose configs carry a pick contract: the scenario hands each its own `pick`
(Scenario.world_config, verifier_config, motion_config); they set none of their own."""


@dataclass(frozen=True)
class PerceptionConfig:
    """How cells are perceived (see PERCEPTION_MODES). A cell the detector calls empty is
    still tried when the tray camera's survey of its depth image shows a surface within
    `central_fraction` x its opening of its centre (planning.empty_cells.
    central_surface; 0 turns this off) or one no higher than `stem_height` above its soil, its
    stem (stem_surface; 0 turns this off). With `exposure`, LRGN sees the image corrected to the
    light box's light on the tray's deck (transplanter.perception.exposure)."""

    mode: PerceptionMode = "lrgn"  # lrgn, oracle or fixed
    weights: str = DEFAULT_WEIGHTS  # LRGN checkpoint or .onnx export (relative: from the repo root)
    precision: Precision = "auto"  # LRGN inference: auto, bf16 or fp32 (Precision)
    candidates: int = 5  # ranked candidates per cell handed to the verifier (LRGN: region peaks)
    angles_per_peak: int = 3  # LRGN: best angle classes tried at each region peak, best first
    crop_size: int = 350  # cell crop side (px), the paper's
    crop_margin: float = 1.5  # crop side / cell pitch (shows the neighbours' overhanging leaves)
    fixed_opening_fraction: float = 0.6  # fixed mode: opening = this x the cell's top opening
    central_fraction: float = 0.3  # LRGN: a surface seen this x opening from the centre
    stem_height: float = 0.012  # LRGN: a surface seen this low over a cell's soil (m): its stem
    exposure: bool = True  # LRGN: correct exposure and white balance on the tray's deck
    deck_rgb: tuple[float, float, float] = (22.0, 22.0, 25.5)  # the deck's colour (median,
    # grey levels) in the tray camera's image under the light box, as fault-free renders show it
    denoise_above: float = 10.0  # LRGN: smooth the image when the deck's noise exceeds this
    # (grey levels, sigma; 0: never)

    def __post_init__(self) -> None:
        require_choices(self)
        require(self.candidates >= 1, "candidates", f"must be >= 1, got {self.candidates}")
        require(self.angles_per_peak >= 1, "angles_per_peak",
                f"must be >= 1, got {self.angles_per_peak}")
        require(self.crop_size > 0, "crop_size", f"must be > 0 px, got {self.crop_size}")
        require(self.crop_margin > 0, "crop_margin", f"must be > 0, got {self.crop_margin}")
        require(0.0 < self.fixed_opening_fraction <= 1.0, "fixed_opening_fraction",
                f"must lie in (0, 1], got {self.fixed_opening_fraction}")
        require(0.0 <= self.central_fraction <= 0.5, "central_fraction",
                f"must lie in [0, 0.5], got {self.central_fraction}")
        require(0.0 <= self.stem_height <= 0.025, "stem_height",
                f"must lie in [0, 0.025] m (neighbours' leaves come down to about 0.029), "
                f"got {self.stem_height}")
        require(len(self.deck_rgb) == 3 and all(2.0 <= v <= 255.0 for v in self.deck_rgb),
                "deck_rgb", f"must be 3 grey levels in [2, 255], got {self.deck_rgb}")
        require(self.denoise_above >= 0.0, "denoise_above",
                f"must be >= 0 grey levels (0: never), got {self.denoise_above}")

    def weights_path(self) -> Path:
        """The weights file as an absolute path (relative ones from the repository root)."""
        p = Path(self.weights).expanduser()
        return p if p.is_absolute() else REPO_ROOT / p


@dataclass(frozen=True)
class PickCheckConfig:
    """A pick checked after it happens (planning.pick_check): the head camera over the cell
    after the lift, the gripper camera under the held plug before the place; what the machine
    does with a pick that failed."""

    retries: int = 1  # picks of a cell again after its plug stayed in it ("plug left")
    gripper_camera: GripperCameraConfig = field(default_factory=GripperCameraConfig)
    reject_W: tuple[float, float] = (0.30, 0.15)  # TCP (x, y) world over the reject bin, where
    # a broken plug is let go (m): beside the gripper camera, off every tray

    def __post_init__(self) -> None:
        require(not isinstance(self.retries, bool) and self.retries >= 0, "pick_check.retries",
                f"must be a non-negative integer, got {self.retries}")
        require(len(self.reject_W) == 2 and all(math.isfinite(v) for v in self.reject_W),
                "pick_check.reject_W", f"must be 2 finite numbers (x, y), got {self.reject_W}")


@dataclass(frozen=True)
class DestinationConfig:
    """Where the plugs go: by default the cells of a tray beside the source (at +x), filled in
    row-major order; when it is full it is conveyed away and an empty one takes its place. A
    non-empty `place_poses_W` replaces the tray's cells by explicit release poses (used in turn).
    """

    tray_type: int | None = None  # destination cells; None: 50, or the source's if its are larger
    p_WD: tuple[float, float, float] = (0.60, 0.0, 0.05)  # destination tray frame in the world (m)
    place_poses_W: tuple[tuple[float, float, float, float], ...] = ()  # explicit TCP (x, y, z, phi)
    place_clearance: float = 0.002  # plug bottom above the destination cell bottom at release (m)
    conveyor_step_W: tuple[float, float, float] = (0.0, -0.40, 0.0)  # a full tray moves away (m)

    def __post_init__(self) -> None:
        require(len(self.p_WD) == 3 and all(math.isfinite(v) for v in self.p_WD), "p_WD",
                f"must be 3 finite numbers, got {self.p_WD}")
        if self.tray_type is not None:
            try:
                tray_standard(self.tray_type)
            except ValueError as e:
                raise ValueError(f"tray_type: {e}") from None
        require(self.place_clearance >= 0.0, "place_clearance",
                f"must be >= 0 m, got {self.place_clearance}")
        for i, pose in enumerate(self.place_poses_W):
            require(all(math.isfinite(v) for v in pose), f"place_poses_W[{i}]",
                    f"must be 4 finite numbers (x, y, z, phi), got {pose}")


@dataclass(frozen=True)
class Scenario:
    """One full-system run (see the module docstring). The pick contract is `pick` alone: the
    world, verifier and motion sections set none of their own, and world_config(),
    verifier_config() and motion_config() hand each section the contract in force (with the
    tray standard's insertion depth where `pick` leaves it open). Modes are Literal types,
    checked on construction; `with_overrides` builds a changed scenario."""

    seed: int = 0  # the tray's seed (sim.world.grow_tray)
    pick: PickContract = field(default_factory=PickContract)  # world, verifier, motion keep to it
    world: WorldConfig = field(default_factory=WorldConfig)  # the source tray and its seedlings
    camera: CameraConfig = field(default_factory=CameraConfig)  # the overhead camera
    scene: SceneConfig = field(default_factory=lambda: SceneConfig(time_step=DEFAULT_TIME_STEP))
    motion: MotionConfig = field(default_factory=MotionConfig)  # Ruckig limits and set points
    verifier: VerifierConfig = field(default_factory=VerifierConfig)  # verifier clearances
    refine: RefineConfig = field(default_factory=RefineConfig)  # refining rejected candidates
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)  # perception mode
    verify: VerifyMode = "truth"  # truth, depth or off (planning.verification.VerifyMode)
    depth_source: DepthSource = "head"  # verify depth's images: head or overhead (DepthSource)
    head_camera: HeadCameraConfig = field(default_factory=HeadCameraConfig)  # gantry-head camera
    destination: DestinationConfig = field(default_factory=DestinationConfig)  # where plugs go
    pick_check: PickCheckConfig = field(default_factory=PickCheckConfig)  # each pick checked
    order: Order = "serpentine"  # cell order: serpentine or row-major
    max_cells: int = 0  # visit only the first this many cells of the order (0: all)
    control_period: float = DEFAULT_TIME_STEP  # planner and plug-carrier update period (s)
    audit_period: float = DEFAULT_TIME_STEP  # damage audit's executed-state sampling period (s)
    meshcat_period: float = 0.04  # Meshcat publish period when it is asked for (s)
    faults: FaultConfig = field(default_factory=FaultConfig)  # what the machine sees and
    # believes wrong: calibration, noise, lights, a tray or seedlings moved (sim.faults)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)  # the tray
    # and the head camera registered before planning (planning.registration)
    head: HeadConfig = field(default_factory=HeadConfig)  # the grippers on the carriage (one:
    # the gantry gripper; several: a head on a variable-pitch rail, planning.head)

    def __post_init__(self) -> None:
        require(not isinstance(self.seed, bool) and self.seed >= 0, "seed",
                f"must be a non-negative integer, got {self.seed}")
        require_choices(self)
        require(self.max_cells >= 0, "max_cells", f"must be >= 0 (0: all), got {self.max_cells}")
        for name in ("control_period", "audit_period", "meshcat_period"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0.0, name, f"must be > 0 s, got {value}")
        require(self.control_period >= self.scene.time_step, "control_period",
                f"must be >= scene.time_step = {self.scene.time_step}, got {self.control_period}")
        for name in PICK_SECTIONS:
            section = getattr(self, name)
            require(section.pick == type(section)().pick, f"{name}.pick",
                    f"is set by pick (one contract for the oracle, the verifier and the motion); "
                    f"leave it out, got {section.pick}")
        contract = self.contract
        tray = tray_standard(self.world.tray_type)
        deepest = self.world.substrate_depth_range[1] + contract.insertion_depth
        require(deepest < tray.depth, "pick.insertion_depth",
                f"{contract.insertion_depth} m below a substrate up to "
                f"{self.world.substrate_depth_range[1]} m deep reaches {deepest:.4f} m, deeper "
                f"than the {self.world.tray_type}-cell tray's {tray.depth:.4f} m cells")
        mine, default = self.verifier.safe_height, VerifierConfig().safe_height
        require(mine in (default, self.motion.safe_height), "verifier.safe_height",
                f"is set by motion.safe_height (one number for the plan and its check); "
                f"leave it out, got {mine}")
        require(self.head_camera.height_above_tray > self.motion.safe_height,
                "head_camera.height_above_tray",
                f"must be above the travel height motion.safe_height = {self.motion.safe_height} "
                f"m (the camera rides on the gantry head), got "
                f"{self.head_camera.height_above_tray}")
        grown = self.world.resolved()
        canopy = grown.stem_height_range[1] + grown.cotyledon_length_range[1]
        require(self.motion.safe_height > canopy, "motion.safe_height",
                f"must clear the tallest possible canopy (about {canopy:.3f} m above the rim), "
                f"got {self.motion.safe_height}")
        source, dest = (tray_standard(n) for n in (self.world.tray_type,
                                                   self.destination_tray_type()))
        require(dest.top_opening >= source.top_opening and dest.bottom >= source.bottom,
                "destination.tray_type",
                f"its {1e3 * dest.top_opening:.0f} mm cells are smaller than the source's "
                f"{1e3 * source.top_opening:.0f} mm plugs (a {self.world.tray_type}-cell tray's); "
                f"choose a standard of {self.world.tray_type} cells or fewer")
        if self.head.multi:
            pots = self.destination.place_poses_W
            n = self.head.grippers
            require(not pots or (len(pots) == n and len({p[0] for p in pots}) == 1 and len(
                {round(b[1] - a[1], 9) for a, b in zip(pots, pots[1:], strict=False)}) == 1
                and pots[1][1] > pots[0][1]), "destination.place_poses_W",
                f"a head of {n} grippers releases a load into a pot row: {n} poses at one x, "
                f"along +y at one pitch (or leave them out: a destination tray's column)")
            require(bool(pots) or dest.rows >= self.head.grippers, "head.grippers",
                    f"{self.head.grippers} grippers release a load into one destination column, "
                    f"and the {dest.cells}-cell destination has {dest.rows} rows: choose "
                    f"destination.tray_type with at least {self.head.grippers} rows or fewer "
                    f"grippers")
            self.head_layout()

    @property
    def contract(self) -> PickContract:
        """The pick contract in force: `pick` with the source tray standard's insertion depth
        where it leaves it open (planning.pick.INSERTION_DEPTHS)."""
        return self.pick.for_tray(self.world.tray_type)

    def world_config(self) -> WorldConfig:
        """The source tray's config (sim.world.grow_tray): the `world` section with the
        contract, which the oracle's grasps keep to."""
        return replace(self.world, pick=self.contract)

    def motion_config(self) -> MotionConfig:
        """The motion's config (planning.motion): the `motion` section with the contract."""
        return replace(self.motion, pick=self.contract)

    def verifier_config(self) -> VerifierConfig:
        """The verifier's config: the `verifier` section with the contract and the motion's safe
        height (the fingers close by its `closing_stroke`, transplanter.tray_planner)."""
        return replace(self.verifier, safe_height=self.motion.safe_height, pick=self.contract)

    def head_layout(self) -> HeadLayout:
        """The head over this scenario's source tray and its destination (a tray's column, or
        the pot row of destination.place_poses_W) (planning.head): its slot step, pick and
        place pitches and loads; ValueError naming the head's field when the rail reaches
        neither pitch."""
        source, dest = (tray_standard(n) for n in (self.world.tray_type,
                                                   self.destination_tray_type()))
        pots = self.destination.place_poses_W
        pitch = pots[1][1] - pots[0][1] if len(pots) > 1 else float(dest.pitch[1])
        return HeadLayout(self.head, float(source.pitch[1]), float(pitch))

    def destination_tray_type(self) -> int:
        """The destination tray's cell count: destination.tray_type, or by default 50, unless the
        source's cells are larger than a 50-cell tray's (then the source's own type)."""
        if self.destination.tray_type is not None:
            return self.destination.tray_type
        source = tray_standard(self.world.tray_type)
        return 50 if source.top_opening <= tray_standard(50).top_opening else source.cells

    def with_overrides(self, *, tray_type: int | None = None, seed: int | None = None,
                       perception: str | Mapping | PerceptionConfig | None = None,
                       verify: str | None = None, depth_source: str | None = None,
                       max_cells: int | None = None, weights: str | None = None,
                       **fields: Any) -> Scenario:
        """A copy with overrides applied, validated as a YAML file is (errors name the field):
        the named ones (None keeps the value: world.tray_type, seed, perception.mode, verify,
        depth_source, max_cells, perception.weights), and `fields`, top-level fields by name,
        where a section given as a mapping (or a config) replaces only the keys it names, e.g.
        `registration={"enabled": False}` (so does `perception` given as one, not as a mode).
        The one way a changed scenario is made."""
        if isinstance(perception, Mapping) or dataclasses.is_dataclass(perception):
            fields["perception"], perception = perception, None
        data = self.to_dict()
        named = {("world", "tray_type"): tray_type, ("seed",): seed,
                 ("perception", "mode"): perception, ("verify",): verify,
                 ("depth_source",): depth_source, ("max_cells",): max_cells,
                 ("perception", "weights"): weights}
        for path, value in named.items():
            if value is not None:
                (data[path[0]] if len(path) == 2 else data)[path[-1]] = value
        for name, value in fields.items():
            if dataclasses.is_dataclass(value):
                value = to_dict(value)
            if isinstance(value, Mapping) and isinstance(data.get(name), dict):
                value = {**data[name], **value}
            data[name] = value
        return scenario_from_dict(data)

    def to_dict(self) -> dict:
        """Plain YAML/JSON-ready dict (scenario_from_dict reads it back); the pick once, at the
        top (the sections' configs take it from there)."""
        data = to_dict(self)
        for name in PICK_SECTIONS:
            del data[name]["pick"]
        return data


def scenario_from_dict(d: dict | None) -> Scenario:
    """A Scenario from a mapping (missing keys keep their defaults); ValueError naming the field
    for an unknown key, a wrong type or an impossible value."""
    return from_dict(Scenario, d)


def load_scenario(path: str | Path) -> Scenario:
    """Load a Scenario from a YAML file; errors name the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"scenario file {path} not found")
    return load_yaml(Scenario, path)


def default_scenario(**overrides) -> Scenario:
    """The built-in default scenario (a 128-cell tray, LRGN perception, truth verification),
    with Scenario.with_overrides applied."""
    return Scenario().with_overrides(**overrides)

