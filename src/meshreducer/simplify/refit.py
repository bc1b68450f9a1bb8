"""Refit: after the collapses, move the kept vertices so that the simplified surface lies closer to the
input surface, by least squares over the whole mesh at once.

The collapses place each vertex where its own quadric is least: the planes of the input faces merged
into it. That is a local choice, made once; later collapses around the vertex move the faces it belongs
to, and nothing moves it back. The refit looks at the result as a whole:

- samples of the input surface (its vertices, then triangle centroids, as far as a budget that
  follows the output's size allows; each weighted by its area) are each tied to the nearest point of
  a simplified triangle that faces its way, as barycentric weights of that triangle's corners. The
  search is local, with no structure over the whole mesh: a centroid starts at its own input triangle
  where that lives on, a vertex at the fan of the kept vertex nearest it along the input's edges, and
  the search walks from fan to fan while the nearest point lies on an edge or a corner;
- the kept positions x then minimise  sum_s w_s |B_s x - p_s|^2 + PULL sum_v a_v |x_v - x0_v|^2,  the
  area-weighted squared distance from the samples to the simplified surface plus a pull, weighted by
  each vertex's area a_v, towards where the collapses left it (x0): per axis a sparse symmetric
  system, gathered per triangle and solved by a few conjugate-gradient steps;
- further rounds tie the samples again to the moved surface and solve again, until one moves the
  vertices little (`ROUNDS`, `STOP`).

Guards (a vertex that fails one goes back to x0, and so do the vertices of every triangle that then
fails the flip test): vertices the collapses may not move (locked ones, placement="vertex") and the
copies of a vertex split into sheets and the vertices of open borders stay; a vertex may not end
further from its own quadric's planes than GROWTH times the distance the collapses left (plus REACH),
so the refit adds no spike; no triangle may turn by more than the collapses' flip test allows, or
face away from its input triangle; a move within REACH is dropped (an exact result stays exact). A sample whose input
normal faces away from every nearby triangle (the other side of a thin part) ties nothing.

This is the data term of Hoppe et al., "Mesh optimization" (SIGGRAPH 1993), taken once for the
positions, with the connectivity the collapses chose.
"""

from __future__ import annotations

import numpy as np

from .._jit import inline_kernel, kernel
from .quadrics import quadric_error
from .topology import fill_corner_lists

# weight of the pull towards the collapse's position, against the samples' (per unit area). Measured
# (metrics.surface_distance, 50,000 samples; bunny, goblin and dwarf at 50/25/10%, 2026-12-18): 0.05
# cut the dwarf's and goblin's RMS most but made the bunny's Hausdorff up to 21% worse; 0.5 was better
# than no refit everywhere but gave back a third of the goblin's gain at 10%; 0.3 kept the bunny within
# 3% of its Hausdorff and cut every RMS (bunny 4-11%, goblin 12-36%, dwarf 20-44%)
PULL = 0.3
# rounds (tie the samples, solve, guard) until one moves the vertices less than STOP times the first
# did (root mean square), at most ROUNDS. Measured (bench/lod.py's posed error, worst of 32 frames, and
# metrics.surface_distance on the bunny, 2026-12-18): a smooth mesh settles in 2-3 rounds (the bunny at
# 50% and 25%: round 3 moves 3% as far as round 1, and 8 rounds change nothing), a game character at
# 10% does not settle (rounds keep moving 20-60% as far: samples change triangle), and every round up
# to 8 still cut its posed RMS: the goblin's 1.02% (2 rounds) to 0.95% (4) and 0.91% (8); the dwarf's
# bind-only 1.48% to 1.41%; at 25% and 50% 0.5-2%. Stopping instead where the solve's own sum fell by
# under 1% a round (4 rounds at 10%, 2 at 50%) gave a higher posed RMS in every corpus cell where the
# two differed (goblin 10%: 0.95% against 0.91%, dwarf 10%: 1.62% against 1.59%) for less time (the
# goblin at 50%: 14 ms against 21, in-process, best of 5)
ROUNDS = 8
STOP = 0.05
CG_STEPS = 8  # conjugate-gradient steps per round
# samples: SAMPLES in all, or SAMPLES_PER_VERTEX per kept vertex where that is more, the input's vertices
# first (evenly spaced, where there are more), then its centroids: a small model is fitted to all of its
# input, a large one's cost follows its output. Vertices first: with a third of the bunny's vertices
# and centroids each, its Hausdorff distance at 25% grew from 0.077% to 0.088% (a detail left out of
# the fit); with every vertex, 0.082% (metrics.surface_distance, 400,000 samples)
SAMPLES = 20_000
SAMPLES_PER_VERTEX = 4
# a vertex may end at most this much further from its own quadric's planes than the collapse left it
# (the square root of the quadric error, plus REACH of the extent, so a vertex on its planes may move)
GROWTH = 1.5
REACH = 1e-7
WALK = 4  # most steps of a sample's search from one triangle's corners to the next's
# a fan of more triangles is not searched: every sample near a vertex of huge valence (a polygon fanned
# around one corner) would search all of them, which had made the fit quadratic in the polygon's size
MAX_FAN = 64


