"""The paper's identifier: period between zero crossings (Ślaski, section 3.1), made robust to harmonics.

The paper times the zero crossings of the wheel acceleration at high frequencies and of a
pseudo-velocity at low ones: both are ways of keeping what rings above the input out of the
crossings. On a suspension with dry friction that is not enough: at minimum damping each stick/slip
puts odd harmonics into the wheel acceleration that can be two to three times the fundamental, and a
tracking low-pass that follows its own estimate follows it up onto a harmonic and holds itself there
(3.2 Hz at 1 mm read as 13 Hz, the damper chattering). So here:

- a coarse opinion comes from the energy of the identifier's filter bank (`band_energy`: the strongest
  peak in velocity weighting, where friction's harmonics stay below the fundamental, and a steeper
  weighting's peak beside it), written into S_GUIDE and S_GUIDE_LOW by the identifier before each
  step, never from this estimator's own output;
- the acceleration (DC-blocked) feeds a set of fixed channels half an octave apart, each four
  one-pole low-passes (24 dB per octave) and its own crossing timer, all running all the time. The
  coarse opinion only chooses which channel is read: the one whose corner lies within
  [TRACK / sqrt(2), TRACK] x the coarse frequency, where a 3rd harmonic twice the fundamental comes
  out at a third of it. No filter ever changes its corner, so a channel's delay is constant and
  cancels between its crossings, and a change of channel finds the new one already timing;
- in a channel a crossing counts only after the signal has been beyond a hysteresis band of the
  other sign (a fraction of the decaying peak envelope); its instant is interpolated between the two
  samples; a period is the sum of the last two half periods (robust to an offset); a half period
  outside the plausible range breaks the chain; a period far from the previous one (or the first of a chain) is
  held back until the next one confirms it (a glitch is one crossing, a real step repeats), unless
  the bank's coarse opinion, held still since the last crossing, confirms it within CONFIRM; no
  crossing for 1 / f_min resets;
- where the identifier is given the body's acceleration and the plant's masses and tyre, the
  channels time the road's acceleration it reconstructs from the tyre force
  (`identifier._road_acceleration`, written into S_ROAD before each step) instead of the wheel's: in
  it the suspension's free response after a step or a switch cancels, which in the wheel's
  acceleration beats with an input near the body mode and moves the crossings by a few percent for
  seconds, and near the wheel mode rings after every switch of the damper; the channels above
  ROAD_BELOW_HZ only while the tyre holds the road (S_ROAD_ALL, see identifier.CONTACT_S), the
  wheel's (the paper's) otherwise;
- the output is the chosen channel's frequency while it agrees with the coarse opinion within a
  factor AGREE and a crossing renewed it within STALE_PERIODS, and the coarse opinion otherwise (a
  harmonic, an octave error or the old input's period after a step cannot pass), NaN while neither
  has one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import dc_block, highpass_pole, within_factor

# parameters: header, then per-channel low-pass coefficients
# (the sample period and the time-out 1 / f_min are kept beside the rates they come from: a division
# per channel per sample is a tenth of the estimator's cost)
P_FS, P_FMIN, P_FMAX, P_HYST, P_CONSIST, P_HP, P_N_CH, P_FC0, P_DECAY0, P_DT, P_TIMEOUT, P_N_ROAD = range(12)
P_ALPHA = 12  # one per channel, up to MAX_CHANNELS
MAX_CHANNELS = 16
N_PARAMS = P_ALPHA + MAX_CHANNELS
# state: header (the two guides are the identifier's bank's opinions), then channels of C_SIZE
(S_N, S_X_PREV, S_HP, S_CHOSEN, S_COARSE, S_GUIDE, S_GUIDE_LOW, S_ROAD, S_ROAD_PREV, S_ROAD_HP, S_ROAD_ALL,
 S_N_ROAD_WAS, S_HOLD_UNTIL, S_OUT) = range(14)
# S_ROAD: the road's acceleration as the identifier reconstructs it from the tyre force (NaN: none;
# every channel then times the wheel's acceleration, x), written by the identifier before each step;
# S_ROAD_PREV, S_ROAD_HP: its DC blocker; S_ROAD_ALL: 1 while every channel may time it (the tyre on
# the road, written by the identifier), 0: only those below ROAD_BELOW_HZ; S_N_ROAD_WAS: how many
# channels timed the road the sample before, S_HOLD_UNTIL: the output is held (S_OUT, the last one)
# until then after that number changed (see SIGNAL_HOLD_PERIODS)
S_CH = 14
# the channels whose corners lie below this time the road's acceleration where it is given: in it the
# body's free response cancels (Newton on the two masses), which in the wheel's acceleration beats with
# an input near the body mode for seconds after a step (15.03 -> 1.732 Hz at 2 mm: readings 1.725-1.778
# Hz for 2 s, the road's within 0.1 % from 1.2 s). The channels above, near the wheel mode, time it
# only while the tyre holds the road (S_ROAD_ALL): there it leaves the road at a few millimetres, its
# force is clipped, and the road rebuilt from it read 5-6 % low (14 Hz, 5 mm, minimum damping), where
# the wheel's acceleration reads within 0.2 %; on the road the wheel's rings after each switch of the
# damper (13.4 Hz at 1.5 mm switched every 0.9 s: -9.9 % to +3.0 %, the road's within 0.05 %)
ROAD_BELOW_HZ = 10.0
# a channel whose signal changes (road <-> wheel) keeps its low-passes' history of the other for a
# while, and the crossings across the change are off by the signals' phase difference (14.485 Hz at
# 2 mm, the tyre leaving the road at minimum damping only: 11.86 and 17.37 Hz, each read as a reason
# to switch, and each switch changed the signal again: 8 switches in a step). Where the channel read
# is one of them the output is held at the last one for this many periods of it: the four poles'
# transient is gone within a period
SIGNAL_HOLD_PERIODS = 3.0
(C_LP1, C_LP2, C_LP3, C_LP4, C_PREV, C_ARMED, C_LAST_T, C_LAST_HALF, C_LAST_RAW, C_PERIOD, C_ENV, C_HALF3,
 C_HALF4, C_DECAY, C_FREQ, C_CROSS_T, C_CROSSED, C_PERIOD_AT, C_COARSE_AT) = range(19)
# C_COARSE_AT: the coarse opinion at the channel's last crossing (see CONFIRM)
C_SIZE = 19
# channel state field-major (S_CH + field * MAX_CHANNELS + channel): each field of every channel is
# contiguous, so the per-sample loop over the channels runs in the machine's vector width (one
# channel's fields contiguous kept it scalar: the estimator took 1.8 x as long)
N_STATE = S_CH + MAX_CHANNELS * C_SIZE
DC_BLOCK = 0.5  # the input's DC blocker corner, times f_min: a sensor offset (tens of mm/s^2) is gone
# within seconds, where a decaying remainder of it biases periods (3 % at 0.63 Hz with 0.1)
TRACK = 2.0  # the chosen channel's corner is at most this many times the coarse frequency
CHANNEL_HOLD = 1.1  # a channel is left only when the coarse opinion is this far outside its range
AGREE = 1.4  # the crossings' frequency is believed within this factor of the coarse opinion
# periods shorter than this are averaged over two (the noise's jitter halves; above 10 Hz the
# settling budget is 0.3 s, so the extra period of lag is affordable), if both agree within SAME
AVERAGE_BELOW_S = 0.1
SAME = 0.1
# a channel's period is renewed at every crossing (each half period): held for longer than this
# many periods (no crossing, or crossings whose period is held back as inconsistent), it is stale
# and the coarse opinion is given instead (after a step from 13.69 to 1.88 Hz the crossings
# stopped and 13.35 Hz was held for 0.45 s, read as steady while the amplitude at it decayed,
# which took the 1 mm switching points for a 2 mm input)
STALE_PERIODS = 1.5
# a period the previous one does not confirm (the first after a reset or a step) is taken at once if the
# bank's coarse opinion, which the crossings never feed, confirms it within this factor (a third of an
# octave, the bank's spacing) and has held within STILL of its value at the last crossing: waiting for
# the next crossing cost half a period (1 s at 0.5 Hz). An opinion still on its way down after a step
# agrees in passing with periods the step's transient stretches (19.59 -> 1.704 Hz at 5 mm: 2.00 Hz
# taken 0.7 s after the step, which restarted the amplitude lock-in's window 0.2 s later)
CONFIRM = 2.0 ** (1.0 / 3.0)
STILL = 1.05


def channel_corners_hz(f_min: float, f_max: float, fs: float) -> np.ndarray:
    """Corners half an octave apart from TRACK / sqrt(2) x f_min up to 2 f_max (below fs / 4)."""
    lo = TRACK / math.sqrt(2.0) * f_min
    hi = min(2.0 * f_max, 0.25 * fs)
    n = int(math.floor(2.0 * math.log2(hi / lo))) + 1
    return lo * 2.0 ** (0.5 * np.arange(n))


def make(fs: float, f_min: float, f_max: float, hysteresis: float = 0.2, consistency: float = 0.4
         ) -> tuple[np.ndarray, np.ndarray]:
    corners = channel_corners_hz(f_min, f_max, fs)
    if len(corners) > MAX_CHANNELS:
        raise ValueError(f"zero_crossing: {f_min:g}-{f_max:g} Hz needs {len(corners)} channels, at most "
                         f"{MAX_CHANNELS}")
    p = np.zeros(N_PARAMS)
    p[P_FS] = fs
    p[P_FMIN] = f_min
    p[P_FMAX] = f_max
    p[P_HYST] = hysteresis
    p[P_CONSIST] = consistency
    p[P_HP] = highpass_pole(DC_BLOCK * f_min, fs)
    p[P_N_CH] = len(corners)
    p[P_FC0] = corners[0]
    p[P_DECAY0] = _envelope_decay(0.0, f_min, fs)
    p[P_DT] = 1.0 / fs
    p[P_TIMEOUT] = 1.0 / f_min
    p[P_N_ROAD] = int(np.count_nonzero(corners < ROAD_BELOW_HZ))
    p[P_ALPHA:P_ALPHA + len(corners)] = 1.0 - np.exp(-2.0 * np.pi * corners / fs)
    s = np.zeros(N_STATE)
    s[S_CHOSEN] = len(corners) - 1  # the widest until the bank has an opinion
    s[S_ROAD] = np.nan
    s[_at(C_DECAY, 0):_at(C_DECAY, MAX_CHANNELS)] = p[P_DECAY0]
    return p, s


@njit(cache=True, inline="always")
def _at(field, c):
    """Where channel c's field lies in the state."""
    return S_CH + field * MAX_CHANNELS + c


