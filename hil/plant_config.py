"""Configuration of the simulated quarter-car plant (the `[plant]` section).

Plain dataclasses. Field metadata carries the unit and the allowed range (`gt`, `ge`, `lt`, `le`),
which the configuration loader in `rig` enforces; `__post_init__` checks what a single field cannot
(table shapes and monotonicity) and raises ValueError("<field>: <what was expected>").
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field

import numpy as np


def _strictly_increasing(name: str, values: list[float]) -> None:
    if any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise ValueError(f"{name}: must be strictly increasing, got {values}")


def _non_decreasing(name: str, values: list[float]) -> None:
    if any(b < a for a, b in zip(values, values[1:], strict=False)):
        raise ValueError(f"{name}: must be non-decreasing (a spring or damper never pushes back less), "
                         f"got {values}")


def _zero_at_zero(x_name: str, name: str, xs: list[float], ys: list[float], what: str) -> None:
    if not xs[0] <= 0.0 <= xs[-1]:
        raise ValueError(f"{x_name}: must include zero {what}, got {xs}")
    value = float(np.interp(0.0, xs, ys))
    scale = max(abs(y) for y in ys) or 1.0
    if abs(value) > 1e-9 * scale:
        raise ValueError(f"{name}: must pass through 0 N at zero {what} (got {value:g} N there)")


def slope_at_zero(xs: list[float], ys: list[float]) -> float:
    """Small-signal slope of a table at 0: the mean of the segments on either side of 0."""
    x = np.asarray(xs, dtype=float)
    y = np.asarray(ys, dtype=float)
    i = int(np.searchsorted(x, 0.0))
    if i < len(x) and x[i] == 0.0 and 0 < i < len(x) - 1:
        return float(0.5 * ((y[i + 1] - y[i]) / (x[i + 1] - x[i]) + (y[i] - y[i - 1]) / (x[i] - x[i - 1])))
    i = min(max(i, 1), len(x) - 1)
    return float((y[i] - y[i - 1]) / (x[i] - x[i - 1]))


@dataclass(frozen=True)
class SpringConfig:
    """Main spring: force (N, compression positive) over deflection z_m - z_M (m) from the static
    position. The static preload M g is added by the plant, so the table passes through (0, 0)."""

    deflection_m: list[float] = field(
        default_factory=lambda: [-0.06, 0.0, 0.05], metadata={"unit": "m"})
    force_n: list[float] = field(
        default_factory=lambda: [-1500.0, 0.0, 1250.0], metadata={"unit": "N"})

    def __post_init__(self) -> None:
        if len(self.deflection_m) < 2 or len(self.deflection_m) != len(self.force_n):
            raise ValueError(f"force_n: needs as many values as deflection_m (at least 2), got "
                             f"{len(self.force_n)} and {len(self.deflection_m)}")
        _strictly_increasing("deflection_m", self.deflection_m)
        _non_decreasing("force_n", self.force_n)
        _zero_at_zero("deflection_m", "force_n", self.deflection_m, self.force_n, "deflection")


@dataclass(frozen=True)
class BumpStopConfig:
    """Progressive stops: force = coefficient * penetration^2 beyond each gap."""

    compression_gap_m: float = field(default=0.050, metadata={"unit": "m", "gt": 0.0})
    rebound_gap_m: float = field(default=0.060, metadata={"unit": "m", "gt": 0.0})
    coefficient_n_m2: float = field(default=2.0e8, metadata={"unit": "N/m^2", "ge": 0.0})


@dataclass(frozen=True)
class DamperConfig:
    """Force (N, compression positive) over relative velocity z_m' - z_M' (m/s) at the minimum and
    maximum setting; the command u in [0, 1] blends them after a first-order valve lag.
    Tables may be asymmetric (rebound and compression differ)."""

    velocity_m_s: list[float] = field(
        default_factory=lambda: [-1.5, -0.3, 0.0, 0.3, 1.5], metadata={"unit": "m/s"})
    force_min_n: list[float] = field(
        default_factory=lambda: [-390.0, -150.0, 0.0, 150.0, 390.0], metadata={"unit": "N"})
    force_max_n: list[float] = field(
        default_factory=lambda: [-2730.0, -1050.0, 0.0, 1050.0, 2730.0], metadata={"unit": "N"})
    valve_time_constant_s: float = field(default=0.010, metadata={"unit": "s", "gt": 0.0})

    def __post_init__(self) -> None:
        n = len(self.velocity_m_s)
        for name, table in (("force_min_n", self.force_min_n), ("force_max_n", self.force_max_n)):
            if n < 2 or len(table) != n:
                raise ValueError(f"{name}: needs as many values as velocity_m_s (at least 2), got "
                                 f"{len(table)} and {n}")
        _strictly_increasing("velocity_m_s", self.velocity_m_s)
        for name, table in (("force_min_n", self.force_min_n), ("force_max_n", self.force_max_n)):
            _non_decreasing(name, table)
            _zero_at_zero("velocity_m_s", name, self.velocity_m_s, table, "velocity")
        if any(abs(lo) > abs(hi) for lo, hi in zip(self.force_min_n, self.force_max_n, strict=True)):
            raise ValueError("force_max_n: must be at least as large as force_min_n at every velocity")

    def linear_min_ns_m(self) -> float:
        """Linearised minimum damping coefficient (N s/m)."""
        return slope_at_zero(self.velocity_m_s, self.force_min_n)

    def linear_max_ns_m(self) -> float:
        """Linearised maximum damping coefficient (N s/m)."""
        return slope_at_zero(self.velocity_m_s, self.force_max_n)


@dataclass(frozen=True)
class FrictionConfig:
    """Coulomb plus Stribeck friction in the suspension, on the relative velocity."""

    coulomb_n: float = field(default=70.0, metadata={"unit": "N", "ge": 0.0})
    stribeck_n: float = field(default=30.0, metadata={"unit": "N", "ge": 0.0})
    stribeck_velocity_m_s: float = field(default=0.01, metadata={"unit": "m/s", "gt": 0.0})


@dataclass(frozen=True)
class TyreConfig:
    stiffness_n_m: float = field(default=290_000.0, metadata={"unit": "N/m", "gt": 0.0})
    damping_ns_m: float = field(default=50.0, metadata={"unit": "N s/m", "ge": 0.0})


@dataclass(frozen=True)
class VibratorConfig:
    """Electrohydraulic vibrator as a position servo: second-order lag within its limits."""

    natural_frequency_hz: float = field(default=60.0, metadata={"unit": "Hz", "gt": 0.0})
    damping_ratio: float = field(default=0.7, metadata={"gt": 0.0, "le": 5.0})
    stroke_m: float = field(default=0.05, metadata={"unit": "m", "gt": 0.0})
    velocity_limit_m_s: float = field(default=0.5, metadata={"unit": "m/s", "gt": 0.0})
    acceleration_limit_m_s2: float = field(default=50.0, metadata={"unit": "m/s^2", "gt": 0.0})


@dataclass(frozen=True)
class PlantConfig:
    sprung_mass_kg: float = field(default=365.0, metadata={"unit": "kg", "gt": 0.0})
    unsprung_mass_kg: float = field(default=41.0, metadata={"unit": "kg", "gt": 0.0})
    gravity_m_s2: float = field(default=9.81, metadata={"unit": "m/s^2", "ge": 0.0})
    substeps: int = field(default=1, metadata={"ge": 1, "le": 1000})
    spring: SpringConfig = field(default_factory=SpringConfig)
    bump_stops: BumpStopConfig = field(default_factory=BumpStopConfig)
    damper: DamperConfig = field(default_factory=DamperConfig)
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    tyre: TyreConfig = field(default_factory=TyreConfig)
    vibrator: VibratorConfig = field(default_factory=VibratorConfig)

    def linear_stiffness_n_m(self) -> float:
        """Slope of the spring table at zero deflection (N/m), for the linearised plant."""
        return slope_at_zero(self.spring.deflection_m, self.spring.force_n)


def _steepest(xs, ys) -> float:
    """The table's steepest segment (its largest slope)."""
    return max(abs((ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i])) for i in range(len(xs) - 1))


