"""Every identifier: locks onto sines across 0.5-20 Hz, follows steps, gates small amplitudes, refuses bad samples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from bench.estimators import step_acceleration
from controller import sogi_fll, zero_crossing
from controller.identifier import ESTIMATORS, Identifier

FS = 1000.0
NAMES = sorted(ESTIMATORS)


def wheel_like(freq_hz, seconds, snr_db=None, amplitude_m=0.005, seed=0):
    """An acceleration sine of a displacement amplitude, with white noise at an SNR."""
    t = np.arange(int(seconds * FS)) / FS
    a = (2 * np.pi * np.asarray(freq_hz)) ** 2 * amplitude_m
    phase = 2 * np.pi * np.cumsum(np.broadcast_to(freq_hz, t.shape)) / FS
    x = a * np.sin(phase)
    if snr_db is not None:
        sigma = np.sqrt(np.mean(x**2) / 10 ** (snr_db / 10))
        x = x + np.random.default_rng(seed).normal(0, sigma, t.shape)
    return x


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("freq", [0.5, 1.0, 1.66, 4.0, 10.6, 14.0, 20.0])
def test_locks_within_one_percent(name, freq):
    f, amp, valid = Identifier(name, FS).update(wheel_like(freq, 20.0, snr_db=20))
    settled = f[12000:]
    assert np.all(valid[12000:])
    assert np.nanmedian(settled) == pytest.approx(freq, rel=0.01)
    assert np.mean(np.abs(settled / freq - 1) < 0.01) > 0.9


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(("f0", "f1"), [(2.0, 4.0), (8.0, 5.0)])
def test_follows_frequency_steps(name, f0, f1):
    freq = np.where(np.arange(int(30 * FS)) < 15 * FS, f0, f1)
    f, _, _ = Identifier(name, FS).update(wheel_like(freq, 30.0))
    assert np.nanmedian(f[10000:15000]) == pytest.approx(f0, rel=0.01)
    assert np.nanmedian(f[25000:]) == pytest.approx(f1, rel=0.01)


# the requirement (issue 11): settled within 3 periods or 0.3 s, whichever is longer, then within 1 %
STEPS = [(10.0, 13.0), (13.0, 10.0), (8.0, 12.0), (18.0, 9.0), (5.0, 8.0), (2.0, 4.0), (6.0, 3.0), (3.0, 6.0),
         (1.0, 3.0), (3.0, 1.0), (1.0, 1.5), (1.5, 1.0), (0.7, 1.4), (4.0, 2.0)]


@pytest.mark.parametrize("name", ["zero_crossing", "sogi_fll"])
@pytest.mark.parametrize(("f0", "f1"), STEPS)
def test_settles_after_a_step(name, f0, f1):
    freq = np.where(np.arange(int(20 * FS)) < 10 * FS, f0, f1)
    f, _, _ = Identifier(name, FS).update(wheel_like(freq, 20.0, snr_db=30))
    after = f[10000:]
    off = np.nonzero(np.abs(after / f1 - 1) > 0.02)[0]
    settle_s = (off[-1] + 1) / FS if off.size else 0.0
    assert settle_s <= max(3.0 / f1, 0.3)
    assert np.nanmedian(np.abs(after[int(settle_s * FS):] / f1 - 1)) <= 0.01


@pytest.mark.parametrize("name", NAMES)
def test_invalid_below_the_amplitude_gate(name):
    x = wheel_like(5.0, 10.0, amplitude_m=1e-6)  # 1 um: about 1e-3 m/s^2, far below a 0.02 gate
    f, amp, valid = Identifier(name, FS, amplitude_gate_m_s2=0.02).update(x)
    assert not valid.any()
    assert amp[-1] == pytest.approx((2 * np.pi * 5.0) ** 2 * 1e-6, rel=0.02)


@pytest.mark.parametrize("name", NAMES)
def test_bad_samples_are_refused_without_poisoning_the_state(name):
    x = wheel_like(3.0, 20.0)
    x[5000] = np.nan
    x[5001:5010] = np.inf
    x[7000] = -np.inf
    idf = Identifier(name, FS)
    f, amp, valid = idf.update(x)
    assert idf.refused_samples == 11
    assert not valid[5000] and not valid[5005] and not valid[7000]
    assert np.all(np.isfinite(amp))
    assert np.nanmedian(f[15000:]) == pytest.approx(3.0, rel=0.01)
    assert valid[15000:].all()


@pytest.mark.parametrize("name", NAMES)
def test_block_size_does_not_change_the_estimates(name):
    x = wheel_like(6.0, 8.0, snr_db=20)
    whole = Identifier(name, FS).update(x)[0]
    idf = Identifier(name, FS)
    parts = np.concatenate([idf.update(x[i:i + 37])[0] for i in range(0, len(x), 37)])
    np.testing.assert_array_equal(parts, whole)


def test_amplitude_is_rms_times_sqrt2():
    x = wheel_like(5.0, 5.0, amplitude_m=0.001)
    _, amp, _ = Identifier("zero_crossing", FS).update(x)
    assert amp[-1] == pytest.approx((2 * np.pi * 5.0) ** 2 * 0.001, rel=0.01)


def test_unknown_identifier_and_bad_range():
    with pytest.raises(ValueError, match="unknown identifier"):
        Identifier("kalman", FS)
    with pytest.raises(ValueError, match="f_min < f_max"):
        Identifier("sogi_fll", FS, f_min_hz=5.0, f_max_hz=2.0)


@pytest.mark.parametrize(("name", "f_min", "f_max"), [("sogi_fll", 0.4, 440.0), ("zero_crossing", 0.1, 50.0),
                                                      ("fft", 0.01, 25.0), ("sine_fit", 0.01, 25.0)])
def test_a_range_too_wide_is_refused_by_the_identifier_s_name(name, f_min, f_max):
    with pytest.raises(ValueError, match=rf"^{name}: the range .* Hz is too wide \(\d+\.\d octaves"):
        Identifier(name, 2000.0, f_min_hz=f_min, f_max_hz=f_max)


@pytest.mark.parametrize("fs", [0.0, -1000.0, math.nan, math.inf])
def test_a_sample_rate_that_is_no_rate_is_refused(fs):
    with pytest.raises(ValueError, match="sample rate must be a positive number"):
        Identifier("zero_crossing", fs)


def test_a_block_that_is_not_one_dimensional_is_refused():
    idf = Identifier("sogi_fll", FS)
    with pytest.raises(TypeError, match="a_wheel is None"):
        idf.update(None)
    with pytest.raises(ValueError, match="1-D block"):
        idf.update(np.zeros((10, 2)))


@pytest.mark.parametrize("name", NAMES)
def test_a_silent_input_is_never_valid_even_without_a_gate(name):
    """With the gate at 0 an estimate is valid on any fundamental, but a silent wheel has none: the
    recursive estimators' starting frequency (3.162 Hz) was given as valid for an all-zero input."""
    _, _, valid = Identifier(name, FS, amplitude_gate_m_s2=0.0).update(np.zeros(int(5 * FS)))
    assert not valid.any()


