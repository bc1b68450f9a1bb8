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


@jit
def classify_vertices(tri_pos, tri_wedge, vfirst, count, adj, vertex_count):
    """Kind of every position vertex, and per corner what the edge corner -> next corner is.

    `open_edge[c]` is OPEN_BORDER for an edge with one triangle, OPEN_SEAM for one with two whose
    wedges differ at either end, 0 otherwise; open edges get edge quadrics.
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
    for v in range(vertex_count):
        d = 0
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
        bad = False
        borders = 0
        seams = 0
        links = 0
        for i in range(d):
            u = nx[i]  # edge v -> u, forward in triangle i
            w = ny[i]  # edge w -> v, backward in triangle i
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
                ahead = 0
                for j in range(d):
                    ahead += ny[j] == w
                if ahead > 1:
                    bad = True
        if bad:
            continue
        if not _one_fan(after, d, links):
            continue  # two fans meet at one point (a bowtie)
        wedges = 1
        for i in range(1, d):
            new = True
            for j in range(i):
                if wv[j] == wv[i]:
                    new = False
                    break
            if new:
                wedges += 1
        if wedges == 1 and seams == 0 and borders == 0:
            kind[v] = MANIFOLD
        elif wedges == 1 and seams == 0 and borders == 2:
            kind[v] = BORDER
        elif wedges == 2 and seams == 2 and borders == 0:
            kind[v] = SEAM
        elif borders <= 2:
            kind[v] = COMPLEX
    return kind, open_edge
