"""The exceptions the library raises at its boundaries.

Everything that is wrong with a user's file is a `MeshFormatError` (a `ValueError`), whose message
names the file and, where one is known, the line: ``"model.smd:120: vertex line has 8 numbers, expected 9"``.
The CLI turns it into that one line on stderr and exit status 2.
"""

from __future__ import annotations

from os import PathLike


class MeshFormatError(ValueError):
    """A file that cannot be read as the format its name says (or cannot be written)."""

    def __init__(self, message: str, path: str | PathLike[str] | None = None, line: int | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.reason = message
        where = ""
        if self.path is not None:
            where = self.path if line is None else f"{self.path}:{line}"
        super().__init__(f"{where}: {message}" if where else message)


class SkeletonMismatchError(MeshFormatError):
    """An animation names a bone that the reference skeleton does not have."""


class SimplifyError(ValueError):
    """Arguments to `simplify()` that cannot be satisfied (no target, a target out of range)."""


class Cancelled(Exception):
    """Raised by long operations when their `cancel` event is set."""
