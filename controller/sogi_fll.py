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

from .dsp import dc_block, highpass_pole

P_FS, P_WMIN, P_WMAX, P_K, P_GAMMA, P_HP = range(6)
N_PARAMS = 6
S_V, S_Q, S_W, S_X_PREV, S_HP = range(5)
N_STATE = 5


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
    v = s[S_V]
    q = s[S_Q]
    w = s[S_W]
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
    return 2.0 * math.asin(min(0.5 * w * dt, 1.0)) / dt / (2.0 * math.pi)
