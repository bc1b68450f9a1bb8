"""The MeshReducer desktop viewer (PySide6 + moderngl): ``meshreducer view [FILE] [--anim A.smd ...]``;
with no FILE it opens the built-in sample, animating.

Importing this package does not import Qt; `run` does.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterable, Sequence
from os import PathLike

__all__ = ["run"]


def run(
    path: str | PathLike[str] | None = None,
    animations: Iterable[str | PathLike[str]] = (),
    argv: Sequence[str] | None = None,
) -> int:
    """Open the window (with `path` and its animation SMDs loaded) and run until it closes; the exit status."""
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    from .. import __version__
    from .gl_view import configure_default_format
    from .main_window import MainWindow
    from .settings import APPLICATION, ORGANIZATION
    from .worker import wait_for_workers

    configure_default_format()
    app = QApplication.instance() or QApplication(list(argv) if argv is not None else sys.argv[:1])
    app.setOrganizationName(ORGANIZATION)
    app.setApplicationName(APPLICATION)
    app.setApplicationVersion(__version__)
    window = MainWindow()
    window.show()
    previous_handler, wake = _quit_on_interrupt(app)
    animations = list(animations)
    if path is not None:
        # once the window is on screen, so that an error's message box has a parent to sit on
        QTimer.singleShot(0, lambda: window.open_path(path, animations))
    elif animations:
        QTimer.singleShot(
            0,
            lambda: window.show_error("Add animation", "Animations need a reference model: give a FILE too."),
        )
    else:
        QTimer.singleShot(0, window.open_sample)
    try:
        status = int(app.exec())
    finally:
        wake.stop()
        signal.signal(signal.SIGINT, previous_handler)
    wait_for_workers()
    return status


def _quit_on_interrupt(app):
    """Ctrl+C in the terminal closes the window (Python sees signals only between Qt events).

    Returns the previous SIGINT handler and the timer that wakes Python up."""
    from PySide6.QtCore import QTimer

    previous = signal.signal(signal.SIGINT, lambda *_: app.closeAllWindows())
    timer = QTimer(app)
    timer.timeout.connect(lambda: None)
    timer.start(250)
    return previous, timer
