"""A coarse, energy-based opinion of the input's frequency: the strongest peak of a filter bank.

Why: at minimum damping the suspension sticks by friction for part of every cycle, and each
stick/slip puts odd harmonics into the wheel acceleration that can be two to three times the
fundamental (3.2 Hz at 1 mm: the 5th harmonic at 16 Hz is 2.1 x the 3.2 Hz line). Any estimator that
follows the strongest component of the acceleration, or a tracking filter that follows its own
estimate, then locks onto a harmonic. Weighted as velocities (energy x f^-2) the fundamental is the
strongest line in every case measured (a harmonic at most 0.69 of it; as displacements 0.23, but
that weighting lets noise and the ringing of the lowest bands win).

The bank: bandpass filters a third of an octave apart over [f_min / 1.26, f_max * 1.26], each two
cascaded biquads (skirts of 12 dB per octave, so a strong line leaks little into distant bands),
their outputs squared and smoothed over half a period of the band's centre. The estimate is the
strongest local maximum of the weighted energies among the inner bands (the outermost two only shape
the interpolation at the ends; a velocity jump leaves a falling slope from the lowest band, which is
no peak), refined by a parabola through the logarithms of the peak and its neighbours. A second,
steeper weighting's peak is kept beside it (S_F_LOW), for the zero-crossing identifier to test. The
bank never sees an estimator's output, so it cannot lock onto an error.

Kernel: `step(state, params, x) -> frequency_hz` (NaN until a band has energy); the per-band
energies stay readable in the state.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import within_factor

BANDS_PER_OCTAVE = 3
LOW_MIN_SHARE = 0.1  # of the velocity peak's energy, for the steeper weighting's peak to count
# a peak with less than this share of the strongest band's weighted energy is no opinion: after a
# step down onto the bottom of the range (15.4 -> 0.53 Hz) the new input builds up in the lowest
# bands as a slope, no peak, for a period or two, while a peak of the noise at 21 Hz, a hundred
# thousandth of it, was the opinion for 2.5 s (an input's own peak had at least 0.028 of the
# strongest band in every one of 180 steps with harmonics at 20 dB)
PEAK_MIN_SHARE = 0.01
Q = 2.0  # of each of the two biquads of a band
# a band's energy is smoothed over this many periods of its centre: over one, the lowest bands held
# what a velocity jump left in them for twice as long (after 15.44 -> 0.534 Hz the 0.32 Hz band led
# for 6 s, and the zero crossing settled in 6.4 s against its 5.6 s); the price is twice the
# ripple (16 % of a steady line's energy instead of 8 %), which moves the coarse opinion by less than
# the factor of sqrt 2 the zero crossing's choice of channel allows
SMOOTH_PERIODS = 0.5
RIPPLE_BAND = 1.15  # a move of the opinion within this factor is ripple, smoothed (see _steadied)
# the opinions are formed every OPINION_EVERY samples (held between): the peak search, the
# interpolation and the smoothing (six logarithms and exponentials) were 72 % of the bank's cost a
# sample (145 of 201 ns, the filters 56), and what reads them (the estimators' guides, the zero
# crossing's test for a weak low input) needs them no faster than a few milliseconds: the bands'
# energies are smoothed over half a period of their centres, 16 ms at the highest
OPINION_EVERY = 4

# parameters: the number of bands, whether the steeper opinion is wanted, then per band (b0, a1, a2,
# smoothing alpha, centre Hz, the two weights of its energy, the centre's logarithm); b1 = 0, b2 = -b0
P_N_BANDS, P_WANT_LOW, P_DT = range(3)
P_BASE = 3
PB_B0, PB_A1, PB_A2, PB_ALPHA, PB_FC, PB_W, PB_W_LOW, PB_LOG_FC = range(8)
PB_SIZE = 8
# parameters and state field-major (P_BASE + field * MAX_BANDS + band): each field of every band is
# contiguous at a stride the compiler knows, so the per-sample loop over the bands runs in the
# machine's vector width (one band's fields contiguous kept it scalar)
MAX_BANDS = 32  # ten octaves
# state: the two opinions (Hz), samples since the steeper one was formed, then per band (two
# biquads of two delays each, energy)
S_F, S_F_LOW, S_SINCE = range(3)
S_BASE = 3
SB_Z1, SB_Z2, SB_Z3, SB_Z4, SB_E = range(5)
SB_SIZE = 5


def centres_hz(f_min: float, f_max: float) -> np.ndarray:
    lo = math.log2(f_min) - 1.0 / BANDS_PER_OCTAVE
    hi = math.log2(f_max) + 1.0 / BANDS_PER_OCTAVE
    n = int(math.ceil((hi - lo) * BANDS_PER_OCTAVE)) + 1
    return 2.0 ** (lo + np.arange(n) / BANDS_PER_OCTAVE)


def make(fs: float, f_min: float, f_max: float, weight: float = 2.0, weight_low: float | None = 3.0
         ) -> tuple[np.ndarray, np.ndarray]:
    """`weight`: the energies are compared times f^-weight (2: as velocities); `weight_low`: a
    second, steeper weighting whose strongest peak is kept beside (`S_F_LOW`, every OPINION_EVERY
    samples), None if nobody reads it."""
    fc = centres_hz(f_min, f_max)
    fc = fc[fc < 0.45 * fs]
    n = len(fc)
    if n > MAX_BANDS:
        raise ValueError(f"band_energy: {f_min:g}-{f_max:g} Hz needs {n} bands, at most {MAX_BANDS}")
    p = np.zeros(P_BASE + PB_SIZE * MAX_BANDS)
    p[P_N_BANDS] = n
    p[P_WANT_LOW] = weight_low is not None
    p[P_DT] = 1.0 / fs
    for k, f in enumerate(fc):
        w0 = 2.0 * math.pi * f / fs
        alpha = math.sin(w0) / (2.0 * Q)
        a0 = 1.0 + alpha
        p[_p_at(PB_B0, k)] = alpha / a0  # unit gain at the centre
        p[_p_at(PB_A1, k)] = -2.0 * math.cos(w0) / a0
        p[_p_at(PB_A2, k)] = (1.0 - alpha) / a0
        p[_p_at(PB_ALPHA, k)] = 1.0 - math.exp(-f / (SMOOTH_PERIODS * fs))
        p[_p_at(PB_FC, k)] = f
        p[_p_at(PB_W, k)] = (f / fc[0]) ** -weight
        p[_p_at(PB_W_LOW, k)] = (f / fc[0]) ** -(weight_low or 0.0)
        p[_p_at(PB_LOG_FC, k)] = math.log(f)
    s = np.zeros(S_BASE + SB_SIZE * MAX_BANDS)
    s[S_F] = np.nan
    s[S_F_LOW] = np.nan
    s[S_SINCE] = OPINION_EVERY - 1  # the first sample forms them
    return p, s


@njit(cache=True, inline="always")
def _biquad(s, i1, i2, b0, a1, a2, x):
    """Bandpass biquad (b1 = 0, b2 = -b0), transposed direct form II: delays s[i1], s[i2]."""
    y = b0 * x + s[i1]
    s[i1] = -a1 * y + s[i2]
    s[i2] = -b0 * x - a2 * y
    return y


@njit(cache=True, inline="always")
def _p_at(field, k):
    """Where band k's parameter `field` lies."""
    return P_BASE + field * MAX_BANDS + k


