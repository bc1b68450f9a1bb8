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

Stopping. It stops at the target, or at most 2 triangles below it (an interior edge removes 2), and
never removes the last triangle of a target >= 1: a collapse that would go further (the two triangles
of a quad on their shared edge, a fan of triangles on one edge) takes the sampled triangle's
next-shortest edge that would not; when neither would, it stops above the target and says why.

Parts. Unlike the original, no collapse leaves a separate part fewer points than its simplest shape (a
tetrahedron's 4 for a closed part, a triangle's 3 for an open one) or a material without triangles,
unless `allow_drop_parts`: the sampled triangle of such a collapse is set aside (alive, not sampled)
until a neighbour's collapse moves one of its corners (issue 13: the eyes of assimp's spider vanished).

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
branches (so that their reads overlap), and the loop's steps are inlined into it (a numba call that takes
arrays costs about 0.1 us here). About 1.5 us per collapse on the 900k-triangle mesh. The record
layout is in `shortest_edge_records`, the collapse loop in `shortest_edge_collapse`; this module builds
the records and drives the loop.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable

import numpy as np

from .._jit import jit
from ..errors import Cancelled, SimplifyError
from ..geometry import weld_rows
from ..model import Mesh
from .shortest_edge_collapse import (
    CHUNK_DONE,
    KEPT_PARTS,
    MAX_ERROR,
    NEED_BLOCKS,
    NEED_SCRATCH,
    NEED_TREF,
    NEED_VERTS,
    NEED_VREF,
    TARGET,
    TOO_FAR,
    collapse_run,
)
from .shortest_edge_records import (
    _COUNT_LOW,
    _COUNT_MID,
    _COUNT_SIZE,
    _COUNT_TOP,
    BLOCK,
    BLOCK_END,
    COLLAPSES,
    F_N,
    F_U,
    F_V,
    FREE_BLOCK,
    MAX_TLIST,
    MAX_VLIST,
    N_ALIVE,
    N_BUCKETS,
    N_COUNTERS,
    N_VERTS,
    P_TCOUNT,
    P_TSTART,
    P_VCOUNT,
    P_VSTART,
    PINFO_COLUMN,
    STAMP,
    T_B,
    T_MAT,
    T_P,
    T_V,
    T_WIDTH,
    TREF_END,
    V_ALIVE,
    V_POINT,
    VINT_COLUMN,
    VREF_END,
    below,
    bucket_of,
    new_scratch,
    shortest_len2,
)
from .topology import find_root

log = logging.getLogger(__name__)

SLACK = 1.0  # room for growth allocated up front, as a multiple of the usual need (0: grow on demand)


# ----------------------------------------------------------------------------------------------- setup
@jit
def _build(mesh_arrays, point_of, first, triangles, points, vertices, refs, counts, counters):
    """Records and adjacency lists, degenerate input triangles removed, each triangle's bucket set and
    counted (mesh_arrays: the mesh's positions, uvs, normals, triangles, material ids). The passes over
    the triangles read the mesh's positions (compact, in mesh order: mostly cached), write the big
    records in order and do their scattered counting in small arrays. Returns e0, the binary exponent
    below the shortest input edge (bucket 0)."""
    positions, uvs, normals, tri, tri_mat = mesh_arrays
    trec, tb = triangles
    ppos, pinfo = points
    vint, vflt, _vids, _vw = vertices
    tref, vref = refs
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
            b = bucket_of(len2[t], e0)
            tb[t] = b
            counts[b] += 1
    for b in range(N_BUCKETS):
        counts[_COUNT_MID + (b >> 4)] += counts[b]
        counts[_COUNT_TOP + (b >> 8)] += counts[b]
    counters[TREF_END] = acc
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
    counters[VREF_END] = acc
    for p in range(n_points):
        pinfo[p, P_TSTART] = tstart[p]
        pinfo[p, P_TCOUNT] = tcount[p] - tstart[p]
        pinfo[p, P_VSTART] = vstart[p]
        pinfo[p, P_VCOUNT] = vcount[p] - vstart[p]
    counts[_COUNT_LOW] = 0
    counters[N_ALIVE] = n_alive
    counters[N_VERTS] = n_vertices
    counters[STAMP] = 0
    counters[COLLAPSES] = 0
    counters[MAX_TLIST] = max_t
    counters[MAX_VLIST] = max_v
    return e0


@jit
def _len2_or_degenerate(positions, v0, v1, v2, p0, p1, p2):
    """Squared length of the shortest edge of the triangle on rows v0 v1 v2 of `positions` (at points
    p0 p1 p2), or -1 when it is degenerate (two corners at one point, or zero area relative to the
    longest edge)."""
    if p0 == p1 or p1 == p2 or p2 == p0:
        return -1.0
    return shortest_len2(
        positions[v1, 0] - positions[v0, 0],
        positions[v1, 1] - positions[v0, 1],
        positions[v1, 2] - positions[v0, 2],
        positions[v2, 0] - positions[v0, 0],
        positions[v2, 1] - positions[v0, 1],
        positions[v2, 2] - positions[v0, 2],
    )


