"""Triangle meshes (numpy) -> Wavefront OBJ text with vertex normals, for in-memory Drake meshes.

RenderEngineVtk refuses an OBJ without normals, so every face corner gets a normal: smooth
across gentle bends, sharp across creases (see corner_normals).
Leaves are open, paper-thin sheets: with `double_sided=True` every face is written twice, once
as given and once with reversed winding and negated normals, so that the sheet is lit and drawn
from both sides (VTK culls back faces and shades a face by its normal).
"""

from __future__ import annotations

import numpy as np


def corner_normals(
    vertices: np.ndarray, faces: np.ndarray, crease_deg: float = 50.0
) -> tuple[np.ndarray, np.ndarray]:
    """Normals for every face corner, smooth across gentle bends (a curled leaf) and sharp at
    creases (the edges of a box-shaped plug), whether or not the mesh shares vertices there.

    Returns (normals (K, 3) unit vectors, index (M, 3) into normals per face corner). A corner
    uses its vertex's normal unless that normal bends more than `crease_deg` from
    the corner's face (faces counter-clockwise seen from outside); vertex normals are weighted by
    the faces' angles at the vertex; then it uses the face's own
    normal."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    p = v[f]  # (M, 3 corners, 3)
    unit_face = _unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
    # Weight each face by its angle at the vertex: a box corner then gets the mean of its three
    # faces (54.7 degrees from each, a crease), however the faces are sized or split.
    e1 = p[:, [1, 2, 0]] - p
    e2 = p[:, [2, 0, 1]] - p
    cos = np.einsum("mkj,mkj->mk", e1, e2) / np.maximum(
        np.linalg.norm(e1, axis=2) * np.linalg.norm(e2, axis=2), 1e-30
    )
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    n_vert = np.zeros_like(v)
    for k in range(3):
        np.add.at(n_vert, f[:, k], angle[:, k, None] * unit_face)
    n_vert = _unit(n_vert)
    sharp = np.einsum("mkj,mj->mk", n_vert[f], unit_face) < np.cos(np.radians(crease_deg))
    index = f.copy()
    m, k = np.nonzero(sharp)
    index[m, k] = len(v) + np.arange(len(m))
    return np.concatenate([n_vert, unit_face[m]]), index


def _unit(n: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(n, axis=1)
    out = n / np.where(length > 0.0, length, 1.0)[:, None]
    out[length == 0.0] = (0.0, 0.0, 1.0)
    return out


def _block(prefix: str, rows: np.ndarray, fmt: str) -> str:
    """OBJ lines "prefix a b c" of the rows of an (n, 3) array (%-formatting: fast)."""
    line = f"{prefix} {fmt} {fmt} {fmt}\n"
    return (line * len(rows)) % tuple(rows.ravel().tolist())


def mesh_to_obj(
    vertices: np.ndarray,
    faces: np.ndarray,
    double_sided: bool = False,
    name: str = "mesh",
    crease_deg: float = 50.0,
) -> str:
    """OBJ text of one triangle mesh: `v` lines (metres, as given), `vn` lines (see
    corner_normals), `f v//vn` lines (1-based). With `double_sided` each face also appears
    with reversed winding and negated normals."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"mesh {name!r}: need vertices (N, 3) and faces (M>0, 3)")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"mesh {name!r}: face indices must lie in 0..{len(v) - 1}")
    n, corner = corner_normals(v, f, crease_deg)
    normals = np.concatenate([n, -n]) if double_sided else n
    one = f + 1
    corner = corner + 1
    front = np.stack([one, corner], axis=-1).reshape(len(f), 6)
    parts = [f"o {name}\n", _block("v", v, "%.6g"), _block("vn", normals, "%.4f")]
    parts.append(_block_faces(front))
    if double_sided:
        back = np.stack([one[:, ::-1], corner[:, ::-1] + len(n)], axis=-1)
        parts.append(_block_faces(back.reshape(len(f), 6)))
    return "".join(parts)


def _block_faces(rows: np.ndarray) -> str:
    return ("f %d//%d %d//%d %d//%d\n" * len(rows)) % tuple(rows.ravel().tolist())
