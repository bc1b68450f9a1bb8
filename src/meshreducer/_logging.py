"""Warnings a person can read: a warning that repeats within one file is logged once, then summed up.

The readers and writers log a warning per problem they meet (per line, per name, per texture). Around
the read or write of one file, `summarised(where)` lets the first warning of each message template
(``record.msg``, before its ``%`` arguments) through, demotes the repeats to INFO (so ``-v`` still
lists every one) and ends with one line per template::

    model.obj: 99 more like "model.obj:12: unknown statement 'foo' ignored"; -v lists them

The filter, `REPEATS`, is installed on the loggers that take part (`collapse_repeats`) once; outside a
`summarised` block it lets everything through. The collector of a block lives in a context variable,
so each thread (the viewer loads in a worker thread) and each call has its own, and nothing is left
over when the block ends.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field

log = logging.getLogger("meshreducer.io")

MORE_HINT = "; -v lists them"  # the CLI's -v shows INFO, where the repeats went


@dataclass
class _Template:
    """The first warning of one message template and how many more came."""

    logger: str
    first: str
    more: int = 0


@dataclass
class _Collector:
    templates: dict[tuple[str, str], _Template] = field(default_factory=dict)

    def admit(self, record: logging.LogRecord) -> bool:
        """Whether `record` goes on to the handlers: the first of its template as it is, a repeat as
        INFO where the logger shows INFO."""
        if record.levelno != logging.WARNING or getattr(record, "summarised", False):
            return True
        record.summarised = True  # a filter installed twice must not count a record twice
        key = (record.name, str(record.msg))
        seen = self.templates.get(key)
        if seen is None:
            self.templates[key] = _Template(record.name, record.getMessage())
            return True
        seen.more += 1
        # The level was checked for WARNING before the filters ran; handlers above only check their own.
        if not logging.getLogger(record.name).isEnabledFor(logging.INFO):
            return False
        record.levelno = logging.INFO
        record.levelname = logging.getLevelName(logging.INFO)
        return True


_current: ContextVar[_Collector | None] = ContextVar("meshreducer_log_collector", default=None)


class _RepeatFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        collector = _current.get()
        return True if collector is None else collector.admit(record)


REPEATS = _RepeatFilter()


def collapse_repeats(logger: logging.Logger) -> None:
    """Let `summarised` blocks collapse the warnings of `logger` (done once, at import)."""
    logger.addFilter(REPEATS)


def more_hint(logger: logging.Logger) -> str:
    """``"; -v lists them"`` when `logger` hides INFO, else nothing (the lines are shown)."""
    return "" if logger.isEnabledFor(logging.INFO) else MORE_HINT


@contextmanager
def summarised(where: object) -> Iterator[None]:
    """Collapse the repeated warnings logged inside the block (on loggers given to `collapse_repeats`)
    and end with one ``<where>: N more like "<first>"`` warning per repeated template, also when the
    block raises. Blocks may nest: the innermost one collects."""
    collector = _Collector()
    token = _current.set(collector)
    try:
        yield
    finally:
        _current.reset(token)
        for t in collector.templates.values():
            if t.more:
                log.warning(
                    '%s: %d more like "%s"%s', where, t.more, t.first, more_hint(logging.getLogger(t.logger))
                )
