"""The glTF reader: tiny glTFs built in code for each feature (checked against values worked out by hand
or by an independent evaluator of the spec's formulas below), exact error pointers, mutation fuzzing,
and the corpus goblin.glb against the Source goblin it was exported from."""

from __future__ import annotations

import base64
import json
import logging
import math
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from meshreducer import anim
from meshreducer.errors import MeshFormatError
from meshreducer.io import gltf
from meshreducer.io import load as load_model

EXAMPLES = int(os.environ.get("MESHREDUCER_FUZZ_EXAMPLES", "20"))
FLOAT, UBYTE, BYTE, USHORT, SHORT, UINT = 5126, 5121, 5120, 5123, 5122, 5125
DTYPES = {FLOAT: "<f4", UBYTE: "<u1", BYTE: "<i1", USHORT: "<u2", SHORT: "<i2", UINT: "<u4"}
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
LOG = "meshreducer.io.gltf"


# --- building glTFs ----------------------------------------------------------------------------------


class Builder:
    """A glTF document made in code: the JSON and one binary buffer (the GLB BIN chunk, a .bin file or
    a data: URI). `arrays` keeps what each accessor holds, for the reference evaluator."""

    def __init__(self) -> None:
        self.json: dict = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": []}]}
        self.bin = bytearray()
        self.arrays: dict[int, np.ndarray] = {}

    def section(self, name: str) -> list:
        return self.json.setdefault(name, [])

    def add(self, name: str, item: dict) -> int:
        items = self.section(name)
        items.append(item)
        return len(items) - 1

    def view(self, data: bytes, stride: int | None = None) -> int:
        while len(self.bin) % 4:
            self.bin.append(0)
        view = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if stride:
            view["byteStride"] = stride
        self.bin += data
        return self.add("bufferViews", view)

    def accessor(self, values, component_type: int = FLOAT, normalized: bool = False, **extra) -> int:
        a = np.asarray(values)
        a2 = a.reshape(len(a), -1)
        data = a2.astype(DTYPES[component_type]).tobytes()
        acc = {"bufferView": self.view(data), "componentType": component_type, "count": len(a2)}
        acc["type"] = extra.pop("type", TYPES[a2.shape[1]])
        if normalized:
            acc["normalized"] = True
        acc.update(extra)
        index = self.add("accessors", acc)
        self.arrays[index] = a2.astype(DTYPES[component_type])  # what the file holds
        return index

    def primitive(self, positions, indices=None, mode=None, **attributes) -> dict:
        prim: dict = {"attributes": {"POSITION": self.accessor(np.asarray(positions, float))}}
        for name, index in attributes.items():
            if name == "material":
                prim["material"] = index
            else:
                prim["attributes"][name] = index
        if indices is not None:
            prim["indices"] = self.accessor(np.asarray(indices).reshape(-1, 1), USHORT)
        if mode is not None:
            prim["mode"] = mode
        return prim

    def mesh(self, *primitives: dict) -> int:
        return self.add("meshes", {"primitives": list(primitives)})

    def node(self, root: bool = False, **fields) -> int:
        index = self.add("nodes", fields)
        if root:
            self.json["scenes"][0]["nodes"].append(index)
        return index

    def glb(self) -> bytes:
        doc = dict(self.json, buffers=[{"byteLength": len(self.bin)}]) if self.bin else dict(self.json)
        text = json.dumps(doc).encode()
        text += b" " * (-len(text) % 4)
        body = bytes(self.bin) + b"\0" * (-len(self.bin) % 4)
        chunks = struct.pack("<II", len(text), 0x4E4F534A) + text
        if self.bin:
            chunks += struct.pack("<II", len(body), 0x004E4942) + body
        return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks

    def gltf_text(self, uri: str) -> str:
        return json.dumps(dict(self.json, buffers=[{"byteLength": len(self.bin), "uri": uri}]))

    def write(self, folder: Path, name: str = "model.glb") -> Path:
        path = folder / name
        if name.endswith(".glb"):
            path.write_bytes(self.glb())
        else:
            (folder / "model.bin").write_bytes(bytes(self.bin))
            path.write_text(self.gltf_text("model.bin"))
        return path


def read(b: Builder, tmp_path: Path, name: str = "model.glb"):
    return gltf.read(b.write(tmp_path, name))


SQUARE = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
SQUARE_TRIS = [0, 1, 2, 0, 2, 3]


# --- an independent evaluator of the spec's formulas (plain loops, small inputs) ---------------------


def quat_matrix(q_xyzw) -> np.ndarray:
    x, y, z, w = np.asarray(q_xyzw, float) / np.linalg.norm(q_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def trs(t=(0, 0, 0), r=(0, 0, 0, 1), s=(1, 1, 1)) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_matrix(r) * np.asarray(s, float)
    m[:3, 3] = t
    return m


def spec_slerp(a, b, u):
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = float(np.dot(a, b))
    if d < 0:
        d, b = -d, -b
    if d > 1 - 1e-15:
        return a
    th = math.acos(min(d, 1.0))
    return (math.sin((1 - u) * th) * a + math.sin(u * th) * b) / math.sin(th)


def spec_sample(times, outputs, interpolation, path, t):
    """Appendix C of the glTF 2.0 spec, one key at a time."""
    times = list(times)
    n = len(times)
    cubic = interpolation == "CUBICSPLINE"
    if path == "rotation" and not cubic:  # unit quaternions, as far as float32 can say
        outputs = [o / np.linalg.norm(o) for o in outputs]
    value = (lambda k: outputs[3 * k + 1]) if cubic else (lambda k: outputs[k])
    if t <= times[0] or n == 1:
        out = value(0)
    elif t >= times[-1]:
        out = value(n - 1)
    else:
        k = max(i for i in range(n) if times[i] <= t)
        td = times[k + 1] - times[k]
        u = (t - times[k]) / td
        if interpolation == "STEP":
            out = value(k)
        elif interpolation == "LINEAR":
            out = (
                spec_slerp(value(k), value(k + 1), u)
                if path == "rotation"
                else (1 - u) * value(k) + u * value(k + 1)
            )
        else:
            b0, a1 = outputs[3 * k + 2], outputs[3 * (k + 1)]
            out = (
                (2 * u**3 - 3 * u**2 + 1) * value(k)
                + td * (u**3 - 2 * u**2 + u) * b0
                + (-2 * u**3 + 3 * u**2) * value(k + 1)
                + td * (u**3 - u**2) * a1
            )
    out = np.asarray(out, float)
    return out / np.linalg.norm(out) if path == "rotation" else out


def spec_worlds(b: Builder, t: float | None, animation: int = 0) -> list[np.ndarray]:
    """World matrix of every node at time t (None: rest) by the spec."""
    nodes = b.json["nodes"]
    trs_now = []
    for node in nodes:
        trs_now.append(
            {
                "translation": np.asarray(node.get("translation", [0, 0, 0]), float),
                "rotation": np.asarray(node.get("rotation", [0, 0, 0, 1]), float),
                "scale": np.asarray(node.get("scale", [1, 1, 1]), float),
            }
        )
    if t is not None:
        a = b.json["animations"][animation]
        for ch in a["channels"]:
            s = a["samplers"][ch["sampler"]]
            times = b.arrays[s["input"]][:, 0]
            outputs = list(b.arrays[s["output"]].astype(float))
            trs_now[ch["target"]["node"]][ch["target"]["path"]] = spec_sample(
                times, outputs, s.get("interpolation", "LINEAR"), ch["target"]["path"], t
            )
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}

    def world(i):
        n = nodes[i]
        now = trs_now[i]
        local = (
            np.array(n["matrix"]).reshape(4, 4).T
            if "matrix" in n
            else trs(now["translation"], now["rotation"], now["scale"])
        )
        return local if i not in parent else world(parent[i]) @ local

    return [world(i) for i in range(len(nodes))]


def spec_positions(b: Builder, t: float | None, animation: int = 0) -> np.ndarray:
    """Every shown vertex at time t (skinned by the spec's joint matrices), in the reader's order."""
    worlds = spec_worlds(b, t, animation)
    nodes = b.json["nodes"]
    out = []
    order = []
    stack = list(reversed(b.json["scenes"][0]["nodes"]))
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(nodes[i].get("children", [])))
    for i in order:
        if "mesh" not in nodes[i]:
            continue
        for prim in b.json["meshes"][nodes[i]["mesh"]]["primitives"]:
            p = b.arrays[prim["attributes"]["POSITION"]].astype(float)
            if "skin" in nodes[i]:
                skin = b.json["skins"][nodes[i]["skin"]]
                ibm = b.arrays[skin["inverseBindMatrices"]].reshape(-1, 4, 4).transpose(0, 2, 1)
                j = b.arrays[prim["attributes"]["JOINTS_0"]]
                w = b.arrays[prim["attributes"]["WEIGHTS_0"]].astype(float)
                for v in range(len(p)):
                    m = sum(w[v, k] * worlds[skin["joints"][j[v, k]]] @ ibm[j[v, k]] for k in range(4))
                    out.append((m @ np.append(p[v], 1.0))[:3])
            else:
                out.extend(p @ worlds[i][:3, :3].T + worlds[i][:3, 3])
    return np.array(out)


