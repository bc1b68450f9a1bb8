"""Connectivity for edge-collapse simplification: welding, corner lists, vertex kinds.

Two levels of vertices. A *wedge* is one Mesh vertex (a distinct position + normal + uv + skin links,
split further by material so that material borders behave like uv seams); a *position vertex* is a
distinct position, shared by the wedges of a seam. Topology (borders, the link condition, flips) is
judged on position vertices; attributes live on wedges.

Adjacency is a linked list of triangle corners per position vertex (corner c = 3 * triangle + k):
`head[v]`, `tail[v]`, `next_corner[c]`. Merging two vertices splices two lists in O(1); corners of
dead triangles are unlinked lazily by whoever walks the list.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit

# Vertex kinds decide which collapses are allowed (see quadric.collapse_rule); one row each:
MANIFOLD = 0  # interior of a disc, one wedge: moves freely
BORDER = 1  # on one open border (two border edges), one wedge: moves only along its border
SEAM = 2  # interior, two wedges and two seam edges: moves only along its seam, wedges in pairs
LOCKED = 3  # not a disc (non-manifold edges, bowties): never moves
COMPLEX = 4  # a disc whose wedges do not form a plain seam (seam ends and crossings, seams on a border):
#             moves only when the driver relaxes seams, onto a neighbour, its wedges mapped along the edge

OPEN_BORDER = 1
OPEN_SEAM = 2


@jit
def build_corner_lists(tri_pos, vertex_count):
    """Per position vertex, the linked list of its triangle corners, in increasing corner order."""
    nc = tri_pos.shape[0]
    head = np.full(vertex_count, -1, dtype=np.int32)
    tail = np.full(vertex_count, -1, dtype=np.int32)
    nxt = np.full(nc, -1, dtype=np.int32)
    count = np.zeros(vertex_count, dtype=np.int32)
    for c in range(nc - 1, -1, -1):
        v = tri_pos[c]
        if head[v] < 0:
            tail[v] = c
        nxt[c] = head[v]
        head[v] = c
        count[v] += 1
    return head, tail, nxt, count


@jit
def _fan_root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@jit
def classify_vertices(tri_pos, tri_wedge, head, nxt, count, vertex_count):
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
    parent = np.empty(maxdeg, dtype=np.int64)
    for v in range(vertex_count):
        d = 0
        c = head[v]
        while c >= 0:
            t = c // 3
            k = c - 3 * t
            c1 = 3 * t + (k + 1) % 3
            c2 = 3 * t + (k + 2) % 3
            nx[d] = tri_pos[c1]
            ny[d] = tri_pos[c2]
            wv[d] = tri_wedge[c]
            wx[d] = tri_wedge[c1]
            wy[d] = tri_wedge[c2]
            cc[d] = c
            parent[d] = d
            d += 1
            c = nxt[c]
        if d == 0:
            continue
        bad = False
        borders = 0
        seams = 0
        for i in range(d):
            u = nx[i]  # edge v -> u, forward in triangle i
            forward = 0
            back = -1
            backs = 0
            for j in range(d):
                if nx[j] == u:
                    forward += 1
                if ny[j] == u:
                    back = j
                    backs += 1
            if forward > 1 or backs > 1:
                bad = True  # three triangles on one edge, or two with the same orientation
            elif backs == 0:
                borders += 1
                open_edge[cc[i]] = OPEN_BORDER
            else:
                ri = _fan_root(parent, i)
                rj = _fan_root(parent, back)
                parent[max(ri, rj)] = min(ri, rj)
                if wv[i] != wv[back] or wx[i] != wy[back]:
                    seams += 1
                    open_edge[cc[i]] = OPEN_SEAM
        for i in range(d):  # edges u -> v that no triangle of v runs forward: borders seen from behind
            u = ny[i]
            forwards = 0
            backs = 0
            for j in range(d):
                if nx[j] == u:
                    forwards += 1
                if ny[j] == u:
                    backs += 1
            if forwards == 0:
                borders += 1
                if backs > 1:
                    bad = True
        if bad:
            continue
        root = _fan_root(parent, 0)
        one_fan = True
        for i in range(1, d):
            if _fan_root(parent, i) != root:
                one_fan = False
        if not one_fan:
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
