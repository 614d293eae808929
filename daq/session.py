"""The one session writer (and reader) of the HDF5 session file.

Rows are buffered per group and written in whole chunks (chunk size = append size): flushing
partly filled chunks wastes space and time. Every dataset is created when the file is opened, so
the layout is complete even if a session stops early. Closing writes whatever is still buffered.

Real-time sessions are written in SWMR mode (switched on once every dataset exists) and flushed at
least every `flush_interval_s` (pending rows included), so a crash loses at most that much and the
file still opens (with `open_session`, which falls back to SWMR reading; `recover` makes a copy
that opens normally). Leave real-time files uncompressed: a partly filled compressed chunk that is
flushed is rewritten elsewhere and the file grows several times the data (platform notes).
"""

from __future__ import annotations

import datetime as dt
import time
from pathlib import Path

import h5py
import numpy as np

from .channels import (
    EVENT_DTYPE,
    EVENT_MESSAGE_BYTES,
    FORMAT,
    FORMAT_VERSION,
    GROUPS,
    LEVELS,
    TRUTH_INPUT,
    Column,
)

DEFAULT_CHUNK_ROWS = 8192
# The lowest file-format bound SWMR needs, as both bounds: h5py bundles HDF5 2.0, whose newest
# bound writes enum, bool and compound datatypes that HDF5 1.10-1.14 readers (h5dump, MATLAB,
# HDFView, PyTables) cannot decode.
LIBVER = ("v110", "v110")


def writer_cache(chunk_rows: int) -> dict:
    """HDF5's chunk cache for a file that is only appended to: two chunks per dataset, finished ones
    evicted first. With h5py's default (1 MiB per dataset) a writer that flushes partial chunks held
    as much memory as it had written (`rig soak` showed the logger growing by the file's rate)."""
    return {"rdcc_nbytes": max(1 << 16, 2 * 8 * chunk_rows), "rdcc_w0": 1.0}


class _GroupBuffer:
    """Appendable 1-D datasets of one group, filled in whole chunks."""

    def __init__(self, group: h5py.Group, columns: tuple[Column, ...], chunk_rows: int,
                 compression: str | None):
        self.columns = {c.name: c for c in columns}
        self.chunk_rows = chunk_rows
        self.datasets = {}
        # deflate is in every HDF5 build (lzf is h5py's own: h5dump and MATLAB cannot read it);
        # level 1 with shuffle keeps most of the gain at a fraction of the default level's cost
        filters = {"compression": "gzip", "compression_opts": 1, "shuffle": True} if compression else {}
        for c in columns:
            ds = group.create_dataset(c.name, shape=(0,), maxshape=(None,), dtype=c.dtype,
                                      chunks=(chunk_rows,), **filters)
            ds.attrs["unit"] = c.unit
            ds.attrs["description"] = c.description
            self.datasets[c.name] = ds
        self.pending: dict[str, list[np.ndarray]] = {name: [] for name in self.columns}
        self.pending_rows = 0
        self.rows = 0

    def append(self, values: dict[str, np.ndarray]) -> None:
        unknown = set(values) - set(self.columns)
        missing = set(self.columns) - set(values)
        if unknown or missing:
            raise ValueError(f"columns do not match the contract: unknown {sorted(unknown)}, "
                             f"missing {sorted(missing)}")
        lengths = {len(np.atleast_1d(v)) for v in values.values()}
        if len(lengths) != 1:
            raise ValueError(f"columns of one append must have one length, got {sorted(lengths)}")
        for name, v in values.items():
            self.pending[name].append(np.atleast_1d(np.asarray(v)))
        self.pending_rows += lengths.pop()
        if self.pending_rows >= self.chunk_rows:
            self._write(whole_chunks_only=True)

    def _write(self, whole_chunks_only: bool) -> None:
        n = self.pending_rows
        if whole_chunks_only:
            n -= n % self.chunk_rows
        if n == 0:
            return
        for name, parts in self.pending.items():
            block = np.concatenate(parts) if len(parts) > 1 else parts[0]
            ds = self.datasets[name]
            ds.resize((self.rows + n,))
            ds[self.rows:self.rows + n] = block[:n]
            self.pending[name] = [block[n:]] if n < len(block) else []
        self.rows += n
        self.pending_rows -= n

    def flush(self) -> None:
        self._write(whole_chunks_only=False)


