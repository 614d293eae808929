"""End-to-end latency as the devices see it: from when the mock board writes a sensor frame to when
the mock damper ECU receives the first command computed from it (each command carries the low 16
bits of its frame's sequence, `DAMPER_CMD.frame_seq`). Both stamps are time.monotonic() in the
emulator process, the same clock the real-time process runs on.

It spans what an in-process figure leaves out: the frame's time on the serial link and in the
host's buffer until a tick reads it (the board's clock and the loop's beat against each other: up to
a whole tick), frames queued during a stall, CAN delivery, and the ECU's own polling (once per
emulator step, 1 ms). A command repeated on a tick without a new frame is not counted again.
"""

from __future__ import annotations

import math

import numpy as np

BIN_S = 1e-5  # 10 us
N_BINS = 20_000  # up to 200 ms; beyond counts in the last bin
SEQ_MOD = 1 << 16


class DeviceLatency:
    def __init__(self, sample_period_s: float):
        self.period_s = sample_period_s
        self.written = np.full(SEQ_MOD, np.nan)  # by sequence mod 2^16: when the board wrote it
        self.hist = np.zeros(N_BINS, dtype=np.int64)
        self.last_seq = -1
        self.commands = 0
        self.stalled = 0  # frames whose command came more than two sample periods after them
        self.max_s = 0.0

    def frame_written(self, sequence: int, t: float) -> None:
        self.written[sequence % SEQ_MOD] = t

    def command_received(self, frame_seq: int, t: float) -> None:
        if frame_seq == self.last_seq:
            return
        self.last_seq = frame_seq
        t0 = self.written[frame_seq % SEQ_MOD]
        if not math.isfinite(t0) or t < t0:
            return  # a frame of before this probe, or a stale slot
        latency = t - t0
        self.hist[min(int(latency / BIN_S), N_BINS - 1)] += 1
        self.commands += 1
        self.stalled += int(latency > 2.0 * self.period_s)
        self.max_s = max(self.max_s, latency)

    def percentile_s(self, q: float) -> float:
        if not self.commands:
            return math.nan
        i = int(np.searchsorted(np.cumsum(self.hist), q / 100.0 * self.commands))
        return (i + 1) * BIN_S  # the bin's upper edge: never optimistic

    def summary(self) -> dict:
        return {"commands": int(self.commands), "p50_ms": 1e3 * self.percentile_s(50),
                "p99_ms": 1e3 * self.percentile_s(99), "max_ms": 1e3 * float(self.max_s),
                "over_two_periods": int(self.stalled)}
