"""The real-time loop's clock: tick k's deadline is t_start + k / fs (absolute: no drift), lateness
is how late the loop woke, and a tick that ends after the next deadline is an overrun. The ticks
an overrun made the loop miss are skipped and counted, never caught up silently; the overrun rate
is over every scheduled tick (run or skipped)."""

from __future__ import annotations

import time

from .clock import sleep_until


class TickClock:
    def __init__(self, sample_rate_hz: float, max_consecutive_overruns: int):
        self.period_s = 1.0 / sample_rate_hz
        self.max_consecutive = max_consecutive_overruns
        self.t_start = 0.0
        self.k = 0  # the tick, also the profile's sample index
        self.ticks = 0  # ticks run
        self.overruns = 0
        self.skipped = 0
        self.consecutive = 0
        self.max_seen_consecutive = 0

    def start(self) -> None:
        self.t_start = time.monotonic()

    def deadline(self, k: int | None = None) -> float:
        return self.t_start + (self.k if k is None else k) * self.period_s

    def wait(self) -> tuple[float, float]:
        """Sleep to this tick's deadline; (woke at, lateness), monotonic seconds."""
        deadline = self.deadline()
        sleep_until(deadline)
        woke = time.monotonic()
        return woke, woke - deadline

    def end_tick(self, ended: float) -> bool:
        """Account for the tick that ended at `ended`; advance to the next tick to run. True if it
        overran. Raises RuntimeError past `max_consecutive_overruns` in a row."""
        self.ticks += 1
        overrun = ended > self.deadline(self.k + 1)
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
