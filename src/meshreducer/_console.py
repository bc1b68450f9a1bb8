"""What the command line shows while it works, on stderr: progress bars, the first-run kernel notice.

Terminal presentation only; the commands are in `meshreducer.cli`, the work in the library.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Callable


class Progress:
    """The progress bar of one stage of work on stderr (tqdm: percentage, elapsed time, ETA).

    Hidden with --quiet and when stderr is not a terminal, where \r-redrawn bars would only litter a
    log; the summary line says what was done.
    """

    def __init__(self, quiet: bool = False, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = not quiet and self.stream.isatty()
        self._bar = None

    def stage(self, label: str) -> Callable[[float], None]:
        self.close()
        if self.enabled:
            from tqdm import tqdm

            self._bar = tqdm(
                total=100,
                desc=f"{label:<9}",
                file=self.stream,
                leave=False,
                bar_format="{desc} {percentage:3.0f}%|{bar:30}| {elapsed}<{remaining}",
            )
        return self

    def __call__(self, fraction: float) -> None:
        if self._bar is not None:
            self._bar.n = round(max(0.0, min(1.0, fraction)) * 100, 1)
            self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


NOTICE = "meshreducer: first run: "  # every line of the kernel notice starts so (scripts can filter it)


def count(n: int, thing: str) -> str:
    """'1 model', '2 models': a count and its thing, in the plural where it is not one."""
    return f"{n:,} {thing}" + ("" if n == 1 else "s")


class KernelNotice(logging.Handler):
    """Says once on stderr that a first run is compiling kernels, and how far it has got.

    The library logs each compile to ``meshreducer.kernels`` (see `meshreducer._jit`); this turns those
    records into one opening line, a live line on a terminal (kernels compiled, time, the one under
    way) and one closing line, so that a first run is never a silent minute.
    """

    def __init__(self, stream=None):
        super().__init__(logging.DEBUG)
        self.stream = stream or sys.stderr
        self.started: float | None = None
        self.compiled = 0
        self._bar = None
        self._ticker: threading.Timer | None = None

    def emit(self, record: logging.LogRecord) -> None:
        if self.started is None:
            self.started = time.perf_counter()
            self._say(
                f"{NOTICE}compiling the kernels this command needs "
                "(once; later runs load them from the cache)"
            )
            if self.stream.isatty():
                from tqdm import tqdm

                self._bar = tqdm(
                    desc="kernels", unit=" compiled", file=self.stream, leave=False, miniters=1,
                    bar_format="{desc}: {n} compiled, {elapsed}{postfix}",
                )  # fmt: skip
                self._tick()
        if record.levelno == logging.INFO:  # a compile starts
            if self._bar is not None:
                self._bar.set_postfix_str(str(record.args[0]) if record.args else "", refresh=True)
        else:
            self.compiled += 1
            if self._bar is not None:
                self._bar.update(1)

    def _say(self, line: str) -> None:
        """A line above any progress bars on screen (tqdm redraws them below it)."""
        from tqdm import tqdm

        tqdm.write(line, file=self.stream)

    def _tick(self) -> None:
        """Redraw the live line every half second: one kernel can take ten seconds to compile."""
        if self._bar is None:
            return
        self._bar.refresh()
        self._ticker = threading.Timer(0.5, self._tick)
        self._ticker.daemon = True
        self._ticker.start()

    def finish(self) -> None:
        if self.started is None:
            return
        bar, self._bar = self._bar, None
        if self._ticker is not None:
            self._ticker.cancel()
        if bar is not None:
            bar.close()
        self._say(
            f"{NOTICE}compiled {count(self.compiled, 'kernel')} in {time.perf_counter() - self.started:.0f} s"
        )
        self.started = None
        self.compiled = 0


class CompileClock(logging.Handler):
    """Within a `with` block, the seconds spent compiling kernels (the library logs each compile to
    ``meshreducer.kernels``): `seconds` for the last block, `total` for all of them."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.seconds = 0.0
        self.total = 0.0

    def emit(self, record: logging.LogRecord) -> None:
        if record.levelno == logging.DEBUG and len(record.args or ()) == 2:  # "compiled %s in %.1f s"
            self.seconds += float(record.args[1])

    def __enter__(self) -> CompileClock:
        self.seconds = 0.0
        logging.getLogger("meshreducer.kernels").addHandler(self)
        return self

    def __exit__(self, *exc) -> None:
        logging.getLogger("meshreducer.kernels").removeHandler(self)
        self.total += self.seconds
