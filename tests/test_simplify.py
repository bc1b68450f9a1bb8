"""Quadric simplification: topology guards, seams, skin weights, targets and the API's contract."""

from __future__ import annotations

import itertools
import threading

import numpy as np
import pytest

from meshreducer.errors import Cancelled, SimplifyError
from meshreducer.model import Animation, Material, Mesh, Model, Skeleton
from meshreducer.simplify.api import simplify, simplify_with_info

# ---------------------------------------------------------------- meshes built in code


def icosphere(subdivisions: int) -> Mesh:
    t = (1 + 5**0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t)]
    v += [(0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2)]
    f += [(10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5)]
    f += [(2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    faces = f
    for _ in range(subdivisions):
        faces = _subdivide(faces, verts, {})
    pos = np.array(verts)
    return Mesh(pos, pos.copy(), np.zeros((len(pos), 2)), np.array(faces), np.zeros(len(faces), np.int32))


def _subdivide(faces, verts, cache):
    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in cache:
            p = verts[a] + verts[b]
            verts.append(p / np.linalg.norm(p))
            cache[key] = len(verts) - 1
        return cache[key]

    new = []
    for a, b, c in faces:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
    return new


def quad_triangles(idx: np.ndarray) -> np.ndarray:
    """The two triangles of each quad of a grid of vertex numbers (rows and columns of `idx`)."""
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def grid(n: int, materials_split: bool = False) -> Mesh:
    """An n x n square grid in z = 0 (2 n^2 triangles), normals +z, uv = xy."""
    xs = np.linspace(0.0, 1.0, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    tris = quad_triangles(np.arange((n + 1) ** 2).reshape(n + 1, n + 1))
    mats = np.zeros(len(tris), np.int32)
    if materials_split:
        centre_x = pos[tris].mean(axis=1)[:, 0]
        mats = (centre_x > 0.5).astype(np.int32)
    normals = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    return Mesh(pos, normals, pos[:, :2].copy(), tris, mats)


def textured_cube(n: int) -> tuple[Mesh, np.ndarray]:
    """A unit cube, each face an n x n grid with its own uv island: face i maps to u in [i/6, (i+1)/6].

    Returns the mesh and the (6, 3) outward normals of the faces (island i = face i).
    """
    axes = np.eye(3)
    positions, uvs, normals, tris = [], [], [], []
    face_normals = []
    for i in range(6):
        axis, sign = i // 2, 1.0 if i % 2 == 0 else -1.0
        normal = axes[axis] * sign
        u_axis = axes[(axis + 1) % 3]
        v_axis = np.cross(normal, u_axis)
        s = np.linspace(-0.5, 0.5, n + 1)
        a, b = np.meshgrid(s, s, indexing="ij")
        p = 0.5 * normal + a.ravel()[:, None] * u_axis + b.ravel()[:, None] * v_axis
        base = len(np.concatenate(positions)) if positions else 0
        positions.append(p)
        uvs.append(np.stack([(i + 0.05 + 0.9 * (a.ravel() + 0.5)) / 6.0, 0.05 + 0.9 * (b.ravel() + 0.5)], 1))
        normals.append(np.tile(normal, (len(p), 1)))
        tris.append(quad_triangles(np.arange((n + 1) ** 2).reshape(n + 1, n + 1) + base))
        face_normals.append(normal)
    mesh = Mesh(
        np.concatenate(positions),
        np.concatenate(normals),
        np.concatenate(uvs),
        np.concatenate(tris),
        np.zeros(sum(len(t) for t in tris), np.int32),
    )
    return mesh, np.array(face_normals)


def skinned_cylinder(rings: int = 20, sides: int = 16) -> Model:
    """An open cylinder along z in [0, 2] bound to two bones, blending linearly over z in [0.8, 1.2]."""
    z = np.linspace(0.0, 2.0, rings + 1)
    angle = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    zz, aa = np.meshgrid(z, angle, indexing="ij")
    pos = np.stack([np.cos(aa).ravel(), np.sin(aa).ravel(), zz.ravel()], 1)
    normals = np.stack([np.cos(aa).ravel(), np.sin(aa).ravel(), np.zeros(aa.size)], 1)
    idx = np.arange((rings + 1) * sides).reshape(rings + 1, sides)
    nxt = np.roll(idx, -1, axis=1)
    a, b, c, d = idx[:-1].ravel(), nxt[:-1].ravel(), nxt[1:].ravel(), idx[1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    w1 = np.clip((pos[:, 2] - 0.8) / 0.4, 0.0, 1.0)
    bone_ids = np.stack([np.zeros(len(pos)), np.ones(len(pos))], 1).astype(np.int32)
    bone_weights = np.stack([1.0 - w1, w1], 1)
    mesh = Mesh(
        pos, normals, np.zeros((len(pos), 2)), tris, np.zeros(len(tris), np.int32), bone_ids, bone_weights
    )
    skeleton = Skeleton(
        ["root", "tip"], np.array([-1, 0]), np.array([[0, 0, 0], [0, 0, 1.0]]), np.zeros((2, 3))
    )
    anim = Animation("bend", ["root", "tip"], np.array([-1, 0]), np.zeros((3, 2, 3)), np.zeros((3, 2, 3)))
    return Model(mesh, [Material("skin")], skeleton, [anim], format="smd-source", up_axis="z")


def edges_of(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges and how many triangles use each."""
    e = np.sort(tris[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(e, axis=0, return_counts=True)


def welded(mesh: Mesh) -> np.ndarray:
    """Triangles over distinct positions (seams closed), for topology checks."""
    _, inverse = np.unique(mesh.positions, axis=0, return_inverse=True)
    return inverse.reshape(-1)[mesh.triangles]


def euler(mesh: Mesh) -> int:
    tris = welded(mesh)
    e, _ = edges_of(tris)
    return len(np.unique(tris)) - len(e) + len(tris)


def triangle_normals(positions: np.ndarray, tris: np.ndarray) -> np.ndarray:
    p = positions[tris]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def use_two_threads(monkeypatch) -> None:
    """Make simplify_mesh take its two-thread path, which it keeps for big meshes, on a small one."""
    from meshreducer.simplify import quadric

    monkeypatch.setattr(quadric, "PARALLEL_MIN", 0)
    monkeypatch.setattr(quadric, "PARALLEL_LIVE", 1000)  # the first four fifths of the way, as on a big mesh
    monkeypatch.setattr(quadric, "PARALLEL_GOAL", 20)
    monkeypatch.setattr(quadric, "_cores", lambda: 2)


@pytest.fixture(params=["one thread", "two threads"])
def threads(request, monkeypatch):
    if request.param == "two threads":
        use_two_threads(monkeypatch)
    return request.param


# ---------------------------------------------------------------- topology and geometry


def test_closed_sphere_stays_closed_with_its_euler_characteristic(threads):
    sphere = icosphere(4)  # 5120 triangles
    out = simplify(Model(sphere), ratio=0.05).mesh
    _, counts = edges_of(welded(out))
    assert np.all(counts == 2), "a border or non-manifold edge appeared"
    assert euler(out) == euler(sphere) == 2
    assert abs(out.triangle_count - 256) <= 2
    radius = np.linalg.norm(out.positions, axis=1)
    # the final fit puts a coarse sphere's vertices a little outside it, so that its faces cut through
    # the surface instead of lying inside (radii 1.006-1.021 here, 2026-12-18)
    assert radius.min() > 0.9 and radius.max() < 1.03


def test_flat_grid_collapses_to_two_triangles_without_error_and_keeps_its_border():
    out, info = simplify_with_info(Model(grid(12)), triangles=2)
    mesh = out.mesh
    assert mesh.triangle_count == 2, info["reason"]
    assert np.allclose(mesh.positions[:, 2], 0.0)
    p = mesh.positions[mesh.triangles]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
    assert area == pytest.approx(1.0)  # the square's corners and border kept
    assert np.allclose(triangle_normals(mesh.positions, mesh.triangles), [0, 0, 1])
    assert np.allclose(mesh.uvs, mesh.positions[:, :2])  # uv = xy still, so the texture is unchanged
    assert info["error"] == pytest.approx(0.0, abs=1e-9)


def test_open_border_of_a_grid_stays_on_the_square():
    mesh = grid(16)
    rng = np.random.default_rng(1)
    inner = (mesh.positions[:, 0] % 1 != 0) & (mesh.positions[:, 1] % 1 != 0)
    mesh.positions[inner, 2] = rng.normal(0, 0.02, inner.sum())  # bumpy inside, straight border
    out = simplify(Model(mesh), ratio=0.1).mesh
    tris = welded(out)
    e, counts = edges_of(tris)
    _, unique_rows = np.unique(out.positions, axis=0, return_index=True)
    border = np.unique(e[counts == 1])
    pos = out.positions[unique_rows][border]
    on_side = (
        np.isclose(pos[:, 0], 0)
        | np.isclose(pos[:, 0], 1)
        | np.isclose(pos[:, 1], 0)
        | np.isclose(pos[:, 1], 1)
    )
    assert on_side.all()
    corners = {(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)}
    assert corners <= {tuple(np.round(p[:2], 9)) for p in pos}


@pytest.mark.parametrize("target", [77, 12])
def test_textured_cube_keeps_every_corner_uv_inside_its_own_island(target, threads):
    n = 16  # 3,072 triangles: enough for the two-thread path to run
    cube, face_normals = textured_cube(n)
    assert cube.unique_position_count() == 6 * (n + 1) ** 2 - 12 * (n + 1) + 8  # seams share positions
    out = simplify(Model(cube), triangles=target).mesh
    assert abs(out.triangle_count - target) <= 2  # seams slide along the cube's edges down to its corners
    normals = triangle_normals(out.positions, out.triangles)
    island = np.argmax(normals @ face_normals.T, axis=1)
    assert np.all(np.max(normals @ face_normals.T, axis=1) > 0.999)  # still flat faces of the cube
    for k in range(3):
        u = out.uvs[out.triangles[:, k], 0]
        assert np.all(u >= island / 6.0) and np.all(u <= (island + 1) / 6.0)
    assert np.all(np.abs(out.positions).max(axis=1) == pytest.approx(0.5))  # on the cube's surface


def test_material_border_acts_like_a_seam_and_material_ids_follow_triangles(threads):
    mesh = grid(40, materials_split=True)  # 3,200 triangles: enough for the two-thread path to run
    mesh.positions[:, 2] = 0.05 * np.sin(5 * mesh.positions[:, 0]) * np.cos(4 * mesh.positions[:, 1])
    out = simplify(Model(mesh, [Material("left"), Material("right")]), ratio=0.1).mesh
    centre_x = out.positions[out.triangles].mean(axis=1)[:, 0]
    assert set(np.unique(out.material_ids)) == {0, 1}
    assert np.all(centre_x[out.material_ids == 0] < 0.5)
    assert np.all(centre_x[out.material_ids == 1] > 0.5)


def test_tetrahedron_cannot_be_reduced_and_says_why(caplog):
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    tris = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    mesh = Mesh(pos, np.zeros((4, 3)), np.zeros((4, 2)), tris, np.zeros(4, np.int32))
    with caplog.at_level("WARNING"):
        out, info = simplify_with_info(Model(mesh), triangles=2)
    assert out.mesh.triangle_count == 4
    assert info["reason"].startswith("no collapse possible")
    assert "link condition" in info["reason"]
    assert "no collapse possible" in caplog.text


@pytest.mark.parametrize("target", [1000, 501, 100, 37])
def test_triangle_target_is_met_within_two(target, threads):
    out = simplify(Model(icosphere(4)), triangles=target).mesh
    assert abs(out.triangle_count - target) <= 2


def test_unused_vertices_are_removed():
    out = simplify(Model(icosphere(3)), ratio=0.2).mesh
    assert len(np.unique(out.triangles)) == out.vertex_count


# ---------------------------------------------------------------- skinning and model


def test_skinned_cylinder_keeps_weights_summing_to_one_and_valid_bones(threads):
    model = skinned_cylinder(rings=80)  # 2,560 triangles: enough for the two-thread path to run
    out = simplify(model, ratio=0.2)
    mesh = out.mesh
    assert mesh.triangle_count < model.mesh.triangle_count // 4
    assert mesh.bone_ids.shape[1] == 2 and mesh.bone_weights.shape == mesh.bone_ids.shape
    assert np.allclose(mesh.bone_weights.sum(axis=1), 1.0)
    assert np.all((mesh.bone_ids >= 0) & (mesh.bone_ids < 2))
    # the ends (open borders) are kept exactly, so their vertices keep their single bone
    bottom = mesh.positions[:, 2] == 0.0
    top = mesh.positions[:, 2] == 2.0
    assert bottom.sum() == top.sum() == 16
    tip = (mesh.bone_weights * (mesh.bone_ids == 1)).sum(axis=1)
    assert np.all(tip[bottom] == 0.0) and np.all(tip[top] == 1.0)
    assert out.skeleton is model.skeleton or out.skeleton.names == model.skeleton.names
    assert [a.name for a in out.animations] == ["bend"]
    assert [m.name for m in out.materials] == ["skin"]
    assert out.format == "smd-source" and out.up_axis == "z"


def test_single_influence_skin_keeps_one_influence():
    model = skinned_cylinder()
    first = np.argmax(model.mesh.bone_weights, axis=1)
    model.mesh.bone_ids = model.mesh.bone_ids[np.arange(len(first)), first][:, None]
    model.mesh.bone_weights = np.ones((len(first), 1))
    mesh = simplify(model, ratio=0.3).mesh
    assert mesh.bone_ids.shape[1] == 1
    assert np.all(mesh.bone_weights == 1.0)


# ---------------------------------------------------------------- API contract


def test_same_seed_gives_the_same_output():
    model = Model(icosphere(4))
    a = simplify(model, ratio=0.1, seed=3).mesh
    b = simplify(model, ratio=0.1, seed=3).mesh
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.triangles, b.triangles)


def test_progress_rises_monotonically_to_one():
    values: list[float] = []
    simplify(Model(icosphere(5)), ratio=0.02, progress=values.append)
    assert len(values) >= 3
    assert values[0] == 0.0 and values[-1] == 1.0
    assert all(b >= a for a, b in itertools.pairwise(values))
    assert len(values) < 200


def test_cancel_stops_promptly():
    cancel = threading.Event()
    calls: list[float] = []

    def progress(fraction: float) -> None:
        calls.append(fraction)
        if fraction > 0.0:
            cancel.set()

    with pytest.raises(Cancelled):
        simplify(Model(icosphere(5)), ratio=0.01, progress=progress, cancel=cancel)
    assert len(calls) <= 3
    assert max(calls) < 0.5


def test_cancel_set_before_start_raises():
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(Cancelled):
        simplify(Model(icosphere(2)), ratio=0.5, cancel=cancel)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"ratio": 0.5, "triangles": 10},
        {"ratio": 0.0},
        {"ratio": 1.5},
        {"ratio": -0.1},
        {"triangles": 0},
        {"triangles": 10**9},
        {"triangles": 2.5},
        {"max_error": -1.0},
        {"max_error": float("nan")},
        {"ratio": 0.5, "method": "nonsense"},
        {"ratio": 0.5, "no_such_option": 1},
        {"ratio": 0.5, "strategy": "nonsense"},
    ],
)
def test_bad_arguments_raise_simplify_error(kwargs):
    with pytest.raises(SimplifyError):
        simplify(Model(icosphere(1)), **kwargs)


def test_max_error_stops_at_the_error_asked():
    sphere = Model(icosphere(5))
    diagonal = sphere.mesh.diagonal()
    counts = []
    for limit in (0.002, 0.01):
        out, info = simplify_with_info(sphere, max_error=limit)
        assert info["reason"] == "max error reached"
        assert info["error"] <= limit
        # the true distance to the sphere at the triangles' centres is of the order of the limit
        centres = out.mesh.positions[out.mesh.triangles].mean(axis=1)
        deviation = (1.0 - np.linalg.norm(centres, axis=1)).max() / diagonal
        assert limit / 10 < deviation < 5 * limit
        counts.append(out.mesh.triangle_count)
    assert counts[0] > counts[1]
    out, info = simplify_with_info(sphere, max_error=0.01, ratio=0.5)
    assert (
        info["reason"] == "target reached"
        and abs(out.mesh.triangle_count - sphere.mesh.triangle_count // 2) <= 2
    )


def test_model_parts_are_carried_over():
    model = skinned_cylinder()
    out = simplify(model, triangles=100)
    assert out is not model and out.mesh is not model.mesh
    assert out.skeleton.names == model.skeleton.names
    assert np.array_equal(out.skeleton.translations, model.skeleton.translations)
    assert out.animations[0].name == "bend"
    assert model.mesh.triangle_count == 20 * 16 * 2  # input untouched


# ---------------------------------------------------------------- corpus


@pytest.mark.corpus
def test_bunny_at_one_percent_has_no_triangle_facing_the_wrong_way(corpus):
    scipy_spatial = pytest.importorskip("scipy.spatial")
    import meshreducer

    model = meshreducer.load(corpus / "bunny" / "bunny.obj")
    out, info = simplify_with_info(model, ratio=0.01)
    mesh = out.mesh
    assert abs(mesh.triangle_count - round(0.01 * model.mesh.triangle_count)) <= 2, info["reason"]
    src = model.mesh
    src_normals = triangle_normals(src.positions, src.triangles)
    src_centres = src.positions[src.triangles].mean(axis=1)
    tree = scipy_spatial.cKDTree(src_centres)
    centres = mesh.positions[mesh.triangles].mean(axis=1)
    _, nearest = tree.query(centres, k=8)
    local = src_normals[nearest].mean(axis=1)  # the input surface's orientation near each output triangle
    dots = np.einsum("ij,ij->i", triangle_normals(mesh.positions, mesh.triangles), local)
    assert np.all(dots > 0.0), f"{np.count_nonzero(dots <= 0)} triangles face the wrong way"
    _, counts = edges_of(welded(mesh))
    assert np.all(counts <= 2)


@pytest.mark.corpus
def test_sorted_passes_are_as_accurate_as_the_strict_greedy_heap_on_the_bunny(corpus):
    # a pass that takes most of the remaining collapses at once ranks them by costs gone stale: that made
    # the bunny's Hausdorff distance 1.13x the heap's before passes were limited to a share of the work
    import meshreducer
    from meshreducer.metrics import surface_distance

    model = meshreducer.load(corpus / "bunny" / "bunny.obj")
    errors = {}
    for strategy in ("passes", "heap"):  # (the collapses alone: the final fit is the same for both)
        out = simplify(model, ratio=0.1, strategy=strategy, placement="quadric").mesh
        errors[strategy] = surface_distance(model.mesh, out, samples=50_000)["hausdorff_rel"]
    assert errors["passes"] <= 1.05 * errors["heap"], errors


def test_vertices_no_triangle_uses_are_dropped():
    sphere = icosphere(3)
    extra = Mesh(
        np.vstack([sphere.positions, [[5.0, 5.0, 5.0]]]),
        np.vstack([sphere.normals, [[0.0, 0.0, 1.0]]]),
        np.zeros((sphere.vertex_count + 1, 2)),
        sphere.triangles,
        sphere.material_ids,
    )
    out = simplify(Model(extra), ratio=0.5).mesh
    assert np.linalg.norm(out.positions, axis=1).max() < 1.01
    assert abs(out.triangle_count - sphere.triangle_count // 2) <= 2


def test_heap_strategy_keeps_the_same_guarantees():
    sphere = icosphere(4)
    out, info = simplify_with_info(Model(sphere), ratio=0.05, strategy="heap")
    _, counts = edges_of(welded(out.mesh))
    assert np.all(counts == 2) and euler(out.mesh) == 2
    assert abs(out.mesh.triangle_count - 256) <= 2, info["reason"]


def test_shortest_edge_method_is_dispatched():
    out, info = simplify_with_info(Model(icosphere(3)), ratio=0.5, method="shortest-edge", samples=50)
    assert info["method"] == "shortest-edge"
    assert abs(out.mesh.triangle_count - 640) <= 2


GAME_MODELS = {
    "dwarf": "goldsrc-dwarf/ref.SMD",
    "cottage": "obj-cottage/cottage.obj",
    "goblin": "source-goblin/Goblin_Reference.smd",
}


@pytest.mark.corpus
@pytest.mark.parametrize("ratio", [0.1, 0.02])
@pytest.mark.parametrize("name", sorted(GAME_MODELS))
def test_textured_game_models_reach_the_target_by_relaxing_seams(corpus, name, ratio):
    import meshreducer

    model = meshreducer.load(corpus / GAME_MODELS[name])
    src = model.mesh
    out, info = simplify_with_info(model, ratio=ratio)
    mesh = out.mesh
    if info["reason"] != "target reached":
        # the goblin at 2% (47 of its 9 pieces' 2,363 triangles): its 8 small pieces keep their simplest
        # shapes (issue 13, point 5), and the greedy order can end its body in a state where every
        # collapse would pinch it; then it must say so and name the method that gets further
        assert (
            info["reason"].startswith("no collapse possible") and "method='shortest-edge'" in info["reason"]
        )
        assert mesh.triangle_count <= 1.5 * info["target"], info["reason"]
    else:
        assert abs(mesh.triangle_count - info["target"]) <= 2, info["reason"]
    # no triangle turned against the input triangle it descends from
    source = info["source_triangles"]
    assert len(source) == mesh.triangle_count
    dots = np.einsum(
        "ij,ij->i",
        triangle_normals(mesh.positions, mesh.triangles),
        triangle_normals(src.positions, src.triangles[source]),
    )
    assert np.all(dots > 0.0), f"{np.count_nonzero(dots <= 0.0)} triangles turned over"
    assert np.array_equal(mesh.material_ids, src.material_ids[source])
    _, counts = edges_of(welded(mesh))
    assert np.all(counts <= 2), "a non-manifold edge appeared"
    # every corner keeps a uv of its material's texture
    for material in np.unique(mesh.material_ids):
        uv = mesh.uvs[mesh.triangles[mesh.material_ids == material]].reshape(-1, 2)
        ref = src.uvs[src.triangles[src.material_ids == material]].reshape(-1, 2)
        assert np.all((uv >= ref.min(axis=0) - 1e-9) & (uv <= ref.max(axis=0) + 1e-9))
    if src.bone_ids is not None:
        assert mesh.bone_ids.shape == (mesh.vertex_count, src.bone_ids.shape[1])
        assert np.allclose(mesh.bone_weights.sum(axis=1), 1.0)
        assert np.all(mesh.bone_weights >= 0.0)
        assert set(np.unique(mesh.bone_ids[mesh.bone_weights > 0])) <= set(np.unique(src.bone_ids))


def separate_spheres(count: int, subdivisions: int = 2) -> Mesh:
    parts = [icosphere(subdivisions) for _ in range(count)]
    pos = np.vstack([p.positions + np.array([3.0 * i, 0.0, 0.0]) for i, p in enumerate(parts)])
    tris = np.vstack([p.triangles + i * len(p.positions) for i, p in enumerate(parts)])
    return Mesh(pos, pos.copy(), np.zeros((len(pos), 2)), tris, np.zeros(len(tris), np.int32))


def test_a_model_of_separate_parts_stops_at_their_minimum_and_says_so():
    out, info = simplify_with_info(Model(separate_spheres(5)), triangles=2)
    assert out.mesh.triangle_count == 4 * 5  # each closed part down to a tetrahedron
    assert info["reason"].startswith("no collapse possible: the model is 5 separate parts")


@pytest.mark.corpus
def test_a_model_of_many_pieces_stops_above_an_unreachable_target_and_says_why(corpus):
    import meshreducer

    model = meshreducer.load(corpus / "source-goblin" / "Goblin_Reference.smd")
    out, info = simplify_with_info(model, ratio=0.005)  # 12 triangles asked of a model of 9 closed pieces
    assert info["reason"].startswith("no collapse possible")
    assert info["target"] < out.mesh.triangle_count <= 0.03 * model.mesh.triangle_count


def test_two_threads_give_one_answer_and_keep_the_guarantees(monkeypatch):
    from meshreducer.simplify import quadric

    use_two_threads(monkeypatch)
    mesh = icosphere(4)
    out, _ = quadric.simplify_mesh(mesh, 300)
    again, _ = quadric.simplify_mesh(mesh, 300)
    assert np.array_equal(out.triangles, again.triangles) and np.array_equal(out.positions, again.positions)
    assert abs(out.triangle_count - 300) <= 2
    assert euler(out) == euler(mesh) == 2
    _, counts = edges_of(welded(out))
    assert np.all(counts == 2)  # closed: no border edge appeared
    monkeypatch.setattr(quadric, "_cores", lambda: 1)
    alone, _ = quadric.simplify_mesh(mesh, 300)
    assert not np.array_equal(alone.positions, out.positions)  # the two-thread path did run


@pytest.mark.corpus
def test_seams_hold_while_the_target_is_far_from_where_they_block(corpus):
    import meshreducer

    # 591 triangles: the goblin's seams block at 123, and 591 is above NEAR_BLOCK triangles for each of
    # its 38 seam ends and crossings, so no second run is made
    model = meshreducer.load(corpus / "source-goblin" / "Goblin_Reference.smd")
    kept, kept_info = simplify_with_info(model, ratio=0.25, relax_seams=False)
    out, info = simplify_with_info(model, ratio=0.25)
    assert not info["seams_free_from_start"]
    assert kept_info["reason"] == info["reason"] == "target reached"
    assert info["seams_relaxed_at"] is None and info["relaxed"] == []
    assert np.array_equal(out.mesh.triangles, kept.mesh.triangles)
    assert np.array_equal(out.mesh.uvs, kept.mesh.uvs)


def test_relaxing_stops_at_a_genuine_topology_limit_and_says_why():
    # a closed textured cube cut into uv islands (a face each): relaxing lets islands merge down to a
    # tetrahedron-like closed solid, but a closed surface keeps at least 4 triangles
    cube, _ = textured_cube(2)
    out, info = simplify_with_info(Model(cube), triangles=2)
    assert out.mesh.triangle_count == 4
    assert info["reason"].startswith("no collapse possible") and "link condition" in info["reason"]
    assert info["relaxed"], "stuck on the islands without relaxing them"
    _, counts = edges_of(welded(out.mesh))
    assert np.all(counts == 2) and euler(out.mesh) == 2


@pytest.mark.corpus
def test_relaxing_seams_reduces_a_textured_game_model_further(corpus):
    import meshreducer

    model = meshreducer.load(corpus / "goldsrc-dwarf" / "ref.SMD")
    kept, kept_info = simplify_with_info(model, ratio=0.1, relax_seams=False)
    relaxed, info = simplify_with_info(model, ratio=0.1)
    assert info["seams_relaxed_at"] is not None and kept_info["seams_relaxed_at"] is None
    assert relaxed.mesh.triangle_count < kept.mesh.triangle_count
    for out in (kept, relaxed):
        mesh = out.mesh
        assert np.allclose(mesh.bone_weights.sum(axis=1), 1.0)
        assert set(np.unique(mesh.material_ids)) == set(np.unique(model.mesh.material_ids))
        assert np.all(
            (mesh.uvs >= model.mesh.uvs.min(axis=0) - 1e-9) & (mesh.uvs <= model.mesh.uvs.max(axis=0) + 1e-9)
        )
    assert info["reason"] == "target reached" and abs(relaxed.mesh.triangle_count - info["target"]) <= 2
    assert kept_info["reason"].startswith("no collapse possible")  # uv islands allow no fewer; it says so
