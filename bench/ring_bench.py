"""Benchmark: the shared-memory ring between the real-time loop and the logger, against the transports
a capable user would pick instead, all used the way the loop uses its ring: the producer paced at
1 kHz by absolute deadlines (sleeping, as the loop does), one (1, 16) float64 block per tick; the
consumer in another process polling every 20 ms and draining what is there (as the logger does).

Transports:
- ring: daq.ring (lock-free, fixed slots; a lapped reader counts what it lost);
- queue: multiprocessing.Queue (pickled arrays through a pipe, by the producer's feeder thread);
- pipe: an os pipe (multiprocessing.Pipe's, for its descriptors) enlarged to the ring's capacity
  (F_SETPIPE_SZ), written and read raw in fixed 128-byte records (atomic below PIPE_BUF), the
  producer's end non-blocking (a full pipe drops the record and counts it, rather than stall the loop);
- shm+lock: a ring of slots in multiprocessing.shared_memory guarded by a multiprocessing.Lock.

What the loop pays is the producer's side, so that is the comparison: the time a push takes (p50,
p99, max) and the producer process's CPU per push including any helper thread (the queue's feeder
runs in the loop's process, beside it, holding its GIL). Also measured: delivery latency to the
logger-like consumer (set by its 20 ms poll for every transport), losses, and what a consumer that
stalls for STALL_S does to the producer (a push that waits is a tick that overruns). Every transport
runs once per round, rounds interleaved.
"""

from __future__ import annotations

import fcntl
import multiprocessing as mp
import os
import queue as queue_module
import time

import numpy as np

from daq.ring import RingConsumer, RingProducer
from rig.clock import sleep_until

RATE_HZ = 1000.0
COLS = 16
CONSUMER_POLL_S = 0.02  # the logger's
STALL_S = 1.0
SLOTS = 1024  # ring and shm+lock capacity: 1 s at 1 kHz
TRANSPORTS = ("ring", "queue", "pipe", "shm+lock")
F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)


# --- consumers (spawned processes) ------------------------------------------------------------
def _consume(kind: str, handle, n: int, stall_at: int | None, out, ready) -> None:
    """Poll every CONSUMER_POLL_S, drain, stamp each record's delivery; stall once if asked."""
    take = _taker(kind, handle)
    ready.set()
    latencies, seen, stalled = [], 0, False
    deadline = time.monotonic() + 30.0 + 3.0 * n / RATE_HZ
    while seen < n and time.monotonic() < deadline:
        records = take()
        now = time.perf_counter_ns()
        for k, stamp in records:
            latencies.append(now - stamp)
            seen = max(seen, k + 1)
        if stall_at is not None and not stalled and seen >= stall_at:
            stalled = True
            time.sleep(STALL_S)
        time.sleep(CONSUMER_POLL_S)
    out.put((latencies, seen))


def _taker(kind: str, handle):
    """A function returning the [(index, stamp ns)] that arrived since its last call."""
    if kind == "ring":
        cons = RingConsumer(handle)
        return lambda: [(int(b[0, 0]), int(b[0, 1])) for b in cons.pop()]
    if kind == "queue":
        def take_queue():
            got = []
            while True:
                try:
                    b = handle.get_nowait()
                except queue_module.Empty:
                    return got
                got.append((int(b[0, 0]), int(b[0, 1])))
        return take_queue
    if kind == "pipe":
        fd = handle.fileno()
        os.set_blocking(fd, False)
        pending = bytearray()
        size = 8 * COLS

        def take_pipe():
            while True:
                try:
                    chunk = os.read(fd, 1 << 16)
                except BlockingIOError:
                    break
                if not chunk:
                    break
                pending.extend(chunk)
            whole = len(pending) // size * size
            rows = np.frombuffer(bytes(pending[:whole]), dtype=np.float64).reshape(-1, COLS)
            del pending[:whole]
            return [(int(r[0]), int(r[1])) for r in rows]
        return take_pipe
    name, lock = handle
    from daq.ring import _attach

    shm = _attach(name)
    head = np.ndarray((1,), dtype=np.int64, buffer=shm.buf)
    slots = np.ndarray((SLOTS, COLS), dtype=np.float64, buffer=shm.buf, offset=8)
    state = {"read": 0}

    def take_shm():
        with lock:
            written = int(head[0])
            lo = max(state["read"], written - SLOTS)
            rows = slots[np.arange(lo, written) % SLOTS].copy()
        state["read"] = written
        return [(int(r[0]), int(r[1])) for r in rows]
    take_shm.keep = shm  # the segment lives as long as the taker
    return take_shm


