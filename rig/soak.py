"""`rig soak`: a long mock-hardware session watched from outside — every role's memory, the overrun
trend, ring losses and the growth of the files, one row per interval, with the trends fitted at the
end. What a lab wants to know before leaving a rig running overnight."""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil

from .supervisor import Supervisor


@dataclass
class SoakRow:
    elapsed_s: float
    rss_mib: dict[str, float]
    overruns: int
    lost_ring_blocks: int
    frames_missed: int
    session_mib: float
    rrd_mib: float
    samples: int


@dataclass
class SoakResult:
    rows: list[SoakRow] = field(default_factory=list)
    fault: str | None = None
    duration_s: float = 0.0

    def trends(self) -> dict:
        """Least-squares slopes over the run (per minute), from the second row on: the first interval
        holds the start-up (imports, JIT, buffers filling) and would pass for growth."""
        rows = self.rows[1:] if len(self.rows) > 2 else self.rows
        if len(rows) < 2:
            return {}
        t_min = np.array([r.elapsed_s for r in rows]) / 60.0

        def slope(values) -> float:
            return float(np.polyfit(t_min, np.asarray(values, dtype=float), 1)[0])

        roles = sorted({k for r in rows for k in r.rss_mib})
        return {
            "rss_mib_per_min": {role: slope([r.rss_mib.get(role, np.nan) for r in rows]) for role in roles},
            "overruns_per_min": slope([r.overruns for r in rows]),
            "overruns_per_min_first_half_vs_second": _halves([r.overruns for r in self.rows]),
            "lost_ring_blocks": self.rows[-1].lost_ring_blocks,
            "session_mib_per_min": slope([r.session_mib for r in rows]),
            "rrd_mib_per_min": slope([r.rrd_mib for r in rows]),
        }


def _halves(cumulative: list[int]) -> tuple[float, float]:
    """Overruns per interval in the first and the second half: a trend shows as a difference."""
    steps = np.diff([0, *cumulative])
    h = len(steps) // 2
    return (float(np.mean(steps[:h])) if h else float("nan"), float(np.mean(steps[h:])) if len(steps) else float("nan"))


def _rss(pid: int) -> float:
    try:
        return psutil.Process(pid).memory_info().rss / 2**20
    except psutil.Error:
        return float("nan")


def _size_mib(path: Path) -> float:
    try:
        return path.stat().st_size / 2**20
    except OSError:
        return 0.0


def soak(config, out_dir: Path, minutes: float, interval_s: float, on_row=None, viewer: str = "rrd",
         on_start=None) -> SoakResult:
    duration = minutes * 60.0
    cfg = dataclasses.replace(config, session=dataclasses.replace(config.session, duration_s=duration))
    sup = Supervisor(cfg, out_dir, viewer=viewer)
    if on_start is not None:
        on_start(sup)  # e.g. Ctrl-C -> sup.request_stop
    result = SoakResult(duration_s=duration)
    stop = threading.Event()

    def sample() -> None:
        t0 = None
        next_at = 0.0
        while not stop.wait(0.2):
            status = sup.status_dict()
            if status["state"] not in ("running", "stopping"):
                continue
            t0 = t0 or time.monotonic()
            now = time.monotonic() - t0
            if now < next_at:
                continue
            next_at += interval_s
            c = status["counters"]
            rss = {name: _rss(pid) for name, pid in status["pid"].items()}
            rrd = sum(_size_mib(p) for p in sup.out_dir.glob("session*.rrd"))
            row = SoakRow(now, rss, c["overruns"], c["lost_ring_blocks"], c["frames_missed"],
                          _size_mib(sup.session_path), rrd, c["samples"])
            result.rows.append(row)
            if on_row is not None:
                on_row(row)

    sampler = threading.Thread(target=sample, daemon=True)
    try:
        sup.start()
        sampler.start()
        sup.watch(None, lambda: None)
    finally:
        stop.set()
        sup.finish()
        if sampler.is_alive():
            sampler.join(5)
    result.fault = sup.fault
    return result
