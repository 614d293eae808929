"""Benchmark: the plant alone in lockstep (numba RK4 kernel) against a compiled adaptive peer (LSODA
from numbalsoda, right-hand side a numba cfunc: `plant_lsoda`) at equal accuracy, and scipy's
solve_ivp (its right-hand side through the interpreter) on the same model.

The peer's tolerance is the loosest of PEER_RTOLS whose error is no larger than the kernel's; kernel
and peer are then timed on the same long input, interleaved, REPEATS times (median, min, max). All
are checked against a tight-tolerance reference (DOP853, rtol 1e-10, restarted at every sample
so that the set-point's kinks are resolved exactly, friction transitions as events). The input is
the default sweep's 0.5-20 Hz log sine with the damping command switching between min and max every
0.25 s, friction on: every nonlinearity of the model is exercised except the vibrator's hard stops.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from hil.plant import Plant
from hil.profiles import SineProfileConfig, make_profile

from . import plant_lsoda
from .plant_reference import ReferencePlant

SAMPLE_RATE_HZ = 1000.0
COMPARED = ("a_body", "defl_susp", "defl_tyre")  # columns 0, 2, 3 of the kernel's outputs
COLUMNS = {"a_body": 0, "defl_susp": 2, "defl_tyre": 3}
PEER_RTOLS = (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6)  # atol = rtol x 1e-3 (m, m/s)
REPEATS = 5


def _inputs(config, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    profile_cfg = SineProfileConfig(times_s=[0.0, duration_s], frequencies_hz=[0.5, 20.0],
                                    amplitudes_m=[0.005, 0.002], fade_s=0.5)
    profile = make_profile(profile_cfg, SAMPLE_RATE_HZ, config.plant.vibrator)
    n = int(duration_s * SAMPLE_RATE_HZ)
    setpoint = profile.generate(0, n).setpoint_m
    command = ((np.arange(n) // int(0.25 * SAMPLE_RATE_HZ)) % 2).astype(float)
    return setpoint, command


def _error(out: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """RMS error relative to the reference's RMS, per compared signal."""
    errors = {}
    for name in COMPARED:
        col = COLUMNS[name]
        errors[name] = float(np.sqrt(np.mean((out[:, col] - ref[:, col]) ** 2)) /
                             np.sqrt(np.mean(ref[:, col] ** 2)))
    return errors


def _spread(walls: list[float], simulated_s: float) -> dict:
    w = np.asarray(walls)
    return {"wall_s": float(np.median(w)), "wall_min_s": float(w.min()), "wall_max_s": float(w.max()),
            "repeats": len(w), "realtime_factor": simulated_s / float(np.median(w)),
            "realtime_factor_min": simulated_s / float(w.max()), "realtime_factor_max": simulated_s / float(w.min())}


def _interleaved(runs: dict, repeats: int) -> dict[str, list[float]]:
    """Each callable once per round, in turn, `repeats` rounds: what drifts on the machine meets all."""
    walls: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, fn in runs.items():
            t0 = time.perf_counter()
            fn()
            walls[name].append(time.perf_counter() - t0)
    return walls


def _peer_at_equal_error(plant, setpoint, command, ref, kernel_error: float) -> tuple[list[dict], float | None]:
    """The peer's error at each tolerance, and the loosest tolerance as accurate as the kernel."""
    rows, chosen = [], None
    for rtol in PEER_RTOLS:
        out = plant_lsoda.simulate(plant.params, plant.spring, plant.damper, setpoint, command, rtol, rtol * 1e-3)
        err = _error(out, ref)
        rows.append({"rtol": rtol, "error": err})
        if chosen is None and max(err.values()) <= kernel_error:
            chosen = rtol
    return rows, chosen


