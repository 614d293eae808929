"""The sensor board's reference firmware (firmware/), built for the host and fed through the project's
decoder: acknowledgements, frames that round-trip with their sequence, time and counts, CRC, resync."""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from daq.serial_frames import CMD_SET_RATE, CMD_START, CMD_STOP, FRAME_SIZE, SYNC, FrameDecoder, encode_command

FIRMWARE = Path(__file__).resolve().parent.parent / "firmware"
CC = shutil.which("cc") or shutil.which("gcc")


@pytest.fixture(scope="module")
def board_host(tmp_path_factory):
    if CC is None:
        if os.environ.get("RIG_REQUIRE_CC"):
            pytest.fail("no C compiler (cc): the firmware's host build is required here")
        pytest.skip("no C compiler (cc) for the firmware's host build")
    exe = tmp_path_factory.mktemp("firmware") / "board-host"
    sources = [FIRMWARE / "src" / "protocol.c", FIRMWARE / "src" / "app.c", FIRMWARE / "host" / "hal_host.c"]
    subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe), *map(str, sources)],
                   check=True, timeout=120)
    return exe


class Board:
    """The host build as a process: commands in on stdin, the frame stream out on stdout."""

    def __init__(self, exe: Path):
        self.proc = subprocess.Popen([str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE)
        self.raw = bytearray()

    def send(self, data: bytes) -> None:
        self.proc.stdin.write(data)
        self.proc.stdin.flush()

    def read_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        fd = self.proc.stdout.fileno()
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], 0.02)
            if ready:
                self.raw += os.read(fd, 65536)

    def close(self) -> str:
        self.proc.stdin.close()  # the host build's end of the link: it exits
        self.read_for(0.2)
        self.proc.wait(timeout=10)
        err = self.proc.stderr.read().decode()
        self.proc.stdout.close()
        self.proc.stderr.close()
        return err


def stream(exe: Path, rate_hz: int, seconds: float) -> tuple[bytes, str]:
    """Set the rate, start, read for `seconds`, stop: the bytes the board sent and its stderr."""
    board = Board(exe)
    try:
        board.send(encode_command(CMD_SET_RATE, rate_hz) + encode_command(CMD_START))
        board.read_for(seconds)
        board.send(encode_command(CMD_STOP))
        board.read_for(0.3)
    finally:
        err = board.close()
    return bytes(board.raw), err


@pytest.mark.timeout(60)
def test_frames_round_trip_through_the_decoder(board_host):
    raw, err = stream(board_host, 1000, 0.5)
    decoder = FrameDecoder()
    block = decoder.feed(raw)
    assert block.acks[:2] == [(CMD_SET_RATE, 0), (CMD_START, 0)] and block.acks[-1] == (CMD_STOP, 0)
    n = len(block.sequence)
    assert n >= 300  # about 0.5 s at 1 kHz, paced by the host build's timer
    np.testing.assert_array_equal(block.sequence, np.arange(n))  # numbered from 0 by START, none lost
    np.testing.assert_array_equal(np.diff(block.timestamp_us.astype(np.int64)), 1000)  # the timer's period
    k = np.arange(n)[:, None]
    np.testing.assert_array_equal(block.counts, k * np.arange(1, 7) - 1000 * np.arange(6))  # the synthetic ADC
    c = decoder.counters
    assert c.bad_crc == 0 and c.bytes_skipped == 0 and c.frames_missed == 0
    assert "0 frames dropped" in err


@pytest.mark.timeout(60)
def test_commands_are_checked_and_acknowledged(board_host):
    board = Board(board_host)
    try:
        bad_crc = bytearray(encode_command(CMD_START))
        bad_crc[-1] ^= 0xFF
        board.send(b"\x00\xa5\x13" + bytes(bad_crc))  # garbage and a corrupted START: ignored
        board.send(encode_command(CMD_SET_RATE, 3000))  # 1e6 / 3000 is no whole number of microseconds
        board.send(encode_command(CMD_SET_RATE, 10))  # below the board's range
        board.send(encode_command(0x7E))  # no such command
        board.send(b"\xa5" + encode_command(CMD_SET_RATE, 500))  # a stray sync byte before a good one
        board.read_for(0.3)
    finally:
        board.close()
    block = FrameDecoder().feed(bytes(board.raw))
    assert block.acks == [(CMD_SET_RATE, 1), (CMD_SET_RATE, 1), (0x7E, 2), (CMD_SET_RATE, 0)]
    assert len(block.sequence) == 0  # the corrupted START started nothing


@pytest.mark.timeout(60)
def test_the_decoder_resynchronises_on_the_firmwares_stream(board_host):
    raw, _ = stream(board_host, 2000, 0.3)
    first = raw.index(SYNC + b"\x01\x01")  # the first sample frame
    frames = [raw[i:i + FRAME_SIZE] for i in range(first, first + 100 * FRAME_SIZE, FRAME_SIZE)]
    rng = np.random.default_rng(3)
    damaged = bytearray()
    for i, f in enumerate(frames):
        if i % 10 == 3:  # garbage between frames, sometimes with a sync word in it
            damaged += bytes(rng.integers(0, 256, 7, dtype=np.uint8)) + SYNC[:1]
        if i % 10 == 7:  # a frame hit on the wire: its CRC fails
            f = bytearray(f)
            f[20] ^= 0x40
        damaged += f
    decoder = FrameDecoder()
    block = decoder.feed(bytes(damaged))
    lost = {i for i in range(100) if i % 10 == 7}
    assert len(block.sequence) == 100 - len(lost)
    assert decoder.counters.bad_crc == len(lost) and decoder.counters.frames_missed == len(lost)
    assert np.all(np.diff(block.timestamp_us.astype(np.int64))[:5] % 500 == 0)  # 2 kHz
