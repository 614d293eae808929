"""The closed-loop robustness matrix (`rig robustness`): is the damper right after every step?

Each case is one lockstep session of two stepped-sine steps (f1 then f2, phase-continuous) that cross
a switching point of the criterion, at one amplitude, on one plant of the spread, with the sensor
chain of the configuration. Two references judge its second step (first-harmonic gains, by
lock-in over the step's measuring window):
- which setting is right: the gain curves' values at f2, fixed minimum and fixed maximum damping in
  steady state (one step at f2 settled for at least REFERENCE_SETTLE_S; shared by every first
  frequency, criterion and identifier): the lower envelope the method switches along;
- what the adaptive gain is compared with: the session branched at the step, its second step run
  again from the adaptive run's state at that instant (plant, sensor noise) at fixed minimum and at
  fixed maximum damping: the better of the fixed settings from the same history. Where the tyre
  leaves the road the response depends on where it came from (13.971 -> 11.713 Hz at 5 mm, comfort:
  the adaptive run, at minimum throughout, had 1.75 x the body gain of a steady fixed-minimum run,
  and exactly that of the branch at minimum).
Fixed sessions of the two steps of their own (as the matrix ran before) carried the first step's
transient into the second: at the body mode it decays slowly at minimum damping, and 1.546 ->
1.157 Hz at 5 mm (comfort) read a fixed-minimum gain of 60.4 after 6 s, against 56.0-56.5 settled
12-40 s (maximum 57.0 either way); the judge took maximum for the only right setting, and an
adaptive run holding minimum at 56.25 was 0 % right.

Per case:
- right state: the fraction of samples, from 1 s + 2 periods after the step to its end, whose
  command is a setting whose gain curve's value of the criterion's output is within GAIN_TARGET of
  the lower envelope min(curve_min, curve_max) (so near an invariant point, where both are, both are
  right);
- switches of the command in that window;
- the estimate's median relative error in that window, and its settling time: the last time after
  the step it was off by more than SETTLE_TOLERANCE (seconds and periods of f2);
- the gain ratio: the adaptive gain over the better branch, min(g_min, g_max).
Frequencies are drawn from a seed (stratified log-uniform over [f_lo, f_hi]), so every run can use a
grid nobody tuned on.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.linear import crossovers_hz
from controller.switching import switching_points
from daq.channels import GROUPS
from hil import plant_kernel as pk
from hil.plant import Plant
from hil.profiles import SteppedSineProfileConfig, make_profile
from hil.sensors import N_SENSORS, SENSOR_CHANNELS, SensorChain, SensorConfig
from viewer.gains import CRITERION_SIGNAL, Step, hann_gain, whole_periods

from .closed_loop import PlantLoop
from .config import Config
from .strategies import linearised, make_damping

RIGHT_TARGET = 0.97
SWITCH_TARGET = 1
GAIN_TARGET = 1.03
# a case that misses the gain target is run again with the better fixed setting taken this long after
# the step (the other one held till then): where friction leaves the plant a transient that outlasts
# the settling time, or several responses, what a run reads in the window depends on when the damping
# changed, and the branch switched at the step itself (what the gain ratio divides by) is one draw of
# it that no causal controller can aim at (seed 19, 1.546 -> 6.1 Hz at 2 mm: fixed minimum reads 0.297
# 6 s after the step and 0.326 from 14 s on, and switched 50-500 ms late 0.297-0.326)
LATE_SWITCH_S = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5)
DETECTION_SIGMAS = 3.0  # a gain is seen when it is this many of its fit's noise (see gain_floor)
SETTLE_TOLERANCE = 0.03
REFERENCE_SETTLE_S = 20.0  # the gain curves' values: 20 s at f2 (1.157 Hz at 5 mm: within 0.5 % of 40 s)
BLOCK = 2000


@dataclass(frozen=True)
class PlantVariant:
    """A plant of the spread: friction and the two masses scaled."""

    friction: float = 1.0
    sprung_mass: float = 1.0
    unsprung_mass: float = 1.0

    @property
    def label(self) -> str:
        return f"friction x{self.friction:g}, M x{self.sprung_mass:g}, m x{self.unsprung_mass:g}"

    def apply(self, config: Config) -> Config:
        pl = config.plant
        fr = dataclasses.replace(pl.friction, coulomb_n=pl.friction.coulomb_n * self.friction,
                                 stribeck_n=pl.friction.stribeck_n * self.friction)
        plant = dataclasses.replace(pl, friction=fr, sprung_mass_kg=pl.sprung_mass_kg * self.sprung_mass,
                                    unsprung_mass_kg=pl.unsprung_mass_kg * self.unsprung_mass)
        return dataclasses.replace(config, plant=plant)


@dataclass(frozen=True)
class Case:
    criterion: str
    f1_hz: float
    f2_hz: float
    amplitude_m: float
    variant: PlantVariant
    identifier: str


@dataclass(frozen=True)
class CaseResult:
    case: Case
    right_fraction: float
    switches: int
    median_error: float
    settle_s: float
    settle_periods: float
    gain_ratio: float
    gain_min: float
    gain_max: float
    gain_adaptive: float
    curve_min: float
    curve_max: float
    gain_floor: float = 0.0  # the smallest gain the sensors resolve (see gain_floor)
    wrong_s: float = math.nan  # time at a wrong setting in the judging window (s)
    last_wrong_s: float = math.nan  # after the step, the end of the last of it (s); NaN if none
    late_gains: tuple[float, ...] = ()  # for a gain miss: the better fixed setting taken LATE_SWITCH_S late
    first_switch_s: float = math.nan  # after the step, the adaptive run's first change of setting (s)

    @property
    def passed(self) -> bool:
        return (self.right_fraction >= RIGHT_TARGET and self.switches <= SWITCH_TARGET
                and self.gain_ratio <= GAIN_TARGET)


def beyond_calibration(switching, amplitudes_m) -> str | None:
    """What to tell of input amplitudes (m) outside those the switching points were calibrated at
    (`switching`: the controller's switching configuration), or None if all are inside or the points
    have no amplitudes: beyond them the nearest set serves, which was not measured there."""
    if not switching.amplitudes_m:
        return None
    lo, hi = min(switching.amplitudes_m), max(switching.amplitudes_m)
    beyond = [a for a in amplitudes_m if not lo * (1 - 1e-9) <= a <= hi * (1 + 1e-9)]
    if not beyond:
        return None
    return (f"{', '.join(f'{1000 * a:g}' for a in beyond)} mm beyond the amplitudes the switching points were "
            f"calibrated at ({1000 * lo:g}-{1000 * hi:g} mm): the nearest set serves there")


def draw_frequencies(n: int, seed: int, f_lo: float = 0.5, f_hi: float = 20.0) -> list[float]:
    """n frequencies, one drawn log-uniformly in each of n equal strata of [f_lo, f_hi]."""
    if n < 2:
        raise ValueError(f"need at least 2 frequencies, got {n}")
    if not 0 < f_lo < f_hi:
        raise ValueError(f"need 0 < f_lo < f_hi, got {f_lo} and {f_hi}")
    rng = np.random.default_rng(seed)
    edges = np.linspace(math.log(f_lo), math.log(f_hi), n + 1)
    return [round(float(math.exp(rng.uniform(a, b))), 3) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def crossing_pairs(frequencies: list[float], points_hz: list[float]) -> list[tuple[float, float]]:
    """Every ordered pair (up and down) with a switching point between its two frequencies."""
    pairs = []
    for f1 in frequencies:
        for f2 in frequencies:
            lo, hi = min(f1, f2), max(f1, f2)
            if f1 != f2 and any(lo < p < hi for p in points_hz):
                pairs.append((f1, f2))
    return pairs


def measure_window_s(f1: float, f2: float, measure_s: float) -> float:
    """At least three whole periods of the slower step: a lock-in over one period of 0.6 Hz still
    carries the body mode's transient and misjudges which fixed setting is better."""
    return max(measure_s, 3.0 / min(f1, f2))


def _stepped(config: Config, frequencies_hz: list[float], amplitude_m: float, settle_s: float, measure_s: float):
    """`config` with a stepped sine of these steps (each measured over at least three periods of the
    slowest) as its whole session."""
    profile = SteppedSineProfileConfig(frequencies_hz=frequencies_hz, amplitude_m=amplitude_m, settle_s=settle_s,
                                       measure_s=measure_window_s(min(frequencies_hz), max(frequencies_hz),
                                                                  measure_s), fade_s=0.5)
    return dataclasses.replace(config, profile=profile, session=dataclasses.replace(config.session, duration_s=0.0))


def _two_step(config: Config, f1: float, f2: float, amplitude_m: float, settle_s: float, measure_s: float):
    return _stepped(config, [f1, f2], amplitude_m, settle_s, measure_s)


@dataclass(frozen=True)
class Branch:
    """The closed loop's state at a sample (the plant's, the sensor noise's): a run started from it
    continues the session from there with another damping."""
    sample: int
    plant_state: np.ndarray
    noise_state: dict


class SessionParts:
    """What one lockstep session in memory is made of: the loop round its damping, the plant, the
    profile, the length (the profile's, or session.duration_s if shorter), the sensor chain, and
    the arrays a run fills (true signals, command, estimate). `simulate` steps one; the batch
    kernel (bench/batch_kernel.py) steps many side by side from the same parts."""

    def __init__(self, config: Config, damping):
        self.fs = fs = config.session.sample_rate_hz
        self.loop = PlantLoop(damping)
        self.plant = Plant(config.plant, fs, initial_damping=self.loop.initial_command)
        self.profile = make_profile(config.profile, fs, config.plant.vibrator)
        n = self.profile.n_samples
        if config.session.duration_s > 0:
            n = min(n, int(round(config.session.duration_s * fs)))
        self.n = n
        self.sensors = SensorChain(config.sensors)
        self.out = np.full((n, pk.N_OUT), np.nan)
        self.u = np.full(n, np.nan)
        self.f_est = np.full(n, np.nan)

    def signals(self, source: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The session's signals by name: the plant's first outputs (or `source`'s columns, the
        sensor chain's readings of them), command, estimate and time."""
        source = self.out if source is None else source
        signals = {name: source[:, i] for i, name in enumerate(pk.OUTPUTS[:5])}
        signals["u"] = self.u
        signals["f_est"] = self.f_est
        signals["time"] = np.arange(self.n) / self.fs
        return signals


def simulate(config: Config, damping, as_measured: bool = False, branch_at: int | None = None,
             start: Branch | None = None) -> dict[str, np.ndarray]:
    """The whole session in memory (see SessionParts): true signals (or with `as_measured` what the
    sensor chain reads, as a session file's /signals), command, estimate. With `branch_at` (a
    sample) the state there is kept as signals["branch"]; with `start` the run begins at that
    branch (the samples before it are NaN)."""
    parts = SessionParts(config, damping)
    plant, sensors, n_total, fs = parts.plant, parts.sensors, parts.n, parts.fs
    measured = np.full((n_total if as_measured else BLOCK, N_SENSORS), np.nan)
    first = 0
    if start is not None:
        plant.state = start.plant_state.copy()
        sensors.rng.bit_generator.state = start.noise_state
        first = start.sample
    # blocks end at the branch, so that the state there is the state after its sample - 1
    edges = sorted({*range(first, n_total, BLOCK), *([branch_at] if branch_at is not None and first < branch_at
                                                     < n_total else []), n_total})
    branch = None
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if a == branch_at:
            branch = Branch(a, plant.state.copy(), sensors.rng.bit_generator.state)
        setpoint = parts.profile.generate(a, b - a).setpoint_m
        meas = measured[a:b] if as_measured else measured[:b - a]
        parts.u[a:b], parts.f_est[a:b], _, _ = parts.loop.run(plant, setpoint, a / fs, parts.out[a:b], sensors, meas)
    signals = parts.signals(measured if as_measured else None)
    if branch is not None:
        signals["branch"] = branch
    return signals


def _step_gain(config: Config, signals: dict[str, np.ndarray], name: str, step: int = 1) -> float:
    """The first-harmonic gain of `name` over the measuring window of the profile's `step` (the second)."""
    fs = config.session.sample_rate_hz
    s = make_profile(config.profile, fs, config.plant.vibrator).steps()[step]
    window, _ = whole_periods(Step(s.frequency_hz, s.measure_start_s, s.end_s), fs, len(signals["time"]))
    return abs(hann_gain(signals["time"][window], signals["x_input"][window], signals[name][window],
                         s.frequency_hz))


def gain_floor(sensors: SensorConfig, criterion: str, amplitude_m: float, n_samples: int) -> float:
    """The smallest gain of the criterion's output the rig's sensors resolve over a measuring window
    of n_samples: DETECTION_SIGMAS x the scale of what the Hann-weighted lock-in (`hann_gain`) reads
    of that channel's noise and ADC step alone (sigma sqrt(3 / n) a quadrature: Hann's noise bandwidth
    is 1.5 bins), over the input amplitude; noise alone reads above it in 1 % of windows (Rayleigh,
    exp(-9 / 2)); 0 with ideal sensors. Below it min and max
    cannot be told apart on the rig: a suspension stuck by friction moves by tens of nanometres, under
    a deflection sensor's 20 um of noise, and the ratio of two such gains judged an adaptive run 12 x
    worse than the envelope."""
    i = SENSOR_CHANNELS.index(CRITERION_SIGNAL[criterion])
    sigma = math.hypot(sensors.noise_std[i], sensors.resolution[i] / math.sqrt(12.0))
    return DETECTION_SIGMAS * sigma * math.sqrt(3.0 / max(n_samples, 1)) / amplitude_m


def right_levels(g_min: float, g_max: float, floor: float = 0.0) -> list[float]:
    """The settings (0 = min, 1 = max) whose fixed-damping gain is within GAIN_TARGET of the lower
    envelope: near an invariant point both are; and both where the envelope is below `floor`
    (`gain_floor`: what the sensors cannot see)."""
    lower = max(min(g_min, g_max), floor)
    return [level for level, g in ((0.0, g_min), (1.0, g_max)) if g <= GAIN_TARGET * lower]


def right_settings(g_min: float, g_max: float, floor: float = 0.0) -> tuple[str, ...]:
    """`right_levels` by name: ("min",), ("max",) or ("min", "max")."""
    return tuple("min" if level == 0.0 else "max" for level in right_levels(g_min, g_max, floor))


def gain_ratio(g: float, g_min: float, g_max: float, floor: float = 0.0) -> float:
    """A gain over the lower envelope, each taken no lower than `floor` (see `gain_floor`)."""
    lower = max(min(g_min, g_max), floor)
    return max(g, floor) / lower if lower > 0 else (1.0 if g == 0 else math.inf)


def _at_right_setting(u: np.ndarray, right_levels: list[float]) -> np.ndarray:
    right = np.zeros(u.shape, dtype=bool)
    for level in right_levels:
        right |= np.abs(u - level) < 0.5
    return right


def judge_window(u: np.ndarray, right_levels: list[float]) -> tuple[float, int]:
    """The commands of a judging window: the fraction at a right setting (0 = min, 1 = max; NaN for
    an empty window) and how often the command changed."""
    if not u.size:
        return math.nan, 0
    return float(np.mean(_at_right_setting(u, right_levels))), int(np.count_nonzero(np.diff(u) != 0))


def why(r: CaseResult) -> str:
    """What a case missed, in words ("" if it passed): how long it was at a wrong setting and until
    when, how many switches and which setting is right there, and for a gain whether the better fixed
    branch from the step sits below its own setting's steady curve while the adaptive run sits at the
    steady envelope (then the response depends on its history)."""
    parts = []
    if not r.right_fraction >= RIGHT_TARGET:
        if r.right_fraction == 0.0:
            parts.append(f"at a wrong setting the whole window ({r.wrong_s:.2f} s, to {r.last_wrong_s:.2f} s after "
                         "the step)")
        else:
            parts.append(f"at a wrong setting {r.wrong_s:.2f} s of the window, the last of it until "
                         f"{r.last_wrong_s:.2f} s after the step")
    if r.switches > SWITCH_TARGET:
        right = right_settings(r.curve_min, r.curve_max, r.gain_floor)
        parts.append(f"{r.switches} switches (at most {SWITCH_TARGET}; "
                     + (f"either setting is right here: within {GAIN_TARGET:g} x of the other)" if len(right) == 2
                        else f"only {right[0]} is right here)"))
    if not r.gain_ratio <= GAIN_TARGET:
        setting, branch, own = (("min", r.gain_min, r.curve_min) if r.gain_min <= r.gain_max
                                else ("max", r.gain_max, r.curve_max))
        text = f"gain {r.gain_ratio:.3f} x the better fixed branch ({setting} from the step, {branch:.3g})"
        if r.gain_floor > branch:
            text += f", taken as the sensors' floor ({r.gain_floor:.3g})"
        steady = gain_ratio(r.gain_adaptive, r.curve_min, r.curve_max, r.gain_floor)
        higher = gain_ratio(own, branch, branch, r.gain_floor)  # the branch's own steady curve over it
        if higher > GAIN_TARGET and steady <= GAIN_TARGET:
            text += (f", whose own steady curve is {higher:.3f} x higher "
                     f"({own:.3g}), and the adaptive run ({r.gain_adaptive:.3g}) is within {GAIN_TARGET:g} x of "
                     "the steady envelope: the response depends on its history")
        if r.late_gains:
            within = sum(gain_ratio(r.gain_adaptive, g, g, r.gain_floor) <= GAIN_TARGET for g in r.late_gains)
            text += (f"; {setting} taken {1000 * LATE_SWITCH_S[0]:.0f}-{1000 * LATE_SWITCH_S[-1]:.0f} ms after the "
                     f"step instead reads {min(r.late_gains):.3g}-{max(r.late_gains):.3g}, in {within} of "
                     f"{len(r.late_gains)} as high as the adaptive run within {GAIN_TARGET:g} x ("
                     + (f"whose first switch came {1000 * r.first_switch_s:.0f} ms after the step)"
                        if math.isfinite(r.first_switch_s) else "which did not switch after the step)"))
        parts.append(text)
    return "; ".join(parts)


def curve_gains(config: Config, f2: float, amplitude_m: float, settle_s: float, measure_s: float
                ) -> dict[str, dict[str, float]]:
    """The gain curves' values at f2 of every criterion's output, at fixed min and max damping: one
    step at f2 settled for max(settle_s, REFERENCE_SETTLE_S), measured over at least three periods."""
    cfg = _stepped(config, [f2], amplitude_m, max(settle_s, REFERENCE_SETTLE_S), measure_s)
    gains = {}
    for setting in ("min", "max"):
        signals = simulate(cfg, make_damping(cfg, setting))
        gains[setting] = {c: _step_gain(cfg, signals, name, step=0) for c, name in CRITERION_SIGNAL.items()}
    return gains


def run_case(config: Config, case: Case, settle_s: float, measure_s: float,
             curves: dict[str, dict[str, float]]) -> CaseResult:
    """`config`: the case's plant already (its variant applied), and the switching points to use;
    `curves`: `curve_gains` at the case's f2 and amplitude. The adaptive run, then its second step again
    from the state at the step at fixed min and max."""
    cfg = _two_step(config, case.f1_hz, case.f2_hz, case.amplitude_m, settle_s, measure_s)
    fs = cfg.session.sample_rate_hz
    step_start = settle_s + measure_window_s(case.f1_hz, case.f2_hz, measure_s)
    i_step = int(round(step_start * fs))
    damping = make_damping(cfg, "adaptive", case.criterion, case.identifier)
    signals = simulate(cfg, damping, branch_at=i_step)
    name = CRITERION_SIGNAL[case.criterion]
    g_min, g_max = (_step_gain(cfg, simulate(cfg, make_damping(cfg, setting), start=signals["branch"]), name)
                    for setting in ("min", "max"))
    g_ad = _step_gain(cfg, signals, name)
    floor = gain_floor(cfg.sensors, case.criterion, case.amplitude_m, int(round(measure_s * fs)))
    c_min, c_max = curves["min"][case.criterion], curves["max"][case.criterion]
    right_states = right_levels(c_min, c_max, floor)
    i0 = int(round((step_start + 1.0 + 2.0 / case.f2_hz) * fs))
    i1 = int(round(2 * step_start * fs))
    judged = signals["u"][i0:i1]
    right, switches = judge_window(judged, right_states)
    wrong = np.nonzero(~_at_right_setting(judged, right_states))[0]
    last_wrong = (i0 + wrong[-1] + 1) / fs - step_start if wrong.size else math.nan
    f_est = signals["f_est"]
    err = np.abs(f_est / case.f2_hz - 1.0)
    after = err[i_step:i1]
    off = np.nonzero(~(after <= SETTLE_TOLERANCE))[0]
    settle = (off[-1] + 1) / fs if off.size else 0.0
    window_err = err[i0:i1]
    ratio = gain_ratio(g_ad, g_min, g_max, floor)
    moved = np.nonzero(signals["u"][i_step:i1] != signals["u"][i_step - 1])[0]
    late = late_switch_gains(cfg, signals["branch"], name, signals["u"][i_step - 1],
                             0.0 if g_min <= g_max else 1.0) if ratio > GAIN_TARGET else ()
    return CaseResult(case, right, switches,
                      float(np.nanmedian(window_err)) if np.any(np.isfinite(window_err)) else math.inf,
                      settle, settle * case.f2_hz, ratio,
                      g_min, g_max, g_ad, c_min, c_max, floor, wrong.size / fs, last_wrong, late,
                      moved[0] / fs if moved.size else math.nan)


def late_switch_gains(cfg: Config, branch: Branch, name: str, before: float, better: float) -> tuple[float, ...]:
    """The second step's gain of `name` with the fixed setting `better` (0 = min, 1 = max) taken each of
    LATE_SWITCH_S after the step, `before` (the adaptive run's setting at the step) held till then;
    () if the two are the same setting (no switch to delay)."""
    if abs(better - before) < 0.5:
        return ()
    fs = cfg.session.sample_rate_hz
    held, taken = ("max" if s >= 0.5 else "min" for s in (before, better))
    gains = []
    for delay in LATE_SWITCH_S:
        at = simulate(cfg, make_damping(cfg, held), start=branch,
                      branch_at=branch.sample + int(round(delay * fs)))["branch"]
        gains.append(_step_gain(cfg, simulate(cfg, make_damping(cfg, taken), start=at), name))
    return tuple(gains)


@dataclass(frozen=True)
class MatrixSpec:
    criteria: tuple[str, ...] = ("safety", "comfort")
    amplitudes_m: tuple[float, ...] = (0.001, 0.002, 0.005)
    n_frequencies: int = 10
    seed: int = 0
    identifier: str = "zero_crossing"
    variants: tuple[PlantVariant, ...] = (PlantVariant(),)
    settle_s: float = 6.0
    measure_s: float = 2.0
    f_lo_hz: float = 0.5
    f_hi_hz: float = 20.0
    calibrate: bool = False  # switch at each plant's measured crossovers, scheduled by amplitude


def _points(config: Config, criterion: str) -> list[float]:
    return crossovers_hz(linearised(config.plant), criterion)


def _curves_task(args):
    config, f2, amp, variant, settle_s, measure_s = args
    return (f2, amp, variant), curve_gains(config, f2, amp, settle_s, measure_s)


def _case_task(args):
    return run_case(*args)


def _calibrated_task(args):
    import tempfile

    from .study import calibrate_schedule, with_schedule

    config, variant, amplitudes = args
    with tempfile.TemporaryDirectory() as tmp:
        schedule, _ = calibrate_schedule(config, Path(tmp), list(amplitudes))
    return variant, with_schedule(config, schedule)


def run_matrix(config: Config, spec: MatrixSpec, jobs: int | None = None,
               progress: Callable[[int, int], None] | None = None) -> tuple[list[float], list[CaseResult]]:
    """Every case of the matrix, worst first; with `jobs` > 1 over that many processes."""
    freqs = draw_frequencies(spec.n_frequencies, spec.seed, spec.f_lo_hz, spec.f_hi_hz)
    for criterion in spec.criteria:
        if criterion not in CRITERION_SIGNAL:
            raise ValueError(f"unknown criterion {criterion!r}; expected one of {sorted(CRITERION_SIGNAL)}")
    plants = {v: v.apply(config) for v in spec.variants}
    jobs = jobs or os.cpu_count() or 1
    results: list[CaseResult] = []
    pool = ProcessPoolExecutor(jobs) if jobs > 1 else None
    try:
        mapper = pool.map if pool else map
        if spec.calibrate:
            for v, cfg in mapper(_calibrated_task, [(cfg, v, spec.amplitudes_m) for v, cfg in plants.items()]):
                plants[v] = cfg
        cases = []
        for criterion in spec.criteria:
            # the pairs cross a point of the linear model or of the points each plant switches at
            # (given or calibrated: any amplitude's set)
            pts = set(_points(config, criterion))
            for cfg in plants.values():
                sp = switching_points(cfg.controller, criterion, linearised(cfg.plant))
                pts.update(sp.points_hz)
                pts.update(f for _, sets, _ in sp.schedule for f in sets)
            for f1, f2 in crossing_pairs(freqs, sorted(pts)):
                for amp in spec.amplitudes_m:
                    for variant in spec.variants:
                        cases.append(Case(criterion, f1, f2, amp, variant, spec.identifier))
        keys = sorted({(c.f2_hz, c.amplitude_m, c.variant) for c in cases}, key=lambda k: (k[0], k[1], k[2].label))
        total = len(keys) + len(cases)
        done = 0
        curves = {}
        for key, g in mapper(_curves_task, [(plants[k[2]], *k, spec.settle_s, spec.measure_s) for k in keys]):
            curves[key] = g
            done += 1
            if progress:
                progress(done, total)
        tasks = [(plants[c.variant], c, spec.settle_s, spec.measure_s, curves[(c.f2_hz, c.amplitude_m, c.variant)])
                 for c in cases]
        for r in mapper(_case_task, tasks):
            results.append(r)
            done += 1
            if progress:
                progress(done, total)
    finally:
        if pool:
            pool.shutdown()
    results.sort(key=lambda r: (r.passed, r.right_fraction, -r.gain_ratio, -r.switches))
    return freqs, results


CSV_HEADER = ("criterion", "identifier", "f1_hz", "f2_hz", "amplitude_m", "plant", "right_fraction", "switches",
              "median_error", "settle_s", "settle_periods", "gain_ratio", "branch_gain_min", "branch_gain_max",
              "gain_adaptive", "passed", "curve_gain_min", "curve_gain_max", "right_setting", "gain_floor", "why")
# (amplitude_m in metres; branch_gain_*: the second step again from the adaptive run's state at the step at
# fixed min / max, what gain_ratio divides by; curve_gain_*: the gain curves at f2, fixed damping settled
# REFERENCE_SETTLE_S, which decide right_setting: min, max or min+max; gain_floor: the smallest gain the
# sensors resolve over the measuring window, below which the gains count as equal; why: what a case missed)


def write_csv(path: Path, results: list[CaseResult]) -> None:
    import csv

    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_HEADER)
        for r in results:
            c = r.case
            w.writerow([c.criterion, c.identifier, f"{c.f1_hz:g}", f"{c.f2_hz:g}", f"{c.amplitude_m:g}",
                        c.variant.label,
                        f"{r.right_fraction:.4f}", r.switches, f"{r.median_error:.4g}", f"{r.settle_s:.3f}",
                        f"{r.settle_periods:.2f}", f"{r.gain_ratio:.4f}", f"{r.gain_min:.5g}", f"{r.gain_max:.5g}",
                        f"{r.gain_adaptive:.5g}", int(r.passed), f"{r.curve_min:.5g}", f"{r.curve_max:.5g}",
                        "+".join(right_settings(r.curve_min, r.curve_max, r.gain_floor)), f"{r.gain_floor:.3g}",
                        why(r)])


def plot_heatmap(path: Path, results: list[CaseResult], criterion: str) -> None:
    """Right-state fraction per pair (rows) and amplitude (columns); failed cells marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rs = [r for r in results if r.case.criterion == criterion]
    if not rs:
        return
    pairs = sorted({(r.case.f1_hz, r.case.f2_hz) for r in rs})
    amps = sorted({r.case.amplitude_m for r in rs})
    grid = np.full((len(pairs), len(amps)), np.nan)
    failed = np.zeros_like(grid, dtype=bool)
    for r in rs:
        i, j = pairs.index((r.case.f1_hz, r.case.f2_hz)), amps.index(r.case.amplitude_m)
        # with several plants per cell, the worst one is drawn
        grid[i, j] = np.nanmin([grid[i, j], r.right_fraction])
        failed[i, j] |= not r.passed
    fig, ax = plt.subplots(figsize=(2.2 + 1.1 * len(amps), 1.5 + 0.16 * len(pairs)))
    im = ax.imshow(grid, aspect="auto", cmap="RdYlGn", vmin=0.5, vmax=1.0)
    for i, j in zip(*np.nonzero(failed), strict=True):
        ax.text(j, i, "x", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(amps)), [f"{a * 1000:g} mm" for a in amps])
    ax.set_yticks(range(len(pairs)), [f"{a:g} -> {b:g} Hz" for a, b in pairs], fontsize=6)
    ax.set_title(f"{criterion}: right damping state after the step (x: a target missed)", fontsize=9)
    fig.colorbar(im, ax=ax, label="fraction of the settled window")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def describe_sensors(sensors: SensorConfig) -> str:
    """'sensor noise (RMS) a_body 5.5 mm/s^2, ..., defl_susp 20 um, ...': each channel by name, in
    the unit its size reads in."""
    if sensors.ideal:
        return "ideal sensors"
    si_unit = {c.name: c.unit for c in GROUPS["signals"]}  # the session file's units of the channels
    shown = {"m/s^2": (1e3, "mm/s^2"), "m": (1e6, "um")}
    parts = []
    for name, v in zip(SENSOR_CHANNELS, sensors.noise_std, strict=True):
        scale, unit = shown[si_unit[name]]
        parts.append(f"{name} {v * scale:g} {unit}")
    return "sensor noise (RMS) " + ", ".join(parts)
