"""The glTF 2.0 writer (io/gltf_write.py) on its own: the file's structure read back by a minimal
parser of our own here (GLB chunks, accessors), so that what is checked is the bytes on disk.

What real clients make of the files (Khronos validator, three.js, a browser, Blender) is in
test_gltf_clients.py."""

from __future__ import annotations

import io
import json
import logging
import math
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest
from PIL import Image

from conftest import mode, umask
from meshreducer import anim, axes, rotations
from meshreducer.errors import MeshFormatError
from meshreducer.io import gltf, gltf_write, save
from meshreducer.model import Animation, Material, Mesh, Model, Skeleton

# ------------------------------------------------------------------------------------ reading back

_DTYPES = {5126: np.float32, 5121: np.uint8, 5123: np.uint16, 5125: np.uint32}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Gltf:
    """A written file: its JSON and its buffer, with accessors as numpy arrays."""

    def __init__(self, path: Path) -> None:
        self.path = path
        data = path.read_bytes()
        if path.suffix == ".gltf":
            self.json = json.loads(data)
            buffers = self.json.get("buffers", [])
            self.bin = (path.parent / unquote(buffers[0]["uri"])).read_bytes() if buffers else b""
            self.chunks = None
        else:
            self.json, self.bin, self.chunks = parse_glb(data)

    def accessor(self, index: int) -> np.ndarray:
        a = self.json["accessors"][index]
        view = self.json["bufferViews"][a["bufferView"]]
        width = _WIDTHS[a["type"]]
        dtype = np.dtype(_DTYPES[a["componentType"]])
        start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
        count = a["count"] * width
        assert start + count * dtype.itemsize <= view.get("byteOffset", 0) + view["byteLength"]
        values = np.frombuffer(self.bin, dtype, count, start)
        return values.reshape(a["count"], width) if width > 1 else values

    def view_bytes(self, index: int) -> bytes:
        view = self.json["bufferViews"][index]
        start = view.get("byteOffset", 0)
        return self.bin[start : start + view["byteLength"]]

    def primitives(self) -> list[dict]:
        return [p for m in self.json.get("meshes", []) for p in m["primitives"]]


def parse_glb(data: bytes) -> tuple[dict, bytes, list[tuple[int, int, int]]]:
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    chunks = []
    offset = 12
    json_doc, binary = None, b""
    while offset < len(data):
        chunk_length, chunk_type = struct.unpack_from("<II", data, offset)
        body = data[offset + 8 : offset + 8 + chunk_length]
        chunks.append((offset, chunk_length, chunk_type))
        if chunk_type == 0x4E4F534A:
            json_doc = json.loads(body)
            assert body.decode("utf-8") == body.decode("utf-8").rstrip(" ") + " " * (
                len(body) - len(body.rstrip(b" "))
            )
        elif chunk_type == 0x004E4942:
            binary = body
        offset += 8 + chunk_length
    assert offset == len(data)
    assert json_doc is not None
    return json_doc, binary, chunks


# ------------------------------------------------------------------------------------------ models

BONES = ["root", "spine", "head", "tail_root", "tail", "tip"]
PARENTS = np.array([-1, 0, 1, -1, 3, 4])  # two roots: a common root node is needed


def grid(n: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """n x n points in the z = 0 plane and their 2 (n-1)^2 counter-clockwise triangles."""
    ys, xs = np.mgrid[0:n, 0:n]
    positions = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], axis=1).astype(float)
    i = (ys[:-1, :-1] * n + xs[:-1, :-1]).ravel()
    triangles = np.concatenate([np.stack([i, i + 1, i + n + 1], 1), np.stack([i, i + n + 1, i + n], 1)])
    return positions, triangles