@njit(cache=True, inline="always")
def _s_at(field, k):
    """Where band k's state `field` lies."""
    return S_BASE + field * MAX_BANDS + k


@njit(cache=True, inline="always")
def _energy(s, k):
    return s[_s_at(SB_E, k)]


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    n = int(p[P_N_BANDS])
    for k in range(n):  # every band's field contiguous: vectorised
        b0 = p[_p_at(PB_B0, k)]
        a1 = p[_p_at(PB_A1, k)]
        a2 = p[_p_at(PB_A2, k)]
        y = _biquad(s, _s_at(SB_Z1, k), _s_at(SB_Z2, k), b0, a1, a2, x)
        y = _biquad(s, _s_at(SB_Z3, k), _s_at(SB_Z4, k), b0, a1, a2, y)
        e = _s_at(SB_E, k)
        s[e] += p[_p_at(PB_ALPHA, k)] * (y * y - s[e])
    # the outermost bands (a third of an octave beyond f_min and f_max) only shape the interpolation
    # at the ends of the range, and only a local maximum is an input: a velocity jump (a step down
    # from 20 Hz) leaves every band ringing, lowest longest, a slope falling from the lowest band
    # that held the estimate near 0.4 Hz for seconds, while a sine makes a peak of its own
    s[S_SINCE] += 1.0
    if s[S_SINCE] < OPINION_EVERY:
        return s[S_F]
    s[S_SINCE] = 0.0
    k = _strongest_peak(s, p, PB_W)
    if k >= 0 and _weighted(s, p, k, PB_W) < PEAK_MIN_SHARE * _strongest_band(s, p, PB_W):
        k = -1
    if k < 0:  # no band has energy yet, or no peak that counts
        s[S_F] = np.nan
        s[S_F_LOW] = np.nan
        return s[S_F]
    s[S_F] = _steadied(s[S_F], _interpolated(s, p, k, PB_W), OPINION_EVERY * p[P_DT])
    if p[P_WANT_LOW] == 0.0:
        return s[S_F]
    k_low = _strongest_peak(s, p, PB_W_LOW)
    # the steeper opinion is a candidate only with a share of the velocity peak's energy: it is for a
    # weak low input beside a ringing (a 0.63 Hz input at 2.3 times the velocity energy of the stuck
    # car's 4.25 Hz), not for the bank's own lowest bands ringing after a velocity jump (after a step
    # up from 13.3 to 16.8 Hz at 1 mm, 0.39 Hz at a hundredth of 16.8 Hz's won the f^-3 weighting)
    if k_low < 0 or _weighted(s, p, k_low, PB_W) < LOW_MIN_SHARE * _weighted(s, p, k, PB_W):
        k_low = k
    s[S_F_LOW] = _steadied(s[S_F_LOW], _interpolated(s, p, k_low, PB_W_LOW), OPINION_EVERY * p[P_DT])
    return s[S_F]


