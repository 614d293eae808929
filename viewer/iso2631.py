"""ISO 2631-1 (1997) frequency weighting W_k for vertical whole-body vibration, and its metrics.

W_k is the product of (Annex A): band limiting (2nd-order Butterworth high-pass at 0.4 Hz and
low-pass at 100 Hz), the acceleration-velocity transition (f3 = f4 = 12.5 Hz, Q4 = 0.63) and the
upward step (f5 = 2.37 Hz, Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91). The analog filter is discretised
with the bilinear transform (pre-warped at 10 Hz) and applied with scipy.signal's sosfilt.
"""

from __future__ import annotations

import functools
import math

import numpy as np


def _signal():
    """scipy.signal, imported when first used: half a second of every process that reads this module."""
    from scipy import signal

    return signal

F1, F2 = 0.4, 100.0
F3, F4, Q4 = 12.5, 12.5, 0.63
F5, Q5, F6, Q6 = 2.37, 0.91, 3.35, 0.91


def wk_analog() -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator (in s) of W_k."""
    w1, w2, w3, w4, w5, w6 = (2 * math.pi * f for f in (F1, F2, F3, F4, F5, F6))
    q = 1 / math.sqrt(2)
    hp = ([1, 0, 0], [1, w1 / q, w1**2])                       # s^2 / (s^2 + s w1/Q + w1^2)
    lp = ([w2**2], [1, w2 / q, w2**2])
    transition = ([w4**2 / w3, w4**2], [1, w4 / Q4, w4**2])    # (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)
    # (1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2) x (w5/w6)^2
    step = ([1, w5 / Q5, w5**2], [1, w6 / Q6, w6**2])
    num = np.polymul(np.polymul(hp[0], lp[0]), np.polymul(transition[0], step[0]))
    den = np.polymul(np.polymul(hp[1], lp[1]), np.polymul(transition[1], step[1]))
    return num, den


def wk_gain(frequency_hz) -> np.ndarray:
    num, den = wk_analog()
    _, h = _signal().freqs(num, den, worN=2 * np.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float)))
    return np.abs(h)


def wk_sos(sample_rate_hz: float) -> np.ndarray:
    return _wk_sos(float(sample_rate_hz)).copy()


@functools.lru_cache(maxsize=8)
def _wk_sos(sample_rate_hz: float) -> np.ndarray:
    """Designed once per rate: a campaign computes the metrics of thousands of sessions."""
    if sample_rate_hz < 2.5 * F2:
        raise ValueError(f"W_k needs a sample rate of at least {2.5 * F2:g} Hz, got {sample_rate_hz:g}")
    signal = _signal()
    num, den = wk_analog()
    z, p, k = signal.tf2zpk(num, den)
    zd, pd, kd = signal.bilinear_zpk(z, p, k, sample_rate_hz)
    return signal.zpk2sos(zd, pd, kd)


def weighted(acceleration: np.ndarray, sample_rate_hz: float) -> np.ndarray:
    return _signal().sosfilt(wk_sos(sample_rate_hz), np.asarray(acceleration, dtype=float))


def comfort_metrics(acceleration: np.ndarray, sample_rate_hz: float) -> dict[str, float]:
    """Weighted RMS, MTVV (largest 1 s running RMS) and VDV (fourth-power dose) of a vertical
    acceleration (m/s^2)."""
    aw = weighted(acceleration, sample_rate_hz)
    n = len(aw)
    rms = float(np.sqrt(np.mean(aw**2))) if n else math.nan
    window = int(round(sample_rate_hz))
    if n >= window:
        c = np.concatenate([[0.0], np.cumsum(aw**2)])
        mtvv = float(np.sqrt(np.max(c[window:] - c[:-window]) / window))
    else:
        mtvv = rms
    vdv = float(np.sum(aw**4) / sample_rate_hz) ** 0.25 if n else math.nan
    return {"weighted_rms_m_s2": rms, "mtvv_m_s2": mtvv, "vdv_m_s1_75": vdv}
