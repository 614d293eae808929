"""The switching policy: the table's setting in each band, hysteresis, dwell, gate, smooth ramps, baselines."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from controller import policy
from controller.linear import LinearPlant, crossovers_hz, switching_table

FS = 1000.0
LP = LinearPlant(M=365.0, m=41.0, k_M=25_000.0, k_m=290_000.0, c_m=0.0, c_min=500.0, c_max=3500.0)


def run(p, s, freqs, amp=1.0, valid=True, a_body=None, defl=None, t0=0.0):
    freqs = np.asarray(freqs, dtype=float)
    n = len(freqs)
    a_body = np.zeros(n) if a_body is None else a_body
    defl = np.zeros(n) if defl is None else defl
    amps = np.broadcast_to(amp, (n,))
    valids = np.broadcast_to(valid, (n,))
    return np.array([policy.decide(s, p, t0 + i / FS, freqs[i], amps[i], bool(valids[i]), a_body[i], defl[i], 0.0)
                     for i in range(n)])


@pytest.mark.parametrize("criterion", ["safety", "comfort", "travel"])
def test_picks_the_tables_setting_in_each_band(criterion):
    points = crossovers_hz(LP, criterion)
    table = switching_table(LP, criterion)
    for band in table:
        lo, hi = band["from_hz"], min(band["to_hz"], 30.0)
        f_mid = np.sqrt(max(lo, 0.5) * hi)
        p, s = policy.make("adaptive", FS, points, table[0]["setting"])
        u = run(p, s, np.full(500, f_mid))
        assert u[-1] == (1.0 if band["setting"] == "max" else 0.0), (criterion, band)


def test_holds_inside_the_hysteresis_and_switches_beyond():
    p, s = policy.make("adaptive", FS, [1.658, 10.633], "max", hysteresis=0.03, dwell_s=0.0)
    # start below the point: max; wander within +-3 % of it: still max; beyond: min
    wobble = 1.658 * (1 + 0.025 * np.sin(np.arange(3000) / 50.0))
    u = run(p, s, np.concatenate([np.full(500, 1.2), wobble, np.full(500, 1.658 * 1.04)]))
    assert np.all(u[:3500] == 1.0)
    assert u[-1] == 0.0
    # and back down: holds min until 3 % below
    u2 = run(p, s, np.concatenate([np.full(500, 1.658 * 0.98), np.full(500, 1.658 * 0.96)]), t0=4.0)
    assert np.all(u2[:500] == 0.0) and u2[-1] == 1.0


def test_respects_the_dwell_time():
    p, s = policy.make("adaptive", FS, [2.0], "max", hysteresis=0.0, dwell_s=1.0)
    # the estimate steps across the point every 0.8 s (each time steady within a period, long enough
    # to be believed after a switch): the command may change at most once a second
    freqs = np.where((np.arange(8000) // 800) % 2 == 0, 1.5, 2.5)
    u = run(p, s, freqs)
    changes = np.nonzero(np.diff(u))[0]
    assert len(changes) >= 3
    assert np.min(np.diff(changes)) >= 999


def test_gate_falls_back_to_minimum_with_its_own_hysteresis():
    p, s = policy.make("adaptive", FS, [1.658, 10.633], "max", gate_m_s2=0.1, gate_hysteresis=0.25, dwell_s=0.0)
    t = 0.0

    def hold(seconds, amp, valid=True):
        nonlocal t
        u = run(p, s, [1.0] * int(seconds * FS), amp=amp, valid=valid, t0=t)
        t += seconds
        return u

    assert hold(2.0, 0.5)[-1] == 1.0                 # low band, strong input: max
    u = hold(1.5, 0.09)                              # below the gate ...
    assert u[int(0.9 * FS)] == 1.0 and u[-1] == 0.0  # ... for a period of the input: min
    assert hold(0.1, 0.11)[-1] == 0.0                # not yet 25 % above it: still min
    assert hold(0.1, 0.13)[-1] == 1.0
    assert hold(0.5, 0.09)[-1] == 1.0                # a dip shorter than a period: still open
    assert hold(0.1, 0.5)[-1] == 1.0
    assert hold(1.5, 0.5, valid=False)[-1] == 0.0    # no valid estimate for a period: min


def test_smooth_ramps_across_each_point():
    p, s = policy.make("smooth", FS, [2.0, 10.0], "max", smooth_width=0.2)
    assert run(p, s, [1.0])[-1] == 1.0
    assert run(p, s, [2.0])[-1] == pytest.approx(0.5)
    assert run(p, s, [2.2])[-1] == pytest.approx(0.25)
    assert run(p, s, [5.0])[-1] == 0.0
    assert run(p, s, [10.0 * 1.1])[-1] == pytest.approx(0.75)
    u = run(p, s, np.geomspace(1.0, 20.0, 2000))
    assert np.max(np.abs(np.diff(u))) < 0.01  # no jumps on a slow sweep


def test_skyhook_and_groundhook_follow_the_velocity_signs():
    t = np.arange(4000) / FS
    # body moving as sin, suspension deflection as a quarter-period shifted sine
    a_body = -(2 * np.pi) ** 2 * 0.01 * np.sin(2 * np.pi * t)  # body velocity ~ 0.0628 cos
    defl = 0.003 * np.sin(2 * np.pi * t)  # relative velocity ~ 0.0188 cos
    p, s = policy.make("skyhook", FS, [], "max")
    u = run(p, s, np.zeros(4000), a_body=a_body, defl=defl)
    # v_body and v_rel have the same sign: v_body * (v_body - v_wheel) = -v_body v_rel < 0 -> min
    assert np.mean(u[2000:]) < 0.15  # (the estimated velocities lead or lag a few degrees)
    p, s = policy.make("groundhook", FS, [], "max")
    u = run(p, s, np.zeros(4000), a_body=a_body, defl=defl)
    # v_wheel = v_body + v_rel has their sign too: v_wheel v_rel > 0 -> max
    assert np.mean(u[2000:]) > 0.85


def test_bad_policy_parameters():
    with pytest.raises(ValueError, match="unknown damping mode"):
        policy.make("fuzzy", FS, [1.0])
    with pytest.raises(ValueError, match="positive"):
        policy.make("adaptive", FS, [-1.0])
    with pytest.raises(ValueError, match="at most"):
        policy.make("adaptive", FS, list(np.arange(1.0, 11.0)))


def test_a_schedule_takes_the_set_of_the_input_amplitude():
    # 1 mm: min everywhere above 10 Hz's point below it; 5 mm: max below 2 Hz. The set follows the
    # input's amplitude reading, and the band is that of the new set
    schedule = [(0.001, [10.0], "min"), (0.005, [2.0, 10.0], "max")]
    for amp_m, expected in ((0.001, 0.0), (0.005, 1.0)):
        p, s = policy.make("adaptive", FS, [], "max", dwell_s=0.0, gate_m_s2=0.0, schedule=schedule)
        u = [policy.decide(s, p, i / FS, 1.0, 1.0, True, 0.0, 0.0, amp_m) for i in range(5000)]
        assert u[-1] == expected, amp_m


def _points_in_force(schedule, amplitude_m, f=5.0, seconds=3.0):
    p, s = policy.make("adaptive", FS, [], "max", dwell_s=0.0, gate_m_s2=0.0, schedule=schedule)
    for i in range(int(seconds * FS)):
        policy.decide(s, p, i / FS, f, 1.0, True, 0.0, 0.0, amplitude_m)
    n = int(s[policy.S_WORK + policy.Q_N_POINTS])
    first = "max" if s[policy.S_WORK + policy.Q_FIRST] == 1.0 else "min"
    return list(s[policy.S_WORK + policy.Q_POINTS:policy.S_WORK + policy.Q_POINTS + n]), first


@settings(max_examples=40, deadline=None)
@given(a_lo=st.floats(0.0005, 0.004), ratio=st.floats(1.05, 3.0), where=st.floats(0.0, 1.0),
       lo=st.lists(st.floats(0.6, 18.0), min_size=1, max_size=4, unique=True),
       moves=st.lists(st.floats(-0.1, 0.1), min_size=4, max_size=4), first=st.sampled_from(["min", "max"]))
def test_between_two_sets_that_pair_up_the_points_lie_between_theirs(a_lo, ratio, where, lo, moves, first):
    # the points move with the amplitude from one calibrated set to the next (friction moves them
    # fast: 2.263 Hz at 1 mm, 1.981 Hz at 1.5 mm), so an input between takes points between
    lo = sorted(lo)
    assume(all(b > a * 1.1 for a, b in zip(lo, lo[1:], strict=False)))
    hi = [f * (1.0 + m) for f, m in zip(lo, moves, strict=False)]
    assume(all(b > a * 1.1 for a, b in zip(hi, hi[1:], strict=False)))
    a_hi = a_lo * ratio
    amplitude = a_lo * ratio ** where
    pts, got_first = _points_in_force([(a_lo, lo, first), (a_hi, hi, first)], amplitude)
    assert got_first == first and len(pts) == len(lo)
    for f, a, b in zip(pts, lo, hi, strict=True):
        assert min(a, b) - 1e-9 <= f <= max(a, b) + 1e-9
    # at a calibrated amplitude, its own set
    np.testing.assert_allclose(_points_in_force([(a_lo, lo, first), (a_hi, hi, first)], a_lo)[0], lo, rtol=1e-9)
    np.testing.assert_allclose(_points_in_force([(a_lo, lo, first), (a_hi, hi, first)], a_hi)[0], hi, rtol=1e-9)


def test_a_band_one_set_has_closes_on_the_way_to_the_other():
    # comfort's narrow maximum band near the wheel mode: 13.44-14.29 Hz at 2 mm, gone at 2.5 mm
    schedule = [(0.002, [1.759, 13.444, 14.287], "max"), (0.0025, [1.808], "max")]
    assert policy.paired_sets([1.759, 13.444, 14.287], [1.808]) == (
        [1.759, 13.444, 14.287], [1.808, pytest.approx(13.859, abs=1e-3), pytest.approx(13.859, abs=1e-3)])
    pts, _ = _points_in_force(schedule, 0.002 * 1.25 ** 0.5)
    assert len(pts) == 3 and 13.444 < pts[1] < pts[2] < 14.287
    assert pts[2] - pts[1] == pytest.approx(0.5 * (14.287 - 13.444))  # half-way (in log amplitude): half as wide
    # near the upper set the band is narrower than the hysteresis: dropped, as in a calibrated set
    assert len(_points_in_force(schedule, 0.002 * 1.25 ** 0.97)[0]) == 1


def test_sets_that_do_not_pair_up_are_not_blended():
    # 5 mm's minimum band below 1.17 Hz, which 3.5 mm has not: a different first setting
    schedule = [(0.0035, [1.659, 10.613], "max"), (0.005, [1.171, 1.646, 10.622], "min")]
    assert policy.paired_sets([1.0], [2.0, 3.0]) is None
    for amp, expected in ((0.0037, ([1.659, 10.613], "max")), (0.0048, ([1.171, 1.646, 10.622], "min"))):
        pts, first = _points_in_force(schedule, amp)
        assert first == expected[1]
        np.testing.assert_allclose(pts, expected[0])


@settings(max_examples=30, deadline=None)
@given(a_lo=st.floats(0.0008, 0.004), ratio=st.floats(1.06, 1.3), where=st.floats(-0.005, 0.005),
       f=st.floats(0.6, 8.0), scatter=st.floats(0.02, 0.05), seed=st.integers(0, 2**31 - 1))
def test_readings_scattering_between_two_sets_that_disagree_move_the_damper_once_at_most(a_lo, ratio, where, f,
                                                                                        scatter, seed):
    # a steady input half-way (in log amplitude) between two calibrated sets that do not blend and
    # disagree at its frequency (the lower: minimum up to 5 f; the upper: maximum below 1.3 f), read
    # a new value every period anywhere within +-scatter (controller.input_amplitude promises 5 %):
    # the readings cross both edges of the sets' hysteresis, the schedule must not follow them
    schedule = [(a_lo, [5.0 * f], "min"), (a_lo * ratio, [1.3 * f, 5.0 * f], "max")]
    p, s = policy.make("adaptive", FS, [], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       schedule=schedule, settled_hysteresis=0.005)
    rng = np.random.default_rng(seed)
    middle = a_lo * math.sqrt(ratio) * (1.0 + where)
    t, sets = 0.0, []
    for _ in range(int(40.0 * f)):  # 40 s
        reading = middle * (1.0 + rng.uniform(-scatter, scatter))
        for _ in range(int(FS / f)):
            policy.decide(s, p, t, f, 1.0, True, 0.0, 0.0, reading)
            t += 1.0 / FS
        sets.append(int(s[policy.S_SET]))
    assert np.count_nonzero(np.diff(sets)) <= 1, sets
    assert s[policy.S_SWITCHES] <= 2  # (the default set's maximum to the first set's setting, and one more)


def test_bands_narrower_than_the_hysteresis_are_dropped():
    assert policy.without_narrow_bands([1.7, 14.0, 14.2], 0.03) == [1.7]
    assert policy.without_narrow_bands([1.7, 13.5, 14.3], 0.03) == [1.7, 13.5, 14.3]
    assert policy.without_narrow_bands([5.0, 5.05, 5.1, 9.0], 0.03) == [5.1, 9.0]


def test_after_a_switch_the_policy_does_not_believe_what_the_switch_disturbed():
    # an estimate that swings 7 % across the point right after each switch (as the wheel's phase
    # does near the wheel mode) makes one switch, not a chatter
    p, s = policy.make("adaptive", FS, [10.6], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0)
    f = 9.0  # below the point: max
    for i in range(1000):
        u_prev = policy.decide(s, p, i / FS, f, 1.0, True, 0.0, 0.0, 0.0)
    assert u_prev == 1.0
    switches, f = 0, 11.4  # the input steps above: one switch to min is right
    for i in range(1000, 9000):
        u = policy.decide(s, p, i / FS, f, 1.0, True, 0.0, 0.0, 0.0)
        if u != u_prev:
            switches += 1
            f = 11.4 if u == 1.0 else 9.9  # the switch's own disturbance: towards the switch back ...
        elif i % 100 == 0:
            f = 10.55  # ... then the true input, inside the hysteresis
        u_prev = u
    assert switches <= 1


def _readings(rng, f_true, seconds, t0, scatter):
    """An estimate as a period-based identifier gives it: a new reading every half period, each off
    by a relative normal error of `scatter`, held in between."""
    out = np.empty(int(seconds * FS))
    f_read = f_true
    next_at = 0.0
    for i in range(out.size):
        t = i / FS
        if t >= next_at:
            f_read = f_true * (1.0 + scatter * rng.standard_normal())
            next_at = t + 0.5 / f_true
        out[i] = f_read
    return out


@settings(max_examples=40, deadline=None)
@given(point=st.floats(0.8, 15.0), offset=st.floats(0.007, 0.028), above=st.booleans(),
       scatter=st.floats(0.0, 0.0015), seed=st.integers(0, 2**31 - 1))
def test_an_input_settling_inside_the_wide_hysteresis_gets_its_own_sides_setting(point, offset, above, scatter,
                                                                                  seed):
    # the requirement: an input that settles 0.7-2.8 % from a point (inside the +-3 % hysteresis,
    # where friction can make the better setting change within 1 %) gets the setting of its own side
    # within 3 periods + 0.5 s of the step, whichever side the input came from, in one switch
    rng = np.random.default_rng(seed)
    p, s = policy.make("adaptive", FS, [point], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    f_from = point * (0.8 if above else 1.25)  # the other side, well beyond the hysteresis
    f_to = point * (1.0 + offset if above else 1.0 - offset)
    before = run(p, s, _readings(rng, f_from, 4.0, 0.0, scatter))
    after = run(p, s, _readings(rng, f_to, 8.0, 4.0, scatter), t0=4.0)
    expected = 0.0 if above else 1.0  # max below the point, min above
    by = int((3.0 / f_to + 0.5) * FS)
    assert np.all(after[by:] == expected), (f_to, np.nonzero(after != expected)[0][-1] / FS)
    assert np.count_nonzero(np.diff(np.concatenate([before[-1:], after]))) <= 1


@settings(max_examples=40, deadline=None)
@given(point=st.floats(0.8, 15.0), offset=st.floats(0.007, 0.028), above=st.booleans(),
       extra=st.floats(0.0, 0.04), tau_s=st.floats(0.5, 3.0), swing=st.floats(0.0, 0.8),
       beat_hz=st.floats(0.3, 1.5), phase=st.floats(0.0, 2 * np.pi), scatter=st.floats(0.0, 0.15),
       seed=st.integers(0, 2**31 - 1))
def test_readings_converging_on_one_side_of_a_point_get_that_sides_setting(point, offset, above, extra, tau_s,
                                                                            swing, beat_hz, phase, scatter, seed):
    # after a step the suspension's free response decays and the readings converge for seconds
    # and beat with the input (2.198 -> 2.24 Hz over 2 s into 2.231 Hz at 1 mm, swinging by 1.5 %,
    # the point at 2.263 Hz): if they converge on one side of the point, the setting of that side
    # comes within 1 s + 2 periods of the step, as the matrix requires, in one switch. "On one side"
    # is beyond the settled margin (0.5 %), which is all a decision on the mean can resolve: the
    # beat's and the scatter's (3 sigma) nearest approach to the point stays beyond it
    assume(offset * (1.0 - swing - 3.0 * scatter) > 0.005)
    p, s = policy.make("adaptive", FS, [point], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    side = 1.0 if above else -1.0
    f_from = point * (0.8 if above else 1.25)  # the other side, well beyond the hysteresis
    f_to = point * (1.0 + side * offset)
    before = run(p, s, np.full(int(4.0 * FS), f_from))
    t = np.arange(int(10.0 * FS)) / FS
    t_read = np.floor(t * 2.0 * f_to) / (2.0 * f_to)  # a new reading every half period, held
    noise = np.random.default_rng(seed).standard_normal(int(10.0 * 2.0 * f_to) + 2)  # each reading's own
    # from further out, towards the point, beating with the free response and scattered (swing and
    # scatter as shares of the distance to the point)
    readings = f_to * (1.0 + side * extra * np.exp(-t_read / tau_s)
                       + swing * offset * np.sin(2 * np.pi * beat_hz * t_read + phase)
                       + scatter * offset * noise[np.round(t_read * 2.0 * f_to).astype(int)])
    after = run(p, s, readings, t0=4.0)
    expected = 0.0 if above else 1.0
    by = int((1.0 + 2.0 / f_to) * FS)
    assert np.all(after[by:] == expected), (f_to, np.nonzero(after != expected)[0][-1] / FS)
    assert np.count_nonzero(np.diff(np.concatenate([before[-1:], after]))) <= 1


@settings(max_examples=40, deadline=None)
@given(point=st.floats(0.8, 15.0), start=st.floats(0.01, 0.025), end=st.floats(0.003, 0.02),
       below=st.booleans(), tau_s=st.floats(0.02, 0.07), scatter=st.floats(0.0, 0.0005),
       seed=st.integers(0, 2**31 - 1))
# drawn once outside CI: one reading whose scatter brought it within the settled margin of the mean
# let a decision through on the side the readings had left (the readings' check now takes half it)
@example(point=1.0, start=0.01, end=0.003, below=True, tau_s=0.0625, scatter=0.00035901894021761276, seed=1)
def test_readings_converging_across_a_point_are_decided_where_they_settle(point, start, end, below, tau_s,
                                                                         scatter, seed):
    # after a step into the wheel mode the readings come down for half a second (13.69 -> 13.54 ->
    # 13.34 Hz into 13.339 Hz, across the point at 13.444 Hz): a decision on the mean taken on the
    # way holds the wrong side for seconds. Required: readings that converge across the point with
    # a time constant of up to 0.07 s (held for up to half a period each, they have come 95 % of the
    # way when the mean is first steady, after STEADY_MIN_S) get no decision on the side they leave:
    # the damper keeps the setting of the side they settle on, which it had before, and never
    # switches. Slower convergence is not met in every case (1 of 300 drawn at 0.02-0.1 s, 5 % at
    # 0.1-0.16 s, 19 % at 0.16-0.25 s: the wheel's free response at minimum damping is ~0.16 s)
    rng = np.random.default_rng(seed)
    p, s = policy.make("adaptive", FS, [point], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    side = -1.0 if below else 1.0  # the side they settle on
    before = run(p, s, _readings(rng, point * (1.0 + side * 0.2), 4.0, 0.0, scatter))
    t = np.arange(int(8.0 * FS)) / FS
    t_read = np.floor(t * 2.0 * point) / (2.0 * point)  # a new reading every half period, held
    noise = rng.standard_normal(t_read.size) * scatter
    readings = point * (1.0 + side * (end - (start + end) * np.exp(-t_read / tau_s)) + noise)
    after = run(p, s, readings, t0=4.0)
    expected = 1.0 if below else 0.0  # max below the point, min above
    assert before[-1] == expected
    assert np.all(after == expected), np.nonzero(after != expected)[0][0] / FS


def _small_step_across(point, before_off, after_off, up, scatter, seed, seconds_after):
    """A settled input `before_off` on one side of a point (reached from far off on the other side,
    decided there by one switch), then a step to `after_off` on the other: the commands after it,
    with the first side's last command before them."""
    rng = np.random.default_rng(seed)
    p, s = policy.make("adaptive", FS, [point], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    f_a = point * (1.0 - before_off if up else 1.0 + before_off)
    f_b = point * (1.0 + after_off if up else 1.0 - after_off)
    run(p, s, _readings(rng, point * (1.25 if up else 0.8), 4.0, 0.0, scatter))
    before = run(p, s, _readings(rng, f_a, 8.0, 4.0, scatter), t0=4.0)
    assert before[-1] == (1.0 if up else 0.0)  # settled on the first side (max below the point)
    return before[-1], run(p, s, _readings(rng, f_b, seconds_after, 12.0, scatter), t0=12.0)


def _decided_once_by(last_before, after, by_s, up):
    expected = 0.0 if up else 1.0
    assert np.all(after[int(by_s * FS):] == expected), np.nonzero(after != expected)[0][-1] / FS
    assert np.count_nonzero(np.diff(np.concatenate([[last_before], after]))) == 1


@settings(max_examples=30, deadline=None)
@given(point=st.floats(0.8, 15.0), before_off=st.floats(0.008, 0.028), after_off=st.floats(0.008, 0.028),
       up=st.booleans(), scatter=st.floats(0.0, 0.001), seed=st.integers(0, 2**31 - 1))
def test_a_small_step_across_a_point_is_decided_once_the_readings_are_calm(point, before_off, after_off, up,
                                                                           scatter, seed):
    # a narrow decision is held against the readings' beat after a switch (2-3 %), so a step of
    # 1.6-5.6 % across a point from a settled input (10.4 -> 10.8 Hz across 10.63 Hz) found the
    # damper held at the old side's setting for the whole step. Required: the new side's setting in
    # one switch, within CALM_S + 1 s + 7 periods of the step (the running mean's time constant is
    # MEAN_PERIODS periods, and 3.5 of them take a 5.6 % step to within the calm band's 0.25 %).
    # The matrix's 1 s + 2 periods is not met for such steps: telling them from a beat takes the
    # calm time.
    f_b = point * (1.0 + after_off if up else 1.0 - after_off)
    last, after = _small_step_across(point, before_off, after_off, up, scatter, seed, 16.0)
    _decided_once_by(last, after, policy.CALM_S + 1.0 + 7.0 / f_b, up)


@settings(max_examples=30, deadline=None)
@given(point=st.floats(4.0, 15.0), before_off=st.floats(0.008, 0.028), after_off=st.floats(0.008, 0.028),
       up=st.booleans(), scatter=st.floats(0.0002, 0.001), seed=st.integers(0, 2**31 - 1))
def test_a_small_step_long_after_the_last_switch_does_not_wait_for_a_calm_time(point, before_off, after_off, up,
                                                                              scatter, seed):
    # the narrow decision's hold is against the beat its own switch sets off: once the mean has been
    # calm for CALM_S since that switch (here 8 s before the step), the beat is over, and a small step
    # across a point is decided as soon as the mean is steady beyond the settled margin and not
    # drifting, not after a calm time of its own (2.17 -> 2.288 Hz at 1 mm across 2.262 Hz held
    # maximum 4.4 s). Required: the new side's setting in one switch before CALM_S has passed since
    # the step, where the running mean itself converges well within it (its time constant is
    # MEAN_PERIODS periods: half a second at 4 Hz; below, the mean's own convergence takes seconds,
    # and the bound of the test above holds); the scatter keeps the mean off the very calm route
    last, after = _small_step_across(point, before_off, after_off, up, scatter, seed, policy.CALM_S + 2.0)
    _decided_once_by(last, after, policy.CALM_S, up)


@settings(max_examples=30, deadline=None)
@given(point=st.floats(0.8, 15.0), before_off=st.floats(0.008, 0.028), after_off=st.floats(0.003, 0.028),
       up=st.booleans(), scatter=st.floats(0.0, 0.00005), seed=st.integers(0, 2**31 - 1))
def test_a_small_step_onto_a_steady_input_is_decided_once_the_mean_is_very_calm(point, before_off, after_off,
                                                                                up, scatter, seed):
    # the same small step, read as precisely as the zero crossing reads a steady input near the wheel
    # mode (+-0.004 % at 13.339 Hz): the mean moves by less than a tenth of the settled margin
    # against its lag, which no beat able to carry it across the margin does for more than 0.46 s,
    # so the new side's setting must come within TIGHT_CALM_S and 1 s after the mean has converged
    # that far, in one switch. Converging (time constant MEAN_PERIODS periods) on a step of up to
    # 5.6 % with its lag (a period, at least 0.3 s) behind it, the mean leads the lag by at most
    # 3 x the step x exp(-t / the slower of the two): below 0.05 % within 6 of their time constants.
    # That holds from 0.3 % past the point, inside the settled margin (0.5 %): the mean has moved
    # less than the readings' scatter could move it, so it decides with the first decision's margin
    f_b = point * (1.0 + after_off if up else 1.0 - after_off)
    by_s = policy.TIGHT_CALM_S + 1.0 + 6.0 * max(policy.MEAN_PERIODS / f_b, policy.STEADY_MIN_S)
    last, after = _small_step_across(point, before_off, after_off, up, scatter, seed, by_s + 2.0)
    _decided_once_by(last, after, by_s, up)


@settings(max_examples=30, deadline=None)
@given(point=st.floats(0.8, 15.0), where=st.floats(-0.003, 0.003), scatter=st.floats(0.0, 0.002),
       from_above=st.booleans(), seed=st.integers(0, 2**31 - 1))
def test_an_input_sitting_on_a_point_does_not_chatter(point, where, scatter, from_above, seed):
    rng = np.random.default_rng(seed)
    p, s = policy.make("adaptive", FS, [point], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    run(p, s, _readings(rng, point * (1.25 if from_above else 0.8), 4.0, 0.0, scatter))
    u = run(p, s, _readings(rng, point * (1.0 + where), 20.0, 4.0, scatter), t0=4.0)
    assert np.count_nonzero(np.diff(u)) <= 1


@settings(max_examples=30, deadline=None)
@given(point=st.floats(0.8, 4.0), swing=st.floats(0.005, 0.018), beat_hz=st.floats(0.2, 0.6),
       seed=st.integers(0, 2**31 - 1))
def test_a_slow_swing_of_the_readings_around_a_point_switches_once_at_most(point, swing, beat_hz, seed):
    # after a switch near the body mode the suspension's free response beats with the input, and
    # the readings swing slowly around the input's frequency for seconds: one input, one decision
    rng = np.random.default_rng(seed)
    p, s = policy.make("adaptive", FS, [point], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    run(p, s, _readings(rng, point * 0.8, 4.0, 0.0, 0.0))
    t = np.arange(int(20.0 * FS)) / FS
    phase = rng.uniform(0, 2 * np.pi)
    f = point * (1.0 + swing * np.sin(2 * np.pi * beat_hz * t + phase))
    u = run(p, s, f, t0=4.0)
    assert np.count_nonzero(np.diff(u)) <= 1


@pytest.mark.parametrize("leak_s", [0.05, 0.15])
def test_a_reading_taken_just_before_the_estimate_moves_is_undone(leak_s):
    # after 14.8 -> 1.92 Hz at 1.7 mm the lock-in read 1.55 mm within 0.1 s of the step, before the
    # identifier moved (the new input demodulated at the old frequency); the policy kept that
    # reading's points for 1.8 s. Required: after the estimate moves, the points are the 1.7 mm
    # input's. A leak shorter than AMP_CONFIRM_PERIODS (9 % low: a move within LOG_AMP_JUMP) never
    # moves them; a longer one does, and the rebuild that close before the estimate leaves its band
    # is undone
    schedule = [(0.0015, [1.96, 13.5], "max"), (0.0017, [1.88, 13.5], "max")]
    p, s = policy.make("adaptive", FS, [], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       schedule=schedule, settled_hysteresis=0.005)
    t = 0.0
    for _ in range(int(4.0 * FS)):  # a steady 14.8 Hz input read at 1.70 mm
        policy.decide(s, p, t, 14.8, 1.0, True, 0.0, 0.0, 0.0017)
        t += 1.0 / FS
    assert math.exp(s[policy.S_WORK_LOG_AMP]) == pytest.approx(0.0017)
    for _ in range(int(leak_s * FS)):  # the leak: 9 % low, the estimate not yet moved
        policy.decide(s, p, t, 14.8, 1.0, True, 0.0, 0.0, 0.00155)
        t += 1.0 / FS
    confirmed = leak_s * 14.8 >= policy.AMP_CONFIRM_PERIODS
    assert math.exp(s[policy.S_WORK_LOG_AMP]) == pytest.approx(0.00155 if confirmed else 0.0017)
    policy.decide(s, p, t, 14.27, 1.0, True, 0.0, 0.0, 0.0)  # the estimate moves, no reading
    assert math.exp(s[policy.S_WORK_LOG_AMP]) == pytest.approx(0.0017)


@settings(max_examples=40, deadline=None)
@given(point=st.floats(0.8, 15.0), off=st.floats(0.003, 0.0049), over=st.floats(0.006, 0.015),
       transient_s=st.floats(0.35, 0.55), below=st.booleans(), scatter=st.floats(0.0, 0.00005),
       seed=st.integers(0, 2**31 - 1))
def test_a_decision_on_a_steps_transient_is_taken_again_where_the_readings_settle(point, off, over, transient_s,
                                                                                   below, scatter, seed):
    # after 0.991 -> 13.38 Hz at 2 mm (comfort) the readings passed 13.61 and 13.57 Hz, steady enough
    # for a first decision on the far side of the point at 13.446 Hz, then dipped out of their band
    # and settled 0.49 % on the near side, inside the settled margin of any later decision: the
    # transient's setting was held for the whole step. Required: an input reached by a large step,
    # whose readings first hold `over` beyond the point for up to 0.55 s, then dip (3 %) out of
    # their band, and settle `off` (0.3-0.49 %) on the other side, has that side's setting from 1 s
    # + 2 periods after the step (where the robustness matrix starts judging) and keeps it
    rng = np.random.default_rng(seed)
    p, s = policy.make("adaptive", FS, [point], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    side = -1.0 if below else 1.0  # where the input settles
    run(p, s, _readings(rng, point * (1.0 + side * 0.5), 4.0, 0.0, scatter))
    f_to = point * (1.0 + side * off)
    readings = np.concatenate([_readings(rng, point * (1.0 - side * over), transient_s, 0.0, scatter),
                               _readings(rng, f_to * (1.0 + side * 0.03), 0.1, 0.0, scatter),
                               _readings(rng, f_to, 6.0, 0.0, scatter)])
    after = run(p, s, readings, t0=4.0)
    expected = 1.0 if below else 0.0  # max below the point, min above
    judged = after[int((1.0 + 2.0 / f_to) * FS):]
    assert np.all(judged == expected), (np.nonzero(judged != expected)[0][-1] / FS)


@settings(max_examples=30, deadline=None)
@given(f=st.floats(0.8, 12.0), depth=st.floats(0.015, 0.09), phase=st.floats(0.0, 2.0 * math.pi),
       beat_share=st.floats(0.3, 0.95), held_off=st.floats(0.015, 0.09), low=st.booleans())
def test_amplitude_readings_move_the_points_only_when_held_off_them(f, depth, phase, beat_share, held_off, low):
    # after a step the input amplitude's readings beat with the body mode's transient (3.7 % low,
    # then 0.8 % high, over 1.5 s after 6.676 -> 1.835 Hz at 1.87 mm), and points rebuilt on a beat's
    # trough put safety's point above the input for 5 s. Required: readings within LOG_AMP_JUMP of the
    # points' amplitude that never stay on one side of it for AMP_CONFIRM_PERIODS (a beat whose half
    # period is shorter) leave the points as they are; a reading held off them (on one side, still
    # within LOG_AMP_JUMP) for longer moves them
    schedule = [(0.0015, [1.96, 13.5], "max"), (0.0025, [1.70, 13.5], "max")]
    p, s = policy.make("adaptive", FS, [], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       schedule=schedule, settled_hysteresis=0.005)
    amp = 0.002
    t = 0.0
    for _ in range(int(3.0 * FS)):  # a steady input read at 2 mm: the points are built at 2 mm
        policy.decide(s, p, t, f, 1.0, True, 0.0, 0.0, amp)
        t += 1.0 / FS
    assert math.exp(s[policy.S_WORK_LOG_AMP]) == pytest.approx(amp)
    beat_s = 2.0 * beat_share * policy.AMP_CONFIRM_PERIODS / f  # half a beat: shorter than the confirmation
    for i in range(int(6.0 * FS)):
        reading = amp * (1.0 + depth * math.sin(2.0 * math.pi * i / FS / beat_s + phase))
        policy.decide(s, p, t, f, 1.0, True, 0.0, 0.0, reading)
        t += 1.0 / FS
        assert math.exp(s[policy.S_WORK_LOG_AMP]) == pytest.approx(amp), (i / FS, reading)
    held = amp * (1.0 - held_off if low else 1.0 + held_off)
    for _ in range(int((policy.AMP_CONFIRM_PERIODS / f + 0.3) * FS)):
        policy.decide(s, p, t, f, 1.0, True, 0.0, 0.0, held)
        t += 1.0 / FS
    assert math.exp(s[policy.S_WORK_LOG_AMP]) == pytest.approx(held)


@pytest.mark.parametrize("dip_hz", [9.0, 9.9, 10.4])
def test_points_undone_while_frozen_after_a_switch_keep_its_setting(dip_hz):
    # the default sweep near the wheel mode: the amplitude reading moved the points, the estimate
    # then passed the point (minimum -> maximum at 10.9 Hz), and the switch's own transient read
    # 9.9 Hz: leaving its band so soon after the rebuild undid the points, and the band of that
    # reading took minimum damping for 0.44 s where maximum was right. Required: a reading across
    # the point while the band is frozen after a switch switches nothing back, whatever it undoes
    schedule = [(0.0025, [10.62], "min"), (0.0030, [10.60], "min")]
    p, s = policy.make("adaptive", FS, [], "min", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       schedule=schedule, settled_hysteresis=0.005)
    t, us = 0.0, []
    n_ramp = int(1.4 * FS)
    for i in range(int(3.0 * FS) + n_ramp):  # 10.3 Hz steady, then a ramp to 11 Hz over 1 s
        tr = max(i - int(3.0 * FS), 0) / FS
        f = 10.3 + 0.7 * min(tr, 1.0)
        if 1.0 <= tr < 1.05:
            f = dip_hz  # the switch's transient, 0.1 s after it
        amp = 0.0027 if tr < 0.64 else 0.0028  # the points rebuilt at 2.8 mm just before the switch
        us.append(policy.decide(s, p, t, f, 1.0, True, 0.0, 0.0, amp))
        t += 1.0 / FS
    after = np.array(us[-n_ramp:])
    switched = int(np.argmax(after == 1.0))
    assert 0 < switched < int(1.0 * FS)  # maximum taken on the ramp, before the dip
    assert np.all(after[switched:] == 1.0), (switched / FS, np.nonzero(after[switched:] == 0.0)[0][0] / FS)


@settings(max_examples=30, deadline=None)
@given(f=st.floats(1.945, 1.985), reading_periods=st.floats(1.5, 3.5), reading=st.sampled_from([None, 0.002, 0.005]))
def test_before_the_first_amplitude_reading_a_decision_the_sets_disagree_on_waits_for_it(f, reading_periods, reading):
    # 15.439 -> 1.734 Hz at 5 mm (comfort): the tyre had left the road at 15.4 Hz, so no amplitude
    # reading had come, and the middle set's point took maximum damping 1.7 s after the step, 0.4 s
    # before the first reading moved the points to the 5 mm set's, where minimum was right.
    # Required: with no reading yet, a settled decision that the sets disagree on waits for one (up
    # to AMP_WAIT_PERIODS periods from when the readings began to hold steady), then takes that
    # reading's set; without one it takes the middle set's
    schedule = [(0.001, [2.4], "max"), (0.002, [2.0], "max"), (0.005, [1.6], "max")]
    p, s = policy.make("adaptive", FS, [], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       schedule=schedule, settled_hysteresis=0.005)
    t = 0.0
    for _ in range(int(3.0 * FS)):  # above every point, no amplitude reading (the tyre leaves the road)
        assert policy.decide(s, p, t, 5.0, 1.0, True, 0.0, 0.0, 0.0) in (0.0, 1.0)
        t += 1.0 / FS
    assert s[policy.S_U] == 0.0
    # the step onto f, inside the 2 mm point's wide hysteresis (its settled margin takes maximum), above
    # the 5 mm set's point (minimum)
    step, us = t, []
    first_reading = step + reading_periods / f
    wait_over = step + policy.AMP_WAIT_PERIODS / f  # (the readings held steady from the step on)
    while t < step + (policy.AMP_WAIT_PERIODS + 2.0) / f:
        amp = reading if reading is not None and t >= first_reading else 0.0
        us.append((t, policy.decide(s, p, t, f, 1.0, True, 0.0, 0.0, amp)))
        t += 1.0 / FS
    until = first_reading if reading is not None else wait_over - 2.0 / FS
    assert all(u == 0.0 for tu, u in us if tu < until), "a decision before the reading (or the wait's end)"
    right = 0.0 if reading == 0.005 else 1.0  # 5 mm: minimum; 2 mm, or none (the middle set): maximum
    assert us[-1][1] == right
    assert sum(1 for (_, a), (_, b) in zip(us, us[1:], strict=False) if a != b) <= 1


@settings(max_examples=30, deadline=None)
@given(f=st.floats(2.33, 2.39), reading_periods=st.floats(1.5, 3.5), reading=st.sampled_from([0.001, 0.002, 0.005]))
def test_after_a_step_the_new_input_s_first_reading_moves_the_points_also_while_frozen(f, reading_periods, reading):
    # 14.412 -> 1.903 Hz at 2 mm (comfort): the vibrator gave 1.59 mm at 14.4 Hz, that reading's point
    # (1.952 Hz) took maximum damping 1.7 s after the step, the new input's first reading (2.0 mm,
    # minimum) came 0.5 s later, and the freeze after the switch held maximum 0.5 s more. Required:
    # after a step the old input's points decide as soon as the estimate holds steady (not waiting
    # for the new input's reading: most steps keep their amplitude), and the new input's first
    # reading moves the points and the setting at once (within the dwell), frozen or not
    schedule = [(0.001, [2.4], "max"), (0.002, [2.0], "max"), (0.005, [1.6], "max")]
    dwell_s = 0.2
    p, s = policy.make("adaptive", FS, [], "max", hysteresis=0.03, dwell_s=dwell_s, gate_m_s2=0.0,
                       schedule=schedule, settled_hysteresis=0.005)
    t = 0.0
    for _ in range(int(3.0 * FS)):  # the old input: above every point, read as 1 mm
        policy.decide(s, p, t, 8.0, 1.0, True, 0.0, 0.0, 0.001)
        t += 1.0 / FS
    assert s[policy.S_U] == 0.0 and math.exp(s[policy.S_WORK_LOG_AMP]) == pytest.approx(0.001)
    # the step onto f: inside the old (1 mm) set's point's wide hysteresis (its settled margin takes
    # maximum), above the others' points (minimum)
    step, us = t, []
    first_reading = step + reading_periods / f
    while t < step + (reading_periods + 3.0) / f:
        amp = reading if t >= first_reading else 0.0
        us.append((t, policy.decide(s, p, t, f, 1.0, True, 0.0, 0.0, amp)))
        t += 1.0 / FS
    before = [u for tu, u in us if tu < first_reading]
    assert before[-1] == 1.0, "no decision on the old input's points before the new input's reading"
    right = 1.0 if reading == 0.001 else 0.0
    assert all(u == right for tu, u in us if tu >= first_reading + dwell_s + 2.0 / FS), "the new points not taken"
    assert sum(1 for (_, a), (_, b) in zip(us, us[1:], strict=False) if a != b) <= 2


@settings(max_examples=40, deadline=None)
@given(f=st.floats(2.33, 2.39), reading_periods=st.floats(1.5, 3.5), reading=st.sampled_from([0.001, 0.002, 0.005]),
       rise_periods=st.floats(0.2, 0.8), ripple=st.floats(0.0, 0.1), phase=st.floats(0.0, 2.0 * math.pi),
       middle_agrees=st.booleans())
def test_after_a_step_an_unchecked_reading_well_above_the_points_amplitude_holds_their_decision(
        f, reading_periods, reading, rise_periods, ripple, phase, middle_agrees):
    # 19.996 -> 1.709 Hz at 5 mm (safety): the vibrator gave 2.8 mm at 20 Hz, that reading's point took
    # maximum damping 1.66 s after the step, the lock-in's unchecked reading then 4.96 mm, and the new
    # input's first reading (5.0 mm, minimum) came 0.9 s later, 0.4 s into the judged window.
    # Required: after a step, while the lock-in's unchecked reading (rising from nothing to the new
    # input's amplitude within 0.2-0.8 periods of the readings holding steady, rippled by up to 10 %)
    # is more than AMP_EVIDENCE times the points' amplitude and the calibrated set nearest it takes
    # the other setting, the decision waits for the new input's first reading; one rising to the
    # points' amplitude, or whose nearest set agrees with the points in force (17.653 -> 1.625 Hz at
    # 5 mm, 3.6 mm read at 17.7 Hz: both maximum), does not hold the old points' decision
    schedule = [(0.001, [2.4], "max"), (0.002, [2.5 if middle_agrees else 2.0], "max"), (0.005, [1.6], "max")]
    dwell_s = 0.2
    p, s = policy.make("adaptive", FS, [], "max", hysteresis=0.03, dwell_s=dwell_s, gate_m_s2=0.0,
                       schedule=schedule, settled_hysteresis=0.005)
    t = 0.0
    for _ in range(int(3.0 * FS)):  # the old input: above every point, read as 1 mm
        policy.decide(s, p, t, 8.0, 1.0, True, 0.0, 0.0, 0.001, 0.001)
        t += 1.0 / FS
    assert s[policy.S_U] == 0.0
    step, us = t, []
    first_reading = step + reading_periods / f
    while t < step + (reading_periods + 3.0) / f:
        since = (t - step) * f  # periods
        raw = reading * min(1.0, since / rise_periods) * (1.0 + ripple * math.sin(2.0 * math.pi * since + phase))
        amp = reading if t >= first_reading else 0.0
        us.append((t, policy.decide(s, p, t, f, 1.0, True, 0.0, 0.0, amp, raw)))
        t += 1.0 / FS
    if reading == 0.001 or (reading == 0.002 and middle_agrees):
        # the old points decide (maximum) and stay right
        assert [u for tu, u in us if tu < first_reading][-1] == 1.0
        assert all(u == 1.0 for tu, u in us if tu >= first_reading)
    else:  # another setting: minimum throughout, no switch
        assert all(u == 0.0 for _, u in us), next(tu - step for tu, u in us if u != 0.0)


@settings(max_examples=20, deadline=None)
@given(f=st.floats(2.12, 2.32), hold_s=st.floats(3.0, 8.0))
def test_an_input_s_amplitude_steps_at_one_frequency_each_move_the_setting(f, hold_s):
    # `rig sim --profile amplitude-steps`: 1.84 Hz, 1.5 -> 2.5 -> 1.2 -> 2 mm, each step switches.
    # Holding a switch's answer (the readings right after it, which a model's masses off the plant's
    # make depend on the setting) must not hold the input's later amplitude steps: every step of the
    # reading to a set with the other setting at f has switched 1.5 s after it (a bound chosen above
    # the readings' confirmation, AMP_CONFIRM_PERIODS periods, and the dwell; not an issue's target)
    schedule = [(0.001, [2.4], "max"), (0.002, [2.0], "max"), (0.005, [1.6], "max")]
    dwell_s = 0.2
    p, s = policy.make("adaptive", FS, [], "max", hysteresis=0.03, dwell_s=dwell_s, gate_m_s2=0.0,
                       schedule=schedule, settled_hysteresis=0.005)
    t, us = 0.0, []
    for k, amp in enumerate((0.001, 0.002, 0.001, 0.005)):  # max, min, max, min at f
        start = t
        while t < start + hold_s:
            us.append((k, t - start, policy.decide(s, p, t, f, 1.0, True, 0.0, 0.0, amp)))
            t += 1.0 / FS
    for k, right in enumerate((1.0, 0.0, 1.0, 0.0)):
        late = [u for step, since, u in us if step == k and since >= 1.5]
        assert late and all(u == right for u in late), f"amplitude step {k} at {k * hold_s:.1f} s not followed"



# missed today (the requirement kept): at 4 Hz a transient converging in 0.055 s onto 0.195 % above
# the point is decided 2 ms after the judged window opens (the mean lags the last readings)
@pytest.mark.xfail(strict=True, reason="known miss: the first decision 2 ms late at 4 Hz, converge_s 0.055 s")
@settings(max_examples=40, deadline=None)
# (the known miss drawn in CI, so that draws outside CI, which may not find it, keep the failure)
@example(point=4.0, off=0.001953125, below=False, overshoot=0.046875, converge_s=0.0546875, scatter=0.0, seed=0)
@given(point=st.floats(0.8, 15.0), off=st.floats(0.0015, 0.005), below=st.booleans(),
       overshoot=st.floats(0.035, 0.06), converge_s=st.floats(0.02, 0.06), scatter=st.floats(0.0, 0.0002),
       seed=st.integers(0, 2**31 - 1))
def test_an_input_settling_near_a_point_gets_its_side_after_a_transient_across_it(point, off, below, overshoot,
                                                                                converge_s, scatter, seed):
    # after 2.912 -> 13.416 Hz at 2 mm (comfort), 0.23 % below the point at 13.444 Hz where minimum
    # damping is 5.3 % better, the step's first readings passed 13.77 Hz (maximum, on the wide
    # margin) and the mean then held within 0.002 % of 13.416 Hz, inside the first decision's margin
    # (0.25 %): maximum was kept for the whole step. Required: an input that settles 0.15-0.5 % from
    # a point, its readings within 3 sigma + 0.1 % of it, whose step's first readings cross the point
    # beyond the wide margin (converging in 0.02-0.06 s), has its own side's setting from 1 s + 2
    # periods after the step to the end, in at most two switches
    assume(off > policy.DECISION_FLOOR + policy.DECISION_SCATTER * scatter)
    rng = np.random.default_rng(seed)
    p, s = policy.make("adaptive", FS, [point], "max", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    side = -1.0 if below else 1.0
    before = run(p, s, _readings(rng, point * (1.0 + side * 0.5), 4.0, 0.0, scatter))
    f_to = point * (1.0 + side * off)
    t = np.arange(int(8.0 * FS)) / FS
    t_read = np.floor(t * 2.0 * f_to) / (2.0 * f_to)  # a new reading every half period, held
    start = point * (1.0 - side * overshoot)
    noise = rng.standard_normal(t_read.size)[np.round(t_read * 2.0 * f_to).astype(int)]
    readings = (f_to + (start - f_to) * np.exp(-t_read / converge_s)) * (1.0 + scatter * noise)
    after = run(p, s, readings, t0=4.0)
    expected = 1.0 if below else 0.0  # max below the point, min above
    assert before[-1] == expected
    judged = after[int((1.0 + 2.0 / f_to) * FS):]
    assert np.all(judged == expected), (np.nonzero(judged != expected)[0][-1] / FS)
    assert np.count_nonzero(np.diff(np.concatenate([before[-1:], after]))) <= 2


@settings(max_examples=40, deadline=None)
@given(point=st.floats(1.0, 15.0), ratio=st.floats(1.05, 1.12), share=st.floats(0.2, 0.9),
       above=st.floats(0.04, 0.2), first_s=st.floats(0.1, 0.5), scatter=st.floats(0.0, 0.0002),
       seed=st.integers(0, 2**31 - 1))
def test_readings_passing_a_narrow_band_do_not_switch_into_it(point, ratio, share, above, first_s, scatter, seed):
    # comfort at 2 mm: minimum below 13.447 Hz, maximum up to 14.3 Hz, minimum above. After 0.948 ->
    # 13.374 Hz the step's first reading, 16.5 Hz, took the band above (minimum, the command), the
    # readings out of the freeze came at 13.37 Hz, 0.5 % below the lower point (inside its margin),
    # and the wide margin moved one band down, into the maximum band, where neither the input nor the
    # readings were: maximum for 2.2 s, where minimum was right. Required: readings that jump from
    # beyond a narrow band to within the margin of its far point, on the command's side of it, do
    # not switch the damper at all
    rng = np.random.default_rng(seed)
    upper = point * ratio
    p, s = policy.make("adaptive", FS, [point, upper], "min", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    before = run(p, s, _readings(rng, point * 0.7, 4.0, 0.0, scatter))
    assert before[-1] == 0.0
    margin = min(0.03, 0.25 * math.log(ratio))  # the lower point's (a quarter of the narrow band)
    f_to = point * (1.0 - share * margin)
    readings = np.concatenate([_readings(rng, upper * (1.0 + above), first_s, 0.0, scatter),
                               _readings(rng, f_to, 6.0, 0.0, scatter)])
    after = run(p, s, readings, t0=4.0)
    assert np.all(after == 0.0), (np.nonzero(after != 0.0)[0][0] / FS)


@settings(max_examples=40, deadline=None)
@given(point=st.floats(1.0, 15.0), ratio=st.floats(1.05, 1.12), middle=st.floats(0.3, 0.7),
       above=st.floats(0.04, 0.2), first_s=st.floats(0.1, 0.5), off=st.floats(0.0001, 0.0009),
       scatter_share=st.floats(0.0, 0.25), seed=st.integers(0, 2**31 - 1))
def test_a_margin_keeps_the_command_and_never_makes_a_switch(point, ratio, middle, above, first_s, off, scatter_share,
                                                             seed):
    # comfort at 2 mm: minimum below 13.447 Hz, maximum up to 14.3 Hz, minimum above. After 0.884 ->
    # 13.43 Hz (maximum before) the step's first readings, above 14.3 Hz, switched to minimum and froze
    # the band; out of the freeze the readings came 0.12 % below the point at 13.447 Hz, inside the
    # margin a decision on their mean takes, and the band, moved down into the maximum band and held
    # there by that margin, switched to maximum for 0.9 s where minimum, the command, was right.
    # Required: readings that settle within a point's margin on the side whose setting the command is
    # (the readings' scatter within a quarter of their distance to it) do not switch the damper away from it
    rng = np.random.default_rng(seed)
    scatter = scatter_share * off
    upper = point * ratio
    p, s = policy.make("adaptive", FS, [point, upper], "min", hysteresis=0.03, dwell_s=0.2, gate_m_s2=0.0,
                       settled_hysteresis=0.005)
    before = run(p, s, _readings(rng, point * ratio ** middle, 4.0, 0.0, scatter))
    assert before[-1] == 1.0  # the narrow band's maximum
    f_to = point * (1.0 - off)  # minimum's side of the point, within any margin of it
    readings = np.concatenate([_readings(rng, upper * (1.0 + above), first_s, 0.0, scatter),
                               _readings(rng, f_to, 6.0, 0.0, scatter)])
    after = run(p, s, readings, t0=4.0)
    assert after[int(first_s * FS) - 1] == 0.0  # the first readings' minimum
    back = np.nonzero(after[int(first_s * FS):] != 0.0)[0]
    assert back.size == 0, (back[0] / FS + first_s)
