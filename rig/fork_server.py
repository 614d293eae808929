"""The process's fork server (multiprocessing's forkserver): the session's roles and the campaign's
workers are forks of one server that imported what they run and loaded their compiled kernels once.

Why: spawned, each role of a session imported numpy, numba, h5py and the project and loaded its
kernels itself, one after the other (the emulator gives the ports the real-time process opens, which
makes the rings the logger and the viewer read): a 1 s session's first tick came 5.3 s after its
supervisor began. A campaign's spawned worker spent 1.9 s before its first result, on tasks of
15-70 ms. The server does that work once, started early (`prestart`: the `rig` command starts it for `rig
run` and a local `rig campaign` before the command line's imports, `rig.launch`, and the two overlap
on two cores).

A process has one fork server, preloaded for whichever asked first: a session's (`FOR_SESSIONS`)
preloads the campaign's modules too (0.05 s more), so a campaign after a session in one process
still gets warm workers; a campaign's (`FOR_CAMPAIGNS`) leaves the roles' out (0.5-0.9 s of the
campaign's start), and a session after a campaign in one process has roles that import their own
modules after the fork. What a fork inherits is the server's, from when it started: its working
directory, environment and resource limits (paths are made absolute before they are passed).

The server's socket lives in a scratch directory named with the process's pid (`scratch_dir`): under
multiprocessing's own name (pymp-...) a process killed outright (SIGKILL runs no clean-up) left it in
/tmp for good; the next `rig run` or `rig campaign` removes those of processes that are gone.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import tempfile
from multiprocessing import forkserver, util
from pathlib import Path

# in this order: campaign_preload warms the kernels the roles share and freezes the heap last
FOR_SESSIONS = ["rig.role_preload", "rig.campaign_preload"]
FOR_CAMPAIGNS = ["rig.campaign_preload"]
# the fork server's socket lives in the scratch directory: a Unix socket's path has room for 107
# bytes, and multiprocessing names it listener-XXXXXXXX (17) in there
UNIX_PATH_ROOM = 107 - 18
# a scratch directory: the prefix, its kind, the process's pid and mkdtemp's random part (short: see
# UNIX_PATH_ROOM)
SCRATCH_PREFIX = "rig-"
SCRATCH_KINDS = ("mp", "dask")


def scratch_dir(kind: str) -> str:
    """A new temporary directory of this process's (`kind`: one of SCRATCH_KINDS), named with its pid
    so that a later run can remove it if this one is killed outright."""
    return tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{kind}-{os.getpid()}-")


def remove_stale_scratch() -> int:
    """Remove the scratch directories of processes that are gone (their pid no longer runs); returns
    how many. A pid that runs again (reused) keeps its directory: it is not ours to judge."""
    removed = 0
    root = Path(tempfile.gettempdir())
    for path in root.glob(f"{SCRATCH_PREFIX}*-*-*"):
        parts = path.name[len(SCRATCH_PREFIX):].split("-", 2)
        if len(parts) != 3 or parts[0] not in SCRATCH_KINDS or not parts[1].isdigit() or not path.is_dir():
            continue  # (not one of ours)
        if int(parts[1]) != os.getpid() and gone(int(parts[1])):
            shutil.rmtree(path, ignore_errors=True)
            removed += 1
    return removed


def gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _scratch_tempdir() -> None:
    """multiprocessing's own temporary directory (the fork server's socket, a pool's files) as one of
    this process's scratch directories, removed at exit as multiprocessing removes its own."""
    config = multiprocessing.current_process()._config
    if config.get("tempdir") is None:
        path = scratch_dir("mp")
        if len(path) > UNIX_PATH_ROOM:  # its sockets would not fit: multiprocessing's own name then
            os.rmdir(path)
            return
        config["tempdir"] = path
        util.Finalize(None, shutil.rmtree, args=(path, True), exitpriority=-100)


def _ensure_running() -> None:
    """The server started with SIGINT blocked (the mask is inherited across its exec): a Ctrl-C at a
    terminal reaches every process of the group, and one while the server started up and preloaded
    printed its KeyboardInterrupt traceback under the caller's own message. Each preload ignores it
    and unblocks it first (what came meanwhile is dropped); the caller's Ctrl-C stays pending while
    blocked, and is delivered when the mask is put back."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        forkserver.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def context(preload: list[str]):
    """The start method of the session's roles (preload FOR_SESSIONS) or the campaign's workers
    (FOR_CAMPAIGNS), its server running (with the preload it was first started with)."""
    _scratch_tempdir()
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(preload)
    _ensure_running()
    return ctx


def prestart(preload: list[str]) -> None:
    """Start the fork server now: its preload runs while the caller goes on (a no-op once running)."""
    remove_stale_scratch()
    context(preload)
