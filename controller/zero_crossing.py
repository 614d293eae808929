"""The paper's identifier: period between zero crossings (Ślaski, section 3.1).

Two channels are watched: the (band-limited) wheel acceleration, trusted at high frequencies, and a
pseudo-velocity from leaky integration of it, trusted at low frequencies where the acceleration is
small and its crossings drown in noise. In each channel:
- a crossing counts only after the signal has been beyond a hysteresis band of the other sign
  (a fraction of the channel's decaying peak envelope), so noise around zero does not count;
- its instant is interpolated linearly between the two samples around it (sub-sample);
- a period is the sum of the last two half periods (robust to a DC offset), and a half period
  outside the plausible range breaks the chain; a period far from the previous one is held back
  until the next one confirms it (a glitch is one crossing, a real step repeats);
- in the acceleration channel each crossing is taken back by the tracking low-pass's delay at the
  channel's latest estimate, so moving the filter's corner does not read as a change of period;
- a channel without crossings for 1 / f_min is reset (invalid).
The channel used switches at `split_hz` with hysteresis (see `step` for the rule); an invalid channel
falls back to the other.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import dc_block, highpass_pole, one_pole_alpha

# parameters
P_FS, P_FMIN, P_FMAX, P_SPLIT, P_SPLIT_HYST, P_HYST, P_HP, P_LP, P_LEAK, P_ENV_DECAY, P_CONSIST, P_VLP = range(12)
N_PARAMS = 12
# state: shared filters, then two channels of C_SIZE entries
S_N, S_X_PREV, S_HP, S_LP1, S_LP2, S_VINT, S_VINT_PREV, S_VHP, S_CHOSEN, S_VLP1, S_VLP2 = range(11)
C_BASE = 11
C_PREV, C_ARMED, C_LAST_T, C_LAST_HALF, C_LAST_RAW, C_PERIOD, C_ENV = range(7)
C_SIZE = 7
N_STATE = C_BASE + 2 * C_SIZE
DC_BLOCK = 0.1  # the input's DC blocker corner, times f_min
TRACK = 2.5  # tracking low-pass corner, times the channel's estimate ...
TRACK_BELOW_HZ = 6.0  # ... while the estimate is below this
STALE = 0.75  # a channel without a crossing for this many of its periods is missing crossings

ACCEL, VELOCITY = 0, 1


def make(fs: float, f_min: float, f_max: float, split_hz: float = 3.0, split_hysteresis: float = 0.15,
         hysteresis: float = 0.2, consistency: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    p = np.zeros(N_PARAMS)
    p[P_FS] = fs
    p[P_FMIN] = f_min
    p[P_FMAX] = f_max
    p[P_SPLIT] = split_hz
    p[P_SPLIT_HYST] = split_hysteresis
    p[P_HYST] = hysteresis
    p[P_HP] = highpass_pole(DC_BLOCK * f_min, fs)  # DC blocker well below the lowest frequency
    p[P_LP] = one_pole_alpha(2.0 * f_max, fs)     # two of these: band limit above the highest
    p[P_LEAK] = math.exp(-2.0 * math.pi * f_min / fs)  # leaky integrator and its DC blocker
    p[P_ENV_DECAY] = math.exp(-f_min / (2.0 * fs))  # envelope decay with no estimate yet
    p[P_CONSIST] = consistency
    # the velocity channel serves the low band: a further low-pass at twice the split keeps the
    # wheel mode's ringing (excited by friction and damping changes) out of its crossings
    p[P_VLP] = one_pole_alpha(2.0 * split_hz, fs)
    s = np.zeros(N_STATE)
    s[S_CHOSEN] = ACCEL
    return p, s


@njit(cache=True, inline="always", error_model="numpy")
def _filter_delay(p, f, fc_track):
    """How late (s) a crossing at frequency f comes out of the acceleration channel's filters: the
    tracking low-pass pair, whose corner moves with the estimate, and the DC blocker before it (a
    small lead)."""
    lag = 2.0 * math.atan(f / fc_track) - math.atan(DC_BLOCK * p[P_FMIN] / f)
    return lag / (2.0 * math.pi * f)


@njit(cache=True, inline="always", error_model="numpy")
def _channel(s, base, value, t, p, fc_track):
    """Feed one sample to a channel; returns its frequency estimate (Hz) or 0 when it has none.
    `fc_track`: the corner of the tracking low-pass whose delay its crossings are taken back by
    (0: none)."""
    dt = 1.0 / p[P_FS]
    # the peak envelope forgets over about one period of the channel's own estimate, so the
    # hysteresis band follows the signal down after a step (slowest: two periods of f_min)
    period = s[base + C_PERIOD]
    decay = math.exp(-dt / period) if period > 0.0 else p[P_ENV_DECAY]
    env = max(abs(value), s[base + C_ENV] * decay)
    s[base + C_ENV] = env
    band = p[P_HYST] * env
    prev = s[base + C_PREV]
    armed = s[base + C_ARMED]
    crossed = (armed < 0.0 and prev < 0.0 <= value) or (armed > 0.0 and prev > 0.0 >= value)
    if crossed:
        tc = t - dt + dt * prev / (prev - value)
        # the tracking low-pass's delay changes as its corner follows the estimate: that would
        # shorten or lengthen the periods measured after a step (by 5 % going 2 -> 4 Hz), so each
        # crossing is taken back by the delay at the channel's latest estimate
        ref = s[base + C_PERIOD] if s[base + C_PERIOD] > 0.0 else s[base + C_LAST_RAW]
        if ref > 0.0 and fc_track > 0.0:
            tc -= _filter_delay(p, 1.0 / ref, fc_track)
        last_t = s[base + C_LAST_T]
        if last_t > 0.0:
            half = tc - last_t
            if 0.5 / p[P_FMAX] <= half <= 0.5 / p[P_FMIN]:
                last_half = s[base + C_LAST_HALF]
                if last_half > 0.0:
                    period = half + last_half
                    raw = s[base + C_LAST_RAW]
                    if raw > 0.0 and abs(period - raw) <= p[P_CONSIST] * raw:
                        s[base + C_PERIOD] = period
                    s[base + C_LAST_RAW] = period
                s[base + C_LAST_HALF] = half
            else:
                s[base + C_LAST_HALF] = 0.0  # implausible: break the chain
        s[base + C_LAST_T] = tc
        armed = 0.0
    if value < -band:
        armed = -1.0
    elif value > band:
        armed = 1.0
    s[base + C_ARMED] = armed
    s[base + C_PREV] = value
    if s[base + C_LAST_T] > 0.0 and t - s[base + C_LAST_T] > 1.0 / p[P_FMIN]:
        s[base + C_PERIOD] = 0.0
        s[base + C_LAST_HALF] = 0.0
        s[base + C_LAST_RAW] = 0.0
    period = s[base + C_PERIOD]
    return 1.0 / period if period > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    """One sample of wheel acceleration in; the frequency estimate (Hz, NaN if none) out."""
    n = s[S_N] + 1.0
    s[S_N] = n
    t = n / p[P_FS]
    hp = dc_block(s, S_X_PREV, S_HP, p[P_HP], x)
    # tracking low-pass at TRACK x the trusted estimate: the wheel mode rings (friction at each
    # reversal, damping changes) well above a low or mid input frequency and would add crossings;
    # a real rise in frequency still crosses zero through it and opens the filter behind it. While
    # the velocity channel is trusted its estimate sets the corner: tracking its own, the
    # acceleration channel could lock onto the friction's 3rd harmonic and open the filter for it
    # (read 7.4 Hz for 3.5 Hz on the default sweep at minimum damping)
    vel = C_BASE + C_SIZE  # the velocity channel's state
    period_acc = s[C_BASE + C_PERIOD]
    if s[S_CHOSEN] == VELOCITY and s[vel + C_PERIOD] > 0.0:
        period_acc = s[vel + C_PERIOD]
    if period_acc > 1.0 / TRACK_BELOW_HZ:
        fc_track = TRACK / period_acc
    else:  # above TRACK_BELOW_HZ the wheel mode is too close for a low-pass to help
        fc_track = 2.0 * p[P_FMAX]
    alpha_acc = 1.0 - math.exp(-2.0 * math.pi * fc_track / p[P_FS])
    lp1 = s[S_LP1] + alpha_acc * (hp - s[S_LP1])
    lp2 = s[S_LP2] + alpha_acc * (lp1 - s[S_LP2])
    s[S_LP1] = lp1
    s[S_LP2] = lp2
    # the pseudo-velocity: a leaky integral, DC-blocked, both with their corner at f_min, so the
    # offset any change of frequency or amplitude leaves behind fades within a slow period
    leak = p[P_LEAK]
    vint = leak * s[S_VINT] + lp2 / p[P_FS]
    vhp = leak * (s[S_VHP] + vint - s[S_VINT])
    s[S_VINT] = vint
    s[S_VHP] = vhp
    vlp1 = s[S_VLP1] + p[P_VLP] * (vhp - s[S_VLP1])
    vlp2 = s[S_VLP2] + p[P_VLP] * (vlp1 - s[S_VLP2])
    s[S_VLP1] = vlp1
    s[S_VLP2] = vlp2
    f_acc = _channel(s, C_BASE, lp2, t, p, fc_track)
    # the velocity channel's crossings stay as they come: the delay of its filters (the tracking
    # pair included) shortens the periods measured on a rising sweep and lengthens them on a falling
    # one, a lead that offsets most of a period measurement's lag (taken back, the sweep's switch
    # came 2.6 % later), while a step in its band is held up by the integrator's offset, not by it
    f_vel = _channel(s, vel, vlp2, t, p, 0.0)
    # which channel to trust: the velocity channel's crossings are immune to what rings at high
    # frequency (the wheel mode, excited by friction and by damping changes) but noisy for a fast
    # input; the acceleration channel the other way round. So the velocity channel decides the way
    # up, unless it has stopped crossing (after a step its integrator's offset fades over a slow
    # period); the way down needs both to agree (an invalid channel agrees with anything). Asking the
    # velocity channel to match the acceleration's estimate too would settle 4 -> 2 Hz in 1.1 periods
    # instead of 2.9, but it kept a noisy acceleration channel chosen at the sweep's low start, where
    # it read above the switching point (a rig run in CI: max damping only 70 % of 0.8-1.5 Hz).
    chosen = s[S_CHOSEN]
    lo = p[P_SPLIT] * (1.0 - p[P_SPLIT_HYST])
    hi = p[P_SPLIT] * (1.0 + p[P_SPLIT_HYST])
    vel_stale = s[vel + C_PERIOD] > 0.0 and t - s[vel + C_LAST_T] > STALE * s[vel + C_PERIOD]
    if chosen == VELOCITY:
        if f_vel > hi or ((f_vel == 0.0 or vel_stale) and f_acc > hi):
            chosen = ACCEL
    elif (f_vel == 0.0 or f_vel < lo) and (f_acc == 0.0 or f_acc < p[P_SPLIT]) and f_vel + f_acc > 0.0:
        chosen = VELOCITY
    s[S_CHOSEN] = chosen
    f = f_vel if chosen == VELOCITY else f_acc
    if f == 0.0:
        f = f_acc if chosen == VELOCITY else f_vel
    return f if f > 0.0 else np.nan
