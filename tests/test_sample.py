"""The built-in sample (meshreducer.sample): what the issue asks of it, one test per requirement, the
SMD round trip, and that tools/make_sample.py rebuilds the shipped files byte for byte."""

from __future__ import annotations

import ast
import fnmatch
import importlib.util
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import meshreducer
from meshreducer import sample
from meshreducer.io import smd

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_DIR = ROOT / "src" / "meshreducer" / "sample"
MID_FRAME = 10  # a quarter stride: legs and tail well away from the bind pose


@pytest.fixture(scope="module")
def model() -> meshreducer.Model:
    return sample.load()


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> dict[str, Path]:
    return sample.write(tmp_path_factory.mktemp("sample"))


def welded(positions: np.ndarray) -> np.ndarray:
    """Index of each vertex's position among the distinct positions."""
    return np.unique(positions, axis=0, return_inverse=True)[1].reshape(-1)


def dense_weights(mesh: meshreducer.Mesh, bones: int) -> np.ndarray:
    w = np.zeros((mesh.vertex_count, bones))
    np.add.at(w, (np.arange(mesh.vertex_count)[:, None], mesh.bone_ids), mesh.bone_weights)
    return w


# --- what it is -----------------------------------------------------------------------------------------


def test_model_kind(model):
    assert model.format == "smd-source"
    assert model.up_axis == "z"
    model.mesh.validate()
    assert model.mesh.is_skinned


def test_skeleton_has_enough_bones(model):
    skeleton = model.skeleton
    assert 8 <= len(skeleton) <= 30
    assert len(set(skeleton.names)) == len(skeleton)
    assert (skeleton.parents == -1).sum() == 1
    skeleton.topological_order()  # no cycles
    # every bone drives some skin
    assert set(np.unique(model.mesh.bone_ids[model.mesh.bone_weights > 0])) == set(range(len(skeleton)))


def test_triangle_count(model):
    assert 2000 <= model.mesh.triangle_count <= 6000


def test_one_texture_shipped_as_png(model):
    assert len(model.materials) == 1
    material = model.materials[0]
    assert material.texture == sample.TEXTURE_FILE
    assert material.texture_found and material.texture.is_file()
    assert material.texture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(material.texture) as im:
        assert im.format == "PNG"
        assert im.size == (256, 256)
        pixels = np.asarray(im.convert("RGB")).reshape(-1, 3)
    colours = len(np.unique(pixels, axis=0))
    assert colours > 100  # painted, not flat
    assert (model.mesh.material_ids == 0).all()
    assert model.mesh.uvs.min() >= 0.0 and model.mesh.uvs.max() <= 1.0


