"""Surface distance (Metro's method): exact cases, the point-triangle kernel, and MeshLab's filter."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from meshreducer.metrics import distances_to_surface, point_triangle_distance2, surface_distance
from meshreducer.model import Mesh


def mesh_of(vertices, faces) -> Mesh:
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces)
    return Mesh(vertices, np.zeros_like(vertices), np.zeros((len(vertices), 2)), faces, np.zeros(len(faces)))


def plane(n: int = 10, z: float = 0.0) -> Mesh:
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    pos = np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]
    i = (np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]).ravel()
    return mesh_of(pos, np.r_[np.c_[i, i + 1, i + n + 2], np.c_[i, i + n + 2, i + n + 1]])


def cube(side: float) -> Mesh:
    box = trimesh.creation.box(extents=(side, side, side))
    return mesh_of(box.vertices, box.faces)


def reference_distance(p, a, b, c) -> float:
    """Closest point by another route: the projection onto the plane when it falls inside, else the
    nearest of the three edges as segments."""

    def segment(p, u, v):
        e = v - u
        t = 0.0 if e @ e == 0 else np.clip((p - u) @ e / (e @ e), 0, 1)
        return np.linalg.norm(p - (u + t * e))

    best = min(segment(p, a, b), segment(p, b, c), segment(p, c, a))
    n = np.cross(b - a, c - a)
    if np.linalg.norm(n) > 1e-9:
        n = n / np.linalg.norm(n)
        q = p - ((p - a) @ n) * n
        inside = all(np.cross(v - u, q - u) @ n >= 0 for u, v in ((a, b), (b, c), (c, a)))
        if inside:
            best = min(best, abs((p - a) @ n))
    return best


coordinate = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
point = st.tuples(coordinate, coordinate, coordinate).map(np.array)


@settings(max_examples=400, deadline=None)
@given(p=point, a=point, b=point, c=point)
def test_point_triangle_distance_matches_reference(p, a, b, c):
    got = np.sqrt(point_triangle_distance2(p, a, b, c))
    assert got == pytest.approx(reference_distance(p, a, b, c), rel=1e-7, abs=1e-7)


@settings(max_examples=100, deadline=None)
@given(p=point, a=point, b=point, t=st.floats(-2, 2))
def test_point_distance_to_a_collapsed_triangle_is_to_its_segment(p, a, b, t):
    c = a + t * (b - a)  # all three corners on one line
    got = np.sqrt(point_triangle_distance2(p, a, b, c))
    assert got == pytest.approx(reference_distance(p, a, b, c), rel=1e-6, abs=1e-6)


def test_nearest_triangle_search_matches_brute_force():
    rng = np.random.default_rng(3)
    sphere = trimesh.creation.icosphere(3)
    mesh = mesh_of(sphere.vertices + rng.normal(scale=0.02, size=sphere.vertices.shape), sphere.faces)
    points = rng.normal(size=(300, 3)) * rng.uniform(0.2, 3, size=(300, 1))
    got = distances_to_surface(points, mesh)
    corners = mesh.positions[mesh.triangles]
    brute = [min(np.sqrt(point_triangle_distance2(p, *tri)) for tri in corners) for p in points]
    assert np.allclose(got, brute, rtol=0, atol=1e-12)


def test_a_large_search_splits_over_two_threads_with_the_same_distances(monkeypatch):
    from meshreducer import metrics

    sphere = trimesh.creation.icosphere(subdivisions=4)
    surface = metrics._Surface(mesh_of(sphere.vertices, sphere.faces))
    points = np.random.default_rng(3).normal(size=(30_000, 3))
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    shared = []
    submit = metrics._second_thread().submit
    monkeypatch.setattr(metrics._second_thread(), "submit", lambda *a: shared.append(len(a[1])) or submit(*a))
    two = surface.distances(points)
    assert shared == [15_000]  # the second thread took the second half
    monkeypatch.setattr(metrics, "THREAD_MIN", 10**9)
    one = surface.distances(points)
    assert np.array_equal(one, two)
    np.testing.assert_allclose(one, np.abs(np.linalg.norm(points, axis=1) - 1.0), atol=0.01)
    # a process that may use one core (a batch worker pinned to its own) searches on one thread
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert metrics._second_thread() is None


def test_identical_meshes_are_zero_apart():
    mesh = cube(1.0)
    r = surface_distance(mesh, mesh.copy(), samples=5000)
    assert r["hausdorff"] < 1e-12 and r["rms"] < 1e-12 and r["mean"] < 1e-12


def test_plane_offset_by_d():
    d = 0.125
    r = surface_distance(plane(z=0.0), plane(z=d), samples=5000)
    for key in ("hausdorff", "mean", "rms"):
        assert r[key] == pytest.approx(d, rel=1e-9)
        assert r[key + "_rel"] == pytest.approx(d / np.sqrt(2), rel=1e-9)
    for side in ("a_to_b", "b_to_a"):
        assert r[side]["max"] == pytest.approx(d, rel=1e-9)


def test_unit_cube_and_a_half_size_cube():
    r = surface_distance(cube(1.0), cube(0.5), samples=100_000, seed=1)
    # the small cube's points are all a quarter from the big one
    assert r["b_to_a"]["max"] == pytest.approx(0.25, rel=1e-9)
    assert r["b_to_a"]["mean"] == pytest.approx(0.25, rel=1e-9)
    # the big cube's corners are farthest: (0.25, 0.25, 0.25) from the small cube's corner
    assert r["hausdorff"] == pytest.approx(0.25 * np.sqrt(3), rel=1e-9)
    # the big cube's mean distance, integrated over one face on a fine grid
    u = (np.arange(2000) + 0.5) / 2000 - 0.5
    x, y = np.meshgrid(u, u)
    dist = np.sqrt(np.maximum(np.abs(x) - 0.25, 0) ** 2 + np.maximum(np.abs(y) - 0.25, 0) ** 2 + 0.25**2)
    assert r["a_to_b"]["mean"] == pytest.approx(dist.mean(), rel=0.01)
    assert r["a_to_b"]["rms"] == pytest.approx(np.sqrt((dist**2).mean()), rel=0.01)
    assert r["mean"] == r["a_to_b"]["mean"] and r["diagonal"] == pytest.approx(np.sqrt(3))


def test_same_seed_same_numbers():
    a, b = cube(1.0), cube(0.7)
    assert surface_distance(a, b, samples=2000, seed=4) == surface_distance(a, b, samples=2000, seed=4)


def test_empty_target_is_infinitely_far():
    assert np.isinf(
        distances_to_surface(np.zeros((2, 3)), mesh_of(np.zeros((0, 3)), np.zeros((0, 3), int)))
    ).all()


def test_agrees_with_meshlab_on_the_bunny(corpus):
    pymeshlab = pytest.importorskip("pymeshlab")
    from meshreducer.simplify.shortest_edge import simplify_mesh

    b = trimesh.load(corpus / "bunny" / "bunny.obj", force="mesh", process=False)
    a = mesh_of(b.vertices, b.faces)
    reduced, _ = simplify_mesh(a, a.triangle_count // 10)
    ours = surface_distance(a, reduced, samples=200_000)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(a.positions, a.triangles))
    ms.add_mesh(pymeshlab.Mesh(reduced.positions, reduced.triangles))
    theirs = [
        ms.get_hausdorff_distance(
            sampledmesh=i, targetmesh=1 - i, samplenum=200_000, samplevert=False, sampleface=True
        )
        for i in (0, 1)
    ]
    assert ours["a_to_b"]["rms"] == pytest.approx(theirs[0]["RMS"], rel=0.05)
    assert ours["b_to_a"]["rms"] == pytest.approx(theirs[1]["RMS"], rel=0.05)
    assert ours["a_to_b"]["mean"] == pytest.approx(theirs[0]["mean"], rel=0.05)
    assert ours["b_to_a"]["mean"] == pytest.approx(theirs[1]["mean"], rel=0.05)
    assert ours["rms"] == pytest.approx(max(t["RMS"] for t in theirs), rel=0.05)
    assert ours["hausdorff"] == pytest.approx(max(t["max"] for t in theirs), rel=0.05)


def test_a_posed_reference_gives_what_posed_distance_gives():
    from meshreducer.metrics import PosedReference, posed_distance
    from meshreducer.simplify.api import simplify
    from test_pose_aware import bending_cylinder

    model = bending_cylinder(rings=21)
    lods = [simplify(model, ratio=r) for r in (0.5, 0.2)]
    reference = PosedReference(model, frames=3, samples=3_000, seed=5)
    for lod in lods + lods:  # the second round reuses the kept sides of the reference
        shared = reference.distance(lod)
        alone = posed_distance(model, lod, frames=3, samples=3_000, seed=5)
        assert shared["frames"] == alone["frames"]
        assert shared["hausdorff"] == alone["hausdorff"] and shared["rms"] == alone["rms"]
        assert shared["hausdorff"] > 0
    assert len(reference._kept) == len(reference.jobs) == 2  # the bend has 2 frames: 3 asked give both
    # nothing kept past the budget, the same figures
    tight = PosedReference(model, frames=3, samples=3_000, seed=5, byte_budget=0)
    assert (
        tight.distance(lods[1])["frames"]
        == posed_distance(model, lods[1], frames=3, samples=3_000, seed=5)["frames"]
    )
    assert tight._kept == {}
    # without animations: the bind pose, as surface_distance measures it
    bind = PosedReference(model, (), samples=3_000).distance(lods[1])
    assert bind["hausdorff"] == surface_distance(model.mesh, lods[1].mesh, samples=3_000)["hausdorff"]


def test_posed_distance_pairs_b_by_frame_or_by_time():
    """B's own animation of A's name is played at A's frame where it has as many frames (an SMD's rate
    is only assumed, so the same 41 frames may be labelled another fps), else at A's time (a resampled
    copy): an identical surface is 0 apart either way, and a rate change with other frame counts is not."""
    from dataclasses import replace

    from meshreducer import sample
    from meshreducer.metrics import posed_distance

    a = sample.load()
    walk = a.animations[0]
    assert walk.frame_count == 41

    def with_walk(animation):
        b = a.copy()
        b.animations = [animation]
        return b

    relabelled = replace(walk, fps=walk.fps * 0.8)  # the same frames, another rate
    resampled = replace(
        walk, translations=walk.translations[::2], rotations=walk.rotations[::2], fps=walk.fps / 2
    )  # every other frame at half the rate: the same poses at the same times
    sped_up = replace(resampled, fps=walk.fps)  # half the frames at the full rate: twice as fast
    for b, apart in ((relabelled, False), (resampled, False), (sped_up, True)):
        d = posed_distance(a, with_walk(b), frames=5, samples=2_000, seed=1)
        assert len(d["frames"]) == 5
        assert (d["hausdorff_rel"] > 1e-3) == apart, (b.frame_count, b.fps, d["hausdorff_rel"])
        if not apart:
            assert d["hausdorff_rel"] < 1e-9


def test_posed_distance_pairs_two_animations_of_one_name_by_place():
    """A model with two animations of one name (a glb's own and an SMD given with it): each of A's is
    played against B's at the same place, so a model is 0 apart from its copy."""
    from dataclasses import replace

    from meshreducer import sample
    from meshreducer.metrics import posed_distance

    a = sample.load()
    walk = a.animations[0]
    a.animations.append(replace(walk, translations=walk.translations[::-1], rotations=walk.rotations[::-1]))
    assert [x.name for x in a.animations] == [walk.name, walk.name]
    d = posed_distance(a, a.copy(), frames=[10], samples=2_000, seed=1)
    assert len(d["frames"]) == 2 and d["hausdorff_rel"] < 1e-9
