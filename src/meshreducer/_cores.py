"""The cores this process may run on: a container, `taskset` or a batch worker pinned to its own core
may allow fewer than the machine has."""

from __future__ import annotations

import os


def cores() -> list[int]:
    """Their numbers (none where the system does not say)."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []


def core_count() -> int:
    """How many there are (the machine's count where the system does not say which)."""
    return len(cores()) or os.cpu_count() or 1
