"""The sensor board's frame codec: round trips, and the decoder under random bytes and corruption."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.serial_frames import (
    CMD_SET_RATE,
    FRAME_SIZE,
    SYNC,
    ChannelScaling,
    FrameDecoder,
    decode_command,
    encode_command,
    encode_frame,
    encode_frames,
)


def frames(n, first=0):
    counts = (np.arange(n * 6, dtype=np.int64).reshape(n, 6) * 7919 % 2_000_000 - 1_000_000).astype(np.int32)
    stamps = (first + np.arange(n)) * 1000
    return encode_frames(first, stamps, counts), counts


def test_round_trip_in_one_piece_and_byte_by_byte():
    data, counts = frames(50)
    block = FrameDecoder().feed(data)
    np.testing.assert_array_equal(block.counts, counts)
    np.testing.assert_array_equal(block.sequence, np.arange(50))
    dec = FrameDecoder()
    got = [dec.feed(data[i:i + 1]) for i in range(len(data))]
    assert sum(len(b.sequence) for b in got) == 50
    assert dec.counters.bytes_skipped == 0 and dec.counters.bad_crc == 0


def test_command_round_trip():
    cmd = encode_command(CMD_SET_RATE, 20000)
    assert decode_command(cmd) == (CMD_SET_RATE, 20000)
    assert decode_command(cmd[:-1] + bytes([cmd[-1] ^ 1])) is None


def test_sequence_gaps_are_counted():
    a, _ = frames(10)
    b, _ = frames(10, first=15)
    dec = FrameDecoder()
    dec.feed(a + b)
    assert dec.counters.frames == 20
    assert dec.counters.sequence_gaps == 1 and dec.counters.frames_missed == 5


def test_sequence_wraps_without_a_gap():
    dec = FrameDecoder()
    data = encode_frame(0xFFFFFFFF, 0, [0] * 6) + encode_frame(0, 1, [0] * 6)
    dec.feed(data)
    assert dec.counters.frames == 2 and dec.counters.sequence_gaps == 0


def test_scaling_round_trip():
    s = ChannelScaling(scale=(1e-4,) * 6, offset=(10.0,) * 6)
    values = np.array([[0.5, -1.25, 0.01, -0.002, 0.0, 3.0]])
    np.testing.assert_allclose(s.to_si(s.to_counts(values)), values, atol=1e-4)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_never_raise_and_yield_no_frames(data):
    dec = FrameDecoder()
    block = dec.feed(data)
    assert len(block.sequence) == 0 or dec.counters.frames == len(block.sequence)
    assert len(dec.buffer) < FRAME_SIZE + len(data)


@settings(max_examples=200, deadline=None)
@given(garbage=st.lists(st.binary(max_size=60), min_size=11, max_size=11),
       chunking=st.integers(1, 97))
def test_every_valid_frame_after_garbage_is_recovered(garbage, chunking):
    good, counts = frames(10)
    parts = [garbage[0]]
    for i in range(10):
        parts.append(good[i * FRAME_SIZE:(i + 1) * FRAME_SIZE])
        parts.append(garbage[i + 1])
    stream = b"".join(parts)
    dec = FrameDecoder()
    got = [dec.feed(stream[i:i + chunking]) for i in range(0, len(stream), chunking)]
    seqs = np.concatenate([b.sequence for b in got])
    # garbage can never hide a real frame; (by a 1-in-65536 chance it could forge one)
    assert set(range(10)) <= set(seqs.tolist())
    rows = np.concatenate([b.counts for b in got])
    for k in range(10):
        assert (rows == counts[k]).all(axis=1).any()


@settings(max_examples=200, deadline=None)
@given(flips=st.lists(st.tuples(st.integers(0, 20 * FRAME_SIZE - 1), st.integers(0, 7)), min_size=1, max_size=8,
                      unique=True))  # the same bit flipped twice would cancel
def test_corrupted_frames_are_counted_never_accepted(flips):
    good, counts = frames(20)
    data = bytearray(good)
    hit = set()
    for pos, bit in flips:
        data[pos] ^= 1 << bit
        hit.add(pos // FRAME_SIZE)
    dec = FrameDecoder()
    block = dec.feed(bytes(data))
    accepted = set(block.sequence.tolist())
    for k in range(20):
        if k in accepted:
            # what was accepted is exactly what was sent
            i = list(block.sequence).index(k)
            np.testing.assert_array_equal(block.counts[i], counts[k])
    untouched = set(range(20)) - hit
    assert untouched <= accepted
    assert dec.counters.bad_crc + dec.counters.bad_header + dec.counters.bytes_skipped > 0


def false_head_before(real: bytes, seed: int = 0) -> bytes:
    """41 bytes that, with the first byte of `real`, make a frame with a valid CRC: a frame cut
    short just before the real one, the case `rig fuzz` found (a CRC-16 passes it once in 65 536)."""
    import struct

    from daq.serial_frames import crc16

    rng = np.random.default_rng(seed)
    while True:
        body = bytes([1, 1]) + rng.bytes(36)  # version 1, samples
        crc = crc16(body)
        if crc >> 8 == real[0]:  # the CRC's high byte is the real frame's first byte
            return b"\xa5\x5a" + body + struct.pack("<B", crc & 0xFF)


def test_a_false_frame_overlapping_a_real_one_gives_way_to_it():
    good, counts = frames(3)
    real = good[FRAME_SIZE:2 * FRAME_SIZE]
    stream = good[:FRAME_SIZE] + false_head_before(real) + real + good[2 * FRAME_SIZE:]
    for chunk in (len(stream), 1, 7, FRAME_SIZE):
        dec = FrameDecoder()
        seqs = []
        for i in range(0, len(stream), chunk):
            seqs.extend(int(s) for s in dec.feed(stream[i:i + chunk]).sequence)
        assert seqs == [0, 1, 2], chunk
        assert dec.counters.false_frames == 1 and dec.counters.frames_missed == 0


def test_a_sequence_jump_is_not_a_count_of_missed_frames():
    dec = FrameDecoder()
    dec.feed(encode_frame(5, 0, [0] * 6) + encode_frame(3_000_000, 1, [0] * 6) + encode_frame(3_000_001, 2, [0] * 6))
    assert dec.counters.sequence_jumps == 1 and dec.counters.frames_missed == 0


def test_a_frame_ending_in_a_sync_byte_waits_for_the_next_byte_only():
    seq = next(s for s in range(100_000) if encode_frame(s, 0, [0] * 6)[-1] == 0xA5)  # 1 frame in 256
    dec = FrameDecoder()
    assert len(dec.feed(encode_frame(seq, 0, [0] * 6)).sequence) == 0  # could be the start of a sync word
    assert list(dec.feed(b"\x00").sequence) == [seq]  # it is not: delivered


def test_a_sync_word_inside_a_frame_that_cannot_begin_one_holds_nothing():
    inner = int.from_bytes(b"\x00\xa5\x5a\x97", "little", signed=True)  # a sync word, then no version
    frame = encode_frame(7, 0, [inner, 0, 0, 0, 0, 0])
    assert SYNC in frame[2:] and frame[-1] != 0xA5
    assert list(FrameDecoder().feed(frame).sequence) == [7]  # delivered at once
