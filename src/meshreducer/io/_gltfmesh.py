"""glTF mesh primitives -> arrays, and the placing of each shown mesh into the one model Mesh.

- Modes 4 (triangles), 5 (strip) and 6 (fan); points and lines (0-3) are refused. Strip triangle i is
  (i, i+1, i+2) for even i and (i, i+2, i+1) for odd i, fan triangle i is (i+1, i+2, 0) (glTF 2.0,
  3.7.2.1): both vectorised, and their stitching triangles (a repeated index) dropped.
- Missing NORMALs are computed from the primitive's triangles, area x angle weighted
  (`geometry.vertex_normals`, as the OBJ reader does; the spec asks for flat normals, which this
  gives on non-indexed primitives); zero-length ones are replaced the same way.
- uvs: the material's TEXCOORD set (`UvRule`), transformed, then v = 1 - v (glTF's v points down,
  the model's up); zeros when absent.
- Skin links: JOINTS_n / WEIGHTS_n sets are folded into one list per vertex: a joint listed twice is
  merged, the 4 largest weights are kept (one warning per file when more were given), weights are
  renormalised to sum 1, heaviest first (ties by bone index), zero-weight slots get bone 0. A vertex
  whose weights are all 0 follows the first joint it lists (one warning per file).
- Static meshes are baked by their node's transform (positions by the matrix, normals by its inverse
  transpose, triangles turned round where the determinant is negative, so fronts stay
  counter-clockwise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import normalise_rows, vertex_normals
from ._gltfaccessors import floats, unsigned
from ._gltfdoc import Document
from ._gltfmaterials import UvRule
from ._gltfskin import Skin

MODE_NAMES = {0: "points", 1: "lines", 2: "line loops", 3: "line strips"}
JOINT_TYPES = (5121, 5123)
MAX_INFLUENCES = 4


@dataclass
class Primitive:
    pointer: str
    positions: np.ndarray  # (n, 3)
    normals: np.ndarray  # (n, 3) unit
    uvs: np.ndarray  # (n, 2) model uvs
    triangles: np.ndarray  # (m, 3) int64
    material: int  # -1: none
    joints: np.ndarray | None  # (n, 4 x sets) joint indices into the skin
    weights: np.ndarray | None  # (n, 4 x sets)
    joints_pointer: str = ""


@dataclass
class Part:
    """One primitive placed in the model."""

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    triangles: np.ndarray  # indices into this part's vertices
    material: int
    bone_ids: np.ndarray | None = None
    bone_weights: np.ndarray | None = None


def _triangles(doc: Document, indices: np.ndarray, mode: int, pointer: str) -> np.ndarray:
    if mode == 4:
        if len(indices) % 3:
            doc.fail(pointer, f"{len(indices)} vertices do not make whole triangles (mode 4 takes 3 each)")
        return indices.reshape(-1, 3)
    m = len(indices) - 2
    if m <= 0:
        return np.zeros((0, 3), dtype=np.int64)
    i = np.arange(m)
    if mode == 5:
        odd = i % 2
        tris = np.stack([indices[i], indices[i + 1 + odd], indices[i + 2 - odd]], axis=1)
    else:
        tris = np.stack([indices[i + 1], indices[i + 2], np.full(m, indices[0])], axis=1)
    keep = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
    return tris if keep.all() else tris[keep]


def _attribute(doc: Document, attrs: dict, ap: str, name: str, n: int | None) -> int | None:
    index = doc.ref(attrs, ap, name, "accessors", None)
    if index is not None and n is not None:
        count = doc.accessor_cache[index].count if index in doc.accessor_cache else None
        if count is None:
            count = doc.integer(doc.item("accessors", index), f"/accessors/{index}", "count", minimum=1)
        if count != n:
            doc.fail(f"{ap}/{name}", f"accessor {index} has {count} elements, POSITION has {n}")
    return index


def read_primitive(doc: Document, prim: dict, pp: str, rules: list[UvRule]) -> Primitive | None:
    mode = doc.integer(prim, pp, "mode", 4, maximum=6)
    if mode in MODE_NAMES:
        doc.fail(
            f"{pp}/mode",
            f"{MODE_NAMES[mode]} (mode {mode}) are not supported: MeshReducer reads triangles (modes 4, 5, 6)",
        )
    ap = f"{pp}/attributes"
    attrs = doc.object(prim, pp, "attributes")
    material = doc.ref(prim, pp, "material", "materials", -1)
    if "targets" in prim:
        doc.warn_once("morph", "morph targets and their weights are ignored (first at %s)", f"{pp}/targets")
    pos_index = _attribute(doc, attrs, ap, "POSITION", None)
    if pos_index is None:
        doc.warn_once("no-position", "a primitive without POSITION is skipped (first: %s)", pp)
        return None
    positions = floats(doc, pos_index, f"{ap}/POSITION", ("VEC3",))
    n = len(positions)

    idx_index = doc.ref(prim, pp, "indices", "accessors", None)
    if idx_index is None:
        indices = np.arange(n, dtype=np.int64)
    else:
        indices = unsigned(doc, idx_index, f"{pp}/indices", ("SCALAR",))[:, 0]
        if len(indices) and int(indices.max()) >= n:
            bad = int(np.argmax(indices >= n))
            doc.fail(
                f"/accessors/{idx_index}",
                f"index {int(indices[bad])} (element {bad}) is outside the {n} vertices of {pp}",
            )
    triangles = _triangles(doc, indices, mode, f"/accessors/{idx_index}" if idx_index is not None else pp)

    normals = None
    normal_index = _attribute(doc, attrs, ap, "NORMAL", n)
    if normal_index is not None:
        given = floats(doc, normal_index, f"{ap}/NORMAL", ("VEC3",))
        length = np.sqrt(np.einsum("ij,ij->i", given, given))
        if (length > 0).all():
            normals = given / length[:, None]
        else:
            normals = np.where((length > 0)[:, None], given / np.where(length > 0, length, 1.0)[:, None], 0.0)
            computed = vertex_normals(positions, triangles)
            normals[length == 0] = computed[length == 0]
    if normals is None:
        normals = vertex_normals(positions, triangles)

    rule = rules[material] if material >= 0 else UvRule()
    uv_index = _attribute(doc, attrs, ap, f"TEXCOORD_{rule.texcoord}", n)
    if uv_index is None:
        uvs = np.zeros((n, 2))
    else:
        uvs = floats(doc, uv_index, f"{ap}/TEXCOORD_{rule.texcoord}", ("VEC2",))
        if rule.transform is not None:
            m = rule.transform
            uvs = uvs @ m[:2, :2].T + m[:2, 2]
        uvs = np.stack([uvs[:, 0], 1.0 - uvs[:, 1]], axis=1)

    joints, weights = _joint_sets(doc, attrs, ap, n)
    joints_pointer = f"{ap}/JOINTS_0"
    return Primitive(pp, positions, normals, uvs, triangles, material, joints, weights, joints_pointer)


def _joint_sets(doc: Document, attrs: dict, ap: str, n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    joint_sets, weight_sets = [], []
    s = 0
    while True:  # per set: JOINTS_0, JOINTS_1, ...
        j_index = _attribute(doc, attrs, ap, f"JOINTS_{s}", n)
        w_index = _attribute(doc, attrs, ap, f"WEIGHTS_{s}", n)
        if j_index is None and w_index is None:
            break
        if j_index is None or w_index is None:
            missing = f"JOINTS_{s}" if j_index is None else f"WEIGHTS_{s}"
            doc.fail(f"{ap}/{missing}", f"missing: JOINTS_{s} and WEIGHTS_{s} come together")
        joint_sets.append(unsigned(doc, j_index, f"{ap}/JOINTS_{s}", ("VEC4",), JOINT_TYPES))
        w = floats(doc, w_index, f"{ap}/WEIGHTS_{s}", ("VEC4",))
        if w.size and w.min() < 0.0:
            bad = int(np.argmax((w < 0).any(axis=1)))
            doc.fail(f"/accessors/{w_index}", f"negative weight at vertex {bad}: {w[bad].tolist()}")
        weight_sets.append(w)
        s += 1
    if not joint_sets:
        return None, None
    if len(joint_sets) == 1:
        return joint_sets[0], weight_sets[0]
    return np.concatenate(joint_sets, axis=1), np.concatenate(weight_sets, axis=1)


def read_mesh(doc: Document, index: int, rules: list[UvRule]) -> list[Primitive]:
    pointer = f"/meshes/{index}"
    with doc.at(pointer):
        mesh = doc.item("meshes", index)
        prims = doc.array(mesh, pointer, "primitives")
        out = []
        for k in range(len(prims)):  # per primitive
            pp = f"{pointer}/primitives/{k}"
            with doc.at(pp):
                prim = prims[k]
                if not isinstance(prim, dict):
                    doc.fail(pp, "expected an object")
                p = read_primitive(doc, prim, pp, rules)
                if p is not None:
                    out.append(p)
    return out


# --- placing primitives ------------------------------------------------------------------------------


def transformed(prim: Primitive, matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, normals, triangles) of `prim` moved by the affine `matrix`."""
    if np.array_equal(matrix, np.eye(4)):
        return prim.positions, prim.normals, prim.triangles
    r, t = matrix[:3, :3], matrix[:3, 3]
    positions = prim.positions @ r.T + t
    a, b, c = r[:, 0], r[:, 1], r[:, 2]
    det = float(np.dot(a, np.cross(b, c)))
    # rows of det x inverse(r): normals go by the inverse transpose, up to a scale removed below
    cofactor = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)])
    normals = normalise_rows(prim.normals @ (cofactor if det >= 0 else -cofactor))
    triangles = prim.triangles[:, [0, 2, 1]] if det < 0 else prim.triangles
    return positions, normals, triangles


