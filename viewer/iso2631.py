"""ISO 2631-1 (1997) frequency weighting W_k for vertical whole-body vibration, and its metrics.

W_k is the product of (Annex A): band limiting (2nd-order Butterworth high-pass at 0.4 Hz and
low-pass at 100 Hz), the acceleration-velocity transition (f3 = f4 = 12.5 Hz, Q4 = 0.63) and the
upward step (f5 = 2.37 Hz, Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91). The analog filter is discretised
with the bilinear transform, section by section (the transform is a substitution, so the product of
the four digital biquads is the transform of the product), and applied by a compiled cascade of
biquads in transposed direct form II, as scipy.signal's sosfilt does. Not through scipy.signal:
importing it took 0.5-0.8 s of every process that computes a session's metrics (a campaign's
workers, `rig report`), more than the filtering of a whole session.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

F1, F2 = 0.4, 100.0
F3, F4, Q4 = 12.5, 12.5, 0.63
F5, Q5, F6, Q6 = 2.37, 0.91, 3.35, 0.91


def _sections() -> list[tuple[list[float], list[float]]]:
    """W_k's four analog second-order sections, (numerator, denominator) in s, highest power first."""
    w1, w2, w3, w4, w5, w6 = (2 * math.pi * f for f in (F1, F2, F3, F4, F5, F6))
    q = 1 / math.sqrt(2)
    return [([1, 0, 0], [1, w1 / q, w1**2]),                       # s^2 / (s^2 + s w1/Q + w1^2)
            ([0, 0, w2**2], [1, w2 / q, w2**2]),
            ([0, w4**2 / w3, w4**2], [1, w4 / Q4, w4**2]),    # (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)
            # (1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2) x (w5/w6)^2
            ([1, w5 / Q5, w5**2], [1, w6 / Q6, w6**2])]


def wk_analog() -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator (in s) of W_k."""
    num, den = np.array([1.0]), np.array([1.0])
    for b, a in _sections():
        num, den = np.polymul(num, np.trim_zeros(np.asarray(b, dtype=float), "f")), np.polymul(den, a)
    return num, den


def wk_gain(frequency_hz) -> np.ndarray:
    s = 2j * np.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    num, den = wk_analog()
    return np.abs(np.polyval(num, s) / np.polyval(den, s))


def wk_sos(sample_rate_hz: float) -> np.ndarray:
    return _wk_sos(float(sample_rate_hz)).copy()


def _bilinear(b, a, sample_rate_hz: float) -> np.ndarray:
    """One analog section b(s) / a(s) (second order) as a digital biquad [b0, b1, b2, 1, a1, a2]:
    s = 2 fs (z - 1) / (z + 1), both polynomials times (z + 1)^2."""
    k = 2.0 * sample_rate_hz

    def z_poly(c):
        c2, c1, c0 = c
        return np.array([c2 * k * k + c1 * k + c0, 2.0 * (c0 - c2 * k * k), c2 * k * k - c1 * k + c0])

    num, den = z_poly(b), z_poly(a)
    return np.concatenate([num / den[0], den / den[0]])


@functools.lru_cache(maxsize=8)
def _wk_sos(sample_rate_hz: float) -> np.ndarray:
    """Designed once per rate: a campaign computes the metrics of thousands of sessions."""
    if sample_rate_hz < 2.5 * F2:
        raise ValueError(f"W_k needs a sample rate of at least {2.5 * F2:g} Hz, got {sample_rate_hz:g}")
    return np.array([_bilinear(b, a, sample_rate_hz) for b, a in _sections()])


@njit(cache=True)
def _sos_filter(sos, x):
    """The cascade of biquads (rows b0 b1 b2 1 a1 a2), transposed direct form II, from rest."""
    y = x.copy()
    for j in range(sos.shape[0]):
        b0, b1, b2, a1, a2 = sos[j, 0], sos[j, 1], sos[j, 2], sos[j, 4], sos[j, 5]
        z1 = 0.0
        z2 = 0.0
        for i in range(y.shape[0]):
            xi = y[i]
            yi = b0 * xi + z1
            z1 = b1 * xi - a1 * yi + z2
            z2 = b2 * xi - a2 * yi
            y[i] = yi
    return y


def weighted(acceleration: np.ndarray, sample_rate_hz: float) -> np.ndarray:
    return _sos_filter(wk_sos(sample_rate_hz), np.ascontiguousarray(acceleration, dtype=float))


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