@njit(cache=True, inline="always")
def _envelope_decay(period, f_min, fs):
    """Per sample, the peak envelope forgets over about one period, so the hysteresis band follows the
    signal down after a step (with no period yet: over two periods of f_min). Kept in the state and
    recomputed only when the period changes: an exponential per channel per sample was a third of the
    estimator's cost."""
    dt = 1.0 / fs
    return math.exp(-dt / period) if period > 0.0 else math.exp(-f_min * dt / 2.0)


@njit(cache=True, inline="always")
def _set_period(s, c, p, period):
    """Channel c's period, with its frequency (0 while none) and its envelope's decay."""
    s[_at(C_PERIOD, c)] = period
    s[_at(C_FREQ, c)] = 1.0 / period if period > 0.0 else 0.0
    s[_at(C_DECAY, c)] = _envelope_decay(period, p[P_FMIN], p[P_FS]) if period > 0.0 else p[P_DECAY0]


@njit(cache=True, inline="always", error_model="numpy")
def _filter_and_arm(s, p, n_ch, n_road, x, x_road, t):
    """Every channel's sample, the part every sample needs: its four low-passes, the peak envelope,
    the arming beyond the hysteresis band, and whether it crossed (its instant interpolated between
    the two samples, into C_CROSS_T) or timed out. Written without branches (selects) over
    field-major state, so LLVM runs the channels in the machine's vector width; what a crossing or a
    time-out changes is `_on_event`'s. Returns True if `_on_event` must see this sample."""
    dt = p[P_DT]
    hyst = p[P_HYST]
    timeout = p[P_TIMEOUT]
    events = 0
    for c in range(n_ch):
        alpha = p[P_ALPHA + c]
        y = x_road if c < n_road else x
        y = s[_at(C_LP1, c)] + alpha * (y - s[_at(C_LP1, c)])
        s[_at(C_LP1, c)] = y
        y = s[_at(C_LP2, c)] + alpha * (y - s[_at(C_LP2, c)])
        s[_at(C_LP2, c)] = y
        y = s[_at(C_LP3, c)] + alpha * (y - s[_at(C_LP3, c)])
        s[_at(C_LP3, c)] = y
        y = s[_at(C_LP4, c)] + alpha * (y - s[_at(C_LP4, c)])
        s[_at(C_LP4, c)] = y
        a = abs(y)
        held = s[_at(C_ENV, c)] * s[_at(C_DECAY, c)]
        env = a if a >= held else held
        s[_at(C_ENV, c)] = env
        band = hyst * env
        prev = s[_at(C_PREV, c)]
        armed = s[_at(C_ARMED, c)]
        crossed = ((armed < 0.0) & (prev < 0.0) & (0.0 <= y)) | ((armed > 0.0) & (prev > 0.0) & (0.0 >= y))
        tc = t - dt + dt * prev / (prev - y)  # used only if it crossed (else it may be 0 / 0)
        s[_at(C_CROSS_T, c)] = tc
        armed = 0.0 if crossed else armed
        armed = -1.0 if y < -band else (1.0 if y > band else armed)
        s[_at(C_ARMED, c)] = armed
        s[_at(C_PREV, c)] = y
        last_t = tc if crossed else s[_at(C_LAST_T, c)]
        timed_out = (last_t > 0.0) & (t - last_t > timeout)
        s[_at(C_CROSSED, c)] = 1.0 if crossed else 0.0
        events += 1 if crossed | timed_out else 0
    return events > 0


