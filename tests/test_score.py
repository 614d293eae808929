"""`rig score`: a stepped-sine session judged step by step as the robustness matrix judges a case."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from daq.session import open_session, read_group
from rig.cli import main

# two steps at 2 mm: 1.4 Hz (below safety's first point, ~1.76 Hz: maximum is right; friction holds
# the suspension there, so minimum may be as good) and 4.0 Hz (between the points: minimum is right by
# a wide margin)
STEPS = ["--profile", "stepped", "--set", "profile.frequencies_hz=[1.4, 4.0]", "--set", "profile.amplitude_m=0.002",
         "--set", "profile.settle_s=4.0", "--set", "profile.measure_s=3.0"]


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    d = tmp_path_factory.mktemp("score")
    paths = {}
    for damping in ("min", "max", "adaptive"):
        paths[damping] = d / f"{damping}.h5"
        assert main(["sim", *STEPS, "--damping", damping, "--out", str(paths[damping])]) == 0
    return paths


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_a_fixed_setting_is_scored_right_where_it_is_and_wrong_where_the_other_is(sessions, tmp_path, capsys):
    out = tmp_path / "max.csv"
    # fixed maximum: right at 1 Hz, wrong at 4 Hz, so the session misses a target (exit 1)
    assert main(["score", str(sessions["max"]), "--criterion", "safety", "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "simulated in lockstep" in text and "1 of 2 steps meet every target" in text
    first, second = _rows(out)
    assert "max" in first["right_settings"].split("+") and float(first["right_fraction"]) == 1.0
    assert second["right_settings"] == "min" and float(second["right_fraction"]) == 0.0
    assert second["passed"] == "0" and float(second["gain_ratio"]) > 1.03
    # the session is its own reference here (the same plant, profile and setting): its gain is the
    # envelope's own, which only holds if the session's samples are lined up with the reference's
    assert float(first["gain_ratio"]) == pytest.approx(1.0, abs=0.01)


def test_recorded_references_give_the_same_judgement_as_simulated_ones(sessions, tmp_path):
    simulated, recorded = tmp_path / "sim.csv", tmp_path / "rec.csv"
    code = main(["score", str(sessions["min"]), "--criterion", "safety", "--out", str(simulated)])
    assert main(["score", str(sessions["min"]), "--criterion", "safety", "--reference-min", str(sessions["min"]),
                 "--reference-max", str(sessions["max"]), "--out", str(recorded)]) == code
    for a, b in zip(_rows(simulated), _rows(recorded), strict=True):
        assert a["right_settings"] == b["right_settings"] and a["right_fraction"] == b["right_fraction"]
        assert float(a["gain_ratio"]) == pytest.approx(float(b["gain_ratio"]), rel=0.01)
    second = _rows(recorded)[1]
    assert float(second["gain_ratio"]) == pytest.approx(1.0, abs=1e-9)  # its own reference, exactly
    assert second["right_settings"] == "min" and float(second["right_fraction"]) == 1.0


def test_an_adaptive_session_is_right_in_both_steps_and_logs_the_amplitude_it_switched_for(sessions, tmp_path):
    out = tmp_path / "adaptive.csv"
    assert main(["score", str(sessions["adaptive"]), "--out", str(out)]) == 0  # safety: the session's criterion
    assert all(r["passed"] == "1" and r["criterion"] == "safety" for r in _rows(out))
    # the input amplitude whose switching points were in force, in the file: the policy's reading of
    # the 2 mm input from the tyre force (5 %), in each step's judged window
    with open_session(sessions["adaptive"]) as f:
        est = read_group(f, "estimates")
    for start, f_step in ((0.0, 1.4), (7.0, 4.0)):
        window = (est["time"] >= start + 1.0 + 2.0 / f_step) & (est["time"] < start + 7.0)
        read = est["points_amplitude_m"][window]
        # the first step's first reading takes the lock-in's two periods and 0.3 s of a steady estimate
        assert np.mean(np.isfinite(read)) >= 0.5, f_step
        read = read[np.isfinite(read)]
        assert np.all(np.abs(read / 0.002 - 1.0) <= 0.05), (f_step, read.min(), read.max())
    with open_session(sessions["max"]) as f:  # a fixed command has no points: NaN
        assert np.all(np.isnan(read_group(f, "estimates")["points_amplitude_m"]))


def test_a_slow_step_is_judged_through_the_same_sensors_as_the_session(tmp_path):
    # a fixed-min session is its own reference wherever minimum is right, even where the measuring
    # window holds one period (0.75 Hz, 2 s: a Hann window leaks half an offset into the first
    # harmonic) and the body's acceleration is a few hundredths of m/s^2 (the sensors' offset and
    # step are not nothing): the references go through the session's sensor chain, each window's
    # mean removed (a new user saw 0.52 x "the envelope" at 0.75 Hz in a five-step session of their
    # own with the references from the plant's true signals; not reproduced on these steps)
    out = tmp_path / "slow.h5"
    assert main(["sim", "--profile", "stepped", "--set", "profile.frequencies_hz=[0.75, 1.95]", "--set",
                 "profile.amplitude_m=0.0017", "--set", "profile.settle_s=8.0", "--set", "profile.measure_s=2.0",
                 "--damping", "min", "--out", str(out)]) == 0
    for criterion in ("comfort", "safety"):
        csv_path = tmp_path / f"slow-{criterion}.csv"
        main(["score", str(out), "--criterion", criterion, "--out", str(csv_path)])
        rows = [r for r in _rows(csv_path) if "min" in r["right_settings"].split("+")]
        assert rows, criterion
        for row in rows:
            assert float(row["gain_ratio"]) == pytest.approx(1.0, abs=0.01), row


def test_references_must_be_fixed_runs_of_their_setting(sessions, capsys):
    # swapped, or an adaptive session given as one: refused, not scored
    for lo, hi in (("max", "min"), ("adaptive", "max")):
        assert main(["score", str(sessions["adaptive"]), "--reference-min", str(sessions[lo]), "--reference-max",
                     str(sessions[hi])]) == 2
        assert "fixed minimum damping" in capsys.readouterr().err


def test_what_cannot_be_scored_is_refused_with_one_line(sessions, tmp_path, capsys):
    sweep = tmp_path / "sweep.h5"
    assert main(["sim", "--duration", "2", "--damping", "min", "--out", str(sweep)]) == 0
    capsys.readouterr()
    assert main(["score", str(sweep)]) == 2
    assert "stepped-sine" in capsys.readouterr().err
    # a reference of another profile: its steps are not the session's
    other = tmp_path / "other.h5"
    assert main(["sim", "--profile", "stepped", "--set", "profile.frequencies_hz=[1.0, 5.0]", "--set",
                 "profile.settle_s=1.0", "--set", "profile.measure_s=1.0", "--damping", "max", "--out",
                 str(other)]) == 0
    capsys.readouterr()
    assert main(["score", str(sessions["min"]), "--reference-min", str(sessions["min"]), "--reference-max",
                 str(other)]) == 2
    assert "the session's profile" in capsys.readouterr().err
    assert main(["score", str(sessions["min"]), "--reference-min", str(sessions["min"])]) == 2
    assert "both" in capsys.readouterr().err
    assert main(["score", str(tmp_path)]) == 2  # a directory without a session.h5
    assert "directory without a session.h5" in capsys.readouterr().err
    assert main(["score", str(sessions["min"]), "--out", str(tmp_path / "no" / "such.csv")]) == 2
    assert "no such directory" in capsys.readouterr().err
