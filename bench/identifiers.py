"""Benchmark: every identifier on the same signals, against the Cramér–Rao bound and each other.

Signals at fs = 1 kHz: stationary sines in white noise (0 / 10 / 20 / 30 dB SNR), a log chirp
0.5 -> 20 Hz in 60 s, frequency steps up and down, an amplitude step to -20 dB, 2nd and 3rd harmonics
of 30 %, a two-tone input, and the simulated plant's own wheel acceleration on the default sweep
(a random road has no single frequency to compare with, so it is not scored here). Per estimator: RMSE / CRLB on the
stationary segments (CRLB of a 0.5 s window, theory.md), bias, settling in periods after steps,
lock losses, false switches in 20 s with the input on an invariant point (with and without
hysteresis and dwell), and the cost in us per sample. Then the closed loop (plant + identifier +
policy) in lockstep, in times real time.
"""

from __future__ import annotations

import math
import time

import numpy as np

from controller import policy
from controller.identifier import ESTIMATORS, Identifier

FS = 1000.0


def crlb_std_hz(snr_db: float, n: int = 500, fs: float = FS) -> float:
    eta = 10 ** (snr_db / 10)
    return math.sqrt(12 * fs**2 / ((2 * math.pi) ** 2 * eta * n * (n**2 - 1)))


def _sine(freq, seconds, amplitude=1.0, snr_db=None, seed=0, harmonics=()):
    n = int(seconds * FS)
    f = np.broadcast_to(np.asarray(freq, dtype=float), (n,))
    phase = 2 * np.pi * np.cumsum(f) / FS
    amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,))
    x = amp * np.sin(phase)
    for k, rel in harmonics:
        x = x + rel * amp * np.sin(k * phase)
    if snr_db is not None:
        sigma = np.sqrt(0.5 / 10 ** (snr_db / 10))  # relative to a unit-amplitude sine
        x = x + np.random.default_rng(seed).normal(0.0, sigma, n)
    return x


def _run(name, x):
    return Identifier(name, FS, amplitude_gate_m_s2=0.0).update(x)[0]


def _settle_periods(f_est, f_new, start):
    after = f_est[start:]
    off = np.nonzero(~(np.abs(after / f_new - 1) <= 0.02))[0]
    return (off[-1] + 1) / FS * f_new if off.size else 0.0


def _false_switches(name, point_hz, hysteresis, dwell_s, seconds=20.0):
    x = _sine(point_hz, seconds + 5.0, snr_db=20, seed=3)
    f, amp, valid = Identifier(name, FS, amplitude_gate_m_s2=0.0).update(x)
    p, s = policy.make("adaptive", FS, [1.658, point_hz], "max", hysteresis, dwell_s, 0.0)
    start = int(5.0 * FS)  # after locking
    for i in range(len(x)):
        if i == start:
            s[policy.S_SWITCHES] = 0.0
        policy.decide(s, p, i / FS, f[i], amp[i], bool(valid[i]), 0.0, 0.0, 0.0)
    return int(s[policy.S_SWITCHES])


