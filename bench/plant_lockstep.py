"""Benchmark: the plant alone in lockstep (numba RK4 kernel) against scipy's solve_ivp on the same model.

Both are checked against a tight-tolerance reference (DOP853, rtol 1e-10, restarted at every sample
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

from .plant_reference import ReferencePlant

SAMPLE_RATE_HZ = 1000.0
COMPARED = ("a_body", "defl_susp", "defl_tyre")  # columns 0, 2, 3 of the kernel's outputs
COLUMNS = {"a_body": 0, "defl_susp": 2, "defl_tyre": 3}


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


def _time_kernel(plant_config, setpoint, command, repeats: int) -> tuple[float, np.ndarray]:
    best = np.inf
    out = None
    for _ in range(repeats):
        plant = Plant(plant_config, SAMPLE_RATE_HZ)
        t0 = time.perf_counter()
        out = plant.step(setpoint, command)
        best = min(best, time.perf_counter() - t0)
    return best, out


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
    for substeps in (1, 2, 4):
        cfg = dataclasses.replace(config.plant, substeps=substeps)
        _, out = _time_kernel(cfg, setpoint, command, 1)
        long_sp, long_cmd = _inputs(config, speed_s)
        wall, _ = _time_kernel(cfg, long_sp, long_cmd, 1 if quick else 3)
        rows.append({"name": f"numba RK4, {substeps} substep(s)", "kind": "kernel", "substeps": substeps,
                     "simulated_s": speed_s, "wall_s": wall, "realtime_factor": speed_s / wall,
                     "error": _error(out, ref)})
    for method, rtol, atol in (("RK45", 1e-3, 1e-6), ("RK45", 1e-6, 1e-9), ("LSODA", 1e-6, 1e-9)):
        baseline = ReferencePlant(plant.params, plant.spring, plant.damper)
        t0 = time.perf_counter()
        out = baseline.simulate(setpoint, command, method, rtol=rtol, atol=atol, per_sample=False)
        wall = time.perf_counter() - t0
        rows.append({"name": f"solve_ivp {method} rtol={rtol:g}", "kind": "baseline", "simulated_s": accuracy_s,
                     "wall_s": wall, "realtime_factor": accuracy_s / wall, "error": _error(out, ref),
                     "rhs_evaluations": baseline.nfev})
    default = next(r for r in rows if r["kind"] == "kernel" and r["substeps"] == config.plant.substeps)
    default_err = max(default["error"].values())
    # the fastest baseline at least as accurate as the kernel's default is the fair comparison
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
        "speedup_vs_baseline": default["realtime_factor"] / best_baseline["realtime_factor"],
        "baseline_compared": best_baseline["name"],
        "baseline_equally_accurate": bool(fair),
        "targets": {"realtime_factor_min": 2000.0, "speedup_min": 50.0},
    }
