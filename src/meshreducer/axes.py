"""Up axes: turning a whole model between Z-up (Source, GoldSrc) and Y-up (glTF, most OBJ exporters).

The turn is baked into the data, not put on a node: vertices, normals, the root bones' reference
transforms and the root bones' animation keys. Every bone's world matrix is then C · world, so every
skinning matrix becomes C · skin · C⁻¹ and the skinned surface is the old one turned by C, at every time.

Z-up to Y-up is (x, y, z) -> (x, z, -y), the turn Blender's glTF importer and exporter agree on (a
rotation of -90 degrees about X); Y-up to Z-up is its inverse, (x, y, z) -> (x, -z, y).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from .model import Animation, Model, Skeleton
from .rotations import euler_to_matrix, matrix_to_euler, matrix_to_quaternion, quaternion_multiply

UP_AXES = ("y", "z")

_Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def turn(from_axis: str, to_axis: str) -> np.ndarray:
    """(3, 3) rotation taking a model whose up axis is `from_axis` to one whose up axis is `to_axis`."""
    for axis in (from_axis, to_axis):
        if axis not in UP_AXES:
            raise ValueError(f"up axis must be one of {UP_AXES}, not {axis!r}")
    if from_axis == to_axis:
        return np.eye(3)
    return _Z_TO_Y.copy() if from_axis == "z" else _Z_TO_Y.T.copy()


def reoriented(model: Model, up_axis: str) -> Model:
    """A copy of `model` turned so that its up axis is `up_axis` (the model itself if it already is)."""
    c = turn(model.up_axis, up_axis)
    if model.up_axis == up_axis:
        return model
    out = model.copy()
    mesh = out.mesh
    mesh.positions = mesh.positions @ c.T
    mesh.normals = mesh.normals @ c.T
    if out.skeleton is not None:
        roots = out.skeleton.parents < 0
        out.skeleton = _turned_skeleton(out.skeleton, roots, c)
        out.animations = [_turned_animation(a, roots, c) for a in out.animations]
    out.up_axis = up_axis
    return out


# the formats whose files fix their up axis: SMD is Z-up, glTF Y-up (the spec's); an OBJ says nothing
# (its "y" is a guess, and our writer keeps a model's coordinates as they are: an SMD's stay Z-up)
_FIXED_AXIS = ("smd-source", "smd-goldsrc", "gltf")


def aligned(model: Model, like: Model) -> Model:
    """`model` turned into `like`'s up axis when both come from formats that fix theirs (SMD, glTF),
    so that a character's SMD and its glb lie on each other; else `model` itself (an OBJ keeps its
    coordinates as they are)."""
    if model.up_axis == like.up_axis or model.format not in _FIXED_AXIS or like.format not in _FIXED_AXIS:
        return model
    return reoriented(model, like.up_axis)


def attach_animations(model: Model, animations: Sequence[Animation], up_axis: str = "z") -> None:
    """Attach `animations`, whose keys are in `up_axis` (an animation SMD's are Z-up), to `model`,
    turned into the model's own axes on the way: an SMD's walk played on a glTF character (Y-up) stands
    up as the glTF's own animations do."""
    before = len(model.animations)
    model.add_animations(animations)
    if model.up_axis != up_axis and model.skeleton is not None:
        c, roots = turn(up_axis, model.up_axis), model.skeleton.parents < 0
        model.animations[before:] = [_turned_animation(a, roots, c) for a in model.animations[before:]]


def _turned_skeleton(skeleton: Skeleton, roots: np.ndarray, c: np.ndarray) -> Skeleton:
    translations = skeleton.translations.copy()
    rotations = skeleton.rotations.copy()
    translations[roots] = translations[roots] @ c.T
    rotations[roots] = matrix_to_euler(c @ euler_to_matrix(rotations[roots]))
    return replace(skeleton.copy(), translations=translations, rotations=rotations)


def _turned_animation(animation: Animation, roots: np.ndarray, c: np.ndarray) -> Animation:
    if len(animation.parents) != len(roots) or not np.array_equal(animation.parents < 0, roots):
        raise ValueError(f"animation {animation.name!r} is not attached to the model's skeleton")
    translations = animation.translations.copy()
    rotations = animation.rotations.copy()
    translations[:, roots] = translations[:, roots] @ c.T
    if animation.is_quaternion:
        qc = matrix_to_quaternion(c)
        rotations[:, roots] = quaternion_multiply(qc, rotations[:, roots])
    else:  # Euler keys stay Euler: the other bones keep the file's own numbers
        rotations[:, roots] = matrix_to_euler(c @ euler_to_matrix(rotations[:, roots]))
    return replace(animation, translations=translations, rotations=rotations)
