"""The Mesh -> flat arrays conversion of the quadric simplifier (simplify/wedges.py): its fast kernels
against a plain numpy formulation of the same numbering, on random meshes full of the cases that matter
(shared positions, -0.0, several materials, skin links, unused vertices, zero-area triangles)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from meshreducer.geometry import weld_rows
from meshreducer.model import Mesh
from meshreducer.simplify.wedges import _morton_codes, compact_mesh, wedge_attributes, wedge_links, weld_mesh


def reference_morton(p: np.ndarray) -> np.ndarray:
    lo, hi = p.min(axis=0), p.max(axis=0)
    size = float(np.max(hi - lo))
    step = size / 2097151.0 if size > 0.0 else 1.0
    cells = np.clip((p - lo) / step, 0.0, 2097151.0).astype(np.uint64)
    codes = np.zeros(len(p), dtype=np.uint64)
    for bit in range(21):
        for k in range(3):
            codes |= ((cells[:, k] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + k)
    return codes


def reference_weld(mesh: Mesh):
    """weld_mesh spelled out with weld_rows and numpy, one step per rule of its numbering."""
    columns = [mesh.positions, mesh.normals, mesh.uvs]
    if mesh.bone_ids is not None:
        columns += [mesh.bone_ids.astype(np.float64), mesh.bone_weights]
    vertex_group, vertex_first = weld_rows(np.hstack(columns))
    tris = mesh.triangles.reshape(-1)
    mats = mesh.material_ids
    if len(mats) and mats.min() != mats.max():  # a wedge per (vertex, material), its vertex the last corner's
        key = np.stack([vertex_group[tris], np.repeat(mats, 3)], axis=1).astype(np.float64)
        corner_wedge, first = weld_rows(key)
        wedge_vertex = np.empty(len(first), dtype=np.int64)
        for c, v in enumerate(tris):
            wedge_vertex[corner_wedge[c]] = v
    else:  # a wedge per vertex group, used or not
        corner_wedge, wedge_vertex = vertex_group[tris], vertex_first
    wedge_position, position_first = weld_rows(mesh.positions[wedge_vertex])
    positions = mesh.positions[wedge_vertex[position_first]]
    corner_pos = wedge_position[corner_wedge].reshape(-1, 3)
    p = positions[corner_pos]
    e, f = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    cross = np.stack(
        [
            e[:, 1] * f[:, 2] - e[:, 2] * f[:, 1],
            e[:, 2] * f[:, 0] - e[:, 0] * f[:, 2],
            e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0],
        ],
        axis=1,
    )
    kept = np.flatnonzero(np.any(cross != 0.0, axis=1))
    order = np.argsort(reference_morton(positions), kind="stable")  # vertices along the Morton curve
    renumber = np.empty(len(order), dtype=np.int64)
    renumber[order] = np.arange(len(order))
    tri_pos = renumber[corner_pos[kept]]
    by_lowest = np.argsort(tri_pos.min(axis=1), kind="stable")  # triangles by their lowest vertex
    tri_pos, tri_source = tri_pos[by_lowest], kept[by_lowest]
    tri_wedge = corner_wedge.reshape(-1, 3)[tri_source].reshape(-1)
    _, first_use = np.unique(tri_wedge, return_index=True)
    used = tri_wedge[np.sort(first_use)]  # wedges by first use, then the unused ones
    wedge_order = np.concatenate([used, np.setdiff1d(np.arange(len(wedge_vertex)), used)])
    new = np.empty(len(wedge_order), dtype=np.int64)
    new[wedge_order] = np.arange(len(wedge_order))
    return tri_pos.reshape(-1), new[tri_wedge], wedge_vertex[wedge_order], positions[order], tri_source


def random_mesh(seed: int, skinned: bool, materials: int) -> Mesh:
    """Vertex rows drawn from small pools, so that rows and positions repeat, partly only up to the
    sign of zero; random triangles, some of them degenerate, and some vertices no triangle uses."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    m = int(rng.integers(0, 60))
    coordinate = np.array([0.0, -0.0, 1.0, 2.0, -1.5])
    positions = rng.choice(coordinate, size=(n, 3))
    positions[rng.random(n) < 0.3] = positions[0]
    normals = rng.choice(np.array([0.0, -0.0, 1.0]), size=(n, 3))
    uvs = rng.choice(np.array([0.0, -0.0, 0.25, 1.0]), size=(n, 2))
    triangles = rng.integers(0, n, size=(m, 3))
    material_ids = rng.integers(0, materials, size=m)
    bone_ids = bone_weights = None
    if skinned:
        bone_ids = rng.integers(0, 2, size=(n, 2))
        bone_weights = rng.choice(np.array([0.5, 1.0, -0.0, 0.0]), size=(n, 2))
    return Mesh(positions, normals, uvs, triangles, material_ids, bone_ids, bone_weights)


