"""Kinematic input profiles: set-points for the vibrator (the plant sees the vibrator's actual motion).

Each profile kind has a config dataclass (the `[profile]` section, chosen by its `kind` key) and a
generator that is a pure function of the sample index: `generate(start, n)` gives the set-point and
the truth (frequency and amplitude as generated) for samples start .. start+n-1. The same call serves
lockstep and real time, and any block can be regenerated exactly (deterministic for a seed).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .plant_config import VibratorConfig

# Sine amplitudes are kept this far inside the vibrator's stroke, velocity and acceleration limits.
VIBRATOR_MARGIN = 0.9


def vibrator_amplitude_limit_m(frequency_hz: np.ndarray | float, vibrator: VibratorConfig) -> np.ndarray:
    """Largest sine amplitude (m) the vibrator can follow at a frequency, with VIBRATOR_MARGIN."""
    w = 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)
    with np.errstate(divide="ignore"):
        limit = np.minimum.reduce([
            np.full_like(w, vibrator.stroke_m),
            vibrator.velocity_limit_m_s / w,
            vibrator.acceleration_limit_m_s2 / w**2,
        ])
    return VIBRATOR_MARGIN * limit


def _check_schedule(times: list[float], name: str, values: list[float]) -> None:
    if len(times) < 2 or len(values) != len(times):
        raise ValueError(f"{name}: needs one value per entry of times_s (at least 2), got {len(values)} "
                         f"for {len(times)}")
    if any(b <= a for a, b in zip(times, times[1:], strict=False)) or times[0] != 0.0:
        raise ValueError(f"times_s: must start at 0 and be strictly increasing, got {times}")


# --- configurations -----------------------------------------------------------------------------

@dataclass(frozen=True)
class SineProfileConfig:
    """Sine with piecewise frequency and amplitude schedules (the paper's fig. 6 style sweep)."""

    kind: Literal["sine"] = "sine"
    times_s: list[float] = field(default_factory=lambda: [0.0, 40.0], metadata={"unit": "s"})
    frequencies_hz: list[float] = field(default_factory=lambda: [0.5, 20.0], metadata={"unit": "Hz"})
    amplitudes_m: list[float] = field(default_factory=lambda: [0.005, 0.002], metadata={"unit": "m"})
    interpolation: Literal["linear", "log"] = "log"
    limit_to_vibrator: bool = True
    fade_s: float = field(default=1.0, metadata={"unit": "s", "ge": 0.0})

    def __post_init__(self) -> None:
        _check_schedule(self.times_s, "frequencies_hz", self.frequencies_hz)
        _check_schedule(self.times_s, "amplitudes_m", self.amplitudes_m)
        if any(not 0.0 < f <= 200.0 for f in self.frequencies_hz):
            raise ValueError(f"frequencies_hz: each must be in (0, 200] Hz, got {self.frequencies_hz}")
        if any(not 0.0 <= a <= 0.5 for a in self.amplitudes_m):
            raise ValueError(f"amplitudes_m: each must be in [0, 0.5] m, got {self.amplitudes_m}")

    @property
    def duration_s(self) -> float:
        return self.times_s[-1]


@dataclass(frozen=True)
class SteppedSineProfileConfig:
    """Stepped sine for gain curves: each step settles, then is measured (lock-in over whole periods)."""

    kind: Literal["stepped_sine"] = "stepped_sine"
    frequencies_hz: list[float] = field(
        default_factory=lambda: [0.7, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0, 12.0, 14.0, 18.0], metadata={"unit": "Hz"})
    amplitude_m: float = field(default=0.001, metadata={"unit": "m", "gt": 0.0, "le": 0.5})
    settle_s: float = field(default=8.0, metadata={"unit": "s", "ge": 0.0})
    measure_s: float = field(default=2.0, metadata={"unit": "s", "gt": 0.0})
    limit_to_vibrator: bool = True
    fade_s: float = field(default=1.0, metadata={"unit": "s", "ge": 0.0})

    def __post_init__(self) -> None:
        if not self.frequencies_hz:
            raise ValueError("frequencies_hz: needs at least one frequency")
        if any(not 0.0 < f <= 200.0 for f in self.frequencies_hz):
            raise ValueError(f"frequencies_hz: each must be in (0, 200] Hz, got {self.frequencies_hz}")
        short = [f for f in self.frequencies_hz if self.measure_s * f < 1.0]
        if short:
            raise ValueError(f"measure_s: must hold at least one whole period at every step; "
                             f"{self.measure_s} s is too short for {short} Hz")

    @property
    def step_s(self) -> float:
        return self.settle_s + self.measure_s

    @property
    def duration_s(self) -> float:
        return len(self.frequencies_hz) * self.step_s


@dataclass(frozen=True)
class ChirpProfileConfig:
    """Logarithmic chirp from start_hz to stop_hz over duration_s."""

    kind: Literal["chirp"] = "chirp"
    start_hz: float = field(default=0.5, metadata={"unit": "Hz", "gt": 0.0, "le": 200.0})
    stop_hz: float = field(default=20.0, metadata={"unit": "Hz", "gt": 0.0, "le": 200.0})
    duration_s: float = field(default=120.0, metadata={"unit": "s", "gt": 0.0})
    amplitude_m: float = field(default=0.005, metadata={"unit": "m", "gt": 0.0, "le": 0.5})
    limit_to_vibrator: bool = True
    fade_s: float = field(default=1.0, metadata={"unit": "s", "ge": 0.0})

    def __post_init__(self) -> None:
        if self.stop_hz == self.start_hz:
            raise ValueError("stop_hz: must differ from start_hz (use kind = \"sine\" for a constant one)")


@dataclass(frozen=True)
class MultisineProfileConfig:
    """Polyharmonic input: a sum of sines (frequencies, amplitudes, phases in degrees)."""

    kind: Literal["multisine"] = "multisine"
    frequencies_hz: list[float] = field(default_factory=lambda: [1.2, 4.0, 11.0], metadata={"unit": "Hz"})
    amplitudes_m: list[float] = field(default_factory=lambda: [0.004, 0.0015, 0.0005], metadata={"unit": "m"})
    phases_deg: list[float] = field(default_factory=lambda: [0.0, 60.0, 120.0], metadata={"unit": "deg"})
    duration_s: float = field(default=60.0, metadata={"unit": "s", "gt": 0.0})
    fade_s: float = field(default=1.0, metadata={"unit": "s", "ge": 0.0})

    def __post_init__(self) -> None:
        n = len(self.frequencies_hz)
        if n == 0:
            raise ValueError("frequencies_hz: needs at least one frequency")
        for name in ("amplitudes_m", "phases_deg"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: needs one value per frequency ({n}), got {len(getattr(self, name))}")
        if any(not 0.0 < f <= 200.0 for f in self.frequencies_hz):
            raise ValueError(f"frequencies_hz: each must be in (0, 200] Hz, got {self.frequencies_hz}")
        if any(not 0.0 <= a <= 0.5 for a in self.amplitudes_m):
            raise ValueError(f"amplitudes_m: each must be in [0, 0.5] m, got {self.amplitudes_m}")


ROAD_CLASSES = "ABCDEFGH"


@dataclass(frozen=True)
class RoadProfileConfig:
    """ISO 8608 random road driven at constant speed: G_d(n) = G_d(n0) (n / n0)^-2, n0 = 0.1 cycles/m,
    class mean G_d(n0) = 16e-6 * 4^k m^3 for classes A, B, C, ...; seen at speed v as a time signal
    with G_h(f) = G_d(f / v) / v, band-limited to [min_frequency_hz, max_frequency_hz]."""

    kind: Literal["road"] = "road"
    road_class: Literal["A", "B", "C", "D", "E", "F", "G", "H"] = "B"
    speed_m_s: float = field(default=20.0, metadata={"unit": "m/s", "gt": 0.0, "le": 100.0})
    seed: int = field(default=1, metadata={"ge": 0})
    duration_s: float = field(default=60.0, metadata={"unit": "s", "gt": 0.0, "le": 36000.0})
    min_frequency_hz: float = field(default=0.5, metadata={"unit": "Hz", "gt": 0.0})
    max_frequency_hz: float = field(default=30.0, metadata={"unit": "Hz", "gt": 0.0})
    fade_s: float = field(default=1.0, metadata={"unit": "s", "ge": 0.0})

    def __post_init__(self) -> None:
        if self.max_frequency_hz <= self.min_frequency_hz:
            raise ValueError("max_frequency_hz: must be above min_frequency_hz")

    @property
    def reference_psd_m3(self) -> float:
        return 16e-6 * 4.0 ** ROAD_CLASSES.index(self.road_class)


ProfileConfig = (SineProfileConfig | SteppedSineProfileConfig | ChirpProfileConfig | RoadProfileConfig
                 | MultisineProfileConfig)

# The `kind` key of a [profile] section picks its config class.
PROFILE_KINDS: dict[str, type] = {
    "sine": SineProfileConfig,
    "stepped_sine": SteppedSineProfileConfig,
    "chirp": ChirpProfileConfig,
    "road": RoadProfileConfig,
    "multisine": MultisineProfileConfig,
}


# --- generators ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class ProfileBlock:
    setpoint_m: np.ndarray
    frequency_hz: np.ndarray  # NaN where the input has no single frequency (random road)
    amplitude_m: np.ndarray


@dataclass(frozen=True)
class SineStep:
    """One step of a stepped sine: what to demodulate and where."""

    frequency_hz: float
    amplitude_m: float
    start_s: float
    measure_start_s: float
    end_s: float


class Profile:
    """Base: maps sample indices to set-points. Subclasses implement `_at(t)` for any t >= 0.

    The input fades in over `fade_s` from t = 0 and, after the nominal duration, fades out over
    another `fade_s` (raised cosines: no step in position or velocity, and no step of a stepped
    sine is shortened); after that the set-point is zero.
    """

    def __init__(self, config, sample_rate_hz: float, vibrator: VibratorConfig):
        self.config = config
        self.sample_rate_hz = float(sample_rate_hz)
        self.vibrator = vibrator
        self.nominal_s = float(config.duration_s)
        self.duration_s = self.nominal_s + float(config.fade_s)

    @property
    def n_samples(self) -> int:
        return int(round(self.duration_s * self.sample_rate_hz))

    def generate(self, start: int, n: int) -> ProfileBlock:
        """Samples start .. start+n-1 (sample k is at t = k / fs)."""
        t = (start + np.arange(n)) / self.sample_rate_hz
        x, f, a = self._at(t)
        w = self._fade(t)
        after = t >= self.duration_s
        return ProfileBlock(np.where(after, 0.0, x * w), np.where(after, np.nan, f),
                            np.where(after, 0.0, a * w))

    def _fade(self, t: np.ndarray) -> np.ndarray:
        fade = float(self.config.fade_s)
        if fade <= 0.0:
            return np.ones_like(t)
        rise = np.clip(t / fade, 0.0, 1.0)
        fall = np.clip((self.duration_s - t) / fade, 0.0, 1.0)
        return (0.5 - 0.5 * np.cos(np.pi * rise)) * (0.5 - 0.5 * np.cos(np.pi * fall))

    def _limit(self, amplitude: np.ndarray, frequency: np.ndarray) -> np.ndarray:
        if getattr(self.config, "limit_to_vibrator", False):
            return np.minimum(amplitude, vibrator_amplitude_limit_m(frequency, self.vibrator))
        return amplitude

    def _at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError


class SineProfile(Profile):
    def __init__(self, config: SineProfileConfig, sample_rate_hz: float, vibrator: VibratorConfig):
        super().__init__(config, sample_rate_hz, vibrator)
        self._times = np.asarray(config.times_s, dtype=float)
        self._freqs = np.asarray(config.frequencies_hz, dtype=float)
        self._amps = np.asarray(config.amplitudes_m, dtype=float)
        f0, f1, T = self._freqs[:-1], self._freqs[1:], np.diff(self._times)
        self._phase0 = np.concatenate([[0.0], np.cumsum(self._segment_phase(f0, f1, T, T))])

    def _segment_phase(self, f0, f1, T, tau):
        """Phase (rad) accumulated tau seconds into a segment (exact integral of the frequency)."""
        if self.config.interpolation == "log":
            ratio = np.log(f1 / f0)
            flat = np.abs(ratio) < 1e-12
            safe = np.where(flat, 1.0, ratio)
            return 2.0 * np.pi * np.where(flat, f0 * tau, f0 * T / safe * np.expm1(safe * tau / T))
        return 2.0 * np.pi * (f0 * tau + (f1 - f0) * tau**2 / (2.0 * T))

    def _at(self, t):
        end = self._times[-1]
        tc = np.clip(t, 0.0, end)
        i = np.clip(np.searchsorted(self._times, tc, side="right") - 1, 0, len(self._times) - 2)
        tau = tc - self._times[i]
        T = self._times[i + 1] - self._times[i]
        f0, f1 = self._freqs[i], self._freqs[i + 1]
        if self.config.interpolation == "log":
            freq = f0 * (f1 / f0) ** (tau / T)
        else:
            freq = f0 + (f1 - f0) * tau / T
        # beyond the schedule (the fade-out) the last frequency is held
        phase = self._phase0[i] + self._segment_phase(f0, f1, T, tau) \
            + 2.0 * np.pi * self._freqs[-1] * np.maximum(t - end, 0.0)
        amp = self._limit(np.interp(tc, self._times, self._amps), freq)
        return amp * np.sin(phase), freq, amp

class SteppedSineProfile(Profile):
    def __init__(self, config: SteppedSineProfileConfig, sample_rate_hz: float, vibrator: VibratorConfig):
        super().__init__(config, sample_rate_hz, vibrator)
        self._freqs = np.asarray(config.frequencies_hz, dtype=float)
        self._amps = self._limit(np.full_like(self._freqs, config.amplitude_m), self._freqs)
        # phase is continuous across steps: no jump in position at a step change
        self._phase0 = np.concatenate([[0.0], np.cumsum(2.0 * np.pi * self._freqs * config.step_s)])

    def steps(self) -> list[SineStep]:
        step = self.config.step_s
        return [SineStep(float(f), float(a), k * step, k * step + self.config.settle_s, (k + 1) * step)
                for k, (f, a) in enumerate(zip(self._freqs, self._amps, strict=True))]

    def _at(self, t):
        k = np.clip((t // self.config.step_s).astype(int), 0, len(self._freqs) - 1)
        tau = t - k * self.config.step_s
        freq = self._freqs[k]
        amp = self._amps[k]
        return amp * np.sin(self._phase0[k] + 2.0 * np.pi * freq * tau), freq, amp


class ChirpProfile(Profile):
    def _at(self, t):
        c = self.config
        tc = np.clip(t, 0.0, c.duration_s)
        ratio = math.log(c.stop_hz / c.start_hz)
        freq = c.start_hz * np.exp(ratio * tc / c.duration_s)
        phase = 2.0 * np.pi * c.start_hz * c.duration_s / ratio * np.expm1(ratio * tc / c.duration_s) \
            + 2.0 * np.pi * c.stop_hz * np.maximum(t - c.duration_s, 0.0)  # held during the fade-out
        amp = self._limit(np.full_like(tc, c.amplitude_m), freq)
        return amp * np.sin(phase), freq, amp


@functools.lru_cache(maxsize=8)
def _road(config: RoadProfileConfig, sample_rate_hz: float, n: int) -> np.ndarray:
    """The road's displacement (m), n samples: synthesised once per process for each road (a
    campaign's tasks drive the same road under many plants; its synthesis was a fifth of a 10 s
    session's task). Read-only: the profiles share it."""
    df = sample_rate_hz / n
    f = np.fft.rfftfreq(n, 1.0 / sample_rate_hz)
    n0 = 0.1
    v = config.speed_m_s
    band = (f >= config.min_frequency_hz) & (f <= config.max_frequency_hz)
    psd = np.zeros_like(f)
    psd[band] = config.reference_psd_m3 * (f[band] / (v * n0)) ** -2.0 / v  # G_h(f), m^2/Hz
    rng = np.random.default_rng(config.seed)
    amp = np.sqrt(2.0 * psd * df)  # one cosine per bin carries variance G_h df
    spectrum = amp * np.exp(1j * rng.uniform(0.0, 2.0 * np.pi, f.shape)) * (n / 2.0)
    x = np.fft.irfft(spectrum, n)
    x.flags.writeable = False
    return x


class RoadProfile(Profile):
    """The whole road is synthesised once (inverse FFT with random phases), then sliced."""

    def __init__(self, config: RoadProfileConfig, sample_rate_hz: float, vibrator: VibratorConfig):
        super().__init__(config, sample_rate_hz, vibrator)
        self._x = _road(config, self.sample_rate_hz, self.n_samples)
        self.rms_m = float(np.sqrt(np.mean(self._x**2)))

    def _at(self, t):
        k = np.clip(np.round(t * self.sample_rate_hz).astype(int), 0, len(self._x) - 1)
        return self._x[k], np.full(t.shape, np.nan), np.full(t.shape, self.rms_m * math.sqrt(2.0))


class MultisineProfile(Profile):
    """Truth: the frequency of the largest component (the dominant one) and the sum of amplitudes."""

    def _at(self, t):
        c = self.config
        x = np.zeros_like(t)
        for f, a, ph in zip(c.frequencies_hz, c.amplitudes_m, c.phases_deg, strict=True):
            x += a * np.sin(2.0 * np.pi * f * t + np.radians(ph))
        dominant = c.frequencies_hz[int(np.argmax(c.amplitudes_m))]
        return x, np.full(t.shape, dominant), np.full(t.shape, float(sum(c.amplitudes_m)))


def make_profile(config: ProfileConfig, sample_rate_hz: float, vibrator: VibratorConfig) -> Profile:
    classes = {
        SineProfileConfig: SineProfile,
        SteppedSineProfileConfig: SteppedSineProfile,
        ChirpProfileConfig: ChirpProfile,
        RoadProfileConfig: RoadProfile,
        MultisineProfileConfig: MultisineProfile,
    }
    return classes[type(config)](config, sample_rate_hz, vibrator)