def skinned_model(folder: Path | None = None, up_axis: str = "y") -> Model:
    """A 3 x 3 grid on a 6-bone, 2-root skeleton; three materials, the middle one without triangles;
    links with 6 influences, a bone listed twice, weights summing to 0; an animation with jumps."""
    positions, triangles = grid(3)
    n = len(positions)
    ids = np.zeros((n, 6), np.int32)
    weights = np.zeros((n, 6))
    ids[:, 0] = np.arange(n) % 6
    weights[:, 0] = 1.0
    ids[0] = [0, 1, 2, 3, 4, 5]
    weights[0] = [0.5, 0.2, 0.1, 0.1, 0.06, 0.04]
    ids[1, :3] = [2, 2, 1]
    weights[1, :3] = [0.3, 0.3, 0.4]
    ids[2, :2] = [4, 1]
    weights[2, :2] = [0.0, 0.0]
    uvs = positions[:, :2] / 2.0
    mesh = Mesh(
        positions,
        np.tile([0.0, 0.0, 1.0], (n, 1)),
        uvs,
        triangles,
        np.array([0, 2] * (len(triangles) // 2)),
        ids,
        weights,
    )
    materials = [Material("skin", diffuse=(0.5, 0.25, 1.0)), Material("unused"), Material("cloth")]
    if folder is not None:
        texture = folder / "skin.bmp"
        Image.fromarray(np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3)).save(texture)
        materials[0] = Material("skin", texture=texture, texture_name="skin.bmp", diffuse=(0.5, 0.25, 1.0))
    skeleton = Skeleton(
        list(BONES),
        PARENTS,
        [[0, 0, 0], [0, 1, 0], [0, 1, 0], [2, 0, 0], [0, 1, 0], [0, 1, 0]],
        [[0, 0, 0], [0, 0, 0.3], [0.1, 0, 0], [0, 0, 0], [0, 0.2, 0], [0, 0, -0.4]],
    )
    model = Model(mesh, materials, skeleton, format="smd-source", up_axis=up_axis)
    model.add_animations([jumping_animation()])
    return model


JUMP_TIMES = [0.0, 0.5, 0.5, 1.0]


def jumping_animation() -> Animation:
    """Keys at 0, 0.5, 0.5 (a jump), 1 s: bone 0 moves through the repeated time without jumping,
    bone 1 holds still between jumps (a STEP track), bone 2 moves and jumps; quaternion keys whose
    sign flips from key to key; the tail scales up."""
    f, b = len(JUMP_TIMES), len(BONES)
    translations = np.zeros((f, b, 3))
    translations[:] = [[0, 0, 0], [0, 1, 0], [0, 1, 0], [2, 0, 0], [0, 1, 0], [0, 1, 0]]
    translations[:, 0, 0] = [0.0, 1.0, 1.0, 2.0]
    translations[:, 1, 2] = [0.0, 0.0, 3.0, 3.0]
    translations[:, 2, 1] = [1.0, 2.0, 5.0, 6.0]
    angles = np.array([0.0, 1.0, 1.0, 2.0])
    quaternions = np.zeros((f, b, 4))
    quaternions[..., 0] = 1.0
    quaternions[:, 0] = np.stack([np.cos(angles / 2), 0 * angles, 0 * angles, np.sin(angles / 2)], 1)
    quaternions[1::2, 0] *= -1.0  # the same rotations, on alternating hemispheres
    scales = np.ones((f, b, 3))
    scales[:, 4] = np.array([1.0, 1.5, 1.5, 2.0])[:, None]
    return Animation(
        "wag",
        list(BONES),
        PARENTS,
        translations,
        quaternions,
        times=np.array(JUMP_TIMES),
        scales=scales,
    )


def static_model() -> Model:
    positions, triangles = grid(4)
    return Model(
        Mesh(positions, np.tile([0.0, 0, 1], (16, 1)), positions[:, :2] / 3, triangles, np.zeros(18)),
        [Material("plain", diffuse=(0.2, 0.4, 0.6))],
        format="obj",
    )


@pytest.fixture
def written(tmp_path) -> Gltf:
    path = tmp_path / "model.glb"
    gltf_write.write(skinned_model(tmp_path), path)
    return Gltf(path)


# ---------------------------------------------------------------------------------------- structure


def test_glb_container_chunks_and_alignment(written):
    data = written.path.read_bytes()
    chunks = written.chunks
    assert [c[2] for c in chunks] == [0x4E4F534A, 0x004E4942]
    for offset, length, _ in chunks:
        assert offset % 4 == 0 and length % 4 == 0
    buffer = written.json["buffers"][0]
    assert "uri" not in buffer
    assert 0 <= chunks[1][1] - buffer["byteLength"] < 4  # at most the padding (no validator warning)
    assert len(data) == chunks[1][0] + 8 + chunks[1][1]


def test_asset_and_no_extras(written):
    from meshreducer import __version__

    assert written.json["asset"] == {"version": "2.0", "generator": f"MeshReducer {__version__}"}
    assert "extras" not in json.dumps(written.json)
    assert "extensionsUsed" not in written.json


def test_buffer_views_aligned_targets_set_no_stride(written):
    doc = written.json
    views = doc["bufferViews"]
    for v in views:
        assert v["byteOffset"] % 4 == 0
        assert "byteStride" not in v
    vertex_views = {
        doc["accessors"][a]["bufferView"] for p in written.primitives() for a in p["attributes"].values()
    }
    index_views = {doc["accessors"][p["indices"]]["bufferView"] for p in written.primitives()}
    for i, v in enumerate(views):
        expected = 34962 if i in vertex_views else 34963 if i in index_views else None
        assert v.get("target") == expected, i
    # every accessor its own view: none is shared, so none needs a stride
    used = [a["bufferView"] for a in doc["accessors"]]
    assert len(used) == len(set(used))


def test_one_primitive_per_material_with_triangles(written):
    doc = written.json
    assert [m["name"] for m in doc["materials"]] == ["skin", "cloth"]  # "unused" has no triangles
    prims = written.primitives()
    assert [p["material"] for p in prims] == [0, 1]
    model = skinned_model()
    for p, material in zip(prims, (0, 2), strict=True):
        mine = model.mesh.triangles[model.mesh.material_ids == material]
        corners = written.accessor(p["indices"])
        positions = written.accessor(p["attributes"]["POSITION"])
        # corner k of the primitive is corner k of the model's triangles of that material
        np.testing.assert_array_equal(
            positions[corners], model.mesh.positions[mine.ravel()].astype(np.float32)
        )
        assert written.accessor(p["indices"]).dtype == np.uint16
        # only the vertices its triangles use
        assert len(positions) == len(np.unique(mine))


def test_position_bounds_are_the_data_exactly(written):
    for p in written.primitives():
        a = written.json["accessors"][p["attributes"]["POSITION"]]
        data = written.accessor(p["attributes"]["POSITION"])
        assert a["min"] == data.min(axis=0).tolist() and a["max"] == data.max(axis=0).tolist()


def test_uvs_flip_v_and_normals_are_unit(tmp_path):
    model = skinned_model()
    model.mesh.normals[3] = 0.0  # a zero normal: replaced by the surface's
    model.mesh.normals[4] = [0.0, 0.0, 7.0]
    path = tmp_path / "m.glb"
    gltf_write.write(model, path)
    g = Gltf(path)
    p = g.primitives()[0]
    corners = g.accessor(p["indices"])
    mine = model.mesh.triangles[model.mesh.material_ids == 0].ravel()
    uv = g.accessor(p["attributes"]["TEXCOORD_0"])[corners]
    np.testing.assert_allclose(uv[:, 0], model.mesh.uvs[mine, 0], atol=1e-7)
    np.testing.assert_allclose(uv[:, 1], 1.0 - model.mesh.uvs[mine, 1], atol=1e-7)
    for q in g.primitives():
        normals = g.accessor(q["attributes"]["NORMAL"]).astype(np.float64)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
    normals = g.accessor(p["attributes"]["NORMAL"])[corners]
    np.testing.assert_allclose(normals[mine == 3], [[0, 0, 1]] * int((mine == 3).sum()), atol=1e-6)


def test_no_texcoords_for_a_model_without_uvs_or_textures(tmp_path):
    model = static_model()
    model.mesh.uvs[:] = 0.0
    gltf_write.write(model, tmp_path / "m.glb")
    assert "TEXCOORD_0" not in Gltf(tmp_path / "m.glb").primitives()[0]["attributes"]


def test_materials_base_colour_metal_roughness(written, tmp_path):
    skin, cloth = written.json["materials"]
    pbr = skin["pbrMetallicRoughness"]
    # an SMD has no colours: a textured SMD material gets glTF's default factor, 1, so that the texture
    # is not darkened by our grey; an untextured one keeps its colour
    assert "baseColorFactor" not in pbr
    assert pbr["metallicFactor"] == 0 and pbr["roughnessFactor"] == 1
    assert pbr["baseColorTexture"] == {"index": 0}
    assert "baseColorTexture" not in cloth["pbrMetallicRoughness"]
    assert "baseColorFactor" in cloth["pbrMetallicRoughness"]
    (tmp_path / "g").mkdir()
    model = skinned_model(tmp_path / "g")
    model.format = "gltf"  # a glTF's factor is its own: kept
    gltf_write.write(model, tmp_path / "g.glb")
    pbr = Gltf(tmp_path / "g.glb").json["materials"][0]["pbrMetallicRoughness"]
    assert pbr["baseColorFactor"] == [0.5, 0.25, 1.0, 1.0] and pbr["baseColorTexture"] == {"index": 0}


# ---------------------------------------------------------------------------------------- skin links


def links_of(g: Gltf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(model vertex of each glTF vertex, joints, weights) over both primitives."""
    model = skinned_model()
    vertex, joints, weights = [], [], []
    for p, material in zip(g.primitives(), (0, 2), strict=True):
        vertex.append(np.unique(model.mesh.triangles[model.mesh.material_ids == material]))
        joints.append(g.accessor(p["attributes"]["JOINTS_0"]))
        weights.append(g.accessor(p["attributes"]["WEIGHTS_0"]))
    return np.concatenate(vertex), np.concatenate(joints), np.concatenate(weights)


def test_weights_sum_to_one_at_most_four_no_duplicate_joint(written):
    _, joints, weights = links_of(written)
    assert joints.dtype == np.uint8 and weights.dtype == np.float32 and joints.shape[1] == 4
    np.testing.assert_allclose(weights.astype(np.float64).sum(axis=1), 1.0, atol=2e-7)
    assert (weights >= 0).all()
    assert (joints[weights == 0] == 0).all()  # unused slots: joint 0, weight 0
    for row_joints, row_weights in zip(joints, weights, strict=True):
        used = row_joints[row_weights > 0]
        assert len(used) == len(set(used.tolist()))


def test_links_keep_the_four_heaviest_merge_duplicates_and_follow_the_first_bone(written, caplog):
    vertex, joints, weights = links_of(written)
    row = {int(v): i for i, v in enumerate(vertex)}
    v0 = row[0]
    assert joints[v0].tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(weights[v0], np.array([0.5, 0.2, 0.1, 0.1]) / 0.9, rtol=1e-6)
    v1 = row[1]
    assert joints[v1].tolist() == [2, 1, 0, 0]
    np.testing.assert_allclose(weights[v1], [0.6, 0.4, 0, 0], rtol=1e-6)
    v2 = row[2]  # weights summing to 0: the first link's bone, as anim.skin plays it
    assert joints[v2].tolist() == [4, 0, 0, 0] and weights[v2].tolist() == [1, 0, 0, 0]


def test_more_than_four_links_is_a_warning(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="meshreducer.io.gltf_write"):
        gltf_write.write(skinned_model(), tmp_path / "m.glb")
    assert any("1 vertices have more than 4 bone links" in r.getMessage() for r in caplog.records)


def test_many_bones_use_unsigned_short_joints(tmp_path):
    model = skinned_model()
    b = 300
    model.skeleton = Skeleton(
        [f"b{i}" for i in range(b)], np.r_[-1, np.zeros(b - 1)], np.zeros((b, 3)), np.zeros((b, 3))
    )
    model.animations = []
    model.mesh.bone_ids[:, 0] = 299
    gltf_write.write(model, tmp_path / "m.glb")
    g = Gltf(tmp_path / "m.glb")
    joints = g.accessor(g.primitives()[0]["attributes"]["JOINTS_0"])
    assert joints.dtype == np.uint16 and joints.max() == 299


def test_large_primitives_use_unsigned_int_indices(tmp_path):
    positions, triangles = grid(260)  # 67,600 vertices: more than 65,535
    mesh = Mesh(
        positions,
        np.tile([0.0, 0, 1], (len(positions), 1)),
        np.zeros((len(positions), 2)),
        triangles,
        np.zeros(len(triangles)),
    )
    gltf_write.write(Model(mesh, [Material("m")]), tmp_path / "big.glb")
    g = Gltf(tmp_path / "big.glb")
    corners = g.accessor(g.primitives()[0]["indices"])
    assert corners.dtype == np.uint32
    np.testing.assert_array_equal(corners, triangles.ravel())


# ----------------------------------------------------------------------------------------- skeleton


def test_skin_ibms_last_row_exact_and_inverse_of_the_bind_pose(written):
    doc = written.json
    skin = doc["skins"][0]
    assert skin["joints"] == list(range(len(BONES)))
    ibm = written.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    assert (ibm[:, 3, :] == np.array([0, 0, 0, 1], np.float32)).all()
    world = anim.reference_world(skinned_model().skeleton)
    np.testing.assert_allclose(
        ibm.astype(np.float64) @ world, np.broadcast_to(np.eye(4), world.shape), atol=1e-6
    )


def test_joints_under_one_root_and_mesh_node_at_the_scene_root(written):
    doc = written.json
    nodes = doc["nodes"]
    skin = doc["skins"][0]
    root = skin["skeleton"]
    assert "translation" not in nodes[root] and "rotation" not in nodes[root]
    assert sorted(nodes[root]["children"]) == [0, 3]  # the skeleton's two roots
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    for joint in skin["joints"]:
        j = joint
        while j in parent:
            j = parent[j]
        assert j == root
    (mesh_node,) = [i for i, n in enumerate(nodes) if "mesh" in n]
    assert mesh_node not in parent and mesh_node in doc["scenes"][0]["nodes"]
    assert not {"translation", "rotation", "scale", "matrix"} & set(nodes[mesh_node])
    assert nodes[mesh_node]["skin"] == 0
    assert set(doc["scenes"][doc["scene"]]["nodes"]) == {mesh_node, root}


def test_single_root_skeleton_is_its_own_skin_root(tmp_path):
    model = skinned_model()
    model.skeleton.parents[3] = 2  # one tree now
    model.animations = []
    gltf_write.write(model, tmp_path / "m.glb")
    doc = Gltf(tmp_path / "m.glb").json
    assert doc["skins"][0]["skeleton"] == 0
    assert len(doc["nodes"]) == len(BONES) + 1  # bones + the mesh node, no added root


def test_joint_rest_trs_is_the_reference_pose(written):
    skeleton = skinned_model().skeleton
    nodes = written.json["nodes"]
    q = rotations.euler_to_quaternion(skeleton.rotations)
    for i in range(len(BONES)):
        assert nodes[i]["name"] == BONES[i]
        np.testing.assert_allclose(nodes[i]["translation"], skeleton.translations[i])
        xyzw = np.array(nodes[i]["rotation"])
        assert abs(abs(np.dot(xyzw, q[i, [1, 2, 3, 0]])) - 1.0) < 1e-12
        assert "scale" not in nodes[i]


def test_skeleton_scales_become_node_scales(tmp_path):
    model = skinned_model()
    model.skeleton.scales = np.ones((len(BONES), 3))
    model.skeleton.scales[2] = [2.0, 2.0, 2.0]
    model.animations = []
    gltf_write.write(model, tmp_path / "m.glb")
    g = Gltf(tmp_path / "m.glb")
    assert g.json["nodes"][2]["scale"] == [2.0, 2.0, 2.0]
    assert "scale" not in g.json["nodes"][1]
    ibm = g.accessor(g.json["skins"][0]["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    world = anim.reference_world(model.skeleton)
    np.testing.assert_allclose(
        ibm.astype(np.float64) @ world, np.broadcast_to(np.eye(4), world.shape), atol=1e-6
    )


# --------------------------------------------------------------------------------------- animations


def channels_of(g: Gltf) -> dict[tuple[int, str], tuple[np.ndarray, np.ndarray, str]]:
    a = g.json["animations"][0]
    out = {}
    for c in a["channels"]:
        s = a["samplers"][c["sampler"]]
        key = (c["target"]["node"], c["target"]["path"])
        assert key not in out
        out[key] = (g.accessor(s["input"]), g.accessor(s["output"]), s.get("interpolation", "LINEAR"))
    return out


def test_every_bone_has_translation_rotation_scale_channels(written):
    a = written.json["animations"][0]
    assert a["name"] == "wag"
    channels = channels_of(written)
    assert set(channels) == {(b, p) for b in range(len(BONES)) for p in ("translation", "rotation", "scale")}
    for s in a["samplers"]:
        bounds = written.json["accessors"][s["input"]]
        times = written.accessor(s["input"])
        assert bounds["min"] == [float(times.min())] and bounds["max"] == [float(times.max())]


def test_input_times_are_strictly_increasing_float32(written):
    for times, _, _ in channels_of(written).values():
        assert times.dtype == np.float32
        assert np.all(np.diff(times) > 0)


def test_rotations_are_unit_and_stay_on_one_hemisphere(written):
    for (_, path), (_, values, _) in channels_of(written).items():
        if path == "rotation":
            v = values.astype(np.float64)
            np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-6)
            assert np.all(np.sum(v[1:] * v[:-1], axis=1) >= 0.0)
    times, values, _ = channels_of(written)[(0, "rotation")]
    # the flipped keys are the same rotations (x y z w), turned about z by 0, 1, 2 radians
    np.testing.assert_allclose(times, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(values[:, 3], np.cos(np.array([0, 1, 2]) / 2), atol=1e-7)


def test_jumps_become_step_tracks_dropped_keys_or_a_float32_step(written):
    channels = channels_of(written)
    # bone 0 moves through the repeated time without jumping there: the repeated key is dropped
    times, values, interpolation = channels[(0, "translation")]
    assert interpolation == "LINEAR"
    np.testing.assert_array_equal(times, np.float32([0, 0.5, 1]))
    np.testing.assert_array_equal(values[:, 0], [0, 1, 2])
    # bone 1 is constant between jumps: STEP keys, each holding the value after its jump
    times, values, interpolation = channels[(1, "translation")]
    assert interpolation == "STEP"
    np.testing.assert_array_equal(times, np.float32([0, 0.5, 1]))
    np.testing.assert_array_equal(values[:, 2], [0, 3, 3])
    # bone 2 moves and jumps: the later key moves one float32 step later
    times, values, interpolation = channels[(2, "translation")]
    assert interpolation == "LINEAR"
    half = np.float32(0.5)
    np.testing.assert_array_equal(times, [0, half, np.nextafter(half, np.float32(1)), 1])
    np.testing.assert_array_equal(values[:, 1], [1, 2, 5, 6])


def test_constant_channels_keep_the_first_and_last_key(written):
    times, values, _ = channels_of(written)[(5, "translation")]
    np.testing.assert_array_equal(times, np.float32([0, 1]))
    np.testing.assert_array_equal(values, np.float32([[0, 1, 0], [0, 1, 0]]))
    times, values, _ = channels_of(written)[(4, "scale")]
    np.testing.assert_array_equal(values[:, 0], np.float32([1, 1.5, 2]))


def test_times_that_float32_merges_are_moved_apart(tmp_path):
    model = skinned_model()
    a = jumping_animation()
    a.times = np.array([0.0, 1.0, 1.0 + 1e-9, 2.0])  # distinct in float64, one float32
    a.translations[:, 0, 0] = [0.0, 1.0, 3.0, 4.0]
    model.animations = [a]
    gltf_write.write(model, tmp_path / "m.glb")
    times, _, _ = channels_of(Gltf(tmp_path / "m.glb"))[(0, "translation")]
    assert np.all(np.diff(times) > 0) and len(times) == 4


def test_a_one_frame_animation_keeps_its_one_key(tmp_path):
    model = skinned_model()
    a = model.animations[0]
    a.translations, a.rotations, a.times = a.translations[:1], a.rotations[:1], None
    a.scales = None if a.scales is None else a.scales[:1]
    gltf_write.write(model, tmp_path / "m.glb")
    for (bone, path), (times, values, _) in channels_of(Gltf(tmp_path / "m.glb")).items():
        assert len(times) == len(values) == 1, (bone, path)
    back = gltf.read(tmp_path / "m.glb").animations[0]
    assert back.frame_count == 1


def test_animations_without_scales_have_no_scale_channels(tmp_path):
    model = skinned_model()
    model.animations[0].scales = None
    gltf_write.write(model, tmp_path / "m.glb")
    assert {p for _, p in channels_of(Gltf(tmp_path / "m.glb"))} == {"translation", "rotation"}


def test_an_animation_without_scales_keeps_scale_1_over_bind_scales(tmp_path):
    """The model's animation without scale keys holds every bone at scale 1; a glTF client would hold an
    unanimated bone at its node's (bind) scale, so the writer says 1: the file poses as the same
    animation with scale keys of 1 does."""
    model = skinned_model()
    model.skeleton.scales = np.ones((len(BONES), 3))
    model.skeleton.scales[2] = [2.0, 2.0, 2.0]
    a = model.animations[0]
    a.scales = np.ones_like(a.translations)
    gltf_write.write(model, tmp_path / "ones.glb")
    a.scales = None
    gltf_write.write(model, tmp_path / "none.glb")
    _, values, _ = channels_of(Gltf(tmp_path / "none.glb"))[(2, "scale")]
    np.testing.assert_array_equal(values, np.ones((2, 3), np.float32))
    ones, none = gltf.read(tmp_path / "ones.glb"), gltf.read(tmp_path / "none.glb")
    for frame in (0, 1, 2):
        np.testing.assert_allclose(
            anim.skin_model(none, 0, frame=frame)[0], anim.skin_model(ones, 0, frame=frame)[0], atol=1e-9
        )


def test_the_written_tracks_pose_as_the_model(tmp_path):
    """Sampling the written keys the glTF way (linear / slerp / step) gives the model's own poses."""
    model = skinned_model()
    gltf_write.write(model, tmp_path / "m.glb")
    channels = channels_of(Gltf(tmp_path / "m.glb"))
    animation = model.animations[0]
    for t in (0.0, 0.2, 0.49, 0.51, 0.75, 1.0):
        translations, quaternions = anim.sample_frame(animation, t, loop=False)
        for bone in range(len(BONES)):
            times, values, interpolation = channels[(bone, "translation")]
            np.testing.assert_allclose(
                sample_track(times, values, interpolation, t), translations[bone], atol=2e-5
            )
            times, values, interpolation = channels[(bone, "rotation")]
            q = sample_track(times, values, interpolation, t, rotation=True)
            assert abs(abs(np.dot(q, quaternions[bone, [1, 2, 3, 0]])) - 1) < 1e-6


def sample_track(times, values, interpolation, t, rotation=False):
    times = times.astype(np.float64)
    values = values.astype(np.float64)
    if t <= times[0] or len(times) == 1:
        return values[0]
    if t >= times[-1]:
        return values[-1]
    i = int(np.searchsorted(times, t, side="right")) - 1
    if interpolation == "STEP":
        return values[i]
    u = (t - times[i]) / (times[i + 1] - times[i])
    if rotation:
        return anim.slerp(values[i][[3, 0, 1, 2]], values[i + 1][[3, 0, 1, 2]], u)[[1, 2, 3, 0]]
    return values[i] * (1 - u) + values[i + 1] * u


# ----------------------------------------------------------------------------------- axes, statics


def test_a_z_up_model_is_turned_y_up_in_the_data(tmp_path):
    model = skinned_model(up_axis="z")
    gltf_write.write(model, tmp_path / "m.glb")
    g = Gltf(tmp_path / "m.glb")
    p = g.primitives()[0]
    written = g.accessor(p["attributes"]["POSITION"])[g.accessor(p["indices"])]
    mine = model.mesh.positions[model.mesh.triangles[model.mesh.material_ids == 0].ravel()]
    np.testing.assert_allclose(written, np.stack([mine[:, 0], mine[:, 2], -mine[:, 1]], 1), atol=1e-6)
    turned = axes.reoriented(model, "y").skeleton
    nodes = g.json["nodes"]
    np.testing.assert_allclose(nodes[3]["translation"], turned.translations[3])  # a root: turned
    np.testing.assert_allclose(nodes[1]["translation"], model.skeleton.translations[1])  # not a root
    assert model.up_axis == "z"  # the caller's model is left as it was


def test_a_static_model_is_one_mesh_node_without_skin(tmp_path):
    gltf_write.write(static_model(), tmp_path / "s.glb")
    doc = Gltf(tmp_path / "s.glb").json
    assert doc["nodes"] == [{"name": "s", "mesh": 0}]
    assert doc["scenes"] == [{"name": "s", "nodes": [0]}]
    assert "skins" not in doc and "animations" not in doc
    assert set(doc["meshes"][0]["primitives"][0]["attributes"]) == {"POSITION", "NORMAL", "TEXCOORD_0"}


def test_a_model_without_materials_has_primitives_without_material(tmp_path):
    model = static_model()
    model.materials = []
    gltf_write.write(model, tmp_path / "s.glb")
    doc = Gltf(tmp_path / "s.glb").json
    assert "material" not in doc["meshes"][0]["primitives"][0] and "materials" not in doc


def test_a_skeleton_without_triangles_is_nodes_and_animations(tmp_path):
    model = skinned_model()
    model.mesh = Mesh.empty()
    gltf_write.write(model, tmp_path / "a.glb")
    doc = Gltf(tmp_path / "a.glb").json
    assert "meshes" not in doc and "skins" not in doc and len(doc["animations"]) == 1


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda m: m.mesh.positions.__setitem__((0, 0), np.nan), "non-finite positions"),
        (lambda m: m.mesh.positions.__setitem__((0, 0), 1e39), "float32"),
        (lambda m: m.mesh.bone_ids.__setitem__((4, 0), 6), "outside 0..5"),
        (lambda m: m.mesh.bone_weights.__setitem__((4, 0), -1.0), "negative skin weights"),
        (lambda m: m.mesh.material_ids.__setitem__(0, 3), "materials the model does not have"),
        (lambda m: setattr(m, "mesh", Mesh.empty()) or setattr(m, "skeleton", None), "nothing to write"),
        (lambda m: m.animations[0].translations.__setitem__((1, 2, 0), np.inf), "non-finite translation"),
        (lambda m: m.animations[0].rotations.__setitem__((1, 2), 0.0), r"rotation keys \(bone 2, key 1\)"),
        # no check of its own: the JSON writer's (orjson would write the NaN as null)
        (lambda m: setattr(m.materials[0], "diffuse", (np.nan, 0.0, 0.0)), "cannot write the glTF JSON"),
    ],
)
def test_models_that_cannot_be_written_are_refused_and_leave_the_file(tmp_path, change, message):
    path = tmp_path / "m.glb"
    path.write_bytes(b"old")
    model = skinned_model()
    change(model)
    with pytest.raises(MeshFormatError, match=message):
        gltf_write.write(model, path)
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.glb"]  # no temporary left


