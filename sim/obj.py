"""Triangle meshes (numpy) -> Wavefront OBJ text with vertex normals, for in-memory Drake meshes.

RenderEngineVtk refuses an OBJ without normals, so every face corner gets a normal: smooth
across gentle bends, sharp across creases (see corner_normals).
Leaves are open, paper-thin sheets: with `double_sided=True` every face is written twice, once
as given and once with reversed winding and negated normals, so that the sheet is lit and drawn
from both sides (VTK culls back faces and shades a face by its normal).
"""

from __future__ import annotations

import io

import numpy as np


def corner_normals(
    vertices: np.ndarray, faces: np.ndarray, crease_deg: float = 50.0
) -> np.ndarray:
    """Unit normals (M, 3, 3) of every face corner: the area-weighted mean of the normals of the
    faces around that vertex that bend less than `crease_deg` from this face (faces
    counter-clockwise seen from outside). Smooth across gentle bends (a curled leaf), sharp at
    creases (the edges of a box-shaped plug), whether or not the mesh shares vertices there."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    # The cross product's length is twice the face area, which is the weighting we want.
    n_face = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(n_face, axis=1)
    unit = n_face / np.where(length > 0.0, length, 1.0)[:, None]
    # All pairs (a, b) of corners that share a vertex, a and b included.
    vid = f.reshape(-1)
    order = np.argsort(vid, kind="stable")
    _, start, size = np.unique(vid[order], return_index=True, return_counts=True)
    group_size = np.repeat(size, size)
    group_start = np.repeat(start, size)
    a = np.repeat(np.arange(len(vid)), group_size)
    offset = np.arange(len(a)) - np.repeat(np.cumsum(group_size) - group_size, group_size)
    b = np.repeat(group_start, group_size) + offset
    a, b = order[a], order[b]
    fa, fb = a // 3, b // 3
    keep = np.einsum("ij,ij->i", unit[fa], unit[fb]) >= np.cos(np.radians(crease_deg))
    n = np.zeros((len(vid), 3))
    np.add.at(n, a[keep], n_face[fb[keep]])
    norm = np.linalg.norm(n, axis=1)
    n[norm == 0.0] = (0.0, 0.0, 1.0)
    norm[norm == 0.0] = 1.0
    return (n / norm[:, None]).reshape(len(f), 3, 3)


def _block(prefix: str, rows: np.ndarray, fmt: str) -> str:
    buf = io.StringIO()
    np.savetxt(buf, rows, fmt=f"{prefix} {fmt} {fmt} {fmt}")
    return buf.getvalue()


def mesh_to_obj(
    vertices: np.ndarray,
    faces: np.ndarray,
    double_sided: bool = False,
    name: str = "mesh",
    crease_deg: float = 50.0,
) -> str:
    """OBJ text of one triangle mesh: `v` lines (metres, as given), one `vn` line per face corner
    (see corner_normals), `f v//vn` lines (1-based). With `double_sided` each face also appears
    with reversed winding and negated normals."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"mesh {name!r}: need vertices (N, 3) and faces (M>0, 3)")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"mesh {name!r}: face indices must lie in 0..{len(v) - 1}")
    n = corner_normals(v, f, crease_deg).reshape(-1, 3)
    normals = np.concatenate([n, -n]) if double_sided else n
    corner = np.arange(1, 3 * len(f) + 1).reshape(len(f), 3)
    one = f + 1
    front = np.stack([one, corner], axis=-1).reshape(len(f), 6)
    parts = [f"o {name}\n", _block("v", v, "%.7g"), _block("vn", normals, "%.5f")]
    parts.append(_block_faces(front))
    if double_sided:
        back = np.stack([one[:, ::-1], corner[:, ::-1] + 3 * len(f)], axis=-1)
        parts.append(_block_faces(back.reshape(len(f), 6)))
    return "".join(parts)


def _block_faces(rows: np.ndarray) -> str:
    buf = io.StringIO()
    np.savetxt(buf, rows, fmt="f %d//%d %d//%d %d//%d")
    return buf.getvalue()
