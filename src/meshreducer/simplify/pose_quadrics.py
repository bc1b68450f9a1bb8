"""Quadrics of animation poses, expressed in the bind pose: what a collapse costs while the model moves.

Sebastian Mohr, Michael Gleicher. Deformation sensitive decimation. Tech. report, U. Wisconsin, 2003:
sum, over sampled poses, the quadrics of the posed surface. A vertex at bind position x is at
H·x in pose k, H its linear-blend skinning matrix there (the weighted sum of its bones' matrices).
Pose k's face planes make a quadric K in posed space, so x's error in that pose is (H x)ᵀ K (H x):
the bind-space quadric Hᵀ K H, which adds to the bind pose's own like any other quadric. Each vertex
keeps its own H, so two vertices that follow different bones disagree about where a merged vertex
goes in every pose but the bind pose, and their collapse costs what the motion makes it cost.

The result is the mean over the bind pose and the poses (so error limits keep their meaning: a
distance in model units), in the `quadrics.py` layout.
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel
from .quadrics import fill_face_quadrics


def normalised_pose_matrices(matrices: np.ndarray, lo: np.ndarray, extent: float) -> np.ndarray:
    """Skinning matrices (P, B, 4, 4) in model units turned into the driver's unit-extent coordinates
    x_n = (x - lo) / extent: the same rotation, translation (R lo + t - lo) / extent."""
    m = np.array(matrices, dtype=np.float64)
    rotation = m[..., :3, :3]
    m[..., :3, 3] = (rotation @ lo + m[..., :3, 3] - lo) / extent
    return m


def add_pose_quadrics(
    pos: np.ndarray,
    tri_pos: np.ndarray,
    tri_alive: np.ndarray,
    vertex_links: tuple[np.ndarray, np.ndarray],
    pose_matrices: np.ndarray,
    q: np.ndarray,
) -> None:
    """Turn `q` (face quadrics of the bind pose, (n, QN)) into the mean of the bind pose's and every
    pose's, each pose's in bind space (see the module docstring).

    vertex_links = (bone ids, weights), (n, K) per position vertex; pose_matrices (P, B, 4, 4) in the
    coordinates of `pos`. Weights are divided by their sum; a vertex whose weights sum to 0 follows its
    first link's bone (as skinning does).
    """
    ids, weights = vertex_links
    w = np.asarray(weights, dtype=np.float64)
    total = w.sum(axis=1, keepdims=True)
    w = np.where(total > 0.0, w / np.where(total > 0.0, total, 1.0), 0.0)
    w[total[:, 0] <= 0.0, 0] = 1.0
    matrices = np.asarray(pose_matrices, dtype=np.float64)
    rows = np.ascontiguousarray(matrices[:, :, :3, :].reshape(len(matrices), matrices.shape[1], 12))
    # one kernel for all poses: numpy's stacked (n, 4, 4) products and the per-pose temporaries took
    # 15 ms of the goblin's 16 poses, this 3 ms (in-process, warm, median of 9; 2 cores, busy)
    _add_posed(
        np.ascontiguousarray(pos, dtype=np.float64),
        tri_pos,
        tri_alive,
        np.ascontiguousarray(ids, dtype=np.int64),
        np.ascontiguousarray(w),
        rows,
        q,
        np.empty((len(pos), 12)),
        np.empty((len(pos), 3)),
        np.empty_like(q),
    )
    q /= len(matrices) + 1


@kernel
def _add_posed(pos, tri_pos, tri_alive, ids, w, rows, q, h, posed, posed_q):
    """Add to q, for every pose p (rows[p]: each bone's skinning matrix, top three rows, flat), each
    vertex's Hᵀ K H: K its face quadric in pose p, H its blended skinning matrix there. h, posed and
    posed_q are scratch: (n, 12), (n, 3) and q's shape."""
    n = pos.shape[0]
    links = ids.shape[1]
    for p in range(rows.shape[0]):
        for v in range(n):
            for c in range(12):
                acc = 0.0
                for k in range(links):
                    acc += w[v, k] * rows[p, ids[v, k], c]
                h[v, c] = acc
            x, y, z = pos[v, 0], pos[v, 1], pos[v, 2]
            for r in range(3):
                posed[v, r] = h[v, 4 * r] * x + h[v, 4 * r + 1] * y + h[v, 4 * r + 2] * z + h[v, 4 * r + 3]
        posed_q[:] = 0.0
        fill_face_quadrics(posed, tri_pos, tri_alive, posed_q)
        for v in range(n):
            # K = [[A, b], [bᵀ, c]] and H = [[R, t], [0, 1]] give HᵀKH = [[RᵀAR, Rᵀ(At + b)],
            # [.., tᵀAt + 2 bᵀt + c]]; R[i][j] = h[4i + j], t[i] = h[4i + 3]
            a00, a11, a22 = posed_q[v, 0], posed_q[v, 1], posed_q[v, 2]
            a01, a02, a12 = posed_q[v, 3], posed_q[v, 4], posed_q[v, 5]
            b0, b1, b2 = posed_q[v, 6], posed_q[v, 7], posed_q[v, 8]
            r00, r01, r02, t0 = h[v, 0], h[v, 1], h[v, 2], h[v, 3]
            r10, r11, r12, t1 = h[v, 4], h[v, 5], h[v, 6], h[v, 7]
            r20, r21, r22, t2 = h[v, 8], h[v, 9], h[v, 10], h[v, 11]
            # columns of A R
            c00 = a00 * r00 + a01 * r10 + a02 * r20
            c10 = a01 * r00 + a11 * r10 + a12 * r20
            c20 = a02 * r00 + a12 * r10 + a22 * r20
            c01 = a00 * r01 + a01 * r11 + a02 * r21
            c11 = a01 * r01 + a11 * r11 + a12 * r21
            c21 = a02 * r01 + a12 * r11 + a22 * r21
            c02 = a00 * r02 + a01 * r12 + a02 * r22
            c12 = a01 * r02 + a11 * r12 + a12 * r22
            c22 = a02 * r02 + a12 * r12 + a22 * r22
            # A t + b
            g0 = a00 * t0 + a01 * t1 + a02 * t2 + b0
            g1 = a01 * t0 + a11 * t1 + a12 * t2 + b1
            g2 = a02 * t0 + a12 * t1 + a22 * t2 + b2
            q[v, 0] += r00 * c00 + r10 * c10 + r20 * c20
            q[v, 1] += r01 * c01 + r11 * c11 + r21 * c21
            q[v, 2] += r02 * c02 + r12 * c12 + r22 * c22
            q[v, 3] += r00 * c01 + r10 * c11 + r20 * c21
            q[v, 4] += r00 * c02 + r10 * c12 + r20 * c22
            q[v, 5] += r01 * c02 + r11 * c12 + r21 * c22
            q[v, 6] += r00 * g0 + r10 * g1 + r20 * g2
            q[v, 7] += r01 * g0 + r11 * g1 + r21 * g2
            q[v, 8] += r02 * g0 + r12 * g1 + r22 * g2
            q[v, 9] += t0 * (g0 + b0) + t1 * (g1 + b1) + t2 * (g2 + b2) + posed_q[v, 9]
            q[v, 10] += posed_q[v, 10]
