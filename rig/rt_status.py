"""What the real-time loop publishes in the shared status array for the supervisor (status.json,
the live line): counters, the latest decision, and the loop's timing over the last five seconds."""

from __future__ import annotations

import math

import numpy as np

from . import rt_shared as rs

STATUS_WINDOW = 5000  # ticks the latency and lateness percentiles are over (5 s at 1 kHz)


class TickRecord:
    """Every tick's latency and lateness, a session's worth (for the status, the report and the
    benchmark); allocated once, before the session runs."""

    def __init__(self, capacity: int):
        self.latency = np.full(capacity, np.nan)
        self.lateness = np.full(capacity, np.nan)
        self.cpu = np.full(capacity, np.nan)  # the tick's CPU time (this thread's), woke -> command sent
        self.n = 0

    def add(self, latency: float, lateness: float, cpu_s: float) -> None:
        if self.n < len(self.lateness):
            self.latency[self.n] = latency
            self.lateness[self.n] = lateness
            self.cpu[self.n] = cpu_s
            self.n += 1

    def latencies(self) -> np.ndarray:
        lat = self.latency[:self.n]
        return lat[np.isfinite(lat)]

    def p99_recent(self) -> tuple[float, float]:
        lo = max(0, self.n - STATUS_WINDOW)
        lat = self.latency[lo:self.n]
        lat = lat[np.isfinite(lat)]
        return (float(np.percentile(lat, 99)) if lat.size else math.nan,
                float(np.percentile(self.lateness[lo:self.n], 99)) if self.n > lo else math.nan)


def publish(status, *, clock, samples: int, counters, decision, record: TickRecord, elapsed_s: float) -> None:
    """`counters`: the board decoder's; `decision`: the controller's latest (u, f, amplitude, valid)."""
    u, f, amp, valid = decision
    status[rs.S_SAMPLES] = samples
    status[rs.S_OVERRUNS] = clock.overruns
    status[rs.S_SKIPPED] = clock.skipped
    status[rs.S_REPEATED] = clock.repeated
    status[rs.S_BAD_FRAMES] = counters.bad_crc + counters.bad_header
    status[rs.S_FRAMES_MISSED] = counters.frames_missed
    status[rs.S_FREQUENCY] = f
    status[rs.S_AMPLITUDE] = amp
    status[rs.S_DAMPING] = u
    status[rs.S_VALID] = float(valid)
    status[rs.S_LATENCY_P99], status[rs.S_LATENESS_P99] = record.p99_recent()
    status[rs.S_ELAPSED] = elapsed_s
    status[rs.S_TICKS] = clock.ticks
    status[rs.S_MAX_CONSECUTIVE] = clock.max_seen_consecutive
