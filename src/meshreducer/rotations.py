"""Rotations as plain numpy arrays: Euler angles in the SMD order, quaternions and matrices.

Euler angles (..., 3) are (rx, ry, rz) radians for the matrix Rz(rz) · Ry(ry) · Rx(rx) (studiomdl's and
Blender Source Tools' order); quaternions (..., 4) are (w, x, y, z). Every function is vectorised over
leading axes. The model (`Animation.quaternions`) and `meshreducer.anim` both use these; nothing here
knows a model.
"""

from __future__ import annotations

import numpy as np


def euler_to_matrix(rotations: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) = Rz(rz) · Ry(ry) · Rx(rx) of Euler angles (..., 3) = (rx, ry, rz)."""
    r = np.asarray(rotations, dtype=np.float64)
    cx, cy, cz = np.cos(r[..., 0]), np.cos(r[..., 1]), np.cos(r[..., 2])
    sx, sy, sz = np.sin(r[..., 0]), np.sin(r[..., 1]), np.sin(r[..., 2])
    m = np.empty((*r.shape[:-1], 3, 3))
    m[..., 0, 0] = cy * cz
    m[..., 0, 1] = sx * sy * cz - cx * sz
    m[..., 0, 2] = cx * sy * cz + sx * sz
    m[..., 1, 0] = cy * sz
    m[..., 1, 1] = sx * sy * sz + cx * cz
    m[..., 1, 2] = cx * sy * sz - sx * cz
    m[..., 2, 0] = -sy
    m[..., 2, 1] = sx * cy
    m[..., 2, 2] = cx * cy
    return m


def matrix_to_euler(matrices: np.ndarray) -> np.ndarray:
    """Euler angles (..., 3) = (rx, ry, rz) of rotation matrices (..., 3, 3); ry in [-pi/2, pi/2].

    At gimbal lock (ry = ±pi/2) only rx - rz (or rx + rz) is defined; rz is then set to 0.
    """
    m = np.asarray(matrices, dtype=np.float64)
    cy = np.hypot(m[..., 0, 0], m[..., 1, 0])
    locked = cy < 1e-9
    ry = np.arctan2(-m[..., 2, 0], cy)
    rx = np.where(locked, np.arctan2(-m[..., 1, 2], m[..., 1, 1]), np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    rz = np.where(locked, 0.0, np.arctan2(m[..., 1, 0], m[..., 0, 0]))
    return np.stack([rx, ry, rz], axis=-1)


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (..., 4) quaternions: the rotation b, then a."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def euler_to_quaternion(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of Euler angles (..., 3): qz ⊗ qy ⊗ qx, the same rotation as `euler_to_matrix`."""
    half = 0.5 * np.asarray(rotations, dtype=np.float64)
    c, s = np.cos(half), np.sin(half)
    zero = np.zeros_like(c[..., 0])
    qx = np.stack([c[..., 0], s[..., 0], zero, zero], axis=-1)
    qy = np.stack([c[..., 1], zero, s[..., 1], zero], axis=-1)
    qz = np.stack([c[..., 2], zero, zero, s[..., 2]], axis=-1)
    return quaternion_multiply(qz, quaternion_multiply(qy, qx))


def quaternion_to_matrix(quaternions: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4); they are normalised first."""
    q = np.asarray(quaternions, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.empty((*q.shape[:-1], 3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def quaternion_to_euler(quaternions: np.ndarray) -> np.ndarray:
    """Euler angles (..., 3) = (rx, ry, rz) of quaternions (..., 4) (see `matrix_to_euler`)."""
    return matrix_to_euler(quaternion_to_matrix(quaternions))


def matrix_to_quaternion(matrices: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), w >= 0, of rotation matrices (..., 3, 3).

    Shepperd's method: of the four ways to recover (w, x, y, z), the one that divides by the largest
    component is taken, so no precision is lost near 180-degree turns.
    """
    m = np.asarray(matrices, dtype=np.float64)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # candidate k: 4 x (component k) x (w, x, y, z); candidate k's own component is its square root
    candidates = np.stack(
        [
            np.stack([1.0 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], axis=-1),
            np.stack([m21 - m12, 1.0 + m00 - m11 - m22, m01 + m10, m02 + m20], axis=-1),
            np.stack([m02 - m20, m01 + m10, 1.0 - m00 + m11 - m22, m12 + m21], axis=-1),
            np.stack([m10 - m01, m02 + m20, m12 + m21, 1.0 - m00 - m11 + m22], axis=-1),
        ],
        axis=-2,
    )
    diagonal = np.diagonal(candidates, axis1=-2, axis2=-1)  # 4 x component k squared, per candidate
    k = np.argmax(diagonal, axis=-1)
    q = np.take_along_axis(candidates, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def continuous_hemisphere(quaternions: np.ndarray, axis: int = 0) -> np.ndarray:
    """Quaternions with signs flipped so that each key has a non-negative dot product with the one
    before it along `axis`: q and -q are one rotation, but a linear or slerp interpolation between keys
    on opposite hemispheres takes the long way round (glTF clients interpolate as stored)."""
    q = np.moveaxis(np.array(quaternions, dtype=np.float64), axis, 0)
    if len(q) > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        # a flip at key k flips every later key too: the sign is the running parity of the flips
        sign = np.cumprod(np.where(dots < 0.0, -1.0, 1.0), axis=0)
        q[1:] *= sign[..., None]
    return np.moveaxis(q, 0, axis)
