"""One edge collapse: which collapses the vertex kinds allow, where the survivor goes, the guards, the deed.

- Garland, Heckbert 1997 (see quadrics.py): the collapse of edge s-d moves s into d and places d where
  Qs + Qd is least;
- Tamal K. Dey, Herbert Edelsbrunner, Sumanta Guha, Dmitry V. Nekhayev. Topology preserving edge
  contraction. 1999: the link condition, link(s) & link(d) = link(s-d), keeps the surface a manifold of
  the same topology;
- meshoptimizer's simplifier (Arseny Kapoulkine): the vertex kinds and the table of which kind may move
  onto which, seams as wedge pairs that move together, the ~75 degree flip test.

The kernels take their arrays in named groups (tuples, unpacked at the top of each kernel):
  mesh       = (pos, tri_pos, tri_wedge, tri_alive, ref, tri_mat, mat_live)  positions of the position
               vertices, each corner's position vertex and wedge, which triangles live (0: dead, else
               how many output triangles it stands for: 2 for a back-to-back pair kept as one), each
               triangle's input normal, its material, and how many live triangles each material has
  adjacency  = (vfirst, vcount, adj)  each position vertex's corners: adj[vfirst[v] : vfirst[v] + vcount[v]]
  quadrics   = (q, aq, att, scale, use_attr, normalize, skin)  see quadrics.py; skin = (pose rows,
               link_ids, link_w): the poses' bone matrices and the wedges' links (_skin_cost)
  vertices   = (kind, flags, stamp)  kind (topology.py), FLAGS below, and a stamp that rises with each
               change of the vertex (-1: gone), by which stale candidates are recognised
  links      = (link_ids, link_w)  each wedge's skin links (bone ids and weights)
  scratch    = (acc, new_ids, new_w, around)  one thread's scratch space
and `st`, the collapse state: an int64 array whose slots `State` names.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from .._jit import inline_kernel, jit, kernel, loop_kernel
from .quadrics import QN, REGULARIZE, attribute_error, edge_cost, quadric_error, reduce_pair, solve
from .topology import BORDER, COMPLEX, LOCKED, MANIFOLD, OPEN_BORDER, SEAM, fill_corner_lists, find_root
from .weights import blend_coefficients, blend_links, same_links, skin_shift

FLIP_COS = 0.25  # a triangle whose normal turns by more than ~75 degrees counts as flipped
# a collapse at a vertex with more corners than this (dead ones included) waits: its lists, guards and
# rewrites cost time in proportion, and one vertex of a huge fan would make every step around it slow
MAX_CORNERS = 512

# Relaxation levels (st[State.RELAXED]), taken in turn while the target is out of reach:
STRICT = 0  # seams and material borders hold (strict_rule)
COMPLEX_FREE = 1  # seam ends and crossings (COMPLEX) move onto a neighbour whose wedges take theirs
FREE = 2  # any vertex may leave its seam or cross uv islands
FREE_MATERIALS = 3  # and cross material borders

# Flags per position vertex (vertex_flags):
ON_BORDER = 1  # an end of an open border edge
MATERIAL_BORDER = 2  # triangles of two materials meet here
# set on every vertex for placement="vertex": a collapse keeps one end's position and attributes, so every
# output vertex is an input vertex (what Source's studiomdl needs to match LOD vertices to LOD0's)
KEEP_POSITION = 4


@enum.unique
class State(enum.IntEnum):
    """The slots of `st`, the collapse loop's int64 state (each thread of a two-thread pass has a copy)."""

    CANDIDATES = 0  # candidates ranked (the passes) or in the heap
    POOL = 1  # candidate entries in use (the heap's pool; popped ones stay until it is re-ranked)
    LIVE = 2  # live triangles
    DONE = 3  # collapses done
    REJ_FLIP = 4  # candidates refused because a triangle would flip,
    REJ_LINK = 5  # ... because of the link condition,
    REJ_ERROR = 6  # ... because their error is above max_error,
    REJ_RULE = 7  # ... because the vertex kinds or wedges forbid them
    SINCE = 8  # collapses since the last full ranking (heap)
    TAG = 9  # the last tag written into `mark`
    OVERFLOW = 10  # the candidate arrays were full: re-rank every edge
    PASS_REMOVED = 11  # triangles removed by the current pass
    RELAXED = 12  # the relaxation level (STRICT ...)
    ADJ_END = 13  # where the corner lists end in adj: a merged list is written there
    ADJ_LIMIT = 14  # how far this thread's lists may grow
    SPAN_LO = 15  # this thread's span of vertices: collapses only inside it
    SPAN_HI = 16
    DEFERRED = 17  # collapses left for a later pass (the span's list space used up, or out of the span)
    KEEP_PARTS = 18  # 1: no collapse removes the last triangles of a separate part or of a material
    REJ_PART = 19  # candidates refused because they would remove the last triangles of a part or material
    REJ_VALENCE = 20  # ... because an end has more than MAX_CORNERS corners


