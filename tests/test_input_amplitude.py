"""The input amplitude read from the tyre force (controller.input_amplitude), on the mock's plant and
sensors: where a reading is given it is the input's amplitude, it is given where the tyre stays on
the road, and a step does not make it read another input's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from controller import input_amplitude
from controller.dsp import within_factor
from controller.input_amplitude import WINDOW_PERIODS
from daq.session import open_session, read_group
from rig.config import load_config
from rig.lockstep import run_lockstep
from rig.strategies import linearised, make_damping

from .conftest import CONFIGS

pytestmark = pytest.mark.timeout(300)

# a settled reading within 5 % of the input, the accuracy the lock-in is specified to (its docstring);
# while the modes ring after the fade-in or a step, within 15 %, a bound on gross errors (the tyre
# leaving the road read -31 %, a window mixing two inputs several times the input): the lock-in
# takes a transient near the input's frequency for the input (a free response's displacement is not
# -a / w^2), and the wheel mode at minimum damping rings for a few tenths of a second (tau ~ 0.16 s)
TOLERANCE = 0.05
TRANSIENT_TOLERANCE = 0.15
LOG_FREQUENCY = st.floats(math.log(0.5), math.log(20.0)).map(lambda x: round(math.exp(x), 4))


def session(tmp_path, damping, frequencies_hz, amplitude_m, settle_s, measure_s=2.0):
    """A lockstep stepped sine on the mock (its sensors' noise, offsets and quantisation); the signals,
    the estimates, and the configuration."""
    overrides = [f"profile.frequencies_hz={[round(f, 4) for f in frequencies_hz]}",
                 f"profile.amplitude_m={amplitude_m}", f"profile.settle_s={settle_s}", f"profile.measure_s={measure_s}"]
    config = load_config(CONFIGS / "mock.toml", overrides, profile="stepped")
    path = tmp_path / "s.h5"
    run_lockstep(config, path, make_damping(config, damping, "safety"))
    with open_session(path) as f:
        sig, est = read_group(f, "signals"), read_group(f, "estimates")
    path.unlink()
    return sig, est, config


def readings(config, f_hz, sig):
    lp = linearised(config.plant)
    c = config.controller
    p, s = input_amplitude.make(config.session.sample_rate_hz, c.min_frequency_hz, c.max_frequency_hz,
                                lp.M, lp.m, lp.k_m, lp.c_m, config.plant.gravity_m_s2)
    return np.array([input_amplitude.step(s, p, float(f), float(aw), float(ab))
                     for f, aw, ab in zip(f_hz, sig["a_wheel"], sig["a_body"], strict=True)])


def input_amplitude_of(sig, f_hz, t0, t1):
    """The input displacement's fundamental over whole periods ending at t1, from t0 on (the
    vibrator's real input, which its velocity limit may hold below the set-point)."""
    t = sig["time"]
    periods = math.floor((t1 - t0) * f_hz)
    inside = (t >= t1 - periods / f_hz) & (t < t1)
    x = sig["x_input"][inside]
    return 2.0 * abs(np.mean((x - np.mean(x)) * np.exp(-2j * math.pi * f_hz * t[inside])))


def tyre_unloaded_share(config, sig):
    """The smallest tyre force over the signals as a share of the static load (below 0: contact lost)."""
    k, c = config.plant.tyre.stiffness_n_m, config.plant.tyre.damping_ns_m
    fs = config.session.sample_rate_hz
    load = (config.plant.sprung_mass_kg + config.plant.unsprung_mass_kg) * config.plant.gravity_m_s2
    force = load + k * sig["defl_tyre"] + c * np.gradient(sig["defl_tyre"]) * fs
    return np.min(force) / load


@settings(max_examples=12, deadline=None)
@given(f_hz=LOG_FREQUENCY, amplitude_mm=st.floats(1.0, 5.0), damping=st.sampled_from(["min", "max"]))
def test_a_steady_input_is_read_to_within_the_tolerance(tmp_path_factory, f_hz, amplitude_mm, damping):
    measure_s = 2.0
    settle = 5.0 + 2.0 / f_hz  # the start's transients gone, then a whole window
    sig, _, config = session(tmp_path_factory.mktemp("steady"), damping, [f_hz], amplitude_mm / 1000, settle,
                             measure_s)
    end = settle + measure_s  # then the input fades out
    truth = input_amplitude_of(sig, f_hz, settle, end)
    out = readings(config, np.full(len(sig["time"]), f_hz), sig)
    # from the first window wholly after the fade-in (during it the input has no one amplitude)
    t = sig["time"]
    ringing = out[(t >= config.profile.fade_s + 2.0 / f_hz + 0.01) & (t < settle)]
    ringing = ringing[ringing > 0.0]
    assert np.all(np.abs(ringing / truth - 1.0) <= TRANSIENT_TOLERANCE), (
        f"readings {ringing.min():.5f}..{ringing.max():.5f} m for an input of {truth:.5f} m")
    measured = (t >= settle) & (t < end)
    settled = out[measured]
    read = settled > 0.0
    assert np.all(np.abs(settled[read] / truth - 1.0) <= TOLERANCE), (
        f"settled readings {settled[read].min():.5f}..{settled[read].max():.5f} m for an input of {truth:.5f} m")
    # where the tyre stays well on the road, readings are given
    if tyre_unloaded_share(config, {k: v[measured] for k, v in sig.items()}) > 0.3:
        assert np.mean(read) >= 0.9, f"only {np.mean(read):.0%} of the measured part read"


@settings(max_examples=10, deadline=None)
@given(f1=LOG_FREQUENCY, f2=LOG_FREQUENCY, amplitude_mm=st.floats(1.0, 5.0))
def test_after_a_step_no_reading_is_of_another_input(tmp_path_factory, f1, f2, amplitude_mm):
    # fed the identifier's estimate, as the controller feeds it: it lags the step, and the window
    # then holds the new input demodulated at the old frequency. Readings taken while the estimate
    # is of neither input (an identifier locked onto stick/slip's harmonics) are the identifier's
    # failure, not the lock-in's: left out
    assume(not within_factor(f1, f2, 1.3))
    settle = 6.0
    sig, est, config = session(tmp_path_factory.mktemp("step"), "adaptive", [f1, f2], amplitude_mm / 1000, settle)
    step_s = settle + 2.0
    truths = [input_amplitude_of(sig, f1, settle, step_s), input_amplitude_of(sig, f2, step_s + settle, 2 * step_s)]
    f_est = est["frequency_hz"]
    out = readings(config, f_est, sig)
    t = sig["time"]
    of_an_input = np.zeros(len(t), dtype=bool)
    for f in (f1, f2):
        of_an_input |= np.abs(f_est / f - 1.0) <= 0.1
    spans = ((TRANSIENT_TOLERANCE, (step_s, step_s + settle)), (TOLERANCE, (step_s + settle, 2 * step_s)))
    for tolerance, span in spans:
        after = out[(t >= span[0]) & (t < span[1]) & of_an_input]
        read = after[after > 0.0]
        lo, hi = min(truths) * (1.0 - tolerance), max(truths) * (1.0 + tolerance)
        assert np.all((read >= lo) & (read <= hi)), (
            f"{f1:.3f} -> {f2:.3f} Hz, {span[0]:.1f}-{span[1]:.1f} s: readings {read.min():.5f}..{read.max():.5f} m, "
            f"inputs {truths}")


def test_no_reading_without_a_frequency_and_bad_parameters_are_refused():
    p, s = input_amplitude.make(1000.0, 0.5, 25.0, 365.0, 41.0, 200e3, 50.0)
    assert all(input_amplitude.step(s, p, math.nan, 1.0, 0.1) == 0.0 for _ in range(5000))
    with pytest.raises(ValueError):
        input_amplitude.make(1000.0, 5.0, 1.0)
    with pytest.raises(ValueError):
        input_amplitude.make(1000.0, 0.5, 25.0, -1.0)


# the input's frequency read with a settled reading: within the switching policy's settled margin
# (0.5 %: configs/mock.toml's settled_hysteresis), since the policy's settled decisions take it for
# the estimate's mean (controller.policy), and a reading further off than the margin takes the band
# across a point from the wrong side
FREQUENCY_TOLERANCE = 0.005


@settings(max_examples=10, deadline=None)
@given(f_hz=LOG_FREQUENCY, amplitude_mm=st.floats(1.0, 5.0), damping=st.sampled_from(["min", "max"]),
       offset=st.floats(-0.04, 0.04), tau_s=st.floats(0.5, 3.0))
def test_the_input_frequency_read_with_a_reading_is_the_inputs_while_the_estimate_converges(
        tmp_path_factory, f_hz, amplitude_mm, damping, offset, tau_s):
    # an estimate off by `offset` converging on the input with time constant tau_s from the start of
    # the measured part, within the lock-in's tolerance (REF_TOL) throughout: as an identifier's mean
    # still converging after a step, which the demodulation follows
    settle = 5.0 + 2.0 / f_hz
    measure_s = 2.0 + 2.0 * WINDOW_PERIODS / f_hz
    sig, _, config = session(tmp_path_factory.mktemp("frequency"), damping, [f_hz], amplitude_mm / 1000, settle,
                             measure_s)
    t = sig["time"]
    f_est = f_hz * (1.0 + offset * np.exp(-np.clip(t - settle, 0.0, None) / tau_s))
    lp = linearised(config.plant)
    c = config.controller
    p, s = input_amplitude.make(config.session.sample_rate_hz, c.min_frequency_hz, c.max_frequency_hz,
                                lp.M, lp.m, lp.k_m, lp.c_m, config.plant.gravity_m_s2)
    f_read = np.zeros(len(t))
    for i in range(len(t)):
        if input_amplitude.step(s, p, float(f_est[i]), float(sig["a_wheel"][i]), float(sig["a_body"][i])) > 0.0:
            f_read[i] = s[input_amplitude.S_F_INPUT]
    # from two windows into the measured part (before it, the estimate was the input's all along)
    measured = (t >= settle + 2.0 * WINDOW_PERIODS / f_hz) & (t < settle + measure_s) & (f_read > 0.0)
    assume(np.any(measured))  # a tyre off the road gives no reading
    errors = f_read[measured] / f_hz - 1.0
    assert np.all(np.abs(errors) <= FREQUENCY_TOLERANCE), (
        f"{f_hz} Hz, {amplitude_mm:.2f} mm, {damping}, estimate {offset:+.1%} converging over {tau_s:.2f} s: "
        f"the input's frequency read {errors.min():+.3%} .. {errors.max():+.3%} off")


@settings(max_examples=8, deadline=None)
@given(f_hz=st.floats(math.log(10.0), math.log(18.0)).map(math.exp), amplitude_mm=st.floats(1.0, 3.0),
       switch_s=st.floats(0.3, 0.9))
def test_a_switch_s_ringing_does_not_move_the_reading(f_hz, amplitude_mm, switch_s):
    """Each switch near the wheel mode sets the wheel ringing at 13-14 Hz, which a lock-in of the
    wheel's and body's phasors took in with the input (14.394 Hz at 2 mm read 1.14-4.43 mm for 0.4 s
    after every switch, and the schedule's points moved with it): the road's acceleration, in which
    the free vibrations cancel, is read instead. With the damper switched every switch_s, every
    reading given is the input's within the settled tolerance."""
    from hil.plant import Plant

    config = load_config(CONFIGS / "mock.toml")
    fs = config.session.sample_rate_hz
    n = int(8.0 * fs)
    t = np.arange(n) / fs
    setpoint = amplitude_mm * 1e-3 * np.sin(2 * np.pi * f_hz * t) * np.minimum(t / 0.5, 1.0)
    u = (np.floor(t / switch_s) % 2).astype(float)
    out = Plant(config.plant, fs).step(setpoint, u)
    col = {name: i for i, name in enumerate(Plant.outputs)}
    sig = {name: out[:, col[name]] for name in ("x_input", "a_wheel", "a_body", "defl_tyre")} | {"time": t}
    assume(tyre_unloaded_share(config, sig) > 0.1)  # (the tyre on the road throughout)
    amp = readings(config, np.full(n, f_hz), sig)
    given_ = (t >= 3.0) & (amp > 0.0)  # after the fade-in's ringing: every reading is across switches
    assume(np.count_nonzero(given_) > 0)
    true = input_amplitude_of(sig, f_hz, 3.0, t[-1])
    errors = amp[given_] / true - 1.0
    assert np.all(np.abs(errors) <= TOLERANCE), (f"{f_hz:.3f} Hz, {amplitude_mm:.2f} mm, switched every "
                                                 f"{switch_s:.2f} s: read {errors.min():+.1%} .. {errors.max():+.1%}")
