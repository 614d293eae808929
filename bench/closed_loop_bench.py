"""Benchmark: the closed loop in lockstep — plant, identifier and switching policy stepped together —
against the same loop with the plant integrated by scipy's solve_ivp (RK45, rtol 1e-6, restarted at
every sample because the command changes per sample; friction by events) and the identifier and policy
called per sample from Python, as a hand-rolled loop around solve_ivp would be."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from hil.plant import Plant
from hil.profiles import make_profile
from rig.closed_loop import PlantLoop
from rig.strategies import make_damping

from .plant_reference import ReferencePlant

FS = 1000.0


def run(config, quick: bool = False) -> dict:
    profile = make_profile(config.profile, FS, config.plant.vibrator)
    ours_s = min(profile.duration_s, 20.0 if quick else 60.0)
    base_s = 1.0 if quick else 4.0
    setpoint = profile.generate(0, int(ours_s * FS)).setpoint_m
    cfg = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=ours_s))

    loop = PlantLoop(make_damping(cfg, "adaptive", "safety"))
    plant = Plant(cfg.plant, FS)
    out = np.empty((len(setpoint), len(plant.outputs)))
    loop.run(plant, setpoint[:100], 0.0, out[:100])  # compile outside the timing
    best = np.inf
    for _ in range(1 if quick else 3):
        loop = PlantLoop(make_damping(cfg, "adaptive", "safety"))
        plant = Plant(cfg.plant, FS)
        t0 = time.perf_counter()
        loop.run(plant, setpoint, 0.0, out)
        best = min(best, time.perf_counter() - t0)

    # the baseline: the same controller, called per sample around solve_ivp
    d = make_damping(cfg, "adaptive", "safety")
    ref = ReferencePlant(plant.params, plant.spring, plant.damper)
    n_base = int(base_s * FS)

    def decide(i, previous_row):
        a_body, a_wheel, defl_susp = previous_row[0], previous_row[1], previous_row[2]
        return d.update(i / FS, a_wheel, a_body, defl_susp).u

    t0 = time.perf_counter()
    ref.simulate(setpoint[:n_base], decide, "RK45", rtol=1e-6, atol=1e-9, per_sample=True)
    base_wall = time.perf_counter() - t0
    # ours over the very same seconds (the start of the sweep moves less and is cheaper to integrate
    # than its middle), repeated until the timing means something
    same = np.inf
    for _ in range(20):
        loop = PlantLoop(make_damping(cfg, "adaptive", "safety"))
        plant = Plant(cfg.plant, FS)
        t0 = time.perf_counter()
        loop.run(plant, setpoint[:n_base], 0.0, out[:n_base])
        same = min(same, time.perf_counter() - t0)
    ours_rt = ours_s / best
    same_rt = base_s / same
    base_rt = base_s / base_wall
    return {
        "benchmark": "closed_loop",
        "ours": {"name": "numba loop (plant RK4 + zero crossing + policy)", "simulated_s": ours_s, "wall_s": best,
                 "realtime_factor": ours_rt},
        "ours_on_the_baseline_segment": {"simulated_s": base_s, "wall_s": same, "realtime_factor": same_rt},
        "baseline": {"name": "solve_ivp RK45 rtol 1e-6 per sample + the same kernels from Python",
                     "simulated_s": base_s, "wall_s": base_wall, "realtime_factor": base_rt},
        "speedup": same_rt / base_rt,  # on the same seconds of input
        "targets": {"realtime_factor_min": 1000.0},
    }
