"""The real-time loop's clock: tick k's deadline is t_start + k / fs (absolute: no drift), lateness
is how late the loop woke, and a tick that ends after the next deadline is an overrun. The ticks
an overrun made the loop miss are skipped and counted, never caught up silently; the overrun rate
is over every scheduled tick (run or skipped). Two counts say a loop cannot keep up: overruns in a
row, and the share of the last second's ticks skipped (`starved`), which catches a loop starved
between ticks that keep time (each overrun resets the count in a row).

Paced by frames (`run.pacing = "frames"`, the default) a tick starts when a frame arrives: the
board is the clock. With the timer a frame waited in the host's buffer for up to a whole period
before a tick read it (the board's clock and the loop's beat against each other). The grid is laid
so that a frame is due mid-period, half a period after its tick's grid point: a tick waits for its
frame at most to the next grid point (the guard: a silent board still gets its ticks, and its
silence is timed), and it overran when it ended after the next frame was due. The grid follows the
frames' phase: every arrival the loop waited for moves it a tenth of the way to centre (at most a
twentieth of a period a tick), so a board whose clock drifts from the host's, or a first wake on
an acknowledgement, do not leave the frames waiting for the ticks. A tick run on the guard while its
frame was late is taken back when the frame comes (`frame_read`), or each later frame would come a
tick early for the rest of the session. A tick never starts more than half a period before its
grid point: frames that come in a burst (a board catching up after a pause, a backlog after an
overrun) are read together by the ticks due, not a tick each ahead of the clock; after an overrun
the next tick is the one whose frame came last.
"""

from __future__ import annotations

import time

from .clock import sleep_until

MISSED_WINDOW_S = 1.0  # the window of the missed fraction
MISSED_BUCKETS = 10

# frames pacing: how the grid follows the frames' arrivals
FOLLOW_GAIN = 0.1  # of an arrival's phase error, per tick
FOLLOW_MAX_STEP = 0.05  # of a period, per tick
MAX_TAKE_BACK = 2  # ticks run on the guard a late frame may take back
ALREADY_THERE_S = 20e-6  # a wait that ended sooner found the frame waiting: no news of when it came


