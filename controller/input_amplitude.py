"""The input's displacement amplitude from the tyre force: a lock-in of the road's acceleration,
reconstructed from the measured wheel and body accelerations, at the estimated frequency.

Why not the wheel's amplitude taken back through a transmissibility: friction, the digressive damper
and the setting itself move the wheel's response (at the wheel mode it moves 3.4 x a 1 mm input at
minimum damping and 0.6 x at maximum), and a linear model's transmissibility read 2.09 Hz at 1.45 mm
as 1.94 mm and 13.6 Hz at 3 mm as 2.69 mm. Newton on the two masses needs no damper at all: whatever
acts between them cancels, and

    M a_body + m a_wheel = k_t (h - z_wheel) + c_t (h' - z_wheel')   (the tyre's dynamic force)

so the road's own acceleration is h'' = a_wheel + ((M a_body + m a_wheel) / (k_t + s c_t))'', sample
by sample (dsp.road_acceleration, the identifier's reconstruction), and the reading is its phasor
at w, H = -A_road / w^2 (less the reconstruction's low-passes' loss at w). The suspension's free
vibrations cancel in h'' whatever their frequency; the phasors of the wheel and body taken apart
(H = -A_wheel / w^2 + (M A_body + m A_wheel) / (k_t + j w c_t), this lock-in's first form) are exact only for a
sine at w, and a ringing near it leaks into the demodulation: each switch near the wheel mode
(14.394 Hz at 2 mm) rang the wheel at 13-14 Hz, and that read 1.14-4.43 mm for 0.4 s after every
switch, the schedule's points moved with it, and comfort's settings alternated five times in 6 s
(through h'': 1.989-1.998 mm).

This holds as long as the tyre touches the road. Where it leaves it, the force is clipped and the reading is off
(+11 % at 12.6 Hz and 5 mm at minimum damping, -31 % at 13.57 Hz and 3.4 mm, which took the 2 mm set
and its maximum damping, where minimum was right): no reading is given while the window holds a
sample whose dynamic force says the tyre was unloaded (M a_body + m a_wheel <= -LIFT_SHARE (M + m) g).
It needs the masses and the tyre's stiffness, which a rig has weighed and measured; without them
(k_t = 0) it reads the wheel's displacement amplitude.

The lock-in: the road's acceleration (and the wheel's, for the FREE_SHARE check) is demodulated
with the phase of the estimated frequency
(integrated sample by sample) and averaged over one period of it, twice (a triangular window two
periods long). One period's average removes every harmonic of the input exactly; the second takes
the wheel mode's ringing, which stick/slip sets off twice a period at low frequency, from +-9 % of
the reading at 0.5 Hz to about 1 %. Each average is a difference of running sums kept in a ring
(O(1) a sample, any period up to 1 / f_min), the last sample weighted by the period's fraction.

A reading is given (else 0) only when it can be about one input, and once these checks have held
for PASSING_S:
- the estimate has held within REF_TOL of its running mean for the window and RING_S more;
- the reading a period ago agrees with it, in size within COHERENCE and in phase within a turn of
  2 pi TURN_TOL, and it moves by less than RATE_SLACK x COHERENCE a period from sample to sample;
- the tyre stayed on the road over the window, and the wheel is not ringing freely at the
  estimate (FREE_SHARE).
The phase says whether the demodulation's frequency is the input's: a frequency off by a share e
turns the phasor by 2 pi e a period, and costs the two-period reading only 1 - sinc^2(pi e) of its
size (0.8 % at 5 %). Right after a step the estimate still reads the old input for a while, and the
window then holds the new input demodulated at the old frequency: at 30 % apart, a whole turn a
period and a reading two thirds of the input's. The estimate may wander by a few percent and still
read right (at 1.65 Hz and 1 mm at minimum damping the zero-crossing estimate swings within
+-3.5 %), so the tolerances are looser than a step: REF_TOL and TURN_TOL 5 %.
The two-period readings are compared, not the one-period averages: at minimum damping near 2.2 Hz
stick/slip rings the wheel a little differently every cycle, and the one-period averages a period
apart differed by 20 % of the reading half of the time at 1.5 mm (the readings were then within 1 %
of the input, and they were withheld where the schedule's first point lies), against at most 5 %
for the two-period readings.

What a reading promises (tests/test_input_amplitude.py): within 5 % of the input once the modes
have stopped ringing, within 15 % while they ring after a start or a step.

The reading's turn from a period to the next also gives the input's frequency (`input_frequency`):
the demodulation's, averaged over the stretch the turn was taken on, plus the turn a period over
2 pi. It is the tyre force's, in which the wheel's ringing cancels (tests/test_input_amplitude.py:
within 0.5 % while the estimate converges by up to 4 %). The policy's settled decisions took it until
the identifier's low channels timed the road's acceleration (controller.zero_crossing), which reads
closer and sooner after a step; nothing in the controller reads it now.

Kernel: `step(state, params, f_hz, a_wheel, a_body) -> amplitude_m` (0 when no reading is given).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import ROAD_CORNER_HZ, ROAD_STATE, one_pole_alpha, road_acceleration, road_gain

REF_TOL = 0.05  # the estimate held within this of its running mean for the window
COHERENCE = 0.1  # the reading a period ago within this share of the reading's size
RATE_SLACK = 5.0
# a reading is given once the checks have held this long: the window takes a new input in before
# the identifier moves, and a lone sample can pass every check (after 1.017 -> 13.555 Hz at 2.2 mm,
# one reading of 2.37 mm 70 ms after the step, 30 ms before the estimate moved)
PASSING_S = 0.03
FREE_SHARE = 0.1
TURN_TOL = 0.05  # ... and its phasor within a turn of 2 pi TURN_TOL of the reading's
# the tyre unloaded: the dynamic force within a tenth of the static load of taking it all (sensor noise
# and offsets are a few newtons against 4 kN)
LIFT_SHARE = 0.9
WINDOW_PERIODS = 2.0  # the triangular window's length
# ... and the estimate held this much longer: a step sets the wheel mode ringing (tau ~ 0.16 s at
# minimum damping), at 11-12 Hz near an input's frequency, and the lock-in cannot tell the two apart
# within a window (after 0.555 -> 10.91 Hz at 2.7 mm it read 2.29 mm 0.35 s after the step, the
# estimate following the ringing at 11.7 Hz)
RING_S = 0.3
N_CHANNELS = 5  # real and imaginary parts of the demodulated wheel and road accelerations, and the
# demodulation's frequency (averaged as they are: the frequency their phase was taken at)

# the road's reconstruction (dsp.road_acceleration): its low-passes' smoothing, fs^2, c_t / k_t x fs
P_FS, P_F_MIN, P_F_MAX, P_N, P_M, P_MW, P_KT, P_LIFT_N, P_ALPHA, P_FS2, P_TAU_FS = range(11)
N_PARAMS = 11
# state: the reference's phasor (cos, sin), the frequency last demodulated at, the estimate's running
# mean and samples since it was last reset, samples in, the ring's write index, the last reading, the
# sample count when the tyre was last unloaded, samples since the checks last failed, the last
# sample's amplitude (checked or not), the input's frequency with the reading (0 without), the last
# finite wheel and body accelerations (held in place of one that is not: a NaN would stay in the
# running sums for good); the road's reconstruction (dsp.ROAD_STATE values); then the
# rings of running sums: the first average's (N_CHANNELS x n), the second's (N_CHANNELS x n); then
# the rings of the reading's phasor (re, im: 2 x n) and of the averaged demodulation frequency (n)
(S_COS, S_SIN, S_F, S_F_REF, S_SINCE, S_COUNT, S_IDX, S_AMP, S_LIFT_AT, S_PASSING, S_RAW_LAST, S_F_INPUT,
 S_LAST_WHEEL, S_LAST_BODY) = range(14)
S_ROAD = 14
S_RINGS = S_ROAD + ROAD_STATE
TAN_TURN = math.tan(2.0 * math.pi * TURN_TOL)  # the phase check without an atan2 (a turn below pi / 2)
SMALL_STEP = 0.5  # rad a sample: below it the reference turns by a series, not cos and sin


def make(fs: float, f_min: float, f_max: float, sprung_mass_kg: float = 0.0, unsprung_mass_kg: float = 0.0,
         tyre_stiffness_n_m: float = 0.0, tyre_damping_ns_m: float = 0.0, gravity_m_s2: float = 9.81
         ) -> tuple[np.ndarray, np.ndarray]:
    """Parameters and state for readings at fs from f_min up to f_max; without the tyre's stiffness
    the wheel's displacement amplitude is read instead of the input's."""
    if not 0.0 < f_min < f_max < 0.5 * fs:
        raise ValueError(f"need 0 < f_min < f_max < fs / 2, got {f_min}, {f_max} and fs {fs}")
    if min(sprung_mass_kg, unsprung_mass_kg, tyre_stiffness_n_m, tyre_damping_ns_m) < 0.0:
        raise ValueError("masses and tyre parameters must be >= 0")
    n = int(math.ceil(fs / f_min)) + 3  # a period at f_min, and the fraction's sample
    # no lift-off test without the masses (the dynamic force is then unknown)
    lift_n = LIFT_SHARE * (sprung_mass_kg + unsprung_mass_kg) * gravity_m_s2 if tyre_stiffness_n_m > 0 else math.inf
    tau_fs = tyre_damping_ns_m / tyre_stiffness_n_m * fs if tyre_stiffness_n_m > 0 else 0.0
    p = np.array([fs, f_min, f_max, float(n), sprung_mass_kg, unsprung_mass_kg, tyre_stiffness_n_m,
                  lift_n, one_pole_alpha(ROAD_CORNER_HZ, fs), fs * fs, tau_fs])
    s = np.zeros(S_RINGS + (2 * N_CHANNELS + 3) * n)
    s[S_COS] = 1.0
    s[S_LIFT_AT] = -math.inf
    return p, s


@njit(cache=True, inline="always")
def _back(idx, k, n):
    j = idx - k
    return j + n if j < 0 else j


@njit(cache=True, inline="always")
def _window_average(s, base, n, idx, n0, frac, length):
    """The average over the last `length` samples of the ring of running sums at `base`."""
    j = _back(idx, n0, n)
    c_j = s[base + j]
    return (s[base + idx] - c_j + frac * (c_j - s[base + _back(j, 1, n)])) / length


@njit(cache=True, inline="always")
def _period_ago(s, base, n, idx, n0, frac):
    """The value stored in the ring at base one period (n0 + frac samples) back, interpolated."""
    j = _back(idx, n0, n)
    return s[base + j] + frac * (s[base + _back(j, 1, n)] - s[base + j])


@njit(cache=True, inline="always")
def _channel(s, b1, b2, n, prev, idx, n0, frac, length, y):
    """One demodulated channel's sample y into its two rings: its second (triangular) average."""
    s[b1 + idx] = s[b1 + prev] + y
    avg1 = _window_average(s, b1, n, idx, n0, frac, length)
    s[b2 + idx] = s[b2 + prev] + avg1
    return _window_average(s, b2, n, idx, n0, frac, length)


