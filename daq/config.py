"""The `[daq]` section: where the sensor board and the CAN bus are, and how to read them."""

from __future__ import annotations

from dataclasses import dataclass, field

CHANNEL_COUNT = 6


def _six(name: str, values: list[float]) -> None:
    if len(values) != CHANNEL_COUNT:
        raise ValueError(f"{name}: needs one value per channel (a_body, a_wheel, defl_susp, defl_tyre, x_input, "
                         f"spare), got {len(values)}")


@dataclass(frozen=True)
class SerialConfig:
    """The sensor board. `url` is anything pyserial's serial_for_url takes (/dev/ttyUSB0,
    socket://host:port, rfc2217://...); "auto" is the emulator's pseudo-terminal on mock hardware."""

    url: str = "auto"
    baudrate: int = field(default=921_600, metadata={"gt": 0})
    sample_rate_hz: float = field(default=1000.0, metadata={"unit": "Hz", "ge": 50.0, "le": 20000.0})
    # physical value = (counts - offset) * scale, SI units
    scale: list[float] = field(default_factory=lambda: [1e-5, 1e-5, 1e-7, 1e-7, 1e-7, 1.0])
    offset: list[float] = field(default_factory=lambda: [0.0] * CHANNEL_COUNT)
    open_timeout_s: float = field(default=2.0, metadata={"unit": "s", "gt": 0.0})

    def __post_init__(self) -> None:
        _six("scale", self.scale)
        _six("offset", self.offset)
        if any(s == 0 for s in self.scale):
            raise ValueError("scale: a channel's scale cannot be 0")


@dataclass(frozen=True)
class CanConfig:
    """The CAN bus, through python-can: any interface it knows (socketcan, pcan, kvaser, vector,
    socketcand...). For socketcand, host and port name the server; port 0 is the emulator's."""

    interface: str = "socketcand"
    channel: str = "can0"
    host: str = "127.0.0.1"
    port: int = field(default=0, metadata={"ge": 0, "le": 65535})
    bitrate: int = field(default=500_000, metadata={"gt": 0})
    status_timeout_s: float = field(default=0.1, metadata={"unit": "s", "gt": 0.0})


@dataclass(frozen=True)
class DaqConfig:
    serial: SerialConfig = field(default_factory=SerialConfig)
    can: CanConfig = field(default_factory=CanConfig)