assert list(State) == list(range(len(State)))  # slots 0..n-1: st = np.zeros(len(State))


# ---------------------------------------------------------------- the rules


@kernel
def collapse_rule(ks, kd, nt, seam_edge, relaxed, fs):
    """May a vertex of kind ks (flags fs) move onto one of kind kd across an edge with nt triangles?"""
    if strict_rule(ks, kd, nt, seam_edge, relaxed):
        return True
    if relaxed < FREE or ks == LOCKED:
        return False
    if fs & ON_BORDER:  # off its border it would pinch the border: only along it
        return nt == 1
    # off its seam or across islands; material borders move only at the last level
    return nt == 2 and (relaxed >= FREE_MATERIALS or not fs & MATERIAL_BORDER)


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
        return relaxed >= COMPLEX_FREE
    return False  # LOCKED never moves


@kernel
def _vertex_flags_kernel(tri_pos, open_edge, materials, n):
    flags = np.zeros(n, dtype=np.int8)
    first = np.full(n, -1, dtype=np.int64)
    for c in range(tri_pos.shape[0]):
        v = tri_pos[c]
        if open_edge[c] == OPEN_BORDER:
            flags[v] |= ON_BORDER
            flags[tri_pos[3 * (c // 3) + (c % 3 + 1) % 3]] |= ON_BORDER
        m = materials[c // 3]
        if first[v] < 0:
            first[v] = m
        elif first[v] != m:
            flags[v] |= MATERIAL_BORDER
    return flags


def vertex_flags(tri_pos: np.ndarray, open_edge: np.ndarray, materials: np.ndarray, n: int) -> np.ndarray:
    """Per position vertex: ON_BORDER (an end of an open border edge), MATERIAL_BORDER (two materials meet)."""
    return _vertex_flags_kernel(tri_pos, open_edge, np.ascontiguousarray(materials, dtype=np.int64), n)


@kernel
def part_labels(tri_pos, tri_alive, n):
    """Per position vertex, the smallest vertex of its connected piece of live triangles (union-find)."""
    parent = np.arange(n)
    for t in range(tri_alive.shape[0]):
        if not tri_alive[t]:
            continue
        for k in range(1, 3):
            a = find_root(parent, tri_pos[3 * t])
            b = find_root(parent, tri_pos[3 * t + k])
            if a != b:
                parent[max(a, b)] = min(a, b)
    for v in range(n):
        parent[v] = find_root(parent, v)
    label = np.empty(tri_alive.shape[0], dtype=np.int64)
    for t in range(tri_alive.shape[0]):
        label[t] = parent[tri_pos[3 * t]]
    return label


def count_parts(tri_pos: np.ndarray, tri_alive: np.ndarray, n: int) -> int:
    """How many connected pieces the live triangles form."""
    alive = tri_alive != 0
    if not alive.any():
        return 0
    return len(np.unique(part_labels(tri_pos, tri_alive, n)[alive]))


def why_stuck(st: np.ndarray, error_limited: bool, parts: int) -> str:
    """The reason no collapse is possible, from the guards' counters of the last round (st) and the
    number of separate parts left."""
    if error_limited and st[State.REJ_ERROR] > 0:
        return "max error reached"
    if parts > 1 and st[State.LIVE] <= 4 * parts:
        return (
            f"no collapse possible: the model is {parts} separate parts and each keeps the few triangles"
            " that its shape needs (a closed part at least 4; allow_drop_parts, or --allow-drop-parts, lets"
            " the smallest go)"
        )
    blocked = {
        "it would remove the last triangles of a separate part or of a material (allow_drop_parts, or"
        " --allow-drop-parts, lets them go)": st[State.REJ_PART],
        f"an end has more than {MAX_CORNERS} triangles": st[State.REJ_VALENCE],
        "it would flip a triangle": st[State.REJ_FLIP],
        "the link condition forbids it (the mesh would pinch or close up)": st[State.REJ_LINK],
        "the edges left join vertices that may not move (uv seam or material ends and crossings, border"
        " corners, non-manifold spots)": st[State.REJ_RULE],
    }
    worst = max(blocked, key=lambda k: blocked[k])
    if blocked[worst] == 0:
        return "no collapse possible: no edges left"
    return f"no collapse possible: every remaining edge is blocked, mostly because {worst}"


# ---------------------------------------------------------------- the corner lists


@kernel
def _corner_of(tri_pos, t, v):
    if tri_pos[3 * t] == v:
        return 3 * t
    if tri_pos[3 * t + 1] == v:
        return 3 * t + 1
    return 3 * t + 2


@kernel
def edge_triangles(a, b, adjacency, tri_pos, tri_alive):
    """How many live triangles have edge a-b, and the first two of them."""
    vfirst, vcount, adj = adjacency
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


@inline_kernel
def prune(v, adjacency, tri_alive):
    """Drop the dead corners from v's list, in place: the apexes of collapsed edges collect them."""
    vfirst, vcount, adj = adjacency
    head = vfirst[v]
    n = 0
    for i in range(head, head + vcount[v]):
        c = adj[i]
        if tri_alive[c // 3]:
            adj[head + n] = c
            n += 1
    vcount[v] = n


# numba inlines this one itself: it returns a view, which a function without reference counting (as
# it would be, compiled for the collapse loop) cannot
@jit(error_model="numpy", inline="always")
def _gather(v, adjacency, tri_alive):
    """The live corners of v: its list, pruned, as a view."""
    vfirst, vcount, adj = adjacency
    prune(v, adjacency, tri_alive)
    return adj[vfirst[v] : vfirst[v] + vcount[v]]


@loop_kernel
def rebuild_adjacency(tri_pos, tri_alive, adjacency, st):
    """Refill the corner lists from the start of adj, dropping the space of old lists and dead corners."""
    vfirst, vcount, adj = adjacency
    st[State.ADJ_END] = fill_corner_lists(tri_pos, tri_alive, vfirst, vcount, adj)


# ---------------------------------------------------------------- evaluating a collapse


@inline_kernel
def rank_edge(a, b, mesh, adjacency, quadrics, vertices, acc, relaxed):
    """`evaluate_edge` for ranking: the edge's triangles still to be found, its wedges not wanted."""
    unknown = (np.int64(-1), np.int64(-1), np.int64(-1))
    return evaluate_edge(a, b, mesh, adjacency, quadrics, vertices, acc, np.bool_(False), relaxed, unknown)


# inlined into its callers: a call passing seventeen arrays cost more than the evaluation itself. Its
# callers pass `full` and `known` as a bool and int64s, not literals (see `_jit`), so that it is
# compiled once; LLVM still folds the constants of each call once it is inlined.
@inline_kernel
def evaluate_edge(a, b, mesh, adjacency, quadrics, vertices, acc, full, relaxed, known):
    """The best allowed collapse of edge a-b; `full` also finds the edge's triangles and wedges.

    `known`: (nt, t0, t1) when the caller has found the edge's triangles already, else (-1, -1, -1).
    Returns (ok, cost, error, src, dst, x, y, z, u, nt, t0, t1, ws0, wd0, ws1, wd1): src moves into dst,
    both end at (x, y, z); attributes become lerp(src, dst, u); t0, t1 are the nt triangles on the edge;
    (ws0, wd0) and (ws1, wd1) the wedges of src and dst on t0 and t1.
    """
    pos, tri_pos, tri_wedge, tri_alive = mesh[0], mesh[1], mesh[2], mesh[3]
    vcount = adjacency[1]
    q, aq, att, scale, use_attr, _, skin = quadrics
    kind, flags, _ = vertices
    bad = (False, 0.0, 0.0, a, b, 0.0, 0.0, 0.0, 0.0, 0, -1, -1, -1, -1, -1, -1)
    ka = kind[a]
    kb = kind[b]
    nt = 0
    t0 = -1
    t1 = -1
    wa0 = wb0 = wa1 = wb1 = -1
    if not full and not use_attr and skin[0].shape[0] == 0 and (ka == MANIFOLD or kb == MANIFOLD):
        nt = 2  # a manifold vertex's edges are interior and no seam: ranking needs no more
    else:
        if known[0] >= 0:  # the caller has walked the corners already
            nt, t0, t1 = known
        else:
            nt, t0, t1 = edge_triangles(a, b, adjacency, tri_pos, tri_alive)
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
    if split_a != split_b and relaxed < FREE:
        # a seam that ends on this edge (at the end whose wedges do not differ): that end may move onto
        # the other if it has one wedge and moves freely, its corners taking the wedge of one side there
        # (the cheaper in attributes); the seam's end then moves to the next vertex. Moving the other end
        # would tear or close the seam.
        if nt != 2:
            return bad
        if split_b and ka == MANIFOLD:
            s, d, ws0, wd0, wd1 = a, b, wa0, wb0, wb1
        elif split_a and kb == MANIFOLD:
            s, d, ws0, wd0, wd1 = b, a, wb0, wa0, wa1
        else:
            return bad
        x, y, z = pos[d, 0], pos[d, 1], pos[d, 2]
        if use_attr and attribute_error(aq, att, scale, ws0, wd1, 1.0, x, y, z) < attribute_error(
            aq, att, scale, ws0, wd0, 1.0, x, y, z
        ):
            wd0, wd1 = wd1, wd0
        return _costed(
            quadrics, s, d, x, y, z, np.float64(1.0), nt, t0, t1, (ws0, wd0, ws0, wd1, np.int64(1)), acc
        )
    seam_edge = split_a or split_b
    ab = collapse_rule(ka, kb, nt, seam_edge, relaxed, flags[a])
    ba = collapse_rule(kb, ka, nt, seam_edge, relaxed, flags[b])
    if not ab and not ba:
        return bad
    # the result may go where the quadric says
    optimal = (
        not (flags[a] | flags[b]) & KEEP_POSITION
        and ka == kb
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
        at_b = quadric_error(q, a, bx, by, bz) + quadric_error(q, b, bx, by, bz)
        at_a = quadric_error(q, a, ax, ay, az) + quadric_error(q, b, ax, ay, az)
        flip = at_a < at_b
    if flip:
        s, d = b, a
        ws0, wd0, ws1, wd1 = wb0, wa0, wb1, wa1
    else:
        s, d = a, b
        ws0, wd0, ws1, wd1 = wa0, wb0, wa1, wb1
    npairs = 2 if split_a and split_b else 1
    pairs = (ws0, wd0, ws1, wd1, npairs)
    sx, sy, sz = pos[s, 0], pos[s, 1], pos[s, 2]
    dx, dy, dz = pos[d, 0], pos[d, 1], pos[d, 2]
    ex, ey, ez = dx - sx, dy - sy, dz - sz
    len2 = ex * ex + ey * ey + ez * ez
    x, y, z, u = dx, dy, dz, 1.0
    solved = False
    if optimal and ka != MANIFOLD:  # border and seam vertices slide along their line only
        e0 = edge_cost(quadrics, s, d, pairs, 0.0, sx, sy, sz)
        e1 = edge_cost(quadrics, s, d, pairs, 1.0, dx, dy, dz)
        mx, my, mz = 0.5 * (sx + dx), 0.5 * (sy + dy), 0.5 * (sz + dz)
        em = edge_cost(quadrics, s, d, pairs, 0.5, mx, my, mz)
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
            reduce_pair(aq, scale, ws0, wd0, m, acc)
            if npairs == 2:
                reduce_pair(aq, scale, ws1, wd1, m, acc)
        mx, my, mz = 0.5 * (sx + dx), 0.5 * (sy + dy), 0.5 * (sz + dz)
        found, px, py, pz = solve(acc, 0.0, mx, my, mz)
        if not found:  # some directions are free (flat or cylindrical): take the point nearest the middle
            found, px, py, pz = solve(acc, REGULARIZE * (q[s, 10] + q[d, 10]), mx, my, mz)
        if found:
            ox, oy, oz = px - mx, py - my, pz - mz
            if ox * ox + oy * oy + oz * oz <= len2:  # stays in the edge's neighbourhood
                x, y, z = px, py, pz
                u = ((px - sx) * ex + (py - sy) * ey + (pz - sz) * ez) / len2 if len2 > 0.0 else 0.5
                u = min(max(u, 0.0), 1.0)
                solved = True
        if not solved:  # the better of the endpoints and the midpoint
            best = edge_cost(quadrics, s, d, pairs, 1.0, dx, dy, dz)
            e_s = edge_cost(quadrics, s, d, pairs, 0.0, sx, sy, sz)
            if e_s < best:
                best = e_s
                x, y, z, u = sx, sy, sz, 0.0
            e_m = edge_cost(quadrics, s, d, pairs, 0.5, mx, my, mz)
            if e_m < best:
                x, y, z, u = mx, my, mz, 0.5
    return _costed(quadrics, s, d, x, y, z, u, nt, t0, t1, pairs, acc)


@inline_kernel
def _costed(quadrics, s, d, x, y, z, u, nt, t0, t1, pairs, acc):
    """evaluate_edge's answer for the collapse of s into d at (x, y, z), attributes at u: its cost and
    error (the RMS distance to the planes of both quadrics, and in the poses what a change of skin
    moves, _skin_cost)."""
    q, aq, att, scale, use_attr, normalize, skin = quadrics
    ws0, wd0, ws1, wd1, npairs = pairs
    area = q[s, 10] + q[d, 10]
    geometric = quadric_error(q, s, x, y, z) + quadric_error(q, d, x, y, z)
    geometric += _skin_cost(q, skin, s, d, ws0, wd0, u, x, y, z, acc)
    cost = geometric
    if use_attr:
        cost += attribute_error(aq, att, scale, ws0, wd0, u, x, y, z)
        if npairs == 2:
            cost += attribute_error(aq, att, scale, ws1, wd1, u, x, y, z)
    error = math.sqrt(max(geometric, 0.0) / area) if area > 0.0 else 0.0
    if normalize and area > 0.0:
        cost /= area
    cost = max(cost, 0.0)
    return (True, cost, error, s, d, x, y, z, u, nt, t0, t1, ws0, wd0, ws1, wd1)


@inline_kernel
def _skin_cost(q, skin, s, d, ws, wd, u, x, y, z, acc):
    """In the poses, what the collapse costs by changing skins: the merged vertex follows
    blend_links(s's, d's, u), while the pose quadrics of each end (pose_quadrics.py) place its part of
    the surface by that end's own skin. Per end and pose, its quadric at the point the new skin puts
    the vertex (turned back into the end's bind space), over its quadric where its own skin would, as
    the mean over the bind pose (no change) and the poses, as those quadrics count; never less than 0.
    Without this, the last vertex of one bone's region merged into a neighbour of another bone cost
    only its bind-pose error (the goblin's back at 460 triangles: 9.75% of the diagonal away in the
    death pose of frames 670-799)."""
    rows, link_ids, link_w = skin
    poses = rows.shape[0]
    if poses == 0 or ws < 0 or wd < 0:
        return 0.0
    ids_s, w_s, ids_d, w_d = link_ids[ws], link_w[ws], link_ids[wd], link_w[wd]
    if same_links(ids_s, w_s, ids_d, w_d):
        return 0.0  # one skin: the blend is the same
    buf = acc[9:]
    moved = 0.0
    for end in range(2):
        v = s if end == 0 else d
        if end == 0:
            blend_coefficients(ids_s, w_s, ids_s, w_s, ids_d, w_d, u, buf)
        else:
            blend_coefficients(ids_d, w_d, ids_s, w_s, ids_d, w_d, u, buf)
        here = quadric_error(q, v, x, y, z)
        extra = 0.0
        for p in range(poses):
            dx, dy, dz = skin_shift(rows, p, ids_s, ids_d, buf, x, y, z)
            extra += quadric_error(q, v, x + dx, y + dy, z + dz) - here
        moved += max(extra, 0.0)
    return moved / (poses + 1)


# ---------------------------------------------------------------- the guards


@inline_kernel
def _has_triangle_in(buf, c1, c2, tri_pos):
    for i in range(buf.shape[0]):
        t = buf[i] // 3
        i0, i1, i2 = tri_pos[3 * t], tri_pos[3 * t + 1], tri_pos[3 * t + 2]
        if (i0 == c1 or i1 == c1 or i2 == c1) and (i0 == c2 or i1 == c2 or i2 == c2):
            return True
    return False


@inline_kernel
def link_condition(s, d, nt, t0, t1, bs, bd, tri_pos, around):
    """Link(s) and link(d) meet exactly in link(s-d): the nt apexes of the edge's triangles, no edge.

    bs, bd: the live corners of s and d. By direct comparison: the neighbours of s (outside the edge's
    triangles) go into the small `around`, and no vertex of d's other triangles may be one of them.
    Marking them in vertex-sized arrays instead had cost two cache misses per neighbour."""
    c1 = tri_pos[3 * t0] + tri_pos[3 * t0 + 1] + tri_pos[3 * t0 + 2] - s - d
    c2 = c1
    if nt == 2:
        c2 = tri_pos[3 * t1] + tri_pos[3 * t1 + 1] + tri_pos[3 * t1 + 2] - s - d
        if c1 == c2:
            return False
    m = 0
    for i in range(bs.shape[0]):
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
    for i in range(bd.shape[0]):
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
    return not (nt == 2 and _has_triangle_in(bs, c1, c2, tri_pos) and _has_triangle_in(bd, c1, c2, tri_pos))


@inline_kernel
def flips(v, other, x, y, z, buf, pos, tri_pos, ref):
    """Would moving v to (x, y, z) turn a triangle of v (one without `other`; buf: v's live corners) by
    more than ~75 degrees, or against its input orientation `ref`?"""
    vx, vy, vz = pos[v, 0], pos[v, 1], pos[v, 2]
    for i in range(buf.shape[0]):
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
def _leaves_span(bufa, bufb, tri_pos, lo, hi):
    """Does a triangle of either corner list have a vertex outside lo..hi-1?"""
    for side in range(2):
        buf = bufa if side == 0 else bufb
        for i in range(buf.shape[0]):
            t = buf[i] // 3
            for k in range(3):
                v = tri_pos[3 * t + k]
                if v < lo or v >= hi:
                    return True
    return False


# ---------------------------------------------------------------- one collapse


@inline_kernel
def _last_of_material(t0, t1, nt, tri_mat, mat_live):
    """Would the collapse's dying triangles be the last live ones of their material?"""
    m0 = tri_mat[t0]
    if nt == 2 and tri_mat[t1] == m0:
        return mat_live[m0] <= 2
    return mat_live[m0] <= 1 or (nt == 2 and mat_live[tri_mat[t1]] <= 1)


@inline_kernel
def _only_edge_triangles(buf, t0, t1):
    for i in range(buf.shape[0]):
        t = buf[i] // 3
        if t != t0 and t != t1:
            return False
    return True


@inline_kernel
def _last_of_part(s, d, nt, t0, t1, bs, bd, mesh, adjacency):
    """Would the collapse remove every triangle of its connected piece (an open piece down to its
    last triangle, or a pair)? Only when neither end has a triangle beyond the edge's are the apexes'
    lists read, up to their first other live triangle."""
    if not (_only_edge_triangles(bs, t0, t1) and _only_edge_triangles(bd, t0, t1)):
        return False
    tri_pos, tri_alive = mesh[1], mesh[3]
    vfirst, vcount, adj = adjacency
    for side in range(nt):
        t = t0 if side == 0 else t1
        apex = tri_pos[3 * t] + tri_pos[3 * t + 1] + tri_pos[3 * t + 2] - s - d
        for i in range(vfirst[apex], vfirst[apex] + vcount[apex]):
            o = adj[i] // 3
            if tri_alive[o] and o != t0 and o != t1:
                return False
    return True


@inline_kernel
def try_collapse(a, b, mesh, adjacency, quadrics, vertices, links, st, sf, max_error, scratch):
    """Collapse edge a-b if every guard allows it; returns the surviving vertex, or -1.

    The guards in turn: room for the merged corner list, this thread's span, the vertex kinds (in
    evaluate_edge), max_error, wedge partners, the link condition, flips. The two corner lists are pruned
    once each; every guard reads those. sf[0]: the largest error of a collapse done."""
    pos, tri_pos, tri_wedge, tri_alive, ref, tri_mat, mat_live = mesh
    vfirst, vcount, _ = adjacency
    kind = vertices[0]
    acc = scratch[0]
    lo = st[State.SPAN_LO]
    hi = st[State.SPAN_HI]
    beside = lo > 0 or hi < vfirst.shape[0]  # another thread works beside this one, in another span
    if vcount[a] > MAX_CORNERS or vcount[b] > MAX_CORNERS:
        st[State.REJ_VALENCE] += 1  # (before any list is walked: that is what would cost)
        return -1
    if st[State.ADJ_END] + vcount[a] + vcount[b] > st[State.ADJ_LIMIT]:
        if beside:
            st[State.DEFERRED] += (
                1  # the span's share of the free list space is used up: a later pass does it
            )
            return -1
        rebuild_adjacency(tri_pos, tri_alive, adjacency, st)  # room for the merged list
    bufa = _gather(a, adjacency, tri_alive)
    bufb = _gather(b, adjacency, tri_alive)
    if beside and _leaves_span(bufa, bufb, tri_pos, lo, hi):
        st[State.DEFERRED] += 1  # the neighbourhood reaches the other span: a later pass does it
        return -1
    # int64 from the start, not literals (see `_jit`): evaluate_edge had been compiled for (0, -1, -1)
    # as well, 3 s of a first run
    nt = np.int64(0)
    t0 = np.int64(-1)
    t1 = np.int64(-1)
    for i in range(bufa.shape[0]):
        t = bufa[i] // 3
        if tri_pos[3 * t] == b or tri_pos[3 * t + 1] == b or tri_pos[3 * t + 2] == b:
            if nt == 0:
                t0 = t
            else:
                t1 = t
            nt += 1
    r = evaluate_edge(
        a, b, mesh, adjacency, quadrics, vertices, acc, np.bool_(True), st[State.RELAXED], (nt, t0, t1)
    )
    ok, _, error, s, d, x, y, z, _, nt, t0, t1, ws0, _, ws1, _ = r
    if not ok:
        st[State.REJ_RULE] += 1
        return -1
    if error > max_error:
        st[State.REJ_ERROR] += 1
        return -1
    bs, bd = (bufa, bufb) if s == a else (bufb, bufa)
    free = st[State.RELAXED] >= FREE
    single = kind[s] == MANIFOLD or kind[s] == BORDER  # one wedge: it maps whole
    if not free and not single:
        for i in range(bs.shape[0]):
            w = tri_wedge[bs[i]]
            if w != ws0 and w != ws1:
                st[State.REJ_RULE] += 1  # a wedge of s has no partner across the edge
                return -1
    if not link_condition(s, d, nt, t0, t1, bs, bd, tri_pos, scratch[3]):
        st[State.REJ_LINK] += 1
        return -1
    if st[State.KEEP_PARTS] and (
        _last_of_material(t0, t1, nt, tri_mat, mat_live)
        or _last_of_part(s, d, nt, t0, t1, bs, bd, mesh, adjacency)
    ):
        st[State.REJ_PART] += 1
        return -1
    moves_d = x != pos[d, 0] or y != pos[d, 1] or z != pos[d, 2]
    if flips(s, d, x, y, z, bs, pos, tri_pos, ref) or (
        moves_d and flips(d, s, x, y, z, bd, pos, tri_pos, ref)
    ):
        st[State.REJ_FLIP] += 1
        return -1
    _collapse(r, bs, bd, mesh, adjacency, quadrics, vertices, links, st, scratch)
    sf[0] = max(sf[0], error)
    return d


@inline_kernel
def _collapse(r, bs, bd, mesh, adjacency, quadrics, vertices, links, st, scratch):
    """Perform the collapse r (evaluate_edge's answer) that the guards allowed; bs, bd: the live corners
    of its source and its survivor. Wedges of s merge into their partners at d, the edge's triangles die,
    s's corners go to d, d moves and takes s's quadric."""
    pos, tri_pos, tri_wedge, tri_alive, _, tri_mat, mat_live = mesh
    vfirst, vcount, adj = adjacency
    q, aq, att, _, use_attr, _, _ = quadrics
    kind, flags, stamp = vertices
    link_ids, link_w = links
    _, new_ids, new_w, _ = scratch
    _, _, _, s, d, x, y, z, u, nt, t0, t1, ws0, wd0, ws1, wd1 = r
    free = st[State.RELAXED] >= FREE
    m = att.shape[1]
    k_links = link_ids.shape[1]
    npairs = 2 if ws0 != ws1 else 1
    if ws0 == ws1 and wd0 != wd1 and free:
        # s is one wedge where d has two (a seam ends at s), relaxed: s's corners keep their own uv at d
        npairs = 0
        ws0 = ws1 = -1
    # (not relaxed, such a collapse is evaluate_edge's seam-end rule: s's corners all take wd0)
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
    st[State.LIVE] -= tri_alive[t0]
    mat_live[tri_mat[t0]] -= 1
    tri_alive[t0] = 0
    if nt == 2:
        st[State.LIVE] -= tri_alive[t1]
        mat_live[tri_mat[t1]] -= 1
        tri_alive[t1] = 0
    kept_wedges = False
    for i in range(bs.shape[0]):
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
    first = st[State.ADJ_END]
    count = 0
    for i in range(bd.shape[0]):
        c = bd[i]
        if tri_alive[c // 3]:
            adj[first + count] = c
            count += 1
    for i in range(bs.shape[0]):
        c = bs[i]
        if tri_alive[c // 3]:
            adj[first + count] = c
            count += 1
    st[State.ADJ_END] = first + count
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
    st[State.DONE] += 1
    st[State.SINCE] += 1
