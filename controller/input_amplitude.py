"""The input's displacement amplitude from the tyre force: a lock-in of the measured wheel and body
accelerations at the estimated frequency.

Why not the wheel's amplitude taken back through a transmissibility: friction, the digressive damper
and the setting itself move the wheel's response (at the wheel mode it moves 3.4 x a 1 mm input at
minimum damping and 0.6 x at maximum), and a linear model's transmissibility read 2.09 Hz at 1.45 mm
as 1.94 mm and 13.6 Hz at 3 mm as 2.69 mm. Newton on the two masses needs no damper at all: whatever
acts between them cancels, and

    M a_body + m a_wheel = k_t (h - z_wheel) + c_t (h' - z_wheel')   (the tyre's dynamic force)

so for the fundamental's phasors at w (Z_wheel = -A_wheel / w^2)

    H = -A_wheel / w^2 + (M A_body + m A_wheel) / (k_t + j w c_t)

as long as the tyre touches the road (where it leaves it, the force is clipped and the reading is off:
+11 % at 12.6 Hz and 5 mm at minimum damping). It needs the masses and the tyre's stiffness, which a
rig has weighed and measured; without them (k_t = 0) it reads the wheel's displacement amplitude.

The lock-in: both accelerations are demodulated with the phase of the estimated frequency
(integrated sample by sample) and averaged over one period of it, twice (a triangular window two
periods long). One period's average removes every harmonic of the input exactly; the second takes
the wheel mode's ringing, which stick/slip sets off twice a period at low frequency, from +-9 % of
the reading at 0.5 Hz to about 1 %. Each average is a difference of running sums kept in a ring
(O(1) a sample, any period up to 1 / f_min), the last sample weighted by the period's fraction.

A reading is given (else 0) only when it can be about one input: the estimate has held within
REF_TOL of its running mean for the whole window, and the one-period average now and a period ago
agree within COHERENCE of the reading. Right after a step the estimate still reads the old input
for a while, and the window then mixes the new input demodulated at the old frequency (up to
several times the true amplitude); the two averages disagree by far more than COHERENCE there.

Kernel: `step(state, params, f_hz, a_wheel, a_body) -> amplitude_m` (0 when no reading is given).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

REF_TOL = 0.02  # the estimate held within this of its running mean for the window
COHERENCE = 0.1  # the one-period averages a period apart agree within this share of the reading
WINDOW_PERIODS = 2.0  # the triangular window's length
N_CHANNELS = 4  # real and imaginary parts of the demodulated wheel and body accelerations

P_FS, P_F_MIN, P_F_MAX, P_N, P_M, P_MW, P_KT, P_CT = range(8)
N_PARAMS = 8
# state: phase (rad), the frequency last demodulated at, the estimate's running mean and samples
# since it was last reset, samples in, the ring's write index, the last reading; then the rings of
# running sums: the first average's (N_CHANNELS x n), the second's (N_CHANNELS x n)
S_PHASE, S_F, S_F_REF, S_SINCE, S_COUNT, S_IDX, S_AMP = range(7)
S_RINGS = 7


def make(fs: float, f_min: float, f_max: float, sprung_mass_kg: float = 0.0, unsprung_mass_kg: float = 0.0,
         tyre_stiffness_n_m: float = 0.0, tyre_damping_ns_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Parameters and state for readings at fs from f_min up to f_max; without the tyre's stiffness
    the wheel's displacement amplitude is read instead of the input's."""
    if not 0.0 < f_min < f_max < 0.5 * fs:
        raise ValueError(f"need 0 < f_min < f_max < fs / 2, got {f_min}, {f_max} and fs {fs}")
    if min(sprung_mass_kg, unsprung_mass_kg, tyre_stiffness_n_m, tyre_damping_ns_m) < 0.0:
        raise ValueError("masses and tyre parameters must be >= 0")
    n = int(math.ceil(fs / f_min)) + 3  # a period at f_min, and the fraction's sample
    p = np.array([fs, f_min, f_max, float(n), sprung_mass_kg, unsprung_mass_kg, tyre_stiffness_n_m,
                  tyre_damping_ns_m])
    s = np.zeros(S_RINGS + 2 * N_CHANNELS * n)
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
def _sample_of(s, base, n, idx, k):
    """The value whose running sum is in the ring at base, k samples back."""
    j = _back(idx, k, n)
    return s[base + j] - s[base + _back(j, 1, n)]