@njit(cache=True, inline="always", error_model="numpy")
def _steadied(previous, f, dt):
    """The opinion, its energies' ripple smoothed: a move within RIPPLE_BAND of the last opinion is
    followed over a period of it (in logarithm), a larger one at once (a new input, or another peak).
    Why: the estimators' guided low-passes follow the opinion, and its ripple modulated their phase
    (sine fit's RMSE rose from 1.15 to 1.18 x its bound with the energies smoothed over half a period)."""
    if not (previous > 0.0) or not within_factor(f, previous, RIPPLE_BAND):
        return f
    return previous * math.exp((1.0 - math.exp(-previous * dt)) * math.log(f / previous))


@njit(cache=True, inline="always")
def _strongest_peak(s, p, column):
    """The strongest band (1 .. n-2) at least as strong as both neighbours; -1 if none."""
    n = int(p[P_N_BANDS])
    best = -1
    best_e = 0.0
    for k in range(1, n - 1):
        e = _weighted(s, p, k, column)
        if e > best_e and e >= _weighted(s, p, k - 1, column) and e >= _weighted(s, p, k + 1, column):
            best = k
            best_e = e
    return best


@njit(cache=True, inline="always")
def _strongest_band(s, p, column):
    """The largest weighted energy of any band, the outermost included."""
    best = 0.0
    for k in range(int(p[P_N_BANDS])):
        best = max(best, _weighted(s, p, k, column))
    return best


@njit(cache=True, inline="always")
def _weighted(s, p, k, column):
    return _energy(s, k) * p[_p_at(column, k)]


@njit(cache=True, inline="always", error_model="numpy")
def _interpolated(s, p, k, column):
    """The band's centre moved by a parabola through the logarithms of its and its neighbours'
    weighted energies."""
    n = int(p[P_N_BANDS])
    lf = p[_p_at(PB_LOG_FC, k)]
    delta = 0.0
    if 0 < k < n - 1:
        em = _weighted(s, p, k - 1, column)
        e0 = _weighted(s, p, k, column)
        ep = _weighted(s, p, k + 1, column)
        if em > 0.0 and ep > 0.0 and e0 > 0.0:
            # the neighbours' logarithms relative to the peak's: two logarithms, not three
            dm = math.log(em / e0)
            dp = math.log(ep / e0)
            denom = dm + dp
            if denom < 0.0:
                delta = min(max(0.5 * (dm - dp) / denom, -0.5), 0.5)
    return math.exp(lf + delta * math.log(2.0) / BANDS_PER_OCTAVE)


@njit(cache=True, inline="always", error_model="numpy")
def energy_at(s, p, f):
    """The mean square of a sine at f, from the band whose centre is nearest f: its energy over the
    band's power gain at f (two biquads of 1 / (1 + Q^2 (r - 1/r)^2) each, r = f / centre), which
    half-way between two centres is 0.68 (the amplitude read 18 % short)."""
    n = int(p[P_N_BANDS])
    k = int(round(math.log2(f / p[_p_at(PB_FC, 0)]) * BANDS_PER_OCTAVE))
    k = min(max(k, 0), n - 1)
    r = f / p[_p_at(PB_FC, k)]
    d = Q * (r - 1.0 / r)
    inv_gain = min(1.0 + d * d, 1.5)  # (beyond the bank's ends f is not this band's to correct)
    return _energy(s, k) * inv_gain * inv_gain


def energies(s: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The bands' mean squares (unweighted), for inspection."""
    n = int(p[P_N_BANDS])
    return s[_s_at(SB_E, 0):_s_at(SB_E, n)].copy()
