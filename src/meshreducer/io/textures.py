"""Texture files that writers copy beside the model they write: one lookup and one copy rule for every
format.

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
from pathlib import Path

from ._atomic import atomic_write

log = logging.getLogger(__name__)

_CHUNK = 1 << 20
_MAX_RENAMES = 1000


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
