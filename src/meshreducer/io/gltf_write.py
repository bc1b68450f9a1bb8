"""glTF 2.0 writer: a `Model` as one binary ``.glb``, or as ``.gltf`` + ``.bin`` + image files.

What a file gets (the choices a reader of the file can rely on):

- Axes: glTF is Y-up. A Z-up model (SMD) is first turned with `axes.reoriented` ((x, y, z) ->
  (x, z, -y), baked into vertices, the root bones' reference pose and their keys); no node carries
  the turn. A Y-up model is written as it is. Units are the model's own.
- Mesh: one primitive per material that has triangles (materials without triangles are left out);
  each primitive has its own vertices (those its triangles use, in the model's vertex order) and its
  triangles in the model's order, so corner k of primitive p is corner k of the model's triangles of
  that material. POSITION (with min/max), NORMAL (unit; a zero normal is replaced by the smooth
  normal of the surface), TEXCOORD_0 (glTF's v points down the image: v_gltf = 1 - v_model; left out
  when the model has no uvs and no texture), JOINTS_0 + WEIGHTS_0 for a skinned mesh. Indices are
  UNSIGNED_SHORT when a primitive has at most 65,535 vertices (65,535 itself is the restart value),
  else UNSIGNED_INT. One buffer view per accessor, 4-byte aligned, `target` set on vertex and index
  views; no view is shared, so no byteStride is needed.
- Skin links: at most 4 per vertex (glTF's JOINTS_0/WEIGHTS_0). A bone listed twice for a vertex is
  merged; links are ordered heaviest first (ties by bone), the 4 heaviest kept and renormalised to
  sum 1 (one warning saying how many vertices lost links); unused slots are joint 0 with weight 0; a
  vertex whose weights sum to 0 gets its first link's bone with weight 1 (as `anim.skin` plays it).
  JOINTS_0 is UNSIGNED_BYTE for up to 256 bones, else UNSIGNED_SHORT.
- Materials: name, baseColorFactor from `Material.diffuse` (alpha 1; left at 1 for textured SMD
  materials, whose grey means nothing), metallicFactor 0 (game
  textures are not metal), roughnessFactor 1, and the texture as baseColorTexture. Images: the
  embedded bytes of a glTF source (`Material.image`) and PNG or JPEG files go in as they are; other
  images Pillow reads (BMP, TGA, ...) are converted to PNG. In a ``.glb`` they are buffer views of
  the BIN chunk; beside a ``.gltf`` they are files, by the copy rule of `textures.copy_texture` (an
  identical file is reused, a different file of that name is never replaced). A texture that cannot
  be found or read leaves its material untextured, with a warning.
- Skeleton: one node per bone (node i is bone i), its rest TRS the reference (bind) pose; the joints
  hang under one root: the skeleton's own when it has one, else a node added above its roots.
  `skin.skeleton` is that root. Inverse bind matrices are inverse(world(reference)) with their last
  row exactly (0, 0, 0, 1). The skinned mesh node is a child of the scene, with no transform of its
  own (glTF ignores it), so vertices are in model space in the bind pose as in the model.
- Animations: one per `Animation`, named after it, with translation, rotation and (when the
  animation has scales) scale channels for every bone, LINEAR between keys at `key_times()`. A
  channel whose keys are all equal is written as its first and last key (exact). Rotations are unit
  quaternions kept on one hemisphere from key to key. glTF inputs must increase strictly: a repeated
  time (a jump, see `Animation.times`) becomes a STEP sampler where the channel is constant between
  its jumps (exact), the key is dropped where the channel does not jump there, and otherwise the later
  key moves one float32 step later (a 1e-7 s ramp in place of the jump). Times are float32 and are
  checked to increase strictly after that rounding too.
- asset.generator is "MeshReducer <version>"; no extras.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import re
import struct
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import orjson

from .. import __version__
from .._atomic import atomic_write
from ..axes import reoriented
from ..errors import MeshFormatError
from ..model import Animation, Material, Mesh, Model, Skeleton, attach_animation, bone_depths
from ..rotations import euler_to_quaternion
from .textures import copy_texture, save_texture_bytes

log = logging.getLogger(__name__)

# glTF enums (component types, buffer view targets)
FLOAT = 5126
UNSIGNED_BYTE = 5121
UNSIGNED_SHORT = 5123
UNSIGNED_INT = 5125
ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963

_COMPONENT_TYPES = {
    np.dtype(np.float32): FLOAT,
    np.dtype(np.uint8): UNSIGNED_BYTE,
    np.dtype(np.uint16): UNSIGNED_SHORT,
    np.dtype(np.uint32): UNSIGNED_INT,
}
_ELEMENT_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}

GLB_MAGIC = b"glTF"
GLB_VERSION = 2
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

MAX_INFLUENCES = 4  # JOINTS_0 / WEIGHTS_0 are VEC4; more sets are optional in clients
MAX_USHORT_VERTICES = 65535  # indices 0..65534: 65535 is the primitive restart value

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SIGNATURE = b"\xff\xd8\xff"

_UNSAFE_FILE_CHARACTERS = re.compile(r'[\\/:*?"<>|\x00-\x1f]')


def write(model: Model, path: str | PathLike[str]) -> None:
    """Write `model` as `path`: a ``.gltf`` path gets ``.gltf`` + ``.bin`` + images beside it, any
    other (``.glb``) one binary file. Every file is written atomically (see the module docstring for
    what goes in)."""
    path = Path(path)
    separate = path.suffix.lower() == ".gltf"
    if model.up_axis != "y":
        model = reoriented(model, "y")
    document = _Document(path, separate, colourless=str(model.format or "").startswith("smd"))
    document.add_model(model)
    if separate:
        _write_separate(document, path)
    else:
        _write_glb(document, path)


# --------------------------------------------------------------------------------------- the document


@dataclass
class _Image:
    data: bytes
    mime: str
    name: str  # file name beside a .gltf
    source: Path | None  # the file it was read from, when written unchanged


class _Document:
    """The JSON tree and the binary buffer it points into, built side by side."""

    def __init__(self, path: Path, separate: bool, colourless: bool = False) -> None:
        self.path = path
        self.separate = separate
        # SMD has no colours: its materials' diffuse is our grey for untextured drawing, and glTF
        # would multiply a texture by it, so textured SMD materials get glTF's default factor, 1
        self.colourless = colourless
        self.json: dict[str, Any] = {"asset": {"version": "2.0", "generator": f"MeshReducer {__version__}"}}
        self.parts: list[Any] = []  # numpy arrays and bytes, in buffer order (written without copies)
        self.length = 0
        self.images: list[_Image] = []
        self.missing_textures: list[str] = []  # named by materials, not found when the model was read
        self._image_keys: dict[str, int] = {}

    # -- buffer ---------------------------------------------------------------------------------------

    def _list(self, key: str) -> list:
        return self.json.setdefault(key, [])

    def view(self, data: np.ndarray | bytes, target: int | None = None) -> int:
        """A buffer view of `data` at the next 4-byte boundary."""
        pad = -self.length % 4
        if pad:
            self.parts.append(bytes(pad))
            self.length += pad
        nbytes = data.nbytes if isinstance(data, np.ndarray) else len(data)
        view: dict[str, Any] = {"buffer": 0, "byteOffset": self.length, "byteLength": nbytes}
        if target is not None:
            view["target"] = target
        self.parts.append(data)
        self.length += nbytes
        views = self._list("bufferViews")
        views.append(view)
        return len(views) - 1

    def accessor(
        self, array: np.ndarray, width: int, *, target: int | None = None, bounds: bool = False
    ) -> int:
        """An accessor (and its own view) of `array`: (count, width) or (count,) of a glTF component type."""
        a = np.ascontiguousarray(array)
        count = len(a)
        entry: dict[str, Any] = {
            "bufferView": self.view(a, target),
            "componentType": _COMPONENT_TYPES[a.dtype],
            "count": count,
            "type": _ELEMENT_TYPES[width],
        }
        if bounds and count:
            columns = a.reshape(count, -1)
            # float() of a float32 is that float32 exactly: the validator compares bounds bit for bit
            entry["min"] = [float(x) for x in columns.min(axis=0)]
            entry["max"] = [float(x) for x in columns.max(axis=0)]
        accessors = self._list("accessors")
        accessors.append(entry)
        return len(accessors) - 1

    # -- model ----------------------------------------------------------------------------------------

    def add_model(self, model: Model) -> None:
        mesh = model.mesh
        name = self.path.stem
        if mesh.triangle_count == 0 and model.skeleton is None:
            raise MeshFormatError("nothing to write: the model has no triangles and no skeleton", self.path)
        skeleton = model.skeleton
        nodes = self._list("nodes")
        scene_nodes: list[int] = []
        root = None
        if skeleton is not None and len(skeleton):
            root = self.add_skeleton(skeleton)
            scene_nodes.append(root)
        if mesh.triangle_count:
            skinned = skeleton is not None and len(skeleton) > 0 and mesh.bone_ids is not None
            mesh_index = self.add_mesh(mesh, model.materials, skeleton if skinned else None, name)
            node: dict[str, Any] = {"name": name, "mesh": mesh_index}
            if skinned:
                assert skeleton is not None and root is not None
                node["skin"] = self.add_skin(skeleton, root)
            nodes.append(node)
            scene_nodes.insert(0, len(nodes) - 1)
        self.json["scenes"] = [{"name": name, "nodes": scene_nodes}]
        self.json["scene"] = 0
        if self.missing_textures:
            # one line for the file: the reader has already named each missing texture
            log.warning(
                "%s: %d texture(s) not found (first: %s); their materials are written without them",
                self.path,
                len(self.missing_textures),
                self.missing_textures[0],
            )
        if skeleton is not None and len(skeleton):
            for animation in model.animations:
                self.add_animation(animation, skeleton)
        elif model.animations:
            log.warning("%s: the model has no skeleton; its animations are not written", self.path)

    # -- mesh -----------------------------------------------------------------------------------------

    def add_mesh(self, mesh: Mesh, materials: list[Material], skeleton: Skeleton | None, name: str) -> int:
        n = mesh.vertex_count
        ids = mesh.material_ids
        if len(materials) and len(ids) and (ids.min() < 0 or ids.max() >= len(materials)):
            raise MeshFormatError("triangles refer to materials the model does not have", self.path)
        for label, array in (("positions", mesh.positions), ("uvs", mesh.uvs)):
            if not np.isfinite(array).all():
                raise MeshFormatError(f"cannot write non-finite {label}", self.path)
        with np.errstate(over="ignore"):  # beyond float32's range: refused just below
            positions = mesh.positions.astype(np.float32)
        if not np.isfinite(positions).all():
            raise MeshFormatError("positions beyond the float32 range cannot be written as glTF", self.path)
        normals = _unit_normals(mesh)
        textured = any(m.texture is not None or m.image is not None for m in materials)
        uvs = None
        if textured or np.any(mesh.uvs):
            uvs = np.empty((n, 2), np.float32)
            uvs[:, 0] = mesh.uvs[:, 0]
            uvs[:, 1] = 1.0 - mesh.uvs[:, 1]
        joints = weights = None
        if skeleton is not None:
            assert mesh.bone_ids is not None and mesh.bone_weights is not None
            joints, weights = _skin_links(mesh.bone_ids, mesh.bone_weights, len(skeleton), self.path)

        primitives = []
        material_indices: dict[int, int] = {}
        for material, triangles in _groups(mesh, len(materials)):
            vertices, corners = _vertices_of(triangles, n)
            count = n if vertices is None else len(vertices)

            def pick(a: np.ndarray, vertices: np.ndarray | None = vertices) -> np.ndarray:
                return a if vertices is None else a[vertices]

            attributes = {
                "POSITION": self.accessor(pick(positions), 3, target=ARRAY_BUFFER, bounds=True),
                "NORMAL": self.accessor(pick(normals), 3, target=ARRAY_BUFFER),
            }
            if uvs is not None:
                attributes["TEXCOORD_0"] = self.accessor(pick(uvs), 2, target=ARRAY_BUFFER)
            if joints is not None and weights is not None:
                attributes["JOINTS_0"] = self.accessor(pick(joints), 4, target=ARRAY_BUFFER)
                attributes["WEIGHTS_0"] = self.accessor(pick(weights), 4, target=ARRAY_BUFFER)
            index_type = np.uint16 if count <= MAX_USHORT_VERTICES else np.uint32
            primitive: dict[str, Any] = {
                "attributes": attributes,
                "indices": self.accessor(
                    corners.astype(index_type, copy=False), 1, target=ELEMENT_ARRAY_BUFFER
                ),
            }
            if material is not None:
                if material not in material_indices:
                    material_indices[material] = self.add_material(materials[material])
                primitive["material"] = material_indices[material]
            primitives.append(primitive)
        meshes = self._list("meshes")
        meshes.append({"name": name, "primitives": primitives})
        return len(meshes) - 1

    def add_material(self, material: Material) -> int:
        colour = [min(max(float(c), 0.0), 1.0) for c in material.diffuse]
        pbr: dict[str, Any] = {"metallicFactor": 0.0, "roughnessFactor": 1.0}
        texture = self.add_texture(material)
        if texture is not None:
            pbr["baseColorTexture"] = {"index": texture}
        if texture is None or not self.colourless:
            pbr["baseColorFactor"] = [*colour, 1.0]
        materials = self._list("materials")
        materials.append({"name": material.name, "pbrMetallicRoughness": pbr})
        return len(materials) - 1

    def add_texture(self, material: Material) -> int | None:
        image = self.add_image(material)
        if image is None:
            return None
        textures = self._list("textures")
        for i, texture in enumerate(textures):
            if texture["source"] == image:
                return i
        textures.append({"source": image})
        return len(textures) - 1

    def add_image(self, material: Material) -> int | None:
        """The index of the image of `material` (each distinct image once), None when it has none that
        can be read."""
        if material.image is not None:
            data = bytes(material.image)
            key = "bytes:" + hashlib.sha1(data).hexdigest()
            if key not in self._image_keys:
                name = material.texture_name or f"{material.name}.png"
                image = _encoded(data, name, None, self.path)
                if image is None:
                    return None
                self._image_keys[key] = self._add_image(image)
            return self._image_keys[key]
        if material.texture is None:
            if material.texture_name:
                self.missing_textures.append(material.texture_name)
            return None
        source = Path(material.texture)
        key = "file:" + str(source.resolve())
        if key not in self._image_keys:
            try:
                data = source.read_bytes()
            except OSError as e:
                log.warning("%s: cannot read texture %s (%s); material %s is written without it",
                            self.path, source, e.strerror or e, material.name)  # fmt: skip
                return None
            image = _encoded(data, source.name, source, self.path)
            if image is None:
                return None
            self._image_keys[key] = self._add_image(image)
        return self._image_keys[key]

    def _add_image(self, image: _Image) -> int:
        entry: dict[str, Any] = {"name": Path(image.name).stem, "mimeType": image.mime}
        if not self.separate:
            entry["bufferView"] = self.view(image.data)
        self.images.append(image)
        images = self._list("images")
        images.append(entry)
        return len(images) - 1

    # -- skeleton -------------------------------------------------------------------------------------

    def add_skeleton(self, skeleton: Skeleton) -> int:
        """Nodes 0..B-1 for the bones (this is called first, so node i is bone i); the index of the one
        root above them all."""
        b = len(skeleton)
        nodes = self._list("nodes")
        assert not nodes
        parents = skeleton.parents.astype(np.int64)
        try:
            bone_depths(parents)
        except ValueError as e:
            raise MeshFormatError(str(e), self.path) from None
        for label, array in (("translations", skeleton.translations), ("rotations", skeleton.rotations)):
            if not np.isfinite(array).all():
                raise MeshFormatError(f"cannot write non-finite bone {label}", self.path)
        q = euler_to_quaternion(skeleton.rotations)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        # as lists once: a float() of each numpy element cost the goblin's 35 bones 0.5 ms
        rotations = q[:, [1, 2, 3, 0]].tolist()
        translations = skeleton.translations.tolist()
        scaled = [False] * b if skeleton.scales is None else (skeleton.scales != 1.0).any(axis=1).tolist()
        scales = None if skeleton.scales is None else skeleton.scales.tolist()
        parent_list = parents.tolist()
        children: list[list[int]] = [[] for _ in range(b)]
        for bone in range(b):  # per bone, not per vertex: skeletons have tens of bones
            if parent_list[bone] >= 0:
                children[parent_list[bone]].append(bone)
        for bone in range(b):
            node: dict[str, Any] = {
                "name": skeleton.names[bone],
                "translation": translations[bone],
                "rotation": rotations[bone],
            }
            if scaled[bone]:
                node["scale"] = scales[bone]  # type: ignore[index]
            if children[bone]:
                node["children"] = children[bone]
            nodes.append(node)
        roots = [int(i) for i in np.flatnonzero(parents < 0)]
        if len(roots) == 1:
            return roots[0]
        # Several roots: glTF's skin wants one common root, so a node with no transform holds them.
        taken = set(skeleton.names)
        name = next(n for n in ("skeleton", *(f"skeleton_{k}" for k in range(1, b + 2))) if n not in taken)
        nodes.append({"name": name, "children": roots})
        return len(nodes) - 1

    def add_skin(self, skeleton: Skeleton, root: int) -> int:
        from ..anim import affine_inverse, reference_world  # anim loads numba: only for skinned models

        ibm = affine_inverse(reference_world(skeleton))
        ibm[:, 3, :] = (0.0, 0.0, 0.0, 1.0)  # set exactly: glTF clients reject any other last row
        if not np.isfinite(ibm).all():
            raise MeshFormatError("the skeleton's reference pose cannot be inverted", self.path)
        column_major = np.ascontiguousarray(np.swapaxes(ibm, 1, 2), dtype=np.float32).reshape(-1, 16)
        skins = self._list("skins")
        skins.append(
            {
                "inverseBindMatrices": self.accessor(column_major, 16),
                "joints": list(range(len(skeleton))),
                "skeleton": root,
            }
        )
        return len(skins) - 1

    # -- animations -----------------------------------------------------------------------------------

    def add_animation(self, animation: Animation, skeleton: Skeleton) -> None:
        if animation.bone_names != skeleton.names or animation.translations.shape[1:] != (len(skeleton), 3):
            animation = attach_animation(animation, skeleton)
        f = animation.frame_count
        if f == 0:
            log.warning("%s: animation %r has no keys; it is not written", self.path, animation.name)
            return
        times = animation.key_times()
        if not np.isfinite(times).all() or times.min() < 0:
            raise MeshFormatError(f"animation {animation.name!r} has key times that are not >= 0", self.path)
        tracks = [("translation", animation.translations), ("rotation", animation.quaternions)]
        scales = animation.scales
        if scales is None and skeleton.scales is not None and not np.all(skeleton.scales == 1.0):
            # no scale keys means scale 1 in the model, but the rest scale (the nodes' bind scales) in a
            # glTF client: say 1 (a constant track, two keys a bone)
            scales = np.ones_like(animation.translations)
        if scales is not None:
            tracks.append(("scale", scales))
        jumps = np.diff(times) <= 0.0  # times never decrease: a jump repeats a time
        inputs: dict[bytes, int] = {}
        samplers: list[dict[str, Any]] = []
        channels: list[dict[str, Any]] = []
        for target, values in tracks:
            by_bone = _bone_major(values, target, animation.name, self.path)
            keeps, steps = _keys_to_write(by_bone, jumps)
            for bone, every, step in zip(range(len(skeleton)), keeps.all(axis=1).tolist(), steps.tolist(),
                                         strict=True):  # fmt: skip  # per channel: tens of bones
                keep = keeps[bone]
                key = b"" if every else keep.tobytes()
                if key not in inputs:
                    inputs[key] = self.accessor(_increasing_float32(times[keep]), 1, bounds=True)
                track = by_bone[bone] if every else by_bone[bone][keep]  # (a full track: a view)
                samplers.append(
                    {
                        "input": inputs[key],
                        "output": self.accessor(track, track.shape[1]),
                        "interpolation": "STEP" if step else "LINEAR",
                    }
                )
                channels.append({"sampler": len(samplers) - 1, "target": {"node": bone, "path": target}})
        self._list("animations").append({"name": animation.name, "channels": channels, "samplers": samplers})


# ------------------------------------------------------------------------------------------- helpers


def _groups(mesh: Mesh, material_count: int):
    """(material index or None, (T, 3) triangles) per material that has triangles, in material order;
    triangles keep the model's order. Without materials, one group of every triangle."""
    ids = mesh.material_ids
    triangles = mesh.triangles
    if material_count == 0:
        yield None, triangles
        return
    first = int(ids[0])
    if np.all(ids == first):  # one material: no sort, no copy
        yield first, triangles
        return
    order = np.argsort(ids, kind="stable")
    sorted_ids = ids[order]
    starts = np.flatnonzero(np.r_[True, sorted_ids[1:] != sorted_ids[:-1]])
    stops = np.r_[starts[1:], len(order)]
    for start, stop in zip(starts, stops, strict=True):
        yield int(sorted_ids[start]), triangles[order[start:stop]]


