"""Quadrics: the error of moving a vertex, as sums of squared distances to planes, and its minimum.

- Michael Garland, Paul S. Heckbert. Surface simplification using quadric error metrics. SIGGRAPH 1997:
  each face's plane, weighted by its area, added to its three vertices' quadrics Q(p) = p^T A p + 2 b.p + c;
  planes through border edges, perpendicular to their face, keep borders in place; the optimal placement
  minimises Qs + Qd.
- Hugues Hoppe. New quadric metric for simplifying meshes with appearance attributes. IEEE Vis 1999, and
  Hoppe, Marschner. Efficient minimization of new quadric metric for simplifying meshes with appearance
  attributes. 2000: per wedge, A(p, s) = sum over faces of area * |g.p + d - s|^2 for each attribute
  channel interpolated linearly over the face; for the placement the attribute unknowns are minimised out,
  leaving a 3x3 system for the position.

Layouts (one row per position vertex or wedge):
  q   (QN):  a00 a11 a22 a01 a02 a12 b0 b1 b2 c w   Q(p) = a00 x^2 + a11 y^2 + a22 z^2
                                                         + 2 (a01 xy + a02 xz + a12 yz) + 2 b.p + c;
                                                     w = the area summed (faces only)
  aq  (AQ0 + 4 m): the same 10 numbers for the channels' g, d, then W (the area summed), then per channel
                   G (3) = sum area * g and D = sum area * d
The cost helpers take the quadrics as one tuple, `quadrics = (q, aq, att, scale, use_attr, normalize)`:
att the wedges' attributes (m channels), scale each channel's weight (0 leaves it out), use_attr whether
any weighs, normalize whether costs are divided by the area.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import inline_kernel, kernel
from .topology import MANIFOLD, OPEN_BORDER

QN = 11  # geometric quadric: a00 a11 a22 a01 a02 a12 b0 b1 b2 c w (w = summed area)
AQ0 = 11  # attribute quadric head: M (6, as above), bvec (3), c, W; then per channel G (3), D
REGULARIZE = 1e-4  # pull toward the edge midpoint along directions the quadric leaves free


# ---------------------------------------------------------------- filling


@kernel
def triangle_normals(pos, tri_pos):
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
def pin_spike_tips(pos, tri_pos, tri_alive, ref, q, spread, pin):
    """Add to each vertex whose live faces' area-weighted normals sum to at most `spread` of their area
    (the tip of a spike) a quadric of the squared distance to itself, `pin` x its area; returns how many.
    ref: each triangle's normal, twice its area long."""
    n = q.shape[0]
    total = np.zeros((n, 3))
    for t in range(tri_alive.shape[0]):
        if not tri_alive[t]:
            continue
        for k in range(3):
            v = tri_pos[3 * t + k]
            total[v, 0] += ref[t, 0]
            total[v, 1] += ref[t, 1]
            total[v, 2] += ref[t, 2]
    pinned = 0
    for v in range(n):
        area = q[v, 10]
        length = 0.5 * math.sqrt(total[v, 0] ** 2 + total[v, 1] ** 2 + total[v, 2] ** 2)
        if area > 0.0 and length <= spread * area:
            w = pin * area
            x, y, z = pos[v, 0], pos[v, 1], pos[v, 2]
            q[v, 0] += w
            q[v, 1] += w
            q[v, 2] += w
            q[v, 6] -= w * x
            q[v, 7] -= w * y
            q[v, 8] -= w * z
            q[v, 9] += w * (x * x + y * y + z * z)
            pinned += 1
    return pinned


# ---------------------------------------------------------------- evaluating


@kernel
def quadric_error(q, v, x, y, z):
    return (
        q[v, 0] * x * x
        + q[v, 1] * y * y
        + q[v, 2] * z * z
        + 2.0 * (q[v, 3] * x * y + q[v, 4] * x * z + q[v, 5] * y * z)
        + 2.0 * (q[v, 6] * x + q[v, 7] * y + q[v, 8] * z)
        + q[v, 9]
    )


@kernel
def attribute_error(aq, att, scale, ws, wd, u, x, y, z):
    """(Aws + Awd)(p, lerp(a_ws, a_wd, u)): the attribute part of a wedge pair's cost."""
    e = quadric_error(aq, ws, x, y, z) + quadric_error(aq, wd, x, y, z)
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


@kernel
def edge_cost(quadrics, s, d, pairs, u, x, y, z):
    """Qs(p) + Qd(p) plus, when attributes weigh, the wedge pairs' attribute error at lerp(s, d, u).

    pairs = (ws0, wd0, ws1, wd1, npairs): the wedges of s and d on the edge's triangles, npairs of them."""
    q, aq, att, scale, use_attr, _, _ = quadrics
    ws0, wd0, ws1, wd1, npairs = pairs
    e = quadric_error(q, s, x, y, z) + quadric_error(q, d, x, y, z)
    if use_attr:
        e += attribute_error(aq, att, scale, ws0, wd0, u, x, y, z)
        if npairs == 2:
            e += attribute_error(aq, att, scale, ws1, wd1, u, x, y, z)
    return e


@kernel
def reduce_pair(aq, scale, ws, wd, m, acc):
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
def solve(acc, r, mx, my, mz):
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
            e = quadric_error(q, a, px, py, pz) + quadric_error(q, b, px, py, pz)
        else:
            e = min(
                quadric_error(q, a, dx, dy, dz) + quadric_error(q, b, dx, dy, dz),
                quadric_error(q, a, sx, sy, sz) + quadric_error(q, b, sx, sy, sz),
                quadric_error(q, a, mx, my, mz) + quadric_error(q, b, mx, my, mz),
            )
    elif ka == MANIFOLD:  # onto b, which may not move
        e = quadric_error(q, a, pos[b, 0], pos[b, 1], pos[b, 2]) + quadric_error(
            q, b, pos[b, 0], pos[b, 1], pos[b, 2]
        )
    else:
        e = quadric_error(q, a, pos[a, 0], pos[a, 1], pos[a, 2]) + quadric_error(
            q, b, pos[a, 0], pos[a, 1], pos[a, 2]
        )
    if normalize:
        area = q[a, 10] + q[b, 10]
        if area > 0.0:
            e /= area
    return max(e, 0.0)