@jit
def _fill_buckets(tb, buckets, counters, rng):
    """Every alive triangle onto its bucket's stack (tb: bucket of each, -1 dead; counts: as counted by
    `_build`), each bucket's members in a seeded random order: sorted into place by bucket in one pass
    over the triangles, then shuffled within each bucket (Fisher-Yates), so that no pass reads the
    triangles at random."""
    counts, bhead, bfill, bslots, bnext = buckets
    bhead[:] = -1
    counters[FREE_BLOCK] = -1
    counters[BLOCK_END] = 0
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
            k = s0 + below(rng, i - s0 + 1)
            x = flat[i]
            flat[i] = flat[k]
            flat[k] = x
        # the stack that pushing flat[s0:] in order would build: full blocks, the newest on top
        c = start[b + 1] - s0
        if c == 0:
            continue
        k0 = counters[BLOCK_END]
        n_blocks = (c + BLOCK - 1) // BLOCK
        for i in range(c):
            bslots[k0 + i // BLOCK, i % BLOCK] = flat[s0 + i]
        bnext[k0] = -1
        for k in range(k0 + 1, k0 + n_blocks):
            bnext[k] = k - 1
        bhead[b] = k0 + n_blocks - 1
        bfill[b] = c - BLOCK * (n_blocks - 1)
        counters[BLOCK_END] = k0 + n_blocks


@jit
def _part_guards(trec, tb, n_points, n_materials):
    """The guards of `collapse_run`: each point's separate part (union-find over the alive triangles),
    each part's points, the least it keeps (its simplest shape: 4 points for a closed part, a
    tetrahedron; 3 for one with a border edge, a triangle; all it has if fewer) and each material's
    alive triangles."""
    parent = np.arange(n_points)
    for t in range(tb.shape[0]):
        if tb[t] < 0:
            continue
        for k in range(1, 3):
            a = find_root(parent, trec[t, T_P])
            b = find_root(parent, trec[t, T_P + k])
            if a != b:
                parent[max(a, b)] = min(a, b)
    used = np.zeros(n_points, np.bool_)
    mat_alive = np.zeros(n_materials, np.int64)
    for t in range(tb.shape[0]):
        if tb[t] >= 0:
            for k in range(3):
                used[trec[t, T_P + k]] = True
            mat_alive[trec[t, T_MAT]] += 1
    part_points = np.zeros(n_points, np.int64)
    for p in range(n_points):
        a = find_root(parent, p)
        parent[p] = a
        if used[p]:
            part_points[a] += 1
    # a part is open when one of its edges has one triangle: edges as sorted point pairs, counted
    m = tb.shape[0]
    keys = np.empty(3 * m, np.int64)
    k_used = 0
    for t in range(m):
        if tb[t] < 0:
            continue
        for k in range(3):
            a = trec[t, T_P + k]
            b = trec[t, T_P + (k + 1) % 3]
            keys[k_used] = min(a, b) * np.int64(n_points) + max(a, b)
            k_used += 1
    keys = np.sort(keys[:k_used])
    part_min = np.minimum(part_points, 4)
    i = 0
    while i < k_used:
        j = i + 1
        while j < k_used and keys[j] == keys[i]:
            j += 1
        if j - i == 1:  # a border edge: its part's simplest shape is a triangle
            a = keys[i] // n_points
            part_min[parent[a]] = min(part_points[parent[a]], 3)
        i = j
    return parent, part_points, part_min, mat_alive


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
    allow_drop_parts: bool = False,
) -> tuple[Mesh, dict]:
    """Collapse shortest sampled edges until `target_triangles` remain; returns (mesh, info).

    `max_error_abs` (model units) bounds the result's two-sided Hausdorff distance to `mesh` as
    `metrics.surface_distance` measures it: the count is searched (`quadric.bounded_by_measured_error`),
    each run stopping at that count, the first also once the edge to collapse is longer than the bound
    (the original's only measure of the error a collapse makes is the length of the edge it removes).
    `allow_drop_parts`: by default no collapse leaves a separate part fewer points than its simplest
    closed shape (4) or a material without triangles; with True they may vanish, as in the original.
    `samples` is the original's K. The same seed gives the same output. info holds ``reason`` (why it
    stopped), ``triangles``, ``collapses``, ``removed_degenerate_input`` and ``error``: the longest edge
    collapsed (model units), the original's measure of the error, or with `max_error_abs` the measured
    Hausdorff distance.
    """
    if target_triangles < 0:
        raise SimplifyError(f"target_triangles must be >= 0, got {target_triangles}")
    if samples < 1:
        raise SimplifyError(f"samples must be >= 1, got {samples}")
    _check_cancel(cancel)
    if max_error_abs is not None:
        from .quadric import bounded_by_measured_error

        def run(count: int, engine_bound: float | None) -> tuple[Mesh, dict]:
            return _simplify(mesh, count, engine_bound, seed, samples, None, cancel, allow_drop_parts)

        return bounded_by_measured_error(
            mesh, int(target_triangles), float(max_error_abs), run, progress, cancel
        )
    return _simplify(mesh, target_triangles, None, seed, samples, progress, cancel, allow_drop_parts)


