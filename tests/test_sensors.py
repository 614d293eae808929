"""The sensor chain: noise, offset and ADC step as configured, and refused when malformed."""

from __future__ import annotations

import numpy as np
import pytest

from hil.sensors import SensorChain, SensorConfig


def test_noise_offset_and_quantisation_as_configured():
    cfg = SensorConfig(noise_std=[0.01, 0.0, 0.0, 0.0, 0.0], offset=[0.0, 0.5, 0.0, 0.0, 0.0],
                       resolution=[0.0, 0.0, 1e-3, 0.0, 0.0])
    true = np.zeros((20000, 5))
    true[:, 2] = np.linspace(-0.01, 0.01, 20000)
    v = SensorChain(cfg).measure(true)
    assert np.std(v[:, 0]) == pytest.approx(0.01, rel=0.03)
    assert np.all(v[:, 1] == 0.5)
    assert np.allclose(v[:, 2] / 1e-3, np.round(v[:, 2] / 1e-3))
    assert np.max(np.abs(v[:, 2] - true[:, 2])) <= 0.5e-3 + 1e-12
    assert np.all(v[:, 3:] == 0.0)
    assert np.all(true[:, 0] == 0.0)  # the truth is not touched


def test_ideal_sensors_change_nothing():
    true = np.random.default_rng(0).normal(size=(100, 5))
    assert np.array_equal(SensorChain(SensorConfig()).measure(true), true)


@pytest.mark.parametrize("kwargs", [{"noise_std": [0.1] * 4}, {"noise_std": [-1.0] + [0.0] * 4},
                                    {"resolution": [0.0] * 4 + [-1e-3]}])
def test_malformed_chains_are_refused(kwargs):
    with pytest.raises(ValueError):
        SensorConfig(**kwargs)
