"""Fuzzing the service's input paths under hypothesis: the serial frame decoder, the CAN decoding path
(the message checker and the socketcand server's parser) and the configuration loader.

Each target draws an input, feeds it and checks properties that must hold for every input; a failing
property is a finding. Two drivers: `fuzz` is hypothesis's own search (guided, and it shrinks a
finding to a minimal example) for the tests; `fuzz_chunk` feeds hypothesis's strategies seeded random
bytes through `fuzz_one_input` (no search engine: several times faster, reproducible by seed and
index), which `rig fuzz` spreads over processes for runs of a million inputs and more.
"""

from __future__ import annotations

import math
import socket
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st
from hypothesis.reporting import with_reporter

from daq.can_protocol import CanCodec, MessageChecker
from daq.serial_frames import (
    FRAME_SIZE,
    SYNC,
    FrameDecoder,
    decode_command,
    encode_command,
    encode_frame,
)
from hil.socketcand_server import SocketcandServer, _Client

from .config import REPO_CONFIGS, ConfigError, load_config


@dataclass
class Target:
    name: str
    what: str
    strategy: st.SearchStrategy
    check: object  # (input, stats: Counter) -> None; raises AssertionError on a broken property


# --- serial frames ------------------------------------------------------------------------------

_i32 = st.integers(-(2**31), 2**31 - 1)
_frame = st.builds(lambda s, t, c: ("frame", encode_frame(s, t, c)), st.integers(0, 2**32 - 1),
                   st.integers(0, 2**64 - 1), st.lists(_i32, min_size=6, max_size=6))
# up to 3 bits: CRC-16/CCITT's Hamming distance is 4 at this frame length, so it must catch them all
_flipped = st.builds(lambda f, bits: ("flipped", _flip(f[1], bits)), _frame,
                     st.lists(st.integers(0, 8 * FRAME_SIZE - 1), min_size=1, max_size=3, unique=True))
_garbage = st.one_of(st.binary(max_size=80), st.binary(max_size=8).map(lambda b: SYNC + b),
                     st.integers(1, FRAME_SIZE - 1).map(lambda n: SYNC * n)).map(lambda b: ("garbage", b))
_truncated = st.builds(lambda f, n: ("garbage", f[1][:n]), _frame, st.integers(1, FRAME_SIZE - 1))
_ack = st.builds(lambda c, a: ("garbage", encode_command(c, a)), st.integers(0, 255), st.integers(0, 2**32 - 1))


def _flip(frame: bytes, bits: list[int]) -> bytes:
    b = bytearray(frame)
    for bit in bits:
        b[bit >> 3] ^= 1 << (bit & 7)
    return bytes(b)


SERIAL_STREAM = st.tuples(st.lists(st.one_of(_frame, _frame, _flipped, _garbage, _truncated, _ack), max_size=40),
                          st.lists(st.integers(1, 4 * FRAME_SIZE), min_size=1, max_size=20))


def check_serial(drawn, stats: Counter) -> None:
    parts, chunks = drawn
    # the stream goes on after what was drawn (a frame's worth of idle bytes): a frame that may overlap
    # the head of another is held until the bytes that decide it have come
    stream = b"".join(p for _, p in parts) + bytes(FRAME_SIZE)
    whole = FrameDecoder()
    block = whole.feed(stream)
    stats["bytes"] += len(stream)
    stats["frames decoded"] += len(block.sequence)
    stats["frames rejected (crc)"] += whole.counters.bad_crc
    assert whole.counters.frames == len(block.sequence)
    # it may hold a frame until the next shows whether a sync word inside it starts a real one
    assert len(whole.buffer) < 2 * FRAME_SIZE, "the decoder keeps more than it needs"
    decoded = [encode_frame(int(s), int(t), [int(v) for v in c])
               for s, t, c in zip(block.sequence, block.timestamp_us, block.counts, strict=True)]
    sent = [p for kind, p in parts if kind == "frame"]
    corrupted = {p for kind, p in parts if kind == "flipped"}
    for frame in decoded:
        # up to 3 flipped bits: CRC-16/CCITT catches every one at this length
        assert frame not in corrupted, "a corrupted frame was accepted"
        if frame not in sent:  # made of garbage and passing the CRC by chance: the link's residual
            stats["false frames accepted (CRC-16 residual)"] += 1
    # every intact frame is found, in order, once the garbage around it is skipped
    found = iter(decoded)
    for frame in sent:
        assert any(frame == f for f in found), "an intact frame was lost"
    # chunked as a serial port delivers it: the same frames
    chunked = FrameDecoder()
    seqs, pos, k = [], 0, 0
    while pos < len(stream):
        n = chunks[k % len(chunks)]
        seqs.extend(int(s) for s in chunked.feed(stream[pos:pos + n]).sequence)
        assert len(chunked.buffer) < 2 * FRAME_SIZE
        pos, k = pos + n, k + 1
    assert seqs == [int(s) for s in block.sequence], "chunking changed what was decoded"
    # the command parser of the emulated board takes the same bytes without raising
    for i in range(0, len(stream), 11):
        result = decode_command(stream[i:i + 11])
        assert result is None or len(result) == 2