@njit(cache=True, inline="always")
def _turn_reference(s, step_rad):
    """The reference phasor turned by step_rad: a product of phasors, not a cos and a sin a sample
    (their series to the 7th power below SMALL_STEP; its error turns the phase by < 1e-8 rad a
    sample, a frequency error of < 2e-6 Hz at 1 kHz), kept on the unit circle by one Newton step.
    Returns cos(step_rad)."""
    if step_rad < SMALL_STEP:
        x2 = step_rad * step_rad
        cd = 1.0 - x2 * (0.5 - x2 * (1.0 / 24.0 - x2 / 720.0))
        sd = step_rad * (1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 / 5040.0)))
    else:
        cd = math.cos(step_rad)
        sd = math.sin(step_rad)
    c0, s0 = s[S_COS], s[S_SIN]
    c = c0 * cd - s0 * sd
    sn = s0 * cd + c0 * sd
    g = 1.5 - 0.5 * (c * c + sn * sn)
    s[S_COS] = c * g
    s[S_SIN] = sn * g
    return cd


@njit(cache=True, error_model="numpy")
def step(s, p, f_hz, a_wheel, a_body):
    fs = p[P_FS]
    n = int(p[P_N])
    f = f_hz
    if not (math.isfinite(f) and f > 0.0):
        f = s[S_F] if s[S_F] > 0.0 else p[P_F_MIN]
        s[S_SINCE] = 0.0
    f = min(max(f, p[P_F_MIN]), p[P_F_MAX])
    s[S_F] = f
    # the estimate's running mean over the window, reset when a reading leaves it
    ref = s[S_F_REF]
    window = WINDOW_PERIODS * fs / f
    if ref <= 0.0 or abs(f - ref) > REF_TOL * ref:
        s[S_F_REF] = f
        s[S_SINCE] = 1.0
    else:
        s[S_SINCE] += 1.0
        s[S_F_REF] = ref + (f - ref) / min(s[S_SINCE], window)
    # demodulated at the running mean: the estimate's sample-to-sample scatter would turn the phase
    f = s[S_F_REF]
    cos_wt = _turn_reference(s, 2.0 * math.pi * f / fs)
    c = s[S_COS]
    sn = s[S_SIN]
    prev = int(s[S_IDX])
    idx = prev + 1
    if idx == n:
        idx = 0
    s[S_IDX] = idx
    s[S_COUNT] += 1.0
    if math.isfinite(a_wheel):
        s[S_LAST_WHEEL] = a_wheel
    else:
        a_wheel = s[S_LAST_WHEEL]
    if math.isfinite(a_body):
        s[S_LAST_BODY] = a_body
    else:
        a_body = s[S_LAST_BODY]
    force = p[P_M] * a_body + p[P_MW] * a_wheel
    if force <= -p[P_LIFT_N]:
        s[S_LIFT_AT] = s[S_COUNT]
    kt = p[P_KT]
    road = (road_acceleration(s, S_ROAD, p[P_ALPHA], p[P_FS2], p[P_TAU_FS], kt, force, a_wheel)
            if kt > 0.0 else a_wheel)
    length = fs / f
    n0 = int(length)
    frac = length - n0
    first = S_RINGS
    second = S_RINGS + N_CHANNELS * n
    w2 = _channel(s, first, second, n, prev, idx, n0, frac, length, a_wheel * c)
    x2 = _channel(s, first + n, second + n, n, prev, idx, n0, frac, length, -a_wheel * sn)
    r2 = _channel(s, first + 2 * n, second + 2 * n, n, prev, idx, n0, frac, length, road * c)
    q2 = _channel(s, first + 3 * n, second + 3 * n, n, prev, idx, n0, frac, length, -road * sn)
    f2 = _channel(s, first + 4 * n, second + 4 * n, n, prev, idx, n0, frac, length, f)
    if idx == 0:
        # the running sums grow with time: rebased once a ring's length, so that their differences
        # keep the precision of the samples (every entry shifted alike: the differences stay)
        for k in range(2 * N_CHANNELS):
            base = first + k * n
            c0 = s[base]
            for i in range(n):
                s[base + i] -= c0
    w = 2.0 * math.pi * f
    # phasor = twice the average of the demodulated signal; H = -A_road / w^2, less the low-passes'
    # loss (without the tyre: the wheel's displacement)
    scale = -2.0 / (w * w * (road_gain(p[P_ALPHA], cos_wt) if kt > 0.0 else 1.0))
    hr = scale * r2
    hi = scale * q2
    history = second + N_CHANNELS * n
    s[history + idx] = hr
    s[history + n + idx] = hi
    s[history + 2 * n + idx] = f2
    lr = _period_ago(s, history, n, idx, n0, frac)
    li = _period_ago(s, history + n, n, idx, n0, frac)
    amp = math.sqrt(hr * hr + hi * hi)
    # the readings a period apart both from whole windows of samples
    held = (s[S_SINCE] >= window + RING_S * fs and s[S_COUNT] > window + n0 + 2
            and s[S_COUNT] - s[S_LIFT_AT] > window + 1)
    amp_lag = math.sqrt(lr * lr + li * li)
    dot = hr * lr + hi * li  # the angle between the two within 2 pi TURN_TOL: cross / dot within its tan
    coherent = abs(amp - amp_lag) <= COHERENCE * amp and dot > 0.0 and abs(hi * lr - hr * li) <= TAN_TURN * dot
    # nor moving faster than RATE_SLACK x COHERENCE a period (sample to sample): the new input leaks
    # in before the estimate moves (after 5.752 -> 13.555 Hz at 2.2 mm the reading rose 2.20 ->
    # 2.31 mm in 10 ms, still within COHERENCE of a period ago)
    calm = abs(amp - s[S_RAW_LAST]) * length <= RATE_SLACK * COHERENCE * amp
    s[S_RAW_LAST] = amp
    # nor a wheel ringing freely at the estimate: a free vibration has no input (Newton: H = 0),
    # and an identifier locked onto it reads the input as nothing, steadily (after 4.154 -> 0.525 Hz
    # at 1.9 mm the estimate held 4.13 Hz, the stuck suspension's mode on the tyre, and read
    # 0.001 mm). A forced wheel moves at most about 3.4 x its input (at the wheel mode, minimum
    # damping), so an input below FREE_SHARE of the wheel's motion is no reading
    # (wheel = 2 |(w2, x2)| / w^2, compared squared)
    half = 0.5 * amp * w * w
    forced = half * half >= FREE_SHARE * FREE_SHARE * (w2 * w2 + x2 * x2)
    if held and coherent and calm and forced and amp > 0.0:
        s[S_PASSING] += 1.0
    else:
        s[S_PASSING] = 0.0
    out = amp if s[S_PASSING] >= PASSING_S * fs else 0.0
    s[S_AMP] = out
    # the input's own frequency (see `input_frequency`): the reading's turn over a period, added to
    # the demodulation's frequency over the stretch between the two readings' windows' centres (one
    # and two periods back), not the one now, which differs while the estimate converges
    if out > 0.0:
        f_then = 0.5 * (f2 + _period_ago(s, history + 2 * n, n, idx, n0, frac))
        s[S_F_INPUT] = f_then + f * math.atan2(hi * lr - hr * li, dot) / (2.0 * math.pi)
    else:
        s[S_F_INPUT] = 0.0
    return out


@njit(cache=True, inline="always")
def input_frequency(s):
    """The input's frequency (Hz) with the last reading, 0 without one. The reading is the input's
    phasor demodulated at the estimate's running mean, and it turns by 2 pi (f_input / f - 1) a period
    of it: a second opinion on the frequency from the tyre force, in which the forces between body
    and wheel cancel (Newton, above), where the identifier reads the wheel alone. At minimum damping
    stick/slip rings the wheel twice a period, and at 1 mm the zero-crossing readings of a 2.25 Hz
    input sat about 2.265 Hz for seconds, across safety's point at 2.262 Hz; this read 2.249-2.254 Hz."""
    return s[S_F_INPUT]
