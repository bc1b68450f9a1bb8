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
shortest edge (V uniform in (0, 1]), and that rank is found by three short scans of triangle counts
per length bucket, per 16 and per 256 buckets (1024 buckets per octave of squared length, so lengths
within a bucket differ by < 0.05%); within a bucket, one of its newest 16 members is taken at random
(each bucket's members enter it in a seeded random order), which is the original's random choice among
equal lengths.

Adjacency: per point, the list of its triangles and of its vertices, in flat arrays (start, count into
a reference array); a collapse writes the merged point's new lists at the end of the reference array,
which is compacted when full. Every step touches only the triangles around the edge.

Speed. A collapse at a random place in a big mesh is a chain of dependent cache misses (the sampled
triangle, its points, their triangle lists, those triangles, their points), about 0.1 us each, so the
layout puts what one link of the chain reads into one 64-byte row, the loops that read cold rows have no
branches (so that their reads overlap), and the loop body calls no numba function that takes arrays
(such a call costs about 0.1 us here). About 1.5 us per collapse on the 900k-triangle mesh.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from .._jit import jit
from ..errors import Cancelled, SimplifyError
from ..geometry import weld_rows
from ..model import Mesh
from .weights import blend_links

log = logging.getLogger(__name__)

SUB_BUCKETS = 1024  # per octave of squared edge length
N_BUCKETS = 1 << 16  # 64 octaves of squared length above the input's shortest edge
# The counts array: triangles per bucket, then per run of 16 buckets (at _COUNT_MID), per run of 256
# (at _COUNT_TOP), so that a rank is found by three scans of at most 16 steps each (in `_collapse_run`);
# counts[_COUNT_LOW] is a lower bound of the first non-empty run of 256
_COUNT_MID = N_BUCKETS
_COUNT_TOP = _COUNT_MID + N_BUCKETS // 16
_COUNT_LOW = _COUNT_TOP + N_BUCKETS // 256
_COUNT_SIZE = _COUNT_LOW + 1

BLOCK = 16  # slots per block of a bucket's stack
SLACK = 1.0  # room for growth allocated up front, as a multiple of the usual need (0: grow on demand)

# Records: the fields one step reads together sit in one row (one cache line), because a collapse is
# a handful of random accesses into a mesh far larger than the cache, and each row is one memory read.
# The rows are allocated on 64-byte boundaries (`_aligned_zeros`), so that a row never straddles two lines.
# A collapse is a chain of dependent random reads (sampled triangle -> its points -> their triangle lists
# -> those triangles -> their points); each link of the chain costs a memory latency, so data read at
# the same link share a row: a triangle's bucket sits in its row (the kernels see it as the strided view
# `tb`), a point's list heads beside its position (the strided views `ppos` and `pinfo`), a vertex's
# integer fields beside its uv and normal (`vint`, `vflt`).
T_V, T_P, T_MAT, T_B, T_WIDTH = 0, 3, 6, 7, 8  # trec (M, 8) int32: 3 vertices, 3 points, material, bucket
# (bucket -1: the triangle is dead)
# vrec (V, 8) float64 = 64 bytes per vertex: uv and normal in columns 0..4 (`vflt`), and as int32 in
# bytes 40..59 the vertex's point, alive flag and a collapse's scratch fields (`vint`)
F_U, F_V, F_N = 0, 1, 2
V_POINT, V_ALIVE, V_MARK, V_LOCAL, V_CANON = 0, 1, 2, 3, 4
_VINT_COLUMN = 10  # vint's first int32 column in vrec's int32 view
# prec (P, 8) float64 = 64 bytes per point: position in columns 0..2 (`ppos`), and as int32 in bytes
# 24..39 the point's triangle and vertex lists (`pinfo`, columns below; TCOUNT = -1: merged away)
P_TSTART, P_TCOUNT, P_VSTART, P_VCOUNT = 0, 1, 2, 3
_PINFO_COLUMN = 6  # pinfo's first int32 column in prec's int32 view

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

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # splitmix64's increment


# ------------------------------------------------------------------------------------------ primitives
@intrinsic
def _prefetch(typingctx, array, row):
    """Ask the CPU to start fetching the first element of array[row] into the cache; no other effect.
    Unlike a read, a prefetch does not wait for the memory, so reads issued after it are not held up."""

    def codegen(context, builder, signature, args):
        array_type = signature.args[0]
        ary = context.make_array(array_type)(context, builder, args[0])
        index = [args[1]] + [context.get_constant(types.intp, 0)] * (array_type.ndim - 1)
        ptr = cgutils.get_item_pointer(context, builder, array_type, ary, index, wraparound=False)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]), "llvm.prefetch.p0"
        )
        builder.call(fn, [builder.bitcast(ptr, i8p), i32(0), i32(3), i32(1)])  # read, keep, data
        return context.get_dummy_value()

    return types.void(array, types.intp), codegen


