"""The sensor chain of the rig as the mock hardware and lockstep see it: noise, offset, ADC resolution.

A real rig never delivers the plant's exact states, so neither does the mock: every channel gets
white noise, a constant offset and the quantisation of its ADC, in that order (the order a
transducer, its conditioner and a converter apply them). The defaults in `configs/mock.toml` are
those of a typical chain (figures and sources there); all zero gives the ideal sensors of a pure
simulation. The accelerations reach the chain as the plant gives them, means over each sample: the
converter's anti-aliasing is in the plant's outputs (see `hil.plant_kernel`).

`SensorChain.draw(n)` draws a block of noise (n, 5) in the order of SENSOR_CHANNELS and
`measure_one` applies it to one value inside a numba loop (the closed loop measures sample by
sample, as the controller must only see what a sensor would); `SensorChain.measure` does a block.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

SENSOR_CHANNELS = ("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input")
N_SENSORS = len(SENSOR_CHANNELS)


@dataclass(frozen=True)
class SensorConfig:
    """The `[sensors]` section: per channel (a_body, a_wheel, defl_susp, defl_tyre, x_input), SI units."""

    noise_std: list[float] = field(default_factory=lambda: [0.0] * N_SENSORS)
    offset: list[float] = field(default_factory=lambda: [0.0] * N_SENSORS)
    # one step of the ADC (0: not quantised)
    resolution: list[float] = field(default_factory=lambda: [0.0] * N_SENSORS)
    seed: int = field(default=0, metadata={"ge": 0})

    def __post_init__(self) -> None:
        for name in ("noise_std", "offset", "resolution"):
            values = getattr(self, name)
            if len(values) != N_SENSORS:
                raise ValueError(f"{name}: needs {N_SENSORS} values ({', '.join(SENSOR_CHANNELS)}), got {len(values)}")
        if any(v < 0 for v in self.noise_std):
            raise ValueError(f"noise_std: must be >= 0, got {self.noise_std}")
        if any(v < 0 for v in self.resolution):
            raise ValueError(f"resolution: must be >= 0, got {self.resolution}")

    @property
    def ideal(self) -> bool:
        return not (any(self.noise_std) or any(self.offset) or any(self.resolution))


@njit(cache=True, inline="always")
def measure_one(value, noise, offset, resolution):
    v = value + noise + offset
    return np.round(v / resolution) * resolution if resolution > 0.0 else v


@njit(cache=True)
def measure_block(true_values, noise, params, out):
    for i in range(true_values.shape[0]):
        for c in range(true_values.shape[1]):
            out[i, c] = measure_one(true_values[i, c], noise[i, c], params[0, c], params[1, c])


class SensorChain:
    """Draws the noise and applies offset and quantisation; one per session (its own random stream)."""

    def __init__(self, config: SensorConfig):
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self._std = np.asarray(config.noise_std, dtype=float)
        # offset and resolution per channel, the layout measure_one's callers index
        self.params = np.array([config.offset, config.resolution], dtype=float)

    def draw(self, n: int) -> np.ndarray:
        """The next n samples of noise, (n, 5)."""
        if not np.any(self._std):
            return np.zeros((n, N_SENSORS))
        noise = self.rng.standard_normal((n, N_SENSORS))
        noise *= self._std  # in place: one (n, 5) array, not two
        return noise

    def measure(self, true_values: np.ndarray) -> np.ndarray:
        """(n, 5) true values in SENSOR_CHANNELS order -> (n, 5) as the sensors read them."""
        true_values = np.ascontiguousarray(true_values, dtype=float)
        out = np.empty_like(true_values)
        measure_block(true_values, self.draw(true_values.shape[0]), self.params, out)
        return out
