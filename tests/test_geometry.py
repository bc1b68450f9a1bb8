"""Vertex normals: area x angle weighted, on tiny meshes whose normals are known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from meshreducer.geometry import DEFAULT_NORMAL, face_normals, normalise_rows, vertex_normals

# Unit cube, corners numbered by bits (x, y, z); two counter-clockwise triangles per face, outward.
CUBE_POSITIONS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=float)
CUBE_TRIANGLES = np.array(
    [
        [0, 2, 3], [0, 3, 1],  # z = 0, normal -z
        [4, 5, 7], [4, 7, 6],  # z = 1, +z
        [0, 1, 5], [0, 5, 4],  # y = 0, -y
        [2, 6, 7], [2, 7, 3],  # y = 1, +y
        [0, 4, 6], [0, 6, 2],  # x = 0, -x
        [1, 3, 7], [1, 7, 5],  # x = 1, +x
    ]
)  # fmt: skip


def test_cube_corner_normals_point_along_the_diagonals():
    # Each corner touches three faces at 90 degrees; per face it lies in one or two of the face's
    # triangles (depending on the diagonal), and area x angle weighting makes that irrelevant.
    n = vertex_normals(CUBE_POSITIONS, CUBE_TRIANGLES)
    expected = (CUBE_POSITIONS - 0.5) * 2 / np.sqrt(3)
    np.testing.assert_allclose(n, expected, atol=1e-12)


def test_cube_faces_are_outward_so_the_expectation_above_means_something():
    f = face_normals(CUBE_POSITIONS, CUBE_TRIANGLES)
    centres = CUBE_POSITIONS[CUBE_TRIANGLES].mean(axis=1) - 0.5
    assert np.all(np.einsum("ij,ij->i", f, centres) > 0)


def test_regular_tetrahedron_normals_point_away_from_the_centre():
    p = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    t = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    assert np.all(np.einsum("ij,ij->i", face_normals(p, t), p[t].mean(axis=1)) > 0)
    np.testing.assert_allclose(vertex_normals(p, t), p / np.sqrt(3), atol=1e-12)


def test_area_weighting_larger_triangle_pulls_harder():
    # Both triangles meet the origin at 90 degrees; the +x one has 9 times the area of the +z one.
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 3, 0], [0, 0, 3]], dtype=float)
    t = np.array([[0, 1, 2], [0, 3, 4]])
    np.testing.assert_allclose(vertex_normals(p, t)[0], np.array([9, 0, 1]) / np.sqrt(82), atol=1e-12)


def test_angle_weighting_wider_corner_pulls_harder():
    # Equal areas (0.5); the +z triangle meets the origin at 90 degrees, the +x one at 45 degrees.
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 1]], dtype=float)
    t = np.array([[0, 1, 2], [0, 2, 3]])
    np.testing.assert_allclose(vertex_normals(p, t)[0], np.array([1, 0, 2]) / np.sqrt(5), atol=1e-12)


def test_zero_area_and_non_finite_triangles_are_ignored_and_isolated_vertices_get_the_default():
    p = np.vstack([CUBE_POSITIONS, [[5, 5, 5], [np.nan, 0, 0], [2, 0, 0]]])
    degenerate = np.array(
        [
            [0, 0, 1],  # a repeated corner
            [0, 1, 10],  # collinear: (0,0,0), (1,0,0), (2,0,0)
            [0, 1, 9],  # a NaN corner
        ]
    )
    t = np.vstack([CUBE_TRIANGLES, degenerate])
    n = vertex_normals(p, t)
    np.testing.assert_allclose(n[:8], vertex_normals(CUBE_POSITIONS, CUBE_TRIANGLES), atol=1e-12)
    np.testing.assert_array_equal(n[8], DEFAULT_NORMAL)


def test_matches_a_plain_numpy_reference_on_a_random_mesh():
    rng = np.random.default_rng(7)
    p = rng.normal(size=(60, 3))
    t = np.array([rng.choice(60, 3, replace=False) for _ in range(200)])
    ref = np.zeros_like(p)
    for corner in range(3):
        a, b, c = t[:, corner], t[:, (corner + 1) % 3], t[:, (corner + 2) % 3]
        u, w = p[b] - p[a], p[c] - p[a]
        cos = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        angle = np.arccos(np.clip(cos, -1, 1))
        cross = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
        np.add.at(ref, a, cross * angle[:, None])
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    n = vertex_normals(p, t)
    np.testing.assert_allclose(n, ref, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("dtype", [np.int32, np.int64])
def test_accepts_the_models_index_types(dtype):
    n = vertex_normals(CUBE_POSITIONS.astype(np.float32), CUBE_TRIANGLES.astype(dtype))
    assert n.shape == (8, 3) and n.dtype == np.float64


def test_normalise_rows():
    out = normalise_rows(np.array([[3.0, 0, 4], [0, 0, 0], [np.inf, 0, 0]]))
    np.testing.assert_allclose(out, [[0.6, 0, 0.8], DEFAULT_NORMAL, DEFAULT_NORMAL])


def test_weld_rows_groups_equal_rows_in_order_of_first_use():
    from meshreducer.geometry import weld_rows

    rows = np.array([[1.0, 2.0], [0.0, -0.0], [1.0, 2.0], [-0.0, 0.0], [1.0, 2.5]])
    group, first = weld_rows(rows)
    assert group.tolist() == [0, 1, 0, 1, 2]
    assert first.tolist() == [0, 1, 4]
    rng = np.random.default_rng(1)
    many = rng.integers(0, 5, size=(2000, 3)).astype(float)
    group, first = weld_rows(many)
    _, expected_inverse = np.unique(many, axis=0, return_inverse=True)
    # the same partition as np.unique, numbered differently
    assert len(first) == len(np.unique(many, axis=0))
    assert (expected_inverse.ravel()[first][group] == expected_inverse.ravel()).all()
    assert (many[first][group] == many).all()


def test_weld_rows_compares_as_after_adding_zero():
    # -0.0 welds with 0.0 and a signalling NaN with its quiet form, as `values + 0.0` would make them;
    # NaNs of other payloads stay apart
    from meshreducer.geometry import weld_rows

    quiet, signalling, other = np.array(
        [0x7FF8000000000001, 0x7FF0000000000001, 0x7FF8000000000002], np.uint64
    ).view(np.float64)
    rows = np.array([[quiet, -0.0], [signalling, 0.0], [other, 0.0], [np.inf, 1.0], [np.inf, 1.0]])
    group, first = weld_rows(rows)
    assert group.tolist() == [0, 0, 1, 2, 2]
    assert first.tolist() == [0, 2, 3]
    assert group.dtype == np.int32 and first.dtype == np.int64


def test_bounds_are_numpys_column_min_and_max():
    from meshreducer.geometry import bounds

    rng = np.random.default_rng(3)
    points = rng.normal(size=(1000, 3))
    points[17, 1] = -0.0
    lo, hi = bounds(points)
    assert lo.tolist() == points.min(axis=0).tolist() and hi.tolist() == points.max(axis=0).tolist()
    points[500, 2] = np.nan
    lo, hi = bounds(points)
    assert np.isnan(lo[2]) and np.isnan(hi[2]) and lo[:2].tolist() == points[:, :2].min(axis=0).tolist()
    assert [a.tolist() for a in bounds(points[:1])] == [points[0].tolist()] * 2
    with pytest.raises(ValueError):
        bounds(np.zeros((0, 3)))