# --- CAN ------------------------------------------------------------------------------------------

_CODEC = CanCodec()
_KNOWN_IDS = sorted(_CODEC.by_id)


def _can_frames():
    valid = st.builds(lambda name, k, v: (_CODEC.frame_id(name), _encode_fuzzed(name, v, k)),
                      st.sampled_from(sorted(_CODEC.by_name)), st.integers(0, 15), st.floats(0.0, 1.0))
    raw = st.tuples(st.one_of(st.sampled_from(_KNOWN_IDS), st.integers(0, 0x1FFFFFFF)), st.binary(max_size=12))
    mutated = st.builds(lambda f, i, x: (f[0], bytes(b ^ x if j == i % max(1, len(f[1])) else b
                                                     for j, b in enumerate(f[1]))),
                        valid, st.integers(0, 7), st.integers(1, 255))
    return st.lists(st.one_of(valid, raw, mutated), max_size=30)


def _encode_fuzzed(name: str, fraction: float, counter: int) -> bytes:
    """A valid message of this name: every signal at `fraction` of its range."""
    msg = _CODEC.by_name[name]
    values = {}
    for sig in msg.signals:
        if sig.name in ("counter", "crc"):
            continue
        lo = sig.minimum if sig.minimum is not None else 0
        hi = sig.maximum if sig.maximum is not None else lo
        v = lo + fraction * (hi - lo)
        values[sig.name] = round(v) if sig.is_float is False and sig.scale == 1 and isinstance(lo, int) else v
    try:
        return _CODEC.encode(name, values, counter)
    except Exception:  # noqa: BLE001 - a value cantools will not pack: a raw frame instead
        return bytes(msg.length)


_SOCKETCAND_TEXT = st.lists(st.one_of(
    st.text(max_size=40), st.sampled_from(["< open can0 >", "< rawmode >", "< send 101 2 1 2 >", "<", ">",
                                           "< send 7FF 9 00 00 00 00 00 00 00 00 00 >", "< send zz 1 00 >"]),
    st.builds(lambda i, d: f"< send {i:X} {len(d)} {' '.join(f'{b:02X}' for b in d)} >",
              st.integers(0, 0x1FFFFFFF), st.binary(max_size=10))), max_size=20)

CAN_INPUT = st.tuples(_can_frames(), _SOCKETCAND_TEXT)


class _ParserBench:
    """A socketcand server with one connected client, to feed its parser text as a client would send."""

    def __init__(self) -> None:
        self.server = SocketcandServer("127.0.0.1", 0, "can0")
        self.ours, self.theirs = socket.socketpair()
        self.ours.setblocking(False)
        self.theirs.setblocking(False)

    def parse(self, text: str) -> list[tuple[int, bytes]]:
        client = _Client(self.ours)
        client.buffer = text
        frames = self.server._parse(client)
        try:  # what it answered: read and drop
            while self.theirs.recv(65536):
                pass
        except BlockingIOError:
            pass
        return frames


_bench: _ParserBench | None = None


def check_can(drawn, stats: Counter) -> None:
    global _bench
    frames, texts = drawn
    checker = MessageChecker(_CODEC)
    for frame_id, data in frames:
        result = checker.check(frame_id, data)
        stats["can frames"] += 1
        if result is not None:
            stats["can frames accepted"] += 1
            name, values = result
            msg = _CODEC.by_name[name]
            assert msg.frame_id == frame_id and len(data) == msg.length
            assert all(isinstance(v, (int, float)) and math.isfinite(v) for v in values.values())
    c = checker.counters
    assert c.frames + c.unknown_id + c.bad_length + c.bad_crc + c.undecodable == len(frames)
    if _bench is None:
        _bench = _ParserBench()
    for text in texts:
        stats["socketcand messages"] += 1
        for can_id, data in _bench.parse(text):
            assert 0 <= can_id and len(data) <= 8


# --- configuration -----------------------------------------------------------------------------


def _keys() -> list[str]:
    config = load_config(REPO_CONFIGS / "mock.toml")
    out: list[str] = []

    def walk(d: dict, prefix: str) -> None:
        for k, v in d.items():
            out.append(prefix + k)
            if isinstance(v, dict):
                walk(v, prefix + k + ".")
    walk(config.to_dict(), "")
    return sorted(out)


_KEYS = _keys()
_scalar = st.one_of(st.integers(-(10**20), 10**20).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.sampled_from(["nan", "inf", "-inf", "true", "false", '""', "[]", "{}", "1e400", "-0.0"]),
                    st.text(max_size=20).map(lambda s: '"' + s.replace("\\", "").replace('"', "") + '"'),
                    st.sampled_from(['"__import__(\'os\').system(\'id\')"', '"$(id)"', '"../../etc/passwd"',
                                     '"fixed:0.5"', '"fixed:"', '"mock"', '"rig"', '"adaptive"']))
_value = st.one_of(_scalar, st.lists(_scalar, max_size=6).map(lambda xs: "[" + ",".join(xs) + "]"),
                   st.text(max_size=30))
