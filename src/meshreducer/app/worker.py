"""The reduction running off the GUI thread, so that the window keeps drawing and the animation keeps playing.

The simplifier's kernels release the GIL (numba ``nogil=True``), so a plain QThread is enough; results
and progress come back to the GUI thread through queued signals.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from PySide6.QtCore import QThread, Signal

from ..errors import Cancelled
from ..model import Model

log = logging.getLogger(__name__)

Simplifier = Callable[..., Model]

# Running workers are kept here, not by their window: Qt aborts the process when a QThread object is
# destroyed while its thread runs (a window closed during a reduction the kernel cannot stop at once).
_running: set[ReductionWorker] = set()


def wait_for_workers(timeout_ms: int = 30_000) -> bool:
    """Cancel every running reduction and wait for the threads; True when all ended."""
    for w in list(_running):
        w.cancel()
    return all(w.wait(timeout_ms) for w in list(_running))


def default_simplifier() -> Simplifier:
    from ..simplify.api import simplify

    return simplify


class ReductionWorker(QThread):
    """Runs ``simplify(model, ratio=..., method=..., progress=..., cancel=...)`` once.

    Exactly one of `succeeded`, `failed` or `cancelled` is emitted at the end, then QThread's `finished`.
    """

    progressed = Signal(float)
    succeeded = Signal(object)  # the reduced Model
    failed = Signal(str)  # a message for the user
    cancelled = Signal()

    def __init__(
        self, model: Model, ratio: float, method: str, simplifier: Simplifier | None = None, parent=None
    ):
        super().__init__(parent)
        self.model = model
        self.ratio = ratio
        self.method = method
        self._simplifier = simplifier
        self._cancel = threading.Event()
        self._percent = -1

    def start(self, *args) -> None:
        _running.add(self)
        self.finished.connect(lambda: _running.discard(self))
        super().start(*args)

    def cancel(self) -> None:
        self._cancel.set()

    def _progress(self, fraction: float) -> None:
        # one queued signal per percent: a simplifier may report far more often than the bar can show
        percent = int(fraction * 100)
        if percent != self._percent:
            self._percent = percent
            self.progressed.emit(fraction)

    def run(self) -> None:
        try:
            simplifier = self._simplifier or default_simplifier()
            result = simplifier(
                self.model,
                ratio=self.ratio,
                method=self.method,
                progress=self._progress,
                cancel=self._cancel,
            )
        except Cancelled:
            self.cancelled.emit()
        except Exception as e:  # any failure must reach the user as a message, not kill the thread silently
            log.exception("reduction failed")
            self.failed.emit(str(e) or type(e).__name__)
        else:
            if self._cancel.is_set():
                self.cancelled.emit()
            else:
                self.succeeded.emit(result)
