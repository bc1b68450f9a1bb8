"""How far apart two surfaces are: Metro's method (Cignoni, Rocchini, Scopigno 1998).

Both surfaces are sampled uniformly by area (plus, for the maximum, their vertices), and for every sample
the exact distance to the other surface is found: the closest point on each nearby triangle (Ericson,
*Real-Time Collision Detection*, 5.1.5) with a bounding-volume hierarchy over the triangles, so no
sample is compared with more than a few dozen of them. One direction gives the one-sided maximum, mean
and RMS; the symmetric values are the larger of the two directions (the symmetric Hausdorff distance is
that maximum by definition; taking the larger mean and RMS too is what "run it both ways and take the
larger" gives with MeshLab's filter). Values relative to A's bounding-box diagonal are given as well.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from ._cores import core_count
from ._jit import jit
from .model import Animation, Mesh, Model

LEAF_SIZE = 4  # triangles per leaf of the hierarchy
# A search of this many points or more runs on two threads, each over half of them, where the process
# may use two cores (a batch worker pinned to one runs one). Measured (in-process, best of 3, side by
# side, 2 cores): the goblin against its 25% LOD posed at 16 frames 2,039 -> 1,211 ms, the bunny
# against its 10% LOD (surface_distance, 200,000 samples) 560 -> 317 ms; the figures are the same to
# the bit. Searching the points in Morton order as well saved 11% on one thread and nothing on two
# (the sort costs what the caches gain). Halving pays from a few hundred points on: the dwarf's surface
# (1,896 triangles), best of 30, one thread against two: 500 points 0.46 / 0.38 ms, 1,000 1.05 / 0.72,
# 4,000 5.1 / 2.7, 16,000 17.2 / 10.6 (2026-12-18); the engine's choice between its two runs measures
# about 2 points per triangle
THREAD_MIN = 1_000


@jit
def point_triangle_distance2(p, a, b, c):
    """Squared distance from point p to triangle abc (each a length-3 array); exact, except that a sliver
    thinner than a millionth of a radian counts as the segments of its edges."""
    return _pt_tri2(p[0], p[1], p[2], a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2])


@jit
def _pt_tri2(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    # scalars, not array views: a view costs a reference count, which was most of the query time
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    nx, ny, nz = aby * acz - abz * acy, abz * acx - abx * acz, abx * acy - aby * acx
    # a triangle whose corners are on a line (to a millionth of a radian): the nearest of its three edges.
    # The region tests below assume a true triangle; on a line their rounding noise can pick a wrong region
    if nx * nx + ny * ny + nz * nz <= 1e-12 * (abx * abx + aby * aby + abz * abz) * (
        acx * acx + acy * acy + acz * acz
    ):
        return min(
            _segment2(px, py, pz, ax, ay, az, bx, by, bz),
            _segment2(px, py, pz, bx, by, bz, cx, cy, cz),
            _segment2(px, py, pz, cx, cy, cz, ax, ay, az),
        )
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:  # vertex region a
        return apx * apx + apy * apy + apz * apz
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:  # vertex region b
        return bpx * bpx + bpy * bpy + bpz * bpz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:  # edge region ab
        v = d1 / (d1 - d3)
        return _dist2(px, py, pz, ax + v * abx, ay + v * aby, az + v * abz)
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:  # vertex region c
        return cpx * cpx + cpy * cpy + cpz * cpz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:  # edge region ac
        w = d2 / (d2 - d6)
        return _dist2(px, py, pz, ax + w * acx, ay + w * acy, az + w * acz)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0 and (d4 - d3) + (d5 - d6) > 0.0:  # edge region bc
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return _dist2(px, py, pz, bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz))
    denom = va + vb + vc
    v = vb / denom
    w = vc / denom
    return _dist2(px, py, pz, ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w)


@jit
def _dist2(px, py, pz, x, y, z):
    dx = px - x
    dy = py - y
    dz = pz - z
    return dx * dx + dy * dy + dz * dz


@jit
def _segment2(px, py, pz, ax, ay, az, bx, by, bz):
    ex, ey, ez = bx - ax, by - ay, bz - az
    e2 = ex * ex + ey * ey + ez * ez
    t = 0.0
    if e2 > 0.0:
        t = ((px - ax) * ex + (py - ay) * ey + (pz - az) * ez) / e2
        t = min(1.0, max(0.0, t))
    return _dist2(px, py, pz, ax + t * ex, ay + t * ey, az + t * ez)


@jit
def _box2(px, py, pz, lo, hi, node):
    """Squared distance from p to an axis-aligned box (0 inside); branch-free, the boxes are many."""
    dx = max(lo[node, 0] - px, 0.0, px - hi[node, 0])
    dy = max(lo[node, 1] - py, 0.0, py - hi[node, 1])
    dz = max(lo[node, 2] - pz, 0.0, pz - hi[node, 2])
    return dx * dx + dy * dy + dz * dz


@jit
def _nearest_distances(points, tree, first_leaf, n_tris, out):
    """out[i] = the distance from points[i] to the nearest triangle of an implicit BVH (see `_Surface`);
    tree = (corners, tlo, thi, lo, hi): corners (M, 9) the three corners of each triangle in BVH order,
    tlo/thi their boxes, lo/hi the nodes' boxes."""
    corners, tlo, thi, lo, hi = tree
    stack = np.empty(128, np.int64)
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        best = np.inf
        stack[0] = 1
        top = 1
        while top > 0:
            top -= 1
            node = stack[top]
            if _box2(px, py, pz, lo, hi, node) >= best:
                continue
            if node >= first_leaf:
                start = (node - first_leaf) * LEAF_SIZE
                for t in range(start, min(start + LEAF_SIZE, n_tris)):
                    if _box2(px, py, pz, tlo, thi, t) >= best:  # cheap test first: most are far
                        continue
                    d = _pt_tri2(
                        px,
                        py,
                        pz,
                        corners[t, 0],
                        corners[t, 1],
                        corners[t, 2],
                        corners[t, 3],
                        corners[t, 4],
                        corners[t, 5],
                        corners[t, 6],
                        corners[t, 7],
                        corners[t, 8],
                    )
                    if d < best:
                        best = d
                continue
            left = 2 * node
            dl = _box2(px, py, pz, lo, hi, left)
            dr = _box2(px, py, pz, lo, hi, left + 1)
            if dl <= dr:  # the nearer child on top, so it is searched first and prunes the other
                stack[top] = left + 1
                stack[top + 1] = left
            else:
                stack[top] = left
                stack[top + 1] = left + 1
            top += 2
        out[i] = math.sqrt(best)


