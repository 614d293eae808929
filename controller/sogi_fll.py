"""SOGI-FLL: a second-order generalised integrator locked to the input by a frequency-locked loop.

The SOGI is a resonator at the current frequency estimate w: v follows the input in phase, q is its
quadrature. The FLL moves w by -gamma * k * w * e * q / (v^2 + q^2): normalised by the amplitude
squared (independent of the signal level) and scaled with w, so it settles in about the same number
of periods at every frequency. Discretised with symplectic Euler, whose oscillator runs at
2 asin(w dt / 2) / dt rather than w: the estimate is corrected for that.

Acquisition and tracking are separate: the FLL tracks (its smooth estimate is the output), and a
frequency counter acquires. The FLL alone crosses a large step slowly (its pull shrinks as the
SOGI's band leaves the input: 4-6 periods to come within 2 % after 0.92 -> 1.73 Hz, against a target
of 3) and the filter bank's coarse opinion, which re-seeded it before, wanders by 20 % while the old
and the new bands trade energy. So the zero-crossing identifier (`zero_crossing`, with the same
guides) runs beside it, and when its frequency and the FLL's disagree by more than REACQUIRE the
FLL is re-seeded at the counter's frequency (and its output smoothing restarts there). After a
step's re-seed the FLL acquires: for ACQUIRE_PERIODS it is re-seeded at each new reading of the
counter that differs from it, since a step's first reading is often its transient's. Between steps
the two agree and the FLL is left alone: its noise and ripple are its own, not the counter's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import zero_crossing
from .dsp import dc_block, guided_lowpass, highpass_pole, within_factor

P_FS, P_WMIN, P_WMAX, P_K, P_GAMMA, P_HP = range(6)
P_ZC = 6  # then the frequency counter's parameters
N_PARAMS = P_ZC + zero_crossing.N_PARAMS
S_V, S_Q, S_W, S_X_PREV, S_HP, S_GUIDE = range(6)
S_LP = 6  # four one-pole low-pass states
S_F_OUT = 10  # the estimate, smoothed over half a period (the FLL ripples at twice the input)
S_HOLD = 11  # periods left of the FLL's hold after a re-seed
S_CORNER = 12  # the prefilter's corner (Hz), set at each re-seed
S_RESEEDS = 13  # re-seeds so far (how often the counter overruled the FLL)
S_LAST_COUNTER, S_JITTER = 14, 15  # the counter's last reading; its scatter about the FLL's (relative)
S_LOW_REF, S_LOW_SINCE = 16, 17  # a counter reading only the bank's low opinion backs, and since when
S_ACQUIRE = 18  # periods left of acquisition after a step's re-seed (see ACQUIRE_PERIODS)
S_ZC = 19  # then the frequency counter's state (its guides: S_ZC + zero_crossing.S_GUIDE, _LOW)
N_STATE = S_ZC + zero_crossing.N_STATE
# the FLL is re-seeded at the counter's frequency when the two differ by more than this factor,
# or by JITTER_TIMES the counter's own scatter about the FLL where that is more: at 20 dB the
# scatter is a few tenths of a percent and the 2 % an estimate must come within after a step
# decides; at 3 dB the counter's readings scatter by 2 % and more, and re-seeding at every one of
# them made the output the counter's (its median error 1.41 % at 3.3 Hz, the FLL's own 0.70 %).
# The scatter is learnt from the readings while the FLL tracks (not held after a re-seed), each
# off it by less than STEP_CHANGE (a step's own disagreement is none). The counter follows the
# filter bank's coarse opinion where its crossings do not (a harmonic, an octave error), so a
# harmonic the FLL was pulled onto (at minimum damping friction's 3rd can be twice the fundamental)
# is left this way too
REACQUIRE = 1.02
JITTER_TIMES = 3.0
JITTER_ALPHA = 0.05  # per reading of the counter (two a period)
STEP_CHANGE = 0.1  # a reading this far off the FLL's is a step, no scatter
# a counter further than this from the filter bank's coarse opinion is not believed at once; the
# FLL is then re-seeded at the coarse opinion when it is this far from it itself. In broadband noise
# the counter can fall to the bank's steeper weighting's peak (0.5 Hz under a 15 Hz input at 10 dB,
# for up to 0.8 s at a time); but the same low opinion is right under a suspension stuck by friction,
# whose ringing at 4.25 Hz wins the velocity weighting over a 0.57 Hz input. So a counter the low
# opinion backs is believed once it has held within LOW_SAME for LOW_CONFIRM_PERIODS of its period
GUIDE_AGREE = 1.4
LOW_SAME = 1.05
LOW_CONFIRM_PERIODS = 1.0
# after a re-seed at a step (a reading more than STEP_CHANGE off) each new reading of the counter
# that differs from the FLL by more than ACQUIRE_TOL re-seeds it again, for this many periods. The
# first reading after a step is often a transient's (4.14 Hz after 0.92 -> 4.23 Hz, 2.2 % off): the
# next one, 1.8 % off, was under REACQUIRE and left to the FLL, which took 0.2 s more (4 periods) to
# pull the last 2 %. Only a step opens acquisition and its re-seeds do not extend it, so a noisy
# counter cannot keep it open and make the output its own (medians at 3 dB unchanged)
ACQUIRE_PERIODS = 4.0
ACQUIRE_TOL = 0.005
HOLD_PERIODS = 1.0  # after a re-seed the FLL holds the counter's frequency while the SOGI settles
DC_BLOCK = 0.5  # the input DC blocker corner, times f_min (as the counter's)
PREFILTER = 2.0  # four one-pole low-passes at this many times the guide: friction's 3rd harmonic,
# twice the fundamental in the wheel acceleration, comes out at a fifth of it


def make(fs: float, f_min: float, f_max: float, k: float = 1.0, gamma: float = 0.3,
         f_start: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    zc_p, zc_s = zero_crossing.make(fs, f_min, f_max)
    p = np.zeros(N_PARAMS)
    p[P_ZC:] = zc_p
    p[P_FS] = fs
    p[P_WMIN] = 2.0 * math.pi * f_min
    p[P_WMAX] = 2.0 * math.pi * f_max
    p[P_K] = k
    p[P_GAMMA] = gamma
    p[P_HP] = highpass_pole(DC_BLOCK * f_min, fs)
    s = np.zeros(N_STATE)
    s[S_ZC:] = zc_s
    s[S_W] = 2.0 * math.pi * (f_start if f_start is not None else math.sqrt(f_min * f_max))
    return p, s


@njit(cache=True, inline="always")
def _estimate_hz(w, dt):
    """The frequency the discretised oscillator runs at, for the FLL's w."""
    return 2.0 * math.asin(min(0.5 * w * dt, 1.0)) / dt / (2.0 * math.pi)


