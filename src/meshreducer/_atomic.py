"""Atomic file writes: a failed save never destroys the file that was there.

The temporary file is created beside the target with ``os.open(..., 0o666)``, so the kernel applies
the process's umask (and any default ACL of the folder) exactly as for a file the user creates with
``touch``: no umask is read, so there is no ``os.umask(0)``-and-restore window during which another
thread would create files with the wrong mode. ``tempfile.mkstemp`` would give 0600 whatever the
umask. A file that already exists keeps its permission bits (copied onto the temporary file before
the rename); setuid/setgid/sticky bits are not carried over onto rewritten content.

Errors name what the user gave, never our temporary file: a missing output folder is a
`FileNotFoundError` whose ``filename`` is the folder and whose ``strerror`` says it does not exist.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import IO

_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0) | getattr(os, "O_NOFOLLOW", 0)
_NAME_ROOM = 200  # the target's name is cut to this in the temporary's: ".<name>.<8 hex>.tmp" fits 255


def folder_error(exc: OSError, folder: Path) -> OSError:
    """The error to raise when a file cannot be created in `folder`: it names the folder (as given)
    and, where the folder is missing or not a folder, says so in words."""
    shown = str(folder)
    if exc.errno == errno.ENOENT and not os.path.isdir(folder):
        return FileNotFoundError(errno.ENOENT, "the folder does not exist", shown)
    if exc.errno == errno.ENOTDIR:
        return NotADirectoryError(errno.ENOTDIR, "not a folder (a part of the path is a file)", shown)
    return OSError(exc.errno, exc.strerror or str(exc), shown)


def _existing_mode(path: Path) -> int | None:
    """Permission bits of the regular file at `path`, None when there is none."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return stat.S_IMODE(st.st_mode) & 0o777 if stat.S_ISREG(st.st_mode) else None


def _create_temporary(path: Path) -> tuple[int, Path]:
    folder = path.parent
    for _ in range(100):
        tmp = folder / f".{path.name[:_NAME_ROOM]}.{secrets.token_hex(4)}.tmp"
        try:
            return os.open(tmp, _FLAGS, 0o666), tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise folder_error(exc, folder) from None
    raise FileExistsError(errno.EEXIST, "no free name for a temporary file", str(folder))


@contextlib.contextmanager
def atomic_write(path: Path, mode: str = "w", **open_args) -> Iterator[IO]:
    """Open a temporary file beside `path`; on success rename it over `path`, on error remove it.

    A new file gets the mode the umask gives (0666 & ~umask); an existing one keeps its mode.
    """
    path = Path(path)
    keep_mode = _existing_mode(path)
    fd, tmp = _create_temporary(path)
    try:
        try:
            f = os.fdopen(fd, mode, **open_args)
        except BaseException:
            os.close(fd)
            raise
        with f:
            if keep_mode is not None and hasattr(os, "fchmod"):
                os.fchmod(f.fileno(), keep_mode)
            yield f
            f.flush()
            os.fsync(f.fileno())
        try:
            os.replace(tmp, path)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
