"""Skeletal animation: poses at any time, interpolation between frames, linear blend skinning.

Conventions (studiomdl's and Blender Source Tools', see ``../shared/corpus/README.md``):
- bone local matrix = T(x, y, z) · Rz(rz) · Ry(ry) · Rx(rx), radians; world = parent world · local;
- skinning matrix of bone i at time t = world_i(t) · inverse(world_i(reference pose));
- frame = time x fps; an animation lasts (frames - 1) / fps seconds (the engine's frame = cycle x (frames - 1));
  looping wraps times outside [0, duration], clamping holds the first or last frame;
- between two frames translations are interpolated linearly and rotations by quaternion slerp along the
  shorter arc; ``interpolation="euler"`` is the original 2017 program's rule instead: each Euler angle
  moves separately by its signed shortest difference (which twists joints when two axes change together).

Quaternions are (w, x, y, z) arrays. Every function is vectorised over leading axes: one frame is (B, ...)
and a batch of frames (T, B, ...). Poses and skinning for models run in numba kernels
(`meshreducer._pose_kernels`, `meshreducer._skin_kernels`); the numpy functions here are the same
arithmetic as plain arrays, usable on their own, and the reference the kernels are tested against.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Literal

import numpy as np

from . import _pose_kernels as pose_kernels
from . import _skin_kernels as kernels
from .errors import SkeletonMismatchError
from .model import Animation, Model, Skeleton, attach_animation, bone_depths

Interpolation = Literal["slerp", "euler"]
INTERPOLATIONS = ("slerp", "euler")

# Below this angle between two quaternions slerp's sin(theta) loses precision; lerp is then exact enough.
_SLERP_LINEAR_DOT = 0.9995


# --- rotations ---------------------------------------------------------------------------------------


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


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical interpolation of unit quaternions (..., 4) along the shorter arc; t broadcasts over (...)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    # q and -q are the same rotation; the one nearer q0 gives the shorter arc.
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.minimum(np.abs(dot), 1.0)
    theta = np.arccos(dot)
    sin_theta = np.sin(theta)
    linear = dot > _SLERP_LINEAR_DOT
    safe_sin = np.where(linear, 1.0, sin_theta)
    w0 = np.where(linear, 1.0 - t, np.sin((1.0 - t) * theta) / safe_sin)
    w1 = np.where(linear, t, np.sin(t * theta) / safe_sin)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def shortest_angle(a0: np.ndarray, a1: np.ndarray) -> np.ndarray:
    """Signed difference a1 - a0 wrapped to [-pi, pi): the turn of least magnitude from a0 to a1."""
    return np.mod(np.asarray(a1) - np.asarray(a0) + np.pi, 2.0 * np.pi) - np.pi


def euler_lerp(r0: np.ndarray, r1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """The original program's rule: each angle of (..., 3) moves by t x its signed shortest difference."""
    t = np.asarray(t, dtype=np.float64)[..., None]
    return np.asarray(r0) + shortest_angle(r0, r1) * t


# --- bone matrices -----------------------------------------------------------------------------------


