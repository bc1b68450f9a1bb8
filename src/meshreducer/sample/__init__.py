"""The built-in sample model: a small textured, skinned lizard with a looping walk, ours to ship.

>>> from meshreducer import sample
>>> model = sample.load()                  # a Model, like meshreducer.load() of an SMD gives
>>> paths = sample.write("creature")       # creature.smd, creature_walk.smd, creature.png

It is made procedurally by ``tools/make_sample.py`` (run it to rebuild the two files here): 20 bones,
about 4,300 triangles, Source skinning (up to 3 weighted links per vertex), one 256 x 256 texture and a
41-frame walk cycle at 30 fps whose last frame repeats its first. Z is up and the creature faces -X.
It is stored compactly (``creature.npz``: integers of millionths, the 6 decimals SMD exporters write;
the SMD text would be 2 MB) and turned
into SMD files by `write`, so that every command and the viewer can be tried without a file of one's own.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from ..model import Animation, Material, Mesh, Model, Skeleton

FOLDER = Path(__file__).resolve().parent
MESH_FILE = FOLDER / "creature.npz"
TEXTURE_FILE = FOLDER / "creature.png"
NAME = "creature"
ANIMATION = "walk"


MICRO = 1e6  # the npz holds numbers as int32 millionths: the 6 decimals of an SMD exporter, exactly


def _decimal(values: np.ndarray) -> np.ndarray:
    """int32 millionths -> float64 (k / 1e6 is the double nearest the decimal, as an SMD reader gets)."""
    return values.astype(np.float64) / MICRO


def load() -> Model:
    """The sample as a Model: one material textured with the shipped PNG, the mesh with its skin
    weights, the skeleton, and the walk cycle attached as animation "walk" (format "smd-source", Z up)."""
    with np.load(MESH_FILE, allow_pickle=False) as z:
        triangles = z["triangles"].astype(np.int32)
        mesh = Mesh(
            positions=_decimal(z["positions"]),
            normals=_decimal(z["normals"]),
            uvs=_decimal(z["uvs"]),
            triangles=triangles,
            material_ids=np.zeros(len(triangles), np.int32),
            bone_ids=z["bone_ids"].astype(np.int32),
            bone_weights=_decimal(z["bone_weights"]),  # each row's millionths sum to 1,000,000
        )
        names = [str(n) for n in z["bone_names"]]
        parents = z["bone_parents"].astype(np.int32)
        skeleton = Skeleton(names, parents, _decimal(z["bone_translations"]), _decimal(z["bone_rotations"]))
        walk = Animation(
            ANIMATION,
            list(names),
            parents.copy(),
            _decimal(z["walk_translations"]),
            _decimal(z["walk_rotations"]),
            fps=float(z["walk_fps"]),
            source=MESH_FILE,
        )
    material = Material(f"{NAME}.png", texture=TEXTURE_FILE, texture_name=f"{NAME}.png")
    return Model(mesh, [material], skeleton, [walk], MESH_FILE, "smd-source", "z")


def write(folder: str | PathLike[str]) -> dict[str, Path]:
    """Write the sample as files into `folder` (made if absent): the reference SMD, the walk's
    animation SMD and the texture. Returns their paths by kind: "reference", "animation", "texture"."""
    from .._atomic import atomic_write
    from ..io import smd

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    model = load()
    paths = {
        "reference": folder / f"{NAME}.smd",
        "animation": folder / f"{NAME}_{ANIMATION}.smd",
        "texture": folder / f"{NAME}.png",
    }
    with atomic_write(paths["texture"], "wb") as f:  # as every file written: atomic, the umask's mode
        f.write(TEXTURE_FILE.read_bytes())
    smd.write(model, paths["reference"], flavor="source", copy_textures=False)
    smd.write(model, paths["animation"], flavor="source", animation=ANIMATION)
    return paths


__all__ = ["ANIMATION", "MESH_FILE", "TEXTURE_FILE", "load", "write"]
