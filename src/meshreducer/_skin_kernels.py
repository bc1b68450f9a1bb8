"""Linear blend skinning kernels: flat arrays in, flat arrays out.

Per vertex the K (bone, weight) links are blended into one 3x4 matrix, M = sum_k w_k S[b_k] / sum_k w_k,
and applied once to the position (M p) and to the normal (rotation part, then renormalised). Blending the
twelve matrix entries first costs 36 multiply-adds per vertex for K = 3, against 48 for transforming the
position by each bone and blending the results.

Dividing by the weight sum makes links that do not sum to 1 behave as studiomdl's rescaled ones; a vertex
whose weights sum to 0 follows its first link's bone, as a vertex without links follows its parent bone
(the main loop leaves it non-finite, 1 / 0 = inf, and a second pass rewrites it only when there are any;
so under NUMBA_DISABLE_JIT=1 such a vertex raises ZeroDivisionError instead).
Zero-weight slots (padding) are not skipped: w = 0 adds nothing, and a branch per link costs more.

`matrices` are the skinning matrices, (B, 4, 4) or, for a batch of frames, (T, B, 4, 4); only their top
three rows are read, so (B, 3, 4) works too. Output arrays are passed in so callers choose their dtype.

Speed: the drivers call the vertex loop with a constant link count for K = 1, 2, 3, so LLVM unrolls the
link loop and keeps the twelve sums in registers (about 1.4x faster than a loop of unknown length), and
the kernels allow reassociation and fused multiply-adds (not the no-NaN/no-inf assumptions, so a NaN in
the input stays a NaN in the output); numpy's error model lets 1 / 0 be inf instead of a checked raise.
"""

from __future__ import annotations

import math

from ._jit import jit

_FAST = {"contract", "reassoc", "arcp", "afn", "nsz"}


@jit
def bone_id_range(bone_ids):
    """(smallest, largest) bone id of (N, K) links: a vectorisable pass, 4x faster than a checking loop."""
    flat = bone_ids.ravel()
    lo = hi = flat[0]
    for i in range(flat.shape[0]):
        lo = min(lo, flat[i])
        hi = max(hi, flat[i])
    return lo, hi


@jit(fastmath=_FAST, error_model="numpy", inline="always")
def _blend(matrices, bone_ids, bone_weights, v, links):
    """The weighted sum of vertex v's link matrices (12 entries, row-major) and the weight sum."""
    m00 = m01 = m02 = m03 = 0.0
    m10 = m11 = m12 = m13 = 0.0
    m20 = m21 = m22 = m23 = 0.0
    total = 0.0
    for j in range(links):
        w = bone_weights[v, j]
        s = matrices[bone_ids[v, j]]
        total += w
        m00 += w * s[0, 0]
        m01 += w * s[0, 1]
        m02 += w * s[0, 2]
        m03 += w * s[0, 3]
        m10 += w * s[1, 0]
        m11 += w * s[1, 1]
        m12 += w * s[1, 2]
        m13 += w * s[1, 3]
        m20 += w * s[2, 0]
        m21 += w * s[2, 1]
        m22 += w * s[2, 2]
        m23 += w * s[2, 3]
    return (m00, m01, m02, m03, m10, m11, m12, m13, m20, m21, m22, m23, total)  # fmt: skip


@jit(fastmath=_FAST, error_model="numpy", inline="always")
def _skin_rows(positions, normals, bone_ids, bone_weights, matrices, out_positions, out_normals, links):
    """Skin every vertex; returns how many had a weight sum of 0 (left non-finite for `_fix_unweighted`)."""
    unweighted = 0
    for v in range(bone_ids.shape[0]):
        m00, m01, m02, m03, m10, m11, m12, m13, m20, m21, m22, m23, total = _blend(
            matrices, bone_ids, bone_weights, v, links
        )
        inv = 1.0 / total  # inf for a weight sum of 0: such vertices are rewritten by _fix_unweighted
        unweighted += total == 0.0
        px = positions[v, 0]
        py = positions[v, 1]
        pz = positions[v, 2]
        out_positions[v, 0] = (m00 * px + m01 * py + m02 * pz + m03) * inv
        out_positions[v, 1] = (m10 * px + m11 * py + m12 * pz + m13) * inv
        out_positions[v, 2] = (m20 * px + m21 * py + m22 * pz + m23) * inv
        nx = normals[v, 0]
        ny = normals[v, 1]
        nz = normals[v, 2]
        ox = m00 * nx + m01 * ny + m02 * nz
        oy = m10 * nx + m11 * ny + m12 * nz
        oz = m20 * nx + m21 * ny + m22 * nz
        # the weight sum cancels in the renormalisation; a zero normal stays zero, not NaN
        squared = ox * ox + oy * oy + oz * oz
        scale = 1.0 / math.sqrt(squared) if squared > 0.0 else 0.0
        out_normals[v, 0] = ox * scale
        out_normals[v, 1] = oy * scale
        out_normals[v, 2] = oz * scale
    return unweighted