def test_zero_crossing_does_not_lock_onto_the_friction_harmonic():
    # the default sweep at minimum damping: around 3.5 to 4.5 Hz the wheel's acceleration carries a
    # 3rd harmonic (Coulomb friction, near the wheel mode) as strong as the input itself. The
    # acceleration channel's tracking low-pass follows the trusted velocity estimate there; following
    # its own, it read 7.4 Hz for 3.5 Hz for three seconds
    from hil.plant import Plant
    from hil.profiles import make_profile
    from rig.config import load_config

    from .conftest import CONFIGS

    config = load_config(CONFIGS / "mock.toml", profile="sweep")
    profile = make_profile(config.profile, FS, config.plant.vibrator)
    block = profile.generate(0, profile.n_samples)
    out = Plant(config.plant, FS).step(block.setpoint_m, np.zeros(profile.n_samples))
    f, _, _ = Identifier("zero_crossing", FS).update(out[:, 1])
    window = slice(int(20 * FS), int(25 * FS))  # 3.2 to 4.8 Hz
    err = np.abs(f[window] / block.frequency_hz[window] - 1)
    assert np.nanmedian(err) < 0.03 and np.nanpercentile(err, 95) < 0.10


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(f0=st.floats(5.0, 15.0), f1=st.floats(0.5, 0.8), amplitude_mm=st.floats(1.0, 1.6))
def test_a_low_input_under_the_stuck_suspension_s_ringing_is_read(f0, f1, amplitude_mm):
    """At minimum damping a low input (0.5-0.8 Hz, about 1 mm) leaves the suspension stuck by
    friction, and the stuck car's ringing near 4.25 Hz wins the filter bank's velocity weighting: the
    estimators that use the bank's steeper opinion (the counter, and the SOGI-FLL through it) must
    read the input, not the ringing (the SOGI-FLL read 4.2 Hz for a whole step at 0.57 Hz)."""
    from hil.plant import Plant
    from hil.profiles import make_profile
    from rig.config import load_config

    from .conftest import CONFIGS

    config = load_config(CONFIGS / "mock.toml", [f"profile.frequencies_hz=[{f0}, {f1}]",
                                                 f"profile.amplitude_m={amplitude_mm * 1e-3}",
                                                 "profile.settle_s=10.0", "profile.measure_s=2.0"],
                         profile="stepped")
    profile = make_profile(config.profile, FS, config.plant.vibrator)
    block = profile.generate(0, profile.n_samples)
    out = Plant(config.plant, FS).step(block.setpoint_m, np.zeros(profile.n_samples))
    last = slice(profile.n_samples - int(5 * FS), profile.n_samples - int(1 * FS))  # the low step's end
    assert np.all(block.frequency_hz[last] == pytest.approx(f1))
    for name in ("zero_crossing", "sogi_fll"):
        f, _, _ = Identifier(name, FS).update(out[:, 1])
        assert np.nanmedian(f[last]) == pytest.approx(f1, rel=0.01), name  # issue 11: median error <= 1 %


