"""Valve SMD writer: a reference (nodes, the ``time 0`` pose, triangles) or an animation (nodes and every
frame). `smd.write` is this module's `write`; `smd` reads the files back.

Numbers get 15 significant digits (``%.15g``), formatted a chunk of rows per %-format call; material
lines follow what studiomdl takes (`_material_name`); the textures the triangles use can be copied
beside the written file (`textures.copy_texture`) and are then named as `smd.read` finds them again
(`textures.find_file`, the readers' one lookup).
"""

from __future__ import annotations

import logging
import os
import re
from os import PathLike
from pathlib import Path

import numpy as np

from .._atomic import atomic_write, folder_error
from ..errors import MeshFormatError
from ..model import Animation, Material, Mesh, Model, Skeleton
from .textures import IMAGE_EXTENSIONS, copy_texture, find_file, save_texture_bytes

log = logging.getLogger("meshreducer.io.smd")  # the reader's logger: one name for the format's warnings

SOURCE_MAX_LINKS = 3  # studiomdl keeps at most 3 bones per vertex

_CHUNK = 4096  # rows per %-formatting call: one C-level format over a flat tuple, bounded memory
# 15 significant digits: exact for every value of up to 15 (all that %.6f exporters write), within
# 1e-15 relative otherwise, and short enough for the reader's fast path (no re-read of long tokens).
_F = "%.15g"
# Bone scales this close to 1 are float32 noise, not scale: Blender's goblin.glb binds its bones with
# scales 1 +- 1.2e-5 (inverse bind matrices in float32) and keys them at 1 +- 6e-7
_SCALE_NOISE = 1e-4


def _format_rows(fmt: str, values: np.ndarray) -> list[str]:
    """One string per row of `values` (float64; '%d' fields take integral floats), fmt per row."""
    out: list[str] = []
    rows = values.shape[0]
    for s in range(0, rows, _CHUNK):
        block = values[s : s + _CHUNK]
        template = "\n".join([fmt] * len(block))
        out.extend((template % tuple(block.ravel().tolist())).split("\n"))
    return out


def _bone_name(name: str) -> str:
    """A bone name as a nodes line can hold it: in quotes, on one line."""
    clean = name.replace("\r", " ").replace("\n", " ").replace('"', "'")
    if not clean.strip():
        clean = "default"
    if clean != name:
        log.warning("SMD bone name %r written as %r", name, clean)
    return clean


# What both studiomdl versions do with a material line (GoldSrc's and Source's Grab_Triangles): the
# whole line is the name, spaces included (Valve's own headcrab has "transparent section.bmp"); they
# strip only trailing bytes that are not isgraph() (blanks, control characters) and take a line that
# is exactly "end" for the end of the block. Source's reads lines with fgets into a 64-byte buffer and
# skips a line whose strlen, its newline included, is 64 or more ("Unexpected data ..., need a texture
# name"); GoldSrc's strcpy()s it into a 64-byte buffer, so such a name is no good for either.
_MATERIAL_LINE_LIMIT = 64
_TRAILING = "".join(map(chr, range(33))) + "\x7f"
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f]")  # everything below 32 but the tab, and DEL


def _material_name(name: str) -> str:
    """The material line written for `name`, with a warning for what studiomdl (or a reader of the
    written file) would not take as it is."""
    clean = _CONTROL.sub(" ", name)  # a line break would split the line; other control bytes read as binary
    if clean != name:
        log.warning("SMD material name %r has control characters; written as %r", name, clean)
    stripped = clean.rstrip(_TRAILING)
    if not stripped.strip():
        log.warning("SMD material name %r is empty; written as 'default'", name)
        return "default"
    if stripped != clean:
        log.warning(
            "SMD material name %r ends in blanks, which studiomdl strips; written as %r", name, stripped
        )
    if stripped.lower() == "end":  # the line "end" closes the triangles block
        log.warning("SMD material name %r would end the triangles block; written as %r", name, stripped + "_")
        return stripped + "_"
    size = len(stripped.encode("utf-8")) + 1  # + the line break, as fgets() keeps it
    if size >= _MATERIAL_LINE_LIMIT:
        log.warning(
            "SMD material name %r is too long for studiomdl: a material line of %d bytes or more "
            "(its line break included; this one has %d) is skipped by Source's and overflows GoldSrc's",
            name,
            _MATERIAL_LINE_LIMIT,
            size,
        )
    return stripped


