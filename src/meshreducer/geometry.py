"""Geometry helpers every part of MeshReducer shares: face and vertex normals of an indexed mesh,
bounds, and the exact welding of equal rows.

Vertex normals weight each incident triangle's normal by its area times the corner's angle.
The angle term (Thürmer & Wüthrich 1998, "Computing vertex normals from polygonal facets") makes the
result independent of how a face was cut into triangles: a quad split either way gives the same
normals at its corners. The area term lets large faces outweigh slivers that meet the vertex at a similar
angle, which suits game models whose n-gons were fan-triangulated into long thin triangles.
Reference: Jin, Lewis & West 2005, "A comparison of algorithms for vertex normal computation".
"""

from __future__ import annotations

import numpy as np

from ._jit import jit, prefetch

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
def column_bounds(points):
    """`bounds` for kernels (no check that there is a point)."""
    lo = points[0].copy()
    hi = points[0].copy()
    for i in range(1, points.shape[0]):
        for k in range(points.shape[1]):
            x = points[i, k]
            if x < lo[k] or x != x:  # a NaN sticks, as in ndarray.min and max
                lo[k] = x
            if x > hi[k] or x != x:
                hi[k] = x
    return lo, hi


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(points.min(axis=0), points.max(axis=0))`` of an (N, C) float64 array, N >= 1, in one pass:
    numpy reduces a 3-column array along its rows several times slower."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        raise ValueError("bounds of no points")
    return column_bounds(points)


_NEGATIVE_ZERO = -0x8000000000000000  # the bits of -0.0 read as an int64
_EXPONENT = 0x7FF0000000000000
_MANTISSA = 0x000FFFFFFFFFFFFF
_QUIET = 0x0008000000000000
_LOW_WORD = 0xFFFFFFFF
_PREFETCH_AHEAD = 16  # rows: enough table reads in flight to hide a memory round trip


@jit
def canonical_bits(bits):
    """The bits of ``x + 0.0`` for the float64 x whose bits are `bits` (as an int64): -0.0 becomes 0.0 and
    a signalling NaN quiet, as the addition would make them, without a pass that copies the array."""
    if bits & _EXPONENT == _EXPONENT:  # rare: infinities and NaNs
        return bits | _QUIET if bits & _MANTISSA != 0 else bits
    return 0 if bits == _NEGATIVE_ZERO else bits


@jit
def _hash_word(h, word):
    """One step of the row hash (FNV-1a over 64-bit words, with a shift that mixes high bits down)."""
    h = (h ^ np.uint64(word)) * np.uint64(1099511628211)
    return h ^ (h >> np.uint64(29))


_HASH_SEED = 14695981039346656037


@jit
def _hash_table(n):
    """An empty open-addressing table for n keys: a power of two of at least 2n + 2 slots (probes stay
    short at under half load), each -1 or `tag << 32 | group`, the tag being 31 bits of the key's hash
    so that a probe rarely has to read a key to tell it from another."""
    size = 1
    while size < 2 * n + 2:
        size *= 2
    return np.full(size, -1, dtype=np.int64)


@jit
def _hash_tag(h):
    return np.int64(h >> np.uint64(33)) << 32


@jit
def weld_bits(bits):
    """`weld_rows` for kernels: the rows of an (N, C) int64 array, float64 bits (``values.view(np.int64)``),
    grouped where equal as `canonical_bits`: (group of each row, first row of each group; a view into a
    buffer of N)."""
    n, cols = bits.shape
    hashes = np.empty(n, dtype=np.uint64)
    for i in range(n):
        h = np.uint64(_HASH_SEED)
        for j in range(cols):
            h = _hash_word(h, canonical_bits(bits[i, j]))
        hashes[i] = h
    table = _hash_table(n)
    mask = table.shape[0] - 1
    group = np.empty(n, dtype=np.int32)
    first = np.empty(n, dtype=np.int64)
    count = 0
    for i in range(n):
        if i + _PREFETCH_AHEAD < n:  # hash slots are random: without this nearly every probe waits on memory
            prefetch(table, np.int64(hashes[i + _PREFETCH_AHEAD] & np.uint64(mask)))
        slot = np.int64(hashes[i] & np.uint64(mask))
        tag = _hash_tag(hashes[i])
        while True:
            entry = table[slot]
            if entry < 0:
                table[slot] = tag | count
                first[count] = i
                group[i] = count
                count += 1
                break
            if entry - (entry & _LOW_WORD) == tag:
                g = entry & _LOW_WORD
                r = first[g]
                same = True
                for j in range(cols):
                    a = bits[r, j]
                    b = bits[i, j]
                    if a != b and canonical_bits(a) != canonical_bits(b):
                        same = False
                        break
                if same:
                    group[i] = g
                    break
            slot = (slot + 1) & mask
    return group, first[:count]


def weld_rows(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(group of each row, first row of each group) for the rows of `values` that are exactly equal;
    groups are numbered in order of first appearance, and -0.0 equals 0.0. Linear time (a hash table),
    unlike ``np.unique(axis=0)``, which sorts."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    if len(values) == 0:
        return np.zeros(0, np.int32), np.zeros(0, np.int64)
    group, first = weld_bits(values.view(np.int64))
    return group, first.copy()
