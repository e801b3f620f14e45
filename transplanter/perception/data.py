"""The grasp dataset written by `transplanter dataset` (or converted from Cornell): its
folder read without torch (what evaluation needs), and GraspDataset, the map-style dataset
torch's DataLoader takes.

Layout of DIR: manifest.csv with columns sample_id, tray, row, col, empty, split, image, label
(split "train" or "val"; image and label are paths relative to DIR; a pack, pack.py, adds
`source`, the index of the folder each crop was packed from), images/<id>.png (RGB crop,
350 x 350), labels/<id>.npz with the dense labels region / angle / width (see encoding.py), the
reference grasp `grasp` = (u, v, phi, w) in crop pixels (NaN for an empty cell),
`wall_distance_mm` (stem to the nearest cell wall, NaN when empty) and `crop_frame` (JSON of
planning.frames.CropFrame).

Each item is a dict: "image" uint8 (S, S, 3) at the network input size S; compact targets at
that size (loss.py): "region" float (S, S) (the binary region, or the graded map with
target "quality": TARGETS), "angle_bin" int64 (S, S), "width" float (S, S),
and along the seedling's skeleton (the label's optional `support` mask, sim.labels; loss mask
"support") "support_bin" int64 (S, S), the bin of the reference grasp there and -1 elsewhere,
and "support_width" float (S, S), its width / omega there and 0 elsewhere;
and, in crop pixels of the original image, "grasp" float64 (4,), "empty" bool, "edge" bool (the
stem base is within EDGE_MM of a cell wall: is_edge), "index" int. Training items are augmented
(encoding.AugmentConfig) with randomness drawn from (seed, epoch, index), so a run is
reproducible and a resumed run sees the same samples as an uninterrupted one.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from planning.label_file import LABEL_SETS, read_label
from transplanter.perception import encoding
from transplanter.perception.encoding import AugmentConfig

SPLITS = ("train", "val", "all")
TARGETS = ("region", "quality")
"""What the region head is trained toward: "region", the label's binary grasp region (AFFGA-Net);
"quality", the label's graded `quality` map (sim.labels.quality_map, GG-CNN style), with the
angle and width targets (the reference grasp's) wherever it exceeds QUALITY_FLOOR."""
QUALITY_FLOOR = 0.05
EDGE_MM = 5.0
"""A seedling whose stem base stands within this many mm of a cell wall (the label's
wall_distance_mm, at the substrate) counts as 'edge': the world's edge seedlings, which
sim.world.WorldConfig places 2-4 mm from a wall (edge_wall_distance_range). The paper reports
its accuracy drop for seedling centres within 15 px of the edge, 2.6 mm at its 5.7 px/mm, a
line the world's walls leave almost no stem inside."""

MANIFEST_COLUMNS = ("sample_id", "tray", "row", "col", "empty", "split", "image", "label")


@dataclass(frozen=True)
class Sample:
    """One row of manifest.csv (paths resolved against the dataset folder)."""

    sample_id: str
    tray: int
    row: int
    col: int
    empty: bool
    split: str
    image: Path
    label: Path
    source: int = 0  # a pack's: the index of the folder it was packed from (pack.py)


def _source(row: dict, pack: bool) -> int:
    """A manifest row's packed folder: its `source` column; in a pack without that column,
    the thousands of its tray (pack.py numbers trays 1000 k + tray); else 0."""
    if row.get("source") not in (None, ""):
        return int(row["source"])
    return int(row["tray"]) // 1000 if pack else 0


def _as_bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true", "yes"):
        return True
    if t in ("0", "false", "no", ""):
        return False
    raise ValueError(f"manifest: 'empty' must be 0/1 or true/false, got {text!r}")


def read_manifest(data_dir: str | Path, split: str = "all") -> list[Sample]:
    """Rows of DIR/manifest.csv in the given split ("train", "val" or "all")."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    data_dir = Path(data_dir)
    path = data_dir / "manifest.csv"
    if not path.is_file():
        raise ValueError(f"{path} not found: --data must be a folder written by "
                         "`transplanter dataset`")
    pack = (data_dir / "pack.json").is_file()
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in MANIFEST_COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"{path} lacks the columns {missing}")
        rows = [
            Sample(
                sample_id=r["sample_id"],
                tray=int(r["tray"]),
                row=int(r["row"]),
                col=int(r["col"]),
                empty=_as_bool(r["empty"]),
                split=r["split"].strip(),
                image=data_dir / r["image"],
                label=data_dir / r["label"],
                source=_source(r, pack),
            )
            for r in reader
        ]
    return [s for s in rows if split == "all" or s.split == split]


def source_folders(data_dirs) -> list[str]:
    """The dataset folders that data_dirs hold, in the order folder_repeat counts them: a
    folder of `transplanter dataset` as itself, a pack (pack.py) as each folder it was packed
    from ("PACK:SOURCE")."""
    dirs = [data_dirs] if isinstance(data_dirs, (str, Path)) else list(data_dirs)
    out = []
    for d in map(Path, dirs):
        meta = d / "pack.json"
        sources = json.loads(meta.read_text()).get("sources", []) if meta.is_file() else []
        out += [f"{d.as_posix()}:{name}" for name in sources] or [d.as_posix()]
    return out


def dataset_view(data_dirs) -> str:
    """The view (planning.ortho.VIEWS) of the crops of a dataset folder, or of several that
    must share one: dataset.json's (or a pack's pack.json's) "view", "camera" for a folder
    that names none. Mixed views are a one-line ValueError."""
    dirs = [data_dirs] if isinstance(data_dirs, (str, Path)) else list(data_dirs)
    views = {}
    for d in map(Path, dirs):
        view = "camera"
        for name in ("dataset.json", "pack.json"):
            try:
                view = json.loads((d / name).read_text()).get("view", "camera")
                break
            except (OSError, ValueError):
                continue
        views[str(d)] = view
    if len(set(views.values())) > 1:
        raise ValueError("datasets of different views cannot be joined: " + ", ".join(
            f"{d} ({v})" for d, v in views.items()))
    return next(iter(views.values()), "camera")


def dataset_tray_type(data_dir) -> int | None:
    """The tray standard of a dataset folder (its dataset.json), None when it does not say."""
    try:
        return json.loads((Path(data_dir) / "dataset.json").read_text()).get("tray_type")
    except (OSError, ValueError):
        return None


def portable_path(path) -> str:
    """A path as a record may keep it: relative to the working directory when it lies inside
    it, else its last component (no machine path goes into weights, results or model cards)."""
    p = Path(path).resolve()
    try:
        return p.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return p.name


def load_image(path: Path) -> np.ndarray:
    """An RGB uint8 image (H, W, 3)."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"cannot read image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def load_label(path: Path, keys=None, labels: str = "physical") -> dict:
    """The label file's arrays (only `keys`, when given) of label set `labels`
    (planning.label_file.LABEL_SETS), crop_frame as a CropFrame (planning.label_file, the
    format's one reader)."""
    return read_label(path, keys, labels)


def has_labels(data_dir, labels: str) -> bool:
    """Whether a dataset folder's labels hold label set `labels` (planning.label_file
    .LABEL_SETS), read from its first seedling (a folder labelled by code before the paper's
    labels, or a Cornell conversion, holds the physical set only)."""
    first = next((s for s in read_manifest(data_dir, "all") if not s.empty), None)
    try:
        return first is not None and bool(load_label(first.label, ("grasp",), labels))
    except ValueError:
        return False


SHIFT_MM = 1.0
"""A reference grasp this far from the stem base (tray frame) or farther counts as shifted: the
oracle moved it off the stem base, where the fingers would touch a leaning stem or a leaf or not
fit the cell (sim.labels)."""


def shift_mm(label: dict) -> float:
    """Distance (mm, tray frame) from the stem base to the label's reference grasp point; NaN
    for an empty cell (or a label without the stem's position, e.g. a Cornell conversion)."""
    grasp = np.asarray(label.get("grasp", [np.nan] * 4), dtype=float).reshape(4)
    if "stem_xy_mm" not in label or "crop_frame" not in label or not np.isfinite(grasp).all():
        return math.nan
    u, v, phi, w = grasp
    x, y, _, _ = label["crop_frame"].grasp_to_tray(u, v, phi, w)
    return float(np.hypot(1e3 * x - label["stem_xy_mm"][0], 1e3 * y - label["stem_xy_mm"][1]))


OFF_CENTRE_MM = 3.0
"""A seedling whose stem base stands this far from its cell's centre or farther counts as
off-centre (1.5 times the world's offset deviation per axis, sim.world.WorldConfig
stem_offset_sigma 2 mm; the edge seedlings among them), where a grasp point read from straight
above is drawn toward the centre."""


def centre_offset_mm(label: dict) -> float:
    """Distance (mm, tray frame) from the stem base to the centre of the label's crop, which
    sim.crops cuts around the cell's centre; NaN for an empty cell (or a label without the
    stem's position or crop frame)."""
    if "stem_xy_mm" not in label or "crop_frame" not in label:
        return math.nan
    frame = label["crop_frame"]
    c = 0.5 * (frame.size - 1)
    x, y = frame.to_tray(np.array([c, c], dtype=float))[:2]
    stem = np.asarray(label["stem_xy_mm"], dtype=float)
    return float(np.hypot(1e3 * x - stem[0], 1e3 * y - stem[1]))


def is_edge(label: dict) -> bool:
    """Whether the label's stem base stands within EDGE_MM of a cell wall (False when the
    distance is unknown, e.g. an empty cell or a Cornell conversion)."""
    return bool(float(np.asarray(label.get("wall_distance_mm", np.nan))) < EDGE_MM)


class GraspDataset:
    """Crops and targets of one split of one or more dataset folders (see the module
    docstring). Each crop is decoded and resized to the input size once; with cache=True the
    result is kept in memory (about 0.2 MB a crop at 128 px), so later epochs only augment."""

    def __init__(self, data_dirs: str | Path | list, split: str = "train", input_size: int = 350,
                 augment: AugmentConfig | None = None, seed: int = 0,
                 angle_classes: int = encoding.ANGLE_CLASSES, cache: bool = False,
                 target: str = "region", labels: str = "physical"):
        if target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
        if labels not in LABEL_SETS:
            raise ValueError(f"labels must be one of {LABEL_SETS}, got {labels!r}")
        dirs = [data_dirs] if isinstance(data_dirs, (str, Path)) else list(data_dirs)
        per_dir = [read_manifest(d, split) for d in dirs]
        self.samples = [s for rows in per_dir for s in rows]
        # A pack's crops keep the folder they were packed from (its pack.json "sources"), so
        # that folder_repeat counts the packed folders as it counts folders given one by one.
        sources = [len(source_folders([d])) for d in dirs]
        first = np.cumsum([0] + sources[:-1])
        self.folders = int(sum(sources))
        for d, n, rows in zip(dirs, sources, per_dir, strict=True):
            bad = sorted({s.source for s in rows if not 0 <= s.source < n})
            if bad:
                raise ValueError(f"{d}: its manifest names packed folders {bad}, but the folder "
                                 f"holds {n}: pack it again (`make gpu-pack`)")
        self.folder = np.array([first[k] + s.source for k, rows in enumerate(per_dir)
                                for s in rows], np.int64)
        """(len,) each sample's folder: its index in data_dirs, a pack's sources counted one by
        one."""
        if not self.samples:
            where = ", ".join(str(d) for d in dirs)
            raise ValueError(f"{where}: no samples in split {split!r}")
        self.input_size = input_size
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        self.angle_classes = angle_classes
        self.target = target
        self.labels = labels  # the label set the targets come from (planning.label_file)
        self._cache: dict[int, dict] | None = {} if cache else None

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation randomness of this epoch."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.samples)

    def shifts_mm(self) -> np.ndarray:
        """(len,) `shift_mm` of every sample's label (NaN for empty cells), read from the label
        files' grasp, stem position and crop frame only."""
        keys = ("grasp", "stem_xy_mm", "crop_frame")
        return np.array([math.nan if s.empty else shift_mm(load_label(s.label, keys))
                         for s in self.samples])

    def epoch_pool(self, shifted_repeat: int = 1, folder_repeat=(),
                   empty_repeat: int = 1) -> np.ndarray:
        """The item indices one epoch draws from: each sample c times, with c its folder's
        entry of folder_repeat (1 when empty), times shifted_repeat when its reference grasp
        is shifted (`shift_mm` >= SHIFT_MM), times empty_repeat when its cell is empty.
        Copy k of sample i is the item i + k len, so that each copy gets its own augmentation
        (__getitem__ takes the item modulo len). No repeats: arange(len)."""
        n = len(self.samples)
        copies = np.ones(n, np.int64)
        if len(folder_repeat):
            if len(folder_repeat) != self.folders:
                raise ValueError(f"{len(folder_repeat)} folder repeats for {self.folders} "
                                 "dataset folders: give one per folder")
            copies *= np.asarray(folder_repeat, np.int64)[self.folder]
        if shifted_repeat > 1:
            shifts = self.shifts_mm()
            if not np.isfinite(shifts).any():
                raise ValueError("shifted_repeat needs the labels' stem base (stem_xy_mm), "
                                 "which these have none of: render the dataset again, or pack "
                                 "it again with `make gpu-pack`")
            copies[shifts >= SHIFT_MM] *= shifted_repeat
        if empty_repeat > 1:
            copies[np.array([s.empty for s in self.samples], bool)] *= empty_repeat
        return np.concatenate([np.flatnonzero(copies > k) + k * n
                               for k in range(int(copies.max()))])

    def decoded(self, index: int) -> dict:
        """Sample `index` at the input size S, not augmented: "image" uint8 (S, S, 3), "region"
        bool, "angle" float32 rad (NaN outside), "width" float32 input px, "support" bool (or
        None), "quality" float32 (None unless target "quality"), each (S, S); "grasp_in" the
        reference grasp in input px (NaN when empty); "grasp" (4,) in crop px; "empty",
        "edge"."""
        if self._cache is not None and index in self._cache:
            return self._cache[index]
        s = self.samples[index]
        image = load_image(s.image)
        label = load_label(s.label, labels=self.labels)
        src = image.shape[0]
        if image.shape[:2] != (src, src) or label["region"].shape != (src, src):
            raise ValueError(f"{s.sample_id}: image and label maps must be square and equal size")
        size = self.input_size
        A = encoding.resize_affine(src, size)
        region, angle, width = encoding.warp_labels(label["region"], label["angle"],
                                                    label["width"], A, size)
        grasp = np.asarray(label.get("grasp", [np.nan] * 4), dtype=np.float64).reshape(4)
        support = label.get("support")
        quality = None
        if self.target == "quality":
            if "quality" not in label:
                raise ValueError(f"{s.label}: no 'quality' map, which target "
                                 f"{self.target!r} trains on: add it with `transplanter "
                                 "dataset --out DIR --relabel`")
            quality = _warp_soft(label["quality"], A, size)
        out = {
            "image": encoding.resize_image(image, size),
            "region": region,
            "angle": angle,
            "width": width,
            "support": None if support is None else _warp_mask(support, A, size),
            "quality": quality,
            "grasp_in": (np.asarray(encoding.transform_grasp(grasp, A))
                         if np.isfinite(grasp).all() else np.full(4, np.nan)),
            "grasp": grasp,
            "empty": bool(s.empty),
            "edge": is_edge(label),
        }
        if self._cache is not None:
            self._cache[index] = out
        return out

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def __getitem__(self, item: int) -> dict:
        # Imported here: the rest of this module reads a folder without torch (evaluate's).
        import torch

        # item >= len: a repeated copy of sample item % len (epoch_pool), augmented its own way
        if item < 0:
            raise IndexError(f"item {item}: must be >= 0")
        index = item % len(self.samples)
        d = self.decoded(index)
        size = self.input_size
        rng = np.random.default_rng([self.seed, self.epoch, item])
        A = (encoding.random_affine(rng, size, self.augment) if self.augment is not None
             else None)
        image, region, angle, width = d["image"], d["region"], d["angle"], d["width"]
        support, grasp_in, quality = d["support"], d["grasp_in"], d["quality"]
        if A is not None:
            image = encoding.jitter_colour(encoding.warp_image(image, A, size), rng,
                                           self.augment)
            region, angle, width, support, quality, grasp_in = _warp_targets(
                region, angle, width, support, quality, grasp_in, A, size)
        if quality is None:
            angle_bin = np.where(region, encoding.angle_bin(np.nan_to_num(angle),
                                                            self.angle_classes), -1)
            width = np.where(region, width / encoding.WIDTH_SCALE, 0.0)
            target = region.astype(np.float32)
        else:  # the graded map, with the reference grasp wherever it is above the floor
            angle_bin, width = self._support(quality > QUALITY_FLOOR, grasp_in, size)
            target = quality
        support_bin, support_width = self._support(support, grasp_in, size)
        return {
            "image": torch.from_numpy(np.ascontiguousarray(image)),
            "region": torch.from_numpy(target.astype(np.float32)),
            "angle_bin": torch.from_numpy(angle_bin.astype(np.int64)),
            "width": torch.from_numpy(width.astype(np.float32)),
            "support_bin": torch.from_numpy(support_bin),
            "support_width": torch.from_numpy(support_width),
            "grasp": torch.from_numpy(d["grasp"]),
            "empty": d["empty"],
            "edge": d["edge"],
            "index": index,
        }

    def labels_have(self, key: str) -> bool:
        """Whether the labels carry `key`, e.g. the `support` mask or the `quality` map
        (a dataset labelled without them, or a Cornell conversion, does not); read from the first
        seedling's label."""
        first = next((s for s in self.samples if not s.empty), None)
        return first is not None and key in load_label(first.label, labels=self.labels)

    def _support(self, support: np.ndarray | None, grasp_in: np.ndarray, size: int):
        """(support_bin int64, support_width float32), each (size, size): the reference grasp's
        angle bin and width / omega (grasp_in: input px) on the support mask."""
        bins = np.full((size, size), -1, np.int64)
        widths = np.zeros((size, size), np.float32)
        if support is None or not np.isfinite(grasp_in).all() or not support.any():
            return bins, widths
        _, _, phi, w = grasp_in
        bins[support] = int(encoding.angle_bin(phi, self.angle_classes))
        widths[support] = w / encoding.WIDTH_SCALE
        return bins, widths


def _warp_targets(region, angle, width, support, quality, grasp, M: np.ndarray, size: int):
    """An item's label maps (support and quality may be None) and its reference grasp
    (4,) (NaN when empty) through the 2x3 map M onto a size x size grid."""
    region, angle, width = encoding.warp_labels(region, angle, width, M, size)
    support = None if support is None else _warp_mask(support, M, size)
    quality = None if quality is None else _warp_soft(quality, M, size)
    grasp = (np.asarray(encoding.transform_grasp(grasp, M)) if np.isfinite(grasp).all()
             else np.full(4, np.nan))
    return region, angle, width, support, quality, grasp


def _warp_soft(values: np.ndarray, A: np.ndarray, size: int) -> np.ndarray:
    """A float map through the 2x3 map A onto a size x size grid (bilinear, 0 outside)."""
    return cv2.warpAffine(np.asarray(values, np.float32), A, (size, size),
                          flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _warp_mask(mask: np.ndarray, A: np.ndarray, size: int) -> np.ndarray:
    """A bool mask through the 2x3 map A onto a size x size grid (nearest neighbour)."""
    return cv2.warpAffine(np.asarray(mask, np.float32), A, (size, size),
                          flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=0) > 0.5