# --- meshes ------------------------------------------------------------------------------------------


def test_indexed_triangles_uvs_flipped_default_material(tmp_path):
    b = Builder()
    uv = b.accessor([[0.0, 0.0], [1, 0], [1, 1], [0, 1]])
    b.node(root=True, mesh=b.mesh(b.primitive(SQUARE, SQUARE_TRIS, TEXCOORD_0=uv)))
    m = read(b, tmp_path)
    assert (m.format, m.up_axis, m.source) == ("gltf", "y", tmp_path / "model.glb")
    np.testing.assert_array_equal(m.mesh.positions, SQUARE)
    np.testing.assert_array_equal(m.mesh.triangles, [[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(m.mesh.uvs, [[0, 1], [1, 1], [1, 0], [0, 0]])  # v = 1 - v
    np.testing.assert_allclose(m.mesh.normals, np.tile([0, 0, 1.0], (4, 1)))  # computed: CCW faces +z
    assert [mat.name for mat in m.materials] == ["default"] and m.materials[0].diffuse == (1, 1, 1)
    assert m.skeleton is None and m.mesh.bone_ids is None and m.animations == []


def test_non_indexed_primitive_and_separate_gltf_with_bin(tmp_path):
    b = Builder()
    b.node(root=True, mesh=b.mesh(b.primitive(SQUARE[[0, 1, 2, 0, 2, 3]])))
    m = read(b, tmp_path, "model.gltf")
    np.testing.assert_array_equal(m.mesh.triangles, [[0, 1, 2], [3, 4, 5]])
    assert m.mesh.vertex_count == 6


def test_interleaved_attributes_with_byte_stride(tmp_path):
    b = Builder()
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    # position (12 bytes) + normal (12 bytes) + 8 bytes of padding per vertex: stride 32
    rows = np.zeros((4, 8), dtype="<f4")
    rows[:, :3], rows[:, 3:6] = SQUARE, normals
    view = b.view(rows.tobytes(), stride=32)
    pos = b.add("accessors", {"bufferView": view, "componentType": FLOAT, "count": 4, "type": "VEC3"})
    nrm = b.add(
        "accessors",
        {"bufferView": view, "byteOffset": 12, "componentType": FLOAT, "count": 4, "type": "VEC3"},
    )
    prim = {
        "attributes": {"POSITION": pos, "NORMAL": nrm},
        "indices": b.accessor(np.array(SQUARE_TRIS)[:, None], UBYTE),
    }
    b.node(root=True, mesh=b.mesh(prim))
    m = read(b, tmp_path)
    np.testing.assert_array_equal(m.mesh.positions, SQUARE)
    np.testing.assert_array_equal(m.mesh.normals, normals)


@pytest.mark.parametrize(
    ("component_type", "raw", "expected"),
    [
        (UBYTE, [0, 51, 255], [0.0, 0.2, 1.0]),
        (USHORT, [0, 13107, 65535], [0.0, 0.2, 1.0]),
        (BYTE, [-128, -127, 127], [-1.0, -1.0, 1.0]),
        (SHORT, [-32768, 0, 32767], [-1.0, 0.0, 1.0]),
    ],
)
def test_normalized_integers_decode_by_the_spec(tmp_path, component_type, raw, expected):
    b = Builder()
    uv = b.accessor(np.array([[r, r] for r in raw]), component_type, normalized=True)
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    b.node(root=True, mesh=b.mesh(b.primitive(tri, TEXCOORD_0=uv)))
    m = read(b, tmp_path)
    np.testing.assert_allclose(m.mesh.uvs[:, 0], expected, atol=1e-12)
    np.testing.assert_allclose(m.mesh.uvs[:, 1], 1.0 - np.array(expected), atol=1e-12)


def test_quantized_positions_and_normals(tmp_path):
    b = Builder()
    b.json["extensionsUsed"] = b.json["extensionsRequired"] = ["KHR_mesh_quantization"]
    pos = b.accessor(np.array([[0, 0, 0], [1000, 0, 0], [0, 1000, 0]]), SHORT)
    nrm = b.accessor(np.array([[0, 0, 127]] * 3), BYTE, normalized=True)
    prim = {"attributes": {"POSITION": pos, "NORMAL": nrm}}
    b.node(root=True, mesh=b.mesh(prim), scale=[0.001, 0.001, 0.001])
    m = read(b, tmp_path)
    np.testing.assert_allclose(m.mesh.positions, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(m.mesh.normals, np.tile([0, 0, 1.0], (3, 1)))


def test_sparse_accessor_with_and_without_a_buffer_view(tmp_path):
    b = Builder()
    base = b.accessor(SQUARE)
    idx_view = b.view(np.array([1, 3], "<u2").tobytes())
    val_view = b.view(np.array([[5, 5, 5], [7, 7, 7]], "<f4").tobytes())
    sparse = {
        "count": 2,
        "indices": {"bufferView": idx_view, "componentType": USHORT},
        "values": {"bufferView": val_view},
    }
    b.json["accessors"][base]["sparse"] = sparse
    zeros = b.add("accessors", {"componentType": FLOAT, "count": 4, "type": "VEC3", "sparse": sparse})
    plain_zeros = b.add("accessors", {"componentType": FLOAT, "count": 4, "type": "VEC2"})
    indices = b.accessor(np.array(SQUARE_TRIS)[:, None], USHORT)
    b.node(
        root=True,
        mesh=b.mesh(
            {"attributes": {"POSITION": base, "NORMAL": zeros, "TEXCOORD_0": plain_zeros}, "indices": indices}
        ),
    )
    m = read(b, tmp_path)
    np.testing.assert_array_equal(m.mesh.positions, [[0, 0, 0], [5, 5, 5], [1, 1, 0], [7, 7, 7]])
    np.testing.assert_allclose(m.mesh.normals[[1, 3]], np.full((2, 3), 1 / math.sqrt(3)))
    np.testing.assert_array_equal(m.mesh.uvs, [[0, 1]] * 4)


def test_strips_and_fans_follow_the_spec_winding(tmp_path):
    #   3 --- 2        strip 0 1 3 2: triangles (0 1 3), (1 2 3) -- every one counter-clockwise
    #   |   / |        fan   0 1 2 3: triangles (1 2 0), (2 3 0)
    #   0 --- 1
    b = Builder()
    strip = b.primitive(SQUARE, [0, 1, 3, 2], mode=5)
    fan = b.primitive(SQUARE, [0, 1, 2, 3], mode=6)
    stitched = b.primitive(SQUARE, [0, 1, 3, 3, 3, 2], mode=5)  # repeated indices: degenerate, dropped
    b.node(root=True, mesh=b.mesh(strip, fan, stitched))
    m = read(b, tmp_path)
    np.testing.assert_array_equal(m.mesh.triangles[:2], [[0, 1, 3], [1, 2, 3]])
    np.testing.assert_array_equal(m.mesh.triangles[2:4], np.array([[1, 2, 0], [2, 3, 0]]) + 4)
    np.testing.assert_array_equal(m.mesh.triangles[4:], np.array([[0, 1, 3]]) + 8)
    p = m.mesh.positions
    t = m.mesh.triangles
    assert (np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])[:, 2] > 0).all()


@pytest.mark.parametrize("mode", [0, 1, 2, 3])
def test_points_and_lines_are_refused(tmp_path, mode):
    b = Builder()
    b.node(root=True, mesh=b.mesh(b.primitive(SQUARE, mode=mode)))
    with pytest.raises(MeshFormatError, match=r"/meshes/0/primitives/0/mode: .*not supported") as e:
        read(b, tmp_path)
    assert str(e.value).startswith(str(tmp_path / "model.glb"))


def test_node_transforms_are_baked_with_inverse_transpose_normals_and_mirror_winding(tmp_path):
    b = Builder()
    nrm = b.accessor(np.tile([1.0, 1.0, 0.0], (4, 1)) / math.sqrt(2))
    mesh = b.mesh(b.primitive(SQUARE, SQUARE_TRIS, NORMAL=nrm))
    child = b.node(mesh=mesh, scale=[2.0, 1.0, 1.0])
    b.node(
        root=True, children=[child], translation=[0, 0, 5], rotation=[0, 0, math.sin(0.25), math.cos(0.25)]
    )
    b.node(root=True, mesh=mesh, matrix=[-1.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])  # mirror in x
    m = read(b, tmp_path)
    expected = spec_positions(b, None)
    np.testing.assert_allclose(m.mesh.positions, expected, atol=1e-12)
    world = spec_worlds(b, None)[child]
    n = np.linalg.inv(world[:3, :3]).T @ np.array([1.0, 1.0, 0.0])
    np.testing.assert_allclose(m.mesh.normals[0], n / np.linalg.norm(n), atol=1e-12)
    np.testing.assert_array_equal(m.mesh.triangles[2:], [[4, 6, 5], [4, 7, 6]])  # mirrored: turned round
    np.testing.assert_allclose(m.mesh.normals[4], [-1 / math.sqrt(2), 1 / math.sqrt(2), 0], atol=1e-12)


def test_default_scene_chooses_what_is_shown(tmp_path):
    b = Builder()
    mesh = b.mesh(b.primitive(SQUARE, SQUARE_TRIS))
    b.node(root=True, mesh=mesh)
    b.node(mesh=mesh, translation=[9, 9, 9])  # in scene 1 only
    b.json["scenes"].append({"nodes": [1]})
    b.json["scene"] = 1
    assert read(b, tmp_path).mesh.positions[0].tolist() == [9, 9, 9]
    del b.json["scene"]
    assert read(b, tmp_path).mesh.positions[0].tolist() == [0, 0, 0]
    del b.json["scenes"]
    assert read(b, tmp_path).mesh.vertex_count == 8  # every root


# --- materials and images ----------------------------------------------------------------------------

PNG = b"\x89PNG\r\n\x1a\n" + b"\0" * 20


def textured(b: Builder, images: list[dict]) -> None:
    b.json["images"] = images
    b.json["textures"] = [{"source": j} for j in range(len(images))]
    b.json["materials"] = [
        {
            "name": f"m{j}",
            "pbrMetallicRoughness": {"baseColorTexture": {"index": j}, "baseColorFactor": [0.5, 0.25, 1, 1]},
        }
        for j in range(len(images))
    ]
    prims = [b.primitive(SQUARE, SQUARE_TRIS, material=j) for j in range(len(images))]
    b.node(root=True, mesh=b.mesh(*prims))


def test_images_from_buffer_views_data_uris_and_files(tmp_path, caplog):
    b = Builder()
    (tmp_path / "wall texture.png").write_bytes(PNG)
    images = [
        {"bufferView": b.view(PNG), "mimeType": "image/png", "name": "skin"},
        {"uri": "data:image/jpeg;base64," + base64.b64encode(b"\xff\xd8jpeg").decode()},
        {"uri": "wall%20texture.png"},
        {"uri": "textures/missing.png"},
        {"bufferView": b.view(PNG), "mimeType": "image/png", "name": "../../evil/x.png"},
        {"uri": "https://example.com/tex/wood.png"},
    ]
    textured(b, images)
    with caplog.at_level(logging.WARNING, LOG):
        m = read(b, tmp_path)
    mats = m.materials
    assert [x.name for x in mats] == ["m0", "m1", "m2", "m3", "m4", "m5"]
    assert mats[0].diffuse == (0.5, 0.25, 1.0)
    assert (mats[0].image, mats[0].texture, mats[0].texture_name) == (PNG, None, "skin.png")
    assert (mats[1].image, mats[1].texture_name) == (b"\xff\xd8jpeg", "image1.jpg")
    assert (mats[2].image, mats[2].texture, mats[2].texture_name) == (
        None,
        tmp_path / "wall texture.png",
        "wall texture.png",
    )
    assert (mats[3].texture, mats[3].texture_name) == (None, "missing.png")
    assert mats[4].texture_name == "x.png"  # never a path out of the folder a writer saves into
    assert (mats[5].texture, mats[5].image, mats[5].texture_name) == (None, None, "wood.png")
    assert "missing.png" in caplog.text and "not found" in caplog.text
    assert "not a local file" in caplog.text


def test_texture_transform_and_texcoord_set(tmp_path):
    b = Builder()
    uv0 = b.accessor(np.zeros((4, 2)))
    uv1 = b.accessor(np.array([[0.0, 0.0], [1, 0], [1, 1], [0, 1]]))
    b.json["extensionsRequired"] = ["KHR_texture_transform"]
    b.json["images"] = [{"uri": "x.png"}]
    b.json["textures"] = [{"source": 0}]
    info = {
        "index": 0,
        "texCoord": 1,
        "extensions": {"KHR_texture_transform": {"offset": [0.5, 0], "scale": [0.5, 2]}},
    }
    b.json["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": info}}]
    b.node(
        root=True, mesh=b.mesh(b.primitive(SQUARE, SQUARE_TRIS, TEXCOORD_0=uv0, TEXCOORD_1=uv1, material=0))
    )
    m = read(b, tmp_path)
    # glTF uv' = (0.5 + 0.5 u, 2 v), then v flipped
    np.testing.assert_allclose(m.mesh.uvs, [[0.5, 1], [1, 1], [1, -1], [0.5, -1]])
    assert m.materials[0].name == "material0"


