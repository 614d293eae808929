"""Preloaded into each Dask worker process of a campaign's LocalCluster (`--executor dask`).

Ctrl-C reaches every process of the terminal's group. The campaign (the parent) handles it: it
closes the cluster, which ends the workers. A worker that took it too printed its own
KeyboardInterrupt and CancelledError tracebacks, about 70 lines before "interrupted". Each worker
therefore ignores SIGINT. The nannies run in the parent's process and are not touched.
"""

from __future__ import annotations

import signal
import threading


def dask_setup(worker) -> None:
    # (signal handlers can be set only from the main thread; elsewhere the default stays)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
