"""`rig sim` and the demo: a lockstep session file that follows the contract."""

from __future__ import annotations

import datetime as dt
import re
import tomllib

import numpy as np
import pytest

from daq.channels import CRITERIA, GROUPS, MODES, TRUTH_INPUT, TRUTH_STATES
from daq.session import open_session, read_group
from rig.cli import main
from rig.config import build_config


def lockstep_demo_arguments(out):
    """The lockstep twin of the demo: the default sweep with the paper's adaptive damping."""
    return ["sim", "--damping", "adaptive", "--out", str(out)]


def check_contract(path, duration_s, fs=1000.0):
    with open_session(path) as f:
        a = f.attrs
        assert a["format"] == "rig-session" and a["format_version"] == 2
        assert a["mode"] == "lockstep" and a["backend"] == "mock"
        assert a["sample_rate_hz"] == fs
        assert a["software_version"]
        created = dt.datetime.fromisoformat(a["created"].replace("Z", "+00:00"))
        assert created.tzinfo is not None
        build_config(tomllib.loads(a["config_toml"]), {}, "config_toml")  # the resolved config, valid
        n = int(round(duration_s * fs))
        for group in ("signals", "control"):
            for c in GROUPS[group]:
                ds = f[f"{group}/{c.name}"]
                assert ds.shape == (n,), c.name
                assert ds.attrs["unit"] == c.unit
        assert all(ds.shape == (0,) for ds in f["timing"].values())  # no real-time ticks in lockstep
        for c in GROUPS["estimates"]:
            assert f[f"estimates/{c.name}"].shape in ((0,), (n,))  # empty without an identifier
        for c in TRUTH_INPUT + TRUTH_STATES:
            assert f[f"truth/{c.name}"].shape == (n,)
        sig = read_group(f, "signals")
        np.testing.assert_allclose(sig["time"], np.arange(n) / fs)
        for name in ("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input"):
            assert np.all(np.isfinite(sig[name])) and np.std(sig[name]) > 0, name
        events = f["events"][()]
        assert events[0]["message"].decode().startswith("session started")
        assert events[-1]["message"].decode().startswith("session finished")
        return read_group(f, "control"), read_group(f, "truth"), sig


def test_adaptive_sweep_writes_a_session_per_the_contract(tmp_path, capsys):
    out = tmp_path / "demo" / "session.h5"
    assert main(lockstep_demo_arguments(out)) == 0
    printed = capsys.readouterr().out
    assert "a_body" in printed and "samples" in printed and str(out) in printed
    control, truth, sig = check_contract(out, duration_s=41.0)
    # the demo runs the paper's method: adaptive damping, safety criterion, zero-crossing identifier
    assert np.all(control["mode"] == MODES.index("adaptive"))
    assert np.all(control["criterion"] == CRITERIA.index("safety"))
    with open_session(out) as f:
        est = read_group(f, "estimates")
    settled = est["valid"] & (np.arange(len(est["valid"])) > 5000) & (truth["frequency_hz"] < 19.0)
    err = np.abs(est["frequency_hz"][settled] / truth["frequency_hz"][settled] - 1)
    assert np.median(err) < 0.05
    # max damping below the first safety point, min between, max above the second
    f_true = truth["frequency_hz"]
    assert np.mean(control["damping"][(f_true > 0.8) & (f_true < 1.5)]) > 0.9
    assert np.mean(control["damping"][(f_true > 2.5) & (f_true < 9.0)]) < 0.1
    assert np.mean(control["damping"][(f_true > 12.0) & (f_true < 19.0)]) > 0.9
    # the default sweep: 0.5 Hz rising to 20 Hz, log in time
    assert truth["frequency_hz"][0] == pytest.approx(0.5)
    assert truth["frequency_hz"][40000] == pytest.approx(20.0)
    assert truth["frequency_hz"][20000] == pytest.approx(np.sqrt(0.5 * 20.0), rel=1e-3)
    # the plant saw the vibrator's actual motion: the servo follows its set-point with a phase lag
    # (so they differ) but hardly any loss of amplitude up to 20 Hz
    assert np.max(np.abs(sig["x_input"] - truth["setpoint_m"])) > 1e-4
    rms = [np.sqrt(np.mean(v[35000:40000] ** 2)) for v in (sig["x_input"], truth["setpoint_m"])]
    assert rms[0] == pytest.approx(rms[1], rel=0.02)


