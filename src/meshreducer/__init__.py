"""MeshReducer: load, animate and simplify game models into LODs that keep textures and skinning.

>>> import meshreducer
>>> model = meshreducer.load("Goblin_Reference.smd", animations=["Goblin_Anim.smd"])
>>> lod = meshreducer.simplify(model, ratio=0.5)
>>> meshreducer.save(lod, "goblin_lod1.smd", flavor="source")
"""

from __future__ import annotations

from . import simplify  # callable: meshreducer.simplify(model, ratio=...) runs simplify.api.simplify
from .anim import bake_model, pose_model, skin_model
from .errors import MeshFormatError, SimplifyError, SkeletonMismatchError
from .io import load, load_animation, save
from .model import Animation, Material, Mesh, Model, Skeleton

__version__ = "0.1.0"

__all__ = [
    "Animation",
    "Material",
    "Mesh",
    "MeshFormatError",
    "Model",
    "SimplifyError",
    "Skeleton",
    "SkeletonMismatchError",
    "__version__",
    "bake_model",
    "load",
    "load_animation",
    "pose_model",
    "save",
    "simplify",
    "skin_model",
]
