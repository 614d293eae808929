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
import shutil
import tempfile
import threading
import time
from multiprocessing import forkserver, util
from pathlib import Path

PRELOAD = "rig.campaign_preload"
POLL_S = 0.5  # where pidfds are missing: how often a worker looks for the campaign
# the fork server's socket lives in the pool's directory: a Unix socket's path has room for 107
# bytes, and multiprocessing names it listener-XXXXXXXX (17) in there
UNIX_PATH_ROOM = 107 - 18
# a scratch directory: the prefix, its kind, the campaign's pid and mkdtemp's random part (short: see
# UNIX_PATH_ROOM)
SCRATCH_PREFIX = "rig-"
SCRATCH_KINDS = ("mp", "dask")


def scratch_dir(kind: str) -> str:
    """A new temporary directory of this campaign's (`kind`: one of SCRATCH_KINDS), named with its pid
    so that a later campaign can remove it if this one is killed outright (SIGKILL runs no clean-up)."""
    return tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{kind}-{os.getpid()}-")


def remove_stale_scratch() -> int:
    """Remove the scratch directories of campaigns that are gone (their pid no longer runs); returns
    how many. A pid that runs again (reused) keeps its directory: it is not ours to judge."""
    removed = 0
    root = Path(tempfile.gettempdir())
    for path in root.glob(f"{SCRATCH_PREFIX}*-*-*"):
        parts = path.name[len(SCRATCH_PREFIX):].split("-", 2)
        if len(parts) != 3 or parts[0] not in SCRATCH_KINDS or not parts[1].isdigit() or not path.is_dir():
            continue  # (not one of ours)
        if int(parts[1]) != os.getpid() and _gone(int(parts[1])):
            shutil.rmtree(path, ignore_errors=True)
            removed += 1
    return removed


def _pool_tempdir() -> None:
    """multiprocessing's own temporary directory (the fork server's socket, the pool's files) as one
    of the campaign's scratch directories: under its default name (pymp-...) a campaign killed
    outright left it in /tmp for good. Removed at exit as multiprocessing removes its own."""
    config = multiprocessing.current_process()._config
    if config.get("tempdir") is None:
        path = scratch_dir("mp")
        if len(path) > UNIX_PATH_ROOM:  # its sockets would not fit: multiprocessing's own name then
            os.rmdir(path)
            return
        config["tempdir"] = path
        util.Finalize(None, shutil.rmtree, args=(path, True), exitpriority=-100)


def _context():
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([PRELOAD])
    return ctx


def prestart() -> None:
    """Start the fork server now; its preload runs while the caller goes on (a no-op once running)."""
    remove_stale_scratch()
    _pool_tempdir()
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
    _pool_tempdir()
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=_context(), initializer=_watch_campaign,
                                  initargs=(os.getpid(),))
