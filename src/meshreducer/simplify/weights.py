"""Skin links of a vertex made from two: the rule both simplification methods share.

A vertex placed at t along the edge a->b takes (1 - t) of a's links and t of b's, bones listed twice
merged; the K heaviest are kept (K = the input's influences: 1 for GoldSrc, up to 3 for Source) and
rescaled to sum to 1, so bone ids stay ones the input used.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit


@jit
def blend_links(ids_a, w_a, ids_b, w_b, t, out_ids, out_w):
    """Write the blend of links (ids_a, w_a) and (ids_b, w_b) at t into out_ids/out_w (length K)."""
    k = out_ids.shape[0]
    n = ids_a.shape[0] + ids_b.shape[0]
    ids = np.empty(n, dtype=np.int64)
    ws = np.zeros(n, dtype=np.float64)
    m = 0
    for side in range(2):
        src_ids = ids_a if side == 0 else ids_b
        src_w = w_a if side == 0 else w_b
        scale = (1.0 - t) if side == 0 else t
        for j in range(src_ids.shape[0]):
            w = src_w[j] * scale
            if w <= 0.0:
                continue
            bone = src_ids[j]
            found = -1
            for q in range(m):
                if ids[q] == bone:
                    found = q
                    break
            if found >= 0:
                ws[found] += w
            else:
                ids[m] = bone
                ws[m] = w
                m += 1
    if m == 0:  # both ends had no weight (cannot happen for valid input): keep a's first bone
        ids[0] = ids_a[0]
        ws[0] = 1.0
        m = 1
    total = 0.0
    for slot in range(k):
        best = -1
        for q in range(m):
            if ws[q] > 0.0 and (best < 0 or ws[q] > ws[best]):
                best = q
        if best < 0:
            out_ids[slot] = 0
            out_w[slot] = 0.0
        else:
            out_ids[slot] = ids[best]
            out_w[slot] = ws[best]
            total += ws[best]
            ws[best] = -1.0
    for slot in range(k):
        out_w[slot] /= total