def harmonic_step(f0, f1, t0, t1, seed, amplitude_m=1e-3, snr_db=20.0):
    """Issue 11's case: the acceleration of a phase-continuous displacement step f0 -> f1 at t0 through
    a vibrator's servo, with a 2nd harmonic of 10 %, a 3rd of 5 % and white noise at snr_db of the
    second step (bench.estimators.step_acceleration: the step's velocity change included, without
    which the velocity would jump and the displacement drift off)."""
    return step_acceleration(f0, f1, t0, t1, seed, amplitude_m, snr_db)


log_frequency = st.floats(math.log(0.5), math.log(20.0)).map(math.exp)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(f0=log_frequency, f1=log_frequency, seed=st.integers(0, 2**31 - 1))
def test_every_estimator_reacquires_after_any_step(f0, f1, seed):
    """Issue 11: every estimator re-acquires after any step up or down in 0.5-20 Hz with harmonics and
    20 dB noise, then reads within 1 % (median). (How fast is a bench row: `rig bench`.)"""
    if max(f0, f1) / min(f0, f1) < 1.1:
        f1 = f0 * 1.5 if f0 < 10.0 else f0 / 1.5
    t0, t1 = max(6.0, 8.0 / f0), max(10.0, 16.0 / f1)
    x = harmonic_step(f0, f1, t0, t1, seed)
    n0 = int(t0 * FS)
    for name in NAMES:
        f, _, _ = Identifier(name, FS, amplitude_gate_m_s2=0.0).update(x)
        err = np.abs(f[n0:] / f1 - 1.0)
        off = np.nonzero(~(err <= 0.02))[0]
        settle_s = (off[-1] + 1) / FS if off.size else 0.0
        assert settle_s < t1 - 2.0, f"{name} did not re-acquire {f0:.3f} -> {f1:.3f} Hz"
        assert np.median(err[int(settle_s * FS):]) <= 0.01, name


def _settle_s(name, x, n0, f1):
    f, _, _ = Identifier(name, FS, amplitude_gate_m_s2=0.0).update(x)
    off = np.nonzero(~(np.abs(f[n0:] / f1 - 1.0) <= 0.02))[0]
    return (off[-1] + 1) / FS if off.size else 0.0


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(f0=st.floats(math.log(0.5), math.log(10.0)).map(math.exp), ratio=st.floats(1.2, 20.0),
       seed=st.integers(0, 2**31 - 1))
