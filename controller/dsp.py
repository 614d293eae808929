"""Small numba building blocks shared by the estimators: one-pole coefficients, the DC blocker."""

from __future__ import annotations

import math

from numba import njit


def one_pole_alpha(corner_hz: float, sample_rate_hz: float) -> float:
    """Smoothing factor of a one-pole low-pass y += alpha (x - y) with the given corner."""
    return 1.0 - math.exp(-2.0 * math.pi * corner_hz / sample_rate_hz)


@njit(cache=True, inline="always")
def dc_block(state, i_x_prev, i_y, pole, x):
    """First-order DC blocker y[n] = pole (y[n-1] + x[n] - x[n-1]), its memory kept in `state`."""
    y = pole * (state[i_y] + x - state[i_x_prev])
    state[i_x_prev] = x
    state[i_y] = y
    return y


def highpass_pole(corner_hz: float, sample_rate_hz: float) -> float:
    return math.exp(-2.0 * math.pi * corner_hz / sample_rate_hz)


@njit(cache=True, inline="always")
def within_factor(x, ref, factor):
    """x within [ref / factor, ref * factor] (both positive): how the estimators and the policy judge
    whether two frequencies tell the same story."""
    return ref / factor <= x <= ref * factor


@njit(cache=True, inline="always")
def guided_lowpass(state, i_first, corner_hz, sample_rate_hz, x):
    """Four one-pole low-passes (24 dB per octave) at corner_hz, their memory in state[i_first:+4]:
    before an estimator that a harmonic stronger than the fundamental would pull off (its corner set
    by the identifier's filter bank, never by the estimator's own output). corner_hz <= 0: bypassed."""
    if corner_hz <= 0.0:
        return x
    alpha = 1.0 - math.exp(-2.0 * math.pi * corner_hz / sample_rate_hz)
    y = x
    for i in range(i_first, i_first + 4):
        y = state[i] + alpha * (y - state[i])
        state[i] = y
    return y
