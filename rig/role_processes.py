"""How a session's roles are started: forked from a server that imported them once
(multiprocessing's forkserver, preloading `role_preload`).

Why: spawned, each role imported numpy, numba, h5py and the project and loaded its compiled kernels
itself, and they start one after the other (the emulator gives the ports the real-time process opens,
which makes the rings the logger and the viewer read): a 1 s session's first tick came 5.3 s after
its supervisor began. The server does that work once, started before the supervisor's own imports
(`prestart`: the two overlap on two cores), and each role is a fork of it.

What a fork of the server inherits is the server's, from when it started: its working directory,
environment and resource limits (a session's paths are made absolute before they are passed). A
role's parent in the process tree is the server, which outlives the supervisor while a role holds its
pipe: the roles watch the supervisor itself (`daq.parent.ParentWatch`, multiprocessing's parent).
"""

from __future__ import annotations

import multiprocessing
from multiprocessing import forkserver

PRELOAD = "rig.role_preload"


def context():
    """The start method of the session's roles."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([PRELOAD])
    return ctx


def prestart() -> None:
    """Start the fork server now: its preload runs while the caller goes on (a no-op once running)."""
    context()
    forkserver.ensure_running()
