"""What the fork server (`fork_server`) imports for the campaign before it forks any worker: the modules a
task needs, and one short session of the default configuration per kind of task (a closed loop and
a fixed damping), which loads their compiled kernels from the cache. Imported for that effect only.
On a cold cache (no `rig compile` yet) it does not warm: the fork server serves a session's roles
too, and compiling here would take a minute inside the first role's start-up wait.

Ctrl-C reaches every process of the terminal's group; the campaign (the parent) handles it and ends
the pool. The server ignores SIGINT from its start (as in `role_preload`, which it may run too), and its
forks with it; each worker takes Python's handler back as it starts (`campaign_pool`): a worker's
Ctrl-C is what ends its running task at once (ignoring it, the campaign waited for every running
task to finish).
"""

from __future__ import annotations

import dataclasses
import gc
import signal
import warnings

signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked by fork_server while it started

from controller import kernel_cache  # noqa: E402 - after the signal: these imports are the seconds a Ctrl-C can come in

from . import campaign  # noqa: E402
from .config import load_config  # noqa: E402

WARM_S = 0.2  # simulated seconds: enough to reach every kernel of a session


def _warm() -> None:
    try:
        if not kernel_cache.is_warm():
            return
        config = load_config(None)
        config = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=WARM_S))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for strategy in ("adaptive", "min"):
                campaign.session_metrics_of(config, strategy, None)
    except Exception:  # noqa: BLE001 - a worker forked cold loads its kernels itself
        pass


_warm()
# what the server holds now every worker (and a session's every role) inherits: frozen, their cycle
# collections neither scan it nor write to its pages, which would copy them one by one (the gc
# module's advice for forked workers); the real-time loop's collections, between ticks, stay short
gc.collect()
gc.freeze()