def static_part(prim: Primitive, matrix: np.ndarray, bone: int | None) -> Part:
    """A primitive baked by `matrix`, rigidly linked to `bone` (None: no skeleton)."""
    positions, normals, triangles = transformed(prim, matrix)
    part = Part(positions, normals, prim.uvs, triangles, prim.material)
    if bone is not None:
        part.bone_ids = np.full((len(positions), 1), bone, dtype=np.int32)
        part.bone_weights = np.ones((len(positions), 1))
    return part


def skinned_part(
    doc: Document, prim: Primitive, skin: Skin, skin_index: int, bone_of_node: np.ndarray
) -> Part:
    """A skinned primitive: vertices as the file has them (in the bind pose), links folded."""
    joints, weights = prim.joints, prim.weights
    assert joints is not None and weights is not None
    count = len(skin.joints)
    if joints.size and int(joints.max()) >= count:
        bad = int(np.argmax((joints >= count).any(axis=1)))
        doc.fail(
            prim.joints_pointer,
            f"vertex {bad} names joint {int(joints[bad].max())}, but /skins/{skin_index} has {count} joints",
        )
    positions, normals = prim.positions, prim.normals
    if skin.correction is not None:
        positions, normals = _rebound(positions, normals, joints, weights, skin.correction)
    ids, ws = fold_links(doc, bone_of_node[skin.joints[joints]], weights, prim.pointer)
    return Part(positions, normals, prim.uvs, prim.triangles, prim.material, ids, ws)