_override = st.one_of(st.builds(lambda k, v: f"{k}={v}", st.sampled_from(_KEYS), _value),
                      st.builds(lambda k, s, v: f"{k}.{s}={v}", st.sampled_from(_KEYS), st.text(max_size=8), _value),
                      st.text(max_size=40))
_toml_doc = st.one_of(
    st.text(max_size=200),
    st.builds(lambda sec, lines: f"[{sec}]\n" + "\n".join(lines),
              st.sampled_from(sorted({k.rsplit(".", 1)[0] for k in _KEYS if "." in k})),
              st.lists(st.builds(lambda k, v: f"{k.rsplit('.', 1)[-1]} = {v}", st.sampled_from(_KEYS), _value),
                       max_size=5)))
CONFIG_INPUT = st.tuples(st.lists(_override, max_size=4), st.one_of(st.none(), _toml_doc))

_workdir: Path | None = None


def check_config(drawn, stats: Counter) -> None:
    global _workdir
    overrides, doc = drawn
    path = REPO_CONFIGS / "mock.toml"
    if doc is not None:
        if _workdir is None:
            _workdir = Path(tempfile.mkdtemp(prefix="rig-fuzz-"))
        path = _workdir / "fuzz.toml"
        path.write_text(f"include = [{str(REPO_CONFIGS / 'mock.toml')!r}]\n{doc}", encoding="utf-8")
    try:
        load_config(path, overrides)
        stats["configs accepted"] += 1
    except ConfigError as exc:
        stats["configs refused"] += 1
        assert exc.message and "Traceback" not in str(exc)
    except UnicodeEncodeError:  # a surrogate in the drawn text cannot be a file at all
        stats["unwritable inputs"] += 1


TARGETS = {
    "serial": Target("serial", "frame decoder on streams of frames, bit-flipped frames and garbage, chunked",
                     SERIAL_STREAM, check_serial),
    "can": Target("can", "CAN message checker on valid, mutated and raw frames; socketcand parser on text",
                  CAN_INPUT, check_can),
    "config": Target("config", "configuration loader on random overrides and TOML documents", CONFIG_INPUT,
                     check_config),
}


@dataclass
class FuzzResult:
    target: str
    inputs: int
    seconds: float
    stats: Counter = field(default_factory=Counter)
    findings: list[str] = field(default_factory=list)


def fuzz(target: Target, examples: int, base_seed: int = 0, batch: int = 5000, progress=None) -> FuzzResult:
    """Run `target` on at least `examples` drawn inputs (fewer only if hypothesis exhausts the input
    space); each batch has its own seed. A finding is reported with hypothesis's minimal example."""
    stats: Counter = Counter()
    result = FuzzResult(target.name, 0, 0.0, stats)
    started = time.perf_counter()
    k = 0
    while result.inputs < examples:
        n = min(batch, examples - result.inputs)
        report: list[str] = []

        @settings(max_examples=n, database=None, deadline=None, phases=(Phase.generate, Phase.shrink),
                  suppress_health_check=list(HealthCheck), report_multiple_bugs=False)
        @seed(base_seed * 1_000_003 + k)
        @given(target.strategy)
        def prop(drawn):
            stats["inputs"] += 1
            target.check(drawn, stats)

        before = stats["inputs"]
        try:
            with with_reporter(report.append):
                prop()
        except Exception as exc:  # noqa: BLE001 - a finding, kept with its minimal example
            # hypothesis adds "Falsifying example: ..." to the exception's notes (or reports it)
            notes = [*getattr(exc, "__notes__", []), *report]
            result.findings.append(f"{type(exc).__name__}: {exc}\n" + "\n".join(notes))
        ran = stats["inputs"] - before
        result.inputs += max(ran, 1)
        k += 1
        if progress is not None:
            progress(result.inputs, examples)
        if result.findings or ran < n // 2:
            break  # found and shrunk (more runs find the same again), or the strategy is exhausted
    result.seconds = time.perf_counter() - started
    return result


def fuzz_chunk(target_name: str, inputs: int, chunk_seed: int) -> tuple[Counter, dict[str, tuple[int, str]]]:
    """`inputs` inputs drawn from seeded random bytes; returns the statistics and the findings, each
    distinct failure once with how often it happened and the first input that showed it."""
    import numpy as np

    target = TARGETS[target_name]
    stats: Counter = Counter()
    findings: dict[str, tuple[int, str]] = {}
    where = [0]

    @settings(database=None, deadline=None, suppress_health_check=list(HealthCheck))
    @given(target.strategy)
    def prop(drawn):
        stats["inputs"] += 1
        try:
            target.check(drawn, stats)
        except Exception as exc:  # noqa: BLE001 - every failure is a finding; the run goes on
            key = f"{type(exc).__name__}: {exc}"[:300]
            count, example = findings.get(key, (0, f"seed {chunk_seed} input {where[0]}: {drawn!r}"[:2000]))
            findings[key] = (count + 1, example)

    one = prop.hypothesis.fuzz_one_input
    rng = np.random.default_rng(chunk_seed)
    for i in range(inputs):
        where[0] = i
        one(rng.bytes(2048))
    return stats, findings
