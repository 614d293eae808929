"""The closed loop in lockstep: plant, identifier and policy stepped sample by sample in one numba loop.

The command decided on sample i's measurements is held over sample i + 1 (one sample of latency,
as in real time). Only measured signals reach the controller, through the sensor chain (noise,
offset, ADC step: `hil.sensors`): the wheel acceleration for the identifier, and for skyhook /
groundhook the body acceleration and the suspension deflection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from controller import policy
from controller.config import ControllerConfig
from controller.identifier import D_INPUT_AMP, FLUSH_EVERY, Identifier, estimate_step, flush_subnormal
from controller.linear import crossovers_hz, switching_table, wheel_transmissibility
from hil import plant_kernel as pk
from hil.sensors import N_SENSORS, SensorChain, SensorConfig, measure_one


# not cached: it calls kernels of other modules, whose changes numba's cache would not see
@njit(error_model="numpy")
def run_closed_loop(plant_state, pp, spring, damper, setpoint, t0, fs, command,
                    common, core_s, core_p, disp, amp_s, amp_p, pol_s, pol_p,
                    noise, sensor_p, out, measured, u_out, f_out, amp_out, valid_out):
    """`command` (length 1) carries the command between calls: the one for the next sample.
    `measured` (n, 5) receives what the sensors read (the plant's first five outputs through the
    chain), and only that reaches the identifier and the policy."""
    for i in range(setpoint.shape[0]):
        u_out[i] = command[0]
        pk.plant_step(plant_state, pp, spring, damper, setpoint[i:i + 1], command, out[i:i + 1])
        for c in range(N_SENSORS):
            measured[i, c] = measure_one(out[i, c], noise[i, c], sensor_p[0, c], sensor_p[1, c])
        f, a, v = estimate_step(common, core_s, core_p, disp, amp_s, amp_p, measured[i, pk.O_A_WHEEL])
        f_out[i] = f
        amp_out[i] = a
        valid_out[i] = v
        t = t0 + i / fs
        if i % FLUSH_EVERY == 0:
            flush_subnormal(pol_s)
        command[0] = policy.decide(pol_s, pol_p, t, f, a, v, measured[i, pk.O_A_BODY],
                                   measured[i, pk.O_DEFL_SUSP], disp[D_INPUT_AMP])


@dataclass(frozen=True)
class SwitchingPoints:
    points_hz: list[float]
    first: str  # "min" or "max": the setting below the first point
    source: str  # "computed", "config" or "calibrated"
    # by input amplitude: (amplitude m, points Hz, first setting); points_hz / first are then the
    # set of the middle amplitude, for display
    schedule: tuple[tuple[float, tuple[float, ...], str], ...] = ()


def computed_points(linear_plant, criterion: str) -> SwitchingPoints:
    """The linearised plant's min/max crossovers and the setting below the first."""
    table = switching_table(linear_plant, criterion)
    return SwitchingPoints(crossovers_hz(linear_plant, criterion), table[0]["setting"], "computed")


def scheduled_points(schedule, source: str) -> SwitchingPoints:
    middle = schedule[len(schedule) // 2]
    return SwitchingPoints(list(middle[1]), middle[2], source, tuple(schedule))


def switching_points(controller: ControllerConfig, criterion: str, linear_plant) -> SwitchingPoints:
    """The points the policy switches at, for a criterion, from where the configuration says."""
    sw = controller.switching
    if sw.source == "config" and sw.amplitudes_m:
        sets = getattr(sw, f"{criterion}_by_amplitude_hz")
        firsts = getattr(sw, f"{criterion}_first_by_amplitude")
        schedule = tuple((a, tuple(pts), first) for a, pts, first in zip(sw.amplitudes_m, sets, firsts, strict=True))
        return scheduled_points(schedule, "config")
    if sw.source == "config":
        return SwitchingPoints(list(getattr(sw, f"{criterion}_hz")), getattr(sw, f"{criterion}_first"), "config")
    return computed_points(linear_plant, criterion)


class ClosedLoopController:
    """Identifier and policy for one lockstep run, with the state they carry between blocks."""

    def __init__(self, controller: ControllerConfig, mode: str, criterion: str, identifier: str,
                 sample_rate_hz: float, points: SwitchingPoints, linear_plant=None):
        self.mode = mode
        self.criterion = criterion
        self.points = points
        self.identifier = Identifier(identifier, sample_rate_hz, controller.min_frequency_hz,
                                     controller.max_frequency_hz, controller.amplitude_window_s,
                                     controller.amplitude_gate_m_s2)
        self.pol_p, self.pol_s = policy.make(
            mode, sample_rate_hz, points.points_hz, points.first, controller.hysteresis, controller.dwell_s,
            controller.amplitude_gate_m_s2, controller.gate_hysteresis, controller.smooth_width,
            [(a, list(pts), first) for a, pts, first in points.schedule] or None,
            wheel_transmissibility(linear_plant, n=policy.T_N) if linear_plant is not None else None)
        self.command = np.zeros(1)
        self.sample_rate_hz = sample_rate_hz

    @property
    def switches(self) -> int:
        return int(self.pol_s[policy.S_SWITCHES])

    def run(self, plant, setpoint: np.ndarray, t0: float, out: np.ndarray, sensors: SensorChain | None = None,
            measured: np.ndarray | None = None):
        """Step plant and controller over the block; `out` gets the plant's outputs, `measured` (if
        given) what the sensors read. Returns command, frequency, amplitude and validity per sample."""
        n = setpoint.shape[0]
        if sensors is None:
            sensors = SensorChain(SensorConfig())
        if measured is None:
            measured = np.empty((n, N_SENSORS))
        u = np.empty(n)
        f = np.empty(n)
        a = np.empty(n)
        v = np.empty(n, dtype=np.bool_)
        idf = self.identifier
        run_closed_loop(plant.state, plant.params, plant.spring, plant.damper,
                        np.ascontiguousarray(setpoint, dtype=np.float64), t0, self.sample_rate_hz, self.command,
                        idf.common, idf.core_s, idf.core_p, idf.disp, idf.amp_s, idf.amp_p,
                        self.pol_s, self.pol_p, sensors.draw(n), sensors.params, out, measured, u, f, a, v)
        return u, f, a, v
