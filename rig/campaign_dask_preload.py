"""Preloaded into each Dask worker process of a campaign's LocalCluster (`--executor dask`).

Ctrl-C reaches every process of the terminal's group. The campaign (the parent) handles it: it
closes the cluster, which ends the workers. A worker that took it too printed its own
KeyboardInterrupt and CancelledError tracebacks, about 70 lines before "interrupted". Each worker
therefore ignores SIGINT. The nannies run in the parent's process and are not touched. Closing the
cluster cancels the tasks still running, and each worker then logged a warning of its own for each
("Async instruction for <Task cancelled ...> ended with CancelledError"): what the campaign asked
for, not news, so those records are dropped (the workers' other warnings stay).
"""

from __future__ import annotations

import logging
import signal
import threading

CANCELLED = "ended with CancelledError"


class CancelledByTheCampaign(logging.Filter):
    """Drops the worker's record of a task the campaign cancelled."""

    def filter(self, record: logging.LogRecord) -> bool:
        return CANCELLED not in record.getMessage()


def dask_setup(worker) -> None:
    # (signal handlers can be set only from the main thread; elsewhere the default stays)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed.worker.state_machine").addFilter(CancelledByTheCampaign())