def _rk4_stable(z: complex) -> bool:
    """Whether classic RK4 keeps a mode of eigenvalue z (times its step) from growing."""
    return abs(1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24) <= 1.0 + 1e-12


def _modes(plant: PlantConfig) -> list[tuple[str, list[complex]]]:
    """The plant's fastest linearised modes, each with its eigenvalues (1/s): the wheel on the tyre
    and the steepest stretch of the spring and damper tables, the body on the suspension, the
    vibrator's servo and the damper's valve."""
    k_s = _steepest(plant.spring.deflection_m, plant.spring.force_n)
    c_s = max(_steepest(plant.damper.velocity_m_s, plant.damper.force_min_n),
              _steepest(plant.damper.velocity_m_s, plant.damper.force_max_n))

    def pair(m: float, k: float, c: float) -> list[complex]:
        root = cmath.sqrt((c / m) ** 2 - 4.0 * k / m)
        return [(-c / m + root) / 2.0, (-c / m - root) / 2.0]

    w = 2.0 * math.pi * plant.vibrator.natural_frequency_hz
    return [(f"the wheel's mode (unsprung mass {plant.unsprung_mass_kg:g} kg on a tyre of "
             f"{plant.tyre.stiffness_n_m:g} N/m and the suspension)",
             pair(plant.unsprung_mass_kg, plant.tyre.stiffness_n_m + k_s, plant.tyre.damping_ns_m + c_s)),
            (f"the body's mode (sprung mass {plant.sprung_mass_kg:g} kg on the suspension)",
             pair(plant.sprung_mass_kg, k_s, c_s)),
            (f"the vibrator's servo ({plant.vibrator.natural_frequency_hz:g} Hz)",
             pair(1.0, w * w, 2.0 * plant.vibrator.damping_ratio * w)),
            (f"the damper's valve (time constant {plant.damper.valve_time_constant_s:g} s)",
             [complex(-1.0 / plant.damper.valve_time_constant_s)])]


def integration_problem(plant: PlantConfig, sample_rate_hz: float) -> str | None:
    """Why the plant's integrator (RK4, plant.substeps steps a sample) would diverge at this sample
    rate, or None. A mode beyond its stability limit grows without bound within a few samples: the
    session's signals become infinite, then NaN (a 0.01 kg wheel on the default tyre, or a 41 kg one
    on a 1e9 N/m tyre, at 1 kHz and one substep)."""
    def stable(eigenvalues: list[complex], substeps: int) -> bool:
        h = 1.0 / (sample_rate_hz * substeps)
        return all(_rk4_stable(h * lam) for lam in eigenvalues)

    for what, eigenvalues in _modes(plant):
        if stable(eigenvalues, plant.substeps):
            continue
        needed = plant.substeps
        while needed < 1000 and not stable(eigenvalues, needed):
            needed = min(1000, needed * 2)
        fix = (f"raise plant.substeps to {needed} or more" if stable(eigenvalues, needed)
               else "no substeps up to 1000 integrate it")
        return (f"{what} is beyond what its integrator (RK4, {plant.substeps} substep(s) a sample at "
                f"{sample_rate_hz:g} Hz) integrates stably: the session would diverge; {fix}, or the "
                f"sample rate")
    return None
