"""CAN messages of the damper ECU and the vibrator controller: DBC codec, rolling counters, CRC-8.

The messages live in `daq/data/rig.dbc` and are encoded and decoded with cantools. Every message
carries a 4-bit rolling counter (byte 6, low nibble) and a CRC-8 (SAE J1850) over bytes 0..6 in
byte 7, which DBC cannot express: `encode` sets both after cantools has packed the signals, and
`MessageChecker.check` verifies both on every received frame, counting what fails instead of raising.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources

import cantools

DBC_PATH = resources.files("daq") / "data" / "rig.dbc"
COUNTER_BYTE = 6
CRC_BYTE = 7

DAMPER_CMD = "DAMPER_CMD"
DAMPER_STATUS = "DAMPER_STATUS"
VIB_SETPOINT = "VIB_SETPOINT"
VIB_STATUS = "VIB_STATUS"

DAMPER_MODE_SAFE, DAMPER_MODE_COMMANDED, DAMPER_MODE_OFF = 0, 1, 2
DAMPER_FAULT_TIMEOUT, DAMPER_FAULT_OVERCURRENT, DAMPER_FAULT_OPEN = 0x01, 0x02, 0x04
VIB_FAULT_TIMEOUT, VIB_FAULT_STROKE, VIB_FAULT_OVERLOAD = 0x01, 0x02, 0x04


def _crc8_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return table


_CRC8 = _crc8_table()


def crc8(data: bytes) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, final xor 0xFF."""
    crc = 0xFF
    for b in data:
        crc = _CRC8[crc ^ b]
    return crc ^ 0xFF


def load_database():
    with resources.as_file(DBC_PATH) as path:
        return cantools.database.load_file(str(path))


class CanCodec:
    """Encode and decode the rig's messages by name; counters and CRCs set on encode."""

    def __init__(self) -> None:
        self.db = load_database()
        self.by_name = {m.name: m for m in self.db.messages}
        self.by_id = {m.frame_id: m for m in self.db.messages}

    def frame_id(self, name: str) -> int:
        return self.by_name[name].frame_id

    def encode(self, name: str, values: dict, counter: int) -> bytes:
        """Signals packed by cantools (out-of-range values raise EncodeError), then counter and CRC."""
        msg = self.by_name[name]
        data = bytearray(msg.encode({**values, "counter": counter & 0x0F, "crc": 0}, strict=True))
        data[CRC_BYTE] = crc8(bytes(data[:CRC_BYTE]))
        return bytes(data)


@dataclass
class CheckCounters:
    frames: int = 0
    unknown_id: int = 0
    bad_length: int = 0
    bad_crc: int = 0
    counter_jumps: int = 0     # a counter that is not the previous + 1: frames lost or repeated
    undecodable: int = 0


@dataclass
class MessageChecker:
    """Checks every received frame; returns decoded signals or None, never raises on bad bytes."""

    codec: CanCodec
    counters: CheckCounters = field(default_factory=CheckCounters)
    last_counter: dict = field(default_factory=dict)

    def check(self, frame_id: int, data: bytes) -> tuple[str, dict] | None:
        msg = self.codec.by_id.get(frame_id)
        if msg is None:
            self.counters.unknown_id += 1
            return None
        if len(data) != msg.length:
            self.counters.bad_length += 1
            return None
        if crc8(bytes(data[:CRC_BYTE])) != data[CRC_BYTE]:
            self.counters.bad_crc += 1
            return None
        try:
            values = msg.decode(bytes(data), decode_choices=False)
        except Exception:  # noqa: BLE001 - whatever cantools makes of foreign bytes, it is counted
            self.counters.undecodable += 1
            return None
        counter = data[COUNTER_BYTE] & 0x0F
        last = self.last_counter.get(frame_id)
        if last is not None and counter != (last + 1) & 0x0F:
            self.counters.counter_jumps += 1
        self.last_counter[frame_id] = counter
        self.counters.frames += 1
        return msg.name, values
