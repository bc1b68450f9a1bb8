"""The quadric simplifier's collapse rules, guards and solve (simplify/collapse.py, quadrics.py) on tiny
hand-drawn meshes with exact outcomes, and a fuzz of the whole simplifier on random and degenerate soups."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from meshreducer.model import Material, Mesh, Model
from meshreducer.simplify import collapse
from meshreducer.simplify.api import simplify_with_info
from meshreducer.simplify.collapse import (
    COMPLEX_FREE,
    FREE,
    FREE_MATERIALS,
    MATERIAL_BORDER,
    ON_BORDER,
    STRICT,
    collapse_rule,
    flips,
    link_condition,
    strict_rule,
)
from meshreducer.simplify.quadric import simplify_mesh
from meshreducer.simplify.quadrics import solve
from meshreducer.simplify.topology import BORDER, COMPLEX, LOCKED, MANIFOLD, SEAM, fill_corner_lists


def flat_mesh(points, triangles, materials=None) -> Mesh:
    """Triangles over points in z = 0 (normals +z, uv = xy)."""
    pos = np.array([[x, y, 0.0] for x, y in points])
    tris = np.array(triangles)
    mats = np.zeros(len(tris), np.int32) if materials is None else np.array(materials, np.int32)
    return Mesh(pos, np.tile([0.0, 0.0, 1.0], (len(pos), 1)), pos[:, :2].copy(), tris, mats)


def corners(tri_pos, n):
    """Each vertex's live corners, as the collapse kernels see them."""
    tri_pos = np.asarray(tri_pos, dtype=np.int32).reshape(-1)
    vfirst = np.empty(n, dtype=np.int64)
    vcount = np.empty(n, dtype=np.int32)
    adj = np.empty(len(tri_pos), dtype=np.int32)
    fill_corner_lists(tri_pos, np.ones(len(tri_pos) // 3, dtype=np.bool_), vfirst, vcount, adj)
    return tri_pos, [adj[vfirst[v] : vfirst[v] + vcount[v]] for v in range(n)]


# ---------------------------------------------------------------- the rules table


@pytest.mark.parametrize(
    ("ks", "kd", "nt", "seam_edge", "allowed"),
    [
        (MANIFOLD, MANIFOLD, 2, False, True),  # anywhere across an interior edge
        (MANIFOLD, BORDER, 2, False, True),
        (MANIFOLD, LOCKED, 2, False, True),
        (MANIFOLD, MANIFOLD, 2, True, False),  # not across a seam
        (MANIFOLD, BORDER, 1, False, False),  # not along a border edge
        (BORDER, BORDER, 1, False, True),  # along its border
        (BORDER, LOCKED, 1, False, True),
        (BORDER, COMPLEX, 1, False, True),
        (BORDER, MANIFOLD, 1, False, False),
        (BORDER, BORDER, 2, False, False),  # not off its border
        (SEAM, SEAM, 2, True, True),  # along its seam
        (SEAM, COMPLEX, 2, True, True),
        (SEAM, SEAM, 2, False, False),  # not off its seam
        (SEAM, MANIFOLD, 2, True, False),
        (COMPLEX, MANIFOLD, 2, False, False),  # only once relaxed
        (LOCKED, MANIFOLD, 2, False, False),  # never
        (LOCKED, LOCKED, 1, False, False),
    ],
)
def test_strict_rule_table(ks, kd, nt, seam_edge, allowed):
    assert strict_rule(ks, kd, nt, seam_edge, STRICT) is allowed
    assert collapse_rule(ks, kd, nt, seam_edge, STRICT, 0) is allowed


def test_relaxing_frees_complex_vertices_then_seams_then_material_borders():
    assert not collapse_rule(COMPLEX, MANIFOLD, 2, False, STRICT, 0)
    assert collapse_rule(COMPLEX, MANIFOLD, 2, False, COMPLEX_FREE, 0)
    # a seam vertex off its seam: only from FREE on
    assert not collapse_rule(SEAM, MANIFOLD, 2, True, COMPLEX_FREE, 0)
    assert collapse_rule(SEAM, MANIFOLD, 2, True, FREE, 0)
    # a vertex on an open border moves only along it, at every level
    assert not collapse_rule(BORDER, MANIFOLD, 2, False, FREE_MATERIALS, ON_BORDER)
    assert collapse_rule(BORDER, MANIFOLD, 1, False, FREE, ON_BORDER)
    # a material border moves only at the last level
    assert not collapse_rule(MANIFOLD, MANIFOLD, 2, True, FREE, MATERIAL_BORDER)
    assert collapse_rule(MANIFOLD, MANIFOLD, 2, True, FREE_MATERIALS, MATERIAL_BORDER)
    assert not collapse_rule(LOCKED, MANIFOLD, 2, False, FREE_MATERIALS, 0)  # locked stays locked


# ---------------------------------------------------------------- whole collapses on tiny meshes


def test_hexagon_centre_moves_and_the_border_stays():
    #        4-----3
    #       / \   / \
    #      5---[6]---2       6 is the one interior (MANIFOLD) vertex: it collapses onto a corner at no
    #       \ /   \ /        cost; the corners are BORDER vertices on a bent border and stay
    #        0-----1
    angle = np.arange(6) * np.pi / 3 - 2 * np.pi / 3
    points = [*zip(np.cos(angle), np.sin(angle), strict=True), (0.0, 0.0)]
    mesh = flat_mesh(points, [(6, i, (i + 1) % 6) for i in range(6)])
    out, info = simplify_mesh(mesh, 4)
    assert out.triangle_count == 4 and info["reason"] == "target reached"
    assert info["collapses"] == 1 and info["relaxed"] == []
    assert sorted(map(tuple, np.round(out.positions[:, :2], 12))) == sorted(
        map(tuple, np.round(np.array(points[:6]), 12))
    )
    assert info["error"] == pytest.approx(0.0, abs=1e-12)


def test_straight_border_vertex_slides_into_a_corner():
    #  3-----4-----5
    #  |   / |   / |     1 and 4 are BORDER vertices in the middle of straight border lines: each
    #  | /   | /   |     collapses along its border at no cost, leaving the rectangle's two triangles
    #  0-----1-----2
    points = [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1)]
    mesh = flat_mesh(points, [(0, 1, 4), (0, 4, 3), (1, 2, 5), (1, 5, 4)])
    out, info = simplify_mesh(mesh, 2)
    assert out.triangle_count == 2 and info["relaxed"] == [], info["reason"]
    assert sorted(map(tuple, out.positions[:, :2])) == [(0, 0), (0, 1), (2, 0), (2, 1)]
    assert info["error"] == pytest.approx(0.0, abs=1e-12)


def test_material_border_holds_while_seams_hold():
    #  3-----4-----5
    #  | a / | b / |     materials a | b meet along 1-4, which stays where it is: 1 and 4 are a seam on
    #  | /   | /   |     a border (COMPLEX). The corners are BORDER vertices and may slide along the
    #  0-----1-----2     outer border only (0 and 3 meet on the left side), never across 1-4
    points = [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1)]
    tris = [(0, 1, 4), (0, 4, 3), (1, 2, 5), (1, 5, 4)]
    mesh = flat_mesh(points, tris, materials=[0, 0, 1, 1])
    out, info = simplify_with_info(
        Model(mesh, [Material("a"), Material("b")]), triangles=2, relax_seams=False
    )
    result = out.mesh
    assert result.triangle_count == 2 and info["relaxed"] == []
    assert {(1.0, 0.0), (1.0, 1.0)} <= set(map(tuple, result.positions[:, :2]))
    x = result.positions[result.triangles][:, :, 0]
    assert result.material_ids.tolist() == [0, 1]
    assert np.all(x[0] <= 1.0) and np.all(x[1] >= 1.0)
    assert np.all(result.positions[:, 0] % 1.0 == 0.0), "a vertex left its border line"


