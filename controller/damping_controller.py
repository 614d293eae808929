"""The damping controller: the identifier, its amplitude gate and the switching policy — or a fixed
command — behind one call, used the same way in lockstep, in real time and offline.

    ctrl = DampingController.closed_loop(config, "adaptive", "safety", "zero_crossing", 1000.0,
                                         points, linear_plant)
    d = ctrl.update(t, a_wheel, a_body, defl_susp)   # Decision(u, frequency_hz, amplitude, valid)

Parameters of `update`, one sample at a time:
    t          the sample's time (s) on the sample clock (the board's in real time), for the policy's
               dwell time; never the wall clock
    a_wheel    the measured wheel acceleration (m/s^2): the identifier's and the lock-in's signal
    a_body     the measured body acceleration (m/s^2): with a_wheel and the plant's masses and tyre
               the road's acceleration for the identifier and the lock-in (controller.dsp), and
               skyhook's and groundhook's body velocity
    defl_susp  the measured suspension deflection (m): skyhook and groundhook only
Returns a Decision:
    u             the damping command for the next sample, 0 = minimum .. 1 = maximum
    frequency_hz  the input's frequency as identified; NaN until the identifier has one, and for a
                  fixed command (which runs no identifier)
    amplitude     the wheel acceleration's amplitude (m/s^2, the paper's: sliding RMS x sqrt 2)
    valid         the estimate is usable: finite input, in [f_min, f_max], and the fundamental's
                  amplitude above the gate; an invalid one makes the policy fall back to minimum

State, as `scipy.signal.lfilter` keeps `zi`: everything the controller remembers is in
`ctrl.state`, a tuple of float64 arrays (dispatcher and filter bank, estimator, amplitude, policy,
the input amplitude's lock-in), and its constants in `ctrl.params` (the same five parts'
parameters); the numba kernel `step(state, params, t, a_wheel, a_body, defl_susp) -> (u, f,
amplitude, valid)` is what `update` calls and what the lockstep loop calls inside its own compiled
loop, so both take the same decisions. A lost sample is bridged with `fill(a_wheel, a_body)`: the
identifier and the lock-in count time in samples and need every one, the policy only the real ones.

The policy's amplitude schedule reads the input's displacement amplitude from the tyre force
(`controller.input_amplitude`: the wheel and body accelerations, the masses and the tyre of the
configured plant), and its gate the fundamental of the wheel acceleration (the identifier's bank).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from . import input_amplitude, policy
from .baselines import FixedDamping
from .config import ControllerConfig
from .identifier import D_INPUT_AMP, D_SINCE_FLUSH, Identifier, estimate_step, flush_subnormal
from .switching import SwitchingPoints

BAND_SWITCHING = ("adaptive", "smooth")  # the modes that switch by a criterion's points


class Decision(NamedTuple):
    u: float
    frequency_hz: float
    amplitude: float
    valid: bool


@njit(cache=True, error_model="numpy")
def step(state, params, t, a_wheel, a_body, defl_susp):
    disp, core_s, amp_s, pol_s, in_s = state
    common, core_p, amp_p, pol_p, in_p = params
    f, amp, valid = estimate_step(common, core_s, core_p, disp, amp_s, amp_p, a_wheel, a_body)
    if disp[D_SINCE_FLUSH] == 0.0:  # when the identifier flushed its own (every FLUSH_EVERY samples)
        flush_subnormal(pol_s)
    input_amp = input_amplitude.step(in_s, in_p, f, a_wheel, a_body)
    gate_amp = amp
    if disp[D_INPUT_AMP] > 0.0 and math.isfinite(f):
        # the fundamental's (the bank's band at the estimate, see identifier.estimate_step)
        gate_amp = disp[D_INPUT_AMP] * (2.0 * math.pi * f) ** 2
    u = policy.decide(pol_s, pol_p, t, f, gate_amp, valid, a_body, defl_susp, input_amp,
                      in_s[input_amplitude.S_RAW_LAST])
    return u, f, amp, valid


@njit(cache=True, error_model="numpy")
def fill(state, params, a_wheel, a_body):
    disp, core_s, amp_s, _, in_s = state
    common, core_p, amp_p, _, in_p = params
    f, _, _ = estimate_step(common, core_s, core_p, disp, amp_s, amp_p, a_wheel, a_body)
    input_amplitude.step(in_s, in_p, f, a_wheel, a_body)


@njit(cache=True, error_model="numpy")
def step_block(state, params, t, a_wheel, a_body, defl_susp, u_out, f_out, amp_out, valid_out, log_points_amp_out):
    """`step` over a block; log_points_amp_out: the log of the input amplitude whose points are in
    force after each sample (exp of it is `DampingController.points_amplitude_m`)."""
    for i in range(a_wheel.shape[0]):
        u, f, a, v = step(state, params, t[i], a_wheel[i], a_body[i], defl_susp[i])
        u_out[i] = u
        f_out[i] = f
        amp_out[i] = a
        valid_out[i] = v
        log_points_amp_out[i] = state[3][policy.S_WORK_LOG_AMP]


class DampingController:
    """One session's damping: a closed loop (identifier + gate + policy) or a fixed command."""

    def __init__(self, mode: str, sample_rate_hz: float, *, level: float | None = None,
                 criterion: str | None = None, identifier: Identifier | None = None,
                 points: SwitchingPoints | None = None, pol: tuple[np.ndarray, np.ndarray] | None = None,
                 lock_in: tuple[np.ndarray, np.ndarray] | None = None):
        self.mode = mode
        self.sample_rate_hz = float(sample_rate_hz)
        self.level = level  # a fixed command's u; None for a closed loop
        self.criterion = criterion  # the criterion the points are of (None for a fixed command)
        self.identifier = identifier
        self.points = points
        if identifier is not None:
            pol_p, pol_s = pol
            in_p, in_s = lock_in
            self.state = (identifier.disp, identifier.core_s, identifier.amp_s, pol_s, in_s)
            self.params = (identifier.common, identifier.core_p, identifier.amp_p, pol_p, in_p)

    @classmethod
    def fixed(cls, damping: FixedDamping, sample_rate_hz: float) -> DampingController:
        return cls(damping.mode, sample_rate_hz, level=damping.level)

    @classmethod
    def closed_loop(cls, config: ControllerConfig, mode: str, criterion: str, identifier: str,
                    sample_rate_hz: float, points: SwitchingPoints, linear_plant=None) -> DampingController:
        lp = linear_plant
        idf = Identifier(identifier, sample_rate_hz, config.min_frequency_hz, config.max_frequency_hz,
                         config.amplitude_window_s, config.amplitude_gate_m_s2,
                         road=(lp.M, lp.m, lp.k_m, lp.c_m) if lp is not None else None)
        pol_p, pol_s = policy.make(
            mode, sample_rate_hz, points.points_hz, points.first, config.hysteresis, config.dwell_s,
            config.amplitude_gate_m_s2, config.gate_hysteresis, config.smooth_width,
            [(a, list(pts), first) for a, pts, first in points.schedule] or None,
            config.settled_hysteresis)
        # without the plant's masses and tyre the lock-in reads the wheel's amplitude for the input's
        # (and the identifier times the wheel's acceleration, not the road's)
        lock_in = input_amplitude.make(sample_rate_hz, config.min_frequency_hz, config.max_frequency_hz,
                                       *((lp.M, lp.m, lp.k_m, lp.c_m) if lp is not None else ()))
        return cls(mode, sample_rate_hz, criterion=criterion, identifier=idf, points=points, pol=(pol_p, pol_s),
                   lock_in=lock_in)

    # --- what a session logs of it ---------------------------------------------------------------
    @property
    def is_fixed(self) -> bool:
        return self.identifier is None

    @property
    def criterion_in_force(self) -> str:
        """The criterion the commands follow: band switching's; "none" for fixed, skyhook, groundhook."""
        return self.criterion if self.mode in BAND_SWITCHING else "none"

    @property
    def points_amplitude_m(self) -> float:
        """The input amplitude (m) whose switching points are in force: the schedule's position,
        the policy's last reading of the input amplitude; NaN before it, and without a schedule."""
        return math.nan if self.is_fixed else math.exp(self.state[3][policy.S_WORK_LOG_AMP])

    @property
    def switches(self) -> int:
        return 0 if self.is_fixed else int(self.state[3][policy.S_SWITCHES])

    def describe(self) -> str:
        if self.is_fixed:
            return f"{self.mode} (u = {self.level:g})"
        if self.mode not in BAND_SWITCHING:
            return f"{self.mode} (two-state, velocities from measured signals)"
        return f"{self.mode}, {self.criterion} criterion, identifier {self.identifier.name}, {self.points.describe()}"

    # --- the interface ---------------------------------------------------------------------------
    def update(self, t: float, a_wheel: float, a_body: float, defl_susp: float) -> Decision:
        if self.is_fixed:
            return Decision(self.level, math.nan, math.nan, False)
        return Decision(*step(self.state, self.params, t, a_wheel, a_body, defl_susp))

    def fill(self, a_wheel: float, a_body: float) -> None:
        """A sample the link lost (interpolated by the caller): the identifier and the lock-in step,
        the policy does not."""
        if not self.is_fixed:
            fill(self.state, self.params, a_wheel, a_body)

    def update_block(self, t: np.ndarray, a_wheel: np.ndarray, a_body: np.ndarray, defl_susp: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """`update` over a block of samples at times t (offline): u, frequency, amplitude, valid, and
        the input amplitude whose points are in force (`points_amplitude_m`) after each sample."""
        n = len(a_wheel)
        if self.is_fixed:
            nan = np.full(n, np.nan)
            return np.full(n, self.level), nan, nan.copy(), np.zeros(n, dtype=np.bool_), nan.copy()
        u, f, a, log_pa = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        v = np.empty(n, dtype=np.bool_)

        def c(x):
            return np.ascontiguousarray(x, dtype=np.float64)

        step_block(self.state, self.params, c(t), c(a_wheel), c(a_body), c(defl_susp), u, f, a, v, log_pa)
        return u, f, a, v, np.exp(log_pa)

    def warm_up(self) -> None:
        """Compile the kernels now, on copies of the state (not on a session's first sample)."""
        if not self.is_fixed:
            state = tuple(s.copy() for s in self.state)
            step(state, self.params, 0.0, 0.0, 0.0, 0.0)
            fill(state, self.params, 0.0, 0.0)