def _simplify(mesh, target_triangles, max_error_abs, seed, samples, progress, cancel, allow_drop_parts):
    """One run of `simplify_mesh` (its arguments)."""
    m = mesh.triangle_count
    skinned = mesh.bone_ids is not None and mesh.bone_weights is not None
    k_links = mesh.influences if skinned else 0
    point_of, first = weld_rows(mesh.positions)
    points = _point_records(len(first))
    vrec, vertices = _vertex_records(mesh, k_links)
    triangles = _triangle_records(m)
    trec, tb = triangles
    _ppos, pinfo = points
    n_in = mesh.vertex_count
    tref = np.empty(3 * m + int(SLACK * (4 * m + 1024)), np.int32)  # a collapse appends ~7 for 2 removed
    vref = np.empty(n_in + int(SLACK * (n_in + 2 * m + 1024)), np.int32)
    counts = np.zeros(_COUNT_SIZE, np.int32)
    counters = np.zeros(N_COUNTERS, np.int64)
    rng = np.array(np.random.default_rng(seed).integers(0, 2**63, size=2, dtype=np.int64), dtype=np.uint64)
    fill_rng, rng = rng[:1].copy(), rng[1:].copy()
    mesh_arrays = (mesh.positions, mesh.uvs, mesh.normals, mesh.triangles, mesh.material_ids)
    e0 = _build(mesh_arrays, point_of, first, triangles, points, vertices, (tref, vref), counts, counters)
    buckets = _filled_buckets(tb, counts, counters, fill_rng)
    longest = np.zeros(1)
    state = (counters, rng, longest)
    scratch = new_scratch(_scratch_size(counters), k_links)
    n_materials = int(mesh.material_ids.max()) + 1 if m else 1
    guards = _part_guards(trec, tb, len(first), n_materials)

    n_start = int(counters[N_ALIVE])
    to_remove = max(n_start - target_triangles, 1)
    chunk = max(2000, to_remove // 50)  # a chunk is a few milliseconds: progress and cancel stay prompt
    max_err2 = -1.0 if max_error_abs is None else float(max_error_abs) ** 2
    while True:
        _check_cancel(cancel)
        status = collapse_run(
            triangles,
            points,
            vertices,
            (tref, vref),
            buckets,
            state,
            scratch,
            e0,
            samples,
            target_triangles,
            chunk,
            max_err2,
            skinned,
            guards,
            not allow_drop_parts,
        )
        # the kernel stopped before a collapse for want of room: grow that array, and go on
        if status == NEED_TREF:
            need = 2 * int(counters[MAX_TLIST])
            tref = _compacted_refs(pinfo, P_TSTART, tref, trec, T_B, 0, counters, TREF_END, need)
        elif status == NEED_VREF:
            vint, _vflt, _vids, _vw = vertices
            need = 4 * int(counters[MAX_VLIST])
            vref = _compacted_refs(pinfo, P_VSTART, vref, vint, V_ALIVE, 1, counters, VREF_END, need)
        elif status == NEED_VERTS:
            vrec, vertices = _grown_vertices(vrec, vertices)
        elif status == NEED_BLOCKS:
            buckets = _grown_blocks(buckets)
        elif status == NEED_SCRATCH:
            scratch = new_scratch(2 * _scratch_size(counters), k_links)
        elif status != CHUNK_DONE:
            break
        if progress is not None:
            progress(min(1.0, (n_start - int(counters[N_ALIVE])) / to_remove))

    if status == TARGET:
        reason = "target reached"
    elif status == MAX_ERROR:
        reason = "max error reached"
    elif status == KEPT_PARTS:
        reason = (
            "no collapse possible: the triangles left are the last of their separate parts or materials"
            " (allow_drop_parts, or --allow-drop-parts, lets them go)"
        )
    else:
        assert status == TOO_FAR
        reason = "no collapse possible: each edge of the sampled triangle would go more than 2 triangles below the target"
    out = _compacted_mesh(triangles, points, vertices, skinned)
    assert out.triangle_count == counters[N_ALIVE]
    info = {
        "method": "shortest-edge",
        "reason": reason,
        "triangles": out.triangle_count,
        "collapses": int(counters[COLLAPSES]),
        "removed_degenerate_input": m - n_start,
        "error": math.sqrt(longest[0]),
        "seed": seed,
        "samples": samples,
    }
    if progress is not None:
        progress(1.0)
    log.debug("shortest-edge: %d -> %d triangles (%s)", m, out.triangle_count, reason)
    return out, info


# ------------------------------------------------------------------------------------- records (Python)
def _aligned_zeros(shape: tuple[int, ...], dtype) -> np.ndarray:
    """np.zeros on a 64-byte (cache line) boundary."""
    size = math.prod(shape) * np.dtype(dtype).itemsize
    raw = np.zeros(size + 64, np.uint8)
    start = -raw.ctypes.data % 64
    return raw[start : start + size].view(dtype).reshape(shape)


def _grown(a: np.ndarray) -> np.ndarray:
    """`a` with as many zero rows again, aligned like `_aligned_zeros`."""
    out = _aligned_zeros((2 * a.shape[0], *a.shape[1:]), a.dtype)
    out[: a.shape[0]] = a
    return out


def _point_records(n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """points = (ppos, pinfo): the position and list heads of each point, views of one 64-byte row."""
    prec = _aligned_zeros((n_points, 8), np.float64)
    return prec[:, :3], prec.view(np.int32)[:, PINFO_COLUMN : PINFO_COLUMN + 4]


def _triangle_records(m: int) -> tuple[np.ndarray, np.ndarray]:
    """triangles = (trec, tb): each triangle's row and, as a view of its T_B column, its bucket."""
    trec = _aligned_zeros((m, T_WIDTH), np.int32)
    return trec, trec[:, T_B]


def _vertex_views(vrec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vint, vflt): the int32 and float fields of the vertex records (see V_POINT, F_U)."""
    return vrec.view(np.int32)[:, VINT_COLUMN : VINT_COLUMN + 5], vrec[:, :5]


def _vertex_records(mesh: Mesh, k_links: int) -> tuple[np.ndarray, tuple]:
    """vrec and vertices = (vint, vflt, vids, vw), with room for SLACK's share of split vertices; the
    skin links are the mesh's (K = 0 columns for an unskinned mesh)."""
    n_in = mesh.vertex_count
    vcap = n_in + int(SLACK * (n_in // 4 + 1024))
    vrec = _aligned_zeros((vcap, 8), np.float64)
    vids = np.zeros((vcap, k_links), np.int32)
    vw = np.zeros((vcap, k_links))
    if k_links:
        vids[:n_in] = mesh.bone_ids
        vw[:n_in] = mesh.bone_weights
    return vrec, (*_vertex_views(vrec), vids, vw)


def _grown_vertices(vrec: np.ndarray, vertices: tuple) -> tuple[np.ndarray, tuple]:
    """The vertex records with twice the rows."""
    _vint, _vflt, vids, vw = vertices
    vrec = _grown(vrec)
    return vrec, (*_vertex_views(vrec), _grown(vids), _grown(vw))


def _filled_buckets(tb: np.ndarray, counts: np.ndarray, counters: np.ndarray, rng: np.ndarray) -> tuple:
    """buckets = (counts, bhead, bfill, bslots, bnext), every alive triangle on its bucket's stack."""
    m = tb.shape[0]
    used_buckets = int(np.count_nonzero(counts[:N_BUCKETS]))
    n_blocks = m // BLOCK + used_buckets + 1 + int(SLACK * (m // 8 + N_BUCKETS))  # 1st terms: the fill
    buckets = (
        counts,
        np.empty(N_BUCKETS, np.int32),
        np.zeros(N_BUCKETS, np.int32),
        np.empty((n_blocks, BLOCK), np.int32),
        np.empty(n_blocks, np.int32),
    )
    _fill_buckets(tb, buckets, counters, rng)
    return buckets


def _grown_blocks(buckets: tuple) -> tuple:
    """The buckets with twice the blocks."""
    counts, bhead, bfill, bslots, bnext = buckets
    bslots = np.concatenate([bslots, np.empty_like(bslots)])
    bnext = np.concatenate([bnext, np.empty_like(bnext)])
    return counts, bhead, bfill, bslots, bnext


def _scratch_size(counters: np.ndarray) -> int:
    """Room for the triangles and vertices around any edge: two lists of the longest length (or 64)."""
    return max(64, 2 * int(counters[MAX_TLIST]), 2 * int(counters[MAX_VLIST]))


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


def _compacted_mesh(triangles: tuple, points: tuple, vertices: tuple, skinned: bool) -> Mesh:
    """The alive triangles over the vertices they use (unused vertices dropped, order kept)."""
    trec, tb = triangles
    ppos, _pinfo = points
    vint, vflt, vids, vw = vertices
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