@njit(cache=True, inline="always")
def _believed(s, p, f_counter, g):
    """Whether the counter's reading may re-seed the FLL: it agrees with the bank's coarse opinion
    g, or (see LOW_CONFIRM_PERIODS) with its low opinion and has held for long enough. The time it
    has held runs on while g agrees too: under the stuck suspension g swung between the ringing
    (4.03 Hz) and the input (0.72 Hz) every 50-100 ms, and a confirmation started again at each
    agreement never finished, so the FLL was re-seeded at the ringing every time g swung to it
    (113 re-seeds in 25 s, the median 1.1 % off a 0.75 Hz input)."""
    low = s[S_ZC + zero_crossing.S_GUIDE_LOW]
    backed_low = f_counter > 0.0 and low > 0.0 and within_factor(f_counter, low, GUIDE_AGREE)
    n = s[S_ZC + zero_crossing.S_N]
    if not backed_low:
        s[S_LOW_REF] = 0.0
    elif not (s[S_LOW_REF] > 0.0 and within_factor(f_counter, s[S_LOW_REF], LOW_SAME)):
        s[S_LOW_REF] = f_counter
        s[S_LOW_SINCE] = n
    if g <= 0.0 or within_factor(f_counter, g, GUIDE_AGREE):
        return True
    return backed_low and (n - s[S_LOW_SINCE]) / p[P_FS] * f_counter >= LOW_CONFIRM_PERIODS


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    dt = 1.0 / p[P_FS]
    hp = dc_block(s, S_X_PREV, S_HP, p[P_HP], x)
    g = s[S_GUIDE]
    s[S_ZC + zero_crossing.S_GUIDE] = g
    f_counter = zero_crossing.step(s[S_ZC:], p[P_ZC:], x)
    v = s[S_V]
    q = s[S_Q]
    w = s[S_W]
    f_now = s[S_F_OUT] if s[S_F_OUT] > 0.0 else _estimate_hz(w, dt)
    seed = 0.0
    acquiring = s[S_ACQUIRE] > 0.0
    if acquiring:
        s[S_ACQUIRE] -= dt * f_now
    if f_counter > 0.0 and _believed(s, p, f_counter, g):
        off = abs(f_counter / f_now - 1.0)
        new_reading = f_counter != s[S_LAST_COUNTER]
        if acquiring:
            if new_reading and off > ACQUIRE_TOL:
                seed = f_counter
        else:
            if new_reading and s[S_HOLD] <= 0.0 and off < STEP_CHANGE:
                s[S_JITTER] += JITTER_ALPHA * (off - s[S_JITTER])  # a new reading, the FLL tracking
            if off > max(REACQUIRE - 1.0, JITTER_TIMES * s[S_JITTER]):
                seed = f_counter
                if off > STEP_CHANGE:
                    s[S_ACQUIRE] = ACQUIRE_PERIODS
    elif g > 0.0 and not within_factor(f_now, g, GUIDE_AGREE) and not (
            math.isnan(f_counter) and s[S_LOW_REF] > 0.0 and within_factor(f_now, s[S_LOW_REF], LOW_SAME)):
        seed = g  # (not when the counter only paused, reading nothing, while the FLL follows its low reading)
    s[S_LAST_COUNTER] = f_counter
    reseeded = seed > 0.0
    if reseeded:
        w = 2.0 * math.sin(math.pi * seed * dt) / dt  # the w whose estimate is the seed
        f_now = seed
        s[S_HOLD] = HOLD_PERIODS
        s[S_RESEEDS] += 1.0
        s[S_CORNER] = PREFILTER * seed
    corner = s[S_CORNER] if s[S_CORNER] > 0.0 else PREFILTER * g
    hp = guided_lowpass(s, S_LP, corner, p[P_FS], hp)
    k = p[P_K]
    e = hp - v
    v = v + dt * (k * w * e - w * q)
    q = q + dt * w * v
    norm = v * v + q * q
    if s[S_HOLD] > 0.0:
        s[S_HOLD] -= dt * f_now
    elif norm > 0.0:
        w = w - dt * p[P_GAMMA] * k * w * w * e * q / norm
    w = min(max(w, p[P_WMIN]), p[P_WMAX])
    s[S_V] = v
    s[S_Q] = q
    s[S_W] = w
    f = _estimate_hz(w, dt)
    prev = s[S_F_OUT]
    if reseeded or prev <= 0.0:  # no smoothing across a re-seed or from the start
        s[S_F_OUT] = f
    else:
        s[S_F_OUT] = prev + (1.0 - math.exp(-2.0 * dt * f)) * (f - prev)
    return s[S_F_OUT]
