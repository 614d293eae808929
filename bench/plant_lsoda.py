"""The plant integrated by a compiled adaptive peer: LSODA from numbalsoda (ODEPACK's LSODA in C++,
called from numba code with a numba cfunc right-hand side: no interpreter inside the integration).

The right-hand side is the kernel's own `_derivatives` (the model cannot drift apart), the set-point
the same linear ramp between sample values and the command held per sample. LSODA has no event
location, so the stick/slip friction is handled the way a user of it would: integrate on across
samples (restarting only where the command changes), check the friction mode's switching condition
at every sample, and where it fired locate the instant by bisection (re-integrating from the sample
before, to EVENT_TOL_S), switch the mode there and restart. The vibrator's hard stops are not
modelled here either (as in `plant_reference`): benchmark inputs stay inside them.

numbalsoda is an optional dependency (the `bench` extra; its wheel is built from source and needs a
Fortran compiler): `available()` says whether it is installed.
"""

from __future__ import annotations

import numpy as np

from controller import damping_controller as dc
from hil import plant_kernel as pk
from hil.sensors import N_SENSORS, measure_one

EVENT_TOL_S = 1e-9  # the friction switching instant, located to this
CHUNK = 64  # samples per LSODA call between checks of the friction mode

try:  # optional: see the module docstring
    from numba import carray, cfunc, njit
    from numbalsoda import lsoda, lsoda_sig
except ImportError:  # pragma: no cover - depends on the installation
    lsoda = None


def available() -> bool:
    return lsoda is not None


# the data vector the right-hand side reads: a header, then the parameters and tables, then the
# set-point knots and the commands of the whole run
H_DT, H_STUCK, H_SLIP, H_NS, H_ND, H_N = range(6)
HEAD = 6


def pack(params: np.ndarray, spring: np.ndarray, damper: np.ndarray, setpoint: np.ndarray,
         command: np.ndarray) -> np.ndarray:
    """[header | params | spring (2, ns) | damper (3, nd) | set-point knots (n + 1) | command (n)]."""
    n = len(setpoint)
    head = np.zeros(HEAD)
    head[H_DT], head[H_STUCK], head[H_SLIP] = params[pk.P_DT], 1.0, 1.0
    head[H_NS], head[H_ND], head[H_N] = spring.shape[1], damper.shape[1], n
    knots = np.concatenate([[0.0], setpoint])  # the set-point starts from rest at t = -dt... 0
    u = np.clip(np.nan_to_num(command, nan=0.0), 0.0, 1.0)
    return np.concatenate([head, params, spring.ravel(), damper.ravel(), knots, u])


