"""The real-time loop's clock on a simulated time line (no sleeping, no wall-clock asserts): frames
that arrive on time, late, in bursts after a pause, or not at all; ticks that take their CPU time or
much longer. Whatever arrives, a tick never starts before its place on the grid (the tick index is
the set-point's time), every scheduled tick is run or counted as skipped, and an overrun is a tick
that ended after the next frame was due."""

from __future__ import annotations

import math
from contextlib import contextmanager
from typing import NamedTuple

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig import tick_clock
from rig.tick_clock import MAX_TAKE_BACK, TickClock

pytestmark = pytest.mark.timeout(120)

FS = 1000.0
PERIOD = 1.0 / FS


class FakeTime:
    """time.monotonic and sleep_until on a time line the test moves."""

    def __init__(self, t0: float = 100.0):
        self.now = t0

    def monotonic(self) -> float:
        return self.now

    def sleep_until(self, deadline: float) -> None:
        self.now = max(self.now, deadline)


class Board:
    """Frames at given arrival times; `wait_readable` as the serial port's (True once bytes wait)."""

    def __init__(self, clock: FakeTime, arrivals: list[float]):
        self.clock, self.arrivals, self.next = clock, arrivals, 0

    def wait_readable(self, timeout_s: float) -> bool:
        if self.next < len(self.arrivals) and self.arrivals[self.next] <= self.clock.now:
            return True
        wake = self.clock.now + timeout_s
        if self.next < len(self.arrivals) and self.arrivals[self.next] <= wake:
            self.clock.now = self.arrivals[self.next]
            return True
        self.clock.now = wake
        return False

    def read_all(self) -> int:
        n = 0
        while self.next < len(self.arrivals) and self.arrivals[self.next] <= self.clock.now:
            self.next += 1
            n += 1
        return n


@contextmanager
def simulated_time():
    ft = FakeTime()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tick_clock, "time", ft)
        mp.setattr(tick_clock, "sleep_until", ft.sleep_until)
        yield ft


@pytest.fixture
def fake_time():
    with simulated_time() as ft:
        yield ft


def arrivals(t0: float, n: int, jitter: list[float], pauses: dict[int, float], catch_up: float) -> list[float]:
    """Frame i is due at t0 + i periods (plus jitter). A pause before frame i holds it and every
    later frame back, and the board then sends what it held `catch_up` times faster than its rate
    (the mock board catches up on what it owes; a real one's buffer drains at the link's rate)."""
    out, release, behind = [], -math.inf, False
    for i in range(n):
        due = t0 + i * PERIOD + jitter[i % len(jitter)]
        if i in pauses:  # the board stops before frame i and resumes `pauses[i]` later
            release, behind = due + pauses[i], True
        arrival = due
        if behind:
            arrival = max(due, release, out[-1] + PERIOD / catch_up)
            behind = arrival > due
        out.append(arrival)
    return out


class Tick(NamedTuple):
    woke: float
    grid_point: float  # of the tick as it woke
    k: int  # the set-point's sample
    newest: int  # the newest frame read so far (the board's sample)
    overran: bool
    waited: float  # how long the oldest frame it read had waited in the buffer (nan: none read)


def run_ticks(ft: FakeTime, clock: TickClock, board: Board, n_ticks: int, tick_s, stall: dict[int, float]):
    """The loop's shape (rig.rt_process.RealTimeLoop.run) on the fake time line: wait, read, work,
    end the tick."""
    rows = []
    for j in range(n_ticks):
        woke, lateness = clock.wait(board.wait_readable)
        assert lateness >= 0.0
        grid_point = clock.deadline()
        first = board.arrivals[board.next] if board.next < len(board.arrivals) else math.nan
        waited = math.nan
        if board.read_all():  # the rt loop's read: the newest frame's board time (frame i at i periods)
            waited = woke - first
            clock.frame_read((board.next - 1) * PERIOD)
        k = clock.k
        ft.now += tick_s + stall.get(j, 0.0)
        rows.append(Tick(woke, grid_point, k, board.next - 1, clock.end_tick(ft.now), waited))
    return rows


@settings(max_examples=60, deadline=None)
@given(jitter=st.lists(st.floats(-0.3e-3, 0.3e-3), min_size=1, max_size=20),
       pauses=st.dictionaries(st.integers(5, 400), st.floats(2e-3, 0.2), max_size=4),
       stalls=st.dictionaries(st.integers(0, 300), st.floats(0.0, 0.05), max_size=4),
       tick_s=st.floats(50e-6, 400e-6), catch_up=st.floats(1.5, 50.0))
