"""CAN messages of the damper ECU and the vibrator controller: DBC codec, rolling counters, CRC-8.

The messages live in `daq/data/rig.dbc` and are decoded with cantools. Every message carries a
4-bit rolling counter (byte 6, low nibble) and a CRC-8 (SAE J1850) over bytes 0..6 in byte 7, which
DBC cannot express: `encode` sets both after the signals are packed, and `MessageChecker.check`
verifies both on every received frame, counting what fails instead of raising.

Encoding runs in the real-time loop's tick, twice a period: cantools' `Message.encode` took 10 us a
message alone and 30 us inside a tick (a quarter of the tick's CPU), most of it its generic checks.
A message whose signals are all little-endian integers (every one of the rig's) is packed by
`FieldPacker` with the DBC's layout read once: the same range check and message as cantools'
strict encode (minimum and maximum with its 1e-6 x scale of slack), the same rounding (the
signal's own conversion), shifts and masks into one integer (tests/test_can_protocol.py compares
both on drawn values). It refuses with EncodeError what cantools refuses with other errors (NaN,
infinity, a missing signal, a value that is not a number), and takes numpy integers and float32,
which cantools refuses. Any other message goes through cantools.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources

import cantools
from cantools.database.errors import EncodeError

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


class FieldPacker:
    """One message's signals packed by shift and mask (see the module's docstring); `for_message`
    gives None for a message it cannot pack exactly as cantools does."""

    def __init__(self, msg) -> None:
        self.name = msg.name
        self.length = msg.length
        # (name, conversion, lowest and highest accepted value, shift, mask, lowest and highest raw
        # value, the DBC's minimum and maximum for the error message)
        self.fields = []
        for sig in msg.signals:
            slack = abs(sig.conversion.scale) * 1e-6  # cantools' own
            lo = -math.inf if sig.minimum is None else sig.minimum - slack
            hi = math.inf if sig.maximum is None else sig.maximum + slack
            raw_lo, raw_hi = (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed else (
                0, (1 << sig.length) - 1)
            self.fields.append((sig.name, sig.conversion, lo, hi, sig.start, (1 << sig.length) - 1, raw_lo, raw_hi,
                                sig.minimum, sig.maximum))
        self.names = frozenset(f[0] for f in self.fields)

    @staticmethod
    def for_message(msg) -> FieldPacker | None:
        exact = not msg.is_multiplexed() and all(
            s.byte_order == "little_endian" and not s.is_float and not s.conversion.is_float
            and not s.conversion.choices and s.start + s.length <= 8 * msg.length for s in msg.signals)
        return FieldPacker(msg) if exact else None

    def pack(self, values: dict) -> bytearray:
        if values.keys() != self.names:
            missing = sorted(self.names - set(values))
            extra = sorted(set(values) - self.names)
            raise EncodeError(f'message "{self.name}": missing signals {missing}, unknown signals {extra}')
        word = 0
        for name, conversion, lo, hi, shift, mask, raw_lo, raw_hi, minimum, maximum in self.fields:
            value = values[name]
            try:
                inside = lo <= value <= hi  # (NaN fails both: refused as out of range)
            except TypeError:
                raise EncodeError(f'signal "{name}" of message "{self.name}": {value!r} is not a number') from None
            if not inside:
                side = ("greater than or equal to", minimum) if value < lo else ("smaller than or equal to", maximum)
                raise EncodeError(f'Expected signal "{name}" value {side[0]} {side[1]} in message '
                                  f'"{self.name}", but got {value}.')
            raw = conversion.numeric_scaled_to_raw(value)
            if not raw_lo <= raw <= raw_hi:
                raise EncodeError(f'signal "{name}" of message "{self.name}": {value} does not fit its bits')
            word |= (raw & mask) << shift
        return bytearray(word.to_bytes(self.length, "little"))


class CanCodec:
    """Encode and decode the rig's messages by name; counters and CRCs set on encode."""

    def __init__(self) -> None:
        self.db = load_database()
        self.by_name = {m.name: m for m in self.db.messages}
        self.by_id = {m.frame_id: m for m in self.db.messages}
        self.packers = {m.name: FieldPacker.for_message(m) for m in self.db.messages}

    def frame_id(self, name: str) -> int:
        return self.by_name[name].frame_id

    def encode(self, name: str, values: dict, counter: int) -> bytes:
        """Signals packed (out-of-range values raise cantools' EncodeError), then counter and CRC."""
        signals = {**values, "counter": counter & 0x0F, "crc": 0}
        packer = self.packers[name]
        if packer is not None:
            data = packer.pack(signals)
        else:
            data = bytearray(self.by_name[name].encode(signals, strict=True))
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