@jit(fastmath=_FAST, error_model="numpy", inline="always")
def _skin_position_rows(positions, bone_ids, bone_weights, matrices, out_positions, links):
    unweighted = 0
    for v in range(bone_ids.shape[0]):
        m00, m01, m02, m03, m10, m11, m12, m13, m20, m21, m22, m23, total = _blend(
            matrices, bone_ids, bone_weights, v, links
        )
        inv = 1.0 / total
        unweighted += total == 0.0
        px = positions[v, 0]
        py = positions[v, 1]
        pz = positions[v, 2]
        out_positions[v, 0] = (m00 * px + m01 * py + m02 * pz + m03) * inv
        out_positions[v, 1] = (m10 * px + m11 * py + m12 * pz + m13) * inv
        out_positions[v, 2] = (m20 * px + m21 * py + m22 * pz + m23) * inv
    return unweighted


@jit
def _fix_unweighted(positions, normals, bone_ids, bone_weights, matrices, out_positions, out_normals):
    """Vertices whose weights sum to 0 follow the bone of their first link (rare: readers rescale)."""
    for v in range(bone_ids.shape[0]):
        total = 0.0
        for j in range(bone_ids.shape[1]):
            total += bone_weights[v, j]
        if total != 0.0:
            continue
        s = matrices[bone_ids[v, 0]]
        for r in range(3):
            out_positions[v, r] = (
                s[r, 0] * positions[v, 0] + s[r, 1] * positions[v, 1] + s[r, 2] * positions[v, 2] + s[r, 3]
            )
            if normals.shape[0]:
                out_normals[v, r] = (
                    s[r, 0] * normals[v, 0] + s[r, 1] * normals[v, 1] + s[r, 2] * normals[v, 2]
                )


@jit(fastmath=_FAST, error_model="numpy")
def skin_vertices(positions, normals, bone_ids, bone_weights, matrices, out_positions, out_normals):
    """Skin positions and normals (N, 3) by (N, K) links with (B, 4, 4) matrices into the out arrays."""
    k = bone_ids.shape[1]
    if k == 1:
        unweighted = _skin_rows(
            positions, normals, bone_ids, bone_weights, matrices, out_positions, out_normals, 1
        )
    elif k == 2:
        unweighted = _skin_rows(
            positions, normals, bone_ids, bone_weights, matrices, out_positions, out_normals, 2
        )
    elif k == 3:
        unweighted = _skin_rows(
            positions, normals, bone_ids, bone_weights, matrices, out_positions, out_normals, 3
        )
    else:
        unweighted = _skin_rows(
            positions, normals, bone_ids, bone_weights, matrices, out_positions, out_normals, k
        )
    if unweighted:
        _fix_unweighted(positions, normals, bone_ids, bone_weights, matrices, out_positions, out_normals)


@jit(fastmath=_FAST, error_model="numpy")
def skin_positions_batch(positions, bone_ids, bone_weights, matrices, out_positions):
    """Skin positions (N, 3) for each of T frames of (T, B, 4, 4) matrices into (T, N, 3)."""
    k = bone_ids.shape[1]
    for f in range(matrices.shape[0]):
        frame = matrices[f]
        out = out_positions[f]
        if k == 1:
            unweighted = _skin_position_rows(positions, bone_ids, bone_weights, frame, out, 1)
        elif k == 2:
            unweighted = _skin_position_rows(positions, bone_ids, bone_weights, frame, out, 2)
        elif k == 3:
            unweighted = _skin_position_rows(positions, bone_ids, bone_weights, frame, out, 3)
        else:
            unweighted = _skin_position_rows(positions, bone_ids, bone_weights, frame, out, k)
        if unweighted:
            _fix_unweighted(positions, positions[:0], bone_ids, bone_weights, frame, out, out[:0])