def _vertices_of(triangles: np.ndarray, n: int) -> tuple[np.ndarray | None, np.ndarray]:
    """(the vertices `triangles` use, in the model's order, or None when that is all n of them; the
    flat corners renumbered into that list)."""
    corners = triangles.reshape(-1)
    if 4 * len(corners) >= n:
        used = np.zeros(n, dtype=bool)
        used[corners] = True
        if used.all():
            return None, corners.view(np.uint32) if corners.dtype == np.int32 else corners.astype(np.uint32)
        new_index = np.cumsum(used, dtype=np.int64) - 1
        return np.flatnonzero(used), new_index[corners].astype(np.uint32)
    # A small group of a large mesh: sorting its corners is cheaper than a mask over every vertex.
    vertices, inverse = np.unique(corners, return_inverse=True)
    return vertices, inverse.astype(np.uint32)


def _unit_normals(mesh: Mesh) -> np.ndarray:
    """(N, 3) float32 unit normals; zero or non-finite ones replaced by the surface's smooth normal."""
    normals = mesh.normals
    length = np.sqrt(np.einsum("ij,ij->i", normals, normals))
    bad = ~(np.isfinite(length) & (length > 1e-12))
    if bad.any():
        from ..geometry import vertex_normals  # a numba kernel: only when a normal needs it

        smooth = vertex_normals(mesh.positions, mesh.triangles)
        normals = np.where(bad[:, None], smooth, normals)
        length = np.where(bad, 1.0, length)
        log.info("%s vertex normal(s) of zero length replaced by the smooth normal", int(bad.sum()))
    return (normals / length[:, None]).astype(np.float32)