# --- producers (this process) -------------------------------------------------------------------
class _Producer:
    def __init__(self, kind: str, ctx):
        self.kind, self.lost = kind, 0
        if kind == "ring":
            self.ring = RingProducer(SLOTS, 1, COLS)
            self.handle = self.ring.name
        elif kind == "queue":
            self.q = ctx.Queue()
            self.handle = self.q
        elif kind == "pipe":
            self.reader, self.writer = ctx.Pipe(duplex=False)
            self.w = self.writer.fileno()
            os.set_blocking(self.w, False)
            try:  # as large as the ring (1024 x 128 B), as a capable user would make it (Linux)
                fcntl.fcntl(self.w, F_SETPIPE_SZ, 8 * COLS * SLOTS)
            except OSError:
                pass
            self.handle = self.reader
        else:
            from multiprocessing import shared_memory

            self.shm = shared_memory.SharedMemory(create=True, size=8 + 8 * SLOTS * COLS)
            self.head = np.ndarray((1,), dtype=np.int64, buffer=self.shm.buf)
            self.head[0] = 0
            self.slots = np.ndarray((SLOTS, COLS), dtype=np.float64, buffer=self.shm.buf, offset=8)
            self.lock = ctx.Lock()
            self.handle = (self.shm.name, self.lock)

    def push(self, block: np.ndarray) -> None:
        if self.kind == "ring":
            self.ring.push(block)
        elif self.kind == "queue":
            self.q.put(block.copy())  # put() pickles later, in the feeder thread: the block would change first
        elif self.kind == "pipe":
            try:
                os.write(self.w, block.tobytes())
            except BlockingIOError:
                self.lost += 1  # full: dropped, as the loop must not wait
        else:
            with self.lock:
                k = int(self.head[0])
                self.slots[k % SLOTS] = block[0]
                self.head[0] = k + 1

    def close(self) -> None:
        if self.kind == "ring":
            self.ring.close()
        elif self.kind == "queue":
            self.q.close()
            self.q.join_thread()
        elif self.kind == "pipe":
            self.writer.close()
            self.reader.close()
        else:
            del self.head, self.slots
            self.shm.close()
            self.shm.unlink()


def _one(kind: str, n: int, stall: bool) -> dict:
    ctx = mp.get_context("spawn")
    prod = _Producer(kind, ctx)
    out, ready = ctx.Queue(), ctx.Event()
    proc = ctx.Process(target=_consume, args=(kind, prod.handle, n, n // 3 if stall else None, out, ready),
                       daemon=True)
    proc.start()
    try:
        if not ready.wait(60):
            raise RuntimeError(f"the {kind} consumer did not start")
        push_ns, cpu_s = _paced_pushes(prod.push, n)
        latencies, seen = out.get(timeout=60 + STALL_S)
    finally:
        proc.join(10)
        if proc.is_alive():
            proc.kill()
        prod.close()
    lat_us = np.asarray(latencies, dtype=float) / 1e3
    push_us = push_ns / 1e3
    return {"push_p50_us": float(np.percentile(push_us, 50)), "push_p99_us": float(np.percentile(push_us, 99)),
            "push_max_us": float(push_us.max()), "producer_cpu_us_per_push": 1e6 * cpu_s / n,
            "delivery_p50_ms": float(np.percentile(lat_us, 50)) / 1e3 if lat_us.size else float("nan"),
            "delivery_p99_ms": float(np.percentile(lat_us, 99)) / 1e3 if lat_us.size else float("nan"),
            "delivered": int(lat_us.size), "lost": int(n - lat_us.size), "dropped_by_producer": prod.lost,
            "messages": n}


def _paced_pushes(push, n: int) -> tuple[np.ndarray, float]:
    """n blocks at RATE_HZ on absolute deadlines, each stamped with its index and time: each push's
    duration (ns) and the process's CPU time over all (s). `push=None`: the loop alone."""
    push_ns = np.zeros(n, dtype=np.int64)
    block = np.zeros((1, COLS))
    cpu0 = time.process_time()
    start = time.monotonic() + 0.05
    for k in range(n):
        sleep_until(start + k / RATE_HZ)
        block[0, 0], block[0, 1] = k, time.perf_counter_ns()
        t0 = time.perf_counter_ns()
        if push is not None:
            push(block)
        push_ns[k] = time.perf_counter_ns() - t0
    return push_ns, time.process_time() - cpu0


def _floor(n: int) -> dict:
    """The producer's loop with no transport: pacing, stamping and timing alone (the harness's part
    of every row)."""
    push_ns, cpu_s = _paced_pushes(None, n)
    return {"push_p99_us": float(np.percentile(push_ns / 1e3, 99)), "producer_cpu_us_per_push": 1e6 * cpu_s / n}


def _median_of(runs: list[dict]) -> dict:
    keys = runs[0].keys()
    return {k: float(np.median([r[k] for r in runs])) for k in keys} | {
        f"{k}_min": float(min(r[k] for r in runs)) for k in ("push_p99_us", "producer_cpu_us_per_push")} | {
        f"{k}_max": float(max(r[k] for r in runs)) for k in ("push_p99_us", "producer_cpu_us_per_push")}


def run(quick: bool = False) -> dict:
    n = 1000 if quick else 5000
    repetitions = 1 if quick else 5
    paced = {kind: [] for kind in TRANSPORTS}
    floors = []
    for _ in range(repetitions):  # interleaved: each transport once per round
        for kind in TRANSPORTS:
            paced[kind].append(_one(kind, n, stall=False))
        floors.append(_floor(n))
    stalled = {kind: _one(kind, int(2 * STALL_S * RATE_HZ), stall=True) for kind in TRANSPORTS}
    summary = {kind: _median_of(r) for kind, r in paced.items()}
    best = min((k for k in TRANSPORTS if k != "ring"), key=lambda k: summary[k]["push_p99_us"])
    return {"rate_hz": RATE_HZ, "consumer_poll_s": CONSUMER_POLL_S, "repetitions": repetitions, "messages": n,
            "paced": summary, "runs": paced,
            "floor": {k: float(np.median([f[k] for f in floors])) for k in floors[0]},
            "consumer_stall": {"stall_s": STALL_S, **stalled},
            "best_baseline": best,
            "push_p99_ratio": summary[best]["push_p99_us"] / summary["ring"]["push_p99_us"],
            "targets": {"push_p99_ratio_min": 5.0}}