# --- skins and weights -------------------------------------------------------------------------------


def two_bone_rig(
    b: Builder, weights=None, joints=None, positions=None, armature=(0, 0, 0)
) -> tuple[int, int, int]:
    """root node -> joint 0 (hip) -> joint 1 (knee, 1 up); a mesh of 3 vertices skinned to them."""
    p = np.array([[0.0, 0, 0], [0, 1, 0], [0, 2, 0]]) if positions is None else positions
    j = np.array([[0, 0, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0]]) if joints is None else joints
    w = np.array([[1.0, 0, 0, 0], [0.5, 0.5, 0, 0], [1, 0, 0, 0]]) if weights is None else weights
    prim = b.primitive(p, JOINTS_0=b.accessor(j, UBYTE), WEIGHTS_0=b.accessor(w))
    knee = b.node(name="knee", translation=[0, 1, 0])
    hip = b.node(name="hip", children=[knee], translation=[0, 0, 0.5])
    # bind pose: hip at z = 0.5, knee 1 above it; the inverse bind matrices undo exactly that
    ibm = np.stack([np.linalg.inv(trs(t=(0, 0, 0.5))), np.linalg.inv(trs(t=(0, 1, 0.5)))])
    skin = b.add(
        "skins",
        {"joints": [hip, knee], "inverseBindMatrices": b.accessor(ibm.transpose(0, 2, 1).reshape(2, 16))},
    )
    body = b.node(name="body", mesh=b.mesh(prim), skin=skin, translation=[100, 0, 0])  # ignored (skinned)
    b.node(root=True, name="armature", children=[hip, body], translation=list(armature))
    return hip, knee, body


def test_skin_becomes_a_skeleton_in_the_bind_pose(tmp_path):
    b = Builder()
    two_bone_rig(b)
    m = read(b, tmp_path)
    # the armature node above the joints neither moves nor is animated: no bone
    assert m.skeleton.names == ["hip", "knee"]
    np.testing.assert_array_equal(m.skeleton.parents, [-1, 0])
    np.testing.assert_allclose(m.skeleton.translations, [[0, 0, 0.5], [0, 1, 0]], atol=1e-12)
    assert m.skeleton.scales is None
    np.testing.assert_array_equal(
        m.mesh.positions, [[0, 0, 0], [0, 1, 0], [0, 2, 0]]
    )  # node transform ignored
    np.testing.assert_array_equal(m.mesh.bone_ids, [[0, 0], [0, 1], [1, 0]])
    np.testing.assert_array_equal(m.mesh.bone_weights, [[1, 0], [0.5, 0.5], [1, 0]])


def test_an_armature_node_that_moves_the_joints_is_a_bone(tmp_path):
    b = Builder()
    two_bone_rig(b, armature=(0, 0, 2))
    m = read(b, tmp_path)
    assert m.skeleton.names == ["armature", "hip", "knee"]
    np.testing.assert_array_equal(m.skeleton.parents, [-1, 0, 1])
    np.testing.assert_array_equal(m.mesh.bone_ids, [[1, 0], [1, 2], [2, 0]])


