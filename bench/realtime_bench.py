"""Benchmark: real-time sessions on mock hardware at 1 kHz with the logger (and the viewer) running.

Each session runs with a bare loop beside it: the same priority and CPU settings, absolute
deadlines, no work (`clock_nanosleep` only), so it sees the same other roles and the same machine;
its overruns (a wake-up later than one period) are the floor a loop with work is compared against.
Sessions are repeated and interleaved: for each repetition, timer and frame pacing, with and
without the viewer.

Per session: the loop's own latency (frame read -> command sent, in the process), the latency at
the devices (the mock board's frame written -> the mock ECU's command received, `hil.device_latency`),
the tick's CPU time (the whole tick's, woke -> its work done, which the target is on; and the part
before its commands were sent), the overrun rate over every scheduled tick, and the viewer role's CPU share.
Targets: latency at the devices p99 <= 1 ms with logger and viewer; overruns <= 1.5 x the bare
loop's; tick CPU p99 <= 150 us; the viewer <= 15 % of a core.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import tempfile
import time
from pathlib import Path

import numpy as np

PACINGS = ("timer", "frames")


def _bare_loop(seconds: float, rate_hz: float, priority: int, cpu: int, ready, out) -> None:
    from daq.realtime import try_realtime
    from rig.clock import sleep_until

    try_realtime(priority, cpu)
    dt = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    late = np.empty(n)
    ready.wait()  # the session is running
    start = time.monotonic()
    for k in range(n):
        deadline = start + k * dt
        sleep_until(deadline)
        late[k] = time.monotonic() - deadline
    out.put(late.tolist())


def _pct(x, q):
    return float(np.percentile(x, q)) if len(x) else float("nan")


def _session_with_bare_loop(cfg, out_dir: Path, viewer: str) -> dict:
    """One session, a bare loop beside it over the session's running time."""
    from rig import rt_shared as rs
    from rig.supervisor import run_session

    ctx = mp.get_context("spawn")
    out, ready = ctx.Queue(), ctx.Event()
    seconds = cfg.session.duration_s
    bare = ctx.Process(target=_bare_loop, args=(seconds, cfg.session.sample_rate_hz, cfg.run.realtime_priority,
                                                cfg.run.cpu, ready, out), daemon=True)
    bare.start()
    import threading

    def release_when_running(status_path: Path):
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                import json
                if json.loads(status_path.read_text()).get("state") == rs.STATES[rs.RUNNING]:
                    break
            except (OSError, ValueError):
                pass
            time.sleep(0.05)
        ready.set()

    watcher = threading.Thread(target=release_when_running, args=(out_dir / "status.json",), daemon=True)
    watcher.start()
    result = run_session(cfg, out_dir, viewer=viewer)
    ready.set()
    bare_late = np.asarray(out.get(timeout=seconds + 60))
    bare.join(10)
    report, status = result.report, result.status
    counters = status.get("counters", {})
    ticks, skipped = int(report.get("ticks", 0)), int(report.get("skipped_ticks", 0))
    device = (status.get("mock_hardware") or {}).get("device_latency") or {}
    period = 1.0 / cfg.session.sample_rate_hz
    return {
        "pacing": cfg.run.pacing, "viewer": viewer, "fault": result.fault,
        "loop_latency_s": {f"p{q:g}": _pct(np.asarray(report.get("latency_s", [])), q) for q in (50, 99, 99.9)},
        "device_latency_ms": device,
        "tick_cpu_s": {f"p{q:g}": _pct(np.asarray(report.get("tick_cpu_s", [])), q) for q in (50, 99)},
        "tick_cpu_to_command_s": {f"p{q:g}": _pct(np.asarray(report.get("tick_cpu_to_command_s", [])), q)
                                  for q in (50, 99)},
        "overrun_rate": report.get("overrun_rate", float("nan")),  # the loop's own: over every scheduled tick
        "skipped_ticks": skipped, "ticks": ticks,
        "bare_overrun_rate": float(np.mean(bare_late > period)) if len(bare_late) else float("nan"),
        "bare_lateness_p99_s": _pct(bare_late, 99),
        "lateness_p99_s": _pct(np.asarray(report.get("lateness_s", [])), 99),
        "viewer_cpu_share": (counters.get("viewer_cpu_s", 0.0) / max(counters.get("viewer_wall_s", 0.0), 1e-9)
                             if viewer != "none" else None),
    }


def _combine(runs: list[dict]) -> dict:
    """The repetitions of one variant: medians of their figures, and the worst."""
    def med(f):
        return float(np.median([f(r) for r in runs]))

    return {
        "repetitions": len(runs), "faults": [r["fault"] for r in runs if r["fault"]],
        "device_latency_p99_ms": med(lambda r: r["device_latency_ms"].get("p99_ms", float("nan"))),
        "device_latency_p99_ms_worst": max(r["device_latency_ms"].get("p99_ms", float("nan")) for r in runs),
        "device_latency_p50_ms": med(lambda r: r["device_latency_ms"].get("p50_ms", float("nan"))),
        "loop_latency_p99_s": med(lambda r: r["loop_latency_s"]["p99"]),
        "tick_cpu_p99_s": med(lambda r: r["tick_cpu_s"]["p99"]),
        "tick_cpu_to_command_p99_s": med(lambda r: r["tick_cpu_to_command_s"]["p99"]),
        "overrun_rate": med(lambda r: r["overrun_rate"]),
        "bare_overrun_rate": med(lambda r: r["bare_overrun_rate"]),
        "viewer_cpu_share": med(lambda r: r["viewer_cpu_share"] or 0.0),
    }


def run(config, quick: bool = False) -> dict:
    seconds = 3.0 if quick else 20.0  # (quick: a check of the figures, not a measurement)
    repetitions = 1 if quick else 3
    viewers = ("rrd",) if quick else ("rrd", "none")
    runs: dict[tuple[str, str], list[dict]] = {(p, v): [] for p in PACINGS for v in viewers}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(repetitions):  # interleaved: every variant once per repetition
            for pacing in PACINGS:
                for viewer in viewers:
                    cfg = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=seconds),
                                              run=dataclasses.replace(config.run, pacing=pacing))
                    runs[(pacing, viewer)].append(
                        _session_with_bare_loop(cfg, Path(tmp) / f"{pacing}-{viewer}-{rep}", viewer))
    variants = {f"{p}, viewer {v}": _combine(r) for (p, v), r in runs.items()}
    chosen = f"{config.run.pacing}, viewer rrd"
    return {"benchmark": "realtime", "seconds": seconds, "repetitions": repetitions,
            "sample_rate_hz": config.session.sample_rate_hz, "pacing": config.run.pacing, "chosen": chosen,
            "variants": variants, "runs": {f"{p}, viewer {v}": r for (p, v), r in runs.items()},
            "targets": {"device_latency_p99_ms": 1.0, "overrun_ratio_to_bare": 1.5, "tick_cpu_p99_s": 150e-6,
                        "viewer_cpu_share": 0.15}}
