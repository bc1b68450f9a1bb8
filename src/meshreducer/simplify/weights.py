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


@jit
def same_links(ids_a, w_a, ids_b, w_b):
    """Do two link lists name the same bones with the same weights (in the same order)?"""
    for j in range(ids_a.shape[0]):  # noqa: SIM110 - numba compiles no all() of a generator
        if ids_a[j] != ids_b[j] or w_a[j] != w_b[j]:
            return False
    return True


@jit
def blend_coefficients(ids_v, w_v, ids_a, w_a, ids_b, w_b, t, buf):
    """Per entry j of a's links then b's: how much the weight of its bone changes when a vertex skinned
    by (ids_v, w_v) (a or b) takes blend_links(a, b, t), in buf[j], and its weight before, in
    buf[2 K + j] (both 0 for a bone listed before; buf holds at least 4 K). blend_links' ranking:
    heaviest first, the first listed winning a tie."""
    k = ids_a.shape[0]
    merged = buf[2 * k : 4 * k]
    for j in range(2 * k):
        bone = ids_a[j] if j < k else ids_b[j - k]
        w = (w_a[j] * (1.0 - t)) if j < k else (w_b[j - k] * t)
        merged[j] = 0.0
        if w <= 0.0:
            continue
        first = True  # the first positive entry of its bone stands for it
        for i in range(j):
            if (ids_a[i] if i < k else ids_b[i - k]) == bone and merged[i] > 0.0:
                first = False
                break
        if first:
            merged[j] = _merged_weight(bone, ids_a, w_a, ids_b, w_b, t)
    total = 0.0
    for j in range(2 * k):
        buf[j] = 0.0
        if merged[j] <= 0.0:
            continue
        ahead = 0
        for i in range(2 * k):
            if merged[i] > merged[j] or (merged[i] == merged[j] and i < j):
                ahead += 1
        if ahead < k:
            buf[j] = merged[j]
            total += merged[j]
    own = 0.0
    for i in range(k):
        own += max(w_v[i], 0.0)
    for j in range(2 * k):
        bone = ids_a[j] if j < k else ids_b[j - k]
        listed = False
        for i in range(j):
            if (ids_a[i] if i < k else ids_b[i - k]) == bone:
                listed = True
                break
        if listed:
            buf[j] = 0.0
            merged[j] = 0.0
            continue
        new = 0.0
        for i in range(j, 2 * k):  # the bone's weight sits at its first positive entry
            if (ids_a[i] if i < k else ids_b[i - k]) == bone and buf[i] > 0.0:
                new = buf[i] / total if total > 0.0 else 0.0
                if i != j:
                    buf[i] = 0.0
                break
        old = 0.0
        for i in range(k):
            if ids_v[i] == bone and w_v[i] > 0.0:
                old += w_v[i]
        if own > 0.0:
            old /= own
        elif bone == ids_v[0]:
            old = 1.0  # no weight at all: the first link's bone, as skinning does
        buf[j] = new - old
        merged[j] = old


@jit
def skin_shift(rows, p, ids_a, ids_b, buf, x, y, z):
    """Where a vertex at bind position (x, y, z) goes in pose p when its bones' weights change by
    blend_coefficients' buf (entries of a's links then b's), as a displacement in its own bind space
    (the posed one turned back by its old skin's rotation); rows (P, B, 12): each pose's bone skinning
    matrices, top three rows."""
    k = ids_a.shape[0]
    dx = dy = dz = 0.0
    r0 = r1 = r2 = r3 = r4 = r5 = r6 = r7 = r8 = 0.0
    for j in range(2 * k):
        c = buf[j]
        old = buf[2 * k + j]
        if c == 0.0 and old == 0.0:
            continue
        m = rows[p, ids_a[j] if j < k else ids_b[j - k]]
        dx += c * (m[0] * x + m[1] * y + m[2] * z + m[3])
        dy += c * (m[4] * x + m[5] * y + m[6] * z + m[7])
        dz += c * (m[8] * x + m[9] * y + m[10] * z + m[11])
        r0 += old * m[0]
        r1 += old * m[1]
        r2 += old * m[2]
        r3 += old * m[4]
        r4 += old * m[5]
        r5 += old * m[6]
        r6 += old * m[8]
        r7 += old * m[9]
        r8 += old * m[10]
    # the transpose of the old blended rotation takes the shift back to bind space
    return (r0 * dx + r3 * dy + r6 * dz, r1 * dx + r4 * dy + r7 * dz, r2 * dx + r5 * dy + r8 * dz)
