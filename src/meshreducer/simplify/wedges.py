"""A Mesh as the flat arrays the collapse kernels work on, and back.

Corners become wedges (one per distinct vertex record and material) over position vertices (one per
distinct position): a seam is a position with several wedges. Zero-area triangles are dropped, and
vertices are numbered along a space-filling curve so that a neighbourhood is near in memory.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit
from ..geometry import weld_rows
from ..model import Mesh

kernel = jit(error_model="numpy")


def weld_mesh(mesh: Mesh):
    """Wedges (one per distinct vertex and material), position vertices, and the triangles kept."""
    tris = mesh.triangles
    nv = mesh.vertex_count
    columns = [mesh.positions, mesh.normals, mesh.uvs]
    if mesh.bone_ids is not None:
        columns += [mesh.bone_ids.astype(np.float64), mesh.bone_weights]
    vertex_group, vertex_first = weld_rows(np.hstack(columns) if nv else np.zeros((0, 8)))
    corner_group = vertex_group[tris].reshape(-1)
    mats = mesh.material_ids
    if len(mats) and mats.min() != mats.max():
        key = np.stack([corner_group.astype(np.float64), np.repeat(mats, 3).astype(np.float64)], axis=1)
        corner_wedge, first = weld_rows(key)
        wedge_vertex = np.empty(len(first), dtype=np.int64)
        wedge_vertex[corner_wedge] = tris.reshape(-1)
    else:  # one material: a wedge is a vertex group (groups no triangle uses just stay idle)
        corner_wedge = corner_group
        wedge_vertex = vertex_first
    wedge_position, position_first = weld_rows(mesh.positions[wedge_vertex])
    positions = mesh.positions[wedge_vertex[position_first]]
    tri_pos, tri_wedge, tri_source = _nonzero_triangles(positions, wedge_position, corner_wedge)
    # number vertices along a space-filling curve and triangles and wedges after them: the collapse loop
    # walks neighbourhoods, and input files often list vertices in no spatial order at all (a subdivided
    # mesh's new vertices come after all the old ones), which made nearly every step a cache miss
    order = np.argsort(_morton_codes(positions), kind="stable")
    positions = np.ascontiguousarray(positions[order])
    renumber = np.empty(len(order), dtype=np.int32)
    renumber[order] = np.arange(len(order), dtype=np.int32)
    tri_pos, tri_wedge, tri_source, wedge_order = _reorder_triangles(renumber, tri_pos, tri_wedge, tri_source,
                                                                     len(positions), len(wedge_vertex))  # fmt: skip
    return tri_pos, tri_wedge, wedge_vertex[wedge_order], positions, tri_source


@kernel
def _morton_codes(positions):
    n = positions.shape[0]
    codes = np.zeros(n, dtype=np.uint64)
    if n == 0:
        return codes
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = positions[:, k].min()
        hi[k] = positions[:, k].max()
    size = max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])
    step = size / 2097151.0 if size > 0.0 else 1.0
    for i in range(n):
        code = np.uint64(0)
        for k in range(3):
            cell = np.uint64(min(max((positions[i, k] - lo[k]) / step, 0.0), 2097151.0))
            for bit in range(21):
                code |= ((cell >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + k)
        codes[i] = code
    return codes


@kernel
def _reorder_triangles(renumber, tri_pos, tri_wedge, tri_source, n, wedge_count):
    """Triangles by their first vertex in the new numbering (a counting sort), wedges by first use."""
    m = tri_source.shape[0]
    count = np.zeros(n + 1, dtype=np.int64)
    for t in range(m):
        v = min(renumber[tri_pos[3 * t]], renumber[tri_pos[3 * t + 1]], renumber[tri_pos[3 * t + 2]])
        count[v + 1] += 1
    for v in range(n):
        count[v + 1] += count[v]
    new_pos = np.empty_like(tri_pos)
    new_wedge = np.empty_like(tri_wedge)
    new_source = np.empty_like(tri_source)
    for t in range(m):
        v = min(renumber[tri_pos[3 * t]], renumber[tri_pos[3 * t + 1]], renumber[tri_pos[3 * t + 2]])
        slot = count[v]
        count[v] += 1
        for k in range(3):
            new_pos[3 * slot + k] = renumber[tri_pos[3 * t + k]]
            new_wedge[3 * slot + k] = tri_wedge[3 * t + k]
        new_source[slot] = tri_source[t]
    wedge_new = np.full(wedge_count, -1, dtype=np.int32)
    wedge_order = np.empty(wedge_count, dtype=np.int64)
    used = 0
    for c in range(new_wedge.shape[0]):
        w = new_wedge[c]
        if wedge_new[w] < 0:
            wedge_new[w] = used
            wedge_order[used] = w
            used += 1
        new_wedge[c] = wedge_new[w]
    for w in range(wedge_count):  # wedges no triangle uses stay, after the others
        if wedge_new[w] < 0:
            wedge_new[w] = used
            wedge_order[used] = w
            used += 1
    return new_pos, new_wedge, new_source, wedge_order


@kernel
def _nonzero_triangles(positions, wedge_position, corner_wedge):
    """Corner position and wedge arrays of the triangles with nonzero area, and their input indices.

    Zero-area triangles (repeated or collinear corners) go now: left in, they would count toward the
    target and then vanish from the output, which would end below it.
    """
    m = corner_wedge.shape[0] // 3
    tri_pos = np.empty(3 * m, dtype=np.int32)
    tri_wedge = np.empty(3 * m, dtype=np.int32)
    source = np.empty(m, dtype=np.int64)
    kept = 0
    for t in range(m):
        w0, w1, w2 = corner_wedge[3 * t], corner_wedge[3 * t + 1], corner_wedge[3 * t + 2]
        i0, i1, i2 = wedge_position[w0], wedge_position[w1], wedge_position[w2]
        ex, ey, ez = (
            positions[i1, 0] - positions[i0, 0],
            positions[i1, 1] - positions[i0, 1],
            positions[i1, 2] - positions[i0, 2],
        )
        fx, fy, fz = (
            positions[i2, 0] - positions[i0, 0],
            positions[i2, 1] - positions[i0, 1],
            positions[i2, 2] - positions[i0, 2],
        )
        if ey * fz - ez * fy == 0.0 and ez * fx - ex * fz == 0.0 and ex * fy - ey * fx == 0.0:
            continue
        tri_pos[3 * kept], tri_pos[3 * kept + 1], tri_pos[3 * kept + 2] = i0, i1, i2
        tri_wedge[3 * kept], tri_wedge[3 * kept + 1], tri_wedge[3 * kept + 2] = w0, w1, w2
        source[kept] = t
        kept += 1
    return tri_pos[: 3 * kept].copy(), tri_wedge[: 3 * kept].copy(), source[:kept].copy()


@kernel
def _varies(values):
    """Whether any row differs from the first (numpy's column-wise ptp is ten times slower)."""
    for i in range(1, values.shape[0]):
        for j in range(values.shape[1]):
            if values[i, j] != values[0, j]:
                return True
    return False


def wedge_attributes(mesh: Mesh, wedge_vertex: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Per-wedge attribute channels worth carrying: uv (2) and normal (3), each only when it varies."""
    blocks = []
    channels: list[str] = []
    uv = mesh.uvs[wedge_vertex]
    if len(uv) and _varies(uv):
        blocks.append(uv)
        channels += ["uv", "uv"]
    normals = mesh.normals[wedge_vertex]
    if len(normals) and _varies(normals):
        blocks.append(normals)
        channels += ["normal"] * 3
    if not blocks:
        return np.zeros((len(wedge_vertex), 0)), channels
    return np.ascontiguousarray(np.hstack(blocks)), channels


def wedge_links(mesh: Mesh, wedge_vertex: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if mesh.bone_ids is None:
        return np.zeros((len(wedge_vertex), 0), dtype=np.int32), np.zeros((len(wedge_vertex), 0))
    return (
        np.ascontiguousarray(mesh.bone_ids[wedge_vertex], dtype=np.int32),
        np.ascontiguousarray(mesh.bone_weights[wedge_vertex], dtype=np.float64),
    )


def compact_mesh(mesh, positions, tri_pos, tri_wedge, tri_alive, tri_source, wedge_vertex, att, channels,
             links_ids, links_w) -> tuple[Mesh, np.ndarray]:  # fmt: skip
    """The live triangles over the (wedge, position) pairs they use, renumbered in order of first use,
    and the input triangle each one descends from.

    Pairs, not wedges: once seams are relaxed a wedge may have moved with its corners to another position.
    """
    tw = tri_wedge.reshape(-1, 3)[tri_alive]
    tp = tri_pos.reshape(-1, 3)[tri_alive]
    source = tri_source[tri_alive]
    p = positions[tp]
    area2 = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    nonzero = np.any(area2 != 0.0, axis=1)  # zero-area triangles carry nothing
    tw = tw[nonzero].reshape(-1).astype(np.int64)
    tp = tp[nonzero].reshape(-1).astype(np.int64)
    source = source[nonzero]
    _, first, inverse = np.unique(tw * len(positions) + tp, return_index=True, return_inverse=True)
    triangles = inverse.reshape(-1, 3).astype(np.int32)
    used = tw[first]
    out_pos = positions[tp[first]]
    vertex = wedge_vertex[used]
    uvs = mesh.uvs[vertex].copy()
    normals = mesh.normals[vertex].copy()
    column = 0
    if "uv" in channels:
        uvs = att[used, column : column + 2].copy()
        column += 2
    if "normal" in channels:
        n = att[used, column : column + 3]
        length = np.linalg.norm(n, axis=1, keepdims=True)
        normals = np.where(length > 0.0, n / np.where(length > 0.0, length, 1.0), normals)
    bone_ids = bone_weights = None
    if mesh.bone_ids is not None:
        bone_ids = links_ids[used].copy()
        bone_weights = links_w[used].copy()
    return Mesh(out_pos, normals, uvs, triangles, mesh.material_ids[source], bone_ids, bone_weights), source
