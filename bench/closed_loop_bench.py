"""Benchmark: the closed loop in lockstep — plant, sensor chain, identifier and switching policy
stepped together — against the strongest peer a capable user would build: numbalsoda's LSODA
(compiled) on the same right-hand side, continued across samples while the command holds, with the
same controller kernel called in the same compiled loop (`plant_lsoda.simulate_closed`), at the
plant row's equal-accuracy tolerance; timed interleaved, the same seconds for both. Beside it:

- the controller's own cost per sample against the plant's (each alone over the same session's
  signals and commands),
- `rig sim`'s whole session with its gzip-compressed HDF5 file (the README's figure),
- the hand-rolled loop around scipy's solve_ivp (RK45, Python right-hand side, restarted every
  sample, the kernels called per sample from Python), labelled as what it is.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from controller import damping_controller as dc
from hil.plant import Plant
from hil.profiles import make_profile
from hil.sensors import N_SENSORS, SensorChain
from rig.closed_loop import PlantLoop
from rig.strategies import make_damping

from . import plant_lsoda
from .plant_lockstep import _interleaved, _spread
from .plant_reference import ReferencePlant

FS = 1000.0
REPEATS = 5
PEER_RTOL = 3e-6  # the plant row's equal-accuracy tolerance when it is not handed one


def _ours(cfg, setpoint):
    def run():
        plant = Plant(cfg.plant, FS)
        out = np.empty((len(setpoint), len(plant.outputs)))
        u, *_ = PlantLoop(make_damping(cfg, "adaptive", "safety")).run(plant, setpoint, 0.0, out,
                                                                      SensorChain(cfg.sensors))
        return out, u
    return run


def _peer(cfg, setpoint, rtol):
    def run():
        plant = Plant(cfg.plant, FS)
        return plant_lsoda.simulate_closed(plant, make_damping(cfg, "adaptive", "safety"),
                                           SensorChain(cfg.sensors), setpoint, rtol, rtol * 1e-3)
    return run


def _switches(u: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.diff(u) != 0) + 1


def _agreement(ours, peer) -> dict:
    """How far the two closed loops agree: the samples the damper switched at, and the signals'
    RMS difference relative to their RMS (the plant row's measure of error), wheel acceleration
    with the others."""
    (out, u), (out_p, u_p) = ours, peer
    a, b = _switches(u), _switches(u_p)
    names = {"a_body": 0, "a_wheel": 1, "defl_susp": 2, "defl_tyre": 3}
    diff = {n: float(np.sqrt(np.mean((out[:, c] - out_p[:, c]) ** 2)) / np.sqrt(np.mean(out[:, c] ** 2)))
            for n, c in names.items()}
    return {"switches": len(a), "peer_switches": len(b),
            "same_switch_samples": bool(len(a) == len(b) and np.array_equal(a, b)),
            "rms_difference_over_rms": diff,
            "a_wheel_max_difference_over_rms": float(np.max(np.abs(out[:, 1] - out_p[:, 1]))
                                                     / np.sqrt(np.mean(out[:, 1] ** 2)))}


def _per_sample_costs(cfg, setpoint, repeats: int) -> dict:
    """The controller alone (over the measured signals of one run) and the plant alone (over its
    commands), ns per sample, median of interleaved repetitions."""
    plant = Plant(cfg.plant, FS)
    out = np.empty((len(setpoint), len(plant.outputs)))
    measured = np.empty((len(setpoint), N_SENSORS))
    u, *_ = PlantLoop(make_damping(cfg, "adaptive", "safety")).run(plant, setpoint, 0.0, out,
                                                                  SensorChain(cfg.sensors), measured)
    n = len(setpoint)
    t = np.arange(n) / FS
    aw, ab, ds = (np.ascontiguousarray(measured[:, i]) for i in (1, 0, 2))
    bufs = (np.empty(n), np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_), np.empty(n))

    def controller():
        c = make_damping(cfg, "adaptive", "safety")
        dc.step_block(c.state, c.params, t, aw, ab, ds, *bufs)

    def plant_alone():
        Plant(cfg.plant, FS).step(setpoint, u, out)

    walls = _interleaved({"controller": controller, "plant": plant_alone}, repeats)
    ns = {k: 1e9 * float(np.median(v)) / n for k, v in walls.items()}
    return {"controller_ns_per_sample": ns["controller"], "plant_ns_per_sample": ns["plant"],
            "controller_over_plant": ns["controller"] / ns["plant"], "repeats": repeats}


def _rig_sim(cfg, repeats: int) -> dict:
    """`rig sim`'s whole session, the file included (what the README quotes)."""
    from rig.lockstep import run_lockstep

    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "sweep.h5"
        for _ in range(repeats):
            t0 = time.perf_counter()
            summary = run_lockstep(cfg, path, make_damping(cfg, "adaptive", "safety"))
            walls.append(time.perf_counter() - t0)
            size = path.stat().st_size
            path.unlink()
    return {"simulated_s": summary.duration_s, "file_bytes": size, "file": "gzip HDF5 (/signals, /truth, ...)",
            **_spread(walls, summary.duration_s)}


def run(config, quick: bool = False, peer_rtol: float | None = None) -> dict:
    profile = make_profile(config.profile, FS, config.plant.vibrator)
    ours_s = min(profile.duration_s, 20.0 if quick else 60.0)
    base_s = 1.0 if quick else 4.0
    repeats = 3 if quick else REPEATS
    setpoint = profile.generate(0, int(ours_s * FS)).setpoint_m
    cfg = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=ours_s))
    _ours(cfg, setpoint[:100])()  # compile outside the timing
    runs = {"ours": _ours(cfg, setpoint)}
    peer = None
    if plant_lsoda.available():
        rtol = peer_rtol or PEER_RTOL
        _peer(cfg, setpoint[:100], rtol)()
        runs["peer"] = _peer(cfg, setpoint, rtol)
        peer = {"name": f"numbalsoda LSODA rtol={rtol:g}, continued while the command holds, the same "
                        "controller kernel in one compiled loop", "rtol": rtol, "simulated_s": ours_s,
                **_agreement(runs["ours"](), runs["peer"]())}
    walls = _interleaved(runs, repeats)
    ours = {"name": "numba loop (plant RK4 + sensors + zero crossing + policy)", "simulated_s": ours_s,
            **_spread(walls["ours"], ours_s)}
    if peer is not None:
        peer.update(_spread(walls["peer"], ours_s))

    # the hand-rolled loop around solve_ivp: the same controller, called per sample from Python
    d = make_damping(cfg, "adaptive", "safety")
    plant = Plant(cfg.plant, FS)
    ref = ReferencePlant(plant.params, plant.spring, plant.damper)
    n_base = int(base_s * FS)

    def decide(i, previous_row):
        a_body, a_wheel, defl_susp = previous_row[0], previous_row[1], previous_row[2]
        return d.update(i / FS, a_wheel, a_body, defl_susp).u

    t0 = time.perf_counter()
    ref.simulate(setpoint[:n_base], decide, "RK45", rtol=1e-6, atol=1e-9, per_sample=True)
    base_wall = time.perf_counter() - t0
    same = _spread(_interleaved({"ours": _ours(cfg, setpoint[:n_base])}, 20)["ours"], base_s)
    base_rt = base_s / base_wall
    return {
        "benchmark": "closed_loop",
        "ours": ours,
        "peer": peer,
        "peer_missing": None if peer is not None else "numbalsoda is not installed (pip install -e '.[bench]')",
        "speedup_vs_peer": ours["realtime_factor"] / peer["realtime_factor"] if peer else None,
        "per_sample": _per_sample_costs(cfg, setpoint, repeats),
        "rig_sim": _rig_sim(config, 1 if quick else 3),
        "ours_on_the_baseline_segment": {"simulated_s": base_s, "wall_s": same["wall_min_s"],
                                         "realtime_factor": same["realtime_factor_max"]},
        "baseline": {"name": "solve_ivp RK45 rtol 1e-6 per sample + the same kernels from Python",
                     "simulated_s": base_s, "wall_s": base_wall, "realtime_factor": base_rt},
        "speedup": same["realtime_factor_max"] / base_rt,  # on the same seconds of input
        "targets": {"realtime_factor_min": 1000.0, "controller_over_plant_max": 0.30},
    }
