"""How the damper ECU and the vibrator controller behave on the bus (emulated on mock hardware).

Both check the counter and CRC of every command (through daq's MessageChecker), keep a command
watchdog of their own, and report their state in status frames:
- damper ECU: applies the commanded level; with no valid command for `timeout_s` (or in safe mode,
  or with a fault flag set) it goes to its safe level and flags the timeout;
- vibrator controller: follows the commanded displacement while enabled; on command timeout,
  interlock or disable it ramps its set-point to zero at stroke / ramp_s and flags why.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from daq.can_protocol import (
    DAMPER_CMD,
    DAMPER_FAULT_TIMEOUT,
    DAMPER_MODE_COMMANDED,
    DAMPER_MODE_OFF,
    DAMPER_MODE_SAFE,
    DAMPER_STATUS,
    VIB_FAULT_TIMEOUT,
    VIB_SETPOINT,
    VIB_STATUS,
    CanCodec,
    MessageChecker,
)


@dataclass
class DamperEcu:
    codec: CanCodec
    safe_level: float = 0.5
    timeout_s: float = 0.1
    level: float = 0.5
    mode: int = DAMPER_MODE_SAFE
    last_command_s: float = -1e9
    injected_faults: int = 0
    counter: int = 0
    checker: MessageChecker = field(init=False)

    def __post_init__(self) -> None:
        self.checker = MessageChecker(self.codec)
        self.level = self.safe_level

    def on_frame(self, can_id: int, data: bytes, now_s: float) -> int | None:
        """A frame off the bus; returns the frame_seq of a valid command to a level (not of one to
        the safe state or off, which no sensor frame produced)."""
        if can_id != self.codec.frame_id(DAMPER_CMD):
            return None
        result = self.checker.check(can_id, data)
        if result is None:
            return None
        _, values = result
        self.mode = int(values["mode"])
        self.level = float(values["level"])
        self.last_command_s = now_s
        return int(values["frame_seq"]) if self.mode == DAMPER_MODE_COMMANDED else None

    def timed_out(self, now_s: float) -> bool:
        return now_s - self.last_command_s > self.timeout_s

    def applied_level(self, now_s: float) -> float:
        """The command the valve gets now."""
        if self.injected_faults or self.timed_out(now_s) or self.mode == DAMPER_MODE_SAFE:
            return self.safe_level
        if self.mode == DAMPER_MODE_OFF:
            return 0.0
        return self.level

    def status_frame(self, now_s: float, valve_position: float) -> bytes:
        faults = self.injected_faults | (DAMPER_FAULT_TIMEOUT if self.timed_out(now_s) else 0)
        mode = DAMPER_MODE_SAFE if faults else self.mode
        data = self.codec.encode(DAMPER_STATUS, {
            "level_actual": min(max(valve_position, 0.0), 1.0),
            "valve_current": 0.2 + 1.6 * min(max(valve_position, 0.0), 1.0),  # A, a proportional valve
            "faults": faults & 0xFF, "mode_actual": mode}, self.counter)
        self.counter = (self.counter + 1) & 0x0F
        return data


@dataclass
class VibratorController:
    codec: CanCodec
    stroke_m: float = 0.05
    timeout_s: float = 0.1
    ramp_s: float = 1.0
    target_m: float = 0.0
    output_m: float = 0.0
    enabled: bool = False
    interlock: bool = False
    last_command_s: float = -1e9
    counter: int = 0
    checker: MessageChecker = field(init=False)

    def __post_init__(self) -> None:
        self.checker = MessageChecker(self.codec)

    def on_frame(self, can_id: int, data: bytes, now_s: float) -> None:
        if can_id != self.codec.frame_id(VIB_SETPOINT):
            return
        result = self.checker.check(can_id, data)
        if result is None:
            return
        _, values = result
        self.target_m = max(min(float(values["displacement"]), self.stroke_m), -self.stroke_m)
        self.enabled = bool(values["enable"])
        self.last_command_s = now_s

    def timed_out(self, now_s: float) -> bool:
        return now_s - self.last_command_s > self.timeout_s

    def setpoint(self, now_s: float, dt_s: float) -> float:
        """The set-point handed to the servo this sample."""
        if self.enabled and not self.interlock and not self.timed_out(now_s):
            self.output_m = self.target_m
        else:  # ramp down to rest, never a step
            step = self.stroke_m / self.ramp_s * dt_s
            self.output_m = max(self.output_m - step, 0.0) if self.output_m > 0 else min(self.output_m + step, 0.0)
        return self.output_m

    def status_frame(self, now_s: float, displacement_m: float) -> bytes:
        faults = VIB_FAULT_TIMEOUT if self.timed_out(now_s) else 0
        data = self.codec.encode(VIB_STATUS, {
            "displacement_actual": max(min(displacement_m, 0.1), -0.1), "interlock": int(self.interlock),
            "enabled": int(self.enabled and not self.interlock and not self.timed_out(now_s)),
            "faults": faults}, self.counter)
        self.counter = (self.counter + 1) & 0x0F
        return data