def assert_same_arrays(got, expected):
    for g, e in zip(got, expected, strict=True):
        assert g.tolist() == e.tolist()


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans(), st.sampled_from([1, 3]))
def test_weld_mesh_numbers_everything_as_the_plain_formulation_does(seed, skinned, materials):
    mesh = random_mesh(seed, skinned, materials)
    got = weld_mesh(mesh)
    assert [a.dtype for a in got] == [np.int32, np.int32, np.int64, np.float64, np.int64]
    assert_same_arrays(got, reference_weld(mesh))
    # the position of a wedge is the position of its own vertex, up to the sign of zero
    tri_pos, tri_wedge, wedge_vertex, positions, _ = got
    assert (positions[tri_pos] == mesh.positions[wedge_vertex[tri_wedge]]).all()


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_wedge_attributes_carry_the_channels_that_vary(seed, skinned):
    mesh = random_mesh(seed, skinned, 2)
    wedge_vertex = weld_mesh(mesh)[2]
    att, channels = wedge_attributes(mesh, wedge_vertex)
    blocks, expected = [], []
    for name, values in (("uv", mesh.uvs[wedge_vertex]), ("normal", mesh.normals[wedge_vertex])):
        if len(values) and (values != values[0]).any():
            blocks.append(values)
            expected += [name] * values.shape[1]
    assert channels == expected
    assert (
        att.dtype == np.float64 and att.flags.c_contiguous and att.shape == (len(wedge_vertex), len(expected))
    )
    assert att.tolist() == (np.hstack(blocks) if blocks else att).tolist()
    ids, weights = wedge_links(mesh, wedge_vertex)
    if skinned:
        assert ids.tolist() == mesh.bone_ids[wedge_vertex].tolist()
        assert weights.tolist() == mesh.bone_weights[wedge_vertex].tolist()
    else:
        assert ids.shape == weights.shape == (len(wedge_vertex), 0)


def test_constant_attributes_are_not_carried():
    mesh = Mesh(np.eye(3), np.tile([0.0, 0.0, 1.0], (3, 1)), np.zeros((3, 2)), [[0, 1, 2]], [0])
    att, channels = wedge_attributes(mesh, weld_mesh(mesh)[2])
    assert channels == [] and att.shape == (3, 0)


def test_a_seam_gives_two_wedges_on_one_position_and_a_degenerate_triangle_goes():
    # a quad whose two triangles meet along the diagonal 0-2 with different uvs on each side,
    # plus a triangle with a repeated corner
    positions = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0], [1, 1, 0]]
    uvs = [[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0], [0.5, 1]]
    mesh = Mesh(
        positions, np.tile([0.0, 0.0, 1.0], (6, 1)), uvs, [[0, 1, 2], [4, 5, 3], [0, 1, 1]], [0, 0, 0]
    )
    tri_pos, tri_wedge, wedge_vertex, out_positions, tri_source = weld_mesh(mesh)
    assert sorted(tri_source.tolist()) == [0, 1]
    assert len(out_positions) == 4 and len(wedge_vertex) == 6
    # the two triangles share positions 0 and 2 but no wedge
    first, second = tri_wedge.reshape(-1, 3)
    assert not set(first) & set(second)
    assert len(set(tri_pos[:3]) & set(tri_pos[3:])) == 2


