"""Readers and writers, dispatched by file extension (case-insensitively: ``.SMD`` is common).

Each format module offers ``read(path) -> Model`` and ``write(model, path, **options)``; this module
adds the one table of formats and the checks every format shares (missing file, unknown extension).
Warnings that repeat while one file is read or written are collapsed into one line (`_logging`).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterable
from os import PathLike
from pathlib import Path

from .._logging import collapse_repeats, summarised
from ..errors import MeshFormatError
from ..model import Animation, Model
from . import mtl, obj, smd, textures

Reader = Callable[[Path], Model]
Writer = Callable[..., None]


def _gltf_read(path: Path) -> Model:
    from . import gltf  # imported when first used: reading OBJ or SMD never pays for it

    return gltf.read(path)


def _gltf_write(model: Model, path: Path, **options) -> None:
    from . import gltf

    gltf.write(model, path, **options)


FORMATS: dict[str, tuple[str, Reader, Writer]] = {
    ".obj": ("obj", obj.read, obj.write),
    ".smd": ("smd", smd.read, smd.write),
    ".glb": ("gltf", _gltf_read, _gltf_write),
    ".gltf": ("gltf", _gltf_read, _gltf_write),
}

for _module in (obj, mtl, smd, textures):
    collapse_repeats(_module.log)
for _name in ("meshreducer.io.gltf", "meshreducer.io.gltf_write"):
    collapse_repeats(logging.getLogger(_name))


def _format(path: Path) -> tuple[str, Reader, Writer]:
    try:
        return FORMATS[path.suffix.lower()]
    except KeyError:
        known = ", ".join(sorted(FORMATS))
        raise MeshFormatError(f"unknown file type {path.suffix!r} (known: {known})", path) from None


def _existing(path: str | PathLike[str]) -> Path:
    p = Path(path)
    if not p.is_file():
        raise MeshFormatError("no such file" if not p.exists() else "not a file", p)
    return p


def load(path: str | PathLike[str], animations: Iterable[str | PathLike[str]] = ()) -> Model:
    """Read a model; attach animation SMDs to its skeleton, matching bones by name (turned into the
    model's axes: a glTF is Y-up, an SMD Z-up)."""
    from ..axes import attach_animations

    p = Path(path)
    _, reader, _ = _format(p)
    with summarised(p):
        model = reader(_existing(p))
    anims = [load_animation(a) for a in animations]
    if anims:
        attach_animations(model, anims)
    return model


def load_animation(path: str | PathLike[str]) -> Animation:
    """Read the skeleton frames of an SMD (animation or reference) as an `Animation` named after the file."""
    p = Path(path)
    if p.suffix.lower() != ".smd":
        raise MeshFormatError("animations are read from .smd files", p)
    with summarised(p):
        return smd.read_animation(_existing(p))


def save(model: Model, path: str | PathLike[str], **options) -> None:
    """Write `model`; the format comes from the extension. The write is atomic (temporary file + rename)."""
    p = Path(path)
    _, _, writer = _format(p)
    with summarised(p):
        writer(model, p, **options)


def own_animations(model: Model) -> list[Animation]:
    """The animations `model`'s own file holds (a glTF's), not the animation SMDs attached to it."""
    if model.source is None:
        return []
    file = Path(model.source).resolve()
    return [a for a in model.animations if a.source is not None and Path(a.source).resolve() == file]


def animation_smd_paths(
    out: str | PathLike[str], names: Iterable[str], taken: Iterable[str] = ()
) -> list[Path]:
    """Where animations named `names` go beside the SMD reference `out`: OUT_<name>.smd each (the name
    cut to letters, digits, '.', '-' and '_'), with "_animation" added until the file's name is none
    of `taken` (names of other files, compared ignoring case) nor an earlier one's (two animations of
    one name, or one named "lod1"). An SMD reference holds no animation, so the animations a glTF holds
    are written so when it becomes SMDs (convert, reduce, lod, batch)."""
    o = Path(out)
    used = {t.lower() for t in taken}
    paths = []
    for name in names:
        stem = re.sub(r"[^\w.-]+", "_", name).strip("_") or "animation"
        path = o.with_name(f"{o.stem}_{stem}.smd")
        while path.name.lower() in used:
            path = path.with_name(f"{path.stem}_animation.smd")
        used.add(path.name.lower())
        paths.append(path)
    return paths
