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

# The rotation functions live in `rotations` (the model uses them too); they stay anim's public API.
from .rotations import continuous_hemisphere as continuous_hemisphere
from .rotations import euler_to_matrix as euler_to_matrix
from .rotations import euler_to_quaternion as euler_to_quaternion
from .rotations import matrix_to_euler as matrix_to_euler
from .rotations import matrix_to_quaternion as matrix_to_quaternion
from .rotations import quaternion_multiply as quaternion_multiply
from .rotations import quaternion_to_euler as quaternion_to_euler
from .rotations import quaternion_to_matrix as quaternion_to_matrix

Interpolation = Literal["slerp", "euler"]
INTERPOLATIONS = ("slerp", "euler")

# Below this angle between two quaternions slerp's sin(theta) loses precision; lerp is then exact enough.
_SLERP_LINEAR_DOT = 0.9995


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


def local_matrices(
    translations: np.ndarray, rotations: np.ndarray, scales: np.ndarray | None = None
) -> np.ndarray:
    """Bone local matrices (..., B, 4, 4) = T(translation) · R · S from (..., B, 3) translations,
    rotations (..., B, 3) Euler (Rz · Ry · Rx) or (..., B, 4) quaternions, and optional scales."""
    r = np.asarray(rotations, dtype=np.float64)
    rotation = quaternion_to_matrix(r) if r.shape[-1] == 4 else euler_to_matrix(r)
    if scales is not None:
        rotation = rotation * np.asarray(scales, dtype=np.float64)[..., None, :]
    return _affine(rotation, translations)


def local_matrices_from_quaternions(
    translations: np.ndarray, quaternions: np.ndarray, scales: np.ndarray | None = None
) -> np.ndarray:
    """Bone local matrices (..., B, 4, 4) from translations (..., B, 3) and quaternions (..., B, 4)."""
    return local_matrices(translations, np.asarray(quaternions, dtype=np.float64), scales)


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


def affine_inverse(matrices: np.ndarray) -> np.ndarray:
    """Inverse of affine transforms (..., 4, 4): the exact rigid inverse when they have no scale, else
    a general one (bones with a glTF scale)."""
    m = np.asarray(matrices, dtype=np.float64)
    gram = np.swapaxes(m[..., :3, :3], -1, -2) @ m[..., :3, :3]
    if np.allclose(gram, np.eye(3), rtol=0.0, atol=1e-12):
        return rigid_inverse(m)
    inverse = np.linalg.inv(m)
    inverse[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
    return inverse


def skinning_matrices(world: np.ndarray, reference_world: np.ndarray) -> np.ndarray:
    """Skinning matrices (..., B, 4, 4) = world · inverse(reference world); reference_world is (B, 4, 4)."""
    return np.asarray(world) @ affine_inverse(reference_world)


def reference_world(skeleton: Skeleton) -> np.ndarray:
    """World matrices (B, 4, 4) of a skeleton's reference pose."""
    local = local_matrices(skeleton.translations, skeleton.rotations, skeleton.scales)
    return world_matrices(local, skeleton.parents)


# --- sampling an animation ---------------------------------------------------------------------------


def frame_at(
    animation: Animation,
    time: float | np.ndarray | None = None,
    *,
    frame: float | np.ndarray | None = None,
    loop: bool = True,
) -> float | np.ndarray:
    """The (fractional) key played at `time` seconds, or for a given `frame` number, in [0, keys - 1].

    Looping wraps values outside [0, frames - 1] (or times outside [0, duration]) modulo that length, so
    the last key is still reachable and equals the first of the next cycle; clamping holds the first or
    the last key. A 1-key animation is constant. With key `times`, a time before the first key holds it,
    and at a repeated time (a jump) the later key is taken.
    """
    if (time is None) == (frame is None):
        raise TypeError("give exactly one of time (seconds) or frame (frame number)")
    if frame is None and animation.times is not None:
        return _key_at_time(animation.times, np.asarray(time, dtype=np.float64), loop)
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


def _key_at_time(times: np.ndarray, t: np.ndarray, loop: bool) -> float | np.ndarray:
    """Fractional key index at times `t` for key `times` (see `frame_at`)."""
    if not np.all(np.isfinite(t)):
        raise ValueError("time and frame must be finite")
    n = len(times)
    duration = float(times[-1]) if n else 0.0
    if n < 2 or duration <= 0.0:  # one key, or all keys at 0: the last of them holds
        f = np.full_like(t, float(max(n - 1, 0)))
        return float(f) if f.ndim == 0 else f
    t = np.where((t < 0.0) | (t > duration), np.mod(t, duration), t) if loop else np.clip(t, 0.0, duration)
    # the last key at or before t (the later of a repeated time), then the fraction to the next one
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, n - 2)
    span = times[k + 1] - times[k]
    frac = np.where(span > 0.0, (t - times[k]) / np.where(span > 0.0, span, 1.0), 1.0)
    f = k + np.clip(frac, 0.0, 1.0)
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
    per_bone = np.broadcast_to(w[..., 0], tr[i0].shape[:-1])
    if interpolation == "euler" and not animation.is_quaternion:
        q = euler_to_quaternion(euler_lerp(rot[i0], rot[i1], per_bone))
    else:
        quaternions = animation.quaternions
        q = slerp(quaternions[i0], quaternions[i1], per_bone)
    return translations, q, frac


