"""One controller: the real-time path (`update`, one sample at a time from Python) and the lockstep
path (the same kernel inside the compiled plant loop) take the same decisions on the same input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.channels import CRITERIA, MODES
from daq.session import open_session, read_group
from rig.config import load_config
from rig.lockstep import run_lockstep
from rig.strategies import make_damping

from .conftest import CONFIGS

pytestmark = pytest.mark.timeout(300)


def lockstep_then_replay(tmp_path, damping: str, criterion: str, frequencies_hz: list[float], amplitude_m: float):
    """A lockstep session of steps, then its measured signals fed through a fresh controller's
    `update` as the real-time loop feeds them; both sides' decisions."""
    overrides = [f"profile.frequencies_hz={frequencies_hz}", f"profile.amplitude_m={amplitude_m}",
                 "profile.settle_s=2.5", "profile.measure_s=2.0"]
    config = load_config(CONFIGS / "mock.toml", overrides, profile="stepped")
    path = tmp_path / f"{damping}.h5"
    run_lockstep(config, path, make_damping(config, damping, criterion))
    with open_session(path) as f:
        sig, est, ctl = read_group(f, "signals"), read_group(f, "estimates"), read_group(f, "control")
    ctrl = make_damping(config, damping, criterion)
    n = len(sig["time"])
    u, freq, valid = np.empty(n), np.empty(n), np.empty(n, dtype=bool)
    for i in range(n):
        d = ctrl.update(float(sig["time"][i]), float(sig["a_wheel"][i]), float(sig["a_body"][i]),
                        float(sig["defl_susp"][i]))
        u[i], freq[i], valid[i] = d.u, d.frequency_hz, d.valid
    return ctrl, (est, ctl), (u, freq, valid)


@settings(max_examples=3, deadline=None)
@given(f1=st.floats(0.9, 1.5), f2=st.floats(2.0, 9.0), amplitude_mm=st.floats(1.0, 5.0),
       criterion=st.sampled_from(["safety", "comfort"]))
def test_real_time_and_lockstep_take_the_same_decisions(tmp_path_factory, f1, f2, amplitude_mm, criterion):
    tmp = tmp_path_factory.mktemp("same")
    ctrl, (est, ctl), (u, freq, valid) = lockstep_then_replay(tmp, "adaptive", criterion, [round(f1, 3), round(f2, 3)],
                                                              amplitude_mm / 1000)
    np.testing.assert_array_equal(freq, est["frequency_hz"])
    np.testing.assert_array_equal(valid, est["valid"])
    # lockstep logs the command in force: the one decided on the sample before
    np.testing.assert_array_equal(u[:-1], ctl["damping"][1:])
    assert ctl["damping"][0] == 0.0
    assert set(ctl["criterion"]) == {CRITERIA.index(criterion)} and set(ctl["mode"]) == {MODES.index("adaptive")}
    # the steps cross both criteria's first point (about 1.7 Hz) above the gate: the comparison saw
    # switching, not one flat command
    assert ctrl.switches >= 1


def test_skyhook_logs_no_criterion_and_decides_alike(tmp_path):
    ctrl, (est, ctl), (u, freq, valid) = lockstep_then_replay(tmp_path, "skyhook", "safety", [1.2, 6.0], 0.002)
    np.testing.assert_array_equal(u[:-1], ctl["damping"][1:])
    assert ctrl.criterion_in_force == "none" and set(ctl["criterion"]) == {CRITERIA.index("none")}
    assert 0 < np.mean(ctl["damping"]) < 1  # it switched both ways


def test_a_fixed_command_runs_no_identifier(tmp_path):
    ctrl, (est, ctl), (u, freq, valid) = lockstep_then_replay(tmp_path, "max", "safety", [2.0], 0.001)
    assert np.all(u == 1.0) and np.all(ctl["damping"] == 1.0)
    assert np.all(np.isnan(est["frequency_hz"])) and not est["valid"].any()  # as in a real-time session
    assert math.isnan(ctrl.update(0.0, 1.0, 0.0, 0.0).frequency_hz)


def test_a_lost_sample_bridged_with_fill_keeps_the_identifier_on_time(mock_config):
    # the identifier counts time in samples: a gap filled in keeps the estimate right, a gap
    # skipped reads the input that much faster
    fs = mock_config.session.sample_rate_hz
    t = np.arange(int(6 * fs)) / fs
    a = -(2 * np.pi * 3.0) ** 2 * 1e-3 * np.sin(2 * np.pi * 3.0 * t)
    filled, skipped = make_damping(mock_config, "adaptive"), make_damping(mock_config, "adaptive")
    for i in range(len(t)):
        lost = i % 10 == 5
        if lost:
            filled.fill(float(a[i]), 0.0)
        else:
            filled.update(float(t[i]), float(a[i]), 0.0, 0.0)
            last_skipped = skipped.update(float(t[i]), float(a[i]), 0.0, 0.0)
    last_filled = filled.update(float(t[-1]), float(a[-1]), 0.0, 0.0)
    assert last_filled.frequency_hz == pytest.approx(3.0, rel=0.01)
    assert last_skipped.frequency_hz == pytest.approx(3.0 / 0.9, rel=0.02)