def test_a_tick_never_runs_ahead_of_its_grid_and_every_scheduled_tick_is_accounted(
        jitter, pauses, stalls, tick_s, catch_up):
    with simulated_time() as fake_time:
        check_grid(fake_time, jitter, pauses, stalls, tick_s, catch_up)


def check_grid(fake_time, jitter, pauses, stalls, tick_s, catch_up):
    t_first = fake_time.now + 0.01
    board = Board(fake_time, arrivals(t_first, 2000, jitter, pauses, catch_up))
    clock = TickClock(FS, max_consecutive_overruns=10**9, pacing="frames")
    assert board.wait_readable(1.0)
    clock.start(first_frame_at=fake_time.now)
    rows = run_ticks(fake_time, clock, board, 300, tick_s, stalls)
    for r in rows:
        # a tick never starts more than half a period early (a burst does not run the loop ahead)
        assert r.woke >= r.grid_point - 0.5 * PERIOD - 1e-12, r
    assert clock.scheduled == clock.k  # run, skipped or taken back: every tick on the grid is one of them
    assert clock.ticks == len(rows)
    # the loop is behind the clock by less than the tick it is in, and ahead by at most the next
    assert fake_time.now - PERIOD - 1e-12 <= clock.deadline(clock.k) <= fake_time.now + 1.5 * PERIOD


@pytest.mark.parametrize("catch_up", [2.0, 10.0, 1000.0])
@pytest.mark.parametrize("pause_s", [0.05, 0.15, 0.4])
def test_a_paused_host_skips_the_ticks_it_slept_through_and_the_burst_after_does_not_run_ahead(
        fake_time, pause_s, catch_up):
    t_first = fake_time.now + 0.01
    # loop and board stop together after frame 200: the board's frames from then on are late
    board = Board(fake_time, arrivals(t_first, 3000, [0.0], {200: pause_s}, catch_up))
    clock = TickClock(FS, max_consecutive_overruns=10**9, pacing="frames")
    assert board.wait_readable(1.0)
    clock.start(first_frame_at=fake_time.now)
    run_ticks(fake_time, clock, board, 200, 100e-6, {})
    assert clock.overruns == 0 and clock.skipped == 0
    fake_time.now += pause_s  # the loop's pause
    rows = run_ticks(fake_time, clock, board, 300, 100e-6, {})
    # every tick the loop slept through is skipped but two (the one it runs late on waking, and the
    # last, whose frame has come), less the ticks run on the guard while the board's frames were
    # late that their frames took back
    assert pause_s * FS - 2 - 1 - MAX_TAKE_BACK <= clock.skipped - clock.repeated <= pause_s * FS - 1
    assert not rows[-1].overran
    assert clock.deadline(clock.k) <= fake_time.now + 1.5 * PERIOD  # the burst did not run it ahead


def test_frames_on_time_never_overrun_and_come_mid_period(fake_time):
    t_first = fake_time.now + 0.01
    board = Board(fake_time, arrivals(t_first, 1000, [0.0, 0.2e-3, -0.2e-3], {}, 1.0))
    clock = TickClock(FS, max_consecutive_overruns=5, pacing="frames")
    assert board.wait_readable(1.0)
    clock.start(first_frame_at=fake_time.now)
    rows = run_ticks(fake_time, clock, board, 800, 300e-6, {})
    assert not any(r.overran for r in rows)
    # woken by the frame: it never waits in the buffer for a tick
    assert max(r.waited for r in rows) <= 1e-9


@settings(max_examples=40, deadline=None)
@given(phase=st.floats(0.0, 1.0), drift_ppm=st.floats(-2000.0, 2000.0), late_at=st.integers(20, 300),
       late_by=st.floats(0.0, 3.0))
