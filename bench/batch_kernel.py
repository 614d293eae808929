"""The batch kernel of issue 15, measured by `bench.batch_bench`: many lockstep sessions stepped
together, one numba kernel call per block, parallel over the sessions.

    signals = simulate_many([(config, damping), ...])   # as robustness.simulate for each, in order

Each session keeps its own state contiguous (its plant state, its controller's five state arrays,
its sensor noise): the kernel runs the single-session closed loop (`rig.closed_loop.run_closed_loop`,
the same compiled code) on every session of a group inside one `prange`, so the results are the
single session's bit for bit (every `bench.batch_bench` run checks: its "identical" field).
Sessions group by what one kernel call needs to share: the sample rate, the length, and the
shapes of their tables and controller arrays (an identifier's buffers, a filter bank's bands).
Fixed damping runs the plant alone the same way.

Why it lives in bench/ and campaigns do not use it: it does not make a core do more than one
session's worth of work (`rig bench`'s "batch" rows: about 0.95 x the single-session path per core).
The work of a sample (RK4 substeps with friction's stick/slip events, table searches, the
identifier's and the policy's state machines) is scalar and branchy: the same instructions whether
sessions run one after the other or side by side, and a block of 2000 samples per call already
spreads a call's cost over the block. Across cores it scales less well than the campaign's worker
processes do, for the per-session Python around each block (set-points, noise, the controllers'
construction) runs in one thread. Its parallel kernels also take about 50 s to compile from a cold
cache, which the suite cannot afford.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from hil import plant_kernel as pk
from hil.sensors import N_SENSORS
from rig.closed_loop import run_closed_loop
from rig.config import Config
from rig.robustness import SessionParts

BLOCK = 2000  # samples per kernel call, as robustness.simulate steps a session (the same blocks: the same bits)


@njit(parallel=True, cache=True, error_model="numpy")
def run_closed_loops(plant_states, pps, springs, dampers, setpoints, t0, fs, commands,
                     s0, s1, s2, s3, s4, p0, p1, p2, p3, p4, noise, sensor_ps,
                     out, measured, u_out, f_out, amp_out, valid_out, log_pa_out):
    """`run_closed_loop` for each session k (row k of every argument), in parallel over k."""
    for k in prange(setpoints.shape[0]):
        run_closed_loop(plant_states[k], pps[k], springs[k], dampers[k], setpoints[k], t0, fs, commands[k],
                        (s0[k], s1[k], s2[k], s3[k], s4[k]), (p0[k], p1[k], p2[k], p3[k], p4[k]),
                        noise[k], sensor_ps[k], out[k], measured[k], u_out[k], f_out[k], amp_out[k],
                        valid_out[k], log_pa_out[k])


@njit(parallel=True, cache=True, error_model="numpy")
def run_plants(plant_states, pps, springs, dampers, setpoints, commands, out):
    """`plant_step` for each session k under its commands, in parallel over k."""
    for k in prange(setpoints.shape[0]):
        pk.plant_step(plant_states[k], pps[k], springs[k], dampers[k], setpoints[k], commands[k], out[k])


class _Session(SessionParts):
    """One session's parts, as robustness.simulate builds them, and what groups it with others."""

    @property
    def controller(self):
        return self.loop.controller

    def group_key(self) -> tuple:
        c = self.controller
        arrays = () if c.is_fixed else tuple(a.shape for a in (*c.state, *c.params))
        return (self.fs, self.n, c.is_fixed, self.plant.spring.shape, self.plant.damper.shape, arrays)


def _stack(arrays) -> np.ndarray:
    return np.ascontiguousarray(np.stack(arrays))


def _run_group(sessions: list[_Session]) -> None:
    first = sessions[0]
    fs, n, k = first.fs, first.n, len(sessions)
    fixed = first.controller.is_fixed
    plant_states = _stack([s.plant.state for s in sessions])
    pps = _stack([s.plant.params for s in sessions])
    springs = _stack([s.plant.spring for s in sessions])
    dampers = _stack([s.plant.damper for s in sessions])
    if not fixed:
        states = [_stack([s.controller.state[i] for s in sessions]) for i in range(5)]
        params = [_stack([s.controller.params[i] for s in sessions]) for i in range(5)]
        commands = _stack([s.loop.command for s in sessions])
        sensor_ps = _stack([s.sensors.params for s in sessions])
    for a in range(0, n, BLOCK):
        m = min(BLOCK, n - a)
        setpoints = _stack([s.profile.generate(a, m).setpoint_m for s in sessions])
        out = np.empty((k, m, pk.N_OUT))
        if fixed:
            levels = np.array([[s.controller.level] for s in sessions]) * np.ones((1, m))
            run_plants(plant_states, pps, springs, dampers, setpoints, levels, out)
            for j, s in enumerate(sessions):
                s.sensors.measure(out[j, :, :N_SENSORS])  # the noise drawn as a single session draws it
                s.u[a:a + m] = levels[j]
        else:
            noise = _stack([s.sensors.draw(m) for s in sessions])
            measured = np.empty((k, m, N_SENSORS))
            u, f, amp, log_pa = (np.empty((k, m)) for _ in range(4))
            valid = np.empty((k, m), dtype=np.bool_)
            run_closed_loops(plant_states, pps, springs, dampers, setpoints, a / fs, fs, commands, *states, *params,
                             noise, sensor_ps, out, measured, u, f, amp, valid, log_pa)
            for j, s in enumerate(sessions):
                s.u[a:a + m] = u[j]
                s.f_est[a:a + m] = f[j]
        for j, s in enumerate(sessions):
            s.out[a:a + m] = out[j]
    # the sessions' own objects end where a single session's would
    for j, s in enumerate(sessions):
        s.plant.state[:] = plant_states[j]
        if not fixed:
            s.loop.command[:] = commands[j]
            for i in range(5):
                s.controller.state[i][:] = states[i][j]


def simulate_many(items: list[tuple[Config, object]]) -> list[dict[str, np.ndarray]]:
    """For each (configuration, damping controller): its whole session in memory, the true signals
    (as `robustness.simulate(config, damping)`), all stepped together; in the order given."""
    sessions = [_Session(config, damping) for config, damping in items]
    groups: dict[tuple, list[_Session]] = {}
    for s in sessions:
        groups.setdefault(s.group_key(), []).append(s)
    for group in groups.values():
        _run_group(group)
    return [s.signals() for s in sessions]
