"""Benchmark: a real-time session on mock hardware at 1 kHz with logger and viewer running.

The viewer role runs with its .rrd sink, and its CPU share is measured too (target <= 15 %); the same
session without the viewer, in the same run, is its baseline for what it costs the loop.
End-to-end latency from a frame's arrival to the CAN command that follows it (p50, p99, p99.9), the
loop's lateness against a bare clock_nanosleep loop measured in the same run (same scheduling
settings), and the overrun rate. Targets: latency p99 <= 1 ms, lateness p99 <= 1.5 x the bare
loop's, overruns <= 0.5 %.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import tempfile
import time
from pathlib import Path

import numpy as np


def _bare_loop(seconds: float, rate_hz: float, priority: int, cpu: int, out) -> None:
    from daq.realtime import try_realtime
    from rig.clock import sleep_until

    try_realtime(priority, cpu)
    dt = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    late = np.empty(n)
    start = time.monotonic() + 0.05
    for k in range(n):
        deadline = start + k * dt
        sleep_until(deadline)
        late[k] = time.monotonic() - deadline
    out.put(late.tolist())


def _pct(x, q):
    return float(np.percentile(x, q)) if len(x) else float("nan")


def run(config, quick: bool = False) -> dict:
    from rig.supervisor import run_session

    seconds = 8.0 if quick else 30.0
    fs = config.session.sample_rate_hz
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    bare = ctx.Process(target=_bare_loop, args=(seconds, fs, config.run.realtime_priority, config.run.cpu, out))
    bare.start()
    bare_late = np.asarray(out.get(timeout=seconds + 60))
    bare.join(10)
    cfg = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=seconds))
    with tempfile.TemporaryDirectory() as tmp:
        result = run_session(cfg, Path(tmp) / "bench")
        # the viewer's cost on the loop: the same session without it
        quiet = run_session(cfg, Path(tmp) / "no-viewer", viewer="none")
    q_lat = np.asarray(quiet.report.get("latency_s", []))
    q_late = np.asarray(quiet.report.get("lateness_s", []))
    report = result.report
    counters = result.status.get("counters", {})
    viewer_share = counters.get("viewer_cpu_s", 0.0) / max(counters.get("viewer_wall_s", 0.0), 1e-9)
    lat = np.asarray(report.get("latency_s", []))
    late = np.asarray(report.get("lateness_s", []))
    ticks = max(1, int(report.get("ticks", 1)))
    row = {
        "benchmark": "realtime",
        "seconds": seconds,
        "sample_rate_hz": fs,
        "exit_code": result.exit_code,
        "fault": result.fault,
        "latency_s": {"p50": _pct(lat, 50), "p99": _pct(lat, 99), "p99.9": _pct(lat, 99.9)},
        "lateness_s": {"p50": _pct(late, 50), "p99": _pct(late, 99), "p99.9": _pct(late, 99.9)},
        "bare_lateness_s": {"p50": _pct(bare_late, 50), "p99": _pct(bare_late, 99), "p99.9": _pct(bare_late, 99.9)},
        "overrun_rate": report.get("overruns", 0) / ticks,
        "skipped_ticks": report.get("skipped_ticks", 0),
        "ticks": ticks,
        # the viewer role logging 5 signals + truth + estimates + command + timing at 1 kHz to an .rrd
        "viewer_cpu_share": viewer_share,
        "targets": {"latency_p99_s": 1e-3, "lateness_ratio_p99": 1.5, "overrun_rate": 0.005,
                    "viewer_cpu_share": 0.15},
    }
    row["lateness_ratio_p99"] = row["lateness_s"]["p99"] / row["bare_lateness_s"]["p99"]
    quiet_ticks = max(1, int(quiet.report.get("ticks", 1)))
    row["without_viewer"] = {"latency_p99_s": _pct(q_lat, 99), "lateness_p99_s": _pct(q_late, 99),
                             "overrun_rate": quiet.report.get("overruns", 0) / quiet_ticks, "fault": quiet.fault}
    row["viewer_latency_ratio_p99"] = row["latency_s"]["p99"] / row["without_viewer"]["latency_p99_s"]
    return row
