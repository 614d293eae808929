"""The paper's identifier: period between zero crossings (Ślaski, section 3.1), made robust to harmonics.

The paper times the zero crossings of the wheel acceleration at high frequencies and of a
pseudo-velocity at low ones: both are ways of keeping what rings above the input out of the
crossings. On a suspension with dry friction that is not enough: at minimum damping each stick/slip
puts odd harmonics into the wheel acceleration that can be two to three times the fundamental, and a
tracking low-pass that follows its own estimate follows it up onto a harmonic and holds itself there
(3.2 Hz at 1 mm read as 13 Hz, the damper chattering). So here:

- a coarse opinion comes from the energy of a filter bank (`band_energy`: the lowest strong band,
  which a harmonic can never be), and never from this estimator's own output;
- the acceleration passes a DC blocker and four one-pole low-passes at TRACK x that coarse frequency
  (24 dB per octave: a 3rd harmonic twice as strong as the fundamental comes out at a fifth of it).
  The corner moves only when the coarse opinion leaves a band of +-CORNER_HOLD around it, so its
  jitter does not reach the crossings, and every crossing is taken back by the filters' delay at the
  latest period;
- a crossing counts only after the signal has been beyond a hysteresis band of the other sign (a
  fraction of the decaying peak envelope); its instant is interpolated between the two samples; a
  period is the sum of the last two half periods (robust to an offset); a half period outside the
  plausible range breaks the chain; a period far from the previous one is held back until the next
  one confirms it (a glitch is one crossing, a real step repeats); no crossing for 1 / f_min resets;
- the output is the crossings' frequency while it agrees with the coarse opinion within a factor
  AGREE, and the coarse opinion otherwise (a harmonic, an octave error or a stale period cannot
  pass), NaN while neither has one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import band_energy
from .dsp import highpass_pole

# parameters (the bank's follow from P_BANK on)
P_FS, P_FMIN, P_FMAX, P_HYST, P_CONSIST, P_HP = range(6)
P_BANK = 6
# state (the bank's follows from S_BANK on)
S_N, S_X_PREV, S_HP, S_LP1, S_LP2, S_LP3, S_LP4, S_FC = range(8)
S_PREV, S_ARMED, S_LAST_T, S_LAST_HALF, S_LAST_RAW, S_PERIOD, S_ENV, S_COARSE, S_HALF3, S_HALF4 = range(8, 18)
S_BANK = 18
DC_BLOCK = 0.5  # the input's DC blocker corner, times f_min: a sensor offset (tens of mm/s^2) is gone
# within seconds, where a decaying remainder of it biases periods (3 % at 0.63 Hz with 0.1)
TRACK = 2.0  # the low-passes' corner, times the coarse frequency
CORNER_HOLD = 1.2  # the corner moves when the coarse opinion leaves [1/1.2, 1.2] x where it was set
AGREE = 1.4  # the crossings' frequency is believed within this factor of the coarse opinion
BANK_SHARE = 1.0
BANK_WEIGHT = 2.0
SAME = 0.0  # two periods this close belong to the same input (0: one period only)


def make(fs: float, f_min: float, f_max: float, hysteresis: float = 0.2, consistency: float = 0.4
         ) -> tuple[np.ndarray, np.ndarray]:
    bank_p, bank_s = band_energy.make(fs, f_min, f_max, BANK_SHARE, BANK_WEIGHT)
    p = np.zeros(P_BANK + bank_p.shape[0])
    p[P_FS] = fs
    p[P_FMIN] = f_min
    p[P_FMAX] = f_max
    p[P_HYST] = hysteresis
    p[P_CONSIST] = consistency
    p[P_HP] = highpass_pole(DC_BLOCK * f_min, fs)
    p[P_BANK:] = bank_p
    s = np.zeros(S_BANK + bank_s.shape[0])
    s[S_FC] = 2.0 * f_max  # wide open until the bank has an opinion
    s[S_BANK:] = bank_s
    return p, s


@njit(cache=True, inline="always", error_model="numpy")
def _filter_delay(p, f, fc):
    """How late (s) a crossing at frequency f comes out of the four low-passes at fc, less the DC
    blocker's small lead."""
    lag = 4.0 * math.atan(f / fc) - math.atan(DC_BLOCK * p[P_FMIN] / f)
    return lag / (2.0 * math.pi * f)