if lsoda is not None:
    @njit(cache=True, inline="always")
    def _views(d):
        ns, nd, n = int(d[H_NS]), int(d[H_ND]), int(d[H_N])
        a = HEAD + pk.N_PARAMS
        b = a + 2 * ns
        c = b + 3 * nd
        return (d[HEAD:a], d[a:b].reshape((2, ns)), d[b:c].reshape((3, nd)), d[c:c + n + 1],
                d[c + n + 1:c + 2 * n + 1])

    @njit(cache=True, inline="always")
    def _length(d0) -> int:
        return HEAD + pk.N_PARAMS + 2 * int(d0[H_NS]) + 3 * int(d0[H_ND]) + 2 * int(d0[H_N]) + 1

    @njit(cache=True, inline="always")
    def _inputs(t, d, knots, u):
        """The set-point ramped over the sample containing t (t in (i dt, (i + 1) dt]: sample i),
        and the command held over it."""
        dt, n = d[H_DT], int(d[H_N])
        i = int(np.ceil(t / dt - 1e-9)) - 1
        i = min(max(i, 0), n - 1)
        w = (t - i * dt) / dt
        return knots[i] + (knots[i + 1] - knots[i]) * w, u[i]

    @cfunc(lsoda_sig)
    def _rhs(t, y_, dy_, data_):
        d = carray(data_, (_length(carray(data_, (HEAD,))),))
        p, spring, damper, knots, u = _views(d)
        y = carray(y_, (7,))
        dy = carray(dy_, (7,))
        r, u_cmd = _inputs(t, d, knots, u)
        ab, aw, av, _, _, _, _, _ = pk._derivatives(y[0], y[1], y[2], y[3], y[4], y[5], y[6], r,
                                                    d[H_STUCK] != 0.0, d[H_SLIP], p, spring, damper)
        dy[0] = y[1]
        dy[1] = ab
        dy[2] = y[3]
        dy[3] = aw
        dy[4] = (u_cmd - y[4]) / p[pk.P_TAU]
        dy[5] = y[6]
        dy[6] = av

    _RHS = _rhs.address

    @njit(cache=True)
    def _switch_condition(y, t, d):
        """> 0 once the friction mode must change: the stick force past breakaway (stuck), or the
        relative velocity reversed (slipping)."""
        p, spring, damper, knots, u = _views(d)
        r, _ = _inputs(t, d, knots, u)
        f_stick = pk._derivatives(y[0], y[1], y[2], y[3], y[4], y[5], y[6], r, True, 1.0,
                                  p, spring, damper)[7]
        if d[H_STUCK] != 0.0:
            return abs(f_stick) - (p[pk.P_FC] + p[pk.P_FS]), f_stick
        return -d[H_SLIP] * (y[3] - y[1]), f_stick

    @njit  # not cached: LSODA's right-hand side is a ctypes address, fixed at import
    def _advance(y, t0, t1, d, rtol, atol):
        """y at t1 from y at t0 (a fresh LSODA start)."""
        ts = np.array([t0, t1])
        sol, ok = lsoda(_RHS, y, ts, d, rtol=rtol, atol=atol, mxstep=100_000)
        return sol[1].copy(), ok

    @njit
    def _chunk(y, t, i, d, rtol, atol, out, ends):
        """Integrate on from y at t (inside or at the start of sample i) over up to CHUNK samples,
        to the first change of the command or of the friction mode. Writes the rows of the samples
        it completes, and in `ends` their end states (7) and friction mode (stuck, slip); returns
        (y, t, i) to go on from and whether LSODA failed."""
        dt, n = d[H_DT], int(d[H_N])
        p, spring, damper, knots, u = _views(d)
        m, mw = p[pk.P_M], p[pk.P_MW]
        f_break = p[pk.P_FC] + p[pk.P_FS]
        # a chunk ends at a change of the command too (a known discontinuity: a restart there)
        j_end = min(n, i + CHUNK)
        for j in range(i + 1, j_end):
            if u[j] != u[i]:
                j_end = j
                break
        ts = np.empty(j_end - i + 1)
        ts[0] = t
        for j in range(i, j_end):
            ts[j - i + 1] = (j + 1) * dt
        sol, ok = lsoda(_RHS, y, ts, d, rtol=rtol, atol=atol, mxstep=100_000)
        # the first sample end where the friction mode had to change
        fired = -1
        for k in range(1, ts.shape[0]):
            if _switch_condition(sol[k], ts[k], d)[0] > 0.0:
                fired = k
                break
        last = ts.shape[0] - 1 if fired < 0 else fired - 1
        for k in range(1, last + 1):
            _write(out, ends, i + k - 1, sol[k], d)
            _keep(ends, i + k - 1, sol[k], d)
        if fired < 0:
            return sol[last].copy(), ts[last], j_end, not ok
        # bisect the instant in (ts[fired - 1], ts[fired]] from the state at its start
        y0, lo, hi = sol[fired - 1].copy(), ts[fired - 1], ts[fired]
        while hi - lo > EVENT_TOL_S:
            mid = 0.5 * (lo + hi)
            ym, _ = _advance(y0, ts[fired - 1], mid, d, rtol, atol)
            if _switch_condition(ym, mid, d)[0] > 0.0:
                hi = mid
            else:
                lo = mid
        y, _ = _advance(y0, ts[fired - 1], hi, d, rtol, atol)
        f_stick = _switch_condition(y, hi, d)[1]
        if d[H_STUCK] != 0.0:
            d[H_STUCK], d[H_SLIP] = 0.0, 1.0 if f_stick > 0.0 else -1.0
        elif abs(f_stick) <= f_break:
            d[H_STUCK] = 1.0
            v_common = (m * y[1] + mw * y[3]) / (m + mw)  # momentum kept, as in the kernel
            y[1] = v_common
            y[3] = v_common
        else:
            d[H_SLIP] = -d[H_SLIP]
        t, i = hi, i + fired - 1
        if ts[fired] - hi <= EVENT_TOL_S:  # the switch came at the sample's end: the sample is done
            _write(out, ends, i, y, d)
            _keep(ends, i, y, d)
            t, i = ts[fired], i + 1
        return y, t, i, not ok

    @njit(cache=True, inline="always")
    def _keep(ends, j, y, d):
        ends[j, :7] = y
        ends[j, 7] = d[H_STUCK]
        ends[j, 8] = d[H_SLIP]

    @njit
    def _simulate(d, rtol, atol, out):
        """Rows of `out` (a_body, a_wheel, defl_susp, defl_tyre, x_input) at the end of each sample."""
        ends = np.empty((int(d[H_N]), 9))
        y = np.zeros(7)
        t, i = 0.0, 0  # y is the state at t; samples before i are written
        failures = 0
        while i < int(d[H_N]):
            y, t, i, failed = _chunk(y, t, i, d, rtol, atol, out, ends)
            failures += failed
        return failures

    @njit  # not cached: LSODA's right-hand side is a ctypes address, fixed at import
    def _simulate_closed(d, rtol, atol, out, state, params, noise, sensor_p, t0, fs, u0):
        """The plant under the damping controller, as `rig.closed_loop` runs it: the command decided
        on sample i's measurements (the plant's rows through the sensor chain) holds over sample
        i + 1. LSODA integrates on while the command stays; when the controller changes it after
        sample k, the samples integrated beyond k are taken back and the run restarts from k's end
        (its state and friction mode kept in `ends`), the new command in force from k + 1."""
        n = int(d[H_N])
        _, _, _, _, u = _views(d)
        ends = np.empty((n, 9))
        measured = np.empty(N_SENSORS)
        u[:] = u0
        y = np.zeros(7)
        t, i = 0.0, 0  # y is the state at t; samples before i are written
        decided = 0  # samples before this one are the controller's
        failures = 0
        while i < n:
            y, t, i, failed = _chunk(y, t, i, d, rtol, atol, out, ends)
            failures += failed
            while decided < i:
                k = decided
                for c in range(N_SENSORS):
                    measured[c] = measure_one(out[k, c], noise[k, c], sensor_p[0, c], sensor_p[1, c])
                cmd = dc.step(state, params, t0 + k / fs, measured[pk.O_A_WHEEL], measured[pk.O_A_BODY],
                              measured[pk.O_DEFL_SUSP])[0]
                decided += 1
                if k + 1 < n and cmd != u[k + 1]:
                    # from the end of sample k on (anything integrated past it had the old command)
                    u[k + 1:] = cmd
                    y = ends[k, :7].copy()
                    d[H_STUCK], d[H_SLIP] = ends[k, 7], ends[k, 8]
                    t, i = (k + 1) * d[H_DT], k + 1
                    break
        return failures

    @njit(cache=True, inline="always")
    def _write(out, ends, j, y, d):
        # the accelerations as the kernel gives them: means over the sample, from the velocities at
        # its end and at the previous sample's (kept in `ends`; the run starts at rest)
        vb_prev = ends[j - 1, 1] if j > 0 else 0.0
        vw_prev = ends[j - 1, 3] if j > 0 else 0.0
        out[j, 0] = (y[1] - vb_prev) / d[H_DT]
        out[j, 1] = (y[3] - vw_prev) / d[H_DT]
        out[j, 2] = y[2] - y[0]
        out[j, 3] = y[5] - y[2]
        out[j, 4] = y[5]


