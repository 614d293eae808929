"""The plant model integrated by scipy.integrate.solve_ivp, as the benchmark's baseline and reference.

The same equations as the numba kernel (its `_derivatives` is called for the right-hand side, so
the model cannot drift apart); the stick/slip friction is handled exactly with solve_ivp events
instead of the kernel's per-substep decisions:
- slipping: a terminal event when the relative velocity crosses zero; there the stick force decides
  between sticking and slipping on in the other direction;
- stuck: a terminal event when the stick force reaches breakaway.
The set-point is the same piecewise-linear ramp between sample values as in the kernel and the
damping command is held over each sample. The vibrator's hard stroke and velocity stops are not
modelled here: benchmark inputs stay inside them.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from hil import plant_kernel as pk


class ReferencePlant:
    def __init__(self, params: np.ndarray, spring: np.ndarray, damper: np.ndarray):
        self.p = params
        self.spring = spring
        self.damper = damper
        self.f_break = params[pk.P_FC] + params[pk.P_FS]
        self.nfev = 0

    def _rhs(self, t, y, stuck, slip_dir, ramp, u_cmd):
        self.nfev += 1
        zb, vb, zw, vw, valve, xv, vv = y
        r = ramp(t)
        ab, aw, av, *_ = pk._derivatives(zb, vb, zw, vw, valve, xv, vv, r, stuck, slip_dir,
                                         self.p, self.spring, self.damper)
        return [vb, ab, vw, aw, (u_cmd - valve) / self.p[pk.P_TAU], vv, av]

    def _stick_force(self, y):
        zb, vb, zw, vw, valve, xv, vv = y
        *_, f_stick = pk._derivatives(zb, vb, zw, vw, valve, xv, vv, 0.0, True, 1.0,
                                      self.p, self.spring, self.damper)
        return f_stick

    def simulate(self, setpoint: np.ndarray, command: np.ndarray, method: str, rtol: float, atol: float,
                 per_sample: bool) -> np.ndarray:
        """Rows like the kernel's outputs (the first five: a_body, a_wheel, defl_susp, defl_tyre,
        x_input) at the end of each sample, the accelerations (as the kernel's) means over it.
        `per_sample` restarts the solver at every sample (exact treatment of the set-point's kinks,
        slow); otherwise it runs across samples with t_eval. `command` may be a callable
        (i, previous output row) -> u, per sample: a closed loop."""
        dt = self.p[pk.P_DT]
        n = len(setpoint)
        t_knots = np.arange(-1, n) * dt
        r_knots = np.concatenate([[0.0], setpoint])

        def ramp(t):
            return float(np.interp(t, t_knots, r_knots))

        y = np.zeros(7)
        stuck, slip_dir = True, 1.0
        out = np.zeros((n, 5))
        # velocities (body, wheel) at the end of each sample, row 0 the start: the kernel's
        # accelerations are their means over the sample
        v_ends = np.zeros((n + 1, 2))
        # segments of constant command (the command is held per sample)
        closed_loop = callable(command)
        if closed_loop and not per_sample:
            raise ValueError("a closed loop decides per sample: use per_sample=True")
        switches = [0, n] if closed_loop else [0] + [i for i in range(1, n) if command[i] != command[i - 1]] + [n]
        bounds = ([(i, i + 1) for i in range(n)] if per_sample
                  else list(zip(switches[:-1], switches[1:], strict=True)))
        for i0, i1 in bounds:
            u = float(np.clip(command(i0, out[i0 - 1]) if closed_loop else command[i0], 0.0, 1.0))
            t = t_knots[i0]
            t_end = t_knots[i1]
            t_eval_all = t_knots[i0 + 1:i1 + 1]
            while True:
                def v_rel_zero(t, y, *_):
                    return y[3] - y[1]

                def breakaway(t, y, *_):
                    return abs(self._stick_force(y)) - self.f_break

                event = breakaway if stuck else v_rel_zero
                event.terminal = True
                event.direction = 1.0 if stuck else -slip_dir  # v_rel leaves the slip direction
                t_eval = t_eval_all[(t_eval_all > t) & (t_eval_all <= t_end)]
                sol = solve_ivp(self._rhs, (t, t_end), y, method=method, rtol=rtol, atol=atol,
                                t_eval=t_eval, events=event, args=(stuck, slip_dir, ramp, u))
                for k, tk in enumerate(sol.t):
                    j = int(round(tk / dt))
                    yk = sol.y[:, k]
                    v_ends[j + 1] = (yk[1], yk[3])
                    ab, aw = (v_ends[j + 1] - v_ends[j]) / dt
                    out[j] = (ab, aw, yk[2] - yk[0], yk[5] - yk[2], yk[5])
                if sol.status != 1:  # reached t_end
                    y = sol.y[:, -1] if sol.y.size else y
                    break
                t = float(sol.t_events[0][0])
                y = sol.y_events[0][0].copy()
                f_stick = self._stick_force(y)
                if stuck:
                    stuck, slip_dir = False, (1.0 if f_stick > 0 else -1.0)
                elif abs(f_stick) <= self.f_break:
                    stuck = True
                    v_common = (self.p[pk.P_M] * y[1] + self.p[pk.P_MW] * y[3]) / (self.p[pk.P_M] + self.p[pk.P_MW])
                    y[1] = y[3] = v_common
                else:
                    slip_dir = -slip_dir
        return out