def test_names_that_say_null_take_the_json_path_and_are_kept(tmp_path):
    model = skinned_model()
    model.materials[0] = Material("null", diffuse=(0.5, 0.25, 1.0))
    model.skeleton.names[1] = "null"
    model.animations[0].bone_names[1] = "null"
    gltf_write.write(model, tmp_path / "a.glb")
    doc = Gltf(tmp_path / "a.glb").json
    assert doc["materials"][0]["name"] == "null" and doc["nodes"][1]["name"] == "null"
    assert gltf.read(tmp_path / "a.glb").skeleton.names[1] == "null"


# ------------------------------------------------------------------------------------ files, images


@pytest.mark.parametrize(("mask", "expected"), [(0o022, 0o644), (0o077, 0o600)])
@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_files_get_the_umask_mode_and_an_overwritten_one_keeps_its_own(tmp_path, mask, expected, suffix):
    out = tmp_path / "out"
    out.mkdir()
    model = skinned_model(tmp_path)
    with umask(mask):
        gltf_write.write(model, out / f"m{suffix}")
    written = sorted(out.iterdir())
    assert {p.name: oct(mode(p)) for p in written} == {p.name: oct(expected) for p in written}
    main = out / f"m{suffix}"
    main.chmod(0o640)
    with umask(0o022):
        gltf_write.write(model, main)
    assert mode(main) == 0o640


