"""glTF skins -> one Skeleton: which nodes are bones, their bind pose, and where static meshes hang.

The bones are the joints of every skin a shown mesh uses, the animated nodes that a static (unskinned)
mesh hangs under, and all their ancestors but those at the top that neither move nor are animated, in
pre-order (parents first). The reference pose is the
bind pose: a joint's world matrix is inverse(inverseBindMatrix) (the identity where the skin has no
matrices), any other bone's is its parent's bind world times its rest local matrix. Where every joint
of a skin is one offset K from its rest pose (rest world · inverseBindMatrix = K, as in gltfpack's
quantized skins), the vertices take K and the bind pose is the rest pose (`_common_offset`). Local bind
matrices (inverse(parent bind world) · bind world) are decomposed into translation, Euler rotation and
scale (`Skeleton.scales`, None when every scale is 1 within `UNIT_SCALE`).

Several skins share one skeleton. A joint that two skins bind differently (inverse bind matrices
apart by more than `BIND_TOLERANCE` of their size) keeps the first skin's bind pose, with a warning;
the vertices of the later skin are re-bound: each is moved by the weighted blend of its joints'
corrections C_j = bind_first_j · IBM_later_j. That is exact where all joints of a vertex share one
correction (a mesh bound at an offset, the usual case), and an approximation elsewhere.

Static meshes under a bone get a rigid link (weight 1) to the nearest bone at or above their node, with
vertices baked into that bone's bind space. When the model has a skeleton, static meshes under no bone
link to an extra root bone that nothing animates (added only then).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model import Skeleton
from ..rotations import matrix_to_euler
from . import _gltfkernels as kernels
from ._gltfaccessors import matrices
from ._gltfdoc import Document
from ._gltfnodes import POLAR_CONVERGED, POLAR_REACH, POLAR_STEPS, SHEAR_TOLERANCE, Nodes, decompose

UNIT_SCALE = 1e-9
BIND_TOLERANCE = 1e-6
# joints whose rest world times inverse bind matrix agree to this (of their size) share one offset:
# float32 matrices agree to about 2e-6 (gltfpack 1.3's quantized goblin, its 35 joints)
COMMON_TOLERANCE = 1e-5
STATIC_ROOT = "static_root"  # the extra root bone's name (made unique against the node names)


@dataclass
class Skin:
    joints: np.ndarray  # (J,) node index of each joint
    bind_world: np.ndarray  # (J, 4, 4) inverse(inverseBindMatrix)
    correction: np.ndarray | None = None  # (J, 4, 4) re-bind matrices, None when consistent


@dataclass
class Rig:
    skeleton: Skeleton
    bone_nodes: list[int]  # node of each bone; -1 for the extra static root
    bone_of_node: np.ndarray  # (N,) bone index of each node, -1 for other nodes
    bone_above: np.ndarray  # (N,) the nearest bone at or above each node, -1 for none
    bind_world: np.ndarray  # (B, 4, 4)
    skins: dict[int, Skin] = field(default_factory=dict)
    static_root: int = -1  # bone index of the extra root, -1 without one


def read_skin(doc: Document, index: int, nodes: Nodes) -> Skin:
    pointer = f"/skins/{index}"
    with doc.at(pointer):
        skin = doc.item("skins", index)
        joints = skin.get("joints")
        n = len(nodes)
        # the common list (integers, each a node) with one pass; anything else checked joint by joint
        if not (type(joints) is list and joints and all(type(j) is int and 0 <= j < n for j in joints)):
            joints = doc.integers(skin, pointer, "joints")
            if not joints:
                doc.fail(f"{pointer}/joints", "a skin needs at least one joint")
            for k, j in enumerate(joints):
                doc.check_index(f"{pointer}/joints/{k}", j, "nodes")
        if len(set(joints)) != len(joints):
            doc.fail(f"{pointer}/joints", "a node is listed twice")
        joints_arr = np.array(joints, dtype=np.int64)
        ibm_index = doc.ref(skin, pointer, "inverseBindMatrices", "accessors", None)
        if ibm_index is None:
            bind = np.broadcast_to(np.eye(4), (len(joints), 4, 4)).copy()
        else:
            ibm = matrices(doc, ibm_index, f"{pointer}/inverseBindMatrices")
            if len(ibm) < len(joints):
                doc.fail(
                    f"/accessors/{ibm_index}/count",
                    f"{len(ibm)} inverse bind matrices for the {len(joints)} joints of {pointer}",
                )
            bind = np.empty((len(joints), 4, 4))
            k = kernels.invert_binds(np.ascontiguousarray(ibm[: len(joints)]), bind)
            if k >= 0:
                doc.fail(
                    f"/accessors/{ibm_index}", f"inverse bind matrix {k} (joint {joints[k]}) is singular"
                )
            offset = _common_offset(nodes.world[joints_arr] @ ibm[: len(joints)])
            if offset is not None:
                return Skin(joints_arr, offset @ bind, np.broadcast_to(offset, bind.shape).copy())
    return Skin(joints_arr, bind)


def _common_offset(rest_times_ibm: np.ndarray) -> np.ndarray | None:
    """K where every joint's rest world times its inverse bind matrix is one K other than the identity,
    else None. The skin's vertices are then drawn at rest as K · p: gltfpack's quantized meshes fold
    their dequantization into the matrices (integer positions in 0..16383, K their scale and offset),
    and a mesh bound away from its skeleton's rest does the same. K goes into the vertices and the bind
    pose is the rest pose, so the model stands as three.js draws it at rest, at its real size, with
    bones of unit scale (an SMD has no scale); the posed vertices are unchanged."""
    k0 = rest_times_ibm[0]
    size = max(float(np.abs(rest_times_ibm).max()), 1.0)
    if np.abs(rest_times_ibm - k0).max() > COMMON_TOLERANCE * size:
        return None  # a rest pose that is not the bind pose: the bind pose is the model's reference
    if np.abs(k0 - np.eye(4)).max() <= COMMON_TOLERANCE * size:
        return None  # bound at rest, the usual case: the matrices as they are, exactly
    return k0


def build_rig(doc: Document, nodes: Nodes, animated: np.ndarray, skinned_nodes: list[int]) -> Rig | None:
    """The skeleton of the shown meshes, None when nothing is skinned or animated under a mesh.

    `animated`: (N,) nodes that an animation channel moves; `skinned_nodes`: shown mesh nodes drawn
    with their skin.
    """
    n = len(nodes)
    skins: dict[int, Skin] = {}
    for node in skinned_nodes:
        s = nodes.skin[node]
        if s is not None and s not in skins:
            skins[s] = read_skin(doc, s, nodes)
    joint_bind: dict[int, np.ndarray] = {}
    for s, skin in skins.items():
        _merge_binds(doc, s, skin, joint_bind)
    is_joint = np.zeros(n, dtype=bool)
    is_joint[list(joint_bind)] = True

    skinned = np.zeros(n, dtype=bool)
    skinned[skinned_nodes] = True
    static_mesh = nodes.drawn & ~skinned & np.array([m is not None for m in nodes.mesh], dtype=bool)
    carriers = animated & nodes.with_ancestors(static_mesh)
    bone_flags = nodes.with_ancestors(is_joint | carriers)
    # Exporters hang the joints under a node of their own (Blender's armature object); where that node,
    # and each above it, neither moves (identity) nor is animated, it is no bone: the round trip of
    # Blender's goblin keeps its 35 bones, as the SMD it came from has them
    kept = (is_joint | animated).tolist()
    is_bone = bone_flags.tolist()
    parents_of = nodes.parent_list
    eye = np.eye(4)
    for i in nodes.order:  # per node, parents first: only the top of the bone forest is pruned
        p = parents_of[i]
        if (
            is_bone[i]
            and not kept[i]
            and (p < 0 or not is_bone[p])
            and np.abs(nodes.local[i] - eye).max() <= 1e-12
        ):
            is_bone[i] = False
    bone_nodes = [i for i in nodes.order if is_bone[i]]
    if not bone_nodes:
        return None

    b = len(bone_nodes)
    bone_list = [-1] * n
    for k, i in enumerate(bone_nodes):  # per bone
        bone_list[i] = k
    bone_of_node = np.array(bone_list, dtype=np.int64)
    above = [-1] * n
    for i in nodes.order:  # per node, parents first
        p = parents_of[i]
        above[i] = bone_list[i] if is_bone[i] else (above[p] if p >= 0 else -1)
    bone_above = np.array(above, dtype=np.int64)

    parent_list = [bone_list[parents_of[i]] if parents_of[i] >= 0 else -1 for i in bone_nodes]
    parents = np.array(parent_list, dtype=np.int64)
    bind_world = np.empty((b, 4, 4))
    jointed = [k for k, i in enumerate(bone_nodes) if i in joint_bind]
    if jointed:  # the joints' binds in one copy; the other bones (parents first) from them below
        bind_world[jointed] = np.array([joint_bind[bone_nodes[k]] for k in jointed])
    if len(jointed) < b:
        for k, i in enumerate(bone_nodes):  # per bone that is no joint
            if i in joint_bind:
                continue
            if parent_list[k] >= 0:
                bind_world[k] = bind_world[parent_list[k]] @ nodes.local[i]
            else:
                bind_world[k] = nodes.local[i]
    names = [nodes.names[i] for i in bone_nodes]

    static_root = -1
    if (static_mesh & (bone_above < 0)).any():
        static_root = b
        name = STATIC_ROOT
        while name in names:
            name = "_" + name
        names.append(name)
        parents = np.append(parents, -1)
        bind_world = np.concatenate([bind_world, np.eye(4)[None]])
        bone_nodes.append(-1)

    skeleton = _skeleton(doc, names, parents, bind_world, bone_nodes)
    return Rig(skeleton, bone_nodes, bone_of_node, bone_above, bind_world, skins, static_root)


def _merge_binds(doc: Document, s: int, skin: Skin, joint_bind: dict[int, np.ndarray]) -> None:
    """Record the bind world of each joint of `skin`; a joint an earlier skin bound differently keeps
    that bind, and `skin.correction` re-binds this skin's vertices to it."""
    correction = skin.correction  # a common offset already (`_common_offset`), or None
    if not joint_bind:  # the first skin (often the only one): nothing to compare with
        joint_bind.update(zip(skin.joints.tolist(), skin.bind_world, strict=True))
        return
    offset = None if correction is None else correction.copy()
    for k, j in enumerate(skin.joints.tolist()):  # per joint
        first = joint_bind.get(j)
        if first is None:
            joint_bind[j] = skin.bind_world[k]
            continue
        size = max(np.abs(first).max(), np.abs(skin.bind_world[k]).max(), 1.0)
        if np.abs(first - skin.bind_world[k]).max() > BIND_TOLERANCE * size:
            if correction is None:
                correction = np.broadcast_to(np.eye(4), (len(skin.joints), 4, 4)).copy()
            correction[k] = first @ np.linalg.inv(skin.bind_world[k])
            if offset is not None:
                correction[k] = correction[k] @ offset[k]
            doc.warn_once(
                "rebind",
                "/skins/%d binds joint node %d differently from an earlier skin; its vertices are"
                " re-bound to the earlier bind pose",
                s,
                j,
            )
    skin.correction = correction