def _rebound(
    positions: np.ndarray,
    normals: np.ndarray,
    joints: np.ndarray,
    weights: np.ndarray,
    correction: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices moved by the weight blend of their joints' re-bind matrices (see `_gltfskin`)."""
    total = weights.sum(axis=1)
    w = np.where(total[:, None] > 0, weights / np.where(total > 0, total, 1.0)[:, None], 0.0)
    w[total <= 0, 0] = 1.0
    p = np.zeros_like(positions)
    n = np.zeros_like(normals)
    for s in range(joints.shape[1]):  # per link slot (4 or 8)
        c = correction[joints[:, s]]
        p += w[:, s, None] * (np.einsum("nij,nj->ni", c[:, :3, :3], positions) + c[:, :3, 3])
        n += w[:, s, None] * np.einsum("nij,nj->ni", np.linalg.inv(c[:, :3, :3]).transpose(0, 2, 1), normals)
    return p, normalise_rows(n)


def fold_links(
    doc: Document, bones: np.ndarray, weights: np.ndarray, pointer: str
) -> tuple[np.ndarray, np.ndarray]:
    """(n, K <= 4) bone ids and weights from (n, C) links (see the module docstring)."""
    if weights.shape[1] > 1 and not weights[:, 1:].any() and (weights[:, 0] > 0).all():
        return bones[:, :1].astype(np.int32), np.ones((len(bones), 1))  # one link each (rigid): no sorting
    first_bone = bones[:, 0].copy()
    rows = np.arange(len(bones))[:, None]
    order = np.argsort(bones, axis=1, kind="stable")
    bones = bones[rows, order]
    w = weights[rows, order]  # a copy: the cached accessor stays as it is
    same = bones[:, 1:] == bones[:, :-1]
    if same.any():
        for k in range(1, bones.shape[1]):  # per slot: a bone listed twice sums into its last slot
            run = same[:, k - 1]
            w[run, k] += w[run, k - 1]
            w[run, k - 1] = 0.0
    order = np.argsort(-w, axis=1, kind="stable")  # heaviest first; ties keep the bone order
    bones = bones[rows, order]
    w = w[rows, order]
    if w.shape[1] > MAX_INFLUENCES:
        dropped = (w[:, MAX_INFLUENCES:] > 0).any(axis=1)
        if dropped.any():
            doc.warn_once(
                "influences",
                "vertices with more than %d bone influences keep the %d largest (first: %d vertices of %s)",
                MAX_INFLUENCES,
                MAX_INFLUENCES,
                int(dropped.sum()),
                pointer,
            )
        bones, w = bones[:, :MAX_INFLUENCES], w[:, :MAX_INFLUENCES]
    total = w.sum(axis=1)
    unweighted = ~(total > 0)
    if unweighted.any():
        doc.warn_once(
            "unweighted",
            "vertices whose weights are all 0 follow their first joint (first: %d vertices of %s)",
            int(unweighted.sum()),
            pointer,
        )
        w[unweighted] = 0.0
        w[unweighted, 0] = 1.0
        bones[unweighted, 0] = first_bone[unweighted]
        total = np.where(unweighted, 1.0, total)
    w /= total[:, None]
    bones = np.where(w > 0, bones, 0)
    k = max(1, int((w > 0).sum(axis=1).max(initial=1)))
    return bones[:, :k].astype(np.int32), w[:, :k]


def _own(values: np.ndarray) -> np.ndarray:
    """`values` when writable (made for this part), else a copy."""
    return values if values.flags.writeable else values.copy()


def concatenate(parts: list[Part], skinned: bool) -> dict[str, np.ndarray]:
    """The Mesh arrays of all parts, one after another; links padded to the widest part's K."""
    if len(parts) == 1 and (not skinned or parts[0].bone_ids is not None):
        # one primitive (the usual file): its arrays as they are where they are the part's own (a
        # cached accessor's are read-only, and shared: copied), not copied into new ones
        p = parts[0]
        out = {
            "positions": _own(p.positions),
            "normals": _own(p.normals),
            "uvs": _own(p.uvs),
            "triangles": _own(p.triangles),
            "material_ids": np.full(len(p.triangles), p.material, dtype=np.int32),
        }
        if skinned:
            out["bone_ids"], out["bone_weights"] = _own(p.bone_ids), _own(p.bone_weights)
        return out
    offsets = np.cumsum([0] + [len(p.positions) for p in parts])
    out = {
        "positions": np.concatenate([p.positions for p in parts]),
        "normals": np.concatenate([p.normals for p in parts]),
        "uvs": np.concatenate([p.uvs for p in parts]),
        "triangles": np.concatenate([p.triangles + offsets[k] for k, p in enumerate(parts)]),
        "material_ids": np.concatenate(
            [np.full(len(p.triangles), p.material, dtype=np.int32) for p in parts]
        ),
    }
    if skinned:
        k = max(p.bone_ids.shape[1] for p in parts if p.bone_ids is not None)
        ids = np.zeros((offsets[-1], k), dtype=np.int32)
        ws = np.zeros((offsets[-1], k))
        for i, p in enumerate(parts):  # per part
            assert p.bone_ids is not None and p.bone_weights is not None
            kp = p.bone_ids.shape[1]
            ids[offsets[i] : offsets[i + 1], :kp] = p.bone_ids
            ws[offsets[i] : offsets[i + 1], :kp] = p.bone_weights
        out["bone_ids"] = ids
        out["bone_weights"] = ws
    return out
