"""The glTF reader's loops over animation keys, the node tree and the bind pose, as numba kernels.

In numpy they cost one call per track (a strided copy with a cast, 105 of them for the goblin), per
level of the node tree or per step of a batched decomposition, and temporary arrays whose fresh pages
cost more than the arithmetic; here each is one pass that allocates nothing. Measured on the goblin
(2-core machine under load, 2026-12-17): the key copy 1.5 -> 0.35 ms and the normalisation with the
hemisphere rule 1.1 -> 0.16 ms against numpy; the bind pose of its 35 bones (`bind_locals`) 7 us
against 173 us for the batched solve and SVD it replaces (best of 15 x 100 calls each). The key
checks (finite, unit length, scales of 1) are made on the way, so no pass over the keys of their own
follows; the rotations are copied and normalised in one pass, as fast as the two passes it replaces
when the memory is warm (0.27 against 0.28 ms), and one pass fewer over memory just written when not.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit

COPY = 0  # float32 (x, y, z) tracks copied as they are
ROTATIONS = 1  # (x, y, z, w) quaternion tracks copied as (w, x, y, z), normalised (`normalise_keys`)
UNIT = 2  # (x, y, z) tracks only looked at: are they all 1 (scales that need not be stored)?


@jit(inline="always")
def _unit_inverse(w, x, y, z, pw, px, py, pz, chained):
    """1 / the length of quaternion (w, x, y, z), negated where (`chained`) it lies on the other
    hemisphere from the key before, (pw, px, py, pz); 0 where it has no length (0, NaN, inf). The one
    rule of every kernel here that makes rotation keys unit and continuous (1 / -n is -(1 / n)
    exactly: the sign can follow)."""
    n = np.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 0.0 and n < np.inf):
        return 0.0
    inverse = 1.0 / n
    if chained and w * pw + x * px + y * py + z * pz < 0.0:
        inverse = -inverse
    return inverse


@jit
def scatter_tracks(words, starts, strides, bones, mode, tolerance, out):
    """out[k, bones[i], :] = key k of float32 track i, cast to float64: track i's key k starts at
    words[starts[i] + k * strides[i]] (`words`: the buffer read as float32); `mode` says how (COPY,
    ROTATIONS, UNIT above).

    Returns -1 when every key is good, else the flat index (key x B + bone) of a key that is not
    finite (COPY), has no length (ROTATIONS) or is not 1 within `tolerance` (UNIT): the checks cost no
    pass over `out` of their own."""
    f = out.shape[0]
    nb = out.shape[1]
    m = starts.shape[0]
    if mode == ROTATIONS:
        # key by key, track by track inside: the hemisphere rule chains each key of a track to the one
        # before (a square root and a division away), and the other tracks' keys fill that wait
        for k in range(f):
            for i in range(m):
                b = bones[i]
                base = starts[i] + k * strides[i]
                x = np.float64(words[base])
                y = np.float64(words[base + 1])
                z = np.float64(words[base + 2])
                w = np.float64(words[base + 3])
                inverse = _unit_inverse(
                    w, x, y, z, out[k - 1, b, 0], out[k - 1, b, 1], out[k - 1, b, 2], out[k - 1, b, 3], k > 0
                )
                if inverse == 0.0:
                    return k * nb + b
                out[k, b, 0] = w * inverse
                out[k, b, 1] = x * inverse
                out[k, b, 2] = y * inverse
                out[k, b, 3] = z * inverse
        return -1
    high = 1.0 + tolerance  # (as _gltfanim._near_one compares)
    low = 1.0 - tolerance
    for i in range(m):  # track by track: each reads one run of the buffer
        b = bones[i]
        start = starts[i]
        stride = strides[i]
        if mode == UNIT and stride == 3:
            # a packed track's keys are one run of 3 f words, counted without a branch, which the
            # compiler makes vector compares of: the goblin's 35 scale tracks in 0.013 ms against 0.09
            # key by key (best of 500 calls, JIT). A track that fails is gone over key by key below,
            # for the key to name.
            run = words[start : start + 3 * f]
            good = 0
            for j in range(run.shape[0]):
                v = np.float64(run[j])
                good += (v <= high) & (v >= low)
            if good == 3 * f:
                continue
        for k in range(f):
            base = start + k * stride
            x = np.float64(words[base])
            y = np.float64(words[base + 1])
            z = np.float64(words[base + 2])
            if mode == UNIT:
                if not (x <= high and y <= high and z <= high and x >= low and y >= low and z >= low):
                    return k * nb + b
                continue
            total = x + y + z
            if total - total != 0.0:  # a NaN or inf among them makes the sum NaN or inf (NaN != 0)
                return k * nb + b
            out[k, b, 0] = x
            out[k, b, 1] = y
            out[k, b, 2] = z
    return -1


@jit
def normalise_keys(q):
    """Quaternion keys (F, B, 4) scaled to length 1 and each flipped onto the hemisphere of the key
    before (q and -q are one rotation; interpolating between opposite keys takes the long way round).
    Returns the flat index (key x B + bone) of the first key with no length (0, NaN, inf), else -1."""
    f = q.shape[0]
    b = q.shape[1]
    for k in range(f):  # key by key: the reads and writes go along a row
        for j in range(b):
            w = q[k, j, 0]
            x = q[k, j, 1]
            y = q[k, j, 2]
            z = q[k, j, 3]
            inverse = _unit_inverse(
                w, x, y, z, q[k - 1, j, 0], q[k - 1, j, 1], q[k - 1, j, 2], q[k - 1, j, 3], k > 0
            )
            if inverse == 0.0:
                return k * b + j
            q[k, j, 0] = w * inverse
            q[k, j, 1] = x * inverse
            q[k, j, 2] = y * inverse
            q[k, j, 3] = z * inverse
    return -1


@jit
def bone_major_keys(values, rotations, out):
    """out[b, k] = key k of bone b of (F, B, c) float64 `values`, as float32: the writer's tracks, each
    one contiguous run. With `rotations`, (w, x, y, z) keys become glTF's (x, y, z, w), of length 1, each
    on the hemisphere of the key before as written.

    Returns -1, else the flat index (key x B + bone) of a key that is not finite or (rotations) has no
    length. One pass, no temporaries: the numpy steps it replaced (a transpose, a cast, a norm, the
    hemisphere's products) each touched fresh memory, 3.4 ms of the goblin's 28,000 rotation keys."""
    f = values.shape[0]
    nb = values.shape[1]
    c = values.shape[2]
    for b in range(nb):  # bone by bone: the writes go along a track
        pw = 0.0
        px = 0.0
        py = 0.0
        pz = 0.0
        for k in range(f):
            if not rotations:
                for j in range(c):
                    v = values[k, b, j]
                    if v - v != 0.0:  # NaN or inf
                        return k * nb + b
                    out[b, k, j] = v
                continue
            w = values[k, b, 0]
            x = values[k, b, 1]
            y = values[k, b, 2]
            z = values[k, b, 3]
            inverse = _unit_inverse(w, x, y, z, pw, px, py, pz, k > 0)
            if inverse == 0.0:
                return k * nb + b
            pw = w * inverse
            px = x * inverse
            py = y * inverse
            pz = z * inverse
            out[b, k, 0] = px
            out[b, k, 1] = py
            out[b, k, 2] = pz
            out[b, k, 3] = pw
    return -1


@jit
def node_matrices(t, q, s, given, order, parents, local, world):
    """Every node's rest local matrix T · R · S (t (N, 3), q (N, 4) (w, x, y, z), s (N, 3)) and world
    matrix (parent world · local), nodes taken in `order` (every parent before its children); where
    `given`, `local` already holds the file's own matrix. One pass instead of some twenty numpy calls
    for the matrices (`rotations.quaternion_to_matrix`, whose arithmetic this repeats in its order)
    and a batched product per level of the tree."""
    for i in order:
        if not given[i]:
            w = q[i, 0]
            x = q[i, 1]
            y = q[i, 2]
            z = q[i, 3]
            n = np.sqrt(w * w + x * x + y * y + z * z)  # (normalised again, as quaternion_to_matrix does)
            w = w / n
            x = x / n
            y = y / n
            z = z / n
            local[i, 0, 0] = (1 - 2 * (y * y + z * z)) * s[i, 0]
            local[i, 0, 1] = (2 * (x * y - w * z)) * s[i, 1]
            local[i, 0, 2] = (2 * (x * z + w * y)) * s[i, 2]
            local[i, 1, 0] = (2 * (x * y + w * z)) * s[i, 0]
            local[i, 1, 1] = (1 - 2 * (x * x + z * z)) * s[i, 1]
            local[i, 1, 2] = (2 * (y * z - w * x)) * s[i, 2]
            local[i, 2, 0] = (2 * (x * z - w * y)) * s[i, 0]
            local[i, 2, 1] = (2 * (y * z + w * x)) * s[i, 1]
            local[i, 2, 2] = (1 - 2 * (x * x + y * y)) * s[i, 2]
            for r in range(3):
                local[i, r, 3] = t[i, r]
                local[i, 3, r] = 0.0
            local[i, 3, 3] = 1.0
        p = parents[i]
        if p < 0:
            world[i] = local[i]
            continue
        for r in range(4):
            for c in range(4):
                world[i, r, c] = (
                    world[p, r, 0] * local[i, 0, c]
                    + world[p, r, 1] * local[i, 1, c]
                    + world[p, r, 2] * local[i, 2, c]
                    + world[p, r, 3] * local[i, 3, c]
                )


SINGULAR = 1  # bind_locals: the bone's parent bind matrix is singular
NEEDS_SVD = 2  # bind_locals: too far from rotation x scale for the Newton-Schulz steps
SHEARED = 4  # bind_locals: T · R · S does not rebuild the local matrix


@jit
def _inverse3(m, out):
    """out[:3, :3] = the inverse of m's 3x3 part, by cofactors; returns its determinant (out is left
    as it was when that is 0; the caller judges how near singular is too near)."""
    c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
    if det == 0.0:
        return det
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) / det
    out[1, 1] = (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) / det
    out[2, 1] = (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) / det
    out[0, 2] = (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) / det
    out[1, 2] = (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) / det
    out[2, 2] = (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) / det
    return det


@jit
def bind_locals(parents, world, steps, converged, reach, shear, translations, rotations, scales, flags):
    """Each bone's local bind matrix inverse(parent's world) · world (world (B, 4, 4) affine, roots:
    world itself) as translation, rotation matrix and scales, as `_gltfnodes.decompose` makes them:
    scales the column lengths (the first negative for a mirror), the rotation the polar factor by at
    most `steps` Newton-Schulz steps (`_gltfnodes.nearest_rotation`, with its `converged` and `reach`).
    `flags` says where the caller must step in (SINGULAR, NEEDS_SVD) or warn (SHEARED). One pass
    instead of some forty numpy calls (a batched inverse, product, SVD-free polar factor and checks)."""
    b = parents.shape[0]
    local = np.empty((4, 4))
    a = np.empty((3, 3))
    r = np.empty((3, 3))
    gram = np.empty((3, 3))
    step = np.empty((3, 3))
    inv = np.empty((3, 3))
    for k in range(b):
        flags[k] = 0
        p = parents[k]
        if p < 0:
            local[:, :] = world[k]
        else:
            m = world[p]
            # inverse of the affine parent: the 3x3 part by cofactors, then -inverse · translation
            if not abs(_inverse3(m, inv)) > 1e-300:
                flags[k] = SINGULAR
                continue
            w = world[k]
            for i in range(3):
                for j in range(4):
                    v = inv[i, 0] * w[0, j] + inv[i, 1] * w[1, j] + inv[i, 2] * w[2, j]
                    if j == 3:
                        v -= inv[i, 0] * m[0, 3] + inv[i, 1] * m[1, 3] + inv[i, 2] * m[2, 3]
                    local[i, j] = v
            local[3, 0] = 0.0
            local[3, 1] = 0.0
            local[3, 2] = 0.0
            local[3, 3] = 1.0
        # scales: column lengths, the first negative for a mirror
        d = (
            local[0, 0] * (local[1, 1] * local[2, 2] - local[1, 2] * local[2, 1])
            - local[0, 1] * (local[1, 0] * local[2, 2] - local[1, 2] * local[2, 0])
            + local[0, 2] * (local[1, 0] * local[2, 1] - local[1, 1] * local[2, 0])
        )
        size = 1e-300
        for j in range(3):
            s = np.sqrt(local[0, j] * local[0, j] + local[1, j] * local[1, j] + local[2, j] * local[2, j])
            if j == 0 and d < 0.0:
                s = -s
            scales[k, j] = s
            safe = 1.0 if s == 0.0 else s
            for i in range(3):
                a[i, j] = local[i, j] / safe
                size = max(size, abs(local[i, j]))
            translations[k, j] = local[j, 3]
        r[:, :] = a
        done = False
        for _ in range(steps):  # Newton-Schulz: R <- R (3 I - RᵀR) / 2
            error = 0.0
            for i in range(3):
                for j in range(3):
                    g = r[0, i] * r[0, j] + r[1, i] * r[1, j] + r[2, i] * r[2, j]
                    gram[i, j] = g
                    error = max(error, abs(g - (1.0 if i == j else 0.0)))
            if error <= converged:
                done = True
                break
            if not error <= reach:
                break
            for i in range(3):
                for j in range(3):
                    step[i, j] = (1.5 if i == j else 0.0) - 0.5 * gram[i, j]
            for i in range(3):
                x0 = r[i, 0]
                x1 = r[i, 1]
                x2 = r[i, 2]
                for j in range(3):
                    r[i, j] = x0 * step[0, j] + x1 * step[1, j] + x2 * step[2, j]
        if not done:
            flags[k] = NEEDS_SVD
            continue
        worst = 0.0
        for i in range(3):
            for j in range(3):
                rotations[k, i, j] = r[i, j]
                worst = max(worst, abs(r[i, j] * scales[k, j] - local[i, j]))
        if worst > shear * size:
            flags[k] = SHEARED


@jit
def invert_binds(ibm, bind):
    """bind[j] = inverse of the affine ibm[j] (J, 4, 4) (its last row taken as 0 0 0 1): the 3x3 part
    by cofactors, the translation -inverse · t. Returns the first j whose 3x3 part is singular
    (|det| <= 1e-12 max|a|³), else -1. One pass instead of a batched determinant, inverse and checks."""
    for j in range(ibm.shape[0]):
        m = ibm[j]
        out = bind[j]
        det = _inverse3(m, out)
        size = 0.0
        for r in range(3):
            for c in range(3):
                size = max(size, abs(m[r, c]))
        if not abs(det) > 1e-12 * size**3:
            return j
        for r in range(3):
            out[r, 3] = -(out[r, 0] * m[0, 3] + out[r, 1] * m[1, 3] + out[r, 2] * m[2, 3])
            out[3, r] = 0.0
        out[3, 3] = 1.0
    return -1


@jit
def grid_fit(times, h):
    """How increasing key `times` fit the grid of step `h`: (largest |t - n h| with n = round(t / h),
    whether the n all differ, the last n). One pass instead of a dozen numpy calls."""
    worst = 0.0
    distinct = True
    previous = 0.0
    n = 0.0
    for k in range(times.shape[0]):
        n = np.rint(times[k] / h)
        worst = max(worst, abs(times[k] - n * h))
        if k > 0 and n == previous:
            distinct = False
        previous = n
    return worst, distinct, n


@jit
def on_frames(times, fps, eps):
    """Whether key k is at k / fps for every k, to `eps` of its time (plus 1e-12 s)."""
    for k in range(times.shape[0]):  # noqa: SIM110 (a loop: numba does not take all() of a generator)
        if not abs(times[k] - k / fps) <= eps * times[k] + 1e-12:
            return False
    return True