def test_tetrahedron_is_held_by_the_link_condition():
    #      3
    #     /|\        every edge s-d of a tetrahedron has its two apexes c1, c2 joined by an edge
    #    / | \       in triangles (s, c1, c2) and (d, c1, c2): collapsing it would fold them together
    #   0--|--2
    #    \ | /
    #      1
    tri_pos, lists = corners([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], 4)
    # edge 0-1: its triangles are 0 (apex 2) and 1 (apex 3)
    assert not link_condition(0, 1, 2, 0, 1, lists[0], lists[1], tri_pos, np.empty(64, np.int32))


def test_link_condition_refuses_a_third_common_neighbour():
    #        2
    #      /   \         the edge 0-1 with its triangles (0 1 2) and (1 0 3), apexes 2 and 3;
    #     0-----1        triangle (0 3 4) joins 0 to 4 and (1 4 2) joins 1 to 4 (4 lies off the
    #      \   /         drawing): a third common neighbour, so collapsing 0-1 would pinch the
    #        3      4    surface at 4
    base = [[0, 1, 2], [1, 0, 3]]
    tri_pos, lists = corners([*base, [0, 3, 4], [1, 4, 2]], 5)
    around = np.empty(64, np.int32)
    assert not link_condition(0, 1, 2, 0, 1, lists[0], lists[1], tri_pos, around)
    # without the triangle that makes 4 a neighbour of d, the link is just the two apexes
    tri_pos, lists = corners([*base, [0, 3, 4]], 5)
    assert link_condition(0, 1, 2, 0, 1, lists[0], lists[1], tri_pos, around)


