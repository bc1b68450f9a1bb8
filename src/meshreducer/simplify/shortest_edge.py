"""The original program's simplifier (thesis, 2017, chapter 4): collapse the shortest of randomly sampled edges.

The 2017 program repeated, until the triangle target was met:

1. draw K random triangles (K = 1000) and take the shortest of their edges;
2. move both end points to the edge's midpoint; a corner that moves takes the midpoint of the edge's two
   uvs when its triangle has the edge's material, and keeps its uv otherwise;
3. delete the triangles that had both end points (they became segments).

Here the mesh is indexed (one vertex per distinct position + normal + uv + skin links), so "both end
points" means every vertex at the two positions: vertices are welded by position into *points*, the two
points merge, and each vertex's attributes follow the original's uv rule; a vertex whose corners lie in
triangles of both materials is split in two so that only the corners of the edge's material change uv.
Normals become the renormalised sum of the vertex's normal and the most similar normal at the other end
(so hard edges along the edge keep their sides); skin links are blended at t = 0.5
(`weights.blend_links`). Triangles that become zero-area are deleted too.

Sampling. Drawing K triangles per collapse costs K random reads, about 2 s for the 900k-triangle mesh,
so the kernel draws from the same distribution without touching K triangles: the minimum of K uniform
draws among n triangles is the triangle of rank ``floor(n * (1 - V ** (1 / K)))`` in the order of
shortest edge (V uniform in (0, 1]), and that rank is found by two short scans of triangle counts per
length bucket (1024 buckets per octave of squared length, so lengths within a bucket differ by < 0.05%);
within a bucket, one of its newest 16 members is taken at random (triangles enter the buckets in a
seeded random order), which is the original's random choice among equal lengths.

Adjacency: per point, the list of its triangles and of its vertices, in flat arrays (start, count into
a reference array); a collapse writes the merged point's new lists at the end of the reference array,
which is compacted when full. Every step touches only the triangles around the edge.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable

import numpy as np

from .._jit import jit
from ..errors import Cancelled, SimplifyError
from ..model import Mesh
from .weights import blend_links

log = logging.getLogger(__name__)

SUB_BUCKETS = 1024  # per octave of squared edge length
N_BUCKETS = 1 << 16  # 64 octaves of squared length above the input's shortest edge

BLOCK = 16  # slots per block of a bucket's stack
SLACK = 1.0  # room for growth allocated up front, as a multiple of the usual need (0: grow on demand)

# Records: the fields one step reads together sit in one row (one cache line), because a collapse is
# a handful of random accesses into a mesh far larger than the cache, and each row is one memory read.
T_V, T_P, T_MAT, T_WIDTH = 0, 3, 6, 8  # trec (M, 8) int32: 3 vertices, 3 points, material (32 bytes)
# tb (M,) int32: each triangle's bucket, -1 once dead; apart from trec because the bucket stacks' stale
# entries are checked against it, and a compact array keeps those scattered reads in the cache
V_POINT, V_ALIVE, V_MARK, V_LOCAL, V_CANON, V_WIDTH = 0, 1, 2, 3, 4, 8  # vint (V, 8) int32
F_U, F_V, F_N, F_WIDTH = 0, 1, 2, 8  # vflt (V, 8) float64: uv, normal
P_TSTART, P_TCOUNT, P_VSTART, P_VCOUNT = 0, 1, 2, 3  # pinfo (P, 4) int64: triangle and vertex lists
# (TCOUNT = -1: merged into another point)

# kernel return codes
_TARGET = 0
_CHUNK_DONE = 1
_MAX_ERROR = 2
_NEED_TREF = 3
_NEED_VREF = 4
_NEED_VERTS = 5
_NEED_BLOCKS = 6
_EMPTY = 7

# counters[] slots (the kernel's resumable scalar state)
(
    _N_ALIVE,
    _TREF_END,
    _VREF_END,
    _N_VERTS,
    _STAMP,
    _COLLAPSES,
    _BLOCK_END,
    _FREE_BLOCK,
    _MAX_TLIST,
    _MAX_VLIST,
) = range(10)
_N_COUNTERS = 10


# ---------------------------------------------------------------------------------------------- welding
@jit
def weld_positions(bits):
    """Point id of each row of `bits` ((N, 3) uint64 views of float64 positions): equal rows, equal ids."""
    n = bits.shape[0]
    size = 1
    while size < 2 * n + 2:
        size <<= 1
    mask = size - 1
    table = np.full(size, -1, dtype=np.int64)
    point_of = np.empty(n, dtype=np.int32)
    first = np.empty(n, dtype=np.int64)  # first row of each point
    n_points = 0
    for i in range(n):
        h = bits[i, 0] * np.uint64(0x9E3779B97F4A7C15)
        h ^= bits[i, 1] * np.uint64(0xC2B2AE3D27D4EB4F) + (h >> np.uint64(29))
        h ^= bits[i, 2] * np.uint64(0x165667B19E3779F9) + (h >> np.uint64(31))
        h ^= h >> np.uint64(32)
        slot = np.int64(h & np.uint64(mask))
        while True:
            q = table[slot]
            if q < 0:
                table[slot] = n_points
                first[n_points] = i
                point_of[i] = n_points
                n_points += 1
                break
            r = first[q]
            if bits[r, 0] == bits[i, 0] and bits[r, 1] == bits[i, 1] and bits[r, 2] == bits[i, 2]:
                point_of[i] = q
                break
            slot = (slot + 1) & mask
    return point_of, first[:n_points].copy()


# ------------------------------------------------------------------------------------------ primitives
@jit
def _next_random(rng):
    """splitmix64 step on rng[0]; returns 64 random bits."""
    rng[0] += np.uint64(0x9E3779B97F4A7C15)
    z = rng[0]
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@jit
def _bucket(len2, e0):
    """Length bucket: piecewise-linear log2 of the squared length, SUB_BUCKETS per octave."""
    if len2 <= 0.0:
        return 0
    m, e = math.frexp(len2)
    b = (e - e0) * SUB_BUCKETS + int((m - 0.5) * (2.0 * SUB_BUCKETS))
    if b < 0:
        return 0
    if b >= N_BUCKETS:
        return N_BUCKETS - 1
    return b


@jit
def _count_add(counts, b, delta):
    """Triangles per bucket, and per run of 256 buckets (so a rank is found by two short scans)."""
    counts[b] += delta
    counts[N_BUCKETS + (b >> 8)] += delta


@jit
def _count_find(counts, j):
    """The bucket holding the j-th (0-based) triangle in bucket order."""
    rem = j
    c = 0
    while rem >= counts[N_BUCKETS + c]:
        rem -= counts[N_BUCKETS + c]
        c += 1
    b = c << 8
    while rem >= counts[b]:
        rem -= counts[b]
        b += 1
    return b


@jit
def _push(b, t, bhead, bfill, bslots, bnext, counters):
    """Put triangle t on bucket b's stack (blocks of BLOCK slots; a fresh or recycled block when full)."""
    h = bhead[b]
    if h < 0 or bfill[b] == BLOCK:
        k = counters[_FREE_BLOCK]
        if k >= 0:
            counters[_FREE_BLOCK] = bnext[k]
        else:
            k = counters[_BLOCK_END]
            counters[_BLOCK_END] += 1
        bnext[k] = h
        bhead[b] = k
        bfill[b] = 0
        h = k
    bslots[h, bfill[b]] = t
    bfill[b] += 1


