"""How a real-time session ends: running -> stopping (the input tapers to zero over `taper_s`, then
rests at zero `REST_S`) -> done; a limit may instead hold the input where it is. Every stop is
tapered: nothing here ever cuts the vibrator's input from full to zero.

Counted in ticks k (one per sample period): `weight(k)` scales the set-point (1 while running, down
to 0 over the taper), `setpoint_index(k)` is the profile sample to command (frozen while holding).
"""

from __future__ import annotations

REST_S = 0.02  # after the taper the input is held at zero this long, so the file's last rows show the rig at rest


class StopSequence:
    def __init__(self, sample_rate_hz: float, taper_s: float, profile_samples: int):
        self.taper_ticks = max(1, int(taper_s * sample_rate_hz))
        self.rest_ticks = max(1, int(round(REST_S * sample_rate_hz)))
        # the profile's last sample: it goes on under the taper (a decaying oscillation, never a
        # frozen offset), however late the taper begins
        self.last_index = profile_samples + self.taper_ticks + 1
        self.taper_from: int | None = None  # the tick the taper began at
        self.hold_index: int | None = None  # the profile sample held, once a limit asks to hold
        self.at_rest = 0  # ticks run with the input at zero after the taper
        self.least_weight = 1.0  # the taper only falls, even when a tick is taken back (tick_clock)

    @property
    def stopping(self) -> bool:
        return self.taper_from is not None

    def request_stop(self, k: int) -> bool:
        """Begin the taper at tick k; False if it had begun already (the first reason stands)."""
        if self.taper_from is not None:
            return False
        self.taper_from = k
        return True

    def hold(self, k: int) -> bool:
        """Hold the input at tick k's profile sample; False if holding already."""
        if self.hold_index is not None:
            return False
        self.hold_index = min(k, self.last_index)
        return True

    def weight(self, k: int) -> float:
        if self.taper_from is None:
            return 1.0
        return min(self.least_weight, max(0.0, 1.0 - (k - self.taper_from) / self.taper_ticks))

    def setpoint_index(self, k: int) -> int:
        return self.hold_index if self.hold_index is not None else min(k, self.last_index)

    def after_tick(self, weight: float) -> None:
        self.least_weight = min(self.least_weight, weight)
        self.at_rest += weight == 0.0

    @property
    def done(self) -> bool:
        """The last samples of the taper arrive a frame or two after their tick: the loop runs on at
        zero so that they, and some at rest, are logged."""
        return self.at_rest > self.rest_ticks
