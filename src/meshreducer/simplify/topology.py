"""Connectivity for edge-collapse simplification: corner lists and vertex kinds.

Two levels of vertices. A *wedge* is one Mesh vertex (a distinct position + normal + uv + skin links,
split further by material so that material borders behave like uv seams); a *position vertex* is a
distinct position, shared by the wedges of a seam. Topology (borders, the link condition, flips) is
judged on position vertices; attributes live on wedges.

Adjacency is a list of triangle corners per position vertex (corner c = 3 * triangle + k), each a slice
of one array: `adj[vfirst[v] : vfirst[v] + vcount[v]]`. The simplifier writes a merged list after all the
others and refills the array when it is full; corners of dead triangles are dropped lazily by whoever
walks a list.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit

# Vertex kinds decide which collapses are allowed (see collapse.collapse_rule); one row each:
MANIFOLD = 0  # interior of a disc, one wedge: moves freely
BORDER = 1  # on one open border (two border edges), one wedge: moves only along its border
SEAM = 2  # interior, two wedges and two seam edges: moves only along its seam, wedges in pairs
LOCKED = 3  # not a disc (non-manifold edges, bowties): never moves
COMPLEX = 4  # a disc whose wedges do not form a plain seam (seam ends and crossings, seams on a border):
#             moves only when the driver relaxes seams, onto a neighbour, its wedges mapped along the edge

OPEN_BORDER = 1
OPEN_SEAM = 2


@jit
def fill_corner_lists(tri_pos, tri_alive, vfirst, vcount, adj):
    """Every position vertex's live corners, in increasing corner order, one list after another from the
    start of `adj` (at least as long as tri_pos); returns where the lists end. Allocates nothing, so the
    simplifier's collapse loop can call it to make room."""
    for v in range(vcount.shape[0]):
        vcount[v] = 0
    for c in range(tri_pos.shape[0]):
        if tri_alive[c // 3]:
            vcount[tri_pos[c]] += 1
    total = 0
    for v in range(vcount.shape[0]):
        vfirst[v] = total
        total += vcount[v]
        vcount[v] = 0
    for c in range(tri_pos.shape[0]):
        if tri_alive[c // 3]:
            v = tri_pos[c]
            adj[vfirst[v] + vcount[v]] = c
            vcount[v] += 1
    return total


@jit
def _one_fan(after, d, links):
    """Whether the d triangles around a vertex form one fan, given `after[i]`, the triangle across the
    edge that leaves the vertex in triangle i (or -1), when no two triangles have the same one.

    Each triangle then has at most one triangle after it and one before it, so the triangles form
    chains and cycles: one fan is one cycle of all d (a closed fan, d links) or one chain (d - 1)."""
    if links == d:
        i = after[0]
        steps = 1
        while i != 0:
            i = after[i]
            steps += 1
        return steps == d
    if links != d - 1:
        return False
    i = d * (d - 1) // 2  # the chain starts at the one triangle that is after none: the missing index
    for j in range(d):
        if after[j] >= 0:
            i -= after[j]
    steps = 1
    while after[i] >= 0:
        i = after[i]
        steps += 1
    return steps == d


# above this many corners a vertex's edges are matched by sorting instead of comparing every pair: a
# polygon of 80,000 vertices that a reader fans around one of them took 20 s in the pairwise loop
SORTED_FROM = 48


@jit
def _edge_counts_sorted(nx, ny, d, forward, backs, back, behind, ahead):
    """For each of a vertex's d triangles i (edge v -> nx[i] forward, ny[i] -> v backward): how many
    triangles run v -> nx[i], how many run nx[i] -> v and the last of them, how many run v -> ny[i] and
    how many run ny[i] -> v; by two stable sorts and binary searches, O(d log d)."""
    order_x = np.argsort(nx[:d], kind="mergesort")
    order_y = np.argsort(ny[:d], kind="mergesort")
    sorted_x = nx[:d][order_x]
    sorted_y = ny[:d][order_y]
    for i in range(d):
        u = nx[i]
        w = ny[i]
        forward[i] = np.searchsorted(sorted_x, u, side="right") - np.searchsorted(sorted_x, u, side="left")
        hi = np.searchsorted(sorted_y, u, side="right")
        backs[i] = hi - np.searchsorted(sorted_y, u, side="left")
        back[i] = order_y[hi - 1] if backs[i] > 0 else -1  # stable: the last is the highest index
        behind[i] = np.searchsorted(sorted_x, w, side="right") - np.searchsorted(sorted_x, w, side="left")
        ahead[i] = np.searchsorted(sorted_y, w, side="right") - np.searchsorted(sorted_y, w, side="left")


@jit
def _distinct(values, d):
    """How many distinct values values[:d] holds."""
    if d <= SORTED_FROM:
        count = 1
        for i in range(1, d):
            new = True
            for j in range(i):
                if values[j] == values[i]:
                    new = False
                    break
            if new:
                count += 1
        return count
    ordered = np.sort(values[:d])
    count = 1
    for i in range(1, d):
        count += ordered[i] != ordered[i - 1]
    return count


@jit
def classify_vertices(tri_pos, tri_wedge, vfirst, count, adj, vertex_count):
    """Kind of every position vertex, and per corner what the edge corner -> next corner is.

    `open_edge[c]` is OPEN_BORDER for an edge with one triangle, OPEN_SEAM for one with two whose
    wedges differ at either end, 0 otherwise; open edges get edge quadrics. A vertex of one wedge whose
    only seams are ones that end at it (its neighbour's wedges differ across the edge, as around the
    pole of a sphere that has a uv of its own in every triangle) is MANIFOLD: it moves like one, onto
    the neighbour taking the wedge of one side there (collapse.evaluate_edge).
    """
    kind = np.full(vertex_count, LOCKED, dtype=np.int8)
    open_edge = np.zeros(tri_pos.shape[0], dtype=np.int8)
    maxdeg = 1
    for v in range(vertex_count):
        maxdeg = max(maxdeg, count[v])
    nx = np.empty(maxdeg, dtype=np.int64)
    ny = np.empty(maxdeg, dtype=np.int64)
    wv = np.empty(maxdeg, dtype=np.int64)
    wx = np.empty(maxdeg, dtype=np.int64)
    wy = np.empty(maxdeg, dtype=np.int64)
    cc = np.empty(maxdeg, dtype=np.int64)
    after = np.empty(maxdeg, dtype=np.int64)  # the triangle across the edge v -> nx, or -1
    # the sorted path's counts (see _edge_counts_sorted)
    s_forward = np.empty(maxdeg, dtype=np.int64)
    s_backs = np.empty(maxdeg, dtype=np.int64)
    s_back = np.empty(maxdeg, dtype=np.int64)
    s_behind = np.empty(maxdeg, dtype=np.int64)
    s_ahead = np.empty(maxdeg, dtype=np.int64)
    for v in range(vertex_count):
        # counters start as int64, not as the constant 0: numba would otherwise compile the helpers they
        # are passed to twice, once for a literal 0 (1-2 s of a first run)
        d = np.int64(0)
        for i in range(vfirst[v], vfirst[v] + count[v]):
            c = adj[i]
            k = c % 3
            c1 = c + 1 if k < 2 else c - 2
            c2 = c - 1 if k > 0 else c + 2
            nx[d] = tri_pos[c1]
            ny[d] = tri_pos[c2]
            wv[d] = tri_wedge[c]
            wx[d] = tri_wedge[c1]
            wy[d] = tri_wedge[c2]
            cc[d] = c
            after[d] = -1
            d += 1
        if d == 0:
            continue
        sorted_path = d > SORTED_FROM
        if sorted_path:
            _edge_counts_sorted(nx, ny, d, s_forward, s_backs, s_back, s_behind, s_ahead)
        bad = False
        borders = 0
        seams = 0
        links = np.int64(0)
        for i in range(d):
            u = nx[i]  # edge v -> u, forward in triangle i
            w = ny[i]  # edge w -> v, backward in triangle i
            if sorted_path:
                forward = s_forward[i]
                backs = s_backs[i]
                back = s_back[i]
                behind = s_behind[i]
            else:
                forward = 0  # triangles with v -> u
                back = -1  # the last with u -> v
                backs = 0
                behind = 0  # triangles with v -> w
                # counted without branches: the matches come in no pattern the processor could predict
                for j in range(d):
                    forward += nx[j] == u
                    is_back = ny[j] == u
                    backs += is_back
                    back = j if is_back else back
                    behind += nx[j] == w
            if forward > 1 or backs > 1:
                bad = True  # three triangles on one edge, or two with the same orientation
            elif backs == 0:
                borders += 1
                open_edge[cc[i]] = OPEN_BORDER
            else:
                if back != i:  # (a triangle across its own edge would be no link, as in a union-find)
                    after[i] = back
                    links += 1
                if wv[i] != wv[back] or wx[i] != wy[back]:
                    seams += 1
                    open_edge[cc[i]] = OPEN_SEAM
            if behind == 0:  # an edge w -> v that no triangle of v runs forward: a border seen from behind
                borders += 1
                if sorted_path:
                    ahead = s_ahead[i]
                else:
                    ahead = 0
                    for j in range(d):
                        ahead += ny[j] == w
                if ahead > 1:
                    bad = True
        if bad:
            continue
        if not _one_fan(after, d, links):
            continue  # two fans meet at one point (a bowtie)
        wedges = _distinct(wv, d)
        if wedges == 1 and borders == 0:
            kind[v] = MANIFOLD  # with the seams that end here (seams > 0), if any
        elif wedges == 1 and seams == 0 and borders == 2:
            kind[v] = BORDER
        elif wedges == 2 and seams == 2 and borders == 0:
            kind[v] = SEAM
        elif borders <= 2:
            kind[v] = COMPLEX
    return kind, open_edge


@jit
def find_root(parent, i):
    """The root of i in the union-find forest `parent`, halving the path on the way."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@jit
def split_sheets(tri_pos, tri_wedge, vfirst, count, adj, vertex_count, wedge_count):
    """Non-manifold vertices split into one vertex per manifold sheet: around each vertex, two of its
    triangles belong to one sheet when they share an edge that exactly those two have, in opposite
    directions; every further sheet at a vertex gets a new vertex (and its own copies of the wedges it
    uses), so that edges of three or more triangles, same-direction pairs and bowties become borders
    of separate sheets that each simplify as a manifold.

    Returns (tri_pos, tri_wedge, vertex_parent, wedge_parent): the corners renumbered, and for every
    vertex and wedge the one it was copied from (itself for the old ones)."""
    new_pos = tri_pos.copy()
    new_wedge = tri_wedge.copy()
    maxdeg = 1
    for v in range(vertex_count):
        maxdeg = max(maxdeg, count[v])
    nx = np.empty(maxdeg, dtype=np.int64)
    ny = np.empty(maxdeg, dtype=np.int64)
    parent = np.empty(maxdeg, dtype=np.int64)
    sheet = np.empty(maxdeg, dtype=np.int64)
    s_forward = np.empty(maxdeg, dtype=np.int64)
    s_backs = np.empty(maxdeg, dtype=np.int64)
    s_back = np.empty(maxdeg, dtype=np.int64)
    s_behind = np.empty(maxdeg, dtype=np.int64)
    s_ahead = np.empty(maxdeg, dtype=np.int64)
    local_w = np.empty(maxdeg, dtype=np.int64)  # (old wedge, sheet) -> new wedge, for one vertex
    local_s = np.empty(maxdeg, dtype=np.int64)
    local_n = np.empty(maxdeg, dtype=np.int64)
    vertex_parent = np.empty(vertex_count + tri_pos.shape[0], dtype=np.int64)
    wedge_parent = np.empty(wedge_count + tri_pos.shape[0], dtype=np.int64)
    for v in range(vertex_count):
        vertex_parent[v] = v
    for w in range(wedge_count):
        wedge_parent[w] = w
    vertices = vertex_count
    wedges = wedge_count
    for v in range(vertex_count):
        d = count[v]
        base = vfirst[v]
        for i in range(d):
            c = adj[base + i]
            k = c % 3
            nx[i] = tri_pos[c + 1 if k < 2 else c - 2]
            ny[i] = tri_pos[c - 1 if k > 0 else c + 2]
            parent[i] = i
        _edge_counts_sorted(nx, ny, d, s_forward, s_backs, s_back, s_behind, s_ahead)
        for i in range(d):
            if s_forward[i] == 1 and s_backs[i] == 1:
                j = s_back[i]
                # the edge v - nx[i] has these two triangles only if no third runs either way
                a = find_root(parent, i)
                b = find_root(parent, j)
                if a != b:
                    parent[max(a, b)] = min(a, b)
        sheets = 0
        for i in range(d):
            r = find_root(parent, i)
            if r == i:
                sheet[i] = sheets
                sheets += 1
        if sheets <= 1:
            continue
        for i in range(d):
            sheet[i] = sheet[find_root(parent, i)]
        first_new = vertices
        for _ in range(1, sheets):
            vertex_parent[vertices] = v
            vertices += 1
        m = 0
        for i in range(d):
            c = adj[base + i]
            if sheet[i] == 0:
                continue
            new_pos[c] = first_new + sheet[i] - 1
            w = tri_wedge[c]
            found = -1
            for j in range(m):
                if local_w[j] == w and local_s[j] == sheet[i]:
                    found = local_n[j]
                    break
            if found < 0:
                found = wedges
                wedge_parent[wedges] = wedge_parent[w]
                wedges += 1
                local_w[m] = w
                local_s[m] = sheet[i]
                local_n[m] = found
                m += 1
            new_wedge[c] = found
    return new_pos, new_wedge, vertex_parent[:vertices].copy(), wedge_parent[:wedges].copy()


@jit
def pair_back_to_back(tri, parity_key, parity):
    """Back-to-back pairs among triangles over welded vertices `tri` (M, 3): triangles with the same
    three vertices in opposite orientation. `parity_key` is each triangle's sorted corner triple as one
    key, `parity` its orientation (0 or 1) relative to the sorted order. Returns, per triangle, its
    partner or -1; each triangle in at most one pair."""
    m = tri.shape[0]
    order = np.argsort(parity_key, kind="mergesort")
    partner = np.full(m, -1, dtype=np.int64)
    i = 0
    while i < m:
        j = i
        while j < m and parity_key[order[j]] == parity_key[order[i]]:
            j += 1
        # the run i..j-1 shares one vertex triple: pair the k-th of one orientation with the k-th of the other
        a = i
        b = i
        while True:
            while a < j and (parity[order[a]] != 0 or partner[order[a]] >= 0):
                a += 1
            while b < j and (parity[order[b]] != 1 or partner[order[b]] >= 0):
                b += 1
            if a >= j or b >= j:
                break
            partner[order[a]] = order[b]
            partner[order[b]] = order[a]
        i = j
    return partner


@jit
def orient_pairs(tri, partner, single_front):
    """Which triangle of each back-to-back pair faces front, so that the fronts and the one-sided
    triangles form consistently oriented sheets: across an edge of exactly two such faces, they must
    run it in opposite directions. Breadth first from the one-sided triangles (whose orientation is
    given), then from the first pair of each sheet left. `single_front[t]`: t has no partner.
    Returns front[t] (True for the triangle of its pair that is kept, and for one-sided ones)."""
    m = tri.shape[0]
    # faces: one-sided triangles and, per pair, its lower-numbered triangle (flip[f] says use the other)
    face_of = np.full(m, -1, dtype=np.int64)
    faces = 0
    rep = np.empty(m, dtype=np.int64)
    for t in range(m):
        if partner[t] < 0 or partner[t] > t:
            face_of[t] = faces
            rep[faces] = t
            faces += 1
    for t in range(m):
        if partner[t] >= 0 and partner[t] < t:
            face_of[t] = face_of[partner[t]]
    # undirected edges of the faces, sorted, to find each edge's faces
    e_key = np.empty(3 * faces, dtype=np.int64)
    e_face = np.empty(3 * faces, dtype=np.int64)
    e_dir = np.empty(3 * faces, dtype=np.int64)
    n = 0
    for t in range(m):
        if tri[t, 0] > n:
            n = tri[t, 0]
        if tri[t, 1] > n:
            n = tri[t, 1]
        if tri[t, 2] > n:
            n = tri[t, 2]
    n += 1
    for f in range(faces):
        t = rep[f]
        for k in range(3):
            a = tri[t, k]
            b = tri[t, (k + 1) % 3]
            e_key[3 * f + k] = min(a, b) * n + max(a, b)
            e_face[3 * f + k] = f
            e_dir[3 * f + k] = 1 if a < b else -1
    order = np.argsort(e_key, kind="mergesort")
    # for each edge slot, the other face across it when the edge has exactly two faces
    across = np.full(3 * faces, -1, dtype=np.int64)
    i = 0
    while i < 3 * faces:
        j = i
        while j < 3 * faces and e_key[order[j]] == e_key[order[i]]:
            j += 1
        if j - i == 2:
            across[order[i]] = order[i + 1]
            across[order[i + 1]] = order[i]
        i = j
    sign = np.zeros(faces, dtype=np.int64)  # +1: as rep[f] runs, -1: reversed, 0: not reached
    queue = np.empty(faces, dtype=np.int64)
    head = 0
    tail = 0
    for f in range(faces):
        if single_front[rep[f]]:
            sign[f] = 1
            queue[tail] = f
            tail += 1
    start = 0
    while True:
        while head < tail:
            f = queue[head]
            head += 1
            for k in range(3):
                slot = 3 * f + k
                o = across[slot]
                if o < 0:
                    continue
                g = e_face[o]
                if sign[g] != 0:
                    continue
                # opposite directions: dir_f * sign_f = -dir_g * sign_g
                sign[g] = -e_dir[slot] * sign[f] * e_dir[o]
                queue[tail] = g
                tail += 1
        while start < faces and sign[start] != 0:
            start += 1
        if start >= faces:
            break
        sign[start] = 1
        queue[tail] = start
        tail += 1
    front = np.zeros(m, dtype=np.bool_)
    for f in range(faces):
        t = rep[f]
        if sign[f] > 0:
            front[t] = True
        else:
            front[partner[t]] = True
    return front