def _skin_links(
    bone_ids: np.ndarray, bone_weights: np.ndarray, bone_count: int, path: Path
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) JOINTS_0 (uint8 or uint16) and WEIGHTS_0 (float32, rows sum to 1) from the mesh's links."""
    ids = np.array(bone_ids, dtype=np.int64, ndmin=2)
    w = np.array(bone_weights, dtype=np.float64, ndmin=2)
    n, k = ids.shape
    if not np.isfinite(w).all():
        raise MeshFormatError("cannot write non-finite skin weights", path)
    if n and (ids.min() < 0 or ids.max() >= bone_count):
        bad = int(np.flatnonzero(((ids < 0) | (ids >= bone_count)).any(axis=1))[0])
        raise MeshFormatError(
            f"vertex {bad} is linked to a bone outside 0..{bone_count - 1}: {ids[bad].tolist()}", path
        )
    if n and w.min() < 0:
        raise MeshFormatError("cannot write negative skin weights", path)
    if bone_count > 65536:
        raise MeshFormatError(f"{bone_count} bones: glTF joints are at most 65,536", path)
    first_bone = ids[:, 0].copy() if k else np.zeros(n, np.int64)
    # a bone listed twice for one vertex: one link with the weights added
    for a in range(k):  # per slot pair, K is a handful
        for b in range(a + 1, k):
            same = ids[:, a] == ids[:, b]
            w[:, a] += np.where(same, w[:, b], 0.0)
            w[:, b] = np.where(same, 0.0, w[:, b])
    order = np.lexsort((ids, -w), axis=1)  # heaviest first, ties by bone
    ids = np.take_along_axis(ids, order, axis=1)
    w = np.take_along_axis(w, order, axis=1)
    if k > MAX_INFLUENCES:
        lost = int(np.count_nonzero(w[:, MAX_INFLUENCES:].max(axis=1) > 0.0))
        if lost:
            log.warning(
                "%s: %d vertices have more than %d bone links; the %d heaviest are kept and renormalised",
                path,
                lost,
                MAX_INFLUENCES,
                MAX_INFLUENCES,
            )
        ids, w = ids[:, :MAX_INFLUENCES], w[:, :MAX_INFLUENCES]
    joints = np.zeros((n, MAX_INFLUENCES), np.int64)
    weights = np.zeros((n, MAX_INFLUENCES), np.float64)
    joints[:, : ids.shape[1]] = ids
    weights[:, : w.shape[1]] = w
    total = weights.sum(axis=1)
    unweighted = total <= 0.0
    weights[unweighted] = (1.0, 0.0, 0.0, 0.0)
    joints[unweighted, 0] = first_bone[unweighted]
    weights /= np.where(unweighted, 1.0, total)[:, None]
    joints[weights == 0.0] = 0  # unused slots: joint 0, weight 0 (the validator's rule)
    weights32 = weights.astype(np.float32)
    # The heaviest slot takes the float32 rounding of the others, so each row sums to 1 within an ulp.
    weights32[:, 0] = (1.0 - weights32[:, 1:].astype(np.float64).sum(axis=1)).astype(np.float32)
    return joints.astype(np.uint8 if bone_count <= 256 else np.uint16), weights32


