"""The closed-loop matrix: the adaptive loop is right after steps it was never tuned on."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig import robustness as rb
from rig.cli import main
from rig.config import load_config
from rig.strategies import make_damping

from .conftest import CONFIGS


@pytest.fixture(scope="module")
def config():
    return load_config(CONFIGS / "mock.toml")


def _case(config, f1, f2, amplitude_m, criterion="safety"):
    return rb.run_case(config, rb.Case(criterion, f1, f2, amplitude_m, rb.PlantVariant(), "zero_crossing"),
                       6.0, 2.0, rb.curve_gains(config, f2, amplitude_m, 6.0, 2.0))


def test_the_issue_case_is_right_after_the_step(config):
    # 0.8 -> 3.2 Hz at 1 mm: the zero-crossing identifier used to read 10-13 Hz (friction harmonics
    # at minimum damping) and the damper chattered, half of the step at max
    r = _case(config, 0.8, 3.2, 0.001)
    assert r.median_error <= 0.01
    assert r.right_fraction >= rb.RIGHT_TARGET
    assert r.switches <= rb.SWITCH_TARGET
    assert r.gain_ratio <= rb.GAIN_TARGET


@settings(max_examples=6, deadline=None)
@given(f1=st.floats(0.7, 1.45), f2=st.floats(2.5, 4.0), amplitude_mm=st.floats(1.0, 2.0))
def test_steps_across_the_first_point_at_small_amplitudes(config, f1, f2, amplitude_mm):
    # where the lock appeared (the issue's range): from below the first safety point (max) into
    # 2.5-4 Hz (min) at 1-2 mm. Closer above the point, between 1 and 1.2 mm near 2.1-2.3 Hz, minimum
    # damping has two responses (the README's known limit): `rig robustness` reports such misses
    r = _case(config, round(f1, 3), round(f2, 3), amplitude_mm / 1000.0)
    assert r.right_fraction >= rb.RIGHT_TARGET, r
    assert r.switches <= rb.SWITCH_TARGET, r


def test_frequencies_are_drawn_from_the_seed_over_the_whole_range():
    a = rb.draw_frequencies(10, seed=1)
    assert a == rb.draw_frequencies(10, seed=1)
    assert a != rb.draw_frequencies(10, seed=2)
    edges = np.geomspace(0.5, 20.0, 11)
    assert all(lo <= f <= hi for f, lo, hi in zip(a, edges[:-1], edges[1:], strict=True))


def test_only_pairs_across_a_point_both_ways():
    pairs = rb.crossing_pairs([1.0, 2.0, 3.0, 12.0], [1.658, 10.617])
    assert (1.0, 2.0) in pairs and (2.0, 1.0) in pairs and (3.0, 12.0) in pairs and (1.0, 12.0) in pairs
    assert (2.0, 3.0) not in pairs and (3.0, 2.0) not in pairs


def test_cli_writes_table_csv_and_heat_map_and_exits_by_the_targets(tmp_path, capsys):
    out = tmp_path / "rb"
    code = main(["robustness", "--criterion", "safety", "--frequencies", "3", "--amplitudes", "2", "--seed", "4",
                 "--settle", "4", "--measure", "2", "--jobs", "1", "--out", str(out)])
    text = capsys.readouterr().out
    rows = list(csv.DictReader((out / "robustness.csv").open()))
    assert rows and (out / "heatmap-safety.png").stat().st_size > 1000
    assert "cases meet every target" in text
    passed = [r["passed"] == "1" for r in rows]
    assert code == (0 if all(passed) else 1)
    for r in rows:
        ok = (float(r["right_fraction"]) >= rb.RIGHT_TARGET and int(r["switches"]) <= rb.SWITCH_TARGET
              and float(r["gain_ratio"]) <= rb.GAIN_TARGET)
        assert (r["passed"] == "1") == ok
        # the right setting is the gain curves' (within GAIN_TARGET of their lower envelope)
        assert r["right_setting"] == "+".join(rb.right_settings(float(r["curve_gain_min"]), float(r["curve_gain_max"]),
                                                                float(r["gain_floor"])))
        assert (r["why"] == "") == (r["passed"] == "1")  # a miss says what it missed


def test_a_miss_says_what_it_missed():
    case = rb.Case("safety", 1.0, 6.1, 0.002, rb.PlantVariant(), "zero_crossing")

    def result(right=1.0, switches=1, ratio=1.0, g_min=0.30, g_max=0.76, g_ad=0.30, c_min=0.30, c_max=0.76,
               floor=0.0, wrong_s=0.0, last_wrong_s=float("nan"), late=(), first_switch_s=float("nan")):
        return rb.CaseResult(case, right, switches, 0.001, 0.5, 3.0, ratio, g_min, g_max, g_ad, c_min, c_max, floor,
                             wrong_s, last_wrong_s, late, first_switch_s)

    assert rb.why(result()) == ""
    assert rb.why(result(right=0.9, wrong_s=0.58, last_wrong_s=2.91)) == (
        "at a wrong setting 0.58 s of the window, the last of it until 2.91 s after the step")
    assert rb.why(result(right=0.0, wrong_s=0.79, last_wrong_s=1.95)) == (
        "at a wrong setting the whole window (0.79 s, to 1.95 s after the step)")
    # two switches where the curves are within the gain target of each other: either setting is right
    assert rb.why(result(switches=2, g_min=0.75, g_ad=0.75, c_min=0.75)) == (
        "2 switches (at most 1; either setting is right here: within 1.03 x of the other)")
    assert rb.why(result(switches=3)) == "3 switches (at most 1; only min is right here)"
    # the fixed-min branch from the step below its own steady curve, the adaptive run at the steady value
    assert rb.why(result(ratio=1.058, g_min=0.308, g_ad=0.326, c_min=0.326)) == (
        "gain 1.058 x the better fixed branch (min from the step, 0.308), whose own steady curve is 1.058 x "
        "higher (0.326), and the adaptive run (0.326) is within 1.03 x of the steady envelope: the response "
        "depends on its history")
    # ... not where the adaptive run is itself above the steady envelope, nor against the other setting's curve
    assert rb.why(result(ratio=1.3, g_min=0.30, g_ad=0.39, c_min=0.326)) == (
        "gain 1.300 x the better fixed branch (min from the step, 0.3)")
    assert rb.why(result(ratio=1.2, g_min=0.50, g_max=0.9, g_ad=0.52, c_min=0.70, c_max=0.52)) == (
        "gain 1.200 x the better fixed branch (min from the step, 0.5), whose own steady curve is 1.400 x higher "
        "(0.7), and the adaptive run (0.52) is within 1.03 x of the steady envelope: the response depends on its "
        "history")
    assert rb.why(result(ratio=1.5, g_min=0.01, g_ad=0.015, c_min=0.01, floor=0.01)) == (
        "gain 1.500 x the better fixed branch (min from the step, 0.01)")
    assert rb.why(result(ratio=1.5, g_min=0.005, g_ad=0.015, c_min=0.005, floor=0.01)) == (
        "gain 1.500 x the better fixed branch (min from the step, 0.005), taken as the sensors' floor (0.01)")
    # the better setting taken later instead: how many of those runs end as high as the adaptive one
    late = (0.297, 0.326, 0.30, 0.326, 0.31, 0.297, 0.33, 0.30, 0.297, 0.32)
    assert rb.why(result(ratio=1.3, g_min=0.25, g_ad=0.326, c_min=0.25, late=late, first_switch_s=0.146)) == (
        "gain 1.300 x the better fixed branch (min from the step, 0.25); min taken 50-500 ms after the step "
        "instead reads 0.297-0.33, in 4 of 10 as high as the adaptive run within 1.03 x (whose first switch came "
        "146 ms after the step)")
    assert rb.why(result(ratio=1.3, g_min=0.25, g_ad=0.326, c_min=0.25, late=late)).endswith(
        "(which did not switch after the step)")


def test_a_late_switch_is_the_better_setting_taken_that_late():
    """late_switch_gains: fixed max held from the step for each delay, then min: each run ends near fixed
    min's gain (the window starts seconds after the switch), far from fixed max's (at 6 Hz, above the
    safety points, max's tyre deflection is twice min's); nothing to delay where the setting at the step
    is already the better one."""
    config = load_config(None)
    cfg = rb._two_step(config, 1.5, 6.0, 0.002, 2.0, 1.0)
    fs = cfg.session.sample_rate_hz
    i_step = int(round(3.0 * fs))
    at_step = rb.simulate(cfg, make_damping(cfg, "max"), branch_at=i_step)
    late = rb.late_switch_gains(cfg, at_step["branch"], "defl_tyre", 1.0, 0.0)
    g_min, g_max = (rb._step_gain(cfg, rb.simulate(cfg, make_damping(cfg, s), start=at_step["branch"]),
                                  "defl_tyre") for s in ("min", "max"))
    assert len(late) == len(rb.LATE_SWITCH_S)
    assert all(abs(g / g_min - 1.0) < 0.25 * (g_max / g_min - 1.0) for g in late), (g_min, late, g_max)
    assert rb.late_switch_gains(cfg, at_step["branch"], "defl_tyre", 0.0, 0.0) == ()

def test_cli_refuses_a_bad_identifier(capsys):
    assert main(["robustness", "--identifier", "kalman", "--frequencies", "3"]) == 2
    assert "identifier" in capsys.readouterr().err


def test_cli_calibrates_each_plant_first(tmp_path, capsys):
    out = tmp_path / "rb"
    code = main(["robustness", "--criterion", "safety", "--frequencies", "3", "--amplitudes", "2", "--seed", "2",
                 "--settle", "4", "--calibrate", "--jobs", "1", "--out", str(out)])
    text = capsys.readouterr().out
    assert "calibrated points" in text
    rows = list(csv.DictReader((out / "robustness.csv").open()))
    assert rows and code == (0 if all(r["passed"] == "1" for r in rows) else 1)


def test_calibrate_writes_a_schedule_the_loader_takes(tmp_path, capsys):
    from rig.config import load_config as load

    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--amplitudes", "1,5", "--frequencies", "1,1.5,2,3,8,10,11,12,14,16",
                 "--settle", "3", "--out", str(out)]) == 0
    assert "5 mm" in capsys.readouterr().out
    cfg = load(out)
    sw = cfg.controller.switching
    assert sw.source == "config" and sw.amplitudes_m == [0.001, 0.005]
    assert len(sw.safety_by_amplitude_hz) == 2 and len(sw.comfort_first_by_amplitude) == 2
    # the safety criterion's upper crossover is near 10.6 Hz at both amplitudes
    assert all(any(9.5 < f < 11.5 for f in pts) for pts in sw.safety_by_amplitude_hz)


def test_a_criterion_without_a_crossing_says_so_and_fails(tmp_path, capsys):
    # travel: max damping everywhere in the linear model, no point, so no pair crosses one (the
    # measured points have a few narrow travel bands)
    code = main(["robustness", "--criterion", "travel", "--frequencies", "3", "--jobs", "1", "--out", str(tmp_path),
                 "--set", 'controller.switching.source="computed"'])
    text = capsys.readouterr()
    assert code == 1 and "no case" in text.out and "no case to run" in text.err
    assert not (tmp_path / "heatmap-travel.png").exists()


@pytest.mark.parametrize("argv", [["robustness", "--amplitudes", "1,x"], ["robustness", "--amplitudes", "5,1"],
                                  ["robustness", "--amplitudes", "1,,2"], ["robustness", "--amplitudes", "80"],
                                  ["robustness", "--frequencies", "1"], ["robustness", "--jobs", "-1"],
                                  ["calibrate", "--frequencies", "1", "--out", "x.toml"]])
def test_bad_arguments_are_refused_with_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert ("amplitudes" in err and "mm" in err) or "frequencies" in err or "jobs" in err


def test_the_sensor_description_names_each_channel_with_its_unit(mock_config):
    from hil.sensors import SENSOR_CHANNELS

    text = rb.describe_sensors(mock_config.sensors)
    assert all(name in text for name in SENSOR_CHANNELS)
    # configs/mock.toml: 5.5e-3 m/s^2 on the accelerometers, 2e-5 m on the suspension's LVDT
    assert "a_wheel 5.5 mm/s^2" in text and "defl_susp 20 um" in text


def test_a_negative_seed_is_refused_by_name(capsys):
    assert main(["robustness", "--seed", "-5", "--frequencies", "3"]) == 2
    assert "--seed" in capsys.readouterr().err


def test_amplitudes_beyond_the_calibrated_ones_are_named_with_the_range(mock_config):
    sw = mock_config.controller.switching
    lo, hi = min(sw.amplitudes_m), max(sw.amplitudes_m)
    assert rb.beyond_calibration(sw, [lo, hi, 0.5 * (lo + hi)]) is None  # the ends count as inside
    told = rb.beyond_calibration(sw, [0.5 * lo, lo, 2.0 * hi])
    assert told.startswith(f"{500 * lo:g}, {2000 * hi:g} mm beyond") and f"({1000 * lo:g}-{1000 * hi:g} mm)" in told
    from types import SimpleNamespace
    assert rb.beyond_calibration(SimpleNamespace(amplitudes_m=()), [9.0]) is None  # one set for all amplitudes


@settings(max_examples=8, deadline=None)
@given(f1=st.floats(0.5, 20.0), f2=st.floats(0.5, 20.0), amplitude_mm=st.floats(1.0, 5.0),
       setting=st.sampled_from(["min", "max"]))
def test_a_branch_continues_the_session_exactly(config, f1, f2, amplitude_mm, setting):
    # the gain references are the second step run again from the adaptive run's state at the step:
    # a run that holds one setting throughout must get exactly its branch's second step
    from rig.strategies import make_damping

    cfg = rb._two_step(config, f1, f2, amplitude_mm / 1000.0, 6.0, 2.0)
    i_step = int(round((6.0 + rb.measure_window_s(f1, f2, 2.0)) * cfg.session.sample_rate_hz))
    whole = rb.simulate(cfg, make_damping(cfg, setting), branch_at=i_step)
    branch = rb.simulate(cfg, make_damping(cfg, setting), start=whole["branch"])
    assert np.all(np.isnan(branch["a_body"][:i_step]))
    for name in ("a_body", "defl_tyre", "defl_susp", "u"):
        np.testing.assert_array_equal(branch[name][i_step:], whole[name][i_step:], err_msg=name)


def test_the_right_setting_is_the_gain_curves_not_a_fixed_runs_transient(config):
    # at the body mode the free transient of the step decays slowly at minimum damping: a fixed-minimum
    # session's second step 1.546 -> 1.157 Hz at 5 mm still read 60.4 (comfort), 6 % above maximum's
    # 57.0, settled for 20 s it reads within 3 % of it, and the adaptive run holding minimum is right
    r = _case(config, 1.546, 1.157, 0.005, "comfort")
    assert r.curve_min <= rb.GAIN_TARGET * r.curve_max and r.curve_max <= rb.GAIN_TARGET * r.curve_min
    assert r.passed, r


@settings(max_examples=5, deadline=None)
@given(criterion=st.sampled_from(["safety", "comfort", "travel"]), amplitude_mm=st.floats(0.5, 5.0),
       f=st.floats(0.5, 20.0), seed=st.integers(0, 2**31 - 1))
def test_the_gain_floor_is_what_the_lock_in_reads_of_the_sensors_noise_alone(mock_config, criterion, amplitude_mm,
                                                                               f, seed):
    """Below the floor the sensors cannot tell two gains apart: the Hann lock-in reads the channel's
    noise and ADC step alone above it in about 1 % of measuring windows (and in far more below it)."""
    from hil.sensors import SENSOR_CHANNELS
    from viewer.gains import CRITERION_SIGNAL, hann_gain

    fs, n = 1000.0, 2000
    amplitude = amplitude_mm * 1e-3
    floor = rb.gain_floor(mock_config.sensors, criterion, amplitude, n)
    i = SENSOR_CHANNELS.index(CRITERION_SIGNAL[criterion])
    step = mock_config.sensors.resolution[i]
    assert floor > 0 and mock_config.sensors.noise_std[i] > 0
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    x = amplitude * np.sin(2 * np.pi * f * t)
    trials = 400
    noise = rng.normal(0.0, mock_config.sensors.noise_std[i], (trials, n))
    if step > 0:
        noise = np.round(noise / step) * step  # the ADC's step on noise about zero
    reads = np.array([abs(hann_gain(t, x, y, f)) for y in noise])
    assert np.mean(reads > floor) <= 0.03  # 1.1 % expected
    assert np.mean(reads > floor / 2) >= 0.2  # and not a floor far above the noise (about 32 %)


def test_gains_below_the_floor_count_as_equal():
    assert rb.right_levels(0.0, 0.0, 1e-3) == [0.0, 1.0]
    assert rb.right_levels(1e-5, 2e-4, 1e-3) == [0.0, 1.0]  # a stuck suspension's 12 x: both unseen
    assert rb.right_levels(1e-5, 2e-4) == [0.0]  # without a floor, the ratio decides
    assert rb.right_levels(1.0, 2.0, 1e-3) == [0.0]  # above it, the floor changes nothing
    assert rb.gain_ratio(2e-4, 1e-5, 3e-5, 1e-3) == 1.0
    assert rb.gain_ratio(2.0, 1.0, 3.0, 1e-3) == 2.0


@settings(max_examples=6, deadline=None)
@given(f1=st.floats(3.0, 8.0), f2=st.floats(12.5, 15.5), amplitude_mm=st.floats(1.5, 3.0),
       wheel_mass_factor=st.sampled_from([0.85, 1.15]))
def test_a_controller_whose_wheel_mass_is_off_does_not_chatter_near_the_wheel_mode(f1, f2, amplitude_mm,
                                                                                    wheel_mass_factor):
    """Near the wheel mode the tyre force is mostly the wheel's inertia, so a wheel mass 15 % off the
    controller's moves the input-amplitude reading by tens of percent, differently at each setting
    (a 2 mm input at 14 Hz read 1.56 mm at maximum and 3.37 mm at minimum): the points may then be
    wrong, but the switches must not feed on the readings they cause (26 switches in 8 s at 14 Hz,
    comfort). At most one switch after settling, as the matrix requires."""
    nominal = load_config(CONFIGS / "mock.toml")
    mass = nominal.plant.unsprung_mass_kg * wheel_mass_factor
    plant = load_config(CONFIGS / "mock.toml", [f"plant.unsprung_mass_kg={mass}"])
    cfg_plant = rb._two_step(plant, f1, f2, amplitude_mm * 1e-3, 6.0, 2.0)
    cfg_ctrl = rb._two_step(nominal, f1, f2, amplitude_mm * 1e-3, 6.0, 2.0)
    from rig.strategies import make_damping

    sig = rb.simulate(cfg_plant, make_damping(cfg_ctrl, "adaptive", "comfort"))
    step_s = 6.0 + rb.measure_window_s(f1, f2, 2.0)
    fs = cfg_plant.session.sample_rate_hz
    judged = sig["u"][int(round((step_s + 1.0 + 2.0 / f2) * fs)):int(round(2 * step_s * fs))]
    switches = int(np.count_nonzero(np.diff(judged) != 0))
    assert switches <= rb.SWITCH_TARGET, f"{switches} switches after {f1:.3f} -> {f2:.3f} Hz at {amplitude_mm:.2f} mm"
