"""Issue 13, point 2: a low-poly character's error no longer jumps between 25% and 15%. The cause: a
vertex next to a pole whose uv differs in every triangle (a sphere's or a capsule's cap, as the sample
creature's tubes end) sat on a seam that ends at it, was COMPLEX and could not move until seams were
relaxed; hundreds of such vertices held the mesh once everything else was spent. Now a one-wedge vertex
moves like a manifold one, onto the pole too, its corners taking the wedge of one side there."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from meshreducer import sample
from meshreducer.metrics import surface_distance
from meshreducer.model import Material, Mesh, Model
from meshreducer.simplify.api import simplify_with_info
from meshreducer.simplify.topology import COMPLEX, MANIFOLD, SEAM, classify_vertices, fill_corner_lists
from meshreducer.simplify.wedges import weld_mesh
from test_simplify import quad_triangles


def uv_sphere(rings: int = 16, segments: int = 24) -> Mesh:
    """A sphere mapped by latitude and longitude, as exporters write it: a seam down one meridian (its
    column repeated with u = 1), and at each pole one vertex per triangle, with the u of that
    triangle's middle."""
    positions, uvs = [], []
    for r in range(1, rings):
        polar = np.pi * r / rings
        for s in range(segments + 1):
            a = 2 * np.pi * (s % segments) / segments  # the last column at the first one's positions
            positions.append([np.sin(polar) * np.cos(a), np.sin(polar) * np.sin(a), np.cos(polar)])
            uvs.append([s / segments, 1.0 - r / rings])
    ring = lambda r, s: (r - 1) * (segments + 1) + s  # noqa: E731
    tris = []
    for r in range(1, rings - 1):
        for s in range(segments):
            a, b, c, d = ring(r, s), ring(r + 1, s), ring(r + 1, s + 1), ring(r, s + 1)
            tris += [(a, b, c), (a, c, d)]
    for s in range(segments):  # the poles
        top = len(positions)
        positions.append([0.0, 0.0, 1.0])
        uvs.append([(s + 0.5) / segments, 1.0])
        tris.append((top, ring(1, s), ring(1, s + 1)))
        bottom = len(positions)
        positions.append([0.0, 0.0, -1.0])
        uvs.append([(s + 0.5) / segments, 0.0])
        tris.append((bottom, ring(rings - 1, s + 1), ring(rings - 1, s)))
    pos = np.array(positions)
    return Mesh(pos, pos.copy(), np.array(uvs), np.array(tris), np.zeros(len(tris), np.int32))


