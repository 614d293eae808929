"""Compacting a finished .rrd recording with the Rerun SDK's own `rerun rrd optimize`.

The dashboard's file stream already writes large chunks (viewer.dashboard), so the optimiser has
little left to merge and costs about a second for a 10-minute session. It writes a new file beside
the recording and replaces it only when it succeeded: an interrupted or failed optimisation leaves
the recording as it was.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

OPTIMIZE_TIMEOUT_S = 60.0
# "merge/compaction finished. Chunk count 5 686 -> 26" (thousands grouped by a space of some kind)
_CHUNK_COUNT = re.compile(r"Chunk count ([\d\s\u202f]+?) -> ([\d\s\u202f]+?)[ (]")


@dataclass(frozen=True)
class Optimized:
    path: Path
    seconds: float
    bytes_before: int
    bytes_after: int
    chunks_before: int | None = None  # as the optimiser reports them (None if it did not say)
    chunks_after: int | None = None
    error: str | None = None  # the recording is unchanged when this is set

    def describe(self) -> str:
        if self.error is not None:
            return f"{self.path.name}: left as recorded ({self.error})"
        chunks = (f"{self.chunks_before:,} -> {self.chunks_after:,} chunks, " if self.chunks_before is not None
                  and self.chunks_after is not None else "")
        return (f"{self.path.name}: {chunks}{self.bytes_before / 2**20:.1f} -> {self.bytes_after / 2**20:.1f} MiB "
                f"in {self.seconds:.1f} s")


def _count(text: str) -> int:
    return int(re.sub(r"\D", "", text))


def optimize_rrd(path: str | Path, timeout_s: float = OPTIMIZE_TIMEOUT_S) -> Optimized:
    """Compact `path` in place; never raises for a failed optimisation (the result says why)."""
    path = Path(path)
    before = path.stat().st_size
    tmp = path.with_name(path.name + ".optimizing")
    cmd = [sys.executable, "-m", "rerun_cli", "rrd", "optimize", str(path), "-o", str(tmp)]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                              env={**os.environ, "RUST_LOG": "info"})
    except (OSError, subprocess.TimeoutExpired) as exc:
        tmp.unlink(missing_ok=True)
        why = f"timed out after {timeout_s:g} s" if isinstance(exc, subprocess.TimeoutExpired) else str(exc)
        return Optimized(path, time.monotonic() - t0, before, before, error=f"rrd optimize {why}")
    seconds = time.monotonic() - t0
    if proc.returncode != 0 or not tmp.exists():
        tmp.unlink(missing_ok=True)
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return Optimized(path, seconds, before, before, error=f"rrd optimize failed: {last[-200:]}")
    os.replace(tmp, path)
    match = _CHUNK_COUNT.search(proc.stderr)
    counts = (_count(match.group(1)), _count(match.group(2))) if match else (None, None)
    return Optimized(path, seconds, before, path.stat().st_size, *counts)


def chunk_stats(path: str | Path, timeout_s: float = 60.0) -> tuple[int, int]:
    """(effective chunks, theoretical lower bound) of a recording, as the SDK's own `rerun rrd stats`
    judges them (its bound: 2 MiB chunks)."""
    out = subprocess.run([sys.executable, "-m", "rerun_cli", "rrd", "stats", str(path)], capture_output=True,
                         text=True, timeout=timeout_s, check=True).stdout

    def number(label: str) -> int:
        m = re.search(label + r":\s*([\d\s\u202f]+?) chunks", out)
        if m is None:
            raise ValueError(f"rerun rrd stats did not report '{label}' for {path}")
        return _count(m.group(1))

    return number("effective"), number("theoretical lower bound")
