"""Skin links of a vertex made from two: the rule both simplification methods share.

A vertex placed at t along the edge a->b takes (1 - t) of a's links and t of b's, bones listed twice
merged; the K heaviest are kept (K = the input's influences: 1 for GoldSrc, up to 3 for Source) and
rescaled to sum to 1, so bone ids stay ones the input used.
"""

from __future__ import annotations

from .._jit import jit


@jit
def _merged_weight(bone, ids_a, w_a, ids_b, w_b, t):
    """The weight of `bone` in the blend: its entries in a scaled by 1 - t, in b by t, summed."""
    total = 0.0
    for side in range(2):
        src_ids = ids_a if side == 0 else ids_b
        src_w = w_a if side == 0 else w_b
        scale = (1.0 - t) if side == 0 else t
        for j in range(src_ids.shape[0]):
            w = src_w[j] * scale
            if w > 0.0 and src_ids[j] == bone:
                total += w
    return total


@jit
def blend_links(ids_a, w_a, ids_b, w_b, t, out_ids, out_w):
    """Write the blend of links (ids_a, w_a) and (ids_b, w_b) at t into out_ids/out_w (length K).

    Allocates nothing (the collapse loops that call it run without numba's reference counting): the K
    heaviest bones are picked by K scans of the (few) entries, the first listed winning a tie."""
    k = out_ids.shape[0]
    total = 0.0
    chosen = 0
    for slot in range(k):
        best = -1
        best_w = 0.0
        for side in range(2):
            src_ids = ids_a if side == 0 else ids_b
            src_w = w_a if side == 0 else w_b
            scale = (1.0 - t) if side == 0 else t
            for j in range(src_ids.shape[0]):
                bone = src_ids[j]
                if src_w[j] * scale <= 0.0:
                    continue
                taken = False
                for c in range(chosen):
                    if out_ids[c] == bone:
                        taken = True
                        break
                if taken:
                    continue
                w = _merged_weight(bone, ids_a, w_a, ids_b, w_b, t)
                if w > best_w:
                    best = bone
                    best_w = w
        if best < 0:
            out_ids[slot] = 0
            out_w[slot] = 0.0
        else:
            out_ids[slot] = best
            out_w[slot] = best_w
            total += best_w
            chosen += 1
    if chosen == 0:  # both ends had no weight (cannot happen for valid input): keep a's first bone
        out_ids[0] = ids_a[0]
        out_w[0] = 1.0
        total = 1.0
    for slot in range(k):
        out_w[slot] /= total
