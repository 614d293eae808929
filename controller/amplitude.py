"""Amplitude of the wheel acceleration: RMS over a sliding window times sqrt(2) (paper, 3.2).

A ring buffer of the window's squared (DC-blocked) samples and their running sum: O(1) per sample,
constant memory; the sum is recomputed from the buffer once per window so rounding cannot drift.
At low frequency a 0.5 s window holds less than a period and the estimate swings (theory.md: up to
+28 / -40 % at 0.5 Hz); the window is configurable.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import dc_block, highpass_pole

P_N, P_HP = range(2)
S_COUNT, S_SUM, S_X_PREV, S_HP, S_NEXT = range(5)  # S_NEXT: the ring's next slot (no modulo a sample)
S_BUFFER = 5


def make(fs: float, window_s: float, f_min: float) -> tuple[np.ndarray, np.ndarray]:
    n = max(1, int(round(window_s * fs)))
    p = np.array([float(n), highpass_pole(0.1 * f_min, fs)])
    s = np.zeros(S_BUFFER + n)
    return p, s


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    n = int(p[P_N])
    hp = dc_block(s, S_X_PREV, S_HP, p[P_HP], x)
    i = int(s[S_NEXT])
    sq = hp * hp
    total = s[S_SUM] + sq - s[S_BUFFER + i]
    s[S_BUFFER + i] = sq
    s[S_COUNT] += 1.0
    i += 1
    if i == n:  # exact resum once per window
        i = 0
        total = 0.0
        for k in range(n):
            total += s[S_BUFFER + k]
    s[S_NEXT] = i
    s[S_SUM] = total
    filled = min(s[S_COUNT], float(n))
    return math.sqrt(2.0 * max(total, 0.0) / filled)
