"""Benchmarks of the DAQ paths, each beside its baseline, measured in the same run.

- Frame decoding: FrameDecoder throughput with large reads against the same decoder fed one frame
  at a time (what reading `in_waiting` bytes tends to become), and the CPU share a real reader
  (SerialBoard on a pseudo-terminal, select + large reads) needs at 1 and 20 kHz.
- Logger: 16 channels x 10 kHz into an SWMR file with whole-chunk appends and a flush per second,
  against appending row blocks as they come (resize per 10-sample block): CPU share and rows kept.
- Ring: the shared-memory ring against a queue, a pipe and a locked shared array, used as the loop
  and the logger use it (bench/ring_bench.py).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import tempfile
import time
import tty
from pathlib import Path

import h5py
import numpy as np

from daq.config import SerialConfig
from daq.devices import SerialBoard
from daq.serial_frames import FRAME_SIZE, FrameDecoder, encode_frames

from . import ring_bench


def _frames(n: int) -> bytes:
    counts = (np.arange(n * 6, dtype=np.int64).reshape(n, 6) % 100000).astype(np.int32)
    return encode_frames(0, np.arange(n) * 50, counts)


def decode_throughput(quick: bool) -> dict:
    n = 20000 if quick else 100000
    data = _frames(n)
    t0 = time.perf_counter()
    dec = FrameDecoder()
    for i in range(0, len(data), 1 << 16):
        dec.feed(data[i:i + (1 << 16)])
    large = n / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    dec = FrameDecoder()
    for i in range(0, len(data), FRAME_SIZE):
        dec.feed(data[i:i + FRAME_SIZE])
    small = n / (time.perf_counter() - t0)
    return {"frames_per_s_large_reads": large, "frames_per_s_frame_by_frame": small, "ratio": large / small}


def _pty_writer(conn, rate_hz: float, seconds: float, chunk_s: float = 0.001) -> None:
    """Another process plays the board: it owns the pty, hands over the slave path, then streams."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    conn.send(os.ttyname(slave))
    conn.recv()  # go
    per_chunk = max(1, int(rate_hz * chunk_s))
    frames = _frames(per_chunk * 64)
    block = per_chunk * FRAME_SIZE
    start = time.monotonic()
    k = 0
    pending = bytearray()
    while time.monotonic() - start < seconds:
        off = (k % 64) * block
        pending += frames[off:off + block]
        try:
            del pending[:os.write(master, pending)]  # whole frames only: never cut one
        except BlockingIOError:
            pass
        k += 1
        delay = start + k * chunk_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    conn.recv()  # keep the pty open until the reader is done
    os.close(master)
    os.close(slave)


def reader_cpu(rate_hz: float, seconds: float) -> dict:
    """CPU share of the real driver reading a pty fed at rate_hz by another process."""
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    writer = ctx.Process(target=_pty_writer, args=(child, rate_hz, seconds + 0.5))
    writer.start()
    try:
        path = parent.recv()
        board = SerialBoard(SerialConfig(), url=path).open()  # open before streaming starts
        parent.send("go")
        settle = time.monotonic()
        while time.monotonic() - settle < 0.3:  # read the start-up backlog before measuring
            board.read(0.002)
        frames0 = board.decoder.counters.frames
        cpu0, wall0 = time.process_time(), time.monotonic()
        while time.monotonic() - wall0 < seconds:
            board.read(0.002)
        cpu = time.process_time() - cpu0
        wall = time.monotonic() - wall0
        frames = board.decoder.counters.frames - frames0
        bad = board.decoder.counters.bad_crc
        board.close()
        parent.send("done")
    finally:
        writer.join(10)
        if writer.is_alive():
            writer.kill()
    return {"rate_hz": rate_hz, "frames_per_s": frames / wall, "cpu_share": cpu / wall, "bad_crc": bad}


def _logger_run(path: Path, rate_hz: int, channels: int, seconds: float, whole_chunks: bool) -> dict:
    """`whole_chunks`: the session writer's own buffer (daq.session), chunk = one second, flushed
    every second; otherwise the baseline: every 10-row block resized into the file as it comes."""
    from daq.channels import Column
    from daq.session import LIBVER, _GroupBuffer, writer_cache

    block = 10  # rows per arrival: a 1 kHz tick at 10 kHz sampling
    n_blocks = int(rate_hz * seconds / block)
    data = np.random.default_rng(0).normal(size=(block, channels)).astype(np.float32)
    columns = tuple(Column(f"c{i}", "1", "bench channel", np.float32) for i in range(channels))
    cpu0 = time.process_time()
    with h5py.File(path, "w", libver=LIBVER, **writer_cache(rate_hz)) as f:  # as the session writer
        if whole_chunks:
            buffer = _GroupBuffer(f.create_group("signals"), columns, rate_hz, None)
        else:
            dsets = [f.create_dataset(f"signals/c{i}", shape=(0,), maxshape=(None,), dtype=np.float32,
                                      chunks=(rate_hz,)) for i in range(channels)]
        f.swmr_mode = True
        rows = 0
        last_flush = time.monotonic()
        for _ in range(n_blocks):
            if whole_chunks:
                buffer.append({c.name: data[:, i] for i, c in enumerate(columns)})
            else:
                for i, ds in enumerate(dsets):
                    ds.resize((rows + block,))
                    ds[rows:] = data[:, i]
                rows += block
            if time.monotonic() - last_flush >= 1.0:
                if whole_chunks:
                    buffer.flush()
                f.flush()
                last_flush = time.monotonic()
        if whole_chunks:
            buffer.flush()
        f.flush()
    cpu = time.process_time() - cpu0
    with h5py.File(path, "r") as f:
        kept = int(f["signals/c0"].shape[0])
    return {"cpu_s_per_s_of_data": cpu / seconds, "rows_kept": kept, "rows_sent": n_blocks * block}


def logger(quick: bool) -> dict:
    seconds = 3.0 if quick else 10.0
    with tempfile.TemporaryDirectory() as tmp:
        ours = _logger_run(Path(tmp) / "a.h5", 10000, 16, seconds, whole_chunks=True)
        base = _logger_run(Path(tmp) / "b.h5", 10000, 16, seconds, whole_chunks=False)
    return {"channels": 16, "rate_hz": 10000, "whole_chunks": ours, "per_block_appends": base,
            "cpu_ratio": base["cpu_s_per_s_of_data"] / ours["cpu_s_per_s_of_data"]}


def run(config, quick: bool = False) -> dict:
    seconds = 1.5 if quick else 4.0
    return {
        "benchmark": "daq",
        "decode": decode_throughput(quick),
        "reader": [reader_cpu(1000.0, seconds), reader_cpu(20000.0, seconds)],
        "logger": logger(quick),
        "ring": ring_bench.run(quick),
        "targets": {"logger_cpu_share_max": 0.10, "logger_loss": 0},
    }
