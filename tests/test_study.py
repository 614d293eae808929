"""`rig identify`, `rig calibrate` and a short `rig study`, as a user runs them."""

from __future__ import annotations

import re
import tomllib

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.session import open_session, read_group
from rig.cli import main
from rig.config import load_config

from .conftest import CONFIGS


def test_identify_recovers_a_known_frequency_schedule(tmp_path, capsys):
    # a minimal input: only what identify needs
    fs = 1000.0
    t = np.arange(int(30 * fs)) / fs
    freq = np.where(t < 10, 2.0, np.where(t < 20, 7.0, 12.0))
    a = 2.0 * np.sin(2 * np.pi * np.cumsum(freq) / fs)
    src = tmp_path / "in.h5"
    with h5py.File(src, "w") as f:
        f.attrs["sample_rate_hz"] = fs
        f["signals/time"] = t
        f["signals/a_wheel"] = a
    out = tmp_path / "est.h5"
    assert main(["identify", str(src), "--identifier", "sine_fit", "--out", str(out)]) == 0
    assert "sine_fit" in capsys.readouterr().out
    with open_session(out) as f:
        est = read_group(f, "estimates")
        assert f.attrs["identifier"] == "sine_fit"
        assert f["estimates/frequency_hz"].attrs["unit"] == "Hz"
    assert len(est["time"]) == len(t)
    for lo, hi, expected in ((6, 10, 2.0), (16, 20, 7.0), (26, 30, 12.0)):
        window = (est["time"] >= lo) & (est["time"] < hi)
        assert np.median(est["frequency_hz"][window]) == pytest.approx(expected, rel=0.01)
        assert est["valid"][window].all()


def test_identify_against_truth_of_a_lockstep_session(tmp_path, capsys):
    session = tmp_path / "sweep.h5"
    assert main(["sim", "--out", str(session)]) == 0
    capsys.readouterr()
    assert main(["identify", str(session), "--out", str(tmp_path / "e.h5")]) == 0
    out = capsys.readouterr().out
    assert "against /truth" in out


def test_identify_refuses_a_file_without_a_wheel_signal(tmp_path, capsys):
    src = tmp_path / "bad.h5"
    with h5py.File(src, "w") as f:
        f.attrs["sample_rate_hz"] = 1000.0
        f["signals/time"] = np.zeros(3)
    assert main(["identify", str(src), "--out", str(tmp_path / "o.h5")]) == 1
    assert "a_wheel" in capsys.readouterr().err


def test_calibrate_measures_the_safety_points(tmp_path, capsys):
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--out", str(out)]) == 0  # the default grid, denser near the computed points
    capsys.readouterr()
    data = tomllib.loads(out.read_text())
    sw = data["controller"]["switching"]
    assert sw["source"] == "config"
    assert sw["safety_first"] == "max"
    low, high = sw["safety_hz"]
    assert low == pytest.approx(1.7, rel=0.05)      # friction moves it a little above the linear 1.658
    assert high == pytest.approx(10.62, rel=0.03)
    # the file is a configuration the policy reads as it is
    config = load_config(out)
    assert config.controller.switching.safety_hz == [low, high]
    assert (tmp_path / "cal-sessions" / "min.h5").exists() and (tmp_path / "cal-sessions" / "max.h5").exists()


@pytest.mark.timeout(420)
def test_short_study_puts_adaptive_on_the_lower_envelope(short_study):
    out, printed = short_study
    assert "adaptive" in printed
    for name in ("min", "max", "adaptive", "adaptive-computed", "smooth", "skyhook"):
        assert (out / f"{name}.h5").exists(), name
    assert (out / "gains.png").stat().st_size > 10_000
    summary = (out / "summary.md").read_text()
    assert "ISO 8608 class C" in summary and "multisine" in summary
    rows = np.genfromtxt(out / "gains.csv", delimiter=",", names=True)
    lower = np.minimum(rows["min_defl_tyre"], rows["max_defl_tyre"])
    assert np.all(rows["adaptive_defl_tyre"] <= 1.03 * lower)  # issue 11: the study's worst ratio <= 1.03
    # and it is not simply one of the two: it takes max at the ends and min in between
    assert rows["adaptive_defl_tyre"][3] == pytest.approx(rows["min_defl_tyre"][3], rel=0.01)
    assert rows["adaptive_defl_tyre"][-1] == pytest.approx(rows["max_defl_tyre"][-1], rel=0.01)


