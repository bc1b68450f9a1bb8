"""Candidate collapses: ranking edges by cost, sorting them coarsely, the heap, keeping the fresh ones,
and the two loops that perform them in cost order (`run_pass`, `run_collapses`).

Candidates are struct-of-arrays, `candidates = (hkey, ea, eb, esa, esb)`: each edge a-b's cost and its
two ends with their stamps when it was ranked (a candidate whose end has changed since is stale). The
heap strategy keeps, besides, `hid`: the heap order of candidate numbers, keyed by hkey. Ranking visits
the vertices in order, so candidates of one cost bucket stay in vertex order, i.e. near in memory: the
sorted passes rely on that (see sort_order).
"""

from __future__ import annotations

import enum

import numpy as np

from .._jit import inline_kernel, kernel, loop_kernel, prefetch
from .collapse import MAX_CORNERS, State, prune, rank_edge, try_collapse
from .quadrics import rank_cost
from .topology import MANIFOLD

# the sort keeps 3 bits of each cost's mantissa (buckets 9% wide): the 900k-triangle mesh to 2% took 1.58 s
# with 3 bits, 1.50 s with 2 and 1.62 s with 4, but 2 bits made the bunny's Hausdorff distance 30% worse
# (an earlier version, on a machine and thread count not recorded; the order of the three is what counts)
SORT_MANTISSA_BITS = 3  # see sort_order


@enum.unique
class RankCount(enum.IntEnum):
    """The slots of rank_span's `counters` (one array per thread)."""

    TAG = 0  # the last tag written into the thread's `mark`
    FORBIDDEN = 1  # edges the vertex kinds forbid (locked, seam or border rules)
    OVERFLOW = 2  # the candidate arrays were full: the caller re-ranks every edge into a fresh pool


# run_collapses' answers: why it returned
TARGET, CHUNK, EXHAUSTED, FULL = 0, 1, 2, 3


# ---------------------------------------------------------------- ranking


@loop_kernel
def rank_span(
    lo,
    hi,
    changed_only,
    mesh,
    adjacency,
    quadrics,
    vertices,
    ranked,
    relaxed,
    mark,
    counters,
    candidates,
    end,
    acc,
):
    """Rank the edges of vertices lo..hi-1 into the candidate arrays from `end`; returns the new end.

    `changed_only` (re-ranking after a pass): only the vertices whose stamp moved since `ranked`, and their
    edges to any vertex; else every live vertex's edges to higher-numbered ones. Prunes the dead corners of
    the vertices it visits and of no other, so that two spans can run at once (each with its own `mark`,
    `counters` and candidate arrays). Candidates come in vertex order."""
    pos, tri_pos, tri_alive = mesh[0], mesh[1], mesh[3]
    vfirst, vcount, adj = adjacency
    q, _, _, _, use_attr, normalize, skin = quadrics
    plain = not use_attr and skin[0].shape[0] == 0  # no attributes, no poses: rank_cost is the cost
    kind, _, stamp = vertices
    hkey, ea, eb, esa, esb = candidates
    for v in range(lo, hi):
        if stamp[v] < 0 or (changed_only and stamp[v] == ranked[v]):
            continue  # gone, or unchanged: its edges to unchanged vertices kept their entries
        counters[RankCount.TAG] += 1
        tag = counters[RankCount.TAG]
        mark[v] = tag
        prune(v, adjacency, tri_alive)
        if vcount[v] > MAX_CORNERS:
            continue  # try_collapse refuses its collapses; ranking its edges would take d^2 steps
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
                if plain and (kind[v] == MANIFOLD or kind[x] == MANIFOLD):
                    cost = rank_cost(v, x, pos, q, kind, normalize)
                else:
                    r = rank_edge(v, x, mesh, adjacency, quadrics, vertices, acc, relaxed)
                    if not r[0]:
                        counters[RankCount.FORBIDDEN] += 1
                        continue
                    cost = r[1]
                if end >= hkey.shape[0]:
                    counters[RankCount.OVERFLOW] = 1
                    return end
                hkey[end] = cost
                ea[end] = v
                eb[end] = x
                esa[end] = stamp[v]
                esb[end] = stamp[x]
                end += 1
    return end


