"""glTF 2.0 (.gltf with .bin files and images, data: URIs; .glb): the reader; the writer is gltf_write.

Reading is a list of passes over the JSON, each in its own module; every binary read is one numpy
view of the file's bytes (no Python loop per vertex, triangle or key):

1. the container and JSON (`_gltfdoc`): GLB header and chunks checked, buffers from the BIN chunk,
   files beside the model or data: URIs; `extensionsRequired` beyond KHR_mesh_quantization and
   KHR_texture_transform is refused, naming the extension;
2. nodes (`_gltfnodes`): the forest, rest transforms (matrix or TRS), the scene shown (`scene`, else
   scenes[0], else every root);
3. materials and images (`_gltfmaterials`);
4. meshes (`_gltfmesh`, `_gltfaccessors`): every primitive of every shown mesh node merged into one
   Mesh (one Material per glTF material, plus a "default" one for primitives without a material);
5. skins (`_gltfskin`): one Skeleton whose reference pose is the bind pose; static meshes baked by
   their node transforms or rigidly linked to the bone they hang under;
6. animations (`_gltfanim`): every glTF animation, on the union of its key times, exactly.

The model is Y-up (`Model.up_axis = "y"`), as glTF is; uvs are flipped to the model's convention
(v = 1 - v). Vertices are glTF's own (none welded, none added), in file order of the shown nodes
(pre-order of the node tree) and primitives.

Errors: a bad file raises `MeshFormatError` naming the file and the JSON pointer of what is wrong
(``model.glb: /accessors/3/count: ...``), or for the GLB container the chunk and byte. An error no
check foresaw still becomes a MeshFormatError naming the part being read (`Document.guard`).
Warnings (one per kind and file) go to the ``meshreducer.io.gltf`` logger.

Library: a thin json + numpy layer, not pygltflib. Measured (2-core machine, best of 5 loads, the
same process, 2026-12-17): pygltflib 1.16.5's ``GLTF2().load`` takes 184 ms on the corpus goblin.glb
(its dataclasses-json decoding of 113 accessors and 105 channels) and 165 ms to import, against 0.8 ms
for ``json.loads`` of the same JSON chunk; on the 898,752-triangle glb 8.9 ms against 2.5 ms. It does
not decode accessors either (strides, normalization, sparse: all still ours), so it would cost
time and add nothing the reader needs.

Speed (``python bench/gltf.py --runs 20``, best of 20, two runs, 2026-12-18), against
``trimesh.load(path, force="mesh", process=False)`` in the same run: corpus goblin.glb 3.4 ms against
7.2 ms (2.13x) and 2.8 against 6.2 ms (2.21x); ours reads the skin and the 800-key animation too,
trimesh the geometry only (its loader decodes every accessor, the animation's included, but makes no
animation of them). The goal of 3x is not reached. The 898,752-triangle glb: 38.1 ms against 210 ms
(5.52x) and 34.8 against 190 ms (5.48x). Read after read the goblin takes 2.0-2.5 ms at best. Once
`scipy.spatial` is imported (trimesh imports it), the mean doubles: 4.0-4.6 ms a read, each touching
about 780 fresh pages (3 MB: the file's bytes and the keys), as if malloc gave the heap back to the
system between reads; the best read stays at 2.0 ms (getrusage, 200 reads in a row, 2026-12-18).
Where the rest goes (py-spy, 3,000 reads alternating with trimesh): the key kernels 17 %, the JSON
9 %, the channels and their groups 20 %, the nodes 10 %, the skin 12 %, the mesh 11 %. What helped: numba
kernels (`_gltfkernels`) for the key copies, which check the keys as they copy them (finite, length,
scales of 1) and normalise the rotations on the way, the node matrices and the bind pose; field
checks: each common case read with the fewest checks that make it safe (a group's output accessors,
the channels and the nodes each in one pass over all of them), anything else field by field with its
message; one primitive's arrays taken as they are, not concatenated. Huge pages for the file and the
keys (madvise) were tried and taken out again: here they made the goblin's read slower, 2.67-2.95 ms
against 2.23-2.54 ms without (best of 60 reads in a row; 3.3-4.1 against 2.5-3.1 ms alternated with
trimesh, 2026-12-18). Reading the file through mmap saved about 0.2 ms alternated (2.43-2.71 ms), and
with scipy.spatial imported it left 16 fresh pages a read instead of 780 (mean 2.4 against 4.0 ms), but
the best-of-20 bench did not move (2.46x against 2.41x). It is not done: a view of the file left in the
model would crash the program (SIGBUS) when another one truncates the file, and the gain does not pay
for the proof that none is left. The scale check counts a packed track's components in one vector
loop (`scatter_tracks`, UNIT): 0.081 -> 0.017 ms of the goblin's read (best of 300 calls, compiled).
"""

from __future__ import annotations

import logging
from os import PathLike
from pathlib import Path