def refit_positions(
    pos: np.ndarray,
    pos_in: np.ndarray,
    tri_in: np.ndarray,
    alive_in: np.ndarray,
    tri_pos: np.ndarray,
    tri_alive: np.ndarray,
    ref: np.ndarray,
    fixed: np.ndarray,
    q: np.ndarray,
    flip_cos: float,
) -> int:
    """Move the kept vertices of `pos` (n, 3, unit extent; changed in place) as the module docstring says.

    pos_in, tri_in (3T,), alive_in (T,): the input surface (position vertices, corners, live triangles)
    before the collapses; tri_pos, tri_alive: the simplified triangles (the same triangle numbers); ref
    (T, 3): each triangle's input normal; fixed (n,) bool: vertices that keep their position; q: the
    vertices' quadrics (their error is the guard's measure). Returns the number of rounds taken."""
    n = len(pos)
    live_ids = np.flatnonzero(tri_alive > 0)
    if len(live_ids) == 0 or n == 0:
        return 0
    # the simplified triangles alone, numbered 0..L-1 (the kernels' arrays are then that short)
    tris = np.ascontiguousarray(tri_pos.reshape(-1, 3)[live_ids].reshape(-1), dtype=np.int64)
    ref = np.ascontiguousarray(ref[live_ids])
    kept = np.zeros(n, dtype=np.bool_)
    kept[tris] = True
    # the samples: input vertices and centroids (every one when few, else evenly spaced ones)
    budget = max(SAMPLES, SAMPLES_PER_VERTEX * int(kept.sum()))
    points, normals, weights, start, home = _samples(pos_in, tri_in, alive_in, np.int64(budget))
    if len(points) == 0:
        return 0
    nearest_kept = _nearest_kept(tri_in, alive_in, kept)
    vfirst, vcount, corners = _fans(tris, n)
    x0 = pos.copy()
    free = kept & ~fixed
    area = _vertex_areas(pos, tris, n)
    reach = _plane_distances(q, pos) * GROWTH + REACH
    # a centroid's search starts at its own input triangle, where that lives on (its number among the
    # simplified triangles)
    at = np.minimum(np.searchsorted(live_ids, home), len(live_ids) - 1)
    ties = np.where((home >= 0) & (live_ids[at] == home), at, -1)
    bary = np.zeros((len(points), 3))
    unknowns = _unknowns(x0, np.flatnonzero(kept), free, area * PULL)
    samples = (points, normals, weights, start)
    first_move = 0.0
    rounds = 0
    while rounds < ROUNDS:
        rounds += 1
        before = pos[kept]  # (a copy: a mask's rows)
        surface = (tris, _triangles(pos, tris), vfirst, vcount, corners)
        _tie(samples, nearest_kept, surface, ties, bary)
        _solve(pos, unknowns, samples, ties, bary, tris, CG_STEPS)
        _guard(pos, x0, tris, ref, flip_cos, reach, q)
        moved = float(np.sqrt(np.mean(np.sum((pos[kept] - before) ** 2, axis=1))))
        first_move = first_move or moved
        if moved <= STOP * first_move:
            break
    return rounds