def estimator_row(name: str, quick: bool) -> dict:
    seconds = 12.0 if quick else 25.0
    freqs = (2.0, 10.0) if quick else (0.7, 2.0, 5.0, 10.0, 15.0)
    ratios, biases = {}, []
    for snr in (0, 10, 20, 30):
        errs = []
        for k, f0 in enumerate(freqs):
            est = _run(name, _sine(f0, seconds, snr_db=snr, seed=k))[int(seconds * FS / 2):]
            err = est - f0
            err = err[np.isfinite(err)]
            errs.append(math.sqrt(np.mean(err**2)) / crlb_std_hz(snr) if err.size else math.inf)
            if snr == 20:
                biases.append(float(np.mean(est[np.isfinite(est)]) / f0 - 1) if err.size else math.nan)
        ratios[snr] = float(np.median(errs))
    steps = [(2.0, 4.0), (4.0, 2.0), (10.0, 13.0), (13.0, 10.0)]
    settle = {}
    for f0, f1 in steps:
        n = int(20 * FS)
        freq = np.where(np.arange(n) < n // 2, f0, f1)
        settle[f"{f0:g}->{f1:g}"] = _settle_periods(_run(name, _sine(freq, 20.0, snr_db=30)), f1, n // 2)
    # amplitude step to -20 dB at 5 Hz: share of the quiet half with an estimate off by more than 5 %
    n = int(20 * FS)
    amp = np.where(np.arange(n) < n // 2, 1.0, 0.1)
    est = _run(name, _sine(5.0, 20.0, amplitude=amp, snr_db=40))[n // 2 + int(2 * FS):]
    lock_loss = float(np.mean(~(np.abs(est / 5.0 - 1) <= 0.05)))
    harm = _run(name, _sine(4.0, seconds, harmonics=((2, 0.3), (3, 0.3)), snr_db=30))[int(seconds * FS / 2):]
    two_tone = _run(name, _sine(3.0, seconds, snr_db=30) + 0.3 * _sine(11.0, seconds))[int(seconds * FS / 2):]
    # log chirp 0.5 -> 20 Hz in 60 s: median |error| once past the first 5 s
    n = int(60 * FS)
    chirp_f = 0.5 * (20.0 / 0.5) ** (np.arange(n) / n)
    est = _run(name, _sine(chirp_f, 60.0, amplitude=1.0, snr_db=30))
    chirp_err = float(np.nanmedian(np.abs(est[int(5 * FS):] / chirp_f[int(5 * FS):] - 1)))
    x = _sine(5.0, 200.0)
    idf = Identifier(name, FS)
    idf.update(x[:2000])
    t0 = time.perf_counter()
    idf.update(x)
    us = (time.perf_counter() - t0) / len(x) * 1e6
    return {
        "identifier": name,
        "rmse_over_crlb": ratios,
        "bias_20db": float(np.nanmean(biases)),
        "settle_periods": settle,
        "lock_loss_after_amplitude_step": lock_loss,
        "harmonics_30pct_bias": float(np.nanmedian(harm) / 4.0 - 1),
        "two_tone_dominant_error": float(np.nanmedian(two_tone) / 3.0 - 1),
        "chirp_median_error": chirp_err,
        "false_switches_20s": {"with_hysteresis": _false_switches(name, 10.617, 0.03, 0.2),
                               "without": _false_switches(name, 10.617, 0.0, 0.0)},
        "us_per_sample": us,
    }


def plant_signal_errors(config, quick: bool) -> dict[str, float]:
    """Median |error| against the truth on the simulated plant's own a_wheel (default sweep, min damping)."""
    from hil.plant import Plant
    from hil.profiles import make_profile

    profile = make_profile(config.profile, FS, config.plant.vibrator)
    n = profile.n_samples
    block = profile.generate(0, n)
    out = Plant(config.plant, FS).step(block.setpoint_m, np.zeros(n))
    a_wheel = out[:, 1]
    errors = {}
    for name in ESTIMATORS:
        f = Identifier(name, FS).update(a_wheel)[0]
        ok = np.isfinite(f) & np.isfinite(block.frequency_hz) & (np.arange(n) > 3 * FS)
        errors[name] = float(np.median(np.abs(f[ok] / block.frequency_hz[ok] - 1)))
    return errors


def closed_loop_speed(config, quick: bool) -> dict:
    """Plant + identifier + policy stepped together (the numba loop alone), and the whole lockstep
    session with its HDF5 file, both in times real time."""
    import dataclasses
    import tempfile
    from pathlib import Path

    from hil.plant import Plant
    from hil.profiles import make_profile
    from rig.closed_loop import PlantLoop
    from rig.lockstep import run_lockstep
    from rig.strategies import make_damping

    profile = make_profile(config.profile, FS, config.plant.vibrator)
    duration = profile.duration_s  # the whole configured input, nothing of silence after it
    cfg = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=duration))
    setpoint = profile.generate(0, int(duration * FS)).setpoint_m
    rows = {}
    for identifier in ESTIMATORS:
        best = math.inf
        for _ in range(1 if quick else 3):
            loop = PlantLoop(make_damping(cfg, "adaptive", "safety", identifier))
            plant = Plant(cfg.plant, FS)
            out = np.empty((len(setpoint), len(plant.outputs)))
            loop.run(plant, setpoint[:100], 0.0, out[:100])  # compile outside the timing
            t0 = time.perf_counter()
            loop.run(plant, setpoint, 0.1, out)
            best = min(best, time.perf_counter() - t0)
        rows[f"loop, {identifier}"] = {"simulated_s": duration, "wall_s": best, "realtime_factor": duration / best}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_lockstep(cfg, Path(tmp) / "adaptive.h5", make_damping(cfg, "adaptive"))
        wall = time.perf_counter() - t0
    rows["session with its file, zero_crossing"] = {"simulated_s": duration, "wall_s": wall,
                                                     "realtime_factor": duration / wall}
    return rows


def run(config, quick: bool = False) -> dict:
    rows = [estimator_row(name, quick) for name in ESTIMATORS]
    return {
        "benchmark": "identifiers",
        "sample_rate_hz": FS,
        "crlb_std_hz_0.5s": {snr: crlb_std_hz(snr) for snr in (0, 10, 20, 30)},
        "rows": rows,
        "plant_sweep_median_error": plant_signal_errors(config, quick),
        "closed_loop": closed_loop_speed(config, quick),
        "targets": {"best_rmse_over_crlb_20db_max": 1.5, "zero_crossing_settle_periods_max": 2.0,
                    "us_per_sample_max": 2.0, "closed_loop_realtime_min": 1000.0},
    }