def local_matrices(translations: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Bone local matrices (..., B, 4, 4) = T(translation) · Rz · Ry · Rx from (..., B, 3) + (..., B, 3)."""
    return _affine(euler_to_matrix(rotations), translations)


def local_matrices_from_quaternions(translations: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
    """Bone local matrices (..., B, 4, 4) from translations (..., B, 3) and quaternions (..., B, 4)."""
    return _affine(quaternion_to_matrix(quaternions), translations)


def _affine(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    m = np.zeros((*rotation.shape[:-2], 4, 4))
    m[..., :3, :3] = rotation
    m[..., :3, 3] = translation
    m[..., 3, 3] = 1.0
    return m


def world_matrices(local: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """World matrices (..., B, 4, 4) = parent world · local, for any number of roots.

    Bones are taken one depth level at a time (all bones of a level at once): a topological order that
    needs no particular order of the bones in the file.
    """
    local = np.asarray(local, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    depth = bone_depths(parents)
    world = np.empty_like(local)
    roots = np.flatnonzero(depth == 0)
    world[..., roots, :, :] = local[..., roots, :, :]
    for d in range(1, int(depth.max(initial=0)) + 1):
        level = np.flatnonzero(depth == d)
        world[..., level, :, :] = world[..., parents[level], :, :] @ local[..., level, :, :]
    return world


def rigid_inverse(matrices: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4) [R t; 0 1]: [Rᵀ -Rᵀt; 0 1] (exact, no general inverse)."""
    m = np.asarray(matrices, dtype=np.float64)
    rt = np.swapaxes(m[..., :3, :3], -1, -2)
    return _affine(rt, -(rt @ m[..., :3, 3, None])[..., 0])


def skinning_matrices(world: np.ndarray, reference_world: np.ndarray) -> np.ndarray:
    """Skinning matrices (..., B, 4, 4) = world · inverse(reference world); reference_world is (B, 4, 4)."""
    return np.asarray(world) @ rigid_inverse(reference_world)


def reference_world(skeleton: Skeleton) -> np.ndarray:
    """World matrices (B, 4, 4) of a skeleton's reference pose."""
    return world_matrices(local_matrices(skeleton.translations, skeleton.rotations), skeleton.parents)


# --- sampling an animation ---------------------------------------------------------------------------


def frame_at(
    animation: Animation,
    time: float | np.ndarray | None = None,
    *,
    frame: float | np.ndarray | None = None,
    loop: bool = True,
) -> float | np.ndarray:
    """The (fractional) frame played at `time` seconds, or for a given `frame` number, in [0, frames - 1].

    Looping wraps values outside [0, frames - 1] modulo frames - 1 (so the last frame is still reachable
    and equals frame 0 of the next cycle); clamping holds the first or the last frame. A 1-frame
    animation is constant.
    """
    if (time is None) == (frame is None):
        raise TypeError("give exactly one of time (seconds) or frame (frame number)")
    f = np.asarray(
        frame if frame is not None else np.asarray(time, dtype=np.float64) * animation.fps, np.float64
    )
    if not np.all(np.isfinite(f)):
        raise ValueError("time and frame must be finite")
    last = float(max(animation.frame_count - 1, 0))
    if last == 0.0:
        f = np.zeros_like(f)
    elif loop:
        f = np.where((f < 0.0) | (f > last), np.mod(f, last), f)
    else:
        f = np.clip(f, 0.0, last)
    return float(f) if f.ndim == 0 else f


def _bracket(animation: Animation, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame indices i0, i1 = i0 + 1 (or i0 at a 1-frame animation) and fraction t of frames in [0, F-1]."""
    last = max(animation.frame_count - 1, 0)
    i0 = np.minimum(np.floor(frames).astype(np.int64), max(last - 1, 0))
    i1 = np.minimum(i0 + 1, last)
    return i0, i1, frames - i0


def sample_frame(
    animation: Animation,
    time: float | np.ndarray | None = None,
    *,
    frame: float | np.ndarray | None = None,
    loop: bool = True,
    interpolation: Interpolation = "slerp",
) -> tuple[np.ndarray, np.ndarray]:
    """Local pose at `time` seconds (or `frame`): translations (..., B, 3) and unit quaternions (..., B, 4).

    A scalar time gives (B, 3) + (B, 4); an array of T times gives (T, B, 3) + (T, B, 4).
    """
    t, rotation, _ = _sample(animation, frame_at(animation, time, frame=frame, loop=loop), interpolation)
    return t, rotation


def _sample(
    animation: Animation, frames: float | np.ndarray, interpolation: Interpolation
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translations, quaternions, fraction) at wrapped frames."""
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, not {interpolation!r}")
    if animation.frame_count == 0:
        raise ValueError(f"animation {animation.name!r} has no frames")
    i0, i1, frac = _bracket(animation, np.asarray(frames, dtype=np.float64))
    tr = animation.translations
    rot = animation.rotations
    w = frac[..., None, None]  # over bones and xyz
    translations = tr[i0] * (1.0 - w) + tr[i1] * w
    if interpolation == "slerp":
        q = slerp(
            euler_to_quaternion(rot[i0]),
            euler_to_quaternion(rot[i1]),
            np.broadcast_to(w[..., 0], rot[i0].shape[:-1]),
        )
    else:
        q = euler_to_quaternion(euler_lerp(rot[i0], rot[i1], np.broadcast_to(w[..., 0], rot[i0].shape[:-1])))
    return translations, q, frac


# --- models ------------------------------------------------------------------------------------------


def _skeleton_of(model: Model) -> Skeleton:
    if model.skeleton is None:
        raise SkeletonMismatchError("the model has no skeleton to animate", model.source)
    return model.skeleton


def _attached(animation: Animation, skeleton: Skeleton) -> Animation:
    """The animation in the skeleton's bone order (attached models' animations already are)."""
    if animation.bone_names == skeleton.names and np.array_equal(animation.parents, skeleton.parents):
        return animation
    return attach_animation(animation, skeleton)


def pose_matrices(
    skeleton: Skeleton,
    animation: Animation,
    time: float | np.ndarray | None = None,
    *,
    frame: float | np.ndarray | None = None,
    loop: bool = True,
    interpolation: Interpolation = "slerp",
) -> tuple[np.ndarray, np.ndarray]:
    """(world, skinning) matrices of every bone, (B, 4, 4) each for one time, (T, B, 4, 4) for T times.

    The animation must be in the skeleton's bone order (`attach_animation`). One numba pass per batch
    (`meshreducer._pose_kernels`), the same arithmetic as `sample_frame` + `world_matrices` +
    `skinning_matrices`.
    """
    if animation.translations.shape[1:] != skeleton.translations.shape:
        raise SkeletonMismatchError(
            f"animation {animation.name!r} has {animation.translations.shape[1]} bones, the skeleton"
            f" {len(skeleton)}: attach it first",
            animation.source,
        )
    return _evaluate(skeleton, animation, frame_at(animation, time, frame=frame, loop=loop), interpolation)


def _evaluate(
    skeleton: Skeleton, animation: Animation, frames: float | np.ndarray, interpolation: Interpolation
) -> tuple[np.ndarray, np.ndarray]:
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, not {interpolation!r}")
    if animation.frame_count == 0:
        raise ValueError(f"animation {animation.name!r} has no frames")
    f = np.asarray(frames, dtype=np.float64)
    i0, i1, frac = _bracket(animation, f.reshape(-1))
    order = skeleton.topological_order()
    parents = skeleton.parents.astype(np.int64)
    b = len(skeleton)
    # the reference pose through the same kernel: a 1-frame animation whose "reference" is the identity
    reference = np.empty((1, b, 4, 4))
    pose_kernels.pose_frames(
        skeleton.translations[None],
        skeleton.rotations[None],
        np.zeros(1, np.int64),
        np.zeros(1, np.int64),
        np.zeros(1),
        True,
        order,
        parents,
        np.broadcast_to(np.eye(4), (b, 4, 4)),
        reference,
        np.empty_like(reference),
    )
    world = np.empty((len(i0), b, 4, 4))
    skinning = np.empty_like(world)
    pose_kernels.pose_frames(
        animation.translations,
        animation.rotations,
        i0,
        i1,
        frac,
        interpolation == "euler",
        order,
        parents,
        rigid_inverse(reference[0]),
        world,
        skinning,
    )
    shape = (*f.shape, b, 4, 4)
    return world.reshape(shape), skinning.reshape(shape)


def pose_world(
    model: Model,
    animation: Animation | str | int,
    time: float | np.ndarray | None = None,
    *,
    frame: float | np.ndarray | None = None,
    loop: bool = True,
    interpolation: Interpolation = "slerp",
) -> np.ndarray:
    """World matrices of the bones (B, 4, 4) at `time` or `frame` ((T, B, 4, 4) for T times): for drawing
    the skeleton (bone origins are ``[..., :3, 3]``)."""
    skeleton = _skeleton_of(model)
    animation = _attached(model.animation(animation), skeleton)
    return pose_matrices(skeleton, animation, time, frame=frame, loop=loop, interpolation=interpolation)[0]


def pose_model(
    model: Model,
    animation: Animation | str | int,
    time: float | np.ndarray | None = None,
    *,
    frame: float | np.ndarray | None = None,
    loop: bool = True,
    interpolation: Interpolation = "slerp",
) -> np.ndarray:
    """Skinning matrices (B, 4, 4) of an attached animation (object, name or index) at `time` seconds or
    at `frame` (fractional allowed); (T, B, 4, 4) for T times."""
    skeleton = _skeleton_of(model)
    animation = _attached(model.animation(animation), skeleton)
    return pose_matrices(skeleton, animation, time, frame=frame, loop=loop, interpolation=interpolation)[1]


def skin_model(
    model: Model,
    animation: Animation | str | int,
    time: float | None = None,
    *,
    frame: float | None = None,
    loop: bool = True,
    interpolation: Interpolation = "slerp",
    dtype: type | np.dtype = np.float64,
) -> tuple[np.ndarray, np.ndarray]:
    """Skinned (positions, normals), each (N, 3), at `time` seconds or at `frame`."""
    matrices = pose_model(model, animation, time, frame=frame, loop=loop, interpolation=interpolation)
    if matrices.ndim != 3:
        raise ValueError("skin_model takes one time; use bake_model for several")
    mesh = model.mesh
    return skin(mesh.positions, mesh.normals, *_links(model), matrices, dtype=dtype)


def bake_model(
    model: Model,
    animation: Animation | str | int,
    times: Sequence[float] | np.ndarray | None = None,
    *,
    frames: Sequence[float] | np.ndarray | None = None,
    loop: bool = True,
    interpolation: Interpolation = "slerp",
    dtype: type | np.dtype = np.float64,
    progress: Callable[[float], None] | None = None,
) -> np.ndarray:
    """Skinned positions (T, N, 3) at T times in seconds (or T frame numbers)."""
    skeleton = _skeleton_of(model)
    animation = _attached(model.animation(animation), skeleton)
    f = np.atleast_1d(frame_at(animation, times, frame=frames, loop=loop))
    if f.ndim != 1:
        raise ValueError("times (or frames) must be a 1-D sequence")
    matrices = _evaluate(skeleton, animation, f, interpolation)[1]
    mesh = model.mesh
    return skin_batch(mesh.positions, *_links(model), matrices, dtype=dtype, progress=progress)


def _links(model: Model) -> tuple[np.ndarray, np.ndarray]:
    mesh = model.mesh
    if mesh.bone_ids is None or mesh.bone_weights is None:
        raise SkeletonMismatchError("the model's mesh has no skin weights", model.source)
    return mesh.bone_ids, mesh.bone_weights


def posed_model(
    model: Model,
    animation: Animation | str | int,
    time: float | None = None,
    *,
    frame: float | None = None,
    loop: bool = True,
    interpolation: Interpolation = "slerp",
) -> Model:
    """A static copy of `model` posed at `time` seconds or at `frame`: skinned mesh positions and normals,
    and the animation's pose at that time as the skeleton's reference pose.

    Written as SMD it is a new reference model; as OBJ a static mesh. The model's animations stay attached
    (they hold local bone transforms, which do not depend on the reference pose).
    """
    skeleton = _skeleton_of(model)
    animation = _attached(model.animation(animation), skeleton)
    f = frame_at(animation, time, frame=frame, loop=loop)
    translations, quaternions, _ = _sample(animation, f, interpolation)
    world = world_matrices(local_matrices_from_quaternions(translations, quaternions), skeleton.parents)
    matrices = skinning_matrices(world, reference_world(skeleton))
    positions, normals = skin(model.mesh.positions, model.mesh.normals, *_links(model), matrices)
    if float(f).is_integer():  # on a frame: keep the file's own angles rather than an equivalent triple
        rotations = animation.rotations[int(f)].copy()
    else:
        rotations = quaternion_to_euler(quaternions)
    posed = model.copy()
    posed.mesh.positions = positions
    posed.mesh.normals = normals
    posed.skeleton = replace(skeleton.copy(), translations=translations, rotations=rotations)
    return posed


# --- skinning ----------------------------------------------------------------------------------------


def _top_rows(matrices: np.ndarray) -> np.ndarray:
    """(…, 4, 4) or (…, 3, 4) float64 matrices as the kernels read them (they use rows 0-2 only)."""
    m = np.ascontiguousarray(matrices, dtype=np.float64)
    if m.ndim < 3 or m.shape[-2:] not in ((4, 4), (3, 4)):
        raise ValueError(f"matrices must be (..., 4, 4), not {m.shape}")
    return m


def _check_links(bone_ids: np.ndarray, bone_weights: np.ndarray, n: int, bone_count: int) -> None:
    if bone_ids.shape != bone_weights.shape or bone_ids.ndim != 2 or bone_ids.shape[0] != n:
        raise ValueError(f"bone ids {bone_ids.shape} and weights {bone_weights.shape} must both be ({n}, K)")
    if bone_ids.shape[1] == 0:
        raise ValueError("vertices need at least one bone link")
    if n == 0:
        return
    # The kernels index matrices by these ids unchecked, so this pass over them is not optional.
    lo, hi = kernels.bone_id_range(bone_ids)
    if lo < 0 or hi >= bone_count:
        bad = int(np.flatnonzero(((bone_ids < 0) | (bone_ids >= bone_count)).any(axis=1))[0])
        raise ValueError(
            f"vertex {bad} is linked to a bone outside 0..{bone_count - 1}: {bone_ids[bad].tolist()}"
        )


def _float_array(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    return np.ascontiguousarray(a if a.dtype in (np.float32, np.float64) else a.astype(np.float64))


def _links_arrays(bone_ids: np.ndarray, bone_weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ids = np.asarray(bone_ids)
    w = np.asarray(bone_weights)
    if ids.ndim == 1:
        ids, w = ids[:, None], w[:, None]
    if ids.dtype not in (np.int32, np.int64):
        ids = ids.astype(np.int32)
    if w.dtype not in (np.float32, np.float64):
        w = w.astype(np.float64)
    return np.ascontiguousarray(ids), np.ascontiguousarray(w)


def skin(
    positions: np.ndarray,
    normals: np.ndarray,
    bone_ids: np.ndarray,
    bone_weights: np.ndarray,
    matrices: np.ndarray,
    *,
    dtype: type | np.dtype = np.float64,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Linear blend skinning of positions and normals (N, 3) by links (N, K) with matrices (B, 4, 4).

    Weights are divided by their sum (links summing to 0.6 act as studiomdl's rescaled ones); a vertex
    whose weights sum to 0 follows the bone of its first link. Normals go through the blended rotation
    part and are renormalised. `out` = (positions, normals) arrays to write into (their dtype is used).
    """
    positions = _float_array(positions)
    normals = _float_array(normals)
    ids, w = _links_arrays(bone_ids, bone_weights)
    m = _top_rows(matrices)
    if m.ndim != 3:
        raise ValueError(f"matrices must be (B, 4, 4) for one frame, not {np.shape(matrices)}")
    n = len(positions)
    if positions.shape != (n, 3) or normals.shape != (n, 3):
        raise ValueError(f"positions {positions.shape} and normals {normals.shape} must both be ({n}, 3)")
    _check_links(ids, w, n, len(m))
    if out is None:
        out = (np.empty((n, 3), dtype=dtype), np.empty((n, 3), dtype=dtype))
    kernels.skin_vertices(positions, normals, ids, w, m, out[0], out[1])
    return out


def skin_batch(
    positions: np.ndarray,
    bone_ids: np.ndarray,
    bone_weights: np.ndarray,
    matrices: np.ndarray,
    *,
    dtype: type | np.dtype = np.float64,
    out: np.ndarray | None = None,
    progress: Callable[[float], None] | None = None,
) -> np.ndarray:
    """Skinned positions (T, N, 3) for T frames of skinning matrices (T, B, 4, 4) (same rules as `skin`)."""
    positions = _float_array(positions)
    ids, w = _links_arrays(bone_ids, bone_weights)
    m = _top_rows(matrices)
    if m.ndim != 4:
        raise ValueError(f"matrices must be (T, B, 4, 4), not {np.shape(matrices)}")
    n = len(positions)
    if positions.shape != (n, 3):
        raise ValueError(f"positions must be (N, 3), not {positions.shape}")
    _check_links(ids, w, n, m.shape[1])
    if out is None:
        out = np.empty((len(m), n, 3), dtype=dtype)
    # Chunks of about 4M vertex-frames: progress is reported without a per-frame call overhead.
    step = max(1, 4_000_000 // max(n, 1))
    for start in range(0, len(m), step):
        stop = min(start + step, len(m))
        kernels.skin_positions_batch(positions, ids, w, m[start:stop], out[start:stop])
        if progress is not None:
            progress(stop / len(m))
    return out
