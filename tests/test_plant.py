"""The nonlinear plant's physics: rest, friction, bump stops, tyre lift-off, vibrator limits."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hil import plant_kernel as pk
from hil.plant import Plant
from hil.plant_config import PlantConfig

FS = 1000.0


def col(out, name):
    return out[:, pk.OUTPUTS.index(name)]


def sine(freq_hz, amp_m, seconds, fs=FS):
    t = np.arange(int(seconds * fs)) / fs
    ramp = np.clip(t / 1.0, 0, 1)
    return amp_m * ramp * np.sin(2 * np.pi * freq_hz * t)


def test_zero_input_keeps_the_plant_at_rest():
    plant = Plant(PlantConfig(), FS)
    out = plant.step(np.zeros(5000), np.zeros(5000))
    for name in ("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input", "z_body", "z_wheel"):
        assert np.all(col(out, name) == 0.0), name
    np.testing.assert_allclose(col(out, "tyre_force_n"), (365 + 41) * 9.81)
    assert np.all(col(out, "stuck") == 1.0)


def test_small_input_below_breakaway_keeps_the_suspension_stuck():
    # 0.1 mm at 1 Hz: the force across the suspension stays far below 100 N breakaway
    plant = Plant(PlantConfig(), FS)
    out = plant.step(sine(1.0, 1e-4, 5.0), np.zeros(5000))
    assert np.all(col(out, "stuck") == 1.0)
    assert np.all(col(out, "defl_susp") == 0.0)
    assert np.max(np.abs(col(out, "friction_force_n"))) < 100.0
    assert np.max(np.abs(col(out, "z_body"))) > 0.9e-4  # the body moves with the wheel


def _released_with_spring_force(force_n):
    """Start at rest with the suspension pre-deflected so the spring pushes with force_n."""
    config = PlantConfig()
    k = config.linear_stiffness_n_m()
    plant = Plant(config, FS)
    defl = force_n / k
    # body down by defl: the spring is compressed, the tyre and the wheel are at their static state
    plant.state[pk.S_Z_BODY] = -defl
    out = plant.step(np.zeros(3000), np.zeros(3000))
    return defl, out


def test_friction_holds_a_force_below_breakaway():
    defl, out = _released_with_spring_force(80.0)  # breakaway is 70 + 30 N
    np.testing.assert_allclose(col(out, "defl_susp"), defl, rtol=0, atol=1e-12)
    assert np.all(col(out, "stuck") == 1.0)


def test_friction_gives_way_above_breakaway():
    defl, out = _released_with_spring_force(300.0)
    assert col(out, "stuck")[0] == 0.0
    final = col(out, "defl_susp")[-1]
    assert abs(final) < 0.8 * defl  # it slid back
    # and it ends stuck with a residual spring force no larger than the breakaway force
    assert col(out, "stuck")[-1] == 1.0
    assert abs(col(out, "spring_force_n")[-1]) <= 100.0 + 1e-6


def test_no_chatter_while_stuck():
    # a slow sine that makes the suspension stick at each reversal: once settled, the stuck flag
    # changes four times a period (stick and break away at each reversal), never sample by sample
    plant = Plant(PlantConfig(), FS)
    out = plant.step(sine(1.0, 0.01, 6.0), np.zeros(6000))
    changes = np.nonzero(np.diff(col(out, "stuck")))[0]
    assert np.min(np.diff(changes)) >= 5
    settled = changes[changes >= 2000]
    assert len(settled) == 16


def test_bump_stop_engages_beyond_its_gap():
    config = PlantConfig()
    k = config.linear_stiffness_n_m()
    gap = config.bump_stops.compression_gap_m
    # slow large input at the body resonance and maximum amplitude to reach the stops
    plant = Plant(dataclasses.replace(config, friction=dataclasses.replace(config.friction, coulomb_n=0.0,
                                                                          stribeck_n=0.0)), FS)
    out = plant.step(sine(1.26, 0.045, 20.0), np.zeros(20000))
    defl = col(out, "defl_susp")
    force = col(out, "spring_force_n")
    assert defl.max() > gap + 0.003
    inside = np.abs(defl) < gap
    np.testing.assert_allclose(force[inside], k * defl[inside], rtol=1e-9, atol=1e-9)
    beyond = defl > gap + 0.002
    expected = k * defl[beyond] + config.bump_stops.coefficient_n_m2 * (defl[beyond] - gap) ** 2
    np.testing.assert_allclose(force[beyond], expected, rtol=1e-9)
    assert np.all(force[beyond] > k * defl[beyond] + 500.0)


def test_tyre_lifts_off_with_zero_force_never_negative():
    config = PlantConfig()
    plant = Plant(config, FS)
    # at the wheel resonance with minimum damping the tyre deflection exceeds its static 13.7 mm
    out = plant.step(sine(14.0, 0.005, 5.0), np.zeros(5000))
    force = col(out, "tyre_force_n")
    assert force.min() == 0.0
    assert np.all(force >= 0.0)
    lifted = force == 0.0
    assert np.count_nonzero(lifted) > 10
    # it is off the ground exactly where the tyre spring and damper would pull
    pull = (config.tyre.stiffness_n_m * col(out, "defl_tyre")
            + config.tyre.damping_ns_m * (col(out, "v_input") - col(out, "v_wheel")))
    np.testing.assert_array_equal(lifted, pull + (365 + 41) * 9.81 <= 0.0)


def test_vibrator_stays_within_stroke_and_velocity():
    config = PlantConfig()
    plant = Plant(config, FS)
    setpoint = np.concatenate([np.zeros(100), np.full(2000, 0.2), np.full(2000, -0.2)])  # far beyond stroke
    out = plant.step(setpoint, np.zeros(len(setpoint)))
    assert np.max(np.abs(col(out, "x_input"))) <= config.vibrator.stroke_m + 1e-12
    assert np.max(np.abs(col(out, "v_input"))) <= config.vibrator.velocity_limit_m_s + 1e-12
    assert np.isclose(col(out, "x_input")[2000], config.vibrator.stroke_m)


def test_valve_follows_the_command_with_its_lag():
    plant = Plant(PlantConfig(), FS)
    out = plant.step(np.zeros(200), np.ones(200))
    valve = col(out, "damping_actual")
    # first-order lag, 10 ms: 63.2 % after one time constant (sample 10 ends at 11 ms)
    np.testing.assert_allclose(valve[9], 1 - np.exp(-1.0), rtol=1e-3)
    assert valve[-1] > 0.999


def test_nan_command_is_treated_as_minimum():
    plant = Plant(PlantConfig(), FS, initial_damping=1.0)
    out = plant.step(sine(3.0, 0.002, 1.0), np.full(1000, np.nan))
    assert np.all(np.isfinite(out))
    assert col(out, "damping_actual")[-1] < 1e-6


def test_block_size_does_not_change_the_result_and_state_replays():
    x = sine(5.0, 0.003, 3.0)
    u = (np.arange(3000) // 250 % 2).astype(float)
    whole = Plant(PlantConfig(), FS).step(x, u)
    plant = Plant(PlantConfig(), FS)
    parts = [plant.step(x[i:i + 7], u[i:i + 7]) for i in range(0, 3000, 7)]
    np.testing.assert_array_equal(np.vstack(parts), whole)
    # replay from a saved state
    plant = Plant(PlantConfig(), FS)
    plant.step(x[:1500], u[:1500])
    saved = plant.state.copy()
    first = plant.step(x[1500:], u[1500:])
    plant.state = saved
    np.testing.assert_array_equal(plant.step(x[1500:], u[1500:]), first)


@settings(max_examples=5, deadline=None)
@given(f_low=st.floats(1.0, 1.5), f_high=st.floats(3.0, 8.0), amp_m=st.floats(0.001, 0.005))
def test_the_closed_loop_steps_the_plant_the_block_kernel_steps(mock_config, f_low, f_high, amp_m):
    # lockstep's closed loop carries the plant between samples as plant_step does (the derivative at
    # the end of a sample is the first stage of the next): under the same commands, the same bits.
    # A step across safety's first point, so that the commands switch
    from hil.sensors import SensorChain
    from rig.closed_loop import PlantLoop
    from rig.strategies import make_damping

    t = np.arange(int(12.0 * FS)) / FS
    f = np.where(t < 6.0, f_low, f_high)
    x = amp_m * np.clip(t, 0.0, 1.0) * np.sin(2 * np.pi * np.cumsum(f) / FS)
    plant = Plant(mock_config.plant, FS)
    out = np.empty((len(x), pk.N_OUT))
    u, *_ = PlantLoop(make_damping(mock_config, "adaptive", "safety")).run(plant, x, 0.0, out,
                                                                          SensorChain(mock_config.sensors))
    assert np.count_nonzero(np.diff(u)) >= 1  # the commands switched: not a fixed run
    np.testing.assert_array_equal(Plant(mock_config.plant, FS).step(x, u), out)


@pytest.mark.parametrize("substeps", [1, 4])
def test_substeps_agree(substeps):
    x = sine(8.0, 0.002, 2.0)
    base = Plant(dataclasses.replace(PlantConfig(), substeps=8), FS).step(x, np.zeros(2000))
    out = Plant(dataclasses.replace(PlantConfig(), substeps=substeps), FS).step(x, np.zeros(2000))
    err = np.sqrt(np.mean((col(out, "defl_tyre") - col(base, "defl_tyre")) ** 2))
    assert err < 1e-3 * np.sqrt(np.mean(col(base, "defl_tyre") ** 2))


@settings(max_examples=10, deadline=None)
@given(freq_hz=st.floats(1.0, 20.0), amp_m=st.floats(0.001, 0.005))
def test_the_measured_accelerations_carry_no_alias_of_frictions_harmonics(mock_config, freq_hz, amp_m):
    """Friction's force jumps put harmonics up to the sample rate into both accelerations; an
    accelerometer read through a converter's anti-aliasing filter does not fold them down. Required:
    in steady state at minimum damping, with the tyre in contact, no line between 0.1 Hz and half the
    input's frequency reaches a quarter of the channel's ADC step in configs/mock.toml (below it, a
    line leaves no trace in the converter's output beyond its own quantisation). Sampled at the
    sample instants, 13.339 Hz at 1 mm put 0.037 m/s^2 into the wheel's at 0.43 Hz (15 steps), and
    9 Hz at 1 mm 3.1e-3 m/s^2 into the body's at 1 Hz."""
    w = 2 * np.pi * freq_hz
    amp_m = min(amp_m, 0.8 * 0.5 / w, 0.8 * 50.0 / w**2)  # inside the vibrator's limits
    t = np.arange(int(30.0 * FS)) / FS
    out = Plant(mock_config.plant, FS).step(amp_m * np.clip(t, 0.0, 1.0) * np.sin(w * t), np.zeros(len(t)))
    steady = slice(int(10.0 * FS), None)
    # a tyre that lifts off is a real nonlinearity with real content below the input (13 Hz at
    # 3.9 mm: the body at 1.25 Hz, 4 % of its 13 Hz line, sampled either way)
    assume(col(out, "tyre_force_n")[steady].min() > 0.0)
    for channel, name in enumerate(("a_body", "a_wheel")):
        x = col(out, name)[steady]
        window = np.hanning(len(x))
        line = 2 * np.abs(np.fft.rfft(x * window)) / window.sum()  # a sine's amplitude, per bin
        f = np.fft.rfftfreq(len(x), 1 / FS)
        below = line[(f > 0.1) & (f < 0.5 * freq_hz)]
        assert below.max() < 0.25 * mock_config.sensors.resolution[channel], (name, below.max())