if numba.config.DISABLE_JIT:  # the kernels run as plain Python (see meshreducer._jit): nothing to prefetch

    def _prefetch(array, row):
        pass


@jit
def _next_random(rng):
    """splitmix64 step on rng[0]; returns 64 random bits."""
    rng[0] += _GOLDEN
    return _mix(rng[0])


@jit
def _mix(z):
    """splitmix64's output function (scalars only, so that the collapse loop can call it for free)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@jit
def _below(rng, n):
    """A random integer in [0, n), n < 2**32 (a multiply instead of a division; bias < n / 2**32)."""
    return np.int64(((_next_random(rng) >> np.uint64(32)) * np.uint64(n)) >> np.uint64(32))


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
def _build(mesh_arrays, point_of, first, ppos, vflt, trec, tb, vint, pinfo, tref, vref, counts, counters):
    """Records and adjacency lists, degenerate input triangles removed, each triangle's bucket set and
    counted (mesh_arrays: the mesh's positions, uvs, normals, triangles, material ids). The passes over
    the triangles read the mesh's positions (compact, in mesh order: mostly cached), write the big
    records in order and do their scattered counting in small arrays. Returns e0, the binary exponent
    below the shortest input edge (bucket 0)."""
    positions, uvs, normals, tri, tri_mat = mesh_arrays
    m = tri.shape[0]
    n_points = first.shape[0]
    n_vertices = point_of.shape[0]
    for p in range(n_points):
        for k in range(3):
            ppos[p, k] = positions[first[p], k]
    for v in range(n_vertices):
        vint[v, V_POINT] = point_of[v]
        vint[v, V_ALIVE] = 1
        vflt[v, F_U] = uvs[v, 0]
        vflt[v, F_V] = uvs[v, 1]
        for k in range(3):
            vflt[v, F_N + k] = normals[v, k]
    len2 = np.empty(m)
    tcount = np.zeros(n_points + 1, np.int32)
    n_alive = 0
    min_len2 = np.inf
    for t in range(m):
        p0 = point_of[tri[t, 0]]
        p1 = point_of[tri[t, 1]]
        p2 = point_of[tri[t, 2]]
        for c in range(3):
            trec[t, T_V + c] = tri[t, c]
        trec[t, T_P] = p0
        trec[t, T_P + 1] = p1
        trec[t, T_P + 2] = p2
        trec[t, T_MAT] = tri_mat[t]
        d = _len2_or_degenerate(positions, tri[t, 0], tri[t, 1], tri[t, 2], p0, p1, p2)
        len2[t] = d
        if d < 0.0:
            tb[t] = -1
        else:
            tb[t] = 0
            n_alive += 1
            min_len2 = min(min_len2, d)
            tcount[p0] += 1
            tcount[p1] += 1
            tcount[p2] += 1
    e0 = 0
    if n_alive:
        e0 = math.frexp(min_len2)[1] - 1
    # triangle lists: tcount becomes each point's start, then its end
    acc = 0
    max_t = 0
    for p in range(n_points):
        c = tcount[p]
        tcount[p] = acc
        acc += c
        max_t = max(max_t, c)
    tcount[n_points] = acc
    tstart = tcount.copy()
    for t in range(m):
        if tb[t] >= 0:
            for c in range(3):
                p = trec[t, T_P + c]
                tref[tcount[p]] = t
                tcount[p] += 1
            b = _bucket(len2[t], e0)
            tb[t] = b
            counts[b] += 1
    for b in range(N_BUCKETS):
        counts[_COUNT_MID + (b >> 4)] += counts[b]
        counts[_COUNT_TOP + (b >> 8)] += counts[b]
    counters[_TREF_END] = acc
    # vertex lists
    vcount = np.zeros(n_points + 1, np.int32)
    for v in range(n_vertices):
        vcount[point_of[v]] += 1
    acc = 0
    max_v = 0
    for p in range(n_points):
        c = vcount[p]
        vcount[p] = acc
        acc += c
        max_v = max(max_v, c)
    vstart = vcount.copy()
    for v in range(n_vertices):
        p = point_of[v]
        vref[vcount[p]] = v
        vcount[p] += 1
    counters[_VREF_END] = acc
    for p in range(n_points):
        pinfo[p, P_TSTART] = tstart[p]
        pinfo[p, P_TCOUNT] = tcount[p] - tstart[p]
        pinfo[p, P_VSTART] = vstart[p]
        pinfo[p, P_VCOUNT] = vcount[p] - vstart[p]
    counts[_COUNT_LOW] = 0
    counters[_N_ALIVE] = n_alive
    counters[_N_VERTS] = n_vertices
    counters[_STAMP] = 0
    counters[_COLLAPSES] = 0
    counters[_MAX_TLIST] = max_t
    counters[_MAX_VLIST] = max_v
    return e0


@jit
def _len2_or_degenerate(positions, v0, v1, v2, p0, p1, p2):
    """Squared length of the shortest edge of the triangle on rows v0 v1 v2 of `positions` (at points
    p0 p1 p2), or -1 when it is degenerate (two corners at one point, or zero area relative to the
    longest edge)."""
    if p0 == p1 or p1 == p2 or p2 == p0:
        return -1.0
    ax = positions[v1, 0] - positions[v0, 0]
    ay = positions[v1, 1] - positions[v0, 1]
    az = positions[v1, 2] - positions[v0, 2]
    bx = positions[v2, 0] - positions[v0, 0]
    by = positions[v2, 1] - positions[v0, 1]
    bz = positions[v2, 2] - positions[v0, 2]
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


@jit
def _fill_buckets(tb, counts, bhead, bfill, bslots, bnext, counters, rng):
    """Every alive triangle onto its bucket's stack (tb: bucket of each, -1 dead; counts: as counted by
    `_build`), each bucket's members in a seeded random order: sorted into place by bucket in one pass
    over the triangles, then shuffled within each bucket (Fisher-Yates), so that no pass reads the
    triangles at random."""
    bhead[:] = -1
    counters[_FREE_BLOCK] = -1
    counters[_BLOCK_END] = 0
    start = np.empty(N_BUCKETS + 1, np.int64)
    acc = 0
    for b in range(N_BUCKETS):
        start[b] = acc
        acc += counts[b]
    start[N_BUCKETS] = acc
    cursor = start[:N_BUCKETS].copy()
    flat = np.empty(acc, np.int32)
    for t in range(tb.shape[0]):
        b = tb[t]
        if b >= 0:
            flat[cursor[b]] = t
            cursor[b] += 1
    for b in range(N_BUCKETS):
        s0 = start[b]
        for i in range(start[b + 1] - 1, s0, -1):
            k = s0 + _below(rng, i - s0 + 1)
            x = flat[i]
            flat[i] = flat[k]
            flat[k] = x
        # the stack that pushing flat[s0:] in order would build: full blocks, the newest on top
        c = start[b + 1] - s0
        if c == 0:
            continue
        k0 = counters[_BLOCK_END]
        n_blocks = (c + BLOCK - 1) // BLOCK
        for i in range(c):
            bslots[k0 + i // BLOCK, i % BLOCK] = flat[s0 + i]
        bnext[k0] = -1
        for k in range(k0 + 1, k0 + n_blocks):
            bnext[k] = k - 1
        bhead[b] = k0 + n_blocks - 1
        bfill[b] = c - BLOCK * (n_blocks - 1)
        counters[_BLOCK_END] = k0 + n_blocks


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
    gx = np.empty(buf, np.int64)
    grow = np.empty((buf, 4), np.int64)
    gpos = np.empty((buf, 9))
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
        # (helpers written out as in step 3)
        rng[0] += _GOLDEN
        u = (np.float64(_mix(rng[0]) >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)
        j = int(n * (1.0 - math.exp(math.log(u) * inv_k)))
        if j >= n:
            j = n - 1
        # the bucket holding the j-th triangle in bucket order: three scans of at most 16 steps (see
        # _COUNT_MID); low runs that became empty mostly stay empty (the shortest edges go first)
        c = counts[_COUNT_LOW]
        while counts[_COUNT_TOP + c] == 0:
            c += 1
        counts[_COUNT_LOW] = c
        rem = j
        while rem >= counts[_COUNT_TOP + c]:
            rem -= counts[_COUNT_TOP + c]
            c += 1
        g = c << 4
        while rem >= counts[_COUNT_MID + g]:
            rem -= counts[_COUNT_MID + g]
            g += 1
        b = g << 4
        while rem >= counts[b]:
            rem -= counts[b]
            b += 1
        # a random current member among the newest BLOCK entries of bucket b. Stale entries (triangles
        # that died or moved to another bucket) are dropped: the whole head block at once (its reads
        # are independent, so they overlap in memory), then the choice is uniform among the current
        # members, which is the same as drawing slots at random and dropping stale ones until a current
        # one comes up
        while True:
            h = bhead[b]
            f = 0
            for s in range(bfill[b]):
                x = bslots[h, s]
                bslots[h, f] = x  # no branch: slot f <= s is read already
                f += tb[x] == b
            if f > 0:
                bfill[b] = f
                break
            bhead[b] = bnext[h]
            bnext[h] = counters[_FREE_BLOCK]
            counters[_FREE_BLOCK] = h
            bfill[b] = BLOCK
        rng[0] += _GOLDEN
        t = bslots[h, np.int64(((_mix(rng[0]) >> np.uint64(32)) * np.uint64(f)) >> np.uint64(32))]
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
            gx = np.empty(buf, np.int64)
            grow = np.empty((buf, 4), np.int64)
            gpos = np.empty((buf, 9))
        counters[_STAMP] += 1
        stamp = counters[_STAMP]
        mx = 0.5 * (ppos[pa, 0] + ppos[pb, 0])
        my = 0.5 * (ppos[pa, 1] + ppos[pb, 1])
        mz = 0.5 * (ppos[pa, 2] + ppos[pb, 2])
        _prefetch(vflt, ea)  # read after step 2; a prefetch does not hold up the reads of step 2
        _prefetch(vflt, eb)
        # -- 2. triangles around the edge: those with both points die, the others move a corner. The
        # rows are first read in loops without branches, so that their (cold) reads overlap: a branch
        # mispredicted in a loop that reads would cancel the reads issued after it
        na = pinfo[pa, P_TCOUNT]
        sa = pinfo[pa, P_TSTART]
        sb = pinfo[pb, P_TSTART]
        for i in range(na):
            gx[i] = tref[sa + i]
        for i in range(na, nt_in):
            gx[i] = tref[sb + i - na]
        for i in range(nt_in):
            x = gx[i]
            grow[i, 0] = tb[x]
            grow[i, 1] = trec[x, T_P]
            grow[i, 2] = trec[x, T_P + 1]
            grow[i, 3] = trec[x, T_P + 2]
        ns = 0
        nd = 0
        for i in range(nt_in):
            if grow[i, 0] < 0:
                continue
            q0 = grow[i, 1]
            q1 = grow[i, 2]
            q2 = grow[i, 3]
            has_a = (q0 == pa) | (q1 == pa) | (q2 == pa)
            has_b = (q0 == pb) | (q1 == pb) | (q2 == pb)
            if has_a and has_b:
                if i >= na:  # already found in pa's list
                    continue
                dele[nd] = gx[i]
                nd += 1
            else:
                surv[ns] = gx[i]
                ns += 1
        tu = 0.5 * (vflt[ea, F_U] + vflt[eb, F_U])
        tv = 0.5 * (vflt[ea, F_V] + vflt[eb, F_V])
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
        # (the counting, a push onto a bucket's stack and `_len2_or_degenerate` are written out: a call
        # of a numba function with array arguments costs about 0.1 us here, as much as the rest of a
        # triangle's update; functions of scalars only, like `_bucket`, cost nothing)
        for i in range(nd):
            x = dele[i]
            ob = tb[x]
            counts[ob] -= 1
            counts[_COUNT_MID + (ob >> 4)] -= 1
            counts[_COUNT_TOP + (ob >> 8)] -= 1
            tb[x] = -1
        n -= nd
        tref_end = counters[_TREF_END]
        nt = 0
        for i in range(ns):  # the corners' positions first, without branches (as above)
            x = surv[i]
            for c in range(3):
                q = trec[x, T_P + c]
                gpos[i, 3 * c] = ppos[q, 0]
                gpos[i, 3 * c + 1] = ppos[q, 1]
                gpos[i, 3 * c + 2] = ppos[q, 2]
        for i in range(ns):
            x = surv[i]
            p0 = trec[x, T_P]
            p1 = trec[x, T_P + 1]
            p2 = trec[x, T_P + 2]
            ax = gpos[i, 3] - gpos[i, 0]
            ay = gpos[i, 4] - gpos[i, 1]
            az = gpos[i, 5] - gpos[i, 2]
            bx = gpos[i, 6] - gpos[i, 0]
            by = gpos[i, 7] - gpos[i, 1]
            bz = gpos[i, 8] - gpos[i, 2]
            cx = ay * bz - az * by
            cy = az * bx - ax * bz
            cz = ax * by - ay * bx
            la = ax * ax + ay * ay + az * az
            lb = bx * bx + by * by + bz * bz
            dx = bx - ax
            dy = by - ay
            dz = bz - az
            l2 = max(la, lb)
            nb = -1  # degenerate: two corners at one point, or zero area relative to the longest edge
            if not (p0 == p1 or p1 == p2 or p2 == p0 or cx * cx + cy * cy + cz * cz <= 1e-24 * l2 * l2):
                nb = _bucket(min(la, lb, dx * dx + dy * dy + dz * dz), e0)
            ob = tb[x]
            if nb != ob:
                counts[ob] -= 1
                counts[_COUNT_MID + (ob >> 4)] -= 1
                counts[_COUNT_TOP + (ob >> 8)] -= 1
                tb[x] = nb
                if nb < 0:
                    n -= 1
                    continue
                counts[nb] += 1
                counts[_COUNT_MID + (nb >> 4)] += 1
                counts[_COUNT_TOP + (nb >> 8)] += 1
                if (nb >> 8) < counts[_COUNT_LOW]:
                    counts[_COUNT_LOW] = nb >> 8
                h = bhead[nb]
                f = bfill[nb]
                if h < 0 or f == BLOCK:
                    k = counters[_FREE_BLOCK]
                    if k >= 0:
                        counters[_FREE_BLOCK] = bnext[k]
                    else:
                        k = counters[_BLOCK_END]
                        counters[_BLOCK_END] += 1
                    bnext[k] = h
                    bhead[nb] = k
                    h = k
                    f = 0
                bslots[h, f] = x
                bfill[nb] = f + 1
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

    point_of, first = weld_rows(mesh.positions)
    n_points = len(first)
    prec = _aligned_zeros((n_points, 8), np.float64)
    ppos = prec[:, :3]
    pinfo = prec.view(np.int32)[:, _PINFO_COLUMN : _PINFO_COLUMN + 4]

    vcap = n_in + int(SLACK * (n_in // 4 + 1024))
    vrec = _aligned_zeros((vcap, 8), np.float64)
    vflt, vint = _vertex_views(vrec)
    vids = np.zeros((vcap, k_links), np.int32)
    vw = np.zeros((vcap, k_links))
    if skinned:
        vids[:n_in] = mesh.bone_ids
        vw[:n_in] = mesh.bone_weights
    trec = _aligned_zeros((m, T_WIDTH), np.int32)
    tb = trec[:, T_B]
    tref = np.empty(3 * m + int(SLACK * (4 * m + 1024)), np.int32)  # a collapse appends ~7 for 2 removed
    vref = np.empty(n_in + int(SLACK * (n_in + 2 * m + 1024)), np.int32)
    counts = np.zeros(_COUNT_SIZE, np.int32)
    bhead = np.empty(N_BUCKETS, np.int32)
    bfill = np.zeros(N_BUCKETS, np.int32)
    counters = np.zeros(_N_COUNTERS, np.int64)
    rng_stream = np.random.default_rng(seed)
    rng = np.array(rng_stream.integers(0, 2**63, size=2, dtype=np.int64), dtype=np.uint64)
    fill_rng, rng = rng[:1].copy(), rng[1:].copy()
    e0 = _build(
        (mesh.positions, mesh.uvs, mesh.normals, mesh.triangles, mesh.material_ids),
        point_of,
        first,
        ppos,
        vflt,
        trec,
        tb,
        vint,
        pinfo,
        tref,
        vref,
        counts,
        counters,
    )
    used_buckets = int(np.count_nonzero(counts[:N_BUCKETS]))
    n_blocks = m // BLOCK + used_buckets + 1 + int(SLACK * (m // 8 + N_BUCKETS))  # 1st terms: the fill
    bslots = np.empty((n_blocks, BLOCK), np.int32)
    bnext = np.empty(n_blocks, np.int32)
    _fill_buckets(tb, counts, bhead, bfill, bslots, bnext, counters, fill_rng)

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
                trec,
                T_B,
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
            vrec = _grown(vrec)
            vflt, vint = _vertex_views(vrec)
            vids, vw = _grown(vids), _grown(vw)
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


def _aligned_zeros(shape: tuple[int, ...], dtype) -> np.ndarray:
    """np.zeros on a 64-byte (cache line) boundary."""
    size = math.prod(shape) * np.dtype(dtype).itemsize
    raw = np.zeros(size + 64, np.uint8)
    start = -raw.ctypes.data % 64
    return raw[start : start + size].view(dtype).reshape(shape)


def _vertex_views(vrec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vflt, vint): the float and int32 fields of the vertex records (see F_U, V_POINT)."""
    return vrec[:, :5], vrec.view(np.int32)[:, _VINT_COLUMN : _VINT_COLUMN + 5]


