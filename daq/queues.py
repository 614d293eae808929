"""Taking what waits in a multiprocessing queue without blocking: the roles poll theirs once a cycle."""

from __future__ import annotations

import queue
from collections.abc import Iterator


def drain(q) -> Iterator:
    """Every item queued now, oldest first; stops at the first empty read (never waits)."""
    while True:
        try:
            yield q.get_nowait()
        except queue.Empty:
            return
