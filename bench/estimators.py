"""Benchmark: every estimator against the Cramer-Rao bound of the data it actually uses, and after steps.

Accuracy: Monte Carlo over TRIALS runs per frequency, each a unit sine of random phase in white noise
at 20 dB SNR; the estimate at the end of each run (after it has settled) is one sample of the error.
The bound is for the span of raw samples the estimate rests on (theory.md: var >= 12 fs^2 /
((2 pi)^2 eta N (N^2 - 1))):
- zero_crossing: the period it reports (two when the period is at most 0.1 s, which it then
  averages), plus the memory of the four low-passes its crossings come out of (8 time constants at
  the channel's corner, 95 % of their impulse response): without them it "beat" the bound;
- sine_fit: its window (4 periods within 0.5-4 s); fft: its 512 samples at fs / 8 (4096 raw), or
  at fs / 16 below 0.7 Hz;
- sogi_fll and notch have no window: their span is twice the e-folding time of their answer to a
  small frequency step, measured here (an exponential memory of time constant tau has the noise
  bandwidth of a window 2 tau long).
A ratio below 1 beats the bound: that is a bug in the comparison and is flagged, never reported as a
result.

Steps: every ordered pair of a set of frequencies in 0.5-20 Hz, twice: the fixed SETTLE_FREQUENCIES
(the grid the notes have reported since issue 11) and as many drawn from a seed (stratified
log-uniform, as `rig robustness` draws them), which is a grid nobody tuned on; the acceleration of a
phase-continuous displacement sine of 1 mm through a vibrator's servo with a 2nd harmonic of 10 %, a
3rd of 5 % and white noise at 20 dB of the second step (`step_acceleration`), each step with
NOISE_DRAWS draws of the noise and phase. Settled: the
last time the estimate was more than 2 % off; targets (issue 11): zero_crossing and sogi_fll within
3 periods or 0.3 s, whichever is longer; the windowed ones within their window plus one period;
notch: re-acquires (no settling target); every one a median error <= 1 % after settling.
"""

from __future__ import annotations

import math

import numpy as np

from controller import fft_peak, sine_fit
from controller.identifier import ESTIMATORS, Identifier

FS = 1000.0
SNR_DB = 20.0
TRIALS = 100
ACCURACY_FREQUENCIES = (0.7, 2.0, 5.0, 10.0, 15.0)
SETTLE_FREQUENCIES = (0.5, 0.8, 1.3, 2.0, 3.2, 5.0, 8.0, 12.0, 16.0, 20.0)
SETTLE_TOLERANCE = 0.02
NOISE_DRAWS = 3  # each step's noise and phase drawn this many times (see noise_seeds)


def crlb_std_hz(n: int, snr_db: float = SNR_DB, fs: float = FS) -> float:
    eta = 10 ** (snr_db / 10)
    return math.sqrt(12 * fs**2 / ((2 * math.pi) ** 2 * eta * n * (n**2 - 1)))


def _noisy_sine(f: float, seconds: float, rng: np.random.Generator) -> np.ndarray:
    t = np.arange(int(seconds * FS)) / FS
    sigma = math.sqrt(0.5 / 10 ** (SNR_DB / 10))
    return np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi)) + rng.normal(0.0, sigma, t.shape)


def _recursive_span_s(name: str, f: float) -> float:
    """Twice the e-folding time of the estimate after a 2 % frequency step (noise-free)."""
    t_before, t_after = max(6.0, 12.0 / f), max(6.0, 12.0 / f)
    n0 = int(t_before * FS)
    freq = np.r_[np.full(n0, f), np.full(int(t_after * FS), f * 1.02)]
    phase = 2 * np.pi * np.cumsum(freq) / FS
    est = Identifier(name, FS, amplitude_gate_m_s2=0.0).update(np.sin(phase))[0]
    err = np.abs(est[n0:] - f * 1.02) / (0.02 * f)
    below = np.nonzero(err <= math.exp(-1.0))[0]
    return 2.0 * (below[0] + 1) / FS if below.size else t_after


