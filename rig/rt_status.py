"""What the real-time loop publishes in the shared status array for the supervisor (status.json,
the live line): counters, the latest decision, and the loop's timing over the last five seconds."""

from __future__ import annotations

import math

import numpy as np

from . import rt_shared as rs

STATUS_WINDOW = 5000  # ticks the latency and lateness percentiles are over (5 s at 1 kHz)
PERCENTILES_EVERY_S = 1.0  # how often they are taken again (the other figures: every publication)


class TickRecord:
    """Every tick's latency and lateness, a session's worth (for the status, the report and the
    benchmark); allocated once, before the session runs."""

    def __init__(self, capacity: int):
        self.latency = np.full(capacity, np.nan)
        self.lateness = np.full(capacity, np.nan)
        # the tick's CPU time (this thread's): woke -> command sent, and woke -> its work done
        self.cpu_to_command = np.full(capacity, np.nan)
        self.cpu = np.full(capacity, np.nan)
        self.n = 0
        self.added = False  # the last tick's row is in: its CPU time may follow
        self.percentiles_at: float | None = None  # session time the status's percentiles were taken

    def add(self, latency: float, lateness: float, cpu_to_command_s: float) -> None:
        self.added = False
        if self.n < len(self.lateness):
            self.latency[self.n] = latency
            self.lateness[self.n] = lateness
            self.cpu_to_command[self.n] = cpu_to_command_s
            self.n += 1
            self.added = True

    def add_cpu(self, cpu_s: float) -> None:
        """The tick's CPU time to the end of its work, after `add` (the same tick)."""
        if self.added:
            self.cpu[self.n - 1] = cpu_s
            self.added = False

    def latencies(self) -> np.ndarray:
        lat = self.latency[:self.n]
        return lat[np.isfinite(lat)]

    def p99_recent(self) -> tuple[float, float]:
        """Latency and lateness p99 over the last STATUS_WINDOW ticks (as np.percentile's linear
        method, by partition: the status is published from the loop, and np.percentile sorted
        the window, 180 us of a tick)."""
        lo = max(0, self.n - STATUS_WINDOW)
        lat = self.latency[lo:self.n]
        return percentile_linear(lat[np.isfinite(lat)], 99.0), percentile_linear(self.lateness[lo:self.n], 99.0)


def percentile_linear(x: np.ndarray, q: float) -> float:
    """np.percentile(x, q) (its default, linear method) by partial sorting; NaN for no values."""
    n = x.size
    if n == 0:
        return math.nan
    pos = (n - 1) * q / 100.0
    i = int(math.floor(pos))
    j = min(i + 1, n - 1)
    part = np.partition(x, (i, j))
    return float(part[i] + (part[j] - part[i]) * (pos - i))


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
    if record.percentiles_at is None or elapsed_s - record.percentiles_at >= PERCENTILES_EVERY_S:
        record.percentiles_at = elapsed_s
        status[rs.S_LATENCY_P99], status[rs.S_LATENESS_P99] = record.p99_recent()
    status[rs.S_ELAPSED] = elapsed_s
    status[rs.S_TICKS] = clock.ticks
    status[rs.S_MAX_CONSECUTIVE] = clock.max_seen_consecutive