def test_a_skin_whose_matrices_fold_in_one_offset_stands_at_rest(tmp_path):
    """gltfpack's quantized skins: integer positions, their dequantization (scale and offset) folded
    into every inverse bind matrix. The model stands as the file draws at rest (real size, bones of
    unit scale, as without the quantization), and poses as the spec says."""
    real = np.array([[0.0, 0, 0], [0, 1, 0], [0, 2, 0]])
    dequantize = trs(t=(-0.5, -0.25, 0.125), s=(2 / 16383,) * 3)
    quantized = np.round((real - dequantize[:3, 3]) / dequantize[0, 0])
    b = Builder()
    b.json["extensionsUsed"] = b.json["extensionsRequired"] = ["KHR_mesh_quantization"]
    _, knee, body = two_bone_rig(b, positions=quantized)
    skin = b.json["skins"][0]
    ibm = b.arrays[skin["inverseBindMatrices"]].reshape(-1, 4, 4).transpose(0, 2, 1) @ dequantize
    skin["inverseBindMatrices"] = b.accessor(ibm.transpose(0, 2, 1).reshape(2, 16))
    b.json["nodes"][body].update(translation=list(dequantize[:3, 3]), scale=[dequantize[0, 0]] * 3)
    q = b.accessor(np.array([[0, 0, 0, 1.0], [math.sin(0.5), 0, 0, math.cos(0.5)]]))
    animated(b, [(knee, "rotation", "LINEAR", np.array([0.0, 1.0]), b.arrays[q])])
    m = read(b, tmp_path)
    dequantized = quantized * dequantize[0, 0] + dequantize[:3, 3]  # within half a step of `real`
    np.testing.assert_allclose(m.mesh.positions, dequantized, atol=1e-6)
    np.testing.assert_allclose(m.skeleton.translations, [[0, 0, 0.5], [0, 1, 0]], atol=1e-6)
    assert m.skeleton.scales is None
    for time in (0.0, 0.4, 1.0):
        posed, _ = anim.skin_model(m, 0, time=time)
        np.testing.assert_allclose(posed, spec_positions(b, time), atol=1e-6)


def test_joints_1_folded_into_the_four_largest_with_one_warning(tmp_path, caplog):
    b = Builder()
    p = np.array([[0.0, 0, 0], [0, 1, 0], [0, 2, 0]])
    j0 = np.array([[0, 1, 0, 1], [0, 0, 0, 0], [1, 0, 0, 0]])
    w0 = np.array([[0.1, 0.2, 0.05, 0.15], [0.0, 0, 0, 0], [0.5, 0, 0, 0]])
    j1 = np.array([[1, 0, 1, 0], [0, 0, 0, 0], [0, 0, 0, 0]])
    w1 = np.array([[0.3, 0.1, 0.05, 0.05], [0.0, 0, 0, 0], [0.3, 0, 0, 0]])
    attrs = {
        "JOINTS_0": b.accessor(j0, UBYTE),
        "WEIGHTS_0": b.accessor(w0),
        "JOINTS_1": b.accessor(j1, USHORT),
        "WEIGHTS_1": b.accessor(w1),
    }
    prim = b.primitive(p, **attrs)
    knee = b.node(name="knee", translation=[0, 1, 0])
    hip = b.node(name="hip", children=[knee])
    skin = b.add("skins", {"joints": [hip, knee]})
    b.node(root=True, children=[hip])
    b.node(root=True, mesh=b.mesh(prim, dict(prim)), skin=skin)
    with caplog.at_level(logging.WARNING, LOG):
        m = read(b, tmp_path)
    assert m.skeleton.names == ["hip", "knee"]  # the node above them neither moves nor is animated
    # vertex 0: hip 0.1 + 0.05 + 0.1 + 0.05 = 0.3, knee 0.2 + 0.15 + 0.3 + 0.05 = 0.7 (merged)
    np.testing.assert_array_equal(m.mesh.bone_ids[0], [1, 0])
    np.testing.assert_allclose(m.mesh.bone_weights[0], [0.7, 0.3])
    np.testing.assert_array_equal(m.mesh.bone_ids[1], [0, 0])  # all zero: its first joint (hip), weight 1
    np.testing.assert_allclose(m.mesh.bone_weights[1], [1, 0])
    np.testing.assert_array_equal(m.mesh.bone_ids[2], [1, 0])  # knee 0.5, hip 0.3 from the second set
    np.testing.assert_allclose(m.mesh.bone_weights[2], [0.625, 0.375])
    np.testing.assert_allclose(m.mesh.bone_weights.sum(axis=1), 1)
    assert caplog.text.count("weights are all 0") == 1


def test_more_than_four_influences_keep_the_largest_with_one_warning(tmp_path, caplog):
    b = Builder()
    p = np.eye(3)
    j0, j1 = np.array([[0, 1, 2, 3]] * 3), np.array([[4, 5, 0, 0]] * 3)
    w0, w1 = np.array([[0.05, 0.1, 0.15, 0.2]] * 3), np.array([[0.25, 0.25, 0, 0]] * 3)
    joints = [b.node(name=f"j{k}") for k in range(6)]
    for k in joints:
        b.json["scenes"][0]["nodes"].append(k)
    skin = b.add("skins", {"joints": joints})
    attrs = {
        "JOINTS_0": b.accessor(j0, UBYTE),
        "WEIGHTS_0": b.accessor(w0),
        "JOINTS_1": b.accessor(j1, UBYTE),
        "WEIGHTS_1": b.accessor(w1),
    }
    prim = b.primitive(p, **attrs)
    b.node(root=True, mesh=b.mesh(prim, dict(prim)), skin=skin)
    with caplog.at_level(logging.WARNING, LOG):
        m = read(b, tmp_path)
    np.testing.assert_array_equal(m.mesh.bone_ids[0], [4, 5, 3, 2])  # 0.25, 0.25 (ties by bone), 0.2, 0.15
    np.testing.assert_allclose(m.mesh.bone_weights[0], np.array([0.25, 0.25, 0.2, 0.15]) / 0.85)
    assert caplog.text.count("more than 4 bone influences") == 1


def test_static_meshes_hang_under_bones_or_an_extra_root(tmp_path):
    b = Builder()
    hip, knee, _body = two_bone_rig(b)
    sword = b.mesh(b.primitive(SQUARE, SQUARE_TRIS))
    b.json["nodes"][knee]["children"] = [b.node(name="sword", mesh=sword, translation=[1, 0, 0])]
    b.node(root=True, name="ground", mesh=sword, translation=[0, -1, 0])
    t = b.accessor(np.array([[0.0], [1.0]]))
    q = b.accessor(np.array([[0, 0, 0, 1.0], [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]]))
    b.json["animations"] = [
        {
            "samplers": [{"input": t, "output": q}],
            "channels": [{"sampler": 0, "target": {"node": hip, "path": "rotation"}}],
        }
    ]
    m = read(b, tmp_path)
    assert m.skeleton.names == ["hip", "knee", "static_root"]
    # pre-order: hip, knee, sword (4 vertices), body (3), then the ground (4)
    np.testing.assert_array_equal(m.mesh.bone_ids[:4, 0], [1] * 4)  # the sword follows the knee
    np.testing.assert_array_equal(m.mesh.bone_ids[7:, 0], [2] * 4)  # the ground: the extra root
    for time in (0.0, 0.5, 1.0):
        posed, _ = anim.skin_model(m, 0, time=time)
        np.testing.assert_allclose(posed, spec_positions(b, time), atol=1e-9)


def test_an_animated_node_carrying_a_mesh_becomes_a_bone(tmp_path, caplog):
    b = Builder()
    box = b.mesh(b.primitive(SQUARE, SQUARE_TRIS))
    door = b.node(name="door", mesh=box)
    b.node(root=True, name="house", children=[door], translation=[0, 0, 3])
    empty = b.node(root=True, name="empty")
    t = b.accessor(np.array([[0.0], [2.0]]))
    moves = b.accessor(np.array([[0.0, 0, 0], [2, 0, 0]]))
    b.json["animations"] = [
        {
            "samplers": [{"input": t, "output": moves}],
            "channels": [
                {"sampler": 0, "target": {"node": door, "path": "translation"}},
                {"sampler": 0, "target": {"node": empty, "path": "translation"}},
            ],
        }
    ]
    with caplog.at_level(logging.WARNING, LOG):
        m = read(b, tmp_path)
    assert m.skeleton.names == ["house", "door"]
    assert "no mesh follows" in caplog.text
    posed, _ = anim.skin_model(m, 0, time=1.0)
    np.testing.assert_allclose(posed, spec_positions(b, 1.0), atol=1e-12)
    np.testing.assert_allclose(posed[0], [1, 0, 3])