def test_walk_animation_loops(model):
    assert [a.name for a in model.animations] == [sample.ANIMATION]
    walk = model.animation(sample.ANIMATION)
    assert walk.fps == 30.0
    assert walk.frame_count >= 30
    assert walk.bone_names == model.skeleton.names  # attached
    assert np.array_equal(walk.translations[0], walk.translations[-1])
    assert np.array_equal(walk.rotations[0], walk.rotations[-1])
    assert not np.array_equal(walk.rotations[0], walk.rotations[walk.frame_count // 2])


def test_animation_moves_vertices(model):
    diagonal = model.mesh.diagonal()
    rest = model.mesh.positions
    posed, normals = meshreducer.skin_model(model, sample.ANIMATION, frame=MID_FRAME)
    other, _ = meshreducer.skin_model(model, sample.ANIMATION, frame=MID_FRAME + 10)
    assert np.abs(posed - rest).max() > 0.05 * diagonal
    assert np.abs(posed - other).max() > 0.05 * diagonal
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    # it walks in place: the body stays where it is, feet stay near the ground
    baked = meshreducer.bake_model(model, sample.ANIMATION, frames=np.arange(model.animation(0).frame_count))
    assert np.abs(baked.mean(axis=1) - rest.mean(axis=0)).max() < 0.05 * diagonal
    assert baked[:, :, 2].min() > -0.01 * diagonal


def test_uv_seam_exists(model):
    mesh = model.mesh
    where = welded(mesh.positions)
    assert len(np.unique(where)) < mesh.vertex_count  # some positions have several vertices
    # and those vertices differ in uv: a seam (one position, several uv records)
    keys = np.column_stack([where, mesh.uvs])
    assert len(np.unique(keys, axis=0)) == mesh.vertex_count  # no two vertices are the same record
    counts = np.bincount(where)
    shared = np.flatnonzero(counts[where] > 1)
    uv_span = np.zeros((counts.size, 2))
    np.maximum.at(uv_span, where[shared], mesh.uvs[shared])
    low = np.full((counts.size, 2), np.inf)
    np.minimum.at(low, where[shared], mesh.uvs[shared])
    seams = (uv_span - low)[counts > 1].max(axis=1)
    assert (seams > 0.1).sum() >= 50  # whole seam lines, not a stray vertex


def test_skin_weights_source_form(model):
    mesh = model.mesh
    assert mesh.bone_ids.shape == mesh.bone_weights.shape == (mesh.vertex_count, 3)
    w = mesh.bone_weights
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert (mesh.bone_ids >= 0).all() and (mesh.bone_ids < len(model.skeleton)).all()
    assert (np.diff(w, axis=1) <= 0).all()  # heaviest first
    links = (w > 0).sum(axis=1)
    assert links.max() == 3 and links.min() >= 1
    assert (links >= 2).mean() > 0.2  # joints are blended, not switched


def test_skin_weights_are_smooth(model):
    """Neighbouring vertices have similar weights: no edge switches bones outright (L1 change 2)."""
    mesh = model.mesh
    w = dense_weights(mesh, len(model.skeleton))
    t = mesh.triangles
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    change = np.abs(w[edges[:, 0]] - w[edges[:, 1]]).sum(axis=1)
    assert change.max() < 1.0
    assert np.median(change) < 0.1


def test_no_degenerate_triangles_and_unit_normals(model):
    mesh = model.mesh
    p = mesh.positions[mesh.triangles]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    assert area.min() > 1e-6 * mesh.diagonal() ** 2
    where = welded(mesh.positions)[mesh.triangles]
    assert (where[:, 0] != where[:, 1]).all() and (where[:, 1] != where[:, 2]).all()
    assert (where[:, 2] != where[:, 0]).all()
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-5)


def components(triangles: np.ndarray) -> np.ndarray:
    """Connected part of each triangle, triangles meeting at a (welded) vertex being connected."""
    parent = np.arange(triangles.max() + 1)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b, c in triangles.tolist():
        ra, rb, rc = find(a), find(b), find(c)
        parent[rb] = ra
        parent[find(rc)] = ra
    return np.array([find(a) for a in triangles[:, 0].tolist()])


def test_parts_closed_and_wound_outwards(model):
    mesh = model.mesh
    tri = welded(mesh.positions)[mesh.triangles]
    # closed: every (welded) edge is used twice, once in each direction
    directed = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    forward = {tuple(e) for e in directed.tolist()}
    assert len(forward) == len(directed)
    assert all((b, a) in forward for a, b in forward)
    # counter-clockwise seen from outside: each closed part has a positive volume
    p = mesh.positions[mesh.triangles]
    signed = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])) / 6.0
    part = components(tri)
    volumes = np.bincount(np.unique(part, return_inverse=True)[1].reshape(-1), weights=signed)
    assert len(volumes) > 1 and (volumes > 0).all()
    # and the vertex normals point the same way as the faces
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    agree = np.einsum("ij,ij->i", face, mesh.normals[mesh.triangles].sum(axis=1))
    assert (agree > 0).mean() > 0.99


def test_stands_upright(model):
    """Z up: the feet are the lowest bones, the head above them, the sole on the ground."""
    skeleton = model.skeleton
    world = np.zeros((len(skeleton), 3))
    for i in skeleton.topological_order():
        parent = skeleton.parents[i]
        world[i] = skeleton.translations[i] + (world[parent] if parent >= 0 else 0.0)
    z = dict(zip(skeleton.names, world[:, 2], strict=True))
    assert z["head"] > z["pelvis"] > max(v for k, v in z.items() if k.startswith(("hand", "foot")))
    lo, hi = model.mesh.bbox()
    assert 0.0 <= lo[2] < 0.05 * (hi[2] - lo[2])


# --- what ships -------------------------------------------------------------------------------------------