def test_the_grid_follows_the_frames_whatever_the_first_phase_drift_or_a_late_frame(phase, drift_ppm, late_at,
                                                                                   late_by):
    """The first wake may be on an acknowledgement (any phase), the board's clock may drift from the
    host's, and one frame may come periods late: after a settling the frames never wait for a tick."""
    with simulated_time() as ft:
        board_period = PERIOD * (1.0 + 1e-6 * drift_ppm)
        t_first = ft.now + 0.01 + phase * PERIOD
        arrive = [t_first + i * board_period for i in range(4000)]
        arrive[late_at] += late_by * PERIOD  # held back; the frames after it come on time
        arrive = [max(a, arrive[late_at]) if i > late_at else a for i, a in enumerate(arrive)]
        board = Board(ft, arrive)
        clock = TickClock(FS, max_consecutive_overruns=5, pacing="frames")
        ft.now = t_first - phase * PERIOD  # an acknowledgement came then: the grid starts out of phase
        clock.start(first_frame_at=ft.now)
        rows = run_ticks(ft, clock, board, 1500, 200e-6, {})
        settled = [r for r in rows[60:late_at] + rows[late_at + 100:] if math.isfinite(r.waited)]
        assert settled and max(r.waited for r in settled) <= 1e-9, max(r.waited for r in settled)
        assert not any(r.overran for r in rows[late_at + 100:])
        # and no tick was lost or gained for it: the set-point's sample keeps to the board's
        with_frames = [r for r in rows if math.isfinite(r.waited)]
        offsets = {r.k - r.newest for r in with_frames[60:late_at] + with_frames[late_at + 100:]}
        assert len(offsets) == 1, offsets


def test_a_silent_board_still_gets_one_tick_a_period(fake_time):
    clock = TickClock(FS, max_consecutive_overruns=5, pacing="frames")
    board = Board(fake_time, [])
    clock.start(first_frame_at=fake_time.now)
    rows = run_ticks(fake_time, clock, board, 100, 50e-6, {})
    assert not any(r.overran for r in rows)
    assert clock.k == 100 and clock.skipped == 0


def test_consecutive_overruns_trip_past_the_limit(fake_time):
    clock = TickClock(FS, max_consecutive_overruns=5, pacing="timer")
    clock.start()
    tripped_at = None
    for j in range(20):
        clock.wait()
        fake_time.now += 3 * PERIOD  # every tick takes three periods
        clock.end_tick(fake_time.now)
        if clock.too_many_overruns:
            tripped_at = j
            break
    assert tripped_at == 5  # the sixth overrun in a row
    assert clock.skipped >= 2 * 5


@pytest.mark.parametrize("pacing", ["timer", "frames"])
def test_a_loop_starved_between_ticks_on_time_is_caught_by_its_missed_fraction(fake_time, pacing):
    """Every fifth tick takes 60 ms (the CPU went to others) and the ones after it keep time: the
    consecutive count never passes 1, but most of the grid's ticks are skipped."""
    clock = TickClock(FS, max_consecutive_overruns=50, pacing=pacing, max_missed_fraction=0.5)
    board = Board(fake_time, [fake_time.now + 0.01 + i * PERIOD for i in range(100_000)])
    assert board.wait_readable(1.0)
    clock.start(first_frame_at=fake_time.now) if pacing == "frames" else clock.start()
    for j in range(2000):
        clock.wait(board.wait_readable if pacing == "frames" else None)
        board.read_all()
        fake_time.now += 0.06 if j % 5 == 4 else 100e-6
        clock.end_tick(fake_time.now)
        assert not clock.too_many_overruns
        if clock.starved:
            break
    assert clock.starved and clock.missed_fraction > 0.9
    assert fake_time.now - clock.t_start < 2.0  # within a second of the window filling


def test_a_host_that_pauses_now_and_then_is_not_starved(fake_time):
    """150 ms pauses a second apart (test_device_faults' host pause): 13 % of the ticks skipped."""
    clock = TickClock(FS, max_consecutive_overruns=50, pacing="timer", max_missed_fraction=0.5)
    clock.start()
    for j in range(5000):
        clock.wait()
        fake_time.now += 100e-6 + (0.15 if j % 1000 == 999 else 0.0)
        clock.end_tick(fake_time.now)
        assert not clock.starved, (j, clock.missed_fraction)
    assert clock.skipped >= 4 * 149


def test_the_taper_only_falls_when_a_tick_is_taken_back():
    """A late frame takes a tick back (the set-point's sample repeated): during the taper that must
    not lift the input again."""
    from rig.stop_sequence import StopSequence

    ending = StopSequence(FS, 2.0, 10_000)
    assert ending.request_stop(100)
    weights = []
    for k in [100, 101, 102, 101, 102, 103, 102, 104]:  # two ticks taken back on the way
        w = ending.weight(k)
        ending.after_tick(w)
        weights.append(w)
    assert all(b <= a for a, b in zip(weights[:-1], weights[1:], strict=True)), weights
