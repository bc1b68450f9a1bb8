"""glTF nodes: the node forest, rest transforms, the scene, and matrix <-> TRS.

A node's local matrix is its `matrix` (column-major in the file) or T · R · S of its `translation`,
`rotation` (x, y, z, w) and `scale`; world = parent world · local. The rest TRS of every node is kept
too (decomposed from `matrix` where a node has one): animation keys of a bone without a channel are
its rest TRS.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..rotations import matrix_to_quaternion, quaternion_to_matrix
from . import _gltfkernels as kernels
from ._gltfdoc import Document

# The last row of a node matrix must be (0, 0, 0, 1) to this tolerance: glTF transforms are affine.
AFFINE_TOLERANCE = 1e-6
# Local matrices whose 3x3 part is rotation x scale to this relative tolerance decompose exactly;
# beyond it the shear is lost (with one warning per file).
SHEAR_TOLERANCE = 1e-6
# The polar factor by Newton-Schulz steps (`nearest_rotation`): converged when RᵀR is I to a few
# roundings of 1; started only within POLAR_REACH of a rotation. A step takes the error D = RᵀR - I
# to about -3/4 D², so POLAR_STEPS reach from POLAR_REACH (0.5 -> 0.19 -> 0.026 -> 5e-4 -> 2e-7 ->
# 3e-14 -> rounding) with one to spare.
POLAR_CONVERGED = 1e-15
POLAR_REACH = 0.5
POLAR_STEPS = 8


@dataclass
class Nodes:
    """Every node of the file, in file order, with what the reader needs of it."""

    names: list[str]  # unique: the file's names, a repeated one gets "_<node index>"
    parents: np.ndarray  # (N,) int64, -1 for a root
    order: list[int]  # pre-order over the forest: every parent before its children
    local: np.ndarray  # (N, 4, 4) rest local matrices
    world: np.ndarray  # (N, 4, 4) rest world matrices
    translations: np.ndarray  # (N, 3) rest TRS
    quaternions: np.ndarray  # (N, 4) (w, x, y, z)
    scales: np.ndarray  # (N, 3)
    mesh: list[int | None]
    skin: list[int | None]
    drawn: np.ndarray  # (N,) bool: in the scene that is shown
    parent_list: list[int]  # `parents` as a list: the per-node loops read it without numpy's scalars

    def __len__(self) -> int:
        return len(self.names)

    def with_ancestors(self, flags: np.ndarray) -> np.ndarray:
        """(N,) `flags` or'ed with every flagged node's ancestors."""
        out = np.asarray(flags, dtype=bool).tolist()
        parents = self.parent_list
        for n in reversed(self.order):  # per node, children before parents
            p = parents[n]
            if p >= 0 and out[n]:
                out[p] = True
        return np.array(out, dtype=bool)


def trs_matrix(translation: np.ndarray, quaternion: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(..., 4, 4) = T · R · S."""
    m = np.zeros((*np.shape(translation)[:-1], 4, 4))
    m[..., :3, :3] = quaternion_to_matrix(quaternion) * np.asarray(scale)[..., None, :]
    m[..., :3, 3] = translation
    m[..., 3, 3] = 1.0
    return m


