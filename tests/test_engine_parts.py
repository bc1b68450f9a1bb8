"""Issue 13, point 5: separate parts and materials never vanish unless the caller allows it
(`allow_drop_parts`): a closed part shrinks to a tetrahedron, an open one to a triangle, a material keeps
a triangle; with both methods."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import model_tool
from meshreducer.geometry import weld_rows
from meshreducer.model import Material, Mesh, Model
from meshreducer.simplify.api import simplify_with_info
from meshreducer.simplify.collapse import part_labels


@pytest.fixture(scope="module")
def spider() -> Model:
    return model_tool().spider()


def parts_of(mesh: Mesh) -> list[tuple[int, int, bool]]:
    """(triangles, material, closed) of each connected piece, positions welded."""
    point_of, first = weld_rows(mesh.positions)
    tri = point_of[mesh.triangles]
    label = part_labels(tri.reshape(-1).astype(np.int32), np.ones(len(tri), np.int8), len(first))
    out = []
    for part in np.unique(label):
        t = tri[label == part]
        edges = np.sort(t[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        out.append((len(t), int(mesh.material_ids[label == part][0]), bool(np.all(counts == 2))))
    return out


def test_the_spider_model_is_what_the_issue_describes(spider):
    mesh = spider.mesh
    eyes = mesh.material_ids == 1
    assert [m.name for m in spider.materials] == ["Body", "Augentex"]
    assert 60 <= eyes.sum() <= 120 < mesh.triangle_count // 50  # tiny, next to a big body
    pieces = [p for p in parts_of(mesh) if p[1] == 1]
    assert len(pieces) == 4 and sorted(p[2] for p in pieces) == [False, False, True, True]


@pytest.mark.parametrize("ratio", [0.3, 0.1, 0.02])
def test_quadric_keeps_every_eye_at_its_simplest_closed_shape(spider, ratio):
    out, info = simplify_with_info(spider, ratio=ratio)
    before = parts_of(spider.mesh)
    after = parts_of(out.mesh)
    assert len(after) == len(before), info["reason"]  # no piece vanished
    eyes = [p for p in after if p[1] == 1]
    assert len(eyes) == 4
    assert all(count >= (4 if closed else 1) for count, _, closed in eyes)
    assert abs(out.mesh.triangle_count - info["target"]) <= 2, info["reason"]


@pytest.mark.parametrize("ratio", [0.5, 0.3, 0.1])
def test_shortest_edge_keeps_the_eye_material(spider, ratio):
    out, info = simplify_with_info(spider, ratio=ratio, method="shortest-edge")
    assert np.count_nonzero(out.mesh.material_ids == 1) >= 1, info["reason"]
    assert set(np.unique(out.mesh.material_ids)) == {0, 1}
    assert abs(out.mesh.triangle_count - info["target"]) <= 2, info["reason"]


@pytest.mark.parametrize("method", ["quadric", "shortest-edge"])
def test_allow_drop_parts_lets_the_eyes_go(spider, method):
    kept, _ = simplify_with_info(spider, ratio=0.01, method=method)
    dropped, info = simplify_with_info(spider, ratio=0.01, method=method, allow_drop_parts=True)
    assert np.count_nonzero(kept.mesh.material_ids == 1) > 0
    assert len(parts_of(dropped.mesh)) < len(parts_of(kept.mesh)), info["reason"]


def separate_spheres(count: int) -> Model:
    tool = model_tool()
    unit, tris = tool._icosphere(2)
    pos = np.vstack([unit * (0.5 + 0.2 * i) + [3.0 * i, 0.0, 0.0] for i in range(count)])
    faces = np.vstack([tris + i * len(unit) for i in range(count)])
    mesh = Mesh(pos, pos.copy(), np.zeros((len(pos), 2)), faces, np.zeros(len(faces), np.int32))
    return Model(mesh, [Material("m")])


def test_allow_drop_parts_drops_the_smallest_closed_parts_to_reach_a_target():
    model = separate_spheres(5)
    stuck, info = simplify_with_info(model, triangles=8)
    assert stuck.mesh.triangle_count == 20 and "separate parts" in info["reason"]
    out, info = simplify_with_info(model, triangles=8, allow_drop_parts=True)
    assert abs(out.mesh.triangle_count - 8) <= 2, info["reason"]
    # the largest spheres stay (the smallest by area go first)
    assert out.mesh.positions[:, 0].min() > 3.0 * 2 - 1.5


def test_a_material_patch_inside_a_surface_keeps_a_triangle():
    # a bumpy grid whose centre cell is of another material: under relaxation material borders move
    n = 20
    xs = np.linspace(0.0, 1.0, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), 0.05 * np.sin(7 * x.ravel()) * np.cos(5 * y.ravel())], 1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    centre = pos[tris].mean(axis=1)
    mats = (np.abs(centre[:, 0] - 0.5) < 0.03) & (np.abs(centre[:, 1] - 0.5) < 0.03)
    mesh = Mesh(pos, np.tile([0.0, 0.0, 1.0], (len(pos), 1)), pos[:, :2].copy(), tris, mats.astype(np.int32))
    model = Model(mesh, [Material("wall"), Material("decal")])
    out, info = simplify_with_info(model, triangles=2)
    assert np.count_nonzero(out.mesh.material_ids == 1) >= 1, info["reason"]
    dropped, _ = simplify_with_info(model, triangles=2, allow_drop_parts=True)
    assert dropped.mesh.triangle_count <= out.mesh.triangle_count


def test_the_cli_keeps_the_parts_unless_told_and_says_how(tmp_path):
    import subprocess
    import sys

    from meshreducer.io import load, save

    src = tmp_path / "spheres.obj"
    save(separate_spheres(5), src)

    def reduce(*extra: str) -> tuple[subprocess.CompletedProcess, Mesh]:
        out = tmp_path / f"out{len(extra)}.obj"
        args = ["reduce", str(src), "-o", str(out), "--triangles", "8", *extra]
        done = subprocess.run([sys.executable, "-m", "meshreducer", *args], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        return done, load(out).mesh

    kept, kept_mesh = reduce()
    assert kept_mesh.triangle_count == 20
    assert "--allow-drop-parts" in kept.stderr  # the warning names the flag that lets them go
    dropped, dropped_mesh = reduce("--allow-drop-parts")
    assert abs(dropped_mesh.triangle_count - 8) <= 2, dropped.stderr
    assert len(parts_of(dropped_mesh)) < len(parts_of(kept_mesh)) == 5
