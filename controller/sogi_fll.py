"""SOGI-FLL: a second-order generalised integrator locked to the input by a frequency-locked loop.

The SOGI is a resonator at the current frequency estimate w: v follows the input in phase, q is its
quadrature. The FLL moves w by -gamma * k * w * e * q / (v^2 + q^2): normalised by the amplitude
squared (independent of the signal level) and scaled with w, so it settles in about the same number
of periods at every frequency. Discretised with symplectic Euler, whose oscillator runs at
2 asin(w dt / 2) / dt rather than w: the estimate is corrected for that.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import dc_block, guided_lowpass, highpass_pole, within_factor

P_FS, P_WMIN, P_WMAX, P_K, P_GAMMA, P_HP = range(6)
N_PARAMS = 6
S_V, S_Q, S_W, S_X_PREV, S_HP, S_GUIDE = range(6)
S_LP = 6  # four one-pole low-pass states
S_F_OUT = 10  # the estimate, smoothed over half a period (the FLL ripples at twice the input)
N_STATE = 11
# the identifier's filter bank writes its coarse frequency into S_GUIDE: an estimate further than
# this factor from it is re-seeded there (a step the loop would follow slowly, or a harmonic it
# was pulled onto: at minimum damping friction's 3rd harmonic can be twice the fundamental)
GUIDE_AGREE = 1.4
PREFILTER = 2.0  # four one-pole low-passes at this many times the guide: friction's 3rd harmonic,
# twice the fundamental in the wheel acceleration, comes out at a fifth of it


def make(fs: float, f_min: float, f_max: float, k: float = 1.0, gamma: float = 0.3,
         f_start: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    p = np.zeros(N_PARAMS)
    p[P_FS] = fs
    p[P_WMIN] = 2.0 * math.pi * f_min
    p[P_WMAX] = 2.0 * math.pi * f_max
    p[P_K] = k
    p[P_GAMMA] = gamma
    p[P_HP] = highpass_pole(0.1 * f_min, fs)
    s = np.zeros(N_STATE)
    s[S_W] = 2.0 * math.pi * (f_start if f_start is not None else math.sqrt(f_min * f_max))
    return p, s


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    dt = 1.0 / p[P_FS]
    hp = dc_block(s, S_X_PREV, S_HP, p[P_HP], x)
    g = s[S_GUIDE]
    hp = guided_lowpass(s, S_LP, PREFILTER * g, p[P_FS], hp)
    v = s[S_V]
    q = s[S_Q]
    w = s[S_W]
    if g > 0.0:
        wg = 2.0 * math.pi * g
        if not within_factor(w, wg, GUIDE_AGREE):
            w = wg
    k = p[P_K]
    e = hp - v
    v = v + dt * (k * w * e - w * q)
    q = q + dt * w * v
    norm = v * v + q * q
    if norm > 0.0:
        w = w - dt * p[P_GAMMA] * k * w * w * e * q / norm
    w = min(max(w, p[P_WMIN]), p[P_WMAX])
    s[S_V] = v
    s[S_Q] = q
    s[S_W] = w
    f = 2.0 * math.asin(min(0.5 * w * dt, 1.0)) / dt / (2.0 * math.pi)
    prev = s[S_F_OUT]
    if prev <= 0.0 or abs(f - prev) > 0.2 * prev:  # a re-seed or a start: no smoothing across it
        s[S_F_OUT] = f
    else:
        s[S_F_OUT] = prev + (1.0 - math.exp(-2.0 * dt * f)) * (f - prev)
    return s[S_F_OUT]
