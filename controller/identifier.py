"""The identifiers behind one interface: a frequency and amplitude estimate per wheel-acceleration sample.

Each estimator is a numba kernel `step(state, params, x) -> frequency_hz` at its own rate; this
module decimates for the ones that run slower (boxcar average, output held between updates),
refuses samples that are not finite (the last good sample is held in their place and that
estimate is invalid, so no NaN ever reaches an estimator's state), adds the sliding-RMS amplitude
and the validity gate, and offers the same kernel one sample at a time (for the closed loop and
real time) or a block at a time (offline). Nothing here allocates per sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import amplitude, band_energy, fft_peak, notch, sine_fit, sogi_fll, zero_crossing
from .dsp import highpass_pole


@dataclass(frozen=True)
class Estimator:
    code: int
    module: object
    decimation: int
    description: str


ESTIMATORS: dict[str, Estimator] = {
    "zero_crossing": Estimator(0, zero_crossing, 1, "the paper's: period between zero crossings of the "
                                                   "acceleration (high f) and a pseudo-velocity (low f)"),
    "sogi_fll": Estimator(1, sogi_fll, 1, "second-order generalised integrator, frequency-locked loop; "
                                         "acquires by the zero-crossing counter"),
    "notch": Estimator(2, notch, 10, "Regalia's lattice adaptive notch filter (at fs / 10)"),
    "sine_fit": Estimator(3, sine_fit, 8, "sliding least-squares sine fit (at fs / 8)"),
    "fft": Estimator(4, fft_peak, 8, "dominant frequency of a sliding Hann DFT, interpolated (at fs / 8)"),
}

# dispatcher state: decimation counter and sum, last good sample, held estimate, refused samples,
# samples since the last flush of subnormal numbers, the bank's DC blocker, the input's displacement
# amplitude (m, from the bank's band at the estimate: the fundamental's, not the harmonics' or a
# ringing's), the bank's coarse frequency; then the bank's state
D_COUNT, D_SUM, D_LAST_X, D_F, D_REFUSED, D_SINCE_FLUSH, D_X_PREV, D_HP, D_INPUT_AMP, D_COARSE = range(10)
D_BANK = 10
FLUSH_EVERY = 1024
# common parameters: estimator code, decimation, f_min, f_max, amplitude gate, the bank's DC blocker
# pole; then the bank's parameters
C_CODE, C_DECIMATION, C_FMIN, C_FMAX, C_GATE, C_HP = range(6)
C_BANK = 6


# where each estimator reads the bank's coarse frequency, and (-1: does not) its steeper opinion, by
# estimator code: every one is guided by the same bank, run once here
GUIDE_SLOTS = np.array([zero_crossing.S_GUIDE, sogi_fll.S_GUIDE, notch.S_GUIDE, sine_fit.S_GUIDE,
                        fft_peak.S_GUIDE], dtype=np.int64)
GUIDE_LOW_SLOTS = np.array([zero_crossing.S_GUIDE_LOW, sogi_fll.S_ZC + zero_crossing.S_GUIDE_LOW, -1, -1, -1],
                           dtype=np.int64)


@njit(cache=True)
def _core_step(code, s, p, x):
    if code == 0:
        return zero_crossing.step(s, p, x)
    if code == 1:
        return sogi_fll.step(s, p, x)
    if code == 2:
        return notch.step(s, p, x)
    if code == 3:
        return sine_fit.step(s, p, x)
    return fft_peak.step(s, p, x)


@njit(cache=True)
def flush_subnormal(state):
    """Zero what has decayed below 1e-200: filters ringing down to exact silence would otherwise
    underflow into subnormal numbers, a hundred times slower per operation on x86."""
    for i in range(state.shape[0]):
        if -1e-200 < state[i] < 1e-200:
            state[i] = 0.0


@njit(cache=True, error_model="numpy")
def estimate_step(common, core_s, core_p, disp, amp_s, amp_p, x):
    """One wheel-acceleration sample in; (frequency_hz, amplitude_m_s2, valid) out. The amplitude is the
    paper's (sliding RMS x sqrt 2); validity and the policy's gate use the fundamental's amplitude
    (disp[D_INPUT_AMP] x (2 pi f)^2)."""
    disp[D_SINCE_FLUSH] += 1.0
    if disp[D_SINCE_FLUSH] >= FLUSH_EVERY:  # amortised: a few operations per sample
        disp[D_SINCE_FLUSH] = 0.0
        flush_subnormal(core_s)
        flush_subnormal(amp_s)
        flush_subnormal(disp[D_BANK:])
    finite = math.isfinite(x)
    if finite:
        disp[D_LAST_X] = x
    else:
        disp[D_REFUSED] += 1.0
        x = disp[D_LAST_X]
    # the bank: a coarse opinion for the estimators, and the fundamental's amplitude
    hp = common[C_HP] * (disp[D_HP] + x - disp[D_X_PREV])
    disp[D_X_PREV] = x
    disp[D_HP] = hp
    bank = disp[D_BANK:]
    coarse = band_energy.step(bank, common[C_BANK:], hp)
    disp[D_COARSE] = coarse
    decimation = common[C_DECIMATION]
    disp[D_SUM] += x
    disp[D_COUNT] += 1.0
    if disp[D_COUNT] >= decimation:
        code = int(common[C_CODE])
        core_s[GUIDE_SLOTS[code]] = coarse if coarse > 0.0 else 0.0
        if GUIDE_LOW_SLOTS[code] >= 0:
            low = bank[band_energy.S_F_LOW]
            core_s[GUIDE_LOW_SLOTS[code]] = low if low > 0.0 else 0.0
        disp[D_F] = _core_step(code, core_s, core_p, disp[D_SUM] / disp[D_COUNT])
        disp[D_SUM] = 0.0
        disp[D_COUNT] = 0.0
    f = disp[D_F]
    fundamental = 0.0  # the acceleration amplitude of the fundamental (m/s^2)
    if coarse > 0.0:
        # the band of the estimate itself (not the strongest: that can be a ringing beside a weak input)
        f_at = f if f > 0.0 else coarse
        fundamental = math.sqrt(2.0 * max(band_energy.energy_at(bank, common[C_BANK:], f_at), 0.0))
        w = 2.0 * math.pi * f_at
        disp[D_INPUT_AMP] = fundamental / (w * w)
    amp = amplitude.step(amp_s, amp_p, x)
    # the gate judges the fundamental's amplitude, smoothed over a period by the bank: the sliding
    # RMS (the paper's amplitude, still returned) holds sensor noise and friction's harmonics and at
    # 0.8 Hz swings across a 0.02 m/s^2 gate within its 0.5 s window
    valid = finite and common[C_FMIN] <= f <= common[C_FMAX] and fundamental >= common[C_GATE]
    return f, amp, valid


@njit(cache=True, error_model="numpy")
def estimate_block(common, core_s, core_p, disp, amp_s, amp_p, xs, f_out, amp_out, valid_out):
    for i in range(xs.shape[0]):
        f, a, v = estimate_step(common, core_s, core_p, disp, amp_s, amp_p, xs[i])
        f_out[i] = f
        amp_out[i] = a
        valid_out[i] = v


def rate_problem(name: str, sample_rate_hz: float, f_max_hz: float) -> str | None:
    """Why the named estimator cannot run at this sample rate up to f_max (it runs at the rate over
    its decimation and needs f_max below 0.45 of that), or None."""
    core_fs = sample_rate_hz / ESTIMATORS[name].decimation
    if f_max_hz >= 0.45 * core_fs:
        return f"{name} runs at {core_fs:g} Hz and cannot track up to {f_max_hz:g} Hz"
    return None


class Identifier:
    """A named estimator with its amplitude and gate, fed blocks of wheel acceleration."""

    def __init__(self, name: str, sample_rate_hz: float, f_min_hz: float = 0.4, f_max_hz: float = 25.0,
                 amplitude_window_s: float = 0.5, amplitude_gate_m_s2: float = 0.02):
        if name not in ESTIMATORS:
            raise ValueError(f"unknown identifier {name!r}; expected one of {sorted(ESTIMATORS)}")
        if not 0.0 < f_min_hz < f_max_hz:
            raise ValueError(f"need 0 < f_min < f_max, got {f_min_hz} and {f_max_hz}")
        est = ESTIMATORS[name]
        self.name = name
        self.sample_rate_hz = float(sample_rate_hz)
        core_fs = sample_rate_hz / est.decimation
        problem = rate_problem(name, sample_rate_hz, f_max_hz)
        if problem:
            raise ValueError(problem)
        self.core_p, self.core_s = est.module.make(core_fs, f_min_hz, f_max_hz)
        wants_low = GUIDE_LOW_SLOTS[est.code] >= 0
        bank_p, bank_s = band_energy.make(sample_rate_hz, f_min_hz, f_max_hz,
                                          weight_low=3.0 if wants_low else None)
        head = [est.code, est.decimation, f_min_hz, f_max_hz, amplitude_gate_m_s2,
                highpass_pole(zero_crossing.DC_BLOCK * f_min_hz, sample_rate_hz)]
        self.common = np.concatenate([np.array(head, dtype=float), bank_p])
        self.disp = np.concatenate([np.zeros(D_BANK), bank_s])
        self.disp[D_F] = np.nan
        self.amp_p, self.amp_s = amplitude.make(sample_rate_hz, amplitude_window_s, f_min_hz)

    @property
    def input_amplitude_m(self) -> float:
        """The input's displacement amplitude as the bank's band at the estimate has it (m)."""
        return float(self.disp[D_INPUT_AMP])

    @property
    def refused_samples(self) -> int:
        return int(self.disp[D_REFUSED])

    def update(self, a_wheel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Estimates for each sample of the block: frequency (Hz), amplitude (m/s^2), valid."""
        xs = np.ascontiguousarray(a_wheel, dtype=np.float64)
        f = np.empty(xs.shape[0])
        a = np.empty(xs.shape[0])
        v = np.empty(xs.shape[0], dtype=np.bool_)
        estimate_block(self.common, self.core_s, self.core_p, self.disp, self.amp_s, self.amp_p, xs, f, a, v)
        return f, a, v
