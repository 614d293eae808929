"""The local executor of `rig campaign`: worker processes forked warm from a server that imported
the campaign's modules and loaded its compiled kernels once (`campaign_preload`), each ending with
the campaign.

Why forked: a spawned worker spent about 1.9 s before its first result (1.1 s of imports, 0.8 s
loading the cached kernels), after the parent's own start and one after the other, on a campaign
whose tasks take 15-70 ms each. multiprocessing's forkserver does that work once, in a server
started before the parent reads the spec (`prestart`: the two overlap on two cores), and every
worker is a fork of it. A preload that fails leaves cold workers, which load what they need.

Why each worker watches the campaign: its parent is the server, not the campaign, and a campaign
killed outright (SIGKILL, the OOM killer) told none of them: the workers waited on their queues
for ever, holding the server, the resource tracker and their semaphores. Each worker now watches
the campaign's process (a pidfd: no polling, and no mistaking a new process for it) and exits when
it is gone; the server and the tracker then follow by themselves.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import select
import threading
import time
from multiprocessing import forkserver

PRELOAD = "rig.campaign_preload"
POLL_S = 0.5  # where pidfds are missing: how often a worker looks for the campaign


def _context():
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([PRELOAD])
    return ctx


def prestart() -> None:
    """Start the fork server now; its preload runs while the caller goes on (a no-op once running)."""
    _context()
    forkserver.ensure_running()


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _exit_when_gone(pid: int) -> None:
    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        fd = None
    if fd is not None:
        select.select([fd], [], [])  # readable once the process has ended
    else:
        while not _gone(pid):
            time.sleep(POLL_S)
    os._exit(1)


def _watch_campaign(pid: int) -> None:
    """A worker's initializer: end this worker when the campaign's process `pid` ends."""
    threading.Thread(target=_exit_when_gone, args=(pid,), name="watch-campaign", daemon=True).start()


def local_executor(jobs: int) -> cf.ProcessPoolExecutor:
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=_context(), initializer=_watch_campaign,
                                  initargs=(os.getpid(),))
