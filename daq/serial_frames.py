"""The sensor board's serial protocol: frame layout, encoder, and a streaming decoder that never raises.

Frame (little-endian, 42 bytes):

    offset  size  field
    0       2     sync word 0xA5 0x5A
    2       1     protocol version (1)
    3       1     type: 0x01 samples, 0x20 acknowledgement
    4       4     sequence number, u32, +1 per frame (wraps)
    8       8     board timestamp, u64, microseconds since the board started streaming
    16      24    six channels, i32 raw counts: a_body, a_wheel, defl_susp, defl_tyre, x_input, spare
    40      2     CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over bytes 2..39

Host-to-board commands use the same framing with a 4-byte argument (see docs/protocols.md):
0x10 start streaming, 0x11 stop, 0x12 set rate (argument: rate in Hz). The board answers each with
an acknowledgement frame (type 0x20, the command code in the first channel, 0 / error in the second).

The decoder keeps what it has not parsed yet, resynchronises on the sync word after garbage, and
counts what it rejects: bytes skipped, frames whose CRC failed, sequence gaps (frames missed).

A CRC-16 passes a misaligned candidate by chance once in 65 536: garbage that ends in a frame's head
(a frame cut short, then the next one) can make a false frame that swallows the start of a real one
(found by `rig fuzz`). So a valid candidate that has another sync word inside it is held until the
candidate there can be checked too; when both are valid the later one is taken (a false frame inside
a real one needs a sync word in the payload *and* a lucky CRC: 2^-32), unless only the earlier one
continues the sequence. A jump of the sequence beyond MAX_GAP is counted as a jump, not as millions
of missed frames (one false frame must not read as a dead link).
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field

import numpy as np

SYNC = b"\xa5\x5a"
VERSION = 1
TYPE_SAMPLES = 0x01
TYPE_ACK = 0x20
CMD_START = 0x10
CMD_STOP = 0x11
CMD_SET_RATE = 0x12

CHANNELS = ("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input", "spare")
_BODY = struct.Struct("<BBIQ6i")  # version, type, sequence, timestamp, channels
FRAME_SIZE = 2 + _BODY.size + 2
_COMMAND = struct.Struct("<BBI")  # version, command, argument
COMMAND_SIZE = 2 + _COMMAND.size + 2


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (C speed through binascii)."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_frame(sequence: int, timestamp_us: int, counts, frame_type: int = TYPE_SAMPLES) -> bytes:
    body = _BODY.pack(VERSION, frame_type, sequence & 0xFFFFFFFF, timestamp_us, *(int(c) for c in counts))
    return SYNC + body + struct.pack("<H", crc16(body))


def encode_frames(first_sequence: int, timestamps_us: np.ndarray, counts: np.ndarray) -> bytes:
    """Many sample frames at once (counts: n x 6 int32)."""
    return b"".join(encode_frame(first_sequence + i, int(t), row)
                    for i, (t, row) in enumerate(zip(timestamps_us, counts, strict=True)))


def encode_command(command: int, argument: int = 0) -> bytes:
    body = _COMMAND.pack(VERSION, command, argument)
    return SYNC + body + struct.pack("<H", crc16(body))


def decode_command(frame: bytes) -> tuple[int, int] | None:
    """(command, argument) of a complete command frame, or None if it is not a valid one."""
    if len(frame) != COMMAND_SIZE or frame[:2] != SYNC:
        return None
    body = frame[2:-2]
    if struct.unpack("<H", frame[-2:])[0] != crc16(body):
        return None
    version, command, argument = _COMMAND.unpack(body)
    return (command, argument) if version == VERSION else None


@dataclass
class DecoderCounters:
    frames: int = 0
    bad_crc: int = 0
    bad_header: int = 0
    bytes_skipped: int = 0
    sequence_gaps: int = 0   # gaps seen
    frames_missed: int = 0   # frames those gaps add up to
    sequence_jumps: int = 0  # jumps beyond MAX_GAP (or backwards): a restarted board, or a false frame
    false_frames: int = 0    # valid-looking frames given up for the real one they overlapped
    acks: int = 0


MAX_GAP = 1 << 16  # frames: about a minute at 1 kHz; a larger jump is no count of missed frames


@dataclass
class DecodedBlock:
    sequence: np.ndarray      # u32
    timestamp_us: np.ndarray  # u64
    counts: np.ndarray        # n x 6 int32
    acks: list[tuple[int, int]] = field(default_factory=list)


class FrameDecoder:
    """Feed it bytes as they come; it returns the complete, valid frames and keeps the rest."""

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.counters = DecoderCounters()
        self.last_sequence: int | None = None

    def feed(self, data: bytes) -> DecodedBlock:
        buf = self.buffer
        buf += data
        seqs: list[int] = []
        stamps: list[int] = []
        rows: list[tuple] = []
        acks: list[tuple[int, int]] = []
        c = self.counters
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                # keep a trailing first sync byte: the second may come with the next read
                keep = max(pos, n - 1) if n and buf[-1] == SYNC[0] else n
                c.bytes_skipped += keep - pos
                pos = keep
                break
            c.bytes_skipped += start - pos
            if n - start < FRAME_SIZE:
                pos = start
                break
            parsed = _parse_at(buf, start)
            if parsed is None:
                c.bad_crc += 1
                c.bytes_skipped += 1
                pos = start + 1  # resynchronise from the next byte
                continue
            if parsed == "header":
                c.bad_header += 1
                c.bytes_skipped += 1
                pos = start + 1
                continue
            ftype, seq, stamp, counts = parsed
            # another sync word inside this frame: is a real frame starting there?
            overlap_end = start + FRAME_SIZE + 1  # a sync word may begin on this frame's last byte
            inner = buf.find(SYNC, start + 2, overlap_end)
            later = None  # (offset, parsed) of a valid frame inside this one
            while inner >= 0:
                if not _could_be_head(buf, inner, n):
                    inner = buf.find(SYNC, inner + 1, overlap_end)
                    continue  # its version or type byte already says it is none
                if n - inner < FRAME_SIZE:
                    break  # cannot tell yet: wait for the rest
                candidate = _parse_at(buf, inner)
                if isinstance(candidate, tuple):
                    later = (inner, candidate)
                    break
                inner = buf.find(SYNC, inner + 1, overlap_end)
            undecided = inner >= 0 and later is None
            # or its last byte may begin a sync word whose second byte has not come yet
            undecided = undecided or (inner < 0 and n == start + FRAME_SIZE and buf[n - 1] == SYNC[0])
            if undecided:
                pos = start  # held until the bytes that decide it have come
                break
            if later is not None:
                later_at, (_, later_seq, _, _) = later
                continues = self.last_sequence is not None and seq == (self.last_sequence + 1) & 0xFFFFFFFF
                later_continues = (self.last_sequence is not None
                                   and later_seq == (self.last_sequence + 1) & 0xFFFFFFFF)
                if later_continues or not continues:
                    c.false_frames += 1
                    c.bytes_skipped += later_at - start
                    pos = later_at
                    continue
            pos = start + FRAME_SIZE
            if ftype == TYPE_ACK:
                c.acks += 1
                acks.append((counts[0], counts[1]))
                continue
            if self.last_sequence is not None:
                gap = (seq - self.last_sequence - 1) & 0xFFFFFFFF
                if 0 < gap <= MAX_GAP:  # a jump forwards: frames were lost
                    c.sequence_gaps += 1
                    c.frames_missed += gap
                elif gap:
                    c.sequence_jumps += 1
            self.last_sequence = seq
            c.frames += 1
            seqs.append(seq)
            stamps.append(stamp)
            rows.append(counts)
        del buf[:pos]
        return DecodedBlock(np.array(seqs, dtype=np.uint32), np.array(stamps, dtype=np.uint64),
                            np.array(rows, dtype=np.int32).reshape(-1, len(CHANNELS)), acks)


def _could_be_head(buf: bytearray, start: int, n: int) -> bool:
    """Whether the bytes after a sync word at `start` (as far as they have come) may begin a frame."""
    if n > start + 2 and buf[start + 2] != VERSION:
        return False
    return not (n > start + 3 and buf[start + 3] not in (TYPE_SAMPLES, TYPE_ACK))


def _parse_at(buf: bytearray, start: int):
    """The frame at `start` (a sync word, FRAME_SIZE bytes available): (type, sequence, timestamp,
    counts), None for a bad CRC, "header" for a bad version or type."""
    body = bytes(buf[start + 2:start + FRAME_SIZE - 2])
    (crc,) = struct.unpack_from("<H", buf, start + FRAME_SIZE - 2)
    if crc != crc16(body):
        return None
    version, ftype, seq, stamp, *counts = _BODY.unpack(body)
    if version != VERSION or ftype not in (TYPE_SAMPLES, TYPE_ACK):
        return "header"
    return ftype, seq, stamp, counts


@dataclass(frozen=True)
class ChannelScaling:
    """Physical value = (counts - offset) * scale, per channel, SI units."""

    scale: tuple[float, ...]
    offset: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "_scale", np.asarray(self.scale, dtype=np.float64))
        object.__setattr__(self, "_offset", np.asarray(self.offset, dtype=np.float64))

    def to_si(self, counts: np.ndarray) -> np.ndarray:
        return (counts - self._offset) * self._scale

    def to_counts(self, values: np.ndarray) -> np.ndarray:
        raw = np.round(np.asarray(values) / self._scale + self._offset)
        return np.clip(raw, -(2**31), 2**31 - 1).astype(np.int32)
