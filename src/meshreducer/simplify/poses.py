"""Which animation poses a pose-aware simplification weighs, and their skinning matrices.

`"auto"` covers the motion of every animation the model has: from all their frames it picks, one at a
time, the frame whose skinned surface (a fixed sample of vertices) lies farthest from the bind pose and
from every frame picked so far (farthest-point sampling), so a short wide swing counts as much as a
long slow walk, and frames that only repeat a picked pose add nothing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import SimplifyError
from ..model import Animation, Model

# most poses "auto" picks; each costs one quadric fill over the mesh. 8 and 16 gave the same worst posed
# Hausdorff and RMS (within 0.1% of the diagonal, either way) on the goblin, dwarf and sample at 50, 25
# and 10% (metrics.posed_distance as bench/lod.py runs it: 32 frames, 20k samples), and 24 no better
AUTO_POSES = 8
_PROBE_VERTICES = 256  # vertices whose skinned positions tell poses apart
# most frames the search looks at, over all animations: a longer animation is looked at every k-th
# frame (with its last), which moves a pick by under k/2 frames of motion. The goblin's 800 frames cost
# 39 ms to pose, skin and search in full, 8 ms at 256 (in-process, warm, median of 7, 2 busy cores);
# 128 and all 800 gave the same posed errors on the goblin, dwarf and sample (as for AUTO_POSES)
_CANDIDATES = 128
# a frame closer than this to a picked pose (relative to the farthest motion) adds nothing new
_COVERED = 0.02

Poses = str | Sequence[tuple[Animation | str | int, float]] | None


def resolve_poses(model: Model, poses: Poses) -> list[tuple[Animation, float]]:
    """The (animation, frame) pairs that `poses` means for `model` ("auto", a list, or None)."""
    if poses is None:
        return []
    if isinstance(poses, str):
        if poses != "auto":
            raise SimplifyError(f"poses must be 'auto', None or a list of (animation, frame), not {poses!r}")
        return auto_poses(model)
    if model.skeleton is None or model.mesh.bone_ids is None:
        raise SimplifyError("poses need a skinned model (a skeleton and bone links)")
    chosen = []
    for item in poses:
        try:
            which, frame = item
            animation = model.animation(which)
        except (TypeError, ValueError, KeyError, IndexError) as e:
            raise SimplifyError(f"a pose is (animation, frame): {item!r} is not one ({e})") from None
        if not (0.0 <= float(frame) <= animation.frame_count - 1):
            raise SimplifyError(
                f"frame {frame} is outside animation {animation.name!r} (0..{animation.frame_count - 1})"
            )
        chosen.append((animation, float(frame)))
    return chosen


def candidate_frames(animation: Animation, share: int) -> np.ndarray:
    """At most `share` frame numbers of `animation`, evenly spaced, its first and last among them."""
    last = animation.frame_count - 1
    if animation.frame_count <= share:
        return np.arange(animation.frame_count, dtype=np.float64)
    return np.unique(np.round(np.linspace(0.0, last, max(share, 2))))


def auto_poses(model: Model, count: int = AUTO_POSES) -> list[tuple[Animation, float]]:
    """Up to `count` frames that cover the motion of all the model's animations (module docstring)."""
    from ..anim import pose_model, skin_batch

    mesh = model.mesh
    if model.skeleton is None or mesh.bone_ids is None or not model.animations or mesh.vertex_count == 0:
        return []
    probe = np.linspace(0, mesh.vertex_count - 1, min(_PROBE_VERTICES, mesh.vertex_count)).astype(np.int64)
    animations = [a for a in model.animations if a.frame_count]
    total = sum(a.frame_count for a in animations)
    frames: list[tuple[Animation, float]] = []
    surfaces = []
    for a in animations:
        # each animation's share of the candidates follows its length (at least its two ends)
        numbers = candidate_frames(a, max(2, _CANDIDATES * a.frame_count // max(total, 1)))
        frames += [(a, float(f)) for f in numbers]
        surfaces.append(
            skin_batch(
                mesh.positions[probe],
                mesh.bone_ids[probe],
                mesh.bone_weights[probe],
                pose_model(model, a, frame=numbers),
            )
        )
    if not frames:
        return []
    # RMS distance of every frame to the nearest chosen pose, the bind pose being chosen from the start;
    # |a - b|^2 = |a|^2 - 2 a.b + |b|^2 over flat rows: one product per pick
    flat = np.concatenate(surfaces).reshape(len(frames), -1)
    squares = np.einsum("ij,ij->i", flat, flat)
    scale = 1.0 / len(probe)

    def distance_to(row: np.ndarray) -> np.ndarray:
        # einsum, not matmul: BLAS's threads took 12 ms per product here on a busy machine
        dots = np.einsum("ij,j->i", flat, row)
        return np.sqrt(np.maximum(squares - 2.0 * dots + row @ row, 0.0) * scale)

    nearest = distance_to(mesh.positions[probe].reshape(-1))
    farthest = float(nearest.max(initial=0.0))
    chosen: list[int] = []
    while len(chosen) < min(count, len(frames)):
        pick = int(np.argmax(nearest))
        if farthest == 0.0 or nearest[pick] <= _COVERED * farthest:
            break
        chosen.append(pick)
        nearest = np.minimum(nearest, distance_to(flat[pick]))
    return [frames[i] for i in sorted(chosen)]


def pose_matrices(model: Model, chosen: Sequence[tuple[Animation, float]]) -> np.ndarray:
    """Skinning matrices (P, B, 4, 4) of the chosen poses."""
    from ..anim import pose_model

    if not chosen:
        return np.zeros((0, 0, 4, 4))
    # one evaluation per animation for all its frames: each call costs its setup (the reference pose,
    # the bone order), 0.5 ms, which was 8 ms of the goblin's 16 poses
    out = None
    by_animation: dict[int, list[int]] = {}
    for i, (a, _) in enumerate(chosen):
        by_animation.setdefault(id(a), []).append(i)
    for picks in by_animation.values():
        a = chosen[picks[0]][0]
        matrices = pose_model(model, a, frame=np.array([chosen[i][1] for i in picks], dtype=np.float64))
        if out is None:
            out = np.empty((len(chosen), *matrices.shape[1:]))
        out[picks] = matrices
    return out