def test_refinement_steps_fill_the_interval_that_holds_each_point():
    from rig.study import REFINE_SPACING, refinement_steps

    grid = [1.0, 1.5, 1.62, 1.8, 10.0, 11.0]
    steps = refinement_steps(grid, [1.7, 10.6])
    inside = [f for f in steps if 1.62 < f < 1.8]
    assert inside and all(10.0 < f < 11.0 for f in steps if f > 2.0)
    assert not [f for f in steps if not (1.62 < f < 1.8 or 10.0 < f < 11.0)]
    edges = [1.62, *inside, 1.8]
    assert max(b / a for a, b in zip(edges, edges[1:], strict=False)) <= 1.0 + REFINE_SPACING + 1e-3
    assert refinement_steps(grid, [0.5, 20.0]) == []  # outside the grid: nothing to refine


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.floats(-0.3, 0.3), min_size=5, max_size=5), min_size=1, max_size=4))
def test_the_robust_ratio_picks_the_setting_whose_worst_case_is_nearer_the_envelope(histories):
    # each history: log(g_max / g_min) per step as one way of reaching the steps measured it. The
    # setting the robust ratio's sign picks (min where > 0) must be, over every history, at most as
    # far above the lower envelope as the other; with one history it is that history
    from rig.study import robust_log_ratios

    r = np.array(histories)
    robust = robust_log_ratios(list(r))
    worst_max = np.max(np.maximum(r, 0.0), axis=0)  # how much worse than the envelope max can be
    worst_min = np.max(np.maximum(-r, 0.0), axis=0)
    picked = np.where(robust > 0, worst_min, worst_max)
    other = np.where(robust > 0, worst_max, worst_min)
    assert np.all(picked <= other + 1e-12)
    if len(histories) == 1:
        np.testing.assert_allclose(robust, r[0], atol=1e-12)
    # a step no history could judge (both gains zero) stays undecided
    assert np.isnan(robust_log_ratios([np.array([np.nan]), np.array([np.nan])]))[0]


@settings(max_examples=30, deadline=None)
@given(start=st.floats(0.6, 15.0), crossings=st.integers(9, 16), spacing=st.floats(0.002, 0.014),
       wide=st.lists(st.floats(0.5, 20.0), min_size=0, max_size=4))
def test_calibrated_points_are_a_set_the_policy_and_the_loader_take(start, crossings, spacing, wide):
    # at 3.6 mm on a plant with 15 % more mass the travel gains crossed 10 times between 1.101 and
    # 1.199 Hz, and the calibration wrote a file no command could load (at most 8 points a set).
    # Required: crossovers that close bands narrower than the hysteresis are written as the policy
    # takes them (without those bands), and the file loads
    from controller.config import SwitchingConfig
    from controller.policy import MAX_SET_POINTS, without_narrow_bands
    from rig.study import _kept_points

    config = load_config(CONFIGS / "mock.toml")
    h = config.controller.hysteresis
    dense = [start * (1.0 + spacing) ** k for k in range(crossings)]
    points = sorted(set(dense) | {f for f in wide if all(abs(f / d - 1.0) > 2 * h for d in dense)})
    expected = without_narrow_bands(points, h)
    if len(expected) > MAX_SET_POINTS:
        with pytest.raises(ValueError, match="at most"):
            _kept_points(points, "travel", h, 0.0036)
        return
    kept = _kept_points(points, "travel", h, 0.0036)
    assert kept == expected and len(kept) <= MAX_SET_POINTS
    # what the loader takes: a schedule of this set at one amplitude (as rig calibrate writes it)
    sw = SwitchingConfig(amplitudes_m=[0.0036], travel_by_amplitude_hz=[[round(f, 4) for f in kept]],
                         travel_first_by_amplitude=["max"], safety_by_amplitude_hz=[[]],
                         safety_first_by_amplitude=["max"], comfort_by_amplitude_hz=[[]],
                         comfort_first_by_amplitude=["max"])
    assert len(sw.travel_by_amplitude_hz[0]) == len(kept)


def test_identify_names_the_longest_stretch_off_the_truth(tmp_path, capsys):
    # the input is at 3 Hz from 10 to 20 s while /truth says 2 Hz: a lock the summary's shares hide
    fs = 1000.0
    t = np.arange(int(30 * fs)) / fs
    actual = np.where((t >= 10) & (t < 20), 3.0, 2.0)
    src = tmp_path / "in.h5"
    with h5py.File(src, "w") as f:
        f.attrs["sample_rate_hz"] = fs
        f["signals/time"] = t
        f["signals/a_wheel"] = 2.0 * np.sin(2 * np.pi * np.cumsum(actual) / fs)
        f["truth/frequency_hz"] = np.full(len(t), 2.0)
    assert main(["identify", str(src), "--identifier", "zero_crossing", "--out", str(tmp_path / "e.h5")]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("longest stretch"))
    duration, start, read, truth = (float(v) for v in re.findall(r"(\d+\.\d+)", line))
    assert 8.0 <= duration <= 10.5 and 10.0 <= start <= 12.0, line
    assert read == pytest.approx(3.0, rel=0.02) and truth == 2.0


@given(cuts=st.lists(st.integers(1, 2999), max_size=6, unique=True), seed=st.integers(0, 2**31 - 1))
@settings(max_examples=30, deadline=None)
def test_the_longest_stretch_is_the_same_however_the_blocks_fall(cuts, seed):
    from rig.identify import _OffStretches

    rng = np.random.default_rng(seed)
    n = 3000
    t = np.arange(n) / 1000.0
    truth = np.full(n, 2.0)
    f = np.where(rng.random(n) < 0.7, 2.5, 2.0)  # runs of every length, off by 25 %
    f[rng.random(n) < 0.05] = np.nan
    valid = rng.random(n) < 0.95
    whole = _OffStretches(1000.0)
    whole.feed(t, f, truth, valid)
    pieces = _OffStretches(1000.0)
    edges = [0, *sorted(cuts), n]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        pieces.feed(t[a:b], f[a:b], truth[a:b], valid[a:b])
    assert whole.result() == pieces.result()
    off = valid & np.isfinite(f) & (np.abs(f / truth - 1) > 0.02)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, off.astype(int), 0])))[::2]
    assert whole.result().duration_s == pytest.approx(runs.max() / 1000.0)