def test_shipped_files_are_small():
    files = [p for p in SAMPLE_DIR.rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    assert {p.name for p in files} >= {"__init__.py", "creature.npz", "creature.png"}
    assert sum(p.stat().st_size for p in files) < 300_000


def test_package_data_lists_the_files():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = config["tool"]["setuptools"]["package-data"]["meshreducer"]
    for name in ("creature.npz", "creature.png"):
        assert any(fnmatch.fnmatch(f"sample/{name}", p) for p in patterns), name


def test_module_imports_stay_light():
    """numpy and the model only at import time (the SMD writer is imported by write())."""
    tree = ast.parse((SAMPLE_DIR / "__init__.py").read_text(encoding="utf-8"))
    imported = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add("." * node.level + (node.module or ""))
    assert imported <= {"__future__", "os", "pathlib", "numpy", "..model"}


def test_generator_rebuilds_the_shipped_files(tmp_path):
    spec = importlib.util.spec_from_file_location("make_sample", ROOT / "tools" / "make_sample.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    try:
        spec.loader.exec_module(module)
        paths = module.generate(tmp_path)
    finally:
        del sys.modules[spec.name]
    # Contents, not bytes: another zlib or Pillow packs the same arrays and pixels differently.
    hint = "differs from the shipped one: run `python tools/make_sample.py` after changing the generator"
    with np.load(tmp_path / "creature.npz") as made, np.load(SAMPLE_DIR / "creature.npz") as shipped:
        assert sorted(made.files) == sorted(shipped.files), f"creature.npz {hint}"
        for key in shipped.files:
            assert made[key].dtype == shipped[key].dtype, f"creature.npz[{key}] {hint}"
            assert np.array_equal(made[key], shipped[key]), f"creature.npz[{key}] {hint}"
    with Image.open(tmp_path / "creature.png") as made, Image.open(SAMPLE_DIR / "creature.png") as shipped:
        assert made.mode == shipped.mode and np.array_equal(np.asarray(made), np.asarray(shipped)), (
            f"creature.png {hint}"
        )
    assert set(paths.values()) == {tmp_path / "creature.npz", tmp_path / "creature.png"}


# --- as files ---------------------------------------------------------------------------------------------


def test_write_gives_the_three_files(written):
    assert set(written) == {"reference", "animation", "texture"}
    assert [p.name for p in written.values()] == ["creature.smd", "creature_walk.smd", "creature.png"]
    assert written["texture"].read_bytes() == sample.TEXTURE_FILE.read_bytes()
    assert "triangles" not in written["animation"].read_text(encoding="utf-8")


def test_written_files_load_back(model, written):
    back = meshreducer.load(written["reference"], animations=[written["animation"]])
    assert back.format == "smd-source"
    assert back.mesh.vertex_count == model.mesh.vertex_count
    assert back.mesh.triangle_count == model.mesh.triangle_count
    assert back.skeleton.names == model.skeleton.names
    np.testing.assert_array_equal(back.skeleton.parents, model.skeleton.parents)
    assert len(back.materials) == 1 and back.materials[0].texture == written["texture"]
    assert len(back.animations) == 1
    anim, walk = back.animations[0], model.animation(sample.ANIMATION)
    assert anim.frame_count == walk.frame_count
    # numbers of 6 decimals come back exactly
    np.testing.assert_array_equal(anim.translations, walk.translations)
    np.testing.assert_array_equal(anim.rotations, walk.rotations)
    # the same skin at a frame, corner by corner (the reader renumbers vertices by first use)
    tolerance = 1e-4 * model.mesh.diagonal()
    ours = meshreducer.skin_model(model, sample.ANIMATION, frame=MID_FRAME)[0][model.mesh.triangles]
    theirs = meshreducer.skin_model(back, anim, frame=MID_FRAME)[0][back.mesh.triangles]
    assert np.abs(ours - theirs).max() < tolerance
    np.testing.assert_array_equal(model.mesh.uvs[model.mesh.triangles], back.mesh.uvs[back.mesh.triangles])


def test_animation_smd_round_trip(model, tmp_path):
    """The animation SMD (smd.write with animation=) keeps every frame to 6 decimals."""
    path = tmp_path / "walk.smd"
    smd.write(model, path, animation=sample.ANIMATION)
    back = smd.read_animation(path)
    walk = model.animation(sample.ANIMATION)
    assert back.bone_names == walk.bone_names
    np.testing.assert_allclose(back.translations, walk.translations, rtol=0, atol=5e-7)
    np.testing.assert_allclose(back.rotations, walk.rotations, rtol=0, atol=5e-7)


# --- as input to the main job -------------------------------------------------------------------------------


def test_simplifies_with_valid_weights(model):
    lod = meshreducer.simplify(model, ratio=0.25)
    mesh = lod.mesh
    assert abs(mesh.triangle_count - model.mesh.triangle_count * 0.25) <= 0.05 * model.mesh.triangle_count
    assert mesh.bone_ids.shape == mesh.bone_weights.shape and mesh.bone_ids.shape[1] <= 3
    assert (mesh.bone_weights >= 0).all()
    np.testing.assert_allclose(mesh.bone_weights.sum(axis=1), 1.0, atol=1e-9)
    assert (mesh.bone_ids >= 0).all() and (mesh.bone_ids < len(model.skeleton)).all()
    positions, _ = meshreducer.skin_model(lod, sample.ANIMATION, frame=MID_FRAME)
    assert np.isfinite(positions).all()