@njit(cache=True, inline="always", error_model="numpy")
def _on_event(s, c, p, t):
    """A crossing's bookkeeping (half periods, the period's consistency, the chain broken by an
    implausible half period) and the reset after no crossing for 1 / f_min."""
    if s[_at(C_CROSSED, c)] != 0.0:
        tc = s[_at(C_CROSS_T, c)]
        last_t = s[_at(C_LAST_T, c)]
        if last_t > 0.0:
            half = tc - last_t
            if 0.5 / p[P_FMAX] <= half <= 0.5 / p[P_FMIN]:
                last_half = s[_at(C_LAST_HALF, c)]
                if last_half > 0.0:
                    period = half + last_half
                    raw = s[_at(C_LAST_RAW, c)]
                    accepted = period
                    coarse = s[S_COARSE]
                    if ((raw > 0.0 and abs(period - raw) <= p[P_CONSIST] * raw)
                            or (coarse > 0.0 and within_factor(1.0 / period, coarse, CONFIRM)
                                and within_factor(coarse, s[_at(C_COARSE_AT, c)], STILL))):
                        half4 = s[_at(C_HALF4, c)]
                        older = s[_at(C_HALF3, c)] + half4
                        if period < AVERAGE_BELOW_S and half4 > 0.0 and abs(older - period) <= SAME * period:
                            accepted = 0.5 * (period + older)
                        _set_period(s, c, p, accepted)
                        s[_at(C_PERIOD_AT, c)] = tc
                    s[_at(C_LAST_RAW, c)] = period
                s[_at(C_HALF4, c)] = s[_at(C_HALF3, c)]
                s[_at(C_HALF3, c)] = last_half
                s[_at(C_LAST_HALF, c)] = half
            else:
                s[_at(C_LAST_HALF, c)] = 0.0  # implausible: break the chain
                s[_at(C_HALF3, c)] = 0.0
                s[_at(C_HALF4, c)] = 0.0
        s[_at(C_LAST_T, c)] = tc
        s[_at(C_COARSE_AT, c)] = s[S_COARSE]
    if s[_at(C_LAST_T, c)] > 0.0 and t - s[_at(C_LAST_T, c)] > p[P_TIMEOUT]:
        _set_period(s, c, p, 0.0)
        s[_at(C_LAST_HALF, c)] = 0.0
        s[_at(C_LAST_RAW, c)] = 0.0
        s[_at(C_HALF3, c)] = 0.0
        s[_at(C_HALF4, c)] = 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _channel_for(p, f, n_ch):
    """The channel whose corner lies in [TRACK / sqrt 2, TRACK] x f."""
    k = int(math.floor(2.0 * math.log2(TRACK * f / p[P_FC0])))
    return min(max(k, 0), n_ch - 1)


