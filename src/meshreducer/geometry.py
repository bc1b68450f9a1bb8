"""Geometry helpers every part of MeshReducer shares: face and vertex normals of an indexed mesh.

Vertex normals weight each incident triangle's normal by its area times the corner's angle.
The angle term (Thürmer & Wüthrich 1998, "Computing vertex normals from polygonal facets") makes the
result independent of how a face was cut into triangles: a quad split either way gives the same
normals at its corners. The area term lets large faces outweigh slivers that meet the vertex at a similar
angle, which suits game models whose n-gons were fan-triangulated into long thin triangles.
Reference: Jin, Lewis & West 2005, "A comparison of algorithms for vertex normal computation".
"""

from __future__ import annotations

import numpy as np

from ._jit import jit

#: The normal given to vertices no (non-degenerate) triangle touches.
DEFAULT_NORMAL = (0.0, 0.0, 1.0)


def face_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit normals (M, 3) of triangles (counter-clockwise front); (0, 0, 0) for zero-area triangles."""
    p = np.asarray(positions, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    length = np.linalg.norm(n, axis=1)
    ok = length > 0
    n[ok] /= length[ok, None]
    n[~ok] = 0.0
    return n


def vertex_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit vertex normals (N, 3), N = len(positions): the sum over incident triangles of the triangle's
    normal x its area x the corner angle, normalised.

    Zero-area (and non-finite) triangles are ignored; a vertex no triangle touches, or whose
    contributions cancel, gets `DEFAULT_NORMAL`. `triangles` must index into `positions`.
    """
    p = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    t = np.ascontiguousarray(triangles, dtype=np.int64).reshape(-1, 3)
    out = np.zeros_like(p)
    _accumulate_vertex_normals(p, t, out)
    _normalise_rows(out, DEFAULT_NORMAL[0], DEFAULT_NORMAL[1], DEFAULT_NORMAL[2])
    return out


@jit
def _accumulate_vertex_normals(p, tris, out):
    for t in range(tris.shape[0]):
        a = tris[t, 0]
        b = tris[t, 1]
        c = tris[t, 2]
        abx = p[b, 0] - p[a, 0]
        aby = p[b, 1] - p[a, 1]
        abz = p[b, 2] - p[a, 2]
        acx = p[c, 0] - p[a, 0]
        acy = p[c, 1] - p[a, 1]
        acz = p[c, 2] - p[a, 2]
        bcx = p[c, 0] - p[b, 0]
        bcy = p[c, 1] - p[b, 1]
        bcz = p[c, 2] - p[b, 2]
        # |ab x ac| is twice the area, so the unnormalised cross product already carries the area weight
        nx = aby * acz - abz * acy
        ny = abz * acx - abx * acz
        nz = abx * acy - aby * acx
        twice_area = np.sqrt(nx * nx + ny * ny + nz * nz)
        if not (twice_area > 0.0 and twice_area < np.inf):
            continue
        # Every corner's |edge x edge| is twice_area, so atan2(twice_area, dot) is the corner angle,
        # accurate also for angles near 0 and pi where acos is not.
        angle_a = np.arctan2(twice_area, abx * acx + aby * acy + abz * acz)
        angle_b = np.arctan2(twice_area, -(abx * bcx + aby * bcy + abz * bcz))
        angle_c = np.arctan2(twice_area, acx * bcx + acy * bcy + acz * bcz)
        out[a, 0] += nx * angle_a
        out[a, 1] += ny * angle_a
        out[a, 2] += nz * angle_a
        out[b, 0] += nx * angle_b
        out[b, 1] += ny * angle_b
        out[b, 2] += nz * angle_b
        out[c, 0] += nx * angle_c
        out[c, 1] += ny * angle_c
        out[c, 2] += nz * angle_c


@jit
def _normalise_rows(v, dx, dy, dz):
    for i in range(v.shape[0]):
        length = np.sqrt(v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
        if length > 0.0 and length < np.inf:
            v[i, 0] /= length
            v[i, 1] /= length
            v[i, 2] /= length
        else:
            v[i, 0] = dx
            v[i, 1] = dy
            v[i, 2] = dz


def normalise_rows(vectors: np.ndarray) -> np.ndarray:
    """A copy of (N, 3) `vectors` scaled to unit length; zero or non-finite rows become `DEFAULT_NORMAL`."""
    out = np.array(vectors, dtype=np.float64, order="C").reshape(-1, 3)
    _normalise_rows(out, DEFAULT_NORMAL[0], DEFAULT_NORMAL[1], DEFAULT_NORMAL[2])
    return out


@jit
def _weld_bits(keys):
    """Group equal rows of an (N, C) int64 array by open-addressing hashing (FNV-1a over the words):
    (group of each row, first row of each group), groups numbered in order of first appearance."""
    n, cols = keys.shape
    size = 1
    while size < 2 * n + 2:
        size *= 2
    table = np.full(size, -1, dtype=np.int32)
    group = np.empty(n, dtype=np.int32)
    first = np.empty(n, dtype=np.int64)
    count = 0
    for i in range(n):
        h = np.uint64(14695981039346656037)
        for j in range(cols):
            h = (h ^ np.uint64(keys[i, j])) * np.uint64(1099511628211)
            h ^= h >> np.uint64(29)
        slot = np.int64(h & np.uint64(size - 1))
        while True:
            g = table[slot]
            if g < 0:
                table[slot] = count
                first[count] = i
                group[i] = count
                count += 1
                break
            r = first[g]
            same = True
            for j in range(cols):
                if keys[r, j] != keys[i, j]:
                    same = False
                    break
            if same:
                group[i] = g
                break
            slot = (slot + 1) & (size - 1)
    return group, first[:count].copy()


def weld_rows(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(group of each row, first row of each group) for the rows of `values` that are exactly equal;
    groups are numbered in order of first appearance, and -0.0 equals 0.0. Linear time (a hash table),
    unlike ``np.unique(axis=0)``, which sorts."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    if len(values) == 0:
        return np.zeros(0, np.int32), np.zeros(0, np.int64)
    keys = np.ascontiguousarray(values + 0.0).view(np.int64)  # + 0.0 turns -0.0 into 0.0
    return _weld_bits(keys)