@kernel
def _plane_distance(q, v, x, y, z):
    """The root-mean-square distance of (x, y, z) to vertex v's quadric planes (weighted by area)."""
    return np.sqrt(max(quadric_error(q, v, x, y, z), 0.0) / max(q[v, 10], 1e-300))


@kernel
def _plane_distances(q, pos):
    out = np.empty(pos.shape[0])
    for v in range(pos.shape[0]):
        out[v] = _plane_distance(q, v, pos[v, 0], pos[v, 1], pos[v, 2])
    return out


@kernel
def _samples(pos_in, tri_in, alive_in, budget):
    """(points, normals, weights, where each point's search starts: an input vertex; and for a
    centroid its input triangle, else -1) of the live input triangles' surface, about `budget` of
    them: the input's vertices first (a sharp detail is one), every `vertex_step`-th of those the live
    triangles use (weighted by a third of its triangles' area, its normal their area-weighted one),
    then every `step`-th live triangle's centroid (by its area) as far as the budget goes; the vertices
    and the centroids each weigh half the area (with no centroids, the vertices weigh all of it).

    Only the sampled vertices get a sum: the arrays over every input vertex and triangle this once
    made (their normals and areas: 43 MB on the 898,752-triangle mesh, pages new to the process) cost
    more than the arithmetic. Measured there at 2% (in-process, the kernel's own time, after a warm-up):
    48 ms before, 17 ms now; the outputs are the same to the bit."""
    n = pos_in.shape[0]
    used = np.zeros(n, dtype=np.bool_)
    live = np.int64(0)
    for t in range(alive_in.shape[0]):
        if alive_in[t] > 0:
            live += 1
            for k in range(3):
                used[tri_in[3 * t + k]] = True
    vertices = np.int64(0)
    for v in range(n):
        if used[v]:
            vertices += 1
    vertex_step = max(np.int64(1), (vertices + budget - 1) // budget)
    sampled = (vertices + vertex_step - 1) // vertex_step
    spare = budget - sampled
    step = max(np.int64(1), (live + spare - 1) // spare) if spare > 0 else np.int64(0)  # 0: no centroids
    share = 0.5 if step > 0 else 1.0
    count = sampled + ((live + step - 1) // step if step > 0 else 0)
    points = np.empty((count, 3))
    normals = np.zeros((count, 3))
    weights = np.zeros(count)
    start = np.empty(count, dtype=np.int64)
    home = np.full(count, -1, dtype=np.int64)
    slot = np.full(n, -1, dtype=np.int64)  # each sampled vertex's row
    i = 0
    seen = np.int64(0)
    for v in range(n):
        if used[v]:
            if seen % vertex_step == 0:
                slot[v] = i
                for k in range(3):
                    points[i, k] = pos_in[v, k]
                start[i] = v
                i += 1
            seen += 1
    j = np.int64(0)  # the live triangles counted so far
    for t in range(alive_in.shape[0]):
        if alive_in[t] <= 0:
            continue
        a, b, c = tri_in[3 * t], tri_in[3 * t + 1], tri_in[3 * t + 2]
        nx, ny, nz = _normal(pos_in, a, b, c)
        area = 0.5 * np.sqrt(nx * nx + ny * ny + nz * nz)
        for v in (a, b, c):
            r = slot[v]
            if r >= 0:
                normals[r, 0] += nx
                normals[r, 1] += ny
                normals[r, 2] += nz
                weights[r] += area / 3.0
        if step > 0 and j % step == 0:
            for k in range(3):
                points[i, k] = (pos_in[a, k] + pos_in[b, k] + pos_in[c, k]) / 3.0
            normals[i, 0], normals[i, 1], normals[i, 2] = nx, ny, nz
            weights[i] = area * step * 0.5
            start[i] = a
            home[i] = t
            i += 1
        j += 1
    for r in range(sampled):
        weights[r] = weights[r] * vertex_step * share
    return points, normals, weights, start, home


@kernel
def _nearest_kept(tri_in, alive_in, kept):
    """For every vertex, a kept vertex fewest edges of the live input triangles away (itself when
    kept): a search from all kept vertices at once; -1 where none is reachable. A vertex's neighbours
    are the other corners of its corners' triangles (`fill_corner_lists`), with no list of edges of
    their own: on the 898,752-triangle mesh its arrays take 23 MB, where the edge lists and search
    before took 58 MB."""
    n = kept.shape[0]
    first = np.empty(n, dtype=np.int64)
    count = np.empty(n, dtype=np.int32)
    corners = np.empty(tri_in.shape[0], dtype=np.int32)
    fill_corner_lists(tri_in, alive_in, first, count, corners)
    out = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for v in range(n):
        if kept[v]:
            out[v] = v
            queue[tail] = v
            tail += 1
    head = 0
    while head < tail:
        v = queue[head]
        head += 1
        for i in range(first[v], first[v] + count[v]):
            c = np.int64(corners[i])
            t3 = c - c % 3
            for u in (tri_in[t3 + (c + 1) % 3], tri_in[t3 + (c + 2) % 3]):
                if out[u] < 0:
                    out[u] = out[v]
                    queue[tail] = u
                    tail += 1
    return out


def _fans(tris: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each vertex's triangles: corners[vfirst[v]:vfirst[v] + vcount[v]] are triangle numbers (the
    collapses' corner lists, `topology.fill_corner_lists`, over the simplified triangles)."""
    vfirst = np.empty(n, dtype=np.int64)
    vcount = np.empty(n, dtype=np.int32)
    adj = np.empty(len(tris), dtype=np.int32)
    fill_corner_lists(tris.astype(np.int32), np.ones(len(tris) // 3, dtype=np.int8), vfirst, vcount, adj)
    return vfirst, vcount.astype(np.int64), (adj // 3).astype(np.int64)


@kernel
def _vertex_areas(pos, tri_pos, n):
    """A third of the area of each vertex's triangles."""
    out = np.zeros(n)
    for t in range(tri_pos.shape[0] // 3):
        a, b, c = tri_pos[3 * t], tri_pos[3 * t + 1], tri_pos[3 * t + 2]
        nx, ny, nz = _normal(pos, a, b, c)
        third = np.sqrt(nx * nx + ny * ny + nz * nz) / 6.0
        out[a] += third
        out[b] += third
        out[c] += third
    return out


@inline_kernel
def closest_weights(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """(squared distance, weight of b, weight of c) of the point of triangle abc nearest p (Ericson,
    Real-Time Collision Detection, 5.1.5); that point is a + v (b - a) + w (c - a)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    v = 0.0
    w = 0.0
    if d1 <= 0.0 and d2 <= 0.0:
        pass  # a
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - cx, py - cy, pz - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            v = 1.0  # b
        elif d6 >= 0.0 and d5 <= d6:
            w = 1.0  # c
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:
            v = d1 / (d1 - d3)  # edge ab
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:
            w = d2 / (d2 - d6)  # edge ac
        elif va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0 and (d4 - d3) + (d5 - d6) > 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))  # edge bc
            v = 1.0 - w
        else:
            denom = va + vb + vc
            if denom > 0.0:
                v = vb / denom
                w = vc / denom
    dx = ax + v * abx + w * acx - px
    dy = ay + v * aby + w * acy - py
    dz = az + v * abz + w * acz - pz
    return dx * dx + dy * dy + dz * dz, v, w


@kernel
def _triangles(pos, tri_pos):
    """Each triangle's corners (x y z of each, 9 numbers) and its (unnormalised) normal, side by side,
    so that a sample's search reads one row per triangle."""
    out = np.empty((tri_pos.shape[0] // 3, 12))
    for t in range(out.shape[0]):
        a, b, c = tri_pos[3 * t], tri_pos[3 * t + 1], tri_pos[3 * t + 2]
        for k in range(3):
            out[t, k] = pos[a, k]
            out[t, 3 + k] = pos[b, k]
            out[t, 6 + k] = pos[c, k]
        out[t, 9], out[t, 10], out[t, 11] = _normal(pos, a, b, c)
    return out


@inline_kernel
def _closest_row(px, py, pz, rows, t):
    return closest_weights(
        px, py, pz, rows[t, 0], rows[t, 1], rows[t, 2], rows[t, 3], rows[t, 4], rows[t, 5],
        rows[t, 6], rows[t, 7], rows[t, 8],
    )  # fmt: skip


@kernel
def _tie(samples, nearest_kept, surface, ties, bary):
    """Each sample's nearest simplified triangle facing its way, and that point's barycentric weights
    (ties[i] = -1 where none is found).

    - A sample tied before (the last round's triangle, or for a centroid the input triangle it came
      from, where that lives on) stays where its nearest point is inside that triangle.
    - Else the search looks at the triangles around the two corners of that triangle nearest the
      point (around its edge or corner where the point left it), or around the kept vertex nearest the
      sample's start vertex along the input's edges."""
    points, normals, _, start = samples
    tri_pos, rows, vfirst, vcount, corners = surface
    for i in range(points.shape[0]):
        t0 = ties[i]
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        skip = np.int64(-1)  # the corner of t0 left out of the search
        if t0 >= 0 and nx * rows[t0, 9] + ny * rows[t0, 10] + nz * rows[t0, 11] > 0.0:
            _, v, w = _closest_row(px, py, pz, rows, t0)
            if v > 0.0 and w > 0.0 and v + w < 1.0:
                bary[i, 0] = 1.0 - v - w
                bary[i, 1] = v
                bary[i, 2] = w
                continue
            u = 1.0 - v - w
            skip = 0 if u <= v and u <= w else (1 if v <= w else 2)
        r = nearest_kept[start[i]]
        if t0 < 0 and r < 0:
            continue
        best = np.inf
        found = np.int64(-1)
        fv = 0.0
        fw = 0.0
        around = t0  # the triangle whose corners' fans are searched (-1: the fan of r)
        for _ in range(WALK):  # walk on while the nearest point found lies on an edge or a corner
            last = found
            for k in range(3 if around >= 0 else 1):
                if k == skip:
                    continue
                u = tri_pos[3 * around + k] if around >= 0 else r
                if vcount[u] > MAX_FAN:
                    continue
                for j in range(vfirst[u], vfirst[u] + vcount[u]):
                    t = corners[j]
                    if nx * rows[t, 9] + ny * rows[t, 10] + nz * rows[t, 11] <= 0.0:
                        continue
                    d2, v, w = _closest_row(px, py, pz, rows, t)
                    if d2 < best:
                        best = d2
                        found = t
                        fv = v
                        fw = w
            if found < 0 or found == last or best == 0.0 or (fv > 0.0 and fw > 0.0 and fv + fw < 1.0):
                break
            around = found
            fu = 1.0 - fv - fw
            skip = 0 if fu <= fv and fu <= fw else (1 if fv <= fw else 2)
        ties[i] = found
        bary[i, 0] = 1.0 - fv - fw
        bary[i, 1] = fv
        bary[i, 2] = fw


@kernel
def _gather(samples, ties, bary, tri_pos, local, pull, free, x0, gram, rhs, diag):
    """The system, gathered per simplified triangle: gram[t] the 3x3 sum of w b b^T of the samples
    tied to t (a00 a11 a22 a01 a02 a12), rhs (K, 3) = B^T W p + pull x0 with the fixed vertices'
    share moved over, diag its diagonal (1 for fixed vertices). Per kept vertex: `local` numbers them."""
    points, _, weights, _ = samples
    gram[:] = 0.0
    for v in range(rhs.shape[0]):
        diag[v] = pull[v] if free[v] else 1.0
        for k in range(3):
            rhs[v, k] = pull[v] * x0[v, k] if free[v] else 0.0
    for i in range(ties.shape[0]):
        t = ties[i]
        if t < 0:
            continue
        s = weights[i]
        wa, wb, wc = bary[i, 0], bary[i, 1], bary[i, 2]
        gram[t, 0] += s * wa * wa
        gram[t, 1] += s * wb * wb
        gram[t, 2] += s * wc * wc
        gram[t, 3] += s * wa * wb
        gram[t, 4] += s * wa * wc
        gram[t, 5] += s * wb * wc
        a, b, c = local[tri_pos[3 * t]], local[tri_pos[3 * t + 1]], local[tri_pos[3 * t + 2]]
        for k in range(3):
            r = points[i, k]
            if not free[a]:
                r -= wa * x0[a, k]
            if not free[b]:
                r -= wb * x0[b, k]
            if not free[c]:
                r -= wc * x0[c, k]
            r *= s
            if free[a]:
                rhs[a, k] += wa * r
            if free[b]:
                rhs[b, k] += wb * r
            if free[c]:
                rhs[c, k] += wc * r
    for t in range(gram.shape[0]):
        if gram[t, 0] + gram[t, 1] + gram[t, 2] > 0.0:
            for k in range(3):
                v = local[tri_pos[3 * t + k]]
                if free[v]:
                    diag[v] += gram[t, k]


@kernel
def _apply(x, gram, ends, pull, free, out):
    """out = (B^T W B + diag(pull)) x over the free vertices, from the triangles' blocks (`_gather`);
    x is 0 at the fixed vertices (their share is in the right-hand side), and so is out."""
    for v in range(out.shape[0]):
        for k in range(3):
            out[v, k] = pull[v] * x[v, k]
    for t in range(gram.shape[0]):
        g00, g11, g22, g01, g02, g12 = gram[t, 0], gram[t, 1], gram[t, 2], gram[t, 3], gram[t, 4], gram[t, 5]
        a, b, c = ends[t, 0], ends[t, 1], ends[t, 2]
        for k in range(3):
            xa, xb, xc = x[a, k], x[b, k], x[c, k]
            out[a, k] += g00 * xa + g01 * xb + g02 * xc
            out[b, k] += g01 * xa + g11 * xb + g12 * xc
            out[c, k] += g02 * xa + g12 * xb + g22 * xc
    for v in range(out.shape[0]):
        if not free[v]:
            out[v, 0] = out[v, 1] = out[v, 2] = 0.0


def _unknowns(x0, kept, free, pull):
    """What every round's system shares, per kept vertex: (the kept vertices, each vertex's number
    among them or -1, which are free, their pulls, their places before the fit)."""
    local = np.full(len(x0), -1, dtype=np.int64)
    local[kept] = np.arange(len(kept))
    f = free[kept]
    w = np.where(f & (pull[kept] <= 0.0), 1e-12, pull[kept])  # a free vertex with no area still has a pull
    return kept, local, f, w, x0[kept]


def _solve(pos, unknowns, samples, ties, bary, tri_pos, steps):
    """Positions of the free vertices minimising the module's objective (Jacobi-preconditioned
    conjugate gradients from the current positions, the three axes at once, over the kept vertices
    only, `_unknowns`); fixed ones keep their places."""
    kept, local, f, w, x_start = unknowns
    if not f.any():
        return
    x = np.where(f[:, None], pos[kept], 0.0)  # (the fixed ones' share is moved into b)
    b = np.empty_like(x)
    diag = np.empty(len(x))
    gram = np.empty((len(tri_pos) // 3, 6))
    _gather(samples, ties, bary, tri_pos, local, w, f, x_start, gram, b, diag)
    tied = np.flatnonzero(gram[:, 0] + gram[:, 1] + gram[:, 2] > 0.0)  # the triangles with samples
    ends = np.ascontiguousarray(local[tri_pos.reshape(-1, 3)[tied]])
    _conjugate_gradients(x, b, 1.0 / diag, np.ascontiguousarray(gram[tied]), ends, w, f, np.int64(steps))
    # a move within REACH is rounding, not shape: it stays where it was (an exact result stays exact)
    still = np.einsum("ij,ij->i", x - x_start, x - x_start) <= REACH * REACH
    x[still] = x_start[still]
    pos[kept[f]] = x[f]


@kernel
def _conjugate_gradients(x, b, inverse, gram, ends, pull, free, steps):
    """`steps` of preconditioned conjugate gradients on (B^T W B + diag(pull)) x = b, per axis, from x."""
    n = x.shape[0]
    ax = np.empty_like(x)
    _apply(x, gram, ends, pull, free, ax)
    r = b - ax
    z = np.empty_like(x)
    for v in range(n):
        for k in range(3):
            z[v, k] = r[v, k] * inverse[v]
    p = z.copy()
    rz = np.zeros(3)
    for v in range(n):
        for k in range(3):
            rz[k] += r[v, k] * z[v, k]
    for _ in range(steps):
        _apply(p, gram, ends, pull, free, ax)
        pap = np.zeros(3)
        for v in range(n):
            for k in range(3):
                pap[k] += p[v, k] * ax[v, k]
        rz_new = np.zeros(3)
        for k in range(3):
            alpha = rz[k] / pap[k] if pap[k] > 0.0 else 0.0
            for v in range(n):
                x[v, k] += alpha * p[v, k]
                r[v, k] -= alpha * ax[v, k]
                z[v, k] = r[v, k] * inverse[v]
                rz_new[k] += r[v, k] * z[v, k]
        for k in range(3):
            beta = rz_new[k] / rz[k] if rz[k] > 0.0 else 0.0
            for v in range(n):
                p[v, k] = z[v, k] + beta * p[v, k]
            rz[k] = rz_new[k]


@kernel
def _guard(pos, x0, tri_pos, ref, flip_cos, reach, q):
    """Send back to x0 every vertex that went too far from its quadric's planes, then the vertices of
    every triangle that flipped, until none does (a triangle of x0 positions is the collapses' own)."""
    n = pos.shape[0]
    back = np.zeros(n, dtype=np.bool_)
    for v in range(n):
        moved = pos[v, 0] != x0[v, 0] or pos[v, 1] != x0[v, 1] or pos[v, 2] != x0[v, 2]
        if moved and not (_plane_distance(q, v, pos[v, 0], pos[v, 1], pos[v, 2]) <= reach[v]):
            back[v] = True
    changed = True
    while changed:
        changed = False
        for v in range(n):
            if back[v]:
                pos[v, 0] = x0[v, 0]
                pos[v, 1] = x0[v, 1]
                pos[v, 2] = x0[v, 2]
        for t in range(tri_pos.shape[0] // 3):
            a, b, c = tri_pos[3 * t], tri_pos[3 * t + 1], tri_pos[3 * t + 2]
            if back[a] and back[b] and back[c]:
                continue
            if _flipped(pos, x0, a, b, c, ref, t, flip_cos):
                for v in (a, b, c):
                    if not back[v] and (
                        pos[v, 0] != x0[v, 0] or pos[v, 1] != x0[v, 1] or pos[v, 2] != x0[v, 2]
                    ):
                        back[v] = True
                        changed = True


@inline_kernel
def _normal(p, a, b, c):
    ux, uy, uz = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
    vx, vy, vz = p[c, 0] - p[a, 0], p[c, 1] - p[a, 1], p[c, 2] - p[a, 2]
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx


@kernel
def _flipped(pos, x0, a, b, c, ref, t, flip_cos):
    """The collapses' flip test (collapse.flips) for the move from x0: turned by more than ~75 degrees,
    or facing away from the triangle's input orientation; or become a line."""
    nx, ny, nz = _normal(pos, a, b, c)
    mx, my, mz = _normal(x0, a, b, c)
    l1 = nx * nx + ny * ny + nz * nz
    l0 = mx * mx + my * my + mz * mz
    return not (
        l1 > 0.0
        and nx * mx + ny * my + nz * mz > flip_cos * np.sqrt(l0 * l1)
        and nx * ref[t, 0] + ny * ref[t, 1] + nz * ref[t, 2] > 0.0
    )
