"""Quadric-error edge collapse that keeps uv seams, hard edges, material borders and skin weights.

Based on:
- Michael Garland, Paul S. Heckbert. Surface simplification using quadric error metrics. SIGGRAPH 1997
  (area-weighted face-plane quadrics, optimal placement, border planes);
- Hugues Hoppe. New quadric metric for simplifying meshes with appearance attributes. IEEE Vis 1999,
  and Hoppe, Marschner. Efficient minimization of new quadric metric ... 2000 (attribute quadrics whose
  attribute unknowns are eliminated, leaving a 3x3 system for the position);
- Tamal K. Dey, Herbert Edelsbrunner et al. Topology preserving edge contraction. 1999 (link condition);
- meshoptimizer's simplifier (Arseny Kapoulkine): vertex kinds, seams as wedge pairs that move together,
  the ~75 degree flip test.

Collapses are ordered by cost in one of two ways (option `strategy`):
- "passes" (default, meshoptimizer's scheme): rank every edge, sort coarsely (one counting pass), perform
  collapses in cost order, each vertex at most once per pass, until the pass's error goal or its share
  (PASS_FRACTION) of the triangles still to remove; the next pass re-evaluates only the edges whose ends
  changed. Measured on the 900k-triangle bunny to 2%: less than half the heap's time (3.2 s vs 7.6 s CPU)
  and a lower Hausdorff distance (0.106% vs 0.129% of the diagonal, RMS equal).
- "heap": a binary heap with lazy deletion (an entry remembers the stamps of its two vertices and is dropped
  when either changed), re-ranking the edges around each collapse: the strict greedy order.
Either way the driver (`simplify_mesh`) runs named passes: weld -> classify vertices and fill quadrics ->
rank edges -> collapse (progress and cancel between chunks) -> compact. Every collapse is re-evaluated and
checked by the guards on the current mesh just before it is done.

Each vertex's corners are a slice of one array (vfirst, vcount); a collapse writes the merged list of its
survivor after all the others, and the array is rebuilt when full. On a big mesh with two cores the setup's
two halves, the ranking (two spans of vertices) and the sorted passes run on two threads: in a pass each
thread performs only the collapses whose whole neighbourhood lies in its span of vertex numbers, so the
threads share nothing they write and the result is the same in every run; the split moves between passes.

Cost of collapsing edge (s -> d) at position p with attributes a(u) = lerp(a_s, a_d, u):
  E = Qs(p) + Qd(p) + sum over wedge pairs (ws, wd) of (Aws + Awd)(p, a(u))
where Q(p) = p^T A p + 2 b.p + c accumulates area-weighted planes (faces, plus planes through border and
seam edges), and A(p, s) = sum_faces area * |g.p + d - s|^2 the per-wedge attribute quadric. Quadrics
only add up, so a later step can add quadrics of other position sets (animation poses) to the same arrays.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .._jit import jit, prefetch
from ..errors import Cancelled
from ..geometry import bounds
from ..model import Mesh
from .topology import (
    BORDER,
    COMPLEX,
    LOCKED,
    MANIFOLD,
    OPEN_BORDER,
    SEAM,
    classify_vertices,
    fill_corner_lists,
)
from .wedges import compact_mesh, wedge_attributes, wedge_links, weld_mesh
from .weights import blend_links

log = logging.getLogger(__name__)

# divisions are guarded where it matters: no Python exception checks in the kernels
kernel = jit(error_model="numpy")
# the loops over candidates and collapses: without reference counting (they allocate nothing; their
# callers pass scratch space), which had cost a fifth of their time in atomic increments and decrements
loop_kernel = jit(error_model="numpy", _nrt=False)
# numba passes every array argument of a call with its reference count taken and dropped: the per-collapse
# helpers, called with dozens of arrays, are inlined into their loops instead
inline_kernel = jit(error_model="numpy", inline="always")

QN = 11  # geometric quadric: a00 a11 a22 a01 a02 a12 b0 b1 b2 c w (w = summed area)
AQ0 = 11  # attribute quadric head: M (6, as above), bvec (3), c, W; then per channel G (3), D

FLIP_COS = 0.25  # a triangle whose normal turns by more than ~75 degrees counts as flipped
# a sorted pass stops at PASS_BOUND x the cost of its goal-th candidate, and after removing PASS_FRACTION of
# the triangles still to go (at least PASS_MIN): edges touched in a pass wait for the next one, so a pass
# that takes most of the work defers cheap fresh edges behind dear stale ones (bunny to 10%: Hausdorff
# 1.20x -> 0.81x MeshLab's with 0.4; 1.2 as the bound alone helps the bunny but costs the 900k mesh 20%)
PASS_BOUND = 1.5
PASS_FRACTION = 0.4
PASS_MIN = 1000
# the sort keeps 3 bits of each cost's mantissa (buckets 9% wide): the 900k-triangle mesh to 2% took 1.58 s
# with 3 bits, 1.50 s with 2 and 1.62 s with 4, but 2 bits made the bunny's Hausdorff distance 30% worse
SORT_MANTISSA_BITS = 3  # see sort_order
PARALLEL_MIN = 50_000  # vertices; below, ranking in one thread
# collapsing in two threads while this many triangles are left and at least PARALLEL_GOAL of them still to go
# (the last ones in one thread, to meet the target exactly): a thread leaves the collapses whose
# neighbourhood crosses into the other's span for a later pass, a band that widens as the mesh gets coarse
# (a sphere taken to 5% in two threads throughout came out 4% fatter)
PARALLEL_LIVE = 100_000
PARALLEL_GOAL = 20_000
REGULARIZE = 1e-4  # pull toward the edge midpoint along directions the quadric leaves free

# relaxation levels (st[_RELAXED]) taken in turn while the target is out of reach
_STRICT, _COMPLEX_FREE, _FREE, _FREE_MATERIALS = 0, 1, 2, 3
# flags per position vertex
_ON_BORDER, _MATERIAL_BORDER = 1, 2

# run_collapses status
_TARGET, _CHUNK, _EXHAUSTED, _FULL = 0, 1, 2, 3
# st (int64 state) slots
(
    _HSIZE,
    _POOL,
    _LIVE,
    _DONE,
    _REJ_FLIP,
    _REJ_LINK,
    _REJ_ERROR,
    _REJ_RULE,
    _SINCE,
    _TAG,
    _OVERFLOW,
    _PASS_REMOVED,
    _RELAXED,
    _ADJ_END,
    _ADJ_LIMIT,
    _SPAN_LO,
    _SPAN_HI,
    _DEFERRED,
) = range(18)


# ---------------------------------------------------------------- quadrics


@kernel
def _triangle_normals(pos, tri_pos):
    """Each triangle's (unnormalised) normal: its input orientation, for the flip guard."""
    m = tri_pos.shape[0] // 3
    out = np.empty((m, 3))
    for t in range(m):
        i0, i1, i2 = tri_pos[3 * t], tri_pos[3 * t + 1], tri_pos[3 * t + 2]
        ex, ey, ez = pos[i1, 0] - pos[i0, 0], pos[i1, 1] - pos[i0, 1], pos[i1, 2] - pos[i0, 2]
        fx, fy, fz = pos[i2, 0] - pos[i0, 0], pos[i2, 1] - pos[i0, 1], pos[i2, 2] - pos[i0, 2]
        out[t, 0] = ey * fz - ez * fy
        out[t, 1] = ez * fx - ex * fz
        out[t, 2] = ex * fy - ey * fx
    return out


@kernel
def fill_face_quadrics(pos, tri_pos, tri_alive, q):
    """Add every live triangle's area-weighted plane to its three position vertices' quadrics."""
    for t in range(tri_alive.shape[0]):
        if not tri_alive[t]:
            continue
        i0, i1, i2 = tri_pos[3 * t], tri_pos[3 * t + 1], tri_pos[3 * t + 2]
        ex, ey, ez = pos[i1, 0] - pos[i0, 0], pos[i1, 1] - pos[i0, 1], pos[i1, 2] - pos[i0, 2]
        fx, fy, fz = pos[i2, 0] - pos[i0, 0], pos[i2, 1] - pos[i0, 1], pos[i2, 2] - pos[i0, 2]
        nx, ny, nz = ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
        if length == 0.0:
            continue
        nx, ny, nz = nx / length, ny / length, nz / length
        d = -(nx * pos[i0, 0] + ny * pos[i0, 1] + nz * pos[i0, 2])
        w = 0.5 * length
        for v in (i0, i1, i2):
            _add_plane(q, v, nx, ny, nz, d, w, w)


@inline_kernel
def _add_plane(q, v, nx, ny, nz, d, w, area):
    q[v, 0] += w * nx * nx
    q[v, 1] += w * ny * ny
    q[v, 2] += w * nz * nz
    q[v, 3] += w * nx * ny
    q[v, 4] += w * nx * nz
    q[v, 5] += w * ny * nz
    q[v, 6] += w * d * nx
    q[v, 7] += w * d * ny
    q[v, 8] += w * d * nz
    q[v, 9] += w * d * d
    q[v, 10] += area