class SessionWriter:
    """Writes one session file per the contract; use as a context manager.

    `truth_states` are the plant states recorded under /truth beside the input's frequency and
    amplitude (empty for a session on the real rig, which has no /truth group).
    """

    def __init__(self, path: str | Path, *, mode: str, backend: str, sample_rate_hz: float,
                 config_toml: str, software_version: str,
                 truth_states: tuple[Column, ...] | None = None,
                 chunk_rows: int = DEFAULT_CHUNK_ROWS, compression: str | None = None,
                 flush_interval_s: float = 1.0, extra_attrs: dict | None = None):
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
        if backend not in ("mock", "rig"):
            raise ValueError(f"backend must be 'mock' or 'rig', got {backend!r}")
        if compression not in (None, "gzip"):
            raise ValueError(f"compression must be None or 'gzip' (readable by every HDF5 tool), got {compression!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.file = h5py.File(self.path, "w", libver=LIBVER, **writer_cache(chunk_rows))
        a = self.file.attrs
        a["format"] = FORMAT
        a["format_version"] = FORMAT_VERSION
        a["created"] = dt.datetime.now(dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
        a["software_version"] = software_version
        a["mode"] = mode
        a["backend"] = backend
        a["sample_rate_hz"] = float(sample_rate_hz)
        a["config_toml"] = config_toml
        for key, value in (extra_attrs or {}).items():  # e.g. the Rerun recording id of the session
            a[key] = value
        self.groups: dict[str, _GroupBuffer] = {}
        for name, columns in GROUPS.items():
            self.groups[name] = _GroupBuffer(self.file.create_group(name), columns, chunk_rows, compression)
        if truth_states is not None:
            self.groups["truth"] = _GroupBuffer(self.file.create_group("truth"),
                                                TRUTH_INPUT + tuple(truth_states), chunk_rows, compression)
        self._events = self.file.create_dataset("events", shape=(0,), maxshape=(None,),
                                                dtype=EVENT_DTYPE, chunks=(256,))
        self._events.attrs["description"] = "alarms, state changes and faults"
        self.closed = False
        self.mode = mode
        self.flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        if mode == "realtime":
            self.file.swmr_mode = True  # every dataset exists: readers may follow from now on

    def append(self, group: str, **columns: np.ndarray) -> None:
        """Append rows to a group; every column of the group's contract must be given."""
        if group not in self.groups:
            raise ValueError(f"no group {group!r} in this session (have {sorted(self.groups)})")
        self.groups[group].append(columns)

    def event(self, time_s: float, level: str, source: str, message: str) -> None:
        if level not in LEVELS:
            raise ValueError(f"event level must be one of {LEVELS}, got {level!r}")
        n = self._events.shape[0]
        self._events.resize((n + 1,))
        self._events[n] = (time_s, level.encode(), source.encode()[:24],
                           message.encode()[:EVENT_MESSAGE_BYTES])

    def flush(self) -> None:
        """Write every pending row and make it durable."""
        for buffer in self.groups.values():
            buffer.flush()
        self.file.flush()
        self._last_flush = time.monotonic()

    def flush_if_due(self, now: float | None = None) -> bool:
        """Flush when `flush_interval_s` has passed since the last flush (call it often)."""
        now = time.monotonic() if now is None else now
        if now - self._last_flush >= self.flush_interval_s:
            self.flush()
            return True
        return False

    def rows(self, group: str) -> int:
        g = self.groups[group]
        return g.rows + g.pending_rows

    def close(self) -> None:
        """Write what is buffered and close the file."""
        if self.closed:
            return
        try:
            self.flush()
        finally:  # a failed last write (disk full) still closes the file on what was flushed before
            self.closed = True
            self.file.close()

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and not self.closed:
            # keep what was recorded and say why it ends here
            self.event(self._last_time(), "error", "session", f"aborted: {exc_type.__name__}: {exc}")
        self.close()

    def _last_time(self) -> float:
        g = self.groups["signals"]
        parts = g.pending["time"]
        if parts and len(parts[-1]):
            return float(parts[-1][-1])
        return float(g.datasets["time"][-1]) if g.rows else 0.0


def open_session(path: str | Path, require_format: bool = True, cache_bytes: int | None = None) -> h5py.File:
    """Open a session for reading; a file left open by a crashed SWMR writer opens in SWMR mode.
    With require_format=False any HDF5 file is accepted (tools that need only a few datasets).
    cache_bytes: the chunk cache of each dataset (h5py's default, 8 MB here, times 30 datasets is
    240 MB for a reader that passes through once)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such session file")
    cache = {} if cache_bytes is None else {"rdcc_nbytes": int(cache_bytes)}
    try:
        f = h5py.File(path, "r", **cache)
    except OSError:
        try:
            f = h5py.File(path, "r", libver=LIBVER, swmr=True, **cache)
        except OSError as exc:
            raise OSError(f"{path}: not a readable HDF5 session file ({exc})") from None
    if require_format and f.attrs.get("format") != FORMAT:
        f.close()
        raise ValueError(f"{path}: not a rig session file (format attribute is missing or not {FORMAT!r})")
    return f


def read_group(f: h5py.File, group: str) -> dict[str, np.ndarray]:
    """All columns of one group as arrays (enum columns as their integer codes)."""
    if group not in f:
        raise KeyError(f"{f.filename}: the session has no /{group} group")
    return {name: ds[()] for name, ds in f[group].items()}


def recover(source: str | Path, destination: str | Path) -> dict[str, int]:
    """Copy a session (also one left open by a crashed SWMR writer) into a file that opens
    normally; returns the rows of each copied dataset."""
    source = Path(source)
    destination = Path(destination)
    if destination.resolve() == source.resolve():
        raise ValueError("recover writes a copy: give another output path")
    rows: dict[str, int] = {}
    with open_session(source) as src, h5py.File(destination, "w", libver=LIBVER) as dst:
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        dst.attrs["recovered_from"] = str(source)

        def copy(name, obj):
            if isinstance(obj, h5py.Dataset):
                src.copy(obj, dst, name=name)
                rows[name] = obj.shape[0] if obj.shape else 1
            elif isinstance(obj, h5py.Group) and name not in dst:
                dst.create_group(name)

        src.visititems(copy)
    return rows