def _nodes_text(names: list[str], parents: np.ndarray) -> str:
    lines = [f'{i} "{_bone_name(n)}" {int(p)}' for i, (n, p) in enumerate(zip(names, parents, strict=True))]
    return "nodes\n" + "".join(x + "\n" for x in lines) + "end\n"


def _skeleton_text(translations: np.ndarray, rotations: np.ndarray) -> str:
    """`skeleton` block: (F, B, 3) arrays as `time 0..F-1`, every bone in every frame."""
    f, b = translations.shape[:2]
    frame = np.empty((f, 1 + 7 * b))
    frame[:, 0] = np.arange(f)
    per_bone = frame[:, 1:].reshape(f, b, 7)
    per_bone[:, :, 0] = np.arange(b)
    per_bone[:, :, 1:4] = translations
    per_bone[:, :, 4:7] = rotations
    fmt = "time %d" + f"\n%d {_F} {_F} {_F} {_F} {_F} {_F}" * b
    return "skeleton\n" + "".join(x + "\n" for x in _format_rows(fmt, frame)) + "end\n"


def _check_finite(path: Path, **arrays: np.ndarray) -> None:
    for what, a in arrays.items():
        if a is not None and not np.isfinite(a).all():
            raise MeshFormatError(f"cannot write non-finite {what}", path)


def _vertex_links(mesh: Mesh, flavor: str, skinned: bool) -> tuple[np.ndarray, np.ndarray]:
    """(N, K') bone ids and weights as written: heaviest first, at most 3 (Source) or 1 (GoldSrc).
    Without a skeleton (`skinned` False) every vertex is on bone 0, the root the writer adds."""
    n = mesh.vertex_count
    if not skinned or mesh.bone_ids is None or mesh.bone_weights is None or mesh.bone_ids.shape[1] == 0:
        return np.zeros((n, 1), np.int64), np.ones((n, 1))
    order = np.argsort(-mesh.bone_weights, axis=1, kind="stable")
    keep = 1 if flavor == "goldsrc" else SOURCE_MAX_LINKS
    order = order[:, :keep]
    ids = np.take_along_axis(mesh.bone_ids, order, axis=1).astype(np.int64)
    ws = np.clip(np.take_along_axis(mesh.bone_weights, order, axis=1), 0.0, None)
    total = ws.sum(axis=1, keepdims=True)
    dead = total[:, 0] <= 0
    ws = np.where(total > 0, ws / np.where(total > 0, total, 1.0), 0.0)
    ws[dead, 0] = 1.0
    return ids, ws