def _bone_major(values: np.ndarray, target: str, name: str, path: Path) -> np.ndarray:
    """(B, F, c) float32 keys of (F, B, c) `values` for glTF's `target` path: rotations as unit (x, y,
    z, w) quaternions on one hemisphere from key to key (`_gltfkernels.bone_major_keys`)."""
    from . import _gltfkernels  # (numba kernels: only for models with animations)

    f, b, c = values.shape
    out = np.empty((b, f, c), np.float32)
    rotations = target == "rotation"
    bad = _gltfkernels.bone_major_keys(np.asarray(values, np.float64), rotations, out)
    if bad >= 0:
        what = "zero-length or non-finite" if rotations else "non-finite"
        raise MeshFormatError(
            f"animation {name!r} has {what} {target} keys (bone {bad % b}, key {bad // b})", path
        )
    return out


def _keys_to_write(values: np.ndarray, jumps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((B, F) mask of the keys to write of each bone's track in (B, F, C) float32 `values`, (B,) whether
    its channel is STEP rather than LINEAR) for key times whose repeats are `jumps` (F - 1,). All
    bones at once: one call per bone cost the goblin's write 16 ms of its 34 (105 channels)."""
    b, f = values.shape[:2]
    equal = values[:, 1:] == values[:, :-1]
    same_next = equal[..., 0].copy()  # (B, F - 1); (all() over a last axis of 3 or 4 cost 0.5 ms)
    for c in range(1, values.shape[2]):  # per component
        same_next &= equal[..., c]
    constant = same_next.all(axis=1)
    keep = np.ones((b, f), dtype=bool)
    step = np.zeros(b, dtype=bool)
    if jumps.any():
        # constant between jumps: STEP keys at each time, holding the value after the jump
        step = ~constant & (same_next | jumps).all(axis=1)
        keep[step, :-1] = ~jumps
        # A repeated time where a channel does not jump carries nothing: drop the later key. Where it
        # does jump, the later key stays and `_increasing_float32` moves it one float32 step later.
        moving = ~constant & ~step
        keep[moving, 1:] = ~(jumps & same_next[moving])
    # constant: the first and last keys say it exactly (one, where they share a time)
    keep[constant] = False
    keep[constant, 0] = True
    if f > 1 and not jumps.all():
        keep[constant, -1] = True
    return keep, step


def _increasing_float32(times: np.ndarray) -> np.ndarray:
    """`times` as float32, each at least one float32 step after the one before (glTF inputs increase
    strictly); a key rounding onto its predecessor moves to the next float32 after it."""
    t = np.asarray(times, dtype=np.float64).astype(np.float32)
    while True:
        late = np.flatnonzero(t[1:] <= t[:-1]) + 1
        if not len(late):
            break
        # one pass moves each offending key past its predecessor; a run of them needs one pass per key
        t[late] = np.nextafter(t[late - 1], np.float32(np.inf))
    if len(t) > 1 and not np.all(np.diff(t) > 0):  # the loop's promise, checked
        raise AssertionError("float32 key times do not increase strictly")
    return t


def _encoded(data: bytes, name: str, source: Path | None, path: Path) -> _Image | None:
    """The image to write for `data` (an image file's bytes): PNG and JPEG as they are, other formats
    Pillow reads converted to PNG; None (with a warning) when it is not an image Pillow can read."""
    safe = _UNSAFE_FILE_CHARACTERS.sub("_", name.replace("\\", "/").rsplit("/", 1)[-1]) or "texture"
    if data.startswith(PNG_SIGNATURE):
        return _Image(data, "image/png", _with_suffix(safe, (".png",), ".png"), source)
    if data.startswith(JPEG_SIGNATURE):
        return _Image(data, "image/jpeg", _with_suffix(safe, (".jpg", ".jpeg"), ".jpg"), source)
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as im:
            im.load()
            if im.mode not in ("1", "L", "LA", "P", "RGB", "RGBA"):
                im = im.convert("RGBA" if "A" in im.getbands() else "RGB")
            out = io.BytesIO()
            im.save(out, format="PNG")
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError) as e:
        log.warning("%s: texture %s is not an image that can be read (%s); it is not written", path, name, e)
        return None
    return _Image(out.getvalue(), "image/png", Path(safe).stem + ".png", None)


