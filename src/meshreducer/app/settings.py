"""Settings kept between runs (QSettings): the recent files list."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QSettings

ORGANIZATION = "MeshReducer"
APPLICATION = "MeshReducer"


def open_settings() -> QSettings:
    """The user's settings file (an INI file on every system, so that tests can redirect it with setPath)."""
    return QSettings(QSettings.Format.IniFormat, QSettings.Scope.UserScope, ORGANIZATION, APPLICATION)


class RecentFiles:
    """Most recent first, no duplicates, at most `limit`; files that vanished are dropped when listed."""

    key = "recentFiles"

    def __init__(self, settings: QSettings, limit: int = 10):
        self.settings = settings
        self.limit = limit

    def paths(self) -> list[Path]:
        value = self.settings.value(self.key, [])
        if isinstance(value, str):  # QSettings gives a lone string for a one-item list in INI files
            value = [value]
        return [Path(v) for v in value or [] if v and Path(v).is_file()]

    def add(self, path: str | Path) -> None:
        p = str(Path(path).resolve())
        rest = [str(q) for q in self.paths() if str(q) != p]
        self._store([p, *rest][: self.limit])

    def remove(self, path: str | Path) -> None:
        p = str(Path(path).resolve())
        self._store([str(q) for q in self.paths() if str(q) != p])

    def clear(self) -> None:
        self._store([])

    def _store(self, values: list[str]) -> None:
        self.settings.setValue(self.key, values)
        self.settings.sync()