def span_s(name: str, f: float) -> float:
    if name == "zero_crossing":
        from controller import zero_crossing as zc

        corners = zc.channel_corners_hz(0.4, 25.0, FS)
        corner = corners[corners <= zc.TRACK * f][-1] if np.any(corners <= zc.TRACK * f) else corners[0]
        periods = 2.0 if 1.0 / f <= zc.AVERAGE_BELOW_S * 1.001 else 1.0
        return periods / f + 8.0 / (2.0 * math.pi * corner)
    if name == "sine_fit":
        return min(max(4.0 / f, 0.5), 4.0)
    if name == "fft":
        return fft_peak.window_s(FS / 8, 512, f)
    return _recursive_span_s(name, f)


def accuracy(name: str, trials: int, freqs) -> list[dict]:
    rows = []
    for k, f in enumerate(freqs):
        span = span_s(name, f)
        seconds = span + max(4.0, 8.0 / f)
        rng = np.random.default_rng(1000 + k)
        errors = []
        for _ in range(trials):
            est = Identifier(name, FS, amplitude_gate_m_s2=0.0).update(_noisy_sine(f, seconds, rng))[0]
            errors.append(est[-1] - f)
        errors = np.asarray(errors)
        n = int(round(span * FS))
        bound = crlb_std_hz(n)
        rmse = float(np.sqrt(np.nanmean(errors**2))) if np.all(np.isfinite(errors)) else math.inf
        rows.append({"frequency_hz": float(f), "span_s": float(span), "span_samples": int(n), "trials": trials,
                     "rmse_hz": rmse, "crlb_hz": float(bound), "rmse_over_crlb": float(rmse / bound),
                     "below_the_bound": bool(rmse / bound < 1.0)})
    return rows


SERVO_HZ, SERVO_DAMPING = 60.0, 0.7  # the mock vibrator's position servo (configs/plant.toml)


def step_acceleration(f0: float, f1: float, t0: float, t1: float, seed: int, amplitude_m: float = 1e-3,
                      snr_db: float = SNR_DB) -> np.ndarray:
    """The acceleration of a phase-continuous displacement sine stepping f0 -> f1 at t0 (t0 + t1
    seconds at FS), with a 2nd harmonic of 10 % and a 3rd of 5 % and white noise at snr_db of the
    second step. The displacement goes through a vibrator's position servo (SERVO_HZ, SERVO_DAMPING)
    before it is differentiated: the step changes the velocity by A (w1 - w0) cos(phase), which the
    servo spreads over a few milliseconds as a vibrator does (differentiated without it, a 3-sample
    spike). Left out altogether (the acceleration's amplitude switched alone) the velocity would jump
    by up to 0.1 m/s and the displacement drift off, which no rig produces, and a DC blocker's
    remainder of that imbalance reads as a low input for seconds."""
    from scipy import signal

    freq = np.r_[np.full(int(t0 * FS) + 2, f0), np.full(int(t1 * FS) + 2, f1)]
    rng = np.random.default_rng(seed)
    ph = 2 * np.pi * np.cumsum(freq) / FS + rng.uniform(0, 2 * np.pi)
    w = 2 * np.pi * SERVO_HZ
    b, a_den = signal.bilinear([w * w], [1.0, 2.0 * SERVO_DAMPING * w, w * w], FS)
    d_set = amplitude_m * np.sin(ph)
    d, _ = signal.lfilter(b, a_den, d_set, zi=signal.lfilter_zi(b, a_den) * d_set[0])
    a = np.gradient(np.gradient(d, 1 / FS), 1 / FS)
    amp = (2 * np.pi * freq) ** 2 * amplitude_m
    a = a + amp * (0.10 * np.sin(2 * ph + 1.0) + 0.05 * np.sin(3 * ph + 2.0))
    a = a + rng.normal(0.0, 1.0, a.shape) * amp[-1] * math.sqrt(0.5 / 10 ** (snr_db / 10))
    return a[2:-2]


