"""Lock-in gains: exact on synthetic signals, and the linear limit of the plant against the transfer functions."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from controller.linear import LinearPlant, response
from rig.cli import main
from viewer.gains import Step, harmonic_phasors, step_gain

FS = 1000.0


def test_lockin_recovers_gain_phase_and_distortion():
    t = np.arange(0, 12.0, 1 / FS)
    f = 3.7
    x = 0.002 * np.sin(2 * np.pi * f * t) + 0.01  # with an offset, which must not matter
    y = 0.005 * np.sin(2 * np.pi * f * t - 0.6) + 0.001 * np.sin(2 * np.pi * 2 * f * t) \
        + 0.0005 * np.sin(2 * np.pi * 3 * f * t)
    sig = {"x_input": x, "defl_tyre": y, "a_body": 2 * x, "defl_susp": -x}
    g = step_gain(t, sig, Step(f, 2.0, 12.0), FS)
    assert abs(g.gains["defl_tyre"]) == pytest.approx(2.5, rel=1e-3)
    assert math.atan2(g.gains["defl_tyre"].imag, g.gains["defl_tyre"].real) == pytest.approx(-0.6, abs=1e-3)
    assert g.thd["defl_tyre"] == pytest.approx(math.hypot(0.2, 0.1), rel=1e-2)
    assert g.gains["defl_susp"] == pytest.approx(-1.0, rel=1e-6)
    assert g.amplitude_m == pytest.approx(0.002, rel=1e-3)
    assert g.periods == math.floor(10.0 * f)


def test_phasors_of_a_pure_tone():
    t = np.arange(0, 2.0, 1 / FS)
    p = harmonic_phasors(t, 3.0 * np.cos(2 * np.pi * 5.0 * t), 5.0, 3)
    np.testing.assert_allclose(np.abs(p), [3.0, 0.0, 0.0], atol=1e-9)


LINEAR_FREQUENCIES = [0.7, 1.5, 3.0, 6.0, 10.0, 14.0, 18.0]


def test_linear_limit_matches_the_transfer_functions(tmp_path, capsys):
    """Friction off, linear damper tables, 1 mm stepped sine at minimum damping: the gains of
    `rig gains` equal the analytic transfer functions within 1 %."""
    session = tmp_path / "linear.h5"
    table = tmp_path / "gains.csv"
    freqs = ",".join(str(f) for f in LINEAR_FREQUENCIES)
    linear = ["plant.friction.coulomb_n=0", "plant.friction.stribeck_n=0",
              "plant.damper.force_min_n=[-750.0,-150.0,0.0,150.0,750.0]",
              "profile.amplitude_m=0.001", f"profile.frequencies_hz=[{freqs}]", "profile.settle_s=10",
              "profile.measure_s=2"]
    args = ["sim", "--profile", "stepped", "--damping", "min", "--out", str(session)]
    for s in linear:
        args += ["--set", s]
    assert main(args) == 0
    assert main(["gains", str(session), "--out", str(table)]) == 0
    capsys.readouterr()
    rows = list(csv.DictReader(table.open()))
    assert [float(r["frequency_hz"]) for r in rows] == LINEAR_FREQUENCIES
    lp = LinearPlant(M=365.0, m=41.0, k_M=25_000.0, k_m=290_000.0, c_m=50.0, c_min=500.0, c_max=3500.0)
    pairs = {"defl_tyre": "tyre_defl", "a_body": "body_acc", "defl_susp": "susp_defl"}
    for r in rows:
        h = response(lp, 500.0, float(r["frequency_hz"]))
        for ours, theirs in pairs.items():
            assert float(r[f"{ours}_gain"]) == pytest.approx(abs(h[theirs]), rel=0.01), (r["frequency_hz"], ours)
        assert float(r["amplitude_m"]) == pytest.approx(0.001, rel=0.01)


def test_nonlinear_plant_shows_distortion_at_large_amplitude(tmp_path, capsys):
    session = tmp_path / "big.h5"
    table = tmp_path / "gains.csv"
    assert main(["sim", "--profile", "stepped", "--set", "profile.frequencies_hz=[14.0]", "--set",
                 "profile.amplitude_m=0.004", "--set", "profile.settle_s=4", "--out", str(session)]) == 0
    assert main(["gains", str(session), "--out", str(table)]) == 0
    capsys.readouterr()
    (row,) = list(csv.DictReader(table.open()))
    # the digressive damper and the tyre lifting off distort the response at the wheel mode
    assert float(row["a_body_thd"]) > 0.02


def test_gains_refuse_a_session_without_steps(tmp_path, capsys):
    session = tmp_path / "sweep.h5"
    assert main(["sim", "--duration", "2", "--out", str(session)]) == 0
    capsys.readouterr()
    assert main(["gains", str(session)]) == 2
    assert "stepped-sine" in capsys.readouterr().err


def test_gains_of_a_missing_file(tmp_path, capsys):
    assert main(["gains", str(tmp_path / "nope.h5")]) == 1
    assert "no such session file" in capsys.readouterr().err