def test_gltf_variant_writes_bin_and_images_beside_it(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    model = skinned_model(tmp_path)
    gltf_write.write(model, out / "my model.gltf")
    assert sorted(p.name for p in out.iterdir()) == ["my model.bin", "my model.gltf", "skin.png"]
    g = Gltf(out / "my model.gltf")
    assert g.json["buffers"][0]["uri"] == "my%20model.bin"
    assert g.json["buffers"][0]["byteLength"] == len(g.bin)
    (image,) = g.json["images"]
    assert image["uri"] == "skin.png" and "bufferView" not in image
    # the same content as the .glb's embedded image, and the same accessors
    gltf_write.write(model, out / "m.glb")
    glb = Gltf(out / "m.glb")
    assert glb.view_bytes(glb.json["images"][0]["bufferView"]) == (out / "skin.png").read_bytes()
    assert [a["count"] for a in glb.json["accessors"]] == [a["count"] for a in g.json["accessors"]]


def test_gltf_variant_never_replaces_an_unrelated_image(tmp_path, caplog):
    out = tmp_path / "out"
    out.mkdir()
    (out / "skin.png").write_bytes(b"somebody else's")
    with caplog.at_level(logging.WARNING):
        gltf_write.write(skinned_model(tmp_path), out / "m.gltf")
    assert (out / "skin.png").read_bytes() == b"somebody else's"
    assert Gltf(out / "m.gltf").json["images"][0]["uri"] == "skin_1.png"
    assert any("skin_1.png" in r.getMessage() for r in caplog.records)
    before = sorted(p.name for p in out.iterdir())
    gltf_write.write(skinned_model(tmp_path), out / "m.gltf")  # again: the same copy is reused
    assert sorted(p.name for p in out.iterdir()) == before


def test_bmp_textures_become_png_with_the_same_pixels(written, tmp_path):
    (image,) = written.json["images"]
    assert image["mimeType"] == "image/png"
    data = written.view_bytes(image["bufferView"])
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    np.testing.assert_array_equal(
        np.asarray(Image.open(io.BytesIO(data)).convert("RGB")),
        np.asarray(Image.open(tmp_path / "skin.bmp").convert("RGB")),
    )
    assert written.json["textures"] == [{"source": 0}]


@pytest.mark.parametrize(("format_", "mime"), [("JPEG", "image/jpeg"), ("PNG", "image/png")])
def test_png_and_jpeg_textures_are_embedded_as_they_are(tmp_path, format_, mime):
    texture = tmp_path / f"skin.{format_.lower()}"
    Image.new("RGB", (8, 8), (200, 10, 30)).save(texture, format=format_)
    model = static_model()
    model.materials[0].texture = texture
    model.materials[0].texture_name = texture.name
    gltf_write.write(model, tmp_path / "m.glb")
    g = Gltf(tmp_path / "m.glb")
    (image,) = g.json["images"]
    assert image["mimeType"] == mime
    assert g.view_bytes(image["bufferView"]) == texture.read_bytes()


def test_embedded_image_bytes_are_written_as_they_are(tmp_path):
    png = io.BytesIO()
    Image.new("RGB", (2, 2), (1, 2, 3)).save(png, format="PNG")
    model = static_model()
    model.materials = [
        Material("a", image=png.getvalue(), texture_name="goblin.png"),
        Material("b", image=png.getvalue(), texture_name="goblin.png"),
    ]
    model.mesh.material_ids[:9] = 1
    gltf_write.write(model, tmp_path / "m.glb")
    g = Gltf(tmp_path / "m.glb")
    assert len(g.json["images"]) == 1 and len(g.json["textures"]) == 1  # one image, shared
    assert g.view_bytes(g.json["images"][0]["bufferView"]) == png.getvalue()
    gltf_write.write(model, tmp_path / "m.gltf")
    assert (tmp_path / "goblin.png").read_bytes() == png.getvalue()


def test_missing_and_unreadable_textures_leave_the_material_untextured(tmp_path, caplog):
    broken = tmp_path / "broken.tga"
    broken.write_bytes(b"not an image")
    model = static_model()
    model.materials = [
        Material("a", texture_name="gone.png"),
        Material("b", texture=broken, texture_name="broken.tga"),
    ]
    model.mesh.material_ids[:9] = 1
    with caplog.at_level(logging.WARNING):
        gltf_write.write(model, tmp_path / "m.glb")
    doc = Gltf(tmp_path / "m.glb").json
    assert "images" not in doc
    assert all("baseColorTexture" not in m["pbrMetallicRoughness"] for m in doc["materials"])
    messages = " ".join(r.getMessage() for r in caplog.records)
    assert "gone.png" in messages and "broken.tga" in messages


def test_save_dispatches_glb_and_gltf(tmp_path):
    pytest.importorskip(
        "meshreducer.io.gltf", reason="io/gltf.py (which re-exports the writer) has not landed"
    )
    save(static_model(), tmp_path / "s.glb")
    save(static_model(), tmp_path / "s.GLTF")
    assert Gltf(tmp_path / "s.glb").json["nodes"][0]["mesh"] == 0
    assert json.loads((tmp_path / "s.GLTF").read_text())["buffers"][0]["uri"] == "s.bin"


# ------------------------------------------------------------------------------------ corpus, reader


@pytest.mark.corpus
def test_corpus_models_write_with_their_textures(corpus, tmp_path):
    import meshreducer

    dwarf = meshreducer.load(
        corpus / "goldsrc-dwarf" / "ref.SMD", animations=[corpus / "goldsrc-dwarf" / "run.SMD"]
    )
    gltf_write.write(dwarf, tmp_path / "dwarf.glb")
    g = Gltf(tmp_path / "dwarf.glb")
    assert [i["mimeType"] for i in g.json["images"]] == ["image/png", "image/png"]
    assert len(g.json["skins"][0]["joints"]) == 47
    assert sum(len(g.accessor(p["indices"])) for p in g.primitives()) == 3 * 1896
    goblin = meshreducer.load(corpus / "source-goblin" / "Goblin_Reference.smd")
    gltf_write.write(goblin, tmp_path / "goblin.glb")
    g = Gltf(tmp_path / "goblin.glb")
    (image,) = g.json["images"]
    assert g.view_bytes(image["bufferView"]) == (corpus / "source-goblin" / "goblin.jpg").read_bytes()


def reader():
    gltf = pytest.importorskip("meshreducer.io.gltf", reason="the glTF reader (io/gltf.py) has not landed")
    if not hasattr(gltf, "read"):
        pytest.skip("io/gltf.py has no read() yet")
    return gltf


def test_round_trip_through_the_reader(tmp_path):
    gltf = reader()
    model = skinned_model(tmp_path)
    model.mesh.bone_weights[0] = [0.5, 0.2, 0.2, 0.1, 0.0, 0.0]  # 4 links: nothing to lose
    gltf_write.write(model, tmp_path / "m.glb")
    back = gltf.read(tmp_path / "m.glb")
    assert back.up_axis == "y"
    assert [m.name for m in back.materials] == ["skin", "cloth"]
    # the reader may keep the root node added above the two roots as a bone of its own
    assert set(BONES) <= set(back.skeleton.names) and len(back.skeleton) <= len(BONES) + 1
    mine = model.mesh
    corners = mine.triangles[np.argsort(mine.material_ids, kind="stable")].ravel()
    np.testing.assert_allclose(
        back.mesh.positions[back.mesh.triangles.ravel()], mine.positions[corners], atol=1e-6
    )
    np.testing.assert_allclose(back.mesh.uvs[back.mesh.triangles.ravel()], mine.uvs[corners], atol=1e-6)
    # not at 0.5 s itself: bone 2's jump there is a ramp of one float32 step in the file
    times = [0.0, 0.25, 0.49, 0.51, 0.75, 1.0]
    ours = anim.bake_model(model, 0, times=times, loop=False)
    theirs = anim.bake_model(back, 0, times=times, loop=False)
    np.testing.assert_allclose(theirs[:, back.mesh.triangles.ravel()], ours[:, corners], atol=1e-4)


@pytest.mark.corpus
def test_corpus_goblin_glb_round_trip(corpus, tmp_path):
    gltf = reader()
    source = gltf.read(corpus / "gltf-goblin-blender" / "goblin.glb")
    gltf_write.write(source, tmp_path / "again.glb")
    back = gltf.read(tmp_path / "again.glb")
    assert back.mesh.triangle_count == 2363 and back.mesh.vertex_count == 1679
    assert len(back.skeleton) == len(source.skeleton)
    times = [0.0, 4.0, 8.0, 12.0]
    diagonal = source.mesh.diagonal()
    a = anim.bake_model(source, 0, times=times)
    b = anim.bake_model(back, 0, times=times)
    corners_a = source.mesh.triangles.ravel()
    corners_b = back.mesh.triangles.ravel()
    assert np.abs(a[:, corners_a] - b[:, corners_b]).max() <= 1e-5 * diagonal
    assert math.isclose(back.animations[0].duration, source.animations[0].duration, rel_tol=1e-6)


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_a_missing_folder_is_an_error_naming_it(tmp_path, suffix):
    with pytest.raises(FileNotFoundError) as e:
        gltf_write.write(skinned_model(tmp_path), tmp_path / "nowhere" / f"m{suffix}")
    assert e.value.filename == str(tmp_path / "nowhere")
