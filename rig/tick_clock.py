"""The real-time loop's clock: tick k's deadline is t_start + k / fs (absolute: no drift), lateness
is how late the loop woke, and a tick that ends after the next deadline is an overrun. The ticks
an overrun made the loop miss are skipped and counted, never caught up silently; the overrun rate
is over every scheduled tick (run or skipped).

Paced by frames (`run.pacing = "frames"`, the default) a tick starts when a frame arrives: the
board is the clock. With the timer a frame waited in the host's buffer for up to a whole period
before a tick read it (the board's clock and the loop's beat against each other). The tick grid is
then laid half a period before the frames' arrivals (`start(first_frame_at)`), so a frame is due
mid-period; a tick waits for its frame at most to its next deadline (the guard: a silent board still
gets its ticks, and its silence is timed), and it overran when it ended after the next frame was
due. The index advances a tick at a time as with the timer (the set-point's time is the same), and
a tick never starts before its grid point: frames that come in a burst (a board catching up after a
pause, a backlog after an overrun) are read together by the ticks due, not one tick each ahead of the
clock. The grid is the host's: a board whose clock drifts from it by d moves its frames through the
period at d (50 ppm: half a period in 10 s), and they then wait for the ticks as with the timer.
"""

from __future__ import annotations

import time

from .clock import sleep_until


class TickClock:
    def __init__(self, sample_rate_hz: float, max_consecutive_overruns: int, pacing: str = "timer"):
        if pacing not in ("timer", "frames"):
            raise ValueError(f"pacing must be 'timer' or 'frames', got {pacing!r}")
        self.period_s = 1.0 / sample_rate_hz
        self.max_consecutive = max_consecutive_overruns
        self.pacing = pacing
        # how long past the next deadline a tick may end: paced by frames, the next frame is due then
        self.overrun_after_s = 0.5 * self.period_s if pacing == "frames" else 0.0
        self.t_start = 0.0
        self.k = 0  # the tick, also the profile's sample index
        self.ticks = 0  # ticks run
        self.overruns = 0
        self.skipped = 0
        self.consecutive = 0
        self.max_seen_consecutive = 0

    def start(self, first_frame_at: float | None = None) -> None:
        """Tick 0 is now (timer), or half a period before the first frame came (frames)."""
        now = time.monotonic()
        self.t_start = now if first_frame_at is None else first_frame_at - 0.5 * self.period_s

    def deadline(self, k: int | None = None) -> float:
        return self.t_start + (self.k if k is None else k) * self.period_s

    def wait(self, wait_readable=None) -> tuple[float, float]:
        """Until this tick starts: its deadline (timer), or a frame's arrival at most to the next
        deadline (`wait_readable(timeout_s)`, frames). (woke at, lateness past the deadline)."""
        if self.pacing == "timer" or wait_readable is None:
            deadline = self.deadline()
            sleep_until(deadline)
            woke = time.monotonic()
            return woke, woke - deadline
        deadline = self.deadline()
        if time.monotonic() < deadline:
            # never ahead of the grid: frames a paused board sends in a burst would otherwise run a
            # tick each, and the set-point's time (the tick index) would run ahead of real time
            sleep_until(deadline)
        left = self.deadline(self.k + 1) - time.monotonic()
        if left > 0:
            wait_readable(left)
        woke = time.monotonic()
        # a loop that woke late (starved, or the host paused) runs this tick late, and end_tick
        # counts the overrun and skips what it missed, as with the timer
        return woke, max(0.0, woke - self.deadline())

    def end_tick(self, ended: float) -> bool:
        """Account for the tick that ended at `ended`; advance to the next tick to run. True if it
        overran; the caller faults past `max_consecutive_overruns` in a row."""
        self.ticks += 1
        overrun = ended > self.deadline(self.k + 1) + self.overrun_after_s
        if overrun:
            self.consecutive += 1
            self.overruns += 1
            missed = max(int((time.monotonic() - self.t_start) / self.period_s) - self.k, 0)
            self.skipped += missed
            self.k += missed
        else:
            self.consecutive = 0
        self.max_seen_consecutive = max(self.max_seen_consecutive, self.consecutive)
        self.k += 1
        return overrun

    @property
    def scheduled(self) -> int:
        return self.ticks + self.skipped

    @property
    def overrun_rate(self) -> float:
        return self.overruns / self.scheduled if self.scheduled else 0.0

    @property
    def too_many_overruns(self) -> bool:
        return self.consecutive > self.max_consecutive
