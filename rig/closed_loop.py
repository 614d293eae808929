"""The closed loop in lockstep: plant and damping controller stepped sample by sample in one numba loop.

The command decided on sample i's measurements is held over sample i + 1 (one sample of latency,
as in real time). Only measured signals reach the controller, through the sensor chain (noise,
offset, ADC step: `hil.sensors`): the wheel acceleration for the identifier, and for skyhook /
groundhook the body acceleration and the suspension deflection. The controller's kernel is the one
its `update` calls in real time (`controller.damping_controller.step`), so both decide alike.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from controller import damping_controller as dc
from controller.damping_controller import DampingController
from controller.policy import S_WORK_LOG_AMP
from hil import plant_kernel as pk
from hil.sensors import N_SENSORS, SensorChain, SensorConfig, measure_one


@njit(cache=True, error_model="numpy")
def run_closed_loop(plant_state, pp, spring, damper, setpoint, t0, fs, command, state, params,
                    noise, sensor_p, out, measured, u_out, f_out, amp_out, valid_out, log_points_amp_out):
    """`command` (length 1) carries the command between calls: the one for the next sample.
    `measured` (n, 5) receives what the sensors read (the plant's first five outputs through the
    chain), and only that reaches the controller. `log_points_amp_out`: the log of the input
    amplitude whose switching points are in force after each sample."""
    carried = pk.plant_begin(plant_state, pp, spring, damper)  # as plant_step runs its samples
    for i in range(setpoint.shape[0]):
        u_out[i] = command[0]
        carried = pk.plant_sample(carried, pp, spring, damper, setpoint[i], command[0], out, i)
        for c in range(N_SENSORS):
            measured[i, c] = measure_one(out[i, c], noise[i, c], sensor_p[0, c], sensor_p[1, c])
        u, f, a, v = dc.step(state, params, t0 + i / fs, measured[i, pk.O_A_WHEEL], measured[i, pk.O_A_BODY],
                             measured[i, pk.O_DEFL_SUSP])
        f_out[i] = f
        amp_out[i] = a
        valid_out[i] = v
        log_points_amp_out[i] = state[3][S_WORK_LOG_AMP]
        command[0] = u
    pk.plant_end(plant_state, carried)


class PlantLoop:
    """The plant under a damping controller for one lockstep run, and the command carried between
    its blocks. A fixed command steps the plant alone (no identifier runs)."""

    def __init__(self, controller: DampingController):
        self.controller = controller
        self.command = np.full(1, self.initial_command)

    @property
    def initial_command(self) -> float:
        """The damper's setting before the first sample: a fixed command's, else minimum."""
        return self.controller.level if self.controller.is_fixed else 0.0

    def run(self, plant, setpoint: np.ndarray, t0: float, out: np.ndarray, sensors: SensorChain | None = None,
            measured: np.ndarray | None = None, points_amplitude: np.ndarray | None = None):
        """Step plant and controller over the block; `out` gets the plant's outputs, `measured` (if
        given) what the sensors read, `points_amplitude` (if given) the input amplitude whose
        switching points are in force (NaN for a fixed command and before the policy's first
        reading). Returns command, frequency, amplitude and validity per sample."""
        n = setpoint.shape[0]
        if sensors is None:
            sensors = SensorChain(SensorConfig())
        if measured is None:
            measured = np.empty((n, N_SENSORS))
        c = self.controller
        if c.is_fixed:
            u = np.full(n, c.level)
            out[:] = plant.step(setpoint, u, out)
            measured[:] = sensors.measure(out[:, :N_SENSORS])
            if points_amplitude is not None:
                points_amplitude[:] = np.nan
            return u, np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=np.bool_)
        u = np.empty(n)
        f = np.empty(n)
        a = np.empty(n)
        v = np.empty(n, dtype=np.bool_)
        log_pa = np.empty(n)
        run_closed_loop(plant.state, plant.params, plant.spring, plant.damper,
                        np.ascontiguousarray(setpoint, dtype=np.float64), t0, c.sample_rate_hz, self.command,
                        c.state, c.params, sensors.draw(n), sensors.params, out, measured, u, f, a, v, log_pa)
        if points_amplitude is not None:
            np.exp(log_pa, out=points_amplitude)
        return u, f, a, v