def test_two_skins_binding_a_joint_differently_are_rebound(tmp_path, caplog):
    b = Builder()
    hip, knee, _body = two_bone_rig(b)
    # a second mesh bound with the knee 0.5 lower: its vertices are re-bound to the first skin's pose
    ibm = np.stack([np.linalg.inv(trs(t=(0, 0, 0.5))), np.linalg.inv(trs(t=(0, 0.5, 0.5)))])
    skin2 = b.add(
        "skins",
        {"joints": [hip, knee], "inverseBindMatrices": b.accessor(ibm.transpose(0, 2, 1).reshape(2, 16))},
    )
    p = np.array([[0.0, 0.5, 0], [0, 1.5, 0], [1, 1.5, 0]])
    prim = b.primitive(
        p,
        JOINTS_0=b.accessor(np.array([[1, 0, 0, 0]] * 3), UBYTE),
        WEIGHTS_0=b.accessor(np.array([[1.0, 0, 0, 0]] * 3)),
    )
    b.json["nodes"][-1]["children"].append(b.node(mesh=b.mesh(prim), skin=skin2))
    t = b.accessor(np.array([[0.0], [1.0]]))
    q = b.accessor(np.array([[0, 0, 0, 1.0], [math.sin(0.5), 0, 0, math.cos(0.5)]]))
    b.json["animations"] = [
        {
            "samplers": [{"input": t, "output": q}],
            "channels": [{"sampler": 0, "target": {"node": knee, "path": "rotation"}}],
        }
    ]
    with caplog.at_level(logging.WARNING, LOG):
        m = read(b, tmp_path)
    assert caplog.text.count("re-bound") == 1
    np.testing.assert_allclose(m.mesh.positions[3:], [[0, 1, 0], [0, 2, 0], [1, 2, 0]], atol=1e-12)
    for time in (0.0, 0.7):
        posed, _ = anim.skin_model(m, 0, time=time)
        np.testing.assert_allclose(posed, spec_positions(b, time), atol=1e-9)


def test_a_quantized_second_skin_is_rebound_to_the_first_skins_bind(tmp_path):
    """The first skin binds the knee away from its rest pose; a second skin, quantized (its matrices
    one offset from the rest pose), is dequantized and then re-bound to the first skin's knee: both
    corrections at once, posing as the spec says."""
    b = Builder()
    b.json["extensionsUsed"] = b.json["extensionsRequired"] = ["KHR_mesh_quantization"]
    hip, knee, _body = two_bone_rig(b)
    b.json["nodes"][knee]["translation"] = [0, 1.5, 0]  # rest: the knee 0.5 above the first skin's bind
    dequantize = trs(t=(0.25, -0.5, 0.0), s=(0.01,) * 3)
    rest = np.stack([trs(t=(0, 0, 0.5)), trs(t=(0, 1.5, 0.5))])
    ibm = np.linalg.inv(rest) @ dequantize
    skin2 = b.add(
        "skins",
        {"joints": [hip, knee], "inverseBindMatrices": b.accessor(ibm.transpose(0, 2, 1).reshape(2, 16))},
    )
    p = np.array([[0.0, 1.5, 0], [0, 2.5, 0], [1, 2.5, 0]])  # at the rest knee
    prim = b.primitive(
        np.round((p - dequantize[:3, 3]) / 0.01),
        JOINTS_0=b.accessor(np.array([[1, 0, 0, 0]] * 3), UBYTE),
        WEIGHTS_0=b.accessor(np.array([[1.0, 0, 0, 0]] * 3)),
    )
    b.json["nodes"][-1]["children"].append(b.node(mesh=b.mesh(prim), skin=skin2))
    q = b.accessor(np.array([[0, 0, 0, 1.0], [math.sin(0.5), 0, 0, math.cos(0.5)]]))
    animated(b, [(knee, "rotation", "LINEAR", np.array([0.0, 1.0]), b.arrays[q])])
    m = read(b, tmp_path)
    # in the first skin's bind pose (knee at y = 1), 0.5 lower than at rest
    np.testing.assert_allclose(m.mesh.positions[3:], [[0, 1, 0], [0, 2, 0], [1, 2, 0]], atol=1e-6)
    for time in (0.0, 0.7):
        posed, _ = anim.skin_model(m, 0, time=time)
        np.testing.assert_allclose(posed, spec_positions(b, time), atol=1e-6)  # float32 matrices


# --- animations --------------------------------------------------------------------------------------


def animated(b: Builder, channels: list[tuple[int, str, str, np.ndarray, np.ndarray]], name=None) -> None:
    """An animation of (node, path, interpolation, times, outputs) channels."""
    samplers, chans = [], []
    for node, path, interpolation, times, outputs in channels:
        samplers.append(
            {
                "input": b.accessor(np.asarray(times, float)[:, None]),
                "output": b.accessor(outputs),
                "interpolation": interpolation,
            }
        )
        chans.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})
    entry = {"samplers": samplers, "channels": chans}
    if name:
        entry["name"] = name
    b.section("animations").append(entry)


def rig_with_animation(b: Builder, *channels) -> tuple[int, int]:
    hip, knee, _ = two_bone_rig(b)
    animated(b, [(hip if who == "hip" else knee, *rest) for who, *rest in channels])
    return hip, knee


def pose_error(b: Builder, m, times, animation: int = 0) -> float:
    worst = 0.0
    for t in times:
        posed, _ = anim.skin_model(m, animation, time=float(t), loop=False)
        worst = max(worst, float(np.abs(posed - spec_positions(b, float(t), animation)).max()))
    return worst


def test_linear_keys_on_the_union_of_channel_times(tmp_path):
    b = Builder()
    q = np.array([[0, 0, 0, 1.0], [0, 0, math.sin(1.0), math.cos(1.0)], [math.sin(0.7), 0, 0, math.cos(0.7)]])
    rig_with_animation(
        b,
        ("hip", "rotation", "LINEAR", [0, 1, 3], q),
        ("knee", "translation", "LINEAR", [0.5, 2.0], np.array([[0, 1, 0], [0, 3, 1.0]])),
        ("knee", "scale", "LINEAR", [0, 2.0], np.array([[1, 1, 1], [2, 0.5, 1.0]])),
    )
    m = read(b, tmp_path)
    a = m.animations[0]
    assert a.name == "animation0" and a.source == tmp_path / "model.glb"
    np.testing.assert_array_equal(a.times, [0, 0.5, 1, 2, 3])
    assert a.rotations.shape == (5, 2, 4) and a.scales.shape == (5, 2, 3)
    np.testing.assert_allclose(
        a.translations[:, 1], [[0, 1, 0], [0, 1, 0], [0, 1 + 2 / 3, 1 / 3], [0, 3, 1], [0, 3, 1]]
    )
    np.testing.assert_allclose(np.linalg.norm(a.rotations, axis=-1), 1)
    assert pose_error(b, m, np.linspace(0, 3.5, 36)) < 2e-6  # anim's slerp: a linear shortcut below ~2 deg


def test_step_keys_are_stored_as_jumps(tmp_path):
    b = Builder()
    rig_with_animation(
        b, ("knee", "translation", "STEP", [0, 1, 2], np.array([[0, 1, 0], [0, 2, 0], [0, 3, 0.0]]))
    )
    m = read(b, tmp_path)
    a = m.animations[0]
    np.testing.assert_array_equal(a.times, [0, 1, 1, 2, 2])
    np.testing.assert_array_equal(a.translations[:, 1, 1], [1, 1, 2, 2, 3])
    for t, y in ((0.99, 1.0), (1.0, 2.0), (1.5, 2.0), (2.0, 3.0)):
        world = anim.pose_world(m, 0, time=t)
        assert world[1, 1, 3] == pytest.approx(y)  # knee's y in world space (hip at origin)
    assert pose_error(b, m, [0, 0.5, 0.999, 1.0, 1.5, 2.0]) < 1e-12


def test_cubic_spline_keys_match_the_hermite_curve(tmp_path):
    b = Builder()
    # translation: in-tangent, value, out-tangent per key
    cubic_t = np.array([[0, 0, 0], [0, 1, 0], [0, 4, 0], [0, -2, 0], [0, 3, 0], [0, 0, 0.0]])
    a0 = np.array([0, 0, 0, 1.0])
    cubic_q = np.array(
        [[0, 0, 0, 0], a0, [0.5, 0, 0, 0], [0, 0, 0, 0], [0, 0, math.sin(1.0), math.cos(1.0)], [0, 0, 0, 0.0]]
    )
    rig_with_animation(
        b,
        ("knee", "translation", "CUBICSPLINE", [0, 2], cubic_t),
        ("hip", "rotation", "CUBICSPLINE", [0, 2], cubic_q),
    )
    m = read(b, tmp_path)
    # hand-computed at t = 1 (u = 0.5, td = 2): y = 0.5 + 2 * 0.125 * 4 + 0.5 * 3 + 2 * -0.125 * -2 = 3.5
    world = anim.pose_world(m, 0, time=1.0)
    knee_local = np.linalg.inv(world[0]) @ world[1]
    assert knee_local[1, 3] == pytest.approx(3.5, rel=1e-6)
    assert pose_error(b, m, np.linspace(0, 2, 41)) < 1e-5


