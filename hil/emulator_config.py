"""The `[emulator]` section of the configuration: how the mock devices behave.

Apart from the emulator so that reading a configuration does not import the CAN and serial stacks
(cantools, python-can: a third of a second in every process that loads one, campaign workers
among them).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class EmulatorConfig:
    """The `[emulator]` section: how the mock devices behave."""

    damper_safe_level: float = field(default=0.5, metadata={"ge": 0.0, "le": 1.0})
    damper_timeout_s: float = field(default=0.1, metadata={"unit": "s", "gt": 0.0})
    vibrator_timeout_s: float = field(default=0.1, metadata={"unit": "s", "gt": 0.0})
    vibrator_ramp_s: float = field(default=1.0, metadata={"unit": "s", "gt": 0.0})
    status_period_s: float = field(default=0.01, metadata={"unit": "s", "gt": 0.0})
    # SCHED_FIFO for the emulator (0: normal): the devices it stands in for never pause, and at
    # normal priority on a loaded machine it can (112 ms measured against 4 busy processes on 2
    # cores, longer than the CAN status timeout). Below the real-time process's priority.
    realtime_priority: int = field(default=0, metadata={"ge": 0, "le": 99})
    # sensor noise (standard deviation, SI) and offset per channel, added before quantisation
    noise_std: list[float] = field(default_factory=lambda: [0.0] * 6)
    offset: list[float] = field(default_factory=lambda: [0.0] * 6)
    seed: int = field(default=0, metadata={"ge": 0})

    def __post_init__(self) -> None:
        for name in ("noise_std", "offset"):
            if len(getattr(self, name)) != 6:
                raise ValueError(f"{name}: needs six values (a_body, a_wheel, defl_susp, defl_tyre, x_input, spare)")
        if any(v < 0 for v in self.noise_std):
            raise ValueError("noise_std: must be >= 0")
