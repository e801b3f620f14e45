"""The label file of one dataset sample (labels/<id>.npz): its one writer and its one reader.

`sim.dataset` writes it for rendered trays and `transplanter.perception.pack` for packed
copies; `transplanter.perception.data` and `sim.dataset` read it. Arrays: see sim.dataset's
module docstring (region, angle, width, grasp, ..., crop_frame as the JSON text of a
planning.frames.CropFrame). read_label returns the arrays with crop_frame as a CropFrame.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from planning.frames import CropFrame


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


def read_label(path: str | Path, keys=None) -> dict:
    """The arrays of a label file (only those named in `keys` that it holds, when given: the
    others are not decompressed), crop_frame (where present) as a CropFrame; a missing or
    corrupt file is a one-line ValueError."""
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files if keys is None or k in keys}
        if "crop_frame" in out:
            out["crop_frame"] = CropFrame.from_dict(json.loads(str(out["crop_frame"])))
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"cannot read label {path}: {str(e).splitlines()[0][:120]}") from e
    return out