def write(
    model: Model,
    path: str | PathLike[str],
    *,
    flavor: str = "source",
    animation: Animation | str | int | None = None,
    copy_textures: bool = True,
) -> None:
    """Write `model` as an SMD: a reference (nodes, `time 0` pose, triangles) or, with `animation`,
    an animation SMD (nodes and every frame, no triangles). Atomic: a failure keeps any existing file.

    `flavor="source"` writes up to 3 links per vertex (heaviest kept, renormalised), the parent column
    being the heaviest bone; `flavor="goldsrc"` writes the heaviest bone only. A model without a
    skeleton gets one root bone "root" holding every vertex. Numbers get 15 significant digits
    (``%.15g``): a value read from an SMD comes back unchanged, any other within 1e-15 relative.
    Material names are written as they are, spaces included (studiomdl takes the whole line, looks
    ``name`` up, then ``name.bmp``); a warning comes only for what studiomdl does not take as it is
    (`_material_name`): trailing blanks (stripped), an empty name or ``end`` (renamed), a line of 64
    bytes or more. studiomdl takes a material line for the texture's file name, so a material whose
    name does not name its texture (an OBJ's ``House:blinn3SG`` with ``House-diff.png``) is written
    as the texture's file name. With `copy_textures`, the textures of the materials that triangles
    use are put beside the written file (`textures.copy_texture`: identical files are left alone, a
    different file of the same name is never replaced, the copy gets another name), so the SMD and its
    textures make one folder that compiles.
    """
    path = Path(path)
    if flavor not in ("source", "goldsrc"):
        raise ValueError(f"flavor must be 'source' or 'goldsrc', not {flavor!r}")
    if model.format == "gltf" and model.up_axis == "y":
        # glTF is Y-up by its specification, Source and GoldSrc are Z-up. (An OBJ's "y" is only the
        # viewer's guess, so OBJs are written in their own axes, as SMDs are written to OBJ.)
        from ..axes import reoriented

        if animation is not None:  # the turned copy's own animation, not the one given
            animation = next(i for i, a in enumerate(model.animations) if a is model.animation(animation))
        model = reoriented(model, "z")
    skeleton = (
        model.skeleton if model.skeleton is not None and len(model.skeleton) else Skeleton.single_root()
    )
    if skeleton.scales is not None and not np.allclose(skeleton.scales, 1.0, rtol=0.0, atol=_SCALE_NOISE):
        log.warning("the skeleton's reference pose scales bones; SMD has no bone scale, so it is dropped")
    parts = ["version 1\n"]
    if animation is not None:
        anim = _as_frames(model.animation(animation))
        _check_finite(path, translations=anim.translations, rotations=anim.rotations)
        parts.append(_nodes_text(list(anim.bone_names), anim.parents))
        parts.append(_skeleton_text(anim.translations, anim.eulers))
    else:
        mesh = model.mesh
        _check_finite(
            path,
            positions=mesh.positions,
            normals=mesh.normals,
            uvs=mesh.uvs,
            translations=skeleton.translations,
            rotations=skeleton.rotations,
        )
        links = _checked_links(model, skeleton, flavor, path)
        lines = _material_lines(model, path.parent, copy_textures)
        parts.append(_nodes_text(skeleton.names, skeleton.parents))
        parts.append(_skeleton_text(skeleton.translations[None], skeleton.rotations[None]))
        if mesh.triangle_count:
            parts.append(_triangles_text(model, links, flavor, lines))
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as f:
        f.writelines(parts)


def _as_frames(animation: Animation) -> Animation:
    """The animation as SMD holds one: evenly spaced frames (resampled from key times at its fps), no
    bone scale (dropped, with a warning, where it is not 1)."""
    if animation.times is not None:
        from ..anim import resampled

        log.info(
            "animation %r: key times resampled to frames at %g fps for SMD", animation.name, animation.fps
        )
        animation = resampled(animation)
    if animation.scales is not None and not np.allclose(animation.scales, 1.0, rtol=0.0, atol=_SCALE_NOISE):
        log.warning("animation %r scales bones; SMD has no bone scale, so it is dropped", animation.name)
    return animation


def _names_texture(name: str, texture: str) -> bool:
    """Whether studiomdl (and `read`) would find `texture` from the material line `name`."""
    name, texture = name.replace("\\", "/").rsplit("/", 1)[-1].lower(), texture.lower()
    stem = texture.rsplit(".", 1)[0]
    return name in (texture, stem) or name.rsplit(".", 1)[0] == stem


def _material_line(material: Material) -> str:
    texture = material.texture.name if material.texture is not None else material.texture_name
    if texture:
        texture = texture.replace("\\", "/").rsplit("/", 1)[-1]
        if texture and not _names_texture(material.name, texture):
            return texture
    return material.name


