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


ROAD_CORNER_HZ = 50.0  # road_acceleration's two low-passes (the second difference is taken of them)
# the road's acceleration from the tyre force (see road_acceleration): its memory, six values from
# a base index: the last tyre force, its two low-passes, the second a sample before, and the wheel
# acceleration's two low-passes
R_FORCE_PREV, R_F1, R_F2, R_F2_BEFORE, R_W1, R_W2 = range(6)
ROAD_STATE = 6


@njit(cache=True, inline="always", error_model="numpy")
def road_acceleration(state, base, alpha, fs2, tau_fs, kt, force, a_wheel):
    """The road's acceleration h'' from the wheel's and the tyre's dynamic force (M a_body + m a_wheel,
    Newton on the two masses: force = k_t (h - z_wheel) + c_t (h' - z_wheel')), so
    h'' = a_wheel + (force / (k_t + s c_t))'': the tyre's damping as a delay of tau = c_t / k_t
    (force - tau force', first order: 0.17 ms, 0.016 rad at 14 Hz; left out, at minimum damping near
    the wheel mode, where the tyre's deflection is largest, the road read 9 % short), both terms through
    the same two one-pole low-passes (alpha) and the force's second derivative their second difference
    (fs2 = fs^2), so the reading is the previous sample's (1 ms late at 1 kHz) and a sine's is
    a^2 / |1 - (1 - a) e^-jwT|^2 of its size (`road_gain`). tau_fs: tau x fs. Whatever acts between
    the masses cancels in it (damper, friction, switching), and so do the suspension's free
    vibrations: a pure sine for a sine input, as long as the tyre touches the road."""
    delayed = force - tau_fs * (force - state[base + R_FORCE_PREV])
    state[base + R_FORCE_PREV] = force
    f1 = state[base + R_F1] + alpha * (delayed - state[base + R_F1])
    f2 = state[base + R_F2] + alpha * (f1 - state[base + R_F2])
    w1 = state[base + R_W1] + alpha * (a_wheel - state[base + R_W1])
    road = state[base + R_W2] + fs2 * (f2 - 2.0 * state[base + R_F2] + state[base + R_F2_BEFORE]) / kt
    state[base + R_F1] = f1
    state[base + R_F2_BEFORE] = state[base + R_F2]
    state[base + R_F2] = f2
    state[base + R_W2] += alpha * (w1 - state[base + R_W2])
    state[base + R_W1] = w1
    return road


@njit(cache=True, inline="always", error_model="numpy")
def road_gain(alpha, cos_wt):
    """The size of road_acceleration's reading of a sine over the sine's (the two low-passes' power
    gain at w, cos_wt = cos(w T)): 0.92 at 14.4 Hz for 50 Hz corners at 1 kHz. (The second difference
    of a sampled sine is w^2 (1 - (wT)^2 / 12): 0.2 % short at 25 Hz, left out.)"""
    b = 1.0 - alpha
    return alpha * alpha / (1.0 - 2.0 * b * cos_wt + b * b)