@loop_kernel
def keep_unchanged(stamp, candidates, n):
    """Keep, in order, the first n candidates whose two ends did not change since they were ranked."""
    hkey, ea, eb, esa, esb = candidates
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


# ---------------------------------------------------------------- sorting (the passes)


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


# ---------------------------------------------------------------- the heap (strict greedy order)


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


@loop_kernel
def heapify(hkey, hid, n):
    for i in range(n):
        hid[i] = i
    for i in range(n // 2 - 1, -1, -1):
        _sift_down(hkey, hid, n, i)


@inline_kernel
def heap_pop(hkey, hid, st):
    """Take the cheapest candidate's number off the heap."""
    e = hid[0]
    st[State.CANDIDATES] -= 1
    if st[State.CANDIDATES] > 0:
        hkey[0] = hkey[st[State.CANDIDATES]]
        hid[0] = hid[st[State.CANDIDATES]]
        _sift_down(hkey, hid, st[State.CANDIDATES], 0)
    return e


@inline_kernel
def push_candidate(a, b, cost, st, candidates, hid, stamp):
    """Add edge a-b to the heap strategy's pool and heap."""
    hkey, ea, eb, esa, esb = candidates
    e = st[State.POOL]
    if e >= ea.shape[0]:
        st[State.OVERFLOW] = 1  # the caller re-ranks every edge, which brings this one back
        return
    st[State.POOL] = e + 1
    ea[e] = a
    eb[e] = b
    esa[e] = stamp[a]
    esb[e] = stamp[b]
    _heap_push(hkey, hid, st[State.CANDIDATES], cost, e)
    st[State.CANDIDATES] += 1


# ---------------------------------------------------------------- the collapse loops over candidates


@loop_kernel
def run_collapses(
    mesh,
    adjacency,
    quadrics,
    vertices,
    links,
    candidates,
    hid,
    mark,
    st,
    sf,
    scratch,
    target,
    max_error,
    chunk,
):
    """Heap strategy: pop collapses cheapest first, perform the valid ones, re-rank around each result."""
    pos, tri_pos = mesh[0], mesh[1]
    vfirst, vcount, adj = adjacency
    q, _, _, _, use_attr, normalize, skin = quadrics
    plain = not use_attr and skin[0].shape[0] == 0  # no attributes, no poses: rank_cost is the cost
    kind, _, stamp = vertices
    hkey, ea, eb, esa, esb = candidates
    acc = scratch[0]
    done = 0
    while st[State.LIVE] > target:
        if done >= chunk:
            return CHUNK  # back to the driver for progress and cancel
        if st[State.OVERFLOW]:
            return FULL  # the candidate pool is full: the driver re-ranks
        if st[State.CANDIDATES] == 0:
            return EXHAUSTED  # no candidate left: the driver re-ranks, or stops if nothing changed
        e = heap_pop(hkey, hid, st)
        a = ea[e]
        b = eb[e]
        if stamp[a] != esa[e] or stamp[b] != esb[e]:
            continue  # an end moved since this entry was made
        d = try_collapse(a, b, mesh, adjacency, quadrics, vertices, links, st, sf, max_error, scratch)
        if d < 0:
            continue
        done += 1
        # re-rank the edges around d: their cost changed with d's quadric and position
        st[State.TAG] += 1
        tag = st[State.TAG]
        mark[d] = tag
        for i in range(vfirst[d], vfirst[d] + vcount[d]):
            t = adj[i] // 3
            for k in range(3):
                v = tri_pos[3 * t + k]
                if mark[v] != tag:
                    mark[v] = tag
                    if plain and (kind[d] == MANIFOLD or kind[v] == MANIFOLD):
                        cost = rank_cost(d, v, pos, q, kind, normalize)
                    else:
                        r = rank_edge(d, v, mesh, adjacency, quadrics, vertices, acc, st[State.RELAXED])
                        if not r[0]:
                            continue
                        cost = r[1]
                    push_candidate(d, v, cost, st, candidates, hid, stamp)
    return TARGET


# candidates between one prefetch stage and the next. Measured on the 900k-triangle mesh: the pass took 10%
# longer without the prefetches, and the same with a distance of 0, 2, 4 or 8: what helps is that a
# collapse's scattered reads are all in flight at once, not how early they start
_AHEAD = 4


@inline_kernel
def _prefetch_stage(stage, a, b, ok, mesh, adjacency, quadrics, vertices):
    """Start loading what a coming collapse of a-b will read, one level of indirection per stage, so that
    each stage finds the indices it needs already in the cache: 3 the vertices' own data, 2 their corner
    lists, 1 their triangles, 0 the triangles' other vertices. `ok`: the candidate is not stale."""
    pos, tri_pos, ref = mesh[0], mesh[1], mesh[4]
    vfirst, vcount, adj = adjacency
    q = quadrics[0]
    kind, _, stamp = vertices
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
    return st[State.SPAN_LO] <= a < st[State.SPAN_HI] and st[State.SPAN_LO] <= b < st[State.SPAN_HI]


@loop_kernel
def run_pass(
    mesh,
    adjacency,
    quadrics,
    vertices,
    links,
    candidates,
    n,
    st,
    sf,
    scratch,
    target,
    max_error,
    goal,
    resume,
    chunk,
    bound,
    limit,
):
    """Sorted-pass strategy: perform the n ranked collapses (sorted by cost) in order, each vertex at most
    once per pass. Returns (where to resume, triangles removed).

    The pass ends at the target, after removing `limit` triangles, or once costs pass `bound` x the cost at
    which the target would be met had no collapse been skipped (the rest waits for the next pass, ranked
    with fresh costs).
    """
    stamp = vertices[2]
    hkey, ea, eb, esa, esb = candidates
    edge_goal = goal // 2  # most collapses remove two triangles
    error_goal = bound * hkey[edge_goal] if edge_goal < n else np.inf
    removed = 0
    done = 0
    for i in range(resume, n):
        if st[State.LIVE] <= target:
            return n, removed  # the target is met
        if st[State.PASS_REMOVED] + removed >= limit:
            return n, removed  # the pass's share: the edges it touched get fresh costs first
        if done >= chunk:
            return i, removed  # back to the driver for progress and cancel; it resumes at i
        if hkey[i] > error_goal and st[State.PASS_REMOVED] + removed > goal // 6:
            return n, removed  # dearer collapses wait for the next pass and its fresh costs
        for stage in range(4):
            j = i + (stage + 1) * _AHEAD // 2
            if j < n and _in_span(ea[j], eb[j], st):  # the other span's lists are the other thread's to write
                fresh = stage == 3 or (stamp[ea[j]] == esa[j] and stamp[eb[j]] == esb[j])
                _prefetch_stage(stage, ea[j], eb[j], fresh, mesh, adjacency, quadrics, vertices)
        a = np.int64(ea[i])  # int64: see evaluate_edge
        b = np.int64(eb[i])
        if not _in_span(a, b, st):
            continue  # the other thread's, or (one end in each span) a later pass's
        if stamp[a] != esa[i] or stamp[b] != esb[i]:
            continue  # an end already moved in this pass
        before = st[State.LIVE]
        d = try_collapse(a, b, mesh, adjacency, quadrics, vertices, links, st, sf, max_error, scratch)
        if d >= 0:
            removed += before - st[State.LIVE]
            done += 1
    return n, removed
