"""Each role of a session watches the process that started it: a supervisor killed outright (SIGKILL,
OOM) cannot stop anything, so the roles notice it is gone and end the session by themselves."""

from __future__ import annotations

import multiprocessing
import os
import select
import signal


def leave_interrupts_to_the_supervisor() -> None:
    """A role's first call. Ctrl-C at a terminal reaches every process of its group; for a session it
    means a tapered stop, which the supervisor asks of the real-time process and which ends the other
    roles in order. A role that took it as its own KeyboardInterrupt died mid-session (the logger,
    the emulator and the viewer did: the session ended on a fault, not a taper)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class ParentWatch:
    """The process that started this one: multiprocessing's parent (the supervisor, also for a role
    forked from a fork server, whose parent in the process tree is the server, and the server outlives
    the supervisor while a role holds its pipe), else the parent in the tree. Watched through a pidfd
    (readable once the process has ended, never confused with a later process of the same pid),
    else by its pid."""

    def __init__(self) -> None:
        parent = multiprocessing.parent_process()
        self.pid = parent.pid if parent is not None else os.getppid()
        try:
            self._pidfd = os.pidfd_open(self.pid)
        except (AttributeError, OSError):  # no pidfds here, or the parent has ended already
            self._pidfd = None

    def gone(self) -> bool:
        if self._pidfd is not None:
            return bool(select.select([self._pidfd], [], [], 0)[0])
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:  # a process of another user's: ours has gone and the pid is reused
            return True
        return False