class TickClock:
    def __init__(self, sample_rate_hz: float, max_consecutive_overruns: int, pacing: str = "timer",
                 max_missed_fraction: float = 1.0):
        if pacing not in ("timer", "frames"):
            raise ValueError(f"pacing must be 'timer' or 'frames', got {pacing!r}")
        self.period_s = 1.0 / sample_rate_hz
        self.max_consecutive = max_consecutive_overruns
        self.max_missed_fraction = max_missed_fraction
        # ticks scheduled and skipped per tenth of a second, the last MISSED_WINDOW_S of them
        self.bucket_scheduled = [0] * MISSED_BUCKETS
        self.bucket_skipped = [0] * MISSED_BUCKETS
        self.bucket = 0
        self.pacing = pacing
        # how long past the next deadline a tick may end: paced by frames, the next frame is due then
        self.overrun_after_s = 0.5 * self.period_s if pacing == "frames" else 0.0
        self.due_after_s = self.overrun_after_s  # a frame is due this long after its tick's grid point
        self.t_start = 0.0
        self.k = 0  # the tick, also the profile's sample index
        self.ticks = 0  # ticks run
        self.overruns = 0
        self.skipped = 0
        self.repeated = 0  # ticks run on the guard and taken back when their frame came late (frame_read)
        self.guard_ticks = 0  # ticks run on the guard (no frame came) since the last frame read
        self.last_board_k: int | None = None  # the board's sample of the newest frame read
        self.ticks_since_frame = 0  # ticks run since the last that read a frame
        self.taken_back = 0  # ticks this tick's frame took back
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
        deadline (`wait_readable(timeout_s)`, frames). (woke at, lateness past the frame's due time)."""
        if self.pacing == "timer" or wait_readable is None:
            deadline = self.deadline()
            sleep_until(deadline)
            woke = time.monotonic()
            return woke, woke - deadline
        called = time.monotonic()
        left = self.deadline(self.k + 1) - called
        came = left > 0 and wait_readable(left)
        if came and time.monotonic() - called > ALREADY_THERE_S:
            self._follow(time.monotonic())  # it came while we waited: its arrival is news of the phase
        if left > 0 and not came:
            self.guard_ticks += 1
        earliest = self.deadline() - self.due_after_s
        if time.monotonic() < earliest:
            sleep_until(earliest)
        woke = time.monotonic()
        # a loop that woke late (starved, or the host paused) runs this tick late, and end_tick
        # counts the overrun and skips what it missed, as with the timer
        return woke, max(0.0, woke - self.deadline() - self.due_after_s)

    def _follow(self, arrived: float) -> None:
        """Move the grid toward the frames: a frame is due half a period after its grid point."""
        error = arrived - self.deadline() - self.due_after_s
        error -= self.period_s * round(error / self.period_s)  # the phase: a whole period is another frame
        step = min(max(FOLLOW_GAIN * error, -FOLLOW_MAX_STEP * self.period_s), FOLLOW_MAX_STEP * self.period_s)
        self.t_start += step

    def frame_read(self, board_elapsed_s: float) -> None:
        """Frames pacing: the newest frame a tick read, in the board's time since the session's first.
        When the loop ran more ticks since the last frame than the board made samples, the ticks it
        ran on the guard while a frame was late are taken back (at most MAX_TAKE_BACK; the
        set-point's sample is repeated): otherwise the late frame's successors would each come a
        tick early for the rest of the session."""
        board_k = int(round(board_elapsed_s / self.period_s))
        if self.last_board_k is not None and self.guard_ticks:
            excess = self.ticks_since_frame - (board_k - self.last_board_k)  # ticks since the last read, less samples
            back = max(0, min(excess, self.guard_ticks, MAX_TAKE_BACK))
            self.k -= back
            self.repeated += back
            self.taken_back = back  # this tick is late by its frame, not by its work: no overrun for it
        self.last_board_k = board_k
        self.guard_ticks = self.ticks_since_frame = 0

    def end_tick(self, ended: float) -> bool:
        """Account for the tick that ended at `ended`; advance to the next tick to run. True if it
        overran; the caller faults past `max_consecutive_overruns` in a row."""
        self.ticks += 1
        self.ticks_since_frame += 1
        behind_s = ended - self.deadline(self.k + 1) - self.overrun_after_s
        # a tick whose late frame took ticks back is late by the frame, not by its work
        overrun = behind_s > self.taken_back * self.period_s
        self.taken_back = 0
        missed = 0
        if behind_s > 0:
            # the next tick is the one whose frame came last (frames), or whose deadline is next (timer)
            behind = (time.monotonic() - self.t_start - self.due_after_s) / self.period_s
            missed = max(int(behind) - self.k - (1 if self.pacing == "frames" else 0), 0)
            self.skipped += missed
            self.k += missed
        self._count_missed(ended, missed)
        if overrun:
            self.consecutive += 1
            self.overruns += 1
        else:
            self.consecutive = 0
        self.max_seen_consecutive = max(self.max_seen_consecutive, self.consecutive)
        self.k += 1
        return overrun

    def _count_missed(self, ended: float, missed: int) -> None:
        b = int((ended - self.t_start) / (MISSED_WINDOW_S / MISSED_BUCKETS))
        if b != self.bucket:  # a new tenth of a second: clear the ones it passed
            for i in range(self.bucket + 1, min(b, self.bucket + MISSED_BUCKETS) + 1):
                self.bucket_scheduled[i % MISSED_BUCKETS] = self.bucket_skipped[i % MISSED_BUCKETS] = 0
            self.bucket = b
        self.bucket_scheduled[b % MISSED_BUCKETS] += 1 + missed
        self.bucket_skipped[b % MISSED_BUCKETS] += missed

    @property
    def missed_fraction(self) -> float:
        """Of the ticks scheduled over the last second, the fraction skipped."""
        scheduled = sum(self.bucket_scheduled)
        return sum(self.bucket_skipped) / scheduled if scheduled else 0.0

    @property
    def starved(self) -> bool:
        """Over the last whole second, more of the ticks skipped than `max_missed_fraction`."""
        return (self.bucket >= MISSED_BUCKETS and self.max_missed_fraction < 1.0
                and self.missed_fraction > self.max_missed_fraction)

    @property
    def scheduled(self) -> int:
        return self.ticks + self.skipped - self.repeated

    @property
    def overrun_rate(self) -> float:
        return self.overruns / self.scheduled if self.scheduled else 0.0

    @property
    def too_many_overruns(self) -> bool:
        return self.consecutive > self.max_consecutive