@jit
def _pick(b, tb, bhead, bfill, bslots, bnext, counters, rng):
    """A random current member among the newest BLOCK entries of bucket b; stale entries (triangles that
    died or moved to another bucket) are dropped on the way. Bucket b must have a member."""
    while True:
        h = bhead[b]
        f = bfill[b]
        s = np.int64(_next_random(rng) % np.uint64(f))
        t = bslots[h, s]
        if tb[t] == b:
            return t
        bslots[h, s] = bslots[h, f - 1]
        f -= 1
        if f == 0:
            bhead[b] = bnext[h]
            bnext[h] = counters[_FREE_BLOCK]
            counters[_FREE_BLOCK] = h
            f = BLOCK
        bfill[b] = f


@jit
def _shortest_len2(trec, t, ppos):
    best = np.inf
    for c in range(3):
        p = trec[t, T_P + c]
        q = trec[t, T_P + (c + 1) % 3]
        d = 0.0
        for k in range(3):
            x = ppos[p, k] - ppos[q, k]
            d += x * x
        if d < best:
            best = d
    return best


@jit
def _is_degenerate(trec, t, ppos):
    """Two corners at one point, or zero area (relative to the longest edge)."""
    p0 = trec[t, T_P]
    p1 = trec[t, T_P + 1]
    p2 = trec[t, T_P + 2]
    if p0 == p1 or p1 == p2 or p2 == p0:
        return True
    ax = ppos[p1, 0] - ppos[p0, 0]
    ay = ppos[p1, 1] - ppos[p0, 1]
    az = ppos[p1, 2] - ppos[p0, 2]
    bx = ppos[p2, 0] - ppos[p0, 0]
    by = ppos[p2, 1] - ppos[p0, 1]
    bz = ppos[p2, 2] - ppos[p0, 2]
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    cross2 = cx * cx + cy * cy + cz * cz
    l2 = max(ax * ax + ay * ay + az * az, bx * bx + by * by + bz * bz)
    return cross2 <= 1e-24 * l2 * l2


