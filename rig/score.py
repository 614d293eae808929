"""Scoring a stepped-sine session (`rig score`): was the damper in the right state after each step?

The judgement of `rig robustness`, for any session a user ran (`rig sim` or `rig run`): per step of the
session's stepped-sine profile, the settings whose fixed-damping gain of the criterion's output is
within GAIN_TARGET of the lower envelope are right; the session's command is judged from 1 s + 2
periods after the step to its end (right-state fraction, switches), and its own first-harmonic gain
over the step's measuring window is compared with the envelope.

The fixed-damping gains come from the same profile run at fixed minimum and maximum damping, so each
step has the same history before it (on the nonlinear plant a gain depends on the path). By default
they are simulated in lockstep on the session's configured plant — on mock hardware the plant the
emulator runs, on a real rig only a model of it. For a real rig, give sessions recorded at fixed min
and max damping with the same profile instead (`reference_min`, `reference_max`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from daq.channels import CRITERIA
from daq.session import open_session, read_group
from hil.profiles import SteppedSineProfileConfig, make_profile
from viewer.gains import CRITERION_SIGNAL, Step, hann_gain, whole_periods

from .config import Config
from .robustness import (
    GAIN_TARGET,
    RIGHT_TARGET,
    SWITCH_TARGET,
    gain_floor,
    gain_ratio,
    judge_window,
    right_levels,
    right_settings,
    simulate,
)
from .strategies import make_damping


class ScoreError(ValueError):
    """A session (or a reference) that cannot be scored, with why."""


@dataclass(frozen=True)
class StepScore:
    index: int
    frequency_hz: float
    amplitude_m: float
    gain_min: float
    gain_max: float
    gain_session: float
    right_settings: tuple[str, ...]  # "min", "max" or both
    right_fraction: float
    switches: int
    gain_floor: float = 0.0  # the smallest gain the sensors resolve (rig.robustness.gain_floor)

    @property
    def gain_ratio(self) -> float:
        return gain_ratio(self.gain_session, self.gain_min, self.gain_max, self.gain_floor)

    @property
    def passed(self) -> bool:
        return (self.right_fraction >= RIGHT_TARGET and self.switches <= SWITCH_TARGET
                and self.gain_ratio <= GAIN_TARGET)


@dataclass(frozen=True)
class SessionScore:
    path: Path
    criterion: str
    reference: str  # where the fixed-damping gains come from
    steps: list[StepScore]
    unmeasured: int  # steps the session ended before

    @property
    def passed(self) -> bool:
        return all(s.passed for s in self.steps)


@dataclass(frozen=True)
class _Recorded:
    config: Config
    sample_rate_hz: float
    signals: dict[str, np.ndarray]
    control: dict[str, np.ndarray]


def _read(path: Path, session_config) -> _Recorded:
    with open_session(path) as f:
        config = session_config(f, path)
        if not isinstance(config.profile, SteppedSineProfileConfig):
            raise ScoreError(f"{path}: scoring needs a stepped-sine session (--profile stepped); this one's "
                             f"profile is {config.profile.kind!r}, which has no steps to judge")
        fs = float(f.attrs["sample_rate_hz"])
        signals = read_group(f, "signals")
        control = read_group(f, "control") if "control" in f else {}
    if not len(signals.get("time", ())):
        raise ScoreError(f"{path}: the session holds no samples")
    return _Recorded(config, fs, signals, control)


def _session_file(path: Path) -> Path:
    """A session file, or a `rig run` directory holding one."""
    if path.is_dir():
        if (path / "session.h5").is_file():
            return path / "session.h5"
        raise ScoreError(f"{path} is a directory without a session.h5 (give the file, or a rig run --out directory)")
    return path


def _gain(signals: dict[str, np.ndarray], step, fs: float, name: str) -> float:
    t = signals["time"]
    window, _ = whole_periods(Step(step.frequency_hz, step.measure_start_s, step.end_s), fs, 1 << 62)
    # found by time: a real-time file's first row is its first frame, which need not be at 0
    i0 = int(np.searchsorted(t, step.measure_start_s - 0.5 / fs))
    sel = slice(i0, i0 + window.stop - window.start)
    if sel.stop > len(t):
        raise ScoreError(f"the step at {step.frequency_hz:g} Hz is not measured to its end")
    # each window's mean removed: over one whole period a Hann window leaks half of an offset into
    # the first harmonic (a sensor's, or a real-time session's tare), and references and session
    # need not carry the same one
    x, y = signals["x_input"][sel], signals[name][sel]
    return abs(hann_gain(t[sel], x - x.mean(), y - y.mean(), step.frequency_hz))


def _same_profile(session: Config, reference: Config, path: Path) -> None:
    if session.profile != reference.profile:
        raise ScoreError(f"{path}: a reference must run the session's profile (frequencies, amplitudes, "
                         f"settle and measure times); this one's differs")


def _criterion(rec, criterion: str | None) -> str:
    """The criterion to judge by: the one given, else the one the session's commands followed, else
    the configuration's."""
    if criterion is None:
        codes = rec.control.get("criterion")
        in_force = CRITERIA[int(codes[-1])] if codes is not None and len(codes) else "none"
        criterion = in_force if in_force != "none" else rec.config.controller.criterion
    if criterion not in CRITERION_SIGNAL:
        raise ScoreError(f"unknown criterion {criterion!r}; expected one of {sorted(CRITERION_SIGNAL)}")
    return criterion


