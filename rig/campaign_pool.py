"""The local executor of `rig campaign`: worker processes forked warm from the process's fork server
(`fork_server`: it imported the campaign's modules and loaded its compiled kernels once, in
`campaign_preload`), each ending with the campaign. A preload that fails leaves cold workers, which
load what they need.

Why each worker watches the campaign: its parent is the server, not the campaign, and a campaign
killed outright (SIGKILL, the OOM killer) told none of them: the workers waited on their queues
for ever, holding the server, the resource tracker and their semaphores. Each worker now watches
the campaign's process (a pidfd: no polling, and no mistaking a new process for it) and exits when
it is gone; the server and the tracker then follow by themselves.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import select
import signal
import threading
import time

from .fork_server import FOR_CAMPAIGNS, context, gone

POLL_S = 0.5  # where pidfds are missing: how often a worker looks for the campaign


def _exit_when_gone(pid: int) -> None:
    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        fd = None
    if fd is not None:
        select.select([fd], [], [])  # readable once the process has ended
    else:
        while not gone(pid):
            time.sleep(POLL_S)
    os._exit(1)


def _watch_campaign(pid: int) -> None:
    """A worker's initializer: end this worker when the campaign's process `pid` ends. And Python's
    SIGINT handler back (the fork server's forks start with it ignored): a Ctrl-C ends the running
    task at once."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Thread(target=_exit_when_gone, args=(pid,), name="watch-campaign", daemon=True).start()


def local_executor(jobs: int) -> cf.ProcessPoolExecutor:
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=context(FOR_CAMPAIGNS), initializer=_watch_campaign,
                                  initargs=(os.getpid(),))