_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _second_thread() -> ThreadPoolExecutor | None:
    """The thread a large search shares its points with, where this process may use two cores."""
    global _POOL
    if core_count() < 2:
        return None
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(1, thread_name_prefix="meshreducer-metrics")
        return _POOL


@jit
def _median_split_order(centroids, first_leaf):
    """A triangle order for the implicit tree of `_Surface`: every node's index range is split at its middle
    leaf, and the triangles are partitioned there along the longest axis of their centroids (a kd
    median split, done by selection instead of sorting, so the layout stays a complete tree)."""
    n = centroids.shape[0]
    perm = np.arange(n)
    stack = np.empty((128, 2), np.int64)
    stack[0, 0] = 0
    stack[0, 1] = first_leaf
    top = 1
    while top > 0:
        top -= 1
        la = stack[top, 0]
        lb = stack[top, 1]
        a = min(la * LEAF_SIZE, n)
        b = min(lb * LEAF_SIZE, n)
        if lb - la <= 1 or b - a <= LEAF_SIZE:
            continue
        lm = (la + lb) // 2
        m = min(lm * LEAF_SIZE, n)
        if m < b:
            lo0 = np.full(3, np.inf)
            hi0 = np.full(3, -np.inf)
            for i in range(a, b):
                for k in range(3):
                    x = centroids[perm[i], k]
                    lo0[k] = min(lo0[k], x)
                    hi0[k] = max(hi0[k], x)
            axis = np.int64(0)  # (not a literal 0: see `_jit`)
            for k in range(1, 3):
                if hi0[k] - lo0[k] > hi0[axis] - lo0[axis]:
                    axis = k
            _select(perm, centroids, axis, a, b - 1, m)
            stack[top, 0] = lm
            stack[top, 1] = lb
            top += 1
        stack[top, 0] = la
        stack[top, 1] = lm
        top += 1
    return perm