@njit(cache=True, inline="always")
def _channel(s, b1, b2, n, prev, idx, n0, frac, length, y):
    """One demodulated channel's sample y into its two rings: (first average, the first average a
    period ago, second average)."""
    s[b1 + idx] = s[b1 + prev] + y
    avg1 = _window_average(s, b1, n, idx, n0, frac, length)
    s[b2 + idx] = s[b2 + prev] + avg1
    return avg1, _sample_of(s, b2, n, idx, n0), _window_average(s, b2, n, idx, n0, frac, length)


@njit(cache=True, inline="always")
def _input_phasor(p, w, aw_re, aw_im, ab_re, ab_im):
    """(re, im) of H from the accelerations' phasors at w (see the module's equation)."""
    zr = -aw_re / (w * w)
    zi = -aw_im / (w * w)
    kt = p[P_KT]
    if kt <= 0.0:
        return zr, zi
    fr = p[P_M] * ab_re + p[P_MW] * aw_re
    fi = p[P_M] * ab_im + p[P_MW] * aw_im
    dr = kt
    di = w * p[P_CT]
    d2 = dr * dr + di * di
    return zr + (fr * dr + fi * di) / d2, zi + (fi * dr - fr * di) / d2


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
    phase = s[S_PHASE] + 2.0 * math.pi * f / fs
    if phase > math.pi:
        phase -= 2.0 * math.pi
    s[S_PHASE] = phase
    c = math.cos(phase)
    sn = math.sin(phase)
    prev = int(s[S_IDX])
    idx = prev + 1
    if idx == n:
        idx = 0
    s[S_IDX] = idx
    s[S_COUNT] += 1.0
    length = fs / f
    n0 = int(length)
    frac = length - n0
    first = S_RINGS
    second = S_RINGS + N_CHANNELS * n
    w1, w1_lag, w2 = _channel(s, first, second, n, prev, idx, n0, frac, length, a_wheel * c)
    x1, x1_lag, x2 = _channel(s, first + n, second + n, n, prev, idx, n0, frac, length, -a_wheel * sn)
    b1, b1_lag, b2 = _channel(s, first + 2 * n, second + 2 * n, n, prev, idx, n0, frac, length, a_body * c)
    y1, y1_lag, y2 = _channel(s, first + 3 * n, second + 3 * n, n, prev, idx, n0, frac, length, -a_body * sn)
    if idx == 0:
        # the running sums grow with time: rebased once a ring's length, so that their differences
        # keep the precision of the samples (every entry shifted alike: the differences stay)
        for k in range(2 * N_CHANNELS):
            base = first + k * n
            c0 = s[base]
            for i in range(n):
                s[base + i] -= c0
    w = 2.0 * math.pi * f
    # phasor = twice the average of the demodulated signal
    hr, hi = _input_phasor(p, w, 2.0 * w2, 2.0 * x2, 2.0 * b2, 2.0 * y2)
    nr, ni = _input_phasor(p, w, 2.0 * w1, 2.0 * x1, 2.0 * b1, 2.0 * y1)
    lr, li = _input_phasor(p, w, 2.0 * w1_lag, 2.0 * x1_lag, 2.0 * b1_lag, 2.0 * y1_lag)
    amp = math.sqrt(hr * hr + hi * hi)
    held = s[S_SINCE] >= window and s[S_COUNT] > window + n0 + 2
    coherent = math.sqrt((nr - lr) ** 2 + (ni - li) ** 2) <= COHERENCE * amp
    out = amp if held and coherent and amp > 0.0 else 0.0
    s[S_AMP] = out
    return out
