"""Issue 13, points 7 and 8: a vertex of huge valence (a polygon of tens of thousands of vertices that
the OBJ reader fans around one of them) costs time in proportion to the mesh, not to its valence
squared; neither method goes below the target (a quad at ratio 0.5 keeps one triangle)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

import meshreducer
from conftest import model_tool
from meshreducer.model import Material, Mesh, Model
from meshreducer.simplify.api import simplify_with_info


def fan_model(tmp_path: Path, count: int) -> Model:
    path = tmp_path / f"fan{count}.obj"
    path.write_text(model_tool().fan_polygon_obj(count))
    model = meshreducer.load(path)
    assert model.mesh.triangle_count == count - 2  # one polygon, fanned
    return model


def timed(model: Model, **options) -> tuple[float, Model, dict]:
    start = time.perf_counter()
    out, info = simplify_with_info(model, **options)
    return time.perf_counter() - start, out, info


def test_a_fanned_polygon_takes_time_in_proportion_to_its_size(tmp_path):
    small = fan_model(tmp_path, 10_000)
    big = fan_model(tmp_path, 80_000)
    timed(small, ratio=0.5)  # kernels loaded
    t_small, out_small, info_small = timed(small, ratio=0.5)
    t_big, out_big, info_big = timed(big, ratio=0.5)
    for out, info in ((out_small, info_small), (out_big, info_big)):
        assert info["reason"] == "target reached", info["reason"]
        assert abs(out.mesh.triangle_count - info["target"]) <= 2
        assert np.allclose(out.mesh.positions[:, 2], 0.0)
    # 8 times the size: quadratic time would be 64 times (it was: 7.3 s for 40k, 20 s for 80k)
    assert t_big < 5.0, f"{t_big:.1f} s"
    assert t_big < 24 * max(t_small, 0.02), (t_small, t_big)


def test_shortest_edge_on_the_fan_is_fast_too(tmp_path):
    model = fan_model(tmp_path, 80_000)
    seconds, out, info = timed(model, ratio=0.5, method="shortest-edge")
    assert abs(out.mesh.triangle_count - info["target"]) <= 2 and seconds < 5.0


@pytest.mark.parametrize("method", ["quadric", "shortest-edge"])
def test_a_quad_at_half_keeps_one_triangle(method):
    pos = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    mesh = Mesh(pos, np.tile([0, 0, 1.0], (4, 1)), pos[:, :2].copy(), np.array([[0, 1, 2], [0, 2, 3]]),
                np.zeros(2, np.int32))  # fmt: skip
    out, info = simplify_with_info(Model(mesh, [Material("m")]), ratio=0.5, method=method)
    assert out.mesh.triangle_count == 1, info["reason"]
    assert info["reason"] == "target reached"


@pytest.mark.parametrize("method", ["quadric", "shortest-edge"])
def test_neither_method_goes_below_the_target_on_small_pieces(method):
    # ten separate quads at ratio 0.3: each can lose one triangle, and no more than the target asks
    quads = []
    for i in range(10):
        quads.append(
            np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float) + np.array([2.0 * i, 0, 0])
        )
    pos = np.concatenate(quads)
    tris = np.concatenate([np.array([[0, 1, 2], [0, 2, 3]]) + 4 * i for i in range(10)])
    mesh = Mesh(pos, np.tile([0, 0, 1.0], (40, 1)), pos[:, :2].copy(), tris, np.zeros(20, np.int32))
    out, info = simplify_with_info(Model(mesh, [Material("m")]), ratio=0.3, method=method)
    assert out.mesh.triangle_count >= info["target"] - 2
    assert out.mesh.triangle_count >= 10  # every quad keeps a triangle
