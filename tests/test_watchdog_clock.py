"""The watchdogs' clock: host time while the loop ticks, the host's own pauses taken out."""

from __future__ import annotations

import math

import pytest

from rig.watchdog_clock import WatchdogClock


def ticks(clock, start, stop, dt=1e-3):
    t = start
    while t < stop - 1e-12:
        t += dt
        clock.tick(t)
    return t


def test_at_the_loop_rate_an_age_is_host_time():
    c = WatchdogClock(0.01)
    c.tick(100.0)
    assert c.age("damper", 100.0) == 0.0
    ticks(c, 100.0, 100.25)
    assert c.age("damper", 100.0) == pytest.approx(0.25, abs=1e-9)
    assert c.paused_s == 0.0


def test_a_pause_of_the_host_adds_at_most_one_step():
    c = WatchdogClock(0.01)
    c.tick(0.0)
    c.age("damper", 0.0)
    ticks(c, 0.0, 0.005)
    c.tick(0.005 + 0.130)  # the host was away for 130 ms
    assert c.age("damper", 0.0) == pytest.approx(0.005 + 0.01)
    assert c.paused_s == pytest.approx(0.120)
    # a real silence after the pause is still timed at the host's rate
    t = ticks(c, 0.135, 0.235)
    assert c.age("damper", 0.0) == pytest.approx(0.015 + 0.1, abs=1e-9)
    # a new status resets the age; one that came just before this tick is that much old
    c.tick(t + 1e-3)
    assert c.age("damper", t + 0.5e-3) == pytest.approx(0.5e-3)


def test_never_seen_is_infinitely_old_and_a_bad_step_is_refused():
    c = WatchdogClock(0.01)
    c.tick(1.0)
    assert c.age("vibrator", None) == math.inf
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError):
            WatchdogClock(bad)