def _step_case(name: str, f0: float, f1: float, t0: float, t1: float, seed: int) -> dict:
    est = Identifier(name, FS, amplitude_gate_m_s2=0.0).update(step_acceleration(f0, f1, t0, t1, seed))[0]
    n0 = int(t0 * FS)
    err = np.abs(est[n0:] / f1 - 1.0)
    off = np.nonzero(~(err <= SETTLE_TOLERANCE))[0]
    settle = (off[-1] + 1) / FS if off.size else 0.0
    reacquired = settle < t1 - 1.0
    median = float(np.nanmedian(err[int(settle * FS):])) if reacquired else math.inf
    target = settle_target_s(name, f1)
    return {"f0": f0, "f1": f1, "seed": seed, "settle_s": float(settle), "settle_periods": float(settle * f1),
            "target_s": target, "within": None if target is None else bool(settle <= target),
            "reacquired": bool(reacquired), "median_error": float(median)}


def settle_target_s(name: str, f: float) -> float | None:
    if name in ("zero_crossing", "sogi_fll"):
        return max(3.0 / f, 0.3)
    if name == "sine_fit":
        return min(max(sine_fit.make(FS / 8, 0.4, 25.0)[0][sine_fit.P_PERIODS] / f, 0.5), 4.0) + 1.0 / f
    if name == "fft":
        return fft_peak.window_s(FS / 8, 512, f) + 1.0 / f
    return None


def noise_seeds(seed: int, draws: int) -> list[int]:
    """The noise (and phase) seeds each step is run with: the one every earlier note's rows used
    (0: the pair's 31 i + j), then draws - 1 more from the run's seed. One draw of the noise made
    180 of 180 steps settle in time where three draws found 3 of 270 late (a review's own seeds)."""
    return [0] + [int(s) for s in np.random.default_rng([seed, 7]).integers(1, 2**31 - 1, draws - 1)]


def steps(name: str, freqs, seeds=(0,)) -> dict:
    cases = []
    for i, f0 in enumerate(freqs):
        for j, f1 in enumerate(freqs):
            if f0 == f1:
                continue
            t0, t1 = max(6.0, 8.0 / f0), max(8.0, 12.0 / f1)
            for base in seeds:
                cases.append(_step_case(name, f0, f1, t0, t1, base + 31 * i + j))
    within = [c["within"] for c in cases if c["within"] is not None]
    worst = max(cases, key=lambda c: c["settle_s"] / (c["target_s"] or 1.0))
    return {"cases": len(cases), "reacquired": int(sum(c["reacquired"] for c in cases)),
            "within_target": int(sum(within)) if within else None, "has_target": bool(within),
            "worst": worst, "median_error_max": float(max(c["median_error"] for c in cases))}


def run(quick: bool = False, seed: int = 0) -> dict:
    from rig.robustness import draw_frequencies

    trials = 30 if quick else TRIALS
    acc_freqs = (2.0, 10.0) if quick else ACCURACY_FREQUENCIES
    settle_freqs = (0.8, 2.0, 5.0, 12.0, 20.0) if quick else SETTLE_FREQUENCIES
    drawn = [round(f, 3) for f in draw_frequencies(len(settle_freqs), seed)]
    seeds = noise_seeds(seed, 1 if quick else NOISE_DRAWS)
    rows = []
    for name in ESTIMATORS:
        acc = accuracy(name, trials, acc_freqs)
        rows.append({"identifier": name, "accuracy": acc,
                     "rmse_over_crlb_median": float(np.median([a["rmse_over_crlb"] for a in acc])),
                     "any_below_the_bound": any(a["below_the_bound"] for a in acc),
                     "steps_fixed_grid": steps(name, settle_freqs, seeds), "steps": steps(name, drawn, seeds)})
    return {"benchmark": "estimators", "sample_rate_hz": FS, "snr_db": SNR_DB, "trials": trials, "rows": rows,
            "fixed_grid_hz": list(settle_freqs), "drawn_grid_hz": drawn, "seed": seed, "noise_draws": len(seeds),
            "targets": {"best_rmse_over_crlb_max": 1.5, "median_error_max": 0.01}}
