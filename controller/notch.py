"""Regalia's lattice adaptive notch filter.

A second-order all-pass in two-multiplier lattice form, with k1 = -cos(w0) (the notch frequency)
and k2 (the bandwidth); the notch output is y = (x + allpass(x)) / 2, which vanishes at w0. The
lattice keeps the filter stable for |k1|, |k2| < 1 and decouples frequency from bandwidth, so k1
alone is adapted, by a normalised gradient step that drives y towards zero with the first lattice
stage's delayed output as the regressor. The bandwidth follows the estimate (a fixed fraction of
it), so the notch is as selective at 0.5 Hz as at 20 Hz. The estimate is smoothed over half a
period (as the SOGI's): k1's gradient steps are fixed in k1, and at low frequency a step of k1
is a large step of frequency (dw = dk1 / sin w), so at 0.5 Hz the raw estimate rippled 2.6 %.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import dc_block, guided_lowpass, highpass_pole, within_factor

P_FS, P_KMIN, P_KMAX, P_MU, P_REL_BW, P_POWER, P_HP = range(7)
N_PARAMS = 7
S_K1, S_B0, S_B1, S_POWER, S_X_PREV, S_HP, S_GUIDE = range(7)
S_LP = 7  # four one-pole low-pass states
S_F_OUT = 11  # the estimate, smoothed over half a period
N_STATE = 12
# the identifier's filter bank writes its coarse frequency into S_GUIDE: a notch further than this
# factor from it is re-seeded there (after a large step down the gradient alone never came back)
GUIDE_AGREE = 1.4
PREFILTER = 2.0  # four one-pole low-passes at this many times the guide: friction's 3rd harmonic,
# twice the fundamental in the wheel acceleration, comes out at a fifth of it


def make(fs: float, f_min: float, f_max: float, mu: float = 0.02, relative_bandwidth: float = 0.6,
         f_start: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    p = np.zeros(N_PARAMS)
    p[P_FS] = fs
    p[P_KMIN] = -math.cos(2.0 * math.pi * f_min / fs)
    p[P_KMAX] = -math.cos(2.0 * math.pi * min(f_max, 0.45 * fs) / fs)
    p[P_MU] = mu
    p[P_REL_BW] = relative_bandwidth
    p[P_POWER] = math.exp(-2.0 * math.pi * 0.5 * f_min / fs)  # regressor power averaging
    p[P_HP] = highpass_pole(0.1 * f_min, fs)
    s = np.zeros(N_STATE)
    s[S_K1] = -math.cos(2.0 * math.pi * (f_start if f_start is not None else math.sqrt(f_min * f_max)) / fs)
    return p, s


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    hp = dc_block(s, S_X_PREV, S_HP, p[P_HP], x)
    g = s[S_GUIDE]
    hp = guided_lowpass(s, S_LP, PREFILTER * g, p[P_FS], hp)
    k1 = s[S_K1]
    if g > 0.0:
        wg = 2.0 * math.pi * g / p[P_FS]
        w_now = math.acos(-k1)
        if not within_factor(w_now, wg, GUIDE_AGREE):
            k1 = min(max(-math.cos(wg), p[P_KMIN]), p[P_KMAX])
    w0 = math.acos(-k1)
    half_bw = 0.5 * p[P_REL_BW] * w0
    t = math.tan(half_bw)
    k2 = (1.0 - t) / (1.0 + t)
    b0p = s[S_B0]
    b1p = s[S_B1]
    f1 = hp - k2 * b1p
    f0 = f1 - k1 * b0p
    b1 = k1 * f0 + b0p
    b2 = k2 * f1 + b1p
    y = 0.5 * (hp + b2)
    power = p[P_POWER] * s[S_POWER] + (1.0 - p[P_POWER]) * b0p * b0p
    if power > 0.0:
        k1 = k1 - p[P_MU] * y * b0p / power
    k1 = min(max(k1, p[P_KMIN]), p[P_KMAX])
    s[S_K1] = k1
    s[S_B0] = f0
    s[S_B1] = b1
    s[S_POWER] = power
    f = math.acos(-k1) * p[P_FS] / (2.0 * math.pi)
    prev = s[S_F_OUT]
    if prev <= 0.0 or abs(f - prev) > 0.2 * prev:  # a re-seed or a start: no smoothing across it
        s[S_F_OUT] = f
    else:
        s[S_F_OUT] = prev + (1.0 - math.exp(-2.0 * f / p[P_FS])) * (f - prev)
    return s[S_F_OUT]