def random_spline(rng, path: str, keys: int = 6):
    """A cubic track as exporters write them: keys 1/30-0.5 s apart, tangents the slopes of the keys
    give, +-50 % (Blender's handles are like that); rotations turn up to 0.8 rad per key."""
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(1 / 30, 0.5, keys - 1))])
    if path == "rotation":
        axis = rng.normal(size=(keys, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        half = rng.uniform(-0.4, 0.4, keys)
        v = [np.array([0.0, 0, 0, 1])]
        for k in range(1, keys):  # compose small turns: (x, y, z, w) products
            s = np.append(np.sin(half[k]) * axis[k], np.cos(half[k]))
            a = v[-1]
            v.append(
                np.array(
                    [
                        s[3] * a[0] + s[0] * a[3] + s[1] * a[2] - s[2] * a[1],
                        s[3] * a[1] - s[0] * a[2] + s[1] * a[3] + s[2] * a[0],
                        s[3] * a[2] + s[0] * a[1] - s[1] * a[0] + s[2] * a[3],
                        s[3] * a[3] - s[0] * a[0] - s[1] * a[1] - s[2] * a[2],
                    ]
                )
            )
        v = np.array(v)
    else:
        v = rng.normal(size=3) * 5 + np.cumsum(rng.normal(size=(keys, 3)), axis=0)
    slope = np.gradient(v, times, axis=0)
    noisy = [slope * (1 + 0.5 * rng.normal(size=slope.shape)) for _ in range(2)]
    return times, v, noisy[0], noisy[1]


def test_cubic_sampling_error_is_within_the_tolerance():
    """The sub-keys of random cubic tracks, played back as anim plays them (linear, slerp), against
    the exact spline: within 1e-6 of the track's size, 1e-6 rad for rotations (the figures in
    _gltfanim's docstring are this test's, with 2,000 trials)."""
    from meshreducer.io._gltfanim import Group, _subkeys, evaluate

    rng = np.random.default_rng(7)
    worst = {"translation": 0.0, "rotation": 0.0}
    for _ in range(150):
        for path in ("translation", "rotation"):
            times, v, a, b = random_spline(rng, path)
            g = Group(
                path,
                "CUBICSPLINE",
                times,
                np.array([0]),
                [],
                [],
                values=v[None],
                in_tangents=a[None],
                out_tangents=b[None],
            )
            keys = np.unique(np.concatenate([times, _subkeys(None, g)]))
            stored = evaluate(g, keys, np.zeros(len(keys), bool))[0]
            dense = np.linspace(times[0], times[-1], 5001)
            exact = evaluate(g, dense, np.zeros(len(dense), bool))[0]
            i = np.clip(np.searchsorted(keys, dense, "right") - 1, 0, len(keys) - 2)
            u = (dense - keys[i]) / (keys[i + 1] - keys[i])
            if path == "rotation":
                played = anim.slerp(stored[i], stored[i + 1], u)
                err = 2 * np.arccos(np.abs(np.sum(played * exact, axis=-1)).clip(max=1)).max()
            else:
                played = stored[i] * (1 - u[:, None]) + stored[i + 1] * u[:, None]
                err = np.linalg.norm(played - exact, axis=-1).max() / np.linalg.norm(v, axis=-1).max()
            worst[path] = max(worst[path], err)
    assert worst["translation"] <= 1e-6 and worst["rotation"] <= 1e-6, worst


def test_several_animations_fps_and_key_times(tmp_path):
    b = Builder()
    _hip, knee, _ = two_bone_rig(b)
    y = np.column_stack([np.zeros(31), np.linspace(1, 2, 31), np.zeros(31)])
    animated(b, [(knee, "translation", "LINEAR", np.arange(31, dtype=np.float32) / 30, y)], name="walk")
    animated(b, [(knee, "translation", "LINEAR", np.arange(1, 11, dtype=np.float32) / 24, y[:10])])
    animated(b, [(knee, "translation", "LINEAR", [0, 0.1, 0.2, 0.5], y[:4])], name="odd")  # a gap
    m = read(b, tmp_path)
    walk, second, odd = m.animations
    assert (walk.name, walk.fps, walk.times, walk.frame_count) == ("walk", 30.0, None, 31)
    assert (second.name, second.fps, second.times, second.frame_count) == ("animation1", 24.0, None, 11)
    np.testing.assert_array_equal(second.translations[0], second.translations[1])  # the added key at 0
    assert odd.fps == 10.0  # the median interval; keys are frames 0, 1, 2, 5
    np.testing.assert_array_equal(odd.times, np.float32([0, 0.1, 0.2, 0.5]))  # as the file holds them
    for i in range(3):  # keys at k / fps exactly, not at the file's float32 times: 1e-7 s apart
        assert pose_error(b, m, np.linspace(0, 1.2, 13), animation=i) < 1e-6


def test_morph_targets_and_weights_channels_warn_once(tmp_path, caplog):
    b = Builder()
    target = {"POSITION": b.accessor(np.zeros((4, 3)))}
    prim = b.primitive(SQUARE, SQUARE_TRIS)
    prim["targets"] = [target]
    node = b.node(root=True, mesh=b.mesh(prim, dict(prim)))
    animated(b, [(node, "weights", "LINEAR", [0, 1], np.array([[0.0], [1.0]]))])
    animated(b, [(node, "weights", "LINEAR", [0, 1], np.array([[0.0], [1.0]]))])
    with caplog.at_level(logging.WARNING, LOG):
        m = read(b, tmp_path)
    assert m.mesh.vertex_count == 8 and m.animations == []
    said = [r.getMessage().split(": ", 1)[1] for r in caplog.records]
    assert sum("morph" in m for m in said) == 1, said  # targets and weights channels: one warning


def test_buffers_as_data_uris(tmp_path):
    b = Builder()
    b.node(root=True, mesh=b.mesh(b.primitive(SQUARE, SQUARE_TRIS)))
    path = tmp_path / "embedded.gltf"
    path.write_text(
        b.gltf_text("data:application/octet-stream;base64," + base64.b64encode(bytes(b.bin)).decode())
    )
    np.testing.assert_array_equal(gltf.read(path).mesh.positions, SQUARE)


def test_load_dispatches_both_extensions(tmp_path):
    b = Builder()
    b.node(root=True, mesh=b.mesh(b.primitive(SQUARE, SQUARE_TRIS)))
    assert load_model(b.write(tmp_path, "a.glb")).mesh.triangle_count == 2
    assert load_model(b.write(tmp_path, "a.gltf")).mesh.triangle_count == 2


def test_json_that_only_the_standard_parser_takes_reads_the_same(tmp_path):
    """The fast JSON parser refuses a byte-order mark, an integer past 64 bits and a lone surrogate,
    which Python's json reads: the reader must read such a file all the same."""
    b = Builder()
    b.node(root=True, mesh=b.mesh(b.primitive(SQUARE, SQUARE_TRIS)))
    b.json["extras"] = {"serial": 2**70, "note": "\ud800"}
    path = tmp_path / "odd.gltf"
    b.write(tmp_path, "odd.gltf")
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    np.testing.assert_array_equal(gltf.read(path).mesh.positions, SQUARE)


def test_json_errors_say_where(tmp_path):
    b = Builder()
    b.node(root=True, mesh=b.mesh(b.primitive(SQUARE, SQUARE_TRIS)))
    path = tmp_path / "broken.gltf"
    b.write(tmp_path, "broken.gltf")
    text = path.read_text()
    path.write_text(text.replace('"asset"', '"asset": NaN, "x"', 1))
    with pytest.raises(MeshFormatError, match="NaN is not a JSON number"):
        gltf.read(path)
    path.write_text("{\n" + text[1:-1] + ",\n}")
    with pytest.raises(MeshFormatError, match=r"JSON: .*\(column \d+\)") as e:
        gltf.read(path)
    assert e.value.line == 3


# --- errors name the file and the JSON pointer -------------------------------------------------------


def small_glb() -> Builder:
    b = Builder()
    _hip, knee, _ = two_bone_rig(b)
    animated(b, [(knee, "translation", "LINEAR", [0, 1], np.array([[0, 1, 0], [0, 2, 0.0]]))])
    return b


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda j: j["accessors"][0].update(count=-4),
            "/accessors/0/count: expected an integer >= 1, got -4",
        ),
        (lambda j: j["accessors"][2].update(count=400), "/accessors/2: 400 elements of 12 bytes from byte 0"),
        (
            lambda j: j["accessors"][0].update(count=400),
            "/meshes/0/primitives/0/attributes/JOINTS_0: accessor 0 has 400",
        ),
        (lambda j: j["accessors"][0].update(componentType=5124), "/accessors/0/componentType: 5124 is not"),
        (
            lambda j: j["bufferViews"][0].update(byteLength=10**9),
            "/bufferViews/0: bytes 0..1000000000 lie outside buffer 0",
        ),
        (
            lambda j: j["meshes"][0]["primitives"][0].update(material=3),
            "/meshes/0/primitives/0/material: materials 3 does not exist",
        ),
        (lambda j: j["nodes"][0].update(children=[0]), "/nodes/0/children/0: node 0 is its own child"),
        (
            lambda j: j["nodes"][1].update(rotation=[0, 0, 0, 0]),
            "/nodes/1/rotation: not a rotation quaternion",
        ),
        (
            lambda j: j.update(extensionsRequired=["KHR_draco_mesh_compression"]),
            "/extensionsRequired/0: the file requires 'KHR_draco_mesh_compression'",
        ),
        (lambda j: j["asset"].update(version="1.0"), "/asset/version: '1.0': only glTF 2.0 is read"),
        (lambda j: j["skins"][0].update(joints=[]), "/skins/0/joints: a skin needs at least one joint"),
        (
            lambda j: j["animations"][0]["samplers"][0].update(interpolation="SMOOTH"),
            "/animations/0/samplers/0/interpolation: 'SMOOTH' is not one of",
        ),
        (
            lambda j: j["animations"][0]["channels"][0].update(sampler=5),
            "/animations/0/channels/0/sampler: sampler 5 does not exist",
        ),
        (lambda j: j.update(nodes={}), "/nodes: expected an array, got an object"),
    ],
)
def test_errors_name_the_file_and_the_pointer(tmp_path, change, message):
    b = small_glb()
    change(b.json)
    path = b.write(tmp_path)
    with pytest.raises(MeshFormatError) as e:
        gltf.read(path)
    assert str(e.value).startswith(f"{path}: ")
    assert message in str(e.value)