@example(f0=6.996, ratio=3.0, seed=1040842845)
def test_sogi_fll_takes_the_counter_s_readings_while_it_acquires(f0, ratio, seed):
    """After a step the counter's first reading is often a transient's; sogi_fll follows its next
    readings (acquisition) instead of leaving the last 2 % to the FLL's slow pull, so it settles
    within one period of its counter, and within the target (3 periods or 0.3 s)."""
    f1 = min(f0 * ratio, 20.0)
    t0, t1 = max(6.0, 8.0 / f0), max(8.0, 12.0 / f1)
    x = harmonic_step(f0, f1, t0, t1, seed)
    sogi, counter = _settle_s("sogi_fll", x, int(t0 * FS), f1), _settle_s("zero_crossing", x, int(t0 * FS), f1)
    # (after its last re-seed the FLL holds the counter's reading for HOLD_PERIODS, then tracks)
    assert sogi <= counter + sogi_fll.HOLD_PERIODS / f1, f"sogi_fll settled {sogi:.3f} s, its counter {counter:.3f} s"
    assert sogi <= max(3.0 / f1, 0.3)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(f0=st.floats(math.log(5.0), math.log(20.0)).map(math.exp), ratio=st.floats(3.0, 12.0),
       seed=st.integers(0, 2**31 - 1))
def test_zero_crossing_does_not_hold_the_old_period_after_a_step_down(f0, ratio, seed):
    """After a step down the old input's crossings stop: its period must not be given unchanged for
    longer than STALE_PERIODS of it (a held 13.35 Hz read as a steady estimate for 0.45 s, while the
    amplitude at it decayed, took a 2 mm input for 1 mm). Every reading is renewed within two of its
    own periods, before and after the step."""
    f1 = max(f0 / ratio, 0.5)
    t0, t1 = 6.0, max(6.0, 8.0 / f1)
    f, _, _ = Identifier("zero_crossing", FS, amplitude_gate_m_s2=0.0).update(harmonic_step(f0, f1, t0, t1, seed))
    f = f[int(2.0 * FS):]
    assert np.all(np.isfinite(f))
    change = np.r_[0, np.nonzero(np.diff(f) != 0.0)[0] + 1, f.size]
    held_s = np.diff(change) / FS
    periods = held_s * f[change[:-1]]
    worst = int(np.argmax(periods))
    assert periods[worst] <= 2.0, (f"{f[change[worst]]:.3f} Hz held {held_s[worst]:.3f} s from "
                                   f"{2.0 + change[worst] / FS:.3f} s (step at {t0} s)")


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(f0=st.floats(math.log(5.0), math.log(20.0)).map(math.exp), ratio=st.floats(3.0, 40.0),
       seed=st.integers(0, 2**31 - 1))
def test_sine_fit_does_not_find_the_old_input_again_after_a_step_down(f0, ratio, seed):
    """A re-acquisition's window reaches back no further than the last one, also while the bank has no
    opinion to guide it: after 15.44 -> 0.534 Hz the bank had none for 0.8 s, and a search over the
    whole buffer found the old input's samples, 15.44 Hz, 1.7 s after the step. Once the old input's
    window (4 of its periods) and a second have passed, no reading is the old frequency."""
    f1 = max(f0 / ratio, 0.5)
    t0, t1 = 6.0, max(8.0, 12.0 / f1)
    f, _, _ = Identifier("sine_fit", FS, amplitude_gate_m_s2=0.0).update(harmonic_step(f0, f1, t0, t1, seed))
    after = f[int((t0 + 4.0 / f0 + 1.0) * FS):]
    old = np.abs(after / f0 - 1.0) <= 0.05
    assert not np.any(old), f"read {after[old][0]:.3f} Hz at {t0 + 4.0 / f0 + 1.0 + np.argmax(old) / FS:.2f} s"


@settings(max_examples=10, deadline=None)
@given(f=st.floats(math.log(0.5), math.log(8.0)).map(math.exp), amplitude_mm=st.floats(1.0, 3.0),
       switch_s=st.floats(0.2, 0.8))
