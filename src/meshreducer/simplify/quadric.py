"""Quadric-error edge collapse that keeps uv seams, hard edges, material borders and skin weights.

Based on:
- Michael Garland, Paul S. Heckbert. Surface simplification using quadric error metrics. SIGGRAPH 1997
  (area-weighted face-plane quadrics, optimal placement, border planes): quadrics.py;
- Hugues Hoppe. New quadric metric for simplifying meshes with appearance attributes. IEEE Vis 1999,
  and Hoppe, Marschner. Efficient minimization of new quadric metric ... 2000 (attribute quadrics whose
  attribute unknowns are eliminated, leaving a 3x3 system for the position): quadrics.py;
- Tamal K. Dey, Herbert Edelsbrunner et al. Topology preserving edge contraction. 1999 (link condition):
  collapse.py;
- meshoptimizer's simplifier (Arseny Kapoulkine): vertex kinds, seams as wedge pairs that move together,
  the ~75 degree flip test (collapse.py), ranking and sorting all edges and collapsing them in passes
  (candidates.py and this driver).

Collapses are ordered by cost in one of two ways (option `strategy`):
- "passes" (default, meshoptimizer's scheme): rank every edge, sort coarsely (one counting pass), perform
  collapses in cost order, each vertex at most once per pass, until the pass's error goal or its share
  (PASS_FRACTION) of the triangles still to remove; the next pass re-evaluates only the edges whose ends
  changed. On the 900k-triangle bunny to 2% it took less than half the heap's CPU time (3.2 s vs 7.6 s,
  an earlier version; machine and thread count not recorded) and gave a lower Hausdorff distance
  (0.106% vs 0.129% of the diagonal, RMS equal).
- "heap": a binary heap with lazy deletion (an entry remembers the stamps of its two vertices and is dropped
  when either changed), re-ranking the edges around each collapse: the strict greedy order.
Either way the driver (`simplify_mesh`) runs named steps: weld -> classify vertices and fill quadrics
(`_prepare`) -> rank edges -> collapse (`_collapse_passes` or `_collapse_heap`; progress and cancel between
chunks) -> compact. Every collapse is re-evaluated and checked by the guards on the current mesh just
before it is done (collapse.try_collapse). Around that (issue 13):
- where the classification finds vertices that are not manifold, back-to-back pairs of triangles become
  one two-sided triangle each (`_back_to_back`; it counts twice toward the target and comes out as a
  pair again, `_with_back_sides`), and what is still not manifold is split into one vertex per
  manifold sheet (topology.split_sheets); the setup then runs again (a manifold mesh pays nothing);
- spike tips are pinned where they are (quadrics.pin_spike_tips), and no collapse removes the last
  triangles of a separate part or of a material unless `allow_drop_parts`;
- `max_error` is a bound on the Hausdorff distance measured afterwards: counts are searched
  (`bounded_by_measured_error`), since no per-collapse bound is one on the result;
- where the seam rules block the target, or nearly, a second run with seams free from the start, and
  the result nearer the input is kept (`_run_engine`);
- a run that stops above its target says whether the shortest-edge method gets further.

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
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .._cores import core_count
from ..errors import Cancelled, SimplifyError
from ..geometry import bounds
from ..model import Mesh
from .candidates import (
    EXHAUSTED,
    FULL,
    SORT_MANTISSA_BITS,
    TARGET,
    RankCount,
    heapify,
    keep_unchanged,
    permute,
    rank_span,
    run_collapses,
    run_pass,
    sort_order,
)
from .collapse import (
    COMPLEX_FREE,
    FLIP_COS,
    FREE,
    FREE_MATERIALS,
    KEEP_POSITION,
    MATERIAL_BORDER,
    ON_BORDER,
    STRICT,
    State,
    count_parts,
    part_labels,
    rebuild_adjacency,
    vertex_flags,
    why_stuck,
)
from .names import PLACEMENTS
from .pose_quadrics import add_pose_quadrics, normalised_pose_matrices
from .quadrics import (
    AQ0,
    QN,
    fill_attribute_quadrics,
    fill_edge_quadrics,
    fill_face_quadrics,
    pin_spike_tips,
    triangle_normals,
)
from .refit import refit_positions
from .topology import (
    COMPLEX,
    LOCKED,
    classify_vertices,
    fill_corner_lists,
    orient_pairs,
    pair_back_to_back,
    split_sheets,
)
from .wedges import compact_mesh, wedge_attributes, wedge_links, weld_mesh

log = logging.getLogger(__name__)

STRATEGIES = ("passes", "heap")
# a sorted pass stops at PASS_BOUND x the cost of its goal-th candidate, and after removing PASS_FRACTION of
# the triangles still to go (at least PASS_MIN): edges touched in a pass wait for the next one, so a pass
# that takes most of the work defers cheap fresh edges behind dear stale ones (bunny to 10%: Hausdorff
# 1.20x -> 0.81x MeshLab's with 0.4; 1.2 as the bound alone helps the bunny but costs the 900k mesh 20%)
PASS_BOUND = 1.5
PASS_FRACTION = 0.4
PASS_MIN = 1000
PARALLEL_MIN = 5_000  # vertices; below, everything in one thread (the second would cost more than it saves)
# collapsing in two threads while this many triangles are left and at least PARALLEL_GOAL of them still to go
# (the last ones in one thread, to meet the target exactly): a thread leaves the collapses whose
# neighbourhood crosses into the other's span for a later pass, a band that widens as the mesh gets coarse
# (a sphere taken to 5% in two threads throughout came out 4% fatter). Down to 20,000 rather than 100,000
# (and from 5,000 vertices rather than 50,000): in-process, best of 6, side by side on a quiet 2-core
# machine, the bunny to 50/25/10% 130/106/109 -> 114/94/87 ms, public models to 10% (alecjacobson's
# common-3d-test-models) horse 219 -> 172, nefertiti 222 -> 189, beetle-alt 113 -> 99, rocker-arm 46 -> 42,
# ogre 251 -> 232 ms; the 900k mesh to 2% the same. Over those models and the beast at 50/25/10%
# (21 results) the Hausdorff distance moved by x0.81-1.18 each way (one worst point) and x1.005 in
# the geometric mean, the RMS distance by x0.99-1.01 (x1.001): metrics.surface_distance, 200,000 samples,
# 2026-12-18. A busy second core makes it slower instead (x1.07-1.15 then), as for the large meshes before
PARALLEL_LIVE = 20_000
PARALLEL_GOAL = 5_000
HEAP_ROUNDS = 50  # heap: full re-rankings without reaching the target before it gives up (or relaxes)
# spike tips (quadrics.pin_spike_tips): the vertices whose faces' area-weighted normals sum to at most TIP_SPREAD
# of their area get a quadric of the distance to themselves, TIP_PIN x their area. Measured at 50/25/10%
# (bind pose, surface_distance): spread 0.35, 0.5, 0.6, 0.7 and pin 0.1, 1, 3 on the dwarf, goblin,
# creature, cottage, bunny and spider; 0.5 and 1 gave the best Hausdorff distances without costing RMS
# (the dwarf at 50%: 3.60% -> 1.56%, the goblin 2.50% -> 1.15%; the bunny unchanged). An area floor on
# the costs (small faces costing as if they had a typical collapse's area) was tried too and dropped:
# it helped some Hausdorff distances and cost RMS (cottage at 10%: 0.030% -> 0.036%).
TIP_SPREAD = 0.5
TIP_PIN = 1.0

# ---------------------------------------------------------------- the work record


@dataclass(eq=False)
class _Work:
    """Everything one simplification works on: the kernels' argument groups (see collapse.py), the
    collapse state, the candidates, and what the driver tells the caller. Built by `_prepare`."""

    mesh: tuple  # (pos, tri_pos, tri_wedge, tri_alive, ref, tri_mat, mat_live)
    adjacency: tuple  # (vfirst, vcount, adj)
    quadrics: tuple  # (q, aq, att, scale, use_attr, normalize)
    vertices: tuple  # (kind, flags, stamp)
    links: tuple  # (link_ids, link_w)
    candidates: tuple  # (hkey, ea, eb, esa, esb)
    hid: np.ndarray  # the heap's order (heap strategy only)
    st: np.ndarray  # int64 state, slots named by collapse.State
    sf: np.ndarray  # sf[0]: the largest error of a collapse done
    mark: np.ndarray  # per vertex: the tag of the last visit (ranking and the heap's re-ranking)
    scratch: tuple  # (acc, new_ids, new_w, around), this thread's
    # the request
    target: int
    max_error: float
    error_limited: bool
    relax_seams: bool
    chunk: int
    wanted: int  # triangles to remove
    triangles_in: int
    keep_parts: bool  # no collapse removes a part's or a material's last triangles; else parts may be dropped
    progress: _Progress | None
    cancel: threading.Event | None
    # the second thread's, when there is one: its pool, ranking span and scratch space
    pool: ThreadPoolExecutor | None
    split: int
    side_scratch: tuple
    side_mark: np.ndarray | None = None
    side_counters: np.ndarray | None = None
    side_candidates: tuple = ()
    # ranking and sorting
    ranked: np.ndarray = field(default=None)  # each vertex's stamp when it was last ranked
    counters: np.ndarray = field(default=None)  # rank_span's, slots named by candidates.RankCount
    order: np.ndarray = field(default=None)
    sort_tmp: tuple = ()
    # what the caller is told
    passes: int = 0
    rejected: dict = field(default_factory=lambda: dict.fromkeys(("flip", "link", "rule", "error"), 0))
    relaxed: list = field(default_factory=list)  # (level, triangles) per relaxation
    refit_rounds: int = 0  # the rounds the final fit took (refit.refit_positions)
    dropped: int = 0  # separate parts dropped whole (allow_drop_parts)


class _Laps:
    """Seconds per named step, added up (info["timings"])."""

    def __init__(self, started: float) -> None:
        self.timings: dict[str, float] = {}
        self._last = started

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - self._last
        self._last = now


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
    pose_matrices: np.ndarray | None = None,
    placement: str = "optimal",
    allow_drop_parts: bool = False,
) -> tuple[Mesh, dict]:
    """Collapse edges of `mesh` cheapest first until `target_triangles` remain (or the error limit).

    `max_error_abs` (model units) is a bound on the result's two-sided Hausdorff distance to `mesh` as
    `metrics.surface_distance` measures it (default samples): the largest reduction whose measured
    distance stays within it, down to `target_triangles` at most (0: no count limit), found by a search
    over triangle counts (`bounded_by_measured_error`); info["error"] is then that measured distance.
    Attribute weights compare squared attribute change with squared distance in units of the mesh's
    extent: uv_weight=0.01 lets a uv drift of 0.01 cost as much as 0.1% of the extent in distance. Normals
    are carried and interpolated but weigh 0 by default (hard edges are seams already; even 0.001 made
    the bunny's Hausdorff distance 50% worse). When only the ends and crossings of seams (COMPLEX vertices)
    block the target, `relax_seams` lets them move onto a neighbour whose wedges take theirs (each corner
    keeps a uv of its own island; the seam's course changes); if that is not enough, any vertex may then
    leave its seam or cross uv islands (a corner takes the uv of the surviving corner of its own island, or
    keeps its own), and last cross material borders. info["seams_relaxed_at"] says when relaxing began.
    Where the seams blocked the target, or the target is near where they would, the engine also runs
    with every vertex free to leave its seam from the first collapse, and keeps that result where it is
    nearer the input (info["seams_free_from_start"]).
    `pose_matrices` (P, B, 4, 4), skinning matrices of animation poses for the mesh's bone links, make the
    cost the mean error over the bind pose and those poses (`pose_quadrics`).
    `placement`: "quadric" puts a collapse's vertex where its quadric is least; "optimal" does that and
    then moves the kept vertices, all at once, closer to the input surface (`refit`: least squares
    over samples of the input, with guards against flips and spikes; left out with `max_error_abs`,
    where the counts are searched and the fit moved results near the limit past the search's probe);
    "vertex" keeps one end's position and attributes, so every output vertex is an input vertex
    (index-only, as Source's LOD matching needs).
    `allow_drop_parts`: by default no collapse removes the last triangles of a separate part or of a
    material (a closed part shrinks to a tetrahedron, an open one to a triangle); with True they may go,
    and once only whole parts stand in the way of the target, the smallest of them (by area) are dropped.
    Back-to-back pairs of triangles (the same corners in opposite orders, a double-sided surface) are
    simplified as one two-sided surface and come out as pairs again; vertices where the surface is not
    a manifold (edges of three or more triangles, bowties) are split into one vertex per manifold sheet.
    `seed` is accepted for symmetry with the other methods; the order is deterministic without it.
    Returns the new mesh and an info dict: reason, triangles, error (model units), timings, relaxed
    ((level, triangles) per relaxation) and source_triangles (per output triangle, the input triangle it
    descends from: its orientation never turns by 90 degrees or more against that one's).
    """
    del seed  # cost ties are broken by index, so every run is the same
    if strategy not in STRATEGIES:
        raise SimplifyError(f"strategy must be 'passes' or 'heap', not {strategy!r}")
    if placement not in PLACEMENTS:
        raise SimplifyError(f"placement must be one of {PLACEMENTS}, not {placement!r}")
    options = {
        "weights": {"uv": uv_weight, "normal": normal_weight},
        "border_weight": border_weight,
        "seam_weight": seam_weight,
        "normalize": normalize_cost,
        "relax_seams": relax_seams,
        "pose_matrices": pose_matrices,
        "keep_positions": placement == "vertex",
        "heap": strategy == "heap",
        "keep_parts": not allow_drop_parts,
        # not with max_error: there the counts are searched and each result measured, and the fit's moves
        # near the limit went past what the search's cheaper probe sees (the goblin at 1%: every count
        # the probe passed was 0.1-0.2% over in the final check, and the count found above them removed
        # 0.68x what the collapses' places alone allow), so the collapses' places are kept
        "refit": placement == "optimal" and max_error_abs is None,
        "cancel": cancel,
    }
    target = max(int(target_triangles), 0)
    if max_error_abs is None:
        return _simplify_once(mesh, target, None, progress, options)

    def run(count: int, engine_bound: float | None) -> tuple[Mesh, dict]:
        return _simplify_once(mesh, count, engine_bound, None, options, advise=False)

    return bounded_by_measured_error(mesh, target, float(max_error_abs), run, progress, cancel)


# ---------------------------------------------------------------- an honest max_error

SEARCH_SAMPLES = 30_000  # area samples each way while searching (the final check takes the default)
SEARCH_RUNS = 16  # simplifications at most before the best count found so far is taken
FINAL_RUNS = 6  # more, measured in full, where every count the probe passed fails the final check


class _DistanceProbe:
    """The two-sided Hausdorff distance from `mesh` to simplified versions of it, cheaper than
    metrics.surface_distance for a search: `mesh`'s surface, its vertices and area samples are prepared
    once; each result's vertices, edge midpoints and area samples are measured against it."""

    def __init__(self, mesh: Mesh) -> None:
        from ..metrics import _Surface, sample_surface

        self._sample = sample_surface
        self._surface = _Surface(mesh)
        used = np.unique(mesh.triangles)
        rng = np.random.default_rng(1)
        self._points = np.concatenate([mesh.positions[used], sample_surface(mesh, SEARCH_SAMPLES, rng)])

    def __call__(self, out: Mesh) -> float:
        from ..metrics import _Surface

        if out.triangle_count == 0:
            return math.inf
        there = _Surface(out).distances(self._points).max()
        corners = out.positions[out.triangles]
        mids = 0.5 * (corners + np.roll(corners, 1, axis=1)).reshape(-1, 3)
        points = np.concatenate(
            [
                out.positions[np.unique(out.triangles)],
                mids,
                self._sample(out, SEARCH_SAMPLES, np.random.default_rng(2)),
            ]
        )
        return float(max(there, self._surface.distances(points).max()))


def bounded_by_measured_error(
    mesh: Mesh,
    target: int,
    limit: float,
    run: Callable[[int, float | None], tuple[Mesh, dict]],
    progress: Callable[[float], None] | None,
    cancel: threading.Event | None,
) -> tuple[Mesh, dict]:
    """The smallest result down to `target` triangles whose Hausdorff distance to `mesh`, measured by
    metrics.surface_distance, is at most `limit` (model units); `run(count, engine_bound)` simplifies to
    `count` triangles (with the method's own error bound `engine_bound`, or None).

    An engine's per-collapse bound cannot be one on the distance afterwards (a quadric's is an RMS
    distance to planes, and collapses add up), so the counts are searched, each result measured by a
    cheaper probe of the same kind (`_DistanceProbe`): the method's own bound gives a first count, then
    bisection in log(count) with interpolation of log(distance), between the largest count found over
    the limit and the smallest within it, until they are within 5% of each other or of a tenth of the
    triangles removed, whichever is less. The distance need not fall with the count (a spike can come and
    go), so two counts a little below the bracket are tried as well, and bisected below if within; at
    most SEARCH_RUNS runs. The answer is checked with metrics.surface_distance itself; if that finds more
    than the probe did, the next larger count found within is checked, and so on; if every one fails,
    the counts above the largest of them are bisected with that metric (at most FINAL_RUNS runs more).
    """
    from ..metrics import surface_distance

    started = time.perf_counter()
    n = mesh.triangle_count
    probe = _DistanceProbe(mesh)
    tried: dict[int, tuple[float, Mesh, dict]] = {}
    runs = 0

    def measure(count: int, engine_bound: float | None = None) -> int:
        nonlocal runs
        if cancel is not None and cancel.is_set():
            raise Cancelled("simplification cancelled")
        out, info = run(count, engine_bound)
        runs += 1
        got = out.triangle_count
        distance = probe(out)
        if got not in tried or distance < tried[got][0]:
            tried[got] = (distance, out, info)
        if progress:
            progress(min(0.95, runs / SEARCH_RUNS))
        return got

    def within(count: int) -> bool:
        return tried[count][0] <= limit

    def largest_over(below: int) -> int | None:
        over = [c for c in tried if not within(c) and c < below]
        return max(over) if over else None

    def bisect(lo: int, hi: int) -> tuple[int, int]:
        """Narrow (lo over, hi within) until they are within 5% of each other, or of a tenth of the
        triangles removed if that is less."""
        while runs < SEARCH_RUNS and hi - lo > max(2, min(0.05 * lo, 0.1 * (n - hi))):
            d_lo = tried[lo][0] if lo in tried else math.inf
            d_hi = tried[hi][0] if hi in tried else 0.0
            if 0.0 < d_hi < d_lo < math.inf:  # the distance as a power of the count between the two
                t = (math.log(limit) - math.log(d_lo)) / (math.log(d_hi) - math.log(d_lo))
                t = min(max(t, 0.15), 0.85)
            else:
                t = 0.5
            count = round(math.exp(math.log(lo) + t * (math.log(hi) - math.log(lo))))
            count = min(max(count, lo + 1), hi - 1)
            got = measure(count)
            if within(got):
                hi = min(hi, got)
            else:
                lo = max(lo, min(got, hi - 1), count if got < count else lo)
        return lo, hi

    floor = max(target, 1)
    first = measure(target, limit)  # the method's own bound: a first guess
    hi = min([c for c in tried if within(c)], default=n)
    lo = largest_over(hi)
    while lo is None and hi > floor + 2 and runs < SEARCH_RUNS:
        # within the limit (or the input): look lower, by a third of the way to the floor each time
        got = measure(max(floor, floor + (min(hi, first) - floor) // 3))
        first = got
        if within(got):
            hi = min(hi, got)
        else:
            lo = largest_over(hi)
    if lo is not None:
        lo, hi = bisect(max(lo, 1), hi)
    # the distance need not fall with the count (a spike can come and go): look a little below the
    # bracket too, and if a count there is within, bisect again below it
    looks = 0
    while lo is not None and lo > floor + 2 and looks < 2 and runs < SEARCH_RUNS:
        looks += 1
        got = measure(max(floor, round(lo * 0.85**looks)))
        if within(got) and got < hi:
            hi = got
            lo = largest_over(hi)
            looks = 0
            if lo is None:
                break
            lo, hi = bisect(max(lo, 1), hi)
    # the answer, checked by the metric a user checks with; counts that fail it are over the limit
    answer = None
    failed = 0
    for count in sorted(c for c in tried if within(c)):
        out, info = tried[count][1:]
        measured = surface_distance(mesh, out)["hausdorff"]
        if measured <= limit:
            answer = out, info, measured
            break
        failed = count
    if answer is None and failed:
        # every count the probe passed failed the check: bisect above the largest of them, each result
        # measured by that metric itself
        lo, hi = failed, n
        while runs < SEARCH_RUNS + FINAL_RUNS and hi - lo > max(2, min(0.05 * lo, 0.1 * (n - hi))):
            out, info = run(min(max(round(math.sqrt(lo * hi)), lo + 1), hi - 1), None)
            runs += 1
            measured = surface_distance(mesh, out)["hausdorff"]
            if measured <= limit:
                answer = out, info, measured
                hi = out.triangle_count
            else:
                lo = max(lo, out.triangle_count)
    if answer is None:  # nothing within the limit: only what needs no collapse (degenerate input dropped)
        out, info = run(n, None)
        answer = out, info, surface_distance(mesh, out)["hausdorff"] if out.triangle_count else 0.0
    out, info, measured = answer
    info = dict(info)
    reached = out.triangle_count <= target
    info["reason"] = "target reached" if reached else "max error reached"
    info["error"] = float(measured)
    info["error_is"] = "hausdorff"  # measured by metrics.surface_distance, not the method's estimate
    info["max_error_runs"] = runs
    info["seconds"] = time.perf_counter() - started
    if progress:
        progress(1.0)
    return out, info


# ---------------------------------------------------------------- one simplification


def _simplify_once(
    mesh: Mesh, target: int, max_error_abs: float | None, progress, options: dict, advise: bool = True
) -> tuple[Mesh, dict]:
    """One run to `target` triangles (and the engine's own error bound `max_error_abs`, if any); when
    stuck above the target, a word on whether the shortest-edge method gets further."""
    started = time.perf_counter()
    out, info = _run_engine(mesh, target, max_error_abs, progress, options)
    reason = info["reason"]
    if (
        advise
        and reason.startswith("no collapse possible")
        and out.triangle_count > target + 2
        and max_error_abs is None
    ):
        from .shortest_edge import simplify_mesh as shortest_edge

        other, _ = shortest_edge(mesh, target)
        if other.triangle_count < out.triangle_count:
            info["reason"] = (
                f"{reason}; method='shortest-edge', which ignores topology and seams, gets to"
                f" {other.triangle_count} triangles"
            )
    info["seconds"] = time.perf_counter() - started
    return out, info


def _back_to_back(mesh: Mesh, tri_pos: np.ndarray, tri_source: np.ndarray, n: int) -> np.ndarray | None:
    """Back-to-back pairs among the engine's triangles (over welded positions): the same three position
    vertices in opposite orders, with equal uvs and skin links at each. Returns each triangle's partner
    (-1: none), or None when there are no pairs."""
    m = len(tri_source)
    tri = tri_pos.reshape(-1, 3).astype(np.int64)
    ordered = np.sort(tri, axis=1)
    if n < 2_000_000:
        key = (ordered[:, 0] * n + ordered[:, 1]) * n + ordered[:, 2]
    else:
        key = np.unique(ordered, axis=0, return_inverse=True)[1].reshape(-1).astype(np.int64)
    low = np.argmin(tri, axis=1)
    rows = np.arange(m)
    parity = (tri[rows, (low + 1) % 3] > tri[rows, (low + 2) % 3]).astype(np.int64)  # 0: min, mid, max
    partner = pair_back_to_back(tri, key, parity)
    t = np.flatnonzero(partner > rows)
    if len(t) == 0:
        return None
    u = partner[t]
    # corner k of t and the corner of u at the same position must carry the same uv and links
    corners = mesh.triangles[tri_source]
    same = np.ones(len(t), dtype=bool)
    for k in range(3):
        j = np.argmax(tri[u] == tri[t, k][:, None], axis=1)
        vt, vu = corners[t, k], corners[u, j]
        same &= np.all(mesh.uvs[vt] == mesh.uvs[vu], axis=1)
        if mesh.bone_ids is not None:
            same &= np.all(mesh.bone_ids[vt] == mesh.bone_ids[vu], axis=1)
            same &= np.all(mesh.bone_weights[vt] == mesh.bone_weights[vu], axis=1)
    partner[t[~same]] = -1
    partner[u[~same]] = -1
    return partner if same.any() else None


def _with_back_sides(out: Mesh, source: np.ndarray, mesh: Mesh, back_of: np.ndarray):
    """The two-sided triangles of a result made pairs again: each gets a reversed copy over copies of
    its vertices with the normals turned around, of its partner's material. `back_of`: per input
    triangle, the input triangle of its back (-1: one-sided). Returns (mesh, the input triangle of each
    output triangle)."""
    partner = back_of[source]
    two = np.flatnonzero(partner >= 0)
    if len(two) == 0:
        return out, source
    used = np.unique(out.triangles[two])
    copy_of = np.full(out.vertex_count, -1, dtype=np.int64)
    copy_of[used] = out.vertex_count + np.arange(len(used))
    backs = copy_of[out.triangles[two][:, ::-1]].astype(np.int32)

    def grown(values: np.ndarray | None, flip: bool = False) -> np.ndarray | None:
        if values is None:
            return None
        extra = -values[used] if flip else values[used]
        return np.concatenate([values, extra])

    result = Mesh(
        grown(out.positions),
        grown(out.normals, flip=True),
        grown(out.uvs),
        np.concatenate([out.triangles, backs]),
        np.concatenate([out.material_ids, mesh.material_ids[partner[two]]]).astype(np.int32),
        grown(out.bone_ids),
        grown(out.bone_weights),
    )
    return result, np.concatenate([source, partner[two]])


class _Progress:
    """The caller's progress over the engine's first run and a second one (`_run_engine`). Where the
    second is known to follow from the start (`halve`), each run takes half; where the seams block the
    first (`blocked`), the rest of it and the whole second share what is left, in proportion."""

    def __init__(self, report: Callable[[float], None]) -> None:
        self.report = report
        self.start, self.lo, self.hi = 0.0, 0.0, 1.0  # a run's fraction `start` is shown as `lo`, 1 as `hi`
        self.planned = False

    def __call__(self, fraction: float) -> None:
        self.report(self.lo + (fraction - self.start) / (1.0 - self.start) * (self.hi - self.lo))

    def halve(self) -> None:
        self.hi, self.planned = 0.5, True

    def blocked(self, fraction: float) -> None:
        """The first run is blocked at `fraction`: its remaining 1 - fraction and a second run's 1."""
        if not self.planned:
            self.start = self.lo = fraction
            self.hi = fraction + (1.0 - fraction) * (1.0 - fraction) / (2.0 - fraction)
            self.planned = True

    def second(self) -> None:
        self.start, self.lo, self.hi = 0.0, self.hi, 1.0


def _near_block(target: int, complex_in: int, options: dict) -> bool:
    """Whether seams may relax and the target is near where the strict seam rules block (NEAR_BLOCK)."""
    return options["relax_seams"] and target < NEAR_BLOCK * complex_in


def _run_engine(mesh: Mesh, target: int, max_error_abs: float | None, progress, options: dict):
    """`_engine_run`; where the seam rules blocked the target or the target is near where they would
    (NEAR_BLOCK), a second run with seams free from the first collapse (FREE), and of the two the
    result nearer the target, then the one whose surface lies nearer the input's by GAIN (RMS distance,
    `_rms_distances`; info["seams_free_from_start"] says which).

    The first run relaxes the seams only once they block, which leaves the last collapses to a mesh
    whose seams were kept at any cost until then; on characters that cost most of the accuracy.
    Measured (bind pose, metrics.surface_distance, 2026-12-18), Hausdorff / RMS in % of the diagonal,
    first run against second: the GoldSrc dwarf at 10% 10.94 / 1.289 against 5.37 / 0.741 (the
    texture's colour no worse: RMS 0.207 against 0.168, each sample of either surface against the
    colour at the nearest point of the other, 20,000 samples each way),
    at 5% 10.94 / 1.481 against 10.86 / 1.323; the Source goblin at 5% 9.36 / 2.086 against
    6.29 / 1.594; a 33,696-triangle Blender rig of uv islands at 12.5% 1.98 / 0.368 against 0.21 /
    0.011. The other way: the cottage (hard-surface, 393 parts) at 5%, 1.55 / 0.113 against 1.73 /
    0.130, and a tube cut into 8 x 16 uv islands at 5%, 6.49 / 0.818 against 5.75 / 0.864. Hence
    both runs and a measurement; far from where the seams block there is one run, as before."""
    tracker = _Progress(progress) if progress else None
    if progress:
        progress(0.0)
    out, info = _engine_run(mesh, target, max_error_abs, tracker, options, STRICT)
    info["seams_free_from_start"] = False
    # (a first run relaxes only where relax_seams lets it)
    if info["relaxed"] or _near_block(target, info["complex_vertices_in"], options):
        if tracker is not None:
            tracker.second()
        free, free_info = _engine_run(mesh, target, max_error_abs, tracker, options, FREE)
        errors = _rms_distances(mesh, (out, free))
        log.info(
            "the seams %s; RMS distance %.3g with them kept, %.3g with them free from the start",
            "are near to blocking the target"
            if info["seams_relaxed_at"] is None
            else f"blocked the target at {info['seams_relaxed_at']} triangles",
            *errors,
        )
        # the nearer target first (a run stuck above it keeps more of the surface), then the nearer surface
        over = [max(m.triangle_count - (target + 2), 0) for m in (out, free)]
        if (over[1], errors[1]) < (over[0], GAIN * errors[0]):
            free_info["seams_relaxed_at"] = info["seams_relaxed_at"]
            out, info = free, free_info
            info["seams_free_from_start"] = True
    if progress:
        progress(1.0)
    return out, info


# area samples each way when the two runs are compared: two per input triangle, within these bounds. The
# dwarf at 10% took 142 ms in all at 20,000 samples, 50 ms at its 3,792, and 16 ms before the second run
# (bind pose, best of 7, 2026-12-18)
COMPARE_SAMPLES = (2_000, 20_000)
# The strict rules block at 1.5-3.3 triangles per seam end or crossing (COMPLEX vertex) at the start: the
# creature at 82 (40 of them), the goblin at 123 (38), the dwarf at 252 (83), the cottage at 1,240 (626).
# Before they block they already cost: the dwarf at 474 triangles, 1.98% / 0.363% (Hausdorff / RMS of
# the diagonal) against 1.67% / 0.316% with seams free, at 260 10.9% / 1.15% against 5.37% / 0.61%; the
# goblin at 235, 5.93% / 0.84% against 5.07% / 0.76%, at 591 2.26% / 0.354% against 2.23% / 0.347%
# (bind pose, 2026-12-18). Below this many triangles per COMPLEX vertex the second run is made too.
NEAR_BLOCK = 8
# and kept only when it is nearer by this factor: where the two are as near, the seams stay as they were
GAIN = 0.98


def _rms_distances(mesh: Mesh, results: tuple[Mesh, ...]) -> list[float]:
    """Each result's RMS distance to `mesh` (the larger direction), all measured from the same samples
    of `mesh`. In the bind pose also for a pose-aware run: over the bind pose and the 8 poses weighed,
    the worst pose's RMS chose the same run in every case measured (the dwarf at 10% and 5%, the goblin
    at 5% and 2%, the Blender rig at 12.5% and 5%; 2026-12-18), at 4.5x the cost."""
    from ..metrics import _between, _Side

    low, high = COMPARE_SAMPLES
    samples = min(max(2 * mesh.triangle_count, low), high)
    ref = _Side(mesh, samples, np.random.default_rng(0), False)
    sides = [_Side(out, samples, np.random.default_rng(1), False) for out in results]
    return [_between(ref, side, samples)["rms"] for side in sides]


def _engine_run(
    mesh: Mesh, target: int, max_error_abs: float | None, progress, options: dict, relax_from: int
):
    """The engine on one mesh: weld, classify and fill the quadrics, collapse, compact. Where vertices
    turn out not to be manifold (which costs a mesh without such spots nothing more), back-to-back
    pairs become one two-sided triangle each (it counts as two; the other is set dead) and what is still
    not manifold is split into sheets, and the setup is done again. `relax_from`: the seam rules'
    level at the start (STRICT: the seams relax only where they block the target). `progress`: a
    `_Progress`, or None."""
    cancel = options["cancel"]
    started = time.perf_counter()
    lap = _Laps(started)

    # weld: wedges (distinct corners per material) and position vertices
    tri_pos, tri_wedge, wedge_vertex, positions, tri_source = weld_mesh(mesh)
    lo, hi = bounds(positions) if len(positions) else (np.zeros(3), np.zeros(3))
    extent = float(np.max(hi - lo))
    extent = extent if extent > 0.0 else 1.0
    pos = (positions - lo) / extent  # unit extent: the regularisation and thresholds are scale-free
    lap("weld")
    pose_matrices = options["pose_matrices"]
    settings = {
        "target": target,
        "max_error": np.inf if max_error_abs is None else max_error_abs / extent,
        "error_limited": max_error_abs is not None,
        "weights": options["weights"],
        "border_weight": options["border_weight"],
        "seam_weight": options["seam_weight"],
        "normalize": options["normalize"],
        "relax_seams": options["relax_seams"],
        "poses": None if pose_matrices is None else normalised_pose_matrices(pose_matrices, lo, extent),
        "keep_positions": options["keep_positions"],
        "keep_parts": options["keep_parts"],
        "heap": options["heap"],
        "progress": progress,
        "cancel": cancel,
        "relax_from": relax_from,
    }
    sides = np.ones(len(tri_source), dtype=np.int8)
    back_of = None  # per input triangle, the input triangle of its back (two-sided pairs), or None

    # with two cores, the setup's two independent halves, the ranking and the passes run on two threads
    pool = ThreadPoolExecutor(1) if _cores() > 1 and len(pos) >= PARALLEL_MIN else None
    split = 0
    sheet_copies = None  # the vertices split into one per sheet: the refit leaves them together
    try:
        arrays = (pos, tri_pos, tri_wedge, wedge_vertex, tri_source)
        work, channels = _prepare(mesh, *arrays, sides, pool, lap, **settings)
        partner = None
        if np.any(work.vertices[0] == LOCKED):
            partner = _back_to_back(mesh, tri_pos, tri_source, len(pos))
        if partner is not None:  # each pair as one triangle of two sides, facing as its sheet does
            front = orient_pairs(tri_pos.reshape(-1, 3), partner, partner < 0)
            sides = np.where(front, np.where(partner >= 0, 2, 1), 0).astype(np.int8)
            back_of = np.full(mesh.triangle_count, -1, dtype=np.int64)
            kept = front & (partner >= 0)
            back_of[tri_source[kept]] = tri_source[partner[kept]]
            work, channels = _prepare(mesh, *arrays, sides, pool, lap, **settings)
        if np.any(work.vertices[0] == LOCKED):  # still not manifold: one vertex per sheet there
            vfirst, vcount, adj = work.adjacency
            new_pos, new_wedge, vertex_parent, wedge_parent = split_sheets(
                tri_pos, tri_wedge, vfirst, vcount, adj, len(pos), len(wedge_vertex)
            )
            split = len(vertex_parent) - len(pos)
            if split:
                sheet_copies = np.bincount(vertex_parent)[vertex_parent] > 1
                pos = np.ascontiguousarray(pos[vertex_parent])
                wedge_vertex = wedge_vertex[wedge_parent]
                arrays = (pos, new_pos, new_wedge, wedge_vertex, tri_source)
                work, channels = _prepare(mesh, *arrays, sides, pool, lap, **settings)
        setup_time = time.perf_counter() - started
        complex_in = int(np.count_nonzero(work.vertices[0] == COMPLEX))
        if progress is not None and relax_from == STRICT and _near_block(target, complex_in, options):
            progress.halve()  # a second run follows (`_run_engine`)
        before = (work.mesh[0].copy(), work.mesh[1].copy(), work.mesh[3].copy()) if options["refit"] else None
        reason = _collapse_heap(work) if options["heap"] else _collapse_passes(work, lap)
        if cancel is not None and cancel.is_set():
            raise Cancelled("simplification cancelled")
        _tally(work)
        lap("collapse")
        if before is not None:
            _refit(work, *before, sheet_copies)
            lap("refit")
    finally:
        if pool is not None:
            pool.shutdown()

    pos, tri_pos, tri_wedge, tri_alive = work.mesh[:4]
    att = work.quadrics[2]
    kind = work.vertices[0]
    out, source = compact_mesh(
        mesh, pos, tri_pos, tri_wedge, tri_alive, tri_source, wedge_vertex, att, channels, *work.links
    )
    out.positions *= extent  # back to model units: only the vertices kept
    out.positions += lo
    if back_of is not None:
        out, source = _with_back_sides(out, source, mesh, back_of)
    lap("compact")
    live = _live_vertices(tri_pos, tri_alive, len(pos))
    info = {
        "reason": reason,
        "triangles": out.triangle_count,
        "triangles_in": mesh.triangle_count,
        "error": float(work.sf[0]) * extent,
        "collapses": int(work.st[State.DONE]),
        "passes": work.passes,
        "seams_relaxed_at": work.relaxed[0][1] if work.relaxed else None,
        "relaxed": work.relaxed,
        "source_triangles": source,
        "rejected": work.rejected,
        "seconds": time.perf_counter() - started,
        "setup_seconds": setup_time,
        "timings": lap.timings,
        "locked_vertices": int(np.count_nonzero((kind == LOCKED) & live)),
        "complex_vertices": int(np.count_nonzero((kind == COMPLEX) & live)),
        "complex_vertices_in": complex_in,
        "sheet_vertices_split": split,
        "two_sided_pairs": 0 if back_of is None else int(np.count_nonzero(back_of >= 0)),
        "parts_dropped": work.dropped,
        "refit_rounds": work.refit_rounds,
    }
    return out, info


def _prepare(
    mesh,
    pos,
    tri_pos,
    tri_wedge,
    wedge_vertex,
    tri_source,
    sides,
    pool,
    lap,
    *,
    target,
    max_error,
    error_limited,
    weights,
    border_weight,
    seam_weight,
    normalize,
    relax_seams,
    poses,
    keep_positions,
    keep_parts,
    heap,
    progress,
    cancel,
    relax_from,
):
    """Classify the vertices, fill the quadrics and allocate the work record; returns it and the names of
    the attribute channels. With a pool, the topology is found on the second thread meanwhile."""
    n = len(pos)
    triangles_in = len(tri_source)
    tri_alive = sides.copy()  # int8: 0 dead, else the output triangles it stands for
    # corner lists, with room for each collapse to write its merged list anew (refilled when full)
    adjacency = (
        np.empty(n, dtype=np.int64),
        np.empty(n, dtype=np.int32),
        np.empty(3 * len(tri_pos) + 1024, dtype=np.int32),
    )
    materials = np.ascontiguousarray(mesh.material_ids[tri_source], dtype=np.int32)
    mat_live = np.bincount(materials[sides > 0], minlength=int(materials.max(initial=0)) + 1).astype(np.int64)
    topology = (tri_pos, tri_wedge, tri_alive, adjacency, materials, n)
    classified = pool.submit(_classify, *topology) if pool is not None else None
    # meanwhile what needs no topology: the attributes carried by wedges (uv and normal channels that
    # vary) and their cost weights, face and attribute quadrics, each triangle's input orientation
    att, channels = wedge_attributes(mesh, wedge_vertex)
    scale = np.array([math.sqrt(max(weights[name], 0.0)) for name in channels], dtype=np.float64)
    use_attr = bool(np.any(scale > 0.0))
    links = wedge_links(mesh, wedge_vertex)
    ref = triangle_normals(pos, tri_pos)
    q = np.zeros((n, QN))
    fill_face_quadrics(pos, tri_pos, tri_alive, q)
    if poses is not None and len(poses) and links[0].shape[1]:
        add_pose_quadrics(pos, tri_pos, tri_alive, _vertex_links(links, tri_pos, tri_wedge, n), poses, q)
    # spike tips pinned: a needle's face planes all nearly contain its axis, so planes alone let the tip
    # slide down it for a fraction of the distance moved (the dwarf's axe tip went 3.4% of the diagonal
    # at an RMS distance to the planes of 0.5%); a smooth vertex's normals agree, a box corner's and a
    # crease's sum to 0.58 and 0.71 of its area, so neither is pinned
    pin_spike_tips(pos, tri_pos, tri_alive, ref, q, TIP_SPREAD, TIP_PIN)
    aq = np.zeros((len(att) if use_attr else 1, AQ0 + 4 * att.shape[1]))
    if use_attr:
        fill_attribute_quadrics(pos, tri_pos, tri_wedge, tri_alive, att, scale, aq)
    lists_end, kind, open_edge, flags = (
        classified.result() if classified is not None else _classify(*topology)
    )
    if keep_positions:
        flags |= KEEP_POSITION
    fill_edge_quadrics(pos, tri_pos, tri_alive, open_edge, border_weight, seam_weight, q)
    lap("setup")

    stamp = np.zeros(n, dtype=np.int32)
    st = np.zeros(len(State), dtype=np.int64)
    live_count = int(sides.sum(dtype=np.int64))
    st[State.LIVE] = live_count
    st[State.RELAXED] = relax_from
    st[State.KEEP_PARTS] = int(bool(keep_parts))
    st[State.ADJ_END] = lists_end
    st[State.ADJ_LIMIT] = len(adjacency[2])
    st[State.SPAN_HI] = n
    capacity = 3 * triangles_in + 1024
    candidates = (np.empty(capacity), *(np.empty(capacity, dtype=np.int32) for _ in range(4)))
    link_ids = links[0]
    # the pose skinning matrices and the wedges' links, for the cost of changing a vertex's skin
    # (collapse._skin_cost); no poses: none, and that cost is 0
    rows = np.zeros((0, 1, 12))
    if poses is not None and len(poses) and link_ids.shape[1]:
        rows = np.ascontiguousarray(
            np.asarray(poses, dtype=np.float64)[:, :, :3, :].reshape(len(poses), -1, 12)
        )
    scratch = (
        np.zeros(_acc_size(link_ids)),
        np.zeros(max(link_ids.shape[1], 1), dtype=link_ids.dtype),
        np.zeros(max(link_ids.shape[1], 1)),
        np.empty(4096, dtype=np.int32),
    )
    wanted = max(live_count - target, 1)
    work = _Work(
        mesh=(pos, tri_pos, tri_wedge, tri_alive, ref, materials, mat_live),
        adjacency=adjacency,
        quadrics=(q, aq, att, scale, use_attr, normalize, (rows, *links)),
        vertices=(kind, flags, stamp),
        links=links,
        candidates=candidates,
        hid=np.empty(capacity if heap else 1, dtype=np.int32),
        st=st,
        sf=np.zeros(1),
        mark=np.zeros(n, dtype=np.int64),
        scratch=scratch,
        target=target,
        max_error=max_error,
        error_limited=error_limited,
        relax_seams=relax_seams,
        chunk=max(2000, wanted // 64),
        wanted=wanted,
        triangles_in=live_count,
        keep_parts=bool(keep_parts),
        progress=progress,
        cancel=cancel,
        pool=pool,
        # ranking runs in two spans of vertices at once; the second span writes into arrays of its own,
        # appended after the first's, so the order is the same as in one thread
        split=n // 2 if pool is not None else n,
        side_scratch=tuple(np.empty_like(a) for a in scratch),
        ranked=stamp.copy(),
        counters=np.zeros(len(RankCount), dtype=np.int64),
        order=np.empty(capacity, dtype=np.int32),
        sort_tmp=(np.empty(capacity), np.empty(capacity, dtype=np.int32), np.empty(capacity, dtype=np.int32)),
    )
    if relax_from != STRICT:
        work.relaxed.append((relax_from, live_count))
    if pool is not None:
        work.side_mark = np.zeros(n, dtype=np.int64)
        work.side_counters = np.zeros(len(RankCount), dtype=np.int64)
        work.side_candidates = (np.empty(capacity), *(np.empty(capacity, dtype=np.int32) for _ in range(4)))
    return work, channels


def _refit(work: _Work, pos_in: np.ndarray, tri_in: np.ndarray, alive_in: np.ndarray, sheet_copies) -> None:
    """The kept vertices moved closer to the input surface as a whole (refit.py). Locked vertices stay,
    and so do the copies of a vertex split into sheets, which would otherwise come apart, and the
    vertices of open borders, which the collapses keep on their lines (a fit would let them drift)."""
    pos, tri_pos, _, tri_alive, ref = work.mesh[:5]
    kind, flags, _ = work.vertices
    fixed = (kind == LOCKED) | ((flags & (KEEP_POSITION | ON_BORDER)) != 0)
    if sheet_copies is not None:
        fixed |= sheet_copies
    work.refit_rounds = refit_positions(
        pos, pos_in, tri_in, alive_in, tri_pos, tri_alive, ref, fixed, work.quadrics[0], FLIP_COS
    )


def _acc_size(link_ids: np.ndarray) -> int:
    """Length of a thread's float scratch: a quadric sum (9), then 4 per skin link (collapse._skin_cost)."""
    return 9 + 4 * max(link_ids.shape[1], 1)


def _vertex_links(links, tri_pos, tri_wedge, n):
    """Each position vertex's bone links, for its pose quadrics: those of a wedge at it. Vertices are
    welded by position alone, so the wedges at one position may carry different links (a split in the
    weights, which is rare); one of them then stands for all."""
    wedge = np.zeros(n, dtype=np.int64)
    wedge[tri_pos] = tri_wedge
    return links[0][wedge], links[1][wedge]


def _classify(tri_pos, tri_wedge, tri_alive, adjacency, materials, n):
    """The corner lists, and the vertex kinds and flags they give; returns (end of the lists, kind,
    open_edge, flags)."""
    vfirst, vcount, adj = adjacency
    end = fill_corner_lists(tri_pos, tri_alive, vfirst, vcount, adj)
    kind, open_edge = classify_vertices(tri_pos, tri_wedge, vfirst, vcount, adj, n)
    return end, kind, open_edge, vertex_flags(tri_pos, open_edge, materials, n)


def _collapse_passes(work: _Work, lap: _Laps) -> str:
    """Sorted passes until the target; returns the reason the loop ended."""
    st = work.st
    full_rank = False
    while st[State.LIVE] > work.target:
        _report(work)
        _tally(work)
        lap("collapse")
        fresh = work.passes == 0 or full_rank or bool(st[State.OVERFLOW])
        if fresh:
            _rank_all(work, heap=False)
            full_rank = False
            lap("rank")
        else:
            _rank_edges(work, changed_only=True)
            lap("rerank")
        work.passes += 1
        ranked_count = int(st[State.CANDIDATES])
        _sort_candidates(work, ranked_count)
        lap("sort")
        goal = int(st[State.LIVE]) - work.target
        limit = max(int(goal * PASS_FRACTION), PASS_MIN)
        st[State.PASS_REMOVED] = 0
        resume = 0
        in_two = st[State.RELAXED] == STRICT and goal >= PARALLEL_GOAL and st[State.LIVE] >= PARALLEL_LIVE
        if work.pool is not None and in_two:
            _pass_in_two(work, ranked_count, goal, limit)
            if st[State.PASS_REMOVED] > 0:
                resume = ranked_count  # done; else the pass runs again in one thread
        while resume < ranked_count:
            resume, removed = run_pass(
                work.mesh,
                work.adjacency,
                work.quadrics,
                work.vertices,
                work.links,
                work.candidates,
                ranked_count,
                st,
                work.sf,
                work.scratch,
                work.target,
                work.max_error,
                goal,
                resume,
                work.chunk,
                PASS_BOUND,
                limit,
            )
            st[State.PASS_REMOVED] += removed
            if resume < ranked_count:
                _report(work)
        if st[State.PASS_REMOVED] > 0:
            continue
        if not fresh:
            full_rank = True  # ranked afresh once more before giving up: every list pruned, every edge
            continue
        if _by_error(work):
            return "max error reached"
        if _relax(work) or _drop_parts(work):
            full_rank = True  # stuck on seams: let their ends and crossings move too, ranked afresh
            continue
        st[State.REJ_RULE] = 0
        _rank_all(work, heap=False)  # counts every edge the vertex kinds rule out, for the reason
        return _why_stuck(work)  # a pass over every remaining edge collapsed nothing
    return "target reached"


def _collapse_heap(work: _Work) -> str:
    """The strict greedy order until the target; returns the reason the loop ended."""
    st = work.st
    _rank_all(work, heap=True)
    rounds = 0
    while True:
        _report(work)
        status = run_collapses(
            work.mesh,
            work.adjacency,
            work.quadrics,
            work.vertices,
            work.links,
            work.candidates,
            work.hid,
            work.mark,
            st,
            work.sf,
            work.scratch,
            work.target,
            work.max_error,
            work.chunk,
        )
        if status == TARGET:
            return "target reached"
        if status == FULL:
            _rank_all(work, heap=True)  # the candidate pool ran out: rebuild it from the live edges
        elif status == EXHAUSTED:
            rounds += 1
            stuck = st[State.SINCE] == 0 or rounds > HEAP_ROUNDS
            if stuck and _by_error(work):
                return "max error reached"
            if stuck and (_relax(work) or _drop_parts(work)):
                rounds = 0  # stuck on seams: let their ends and crossings move too
            elif stuck:
                return _why_stuck(work)  # a full round of every remaining edge collapsed nothing
            _tally(work)
            _rank_all(work, heap=True)  # collapses that were blocked may be allowed now that neighbours moved


def _rank_all(work: _Work, heap: bool) -> None:
    """Rank every live edge afresh (and heap them, for the heap strategy)."""
    _rank_edges(work, changed_only=False)
    if heap:
        heapify(work.candidates[0], work.hid, int(work.st[State.CANDIDATES]))
    work.st[State.SINCE] = 0


def _rank_edges(work: _Work, changed_only: bool) -> None:
    """Rank the edges into the candidate arrays, in two spans of vertices at once when there is a pool;
    `changed_only` keeps the candidates whose ends did not move and ranks only the edges that did."""
    st, counters, pool = work.st, work.counters, work.pool
    n = len(work.mark)
    ranking = (work.mesh, work.adjacency, work.quadrics, work.vertices, work.ranked, int(st[State.RELAXED]))
    if pool is not None:
        future = pool.submit(
            rank_span,
            work.split,
            n,
            changed_only,
            *ranking,
            work.side_mark,
            work.side_counters,
            work.side_candidates,
            0,
            np.zeros(_acc_size(work.links[0])),
        )
    # re-ranking keeps the candidates whose ends did not move (while the second span starts)
    stamp = work.vertices[2]
    end = keep_unchanged(stamp, work.candidates, int(st[State.CANDIDATES])) if changed_only else 0
    counters[RankCount.TAG] = st[State.TAG]  # mark's tags, which the heap's re-ranking shares
    end = rank_span(
        0, work.split, changed_only, *ranking, work.mark, counters, work.candidates, end, work.scratch[0]
    )
    st[State.TAG] = counters[RankCount.TAG]
    if pool is not None:
        extra = future.result()
        if end + extra > len(work.candidates[0]):
            counters[RankCount.OVERFLOW] = 1
        else:
            for target_array, side_array in zip(work.candidates, work.side_candidates, strict=True):
                target_array[end : end + extra] = side_array[:extra]
            end += extra
        counters[RankCount.FORBIDDEN :] += work.side_counters[RankCount.FORBIDDEN :]
        work.side_counters[RankCount.FORBIDDEN :] = 0
    st[State.CANDIDATES] = st[State.POOL] = end
    st[State.REJ_RULE] += counters[RankCount.FORBIDDEN]
    st[State.OVERFLOW] = counters[RankCount.OVERFLOW]
    counters[RankCount.FORBIDDEN :] = 0  # the counts; the tag goes on
    work.ranked[:] = stamp


def _sort_candidates(work: _Work, count: int) -> None:
    """Sort the first `count` candidates by cost, in place; the arrays move on two threads at once."""
    hkey, ea, eb, esa, esb = work.candidates
    order, (tmp_key, tmp_a, tmp_b) = work.order, work.sort_tmp
    sort_order(hkey, count, SORT_MANTISSA_BITS, np.zeros(1 << 16 | 1, dtype=np.int64), order)

    def move(arrays) -> None:
        for values in arrays:
            permute(order, count, values, tmp_key if values.dtype == np.float64 else tmp_a)

    if work.pool is None:
        move(work.candidates)
        return
    future = work.pool.submit(move, (eb, esa, esb))
    for values, tmp in ((hkey, tmp_key), (ea, tmp_b)):
        permute(order, count, values, tmp)
    future.result()


def _pass_in_two(work: _Work, count: int, goal: int, limit: int) -> None:
    """One sorted pass on two threads, each over the collapses inside its own span of vertices (the split
    moves from pass to pass, so that no neighbourhood waits long). The spans share no triangle, wedge or
    vertex a collapse writes, so the result does not depend on timing."""
    st = work.st
    n = len(work.mark)
    adj = work.adjacency[2]
    budget = min(limit, int(st[State.LIVE]) - work.target)
    split_at = int(n * (0.5 + 0.15 * (work.passes % 3 - 1)))
    # room for each span's merged lists: a collapse writes about 13 entries and removes 2 triangles
    if len(adj) - st[State.ADJ_END] < 8 * budget:
        rebuild_adjacency(work.mesh[1], work.mesh[3], work.adjacency, st)
    middle = int(st[State.ADJ_END] + (len(adj) - st[State.ADJ_END]) // 2)
    live = int(st[State.LIVE])
    first_share = budget * split_at // n
    spans = []
    for first, last, lists_from, lists_to, share in (
        (0, split_at, int(st[State.ADJ_END]), middle, first_share),
        (split_at, n, middle, len(adj), budget - first_share),
    ):
        span_st = st.copy()
        span_st[State.SPAN_LO], span_st[State.SPAN_HI] = first, last
        span_st[State.ADJ_END], span_st[State.ADJ_LIMIT] = lists_from, lists_to
        spans.append((span_st, share))
    side_sf = work.sf.copy()

    def span_pass(span_st, share, span_sf, span_scratch):
        run_pass(
            work.mesh,
            work.adjacency,
            work.quadrics,
            work.vertices,
            work.links,
            work.candidates,
            count,
            span_st,
            span_sf,
            span_scratch,
            live - share,
            work.max_error,
            goal,
            0,
            count,
            PASS_BOUND,
            share,
        )

    future = work.pool.submit(span_pass, *spans[1], side_sf, work.side_scratch)
    span_pass(*spans[0], work.sf, work.scratch)
    future.result()
    work.sf[0] = max(work.sf[0], side_sf[0])
    (first_st, _), (second_st, _) = spans
    for slot in (
        State.DONE,
        State.SINCE,
        State.REJ_FLIP,
        State.REJ_LINK,
        State.REJ_ERROR,
        State.REJ_RULE,
        State.DEFERRED,
    ):
        st[slot] += first_st[slot] + second_st[slot] - 2 * st[slot]
    removed = 2 * live - first_st[State.LIVE] - second_st[State.LIVE]
    st[State.LIVE] = live - removed
    st[State.PASS_REMOVED] = removed
    st[State.ADJ_END] = second_st[State.ADJ_END]  # the second span's lists lie after the first's


def _report(work: _Work) -> None:
    """Progress to the caller, and Cancelled if it asked to stop."""
    if work.cancel is not None and work.cancel.is_set():
        raise Cancelled("simplification cancelled")
    if work.progress:
        work.progress(_done(work))


def _done(work: _Work) -> float:
    done = (work.triangles_in - work.st[State.LIVE]) / work.wanted
    return min(max(float(done), 0.0), 1.0) * 0.999


_REJECTED = {"flip": State.REJ_FLIP, "link": State.REJ_LINK, "rule": State.REJ_RULE, "error": State.REJ_ERROR}


def _tally(work: _Work) -> None:
    """Add the guards' counters to the totals (info["rejected"]) and clear them: the counters tell why the
    last round stopped."""
    for name, slot in _REJECTED.items():
        work.rejected[name] += int(work.st[slot])
        work.st[slot] = 0


def _relax(work: _Work) -> bool:
    """Loosen the vertex rules one level when nothing else can move; False when none is left.

    1: seam ends and crossings (COMPLEX) move onto a neighbour whose wedges take theirs;
    2: any vertex off its seam, across uv islands (corners keep a uv of their own island);
    3: across material borders too. Open borders, non-manifold spots and the guards never relax.
    """
    if not work.relax_seams:
        return False
    st = work.st
    if st[State.RELAXED] == STRICT and work.progress is not None:
        work.progress.blocked(_done(work))  # a second run follows (`_run_engine`)
    tri_pos, tri_alive = work.mesh[1], work.mesh[3]
    kind, flags, _ = work.vertices
    live = _live_vertices(tri_pos, tri_alive, len(kind))
    level = int(st[State.RELAXED])
    while level < FREE_MATERIALS:
        level += 1
        if level == COMPLEX_FREE and not np.any((kind == COMPLEX) & live):
            continue  # no seam end or crossing left to move
        if level == FREE_MATERIALS and not np.any((flags & MATERIAL_BORDER != 0) & live):
            continue  # no material border to cross
        break
    else:
        return False
    st[State.RELAXED] = level
    work.relaxed.append((level, int(st[State.LIVE])))
    log.info(
        "stuck at %d triangles on uv seams and material borders: relaxing to level %d", st[State.LIVE], level
    )
    return True


def _by_error(work: _Work) -> bool:
    """Did the error bound stop the last round? Then relaxing seams is no help."""
    return work.error_limited and work.st[State.REJ_ERROR] > 0


def _drop_parts(work: _Work) -> bool:
    """With allow_drop_parts, when nothing else can move: drop whole separate parts, the smallest by
    area first, as long as each leaves at least the target (less 2); False when none was dropped."""
    st = work.st
    if work.keep_parts or st[State.LIVE] <= work.target:
        return False
    pos, tri_pos, _, tri_alive, _, tri_mat, mat_live = work.mesh
    label = part_labels(tri_pos, tri_alive, len(pos))
    live = np.flatnonzero(tri_alive)
    corners = pos[tri_pos.reshape(-1, 3)[live]]
    area = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    parts, inverse = np.unique(label[live], return_inverse=True)
    if len(parts) < 2:
        return False
    part_area = np.bincount(inverse, weights=area)
    part_count = np.bincount(inverse, weights=tri_alive[live].astype(np.float64)).astype(np.int64)
    dropped = 0
    for p in np.argsort(part_area, kind="stable"):
        left = int(st[State.LIVE])
        if left <= work.target or dropped == len(parts) - 1:
            break
        if left - part_count[p] < work.target - 2:
            continue
        doomed = live[inverse == p]
        st[State.LIVE] -= int(tri_alive[doomed].sum(dtype=np.int64))
        np.subtract.at(mat_live, tri_mat[doomed], 1)
        tri_alive[doomed] = 0
        stamp = work.vertices[2]
        stamp[tri_pos.reshape(-1, 3)[doomed].reshape(-1)] = -1  # their vertices are gone: no candidates
        dropped += 1
    if dropped:
        work.dropped += dropped
        log.info("dropped %d separate parts whole to reach the target (allow_drop_parts)", dropped)
    return dropped > 0


def _cores() -> int:
    """The cores this process may run on (`_cores.core_count`; the tests and bench/simplify.py's
    one-core row replace this function)."""
    return core_count()


def _live_vertices(tri_pos: np.ndarray, tri_alive: np.ndarray, n: int) -> np.ndarray:
    """Which position vertices some live triangle still uses."""
    live = np.zeros(n, dtype=np.bool_)
    live[tri_pos.reshape(-1, 3)[tri_alive != 0].reshape(-1)] = True
    return live


def _why_stuck(work: _Work) -> str:
    """Why no collapse is possible (collapse.why_stuck), for info["reason"]."""
    tri_pos, tri_alive = work.mesh[1], work.mesh[3]
    return why_stuck(work.st, work.error_limited, count_parts(tri_pos, tri_alive, len(work.mark)))
