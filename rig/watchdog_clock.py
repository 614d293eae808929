"""The clock the real-time process's device watchdogs count on: host time with the host's own pauses
taken out.

A watchdog in the host ("no damper status for 0.1 s") judges how long a device has been silent. When
the host itself stops (this VM's vCPUs are descheduled: a SCHED_FIFO loop on an idle machine measured
wake-up gaps of 20-36 ms, clustered to ~90 ms in 110 ms, and a 10-minute soak faulted on "no damper
status for 0.13 s"), the time it was not running is not a device's silence: nothing could be read or
commanded meanwhile, and on resume the loop would judge the devices before they had a tick to speak.
So this clock advances by the time between two ticks but at most `max_step_s` per tick; a device's
age is measured on it. While the loop runs at its rate it equals host time, so a real silence is
still seen within its timeout; after a pause of the host it is seen at most one `max_step_s` late."""

from __future__ import annotations

import math


class WatchdogClock:
    def __init__(self, max_step_s: float) -> None:
        if not max_step_s > 0.0:
            raise ValueError(f"max_step_s must be > 0, not {max_step_s}")
        self.max_step_s = max_step_s
        self.now_s = 0.0          # this clock's time
        self.host_s = math.nan    # host time (time.monotonic()) of the last tick
        self.paused_s = 0.0       # host time taken out so far: the host's pauses
        self._seen: dict[str, tuple[float, float]] = {}  # key -> (host stamp, this clock's time of it)

    def tick(self, host_s: float) -> None:
        """Once per loop tick, with the tick's host time."""
        if not math.isnan(self.host_s):
            step = max(0.0, host_s - self.host_s)
            self.now_s += min(step, self.max_step_s)
            self.paused_s += max(0.0, step - self.max_step_s)
        self.host_s = host_s

    def age(self, key: str, stamp_s: float | None) -> float:
        """How long ago, on this clock, the thing named `key` was last seen; `stamp_s` is the host
        time of its latest arrival (None: never, an infinite age). Called every tick for each key, so a
        new stamp is always from the current tick or the one before."""
        if stamp_s is None:
            return math.inf
        seen = self._seen.get(key)
        if seen is None or seen[0] != stamp_s:
            behind = min(max(0.0, self.host_s - stamp_s), self.max_step_s)
            seen = (stamp_s, self.now_s - behind)
            self._seen[key] = seen
        return self.now_s - seen[1]
