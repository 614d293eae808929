"""Dominant frequency on a sliding, Hann-windowed DFT with interpolation between bins.

For polyharmonic and random inputs (the paper's conclusion): every `update_every` samples the last
`window` samples (a ring buffer) are windowed and transformed, only over the bins inside
[f_min, f_max] (a direct DFT, cheaper than a whole FFT for the few bins that matter); the largest
bin is refined by Gaussian (log-parabolic) interpolation of its neighbours, nearly unbiased for a
Hann window. Biased when the window holds fewer than about four cycles (theory.md): at 125 Hz a
512-sample window is 4.1 s, so below about 1 Hz; at 0.5 Hz (two cycles) the estimate rippled
2.6 % and never stayed within 2 % after a step. So a second ring of the same length runs at half
the rate (pairs of samples averaged: 8.2 s) and is transformed instead while the identifier's
guide is below LONG_BELOW_HZ (back above LONG_ABOVE_HZ): both rings are always filled, so a
switch finds the other one full.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import dc_block, highpass_pole

P_FS, P_FMIN, P_FMAX, P_N, P_EVERY, P_HP = range(6)
N_PARAMS = 6
S_COUNT, S_COUNTDOWN, S_F_OUT, S_X_PREV, S_HP, S_GUIDE, S_LONG_COUNT, S_PAIR_SUM, S_LONG = range(9)
S_BUFFER = 9  # ring buffer (N), the Hann window (N), cos and sin tables (N each), the long ring (N)
LONG_BELOW_HZ = 0.7  # the long ring below this guide (the short window holds 2.9 cycles)
LONG_ABOVE_HZ = 0.8  # and the short one again above this
# the identifier's filter bank writes its coarse frequency into S_GUIDE: the peak is searched only
# within this factor of it (the strongest line can be a harmonic of friction, twice the fundamental)
GUIDE_AGREE = 1.4


def make(fs: float, f_min: float, f_max: float, window: int = 512, update_every: int = 16
         ) -> tuple[np.ndarray, np.ndarray]:
    p = np.zeros(N_PARAMS)
    p[P_FS] = fs
    p[P_FMIN] = f_min
    p[P_FMAX] = f_max
    p[P_N] = window
    p[P_EVERY] = update_every
    p[P_HP] = highpass_pole(0.1 * f_min, fs)
    s = np.zeros(S_BUFFER + 5 * window)
    n = np.arange(window)
    s[S_BUFFER + window:S_BUFFER + 2 * window] = 0.5 - 0.5 * np.cos(2 * np.pi * n / window)
    s[S_BUFFER + 2 * window:S_BUFFER + 3 * window] = np.cos(2 * np.pi * n / window)
    s[S_BUFFER + 3 * window:S_BUFFER + 4 * window] = np.sin(2 * np.pi * n / window)
    s[S_F_OUT] = np.nan
    return p, s


def window_s(fs: float, window: int, f: float) -> float:
    """The span of the window transformed at a steady input of f Hz (s)."""
    return window / fs * (2.0 if f < LONG_BELOW_HZ else 1.0)


@njit(cache=True, error_model="numpy")
def _magnitude(s, ring, n, k, start, mean):
    win = S_BUFFER + n
    cos_t = S_BUFFER + 2 * n
    sin_t = S_BUFFER + 3 * n
    re = 0.0
    im = 0.0
    idx = 0
    for i in range(n):
        x = (s[ring + (start + i) % n] - mean) * s[win + i]
        re += x * s[cos_t + idx]
        im -= x * s[sin_t + idx]
        idx += k
        if idx >= n:
            idx -= n
    return math.sqrt(re * re + im * im)


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    n = int(p[P_N])
    hp = dc_block(s, S_X_PREV, S_HP, p[P_HP], x)
    count = int(s[S_COUNT])
    s[S_BUFFER + count % n] = hp
    long_ring = S_BUFFER + 4 * n
    if count % 2 == 0:
        s[S_PAIR_SUM] = hp
    else:
        long_count = int(s[S_LONG_COUNT])
        s[long_ring + long_count % n] = 0.5 * (s[S_PAIR_SUM] + hp)
        s[S_LONG_COUNT] = long_count + 1
    count += 1
    s[S_COUNT] = count
    s[S_COUNTDOWN] -= 1.0
    if count < n or s[S_COUNTDOWN] > 0.0:
        return s[S_F_OUT]
    s[S_COUNTDOWN] = p[P_EVERY]
    g = s[S_GUIDE]
    if g > 0.0 and g < LONG_BELOW_HZ and s[S_LONG_COUNT] >= n:
        s[S_LONG] = 1.0
    elif not (g > 0.0 and g < LONG_ABOVE_HZ) or s[S_LONG_COUNT] < n:
        s[S_LONG] = 0.0
    if s[S_LONG] > 0.0:
        ring, fs, start = long_ring, 0.5 * p[P_FS], int(s[S_LONG_COUNT]) % n
    else:
        ring, fs, start = S_BUFFER, p[P_FS], count % n  # start: the oldest sample
    mean = 0.0
    for i in range(n):
        mean += s[ring + i]
    mean /= n
    kmin = max(1, int(math.floor(p[P_FMIN] * n / fs)))
    kmax = min(n // 2 - 1, int(math.ceil(p[P_FMAX] * n / fs)))
    if g > 0.0:
        kmin = max(kmin, int(math.floor(g / GUIDE_AGREE * n / fs)))
        kmax = max(min(kmax, int(math.ceil(g * GUIDE_AGREE * n / fs))), kmin)
    best_k = -1
    best = 0.0
    below = _magnitude(s, ring, n, kmin - 1, start, mean) if kmin > 1 else 0.0
    mags_lo = 0.0
    for k in range(kmin, kmax + 1):
        m = _magnitude(s, ring, n, k, start, mean)
        if m > best:
            best = m
            best_k = k
            mags_lo = below
        below = m
    if best_k < 0 or best <= 0.0:
        s[S_F_OUT] = np.nan
        return s[S_F_OUT]
    mags_hi = _magnitude(s, ring, n, best_k + 1, start, mean)
    if mags_lo > 0.0 and mags_hi > 0.0:
        la = math.log(mags_lo)
        lb = math.log(best)
        lc = math.log(mags_hi)
        denom = la - 2.0 * lb + lc
        delta = 0.5 * (la - lc) / denom if denom < 0.0 else 0.0
    else:
        delta = 0.0
    f = (best_k + delta) * fs / n
    s[S_F_OUT] = f if p[P_FMIN] * 0.8 <= f <= p[P_FMAX] * 1.2 else np.nan
    return s[S_F_OUT]