@kernel
def fill_edge_quadrics(pos, tri_pos, tri_alive, open_edge, border_weight, seam_weight, q):
    """Planes through border and seam edges, perpendicular to their triangle, so those lines keep shape."""
    for c in range(open_edge.shape[0]):
        if open_edge[c] == 0 or not tri_alive[c // 3]:
            continue
        t = c // 3
        k = c - 3 * t
        i0 = tri_pos[c]
        i1 = tri_pos[3 * t + (k + 1) % 3]
        i2 = tri_pos[3 * t + (k + 2) % 3]
        ex, ey, ez = pos[i1, 0] - pos[i0, 0], pos[i1, 1] - pos[i0, 1], pos[i1, 2] - pos[i0, 2]
        fx, fy, fz = pos[i2, 0] - pos[i0, 0], pos[i2, 1] - pos[i0, 1], pos[i2, 2] - pos[i0, 2]
        nx, ny, nz = ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx
        px, py, pz = ey * nz - ez * ny, ez * nx - ex * nz, ex * ny - ey * nx  # in the face, across the edge
        length = math.sqrt(px * px + py * py + pz * pz)
        if length == 0.0:
            continue
        px, py, pz = px / length, py / length, pz / length
        d = -(px * pos[i0, 0] + py * pos[i0, 1] + pz * pos[i0, 2])
        w = (border_weight if open_edge[c] == OPEN_BORDER else seam_weight) * (ex * ex + ey * ey + ez * ez)
        _add_plane(q, i0, px, py, pz, d, w, 0.0)
        _add_plane(q, i1, px, py, pz, d, w, 0.0)


@kernel
def fill_attribute_quadrics(pos, tri_pos, tri_wedge, tri_alive, att, scale, aq):
    """Hoppe's attribute quadric per wedge: area * sum_j |g_j.p + d_j - s_j|^2 over its faces.

    s_j(p) = g_j.p + d_j is channel j interpolated linearly over the face (g_j in the face plane).
    """
    m = att.shape[1]
    for t in range(tri_alive.shape[0]):
        if not tri_alive[t]:
            continue
        i0, i1, i2 = tri_pos[3 * t], tri_pos[3 * t + 1], tri_pos[3 * t + 2]
        ex, ey, ez = pos[i1, 0] - pos[i0, 0], pos[i1, 1] - pos[i0, 1], pos[i1, 2] - pos[i0, 2]
        fx, fy, fz = pos[i2, 0] - pos[i0, 0], pos[i2, 1] - pos[i0, 1], pos[i2, 2] - pos[i0, 2]
        a11 = ex * ex + ey * ey + ez * ez
        a12 = ex * fx + ey * fy + ez * fz
        a22 = fx * fx + fy * fy + fz * fz
        det = a11 * a22 - a12 * a12
        if det <= 1e-30:
            continue
        w = 0.5 * math.sqrt(det)
        w0, w1, w2 = tri_wedge[3 * t], tri_wedge[3 * t + 1], tri_wedge[3 * t + 2]
        for j in range(m):
            s0 = att[w0, j] * scale[j]
            d1 = att[w1, j] * scale[j] - s0
            d2 = att[w2, j] * scale[j] - s0
            alpha = (a22 * d1 - a12 * d2) / det
            beta = (a11 * d2 - a12 * d1) / det
            gx, gy, gz = alpha * ex + beta * fx, alpha * ey + beta * fy, alpha * ez + beta * fz
            d = s0 - (gx * pos[i0, 0] + gy * pos[i0, 1] + gz * pos[i0, 2])
            for wv in (w0, w1, w2):
                aq[wv, 0] += w * gx * gx
                aq[wv, 1] += w * gy * gy
                aq[wv, 2] += w * gz * gz
                aq[wv, 3] += w * gx * gy
                aq[wv, 4] += w * gx * gz
                aq[wv, 5] += w * gy * gz
                aq[wv, 6] += w * d * gx
                aq[wv, 7] += w * d * gy
                aq[wv, 8] += w * d * gz
                aq[wv, 9] += w * d * d
                o = AQ0 + 4 * j
                aq[wv, o] += w * gx
                aq[wv, o + 1] += w * gy
                aq[wv, o + 2] += w * gz
                aq[wv, o + 3] += w * d
        for wv in (w0, w1, w2):
            aq[wv, 10] += w


@kernel
def _quadric_error(q, v, x, y, z):
    return (
        q[v, 0] * x * x
        + q[v, 1] * y * y
        + q[v, 2] * z * z
        + 2.0 * (q[v, 3] * x * y + q[v, 4] * x * z + q[v, 5] * y * z)
        + 2.0 * (q[v, 6] * x + q[v, 7] * y + q[v, 8] * z)
        + q[v, 9]
    )


@kernel
def _attribute_error(aq, att, scale, ws, wd, u, x, y, z):
    """(Aws + Awd)(p, lerp(a_ws, a_wd, u)): the attribute part of a wedge pair's cost."""
    e = _quadric_error(aq, ws, x, y, z) + _quadric_error(aq, wd, x, y, z)
    big_w = aq[ws, 10] + aq[wd, 10]
    for j in range(att.shape[1]):
        if scale[j] == 0.0:
            continue
        s = ((1.0 - u) * att[ws, j] + u * att[wd, j]) * scale[j]
        o = AQ0 + 4 * j
        pred = (
            (aq[ws, o] + aq[wd, o]) * x
            + (aq[ws, o + 1] + aq[wd, o + 1]) * y
            + (aq[ws, o + 2] + aq[wd, o + 2]) * z
            + aq[ws, o + 3]
            + aq[wd, o + 3]
        )
        e += big_w * s * s - 2.0 * s * pred
    return e


# ---------------------------------------------------------------- one collapse


@kernel
def _corner_of(tri_pos, t, v):
    if tri_pos[3 * t] == v:
        return 3 * t
    if tri_pos[3 * t + 1] == v:
        return 3 * t + 1
    return 3 * t + 2


@kernel
def _edge_triangles(a, b, vfirst, vcount, adj, tri_pos, tri_alive):
    """How many live triangles have edge a-b, and the first two of them."""
    nt = 0
    t0 = -1
    t1 = -1
    for i in range(vfirst[a], vfirst[a] + vcount[a]):
        t = adj[i] // 3
        if tri_alive[t] and (tri_pos[3 * t] == b or tri_pos[3 * t + 1] == b or tri_pos[3 * t + 2] == b):
            if nt == 0:
                t0 = t
            else:
                t1 = t
            nt += 1
    return nt, t0, t1


@kernel
def collapse_rule(ks, kd, nt, seam_edge, relaxed, fs):
    """May a vertex of kind ks (flags fs) move onto one of kind kd across an edge with nt triangles?"""
    if strict_rule(ks, kd, nt, seam_edge, relaxed):
        return True
    if relaxed < _FREE or ks == LOCKED:
        return False
    if fs & _ON_BORDER:  # off its border it would pinch the border: only along it
        return nt == 1
    # off its seam or across islands; material borders move only at the last level
    return nt == 2 and (relaxed >= _FREE_MATERIALS or not fs & _MATERIAL_BORDER)


@kernel
def strict_rule(ks, kd, nt, seam_edge, relaxed):
    """The rule while seams hold: which kinds may move where, their wedges mapping in pairs."""
    fixed = kd in (LOCKED, COMPLEX)
    if ks == MANIFOLD:  # anywhere, across an interior edge
        return nt == 2 and not seam_edge
    if ks == BORDER:  # only along its border
        return nt == 1 and (kd == BORDER or fixed)
    if ks == SEAM:  # only along its seam, the wedge pair together
        return nt == 2 and seam_edge and (kd == SEAM or fixed)
    if ks == COMPLEX:  # once seams are relaxed, onto a neighbour whose wedges take all of its own
        return relaxed >= _COMPLEX_FREE
    return False  # LOCKED never moves


@kernel
def _cost(q, aq, att, scale, use_attr, s, d, ws0, wd0, ws1, wd1, npairs, u, x, y, z):
    e = _quadric_error(q, s, x, y, z) + _quadric_error(q, d, x, y, z)
    if use_attr:
        e += _attribute_error(aq, att, scale, ws0, wd0, u, x, y, z)
        if npairs == 2:
            e += _attribute_error(aq, att, scale, ws1, wd1, u, x, y, z)
    return e


@kernel
def _reduce_pair(aq, scale, ws, wd, m, acc):
    """Add a wedge pair's attribute quadric with its attributes minimised out (Hoppe 2000) to acc."""
    for i in range(9):
        acc[i] += aq[ws, i] + aq[wd, i]
    big_w = aq[ws, 10] + aq[wd, 10]
    if big_w <= 0.0:
        return
    for j in range(m):
        if scale[j] == 0.0:
            continue
        o = AQ0 + 4 * j
        gx = aq[ws, o] + aq[wd, o]
        gy = aq[ws, o + 1] + aq[wd, o + 1]
        gz = aq[ws, o + 2] + aq[wd, o + 2]
        gd = aq[ws, o + 3] + aq[wd, o + 3]
        acc[0] -= gx * gx / big_w
        acc[1] -= gy * gy / big_w
        acc[2] -= gz * gz / big_w
        acc[3] -= gx * gy / big_w
        acc[4] -= gx * gz / big_w
        acc[5] -= gy * gz / big_w
        acc[6] -= gx * gd / big_w
        acc[7] -= gy * gd / big_w
        acc[8] -= gz * gd / big_w


@kernel
def _solve(acc, r, mx, my, mz):
    """Minimise p^T A p + 2 b.p + r |p - m|^2 (A, b in acc); (False, ...) when A + r I is ill-conditioned."""
    a00, a11, a22 = acc[0] + r, acc[1] + r, acc[2] + r
    a01, a02, a12 = acc[3], acc[4], acc[5]
    b0, b1, b2 = -(acc[6] - r * mx), -(acc[7] - r * my), -(acc[8] - r * mz)
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    size = (a00 + a11 + a22) / 3.0
    if not (size > 0.0 and det > 1e-9 * size * size * size):
        return False, 0.0, 0.0, 0.0
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    px = (c00 * b0 + c01 * b1 + c02 * b2) / det
    py = (c01 * b0 + c11 * b1 + c12 * b2) / det
    pz = (c02 * b0 + c12 * b1 + c22 * b2) / det
    return True, px, py, pz


# inlined into its callers: a call passing seventeen arrays cost more than the evaluation itself
@jit(error_model="numpy", inline="always")
def evaluate_edge(a, b, pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst, adj, tri_pos, tri_wedge,
                  tri_alive, acc, full, relaxed, nt_known, t0_known, t1_known):  # fmt: skip
    """The best allowed collapse of edge a-b; `full` also finds the edge's triangles and wedges.

    Returns (ok, cost, error, src, dst, x, y, z, u, nt, t0, t1, ws0, wd0, ws1, wd1): src moves into dst,
    both end at (x, y, z); attributes become lerp(src, dst, u); t0, t1 are the nt triangles on the edge.
    """
    bad = (False, 0.0, 0.0, a, b, 0.0, 0.0, 0.0, 0.0, 0, -1, -1, -1, -1, -1, -1)
    ka = kind[a]
    kb = kind[b]
    nt = 0
    t0 = -1
    t1 = -1
    wa0 = wb0 = wa1 = wb1 = -1
    if not full and not use_attr and (ka == MANIFOLD or kb == MANIFOLD):
        nt = 2  # a manifold vertex's edges are interior and no seam: ranking needs no more
    else:
        if nt_known >= 0:  # the caller has walked the corners already
            nt, t0, t1 = nt_known, t0_known, t1_known
        else:
            nt, t0, t1 = _edge_triangles(a, b, vfirst, vcount, adj, tri_pos, tri_alive)
        if nt == 0 or nt > 2:
            return bad
        # Indices read from the int32 arrays are widened to int64 here and below, so that the helpers
        # taking them compile once, not once per integer type: 1.8 s of a first reduce's compiling
        # (numba's compile events, on the goblin, 2 cores).
        wa0 = np.int64(tri_wedge[_corner_of(tri_pos, t0, a)])
        wb0 = np.int64(tri_wedge[_corner_of(tri_pos, t0, b)])
        wa1 = wa0
        wb1 = wb0
        if nt == 2:
            wa1 = np.int64(tri_wedge[_corner_of(tri_pos, t1, a)])
            wb1 = np.int64(tri_wedge[_corner_of(tri_pos, t1, b)])
    split_a = wa0 != wa1
    split_b = wb0 != wb1
    if split_a != split_b and relaxed < _FREE:
        return bad  # a seam that ends on this edge: moving either end would tear or close it
    seam_edge = split_a or split_b
    ab = collapse_rule(ka, kb, nt, seam_edge, relaxed, flags[a])
    ba = collapse_rule(kb, ka, nt, seam_edge, relaxed, flags[b])
    if not ab and not ba:
        return bad
    # the result may go where the quadric says
    optimal = (
        ka == kb
        and ka != COMPLEX
        and strict_rule(ka, kb, nt, seam_edge, relaxed)
        and strict_rule(kb, ka, nt, seam_edge, relaxed)
    )
    flip = ba  # relabel the shorter corner list when either way is allowed
    if optimal:
        # (ranking reads no list length: another thread may be pruning that list)
        flip = (vcount[b] < vcount[a] or (vcount[b] == vcount[a] and b < a)) if full else b < a
    elif ab and ba:  # either end may stay: keep the one whose position costs less
        bx, by, bz = pos[b, 0], pos[b, 1], pos[b, 2]
        ax, ay, az = pos[a, 0], pos[a, 1], pos[a, 2]
        at_b = _quadric_error(q, a, bx, by, bz) + _quadric_error(q, b, bx, by, bz)
        at_a = _quadric_error(q, a, ax, ay, az) + _quadric_error(q, b, ax, ay, az)
        flip = at_a < at_b
    if flip:
        s, d = b, a
        ws0, wd0, ws1, wd1 = wb0, wa0, wb1, wa1
    else:
        s, d = a, b
        ws0, wd0, ws1, wd1 = wa0, wb0, wa1, wb1
    npairs = 2 if split_a and split_b else 1
    sx, sy, sz = pos[s, 0], pos[s, 1], pos[s, 2]
    dx, dy, dz = pos[d, 0], pos[d, 1], pos[d, 2]
    ex, ey, ez = dx - sx, dy - sy, dz - sz
    len2 = ex * ex + ey * ey + ez * ez
    x, y, z, u = dx, dy, dz, 1.0
    solved = False
    if optimal and ka != MANIFOLD:  # border and seam vertices slide along their line only
        e0 = _cost(q, aq, att, scale, use_attr, s, d, ws0, wd0, ws1, wd1, npairs, 0.0, sx, sy, sz)
        e1 = _cost(q, aq, att, scale, use_attr, s, d, ws0, wd0, ws1, wd1, npairs, 1.0, dx, dy, dz)
        mx, my, mz = 0.5 * (sx + dx), 0.5 * (sy + dy), 0.5 * (sz + dz)
        em = _cost(q, aq, att, scale, use_attr, s, d, ws0, wd0, ws1, wd1, npairs, 0.5, mx, my, mz)
        alpha = 2.0 * (e0 + e1) - 4.0 * em  # E(u) = alpha u^2 + beta u + e0 along the edge
        beta = 4.0 * em - 3.0 * e0 - e1
        u = 0.0 if e0 < e1 else 1.0
        if alpha > 0.0:
            inner = min(max(-beta / (2.0 * alpha), 0.0), 1.0)
            e_inner = alpha * inner * inner + beta * inner + e0
            # keep the end (a corner, an exact seam) unless clearly worse
            if e_inner * 1.05 + 1e-18 < min(e0, e1):
                u = inner
        x, y, z = sx + u * ex, sy + u * ey, sz + u * ez
    elif optimal:
        for i in range(9):
            acc[i] = q[s, i] + q[d, i]
        if use_attr:
            m = att.shape[1]
            _reduce_pair(aq, scale, ws0, wd0, m, acc)
            if npairs == 2:
                _reduce_pair(aq, scale, ws1, wd1, m, acc)
        mx, my, mz = 0.5 * (sx + dx), 0.5 * (sy + dy), 0.5 * (sz + dz)
        found, px, py, pz = _solve(acc, 0.0, mx, my, mz)
        if not found:  # some directions are free (flat or cylindrical): take the point nearest the middle
            found, px, py, pz = _solve(acc, REGULARIZE * (q[s, 10] + q[d, 10]), mx, my, mz)
        if found:
            ox, oy, oz = px - mx, py - my, pz - mz
            if ox * ox + oy * oy + oz * oz <= len2:  # stays in the edge's neighbourhood
                x, y, z = px, py, pz
                u = ((px - sx) * ex + (py - sy) * ey + (pz - sz) * ez) / len2 if len2 > 0.0 else 0.5
                u = min(max(u, 0.0), 1.0)
                solved = True
        if not solved:  # the better of the endpoints and the midpoint
            best = _cost(q, aq, att, scale, use_attr, s, d, ws0, wd0, ws1, wd1, npairs, 1.0, dx, dy, dz)
            e_s = _cost(q, aq, att, scale, use_attr, s, d, ws0, wd0, ws1, wd1, npairs, 0.0, sx, sy, sz)
            if e_s < best:
                best = e_s
                x, y, z, u = sx, sy, sz, 0.0
            e_m = _cost(q, aq, att, scale, use_attr, s, d, ws0, wd0, ws1, wd1, npairs, 0.5, mx, my, mz)
            if e_m < best:
                x, y, z, u = mx, my, mz, 0.5
    area = q[s, 10] + q[d, 10]
    geometric = _quadric_error(q, s, x, y, z) + _quadric_error(q, d, x, y, z)
    cost = geometric
    if use_attr:
        cost += _attribute_error(aq, att, scale, ws0, wd0, u, x, y, z)
        if npairs == 2:
            cost += _attribute_error(aq, att, scale, ws1, wd1, u, x, y, z)
    error = math.sqrt(max(geometric, 0.0) / area) if area > 0.0 else 0.0
    if normalize and area > 0.0:
        cost /= area
    cost = max(cost, 0.0)
    return (True, cost, error, s, d, x, y, z, u, nt, t0, t1, ws0, wd0, ws1, wd1)


@kernel
def rank_cost(a, b, pos, q, kind, normalize):
    """The cost of edge a-b when one end is MANIFOLD and attributes play no part: evaluate_edge's answer
    without its adjacency walk, for ranking (the chosen collapse is evaluated in full before it is done)."""
    ka = kind[a]
    kb = kind[b]
    if ka == MANIFOLD and kb == MANIFOLD:
        a00 = q[a, 0] + q[b, 0]
        a11 = q[a, 1] + q[b, 1]
        a22 = q[a, 2] + q[b, 2]
        a01 = q[a, 3] + q[b, 3]
        a02 = q[a, 4] + q[b, 4]
        a12 = q[a, 5] + q[b, 5]
        b0 = q[a, 6] + q[b, 6]
        b1 = q[a, 7] + q[b, 7]
        b2 = q[a, 8] + q[b, 8]
        sx, sy, sz = pos[a, 0], pos[a, 1], pos[a, 2]
        dx, dy, dz = pos[b, 0], pos[b, 1], pos[b, 2]
        mx, my, mz = 0.5 * (sx + dx), 0.5 * (sy + dy), 0.5 * (sz + dz)
        len2 = (dx - sx) ** 2 + (dy - sy) ** 2 + (dz - sz) ** 2
        r = 0.0
        found = False
        px = py = pz = 0.0
        for attempt in range(2):
            if attempt == 1:
                r = REGULARIZE * (q[a, 10] + q[b, 10])
            c00 = (a11 + r) * (a22 + r) - a12 * a12
            c01 = a02 * a12 - a01 * (a22 + r)
            c02 = a01 * a12 - a02 * (a11 + r)
            det = (a00 + r) * c00 + a01 * c01 + a02 * c02
            size = (a00 + a11 + a22 + 3.0 * r) / 3.0
            if size > 0.0 and det > 1e-9 * size * size * size:
                c11 = (a00 + r) * (a22 + r) - a02 * a02
                c12 = a01 * a02 - (a00 + r) * a12
                c22 = (a00 + r) * (a11 + r) - a01 * a01
                r0, r1, r2 = -(b0 - r * mx), -(b1 - r * my), -(b2 - r * mz)
                px = (c00 * r0 + c01 * r1 + c02 * r2) / det
                py = (c01 * r0 + c11 * r1 + c12 * r2) / det
                pz = (c02 * r0 + c12 * r1 + c22 * r2) / det
                found = True
                break
        if found and (px - mx) ** 2 + (py - my) ** 2 + (pz - mz) ** 2 <= len2:
            e = _quadric_error(q, a, px, py, pz) + _quadric_error(q, b, px, py, pz)
        else:
            e = min(
                _quadric_error(q, a, dx, dy, dz) + _quadric_error(q, b, dx, dy, dz),
                _quadric_error(q, a, sx, sy, sz) + _quadric_error(q, b, sx, sy, sz),
                _quadric_error(q, a, mx, my, mz) + _quadric_error(q, b, mx, my, mz),
            )
    elif ka == MANIFOLD:  # onto b, which may not move
        e = _quadric_error(q, a, pos[b, 0], pos[b, 1], pos[b, 2]) + _quadric_error(
            q, b, pos[b, 0], pos[b, 1], pos[b, 2]
        )
    else:
        e = _quadric_error(q, a, pos[a, 0], pos[a, 1], pos[a, 2]) + _quadric_error(
            q, b, pos[a, 0], pos[a, 1], pos[a, 2]
        )
    if normalize:
        area = q[a, 10] + q[b, 10]
        if area > 0.0:
            e /= area
    return max(e, 0.0)


# ---------------------------------------------------------------- heap of candidate collapses


@kernel
def _sift_down(hkey, hid, size, i):
    key = hkey[i]
    ident = hid[i]
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and hkey[child + 1] < hkey[child]:
            child += 1
        if hkey[child] >= key:
            break
        hkey[i] = hkey[child]
        hid[i] = hid[child]
        i = child
    hkey[i] = key
    hid[i] = ident


@kernel
def _heap_push(hkey, hid, size, key, ident):
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if hkey[parent] <= key:
            break
        hkey[i] = hkey[parent]
        hid[i] = hid[parent]
        i = parent
    hkey[i] = key
    hid[i] = ident


@inline_kernel
def _push_candidate(a, b, cost, st, hkey, hid, ea, eb, esa, esb, stamp):
    """Add edge a-b to the heap strategy's pool and heap."""
    e = st[_POOL]
    if e >= ea.shape[0]:
        st[_OVERFLOW] = 1  # the caller re-ranks every edge, which brings this one back
        return
    st[_POOL] = e + 1
    ea[e] = a
    eb[e] = b
    esa[e] = stamp[a]
    esb[e] = stamp[b]
    _heap_push(hkey, hid, st[_HSIZE], cost, e)
    st[_HSIZE] += 1


@loop_kernel
def rank_span(lo, hi, changed_only, pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst, adj,
              tri_pos, tri_wedge, tri_alive, stamp, ranked, relaxed, mark, counters, hkey, ea, eb, esa, esb, end,
              acc):  # fmt: skip
    """Rank the edges of vertices lo..hi-1 into the candidate arrays from `end`; returns the new end.

    `changed_only` (re-ranking after a pass): only the vertices whose stamp moved since `ranked`, and their
    edges to any vertex; else every live vertex's edges to higher-numbered ones. Prunes the dead corners of
    the vertices it visits and of no other, so that two spans can run at once (each with its own `mark`
    and `counters`: 0 tag, 1 edges the rules forbid, 2 overflow). Candidates come in vertex order."""
    for v in range(lo, hi):
        if stamp[v] < 0 or (changed_only and stamp[v] == ranked[v]):
            continue  # gone, or unchanged: its edges to unchanged vertices kept their entries
        counters[0] += 1
        tag = counters[0]
        mark[v] = tag
        _prune(v, vfirst, adj, vcount, tri_alive)
        for i in range(vfirst[v], vfirst[v] + vcount[v]):
            t = adj[i] // 3
            for k in range(3):
                x = np.int64(tri_pos[3 * t + k])  # int64: see evaluate_edge
                if mark[x] == tag:
                    continue
                mark[x] = tag
                if changed_only:
                    if x < v and stamp[x] != ranked[x]:
                        continue  # both ends changed: x's turn does this edge
                elif x < v:
                    continue  # x's turn did it
                if not use_attr and (kind[v] == MANIFOLD or kind[x] == MANIFOLD):
                    cost = rank_cost(v, x, pos, q, kind, normalize)
                else:
                    r = evaluate_edge(v, x, pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst, adj,
                                      tri_pos, tri_wedge, tri_alive, acc, False, relaxed, -1, -1, -1)  # fmt: skip
                    if not r[0]:
                        counters[1] += 1  # kinds forbid it (locked, seam or border rules)
                        continue
                    cost = r[1]
                if end >= hkey.shape[0]:
                    counters[2] = 1  # the caller re-ranks every edge into a fresh pool
                    return end
                hkey[end] = cost
                ea[end] = v
                eb[end] = x
                esa[end] = stamp[v]
                esb[end] = stamp[x]
                end += 1
    return end


@loop_kernel
def keep_unchanged(stamp, hkey, ea, eb, esa, esb, n):
    """Keep, in order, the first n candidates whose two ends did not change since they were ranked."""
    kept = 0
    for i in range(n):
        a = ea[i]
        b = eb[i]
        if stamp[a] == esa[i] and stamp[b] == esb[i]:
            hkey[kept] = hkey[i]
            ea[kept] = a
            eb[kept] = b
            esa[kept] = esa[i]
            esb[kept] = esb[i]
            kept += 1
    return kept


@loop_kernel
def heapify(hkey, hid, n):
    for i in range(n):
        hid[i] = i
    for i in range(n // 2 - 1, -1, -1):
        _sift_down(hkey, hid, n, i)


@loop_kernel
def _rebuild_adjacency(tri_pos, tri_alive, vfirst, vcount, adj, st):
    """Refill the corner lists from the start of adj, dropping the space of old lists and dead corners."""
    st[_ADJ_END] = fill_corner_lists(tri_pos, tri_alive, vfirst, vcount, adj)


@inline_kernel
def _prune(v, vfirst, adj, vcount, tri_alive):
    """Drop the dead corners from v's list, in place: the apexes of collapsed edges collect them."""
    head = vfirst[v]
    n = 0
    for i in range(head, head + vcount[v]):
        c = adj[i]
        if tri_alive[c // 3]:
            adj[head + n] = c
            n += 1
    vcount[v] = n


# ---------------------------------------------------------------- the collapse loop


@inline_kernel
def _gather(v, vfirst, adj, vcount, tri_alive):
    """The live corners of v: its list, pruned, as a view."""
    _prune(v, vfirst, adj, vcount, tri_alive)
    return adj[vfirst[v] : vfirst[v] + vcount[v]]


@inline_kernel
def _has_triangle_in(buf, n, c1, c2, tri_pos):
    for i in range(n):
        t = buf[i] // 3
        i0, i1, i2 = tri_pos[3 * t], tri_pos[3 * t + 1], tri_pos[3 * t + 2]
        if (i0 == c1 or i1 == c1 or i2 == c1) and (i0 == c2 or i1 == c2 or i2 == c2):
            return True
    return False


@inline_kernel
def _link_condition_in(s, d, nt, t0, t1, bs, ns, bd, nd, tri_pos, around):
    """Link(s) and link(d) meet exactly in link(s-d): the nt apexes of the edge's triangles, no edge.

    By direct comparison: the neighbours of s (outside the edge's triangles) go into the small `around`,
    and no vertex of d's other triangles may be one of them. Marking them in vertex-sized arrays instead
    had cost two cache misses per neighbour."""
    c1 = tri_pos[3 * t0] + tri_pos[3 * t0 + 1] + tri_pos[3 * t0 + 2] - s - d
    c2 = c1
    if nt == 2:
        c2 = tri_pos[3 * t1] + tri_pos[3 * t1 + 1] + tri_pos[3 * t1 + 2] - s - d
        if c1 == c2:
            return False
    m = 0
    for i in range(ns):
        t = bs[i] // 3
        if t in (t0, t1):
            continue  # the edge's own triangles: s, d and an apex
        for k in range(3):
            v = tri_pos[3 * t + k]
            if v != s and v != c1 and v != c2:
                if m == around.shape[0]:
                    return False  # a vertex of extreme valence: leave it be
                around[m] = v
                m += 1
    for i in range(nd):
        t = bd[i] // 3
        if t in (t0, t1):
            continue
        for k in range(3):
            v = tri_pos[3 * t + k]
            if v != d:
                for j in range(m):
                    if around[j] == v:
                        return False  # a third common neighbour: the collapse would pinch the surface
    # nor in the edge between the apexes: triangles (s, c1, c2) and (d, c1, c2) would fold together
    return not (
        nt == 2 and _has_triangle_in(bs, ns, c1, c2, tri_pos) and _has_triangle_in(bd, nd, c1, c2, tri_pos)
    )


@inline_kernel
def _flips_in(v, other, x, y, z, buf, n, pos, tri_pos, ref):
    """Would moving v to (x, y, z) turn a triangle of v (one without `other`) by more than ~75 degrees?"""
    vx, vy, vz = pos[v, 0], pos[v, 1], pos[v, 2]
    for i in range(n):
        c = buf[i]
        t = c // 3
        k = c - 3 * t
        i1 = tri_pos[3 * t + (k + 1) % 3]
        i2 = tri_pos[3 * t + (k + 2) % 3]
        if i1 == other or i2 == other:
            continue
        p1x, p1y, p1z = pos[i1, 0], pos[i1, 1], pos[i1, 2]
        p2x, p2y, p2z = pos[i2, 0], pos[i2, 1], pos[i2, 2]
        e1x, e1y, e1z = p1x - vx, p1y - vy, p1z - vz
        e2x, e2y, e2z = p2x - vx, p2y - vy, p2z - vz
        n0x, n0y, n0z = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
        e1x, e1y, e1z = p1x - x, p1y - y, p1z - z
        e2x, e2y, e2z = p2x - x, p2y - y, p2z - z
        n1x, n1y, n1z = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
        l0 = n0x * n0x + n0y * n0y + n0z * n0z
        if l0 > 0.0:
            l1 = n1x * n1x + n1y * n1y + n1z * n1z
            dot = n0x * n1x + n0y * n1y + n0z * n1z
            if dot <= FLIP_COS * math.sqrt(l0 * l1):
                return True
            # many small turns add up: never face away from the triangle's input orientation
            if n1x * ref[t, 0] + n1y * ref[t, 1] + n1z * ref[t, 2] <= 0.0:
                return True
    return False


@inline_kernel
def _try_collapse(a, b, pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst, adj, tri_pos,
                  tri_wedge, tri_alive, ref, stamp, mark, st, sf, link_ids, link_w, max_error,
                  scratch):  # fmt: skip
    """Collapse edge a-b if every guard allows it; returns the surviving vertex, or -1.

    The two corner lists are pruned once each; every guard reads those. (At most 30 arguments, the scratch
    arrays in one tuple: Python passes longer calls as *args, which numba cannot inline.)
    """
    acc, new_ids, new_w, around = scratch
    lo = st[_SPAN_LO]
    hi = st[_SPAN_HI]
    beside = lo > 0 or hi < vfirst.shape[0]  # another thread works beside this one, in another span
    if st[_ADJ_END] + vcount[a] + vcount[b] > st[_ADJ_LIMIT]:
        if beside:
            st[_DEFERRED] += 1  # the span's share of the free list space is used up: a later pass does it
            return -1
        _rebuild_adjacency(tri_pos, tri_alive, vfirst, vcount, adj, st)  # room for the merged list
    bufa = _gather(a, vfirst, adj, vcount, tri_alive)
    bufb = _gather(b, vfirst, adj, vcount, tri_alive)
    na = bufa.shape[0]
    nb = bufb.shape[0]
    if beside:  # stay inside the span
        for side in range(2):
            buf = bufa if side == 0 else bufb
            for i in range(buf.shape[0]):
                t = buf[i] // 3
                for k in range(3):
                    v = tri_pos[3 * t + k]
                    if v < lo or v >= hi:
                        st[_DEFERRED] += 1  # the neighbourhood reaches the other span: a later pass does it
                        return -1
    nt = 0
    t0 = -1
    t1 = -1
    for i in range(na):
        t = bufa[i] // 3
        if tri_pos[3 * t] == b or tri_pos[3 * t + 1] == b or tri_pos[3 * t + 2] == b:
            if nt == 0:
                t0 = t
            else:
                t1 = t
            nt += 1
    r = evaluate_edge(a, b, pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst, adj, tri_pos,
                      tri_wedge, tri_alive, acc, True, st[_RELAXED], nt, t0, t1)  # fmt: skip
    ok, _, error, s, d, x, y, z, u, nt, t0, t1, ws0, wd0, ws1, wd1 = r
    if not ok:
        st[_REJ_RULE] += 1
        return -1
    if error > max_error:
        st[_REJ_ERROR] += 1
        return -1
    if s == a:
        bs, ns, bd, nd = bufa, na, bufb, nb
    else:
        bs, ns, bd, nd = bufb, nb, bufa, na
    free = st[_RELAXED] >= _FREE
    single = kind[s] == MANIFOLD or kind[s] == BORDER  # one wedge: it maps whole
    if not free and not single:
        for i in range(ns):
            w = tri_wedge[bs[i]]
            if w != ws0 and w != ws1:
                st[_REJ_RULE] += 1  # a wedge of s has no partner across the edge
                return -1
    if not _link_condition_in(s, d, nt, t0, t1, bs, ns, bd, nd, tri_pos, around):
        st[_REJ_LINK] += 1
        return -1
    moves_d = x != pos[d, 0] or y != pos[d, 1] or z != pos[d, 2]
    if _flips_in(s, d, x, y, z, bs, ns, pos, tri_pos, ref) or (
        moves_d and _flips_in(d, s, x, y, z, bd, nd, pos, tri_pos, ref)
    ):
        st[_REJ_FLIP] += 1
        return -1

    # wedges of s merge into their partners at d, the edge's triangles die, s's corners go to d
    m = att.shape[1]
    k_links = link_ids.shape[1]
    npairs = 2 if ws0 != ws1 else 1
    if ws0 == ws1 and wd0 != wd1:
        # s is one wedge where d has two (a seam ends at s): s's corners keep their own uv at d
        npairs = 0
        ws0 = ws1 = -1
    for p in range(npairs):
        ws = ws0 if p == 0 else ws1
        wd = wd0 if p == 0 else wd1
        for j in range(m):
            att[wd, j] = (1.0 - u) * att[ws, j] + u * att[wd, j]
        if use_attr:
            for j in range(aq.shape[1]):
                aq[wd, j] += aq[ws, j]
        if k_links > 0:
            blend_links(link_ids[ws], link_w[ws], link_ids[wd], link_w[wd], u, new_ids, new_w)
            for j in range(k_links):
                link_ids[wd, j] = new_ids[j]
                link_w[wd, j] = new_w[j]
    tri_alive[t0] = False
    if nt == 2:
        tri_alive[t1] = False
    st[_LIVE] -= nt
    kept_wedges = False
    for i in range(ns):
        c = bs[i]
        if tri_alive[c // 3]:
            tri_pos[c] = d
            w = tri_wedge[c]
            if w == ws0:
                tri_wedge[c] = wd0
            elif w == ws1 or not free:
                tri_wedge[c] = wd1
            else:  # a corner of another island keeps its uv: the partner of its own island is not at d
                kept_wedges = True
    if free:
        flags[d] |= flags[s]
        if kept_wedges:
            kind[d] = COMPLEX  # its wedges are no plain seam any more
    # d's list anew, in the free space after every list: its live corners, then those s brought (the
    # dead corners of the edge left out); the old places of both are garbage until the next rebuild
    first = st[_ADJ_END]
    count = 0
    for i in range(nd):
        c = bd[i]
        if tri_alive[c // 3]:
            adj[first + count] = c
            count += 1
    for i in range(ns):
        c = bs[i]
        if tri_alive[c // 3]:
            adj[first + count] = c
            count += 1
    st[_ADJ_END] = first + count
    vfirst[d] = first
    vcount[d] = count
    vcount[s] = 0
    pos[d, 0] = x
    pos[d, 1] = y
    pos[d, 2] = z
    for j in range(QN):
        q[d, j] += q[s, j]
    stamp[s] = -1
    stamp[d] += 1
    st[_DONE] += 1
    st[_SINCE] += 1
    sf[0] = max(sf[0], error)
    return d


@loop_kernel
def run_collapses(pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst, adj, tri_pos, tri_wedge,
                  tri_alive, ref, stamp, mark, st, sf, hkey, hid, ea, eb, esa, esb, link_ids, link_w,
                  target, max_error, chunk, scratch):  # fmt: skip
    """Heap strategy: pop collapses cheapest first, perform the valid ones, re-rank around each result."""
    acc = scratch[0]
    done = 0
    while st[_LIVE] > target:
        if done >= chunk:
            return _CHUNK  # back to the driver for progress and cancel
        if st[_OVERFLOW]:
            return _FULL  # the candidate pool is full: the driver re-ranks
        if st[_HSIZE] == 0:
            return _EXHAUSTED  # no candidate left: the driver re-ranks, or stops if nothing changed
        e = hid[0]
        st[_HSIZE] -= 1
        if st[_HSIZE] > 0:
            hkey[0] = hkey[st[_HSIZE]]
            hid[0] = hid[st[_HSIZE]]
            _sift_down(hkey, hid, st[_HSIZE], 0)
        a = ea[e]
        b = eb[e]
        if stamp[a] != esa[e] or stamp[b] != esb[e]:
            continue  # an end moved since this entry was made
        d = _try_collapse(a, b, pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst, adj, tri_pos,
                          tri_wedge, tri_alive, ref, stamp, mark, st, sf, link_ids, link_w, max_error,
                          scratch)  # fmt: skip
        if d < 0:
            continue
        done += 1
        # re-rank the edges around d: their cost changed with d's quadric and position
        st[_TAG] += 1
        tag = st[_TAG]
        mark[d] = tag
        for i in range(vfirst[d], vfirst[d] + vcount[d]):
            t = adj[i] // 3
            for k in range(3):
                v = tri_pos[3 * t + k]
                if mark[v] != tag:
                    mark[v] = tag
                    if not use_attr and (kind[d] == MANIFOLD or kind[v] == MANIFOLD):
                        cost = rank_cost(d, v, pos, q, kind, normalize)
                    else:
                        r2 = evaluate_edge(d, v, pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst,
                                           adj, tri_pos, tri_wedge, tri_alive, acc, False, st[_RELAXED], -1, -1, -1)  # fmt: skip
                        if not r2[0]:
                            continue
                        cost = r2[1]
                    _push_candidate(d, v, cost, st, hkey, hid, ea, eb, esa, esb, stamp)
    return _TARGET


@loop_kernel
def sort_order(hkey, n, mantissa_bits, count, order):
    """The order that puts the first n candidates in rising cost: one counting-sort pass on the exponent
    and the top `mantissa_bits` (at most 4) of the (non-negative) costs, stable within a bucket.

    Candidates of one bucket keep the order they were ranked in, which follows the vertex numbering, i.e.
    space: consecutive collapses then touch memory that is near, which the pass needs more than an order
    finer than its buckets (meshoptimizer's sort is as coarse). `count`: 65537 zeros."""
    bits = hkey[:n].view(np.uint64)
    shift = np.uint64(52 - mantissa_bits)
    for i in range(n):
        count[(bits[i] >> shift) + 1] += 1
    for i in range(count.shape[0] - 1):
        count[i + 1] += count[i]
    for i in range(n):
        digit = bits[i] >> shift
        order[count[digit]] = i
        count[digit] += 1


@loop_kernel
def permute(order, n, values, tmp):
    """values[:n] = values[order[:n]], through tmp."""
    for i in range(n):
        tmp[i] = values[order[i]]
    for i in range(n):
        values[i] = tmp[i]


# candidates between one prefetch stage and the next. Measured on the 900k-triangle mesh: the pass took 10%
# longer without the prefetches, and the same with a distance of 0, 2, 4 or 8: what helps is that a
# collapse's scattered reads are all in flight at once, not how early they start
_AHEAD = 4


@inline_kernel
def _prefetch_stage(stage, a, b, ok, pos, q, kind, vfirst, vcount, adj, tri_pos, ref, stamp):
    """Start loading what a coming collapse of a-b will read, one level of indirection per stage, so that
    each stage finds the indices it needs already in the cache: 3 the vertices' own data, 2 their corner
    lists, 1 their triangles, 0 the triangles' other vertices. `ok`: the candidate is not stale."""
    for v in (a, b):
        if stage == 3:
            prefetch(stamp, v)
            prefetch(vfirst, v)
            prefetch(vcount, v)
            prefetch(pos, v)
            prefetch(q, v)
            prefetch(kind, v)
        elif ok and stage == 2:
            if vfirst[v] < adj.shape[0]:
                prefetch(adj, vfirst[v])
        elif ok:
            for i in range(vfirst[v], vfirst[v] + min(vcount[v], 16)):
                t = adj[i] // 3
                if stage == 1:
                    prefetch(tri_pos, 3 * t)
                    prefetch(ref, t)
                else:
                    prefetch(pos, tri_pos[3 * t])
                    prefetch(pos, tri_pos[3 * t + 1])
                    prefetch(pos, tri_pos[3 * t + 2])


@inline_kernel
def _in_span(a, b, st):
    return st[_SPAN_LO] <= a < st[_SPAN_HI] and st[_SPAN_LO] <= b < st[_SPAN_HI]


@loop_kernel
def run_pass(pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst, adj, tri_pos, tri_wedge,
             tri_alive, ref, stamp, mark, st, sf, hkey, ea, eb, esa, esb, n, link_ids, link_w,
             target, max_error, goal, resume, chunk, bound, limit, scratch):  # fmt: skip
    """Sorted-pass strategy: perform the n ranked collapses (sorted by cost) in order, each vertex at most
    once per pass.

    The pass ends at the target, after removing `limit` triangles, or once costs pass `bound` x the cost at
    which the target would be met had no collapse been skipped (the rest waits for the next pass, ranked
    with fresh costs).
    """
    edge_goal = goal // 2  # most collapses remove two triangles
    error_goal = bound * hkey[edge_goal] if edge_goal < n else np.inf
    removed = 0
    done = 0
    for i in range(resume, n):
        if st[_LIVE] <= target:
            return n, removed  # the target is met
        if st[_PASS_REMOVED] + removed >= limit:
            return n, removed  # the pass's share: the edges it touched get fresh costs first
        if done >= chunk:
            return i, removed  # back to the driver for progress and cancel; it resumes at i
        if hkey[i] > error_goal and st[_PASS_REMOVED] + removed > goal // 6:
            return n, removed  # dearer collapses wait for the next pass and its fresh costs
        for stage in range(4):
            j = i + (stage + 1) * _AHEAD // 2
            if j < n and _in_span(ea[j], eb[j], st):  # the other span's lists are the other thread's to write
                fresh = stage == 3 or (stamp[ea[j]] == esa[j] and stamp[eb[j]] == esb[j])
                _prefetch_stage(
                    stage, ea[j], eb[j], fresh, pos, q, kind, vfirst, vcount, adj, tri_pos, ref, stamp
                )
        a = np.int64(ea[i])  # int64: see evaluate_edge
        b = np.int64(eb[i])
        if not _in_span(a, b, st):
            continue  # the other thread's, or (one end in each span) a later pass's
        if stamp[a] != esa[i] or stamp[b] != esb[i]:
            continue  # an end already moved in this pass
        before = st[_LIVE]
        d = _try_collapse(a, b, pos, q, aq, att, scale, use_attr, normalize, kind, flags, vcount, vfirst, adj, tri_pos,
                          tri_wedge, tri_alive, ref, stamp, mark, st, sf, link_ids, link_w, max_error,
                          scratch)  # fmt: skip
        if d >= 0:
            removed += before - st[_LIVE]
            done += 1
    return n, removed


# ---------------------------------------------------------------- the driver


def simplify_mesh(
    mesh: Mesh,
    target_triangles: int,
    *,
    max_error_abs: float | None = None,
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    cancel: threading.Event | None = None,
    uv_weight: float = 0.01,
    normal_weight: float = 0.0,
    border_weight: float = 10.0,
    seam_weight: float = 1.0,
    normalize_cost: bool = False,
    strategy: str = "passes",
    relax_seams: bool = True,
) -> tuple[Mesh, dict]:
    """Collapse edges of `mesh` cheapest first until `target_triangles` remain (or the error limit).

    `max_error_abs` bounds the quadric's RMS distance estimate of each collapse, in model units.
    Attribute weights compare squared attribute change with squared distance in units of the mesh's
    extent: uv_weight=0.01 lets a uv drift of 0.01 cost as much as 0.1% of the extent in distance. Normals
    are carried and interpolated but weigh 0 by default (hard edges are seams already; even 0.001 made
    the bunny's Hausdorff distance 50% worse). When only the ends and crossings of seams (COMPLEX vertices)
    block the target, `relax_seams` lets them move onto a neighbour whose wedges take theirs (each corner
    keeps a uv of its own island; the seam's course changes); if that is not enough, any vertex may then
    leave its seam or cross uv islands (a corner takes the uv of the surviving corner of its own island, or
    keeps its own), and last cross material borders. info["seams_relaxed_at"] says when relaxing began.
    `seed` is accepted for symmetry with the other methods; the order is deterministic without it.
    Returns the new mesh and an info dict: reason, triangles, error (estimate, model units), timings,
    relaxed ((level, triangles) per relaxation) and source_triangles (per output triangle, the input triangle
    it descends from: its orientation never turns by 90 degrees or more against that one's).
    """
    del seed  # cost ties are broken by index, so every run is the same
    if strategy not in ("passes", "heap"):
        raise ValueError(f"strategy must be 'passes' or 'heap', not {strategy!r}")
    started = time.perf_counter()
    if progress:
        progress(0.0)

    timings: dict[str, float] = {}
    lap_start = [started]

    def lap(name: str) -> None:
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + now - lap_start[0]
        lap_start[0] = now

    # weld: wedges (distinct corners per material) and position vertices
    setup = weld_mesh(mesh)
    tri_pos, tri_wedge, wedge_vertex, positions, tri_source = setup
    triangles_in = len(tri_source)
    lo, hi = bounds(positions) if len(positions) else (np.zeros(3), np.zeros(3))
    extent = float(np.max(hi - lo))
    extent = extent if extent > 0.0 else 1.0
    pos = (positions - lo) / extent  # unit extent: the regularisation and thresholds are scale-free

    lap("weld")
    n = len(pos)
    # with two cores, the setup's two independent halves and the ranking run on two threads
    pool = ThreadPoolExecutor(1) if _cores() > 1 and n >= PARALLEL_MIN else None
    try:
        tri_alive = np.ones(triangles_in, dtype=np.bool_)

        # corner lists, with room for each collapse to write its merged list anew (refilled when full)
        vfirst = np.empty(n, dtype=np.int64)
        vcount = np.empty(n, dtype=np.int32)
        adj = np.empty(3 * len(tri_pos) + 1024, dtype=np.int32)

        def topology():  # the corner lists, and the vertex kinds they give
            end = fill_corner_lists(tri_pos, tri_alive, vfirst, vcount, adj)
            kind, open_edge = classify_vertices(tri_pos, tri_wedge, vfirst, vcount, adj, n)
            return end, kind, open_edge, _vertex_flags(tri_pos, open_edge, mesh.material_ids[tri_source], n)

        classified = pool.submit(topology) if pool is not None else None
        # meanwhile what needs no topology: the attributes carried by wedges (uv and normal channels that
        # vary) and their cost weights, face and attribute quadrics, each triangle's input orientation
        att, channels = wedge_attributes(mesh, wedge_vertex)
        weights = {"uv": uv_weight, "normal": normal_weight}
        scale = np.array([math.sqrt(max(weights[name], 0.0)) for name in channels], dtype=np.float64)
        use_attr = bool(np.any(scale > 0.0))
        links_ids, links_w = wedge_links(mesh, wedge_vertex)
        ref = _triangle_normals(pos, tri_pos)
        q = np.zeros((n, QN))
        fill_face_quadrics(pos, tri_pos, tri_alive, q)
        aq = np.zeros((len(att) if use_attr else 1, AQ0 + 4 * att.shape[1]))
        if use_attr:
            fill_attribute_quadrics(pos, tri_pos, tri_wedge, tri_alive, att, scale, aq)
        lists_end, kind, open_edge, flags = classified.result() if classified is not None else topology()
        fill_edge_quadrics(pos, tri_pos, tri_alive, open_edge, border_weight, seam_weight, q)
        lap("setup")

        # rank and collapse
        stamp = np.zeros(n, dtype=np.int32)
        mark = np.zeros(n, dtype=np.int64)
        st = np.zeros(18, dtype=np.int64)
        st[_LIVE] = triangles_in
        sf = np.zeros(1)
        capacity = 3 * triangles_in + 1024
        hkey = np.empty(capacity)
        hid = np.empty(capacity if strategy == "heap" else 1, dtype=np.int32)  # heap order, for the heap only
        ea = np.empty(capacity, dtype=np.int32)
        eb = np.empty(capacity, dtype=np.int32)
        esa = np.empty(capacity, dtype=np.int32)
        esb = np.empty(capacity, dtype=np.int32)
        max_error = np.inf if max_error_abs is None else max_error_abs / extent
        target = max(int(target_triangles), 0)
        wanted = max(triangles_in - target, 1)
        chunk = max(2000, wanted // 64)
        scratch = (
            np.zeros(9),
            np.zeros(max(links_ids.shape[1], 1), dtype=links_ids.dtype),
            np.zeros(max(links_ids.shape[1], 1)),
            np.empty(4096, dtype=np.int32),
        )
        side_scratch = tuple(np.empty_like(a) for a in scratch)
        st[_ADJ_END] = lists_end
        st[_ADJ_LIMIT] = len(adj)
        st[_SPAN_HI] = n
        setup_time = time.perf_counter() - started

        # ranking runs in two spans of vertices at once; the second span writes into arrays of its own,
        # appended after the first's, so the order is the same as in one thread
        split = n // 2 if pool is not None else n
        counters = np.zeros(3, dtype=np.int64)
        ranked = stamp.copy()
        if pool is not None:
            side_mark = np.zeros(n, dtype=np.int64)
            side_counters = np.zeros(3, dtype=np.int64)
            side = [np.empty(capacity), *(np.empty(capacity, dtype=np.int32) for _ in range(4))]

        def rank_spans(changed_only: bool) -> None:
            common = (pos, q, aq, att, scale, use_attr, normalize_cost, kind, flags, vcount, vfirst, adj, tri_pos,
                      tri_wedge, tri_alive, stamp, ranked, int(st[_RELAXED]))  # fmt: skip
            if pool is not None:
                future = pool.submit(rank_span, split, n, changed_only, *common, side_mark, side_counters, *side, 0,
                                     np.zeros(9))  # fmt: skip
            # re-ranking keeps the candidates whose ends did not move (while the second span starts)
            end = keep_unchanged(stamp, hkey, ea, eb, esa, esb, int(st[_HSIZE])) if changed_only else 0
            counters[0] = st[_TAG]  # mark's tags, which the heap's re-ranking shares
            end = rank_span(
                0, split, changed_only, *common, mark, counters, hkey, ea, eb, esa, esb, end, scratch[0]
            )
            st[_TAG] = counters[0]
            if pool is not None:
                extra = future.result()
                if end + extra > capacity:
                    counters[2] = 1
                else:
                    for target_array, side_array in zip((hkey, ea, eb, esa, esb), side, strict=True):
                        target_array[end : end + extra] = side_array[:extra]
                    end += extra
                counters[1:] += side_counters[1:]
                side_counters[1:] = 0
            st[_HSIZE] = st[_POOL] = end
            st[_REJ_RULE] += counters[1]
            st[_OVERFLOW] = counters[2]
            counters[1:] = 0
            ranked[:] = stamp

        order = np.empty(capacity, dtype=np.int32)
        sort_tmp = (
            np.empty(capacity),
            np.empty(capacity, dtype=np.int32),
            np.empty(capacity, dtype=np.int32),
        )

        def sort_candidates(count: int) -> None:
            """Sort the first `count` candidates by cost, in place; the arrays move on two threads at once."""
            sort_order(hkey, count, SORT_MANTISSA_BITS, np.zeros(1 << 16 | 1, dtype=np.int64), order)

            def move(arrays) -> None:
                for values in arrays:
                    permute(order, count, values, sort_tmp[0] if values.dtype == np.float64 else sort_tmp[1])

            if pool is None:
                move((hkey, ea, eb, esa, esb))
                return
            future = pool.submit(move, (eb, esa, esb))
            for values, tmp in ((hkey, sort_tmp[0]), (ea, sort_tmp[2])):
                permute(order, count, values, tmp)
            future.result()

        def run_pass_in_two(count: int, goal: int, limit: int) -> None:
            """One sorted pass on two threads, each over the collapses inside its own span of vertices
            (the split moves from pass to pass, so that no neighbourhood waits long). The spans share no
            triangle, wedge or vertex a collapse writes, so the result does not depend on timing."""
            budget = min(limit, int(st[_LIVE]) - target)
            split_at = int(n * (0.5 + 0.15 * (passes % 3 - 1)))
            # room for each span's merged lists: a collapse writes about 13 entries and removes 2 triangles
            if len(adj) - st[_ADJ_END] < 8 * budget:
                _rebuild_adjacency(tri_pos, tri_alive, vfirst, vcount, adj, st)
            middle = int(st[_ADJ_END] + (len(adj) - st[_ADJ_END]) // 2)
            live = int(st[_LIVE])
            spans = []
            first_share = budget * split_at // n
            for first, last, list_from, list_to, share in ((0, split_at, int(st[_ADJ_END]), middle, first_share),
                                                           (split_at, n, middle, len(adj), budget - first_share)):  # fmt: skip
                span_st = st.copy()
                span_st[_SPAN_LO], span_st[_SPAN_HI] = first, last
                span_st[_ADJ_END], span_st[_ADJ_LIMIT] = list_from, list_to
                spans.append((span_st, share))
            side_sf = sf.copy()

            def span_pass(span_st, share, span_sf, span_scratch):
                run_pass(pos, q, aq, att, scale, use_attr, normalize_cost, kind, flags, vcount, vfirst, adj, tri_pos,
                         tri_wedge, tri_alive, ref, stamp, mark, span_st, span_sf, hkey, ea, eb, esa, esb, count,
                         links_ids, links_w, live - share, max_error, goal, 0, count, PASS_BOUND, share,
                         span_scratch)  # fmt: skip

            future = pool.submit(span_pass, *spans[1], side_sf, side_scratch)
            span_pass(*spans[0], sf, scratch)
            future.result()
            sf[0] = max(sf[0], side_sf[0])
            for slot in (_DONE, _SINCE, _REJ_FLIP, _REJ_LINK, _REJ_ERROR, _REJ_RULE, _DEFERRED):
                st[slot] += spans[0][0][slot] + spans[1][0][slot] - 2 * st[slot]
            removed = 2 * live - spans[0][0][_LIVE] - spans[1][0][_LIVE]
            st[_LIVE] = live - removed
            st[_PASS_REMOVED] = removed
            st[_ADJ_END] = spans[1][0][_ADJ_END]  # the second span's lists lie after the first's

        def rank(heap: bool) -> None:
            rank_spans(False)
            if heap:
                heapify(hkey, hid, int(st[_HSIZE]))
            st[_SINCE] = 0

        def report() -> None:
            if cancel is not None and cancel.is_set():
                raise Cancelled("simplification cancelled")
            if progress:
                progress(min(max((triangles_in - st[_LIVE]) / wanted, 0.0), 1.0) * 0.999)

        rejected = dict.fromkeys(("flip", "link", "rule", "error"), 0)

        def tally() -> None:  # the counters tell why the last round stopped; the totals go to info
            for name, slot in (
                ("flip", _REJ_FLIP),
                ("link", _REJ_LINK),
                ("rule", _REJ_RULE),
                ("error", _REJ_ERROR),
            ):
                rejected[name] += int(st[slot])
                st[slot] = 0

        def relax() -> bool:
            """Loosen the vertex rules one level when nothing else can move; False when none is left.

            1: seam ends and crossings (COMPLEX) move onto a neighbour whose wedges take theirs;
            2: any vertex off its seam, across uv islands (corners keep a uv of their own island);
            3: across material borders too. Open borders, non-manifold spots and the guards never relax.
            """
            if not relax_seams:
                return False
            live = _live_vertices(tri_pos, tri_alive, len(pos))
            level = int(st[_RELAXED])
            while level < _FREE_MATERIALS:
                level += 1
                if level == _COMPLEX_FREE and not np.any((kind == COMPLEX) & live):
                    continue
                if level == _FREE_MATERIALS and not np.any((flags & _MATERIAL_BORDER != 0) & live):
                    continue
                break
            else:
                return False
            st[_RELAXED] = level
            info_relaxed.append(int(st[_LIVE]))
            levels.append((level, int(st[_LIVE])))
            log.info(
                "stuck at %d triangles on uv seams and material borders: relaxing to level %d",
                st[_LIVE],
                level,
            )
            return True

        info_relaxed: list[int] = []
        levels: list[tuple[int, int]] = []
        full_rank = False
        reason = "target reached"
        passes = 0
        if strategy == "heap":
            rank(True)
            rounds = 0
            while True:
                report()
                status = run_collapses(pos, q, aq, att, scale, use_attr, normalize_cost, kind, flags, vcount, vfirst, adj,
                                       tri_pos, tri_wedge, tri_alive, ref, stamp, mark, st, sf, hkey, hid, ea, eb,
                                       esa, esb, links_ids, links_w, target, max_error, chunk, scratch)  # fmt: skip
                if status == _TARGET:
                    break  # the target is met
                if status == _FULL:
                    rank(True)  # the candidate pool ran out: rebuild it from the live edges
                elif status == _EXHAUSTED:
                    rounds += 1
                    if (st[_SINCE] == 0 or rounds > 50) and relax():
                        rounds = 0  # stuck on seams: let their ends and crossings move too
                    elif st[_SINCE] == 0 or rounds > 50:
                        reason = _why_stuck(
                            st, max_error_abs is not None, _parts(tri_pos, tri_alive, len(pos))
                        )
                        break  # a full round of every remaining edge collapsed nothing
                    tally()
                    rank(True)  # collapses that were blocked may be allowed now that their neighbours moved
        else:
            while st[_LIVE] > target:
                report()
                tally()
                lap("collapse")
                if passes == 0 or full_rank or st[_OVERFLOW]:
                    rank(False)
                    full_rank = False
                    lap("rank")
                else:
                    rank_spans(True)
                    lap("rerank")
                passes += 1
                ranked_count = int(st[_HSIZE])
                sort_candidates(ranked_count)
                lap("sort")
                goal = int(st[_LIVE]) - target
                limit = max(int(goal * PASS_FRACTION), PASS_MIN)
                st[_PASS_REMOVED] = 0
                resume = 0
                if (
                    pool is not None
                    and st[_RELAXED] == 0
                    and goal >= PARALLEL_GOAL
                    and st[_LIVE] >= PARALLEL_LIVE
                ):
                    run_pass_in_two(ranked_count, goal, limit)
                    if st[_PASS_REMOVED] > 0:
                        resume = ranked_count  # done; else the pass runs again in one thread
                while resume < ranked_count:
                    resume, removed = run_pass(pos, q, aq, att, scale, use_attr, normalize_cost, kind, flags, vcount, vfirst, adj,
                                               tri_pos, tri_wedge, tri_alive, ref, stamp, mark, st, sf, hkey,
                                              ea, eb, esa, esb, ranked_count, links_ids, links_w, target, max_error, goal,
                                              resume, chunk, PASS_BOUND, limit, scratch)  # fmt: skip
                    st[_PASS_REMOVED] += removed
                    if resume < ranked_count:
                        report()
                if st[_PASS_REMOVED] == 0 and relax():
                    full_rank = True  # stuck on seams: let their ends and crossings move too, ranked afresh
                    continue
                if st[_PASS_REMOVED] == 0:
                    st[_REJ_RULE] = 0
                    rank(False)  # counts every edge the vertex kinds rule out, for the reason
                    reason = _why_stuck(st, max_error_abs is not None, _parts(tri_pos, tri_alive, len(pos)))
                    break  # a pass over every remaining edge collapsed nothing
        if cancel is not None and cancel.is_set():
            raise Cancelled("simplification cancelled")
        tally()
        lap("collapse")

    finally:
        if pool is not None:
            pool.shutdown()

    out, source = compact_mesh(mesh, pos, tri_pos, tri_wedge, tri_alive, tri_source, wedge_vertex, att, channels,
                               links_ids, links_w)  # fmt: skip
    out.positions *= extent  # back to model units: only the vertices kept
    out.positions += lo
    lap("compact")
    elapsed = time.perf_counter() - started
    live = _live_vertices(tri_pos, tri_alive, len(pos))
    info = {
        "reason": reason,
        "triangles": out.triangle_count,
        "triangles_in": mesh.triangle_count,
        "error": float(sf[0]) * extent,
        "collapses": int(st[_DONE]),
        "passes": passes,
        "seams_relaxed_at": info_relaxed[0] if info_relaxed else None,
        "relaxed": levels,
        "source_triangles": source,
        "rejected": rejected,
        "seconds": elapsed,
        "setup_seconds": setup_time,
        "timings": timings,
        "locked_vertices": int(np.count_nonzero((kind == LOCKED) & live)),
        "complex_vertices": int(np.count_nonzero((kind == COMPLEX) & live)),
    }
    if progress:
        progress(1.0)
    return out, info


def _cores() -> int:
    """The cores this process may run on (a container or `taskset` may allow fewer than the machine has)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _live_vertices(tri_pos: np.ndarray, tri_alive: np.ndarray, n: int) -> np.ndarray:
    """Which position vertices some live triangle still uses."""
    live = np.zeros(n, dtype=np.bool_)
    live[tri_pos.reshape(-1, 3)[tri_alive].reshape(-1)] = True
    return live


@kernel
def _parts(tri_pos, tri_alive, n):
    """How many connected pieces the live triangles form (union-find over their position vertices)."""
    parent = np.arange(n)
    for t in range(tri_alive.shape[0]):
        if not tri_alive[t]:
            continue
        for k in range(1, 3):
            a = tri_pos[3 * t]
            b = tri_pos[3 * t + k]
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            while parent[b] != b:
                parent[b] = parent[parent[b]]
                b = parent[b]
            if a != b:
                parent[max(a, b)] = min(a, b)
    roots = np.zeros(n, dtype=np.bool_)
    for t in range(tri_alive.shape[0]):
        if tri_alive[t]:
            a = tri_pos[3 * t]
            while parent[a] != a:
                a = parent[a]
            roots[a] = True
    return int(roots.sum())


def _why_stuck(st: np.ndarray, error_limited: bool, parts: int) -> str:
    if error_limited and st[_REJ_ERROR] > 0:
        return "max error reached"
    if parts > 1 and st[_LIVE] <= 4 * parts:
        return (
            f"no collapse possible: the model is {parts} separate parts and each keeps the few triangles"
            " that its shape needs (a closed part at least 4)"
        )
    blocked = {
        "it would flip a triangle": st[_REJ_FLIP],
        "the link condition forbids it (the mesh would pinch or close up)": st[_REJ_LINK],
        "the edges left join vertices that may not move (uv seam or material ends and crossings, border"
        " corners, non-manifold spots)": st[_REJ_RULE],
    }
    worst = max(blocked, key=lambda k: blocked[k])
    if blocked[worst] == 0:
        return "no collapse possible: no edges left"
    return f"no collapse possible: every remaining edge is blocked, mostly because {worst}"


@kernel
def _vertex_flags_kernel(tri_pos, open_edge, materials, n):
    flags = np.zeros(n, dtype=np.int8)
    first = np.full(n, -1, dtype=np.int64)
    for c in range(tri_pos.shape[0]):
        v = tri_pos[c]
        if open_edge[c] == OPEN_BORDER:
            flags[v] |= _ON_BORDER
            flags[tri_pos[3 * (c // 3) + (c % 3 + 1) % 3]] |= _ON_BORDER
        m = materials[c // 3]
        if first[v] < 0:
            first[v] = m
        elif first[v] != m:
            flags[v] |= _MATERIAL_BORDER
    return flags


def _vertex_flags(tri_pos: np.ndarray, open_edge: np.ndarray, materials: np.ndarray, n: int) -> np.ndarray:
    """Per position vertex: _ON_BORDER (an end of an open border edge), _MATERIAL_BORDER (two materials meet)."""
    return _vertex_flags_kernel(tri_pos, open_edge, np.ascontiguousarray(materials, dtype=np.int64), n)
