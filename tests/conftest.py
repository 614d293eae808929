"""Shared fixtures: the shipped configuration and small, fast variants of it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from rig.config import load_config

# CI draws the same cases on every run (.ci/run sets HYPOTHESIS_PROFILE=ci); locally they vary
settings.register_profile("ci", derandomize=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "configs"


@pytest.fixture(scope="session")
def mock_config():
    return load_config(CONFIGS / "mock.toml")


@pytest.fixture(scope="session")
def short_mock_run(tmp_path_factory) -> Path:
    """The directory of one short `rig run` on mock hardware with the .rrd sink (3 s plus the taper),
    shared by the tests that read its files back."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("run") / "s"
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--out", str(out), "--duration", "3",
                           "--viewer", "rrd"], cwd=REPO, capture_output=True, text=True, timeout=100)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="session")
def short_study(tmp_path_factory) -> tuple[Path, str]:
    """One short `rig study` (safety; six frequencies around and between both switching points, 6 s to
    settle, 2 s measured, 4 s of random road) and what it printed, shared by the tests of the study and
    of its report (a study is about a minute of sessions)."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("study") / "study"
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "study", "--criterion", "safety", "--out", str(out),
                           "--frequencies", "1.0,1.3,2.5,5.0,13.0,17.0", "--settle", "6", "--measure", "2",
                           "--random-duration", "4"], cwd=REPO, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr
    return out, proc.stdout


@pytest.fixture
def configs_dir() -> Path:
    return CONFIGS


def offline_identifier_lag_periods(t0_s: float, t1_s: float, duration_s: float) -> float:
    """How late (in periods of the input) the configured identifier reads the default sweep between t0
    and t1, measured offline:
    the same closed loop in lockstep on the same input, the lag that best aligns its estimate with the
    input's frequency. Real-time tests compare with the truth this long ago, so that they judge the
    real-time path (frames, gaps, clock) and not the identifier's own latency, which a period estimate
    out of a low-pass channel has (about 1.1 periods at 1 Hz)."""
    import dataclasses

    import numpy as np

    from hil.profiles import make_profile
    from rig import robustness as rb
    from rig.strategies import make_damping

    config = load_config(CONFIGS / "mock.toml")
    config = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=duration_s))
    fs = config.session.sample_rate_hz
    sim = rb.simulate(config, make_damping(config, "adaptive"))
    truth = make_profile(config.profile, fs, config.plant.vibrator).generate(0, len(sim["time"])).frequency_hz
    t = sim["time"]
    m = (t > t0_s) & (t < t1_s) & np.isfinite(sim["f_est"])
    f_now = np.interp(t[m], t, truth)
    lags = np.linspace(0.0, 2.0, 201)
    errors = [np.median(np.abs(sim["f_est"][m] / np.interp(t[m] - lag / f_now, t, truth) - 1.0)) for lag in lags]
    return float(lags[int(np.argmin(errors))])
