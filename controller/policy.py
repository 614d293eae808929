"""Damping decisions: frequency-band switching (the paper), its smooth variant, skyhook and groundhook.

Band switching: the switching points split the frequency axis into bands whose settings alternate
(min / max) from `first` below the first point. The band changes only when the estimate passes a
point by more than the hysteresis (+-h %, narrowed to a quarter of a narrow neighbouring band), and
the command changes at most once per dwell time, so an input sitting on a point does not chatter.
After a switch the band is frozen for BLANK_PERIODS periods of the estimate plus BLANK_S: a switch
shifts the phase of the wheel's response (most near the wheel mode) and sets the wheel ringing, so
the periods measured across it read several percent off, towards the other side of the point (at
10.58 Hz, 7 %: each switch read as a reason for the switch back, 34 switches in 7 s).
Once the estimate is steady (every reading within STEADY_TOL of their running mean for
STEADY_PERIODS), the band is decided on that mean with the settled hysteresis (0.5 % by default):
friction makes some crossovers nearly a jump (at 2 mm min damping leaves its stuck branch at
1.755 Hz and is 5 % worse 1 % below it), so the wide margin left a band of the wrong setting on
either side of a point, chosen by the side the input came from. The narrow margin decides once per
input (see `decide`), so an estimate sitting on a point does not chatter on it.
Below the amplitude gate (or with no valid estimate) the command falls back to minimum damping
(paper, 3.2); the gate has its own hysteresis.

Amplitude schedule: friction, the digressive damper and the tyre leaving the ground move the
crossovers with the input's amplitude (comfort's narrow max band near the wheel mode, 13.4-14.5 Hz in
the linear model, is about 13.5-14.3 Hz at 2 mm and gone at 5 mm). The points may therefore come as
sets, one per calibrated input amplitude (`rig calibrate --amplitudes`), and the points in force are
those of the input's displacement amplitude (read from the tyre force, `controller.input_amplitude`),
interpolated (linearly in log amplitude) between the two calibrated sets around it: the points move
fast with the amplitude (safety's first: 2.263 Hz at 1 mm, 1.981 Hz at 1.5 mm), and the nearest set
held maximum damping at 2.148 Hz for a 1.2 mm input, where minimum was 7 % better. Two sets
interpolate when they start from the same setting and their points pair up in order, but for bands
the one set has and the other has not: such a band closes to nothing at its centre on the way (comfort's
narrow maximum band near 13.4-14.3 Hz at 2 mm, gone at 2.5 mm), and is dropped where it is narrower
than the hysteresis. Sets that do not pair up (5 mm's minimum band below 1.17 Hz, which 3.5 mm has
not) are not blended: the nearer is taken, changed only when the other is nearer by SET_HYSTERESIS.
The choice between sets that do not blend reads the mean of the input's amplitude readings (over
AMP_MEAN_PERIODS, started again at each step of the input): single readings scatter by more than
SET_HYSTERESIS. The points are rebuilt on a steady estimate only (nor while the band is frozen after a
switch, but for a new input's first reading after a step), when the reading has moved by
REBUILD_SHARE; on a change the band is that of the estimate in the new set. New points that would take
back a switch made on the input's own points are readings answering the switch (a model's masses off
the plant's), and are not taken (see AMP_WAIT_PERIODS).

Smooth: u ramps linearly between the settings across +-w % around each point (paper, section 5).

Skyhook / groundhook (two-state): from velocities estimated from measured signals only: the body
velocity by leaky integration of the body acceleration, the relative velocity by a filtered
derivative of the suspension deflection, the wheel velocity as their sum.

Kernel: `decide(state, params, t, f, amplitude, valid, a_body, defl_susp, input_amplitude_m,
input_amplitude_raw_m=0) -> u`, one sample at a time; `amplitude` is what the gate judges (the wheel
acceleration's fundamental, m/s^2), `input_amplitude_m` the input's displacement amplitude for the
schedule (m), 0 while there is no reading of it, `input_amplitude_raw_m` the lock-in's last sample's
reading before its checks (m, 0 if unknown), which only holds a decision (see AMP_EVIDENCE).
The settled decisions take the identifier's mean: where the plant's masses and tyre
are known its low channels time the road's acceleration (controller.zero_crossing), in which the
wheel's own ringing cancels (the lock-in's frequency, taken for the mean before that, read up to 1 %
off in its first readings after a step: 1.654 Hz for 1.668 Hz at 5 mm, across the point at 1.646 Hz,
2 switches in a step the identifier read within 0.1 %).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import highpass_pole, one_pole_alpha, within_factor
from .input_amplitude import RING_S, WINDOW_PERIODS

MODES = {"adaptive": 0, "smooth": 1, "skyhook": 2, "groundhook": 3}
BLANK_PERIODS = 1.5  # a period spanning the switch, and the next
BLANK_S = 0.3  # the wheel mode's ringing at minimum damping (tau ~ 0.16 s) dies down
BLANK_BEYOND = 1.25  # ... unless the estimate leaves this factor of its value at the switch: a real
# step of the input, not the switch's few percent
# a steady estimate: every reading within STEADY_TOL of their running mean (over MEAN_PERIODS
# periods) for STEADY_PERIODS periods; the band is then decided on that mean with the narrower
# settled hysteresis (the period of a steady periodic response is exact whatever its harmonics, so
# only the readings' scatter, not their waveform, needs a margin)
STEADY_TOL = 0.02
STEADY_PERIODS = 1.0
STEADY_MIN_S = 0.3  # ... and this long: at 10 Hz a period held two readings of a switch's own swing
MEAN_PERIODS = 2.0
GATE_CLOSE_MAX_S = 1.0
# the first decision on the mean after a step takes this share of the settled margin: it is one
# decision, not a repeat for the readings' scatter to take back, and the band the step's unsteady
# readings led to through the wide margin says nothing of the input (after 1.41 -> 13.38 Hz they
# passed 15.2 and 13.6 Hz, and the band of 13.444-14.29 Hz they left held maximum damping with the
# mean 0.41 % below its point, where minimum is right; after 0.564 -> 1.176 Hz at 5 mm the mean sat
# 0.44 % above the point at 1.1708 Hz and the setting below it was 4.5 % worse for the whole step);
# later decisions on the same input take the whole margin
FIRST_DECISION_SHARE = 0.5
# ... (as does a decision on a very calm mean, TIGHT_CALM_S) and no more than DECISION_SCATTER times
# the readings' own scatter about the mean (rms over about a period: the mean's lag behind converging
# readings counts in it), but at least DECISION_FLOOR (without a settled hysteresis, the old policy:
# not at all). It is evaluated again each sample until a decision switches, so it narrows as the
# readings calm (at 1.755 Hz, on the 2 mm safety point, it switched 7 s into a step where both
# settings are within 0.4 %). Where the readings are that calm the mean is known far
# better than the share's margin, and near a steep crossover the margin is where the wrong setting is
# kept (comfort at 2 mm: the point at 13.444 Hz, fixed minimum 5.3 % better at 13.416 Hz; after
# 2.912 -> 13.416 Hz the readings held within 0.002 % of their mean, and maximum damping taken on the
# step's first readings was kept on a mean 0.23 % below the point, inside the 0.25 % margin)
DECISION_SCATTER = 3.0
DECISION_FLOOR = 0.001
# a narrow decision is taken again once the mean has held within half the settled margin of one
# value for this long (see `decide`):
# the readings' beat after a switch (2-3 %, down to 0.2 Hz) moves it by more than that in any 3 s,
# while an input that has moved is calm (after 0.94 -> 13.339 Hz a decision taken on the step's
# transient at 13.53 Hz held maximum for 9 s, the readings within +-0.004 % of 13.339 Hz).
# Once the mean has been calm that long after a narrow decision, the beat that decision's switch set
# off is over: until the next switch the mean decides on the narrow margin whenever it is steady and
# not drifting (S_NARROW_FREED), so a small step across a point long after the last switch does not
# wait for a calm time of its own (2.17 -> 2.288 Hz at 1 mm across 2.262 Hz: maximum held 4.4 s)
CALM_S = 3.0
# ... or once it has moved by less than a tenth of the settled margin (TIGHT_CALM_SHARE) against its
# lag (a period, at least STEADY_MIN_S) for TIGHT_CALM_S: a beat that can carry the mean across the
# margin (a swing at least as wide, at 0.2 Hz or faster) leads its lag by at least 0.35 of its swing
# (omega tau >= 0.38), and is that still only near its turning points, for at most
# 2 asin(0.28) / (2 pi 0.2 Hz) = 0.46 s, while an input that has moved is calmer still (13.339 Hz
# above: within +-0.004 % for 9 s, against 0.05 % for the default margin of 0.5 %). A rate, not a
# band about one value: a mean converging on its value crossed such a band's edges at times that
# depended on where the last edge fell (one step in 300 drawn waited 3.5 s instead of 3.3 s)
TIGHT_CALM_SHARE = 0.1
TIGHT_CALM_S = 1.2
MAX_SET_POINTS = 8  # points per calibrated set
MAX_POINTS = MAX_SET_POINTS + 2  # room for a band that closes between two sets
MAX_SETS = 16
# where two sets do not blend, the other is taken when nearer by this ratio: about twice the settled
# reading's scatter (mostly within 2 %, see controller.input_amplitude), and less than the closest
# sets' ratio (1.083 in configs/mock-points.toml)
SET_HYSTERESIS = 1.04
LOG_SET_HYSTERESIS = math.log(SET_HYSTERESIS)
# the points are rebuilt when the amplitude reading has moved by this share: between 1 and 1.5 mm
# safety's first point moves 0.7 % of itself per 1 % of amplitude
REBUILD_SHARE = 0.01
# points rebuilt less than this many periods of the estimate (plus LEAK_S) before it leaves its
# steady band are rebuilt at the amplitude before: the identifier moves up to a period after the
# input does, and meanwhile the lock-in demodulates the new input at the old frequency (after 14.8 ->
# 1.92 Hz at 1.7 mm it read 1.55 mm, 9 % low, within 0.1 s of the step; the estimate's first move,
# -3.6 %, was inside the lock-in's tolerance, and the 1.56 mm set's 1.959 Hz point held maximum for
# 1.1 s where minimum was right)
LEAK_PERIODS = 1.0
LEAK_MAX_S = 0.2  # (at most: below 5 Hz an estimate leaving its band is mostly its own scatter, and
# undoing on it made 8 switches at 1.242 Hz and 1 mm, where the sets' points move fast)
LEAK_S = 0.1
# a decision on the mean taken within RETAKE_S of a step, whose readings then leave their steady
# band, was taken on the step's transient: the next steady mean decides again as the first decision
# after a step would (once per step). After 0.991 -> 13.38 Hz at 2 mm comfort the readings passed
# 13.61 and 13.57 Hz, steady enough for 0.3 s, and maximum damping taken on their mean (13.556 Hz,
# above the point at 13.446 Hz) was held for the whole step on a mean calm at 13.380 Hz: 0.49 %
# below the point, inside the settled margin of later decisions. The readings of a step converge
# within about a second; a switch's own beat (after a switch) comes later than that, or is frozen out
RETAKE_S = 1.0
LOG_REBUILD = math.log(1.0 + REBUILD_SHARE)
# between sets that do not blend the schedule takes the mean of an input's amplitude readings (in
# logarithm): the plain mean of the readings so far, then a running mean over this many periods'
# worth of readings (they are withheld part of the time: longer in time). Single readings
# scatter by up to 5 % (controller.input_amplitude's promise), more than SET_HYSTERESIS allows
# about the middle between two sets: at 0.76 Hz and 1.18 mm they ran from 1.126 to 1.195 mm, across
# both edges between the 1.1 and 1.2 mm sets (minimum below 10.6 Hz and maximum below 2.109 Hz), two
# switches where either setting was right. Over three periods the mean of readings spread evenly
# over +-4.7 % still crossed both edges (tests/test_policy.py); over eight its scatter is a third of
# the hysteresis. Sets that blend take the reading itself: their points move smoothly with it, and a
# mean lagged the readings' convergence after a step (4.69 -> 1.835 Hz at 1.87 mm held an early 1.795 mm
# reading's points, maximum where minimum was right, for most of the step)
AMP_MEAN_PERIODS = 8.0
# a reading this far from the mean is another input (a new amplitude at the same frequency): the mean
# starts again from it; as it does at every step of the estimate (BLANK_BEYOND)
LOG_AMP_JUMP = math.log(1.1)
# a reading within LOG_AMP_JUMP of the points' amplitude moves them only once the readings have been
# off it (by more than REBUILD_SHARE) on the same side for this many periods of the estimate: the
# readings after a step beat with the body mode's transient (after 6.676 -> 1.835 Hz at 1.87 mm they
# ran 1.80, 1.82, 1.88, 1.85 mm over 1.5 s), and points rebuilt on the first, 3.7 % low, moved
# safety's point from 1.813 to 1.840 Hz, above the input: maximum damping, 5 % worse, decided on them
# and held for 5 s; and the readings as a step begins demodulate the new input at the old frequency
# (3.573 -> 1.835 Hz: 1.70 mm, 9 % low, in the 0.4 s before the estimate moved). A move beyond
# LOG_AMP_JUMP is another input and is taken at once
AMP_CONFIRM_PERIODS = 2.0
# before the first amplitude reading of a session the middle set's points are in force; where the
# sets disagree on the setting at the steady mean, a settled decision on them waits for that reading,
# up to AMP_WAIT_PERIODS periods from when the readings began to hold steady (it took about three).
# After 15.439 -> 1.734 Hz at 5 mm (comfort; the tyre had left the road at 15.4 Hz, so no reading
# before the step) the 2 mm set's point took maximum damping 1.7 s after the step, 0.4 s before the
# first reading moved the points to the 5 mm set's, where minimum was right; the switch's freeze and
# transient held maximum 1.1 s longer.
# After a step of the input (by BLANK_BEYOND) the old input's points decide at once (waiting for
# the new input's first reading, about 1.6 s after the estimate holds steady at 1.6 Hz, put 118 of
# 26 628 matrix cases' decisions past the judged window's start; their amplitude had not changed), and the
# new input's first reading moves them also while the band is frozen after a switch: after
# 14.412 -> 1.903 Hz at 2 mm (comfort; the vibrator gave 1.59 mm at 14.4 Hz) the old reading's
# point (1.952 Hz) took maximum 1.7 s after the step, the new input's first reading (2.0 mm: minimum)
# came 0.5 s later, and the freeze held maximum 0.5 s more
AMP_WAIT_PERIODS = 4.0
# ... unless the lock-in's unchecked reading (its last sample's, `input_amp_raw`) is this many times the
# points' amplitude and the calibrated set nearest it takes the other setting at the mean: then the
# decision waits for the new input's first reading as a session's first does (only where that set
# disagrees: after 17.653 -> 1.625 Hz at 5 mm, 3.6 mm read at 17.7 Hz, both sets take maximum, and
# waiting for the reading, 2.5 s after the step, held minimum 0.3 s into the judged window).
# The vibrator gives 2.8 mm at 20 Hz for 5 mm: after 19.996 -> 1.709 Hz the
# 2.8 mm set's point took maximum 1.66 s after the step, the unchecked reading then 4.96 mm, and the
# first reading (5.0 mm: minimum) came 0.9 s later, 0.4 s into the judged window. The unchecked
# reading rings with the modes after a step (the checked one within 15 %, see
# controller.input_amplitude), so only a larger difference is evidence; and it is one way only:
# the lock-in's window fills over two periods after the estimate moves, so every new input's unchecked
# reading rises from below towards its amplitude, and one below the points' says nothing
AMP_EVIDENCE = 1.25
LOG_AMP_EVIDENCE = math.log(AMP_EVIDENCE)
# new points that would take back a switch made on this input's own points (a reading of it had come
# before the switch, and the estimate has not stepped by BLANK_BEYOND since) are the readings
# answering the switch, not the input: they are not taken, and this input's points are held until
# it steps. Where the controller's wheel mass is 15 % off the plant's, the tyre force near the wheel
# mode is mostly the wheel's inertia and the reading moves with the setting (4 -> 13.5 Hz at 2.5 mm:
# 2.0 mm at minimum, whose points have the narrow maximum band, 2.43 mm at maximum, whose points have
# none; 3 -> 14 Hz at 3 mm: 1.75 and 2.89 mm): 4 and 11 switches in a step. Points that take back a
# switch made on the old input's points (before the new input's first reading) are taken (see
# AMP_WAIT_PERIODS). With the masses right the readings agree across a switch (controller.input_amplitude).
# Only the readings until the first whose lock-in window lies wholly after the switch (ANSWER_PERIODS
# of the estimate and the lock-in's RING_S) are its answer: an amplitude that changes later is the
# input's (1.84 Hz, 1.5 -> 2.5 -> 1.2 -> 2 mm: each step switches)
ANSWER_PERIODS = WINDOW_PERIODS

# parameters: header, then MAX_SETS sets of (amplitude, number of points, first setting, log of the
# amplitude, points, per-point hysteresis)
(P_MODE, P_N_SETS, P_HYST, P_DWELL, P_GATE, P_GATE_HYST, P_WIDTH, P_DT, P_LEAK, P_HP,
 P_DERIV_ALPHA, P_SETTLED_HYST, P_DECISION_FLOOR) = range(13)
P_SETS = 13
Q_AMPLITUDE, Q_N_POINTS, Q_FIRST, Q_LOG_AMPLITUDE = range(4)
Q_POINTS = 4
Q_POINT_HYST = Q_POINTS + MAX_POINTS
SET_SIZE = Q_POINT_HYST + MAX_POINTS
# then MAX_SETS - 1 pairs of neighbouring sets, as (number of points, first setting, the lower set's
# points, the upper set's) padded to pair up; -1 points: they do not blend
P_PAIRS = P_SETS + MAX_SETS * SET_SIZE
R_N, R_FIRST = range(2)
R_LO = 2
R_HI = R_LO + MAX_POINTS
PAIR_SIZE = R_HI + MAX_POINTS
N_PARAMS = P_PAIRS + (MAX_SETS - 1) * PAIR_SIZE
# state
(S_BAND, S_U, S_LAST_SWITCH, S_GATE_OPEN, S_V_BODY, S_V_BODY_HP, S_DEFL_PREV, S_V_REL, S_SWITCHES,
 S_STARTED, S_FROZEN_UNTIL, S_F_AT_SWITCH, S_SET, S_LOG_AMP, S_F_MEAN, S_STEADY_SINCE, S_SET_CHOSEN,
 S_F_NARROW, S_F_STEP, S_STEP_AT, S_NARROW_AT, S_GATE_LOW_SINCE, S_F_LAG, S_CALM_REF, S_CALM_SINCE,
 S_TIGHT_SINCE, S_WORK_LOG_AMP, S_PREV_LOG_AMP, S_REBUILT_AT, S_RETAKEN_AT, S_AMP_MEAN, S_AMP_COUNT,
 S_AMP_OFF_SIDE, S_AMP_OFF_SINCE, S_READ_SINCE_STEP, S_SWITCH_ON_READ, S_AMP_HELD, S_NARROW_FREED,
 S_F_SCATTER) = range(39)
# then the points in force, laid out as a set of the parameters (Q_*), and the log amplitude they
# were built at (S_WORK_LOG_AMP, NaN before the first reading)
# S_PREV_LOG_AMP, S_REBUILT_AT: the log amplitude the points were built at before the last
# rebuild, and when that was (a rebuild just before the estimate moves is undone, see LEAK_PERIODS)
# S_AMP_MEAN, S_AMP_COUNT: the running mean of the log amplitude readings of this input, and how many
# samples of readings it holds (see AMP_MEAN_PERIODS)
# S_AMP_OFF_SIDE, S_AMP_OFF_SINCE: the side (+1 above, -1 below, 0 neither) the readings are off the
# points' amplitude by more than REBUILD_SHARE, and since when (see AMP_CONFIRM_PERIODS)
# S_READ_SINCE_STEP: 1 once an amplitude reading came since the last step of the input (see AMP_WAIT_PERIODS)
# S_SWITCH_ON_READ: 1 if the last switch was made on this input's own points; S_AMP_HELD: 1 while this
# input's points are held (both above AMP_WAIT_PERIODS)
# S_NARROW_FREED: 1 once the mean has been calm for CALM_S since the last narrow decision (see CALM_S)
# S_F_SCATTER: the running mean square of the readings' deviation from S_F_MEAN (over about a period; see
# DECISION_SCATTER)
S_WORK = 39
N_STATE = S_WORK + SET_SIZE


def without_narrow_bands(points: list[float], hysteresis: float) -> list[float]:
    """The points less both ends of every band narrower than the hysteresis: the estimate's own
    ripple would cross it both ways (a calibrated 14.01-14.18 Hz comfort band at 1 mm made 10
    switches in 8 s), and a band that narrow is worth little gain. Dropping a pair keeps the
    alternation of the settings around it."""
    out = np.array(points, dtype=float)
    return [float(f) for f in out[:_drop_narrow_bands(out, 0, len(out), hysteresis)]]


@njit(cache=True, inline="always")
def _drop_narrow_bands(a, base, m, hysteresis):
    """without_narrow_bands in place on the m points at a[base:]; the number left."""
    i = 0
    while i + 1 < m:
        if a[base + i + 1] < a[base + i] * (1.0 + hysteresis):
            for j in range(i, m - 2):
                a[base + j] = a[base + j + 2]
            m -= 2
        else:
            i += 1
    return m


@njit(cache=True, inline="always", error_model="numpy")
def _fill_point_hysteresis(a, q, hysteresis):
    """Each point's hysteresis of the set at a[q:]: never wider than a quarter of the band on either
    side of it, so a narrow band (comfort's 13.5-14.3 Hz) can still be entered."""
    m = int(a[q + Q_N_POINTS])
    for i in range(m):
        h = hysteresis
        if i > 0:
            h = min(h, 0.25 * math.log(a[q + Q_POINTS + i] / a[q + Q_POINTS + i - 1]))
        if i + 1 < m:
            h = min(h, 0.25 * math.log(a[q + Q_POINTS + i + 1] / a[q + Q_POINTS + i]))
        a[q + Q_POINT_HYST + i] = h


def paired_sets(lower: list[float], upper: list[float]) -> tuple[list[float], list[float]] | None:
    """The two sets' points (same first setting) padded to the same length so that they pair up in
    order: each band only one set has is given to the other as a band of no width at its centre
    (geometric); of the ways to do that, the one whose paired points are closest (in log). None if
    no way exists."""
    if len(lower) == len(upper):
        return list(lower), list(upper)
    longer, shorter = (lower, upper) if len(lower) > len(upper) else (upper, lower)
    extra = len(longer) - len(shorter)
    if extra % 2:
        return None
    best: tuple[float, list[float]] | None = None

    def search(i: int, j: int, bands_left: int, padded: list[float], cost: float) -> None:
        nonlocal best
        if i == len(longer):
            if j == len(shorter) and bands_left == 0 and (best is None or cost < best[0]):
                best = (cost, padded)
            return
        if bands_left and i + 1 < len(longer):  # longer's band (i, i + 1) closes in the shorter set
            centre = math.sqrt(longer[i] * longer[i + 1])
            search(i + 2, j, bands_left - 1, [*padded, centre, centre], cost)
        if j < len(shorter):
            search(i + 1, j + 1, bands_left, [*padded, shorter[j]], cost + abs(math.log(longer[i] / shorter[j])))

    search(0, 0, extra // 2, [], 0.0)
    if best is None:
        return None
    return (list(longer), best[1]) if longer is lower else (best[1], list(upper))


def make(mode: str, sample_rate_hz: float, points_hz: list[float], first_setting: str = "max",
         hysteresis: float = 0.03, dwell_s: float = 0.2, gate_m_s2: float = 0.02, gate_hysteresis: float = 0.25,
         smooth_width: float = 0.15, schedule: list[tuple[float, list[float], str]] | None = None,
         settled_hysteresis: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """`schedule`: (input amplitude m, points Hz, first setting) per calibrated amplitude; without it
    the one set `points_hz`, `first_setting` serves every amplitude."""
    if mode not in MODES:
        raise ValueError(f"unknown damping mode {mode!r}; expected one of {sorted(MODES)}")
    sets = list(schedule) if schedule else [(0.0, list(points_hz), first_setting)]
    if len(sets) > MAX_SETS:
        raise ValueError(f"at most {MAX_SETS} amplitudes in a switching schedule, got {len(sets)}")
    if schedule and any(a <= 0 for a, _, _ in sets):
        raise ValueError(f"schedule amplitudes must be positive, got {[a for a, _, _ in sets]}")
    p = np.zeros(N_PARAMS)
    p[P_MODE] = MODES[mode]
    p[P_N_SETS] = len(sets)
    p[P_HYST] = hysteresis
    p[P_DWELL] = dwell_s
    p[P_GATE] = gate_m_s2
    p[P_GATE_HYST] = gate_hysteresis
    p[P_WIDTH] = smooth_width
    # without one, the settled estimate is held to the same margin as any other (the old policy)
    p[P_SETTLED_HYST] = hysteresis if settled_hysteresis is None else min(settled_hysteresis, hysteresis)
    # (and no margin sized by the readings' scatter: see DECISION_SCATTER)
    p[P_DECISION_FLOOR] = math.inf if settled_hysteresis is None else DECISION_FLOOR
    p[P_DT] = 1.0 / sample_rate_hz
    p[P_LEAK] = math.exp(-2.0 * math.pi * 0.1 / sample_rate_hz)  # body-velocity integrator corner 0.1 Hz
    p[P_HP] = highpass_pole(0.1, sample_rate_hz)
    p[P_DERIV_ALPHA] = one_pole_alpha(30.0, sample_rate_hz)  # deflection-rate filter
    kept = []
    for k, (amplitude, pts, first) in enumerate(sorted(sets, key=lambda x: x[0])):
        points = without_narrow_bands(sorted(pts), hysteresis)
        if len(points) > MAX_SET_POINTS:
            raise ValueError(f"at most {MAX_SET_POINTS} switching points, got {len(points)}")
        if any(f <= 0 for f in points):
            raise ValueError(f"switching points must be positive frequencies, got {points}")
        if first not in ("min", "max"):
            raise ValueError(f"first setting must be 'min' or 'max', got {first!r}")
        q = P_SETS + SET_SIZE * k
        p[q + Q_AMPLITUDE] = amplitude
        p[q + Q_N_POINTS] = len(points)
        p[q + Q_FIRST] = 1.0 if first == "max" else 0.0
        # the points in force are found by log amplitude: the logarithms are taken once, here
        p[q + Q_LOG_AMPLITUDE] = math.log(amplitude) if amplitude > 0.0 else 0.0
        p[q + Q_POINTS:q + Q_POINTS + len(points)] = points
        _fill_point_hysteresis(p, q, hysteresis)
        kept.append((points, first))
    for k in range(len(kept) - 1):
        r = P_PAIRS + PAIR_SIZE * k
        (lo, lo_first), (hi, hi_first) = kept[k], kept[k + 1]
        pair = paired_sets(lo, hi) if lo_first == hi_first else None
        if pair is None or len(pair[0]) > MAX_POINTS:
            p[r + R_N] = -1.0
            continue
        p[r + R_N] = len(pair[0])
        p[r + R_FIRST] = 1.0 if lo_first == "max" else 0.0
        p[r + R_LO:r + R_LO + len(pair[0])] = pair[0]
        p[r + R_HI:r + R_HI + len(pair[1])] = pair[1]
    s = np.zeros(N_STATE)
    s[S_LAST_SWITCH] = -1e9
    # until the first reading, the middle amplitude's set (the one switching.scheduled_points names):
    # an input whose frequency never holds still gives no reading (a sweep: the lock-in needs the
    # estimate steady for two periods and 0.3 s), and the smallest's kept maximum damping to 2.4 Hz
    # in the default 5 -> 2 mm sweep, where the 2 mm set's point is 1.755 Hz (4 mm's 1.649 Hz)
    middle = P_SETS + SET_SIZE * (len(sets) // 2)
    s[S_WORK:S_WORK + SET_SIZE] = p[middle:middle + SET_SIZE]
    s[S_SET] = len(sets) // 2
    s[S_WORK_LOG_AMP] = math.nan
    s[S_PREV_LOG_AMP] = math.nan
    s[S_REBUILT_AT] = -1e9
    s[S_RETAKEN_AT] = -1e9
    return p, s


@njit(cache=True, inline="always")
def _setting(ws, q, band):
    """0 or 1 for the band of the set at q in ws (alternating from its first setting). ws: the
    parameters (their calibrated sets) or the state (the points in force, at S_WORK)."""
    first = ws[q + Q_FIRST]
    return first if band % 2 == 0 else 1.0 - first


@njit(cache=True, inline="always")
def _band_without_hysteresis(ws, q, f):
    n = int(ws[q + Q_N_POINTS])
    b = 0
    while b < n and f >= ws[q + Q_POINTS + b]:
        b += 1
    return b


@njit(cache=True)
def _sets_agree(p, f):
    """Whether every calibrated set of the parameters takes the same setting at f."""
    n_sets = int(p[P_N_SETS])
    first = _setting(p, P_SETS, _band_without_hysteresis(p, P_SETS, f))
    for k in range(1, n_sets):
        q = P_SETS + SET_SIZE * k
        if _setting(p, q, _band_without_hysteresis(p, q, f)) != first:
            return False
    return True


@njit(cache=True)
def _nearest_set_setting(p, log_amp, f):
    """The setting at f of the calibrated set whose amplitude is nearest log_amp (in logarithm)."""
    best = P_SETS
    for k in range(1, int(p[P_N_SETS])):
        q = P_SETS + SET_SIZE * k
        if abs(p[q + Q_LOG_AMPLITUDE] - log_amp) < abs(p[best + Q_LOG_AMPLITUDE] - log_amp):
            best = q
    return _setting(p, best, _band_without_hysteresis(p, best, f))


@njit(cache=True, inline="always")
def _band_keeping_the_setting(ws, q, f, u):
    """The band of f in the set at q, or, with f within a point's hysteresis, the band across that
    point if its setting is the command's: a change of set is no reason to switch for an input on a
    point (after 3.157 -> 1.172 Hz at 5 mm, 0.1 % above the 5 mm set's point at 1.1708 Hz, one
    reading of 1.1693 Hz took the band below and minimum damping for the whole step, where maximum
    was right; after 4.233 -> 1.734 Hz at 2 mm, 1.2 % below the point at 1.7548 Hz, the mean still
    converging from above took the band above)"""
    n = int(ws[q + Q_N_POINTS])
    b = _band_without_hysteresis(ws, q, f)
    if _setting(ws, q, b) == u:
        return b
    if b > 0 and f < ws[q + Q_POINTS + b - 1] * (1.0 + ws[q + Q_POINT_HYST + b - 1]):
        return b - 1
    if b < n and f > ws[q + Q_POINTS + b] * (1.0 - ws[q + Q_POINT_HYST + b]):
        return b + 1
    return b


@njit(cache=True, inline="always")
def _smooth_u(p, ws, q, f):
    n = int(ws[q + Q_N_POINTS])
    w = p[P_WIDTH]
    b = _band_without_hysteresis(ws, q, f)
    u = _setting(ws, q, b)
    # inside a ramp around a point the command blends the settings on either side
    for i in range(n):
        lo = ws[q + Q_POINTS + i] * (1.0 - w)
        hi = ws[q + Q_POINTS + i] * (1.0 + w)
        if lo < f < hi:
            x = (f - lo) / (hi - lo)
            u = (1.0 - x) * _setting(ws, q, i) + x * _setting(ws, q, i + 1)
    return u


@njit(cache=True, inline="always", error_model="numpy")
def _copy_set(s, p, k):
    q = P_SETS + SET_SIZE * k
    for i in range(SET_SIZE):
        s[S_WORK + i] = p[q + i]


@njit(cache=True, inline="always", error_model="numpy")
def _blend(s, p, k, x):
    """The points of log amplitude x between sets k and k + 1 (a pair that blends) into the state,
    less the bands narrower than the hysteresis, with each point's hysteresis."""
    r = P_PAIRS + PAIR_SIZE * k
    la = p[P_SETS + SET_SIZE * k + Q_LOG_AMPLITUDE]
    lb = p[P_SETS + SET_SIZE * (k + 1) + Q_LOG_AMPLITUDE]
    w = (x - la) / (lb - la)
    n = int(p[r + R_N])
    h = p[P_HYST]
    out = S_WORK + Q_POINTS
    for i in range(n):
        s[out + i] = p[r + R_LO + i] + w * (p[r + R_HI + i] - p[r + R_LO + i])
    s[S_WORK + Q_N_POINTS] = _drop_narrow_bands(s, out, n, h)
    s[S_WORK + Q_FIRST] = p[r + R_FIRST]
    _fill_point_hysteresis(s, S_WORK, h)


@njit(cache=True, inline="always")
def _leak_s(f_mean):
    """How long before the estimate moves a rebuild may have read the next input (see LEAK_PERIODS)."""
    return (min(LEAK_PERIODS / f_mean, LEAK_MAX_S) if f_mean > 0.0 else 0.0) + LEAK_S


@njit(cache=True, error_model="numpy")
def _update_points(s, p, input_amp, log_amp_mean, may_change, f_mean, t, confirm=False):
    """The points in force for the input's displacement amplitude (m; 0: no reading, they stay), only
    when `may_change` (and with `confirm`, a move within LOG_AMP_JUMP of the points' amplitude only
    once the readings have been off it on one side for AMP_CONFIRM_PERIODS): 0 if they stay, 1 if
    they were rebuilt, 2 if rebuilt and the setting at the estimate's mean f_mean is another (or they
    were only the default). The reading is a lock-in over two periods given only once it is about
    one input (see controller.input_amplitude): sets that blend take it as it is (their points move
    smoothly with it, and the readings after a step converge onto the input within a period or two,
    which a mean would lag), the choice between sets that do not blend takes the mean of the input's
    readings, log_amp_mean (its logarithm, NaN: none; see AMP_MEAN_PERIODS)."""
    n_sets = int(p[P_N_SETS])
    if n_sets < 2 or not input_amp > 0.0:
        return 0
    x = math.log(input_amp)
    s[S_LOG_AMP] = x
    built = s[S_WORK_LOG_AMP]
    side = 0.0 if not math.isfinite(built) or abs(x - built) <= LOG_REBUILD else math.copysign(1.0, x - built)
    if side != s[S_AMP_OFF_SIDE]:
        s[S_AMP_OFF_SIDE] = side
        s[S_AMP_OFF_SINCE] = t
    if not may_change or (side == 0.0 and math.isfinite(built)):
        return 0
    if (confirm and math.isfinite(built) and abs(x - built) <= LOG_AMP_JUMP
            and not (f_mean > 0.0 and (t - s[S_AMP_OFF_SINCE]) * f_mean >= AMP_CONFIRM_PERIODS)):
        return 0
    before = _setting(s, S_WORK, _band_without_hysteresis(s, S_WORK, f_mean))
    leak_s = _leak_s(f_mean)
    if t - s[S_REBUILT_AT] > leak_s:  # the first of a run of rebuilds: a run is undone whole
        s[S_PREV_LOG_AMP] = built
    s[S_REBUILT_AT] = t
    k = 0  # the pair around x
    while k < n_sets - 2 and x >= p[P_SETS + SET_SIZE * (k + 1) + Q_LOG_AMPLITUDE]:
        k += 1
    la = p[P_SETS + SET_SIZE * k + Q_LOG_AMPLITUDE]
    lb = p[P_SETS + SET_SIZE * (k + 1) + Q_LOG_AMPLITUDE]
    if la < x < lb and p[P_PAIRS + PAIR_SIZE * k + R_N] >= 0.0:
        _blend(s, p, k, x)
        s[S_SET] = k if x - la < lb - x else k + 1
    else:
        # beyond the ends, or a pair that does not blend: the set nearer the readings' mean, the one
        # in force kept until the other is nearer by SET_HYSTERESIS (the first choice: the nearer)
        xm = log_amp_mean if math.isfinite(log_amp_mean) else x
        near = k if abs(xm - la) <= abs(xm - lb) else k + 1
        cur = int(s[S_SET])
        if s[S_SET_CHOSEN] != 0.0 and cur != near and (cur == k or cur == k + 1):
            d_cur = abs(xm - p[P_SETS + SET_SIZE * cur + Q_LOG_AMPLITUDE])
            d_near = abs(xm - p[P_SETS + SET_SIZE * near + Q_LOG_AMPLITUDE])
            if d_near >= d_cur - LOG_SET_HYSTERESIS:
                near = cur
        s[S_SET] = near
        _copy_set(s, p, near)
    s[S_WORK_LOG_AMP] = x
    after = _setting(s, S_WORK, _band_without_hysteresis(s, S_WORK, f_mean))
    return 2 if after != before or not math.isfinite(built) else 1


@njit(cache=True, inline="always", error_model="numpy")
def _log_amplitude_mean(s, input_amp, f_mean, dt):
    """The mean of the logarithms of this input's amplitude readings with the reading input_amp (m;
    0: none, and NaN is returned) taken in; see AMP_MEAN_PERIODS."""
    if not input_amp > 0.0:
        return math.nan
    x = math.log(input_amp)
    if s[S_AMP_COUNT] == 0.0 or abs(x - s[S_AMP_MEAN]) > LOG_AMP_JUMP:
        s[S_AMP_COUNT] = 0.0
        s[S_AMP_MEAN] = x
    count = s[S_AMP_COUNT] + 1.0
    s[S_AMP_COUNT] = count
    span = AMP_MEAN_PERIODS / (f_mean * dt) if f_mean > 0.0 else count  # in samples
    s[S_AMP_MEAN] += (x - s[S_AMP_MEAN]) / min(count, span)
    return s[S_AMP_MEAN]


@njit(cache=True, inline="always")
def _held_since(s, i_ref, i_since, x, factor, t):
    """Since when x has stayed within `factor` of one value: s[i_ref] is that value, s[i_since] when
    x came to it (taken again whenever x leaves it)."""
    if not within_factor(x, s[i_ref], factor):
        s[i_ref] = x
        s[i_since] = t


@njit(cache=True, error_model="numpy")
def decide(s, p, t, f, amp, valid, a_body, defl_susp, input_amp, input_amp_raw=0.0):
    mode = int(p[P_MODE])
    dt = p[P_DT]
    # velocity estimates from measured signals (kept current in every mode)
    vb_int = p[P_LEAK] * s[S_V_BODY] + a_body * dt
    vb = p[P_HP] * (s[S_V_BODY_HP] + vb_int - s[S_V_BODY])
    s[S_V_BODY] = vb_int
    s[S_V_BODY_HP] = vb
    if s[S_STARTED] == 0.0:
        s[S_DEFL_PREV] = defl_susp
        s[S_STARTED] = 1.0
    rate = (defl_susp - s[S_DEFL_PREV]) / dt
    s[S_DEFL_PREV] = defl_susp
    v_rel = s[S_V_REL] + p[P_DERIV_ALPHA] * (rate - s[S_V_REL])  # z_m' - z_M'
    s[S_V_REL] = v_rel
    if mode == 2:  # skyhook: damp when the damper force can point against the body's motion
        u = 1.0 if vb * (-v_rel) > 0.0 else 0.0
    elif mode == 3:  # groundhook: damp when it can point against the wheel's motion
        vw = vb + v_rel
        u = 1.0 if vw * v_rel > 0.0 else 0.0
    else:
        gate_open = s[S_GATE_OPEN] != 0.0
        below = not valid or not math.isfinite(f) or amp < p[P_GATE]
        holding = False  # below the gate, not yet for a period: the command is held
        if gate_open:
            # closed after a period below the gate (the last steady estimate's, up to
            # GATE_CLOSE_MAX_S): at 1 mm and 0.8 Hz the fundamental sits near the gate, and the
            # smoothed band energy dipping under it for a moment made two switches a step
            if not below:
                s[S_GATE_LOW_SINCE] = t
            elif s[S_F_MEAN] <= 0.0 or t - s[S_GATE_LOW_SINCE] >= min(1.0 / s[S_F_MEAN], GATE_CLOSE_MAX_S):
                gate_open = False
            else:
                holding = True
        elif not below and amp >= p[P_GATE] * (1.0 + p[P_GATE_HYST]):
            gate_open = True
            s[S_GATE_LOW_SINCE] = t
        s[S_GATE_OPEN] = 1.0 if gate_open else 0.0
        known = math.isfinite(f) and f > 0.0
        if known and not within_factor(f, s[S_F_STEP], BLANK_BEYOND):  # a step of the input
            s[S_F_STEP] = f
            s[S_STEP_AT] = t
            s[S_AMP_COUNT] = 0.0  # the amplitude's mean starts again with the new input's readings
            s[S_AMP_OFF_SIDE] = 0.0  # ... and so does their time off the points' amplitude
            s[S_READ_SINCE_STEP] = 0.0  # ... and the points are the old input's until its first reading
            s[S_SWITCH_ON_READ] = 0.0  # ... and a new input's points are free again
            s[S_AMP_HELD] = 0.0
        steady = False
        if known:
            mean = s[S_F_MEAN]
            if mean <= 0.0 or abs(f - mean) > STEADY_TOL * mean:
                if (s[S_NARROW_AT] > s[S_STEP_AT] and t - s[S_STEP_AT] < RETAKE_S
                        and s[S_RETAKEN_AT] != s[S_STEP_AT]):
                    s[S_STEP_AT] = t  # the decision since the step was on its transient (see RETAKE_S)
                    s[S_RETAKEN_AT] = t
                prev = s[S_PREV_LOG_AMP]
                # (not when the rebuild switched the damper and the estimate moved by a switch's
                # swing: under a wheel mass 15 % off the controller's, readings near the wheel mode
                # differ by 2 x between the settings, and undoing the points on the swing of each
                # switch they caused switched back: 26 switches in 8 s at 14 Hz)
                own_swing = s[S_LAST_SWITCH] >= s[S_REBUILT_AT] and within_factor(f, s[S_F_AT_SWITCH], BLANK_BEYOND)
                if mean > 0.0 and math.isfinite(prev) and t - s[S_REBUILT_AT] <= _leak_s(mean) and not own_swing:
                    # the last rebuild may have read the new input through the old frequency: undone
                    if _update_points(s, p, math.exp(prev), prev, True, mean, t):
                        # the band of the estimate, or while frozen after a switch that of the
                        # estimate at the switch: the readings across a switch read off (after a
                        # switch at 10.97 Hz the sweep's reading dipped to 9.9 Hz, below 10.62 Hz,
                        # and the points undone on it took minimum damping for 0.44 s near the
                        # wheel mode, where maximum was right)
                        f_now = s[S_F_AT_SWITCH] if t < s[S_FROZEN_UNTIL] and s[S_F_AT_SWITCH] > 0.0 else f
                        s[S_BAND] = _band_keeping_the_setting(s, S_WORK, f_now, s[S_U])
                    s[S_PREV_LOG_AMP] = math.nan
                s[S_F_MEAN] = f
                s[S_F_LAG] = f
                s[S_F_SCATTER] = 0.0
                s[S_STEADY_SINCE] = t
                s[S_TIGHT_SINCE] = t
            else:
                # the plain mean of the readings so far, then a running mean of the last periods
                span = min(t - s[S_STEADY_SINCE] + dt, MEAN_PERIODS / f)
                s[S_F_MEAN] = mean + dt / span * (f - mean)
                s[S_F_SCATTER] += min(1.0, 2.0 * dt / span) * ((f - s[S_F_MEAN]) ** 2 - s[S_F_SCATTER])
                # the mean a period ago, roughly, and at least STEADY_MIN_S ago: above 3.3 Hz the
                # readings converge over more than a period after a step (13.69 -> 13.54 -> 13.34 Hz in
                # 0.8 s into 13.339 Hz), a drift of 0.3 % a period that a period's lag passed as calm
                s[S_F_LAG] += dt * min(f, 1.0 / STEADY_MIN_S) * (s[S_F_MEAN] - s[S_F_LAG])
                steady = t - s[S_STEADY_SINCE] >= max(STEADY_PERIODS / f, STEADY_MIN_S)
            # since when the mean has stayed within half the settled margin of one value
            _held_since(s, S_CALM_REF, S_CALM_SINCE, s[S_F_MEAN], 1.0 + 0.5 * p[P_SETTLED_HYST], t)
            if abs(s[S_F_MEAN] - s[S_F_LAG]) > TIGHT_CALM_SHARE * p[P_SETTLED_HYST] * s[S_F_MEAN]:
                s[S_TIGHT_SINCE] = t
        # the points change on a steady estimate only (nor while the band is frozen after a switch:
        # new points' band is taken without hysteresis); the first reading chooses at once
        frozen = t < s[S_FROZEN_UNTIL]
        q = S_WORK
        # (only a schedule reads the mean: without one, no logarithm a sample for it)
        log_mean = _log_amplitude_mean(s, input_amp, s[S_F_MEAN], dt) if p[P_N_SETS] >= 2.0 else math.nan
        # the new input's first reading after a step is taken also while frozen (see AMP_WAIT_PERIODS)
        first_of_input = steady and input_amp > 0.0 and s[S_READ_SINCE_STEP] == 0.0
        built_before = s[S_WORK_LOG_AMP]
        may_change = ((steady and not frozen) or first_of_input) and s[S_AMP_HELD] == 0.0 or s[S_SET_CHOSEN] == 0.0
        rebuilt = _update_points(s, p, input_amp, log_mean, may_change, s[S_F_MEAN], t, True)
        if s[S_SWITCH_ON_READ] != 0.0 and input_amp > 0.0:
            # the first reading whose lock-in window lies wholly after the switch answers it
            answer = s[S_F_MEAN] > 0.0 and t - s[S_LAST_SWITCH] > ANSWER_PERIODS / s[S_F_MEAN] + RING_S
            if rebuilt == 2 and math.isfinite(built_before):
                # new points would take back a switch made on this input's own points: not taken
                _update_points(s, p, math.exp(built_before), built_before, True, s[S_F_MEAN], t)
                rebuilt = 0
                if answer:
                    s[S_AMP_HELD] = 1.0  # ... and none for this input after the answer
            elif answer and may_change:
                s[S_SWITCH_ON_READ] = 0.0  # (an answer that agrees: later points are the input's)
        if rebuilt:
            s[S_BAND] = _band_keeping_the_setting(s, q, f, s[S_U])
        if rebuilt == 2:
            # a decision on the mean is due, as after a step: the one in force was taken against
            # other points (after 15.439 -> 1.734 Hz at 5 mm the first reading came 3 s after the
            # step, the tyre having left the road at 15.4 Hz; the default set's maximum was kept,
            # the mean 1.4 % above the 5 mm point, inside its wide hysteresis, for 4.5 s)
            s[S_STEP_AT] = t
            if first_of_input:
                frozen = False  # (the freeze is for a switch's swing of the estimate, not for new points)
                s[S_FROZEN_UNTIL] = t
        if input_amp > 0.0:
            s[S_SET_CHOSEN] = 1.0
            s[S_READ_SINCE_STEP] = 1.0
        if mode == 1:
            if not holding:
                s[S_U] = _smooth_u(p, s, q, f) if gate_open else 0.0
            return s[S_U]
        # the band follows the estimate even while the gate is closed, so that the gate opens onto
        # the input's band and not onto a stale one
        band = int(s[S_BAND])
        if frozen and known and steady and s[S_F_AT_SWITCH] > 0.0 and not within_factor(
                f, s[S_F_AT_SWITCH], BLANK_BEYOND):
            # a real step of the input, not the switch's few percent: believed once steady (right
            # after a step the readings can fall back to the old input's for a period)
            frozen = False
        if known and not frozen:
            n = int(s[q + Q_N_POINTS])
            f_band = f
            h_cap = 1.0
            # the narrow margin decides once per input: a switch made on a steady mean is not taken
            # back on the narrow margin until the input steps (by BLANK_BEYOND) or the mean moves by
            # twice the wide margin (a switch near the body mode sets off a transient that beats
            # with the input and swings the readings by 2-3 % for seconds: 1.643 Hz at 5 mm went 6
            # times across a point at 1.646 Hz), or until the mean has been calm for CALM_S (or very
            # calm for TIGHT_CALM_S) since the decision (a small step across a point, 10.4 -> 10.8 Hz
            # across 10.63 Hz, or a decision taken on a step's transient); otherwise the wide margin
            # decides, on the reading.
            # It also waits for the mean to stop drifting (by more than the margin a period) across
            # a point: the readings converge for a second or two after a step (2.36 -> 2.25 -> 2.30
            # Hz into 2.294 Hz at 1 mm), and a decision taken on the way is held. A mean that
            # drifts on one side of the point (now and a period ago) decides: into 2.231 Hz at 1 mm
            # it drifted from 2.198 to 2.24 Hz for 2 s below the point at 2.263 Hz, and waiting for
            # it to calm held minimum damping for 1.6 s where maximum was right
            # (or would carry it across one in as long again: after 1.38 -> 13.339 Hz it came down
            # from 13.68 to 13.54 Hz in 0.3 s above the point at 13.444 Hz, and maximum damping taken
            # there was 2 s wrong)
            # The readings themselves leaving the mean across a point by more than half the margin say
            # the same: the mean of a plain average since the step lags converging readings (by the
            # whole margin, one reading's scatter within it let a decision through: 1 Hz readings
            # converged 0.3 % below a point, the mean still 0.26 % above it)
            band_now = _band_without_hysteresis(s, q, s[S_F_MEAN])
            margin = p[P_SETTLED_HYST] * s[S_F_MEAN]
            drifting = (abs(s[S_F_MEAN] - s[S_F_LAG]) > margin and (
                band_now != _band_without_hysteresis(s, q, s[S_F_LAG])
                or band_now != _band_without_hysteresis(s, q, 2.0 * s[S_F_MEAN] - s[S_F_LAG]))) or (
                abs(f - s[S_F_MEAN]) > 0.5 * margin and band_now != _band_without_hysteresis(s, q, f))
            tight = t - s[S_TIGHT_SINCE] >= TIGHT_CALM_S and s[S_TIGHT_SINCE] > s[S_NARROW_AT]
            # calm for CALM_S since the decision (also if since before it): freed until the next one
            if t - max(s[S_CALM_SINCE], s[S_NARROW_AT]) >= CALM_S:
                s[S_NARROW_FREED] = 1.0
            first_after_step = s[S_STEP_AT] > s[S_NARROW_AT]
            # (see AMP_WAIT_PERIODS)
            # (and after a step, while the lock-in's unchecked reading says the new input's amplitude
            # is another: see AMP_EVIDENCE)
            other_amp = (s[S_SET_CHOSEN] != 0.0 and s[S_READ_SINCE_STEP] == 0.0 and input_amp_raw > 0.0
                         and math.log(input_amp_raw) - s[S_WORK_LOG_AMP] > LOG_AMP_EVIDENCE
                         and _nearest_set_setting(p, math.log(input_amp_raw), s[S_F_MEAN]) != _setting(
                             s, q, _band_without_hysteresis(s, q, s[S_F_MEAN])))
            waiting = (steady and (s[S_SET_CHOSEN] == 0.0 or other_amp) and p[P_N_SETS] >= 2.0
                       and (t - s[S_STEADY_SINCE]) * s[S_F_MEAN] < AMP_WAIT_PERIODS
                       and not _sets_agree(p, s[S_F_MEAN]))
            freed = s[S_NARROW_FREED] != 0.0
            if waiting:
                pass  # the band stays
            elif steady and not drifting and (first_after_step or tight or freed or not within_factor(
                    s[S_F_MEAN], s[S_F_NARROW], 1.0 + 2.0 * p[P_HYST])):
                f_band = s[S_F_MEAN]
                h_cap = p[P_SETTLED_HYST]
                if first_after_step or tight:
                    h_cap = min(h_cap * FIRST_DECISION_SHARE, max(
                        p[P_DECISION_FLOOR], DECISION_SCATTER * math.sqrt(s[S_F_SCATTER]) / s[S_F_MEAN]))
            was = band
            while not waiting and band < n and f_band > s[q + Q_POINTS + band] * (
                    1.0 + min(s[q + Q_POINT_HYST + band], h_cap)):
                band += 1
            while not waiting and band > 0 and f_band < s[q + Q_POINTS + band - 1] * (
                    1.0 - min(s[q + Q_POINT_HYST + band - 1], h_cap)):
                band -= 1
            if h_cap == 1.0 and band != was and band != _band_without_hysteresis(s, q, f_band):
                # the reading has passed a point by the margin into a band it is not in, stopped within
                # the next point's margin: that says nothing of the next point, and the command's
                # side of it is kept rather than switched to the band passed through (after 0.948 ->
                # 13.374 Hz at 2 mm the band of the step's first reading, 16.5 Hz, met the readings at
                # 13.37 Hz out of the freeze, 0.5 % below the point at 13.447 Hz: the band below took
                # the narrow maximum band above it for 2.2 s, where minimum, the command, was right)
                band = _band_keeping_the_setting(s, q, f_band, s[S_U])
            if not waiting and _setting(s, q, band) != s[S_U]:
                # a margin keeps the command, it never makes a switch: a band held through its margin
                # whose setting is not the command's, with f_band in one whose setting is, is left
                plain = _band_without_hysteresis(s, q, f_band)
                if _setting(s, q, plain) == s[S_U]:
                    band = plain
            s[S_BAND] = band
        u = s[S_U]
        target = u if holding else (_setting(s, q, band) if gate_open else 0.0)
        if target != u and t - s[S_LAST_SWITCH] >= p[P_DWELL]:
            s[S_SWITCH_ON_READ] = s[S_READ_SINCE_STEP]
            u = target
            s[S_LAST_SWITCH] = t
            s[S_SWITCHES] += 1.0
            if steady:
                s[S_F_NARROW] = s[S_F_MEAN]
                s[S_NARROW_AT] = t
                s[S_NARROW_FREED] = 0.0
            if math.isfinite(f) and f > 0.0:
                s[S_FROZEN_UNTIL] = t + BLANK_PERIODS / f + BLANK_S
                s[S_F_AT_SWITCH] = f
    s[S_U] = u
    return u