@njit(cache=True, inline="always")
def _channel_frequency(s, p, c):
    return s[_at(C_FREQ, c)]


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    """One sample of wheel acceleration in; the frequency estimate (Hz, NaN if none) out."""
    n = s[S_N] + 1.0
    s[S_N] = n
    t = n / p[P_FS]
    hp = dc_block(s, S_X_PREV, S_HP, p[P_HP], x)
    road = s[S_ROAD]
    n_road = (int(p[P_N_CH]) if s[S_ROAD_ALL] != 0.0 else int(p[P_N_ROAD])) if math.isfinite(road) else 0
    if n_road != s[S_N_ROAD_WAS]:
        # (only where the channel read is one whose signal changed, those from the smaller count up to
        # the larger: the others read as before)
        was = int(s[S_N_ROAD_WAS])
        changed = min(n_road, was) <= int(s[S_CHOSEN]) < max(n_road, was)
        s[S_N_ROAD_WAS] = n_road
        last = s[S_OUT]
        if changed and last > 0.0:
            s[S_HOLD_UNTIL] = t + SIGNAL_HOLD_PERIODS / last
    hp_road = dc_block(s, S_ROAD_PREV, S_ROAD_HP, p[P_HP], road if n_road > 0 else 0.0)
    coarse = s[S_GUIDE]
    n_ch = int(p[P_N_CH])
    # the steeper weighting's peak, if well below: a weak low input beside a strong ringing above it
    # (a suspension stuck by friction rings as one mass on the tyre at 4.25 Hz, ten times a 0.63 Hz
    # input's acceleration). It is believed only if its own channel's crossings confirm it: what a
    # step leaves ringing in a low band's filter is not in the signal, whose crossings there come at
    # the real, higher frequency
    low = s[S_GUIDE_LOW]
    if coarse > 0.0 and low > 0.0 and low * AGREE < coarse:
        c_low = _channel_for(p, low, n_ch)
        f_low = _channel_frequency(s, p, c_low)
        # confirmed by a period its crossings renewed within the last one: the lowest channel also
        # times the sensor's noise, and a period of 0.426 Hz it had held for seconds "confirmed"
        # the bank's ringing after a step from 13.3 to 3.49 Hz for 3 s
        fresh = t - s[_at(C_PERIOD_AT, c_low)] <= 1.0 / f_low if f_low > 0.0 else False
        if fresh and within_factor(f_low, low, AGREE):
            coarse = low
    s[S_COARSE] = coarse
    chosen = int(s[S_CHOSEN])
    if coarse > 0.0:
        # the channel whose corner lies in [TRACK / sqrt 2, TRACK] x coarse, left only beyond a margin
        fc = p[P_FC0] * 2.0 ** (0.5 * chosen)
        if fc > TRACK * CHANNEL_HOLD * coarse or fc < TRACK / math.sqrt(2.0) / CHANNEL_HOLD * coarse:
            chosen = _channel_for(p, coarse, n_ch)
            s[S_CHOSEN] = chosen
    # every channel filters and arms; the few that crossed or timed out then do their bookkeeping
    if _filter_and_arm(s, p, n_ch, n_road, hp, hp_road, t):
        for c in range(n_ch):
            _on_event(s, c, p, t)
    fine = _channel_frequency(s, p, chosen)
    # a period no crossing has renewed for STALE_PERIODS of it is the old input's, not a reading
    stale = t - s[_at(C_PERIOD_AT, chosen)] > STALE_PERIODS / fine if fine > 0.0 else True
    out = coarse if coarse > 0.0 else np.nan
    if fine > 0.0 and not (stale and coarse > 0.0):
        if not coarse > 0.0 or within_factor(fine, coarse, AGREE):
            out = fine
    if t < s[S_HOLD_UNTIL]:
        return s[S_OUT]
    s[S_OUT] = out
    return out
