"""The quarter-car plant as an object: packs a PlantConfig into the kernel's arrays and owns the state.

Lockstep and the real-time emulator both call `Plant.step` (and so the same numba kernel).
"""

from __future__ import annotations

import math

import numpy as np

from . import plant_kernel as k
from .plant_config import PlantConfig


def pack_parameters(config: PlantConfig, sample_rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parameter vector and the spring (2, n) and damper (3, n) tables for the kernel."""
    p = np.zeros(k.N_PARAMS)
    p[k.P_M] = config.sprung_mass_kg
    p[k.P_MW] = config.unsprung_mass_kg
    p[k.P_G] = config.gravity_m_s2
    p[k.P_KT] = config.tyre.stiffness_n_m
    p[k.P_CT] = config.tyre.damping_ns_m
    p[k.P_TAU] = config.damper.valve_time_constant_s
    p[k.P_FC] = config.friction.coulomb_n
    p[k.P_FS] = config.friction.stribeck_n
    p[k.P_VS] = config.friction.stribeck_velocity_m_s
    p[k.P_GAP_C] = config.bump_stops.compression_gap_m
    p[k.P_GAP_R] = config.bump_stops.rebound_gap_m
    p[k.P_K_STOP] = config.bump_stops.coefficient_n_m2
    p[k.P_VIB_W] = 2.0 * math.pi * config.vibrator.natural_frequency_hz
    p[k.P_VIB_Z] = config.vibrator.damping_ratio
    p[k.P_VIB_STROKE] = config.vibrator.stroke_m
    p[k.P_VIB_VMAX] = config.vibrator.velocity_limit_m_s
    p[k.P_VIB_AMAX] = config.vibrator.acceleration_limit_m_s2
    p[k.P_DT] = 1.0 / sample_rate_hz
    p[k.P_SUBSTEPS] = config.substeps
    spring = np.array([config.spring.deflection_m, config.spring.force_n], dtype=np.float64)
    damper = np.array([config.damper.velocity_m_s, config.damper.force_min_n, config.damper.force_max_n],
                      dtype=np.float64)
    return p, spring, damper


class Plant:
    """Nonlinear quarter-car on the vibrator, stepped one block of samples at a time."""

    outputs = k.OUTPUTS

    def __init__(self, config: PlantConfig, sample_rate_hz: float, initial_damping: float = 0.0):
        if not sample_rate_hz > 0:
            raise ValueError(f"sample_rate_hz must be > 0, got {sample_rate_hz}")
        self.config = config
        self.sample_rate_hz = float(sample_rate_hz)
        self.params, self.spring, self.damper = pack_parameters(config, sample_rate_hz)
        self.state = k.rest_state(initial_damping)

    def step(self, setpoint_m: np.ndarray, damping_command: np.ndarray,
             out: np.ndarray | None = None) -> np.ndarray:
        """Advance by len(setpoint_m) samples; returns (n, len(outputs)), one row per sample."""
        setpoint_m = np.ascontiguousarray(setpoint_m, dtype=np.float64)
        damping_command = np.ascontiguousarray(
            np.broadcast_to(damping_command, setpoint_m.shape), dtype=np.float64)
        if out is None:
            out = np.empty((setpoint_m.shape[0], k.N_OUT))
        self.state, out = k.plant_step(self.state, self.params, self.spring, self.damper,
                                       setpoint_m, damping_command, out)
        return out

    def column(self, name: str) -> int:
        return k.OUTPUTS.index(name)