def _grown(a: np.ndarray) -> np.ndarray:
    """`a` with as many zero rows again, aligned like `_aligned_zeros`."""
    out = _aligned_zeros((2 * a.shape[0], *a.shape[1:]), a.dtype)
    out[: a.shape[0]] = a
    return out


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
    tri, mats, used = _alive_triangles(trec, tb, vint.shape[0])
    return Mesh(
        ppos[vint[used, V_POINT]],
        vflt[used, F_N : F_N + 3],
        vflt[used, F_U : F_V + 1],
        tri,
        mats,
        vids[used] if skinned else None,
        vw[used] if skinned else None,
    )


@jit
def _alive_triangles(trec, tb, n_vertices):
    """The alive triangles (in order) renumbered over the vertices they use, their materials, and the
    used vertices in increasing order (what np.unique(..., return_inverse=True) gives, without a sort)."""
    new_id = np.full(n_vertices, -1, np.int32)
    n_alive = 0
    for t in range(tb.shape[0]):
        if tb[t] >= 0:
            n_alive += 1
            for c in range(3):
                new_id[trec[t, T_V + c]] = 0
    n_used = 0
    for v in range(n_vertices):
        if new_id[v] == 0:
            new_id[v] = n_used
            n_used += 1
    used = np.empty(n_used, np.int64)
    for v in range(n_vertices):
        if new_id[v] >= 0:
            used[new_id[v]] = v
    tri = np.empty((n_alive, 3), np.int32)
    mats = np.empty(n_alive, np.int32)
    i = 0
    for t in range(tb.shape[0]):
        if tb[t] >= 0:
            for c in range(3):
                tri[i, c] = new_id[trec[t, T_V + c]]
            mats[i] = trec[t, T_MAT]
            i += 1
    return tri, mats, used