def _with_suffix(name: str, suffixes: tuple[str, ...], suffix: str) -> str:
    return name if Path(name).suffix.lower() in suffixes else Path(name).stem + suffix


# ------------------------------------------------------------------------------------------- output


def _json_bytes(document: _Document) -> bytes:
    if document.length:
        buffer: dict[str, Any] = {"byteLength": document.length}
        if document.separate:
            buffer["uri"] = quote(document.path.with_suffix(".bin").name)
        document.json["buffers"] = [buffer]
    # orjson writes the goblin's JSON (105 channels) in 0.1 ms against json's 1.3 ms. It writes a NaN or
    # inf as null, where json refuses it: any null sends the tree to json, which names what is wrong
    # (a name that says "null" only costs the slower path; nothing we write is null).
    try:
        data = orjson.dumps(document.json)
    except TypeError:  # (orjson.JSONEncodeError is one) a lone surrogate, an integer past 64 bits
        data = b"null"
    if b"null" not in data:
        return data
    try:
        text = json.dumps(document.json, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
        return text.encode("utf-8")
    except ValueError as e:  # a non-finite number the checks let through, a name that is not Unicode
        raise MeshFormatError(f"cannot write the glTF JSON: {e}", document.path) from None


def _write_glb(document: _Document, path: Path) -> None:
    text = _json_bytes(document)
    text += b" " * (-len(text) % 4)  # the JSON chunk is padded with spaces, BIN with zeros
    bin_length = document.length + (-document.length % 4)
    total = 12 + 8 + len(text) + (8 + bin_length if document.length else 0)
    with atomic_write(path, "wb") as f:
        f.write(GLB_MAGIC + struct.pack("<II", GLB_VERSION, total))
        f.write(struct.pack("<II", len(text), CHUNK_JSON))
        f.write(text)
        if document.length:
            f.write(struct.pack("<II", bin_length, CHUNK_BIN))
            f.writelines(document.parts)  # (the goblin's 2,260 parts: 2.3 ms as one write() call each)
            f.write(bytes(bin_length - document.length))


def _write_separate(document: _Document, path: Path) -> None:
    """The .gltf, its .bin and its images beside it. Images go first, by the copy rule (they never
    replace another file); then the .bin inside the .gltf's atomic write, so that a failure while the
    buffer is written replaces neither (as the OBJ writer does with its MTL)."""
    folder = path.parent
    for entry, image in zip(document.json.get("images", []), document.images, strict=True):
        if image.source is not None:
            written = copy_texture(image.source, folder)
        else:
            written = save_texture_bytes(image.data, image.name, folder)
        entry["uri"] = quote(written.name)
    text = _json_bytes(document)
    with atomic_write(path, "wb") as gltf_file:
        if document.length:
            with atomic_write(path.with_suffix(".bin"), "wb") as bin_file:
                bin_file.writelines(document.parts)
        gltf_file.write(text)