def kinds(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    tri_pos, tri_wedge, _, positions, tri_source = weld_mesh(mesh)
    n = len(positions)
    vfirst, vcount = np.empty(n, np.int64), np.empty(n, np.int32)
    adj = np.empty(len(tri_pos), np.int32)
    fill_corner_lists(tri_pos, np.ones(len(tri_source), np.int8), vfirst, vcount, adj)
    return classify_vertices(tri_pos, tri_wedge, vfirst, vcount, adj, n)[0], positions


def test_the_ring_around_a_pole_of_its_own_uvs_is_manifold():
    kind, positions = kinds(uv_sphere())
    pole = np.abs(positions[:, 2]) == 1.0
    next_to_pole = np.isclose(np.abs(positions[:, 2]), np.cos(np.pi / 16))
    assert np.all(kind[pole] == COMPLEX)  # the pole itself: a uv per triangle
    seam = np.isclose(positions[:, 1], 0.0) & (positions[:, 0] > 0)
    assert np.all(kind[next_to_pole & ~seam] == MANIFOLD)  # once COMPLEX: a seam ended at each
    assert np.all(kind[~pole & ~next_to_pole & seam] == SEAM)


@pytest.mark.parametrize("ratio", [0.25, 0.1])
def test_a_uv_sphere_simplifies_without_loosening_its_seams(ratio):
    mesh = uv_sphere()
    out, info = simplify_with_info(Model(mesh, [Material("m")]), ratio=ratio)
    assert info["reason"] == "target reached" and info["relaxed"] == [], info["relaxed"]
    error = surface_distance(mesh, out.mesh, samples=50_000)
    # against the same sphere without uvs (no seam at all): holding the seams costs little
    bare = Mesh(mesh.positions, mesh.normals, np.zeros_like(mesh.uvs), mesh.triangles, mesh.material_ids)
    plain, _ = simplify_with_info(Model(bare, [Material("m")]), ratio=ratio)
    seamless = surface_distance(mesh, plain.mesh, samples=50_000)
    assert error["rms_rel"] <= 1.5 * seamless["rms_rel"], (error["rms_rel"], seamless["rms_rel"])
    assert error["hausdorff_rel"] <= 1.5 * seamless["hausdorff_rel"]
    # every corner keeps a uv of the texture's range, the seam stays a seam (u 0 and 1 both present)
    assert out.mesh.uvs.min() >= 0.0 and out.mesh.uvs.max() <= 1.0
    assert np.any(out.mesh.uvs[:, 0] == 0.0) and np.any(out.mesh.uvs[:, 0] == 1.0)


def meshoptimizer_with_seams(mesh: Mesh, target: int) -> Mesh:
    meshoptimizer = pytest.importorskip("meshoptimizer")
    indices = np.ascontiguousarray(mesh.triangles, dtype=np.uint32).ravel()
    dest = np.empty_like(indices)
    positions = np.ascontiguousarray(mesh.positions, dtype=np.float32)
    count = meshoptimizer.simplify(dest, indices, positions, target_index_count=3 * target, target_error=1.0)
    tris = dest[:count].reshape(-1, 3).astype(np.int64)
    return Mesh(mesh.positions, mesh.normals, mesh.uvs, tris, np.zeros(len(tris), np.int32))


@pytest.mark.parametrize("ratio", [0.25, 0.15, 0.1])
def test_the_sample_creature_beats_index_only_meshoptimizer_with_seams_kept(ratio):
    model = sample.load()
    out, info = simplify_with_info(model, ratio=ratio, poses=None)
    peer = meshoptimizer_with_seams(model.mesh, info["target"])
    ours = surface_distance(model.mesh, out.mesh, samples=50_000)
    theirs = surface_distance(model.mesh, peer, samples=50_000)
    assert ours["rms_rel"] <= theirs["rms_rel"], (ours["rms_rel"], theirs["rms_rel"])
    assert ours["hausdorff_rel"] <= 1.1 * theirs["hausdorff_rel"]


def test_the_sample_creature_has_no_jump_between_25_and_15_percent():
    model = sample.load()
    rms = {}
    for ratio in (0.25, 0.2, 0.15):
        out, _ = simplify_with_info(model, ratio=ratio, poses=None)
        rms[ratio] = surface_distance(model.mesh, out.mesh, samples=50_000)["rms_rel"]
    # a third fewer triangles: the error of a smooth surface grows by about 1.8x; it was 8x (0.078% -> 0.63%)
    assert rms[0.15] < 3.0 * rms[0.25], rms


# ---- where the seam rules block the target: a second run with seams free from the start


def island_tube(sides: int, rings: int, around: int, along: int) -> Mesh:
    """An open tube of radius 1 along z in [0, 4] whose uvs are cut into around x along islands (each
    a patch of the grid with its own vertices), as an unwrap into many pieces leaves a limb: the seam
    crossings hold it until the seams are relaxed."""
    positions, uvs, tris = [], [], []
    columns, rows = sides // around, rings // along
    for i in range(around):
        for j in range(along):
            a = np.arange(i * columns, (i + 1) * columns + 1) * 2 * np.pi / sides
            z = np.arange(j * rows, (j + 1) * rows + 1) * 4.0 / rings
            aa, zz = np.meshgrid(a, z, indexing="ij")
            base = sum(len(p) for p in positions)
            positions.append(np.stack([np.cos(aa).ravel(), np.sin(aa).ravel(), zz.ravel()], 1))
            u = (i + 0.05 + 0.9 * (aa.ravel() - a[0]) / (a[-1] - a[0])) / around
            v = (j + 0.05 + 0.9 * (zz.ravel() - z[0]) / (z[-1] - z[0])) / along
            uvs.append(np.stack([u, v], 1))
            tris.append(quad_triangles(np.arange(aa.size).reshape(aa.shape) + base))
    pos = np.concatenate(positions)
    tris = np.concatenate(tris)
    return Mesh(pos, pos * [1.0, 1.0, 0.0], np.concatenate(uvs), tris, np.zeros(len(tris), np.int32))


@pytest.mark.parametrize(
    "shape, ratio, free",
    [((32, 64, 8, 16), 0.05, False), ((48, 96, 12, 24), 0.02, True)],
    ids=["first-run-nearer", "seams-free-nearer"],
)
def test_where_the_seams_block_the_target_the_nearer_of_two_runs_is_kept(monkeypatch, shape, ratio, free):
    from meshreducer.simplify import quadric

    measured = []
    real = quadric._rms_distances

    def spy(mesh, results):
        errors = real(mesh, results)
        measured.append((results, errors))
        return errors

    monkeypatch.setattr(quadric, "_rms_distances", spy)
    mesh = island_tube(*shape)
    out, info = simplify_with_info(Model(mesh, [Material("m")]), ratio=ratio)
    assert info["reason"] == "target reached" and abs(out.mesh.triangle_count - info["target"]) <= 2
    assert info["seams_relaxed_at"] is not None, "the seams did not block: no second run to test"
    assert len(measured) == 1, "a second run is made only where the seams block the target"
    (first, second), errors = measured[0]
    assert info["seams_free_from_start"] is free and (errors[1] < errors[0]) is free
    assert info["relaxed"][0] == ((2, mesh.triangle_count) if free else (1, info["seams_relaxed_at"]))
    kept, other = (second, first) if free else (first, second)
    assert np.array_equal(out.mesh.triangles, kept.triangles)
    # the choice holds by an independent measurement too (ten times the samples, other draws)
    ours, theirs = (surface_distance(mesh, m, samples=200_000, seed=7)["rms"] for m in (kept, other))
    assert ours < theirs, (ours, theirs)


def test_progress_rises_through_both_runs():
    values: list[float] = []
    _, info = simplify_with_info(
        Model(island_tube(32, 64, 8, 16), [Material("m")]), ratio=0.05, progress=values.append
    )
    assert info["seams_relaxed_at"] is not None
    assert values[0] == 0.0 and values[-1] == 1.0
    assert all(b >= a for a, b in itertools.pairwise(values))
    assert len(values) < 400


@pytest.mark.corpus
def test_the_dwarf_at_ten_percent_is_made_with_its_seams_free_from_the_start(corpus):
    import meshreducer

    model = meshreducer.load(corpus / "goldsrc-dwarf" / "ref.SMD")
    out, info = simplify_with_info(model, ratio=0.1, poses=None)
    assert info["seams_free_from_start"] and info["seams_relaxed_at"] is not None
    error = surface_distance(model.mesh, out.mesh)
    # relaxing the seams only once they blocked (at 252 triangles) gave 10.94% / 1.289% of the diagonal;
    # free from the start 5.37% / 0.741%
    assert error["hausdorff_rel"] < 0.07 and error["rms_rel"] < 0.009, error
    for material in np.unique(model.mesh.material_ids):  # every corner keeps a uv of its texture
        uv = out.mesh.uvs[out.mesh.triangles[out.mesh.material_ids == material]].reshape(-1, 2)
        ref = model.mesh.uvs[model.mesh.triangles[model.mesh.material_ids == material]].reshape(-1, 2)
        assert np.all((uv >= ref.min(axis=0) - 1e-9) & (uv <= ref.max(axis=0) + 1e-9))


@pytest.mark.corpus
def test_the_goblin_near_where_its_seams_block_is_made_with_them_free(corpus):
    import meshreducer

    # 235 triangles: the seams would block at 123, and 235 is under NEAR_BLOCK triangles per seam end or
    # crossing (38): the run with seams free is made too, and kept, being nearer
    model = meshreducer.load(corpus / "source-goblin" / "Goblin_Reference.smd")
    out, info = simplify_with_info(model, ratio=0.1, poses=None)
    assert info["reason"] == "target reached" and info["seams_relaxed_at"] is None
    assert info["seams_free_from_start"] and info["relaxed"] == [(2, model.mesh.triangle_count)]
    error = surface_distance(model.mesh, out.mesh)
    # the seams kept until then gave 5.93% / 0.841% of the diagonal; free, 4.61% / 0.761%
    assert error["hausdorff_rel"] < 0.053 and error["rms_rel"] < 0.0080, error


@pytest.mark.corpus
def test_progress_rises_through_both_runs_made_near_the_block(corpus, caplog):
    import meshreducer

    model = meshreducer.load(corpus / "source-goblin" / "Goblin_Reference.smd")
    values: list[float] = []
    with caplog.at_level("INFO", logger="meshreducer.simplify.quadric"):
        _, info = simplify_with_info(model, ratio=0.1, poses=None, progress=values.append)
    assert info["seams_relaxed_at"] is None and info["seams_free_from_start"]
    assert values[0] == 0.0 and values[-1] == 1.0
    assert all(b >= a for a, b in itertools.pairwise(values))
    # each run takes its share: the bar is neither full while the second runs nor stuck at the start
    assert any(0.3 < v < 0.7 for v in values) and sum(v >= 0.999 for v in values) <= 2
    assert "are near to blocking the target" in caplog.text
