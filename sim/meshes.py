"""Triangle-mesh building blocks for the simulated tray, and their validity checks.

Every mesh is a pair (vertices (N, 3) float64 metres, faces (M, 3) int32) with triangles wound
counter-clockwise seen from outside. The builders here make closed, consistently oriented solids
(every edge shared by exactly two faces in opposite directions): thin leaves are thin solids, not
two-sided sheets, so FCL sees a volume and a renderer sees both sides without back-face tricks.
The one exception is `grid_surface`, an open one-sided patch (the substrate's top surface).
"""

from __future__ import annotations

import math

import numpy as np

Mesh = tuple[np.ndarray, np.ndarray]


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume (m^3) enclosed by a closed mesh; positive when faces point outward."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(M,) triangle areas in m^2."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _finish(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """Closed mesh with float64 vertices, int32 faces, turned outward if it came inside out."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    if signed_volume(vertices, faces) < 0.0:
        faces = np.ascontiguousarray(faces[:, ::-1])
    return vertices, faces


def mesh_problems(
    vertices: np.ndarray, faces: np.ndarray, closed: bool = True, min_area: float = 1e-12
) -> list[str]:
    """What is wrong with a mesh (empty list: valid).

    Checks dtypes and shapes, finite vertices, indices in range, no triangle with area below
    `min_area` m^2, no directed edge used twice (consistent winding) and, for `closed` meshes,
    every edge used once in each direction and a positive enclosed volume (outward faces)."""
    problems = []
    if vertices.ndim != 2 or vertices.shape[1] != 3 or vertices.dtype != np.float64:
        problems.append(f"vertices must be (N, 3) float64, got {vertices.shape} {vertices.dtype}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype != np.int32:
        problems.append(f"faces must be (M, 3) int32, got {faces.shape} {faces.dtype}")
    if problems or len(faces) == 0:
        return problems or ["no faces"]
    if not np.isfinite(vertices).all():
        problems.append("non-finite vertices")
    if faces.min() < 0 or faces.max() >= len(vertices):
        return problems + ["face index out of range"]
    areas = face_areas(vertices, faces)
    if (areas < min_area).any():
        problems.append(f"{int((areas < min_area).sum())} faces with area < {min_area} m^2")
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).astype(np.int64)
    key = edges[:, 0] * len(vertices) + edges[:, 1]
    if len(np.unique(key)) != len(key):
        problems.append("a directed edge is used twice (inconsistent winding)")
    if closed:
        reverse = edges[:, 1] * len(vertices) + edges[:, 0]
        if not np.isin(reverse, key).all():
            problems.append("open boundary: an edge lacks its opposite (not closed)")
        elif signed_volume(vertices, faces) <= 0.0:
            problems.append("faces point inward (non-positive volume)")
    return problems


def grid_faces(n_i: int, n_j: int) -> np.ndarray:
    """Faces of an n_i x n_j vertex grid (index i * n_j + j), counter-clockwise seen from the
    side where (d/di) x (d/dj) points."""
    i, j = np.meshgrid(np.arange(n_i - 1), np.arange(n_j - 1), indexing="ij")
    a = (i * n_j + j).ravel()
    b = a + n_j
    c = b + 1
    d = a + 1
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)


def grid_surface(points: np.ndarray) -> Mesh:
    """An open one-sided patch from an (n_i, n_j, 3) grid of points, facing (d/di) x (d/dj)."""
    n_i, n_j, _ = points.shape
    return np.ascontiguousarray(points.reshape(-1, 3), np.float64), grid_faces(n_i, n_j)


def solidify(top: np.ndarray, thickness: float) -> Mesh:
    """A thin closed solid from an (n_i, n_j, 3) grid: the grid is the upper face and a copy
    `thickness` metres lower is the lower face, joined around the boundary (a leaf blade)."""
    n_i, n_j, _ = top.shape
    n = n_i * n_j
    upper = grid_faces(n_i, n_j)
    lower = upper[:, ::-1] + n
    # The grid's boundary loop in the direction the upper faces use its edges.
    loop = (
        [j for j in range(n_j)]
        + [i * n_j + n_j - 1 for i in range(1, n_i)]
        + [(n_i - 1) * n_j + j for j in range(n_j - 2, -1, -1)]
        + [i * n_j for i in range(n_i - 2, 0, -1)]
    )
    a = np.array(loop)
    b = np.roll(a, -1)
    # The upper faces run along this loop backwards (b -> a), so the side quads use a -> b.
    sides = np.concatenate([np.stack([a, b, b + n], 1), np.stack([a, b + n, a + n], 1)])
    vertices = np.concatenate([top.reshape(-1, 3), top.reshape(-1, 3) - [0.0, 0.0, thickness]])
    faces = np.concatenate([upper, lower, sides])
    return _finish(vertices, faces)


def _frames_along(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (k, 3) normal to a polyline's tangent at each point (parallel transport)."""
    t = np.gradient(points, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    ref = np.array([1.0, 0.0, 0.0]) if abs(t[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    n1 = np.empty_like(points)
    n = np.cross(t[0], ref)
    for k in range(len(points)):
        n = n - t[k] * (n @ t[k])
        n /= np.linalg.norm(n)
        n1[k] = n
    return n1, np.cross(t, n1)


def tube(points: np.ndarray, radius: float | np.ndarray, sides: int = 8) -> Mesh:
    """A closed tube of circular section (`sides` facets) along a polyline (k, 3), capped at both
    ends; `radius` in metres, scalar or one per point (a stem)."""
    k = len(points)
    r = np.broadcast_to(np.asarray(radius, dtype=float), (k,))
    n1, n2 = _frames_along(points)
    ang = 2.0 * math.pi * np.arange(sides) / sides
    ring = (np.cos(ang)[None, :, None] * n1[:, None] + np.sin(ang)[None, :, None] * n2[:, None])
    rings = points[:, None] + r[:, None, None] * ring
    vertices = np.concatenate([rings.reshape(-1, 3), points[[0, -1]]])
    i, j = np.meshgrid(np.arange(k - 1), np.arange(sides), indexing="ij")
    a = (i * sides + j).ravel()
    b = (i * sides + (j + 1) % sides).ravel()
    faces = [np.stack([a, b, b + sides], 1), np.stack([a, b + sides, a + sides], 1)]
    j = np.arange(sides)
    c0, c1 = k * sides, k * sides + 1
    faces.append(np.stack([np.full(sides, c0), (j + 1) % sides, j], 1))
    last = (k - 1) * sides
    faces.append(np.stack([np.full(sides, c1), last + j, last + (j + 1) % sides], 1))
    return _finish(vertices, np.concatenate(faces))


def _icosphere() -> Mesh:
    """Unit sphere: an icosahedron subdivided once (42 vertices, 80 faces)."""
    p = (1.0 + math.sqrt(5.0)) / 2.0
    v = np.array(
        [[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p],
         [0, -1, -p], [0, 1, -p], [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], dtype=float
    )
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = list(v / np.linalg.norm(v, axis=1, keepdims=True))
    mid: dict[tuple[int, int], int] = {}

    def midpoint(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in mid:
            m = verts[a] + verts[b]
            verts.append(m / np.linalg.norm(m))
            mid[key] = len(verts) - 1
        return mid[key]

    faces = []
    for a, b, c in f:
        ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
        faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
    return np.array(verts), np.array(faces)


_UNIT_SPHERE = _icosphere()


def ellipsoid(centre: np.ndarray, radii: np.ndarray, R: np.ndarray | None = None) -> Mesh:
    """A closed ellipsoid with semi-axes `radii` (3,) m along the columns of rotation R."""
    v, f = _UNIT_SPHERE
    v = v * np.asarray(radii, dtype=float)
    if R is not None:
        v = v @ np.asarray(R).T
    return _finish(v + np.asarray(centre, dtype=float), f)


def loft_ring(loops: list[np.ndarray]) -> Mesh:
    """A closed ring solid through closed loops (each (k, 3), same k, same turning sense), joined
    loop to loop and the last back to the first: e.g. inner top, inner bottom, outer bottom,
    outer top gives a tapered tube wall with its rim and foot."""
    k = len(loops[0])
    n = len(loops)
    vertices = np.concatenate(loops)
    faces = []
    for li in range(n):
        lj = (li + 1) % n
        j = np.arange(k)
        a = li * k + j
        b = li * k + (j + 1) % k
        c = lj * k + (j + 1) % k
        d = lj * k + j
        faces += [np.stack([a, b, c], 1), np.stack([a, c, d], 1)]
    return _finish(vertices, np.concatenate(faces))


def frustum(bottom: np.ndarray, top: np.ndarray) -> Mesh:
    """A closed solid between a bottom and a top loop (each (k, 3), same turning sense, convex),
    e.g. a tapered box: sides joined loop to loop, both ends fanned."""
    k = len(bottom)
    vertices = np.concatenate([bottom, top])
    j = np.arange(k)
    a, b = j, (j + 1) % k
    faces = [np.stack([a, b, b + k], 1), np.stack([a, b + k, a + k], 1)]
    fan = np.arange(1, k - 1)
    faces.append(np.stack([np.zeros(k - 2, int), fan + 1, fan], 1))
    faces.append(np.stack([np.full(k - 2, k), fan + k, fan + 1 + k], 1))
    return _finish(vertices, np.concatenate(faces))


def square_loop(centre: np.ndarray, half: float, z: float) -> np.ndarray:
    """(4, 3) corners of a horizontal square, counter-clockwise seen from above."""
    cx, cy = float(centre[0]), float(centre[1])
    return np.array(
        [[cx - half, cy - half, z], [cx + half, cy - half, z],
         [cx + half, cy + half, z], [cx - half, cy + half, z]]
    )


def merge(meshes: list[Mesh]) -> Mesh:
    """Several meshes as one (vertex indices offset); each keeps its own orientation."""
    vertices, faces, offset = [], [], 0
    for v, f in meshes:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return (
        np.ascontiguousarray(np.concatenate(vertices), np.float64),
        np.ascontiguousarray(np.concatenate(faces), np.int32),
    )