def _material_lines(model: Model, folder: Path, copy: bool) -> list[str]:
    """The material line of each material. With `copy`, the textures of the materials that triangles
    use are first put beside the written file (`textures.copy_texture`: a file of the same content
    already there is used as it is, one of other content is never replaced), and a material line that
    would not find its texture there (as `read` looks textures up) names the copy's file instead."""
    materials = model.materials
    used = np.bincount(model.mesh.material_ids[model.mesh.material_ids >= 0], minlength=len(materials))
    copies: dict[int, Path] = {}
    for i, m in enumerate(materials):
        embedded = m.image is not None and m.texture is None and used[i]
        if not embedded and not (copy and used[i] and m.texture is not None and m.texture.is_file()):
            continue
        try:
            if embedded:  # the image has no file of its own: it is always written beside the SMD
                copies[i] = save_texture_bytes(m.image, m.texture_name or f"{m.name}.png", folder)
            else:
                copies[i] = copy_texture(m.texture, folder)
        except OSError as e:
            if not folder.is_dir():
                raise folder_error(e, folder) from None
            log.warning("could not copy texture %s beside the SMD: %s", m.texture, e.strerror or e)
    lines = []
    for i, m in enumerate(materials):
        if not used[i]:  # no triangle names it: not written, nothing to warn about
            lines.append(m.name)
            continue
        line = _material_name(_material_line(m))
        copied = copies.get(i)
        if copied is not None:
            found = find_file(line, [folder], IMAGE_EXTENSIONS)
            if found is None or not os.path.samefile(found, copied):
                line = _material_name(copied.name)
        lines.append(line)
    return lines


def _checked_links(
    model: Model, skeleton: Skeleton, flavor: str, path: Path
) -> tuple[np.ndarray, np.ndarray]:
    ids, ws = _vertex_links(model.mesh, flavor, model.skeleton is not None and len(model.skeleton) > 0)
    if ids.size and (ids.min() < 0 or ids.max() >= len(skeleton)):
        raise MeshFormatError(
            f"cannot write vertex bone ids outside the skeleton's {len(skeleton)} bones", path
        )
    return ids, ws


def _triangles_text(
    model: Model, links: tuple[np.ndarray, np.ndarray], flavor: str, material_lines: list[str]
) -> str:
    mesh = model.mesh
    ids, ws = links
    n = mesh.vertex_count
    base = np.empty((n, 9))
    base[:, 0] = ids[:, 0]
    base[:, 1:4] = mesh.positions
    base[:, 4:7] = mesh.normals
    base[:, 7:9] = mesh.uvs
    vertex_fmt = "%d" + f" {_F}" * 8
    lines = np.empty(n, dtype=object)
    if flavor == "goldsrc":
        lines[:] = _format_rows(vertex_fmt, base)
    else:
        count = np.maximum((ws > 0).sum(axis=1), 1)
        for c in np.unique(count):  # at most 3 groups: one format per link count
            rows = np.flatnonzero(count == c)
            vals = np.empty((len(rows), 10 + 2 * c))
            vals[:, :9] = base[rows]
            vals[:, 9] = c
            vals[:, 10::2] = ids[rows, :c]
            vals[:, 11::2] = ws[rows, :c]
            lines[rows] = _format_rows(vertex_fmt + " %d" + f" %d {_F}" * int(c), vals)
    names = material_lines or ["default"]
    names_arr = np.array([*names, "default"], dtype=object)
    mat = np.where((mesh.material_ids >= 0) & (mesh.material_ids < len(names)), mesh.material_ids, len(names))
    # grouped by material, in the model's order, so that a reader meets the materials in that order
    order = np.argsort(mat, kind="stable")
    table = np.empty((mesh.triangle_count, 4), dtype=object)
    table[:, 0] = names_arr[mat[order]]
    table[:, 1:] = lines[mesh.triangles[order]]
    return "triangles\n" + "\n".join(table.ravel().tolist()) + "\nend\n"