@jit
def _select(perm, centroids, axis, lo, hi, m):
    """Reorder perm[lo..hi] so that keys before index m are <= the key at m <= the keys after it."""
    while lo < hi:
        pivot = centroids[perm[(lo + hi) // 2], axis]
        i = lo
        j = hi
        while i <= j:
            while centroids[perm[i], axis] < pivot:
                i += 1
            while centroids[perm[j], axis] > pivot:
                j -= 1
            if i <= j:
                perm[i], perm[j] = perm[j], perm[i]
                i += 1
                j -= 1
        if m <= j:
            hi = j
        elif m >= i:
            lo = i
        else:
            break


def _corner_bounds(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # three elementwise passes: numpy's reduce over the middle axis of (M, 3, 3) is several times slower
    lo = np.minimum(np.minimum(corners[:, 0], corners[:, 1]), corners[:, 2])
    hi = np.maximum(np.maximum(corners[:, 0], corners[:, 1]), corners[:, 2])
    return lo, hi


class _Surface:
    """A mesh's triangles in a bounding-volume hierarchy: a complete binary tree stored as a heap (node i
    has children 2i and 2i + 1) over leaves of LEAF_SIZE triangles, ordered by median splits."""

    def __init__(self, mesh: Mesh):
        corners = mesh.positions[mesh.triangles]
        self.count = len(corners)
        n_leaves = max(1, -(-self.count // LEAF_SIZE))
        self.first_leaf = 1 << max(0, (n_leaves - 1).bit_length())
        centroids = (corners[:, 0] + corners[:, 1] + corners[:, 2]) / 3.0
        corners = corners[_median_split_order(centroids, self.first_leaf)]
        self.tri_lo, self.tri_hi = _corner_bounds(corners)
        self.corners = np.ascontiguousarray(corners.reshape(-1, 9))
        pad = n_leaves * LEAF_SIZE - self.count
        leaf_lo = np.r_[self.tri_lo, np.full((pad, 3), np.inf)].reshape(n_leaves, LEAF_SIZE, 3)
        leaf_hi = np.r_[self.tri_hi, np.full((pad, 3), -np.inf)].reshape(n_leaves, LEAF_SIZE, 3)
        lo = np.full((2 * self.first_leaf, 3), np.inf)
        hi = np.full((2 * self.first_leaf, 3), -np.inf)
        lo[self.first_leaf : self.first_leaf + n_leaves] = leaf_lo.min(axis=1)
        hi[self.first_leaf : self.first_leaf + n_leaves] = leaf_hi.max(axis=1)
        level = self.first_leaf
        while level > 1:
            half = level // 2
            lo[half:level] = np.minimum(lo[level : 2 * level : 2], lo[level + 1 : 2 * level : 2])
            hi[half:level] = np.maximum(hi[level : 2 * level : 2], hi[level + 1 : 2 * level : 2])
            level = half
        self.lo, self.hi = lo, hi

    def distances(self, points: np.ndarray) -> np.ndarray:
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if self.count == 0:
            return np.full(len(points), np.inf)
        out = np.empty(len(points))
        tree = (self.corners, self.tri_lo, self.tri_hi, self.lo, self.hi)
        pool = _second_thread() if len(points) >= THREAD_MIN else None
        if pool is None:
            _nearest_distances(points, tree, self.first_leaf, self.count, out)
            return out
        half = len(points) // 2  # (each thread writes the distances of its own points)
        rest = (points[half:], tree, self.first_leaf, self.count, out[half:])
        other = pool.submit(_nearest_distances, *rest)
        _nearest_distances(points[:half], tree, self.first_leaf, self.count, out[:half])
        other.result()
        return out


def distances_to_surface(points: np.ndarray, mesh: Mesh) -> np.ndarray:
    """Exact distance from each point (N, 3) to the nearest triangle of `mesh`."""
    return _Surface(mesh).distances(points)


def _used_vertices(mesh: Mesh) -> np.ndarray:
    used = np.zeros(mesh.vertex_count, np.bool_)
    used[mesh.triangles.ravel()] = True
    return np.flatnonzero(used)


def sample_surface(mesh: Mesh, count: int, rng: np.random.Generator) -> np.ndarray:
    """`count` points uniformly distributed over the mesh's area (triangles drawn by area, then uniform
    barycentric coordinates)."""
    corners = mesh.positions[mesh.triangles]
    area = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    total = area.sum()
    if count <= 0 or total <= 0:
        return np.zeros((0, 3))
    cumulative = np.cumsum(area)
    which = np.searchsorted(cumulative, rng.random(count) * cumulative[-1], side="right")
    which = np.minimum(which, len(area) - 1)
    r1 = np.sqrt(rng.random(count))
    r2 = rng.random(count)
    a, b, c = corners[which, 0], corners[which, 1], corners[which, 2]
    return (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c


class _Side:
    """What one surface brings to a distance whatever the other is: its hierarchy, its area samples and
    the vertices measured for the maximum. Built in the order `surface_distance` draws its random
    numbers, so a side kept for reuse gives the same figures as one built anew."""

    def __init__(self, mesh: Mesh, samples: int, rng: np.random.Generator, vertices: bool):
        self.mesh = mesh
        self.surface = _Surface(mesh)
        self.points = sample_surface(mesh, samples, rng)
        used = _used_vertices(mesh)
        corners = mesh.positions[used]
        self.diagonal = float(np.linalg.norm(corners.max(axis=0) - corners.min(axis=0))) if len(used) else 0.0
        self.corners = None
        if vertices and mesh.triangle_count:
            if len(used) > samples:  # the maximum needs the corners, not all of a dense mesh's vertices
                corners = mesh.positions[rng.choice(used, samples, replace=False)]
            self.corners = corners

    def nbytes(self) -> int:
        s = self.surface
        arrays = (s.corners, s.tri_lo, s.tri_hi, s.lo, s.hi, self.points, self.mesh.positions)
        return sum(x.nbytes for x in arrays) + (0 if self.corners is None else self.corners.nbytes)

    def towards(self, other: _Side) -> dict:
        """One direction: from this side's samples (and vertices, for the maximum) to `other`'s surface."""
        d = other.surface.distances(self.points)
        worst = float(d.max()) if len(d) else 0.0
        if self.corners is not None:
            worst = max(worst, float(other.surface.distances(self.corners).max()))
        return {
            "max": worst,
            "mean": float(d.mean()) if len(d) else 0.0,
            "rms": float(np.sqrt(np.mean(d * d))) if len(d) else 0.0,
        }


def _between(a: _Side, b: _Side, samples: int) -> dict:
    one_sided = {"a_to_b": a.towards(b), "b_to_a": b.towards(a)}
    scale = 1.0 / a.diagonal if a.diagonal > 0 else math.nan
    result: dict = {
        "hausdorff": max(one_sided["a_to_b"]["max"], one_sided["b_to_a"]["max"]),
        "mean": max(one_sided["a_to_b"]["mean"], one_sided["b_to_a"]["mean"]),
        "rms": max(one_sided["a_to_b"]["rms"], one_sided["b_to_a"]["rms"]),
    }
    for key in ("hausdorff", "mean", "rms"):
        result[key + "_rel"] = result[key] * scale
    result.update(one_sided)
    result["diagonal"] = a.diagonal
    result["samples"] = samples
    return result


def surface_distance(
    a: Mesh, b: Mesh, *, samples: int = 200_000, seed: int = 0, vertices: bool = True
) -> dict:
    """Symmetric Hausdorff, mean and RMS distance between the surfaces of `a` and `b` (Metro's method).

    `samples` area-uniform points on each surface (seeded); with `vertices`, the used vertices of each
    mesh (at most `samples` of them, drawn at random) are also measured, for the maxima only (mean and
    RMS stay area-weighted). Keys: ``hausdorff``,
    ``mean``, ``rms`` (symmetric: the larger direction), the same with ``_rel`` (divided by A's
    bounding-box diagonal), ``a_to_b`` and ``b_to_a`` (dicts of ``max``, ``mean``, ``rms``),
    ``diagonal`` and ``samples``.
    """
    rng = np.random.default_rng(seed)
    side_a = _Side(a, samples, rng, vertices)
    return _between(side_a, _Side(b, samples, rng, vertices), samples)


# LOD0's posed surfaces a PosedReference keeps for the next model measured against it; past this, a
# frame's is built anew each time (a 150k-triangle LOD0 takes about 27 MB a frame)
REFERENCE_BYTES = 512 * 2**20


class PosedReference:
    """Model A skinned at the frames `posed_distance` measures, prepared once for many models B (the
    levels of a LOD chain): per frame, A's posed surface hierarchy, area samples and vertices. The
    figures are those `posed_distance(a, b, ...)` gives with the same arguments (the random draws for
    A come first in each frame, so they are the same whatever B is).

    Without animations (`animations=()`) or for an unskinned A, the one "frame" is the bind pose, as
    `surface_distance(a.mesh, b.mesh)` measures it.
    """

    def __init__(
        self,
        a: Model,
        animations: Sequence[Animation | str | int] | None = None,
        *,
        frames: str | int | Sequence[float] = 16,
        samples: int = 50_000,
        seed: int = 0,
        byte_budget: int = REFERENCE_BYTES,
    ):
        self.a = a
        self.samples = samples
        self.seed = seed
        self.budget = byte_budget
        self.posed = animations is None or len(animations) > 0
        if self.posed:
            if a.skeleton is None or a.mesh.bone_ids is None:
                raise ValueError("posed distance needs two skinned models (skeletons and bone links)")
            chosen = [
                a.animation(x) for x in (range(len(a.animations)) if animations is None else animations)
            ]
            if not chosen:
                raise ValueError("posed distance needs an animation; the model has none")
            self.jobs = [
                (animation, float(f)) for animation in chosen for f in _frame_numbers(animation, frames)
            ]
        else:
            self.jobs = [(None, 0.0)]
        self.diagonal = a.mesh.diagonal()
        self._kept: dict[int, tuple[_Side, dict]] = {}
        self._bytes = 0

    def _side(self, i: int) -> tuple[_Side, np.random.Generator]:
        """Frame i's side of A and the random generator in the state it left (B's draws follow)."""
        from .anim import skin_model

        kept = self._kept.get(i)
        if kept is not None:
            side, state = kept
            rng = np.random.default_rng()
            rng.bit_generator.state = state
            return side, rng
        rng = np.random.default_rng(self.seed + i)
        animation, f = self.jobs[i]
        mesh = self.a.mesh
        if animation is not None:
            positions, _ = skin_model(self.a, animation, frame=f)
            mesh = replace(mesh, positions=positions)
        side = _Side(mesh, self.samples, rng, True)
        if self._bytes + side.nbytes() <= self.budget:
            self._kept[i] = (side, rng.bit_generator.state)
            self._bytes += side.nbytes()
        return side, rng

    def distance(self, b: Model, progress: Callable[[float], None] | None = None) -> dict:
        """`posed_distance(a, b)` with this reference's animations, frames, samples and seed."""
        from .anim import skin_model
        from .model import attach_animation

        if not self.posed:
            side_a, rng = self._side(0)
            return _between(side_a, _Side(b.mesh, self.samples, rng, True), self.samples)
        if b.skeleton is None or b.mesh.bone_ids is None:
            raise ValueError("posed distance needs two skinned models (skeletons and bone links)")
        theirs: dict[int, Animation] = {}
        place = {id(x): i for i, x in enumerate(self.a.animations)}
        for animation, _ in self.jobs:
            if id(animation) not in theirs:
                # B's animation at A's place where the names agree there (a LOD's copies, even of two
                # of one name: a glb's own and an SMD of it), else the first of A's name
                i = place.get(id(animation), -1)
                if 0 <= i < len(b.animations) and b.animations[i].name == animation.name:
                    other = b.animations[i]
                else:
                    other = next((x for x in b.animations if x.name == animation.name), None)
                theirs[id(animation)] = (
                    other if other is not None else attach_animation(animation, b.skeleton)
                )
        scale = 1.0 / self.diagonal if self.diagonal > 0 else math.nan

        def frame(i: int) -> dict:
            animation, f = self.jobs[i]
            side_a, rng = self._side(i)
            # B's animation at the same frame where it holds as many (an SMD's rate is only assumed: the
            # goblin's SMD reads at 30 fps, its glb says 24), else at the same time (a tool resampled it)
            other = theirs[id(animation)]
            keys = other if other.frame_count == animation.frame_count else animation
            when = float(np.interp(f, np.arange(keys.frame_count), keys.key_times()))
            pb, _ = skin_model(b, other, when, loop=False)
            d = _between(side_a, _Side(replace(b.mesh, positions=pb), self.samples, rng, True), self.samples)
            row = {"animation": animation.name, "frame": f}
            for key in ("hausdorff", "mean", "rms"):
                row[key] = d[key]
                row[key + "_rel"] = d[key] * scale
            return row

        per_frame = []
        for i in range(len(self.jobs)):
            per_frame.append(frame(i))
            if progress is not None:
                progress(len(per_frame) / len(self.jobs))
        result: dict = {
            "frames": per_frame,
            "hausdorff": max(r["hausdorff"] for r in per_frame),
            "mean": float(np.mean([r["mean"] for r in per_frame])),
            "rms": float(np.sqrt(np.mean([r["rms"] ** 2 for r in per_frame]))),
            "diagonal": self.diagonal,
            "samples": self.samples,
        }
        for key in ("hausdorff", "mean", "rms"):
            result[key + "_rel"] = result[key] * scale
        return result


def _frame_numbers(animation: Animation, frames: str | int | Sequence[float]) -> np.ndarray:
    last = animation.frame_count - 1
    if isinstance(frames, str):
        if frames != "all":
            raise ValueError(f"frames must be 'all', a number or a list, not {frames!r}")
        return np.arange(last + 1, dtype=np.float64)
    if isinstance(frames, int | np.integer):
        return np.unique(np.round(np.linspace(0, last, max(int(frames), 1))))
    return np.asarray(frames, dtype=np.float64)


def posed_distance(
    a: Model,
    b: Model,
    animations: Sequence[Animation | str | int] | None = None,
    *,
    frames: str | int | Sequence[float] = 16,
    samples: int = 50_000,
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
) -> dict:
    """How far apart two skinned models are while they animate: `surface_distance` between A and B
    skinned in the same poses of the same animations (frames of A's animation; B's is played at the
    same frame where it has as many frames, else at the time of that frame, whatever keys it holds).

    `animations`: A's animations (objects, names or indices; all of them by default); an animation B
    does not have (by name) is attached to B's skeleton, matching bones by name. `frames`: "all", a
    number N (N evenly spaced frames of each animation, the first and last included) or a list of
    frame numbers. Keys: ``frames`` (per frame: animation, frame, hausdorff, mean, rms and their
    ``_rel``), and over all frames ``hausdorff`` (the worst), ``mean``, ``rms`` (the root mean square
    of the frames' RMS), each with ``_rel`` (divided by A's bind-pose diagonal), ``diagonal``. To
    measure several models against one A, `PosedReference` prepares A's posed surfaces once.
    """
    if a.skeleton is None or b.skeleton is None or a.mesh.bone_ids is None or b.mesh.bone_ids is None:
        raise ValueError("posed distance needs two skinned models (skeletons and bone links)")
    if animations is not None and len(animations) == 0:
        raise ValueError("posed distance needs an animation; none was given")
    # nothing is kept: each frame's side of A is used once
    reference = PosedReference(a, animations, frames=frames, samples=samples, seed=seed, byte_budget=0)
    return reference.distance(b, progress)
