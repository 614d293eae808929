"""The web viewer's guard: runs the `rerun` web viewer as its child, in a process group of its own,
and ends that whole group when the session's supervisor is gone, even when it was killed outright.
Neither the `rerun` launcher nor the viewer binary it starts watch their parent, so without this a
supervisor killed by SIGKILL or the OOM killer left the web viewer serving on its ports.

    python -m viewer.web_guard <rerun program> <its arguments...>

SIGTERM (what `WebViewer.stop()` sends) ends the group the same way."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil

from daq.parent import ParentWatch

POLL_S = 0.2  # how soon a supervisor's death is noticed
GRACE_S = 10.0  # SIGTERM, then this long, then SIGKILL


def group_members(pgid: int) -> list[int]:
    """The live processes of a process group other than this one. The viewer binary is re-parented
    when the launcher ends, so it is found by its group, not as a child."""
    found = []
    for p in psutil.process_iter(["pid", "status"]):
        try:
            if p.pid != os.getpid() and os.getpgid(p.pid) == pgid and p.info["status"] != psutil.STATUS_ZOMBIE:
                found.append(p.pid)
        except (ProcessLookupError, psutil.Error):
            pass
    return found


def end_group(child: subprocess.Popen) -> None:
    pgid = os.getpgrp()
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the group's SIGTERM is for the others
    os.killpg(pgid, signal.SIGTERM)
    deadline = time.monotonic() + GRACE_S
    while time.monotonic() < deadline:
        child.poll()  # reap the launcher, so it does not linger as a zombie of the group
        if not group_members(pgid):
            return
        time.sleep(0.05)
    for pid in group_members(pgid):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    child.poll()


def main(argv: list[str]) -> int:
    if not argv:
        print("usage: python -m viewer.web_guard <program> [arguments...]", file=sys.stderr)
        return 2
    if os.getpgrp() != os.getpid():
        print("viewer.web_guard: start it as a process group's leader (start_new_session)", file=sys.stderr)
        return 2
    parent = ParentWatch()
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    child = subprocess.Popen(argv, stdin=subprocess.DEVNULL)
    while child.poll() is None and not stopping and not parent.gone():
        time.sleep(POLL_S)
    end_group(child)
    return child.returncode if child.returncode is not None and child.returncode >= 0 else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