def test_fixed_damping_and_duration(tmp_path):
    out = tmp_path / "s.h5"
    assert main(["sim", "--damping", "fixed:0.5", "--duration", "12", "--out", str(out)]) == 0
    control, truth, _ = check_contract(out, duration_s=12.0)
    assert np.all(control["damping"] == 0.5)
    assert np.all(control["mode"] == MODES.index("fixed"))
    # the valve follows the command with its lag, starting where the session put it
    assert truth["damping_actual"][-1] == pytest.approx(0.5)


def test_summary_rms_matches_the_file(tmp_path, mock_config):
    import dataclasses

    from hil.sensors import SensorConfig
    from rig.lockstep import run_lockstep
    from rig.strategies import make_damping

    # the summary is of the plant's own signals; with ideal sensors the file's /signals are those
    ideal = dataclasses.replace(mock_config, sensors=SensorConfig())
    summary = run_lockstep(ideal, tmp_path / "s.h5", make_damping(ideal, "max"))
    with open_session(tmp_path / "s.h5") as f:
        for name, rms in summary.rms.items():
            assert rms == pytest.approx(float(np.sqrt(np.mean(f[f"signals/{name}"][()] ** 2))), rel=1e-9)
    # with the configured chain they are what the sensors read: the same motion, the noise, offset
    # and ADC step of the [sensors] table on top
    run_lockstep(mock_config, tmp_path / "m.h5", make_damping(mock_config, "max"))
    with open_session(tmp_path / "s.h5") as f, open_session(tmp_path / "m.h5") as g:
        for i, name in enumerate(("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input")):
            diff = g[f"signals/{name}"][()] - f[f"signals/{name}"][()]
            sensors = mock_config.sensors
            assert np.mean(diff) == pytest.approx(sensors.offset[i], abs=3 * sensors.resolution[i])
            expected = np.hypot(mock_config.sensors.noise_std[i], mock_config.sensors.resolution[i] / np.sqrt(12))
            assert np.std(diff) == pytest.approx(expected, rel=0.1)


@pytest.mark.parametrize("damping", ["medium", "fixed:1.5", "fixed:x", "fixed:nan"])
def test_bad_damping_is_refused(tmp_path, capsys, damping):
    assert main(["sim", "--damping", damping, "--out", str(tmp_path / "s.h5")]) == 2
    assert "damping" in capsys.readouterr().err
    assert not (tmp_path / "s.h5").exists()


def test_bad_override_starts_nothing(tmp_path, capsys):
    assert main(["sim", "--set", "plant.friction.coulomb_n=-1", "--out", str(tmp_path / "s.h5")]) == 2
    err = capsys.readouterr().err
    assert "plant.friction.coulomb_n" in err and "--set" in err
    assert not (tmp_path / "s.h5").exists()


def test_a_profile_beyond_the_vibrator_is_reported(tmp_path, capsys):
    out = tmp_path / "s.h5"
    # ideal sensors: the check is of the vibrator's own motion, not of a noisy reading of it
    assert main(["sim", "--set", "profile.limit_to_vibrator=false", "--set", "profile.amplitudes_m=[0.08,0.08]",
                 "--set", "sensors.noise_std=[0,0,0,0,0]", "--set", "sensors.offset=[0,0,0,0,0]",
                 "--set", "sensors.resolution=[0,0,0,0,0]", "--duration", "5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "asked more stroke or speed" in printed
    # ... and when (the profile's two 0.08 m steps: from its first samples on, within the session)
    a, b = map(float, re.search(r"between ([0-9.]+) and ([0-9.]+) s", printed).groups())
    assert 0.0 <= a <= b <= 5.0
    with open_session(out) as f:
        levels = [e["level"].decode() for e in f["events"][()]]
        assert "warning" in levels
        assert np.max(np.abs(f["signals/x_input"][()])) <= 0.05 + 1e-12  # the vibrator's stroke
