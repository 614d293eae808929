"""What the session's fork server (`fork_server`) imports before it forks any role: the roles'
modules. Imported for that effect only. Their compiled kernels (plant, sensor chain, identifier,
policy) are loaded, and what the server holds is frozen, by `campaign_preload`, which
`fork_server.FOR_SESSIONS` imports after this module: its short lockstep sessions, a closed loop
and a fixed damping, reach every kernel the roles share (a warm-up of its own here ran the same
closed loop a second time).

Rerun is not imported here: the viewer role imports it after its fork (a process forked from one
that holds a recording has none of its own, and its logs vanish; see the platform notes).

Ctrl-C reaches every process of the terminal's group, and the supervisor turns it into a tapered
stop. The server ignores SIGINT from its start (`fork_server` starts it with SIGINT blocked, this
module ignores it and unblocks it first) and leaves it ignored: multiprocessing's fork server
ignores it itself only once the preload is done, and a Ctrl-C in the first second printed the
preload's traceback. Its forks start with it ignored: a role is a fork that runs a while before its
own first line, and a Ctrl-C there had ended the session on a fault ("the real-time process did not
start"). Each role keeps ignoring it (`daq.parent.leave_interrupts_to_the_supervisor`); the
campaign's workers take Python's handler back as they start (`campaign_pool`).
"""

from __future__ import annotations

import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked by fork_server while it started

from hil import emulator  # noqa: E402, F401 - after the signal: these imports are the seconds a Ctrl-C can come in
from viewer import ring_consumer  # noqa: E402, F401

from . import logger_role, rt_process  # noqa: E402, F401