def simulate_closed(plant, controller, sensors, setpoint: np.ndarray, rtol: float, atol: float, t0: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The closed loop on the peer: plant rows (a_body, a_wheel, defl_susp, defl_tyre, x_input) at the
    end of each sample and the command in force over each, for a `DampingController` in closed loop
    and a `SensorChain` (its draws used as `rig.closed_loop.PlantLoop` uses them)."""
    if lsoda is None:
        raise RuntimeError("numbalsoda is not installed (pip install -e '.[bench]', needs gfortran)")
    n = len(setpoint)
    d = pack(plant.params, plant.spring, plant.damper, np.asarray(setpoint, float), np.zeros(n))
    out = np.zeros((n, 5))
    failures = _simulate_closed(d, rtol, atol, out, controller.state, controller.params, sensors.draw(n),
                                sensors.params, t0, controller.sample_rate_hz, 0.0)
    if failures:
        raise RuntimeError(f"LSODA failed on {failures} chunk(s) at rtol={rtol:g}")
    return out, d[-n:].copy()


def simulate(params, spring, damper, setpoint: np.ndarray, command: np.ndarray, rtol: float,
             atol: float) -> np.ndarray:
    """Rows like the kernel's first five outputs at the end of each sample."""
    if lsoda is None:
        raise RuntimeError("numbalsoda is not installed (pip install -e '.[bench]', needs gfortran)")
    d = pack(params, spring, damper, np.asarray(setpoint, float), np.asarray(command, float))
    out = np.zeros((len(setpoint), 5))
    failures = _simulate(d, rtol, atol, out)
    if failures:
        raise RuntimeError(f"LSODA failed on {failures} chunk(s) at rtol={rtol:g}")
    return out
