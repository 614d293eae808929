"""What the session's fork server (`fork_server`) imports before it forks any role: the roles'
modules, and a short lockstep session of the default configuration, which loads the compiled kernels
they share (plant, sensor chain, identifier, policy) from the cache. Imported for that effect only.
On a cold cache (no `rig compile` yet) it does not warm: compiling them here would take a minute
inside the first role's start-up wait; each role compiles what it needs in its own, as spawned.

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

import dataclasses
import gc
import signal
import warnings

signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked by fork_server while it started

from controller import kernel_cache  # noqa: E402 - after the signal: these imports are the seconds a Ctrl-C can come in
from hil import emulator  # noqa: E402, F401
from viewer import ring_consumer  # noqa: E402, F401

from . import logger_role, rt_process  # noqa: E402, F401
from .config import load_config  # noqa: E402

WARM_S = 0.2  # simulated seconds: enough to reach every kernel of a session


def _warm() -> None:
    try:
        if not kernel_cache.is_warm():
            return
        from . import robustness
        from .strategies import make_damping

        config = load_config(None)
        config = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=WARM_S))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            robustness.simulate(config, make_damping(config, "adaptive"))
    except Exception:  # noqa: BLE001 - a role forked cold loads its kernels itself
        pass


_warm()
# what the server holds now every role inherits: frozen, the roles' cycle collections neither scan it
# nor write to its pages (the gc module's advice for forked processes): the real-time loop's
# collections, between ticks, stay short
gc.collect()
gc.freeze()