def _skeleton(
    doc: Document, names: list[str], parents: np.ndarray, bind_world: np.ndarray, bone_nodes: list[int]
) -> Skeleton:
    b = len(parents)
    translations, rotation, scales = np.empty((b, 3)), np.empty((b, 3, 3)), np.empty((b, 3))
    flags = np.empty(b, dtype=np.int64)
    kernels.bind_locals(
        parents, bind_world, POLAR_STEPS, POLAR_CONVERGED, POLAR_REACH, SHEAR_TOLERANCE,
        translations, rotation, scales, flags,
    )  # fmt: skip
    if (flags == kernels.SINGULAR).any():
        k = int(np.argmax(flags == kernels.SINGULAR))
        doc.fail(f"/nodes/{bone_nodes[int(parents[k])]}", "its bind pose is singular (a scale of 0)")
    sheared = flags == kernels.SHEARED
    hard = flags == kernels.NEEDS_SVD
    if hard.any():  # far from rotation x scale (a scale of 0, a shear): decomposed by the SVD
        parent_world = np.where(
            (parents >= 0)[:, None, None], bind_world[np.maximum(parents, 0)], np.eye(4)[None]
        )[hard]
        t, r, s, sh = decompose(np.linalg.inv(parent_world) @ bind_world[hard])
        translations[hard], rotation[hard], scales[hard], sheared[hard] = t, r, s, sh
    if sheared.any():
        doc.warn_once(
            "bind-shear",
            "the bind pose of bone %r has shear, which a bone transform (T · R · S) cannot hold;"
            " it is approximated",
            names[int(np.argmax(sheared))],
        )
    unit = np.abs(scales - 1.0).max(initial=0.0) <= UNIT_SCALE
    return Skeleton(
        names, parents.astype(np.int32), translations, matrix_to_euler(rotation), None if unit else scales
    )
