"""Lockstep (offline) sessions: plant and damping stepped together, no wall clock, one session file."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

from controller.damping_controller import DampingController
from daq.channels import CRITERIA, MODES, TRUTH_STATES
from daq.session import SessionWriter
from hil import plant_kernel as pk
from hil.plant import Plant
from hil.profiles import make_profile
from hil.sensors import N_SENSORS, SensorChain

from .closed_loop import PlantLoop
from .config import Config

BLOCK_SAMPLES = 1000
SIGNAL_COLUMNS = ("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input")
SUMMARY_COLUMNS = SIGNAL_COLUMNS + ("tyre_force_n",)


def software_version() -> str:
    try:
        return metadata.version("rig-service")
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass
class RunningStats:
    """Streaming RMS and peak of named columns (constant memory over any session length)."""

    names: tuple[str, ...]
    n: int = 0
    sum_sq: dict[str, float] = field(default_factory=dict)
    sum_: dict[str, float] = field(default_factory=dict)
    peak: dict[str, float] = field(default_factory=dict)

    def add(self, columns: dict[str, np.ndarray]) -> None:
        for name in self.names:
            v = columns[name]
            self.sum_sq[name] = self.sum_sq.get(name, 0.0) + float(np.dot(v, v))
            self.sum_[name] = self.sum_.get(name, 0.0) + float(v.sum())
            self.peak[name] = max(self.peak.get(name, 0.0), float(np.max(np.abs(v))) if len(v) else 0.0)
        self.n += len(columns[self.names[0]])

    def rms(self, name: str) -> float:
        return math.sqrt(self.sum_sq[name] / self.n) if self.n else math.nan

    def std(self, name: str) -> float:
        if not self.n:
            return math.nan
        mean = self.sum_[name] / self.n
        return math.sqrt(max(self.sum_sq[name] / self.n - mean * mean, 0.0))


@dataclass(frozen=True)
class SimSummary:
    path: Path
    duration_s: float
    samples: int
    rms: dict[str, float]
    peak: dict[str, float]
    dynamic_tyre_load_rms_n: float
    lift_off_fraction: float
    bump_stop_fraction: float
    stuck_fraction: float
    setpoint_beyond_vibrator: int  # samples whose set-point asks more stroke or speed than the vibrator has
    mean_command: float  # time average of u
    switches: int  # band switches of the policy (closed loops)
    beyond_from_to_s: tuple[float, float] = (math.nan, math.nan)  # the first and last of those samples (s)


class SessionTally:
    """What a lockstep session's summary counts, block by block: the plant's RMS and peaks, samples
    with the tyre off the ground, on a bump stop, stuck by friction, and set-points beyond the
    vibrator's stroke or speed."""

    def __init__(self, config: Config):
        self.stats = RunningStats(SUMMARY_COLUMNS)
        self.fs = config.session.sample_rate_hz
        self.vibrator = config.plant.vibrator
        self.gaps = (config.plant.bump_stops.compression_gap_m, config.plant.bump_stops.rebound_gap_m)
        self.lifted = self.bumped = self.stuck = self.beyond = 0
        self.beyond_from_to_s = (math.nan, math.nan)
        self.command_sum = 0.0
        self.previous_setpoint = 0.0

    def add(self, cols: dict[str, np.ndarray], setpoint_m: np.ndarray, command: np.ndarray) -> None:
        self.stats.add(cols)
        self.command_sum += float(command.sum())
        gap_c, gap_r = self.gaps
        self.lifted += int(np.count_nonzero(cols["tyre_force_n"] <= 0.0))
        self.bumped += int(np.count_nonzero((cols["defl_susp"] > gap_c) | (cols["defl_susp"] < -gap_r)))
        self.stuck += int(np.count_nonzero(cols["stuck"]))
        speed = np.abs(np.diff(setpoint_m, prepend=self.previous_setpoint)) * self.fs
        too_far = np.abs(setpoint_m) > self.vibrator.stroke_m
        beyond = np.flatnonzero(too_far | (speed > self.vibrator.velocity_limit_m_s))
        self.beyond += int(beyond.size)
        if beyond.size:
            # (the block's first sample: the samples stats has taken in before it)
            first, last = ((self.stats.n - len(setpoint_m) + beyond[[0, -1]]) / self.fs).tolist()
            earlier = self.beyond_from_to_s[0]
            self.beyond_from_to_s = (first if math.isnan(earlier) else earlier, last)
        if len(setpoint_m):
            self.previous_setpoint = float(setpoint_m[-1])

    def summary(self, path: Path, n_total: int, switches: int) -> SimSummary:
        stats = self.stats

        def share(count):
            return count / n_total if n_total else 0.0

        return SimSummary(
            path=path, duration_s=n_total / self.fs, samples=n_total,
            rms={name: stats.rms(name) for name in SIGNAL_COLUMNS},
            peak={name: stats.peak[name] for name in SIGNAL_COLUMNS} if n_total else {},
            dynamic_tyre_load_rms_n=stats.std("tyre_force_n"), lift_off_fraction=share(self.lifted),
            bump_stop_fraction=share(self.bumped), stuck_fraction=share(self.stuck),
            setpoint_beyond_vibrator=self.beyond, mean_command=share(self.command_sum), switches=switches,
            beyond_from_to_s=self.beyond_from_to_s)


