"""`rig compile`: compile numba's kernels now and keep what it caches, so that the first session
does not spend its start compiling (64 s from an empty cache on a 2-core VM, 76 s before the plant
kernel kept one inlined RK4 step). `make setup` runs it.

It runs what a session runs, briefly: a lockstep closed loop with every identifier and strategy
(plant, sensor chain, filter bank, estimators, policy), the mock hardware's plant, the W_k
weighting of the metrics and the rings' push, into the cache directory of this source tree
(`controller.kernel_cache`), where every later process finds them.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from controller.identifier import ESTIMATORS
from daq.ring import RingProducer
from viewer.iso2631 import weighted

from .config import Config
from .lockstep import run_lockstep
from .strategies import make_damping

STRATEGIES = ("min", "adaptive", "smooth", "skyhook", "groundhook")


def compile_kernels(config: Config, progress=None) -> float:
    """Seconds it took; `progress(message)` is told what is compiling."""
    t0 = time.perf_counter()
    short = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=0.2))
    with tempfile.TemporaryDirectory(prefix="rig-compile-") as tmp:
        for identifier in ESTIMATORS:
            if progress is not None:
                progress(f"the closed loop with the {identifier} identifier")
            run_lockstep(short, Path(tmp) / f"{identifier}.h5", make_damping(short, "adaptive", identifier=identifier))
        for strategy in STRATEGIES:
            if progress is not None:
                progress(f"the {strategy} strategy")
            run_lockstep(short, Path(tmp) / f"{strategy}.h5", make_damping(short, strategy))
    if progress is not None:
        progress("the ISO 2631 weighting of the reports and campaigns, the rings' push")
    weighted(np.zeros(16), config.session.sample_rate_hz)
    RingProducer(2, 1, 1).close()  # loads (here: compiles) the push, as the real-time process will
    return time.perf_counter() - t0