def test_out_of_range_indices_and_joints(tmp_path):
    b = Builder()
    b.node(root=True, mesh=b.mesh(b.primitive(SQUARE, [0, 1, 9])))
    with pytest.raises(
        MeshFormatError, match=r"/accessors/1: index 9 \(element 2\) is outside the 4 vertices"
    ):
        read(b, tmp_path)
    b = Builder()
    two_bone_rig(b, joints=np.array([[0, 0, 0, 0], [0, 7, 0, 0], [1, 0, 0, 0]]))
    with pytest.raises(MeshFormatError, match=r"JOINTS_0: vertex 1 names joint 7, but /skins/0 has 2 joints"):
        read(b, tmp_path)


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda d: d[:8], "GLB header: the file has 8 bytes"),
        (lambda d: d[:4] + struct.pack("<I", 1) + d[8:], "GLB header: version 1"),
        (lambda d: d[:200], "GLB header: length"),
        (lambda d: d[:8] + struct.pack("<I", 100) + d[12:100], "runs past the end of the file"),
        (lambda d: b"glTX" + d[4:], "not a GLB file"),
        (lambda d: d[:16] + struct.pack("<I", 0x004E4942) + d[20:], "the first chunk must be JSON"),
        (lambda d: d[:20] + b"x" + d[21:], "JSON chunk: Expecting value"),
    ],
)
def test_broken_glb_containers(tmp_path, damage, message):
    path = tmp_path / "broken.glb"
    path.write_bytes(damage(small_glb().glb()))
    with pytest.raises(MeshFormatError, match=message) as e:
        gltf.read(path)
    assert str(e.value).startswith(str(path))


def test_missing_buffer_file_and_json_syntax_line(tmp_path):
    b = small_glb()
    path = tmp_path / "model.gltf"
    path.write_text(b.gltf_text("nowhere.bin"))
    with pytest.raises(MeshFormatError, match=r"/buffers/0/uri: file 'nowhere.bin' not found"):
        gltf.read(path)
    path.write_text('{\n  "asset": {"version": "2.0"},\n  "nodes": [,]\n}')
    with pytest.raises(MeshFormatError) as e:
        gltf.read(path)
    assert e.value.line == 3


# --- fuzzing: only MeshFormatError, naming the file --------------------------------------------------

JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 3),
    st.integers(2**31, 2**64),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=5),
    st.lists(st.integers(-2, 40), max_size=4),
    st.dictionaries(
        st.sampled_from(["count", "bufferView", "node", "path", "input"]), st.integers(-1, 9), max_size=2
    ),
)


def _paths(value, prefix=()):
    """Every (container, key) of a JSON value, to pick one to change."""
    out = []
    if isinstance(value, dict):
        for k, v in value.items():
            out.append((value, k))
            out += _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out.append((value, i))
            out += _paths(v, (*prefix, i))
    return out


def _check_read(path: Path) -> None:
    try:
        m = gltf.read(path)
    except MeshFormatError as exc:
        assert str(exc).startswith(f"{path}: "), str(exc)
        return
    m.mesh.validate()
    if m.mesh.bone_weights is not None and m.mesh.vertex_count:
        np.testing.assert_allclose(m.mesh.bone_weights.sum(axis=1), 1.0)


@settings(
    max_examples=EXAMPLES * 10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.data())
def test_mutated_json_fields_raise_only_format_errors(tmp_path, data):
    b = small_glb()
    for _ in range(data.draw(st.integers(1, 3))):
        spots = _paths(b.json)
        container, key = spots[data.draw(st.integers(0, len(spots) - 1))]
        if data.draw(st.booleans()) and isinstance(container, dict):
            del container[key]
        else:
            container[key] = data.draw(JUNK)
    path = tmp_path / "fuzz.glb"
    path.write_bytes(b.glb())
    _check_read(path)


def _mutated(data: bytes, edits) -> bytes:
    out = bytearray(data)
    for kind, at, length, blob in edits:
        at = at % (len(out) + 1)
        if kind == "delete":
            del out[at : at + length]
        elif kind == "replace":
            out[at : at + len(blob)] = blob
        elif kind == "insert":
            out[at:at] = blob
        else:
            del out[at:]
    return bytes(out)


EDITS = st.lists(
    st.tuples(
        st.sampled_from(["delete", "replace", "insert", "truncate"]),
        st.integers(0, 2**40),
        st.integers(1, 64),
        st.binary(min_size=1, max_size=8)
        | st.sampled_from([b"\xff\xff\xff\x7f", b"\0\0\0\0", b'"', b"9", b"-", b"]"]),
    ),
    min_size=1,
    max_size=3,
)