def run_lockstep(config: Config, out_path: str | Path, damping: DampingController,
                 progress: Callable[[int, int], None] | None = None) -> SimSummary:
    """Run the configured profile through the plant and the damping controller; write the session.

    `damping` is a fixed command (min, max, passive, fixed:U) or a closed loop (identifier and
    policy: adaptive, smooth, skyhook, groundhook) stepped with the plant sample by sample.
    """
    fs = config.session.sample_rate_hz
    loop = PlantLoop(damping)
    plant = Plant(config.plant, fs, initial_damping=loop.initial_command)
    profile = make_profile(config.profile, fs, config.plant.vibrator)
    duration_s = config.session.duration_s or profile.duration_s
    n_total = int(round(duration_s * fs))
    tally = SessionTally(config)
    codes = {"criterion": CRITERIA.index(damping.criterion_in_force), "mode": MODES.index(damping.mode)}
    out = np.empty((BLOCK_SAMPLES, pk.N_OUT))
    measured = np.empty((BLOCK_SAMPLES, N_SENSORS))
    points_amp = np.empty(BLOCK_SAMPLES)
    sensors = SensorChain(config.sensors)
    with SessionWriter(out_path, mode="lockstep", backend=config.session.backend, sample_rate_hz=fs,
                       config_toml=config.to_toml(), software_version=software_version(),
                       truth_states=TRUTH_STATES, compression="gzip") as writer:
        writer.event(0.0, "info", "lockstep", f"session started: {profile.config.kind} profile, "
                     f"{duration_s:g} s at {fs:g} Hz, damping {damping.describe()}")
        for start in range(0, n_total, BLOCK_SAMPLES):
            n = min(BLOCK_SAMPLES, n_total - start)
            block = profile.generate(start, n)
            t = (start + np.arange(n)) / fs
            rows, meas = out[:n], measured[:n]
            command, freq, amp, valid = loop.run(plant, block.setpoint_m, start / fs, rows, sensors, meas,
                                                 points_amp[:n])
            # (a fixed command runs no identifier: its estimates are NaN and invalid, as in real time)
            writer.append("estimates", time=t, frequency_hz=freq, amplitude=amp, valid=valid,
                          points_amplitude_m=points_amp[:n].copy())
            cols = {name: rows[:, i].copy() for i, name in enumerate(pk.OUTPUTS)}
            # /signals as the sensors read them (as in a real-time session); the plant's own states under /truth
            writer.append("signals", time=t, **{name: meas[:, i].copy() for i, name in enumerate(SIGNAL_COLUMNS)})
            writer.append("truth", frequency_hz=block.frequency_hz, amplitude_m=block.amplitude_m,
                          setpoint_m=block.setpoint_m, **{c.name: cols[c.name] for c in TRUTH_STATES})
            writer.append("control", time=t, damping=command,
                          **{name: np.full(n, code, np.uint8) for name, code in codes.items()})
            tally.add(cols, block.setpoint_m, command)
            if progress is not None:
                progress(start + n, n_total)
        if not np.all(np.isfinite(plant.state)):
            writer.event(n_total / fs, "fault", "plant", "the plant state is not finite: the integration "
                         "diverged (try more plant.substeps)")
            raise FloatingPointError("plant integration diverged; the session file keeps what came before")
        if tally.beyond:
            a, b = tally.beyond_from_to_s
            writer.event(n_total / fs, "warning", "profile", f"{tally.beyond} samples asked more stroke or speed "
                         f"than the vibrator has (between {a:.3f} and {b:.3f} s); it followed within its limits")
        writer.event(n_total / fs, "info", "lockstep", f"session finished: {n_total} samples")
    return tally.summary(Path(out_path), n_total, damping.switches)


