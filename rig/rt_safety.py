"""The real-time loop's safety checks, each with the state it keeps between ticks: the devices'
silences and flags, the sensor link's losses and rate, and the persistence-filtered signal limits.
A check that fails raises `Fault`; the loop then goes to the safe state at once."""

from __future__ import annotations

import math

from daq.can_protocol import DAMPER_STATUS, VIB_STATUS

from .watchdog_clock import WatchdogClock

SIGNAL_NAMES = ("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input")
LINK_WINDOW_S = 0.5  # the link check's window: losses over it, the board's rate from one to the next
WATCHDOG_MAX_STEP_S = 0.01  # the most a tick advances the watchdogs' clock: one CAN status period
LINK_PROMPT_FRAMES = 3  # a tick that read this few frames read them as they came: it times the board


class Fault(Exception):
    """A condition that ends the session in the safe state."""


class DeviceChecks:
    """Once per tick: the board, the damper ECU and the vibrator controller are alive and well, and
    the sensor link delivers at the session's rate."""

    def __init__(self, config, backend, sample_rate_hz: float):
        self.config = config
        self.backend = backend
        self.fs = sample_rate_hz
        self.watchdog = WatchdogClock(WATCHDOG_MAX_STEP_S)
        self.last_frame = 0.0  # time.monotonic() of the last frame received
        # the link's window: (since, frames, frames missed, least-delay clock offset), and the
        # least offset in the window so far
        self.link_window: tuple[float, int, int, float] | None = None
        self.link_least = math.inf

    def devices(self, now: float) -> None:
        """Silences are timed on the watchdog clock: a pause of the host is not a device's silence
        (see rig/watchdog_clock.py)."""
        can_cfg = self.config.daq.can
        self.watchdog.tick(now)
        silent = self.watchdog.age("sensor board", self.last_frame)
        if silent > self.config.run.stale_data_s:
            raise Fault(f"stale data: no sensor frame for {1000 * silent:.0f} ms")
        for name, device in ((DAMPER_STATUS, "damper"), (VIB_STATUS, "vibrator")):
            status = self.backend.can.status.get(name)
            silent = self.watchdog.age(name, status.received_monotonic if status is not None else None)
            if silent > max(can_cfg.status_timeout_s, 0.05):
                raise Fault(f"CAN: no {device} status for {silent:.2f} s")
        dstat = self.backend.can.status.get(DAMPER_STATUS)
        if dstat is not None and dstat.values["faults"] & 0xFE:  # bit 0 is the timeout we may cause ourselves
            raise Fault(f"damper ECU reports fault flags 0x{int(dstat.values['faults']):02x}")
        vstat = self.backend.can.status.get(VIB_STATUS)
        if vstat is not None and vstat.values["interlock"]:
            raise Fault("vibrator interlock")

    def link(self, now: float, n_new: int, received: float) -> None:
        """Every LINK_WINDOW_S: the sensor link's losses, and the rate at which the board's sequence
        advances. The rate is the drift of the board's count against the host clock, taken at the
        frame of each window that arrived with the least delay: a backlog delivered in a burst (a
        tty buffer drained late, a USB hiccup) moves the arrival times but not that lower envelope,
        while a board clock off by 10 % moves it by 50 ms per window. A window without a prompt read
        (a starved loop reading backlogs) says nothing of the board's rate."""
        c = self.backend.board.decoder.counters
        count = c.frames + c.frames_missed  # the board numbers every frame it sends
        if 0 < n_new <= LINK_PROMPT_FRAMES:  # a read of a backlog says when we read, not when it came
            self.link_least = min(self.link_least, received - count / self.fs)
        if self.link_window is None:
            self.link_window = (now, c.frames, c.frames_missed, math.nan)
            return
        since, frames0, missed0, least0 = self.link_window
        window = now - since
        if window < LINK_WINDOW_S:
            return
        least, self.link_least = self.link_least, math.inf
        self.link_window = (now, c.frames, c.frames_missed, least)
        got, missed = c.frames - frames0, c.frames_missed - missed0
        sent = got + missed  # gaps are what never arrived whole
        if sent and missed / sent > self.config.run.max_frame_loss:
            raise Fault(f"sensor link: {100 * missed / sent:.1f} % of frames lost or corrupt over the last "
                        f"{window:.1f} s (limit {100 * self.config.run.max_frame_loss:g} %)")
        if math.isfinite(least) and math.isfinite(least0):
            rate = self.fs * (1.0 - (least - least0) / window)
            if abs(rate - self.fs) > 0.1 * self.fs:
                raise Fault(f"wrong rate: the board sends {rate:.0f} frames/s, the session needs {self.fs:g}")


class Limits:
    """Persistence-filtered limit detectors on the measured signals (`run.limits`)."""

    def __init__(self, limits, sample_period_s: float, event):
        self.limits = limits
        self.dt = sample_period_s
        self.event = event  # event(level, message, t)
        self.beyond_s = [0.0] * len(limits)  # how long each has been outside its range
        self.columns = [SIGNAL_NAMES.index(lim.signal) for lim in limits]

    def check(self, values, t: float) -> str | None:
        """One sample (the signals in SIGNAL_NAMES' order); returns the strongest action due
        ("tapered_stop" > "hold" > "indicate")."""
        action = None
        for i, lim in enumerate(self.limits):
            v = values[self.columns[i]]
            if v < lim.low or v > lim.high:
                self.beyond_s[i] += self.dt
                if self.beyond_s[i] >= lim.persistence_s:
                    stronger = action is None or (lim.action == "hold" and action == "indicate")
                    if lim.action == "tapered_stop" or stronger:
                        action = lim.action
                    if self.beyond_s[i] - self.dt < lim.persistence_s:
                        self.event("warning", f"limit: {lim.signal} = {v:.4g} outside [{lim.low:g}, {lim.high:g}] "
                                   f"for {lim.persistence_s:g} s -> {lim.action}", t)
            else:
                self.beyond_s[i] = 0.0
        return action
