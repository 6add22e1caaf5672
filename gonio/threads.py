"""How many threads a run, a projection or a layout uses: ``threads = 0`` is every core this process may use."""

from __future__ import annotations

import os


def resolve_threads(threads: int) -> int:
    """``threads`` if positive, else the cores this process may run on (its affinity, else the machine's)."""
    if threads > 0:
        return threads
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1
