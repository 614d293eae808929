"""Numba kernel of the nonlinear quarter-car on the vibrator: (state, params, block) -> (state, out).

Coordinates are displacements from the static equilibrium (the rig rests at zero deflection), so
gravity only shows where it matters: the tyre's contact force, which can never pull the wheel down.

    M z_M'' = F_s + F_d + F_t
    m z_m'' = F_tyre - (M + m) g - F_s - F_d - F_t
    F_s   spring table + progressive bump stops, on the deflection z_m - z_M
    F_d   damper tables blended by the valve position u (first-order lag behind the command)
    F_t   Coulomb + Stribeck friction as a stick/slip state machine (Karnopp): while stuck, the
          friction force is whatever keeps the relative acceleration zero, up to breakaway
    F_tyre = max(0, (M + m) g + k_m (h - z_m) + c_m (h' - z_m'))
    h     the vibrator's displacement: a second-order servo following the set-point, limited in
          stroke, velocity and acceleration

Integration: classic RK4 with `substeps` steps per sample; the set-point is ramped linearly from the
previous sample's value to this one's; stick/slip transitions are located inside the substep.
The caller owns `state` (a small float64 array): copy it to replay from any point.

Outputs are the values at the end of each sample, except the two accelerations: those are their
means over the sample (the change of velocity over the sample period), which is what an
accelerometer behind a converter's anti-aliasing filter delivers (the simplest such filter, a
sample-long average, has its nulls at every multiple of the sample rate). The acceleration at the
sample instant would alias: each stick/slip transition makes a kink in it, whose harmonics reach the
sample rate, and near a multiple of it they fold down to tenths of a hertz (at 13.339 Hz, 1 mm, the
75th harmonic came out at 0.43 Hz with 0.037 m/s^2, which a low band of the identifier took for an
input; as a mean over the sample, 1.6e-5 m/s^2).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- parameter vector -------------------------------------------------------------------------
P_M, P_MW, P_G, P_KT, P_CT, P_TAU, P_FC, P_FS, P_VS, P_GAP_C, P_GAP_R, P_K_STOP, \
    P_VIB_W, P_VIB_Z, P_VIB_STROKE, P_VIB_VMAX, P_VIB_AMAX, P_DT, P_SUBSTEPS = range(19)
N_PARAMS = 19

# --- state vector -----------------------------------------------------------------------------
S_Z_BODY, S_V_BODY, S_Z_WHEEL, S_V_WHEEL, S_VALVE, S_X_VIB, S_V_VIB, S_SETPOINT, S_STUCK, \
    S_SLIP_DIR = range(10)
N_STATE = 10

# --- output columns, one row per sample -------------------------------------------------------
OUTPUTS = (
    "a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input",
    "z_body", "v_body", "z_wheel", "v_wheel", "v_input", "damping_actual",
    "spring_force_n", "damper_force_n", "friction_force_n", "tyre_force_n", "stuck",
)
N_OUT = len(OUTPUTS)
(O_A_BODY, O_A_WHEEL, O_DEFL_SUSP, O_DEFL_TYRE, O_X_INPUT, O_Z_BODY, O_V_BODY, O_Z_WHEEL,
 O_V_WHEEL, O_V_INPUT, O_DAMPING, O_SPRING_F, O_DAMPER_F, O_FRICTION_F, O_TYRE_F, O_STUCK) = range(N_OUT)


@njit(cache=True, inline="always")
def _flush(x):
    return 0.0 if -1e-200 < x < 1e-200 else x


@njit(cache=True, inline="always", error_model="numpy")
def _interp(x, xs, ys):
    """Piecewise-linear table lookup, extrapolating the end segments."""
    n = xs.shape[0]
    i = 1
    while i < n - 1 and x > xs[i]:
        i += 1
    x0 = xs[i - 1]
    y0 = ys[i - 1]
    return y0 + (ys[i] - y0) * (x - x0) / (xs[i] - x0)


@njit(cache=True, inline="always", error_model="numpy")
def _suspension_forces(defl, v_rel, valve, p, spring, damper):
    """Spring (table + bump stops) and damper forces on the body, compression positive."""
    f_spring = _interp(defl, spring[0], spring[1])
    pen_c = defl - p[P_GAP_C]
    if pen_c > 0.0:
        f_spring += p[P_K_STOP] * pen_c * pen_c
    pen_r = -defl - p[P_GAP_R]
    if pen_r > 0.0:
        f_spring -= p[P_K_STOP] * pen_r * pen_r
    # one search serves both damper tables (same velocity axis)
    vs = damper[0]
    n = vs.shape[0]
    i = 1
    while i < n - 1 and v_rel > vs[i]:
        i += 1
    w = (v_rel - vs[i - 1]) / (vs[i] - vs[i - 1])
    f_min = damper[1, i - 1] + w * (damper[1, i] - damper[1, i - 1])
    f_max = damper[2, i - 1] + w * (damper[2, i] - damper[2, i - 1])
    return f_spring, f_min + valve * (f_max - f_min)


@njit(cache=True, inline="always", error_model="numpy")
def _derivatives(zb, vb, zw, vw, valve, xv, vv, r, stuck, slip_dir, p, spring, damper):
    """Accelerations of body, wheel and vibrator, and the forces behind them.

    Also returns the friction force that would keep the relative acceleration at zero (Karnopp's
    stick force), which decides the stick/slip transitions. The valve rate is left to the caller:
    it is the only term that depends on the command.
    """
    M = p[P_M]
    mw = p[P_MW]
    f_spring, f_damper = _suspension_forces(zw - zb, vw - vb, valve, p, spring, damper)
    f_tyre = (M + mw) * p[P_G] + p[P_KT] * (xv - zw) + p[P_CT] * (vv - vw)
    if f_tyre < 0.0:
        f_tyre = 0.0  # contact lost: the tyre never pulls
    f_body = f_spring + f_damper
    f_wheel = f_tyre - (M + mw) * p[P_G] - f_spring - f_damper
    f_stick = (M * f_wheel - mw * f_body) / (M + mw)
    if stuck:
        f_fric = f_stick
        ab = (f_body + f_wheel) / (M + mw)
        aw = ab
    else:
        f_fric = slip_dir * (p[P_FC] + p[P_FS] * math.exp(-abs(vw - vb) / p[P_VS]))
        ab = (f_body + f_fric) / M
        aw = (f_wheel - f_fric) / mw
    # vibrator servo, saturated in acceleration and velocity
    w = p[P_VIB_W]
    av = w * w * (r - xv) - 2.0 * p[P_VIB_Z] * w * vv
    amax = p[P_VIB_AMAX]
    if av > amax:
        av = amax
    elif av < -amax:
        av = -amax
    if (vv >= p[P_VIB_VMAX] and av > 0.0) or (vv <= -p[P_VIB_VMAX] and av < 0.0):
        av = 0.0
    return ab, aw, av, f_spring, f_damper, f_fric, f_tyre, f_stick


@njit(cache=True, inline="always", error_model="numpy")
def _rk4(zb, vb, zw, vw, valve, xv, vv, a1b, a1w, a1v, tau, h, r_prev, r_slope, u_cmd, inv_tau,
         stuck, slip_dir, p, spring, damper):
    """One RK4 step of length h from tau seconds into the sample, given the derivative at its start.

    Returns the new state and the derivative (with forces) at the end of the step, after the
    vibrator's hard stroke and velocity limits.
    """
    r1 = r_prev + r_slope * (tau + 0.5 * h)
    r2 = r_prev + r_slope * (tau + h)
    d1u = (u_cmd - valve) * inv_tau
    a2b, a2w, a2v, _, _, _, _, _ = _derivatives(
        zb + 0.5 * h * vb, vb + 0.5 * h * a1b, zw + 0.5 * h * vw, vw + 0.5 * h * a1w,
        valve + 0.5 * h * d1u, xv + 0.5 * h * vv, vv + 0.5 * h * a1v,
        r1, stuck, slip_dir, p, spring, damper)
    d2u = (u_cmd - valve - 0.5 * h * d1u) * inv_tau
    a3b, a3w, a3v, _, _, _, _, _ = _derivatives(
        zb + 0.5 * h * (vb + 0.5 * h * a1b), vb + 0.5 * h * a2b,
        zw + 0.5 * h * (vw + 0.5 * h * a1w), vw + 0.5 * h * a2w,
        valve + 0.5 * h * d2u, xv + 0.5 * h * (vv + 0.5 * h * a1v), vv + 0.5 * h * a2v,
        r1, stuck, slip_dir, p, spring, damper)
    d3u = (u_cmd - valve - 0.5 * h * d2u) * inv_tau
    a4b, a4w, a4v, _, _, _, _, _ = _derivatives(
        zb + h * (vb + 0.5 * h * a2b), vb + h * a3b,
        zw + h * (vw + 0.5 * h * a2w), vw + h * a3w,
        valve + h * d3u, xv + h * (vv + 0.5 * h * a2v), vv + h * a3v,
        r2, stuck, slip_dir, p, spring, damper)
    d4u = (u_cmd - valve - h * d3u) * inv_tau
    # positions from the RK4 velocity stages (v, v + h/2 a1, v + h/2 a2, v + h a3)
    zb += h * (vb + h * (a1b + a2b + a3b) / 6.0)
    zw += h * (vw + h * (a1w + a2w + a3w) / 6.0)
    xv += h * (vv + h * (a1v + a2v + a3v) / 6.0)
    vb += h * (a1b + 2.0 * a2b + 2.0 * a3b + a4b) / 6.0
    vw += h * (a1w + 2.0 * a2w + 2.0 * a3w + a4w) / 6.0
    vv += h * (a1v + 2.0 * a2v + 2.0 * a3v + a4v) / 6.0
    valve += h * (d1u + 2.0 * d2u + 2.0 * d3u + d4u) / 6.0
    # vibrator hard limits: the servo's flow (velocity) limit and its stroke
    vmax = p[P_VIB_VMAX]
    stroke = p[P_VIB_STROKE]
    if vv > vmax:
        vv = vmax
    elif vv < -vmax:
        vv = -vmax
    if xv > stroke:
        xv = stroke
        if vv > 0.0:
            vv = 0.0
    elif xv < -stroke:
        xv = -stroke
        if vv < 0.0:
            vv = 0.0
    eb, ew, ev, f_spring, f_damper, f_fric, f_tyre, f_stick = _derivatives(
        zb, vb, zw, vw, valve, xv, vv, r2, stuck, slip_dir, p, spring, damper)
    return zb, vb, zw, vw, valve, xv, vv, eb, ew, ev, f_spring, f_damper, f_fric, f_tyre, f_stick


@njit(cache=True, inline="always", error_model="numpy")
def plant_begin(state, p, spring, damper):
    """The carried state of a run of samples: `state` unpacked, with the derivative at its instant
    (the derivative at the end of one substep is the first RK4 stage of the next, so it is carried,
    not evaluated again). Step it with `plant_sample`, put it back with `plant_end`."""
    zb = state[S_Z_BODY]
    vb = state[S_V_BODY]
    zw = state[S_Z_WHEEL]
    vw = state[S_V_WHEEL]
    valve = state[S_VALVE]
    xv = state[S_X_VIB]
    vv = state[S_V_VIB]
    r_prev = state[S_SETPOINT]
    stuck = state[S_STUCK] != 0.0
    slip_dir = state[S_SLIP_DIR]
    ab, aw, av, _, _, _, _, f_stick = _derivatives(
        zb, vb, zw, vw, valve, xv, vv, r_prev, stuck, slip_dir, p, spring, damper)
    return zb, vb, zw, vw, valve, xv, vv, r_prev, stuck, slip_dir, ab, aw, av, f_stick


@njit(cache=True, inline="always", error_model="numpy")
def plant_end(state, c):
    """Write the carried state `c` back into `state`."""
    zb, vb, zw, vw, valve, xv, vv, r_prev, stuck, slip_dir, _, _, _, _ = c
    state[S_Z_BODY] = zb
    state[S_V_BODY] = vb
    state[S_Z_WHEEL] = zw
    state[S_V_WHEEL] = vw
    state[S_VALVE] = valve
    state[S_X_VIB] = xv
    state[S_V_VIB] = vv
    state[S_SETPOINT] = r_prev
    state[S_STUCK] = 1.0 if stuck else 0.0
    state[S_SLIP_DIR] = slip_dir


@njit(cache=True, error_model="numpy")
def plant_sample(c, p, spring, damper, r_end, u_cmd, out, i):
    """One sample from the carried state `c` (see `plant_begin`): the set-point ramps to r_end, the
    command u_cmd is held (NaN counts as 0); row i of `out` gets the plant at its end. Returns the
    carried state after it. Called, not inlined: inlined into plant_step and the closed loop it was
    compiled twice and doubled both compile times (22 -> 45 s and 49 -> 77 s from a cold cache),
    for about 3 % of the closed loop's time a sample."""
    zb, vb, zw, vw, valve, xv, vv, r_prev, stuck, slip_dir, ab, aw, av, f_stick = c
    M = p[P_M]
    mw = p[P_MW]
    dt = p[P_DT]
    n_sub = int(p[P_SUBSTEPS])
    h = dt / n_sub
    inv_tau = 1.0 / p[P_TAU]
    f_break = p[P_FC] + p[P_FS]
    f_spring = f_damper = f_fric = f_tyre = 0.0
    r_slope = (r_end - r_prev) / dt
    vb_start = vb  # for the accelerations' means over the sample
    vw_start = vw
    if not u_cmd >= 0.0:  # also catches NaN
        u_cmd = 0.0
    elif u_cmd > 1.0:
        u_cmd = 1.0
    for j in range(n_sub):
        # one call site of the inlined RK4 (three inlined copies took 25 s of a cold compile): the
        # substep is tried whole (segment 0); if the friction mode changes within it, it is done
        # again as the part up to the change (1) and the rest after it (2)
        tau = j * h
        segment = 0
        t_seg = tau
        h_seg = h
        h1 = 0.0
        while True:
            (nzb, nvb, nzw, nvw, nvalve, nxv, nvv, nab, naw, nav,
             nf_spring, nf_damper, nf_fric, nf_tyre, nf_stick) = _rk4(
                zb, vb, zw, vw, valve, xv, vv, ab, aw, av, t_seg, h_seg, r_prev, r_slope, u_cmd, inv_tau,
                stuck, slip_dir, p, spring, damper)
            if segment == 0:
                # where in the substep does the friction mode change, if it does?
                theta = -1.0
                if stuck:
                    if abs(f_stick) > f_break:
                        theta = 0.0  # already beyond breakaway at the start (e.g. a state set from outside)
                    elif abs(nf_stick) > f_break:
                        theta = (f_break - abs(f_stick)) / (abs(nf_stick) - abs(f_stick))
                else:
                    v0 = vw - vb
                    v1 = nvw - nvb
                    if v1 * slip_dir <= 0.0:  # relative velocity reversed (or reached zero)
                        theta = v0 / (v0 - v1) if v0 != v1 else 1.0
                if theta < 0.0:
                    zb, vb, zw, vw, valve, xv, vv = nzb, nvb, nzw, nvw, nvalve, nxv, nvv
                    ab, aw, av, f_stick = nab, naw, nav, nf_stick
                    f_spring, f_damper, f_fric, f_tyre = nf_spring, nf_damper, nf_fric, nf_tyre
                    break
                h1 = min(max(theta, 0.0), 1.0) * h
                segment = 1
                h_seg = h1
                if h_seg > 0.0:
                    continue
            if segment == 1:
                if h_seg > 0.0:
                    zb, vb, zw, vw, valve, xv, vv = nzb, nvb, nzw, nvw, nvalve, nxv, nvv
                    ab, aw, av, f_stick = nab, naw, nav, nf_stick
                    f_spring, f_damper, f_fric, f_tyre = nf_spring, nf_damper, nf_fric, nf_tyre
                if stuck:
                    stuck = False
                    slip_dir = 1.0 if f_stick > 0.0 else -1.0
                elif abs(f_stick) <= f_break:
                    stuck = True
                    v_common = (M * vb + mw * vw) / (M + mw)  # momentum kept
                    vb = v_common
                    vw = v_common
                else:
                    slip_dir = -slip_dir
                r_mid = r_prev + r_slope * (tau + h1)
                ab, aw, av, f_spring, f_damper, f_fric, f_tyre, f_stick = _derivatives(
                    zb, vb, zw, vw, valve, xv, vv, r_mid, stuck, slip_dir, p, spring, damper)
                segment = 2
                t_seg = tau + h1
                h_seg = h - h1
                if h_seg > 0.0:
                    continue
                break
            # segment 2: the rest of the substep after the change
            zb, vb, zw, vw, valve, xv, vv = nzb, nvb, nzw, nvw, nvalve, nxv, nvv
            ab, aw, av, f_stick = nab, naw, nav, nf_stick
            f_spring, f_damper, f_fric, f_tyre = nf_spring, nf_damper, nf_fric, nf_tyre
            break
    # motion decaying towards exact rest would underflow into subnormal numbers, which cost
    # x86 cores a hundred times more per operation: anything below 1e-200 is rest
    zb = _flush(zb)
    vb = _flush(vb)
    zw = _flush(zw)
    vw = _flush(vw)
    xv = _flush(xv)
    vv = _flush(vv)
    valve = _flush(valve)
    out[i, O_A_BODY] = (vb - vb_start) / dt
    out[i, O_A_WHEEL] = (vw - vw_start) / dt
    out[i, O_DEFL_SUSP] = zw - zb
    out[i, O_DEFL_TYRE] = xv - zw
    out[i, O_X_INPUT] = xv
    out[i, O_Z_BODY] = zb
    out[i, O_V_BODY] = vb
    out[i, O_Z_WHEEL] = zw
    out[i, O_V_WHEEL] = vw
    out[i, O_V_INPUT] = vv
    out[i, O_DAMPING] = valve
    out[i, O_SPRING_F] = f_spring
    out[i, O_DAMPER_F] = f_damper
    out[i, O_FRICTION_F] = f_fric
    out[i, O_TYRE_F] = f_tyre
    out[i, O_STUCK] = 1.0 if stuck else 0.0
    return zb, vb, zw, vw, valve, xv, vv, r_end, stuck, slip_dir, ab, aw, av, f_stick


@njit(cache=True, error_model="numpy")
def plant_step(state, p, spring, damper, setpoint, command, out):
    """Advance `state` by len(setpoint) samples; row i of `out` is the plant at the end of sample i.

    setpoint[i]: vibrator set-point (m) at the end of sample i; command[i]: damping command in [0, 1]
    held over sample i (NaN counts as 0). `spring` is a (2, n) table, `damper` a (3, n) table
    (velocity, force at min, force at max).

    Stick/slip transitions are located inside a substep: when the relative velocity reverses (or
    the stick force passes breakaway) the substep is redone up to the interpolated instant, the
    friction mode is switched there, and the rest of the substep runs in the new mode.
    """
    c = plant_begin(state, p, spring, damper)
    for i in range(setpoint.shape[0]):
        c = plant_sample(c, p, spring, damper, setpoint[i], command[i], out, i)
    plant_end(state, c)
    return state, out


def rest_state(valve: float = 0.0) -> np.ndarray:
    """The plant at rest at the static equilibrium, suspension stuck by friction."""
    state = np.zeros(N_STATE)
    state[S_VALVE] = valve
    state[S_STUCK] = 1.0
    state[S_SLIP_DIR] = 1.0
    return state