def test_flip_guard():
    #  2
    #  | \         moving vertex 0 of triangle (0, 1, 2) to x = 1.5 takes it across edge 1-2: the
    #  |   \       triangle turns over; to (0.2, 0.2) it only shrinks
    #  0----1
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [9.0, 9.0, 9.0]])
    tri_pos, lists = corners([[0, 1, 2]], 4)
    up = np.array([[0.0, 0.0, 1.0]])
    assert flips(0, 3, 1.5, 1.5, 0.0, lists[0], pos, tri_pos, up)
    assert not flips(0, 3, 0.2, 0.2, 0.0, lists[0], pos, tri_pos, up)
    # a turn of 80 degrees (more than ~75) counts as a flip; 60 degrees does not
    for degrees, flipped in ((80, True), (60, False)):
        t = np.radians(degrees)
        # 0 lifted so that the plane through 1, 2 and it tilts by t about the line x + y = 1
        h = np.sqrt(0.5) * np.tan(t)
        assert flips(0, 3, 0.0, 0.0, h, lists[0], pos, tri_pos, up) is flipped, degrees
    # the triangle's input orientation counts too: a triangle already facing away may not move at all
    assert flips(0, 3, 0.2, 0.2, 0.0, lists[0], pos, tri_pos, -up)
    # the other end's triangles are left out: those die with the edge
    assert not flips(0, 1, 1.5, 1.5, 0.0, lists[0], pos, tri_pos, up)


def quadric_of_planes(planes) -> np.ndarray:
    """acc = sum of n n^T (a00 a11 a22 a01 a02 a12) and d n (b0 b1 b2) over planes n.p + d = 0."""
    acc = np.zeros(9)
    for nx, ny, nz, d in planes:
        acc += [nx * nx, ny * ny, nz * nz, nx * ny, nx * nz, ny * nz, d * nx, d * ny, d * nz]
    return acc


def test_solve_finds_the_corner_of_three_planes():
    acc = quadric_of_planes([(1, 0, 0, -1), (0, 1, 0, -2), (0, 0, 1, -3)])  # x = 1, y = 2, z = 3
    assert solve(acc, 0.0, 0.0, 0.0, 0.0) == (True, 1.0, 2.0, 3.0)
    s = np.sqrt(0.5)  # planes tilted about z: still one corner
    ok, x, y, z = solve(quadric_of_planes([(s, s, 0, -s), (s, -s, 0, 0), (0, 0, 1, 1)]), 0.0, 0, 0, 0)
    assert ok and (x, y, z) == pytest.approx((0.5, 0.5, -1.0), abs=1e-15)


def test_solve_refuses_a_free_direction_and_regularisation_picks_the_nearest_point():
    acc = quadric_of_planes([(0, 0, 1, -3)])  # z = 3 only: x and y are free
    assert solve(acc, 0.0, 0.5, 0.5, 0.5)[0] is False
    r = 1e-4
    ok, x, y, z = solve(acc, r, 0.5, 0.25, 0.5)  # min (z - 3)^2 + r |p - m|^2
    assert ok and (x, y) == pytest.approx((0.5, 0.25), abs=1e-12)
    assert z == pytest.approx((3 + r * 0.5) / (1 + r), abs=1e-12)


# ---------------------------------------------------------------- fuzz


@st.composite
def soups(draw):
    """Random triangle soups: coincident points, collinear rows, repeated and degenerate triangles,
    two materials, skin weights."""
    n = draw(st.integers(3, 40))
    m = draw(st.integers(1, 120))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=(n, 3))
    kind = draw(st.sampled_from(["random", "coincident", "flat", "line", "grid"]))
    if kind == "coincident":
        pos[: n // 2] = pos[0]
    elif kind == "flat":
        pos[:, 2] = 0.0
    elif kind == "line":
        pos[:, 1:] = 0.0
    elif kind == "grid":
        pos = np.round(pos)  # many exact duplicates
    tris = rng.integers(0, n, size=(m, 3))
    if draw(st.booleans()):
        tris[: m // 3, 2] = tris[: m // 3, 1]  # degenerate triangles
    ids = rng.integers(0, 4, size=(n, 2)).astype(np.int32)
    weights = rng.random((n, 2))
    weights /= weights.sum(axis=1, keepdims=True)
    mesh = Mesh(pos, np.zeros((n, 3)), rng.random((n, 2)), tris, rng.integers(0, 2, m), ids, weights)
    return mesh


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(soups(), st.floats(0.05, 1.0), st.sampled_from(["passes", "heap"]))
def test_fuzz_random_and_degenerate_soups(mesh, ratio, strategy):
    model = Model(mesh, [Material("a"), Material("b")])
    out, info = simplify_with_info(model, ratio=ratio, strategy=strategy)
    result = out.mesh
    assert np.all((result.triangles >= 0) & (result.triangles < result.vertex_count))
    assert np.all(np.isfinite(result.positions))
    assert len(info["source_triangles"]) == result.triangle_count
    if info["reason"] == "target reached":
        assert result.triangle_count <= info["target"] + 2
    else:
        assert info["reason"].startswith("no collapse possible"), info["reason"]
    if result.vertex_count:
        assert np.allclose(result.bone_weights.sum(axis=1), 1.0)
        assert np.all(result.bone_weights >= 0.0)
    assert collapse.FLIP_COS == 0.25  # (the module is not left patched by a mutation check)
