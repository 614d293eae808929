"""First-harmonic gains of a stepped-sine session by lock-in demodulation.

For each step, after its settling time, the window is cut to a whole number of periods and
H = sum(y e^{-j phi}) / sum(x e^{-j phi}), phi = 2 pi f t. On the nonlinear plant this is the
first-harmonic gain at that amplitude, so the amplitude and the harmonic distortion go with it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Outputs reported against the input displacement x_input, in this order.
GAIN_OUTPUTS = ("defl_tyre", "a_body", "defl_susp")
# the signal whose gain each criterion judges
CRITERION_SIGNAL = {"safety": "defl_tyre", "comfort": "a_body", "travel": "defl_susp"}
HARMONICS = 5  # distortion from the 2nd to the 5th harmonic


@dataclass(frozen=True)
class Step:
    frequency_hz: float
    measure_start_s: float
    end_s: float


@dataclass(frozen=True)
class StepGain:
    frequency_hz: float
    amplitude_m: float  # first-harmonic amplitude of x_input in the window
    periods: int
    input_thd: float
    gains: dict[str, complex]  # output name -> complex first-harmonic gain
    thd: dict[str, float]      # output name -> harmonic distortion of the output


def harmonic_phasors(t: np.ndarray, y: np.ndarray, frequency_hz: float, harmonics: int) -> np.ndarray:
    """Complex amplitudes of harmonics 1..harmonics over the window (mean removed)."""
    y = y - y.mean()
    k = np.arange(1, harmonics + 1)[:, None]
    basis = np.exp(-2j * np.pi * frequency_hz * k * t[None, :])
    return 2.0 * (basis @ y) / len(y)


def distortion(phasors: np.ndarray) -> float:
    """Total harmonic distortion: RMS of harmonics 2.. relative to the fundamental."""
    fundamental = abs(phasors[0])
    return float(np.sqrt(np.sum(np.abs(phasors[1:]) ** 2)) / fundamental) if fundamental > 0 else math.nan


def whole_periods(step: Step, sample_rate_hz: float, n_samples: int) -> tuple[slice, int]:
    """The step's measuring window cut to a whole number of periods: (samples, periods)."""
    f = step.frequency_hz
    periods = int(math.floor((step.end_s - step.measure_start_s) * f + 1e-9))
    if periods < 1:
        raise ValueError(f"step at {f} Hz: the measuring window holds no whole period")
    i0 = int(math.ceil(step.measure_start_s * sample_rate_hz - 1e-9))
    n = int(round(periods / f * sample_rate_hz))
    if i0 + n > n_samples:
        raise ValueError(f"step at {f} Hz: the session ends before the step's window does")
    return slice(i0, i0 + n), periods


def hann_gain(t: np.ndarray, x: np.ndarray, y: np.ndarray, frequency_hz: float) -> complex:
    """First-harmonic gain y/x by a Hann-weighted lock-in over the samples given (whole periods).

    A rectangular lock-in over a few periods leaks what rings at another frequency into the first
    harmonic: after a step a suspension stuck by friction rings as one mass on the tyre at 4.25 Hz
    (tyre damping alone, tau ~ 16 s), millimetres of tyre deflection beside the 0.02 mm of a 0.63 Hz
    input. Hann sidelobes fall by 18 dB per octave, so that leak is gone."""
    phasor = np.exp(-2j * np.pi * frequency_hz * t) * np.hanning(len(t))
    return complex(np.dot(y, phasor) / np.dot(x, phasor))


def step_gain(t: np.ndarray, signals: dict[str, np.ndarray], step: Step, sample_rate_hz: float,
              outputs: tuple[str, ...] = GAIN_OUTPUTS) -> StepGain:
    f = step.frequency_hz
    window, periods = whole_periods(step, sample_rate_hz, len(t))
    tw = t[window]
    x = harmonic_phasors(tw, signals["x_input"][window], f, HARMONICS)
    gains, thd = {}, {}
    for name in outputs:
        y = harmonic_phasors(tw, signals[name][window], f, HARMONICS)
        gains[name] = complex(y[0] / x[0])
        thd[name] = distortion(y)
    return StepGain(f, float(abs(x[0])), periods, distortion(x), gains, thd)


def stepped_sine_gains(t: np.ndarray, signals: dict[str, np.ndarray], steps: list[Step],
                       sample_rate_hz: float) -> list[StepGain]:
    return [step_gain(t, signals, s, sample_rate_hz) for s in steps]


def write_gains_csv(path: str | Path, rows: list[StepGain], outputs: tuple[str, ...] = GAIN_OUTPUTS) -> None:
    """One row per step: frequency, input amplitude, then gain, phase and distortion per output."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = ["frequency_hz", "amplitude_m", "periods", "input_thd"]
    for name in outputs:
        header += [f"{name}_gain", f"{name}_phase_deg", f"{name}_thd"]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            line = [f"{r.frequency_hz:.6g}", f"{r.amplitude_m:.6e}", r.periods, f"{r.input_thd:.4e}"]
            for name in outputs:
                g = r.gains[name]
                line += [f"{abs(g):.6e}", f"{math.degrees(math.atan2(g.imag, g.real)):.3f}",
                         f"{r.thd[name]:.4e}"]
            w.writerow(line)
