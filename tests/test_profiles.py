"""Input profiles: deterministic, within the vibrator's limits, the truth they report, ISO 8608 levels."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import welch

from hil.plant_config import VibratorConfig
from hil.profiles import (
    ChirpProfileConfig,
    RoadProfileConfig,
    SineProfileConfig,
    SteppedSineProfileConfig,
    make_profile,
    vibrator_amplitude_limit_m,
)

FS = 1000.0
VIB = VibratorConfig()


def whole(config):
    p = make_profile(config, FS, VIB)
    return p, p.generate(0, p.n_samples)


@pytest.mark.parametrize("config", [SineProfileConfig(), SteppedSineProfileConfig(), ChirpProfileConfig(),
                                    RoadProfileConfig(duration_s=20.0)], ids=lambda c: c.kind)
def test_blocks_equal_the_whole_and_the_input_starts_and_ends_at_rest(config):
    p, b = whole(config)
    for start, n in ((0, 1), (777, 1000), (p.n_samples - 5, 5)):
        np.testing.assert_array_equal(p.generate(start, n).setpoint_m, b.setpoint_m[start:start + n])
    assert b.setpoint_m[0] == 0.0
    assert abs(b.setpoint_m[-1]) < 1e-6
    # no step anywhere: at most what 0.5 m/s moves in a sample (a random road may ask a little more;
    # the vibrator's own limits then clip it and the session counts it)
    allowed = 1.5 if config.kind == "road" else 1.0
    assert np.max(np.abs(np.diff(b.setpoint_m))) < allowed * VIB.velocity_limit_m_s / FS
    after = p.generate(p.n_samples, 10)
    assert np.all(after.setpoint_m == 0.0) and np.all(np.isnan(after.frequency_hz))


@pytest.mark.parametrize("config", [SineProfileConfig(amplitudes_m=[0.05, 0.05]),
                                    SteppedSineProfileConfig(amplitude_m=0.05, frequencies_hz=[1.0, 5.0, 20.0]),
                                    ChirpProfileConfig(amplitude_m=0.05)], ids=lambda c: c.kind)
def test_amplitude_is_limited_to_what_the_vibrator_can_follow(config):
    _, b = whole(config)
    valid = np.isfinite(b.frequency_hz)
    limit = vibrator_amplitude_limit_m(b.frequency_hz[valid], VIB)
    assert np.all(b.amplitude_m[valid] <= limit + 1e-15)
    assert np.all(np.abs(b.setpoint_m[valid]) <= b.amplitude_m[valid] + 1e-15)
    w = 2 * np.pi * b.frequency_hz[valid]
    assert np.all(b.amplitude_m[valid] * w <= VIB.velocity_limit_m_s)
    assert np.all(b.amplitude_m[valid] * w**2 <= VIB.acceleration_limit_m_s2)


@pytest.mark.parametrize("interpolation", ["log", "linear"])
def test_sine_phase_is_the_integral_of_the_frequency(interpolation):
    config = SineProfileConfig(times_s=[0.0, 10.0, 25.0], frequencies_hz=[0.5, 8.0, 3.0],
                               amplitudes_m=[0.002, 0.002, 0.001], interpolation=interpolation, fade_s=0.0,
                               limit_to_vibrator=False)
    _, b = whole(config)
    # integrate the reported frequency numerically (trapezoid) and rebuild the signal
    phase = 2 * np.pi * np.concatenate([[0.0], np.cumsum(0.5 * (b.frequency_hz[1:] + b.frequency_hz[:-1]) / FS)])
    rebuilt = b.amplitude_m * np.sin(phase)
    assert np.max(np.abs(rebuilt - b.setpoint_m)) < 1e-3 * 0.002


def test_stepped_sine_truth_and_steps():
    config = SteppedSineProfileConfig(frequencies_hz=[1.0, 4.0], amplitude_m=0.002, settle_s=3.0, measure_s=2.0)
    p, b = whole(config)
    steps = p.steps()
    assert [(s.frequency_hz, s.start_s, s.measure_start_s, s.end_s) for s in steps] == [
        (1.0, 0.0, 3.0, 5.0), (4.0, 5.0, 8.0, 10.0)]
    assert np.all(b.frequency_hz[:5000] == 1.0) and np.all(b.frequency_hz[5000:10000] == 4.0)
    # whole periods in each measuring window: the set-point's mean there is zero
    assert abs(b.setpoint_m[3000:5000].mean()) < 1e-9


def test_chirp_frequency_is_logarithmic():
    config = ChirpProfileConfig(start_hz=1.0, stop_hz=16.0, duration_s=40.0)
    _, b = whole(config)
    assert b.frequency_hz[10000] == pytest.approx(2.0)
    assert b.frequency_hz[30000] == pytest.approx(8.0)


def test_road_is_deterministic_for_a_seed():
    a = whole(RoadProfileConfig(duration_s=10.0, seed=3))[1].setpoint_m
    b = whole(RoadProfileConfig(duration_s=10.0, seed=3))[1].setpoint_m
    c = whole(RoadProfileConfig(duration_s=10.0, seed=4))[1].setpoint_m
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_a_road_synthesised_once_is_the_road_synthesised_again_and_cannot_be_changed():
    from hil import profiles

    config = RoadProfileConfig(duration_s=10.0, seed=7, road_class="C")
    cached = whole(config)[1].setpoint_m
    profiles._road.cache_clear()
    fresh = whole(config)[1].setpoint_m
    np.testing.assert_array_equal(cached, fresh)
    road = profiles._road(config, 1000.0, 10_000)
    with pytest.raises(ValueError, match="read-only"):
        road[0] = 1.0
    # another sample rate is another synthesis, not a slice of the cached one
    assert profiles._road(config, 500.0, 5_000) is not road


@pytest.mark.parametrize(("road_class", "speed"), [("B", 20.0), ("C", 10.0)])
def test_road_spectrum_follows_iso_8608(road_class, speed):
    config = RoadProfileConfig(road_class=road_class, speed_m_s=speed, duration_s=200.0, fade_s=0.0)
    _, b = whole(config)
    f, psd = welch(b.setpoint_m, fs=FS, nperseg=8192)
    band = (f > 1.0) & (f < 20.0)
    g_d = {"B": 64e-6, "C": 256e-6}[road_class]
    expected = g_d * (f[band] / (speed * 0.1)) ** -2 / speed
    ratio = psd[band] / expected
    assert np.median(ratio) == pytest.approx(1.0, rel=0.1)
    assert np.all(psd[(f > 35.0)] < 1e-6 * psd[band].max())  # band-limited
