"""Compacting a finished .rrd recording with the Rerun SDK's own `rerun rrd optimize`.

The dashboard's file stream already writes chunks of a few seconds (viewer.dashboard), so the
optimiser has little left to merge and costs about a second for a 10-minute session; a recording
already within COMPACT_ENOUGH of the SDK's lower bound (`rig replay`'s) is left as it is. The
optimiser writes a new file beside the recording, which replaces it only when it succeeded: an
interrupted or failed optimisation leaves the recording as it was.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

OPTIMIZE_TIMEOUT_S = 60.0
COMPACT_ENOUGH = 2.0  # a recording within this factor of its lower bound of chunks is left as it is


@dataclass(frozen=True)
class Optimized:
    """What became of a recording. Chunks are counted as `rerun rrd stats` counts them ("effective")
    beside its lower bound for the same data."""

    path: Path
    seconds: float  # the whole check and optimisation
    bytes_before: int
    bytes_after: int
    chunks_before: int | None = None
    chunks_after: int | None = None
    lower_bound: int | None = None
    optimized: bool = False  # False: already compact enough (or an error)
    error: str | None = None  # the recording is unchanged when this is set

    def describe(self) -> str:
        if self.error is not None:
            return f"{self.path.name}: left as recorded ({self.error})"
        done = "optimised" if self.optimized else "already compact"
        chunks = (f"{self.chunks_after:,} chunks ({self.chunks_after / self.lower_bound:.1f} x the lower bound), "
                  if self.chunks_after is not None and self.lower_bound else "")
        return f"{self.path.name}: {done}, {chunks}{self.bytes_after / 2**20:.1f} MiB, {self.seconds:.1f} s"


def optimize_rrd(path: str | Path, timeout_s: float = OPTIMIZE_TIMEOUT_S) -> Optimized:
    """Compact `path` in place unless it is compact already; never raises for a failed optimisation
    (the result says why), and leaves no partial file behind, interrupted or not."""
    path = Path(path)
    t0 = time.monotonic()
    before = path.stat().st_size
    try:
        chunks, bound = chunk_stats(path, timeout_s)
    except (OSError, ValueError, subprocess.SubprocessError):
        # no chunk index: a viewer killed before it closed its file; the optimiser still reads it
        chunks, bound = None, None
    if chunks is not None and chunks <= COMPACT_ENOUGH * bound:
        return Optimized(path, time.monotonic() - t0, before, before, chunks, chunks, bound)
    tmp = path.with_name(path.name + ".optimizing")
    try:
        proc = _rerun_cli(["rrd", "optimize", str(path), "-o", str(tmp)], timeout_s, check=False)
        if proc.returncode != 0 or not tmp.exists():
            last = (proc.stderr.strip().splitlines() or ["no output"])[-1][-200:]
            return Optimized(path, time.monotonic() - t0, before, before, chunks, chunks, bound,
                             error=f"rrd optimize failed: {last}")
        os.replace(tmp, path)
    except (OSError, subprocess.TimeoutExpired) as exc:
        why = f"timed out after {timeout_s:g} s" if isinstance(exc, subprocess.TimeoutExpired) else str(exc)
        return Optimized(path, time.monotonic() - t0, before, before, chunks, chunks, bound,
                         error=f"rrd optimize {why}")
    finally:  # Ctrl-C included
        tmp.unlink(missing_ok=True)
    try:
        after, bound_after = chunk_stats(path, timeout_s)
    except (OSError, ValueError, subprocess.SubprocessError):
        after, bound_after = None, None  # optimised, but the SDK's count was not had
    return Optimized(path, time.monotonic() - t0, before, path.stat().st_size, chunks, after, bound_after, True)


def chunk_stats(path: str | Path, timeout_s: float = 60.0) -> tuple[int, int]:
    """(effective chunks, theoretical lower bound) of a recording, as the SDK's own `rerun rrd stats`
    judges them (its bound: 2 MiB chunks)."""
    out = _rerun_cli(["rrd", "stats", str(path)], timeout_s, check=True).stdout

    def number(label: str) -> int:
        m = re.search(label + r":\s*([\d\s\u202f]+?) chunks", out)
        if m is None:
            raise ValueError(f"rerun rrd stats did not report '{label}' for {path}")
        return int(re.sub(r"\D", "", m.group(1)))

    return number("effective"), number("theoretical lower bound")


def _rerun_cli(args: list[str], timeout_s: float, check: bool) -> subprocess.CompletedProcess:
    """The SDK's CLI, with analytics off and a home of its own: even so it writes an analytics
    configuration under $HOME, and a session writes nothing outside its directory."""
    with tempfile.TemporaryDirectory(prefix="rig-rerun-cli-") as home:
        env = {**os.environ, "RERUN_ANALYTICS": "0", "HOME": home, "XDG_CONFIG_HOME": home, "XDG_DATA_HOME": home,
               "XDG_CACHE_HOME": home}
        return subprocess.run([sys.executable, "-m", "rerun_cli", *args], capture_output=True, text=True,
                              timeout=timeout_s, check=check, env=env)
