"""The label file of one dataset sample (labels/<id>.npz): its one writer and its one reader.

`sim.dataset` writes it for rendered trays and `transplanter.perception.pack` for packed
copies; `transplanter.perception.data` and `sim.dataset` read it. Arrays: see sim.dataset's
module docstring (region, angle, width, grasp, ..., crop_frame as the JSON text of a
planning.frames.CropFrame). read_label returns the arrays with crop_frame as a CropFrame.

A dataset's file holds two label sets of its crop (LABEL_SETS; a pack's holds one):
"physical", the oracle's collision-free grasps at the stem base (sim.labels: what the machine
needs), and "paper", the grasp drawn by the paper's hand-labelling principles from what the
image shows (sim.paper_labels), stored under PAPER_KEYS; read_label(labels="paper") returns
the latter under the physical names.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from planning.frames import CropFrame

LABEL_SETS = ("physical", "paper")
"""The label sets a label file holds (module docstring); "physical" is the default."""

PAPER_KEYS = {"paper_region": "region", "paper_angle": "angle", "paper_width": "width",
              "paper_grasp": "grasp"}
"""The paper label set's keys in a file and the physical names read_label gives them."""

PHYSICAL_ONLY = ("quality", "region_clear")
"""Physical label keys with no paper counterpart (the graded target, the collision check of
the region): a paper read leaves them out (its region is clear by definition)."""


def label_bytes(arrays: dict) -> bytes:
    """A compressed .npz archive of `arrays` with fixed timestamps (byte-reproducible); a
    CropFrame value is stored as its JSON text."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key, value in arrays.items():
            if isinstance(value, CropFrame):
                value = np.str_(json.dumps(value.to_dict()))
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with archive.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
    return buf.getvalue()


def read_label(path: str | Path, keys=None, labels: str = "physical") -> dict:
    """The arrays of a label file (only those named in `keys` that it holds, when given: the
    others are not decompressed), crop_frame (where present) as a CropFrame; with labels
    "paper", the paper's labels under the physical names (PAPER_KEYS) and without
    PHYSICAL_ONLY (with "physical", every array as stored). A missing or corrupt file, an
    unknown label set, or a read of a label set the file lacks is a one-line ValueError."""
    if labels not in LABEL_SETS:
        raise ValueError(f"labels {labels!r}: must be one of {', '.join(LABEL_SETS)}")
    paper = labels == "paper"
    # A paper read decompresses the paper arrays in place of the physical ones they replace.
    skip = set(PAPER_KEYS.values()) | set(PHYSICAL_ONLY) if paper else set()
    try:
        with np.load(path, allow_pickle=False) as z:
            names = [k for k in z.files if k not in skip and (
                keys is None or k in keys or (paper and PAPER_KEYS.get(k) in keys))]
            out = {PAPER_KEYS.get(k, k) if paper else k: z[k] for k in names}
            has_paper = "paper_grasp" in z.files
            # A pack of the paper's labels (transplanter.perception.pack) holds no physical set.
            paper_only = "paper_region" in z.files and "region" not in z.files
        if "crop_frame" in out:
            out["crop_frame"] = CropFrame.from_dict(json.loads(str(out["crop_frame"])))
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"cannot read label {path}: {str(e).splitlines()[0][:120]}") from e
    if paper and not has_paper:
        raise ValueError(f"label {path} holds no paper labels: label its dataset again "
                         "with `transplanter dataset --out DIR --relabel` (a pack: pack it "
                         "with --labels paper)")
    if not paper and paper_only:
        raise ValueError(f"label {path} holds the paper labels only (a pack of --labels "
                         "paper): read it with the paper labels, or pack with --labels physical")
    return out