import numpy as np

from ..model import Material, Mesh, Model
from ._gltfanim import animated_nodes, read_animations
from ._gltfdoc import Document, load
from ._gltfmaterials import GLTF_WHITE, read_materials
from ._gltfmesh import Part, Primitive, concatenate, read_mesh, skinned_part, static_part
from ._gltfnodes import Nodes, read_nodes
from ._gltfskin import Rig, build_rig

try:
    from .gltf_write import write
except ModuleNotFoundError as _exc:  # until io/gltf_write.py exists
    if _exc.name != f"{__package__}.gltf_write":
        raise

    def write(model: Model, path: str | PathLike[str], **options: object) -> None:
        raise NotImplementedError("the glTF writer (meshreducer.io.gltf_write) is not there yet")


__all__ = ["SUPPORTED_REQUIRED", "read", "write"]

log = logging.getLogger(__name__)

# extensionsRequired that the reader honours; any other is refused (the file would read wrong).
SUPPORTED_REQUIRED = ("KHR_mesh_quantization", "KHR_texture_transform")


def read(path: str | PathLike[str]) -> Model:
    """Read a .gltf or .glb file into one Model (see the module docstring)."""
    doc = load(Path(path))
    # a broken file's NaNs and huge numbers are found by the checks, not announced by numpy's warnings
    with doc.guard(), np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        return _read(doc)


def _check_header(doc: Document) -> None:
    asset = doc.object(doc.root, "", "asset")
    version = doc.string(asset, "/asset", "version")
    if version.split(".")[0] != "2":
        doc.fail("/asset/version", f"{version!r}: only glTF 2.0 is read")
    required = doc.array(doc.root, "", "extensionsRequired", [])
    for k, name in enumerate(required):
        if name not in SUPPORTED_REQUIRED:
            doc.fail(
                f"/extensionsRequired/{k}",
                f"the file requires {name!r}, which is not supported (supported: {', '.join(SUPPORTED_REQUIRED)})",
            )


def _static_placement(nodes: Nodes, rig: Rig | None, node: int) -> tuple[np.ndarray, int | None]:
    """(matrix, bone) of a static mesh node: its rest world matrix without a skeleton; under a bone
    the bone's bind world times the rest transforms from the bone down to the node; under none the
    rest world and the extra root bone."""
    if rig is None:
        return nodes.world[node], None
    bone = int(rig.bone_above[node])
    if bone < 0:
        return nodes.world[node], rig.static_root
    chain = np.eye(4)
    k = node
    while rig.bone_of_node[k] != bone:  # per node between the bone and the mesh
        chain = nodes.local[k] @ chain
        k = int(nodes.parents[k])
    return rig.bind_world[bone] @ chain, bone


def _read(doc: Document) -> Model:
    _check_header(doc)
    nodes = read_nodes(doc)
    materials, rules = read_materials(doc)
    shown = [i for i in nodes.order if nodes.drawn[i] and nodes.mesh[i] is not None]
    meshes: dict[int, list[Primitive]] = {}
    for i in shown:  # per mesh node; a mesh used twice is read once
        m = nodes.mesh[i]
        if m not in meshes:
            meshes[m] = read_mesh(doc, m, rules)
    skinned = []
    for i in shown:
        if nodes.skin[i] is None:
            continue
        if all(p.joints is not None for p in meshes[nodes.mesh[i]]):
            skinned.append(i)
        else:
            doc.warn_once(
                "skin-no-joints", "node %d has a skin but its mesh no JOINTS_0/WEIGHTS_0; drawn unskinned", i
            )
    rig = build_rig(doc, nodes, animated_nodes(doc, len(nodes)), skinned)

    parts: list[Part] = []
    skinned_set = set(skinned)
    for i in shown:
        prims = meshes[nodes.mesh[i]]
        with doc.at(f"/nodes/{i}"):
            if i in skinned_set:
                assert rig is not None
                s = nodes.skin[i]
                parts += [skinned_part(doc, p, rig.skins[s], s, rig.bone_of_node) for p in prims]
            else:
                matrix, bone = _static_placement(nodes, rig, i)
                parts += [static_part(p, matrix, bone) for p in prims]

    if any(p.material < 0 for p in parts):
        names = {m.name for m in materials}
        name = "default"
        while name in names:
            name = "_" + name
        for p in parts:
            if p.material < 0:
                p.material = len(materials)
        materials.append(Material(name, diffuse=GLTF_WHITE))
    if parts:
        mesh = Mesh(**concatenate(parts, rig is not None))
    else:
        mesh = Mesh.empty()
        if rig is not None:
            mesh.bone_ids, mesh.bone_weights = np.zeros((0, 1), np.int32), np.zeros((0, 1))
    animations = read_animations(doc, nodes, rig)
    skeleton = None if rig is None else rig.skeleton
    return Model(mesh, materials, skeleton, animations, doc.path, "gltf", "y")
