"""The local executor of `rig campaign`: worker processes forked warm from a server that imported
the campaign's modules and loaded its compiled kernels once (`campaign_preload`).

Why: a spawned worker spent about 1.9 s before its first result (1.1 s of imports, 0.8 s loading the
cached kernels), after the parent's own start and one after the other on a campaign whose tasks take
15-70 ms each. multiprocessing's forkserver does that work once, in a server started before the
parent reads the spec (`prestart`: the two overlap on two cores), and every worker is a fork of it.
A preload that fails leaves cold workers, which load what they need themselves.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
from multiprocessing import forkserver

PRELOAD = "rig.campaign_preload"


def _context():
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([PRELOAD])
    return ctx


def prestart() -> None:
    """Start the fork server now; its preload runs while the caller goes on (a no-op once running)."""
    _context()
    forkserver.ensure_running()


def local_executor(jobs: int) -> cf.ProcessPoolExecutor:
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=_context())
