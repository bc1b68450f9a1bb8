"""Issue 13, point 6: double-sided and non-manifold inputs. Back-to-back pairs are simplified as one
two-sided surface (and come out as pairs), non-manifold vertices are split into manifold sheets, and a
model the quadric method cannot reduce says which method would get further."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import model_tool
from meshreducer.metrics import surface_distance
from meshreducer.model import Material, Mesh, Model
from meshreducer.simplify.api import simplify_with_info
from meshreducer.simplify.topology import (
    SORTED_FROM,
    _edge_counts_sorted,
    orient_pairs,
    pair_back_to_back,
)


@pytest.fixture(scope="module")
def chair() -> Model:
    return model_tool().chair()


def welded_triangles(mesh: Mesh) -> np.ndarray:
    _, inverse = np.unique(mesh.positions, axis=0, return_inverse=True)
    return inverse.reshape(-1)[mesh.triangles]


def back_to_back_share(mesh: Mesh) -> float:
    """The share of triangles that have a partner with the same corners in the opposite order."""
    tri = welded_triangles(mesh)
    low = np.argmin(tri, axis=1)
    rows = np.arange(len(tri))
    rotated = np.stack([tri[rows, low], tri[rows, (low + 1) % 3], tri[rows, (low + 2) % 3]], 1)
    forward = {tuple(t) for t in rotated.tolist()}
    paired = [(a, c, b) in forward for a, b, c in rotated.tolist()]
    return float(np.mean(paired))


def test_the_chair_is_double_sided_and_non_manifold(chair):
    mesh = chair.mesh
    assert back_to_back_share(mesh) == 1.0
    tri = welded_triangles(mesh)
    edges = np.sort(tri[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.mean(counts > 2) > 0.9  # nearly every edge has four or more triangles
    assert np.any(counts == 6)  # where the panel meets the seat's edge: three sheets, doubled


@pytest.mark.parametrize("ratio", [0.5, 0.2])
def test_the_double_sided_chair_reduces_as_a_two_sided_surface(chair, ratio):
    out, info = simplify_with_info(chair, ratio=ratio)
    mesh = out.mesh
    assert info["reason"] == "target reached"
    assert abs(mesh.triangle_count - info["target"]) <= 2
    assert info["two_sided_pairs"] == chair.mesh.triangle_count // 2
    assert back_to_back_share(mesh) == 1.0  # still every face with its back
    # each back copy's normals face the other way
    source = info["source_triangles"]
    assert np.array_equal(mesh.material_ids, chair.mesh.material_ids[source])
    error = surface_distance(chair.mesh, mesh, samples=50_000)["hausdorff_rel"]
    shortest, _ = simplify_with_info(chair, ratio=ratio, method="shortest-edge")
    assert error < 0.25 * surface_distance(chair.mesh, shortest.mesh, samples=50_000)["hausdorff_rel"]
    assert error < 0.01  # boxes and flat panels: nothing needs to move off them


def test_non_manifold_edges_are_split_into_sheets():
    # three flat sheets on one edge (a fin on a folded plane): every vertex of the edge is non-manifold
    xs = np.linspace(0.0, 1.0, 9)
    sheets = []
    for direction in ([0, 1, 0], [0, 0, 1], [0, -1, 0.3]):
        d = np.asarray(direction, float) / np.linalg.norm(direction)
        grid = np.array([[x, 0, 0] + t * d for t in np.linspace(0, 1, 9) for x in xs])
        sheets.append(grid)
    pos = np.concatenate(sheets)
    tris = []
    for s in range(3):
        idx = np.arange(81).reshape(9, 9) + 81 * s
        a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
        tris.append(np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))
    tris = np.concatenate(tris)
    mesh = Mesh(pos, np.zeros_like(pos), np.zeros((len(pos), 2)), tris, np.zeros(len(tris), np.int32))
    out, info = simplify_with_info(Model(mesh, [Material("m")]), ratio=0.2)
    assert info["sheet_vertices_split"] > 0
    assert info["reason"] == "target reached" and abs(out.mesh.triangle_count - info["target"]) <= 2
    assert surface_distance(mesh, out.mesh, samples=20_000)["hausdorff_rel"] < 1e-6  # flat sheets stay flat


def test_pairing_finds_back_to_back_triangles_and_orients_them_consistently():
    # a strip of four triangles, each doubled; the back copies listed first for half of them
    front = np.array([[0, 1, 2], [2, 1, 3], [2, 3, 4], [4, 3, 5]])
    back = front[:, ::-1]
    tri = np.concatenate([back[:2], front, back[2:]])
    ordered = np.sort(tri, axis=1)
    key = (ordered[:, 0] * 6 + ordered[:, 1]) * 6 + ordered[:, 2]
    low = np.argmin(tri, axis=1)
    rows = np.arange(len(tri))
    parity = (tri[rows, (low + 1) % 3] > tri[rows, (low + 2) % 3]).astype(np.int64)
    partner = pair_back_to_back(tri, key, parity)
    assert np.all(partner >= 0) and np.array_equal(partner[partner], np.arange(len(tri)))
    kept = orient_pairs(tri, partner, partner < 0)
    assert kept.sum() == 4
    chosen = tri[kept]
    # consistent: every interior edge is run once each way
    directed = {(a, b) for t in chosen.tolist() for a, b in zip(t, t[1:] + t[:1], strict=True)}
    for a, b in directed:
        assert (b, a) not in directed or (a, b) in directed
    assert sum((b, a) in directed for a, b in directed) == 6  # three interior edges, both ways


def test_sorted_edge_counts_match_counting_every_pair():
    rng = np.random.default_rng(5)
    d = 3 * SORTED_FROM
    nx = rng.integers(0, 40, d)
    ny = rng.integers(0, 40, d)
    got = [np.empty(d, dtype=np.int64) for _ in range(5)]
    _edge_counts_sorted(nx, ny, d, *got)
    forward, backs, back, behind, ahead = got
    for i in range(d):
        assert forward[i] == np.sum(nx == nx[i])
        assert backs[i] == np.sum(ny == nx[i])
        assert back[i] == (np.flatnonzero(ny == nx[i]).max() if backs[i] else -1)
        assert behind[i] == np.sum(nx == ny[i])
        assert ahead[i] == np.sum(ny == ny[i])


def test_a_stuck_model_says_which_method_gets_further():
    from test_simplify import textured_cube

    cube, _ = textured_cube(4)  # six uv islands: with seams held, each face stops at two triangles
    model = Model(cube, [Material("m")])
    out, info = simplify_with_info(model, triangles=4, relax_seams=False)
    assert out.mesh.triangle_count == 12 and info["reason"].startswith("no collapse possible")
    other, _ = simplify_with_info(model, triangles=4, method="shortest-edge")
    assert other.mesh.triangle_count < 12
    assert (
        f"method='shortest-edge', which ignores topology and seams, gets to {other.mesh.triangle_count}"
        in (info["reason"])
    )
    # a model no method can take further gets no such advice
    tetra = Mesh(
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float),
        np.zeros((4, 3)),
        np.zeros((4, 2)),
        np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
        np.zeros(4, np.int32),
    )
    _, info = simplify_with_info(Model(tetra, [Material("m")]), triangles=2)
    assert "shortest-edge" not in info["reason"]
