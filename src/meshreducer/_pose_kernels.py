"""Pose evaluation kernel: animation frames in, world and skinning matrices out, for a batch of times.

The same arithmetic as the vectorised functions of `meshreducer.anim` (which stay the reference, and the
tests compare the two), fused into one pass per (time, bone) so a batch of 800 frames costs about a
millisecond instead of the tens that numpy's many small (4, 4) products take.

Per time t and bone b (bones in topological order, so a parent's world matrix is ready before its child's):
- translation (and scale) = lerp of keys i0 and i1 by frac;
- rotation = slerp (shorter arc) of the keys' quaternions (stored, or qz·qy·qx of Euler keys), or for
  the per-axis Euler rule the quaternion of each angle moved by frac x its signed shortest difference;
- local = [R(q) · diag(scale) | translation]; world = world[parent] · local;
  skin = world · reference_inverse[b].
Matrices are written as (4, 4) with the last row 0 0 0 1.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit

_SLERP_LINEAR_DOT = 0.9995  # as anim.slerp: below this angle lerp is exact enough and sin() is not
_TWO_PI = 2.0 * math.pi


@jit(inline="always")
def _quaternion_of_euler(rx, ry, rz):
    """qz ⊗ qy ⊗ qx, the rotation Rz(rz) · Ry(ry) · Rx(rx), as (w, x, y, z)."""
    cx, sx = math.cos(0.5 * rx), math.sin(0.5 * rx)
    cy, sy = math.cos(0.5 * ry), math.sin(0.5 * ry)
    cz, sz = math.cos(0.5 * rz), math.sin(0.5 * rz)
    return (
        cz * cy * cx + sz * sy * sx,
        cz * cy * sx - sz * sy * cx,
        cz * sy * cx + sz * cy * sx,
        sz * cy * cx - cz * sy * sx,
    )


@jit(inline="always")
def _shortest(a0, a1):
    d = (a1 - a0 + math.pi) % _TWO_PI  # Python's % is a floor modulo: the result is in [0, 2 pi)
    return d - math.pi


@jit(inline="always")
def _key_quaternion(rotations, f, b):
    """Bone b's rotation at key f as (w, x, y, z): stored quaternion keys, or of Euler keys."""
    if rotations.shape[2] == 4:
        return rotations[f, b, 0], rotations[f, b, 1], rotations[f, b, 2], rotations[f, b, 3]
    return _quaternion_of_euler(rotations[f, b, 0], rotations[f, b, 1], rotations[f, b, 2])


@jit(inline="always")
def _rotation(rotations, f0, f1, b, frac, euler):
    """Unit quaternion of bone b between keys f0 and f1 (`euler`: the per-axis rule, Euler keys only)."""
    if euler and rotations.shape[2] == 3:
        r0x, r0y, r0z = rotations[f0, b, 0], rotations[f0, b, 1], rotations[f0, b, 2]
        return _quaternion_of_euler(
            r0x + _shortest(r0x, rotations[f1, b, 0]) * frac,
            r0y + _shortest(r0y, rotations[f1, b, 1]) * frac,
            r0z + _shortest(r0z, rotations[f1, b, 2]) * frac,
        )
    aw, ax, ay, az = _key_quaternion(rotations, f0, b)
    if frac == 0.0:
        return aw, ax, ay, az
    bw, bx, by, bz = _key_quaternion(rotations, f1, b)
    dot = aw * bw + ax * bx + ay * by + az * bz
    if dot < 0.0:  # q and -q are one rotation: take the one on the shorter arc
        bw, bx, by, bz, dot = -bw, -bx, -by, -bz, -dot
    dot = min(dot, 1.0)
    if dot > _SLERP_LINEAR_DOT:
        w0, w1 = 1.0 - frac, frac
    else:
        theta = math.acos(dot)
        sin_theta = math.sin(theta)
        w0 = math.sin((1.0 - frac) * theta) / sin_theta
        w1 = math.sin(frac * theta) / sin_theta
    qw, qx, qy, qz = w0 * aw + w1 * bw, w0 * ax + w1 * bx, w0 * ay + w1 * by, w0 * az + w1 * bz
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return qw / norm, qx / norm, qy / norm, qz / norm


@jit(inline="always")
def _compose(a, b, out):
    """out = a · b for affine (4, 4) matrices (last rows 0 0 0 1); out may not alias a or b."""
    for r in range(3):
        a0, a1, a2 = a[r, 0], a[r, 1], a[r, 2]
        for c in range(4):
            out[r, c] = a0 * b[0, c] + a1 * b[1, c] + a2 * b[2, c]
        out[r, 3] += a[r, 3]
    out[3, 0] = out[3, 1] = out[3, 2] = 0.0
    out[3, 3] = 1.0


@jit(error_model="numpy")
def pose_frames(keys, sampling, euler, order, parents, reference_inverse, world, skin):
    """Fill world and skin (T, B, 4, 4) for T times given as key pairs and fractions.

    keys = (translations (F, B, 3), rotations (F, B, 3 or 4), scales (F, B, 3), or (0, 0, 3) for none);
    sampling = (i0, i1, frac), each (T,); order: bones parents-first; reference_inverse: (B, 4, 4).
    """
    translations, rotations, scales = keys
    i0, i1, frac = sampling
    scaled = scales.shape[0] > 0
    local = np.empty((4, 4))
    for t in range(i0.shape[0]):
        f0, f1, w = i0[t], i1[t], frac[t]
        for ob in range(order.shape[0]):
            b = order[ob]
            qw, qx, qy, qz = _rotation(rotations, f0, f1, b, w, euler)
            local[0, 0] = 1.0 - 2.0 * (qy * qy + qz * qz)
            local[0, 1] = 2.0 * (qx * qy - qw * qz)
            local[0, 2] = 2.0 * (qx * qz + qw * qy)
            local[1, 0] = 2.0 * (qx * qy + qw * qz)
            local[1, 1] = 1.0 - 2.0 * (qx * qx + qz * qz)
            local[1, 2] = 2.0 * (qy * qz - qw * qx)
            local[2, 0] = 2.0 * (qx * qz - qw * qy)
            local[2, 1] = 2.0 * (qy * qz + qw * qx)
            local[2, 2] = 1.0 - 2.0 * (qx * qx + qy * qy)
            if scaled:
                for c in range(3):
                    s = scales[f0, b, c] * (1.0 - w) + scales[f1, b, c] * w
                    for r in range(3):
                        local[r, c] *= s
            for c in range(3):
                local[c, 3] = translations[f0, b, c] * (1.0 - w) + translations[f1, b, c] * w
            local[3, 0] = local[3, 1] = local[3, 2] = 0.0
            local[3, 3] = 1.0
            p = parents[b]
            if p < 0:
                # element by element: an array assignment makes numba compile its shape-mismatch
                # message too, which took 3.7 s of the demo's first run
                for r in range(4):
                    for c in range(4):
                        world[t, b, r, c] = local[r, c]
            else:
                _compose(world[t, p], local, world[t, b])
            _compose(world[t, b], reference_inverse[b], skin[t, b])