@settings(
    max_examples=EXAMPLES * 10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(EDITS)
def test_mutated_bytes_of_a_small_glb_raise_only_format_errors(tmp_path, edits):
    path = tmp_path / "fuzz.glb"
    path.write_bytes(_mutated(small_glb().glb(), edits))
    _check_read(path)


# --- the corpus goblin -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def goblin_glb(corpus) -> Path:
    path = corpus / "gltf-goblin-blender" / "goblin.glb"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return path


@pytest.mark.corpus
def test_goblin_counts(goblin_glb):
    m = gltf.read(goblin_glb)
    assert (m.mesh.triangle_count, m.mesh.vertex_count) == (2363, 1679)
    assert len(m.materials) == 1 and m.materials[0].name == "goblin.jpg"
    # the 35 joints; the armature node above them (identity, never animated) is no bone
    assert len(m.skeleton) == 35 and "Goblin_Reference_skeleton" not in m.skeleton.names
    joints = json.loads(
        goblin_glb.read_bytes()[20 : 20 + struct.unpack_from("<I", goblin_glb.read_bytes(), 12)[0]]
    )
    names = {joints["nodes"][j]["name"] for j in joints["skins"][0]["joints"]}
    assert len(names) == 35 and names <= set(m.skeleton.names)
    (a,) = m.animations
    assert (a.name, a.frame_count, a.fps, a.times) == ("Goblin_Anim", 800, 24.0, None)
    assert a.duration == pytest.approx(799 / 24)
    np.testing.assert_allclose(m.mesh.bone_weights.sum(axis=1), 1.0)


@pytest.mark.corpus
def test_goblin_skinned_like_the_source_smd(goblin_glb, corpus):
    from scipy.spatial import cKDTree

    ref = corpus / "source-goblin"
    smd = load_model(ref / "Goblin_Reference.smd", animations=[ref / "Goblin_Anim.smd"])
    m = gltf.read(goblin_glb)
    diagonal = smd.mesh.diagonal()
    for frame in (0, 120, 240, 500, 799):
        ours, _ = anim.skin_model(m, 0, time=frame / 24.0)
        theirs, _ = anim.skin_model(smd, 0, frame=frame)
        theirs = np.column_stack(
            [theirs[:, 0], theirs[:, 2], -theirs[:, 1]]
        )  # glTF (x, y, z) = SMD (x, z, -y)
        d_ours, _ = cKDTree(theirs).query(ours)
        d_theirs, _ = cKDTree(ours).query(theirs)
        assert max(d_ours.max(), d_theirs.max()) < 1e-5 * diagonal, frame


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(EDITS)
@pytest.mark.corpus
def test_mutated_goblin_raises_only_format_errors(tmp_path, goblin_glb, edits):
    path = tmp_path / "goblin.glb"
    path.write_bytes(_mutated(goblin_glb.read_bytes(), edits))
    _check_read(path)


@pytest.mark.corpus
def test_goblin_written_and_read_back_poses_the_same(goblin_glb, tmp_path):
    from scipy.spatial import cKDTree

    gltf_write = pytest.importorskip("meshreducer.io.gltf_write")
    m = gltf.read(goblin_glb)
    gltf_write.write(m, tmp_path / "again.glb")
    back = gltf.read(tmp_path / "again.glb")
    assert (back.mesh.triangle_count, back.mesh.vertex_count) == (2363, 1679)
    assert back.animations[0].frame_count == 800 and back.animations[0].fps == 24.0
    diagonal = m.mesh.diagonal()
    for t in (0.0, 10.0, 33.0):
        before, _ = anim.skin_model(m, 0, time=t)
        after, _ = anim.skin_model(back, 0, time=t)
        d, _ = cKDTree(before).query(after)
        assert d.max() < 1e-6 * diagonal, t


def _model_arrays(m) -> dict:
    out = {
        k: getattr(m.mesh, k)
        for k in ("positions", "normals", "uvs", "triangles", "bone_ids", "bone_weights")
    }
    out["skeleton"] = np.concatenate([m.skeleton.translations, m.skeleton.rotations], axis=1)
    for i, a in enumerate(m.animations):
        out[f"anim{i}"] = (a.translations, a.rotations, a.scales, a.times, a.fps)
    return out


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.integers(1, 5),
    st.integers(1, 40),
    st.lists(st.sampled_from([3, 3, 3, 4, 7]), min_size=5, max_size=5),
    st.lists(
        st.tuples(
            st.integers(0, 4),
            st.integers(0, 39),
            st.integers(0, 2),
            st.sampled_from([1.0 + 9 * 2.0**-23, 1.0 - 9 * 2.0**-23, 1.5, 0.0, float("nan"), float("inf")]),
        ),
        max_size=3,
    ),
    st.integers(0, 2**32 - 1),
)
def test_unit_scale_check_finds_every_key_off_1(tracks, keys, strides, bad, seed):
    """The scale tracks' check (`scatter_tracks` in UNIT mode; packed tracks are counted in one run,
    any other key by key) against numpy: -1 when every component is 1 within the tolerance, else the
    first failing track's first failing key (key x bones + bone), whatever the stride."""
    from meshreducer.io import _gltfkernels

    rng = np.random.default_rng(seed)
    tolerance = 8 * 2.0**-23
    strides = np.array(strides[:tracks], dtype=np.int64)
    starts = np.cumsum(
        np.concatenate([[rng.integers(0, 3)], strides[:-1] * keys + rng.integers(0, 3, tracks - 1)])
    )
    words = np.ones(int(starts[-1] + strides[-1] * keys + rng.integers(0, 3)), dtype=np.float32)
    words += rng.integers(-8, 9, words.size).astype(np.float32) * np.float32(2.0**-24)  # within 8 steps
    for track, key, component, value in bad:
        if track < tracks and key < keys:
            words[starts[track] + key * strides[track] + component] = value
    bones = np.sort(rng.choice(tracks + 3, tracks, replace=False)).astype(np.int64)
    nb = int(bones[-1]) + 1
    got = _gltfkernels.scatter_tracks(
        words, starts, strides, bones, _gltfkernels.UNIT, tolerance, np.empty((keys, nb, 0))
    )
    want = -1
    for i in range(tracks):
        rows = np.stack([words[starts[i] + np.arange(keys) * strides[i] + c] for c in range(3)], axis=1)
        ok = (np.abs(rows.astype(np.float64) - 1.0) <= tolerance).all(axis=1)
        if not ok.all():
            want = int(np.argmax(~ok)) * nb + int(bones[i])
            break
    assert got == want


@pytest.mark.corpus
def test_goblin_fast_paths_read_as_the_field_by_field_ones(goblin_glb, tmp_path, monkeypatch):
    """The reader's fast paths (all channels, nodes and output accessors checked at once, keys copied
    and normalised by one kernel, the bind pose decomposed in a kernel) against the paths that read
    every item field by field and decompose with numpy: the same model, the bind pose to rounding.
    The goblin as Blender wrote it and as our writer writes it (other strides and layouts)."""
    from meshreducer.io import _gltfanim, _gltfnodes, _gltfskin

    gltf_write = pytest.importorskip("meshreducer.io.gltf_write")
    again = tmp_path / "again.glb"
    gltf_write.write(gltf.read(goblin_glb), again)
    fast = {p: _model_arrays(gltf.read(p)) for p in (goblin_glb, again)}

    def numpy_skeleton(doc, names, parents, bind_world, bone_nodes):
        parent_world = np.where(
            (parents >= 0)[:, None, None], bind_world[np.maximum(parents, 0)], np.eye(4)[None]
        )
        t, r, s, _ = _gltfnodes.decompose(np.linalg.solve(parent_world, bind_world))
        unit = np.abs(s - 1.0).max() <= _gltfskin.UNIT_SCALE
        return _gltfskin.Skeleton(
            names, parents.astype(np.int32), t, _gltfskin.matrix_to_euler(r), None if unit else s
        )

    monkeypatch.setattr(_gltfanim, "_plain_channels", lambda *args: None)
    monkeypatch.setattr(_gltfanim, "_plain_spans", lambda *args: None)
    monkeypatch.setattr(_gltfnodes, "_plain_nodes", lambda *args: None)
    monkeypatch.setattr(_gltfanim, "_direct", lambda *args: False)  # keys by numpy, then normalise_keys
    monkeypatch.setattr(_gltfskin, "_skeleton", numpy_skeleton)
    for path, want in fast.items():
        got = _model_arrays(gltf.read(path))
        assert got.keys() == want.keys()
        for key in want:
            if key == "skeleton":
                np.testing.assert_allclose(got[key], want[key], rtol=0, atol=1e-12, err_msg=str(path))
            elif key.startswith("anim"):
                for a, b in zip(got[key], want[key], strict=True):
                    assert (a is None) == (b is None) and (a is None or np.array_equal(a, b)), (path, key)
            else:
                assert np.array_equal(got[key], want[key]), (path, key)


def test_nearest_rotation_is_the_polar_factor():
    """Newton-Schulz steps (`_gltfnodes.nearest_rotation`) against the SVD's polar factor: random
    rotations with float32 noise and scales removed, mirrors (det < 0) and a column of 0 (the SVD)."""
    from meshreducer.io import _gltfnodes
    from meshreducer.rotations import quaternion_to_matrix

    rng = np.random.default_rng(3)
    q = rng.normal(size=(500, 4))
    r = quaternion_to_matrix(q)
    noisy = (r + rng.normal(scale=1e-7, size=r.shape)).astype(np.float32).astype(np.float64)
    noisy /= np.linalg.norm(noisy, axis=-2, keepdims=True)
    got = _gltfnodes.nearest_rotation(noisy)
    want = _gltfnodes._svd_rotation(noisy)
    assert np.abs(got - want).max() < 1e-14
    assert np.abs(np.swapaxes(got, -1, -2) @ got - np.eye(3)).max() < 1e-14
    assert not np.shares_memory(got, noisy)
    flat = noisy.copy()
    flat[0, :, 2] = 0.0  # rank 2: no Newton-Schulz, the SVD (its det flip included)
    got = _gltfnodes.nearest_rotation(flat)
    np.testing.assert_allclose(np.linalg.det(got), 1.0)
    np.testing.assert_allclose(got, _gltfnodes._svd_rotation(flat), atol=1e-14)