def _sample_scales(animation: Animation, frames: float | np.ndarray) -> np.ndarray | None:
    if animation.scales is None:
        return None
    i0, i1, frac = _bracket(animation, np.asarray(frames, dtype=np.float64))
    w = frac[..., None, None]
    return animation.scales[i0] * (1.0 - w) + animation.scales[i1] * w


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
    no_scales = np.zeros((0, 0, 3))
    rest_scales = no_scales if skeleton.scales is None else skeleton.scales[None]
    pose_kernels.pose_frames(
        (skeleton.translations[None], skeleton.rotations[None], rest_scales),
        (np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros(1)),
        True,
        order,
        parents,
        # a contiguous array like the one of the call below, not a broadcast view: a read-only view is
        # another type to numba, and pose_frames was compiled a second time for it (2-6 s)
        np.tile(np.eye(4), (b, 1, 1)),
        reference,
        np.empty_like(reference),
    )
    world = np.empty((len(i0), b, 4, 4))
    skinning = np.empty_like(world)
    pose_kernels.pose_frames(
        (
            animation.translations,
            animation.rotations,
            no_scales if animation.scales is None else animation.scales,
        ),
        (i0, i1, frac),
        interpolation == "euler",
        order,
        parents,
        affine_inverse(reference[0]),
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
    scales = _sample_scales(animation, f)
    world = world_matrices(local_matrices(translations, quaternions, scales), skeleton.parents)
    matrices = skinning_matrices(world, reference_world(skeleton))
    positions, normals = skin(model.mesh.positions, model.mesh.normals, *_links(model), matrices)
    if float(f).is_integer() and not animation.is_quaternion:
        rotations = animation.rotations[
            int(f)
        ].copy()  # on a frame: the file's own angles, not an equivalent triple
    else:
        rotations = quaternion_to_euler(quaternions)
    posed = model.copy()
    posed.mesh.positions = positions
    posed.mesh.normals = normals
    posed.skeleton = replace(skeleton.copy(), translations=translations, rotations=rotations, scales=scales)
    return posed


def resampled(animation: Animation, fps: float | None = None) -> Animation:
    """The animation as evenly spaced frames at `fps` (its own by default), for a format that stores
    frames only (SMD): keys at 0, 1/fps, ... up to the duration (rounded to the nearest frame).

    An animation that already has evenly spaced frames at that rate is returned as it is, so SMD
    animations keep their own numbers.
    """
    rate = float(animation.fps if fps is None else fps)
    if animation.times is None and rate == animation.fps:
        return animation
    frames = max(round(animation.duration * rate), 0) + 1
    times = np.arange(frames) / rate
    k = np.atleast_1d(frame_at(animation, times, loop=False))
    translations, quaternions, _ = _sample(animation, k, "slerp")
    return replace(
        animation,
        translations=translations,
        rotations=quaternions,
        scales=_sample_scales(animation, k),
        fps=rate,
        times=None,
    )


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
