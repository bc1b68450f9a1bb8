"""Wavefront MTL material libraries: read `newmtl`, `Kd`, `map_Kd` (and the `mmap_Kd` real exporters
write), find texture files the way artists' folders need it, write them back.

The statements this program does not use (`Ns`, `Ka`, `Ks`, `Ke`, `Ni`, `d`, `illum`, `map_Bump`, ...)
are kept on each `Material` as the file wrote them (`Material.extra_mtl`) and written back after the
ones the writer makes, so a round trip loses nothing; the files their texture statements name are
looked up when read (`Material.extra_textures`) and named again relative to the written MTL.

Texture statements carry options before the file name, and some exporters (Maya's `bump X.png -bm 1`)
put them after it; each option has a known number of arguments, so whatever is left is the file name,
spaces included. Texture files are looked up relative to the MTL file (`textures.find_file`).
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Callable, Sequence
from pathlib import Path

from .._logging import more_hint
from ..model import Material
from ._common import byte_order_mark, utf16_without_bom
from .textures import find_file

log = logging.getLogger(__name__)

# option -> (arguments always taken, most arguments: the extra ones only while they are numbers)
TEXTURE_OPTIONS: dict[str, tuple[int, int]] = {
    "-blendu": (1, 1),  # on | off
    "-blendv": (1, 1),  # on | off
    "-bm": (1, 1),  # bump multiplier
    "-boost": (1, 1),  # mip-map sharpness
    "-cc": (1, 1),  # colour correction on | off
    "-clamp": (1, 1),  # on | off
    "-imfchan": (1, 1),  # r | g | b | m | l | z
    "-mm": (1, 2),  # base [gain]
    "-o": (1, 3),  # origin offset u [v [w]]
    "-s": (1, 3),  # scale u [v [w]]
    "-t": (1, 3),  # turbulence u [v [w]]
    "-texres": (1, 1),  # resolution
    "-type": (1, 1),  # sphere | cube_top | ... (reflection maps)
}

DIFFUSE_MAPS = ("map_kd", "mmap_kd")  # the second is a misspelling Maya exports write
# Statements the writer makes itself: never carried over from `Material.extra_mtl` (no duplicates).
WRITTEN = ("newmtl", "kd", *DIFFUSE_MAPS)
# Texture statements besides map_* and mmap_*: their file names are relative to the MTL file.
_OTHER_TEXTURE_STATEMENTS = ("bump", "disp", "decal", "refl", "norm")

_TOKEN = re.compile(r"\S+")


def decode_text(raw: bytes, where: str) -> str:
    """UTF-8, or Latin-1 (with a warning) for the Windows code pages old exporters wrote names in."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        log.warning("%s: not UTF-8 text; read as Latin-1", where)
        return raw.decode("latin-1")


def decode_file(raw: bytes, where: str) -> str:
    """The text of a whole MTL file: as its byte order mark says (UTF-8, UTF-16 or UTF-32), else as
    `decode_text`. UTF-16 without a mark is recognised, read, and warned about (MTL problems are
    warnings: a model whose materials cannot be read is still a model)."""
    bom = byte_order_mark(raw)
    if bom is not None:
        codec, skip = bom
        return raw[skip:].decode(codec, errors="replace")
    encoding = utf16_without_bom(raw) if b"\x00" in raw[:4096] else None
    if encoding is not None:
        log.warning("%s: %s text without a byte order mark; read as %s", where, encoding, encoding)
        return raw.decode(encoding.lower(), errors="replace")
    return decode_text(raw, where)


def is_texture_statement(keyword: str) -> bool:
    """Whether an MTL statement names a texture file (map_Kd, map_Bump, bump, refl, ...)."""
    keyword = keyword.lower()
    return keyword.startswith(("map_", "mmap_")) or keyword in _OTHER_TEXTURE_STATEMENTS


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def split_texture_statement(arguments: str) -> tuple[str, dict[str, list[str]]]:
    """(file name, options) of the arguments of a `map_*`/`bump` statement, options before or after."""
    (start, end), options = _texture_name_span(arguments)
    return arguments[start:end], options


def _texture_name_span(arguments: str) -> tuple[tuple[int, int], dict[str, list[str]]]:
    """((start, end) of the file name in `arguments`, (0, 0) when there is none; options)."""
    tokens = list(_TOKEN.finditer(arguments))
    options: dict[str, list[str]] = {}
    name_spans: list[tuple[int, int]] = []
    i = 0
    while i < len(tokens):
        word = tokens[i].group()
        arity = TEXTURE_OPTIONS.get(word.lower())
        if arity is None:
            name_spans.append(tokens[i].span())
            i += 1
            continue
        least, most = arity
        args = [t.group() for t in tokens[i + 1 : i + 1 + least]]
        j = i + 1 + len(args)
        while len(args) < most and j < len(tokens) and _is_number(tokens[j].group()):
            args.append(tokens[j].group())
            j += 1
        options[word.lower()] = args
        i = j
    if not name_spans:
        return (0, 0), options
    return (name_spans[0][0], name_spans[-1][1]), options