@jit
def _shortest_len2_or_degenerate(trec, t, ppos):
    """`_shortest_len2`, or -1 when `_is_degenerate` (one pass over the corners for both)."""
    p0 = trec[t, T_P]
    p1 = trec[t, T_P + 1]
    p2 = trec[t, T_P + 2]
    if p0 == p1 or p1 == p2 or p2 == p0:
        return -1.0
    ax = ppos[p1, 0] - ppos[p0, 0]
    ay = ppos[p1, 1] - ppos[p0, 1]
    az = ppos[p1, 2] - ppos[p0, 2]
    bx = ppos[p2, 0] - ppos[p0, 0]
    by = ppos[p2, 1] - ppos[p0, 1]
    bz = ppos[p2, 2] - ppos[p0, 2]
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    cross2 = cx * cx + cy * cy + cz * cz
    la = ax * ax + ay * ay + az * az
    lb = bx * bx + by * by + bz * bz
    dx = bx - ax
    dy = by - ay
    dz = bz - az
    lc = dx * dx + dy * dy + dz * dz
    l2 = max(la, lb)
    if cross2 <= 1e-24 * l2 * l2:
        return -1.0
    return min(la, lb, lc)


# ------------------------------------------------------------------------------------------------ setup
@jit
def _build(tri, tri_mat, point_of, ppos, trec, tb, vint, pinfo, tref, vref, counters):
    """Records and adjacency lists, degenerate input triangles removed, each triangle's bucket set.
    Returns e0, the binary exponent below the shortest input edge (bucket 0)."""
    m = tri.shape[0]
    n_points = ppos.shape[0]
    n_vertices = point_of.shape[0]
    for v in range(n_vertices):
        vint[v, V_POINT] = point_of[v]
        vint[v, V_ALIVE] = 1
    n_alive = 0
    min_len2 = np.inf
    for t in range(m):
        for c in range(3):
            trec[t, T_V + c] = tri[t, c]
            trec[t, T_P + c] = point_of[tri[t, c]]
        trec[t, T_MAT] = tri_mat[t]
        if _is_degenerate(trec, t, ppos):
            tb[t] = -1
        else:
            tb[t] = 0
            n_alive += 1
            min_len2 = min(min_len2, _shortest_len2(trec, t, ppos))
    e0 = 0
    if n_alive:
        e0 = math.frexp(min_len2)[1] - 1
    pinfo[:, P_TCOUNT] = 0
    for t in range(m):
        if tb[t] >= 0:
            for c in range(3):
                pinfo[trec[t, T_P + c], P_TCOUNT] += 1
    acc = 0
    for p in range(n_points):
        pinfo[p, P_TSTART] = acc
        acc += pinfo[p, P_TCOUNT]
        pinfo[p, P_TCOUNT] = 0
    for t in range(m):
        if tb[t] >= 0:
            for c in range(3):
                p = trec[t, T_P + c]
                tref[pinfo[p, P_TSTART] + pinfo[p, P_TCOUNT]] = t
                pinfo[p, P_TCOUNT] += 1
    counters[_TREF_END] = acc
    pinfo[:, P_VCOUNT] = 0
    for v in range(n_vertices):
        pinfo[point_of[v], P_VCOUNT] += 1
    acc = 0
    for p in range(n_points):
        pinfo[p, P_VSTART] = acc
        acc += pinfo[p, P_VCOUNT]
        pinfo[p, P_VCOUNT] = 0
    for v in range(n_vertices):
        p = point_of[v]
        vref[pinfo[p, P_VSTART] + pinfo[p, P_VCOUNT]] = v
        pinfo[p, P_VCOUNT] += 1
    counters[_VREF_END] = acc
    for t in range(m):
        if tb[t] >= 0:
            tb[t] = _bucket(_shortest_len2(trec, t, ppos), e0)
    counters[_N_ALIVE] = n_alive
    counters[_N_VERTS] = n_vertices
    counters[_STAMP] = 0
    counters[_COLLAPSES] = 0
    counters[_MAX_TLIST] = 0
    counters[_MAX_VLIST] = 0
    for p in range(n_points):
        counters[_MAX_TLIST] = max(counters[_MAX_TLIST], pinfo[p, P_TCOUNT])
        counters[_MAX_VLIST] = max(counters[_MAX_VLIST], pinfo[p, P_VCOUNT])
    return e0


