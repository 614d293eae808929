"""The identifiers behind one interface: a frequency and amplitude estimate per wheel-acceleration sample.

Each estimator is a numba kernel `step(state, params, x) -> frequency_hz` at its own rate; this
module decimates for the ones that run slower (boxcar average, output held between updates),
refuses samples that are not finite (the last good sample is held in their place and that
estimate is invalid, so no NaN ever reaches an estimator's state), adds the sliding-RMS amplitude
and the validity gate, and offers the same kernel one sample at a time (for the closed loop and
real time) or a block at a time (offline). Nothing here allocates per sample.

Given the body's acceleration too (the closed loop's `estimate_step`) and the plant's masses and
tyre (`Identifier(road=...)`), it reconstructs the road's acceleration from the tyre force, Newton on
the two masses (M a_body + m a_wheel = k_t (h - z_wheel) + c_t (h' - z_wheel'), so h'' = a_wheel +
((M a_body + m a_wheel) / (k_t + s c_t))'': dsp.road_acceleration), for the zero-crossing counters
to time (their channels above zero_crossing.ROAD_BELOW_HZ only while the tyre holds the road, see
CONTACT_S): whatever acts
between the masses (the damper, its friction, its switching) cancels in it, and so does the
suspension's free response. The wheel's acceleration alone (`Identifier.update`, `rig identify` of a
file without the body's channel) is timed as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import amplitude, band_energy, fft_peak, notch, sine_fit, sogi_fll, zero_crossing
from .dsp import ROAD_CORNER_HZ, ROAD_STATE, highpass_pole, road_acceleration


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
# the last finite body acceleration (held in place of one that is not, as the wheel's is), the
# fundamental's acceleration amplitude smoothed for the gate (m/s^2, see GATE_SMOOTH_SHARE); then the
# road's acceleration's reconstruction (dsp.road_acceleration, dsp.ROAD_STATE values), then the bank's
D_LAST_BODY, D_FUNDAMENTAL, D_LIFT_LEFT = range(10, 13)
# D_LIFT_LEFT: samples left until the tyre counts as on the road again (see CONTACT_S)
D_ROAD = 13
D_BANK = D_ROAD + ROAD_STATE
FLUSH_EVERY = 1024
# common parameters: estimator code, decimation, f_min, f_max, amplitude gate, the bank's DC blocker
# pole; then the bank's parameters
C_CODE, C_DECIMATION, C_FMIN, C_FMAX, C_GATE, C_HP = range(6)
# the reconstruction's masses and tyre stiffness (k_t 0: none), its low-passes' smoothing, fs^2,
# the tyre's delay c_t / k_t x fs; the sample period, the square of the bank's DC blocker's corner (Hz^2)
C_M, C_MW, C_KT, C_ROAD_ALPHA, C_ROAD_FS2, C_ROAD_TAU_FS, C_DT, C_HP_CORNER2 = range(6, 14)
# the dynamic tyre force that says the tyre left the road (N, negative of), CONTACT_S in samples
C_LIFT_N, C_CONTACT_N, C_STAY_N = range(14, 17)
C_BANK = 17
# the gate judges the fundamental's amplitude through a one-pole low-pass at this share of the
# estimate's frequency (about two thirds of a period): the band's energy is smoothed over half a
# period only, and at low frequencies the stick/slip harmonics leaking into it add more, so a single
# reading swung by +-17 % at 0.558 Hz (0.018-0.026 m/s^2 for a steady 2 mm input, 0.0246 m/s^2), wider
# than the gate's hysteresis (0.02 to close, 0.025 to open): the gate closed and opened again, two
# switches in a step where the estimate was right within 0.5 %. Through it, 0.0234-0.0249 m/s^2.
# A reading beyond GATE_JUMP of the smoothed one is taken at once: a step's drop is no ripple (after
# 2.2 -> 0.6 Hz at 1 mm, 0.16 to 0.014 m/s^2, the smoothing alone held the gate open 3 s longer, and
# its closing fell into the step's judged window: 2-3 switches in 23 of 26 628 cases)
GATE_SMOOTH_SHARE = 0.25
GATE_JUMP = 1.5
# the road's acceleration is exact only while the tyre touches the road (where it leaves it the force
# is clipped): the zero-crossing counters' channels above zero_crossing.ROAD_BELOW_HZ time it once no
# sample's dynamic tyre force (M a_body + m a_wheel) has reached CONTACT_LIFT_SHARE of the static
# load, (M + m) g, for CONTACT_S, and the wheel's otherwise. Leaving the road reads exactly -1 (both
# masses in free fall); 0.97 leaves room for the accelerometers' offsets (0.3 % of the load at the
# mock's 0.03-0.04 m/s^2) and stays above the deepest unloading on the road near the wheel mode at
# 2 mm (0.91: there the switches' ringing is what the road removes). A second, not a period: the
# flag changes the signal that the upper channels filter, and their crossings across a change are
# off by the two signals' phase difference (15 Hz at 4 mm, lifting only at minimum: -19 % once).
# Once lifted, a force beyond CONTACT_STAY_SHARE keeps it lifted: an input unloading the tyre to about
# 0.97 each cycle would otherwise change the signal every second (14.485 Hz at 2 mm at minimum)
CONTACT_S = 1.0
CONTACT_LIFT_SHARE = 0.97
CONTACT_STAY_SHARE = 0.9
GRAVITY_M_S2 = 9.81  # (standard gravity: the load's scale, not a measurement)


# where each estimator reads the bank's coarse frequency, and (-1: does not) its steeper opinion, by
# estimator code: every one is guided by the same bank, run once here
GUIDE_SLOTS = np.array([zero_crossing.S_GUIDE, sogi_fll.S_GUIDE, notch.S_GUIDE, sine_fit.S_GUIDE,
                        fft_peak.S_GUIDE], dtype=np.int64)
GUIDE_LOW_SLOTS = np.array([zero_crossing.S_GUIDE_LOW, sogi_fll.S_ZC + zero_crossing.S_GUIDE_LOW, -1, -1, -1],
                           dtype=np.int64)
ROAD_SLOTS = np.array([zero_crossing.S_ROAD, sogi_fll.S_ZC + zero_crossing.S_ROAD, -1, -1, -1], dtype=np.int64)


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


@njit(cache=True, inline="always", error_model="numpy")
def _road_acceleration(common, disp, x, a_body):
    """The road's acceleration from the tyre force (dsp.road_acceleration), the previous sample's;
    NaN without the plant's masses and tyre, or before the first finite body acceleration (none is
    measured: `estimate_block`). One that is not finite after that is replaced by the last one that
    was (a NaN here would switch the channels to the wheel for a sample). (The one-pole's
    own derivative, w (x - y), is a continuous-time identity: at 50 Hz and 1 kHz it is 14 % off the
    discrete filter's, which left a fifth of the wheel mode's ringing in the sum.)"""
    kt = common[C_KT]
    if not kt > 0.0:
        return math.nan
    if math.isfinite(a_body):
        disp[D_LAST_BODY] = a_body
    else:
        a_body = disp[D_LAST_BODY]
        if not math.isfinite(a_body):
            return math.nan
    force = common[C_M] * a_body + common[C_MW] * x
    lifted = disp[D_LIFT_LEFT] > 0.0
    if force <= -common[C_LIFT_N] or (lifted and force <= -common[C_STAY_N]):
        disp[D_LIFT_LEFT] = common[C_CONTACT_N]
    elif lifted:
        disp[D_LIFT_LEFT] -= 1.0
    return road_acceleration(disp, D_ROAD, common[C_ROAD_ALPHA], common[C_ROAD_FS2], common[C_ROAD_TAU_FS], kt,
                             force, x)


@njit(cache=True, error_model="numpy")
def estimate_step(common, core_s, core_p, disp, amp_s, amp_p, x, a_body):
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
    code = int(common[C_CODE])
    # (x is the last good sample where this one is not; only the zero-crossing counters read the road)
    road = _road_acceleration(common, disp, x, a_body) if ROAD_SLOTS[code] >= 0 else math.nan
    decimation = common[C_DECIMATION]
    disp[D_SUM] += x
    disp[D_COUNT] += 1.0
    if disp[D_COUNT] >= decimation:
        core_s[GUIDE_SLOTS[code]] = coarse if coarse > 0.0 else 0.0
        if GUIDE_LOW_SLOTS[code] >= 0:
            low = bank[band_energy.S_F_LOW]
            core_s[GUIDE_LOW_SLOTS[code]] = low if low > 0.0 else 0.0
        if ROAD_SLOTS[code] >= 0:
            core_s[ROAD_SLOTS[code]] = road
            core_s[ROAD_SLOTS[code] + zero_crossing.S_ROAD_ALL - zero_crossing.S_ROAD] = (
                1.0 if disp[D_LIFT_LEFT] == 0.0 else 0.0)
        disp[D_F] = _core_step(code, core_s, core_p, disp[D_SUM] / disp[D_COUNT])
        disp[D_SUM] = 0.0
        disp[D_COUNT] = 0.0
    f = disp[D_F]
    fundamental = 0.0  # the acceleration amplitude of the fundamental (m/s^2)
    if coarse > 0.0:
        # the band of the estimate itself (not the strongest: that can be a ringing beside a weak input)
        f_at = f if f > 0.0 else coarse
        # (the DC blocker's loss undone: at 0.5 Hz its 0.2 Hz corner took 7 % of the amplitude)
        reading = math.sqrt(2.0 * max(band_energy.energy_at(bank, common[C_BANK:], f_at), 0.0)
                            * (1.0 + common[C_HP_CORNER2] / (f_at * f_at)))
        w = 2.0 * math.pi * f_at
        held = disp[D_FUNDAMENTAL]
        if held > 0.0 and held / GATE_JUMP <= reading <= held * GATE_JUMP:
            x_pole = GATE_SMOOTH_SHARE * w * common[C_DT]
            disp[D_FUNDAMENTAL] = held + x_pole / (1.0 + x_pole) * (reading - held)  # (1 - e^-x, near)
        else:
            disp[D_FUNDAMENTAL] = reading
        fundamental = disp[D_FUNDAMENTAL]
        disp[D_INPUT_AMP] = fundamental / (w * w)
    amp = amplitude.step(amp_s, amp_p, x)
    # the gate judges the fundamental's amplitude, smoothed by the bank and GATE_SMOOTH_SHARE: the sliding
    # RMS (the paper's amplitude, still returned) holds sensor noise and friction's harmonics and at
    # 0.8 Hz swings across a 0.02 m/s^2 gate within its 0.5 s window
    # (fundamental > 0 also with no gate: a silent input has no frequency to act on)
    valid = finite and common[C_FMIN] <= f <= common[C_FMAX] and fundamental > 0.0 and fundamental >= common[C_GATE]
    return f, amp, valid


@njit(cache=True, error_model="numpy")
def estimate_block(common, core_s, core_p, disp, amp_s, amp_p, xs, f_out, amp_out, valid_out):
    """The wheel's acceleration alone (no body acceleration: no road reconstruction)."""
    for i in range(xs.shape[0]):
        f, a, v = estimate_step(common, core_s, core_p, disp, amp_s, amp_p, xs[i], math.nan)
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
                 amplitude_window_s: float = 0.5, amplitude_gate_m_s2: float = 0.02,
                 road: tuple[float, ...] | None = None):
        """`f_min_hz` .. `f_max_hz`: the range tracked; zero_crossing and sogi_fll span up to about 7
        octaves (16 channels half an octave apart), the others about 9.6 (the bank's 32 bands).
        `road`: the sprung and unsprung masses (kg), the tyre's stiffness (N/m) and optionally its
        damping (N s/m, else 0), for the zero-crossing counters to time the road's acceleration
        reconstructed from the tyre force (given the body acceleration too, see `estimate_step`)
        instead of the wheel's."""
        if name not in ESTIMATORS:
            raise ValueError(f"unknown identifier {name!r}; expected one of {sorted(ESTIMATORS)}")
        if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
            raise ValueError(f"the sample rate must be a positive number of Hz, got {sample_rate_hz!r}")
        if not (math.isfinite(f_max_hz) and 0.0 < f_min_hz < f_max_hz):
            raise ValueError(f"need 0 < f_min < f_max, got {f_min_hz} and {f_max_hz}")
        est = ESTIMATORS[name]
        self.name = name
        self.sample_rate_hz = float(sample_rate_hz)
        core_fs = sample_rate_hz / est.decimation
        problem = rate_problem(name, sample_rate_hz, f_max_hz)
        if problem:
            raise ValueError(problem)
        wants_low = GUIDE_LOW_SLOTS[est.code] >= 0
        try:  # (the estimators' filter sets have fixed room: a range too wide is refused by name)
            self.core_p, self.core_s = est.module.make(core_fs, f_min_hz, f_max_hz)
            bank_p, bank_s = band_energy.make(sample_rate_hz, f_min_hz, f_max_hz,
                                              weight_low=3.0 if wants_low else None)
        except ValueError as exc:
            raise ValueError(f"{name}: the range {f_min_hz:g}-{f_max_hz:g} Hz is too wide "
                             f"({math.log2(f_max_hz / f_min_hz):.1f} octaves; {exc})") from None
        if road is not None and len(road) not in (3, 4):
            raise ValueError(f"road: (sprung kg, unsprung kg, tyre N/m[, tyre N s/m]), got {road!r}")
        mass, wheel_mass, kt, ct = (tuple(road) + (0.0,) * (4 - len(road))) if road is not None else (0.0,) * 4
        dc_corner = zero_crossing.DC_BLOCK * f_min_hz
        head = [est.code, est.decimation, f_min_hz, f_max_hz, amplitude_gate_m_s2,
                highpass_pole(dc_corner, sample_rate_hz), mass, wheel_mass, kt,
                1.0 - math.exp(-2.0 * math.pi * ROAD_CORNER_HZ / sample_rate_hz), sample_rate_hz**2,
                ct / kt * sample_rate_hz if kt > 0.0 else 0.0, 1.0 / sample_rate_hz, dc_corner**2,
                CONTACT_LIFT_SHARE * (mass + wheel_mass) * GRAVITY_M_S2, round(CONTACT_S * sample_rate_hz),
                CONTACT_STAY_SHARE * (mass + wheel_mass) * GRAVITY_M_S2]
        self.common = np.concatenate([np.array(head, dtype=float), bank_p])
        self.disp = np.concatenate([np.zeros(D_BANK), bank_s])
        self.disp[D_F] = np.nan
        self.disp[D_LAST_BODY] = np.nan  # (no body acceleration seen yet)
        self.amp_p, self.amp_s = amplitude.make(sample_rate_hz, amplitude_window_s, f_min_hz)

    def time_the_wheel(self) -> None:
        """Time the wheel's acceleration in every channel, as without the plant's masses: for a
        body acceleration that is not measured (zeros in its place would make a wrong road)."""
        self.common[C_KT] = 0.0

    @property
    def input_amplitude_m(self) -> float:
        """The input's displacement amplitude as the bank's band at the estimate has it (m)."""
        return float(self.disp[D_INPUT_AMP])

    @property
    def refused_samples(self) -> int:
        return int(self.disp[D_REFUSED])

    def update(self, a_wheel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Estimates for each sample of the block: frequency (Hz), amplitude (m/s^2), valid."""
        if a_wheel is None:
            raise TypeError("update: a_wheel is None; expected a 1-D block of samples (m/s^2)")
        xs = np.ascontiguousarray(a_wheel, dtype=np.float64)
        if xs.ndim != 1:
            raise ValueError(f"update: expected a 1-D block of samples, got shape {xs.shape}")
        f = np.empty(xs.shape[0])
        a = np.empty(xs.shape[0])
        v = np.empty(xs.shape[0], dtype=np.bool_)
        estimate_block(self.common, self.core_s, self.core_p, self.disp, self.amp_s, self.amp_p, xs, f, a, v)
        return f, a, v
