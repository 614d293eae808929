"""Sliding least-squares sine fit: the frequency that best explains the last window.

Over a window of the recent samples, x ~ a cos(w t) + b sin(w t) + c is fitted for a trial w by
solving the 3x3 normal equations; the explained energy J(w) is maximal at the least-squares (and,
in white noise, maximum-likelihood) frequency, which reaches the Cramer-Rao bound. Every
`update_every` samples the estimate is refined from the previous one by parabolic interpolation of J
on a shrinking bracket; when the fit explains too little, a coarse search over the whole range
re-acquires. The window holds `periods` periods of the current estimate, within [min_window_s,
max_window_s], in a ring buffer of fixed size (constant memory). After a re-acquisition the window
reaches back no further than it (but at least one period of the guide): the samples before it
belong to the old input, and after a step down they are the larger (an acceleration scales with
f^2), so a full window waited for them to leave before the fit explained enough.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dsp import dc_block, guided_lowpass, highpass_pole, within_factor

P_FS, P_FMIN, P_FMAX, P_PERIODS, P_NMIN, P_NMAX, P_EVERY, P_HP, P_MIN_FIT = range(9)
N_PARAMS = 9
S_N, S_W, S_COUNTDOWN, S_F_OUT, S_X_PREV, S_HP, S_GUIDE, S_ACQUIRED_AT = range(8)
S_LP = 8  # four one-pole low-pass states
# the prefilter's corner (Hz), set at the first guide and at each re-acquisition, not moved with
# the guide in between: a corner that slides turns the window's phase, a frequency offset the fit
# reads (after 15.4 -> 0.53 Hz the guide slid for 3 s and the fit settled 2 s late)
S_CORNER = 12
S_BUFFER = 13  # ring buffer of NMAX samples follows
# the identifier's filter bank writes its coarse frequency into S_GUIDE: a fit further than this
# factor from it starts again from it, and a re-acquisition searches only around it (the strongest
# line of the wheel acceleration can be a harmonic of friction, twice the fundamental)
GUIDE_AGREE = 1.4
PREFILTER = 2.0  # four one-pole low-passes at this many times the guide (its 3rd harmonic: a fifth)
DC_BLOCK = 0.5  # the input's DC blocker corner, times f_min (as the zero-crossing identifier's)


def make(fs: float, f_min: float, f_max: float, periods: float = 4.0, min_window_s: float = 0.5,
         max_window_s: float = 4.0, update_every: int = 4, min_fit: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    p = np.zeros(N_PARAMS)
    p[P_FS] = fs
    p[P_FMIN] = f_min
    p[P_FMAX] = f_max
    p[P_PERIODS] = periods
    p[P_NMIN] = max(8, int(round(min_window_s * fs)))
    p[P_NMAX] = max(p[P_NMIN], int(round(max_window_s * fs)))
    p[P_EVERY] = update_every
    p[P_HP] = highpass_pole(DC_BLOCK * f_min, fs)
    p[P_MIN_FIT] = min_fit
    s = np.zeros(S_BUFFER + int(p[P_NMAX]))
    s[S_F_OUT] = np.nan
    return p, s


@njit(cache=True, error_model="numpy")
def _fit(s, p, n, w):
    """Explained energy fraction of the best 3-parameter fit at angular frequency w (rad/sample)."""
    nmax = int(p[P_NMAX])
    head = int(s[S_N]) % nmax  # index of the oldest of the last nmax samples
    start = (head - n) % nmax
    # time measured from the window's centre keeps the normal equations well conditioned
    t0 = -0.5 * (n - 1)
    c = math.cos(w * t0)
    sn = math.sin(w * t0)
    cw = math.cos(w)
    sw = math.sin(w)
    scc = sss = scs = sc = ss = sxc = sxs = sx = sxx = 0.0
    for i in range(n):
        x = s[S_BUFFER + (start + i) % nmax]
        scc += c * c
        sss += sn * sn
        scs += c * sn
        sc += c
        ss += sn
        sxc += x * c
        sxs += x * sn
        sx += x
        sxx += x * x
        c, sn = c * cw - sn * sw, sn * cw + c * sw
    # solve [[scc scs sc] [scs sss ss] [sc ss n]] theta = [sxc sxs sx] (Cramer, symmetric)
    a11, a12, a13, a22, a23, a33 = scc, scs, sc, sss, ss, float(n)
    det = a11 * (a22 * a33 - a23 * a23) - a12 * (a12 * a33 - a23 * a13) + a13 * (a12 * a23 - a22 * a13)
    if det <= 1e-12 * (a11 * a22 * a33 + 1e-300) or sxx <= 0.0:
        return 0.0
    i11 = (a22 * a33 - a23 * a23) / det
    i12 = (a13 * a23 - a12 * a33) / det
    i13 = (a12 * a23 - a13 * a22) / det
    i22 = (a11 * a33 - a13 * a13) / det
    i23 = (a13 * a12 - a11 * a23) / det
    i33 = (a11 * a22 - a12 * a12) / det
    ta = i11 * sxc + i12 * sxs + i13 * sx
    tb = i12 * sxc + i22 * sxs + i23 * sx
    tc = i13 * sxc + i23 * sxs + i33 * sx
    explained = ta * sxc + tb * sxs + tc * sx
    # the mean alone explains nothing about the frequency
    dc = sx * sx / n
    total = sxx - dc
    return (explained - dc) / total if total > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def _refine(s, p, n, w):
    """Parabolic interpolation of the fit around w on a shrinking bracket."""
    delta = 2.0 * math.pi / n * 0.5  # half a DFT bin
    wmin = 2.0 * math.pi * p[P_FMIN] / p[P_FS]
    wmax = 2.0 * math.pi * p[P_FMAX] / p[P_FS]
    j0 = _fit(s, p, n, w)
    for _ in range(4):
        jm = _fit(s, p, n, max(w - delta, wmin))
        jp = _fit(s, p, n, min(w + delta, wmax))
        denom = jm - 2.0 * j0 + jp
        if denom < 0.0:
            shift = 0.5 * delta * (jm - jp) / denom
            shift = min(max(shift, -2.0 * delta), 2.0 * delta)
        else:  # not a maximum inside: walk towards the larger side
            shift = delta if jp > jm else -delta
        w = min(max(w + shift, wmin), wmax)
        j0 = _fit(s, p, n, w)
        delta *= 0.35
    return w, j0


@njit(cache=True, error_model="numpy")
def _acquire(s, p, n):
    """Coarse search on a log grid (the whole range, or around the guide), then refinement."""
    best_w = 0.0
    best_j = -1.0
    fmin = p[P_FMIN]
    fmax = p[P_FMAX]
    steps = 96
    g = s[S_GUIDE]
    if g > 0.0:
        fmin = max(fmin, g / GUIDE_AGREE)
        fmax = min(fmax, g * GUIDE_AGREE)
        steps = 24
    for i in range(steps):
        f = fmin * (fmax / fmin) ** (i / (steps - 1))
        w = 2.0 * math.pi * f / p[P_FS]
        j = _fit(s, p, n, w)
        if j > best_j:
            best_j = j
            best_w = w
    return _refine(s, p, n, best_w)


@njit(cache=True, error_model="numpy")
def step(s, p, x):
    nmax = int(p[P_NMAX])
    hp = dc_block(s, S_X_PREV, S_HP, p[P_HP], x)
    g = s[S_GUIDE]
    if s[S_CORNER] <= 0.0 and g > 0.0:
        s[S_CORNER] = PREFILTER * g
    hp = guided_lowpass(s, S_LP, s[S_CORNER], p[P_FS], hp)
    count = int(s[S_N])
    s[S_BUFFER + count % nmax] = hp
    count += 1
    s[S_N] = count
    s[S_COUNTDOWN] -= 1.0
    if count < p[P_NMIN] or s[S_COUNTDOWN] > 0.0:
        return s[S_F_OUT]
    s[S_COUNTDOWN] = p[P_EVERY]
    w = s[S_W]
    if g > 0.0 and w > 0.0:
        wg = 2.0 * math.pi * g / p[P_FS]
        if not within_factor(w, wg, GUIDE_AGREE):
            w = 0.0  # re-acquire around the guide
    if w <= 0.0 and g > 0.0:
        s[S_ACQUIRED_AT] = count
        s[S_CORNER] = PREFILTER * g
    if w > 0.0:
        n = int(p[P_PERIODS] * 2.0 * math.pi / w)
    elif g > 0.0:  # re-acquiring: over the window of the guide's frequency, not the whole (old) buffer
        n = int(p[P_PERIODS] * p[P_FS] / g)
    else:
        n = nmax
    n = min(max(n, int(p[P_NMIN])), nmax, count)
    if s[S_ACQUIRED_AT] > 0.0:
        # not back past the last re-acquisition, except for one period (of the guide, or of the fit
        # while the guide has no opinion: after 15.4 -> 0.53 Hz it had none for 0.8 s, and the whole
        # buffer's re-acquisition found the old input again, 15.44 Hz)
        f_ref = g if g > 0.0 else (w * p[P_FS] / (2.0 * math.pi) if w > 0.0 else p[P_FMIN])
        n = min(n, max(count - int(s[S_ACQUIRED_AT]), int(p[P_FS] / f_ref), 8))
    n_acquire = n if g > 0.0 or s[S_ACQUIRED_AT] > 0.0 else min(nmax, count)
    if w > 0.0:
        w, fit = _refine(s, p, n, w)
        if fit < p[P_MIN_FIT]:
            w, fit = _acquire(s, p, n_acquire)
    else:
        w, fit = _acquire(s, p, n_acquire)
    if fit < p[P_MIN_FIT]:
        s[S_W] = 0.0
        s[S_F_OUT] = np.nan
    else:
        s[S_W] = w
        s[S_F_OUT] = w * p[P_FS] / (2.0 * math.pi)
    return s[S_F_OUT]