@jit
def _fill_buckets(order, tb, counts, bhead, bfill, bslots, bnext, counters):
    """Every alive triangle onto its bucket's stack, in the seeded `order` (tb: bucket of each, -1 dead)."""
    bhead[:] = -1
    counters[_FREE_BLOCK] = -1
    counters[_BLOCK_END] = 0
    for i in range(order.shape[0]):
        t = order[i]
        b = tb[t]
        if b >= 0:
            _count_add(counts, b, 1)
            _push(b, t, bhead, bfill, bslots, bnext, counters)


@jit
def _compact_refs(pinfo, start_col, refs, alive_of, alive_col, alive_min, out):
    """Copy each alive point's list of alive items into `out`, contiguously; returns the used length."""
    end = 0
    count_col = start_col + 1
    for p in range(pinfo.shape[0]):
        if pinfo[p, P_TCOUNT] < 0:  # a merged-away point
            continue
        s = pinfo[p, start_col]
        pinfo[p, start_col] = end
        for i in range(s, s + pinfo[p, count_col]):
            x = refs[i]
            if alive_of[x, alive_col] >= alive_min:
                out[end] = x
                end += 1
        pinfo[p, count_col] = end - pinfo[p, start_col]
    return end


# ---------------------------------------------------------------------------------------------- collapse
@jit
def _collapse_run(
    trec,
    tb,
    vint,
    vflt,
    vids,
    vw,
    ppos,
    pinfo,
    tref,
    vref,
    counts,
    bhead,
    bfill,
    bslots,
    bnext,
    counters,
    rng,
    e0,
    samples,
    target,
    max_collapses,
    max_err2,
    has_skin,
    longest,
):
    """Up to `max_collapses` collapses; returns a status code (_TARGET, _CHUNK_DONE, _NEED_*, ...).
    longest[0] keeps the largest squared length collapsed."""
    vcap = vint.shape[0]
    k_links = vids.shape[1]
    buf = 64
    surv = np.empty(buf, np.int64)
    dele = np.empty(buf, np.int64)
    vl = np.empty(buf, np.int64)
    rl = np.empty(2 * buf, np.int64)
    map_m = np.empty(buf, np.int64)
    map_o = np.empty(buf, np.int64)
    hm = np.zeros(buf, np.bool_)
    ho = np.zeros(buf, np.bool_)
    newn = np.empty((buf, 3))
    lids = np.zeros(k_links, np.int32)
    lw = np.zeros(k_links)
    inv_k = 1.0 / samples
    for _ in range(max_collapses):
        n = counters[_N_ALIVE]
        if n <= target:
            return _TARGET
        if n == 0:
            return _EMPTY
        # -- room for merging the two longest lists, else the caller grows arrays; checked before the
        # choice so that growing never changes which collapse comes next
        tmax = 2 * counters[_MAX_TLIST]
        vmax = 2 * counters[_MAX_VLIST]
        if counters[_TREF_END] + tmax > tref.shape[0]:
            return _NEED_TREF
        if counters[_VREF_END] + 2 * vmax > vref.shape[0]:
            return _NEED_VREF
        if counters[_N_VERTS] + vmax > vcap:
            return _NEED_VERTS
        if counters[_BLOCK_END] + tmax + 1 > bnext.shape[0]:
            return _NEED_BLOCKS
        # -- 1. the triangle the original's K samples would have found (see module docstring)
        u = (np.float64(_next_random(rng) >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)
        j = int(n * (1.0 - math.exp(math.log(u) * inv_k)))
        if j >= n:
            j = n - 1
        b = _count_find(counts, j)
        t = _pick(b, tb, bhead, bfill, bslots, bnext, counters, rng)
        # -- its shortest edge
        best = np.inf
        ca = 0
        for c in range(3):
            p = trec[t, T_P + c]
            q = trec[t, T_P + (c + 1) % 3]
            d = 0.0
            for k in range(3):
                x = ppos[p, k] - ppos[q, k]
                d += x * x
            if d < best:
                best = d
                ca = c
        if max_err2 >= 0.0 and best > max_err2:
            return _MAX_ERROR
        if best > longest[0]:
            longest[0] = best
        ea = trec[t, T_V + ca]
        eb = trec[t, T_V + (ca + 1) % 3]
        pa = trec[t, T_P + ca]
        pb = trec[t, T_P + (ca + 1) % 3]
        mat = trec[t, T_MAT]
        nt_in = pinfo[pa, P_TCOUNT] + pinfo[pb, P_TCOUNT]
        nv_in = pinfo[pa, P_VCOUNT] + pinfo[pb, P_VCOUNT]
        if nt_in > buf or nv_in > buf:
            buf = 2 * max(nt_in, nv_in)
            surv = np.empty(buf, np.int64)
            dele = np.empty(buf, np.int64)
            vl = np.empty(buf, np.int64)
            rl = np.empty(2 * buf, np.int64)
            map_m = np.empty(buf, np.int64)
            map_o = np.empty(buf, np.int64)
            hm = np.zeros(buf, np.bool_)
            ho = np.zeros(buf, np.bool_)
            newn = np.empty((buf, 3))
        counters[_STAMP] += 1
        stamp = counters[_STAMP]
        mx = 0.5 * (ppos[pa, 0] + ppos[pb, 0])
        my = 0.5 * (ppos[pa, 1] + ppos[pb, 1])
        mz = 0.5 * (ppos[pa, 2] + ppos[pb, 2])
        tu = 0.5 * (vflt[ea, F_U] + vflt[eb, F_U])
        tv = 0.5 * (vflt[ea, F_V] + vflt[eb, F_V])
        # -- 2. triangles around the edge: those with both points die, the others move a corner
        ns = 0
        nd = 0
        for side in range(2):
            p = pa if side == 0 else pb
            s0 = pinfo[p, P_TSTART]
            for i in range(s0, s0 + pinfo[p, P_TCOUNT]):
                x = tref[i]
                if tb[x] < 0:
                    continue
                has_a = False
                has_b = False
                for c in range(3):
                    q = trec[x, T_P + c]
                    has_a = has_a or q == pa
                    has_b = has_b or q == pb
                if has_a and has_b:
                    if side == 1:  # already found in pa's list
                        continue
                    dele[nd] = x
                    nd += 1
                else:
                    surv[ns] = x
                    ns += 1
        # -- the common case: one vertex at each point, one material around: no splits, no matching
        fast = pinfo[pa, P_VCOUNT] == 1 and pinfo[pb, P_VCOUNT] == 1
        if fast:
            for i in range(ns):
                if trec[surv[i], T_MAT] != mat:
                    fast = False
                    break
        if fast:
            sx = vflt[ea, F_N] + vflt[eb, F_N]
            sy = vflt[ea, F_N + 1] + vflt[eb, F_N + 1]
            sz = vflt[ea, F_N + 2] + vflt[eb, F_N + 2]
            length = math.sqrt(sx * sx + sy * sy + sz * sz)
            fast = length > 1e-12
        if fast:
            # ea is the one vertex at pa, eb at pb: ea becomes the merged vertex
            vflt[ea, F_N] = sx / length
            vflt[ea, F_N + 1] = sy / length
            vflt[ea, F_N + 2] = sz / length
            vflt[ea, F_U] = tu
            vflt[ea, F_V] = tv
            if has_skin:
                blend_links(vids[ea], vw[ea], vids[eb], vw[eb], 0.5, lids, lw)
                for k in range(k_links):
                    vids[ea, k] = lids[k]
                    vw[ea, k] = lw[k]
            vint[eb, V_ALIVE] = 0
            pinfo[pb, P_VCOUNT] = 0
            for i in range(ns):
                x = surv[i]
                for c in range(3):
                    if trec[x, T_P + c] == pb:
                        trec[x, T_P + c] = pa
                        trec[x, T_V + c] = ea
        else:
            # -- vertices at the two points, and which materials their surviving corners have
            nv = 0
            for side in range(2):
                p = pa if side == 0 else pb
                s0 = pinfo[p, P_VSTART]
                for i in range(s0, s0 + pinfo[p, P_VCOUNT]):
                    v = vref[i]
                    if vint[v, V_ALIVE] == 0 or vint[v, V_MARK] == stamp:
                        continue
                    vint[v, V_MARK] = stamp
                    vint[v, V_LOCAL] = nv
                    vl[nv] = v
                    hm[nv] = False
                    ho[nv] = False
                    nv += 1
            for i in range(ns):
                x = surv[i]
                same = trec[x, T_MAT] == mat
                for c in range(3):
                    q = trec[x, T_P + c]
                    if q != pa and q != pb:  # test the row's point first: other vertices' rows stay unread
                        continue
                    v = trec[x, T_V + c]
                    if vint[v, V_MARK] == stamp:
                        if same:
                            hm[vint[v, V_LOCAL]] = True
                        else:
                            ho[vint[v, V_LOCAL]] = True
            if has_skin:
                blend_links(vids[ea], vw[ea], vids[eb], vw[eb], 0.5, lids, lw)
            # -- normals: each vertex's with the most similar normal at the other end
            for i in range(nv):
                v = vl[i]
                at_a = vint[v, V_POINT] == pa
                best_dot = -np.inf
                w = -1
                for k in range(nv):
                    o = vl[k]
                    if (vint[o, V_POINT] == pa) != at_a:
                        dot = (
                            vflt[v, F_N] * vflt[o, F_N]
                            + vflt[v, F_N + 1] * vflt[o, F_N + 1]
                            + vflt[v, F_N + 2] * vflt[o, F_N + 2]
                        )
                        if dot > best_dot:
                            best_dot = dot
                            w = o
                sx = vflt[v, F_N]
                sy = vflt[v, F_N + 1]
                sz = vflt[v, F_N + 2]
                if w >= 0:
                    sx += vflt[w, F_N]
                    sy += vflt[w, F_N + 1]
                    sz += vflt[w, F_N + 2]
                length = math.sqrt(sx * sx + sy * sy + sz * sz)
                if length > 1e-12:
                    newn[i, 0] = sx / length
                    newn[i, 1] = sy / length
                    newn[i, 2] = sz / length
                else:
                    newn[i, 0] = vflt[v, F_N]
                    newn[i, 1] = vflt[v, F_N + 1]
                    newn[i, 2] = vflt[v, F_N + 2]
            # -- the original's uv rule; a vertex used by both materials splits
            nr = 0
            for i in range(nv):
                v = vl[i]
                if not hm[i] and not ho[i]:
                    vint[v, V_ALIVE] = 0
                    continue
                vint[v, V_POINT] = pa
                for k in range(3):
                    vflt[v, F_N + k] = newn[i, k]
                if has_skin:
                    for k in range(k_links):
                        vids[v, k] = lids[k]
                        vw[v, k] = lw[k]
                if hm[i] and ho[i]:
                    v2 = counters[_N_VERTS]
                    counters[_N_VERTS] += 1
                    vint[v2, V_ALIVE] = 1
                    vint[v2, V_POINT] = pa
                    for k in range(3):
                        vflt[v2, F_N + k] = newn[i, k]
                    vflt[v2, F_U] = tu
                    vflt[v2, F_V] = tv
                    if has_skin:
                        for k in range(k_links):
                            vids[v2, k] = lids[k]
                            vw[v2, k] = lw[k]
                    map_m[i] = v2
                    map_o[i] = v
                    rl[nr] = v
                    rl[nr + 1] = v2
                    nr += 2
                elif hm[i]:
                    vflt[v, F_U] = tu
                    vflt[v, F_V] = tv
                    map_m[i] = v
                    rl[nr] = v
                    nr += 1
                else:
                    map_o[i] = v
                    rl[nr] = v
                    nr += 1
            # -- vertices at the merged point that became identical are merged (position and links agree)
            vref_end = counters[_VREF_END]
            nkeep = 0
            for i in range(nr):
                v = rl[i]
                vint[v, V_CANON] = v
                for k in range(nkeep):
                    o = vref[vref_end + k]
                    if (
                        vflt[v, F_U] == vflt[o, F_U]
                        and vflt[v, F_V] == vflt[o, F_V]
                        and vflt[v, F_N] == vflt[o, F_N]
                        and vflt[v, F_N + 1] == vflt[o, F_N + 1]
                        and vflt[v, F_N + 2] == vflt[o, F_N + 2]
                    ):
                        vint[v, V_CANON] = o
                        vint[v, V_ALIVE] = 0
                        break
                if vint[v, V_CANON] == v:
                    vref[vref_end + nkeep] = v
                    nkeep += 1
            pinfo[pa, P_VSTART] = vref_end
            pinfo[pa, P_VCOUNT] = nkeep
            counters[_MAX_VLIST] = max(counters[_MAX_VLIST], nkeep)
            counters[_VREF_END] = vref_end + nkeep
            for i in range(ns):
                x = surv[i]
                same = trec[x, T_MAT] == mat
                for c in range(3):
                    q = trec[x, T_P + c]
                    if q != pa and q != pb:
                        continue
                    v = trec[x, T_V + c]
                    if vint[v, V_MARK] == stamp:
                        li = vint[v, V_LOCAL]
                        trec[x, T_V + c] = vint[map_m[li] if same else map_o[li], V_CANON]
                    trec[x, T_P + c] = pa
        # -- 3. the points merge; dead triangles leave the buckets, moved ones change bucket
        ppos[pa, 0] = mx
        ppos[pa, 1] = my
        ppos[pa, 2] = mz
        for i in range(nd):
            x = dele[i]
            _count_add(counts, tb[x], -1)
            tb[x] = -1
        n -= nd
        tref_end = counters[_TREF_END]
        nt = 0
        for i in range(ns):
            x = surv[i]
            len2 = _shortest_len2_or_degenerate(trec, x, ppos)
            if len2 < 0.0:
                _count_add(counts, tb[x], -1)
                tb[x] = -1
                n -= 1
                continue
            nb = _bucket(len2, e0)
            if nb != tb[x]:
                _count_add(counts, tb[x], -1)
                _count_add(counts, nb, 1)
                tb[x] = nb
                _push(nb, x, bhead, bfill, bslots, bnext, counters)
            tref[tref_end + nt] = x
            nt += 1
        pinfo[pa, P_TSTART] = tref_end
        pinfo[pa, P_TCOUNT] = nt
        counters[_MAX_TLIST] = max(counters[_MAX_TLIST], nt)
        pinfo[pb, P_TCOUNT] = -1  # merged away
        pinfo[pb, P_VCOUNT] = 0
        counters[_TREF_END] = tref_end + nt
        counters[_N_ALIVE] = n
        counters[_COLLAPSES] += 1
    return _TARGET if counters[_N_ALIVE] <= target else _CHUNK_DONE


# ------------------------------------------------------------------------------------------------ driver
def simplify_mesh(
    mesh: Mesh,
    target_triangles: int,
    *,
    max_error_abs: float | None = None,
    seed: int = 0,
    samples: int = 1000,
    progress: Callable[[float], None] | None = None,
    cancel: threading.Event | None = None,
) -> tuple[Mesh, dict]:
    """Collapse shortest sampled edges until `target_triangles` remain; returns (mesh, info).

    `max_error_abs` (model units) also stops it once the edge to collapse is longer than that: the
    original's only measure of the error a collapse makes is the length of the edge it removes.
    `samples` is the original's K. The same seed gives the same output. info holds ``reason`` (why it
    stopped), ``triangles``, ``collapses``, ``removed_degenerate_input`` and ``error``: the longest edge
    collapsed (model units), the original's measure of the error.
    """
    if target_triangles < 0:
        raise SimplifyError(f"target_triangles must be >= 0, got {target_triangles}")
    if samples < 1:
        raise SimplifyError(f"samples must be >= 1, got {samples}")
    _check_cancel(cancel)
    n_in = mesh.vertex_count
    m = mesh.triangle_count
    skinned = mesh.bone_ids is not None and mesh.bone_weights is not None
    k_links = mesh.influences if skinned else 0

    point_of, first = weld_positions(np.ascontiguousarray(mesh.positions + 0.0).view(np.uint64))
    ppos = mesh.positions[first]
    n_points = len(ppos)

    vcap = n_in + int(SLACK * (n_in // 4 + 1024))
    vint = np.zeros((vcap, V_WIDTH), np.int32)
    vflt = np.zeros((vcap, F_WIDTH))
    vflt[:n_in, F_U : F_V + 1] = mesh.uvs
    vflt[:n_in, F_N : F_N + 3] = mesh.normals
    vids = np.zeros((vcap, k_links), np.int32)
    vw = np.zeros((vcap, k_links))
    if skinned:
        vids[:n_in] = mesh.bone_ids
        vw[:n_in] = mesh.bone_weights
    trec = np.zeros((m, T_WIDTH), np.int32)
    tb = np.zeros(m, np.int32)
    pinfo = np.zeros((n_points, 4), np.int64)
    tref = np.empty(3 * m + int(SLACK * (3 * m + 1024)), np.int32)
    vref = np.empty(n_in + int(SLACK * (n_in + 2 * m + 1024)), np.int32)
    counts = np.zeros(N_BUCKETS + N_BUCKETS // 256, np.int32)
    bhead = np.empty(N_BUCKETS, np.int32)
    bfill = np.zeros(N_BUCKETS, np.int32)
    counters = np.zeros(_N_COUNTERS, np.int64)
    rng_stream = np.random.default_rng(seed)
    order = rng_stream.permutation(m).astype(np.int32)
    rng = np.array([rng_stream.integers(0, 2**63, dtype=np.int64)], dtype=np.uint64)
    e0 = _build(
        mesh.triangles, mesh.material_ids, point_of, ppos, trec, tb, vint, pinfo, tref, vref, counters
    )
    used_buckets = int(np.count_nonzero(np.bincount(tb[tb >= 0], minlength=1)))
    n_blocks = m // BLOCK + used_buckets + 1 + int(SLACK * (m // 8 + N_BUCKETS))  # 1st terms: the fill
    bslots = np.empty((n_blocks, BLOCK), np.int32)
    bnext = np.empty(n_blocks, np.int32)
    _fill_buckets(order, tb, counts, bhead, bfill, bslots, bnext, counters)

    n_start = int(counters[_N_ALIVE])
    to_remove = max(n_start - target_triangles, 1)
    chunk = max(2000, to_remove // 50)  # a chunk is a few milliseconds: progress and cancel stay prompt
    max_err2 = -1.0 if max_error_abs is None else float(max_error_abs) ** 2
    longest = np.zeros(1)
    while True:
        _check_cancel(cancel)
        status = _collapse_run(
            trec,
            tb,
            vint,
            vflt,
            vids,
            vw,
            ppos,
            pinfo,
            tref,
            vref,
            counts,
            bhead,
            bfill,
            bslots,
            bnext,
            counters,
            rng,
            e0,
            samples,
            target_triangles,
            chunk,
            max_err2,
            skinned,
            longest,
        )
        if status == _NEED_TREF:
            tref = _compacted_refs(
                pinfo,
                P_TSTART,
                tref,
                tb.reshape(-1, 1),
                0,
                0,
                counters,
                _TREF_END,
                2 * int(counters[_MAX_TLIST]),
            )
        elif status == _NEED_VREF:
            vref = _compacted_refs(
                pinfo, P_VSTART, vref, vint, V_ALIVE, 1, counters, _VREF_END, 4 * int(counters[_MAX_VLIST])
            )
        elif status == _NEED_VERTS:
            vint, vflt, vids, vw = (np.concatenate([a, np.zeros_like(a)]) for a in (vint, vflt, vids, vw))
        elif status == _NEED_BLOCKS:
            bslots = np.concatenate([bslots, np.empty_like(bslots)])
            bnext = np.concatenate([bnext, np.empty_like(bnext)])
        elif status != _CHUNK_DONE:
            break
        if progress is not None:
            progress(min(1.0, (n_start - int(counters[_N_ALIVE])) / to_remove))

    if status == _TARGET:
        reason = "target reached"
    elif status == _MAX_ERROR:
        reason = "max error reached"
    else:
        reason = "no collapse possible: no triangles left"
    out = _compacted_mesh(trec, tb, vint, vflt, vids, vw, ppos, skinned)
    assert out.triangle_count == counters[_N_ALIVE]
    info = {
        "method": "shortest-edge",
        "reason": reason,
        "triangles": out.triangle_count,
        "collapses": int(counters[_COLLAPSES]),
        "removed_degenerate_input": m - n_start,
        "error": math.sqrt(longest[0]),
        "seed": seed,
        "samples": samples,
    }
    if progress is not None:
        progress(1.0)
    log.debug("shortest-edge: %d -> %d triangles (%s)", m, out.triangle_count, reason)
    return out, info


def _check_cancel(cancel: threading.Event | None) -> None:
    if cancel is not None and cancel.is_set():
        raise Cancelled("simplification cancelled")


def _compacted_refs(pinfo, start_col, refs, records, alive_col, alive_min, counters, slot, need):
    """The reference array compacted, and grown so that at least half of it is free beyond `need`."""
    live = pinfo[:, start_col + 1]
    live = int(live[live > 0].sum())
    size = max(len(refs), 2 * (live + need))
    out = np.empty(size, refs.dtype)
    counters[slot] = _compact_refs(pinfo, start_col, refs, records, alive_col, alive_min, out)
    return out


def _compacted_mesh(trec, tb, vint, vflt, vids, vw, ppos, skinned) -> Mesh:
    """The alive triangles over the vertices they use (unused vertices dropped, order kept)."""
    alive = tb >= 0
    kept = trec[alive, T_V : T_V + 3]
    used, inverse = np.unique(kept, return_inverse=True)
    return Mesh(
        ppos[vint[used, V_POINT]],
        vflt[used, F_N : F_N + 3],
        vflt[used, F_U : F_V + 1],
        inverse.reshape(-1, 3).astype(np.int32),
        trec[alive, T_MAT],
        vids[used] if skinned else None,
        vw[used] if skinned else None,
    )