def read_mtl(path: Path, search_folders: Sequence[Path] = ()) -> list[Material]:
    """Materials of an MTL file, in file order. Problems with the file are warnings, never errors: a
    model whose materials cannot be read is still a model. Textures are looked up next to the MTL file,
    then in `search_folders`; the caller reports those not found (`log_missing_textures`), once per
    model rather than once per texture."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        log.warning("%s: cannot read material library: %s", path, exc.strerror or exc)
        return []
    text = decode_file(raw, str(path)).replace("\r\n", "\n").replace("\r", "\n")
    folders = [Path(path).parent, *[f for f in search_folders if f != Path(path).parent]]
    materials: dict[str, Material] = {}
    current: Material | None = None
    diffuse_map: dict[str, tuple[int, str]] = {}  # material -> (priority, texture name)
    lines = text.split("\n")
    line_no = 0
    while line_no < len(lines):
        start = line_no + 1
        line = lines[line_no]
        line_no += 1
        while line.rstrip().endswith("\\") and line_no < len(lines):
            line = line.rstrip()[:-1] + " " + lines[line_no]
            line_no += 1
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        keyword, _, rest = stripped.partition(" ")
        if "\t" in keyword:
            keyword, _, more = keyword.partition("\t")
            rest = more + " " + rest
        keyword = keyword.lower()
        rest = rest.strip()
        where = f"{path}:{start}"
        if keyword == "newmtl":
            if rest in materials:
                log.warning("%s: material %r defined again; the later definition is kept", where, rest)
            current = Material(rest)
            materials[rest] = current
            diffuse_map.pop(rest, None)
        elif current is None:
            if keyword in ("kd", *DIFFUSE_MAPS):
                log.warning("%s: %r before any newmtl is ignored", where, keyword)
        elif keyword not in WRITTEN:  # Ns, Ka, illum, map_Bump, ...: kept as written
            current.extra_mtl.append(stripped)
            if is_texture_statement(keyword):
                (s, e), _ = _texture_name_span(rest)
                found = find_file(rest[s:e], folders) if e > s else None
                if found is not None:
                    current.extra_textures[rest[s:e]] = found
        elif keyword == "kd":
            values = rest.split()
            try:
                numbers = [float(v) for v in values]
            except ValueError:
                log.warning("%s: cannot read the colour %r; keeping %s", where, rest, current.diffuse)
                continue
            if len(numbers) == 1:
                numbers *= 3
            if len(numbers) < 3 or not all(map(_finite, numbers[:3])):
                log.warning("%s: cannot read the colour %r; keeping %s", where, rest, current.diffuse)
                continue
            current.diffuse = (numbers[0], numbers[1], numbers[2])
        elif keyword in DIFFUSE_MAPS:
            name, _ = split_texture_statement(rest)
            if not name:
                log.warning("%s: %s names no file", where, keyword)
                continue
            priority = DIFFUSE_MAPS.index(keyword)
            previous = diffuse_map.get(current.name)
            if previous is None or priority <= previous[0]:
                diffuse_map[current.name] = (priority, name)
    for material in materials.values():
        entry = diffuse_map.get(material.name)
        if entry is None:
            continue
        material.texture_name = entry[1]
        material.texture = find_file(entry[1], folders)
    return list(materials.values())


def log_missing_textures(where: object, materials: Sequence[tuple[Material, Path]]) -> None:
    """Say which textures of `materials` (each with the MTL file it comes from) were not found: one
    warning naming it when one is missing, else one warning with the count and the first name, the
    list going to INFO."""
    textured = [(m, library) for m, library in materials if m.texture_name]
    missing = [(m, library) for m, library in textured if m.texture is None]
    if not missing:
        return
    message = "%s: texture %r of material %r not found; the material keeps its colour"
    if len(missing) == 1:
        m, library = missing[0]
        log.warning(message, library, m.texture_name, m.name)
        return
    for m, library in missing:
        log.info(message, library, m.texture_name, m.name)
    log.warning(
        "%s: %d of %d textures not found (first: %s)%s",
        where,
        len(missing),
        len(textured),
        missing[0][0].texture_name,
        more_hint(log),
    )


def _finite(x: float) -> bool:
    return x == x and abs(x) != float("inf")


def texture_reference(texture: Path, folder: Path) -> str:
    """How an MTL file in `folder` names `texture`: relative with forward slashes where possible."""
    try:
        return Path(os.path.relpath(texture, folder)).as_posix()
    except ValueError:  # another drive on Windows
        return Path(texture).resolve().as_posix()


def extra_statements(material: Material, refer: Callable[[Path], str]) -> list[str]:
    """`material.extra_mtl` as the written MTL is to hold it: the statements the writer makes itself
    dropped (no second `map_Kd`), line breaks made blanks, and the file a texture statement names,
    where it was found, named as `refer(path)` says (relative to the written file, or a copy)."""
    out = []
    for line in material.extra_mtl:
        line = " ".join(line.splitlines()).strip()
        keyword, _, rest = line.replace("\t", " ").partition(" ")
        if not line or keyword.lower() in WRITTEN:
            continue
        if is_texture_statement(keyword):
            rest = line[len(keyword) :].strip()
            (s, e), _ = _texture_name_span(rest)
            found = material.extra_textures.get(rest[s:e]) if e > s else None
            if found is not None and Path(found).is_file():
                line = f"{keyword} {rest[:s]}{refer(Path(found))}{rest[e:]}"
        out.append(line)
    return out


def format_mtl(
    materials: Sequence[Material],
    texture_names: Sequence[str | None],
    extras: Sequence[Sequence[str]] | None = None,
) -> str:
    """The text of an MTL file: one `newmtl` per material with its `Kd` and, where given, `map_Kd`,
    then its `extras` (see `extra_statements`; by default its `extra_mtl` without the statements
    written above)."""
    if extras is None:
        extras = [extra_statements(m, lambda p: p.as_posix()) for m in materials]
    out = ["# written by MeshReducer\n"]
    for material, texture, more in zip(materials, texture_names, extras, strict=True):
        r, g, b = (float(c) for c in material.diffuse)
        out.append(f"\nnewmtl {material.name}\nKd {r!r} {g!r} {b!r}\n")
        if texture:
            out.append(f"map_Kd {texture}\n")
        out.extend(line + "\n" for line in more)
    return "".join(out)