def _references(rec, measured: list, session_config, reference_min, reference_max):
    """The fixed-min and fixed-max signals each step is judged against, and a line saying where they
    come from: recorded sessions when given (checked to be fixed runs of the session's profile), else
    simulated on the session's configured plant."""
    config = rec.config
    if reference_min is not None:
        refs = {}
        for setting, ref_path in (("min", Path(reference_min)), ("max", Path(reference_max))):
            ref = _read(_session_file(ref_path), session_config)
            _same_profile(config, ref.config, ref_path)
            level = 0.0 if setting == "min" else 1.0
            commands = ref.control.get("damping", np.array([]))
            if len(commands):  # over the steps (a real-time session's taper and stop may differ)
                commands = commands[ref.control["time"] <= measured[-1].end_s]
            if not len(commands) or not np.all(np.abs(commands - level) < 1e-6):
                raise ScoreError(f"{ref_path}: a {setting} reference must be recorded at fixed {setting}imum damping "
                                 f"(rig sim or rig run --damping {setting}); its commands are not all {level:g}")
            refs[setting] = ref.signals
        reference = f"recorded at fixed damping: {reference_min} (min), {reference_max} (max)"
    else:
        # through the session's sensor chain, as its own /signals were: at 0.75 Hz the body's
        # acceleration is a few hundredths of m/s^2 and the chain's offset and step are not nothing
        refs = {setting: simulate(config, make_damping(config, setting), as_measured=True)
                for setting in ("min", "max")}
        reference = "fixed min and max simulated in lockstep on the session's configured plant and sensors"
        if rec.config.session.backend != "mock":
            reference += " (a model of this rig: give recorded references for a real one)"
    return refs, reference


def score_session(path: str | Path, session_config, criterion: str | None = None,
                  reference_min: str | Path | None = None, reference_max: str | Path | None = None
                  ) -> SessionScore:
    """Score every measured step of a stepped-sine session. `session_config(f, path)` reads a file's
    configuration (rig.cli.session_config). `criterion`: default, the one the session's commands
    followed, else the configuration's."""
    path = _session_file(Path(path))
    rec = _read(path, session_config)
    config, fs = rec.config, rec.sample_rate_hz
    criterion = _criterion(rec, criterion)
    if (reference_min is None) != (reference_max is None):
        raise ScoreError("give both reference sessions (fixed min and fixed max) or neither")
    name = CRITERION_SIGNAL[criterion]
    t_end = float(rec.signals["time"][-1]) + 1.0 / fs
    steps = make_profile(config.profile, fs, config.plant.vibrator).steps()
    measured = [s for s in steps if s.end_s <= t_end + 1e-9]
    if not measured:
        raise ScoreError(f"{path}: the session ends before its first step is measured")
    if not rec.control:
        raise ScoreError(f"{path}: the session has no /control group (no command to judge)")
    refs, reference = _references(rec, measured, session_config, reference_min, reference_max)
    t_cmd, u = rec.control["time"], rec.control["damping"]
    out = []
    for k, s in enumerate(measured):
        try:
            g_min = _gain(refs["min"], s, fs, name)
            g_max = _gain(refs["max"], s, fs, name)
            g_session = _gain(rec.signals, s, fs, name)
        except ScoreError as exc:
            raise ScoreError(f"{path}: {exc}") from None
        floor = gain_floor(config.sensors, criterion, s.amplitude_m, int(round((s.end_s - s.measure_start_s) * fs)))
        levels = right_levels(g_min, g_max, floor)
        right = right_settings(g_min, g_max, floor)
        in_window = (t_cmd >= s.start_s + 1.0 + 2.0 / s.frequency_hz) & (t_cmd < s.end_s)
        fraction, switches = judge_window(u[in_window], levels)
        out.append(StepScore(k + 1, s.frequency_hz, s.amplitude_m, g_min, g_max, g_session, right, fraction,
                             switches, floor))
    return SessionScore(path, criterion, reference, out, len(steps) - len(measured))