def run(config, quick: bool = False) -> dict:
    accuracy_s = 2.0 if quick else 6.0
    speed_s = 60.0 if quick else 600.0
    setpoint, command = _inputs(config, accuracy_s)
    plant = Plant(config.plant, SAMPLE_RATE_HZ)
    Plant(config.plant, SAMPLE_RATE_HZ).step(setpoint[:10], command[:10])  # compile outside the timing

    reference = ReferencePlant(plant.params, plant.spring, plant.damper)
    t0 = time.perf_counter()
    ref = reference.simulate(setpoint, command, "DOP853", rtol=1e-10, atol=1e-13, per_sample=True)
    reference_s = time.perf_counter() - t0

    rows = []
    long_sp, long_cmd = _inputs(config, speed_s)
    kernels = {}
    for substeps in (1, 2, 4):
        cfg = dataclasses.replace(config.plant, substeps=substeps)
        out = Plant(cfg, SAMPLE_RATE_HZ).step(setpoint, command)
        rows.append({"name": f"numba RK4, {substeps} substep(s)", "kind": "kernel", "substeps": substeps,
                     "simulated_s": speed_s, "error": _error(out, ref)})
        kernels[rows[-1]["name"]] = (lambda c=cfg: Plant(c, SAMPLE_RATE_HZ).step(long_sp, long_cmd))
    default = next(r for r in rows if r["substeps"] == config.plant.substeps)
    default_err = max(default["error"].values())

    peer = None
    runs = dict(kernels)
    if plant_lsoda.available():
        sweep, rtol = _peer_at_equal_error(plant, setpoint, command, ref, default_err)
        rtol = rtol if rtol is not None else PEER_RTOLS[-1]  # none as accurate: its most accurate, said so
        err = next(r["error"] for r in sweep if r["rtol"] == rtol)
        peer = {"name": f"numbalsoda LSODA rtol={rtol:g} (compiled)", "kind": "peer", "rtol": rtol,
                "simulated_s": speed_s, "error": err, "tolerance_sweep": sweep,
                "equally_accurate": max(err.values()) <= default_err}
        plant_lsoda.simulate(plant.params, plant.spring, plant.damper, setpoint[:50], command[:50], rtol,
                             rtol * 1e-3)  # compiled outside the timing
        runs[peer["name"]] = lambda: plant_lsoda.simulate(plant.params, plant.spring, plant.damper, long_sp,
                                                          long_cmd, rtol, rtol * 1e-3)
        rows.append(peer)
    walls = _interleaved(runs, 3 if quick else REPEATS)
    for r in rows:
        r.update(_spread(walls[r["name"]], speed_s))

    for method, rtol, atol in (("RK45", 1e-3, 1e-6), ("RK45", 1e-6, 1e-9), ("LSODA", 1e-6, 1e-9)):
        baseline = ReferencePlant(plant.params, plant.spring, plant.damper)
        t0 = time.perf_counter()
        out = baseline.simulate(setpoint, command, method, rtol=rtol, atol=atol, per_sample=False)
        wall = time.perf_counter() - t0
        rows.append({"name": f"solve_ivp {method} rtol={rtol:g} (Python right-hand side)", "kind": "baseline",
                     "simulated_s": accuracy_s, "wall_s": wall, "repeats": 1, "realtime_factor": accuracy_s / wall,
                     "error": _error(out, ref), "rhs_evaluations": baseline.nfev})
    # the fastest interpreted baseline at least as accurate as the kernel's default
    fair = [r for r in rows if r["kind"] == "baseline" and max(r["error"].values()) <= default_err]
    best_baseline = max(fair or [r for r in rows if r["kind"] == "baseline"],
                        key=lambda r: r["realtime_factor"])
    return {
        "benchmark": "plant_lockstep",
        "sample_rate_hz": SAMPLE_RATE_HZ,
        "reference": {"method": "DOP853 per sample", "rtol": 1e-10, "simulated_s": accuracy_s,
                      "wall_s": reference_s},
        "rows": rows,
        "default_substeps": config.plant.substeps,
        "peer": None if peer is None else peer["name"],
        "peer_missing": None if peer is not None else "numbalsoda is not installed (pip install -e '.[bench]')",
        "speedup_vs_peer": None if peer is None else default["realtime_factor"] / peer["realtime_factor"],
        "speedup_vs_peer_min": None if peer is None else default["realtime_factor_min"] / peer["realtime_factor_max"],
        "peer_equally_accurate": None if peer is None else peer["equally_accurate"],
        "speedup_vs_baseline": default["realtime_factor"] / best_baseline["realtime_factor"],
        "baseline_compared": best_baseline["name"],
        "baseline_equally_accurate": bool(fair),
        "targets": {"realtime_factor_min": 2000.0, "speedup_vs_peer_min": 10.0},
    }
