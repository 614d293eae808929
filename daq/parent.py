"""Each role of a session watches the process that started it: a supervisor killed outright (SIGKILL,
OOM) cannot stop anything, so the roles notice it is gone and end the session by themselves."""

from __future__ import annotations

import os


class ParentWatch:
    def __init__(self) -> None:
        self.pid = os.getppid()

    def gone(self) -> bool:
        # an orphan is re-parented (to init or a subreaper): its parent pid changes
        return os.getppid() != self.pid