def test_empty_mesh():
    got = weld_mesh(Mesh.empty())
    assert [len(a) for a in got] == [0, 0, 0, 0, 0]
    assert [a.dtype for a in got] == [np.int32, np.int32, np.int64, np.float64, np.int64]


@pytest.mark.parametrize("seed", range(5))
def test_morton_codes_interleave_the_grid_cells_bit_by_bit(seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(500, 3)) * rng.uniform(0.01, 100.0, size=3)
    assert _morton_codes(points).tolist() == reference_morton(points).tolist()
    same = np.tile(points[:1], (4, 1))  # a zero-size box: every point in cell 0
    assert _morton_codes(same).tolist() == [0, 0, 0, 0]


def reference_compact(
    mesh, positions, tri_pos, tri_wedge, tri_alive, tri_source, wedge_vertex, att, channels, ids, w
):
    tw = tri_wedge.reshape(-1, 3)[tri_alive]
    tp = tri_pos.reshape(-1, 3)[tri_alive]
    source = tri_source[tri_alive]
    p = positions[tp]
    nonzero = np.any(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]) != 0.0, axis=1)
    tw = tw[nonzero].reshape(-1).astype(np.int64)
    tp = tp[nonzero].reshape(-1).astype(np.int64)
    source = source[nonzero]
    # output vertices are the (wedge, position) pairs, numbered in sorted order of the pair
    _, first, inverse = np.unique(tw * len(positions) + tp, return_index=True, return_inverse=True)
    used = tw[first]
    vertex = wedge_vertex[used]
    uvs, normals = mesh.uvs[vertex], mesh.normals[vertex]
    column = 0
    if "uv" in channels:
        uvs = att[used, 0:2]
        column = 2
    if "normal" in channels:
        n = att[used, column : column + 3]
        length = np.linalg.norm(n, axis=1, keepdims=True)
        normals = np.where(length > 0.0, n / np.where(length > 0.0, length, 1.0), normals)
    skinned = mesh.bone_ids is not None
    return (
        Mesh(positions[tp[first]], normals, uvs, inverse.reshape(-1, 3), mesh.material_ids[source],
             ids[used] if skinned else None, w[used] if skinned else None),
        source,
    )  # fmt: skip


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans(), st.sampled_from([1, 3]), st.floats(0.0, 1.0))
def test_compact_mesh_keeps_the_live_triangles_over_the_pairs_they_use(seed, skinned, materials, alive_share):
    mesh = random_mesh(seed, skinned, materials)
    tri_pos, tri_wedge, wedge_vertex, positions, tri_source = weld_mesh(mesh)
    att, channels = wedge_attributes(mesh, wedge_vertex)
    if "normal" in channels:  # moved normals are no longer unit: compact normalises them
        att[:, -3:] *= np.random.default_rng(seed).uniform(0.0, 3.0, size=(len(att), 1))
    ids, weights = wedge_links(mesh, wedge_vertex)
    alive = np.random.default_rng(seed + 1).random(len(tri_source)) < alive_share
    args = (mesh, positions, tri_pos, tri_wedge, alive, tri_source, wedge_vertex, att, channels, ids, weights)
    got, got_source = compact_mesh(*args)
    expected, expected_source = reference_compact(*args)
    assert got_source.tolist() == expected_source.tolist() and got_source.dtype == np.int64
    for name in ("positions", "normals", "uvs", "triangles", "material_ids", "bone_ids", "bone_weights"):
        g, e = getattr(got, name), getattr(expected, name)
        assert (g is None) == (e is None)
        if g is not None:
            assert g.dtype == e.dtype and g.tobytes() == e.tobytes(), name