@njit(cache=True, inline="always", error_model="numpy")
def _crossings(s, p, value, t, fc):
    """Feed one filtered sample; returns the crossings' frequency (Hz) or 0 while there is none."""
    dt = 1.0 / p[P_FS]
    # the peak envelope forgets over about one period, so the hysteresis band follows the signal
    # down after a step (with no period yet: over two periods of f_min)
    period = s[S_PERIOD]
    decay = math.exp(-dt / period) if period > 0.0 else math.exp(-p[P_FMIN] * dt / 2.0)
    env = max(abs(value), s[S_ENV] * decay)
    s[S_ENV] = env
    band = p[P_HYST] * env
    prev = s[S_PREV]
    armed = s[S_ARMED]
    if (armed < 0.0 and prev < 0.0 <= value) or (armed > 0.0 and prev > 0.0 >= value):
        tc = t - dt + dt * prev / (prev - value)
        ref = s[S_PERIOD] if s[S_PERIOD] > 0.0 else s[S_LAST_RAW]
        if ref > 0.0:
            tc -= _filter_delay(p, 1.0 / ref, fc)
        last_t = s[S_LAST_T]
        if last_t > 0.0:
            half = tc - last_t
            if 0.5 / p[P_FMAX] <= half <= 0.5 / p[P_FMIN]:
                last_half = s[S_LAST_HALF]
                if last_half > 0.0:
                    period = half + last_half
                    raw = s[S_LAST_RAW]
                    if raw > 0.0 and abs(period - raw) <= p[P_CONSIST] * raw:
                        # two whole periods halve the crossings' jitter, when the older one
                        # belongs to the same input (not across a step)
                        older = s[S_HALF3] + s[S_HALF4]
                        if SAME > 0.0 and s[S_HALF4] > 0.0 and abs(older - period) <= SAME * period:
                            period = 0.5 * (period + older)
                        s[S_PERIOD] = period
                    s[S_LAST_RAW] = half + last_half
                s[S_HALF4] = s[S_HALF3]
                s[S_HALF3] = last_half
                s[S_LAST_HALF] = half
            else:
                s[S_LAST_HALF] = 0.0  # implausible: break the chain
                s[S_HALF3] = 0.0
                s[S_HALF4] = 0.0
        s[S_LAST_T] = tc
        armed = 0.0
    if value < -band:
        armed = -1.0
    elif value > band:
        armed = 1.0
    s[S_ARMED] = armed
    s[S_PREV] = value
    if s[S_LAST_T] > 0.0 and t - s[S_LAST_T] > 1.0 / p[P_FMIN]:
        s[S_PERIOD] = 0.0
        s[S_LAST_HALF] = 0.0
        s[S_LAST_RAW] = 0.0
        s[S_HALF3] = 0.0
        s[S_HALF4] = 0.0
    return 1.0 / s[S_PERIOD] if s[S_PERIOD] > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    """One sample of wheel acceleration in; the frequency estimate (Hz, NaN if none) out."""
    n = s[S_N] + 1.0
    s[S_N] = n
    t = n / p[P_FS]
    hp = p[P_HP] * (s[S_HP] + x - s[S_X_PREV])
    s[S_X_PREV] = x
    s[S_HP] = hp
    coarse = band_energy.step(s[S_BANK:], p[P_BANK:], hp)
    s[S_COARSE] = coarse
    fc = s[S_FC]
    if coarse > 0.0:
        held = fc / TRACK
        if coarse > CORNER_HOLD * held or coarse < held / CORNER_HOLD:
            fc = min(max(TRACK * coarse, TRACK * p[P_FMIN]), 2.0 * p[P_FMAX])
            s[S_FC] = fc
    alpha = 1.0 - math.exp(-2.0 * math.pi * fc / p[P_FS])
    y = hp
    for i in range(S_LP1, S_LP4 + 1):
        y = s[i] + alpha * (y - s[i])
        s[i] = y
    fine = _crossings(s, p, y, t, fc)
    if fine > 0.0:
        if not coarse > 0.0 or abs(math.log(fine / coarse)) <= math.log(AGREE):
            return fine
    return coarse if coarse > 0.0 else np.nan
