"""Benchmark: the batch kernel (`bench.batch_kernel`, many sessions stepped together, parallel over
them) against the single-session path a campaign's task takes (`rig.robustness.simulate`, one
session after the other), in plant-samples per second per core (issue target: the batch >= 3 x).

The sessions: 10 s on the default road, the sprung mass drawn from a seed over the sensitivity
campaign's +-20 %, each under the adaptive controller (the plants with their controllers), and the
same plants under fixed minimum damping (the plant alone). The batch runs on one thread (a core's
worth, comparable with the single path) and on every core. Repetitions interleaved; every
session's signals compared with its single run's, bit for bit (the same kernels: a batch that
differed would measure other work). Full runs only: the batch's parallel kernels take about 50 s
to compile from a cold cache.
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from .plant_lockstep import _interleaved

SESSIONS = 16
SESSION_S = 10.0
REPEATS = 5


def _configs(seed: int) -> list:
    from rig.config import load_config

    masses = np.random.default_rng(seed).uniform(0.8 * 365.0, 1.2 * 365.0, SESSIONS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the nominal plant's measured points on drifted plants
        return [load_config(None, [f"plant.sprung_mass_kg={m:.3f}", f"session.duration_s={SESSION_S}"],
                            profile="road") for m in masses]


def _single(configs, strategy: str) -> list[dict]:
    from rig.robustness import simulate
    from rig.strategies import make_damping

    return [simulate(c, make_damping(c, strategy)) for c in configs]


def _batch(configs, strategy: str, threads: int) -> list[dict]:
    import numba

    from rig.strategies import make_damping

    from .batch_kernel import simulate_many

    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        return simulate_many([(c, make_damping(c, strategy)) for c in configs])
    finally:
        numba.set_num_threads(before)


def _identical(a: list[dict], b: list[dict]) -> bool:
    return all(set(x) == set(y) and all(np.array_equal(x[k], y[k], equal_nan=True) for k in x)
               for x, y in zip(a, b, strict=True))


def run(quick: bool = False, seed: int = 0) -> dict:
    import numba

    cores = min(numba.config.NUMBA_NUM_THREADS, os.cpu_count() or 1)
    result = {"benchmark": "batch", "sessions": SESSIONS, "session_s": SESSION_S, "cores": cores,
              "targets": {"per_core_ratio_min": 3.0}}
    if quick:
        return {**result, "skipped": "full runs only (its parallel kernels compile for about 50 s from a cold cache)"}
    configs = _configs(seed)
    samples = SESSIONS * int(round(SESSION_S * configs[0].session.sample_rate_hz))
    kinds = {}
    for strategy in ("adaptive", "min"):
        runs = {"single": lambda s=strategy: _single(configs, s),
                "batch, 1 thread": lambda s=strategy: _batch(configs, s, 1),
                f"batch, {cores} threads": lambda s=strategy: _batch(configs, s, cores)}
        outputs = {name: fn() for name, fn in runs.items()}  # warm (compiled, cached) and compared
        identical = all(_identical(outputs["single"], o) for o in outputs.values())
        walls = _interleaved(runs, REPEATS)
        rates = {}
        for name, w in walls.items():
            threads = cores if name.endswith("threads") else 1
            med = float(np.median(w))
            rates[name] = {"wall_s": w, "median_s": med, "threads": threads,
                           "samples_per_s": samples / med, "samples_per_s_per_core": samples / med / threads}
        single = rates["single"]["samples_per_s_per_core"]
        kinds[strategy] = {"identical": identical, "rates": rates,
                           "per_core_ratio": rates["batch, 1 thread"]["samples_per_s_per_core"] / single,
                           "all_cores_ratio": rates[f"batch, {cores} threads"]["samples_per_s"] / single}
    return {**result, "seed": seed, "samples": samples, "repetitions": REPEATS, "strategies": kinds}
