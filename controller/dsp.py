"""Small numba building blocks shared by the estimators: one-pole filters and coefficients."""

from __future__ import annotations

import math

from numba import njit


def one_pole_alpha(corner_hz: float, sample_rate_hz: float) -> float:
    """Smoothing factor of a one-pole low-pass y += alpha (x - y) with the given corner."""
    return 1.0 - math.exp(-2.0 * math.pi * corner_hz / sample_rate_hz)


@njit(cache=True, inline="always")
def lowpass(y, x, alpha):
    return y + alpha * (x - y)


@njit(cache=True, inline="always")
def highpass(x, x_prev, y_prev, pole):
    """First-order DC blocker y[n] = pole (y[n-1] + x[n] - x[n-1])."""
    return pole * (y_prev + x - x_prev)


def highpass_pole(corner_hz: float, sample_rate_hz: float) -> float:
    return math.exp(-2.0 * math.pi * corner_hz / sample_rate_hz)
