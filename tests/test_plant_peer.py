"""The benchmarks' compiled peer (bench/plant_lsoda.py: numbalsoda's LSODA on the kernel's right-hand
side, friction switching located by bisection) integrates the same model as the tight-tolerance
reference, on inputs drawn across the band, amplitudes and damping switch rates: a speed ratio
against it means something only if it is right."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench import plant_lsoda
from bench.plant_reference import ReferencePlant
from hil.plant import Plant

pytestmark = pytest.mark.timeout(300)

if not plant_lsoda.available():
    if os.environ.get("RIG_REQUIRE_BENCH_PEERS"):  # CI installs it (.ci/run, make tools): missing is a failure
        raise RuntimeError("numbalsoda is not installed although RIG_REQUIRE_BENCH_PEERS is set "
                           "(apt-get install gfortran cmake; pip install -e '.[bench]')")
    pytest.skip("numbalsoda is not installed (`make tools` installs it): the compiled peer is not tested",
                allow_module_level=True)

FS = 1000.0


# body acceleration (m/s^2), suspension and tyre deflection (m), and the least RMS each error is
# relative to: a suspension held by friction all along does not deflect at all
COMPARED = {0: 1e-3, 2: 1e-6, 3: 1e-6}


def _rms_error(out: np.ndarray, ref: np.ndarray) -> float:
    """The worst of the compared signals' RMS error, relative to the reference's RMS."""
    return max(float(np.sqrt(np.mean((out[:, c] - ref[:, c]) ** 2)) / max(np.sqrt(np.mean(ref[:, c] ** 2)), floor))
               for c, floor in COMPARED.items())


def _input(frequency_hz: float, amplitude_m: float, switch_s: float, duration_s: float):
    """A sine inside the vibrator's envelope (0.5 m/s, 50 m/s^2: the profiles keep to it, and past it
    the servo saturates, which neither the reference nor the peer models), damping switched on and off."""
    w = 2 * np.pi * frequency_hz
    amplitude_m = min(amplitude_m, 0.8 * 0.5 / w, 0.8 * 50.0 / w**2)
    t = np.arange(int(duration_s * FS)) / FS
    fade = np.minimum(1.0, t / 0.1)  # from rest, as the profiles start
    setpoint = amplitude_m * fade * np.sin(2 * np.pi * frequency_hz * t)
    command = ((t // switch_s) % 2).astype(float)
    return setpoint, command


@settings(max_examples=6, deadline=None)
@given(frequency_hz=st.floats(0.8, 18.0), amplitude_m=st.floats(0.001, 0.006), switch_s=st.floats(0.05, 0.5))
def test_the_compiled_peer_agrees_with_the_reference(mock_config, frequency_hz, amplitude_m, switch_s):
    setpoint, command = _input(frequency_hz, amplitude_m, switch_s, 1.0)
    plant = Plant(mock_config.plant, FS)
    ref = ReferencePlant(plant.params, plant.spring, plant.damper).simulate(
        setpoint, command, "DOP853", rtol=1e-10, atol=1e-13, per_sample=True)
    tight = plant_lsoda.simulate(plant.params, plant.spring, plant.damper, setpoint, command, 1e-8, 1e-11)
    loose = plant_lsoda.simulate(plant.params, plant.spring, plant.damper, setpoint, command, 1e-4, 1e-7)
    assert _rms_error(tight, ref) < 1e-5  # the same model, integrated well
    assert _rms_error(tight, ref) < _rms_error(loose, ref)  # and its tolerance is what sets its error


def test_friction_switches_are_located_not_stepped_over(mock_config):
    """A slow, small input keeps the suspension stuck and slipping in turn: the peer follows the
    reference through every switch of the friction mode."""
    setpoint, command = _input(1.5, 0.002, 0.3, 1.5)
    plant = Plant(mock_config.plant, FS)
    ref = ReferencePlant(plant.params, plant.spring, plant.damper).simulate(
        setpoint, command, "DOP853", rtol=1e-10, atol=1e-13, per_sample=True)
    located = plant_lsoda.simulate(plant.params, plant.spring, plant.damper, setpoint, command, 1e-8, 1e-11)
    assert _rms_error(located, ref) < 1e-5
    kernel_stuck = plant.step(setpoint, command)[:, 15]  # the kernel's own stuck flag: the input does stick
    assert 0.05 < kernel_stuck.mean() < 0.95


@settings(max_examples=2, deadline=None)
@given(f0=st.floats(0.8, 2.0), f1=st.floats(3.0, 15.0), amplitude_m=st.floats(0.002, 0.005))
def test_the_closed_loop_on_the_peer_decides_as_lockstep_does(mock_config, f0, f1, amplitude_m):
    """The benchmark's closed-loop peer runs the lockstep loop's controller on its own integration:
    with a tight tolerance it must switch the damper as lockstep does (a step from below the first
    switching point, at max damping, to above it) and read the same wheel acceleration while the
    commands are the same.

    "As lockstep does" is the same switches, each within one sample: the two integrations differ by
    about 1e-5 m/s^2 (the kernel's RK4 at 1 ms), which moves the measured value across an ADC step
    (2.4e-3 m/s^2) in about one sample of 200, and a decision resting on those samples may come a
    sample earlier or later."""
    from hil.sensors import SensorChain
    from rig.closed_loop import PlantLoop
    from rig.strategies import make_damping

    t = np.arange(int(6.0 * FS)) / FS
    f = np.where(t < 3.0, f0, f1)
    w = 2 * np.pi * f
    a = np.minimum.reduce([np.full_like(t, amplitude_m), 0.8 * 0.5 / w, 0.8 * 50.0 / w**2]) * np.minimum(1.0, t / 0.1)
    setpoint = a * np.sin(np.cumsum(w) / FS)
    plant = Plant(mock_config.plant, FS)
    out = np.empty((len(t), len(plant.outputs)))
    u, *_ = PlantLoop(make_damping(mock_config, "adaptive", "safety")).run(plant, setpoint, 0.0, out,
                                                                          SensorChain(mock_config.sensors))
    peer, u_peer = plant_lsoda.simulate_closed(Plant(mock_config.plant, FS),
                                               make_damping(mock_config, "adaptive", "safety"),
                                               SensorChain(mock_config.sensors), setpoint, 1e-9, 1e-12)
    switches = np.flatnonzero(np.diff(u) != 0)
    peer_switches = np.flatnonzero(np.diff(u_peer) != 0)
    assert len(switches) >= 1
    assert len(peer_switches) == len(switches)
    assert np.all(np.abs(peer_switches - switches) <= 1), (peer_switches, switches)
    assert np.array_equal(u[switches + 1], u_peer[peer_switches + 1])  # to the same settings
    differ = np.flatnonzero(u != u_peer)
    until = differ[0] if len(differ) else len(u)  # the commands agree on every sample before this one
    rms = np.sqrt(np.mean(out[:until, 1] ** 2))
    assert np.max(np.abs(peer[:until, 1] - out[:until, 1])) < 0.01 * rms