def decompose(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(translations (..., 3), rotation matrices (..., 3, 3), scales (..., 3), sheared (...) bool) of
    affine (..., 4, 4) matrices = T · R · S.

    Scales are the column lengths, the first one negative for a mirror (det < 0); the rotation is the
    nearest one to the rest (its polar factor), so float noise in the file does not make it
    non-orthogonal. `sheared` marks matrices that T · R · S does not rebuild to `SHEAR_TOLERANCE`.
    """
    m = np.asarray(matrices, dtype=np.float64)
    a = m[..., :3, :3]
    scales = np.linalg.norm(a, axis=-2)
    scales[..., 0] *= np.where(np.linalg.det(a) < 0.0, -1.0, 1.0)
    safe = np.where(scales == 0.0, 1.0, scales)
    rotation = nearest_rotation(a / safe[..., None, :])
    rebuilt = rotation * scales[..., None, :]
    size = np.maximum(np.abs(a).max(axis=(-2, -1)), 1e-300)
    sheared = np.abs(rebuilt - a).max(axis=(-2, -1)) > SHEAR_TOLERANCE * size
    return m[..., :3, 3].copy(), rotation, scales, sheared


def nearest_rotation(a: np.ndarray) -> np.ndarray:
    """The rotation nearest to each (..., 3, 3) `a` whose columns have length 1 (or 0).

    Matrices of a file are rotations to float precision: there the Newton-Schulz step
    R <- R (3 I - RᵀR) / 2, which squares the error RᵀR - I each time, reaches the polar factor in two
    or three batched products (from 1e-7, float32's noise: 1e-14, then rounding); anything further
    from a rotation (a column of 0, a shear) takes the SVD, as every matrix did before. The result
    differs from the SVD's by rounding (the corpus models' bind poses: 2e-14 at most). Measured (2-core
    machine under load, 2026-12-17, the goblin's 35 bind matrices): the SVD 133-182 us, this 100 us;
    the reader's bind pose takes the same steps in a kernel (`_gltfkernels.bind_locals`).
    """
    eye = np.eye(3)
    r = a
    for _ in range(POLAR_STEPS):  # per step, over all matrices at once
        gram = np.swapaxes(r, -1, -2) @ r
        error = np.abs(gram - eye).max(initial=0.0)
        if error <= POLAR_CONVERGED:
            if r is not a or not len(r):
                return r
            break  # (a itself: copied below, as the caller owns the result)
        if not error <= POLAR_REACH:
            return _svd_rotation(a)
        r = r @ (1.5 * eye - 0.5 * gram)
    else:
        return _svd_rotation(a)
    return r.copy()


def _svd_rotation(a: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(a)
    rotation = u @ vt
    flip = np.linalg.det(rotation) < 0.0  # only where a scale is 0 (a rank-deficient matrix)
    if flip.any():
        u[flip, :, 2] *= -1.0
        rotation = u @ vt
    return rotation


def _matrix_node(doc: Document, matrix: list[float], pointer: str) -> tuple[np.ndarray, list, list, list]:
    """(local matrix, translation, quaternion (w, x, y, z), scale) of a node given by `matrix`."""
    m = np.array(matrix).reshape(4, 4).T
    if np.abs(m[3] - (0.0, 0.0, 0.0, 1.0)).max() > AFFINE_TOLERANCE:
        doc.fail(f"{pointer}/matrix", f"its last row is {m[3].tolist()}, not (0, 0, 0, 1): not affine")
    m[3] = (0.0, 0.0, 0.0, 1.0)
    t, r, s, sheared = decompose(m)
    if sheared:
        doc.warn_once("shear", "node %s's matrix has shear, which animation keys cannot hold", pointer)
    return m, t.tolist(), matrix_to_quaternion(r).tolist(), s.tolist()


_NUMBER_TYPES = frozenset((int, float))  # not bool: type(True) is bool
_NO_TRANSLATION = [0.0, 0.0, 0.0]
_NO_ROTATION = [0.0, 0.0, 0.0, 1.0]
_NO_SCALE = [1.0, 1.0, 1.0]


def _unique_names(names: list[str]) -> list[str]:
    seen: set[str] = set()
    out = []
    for i, name in enumerate(names):  # per node
        candidate = name
        k = 0
        while candidate in seen:
            candidate = f"{name}_{i}" if k == 0 else f"{name}_{i}_{k}"
            k += 1
        seen.add(candidate)
        out.append(candidate)
    return out


def _numbers_or(value: object, length: int, default: list[float]) -> list | None:
    """`value` when it is a list of `length` JSON numbers (finiteness is checked later, for all nodes
    at once), `default` when absent, None otherwise."""
    if value is None:
        return default
    if type(value) is list and len(value) == length and _NUMBER_TYPES.issuperset(map(type, value)):
        return value
    return None


def _plain_node(node: object, n: int, counts: tuple[int, int]) -> tuple | None:
    """(children, translation, rotation, scale, name, mesh, skin) of a common TRS node, read with the
    fewest checks that make it safe; None for any other (`_checked_node` reads or explains it)."""
    if type(node) is not dict or "matrix" in node:
        return None
    children = node.get("children", ())
    if type(children) is not list and children != ():
        return None
    for c in children:
        if type(c) is not int or not 0 <= c < n:
            return None
    t = _numbers_or(node.get("translation"), 3, _NO_TRANSLATION)
    r = _numbers_or(node.get("rotation"), 4, _NO_ROTATION)
    sc = _numbers_or(node.get("scale"), 3, _NO_SCALE)
    name, mesh, skin = node.get("name"), node.get("mesh"), node.get("skin")
    if (
        t is None
        or r is None
        or sc is None
        or (name is not None and type(name) is not str)
        or (mesh is not None and (type(mesh) is not int or not 0 <= mesh < counts[0]))
        or (skin is not None and (type(skin) is not int or not 0 <= skin < counts[1]))
    ):
        return None
    return children, t, r, sc, name, mesh, skin


def _vectors(values: list, length: int, default: list[float]) -> list | None:
    """`values` with None as `default`, when every other one is a list of `length` JSON numbers
    (finiteness is checked later, for all nodes at once); None otherwise."""
    out = [default if v is None else v for v in values]
    if set(map(type, out)) != {list} or any([len(v) != length for v in out]):
        return None
    if not _NUMBER_TYPES.issuperset(map(type, itertools.chain.from_iterable(out))):
        return None
    return out


def _optional_ints(values: list, stop: int) -> bool:
    """Whether every value is None or an int (not a bool) in 0..stop-1."""
    given = [v for v in values if v is not None]
    return not given or (set(map(type, given)) == {int} and min(given) >= 0 and max(given) < stop)


def _plain_nodes(raw: list, counts: tuple[int, int]) -> tuple | None:
    """(children, translations, rotations, scales, names, meshes, skins), a list each, of every node
    when all are common TRS nodes (`_plain_node`'s), read field by field over all nodes at once
    instead of node by node; None otherwise (and for none)."""
    n = len(raw)
    if not n or set(map(type, raw)) != {dict} or any(["matrix" in node for node in raw]):
        return None
    children = [node.get("children", ()) for node in raw]
    if not {list, tuple}.issuperset(map(type, children)):  # (a tuple is the default: JSON has none)
        return None
    flat = list(itertools.chain.from_iterable(children))
    if flat and not (set(map(type, flat)) == {int} and min(flat) >= 0 and max(flat) < n):
        return None
    t = _vectors([node.get("translation") for node in raw], 3, _NO_TRANSLATION)
    r = _vectors([node.get("rotation") for node in raw], 4, _NO_ROTATION)
    sc = _vectors([node.get("scale") for node in raw], 3, _NO_SCALE)
    if t is None or r is None or sc is None:
        return None
    names = [node.get("name") for node in raw]
    meshes = [node.get("mesh") for node in raw]
    skins = [node.get("skin") for node in raw]
    if not {str, type(None)}.issuperset(map(type, names)):
        return None
    if not (_optional_ints(meshes, counts[0]) and _optional_ints(skins, counts[1])):
        return None
    return children, t, r, sc, names, meshes, skins


def _checked_node(doc: Document, node: dict, i: int) -> tuple:
    pointer = f"/nodes/{i}"
    node = doc.item("nodes", i)
    children = doc.integers(node, pointer, "children", [])
    for k, c in enumerate(children):
        doc.check_index(f"{pointer}/children/{k}", c, "nodes")
    matrix = doc.numbers(node, pointer, "matrix", 16, None)
    if matrix is not None:
        m, t, q, sc = _matrix_node(doc, matrix, pointer)
        r = q[1:] + q[:1]  # back to the file's (x, y, z, w), as the TRS nodes have it
    else:
        m = None
        t = doc.numbers(node, pointer, "translation", 3, _NO_TRANSLATION)
        r = doc.numbers(node, pointer, "rotation", 4, _NO_ROTATION)
        sc = doc.numbers(node, pointer, "scale", 3, _NO_SCALE)
    name = doc.string(node, pointer, "name", None)
    mesh = doc.ref(node, pointer, "mesh", "meshes", None)
    skin = doc.ref(node, pointer, "skin", "skins", None)
    return children, t, r, sc, name, mesh, skin, m


def read_nodes(doc: Document) -> Nodes:
    """Every node with its rest transform; the forest checked (one parent each, no cycle)."""
    raw = doc.section("nodes")
    n = len(raw)
    counts = (len(doc.section("meshes")), len(doc.section("skins")))
    parents = [-1] * n
    translations, rotations, scales = [], [], []
    matrix_nodes: dict[int, np.ndarray] = {}
    names, meshes, skins = [], [], []
    children_of: list = []
    plain = _plain_nodes(raw, counts)
    if plain is not None:  # the usual file: every node's fields read at once
        children_of, translations, rotations, scales, given_names, meshes, skins = plain
        names = [f"node{i}" if name is None else name for i, name in enumerate(given_names)]
    for i in range(n):  # per node: the JSON fields; the matrices are made for all nodes at once below
        if plain is not None:
            children = children_of[i]
        else:
            fields = _plain_node(raw[i], n, counts)
            if fields is None:
                *fields, m = _checked_node(doc, raw[i], i)
                if m is not None:
                    matrix_nodes[i] = m
            children, t, r, sc, name, mesh, skin = fields
            children_of.append(children)
            translations.append(t)
            rotations.append(r)
            scales.append(sc)
            names.append(f"node{i}" if name is None else name)
            meshes.append(mesh)
            skins.append(skin)
        for k, c in enumerate(children):
            if c == i:
                doc.fail(f"/nodes/{i}/children/{k}", f"node {i} is its own child")
            if parents[c] >= 0:
                doc.fail(
                    f"/nodes/{i}/children/{k}",
                    f"node {c} already has a parent (node {parents[c]}); a node has at most one",
                )
            parents[c] = i
    t = np.array(translations, dtype=np.float64).reshape(n, 3)
    xyzw = np.array(rotations, dtype=np.float64).reshape(n, 4)
    s = np.array(scales, dtype=np.float64).reshape(n, 3)
    if not (np.isfinite(t).all() and np.isfinite(xyzw).all() and np.isfinite(s).all()):
        for what, values in (("translation", t), ("rotation", xyzw), ("scale", s)):
            finite = np.isfinite(values).all(axis=1)
            if not finite.all():
                bad = int(np.argmax(~finite))
                doc.fail(f"/nodes/{bad}/{what}", f"expected finite numbers, got {values[bad].tolist()}")
    length = np.sqrt(np.einsum("ij,ij->i", xyzw, xyzw))
    if not (length > 0).all():
        bad = int(np.argmax(~(length > 0)))
        doc.fail(f"/nodes/{bad}/rotation", "not a rotation quaternion (its length is 0)")
    q = (xyzw / length[:, None])[:, [3, 0, 1, 2]]
    # pre-order over the forest; a node that no root reaches lies on (or under) a cycle of children
    order: list[int] = []
    stack = [i for i in range(n - 1, -1, -1) if parents[i] < 0]
    while stack:  # per node
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children_of[i]))
    if len(order) < n:
        doc.fail("/nodes", "the nodes' children form a cycle")
    local = np.empty((n, 4, 4))
    given = np.zeros(n, dtype=bool)
    for i, m in matrix_nodes.items():  # the file's own matrix, not its TRS rebuilt
        local[i] = m
        given[i] = True
    world = np.empty((n, 4, 4))
    parent_array = np.array(parents, dtype=np.int64)
    kernels.node_matrices(t, q, s, given, np.array(order, dtype=np.int64), parent_array, local, world)
    nodes = Nodes(
        _unique_names(names),
        parent_array,
        order,
        local,
        world,
        t,
        q,
        s,
        meshes,
        skins,
        np.zeros(n, dtype=bool),
        parents,
    )
    nodes.drawn = _scene_nodes(doc, nodes)
    return nodes


def _scene_nodes(doc: Document, nodes: Nodes) -> np.ndarray:
    """The nodes shown: those of `scene`, else of scenes[0], else every root with its descendants."""
    parents = nodes.parent_list
    scene = doc.ref(doc.root, "", "scene", "scenes", None)
    if scene is None and doc.section("scenes"):
        scene = 0
    if scene is None:
        drawn = [p < 0 for p in parents]
    else:
        pointer = f"/scenes/{scene}"
        listed = doc.integers(doc.item("scenes", scene), pointer, "nodes", [])
        drawn = [False] * len(parents)
        for k, r in enumerate(listed):
            where = f"{pointer}/nodes/{k}"
            doc.check_index(where, r, "nodes")
            if parents[r] >= 0:
                doc.fail(where, f"node {r} is not a root (its parent is node {parents[r]})")
            drawn[r] = True
    for i in nodes.order:  # parents first: a node is drawn when its root is
        p = parents[i]
        if p >= 0 and drawn[p]:
            drawn[i] = True
    return np.array(drawn, dtype=bool)
