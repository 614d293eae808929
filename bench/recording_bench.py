"""The dashboard's .rrd of a long session: chunks, size, the viewer's cost of writing it, and the
cost of optimising it at the end, against the file written batch by batch (each `send_columns` its
own chunk, as before the file stream gathered them).

The recording is written the way the viewer role writes it: 1 kHz signals, estimates, truth,
commands and timing, popped in 40 ms batches (25 a second), the gain chart once a second and an
event every 10 s; `rerun rrd stats` and `rerun rrd optimize` are the SDK's own.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from viewer.dashboard import FILE_BATCH_S, SIGNALS, DashboardLogger
from viewer.rrd_file import chunk_stats, optimize_rrd

RATE_HZ = 1000
BATCH_S = 0.04  # the viewer role's pace (viewer.ring_consumer.BATCH_PERIOD_S)


def write_recording(path: Path, seconds: float, file_batch_s: float) -> float:
    """Write a session's dashboard recording; returns the writer's CPU seconds."""
    rng = np.random.default_rng(0)
    dash = DashboardLogger("bench-recording", 0.5, rrd_path=str(path), file_batch_s=file_batch_s)
    rows = int(BATCH_S * RATE_HZ)
    cpu0 = time.process_time()
    for i in range(int(seconds / BATCH_S)):
        t = (i * rows + np.arange(rows)) / RATE_HZ
        x = np.sin(2 * np.pi * 3.0 * t) + 0.01 * rng.normal(size=rows)
        dash.estimates(t, np.full(rows, 3.0), np.abs(x), np.ones(rows, dtype=bool))
        dash.signals(t, {name: x for name in SIGNALS})
        dash.truth(t, np.full(rows, 3.0), np.full(rows, 1e-3))
        dash.control(t, (x > 0).astype(np.float64))
        dash.timing(t, np.full(rows, 2e-4), x > 0.999)
        if i % int(1.0 / BATCH_S) == 0:
            dash.publish_gain(float(t[-1]))
        if i % int(10.0 / BATCH_S) == 0:
            dash.event(float(t[0]), "info", "bench", f"{t[0]:.0f} s")
    dash.close()
    return time.process_time() - cpu0


def one(seconds: float, file_batch_s: float, directory: Path) -> dict:
    path = directory / f"batch_{file_batch_s:g}.rrd"
    cpu = write_recording(path, seconds, file_batch_s)
    effective, bound = chunk_stats(path)
    size = path.stat().st_size
    opt = optimize_rrd(path, timeout_s=600.0)
    after, bound_after = chunk_stats(path)
    return {"file_batch_s": file_batch_s, "writer_cpu_s": cpu, "chunks": effective, "lower_bound": bound,
            "ratio_to_bound": effective / bound, "mib": size / 2**20, "optimize_s": opt.seconds,
            "optimize_error": opt.error, "chunks_optimized": after, "ratio_optimized": after / bound_after,
            "mib_optimized": path.stat().st_size / 2**20}


def run(quick: bool = False) -> dict:
    seconds = 30.0 if quick else 600.0
    with tempfile.TemporaryDirectory(prefix="rig-bench-rrd-") as tmp:
        ours = one(seconds, FILE_BATCH_S, Path(tmp))
        (Path(tmp) / f"batch_{FILE_BATCH_S:g}.rrd").unlink()
        baseline = one(seconds, 0.0, Path(tmp))
    return {"benchmark": "recording", "session_s": seconds, "ours": ours, "baseline": baseline,
            "targets": {"ratio_to_bound_max": 4.0, "optimize_s_max": 5.0}}
