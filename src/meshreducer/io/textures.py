"""Texture files: one lookup for every reader (and the SMD writer), one copy rule for every writer.

`find_file(name, folders, extensions)` is the file a model's texture (or an OBJ's material library)
`name` means: looked up relative to the model's folder (`folders`, in turn), as written, else
case-insensitively part by part (Windows backslashes are separators), else by its base name alone;
with `extensions` (an SMD's material line, which studiomdl also looks up with an image extension
added or replacing its own), ``name.ext`` and ``stem.ext`` are tried next, in that order.

`copy_texture(source, folder)` puts `source` into `folder` under its own file name and returns the path
that the written model is to name. A file of that name already there (compared case-insensitively, as
the readers look textures up, so that Windows folders behave the same) is used as it is when its
content is the same (size first, then bytes): writing a second LOD beside the first copies nothing and
says nothing. A file of that name with other content is never replaced (it may be the user's, or another
model's texture): the copy gets the first free name ``stem_1.ext``, ``stem_2.ext``, ... (or one that
already holds the same content), with a warning naming both. Copies go through `atomic_write`, so they
get the umask's mode like every file written, and a missing folder is an error naming the folder.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from .._atomic import atomic_write

log = logging.getLogger(__name__)

_CHUNK = 1 << 20
_MAX_RENAMES = 1000

# The image files studiomdl takes for an SMD material line without its extension (GoldSrc: .bmp).
IMAGE_EXTENSIONS = (".bmp", ".tga", ".png", ".jpg")


def find_file(name: str, folders: Iterable[Path], extensions: Sequence[str] = ()) -> Path | None:
    """The existing file `name` means, looked up from `folders` (see the module docstring): an
    absolute, normalised path, or None when nothing matches. Every form of the name is tried where
    it points before any is tried by its base name alone."""
    folders = list(folders)
    names = [n for n in _with_extensions(name, extensions) if n]
    for find in (_find_as_written, _find_by_base_name):
        for candidate in names:
            found = find(candidate, folders)
            if found is not None:
                return Path(os.path.abspath(found))
    return None


def _with_extensions(name: str, extensions: Sequence[str]) -> list[str]:
    """`name` without blanks and quotes around it, with forward slashes; then + each extension, then
    its stem + each (when it has one)."""
    cleaned = name.strip().strip('"').replace("\\", "/")
    if not extensions:
        return [cleaned]
    base = cleaned.rsplit("/", 1)[-1]
    folder = cleaned[: len(cleaned) - len(base)]
    stem, dot, _ = base.rpartition(".")
    names = [cleaned] + [cleaned + x for x in extensions]
    if dot and stem:
        names += [folder + stem + x for x in extensions]
    return names


def _child_case_insensitive(folder: Path, name: str) -> Path | None:
    exact = folder / name
    if exact.exists() or name in ("", ".", ".."):
        return exact
    try:
        entries = os.listdir(folder)
    except OSError:
        return None
    low = name.lower()
    for entry in entries:
        if entry.lower() == low:
            return folder / entry
    return None


def _walk_case_insensitive(start: Path, parts: Sequence[str]) -> Path | None:
    current = start
    for part in parts:
        found = _child_case_insensitive(current, part)
        if found is None:
            return None
        current = found
    return current if current.is_file() else None


def _find_as_written(cleaned: str, folders: list[Path]) -> Path | None:
    """`cleaned` (see `_with_extensions`) where it points: absolute, or relative to each folder."""
    as_path = Path(cleaned)
    if as_path.is_absolute():
        if as_path.is_file():
            return as_path
        return _walk_case_insensitive(Path(as_path.anchor), as_path.parts[1:])
    parts = [p for p in cleaned.split("/") if p]
    for folder in folders:
        found = _walk_case_insensitive(folder, parts)
        if found is not None:
            return found
    return None


def _find_by_base_name(cleaned: str, folders: list[Path]) -> Path | None:
    """The base name of `cleaned` in each folder."""
    base = cleaned.rsplit("/", 1)[-1]
    if ":" in base:  # a drive letter with no slash: "C:texture.png"
        base = base.split(":")[-1]
    for folder in folders:
        found = _walk_case_insensitive(folder, [base])
        if found is not None:
            return found
    return None


def _entries(folder: Path) -> dict[str, str]:
    """Lower-cased name -> name of the entries of `folder` ({} when it cannot be listed: the copy then
    fails with the folder's error)."""
    try:
        return {name.lower(): name for name in os.listdir(folder)}
    except OSError:
        return {}


def same_content(a: Path, b: Path) -> bool:
    """Whether files `a` and `b` hold the same bytes: the same file, or sizes equal and then bytes."""
    try:
        sa, sb = os.stat(a), os.stat(b)
    except OSError:
        return False
    if os.path.samestat(sa, sb):
        return True
    if sa.st_size != sb.st_size:
        return False
    with open(a, "rb") as fa, open(b, "rb") as fb:
        while True:
            ca, cb = fa.read(_CHUNK), fb.read(_CHUNK)
            if ca != cb:
                return False
            if not ca:
                return True


def copy_texture(source: str | os.PathLike[str], folder: str | os.PathLike[str]) -> Path:
    """Copy texture `source` into `folder` (see the module docstring for the rule); the path of the
    file in `folder` that holds it. Raises OSError when `source` cannot be read or `folder` written."""
    source, folder = Path(source), Path(folder)
    entries = _entries(folder)
    stem, suffix = source.stem, source.suffix
    for n in range(_MAX_RENAMES):
        name = source.name if n == 0 else f"{stem}_{n}{suffix}"
        existing = entries.get(name.lower())
        if existing is None:
            target = folder / name
            with open(source, "rb") as src, atomic_write(target, "wb") as out:
                while chunk := src.read(_CHUNK):
                    out.write(chunk)
            break
        target = folder / existing
        if same_content(target, source):
            break
    else:
        raise FileExistsError(f"{folder}: {_MAX_RENAMES} files named like {source.name}; none is free")
    if n:
        log.warning(
            "%s: %s already exists with other content; texture %s copied as %s",
            folder,
            entries[source.name.lower()],
            source,
            target.name,
        )
    return target


def save_texture_bytes(data: bytes, name: str, folder: str | os.PathLike[str]) -> Path:
    """Write an embedded image (`data`, as a glTF holds it) into `folder` as `name`, by the same rule as
    `copy_texture`: a file there with the same bytes is used as it is, one with other bytes is left
    alone and the image goes to ``stem_1.ext`` (with a warning). Raises OSError when `folder` cannot
    be written."""
    folder = Path(folder)
    entries = _entries(folder)
    stem, suffix = Path(name).stem, Path(name).suffix
    for n in range(_MAX_RENAMES):
        candidate = name if n == 0 else f"{stem}_{n}{suffix}"
        existing = entries.get(candidate.lower())
        if existing is None:
            target = folder / candidate
            with atomic_write(target, "wb") as out:
                out.write(data)
            break
        target = folder / existing
        if _holds(target, data):
            break
    else:
        raise FileExistsError(f"{folder}: {_MAX_RENAMES} files named like {name}; none is free")
    if n:
        log.warning(
            "%s: %s already exists with other content; the embedded texture is written as %s",
            folder,
            entries[name.lower()],
            target.name,
        )
    return target


def _holds(path: Path, data: bytes) -> bool:
    try:
        if os.stat(path).st_size != len(data):
            return False
        return path.read_bytes() == data
    except OSError:
        return False