def test_the_road_s_acceleration_is_reconstructed_from_the_tyre_force(f, amplitude_mm, switch_s):
    """What the zero-crossing counters' low channels time (identifier._road_acceleration): the road's
    acceleration from Newton on the two masses, which holds whatever the damper does, its friction and
    its switching included (here every switch_s), as long as the tyre touches the road."""
    from controller import identifier as idm
    from hil.plant import Plant
    from rig.config import load_config

    plant_cfg = load_config(None).plant
    plant = Plant(plant_cfg, FS)
    n = int(max(6.0, 6.0 / f) * FS)
    t = np.arange(n) / FS
    setpoint = amplitude_mm * 1e-3 * np.sin(2 * np.pi * f * t) * np.minimum(t / 0.5, 1.0)
    u = (np.floor(t / switch_s) % 2).astype(float)
    out = plant.step(setpoint, u)
    col = {name: i for i, name in enumerate(Plant.outputs)}
    a_body, a_wheel = out[:, col["a_body"]], out[:, col["a_wheel"]]
    road = np.gradient(out[:, col["v_input"]], 1.0 / FS)
    idf = Identifier("zero_crossing", FS, road=(plant_cfg.sprung_mass_kg, plant_cfg.unsprung_mass_kg,
                                                 plant_cfg.tyre.stiffness_n_m, plant_cfg.tyre.damping_ns_m))
    rebuilt = np.array([idm._road_acceleration(idf.common, idf.disp, a_wheel[i], a_body[i]) for i in range(n)])
    # the road's own acceleration through the same two low-passes
    alpha = idf.common[idm.C_ROAD_ALPHA]
    ref = np.empty(n)
    y1 = y2 = 0.0
    for i in range(n):
        y1 += alpha * (road[i] - y1)
        y2 += alpha * (y1 - y2)
        ref[i] = y2
    rebuilt = rebuilt[1:]  # (a sample late: the second difference's centre)
    ref, a_wheel = ref[:-1], a_wheel[:-1]
    last = slice(n // 2, n - 1)
    rms = np.sqrt(np.mean(ref[last] ** 2))
    # within a tenth of the road's size (the wheel's acceleration, which the paper times, was off by
    # 1-3 times it in the cases measured: its own modes ring at every switch and every stick/slip)
    assert np.sqrt(np.mean((rebuilt[last] - ref[last]) ** 2)) <= 0.1 * rms


def test_without_the_body_s_acceleration_the_wheel_s_is_timed():
    """`Identifier.update` (the wheel's acceleration only) and a time_the_wheel() identifier read the
    same as one that has no plant at all: no road is reconstructed from a body acceleration of zeros."""
    x = wheel_like(2.0, 8.0, snr_db=30.0)
    plain = Identifier("zero_crossing", FS).update(x)[0]
    with_plant = Identifier("zero_crossing", FS, road=(365.0, 41.0, 290000.0))
    assert np.array_equal(with_plant.update(x)[0], plain, equal_nan=True)


@settings(max_examples=6, deadline=None)
@given(f=st.floats(math.log(1.2), math.log(6.0)).map(math.exp), amplitude_mm=st.floats(0.8, 2.0))
def test_at_minimum_damping_the_closed_loop_s_readings_are_the_road_s_under_stick_slip(f, amplitude_mm):
    """At minimum damping and 1 mm stick/slip rings the wheel twice a period, and the crossings of its
    acceleration beat about the input (at 2.25 Hz by up to 1.6 %, across safety's point at 2.262 Hz,
    for seconds). The closed loop's identifier (the body's acceleration and the plant's masses given)
    times the road's there: every reading within the settled decisions' margin of the input."""
    from rig import robustness as rb
    from rig.config import load_config
    from rig.strategies import make_damping

    config = load_config(None)
    cfg = rb._stepped(config, [f], amplitude_mm * 1e-3, 8.0, 2.0)
    sig = rb.simulate(cfg, make_damping(cfg, "min"), as_measured=True)  # what the sensors read
    ctrl = make_damping(cfg, "adaptive", "safety")
    readings = ctrl.update_block(sig["time"], sig["a_wheel"], sig["a_body"], sig["defl_susp"])[1]
    last = readings[-5000:-1000]  # the step's last seconds (before its fade-out)
    assert np.all(np.abs(last / f - 1.0) <= config.controller.settled_hysteresis), (np.nanmin(last), np.nanmax(last))


def _wheel_mode_readings(f, amplitude_mm, switch_s):
    """The closed loop's identifier (body acceleration and the plant's masses given) on the plant at a
    steady sine, the damper switched every switch_s (0: held at minimum): its readings from 2 s on,
    and the least dynamic tyre force over the static load (-1: the tyre left the road)."""
    from hil.plant import Plant
    from rig import robustness as rb
    from rig.config import load_config
    from rig.strategies import make_damping

    config = load_config(None)
    cfg = rb._stepped(config, [f], amplitude_mm * 1e-3, 8.0, 2.0)
    plant = Plant(cfg.plant, FS)
    t = np.arange(int(8.0 * FS)) / FS
    setpoint = amplitude_mm * 1e-3 * np.sin(2 * np.pi * f * t) * np.minimum(t / 0.5, 1.0)
    u = (np.floor(t / switch_s) % 2).astype(float) if switch_s > 0 else np.zeros(t.size)
    out = plant.step(setpoint, u)
    col = {name: i for i, name in enumerate(Plant.outputs)}
    a_body, a_wheel = out[:, col["a_body"]], out[:, col["a_wheel"]]
    readings = make_damping(cfg, "adaptive", "comfort").update_block(t, a_wheel, a_body, out[:, col["defl_susp"]])[1]
    mass = cfg.plant.sprung_mass_kg + cfg.plant.unsprung_mass_kg
    force = cfg.plant.sprung_mass_kg * a_body + cfg.plant.unsprung_mass_kg * a_wheel
    late = slice(int(2.0 * FS), None)
    return readings[late], float(np.min(force[late]) / (mass * cfg.plant.gravity_m_s2))


@settings(max_examples=8, deadline=None)
@given(f=st.floats(10.5, 15.0), amplitude_mm=st.floats(0.8, 1.5), switch_s=st.floats(0.5, 1.2))
def test_near_the_wheel_mode_the_readings_do_not_answer_the_damper_s_switches(f, amplitude_mm, switch_s):
    """Each switch of the damper near the wheel mode sets the wheel ringing, lightly damped at
    minimum, and the crossings of the wheel's acceleration read it (at 13.4 Hz and 1.5 mm, switched
    every 0.9 s: -9.9 % to +3.0 %; after 2.912 -> 13.416 Hz at 2 mm, comfort, +2 % for 0.7 s after
    each switch to minimum, read as a reason to switch back). With the tyre on the road the
    counters time the road's acceleration there too, in which the ringing cancels: every reading
    within the settled decisions' margin of the input, whatever the damper does."""
    readings, lift = _wheel_mode_readings(f, amplitude_mm, switch_s)
    assert lift > -0.9  # (the tyre stays on the road: drawn where it does)
    assert np.all(np.abs(readings / f - 1.0) <= 0.005), (np.nanmin(readings), np.nanmax(readings))


@settings(max_examples=6, deadline=None)
@given(f=st.floats(13.0, 15.0), amplitude_mm=st.floats(3.0, 5.0))
def test_where_the_tyre_leaves_the_road_its_readings_are_the_wheel_s(f, amplitude_mm):
    """Where the tyre leaves the road its force is clipped and the road's acceleration rebuilt from
    it is not the road's: timed, it read 5-6 % low at 14 Hz and 5 mm (a steady response at minimum
    damping). The counters then time the wheel's acceleration in every channel above
    zero_crossing.ROAD_BELOW_HZ, until the tyre has held the road for identifier.CONTACT_S: within
    the identifier's 1 % of the input."""
    readings, lift = _wheel_mode_readings(f, amplitude_mm, 0.0)
    assert lift <= -0.999  # (drawn where it leaves the road)
    assert np.all(np.abs(readings / f - 1.0) <= 0.01), (np.nanmin(readings), np.nanmax(readings))


def test_a_lost_body_acceleration_sample_does_not_upset_the_road_s_readings():
    """A body acceleration that is not finite is held at the last one that was, as the wheel's is: a
    NaN there switched every channel to the wheel's acceleration for that sample."""
    from rig import robustness as rb
    from rig.config import load_config
    from rig.strategies import make_damping

    config = load_config(None)
    cfg = rb._stepped(config, [2.0], 1e-3, 8.0, 2.0)
    sig = rb.simulate(cfg, make_damping(cfg, "min"), as_measured=True)
    a_body = sig["a_body"].copy()
    a_body[3000::997] = np.nan  # one sample a second lost, from 3 s on
    clean = make_damping(cfg, "adaptive", "safety").update_block(sig["time"], sig["a_wheel"], sig["a_body"],
                                                                 sig["defl_susp"])[1]
    lossy = make_damping(cfg, "adaptive", "safety").update_block(sig["time"], sig["a_wheel"], a_body,
                                                                 sig["defl_susp"])[1]
    last = slice(len(clean) - 5000, len(clean) - 1000)
    assert np.all(np.isfinite(lossy[last]))
    assert np.max(np.abs(lossy[last] / clean[last] - 1.0)) <= 1e-3


@settings(max_examples=8, deadline=None)
@given(f=st.floats(math.log(0.5), math.log(1.0)).map(math.exp), share=st.floats(1.06, 1.18),
       setting=st.sampled_from(["min", "max"]))
def test_the_gate_s_reading_of_a_steady_input_stays_between_its_thresholds(f, share, setting):
    """The gate closes below its level and opens again only 25 % above it: a steady input whose wheel
    acceleration's fundamental lies between the two (by at least 5 %) must not move it either way, so
    the reading the gate judges (the policy's, as damping_controller.step passes it) stays between
    them. At 0.56 Hz a 2 mm input (0.0246 m/s^2) read 0.018-0.026 m/s^2 and closed and opened the
    gate, two switches in a step where the frequency was right. Below 1 Hz: friction's harmonics and
    the sensors' noise against a weak fundamental."""
    from hypothesis import assume

    from controller.identifier import D_INPUT_AMP
    from rig import robustness as rb
    from rig.config import load_config
    from rig.strategies import make_damping

    config = load_config(None)
    gate = config.controller.amplitude_gate_m_s2
    top = gate * (1.0 + config.controller.gate_hysteresis)
    cfg = rb._stepped(config, [f], share * gate / (2 * np.pi * f) ** 2, max(8.0, 8.0 / f), 2.0)
    sig = rb.simulate(cfg, make_damping(cfg, setting), as_measured=True)
    n = len(sig["time"])
    last = slice(n - 1000 - int(round(math.ceil(4.0 * f) / f * FS)), n - 1000)  # whole periods, before the fade
    t, a = sig["time"][last], sig["a_wheel"][last] - np.mean(sig["a_wheel"][last])
    fundamental = 2.0 * abs(np.mean(a * np.exp(-2j * np.pi * f * t)))
    assume(1.05 * gate <= fundamental <= top / 1.05)  # (the wheel's is the input's within a few % here)
    ctrl = make_damping(cfg, "adaptive", "safety")
    reading = np.empty(n)
    for i in range(n):
        f_est = ctrl.update(sig["time"][i], sig["a_wheel"][i], sig["a_body"][i], sig["defl_susp"][i]).frequency_hz
        reading[i] = ctrl.identifier.disp[D_INPUT_AMP] * (2.0 * np.pi * f_est) ** 2
    lo, hi = np.min(reading[last]), np.max(reading[last])
    assert gate <= lo and hi < top, f"read {lo:.4f}-{hi:.4f} m/s^2 of {fundamental:.4f} (gate {gate}-{top:g})"


def _first_period_s(f_hz: float, guide_hz: float, fall_per_half_period: float = 0.0) -> float:
    """The zero-crossing estimator alone, its coarse opinion at guide_hz (falling by this share every
    half period of f_hz), on a sine of f_hz from rest: when it first gives its crossings' frequency
    instead of the coarse opinion."""
    p, s = zero_crossing.make(FS, 0.4, 25.0)
    t = np.arange(int(4.0 / f_hz * FS)) / FS
    x = (2 * np.pi * f_hz) ** 2 * 0.002 * np.sin(2 * np.pi * f_hz * t)
    guide = guide_hz * np.exp(math.log1p(-fall_per_half_period) * 2.0 * f_hz * t)
    out = np.empty(t.size)
    for i in range(t.size):
        s[zero_crossing.S_GUIDE] = guide[i]
        out[i] = zero_crossing.step(s, p, x[i])
    own = np.nonzero(out != guide)[0]
    return own[0] / FS if own.size else math.inf


@settings(max_examples=20, deadline=None)
@given(f=log_frequency, bias=st.floats(0.85, 1.15))
def test_zero_crossing_takes_a_first_period_the_bank_confirms(f, bias):
    """A first period (the two half periods since the chain began) is given at once where the bank's
    coarse opinion confirms it within CONFIRM and has held still (within STILL) since the last
    crossing, half a period earlier than where it waits for the next period to confirm it: beyond
    CONFIRM, or while the opinion is still moving (after a step it walks down through the periods the
    step's transient stretches). (How close the readings come after a step is the settling tests' and
    `rig bench`'s.)"""
    at = _first_period_s(f, f * bias)
    beyond = _first_period_s(f, f * zero_crossing.CONFIRM * 1.05)
    # falling 10 % a half period from 1.2 f: within CONFIRM of f at the third crossing, not still
    moving = _first_period_s(f, f * 1.2, 0.1)
    assert at <= 2.0 / f < min(beyond, moving)


def _zero_crossing_through_a_road_change(f0, f1, road_from_nan, n_road_all, seconds=3.0, t_step=2.0,
                                         with_road=True):
    """zero_crossing alone, its coarse opinion the input's frequency, a sine of wheel acceleration
    stepping f0 -> f1 at t_step, where the road's signal also appears (or goes: road_from_nan False),
    timed by every channel (n_road_all) or by those below ROAD_BELOW_HZ; the road is a sine at 1.3 Hz
    (with_road False: never given)."""
    p, s = zero_crossing.make(FS, 0.5, 20.0)
    n = int(seconds * FS)
    t = np.arange(n) / FS
    f = np.where(t < t_step, f0, f1)
    x = np.sin(2 * np.pi * np.cumsum(f) / FS)
    road = np.sin(2 * np.pi * 1.3 * t)
    out = np.empty(n)
    for i in range(n):
        has_road = with_road and (t[i] >= t_step) == road_from_nan
        s[zero_crossing.S_ROAD] = road[i] if has_road else np.nan
        s[zero_crossing.S_ROAD_ALL] = 1.0 if n_road_all else 0.0
        s[zero_crossing.S_GUIDE] = f[i]
        out[i] = zero_crossing.step(s, p, x[i])
    return out


@settings(max_examples=15, deadline=None)
@given(f0=st.floats(11.0, 18.0), ratio=st.floats(1.05, 1.2), up=st.booleans(), road_from_nan=st.booleans())
def test_zero_crossing_reads_on_where_its_channel_s_signal_did_not_change(f0, ratio, up, road_from_nan):
    """Above ROAD_BELOW_HZ a channel times the wheel's acceleration whether or not the road is given to
    those below: the road appearing or going then changes nothing it reads, and it must follow a step
    at that moment as it would without (it was held for 3 periods)."""
    f1 = f0 * ratio if up else f0 / ratio
    with_change = _zero_crossing_through_a_road_change(f0, f1, road_from_nan, False)
    ref = _zero_crossing_through_a_road_change(f0, f1, road_from_nan, False, with_road=False)  # no road at all
    np.testing.assert_array_equal(with_change, ref)
    assert abs(ref[-1] / f1 - 1.0) < 0.01


@settings(max_examples=10, deadline=None)
@given(f0=st.floats(11.0, 18.0), ratio=st.floats(1.05, 1.2), road_from_nan=st.booleans())
def test_zero_crossing_holds_its_reading_where_its_channel_s_signal_changed(f0, ratio, road_from_nan):
    """The counterpart: where the tyre's contact moves the channel read from the wheel's acceleration
    to the road's (or back), its reading is held for SIGNAL_HOLD_PERIODS of the last one."""
    out = _zero_crossing_through_a_road_change(f0, f0 * ratio, road_from_nan, True)
    i = int(2.0 * FS)
    held = out[i:i + int(0.9 * zero_crossing.SIGNAL_HOLD_PERIODS / f0 * FS)]
    assert np.all(held == out[i - 1])
