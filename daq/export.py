"""A session file in the formats labs already open: MF4 (asammdf), Parquet (pyarrow) and CSV.

Each group of the session (signals, estimates, control, timing, truth) has its own time base, so
each becomes one MF4 channel group with its own master channel, or one Parquet / CSV file
(`PREFIX.signals.parquet`, ...). Units and descriptions go with every column: MF4 channel units and
comments, Parquet field metadata, CSV headers `name [unit]`. The configuration, the session's
attributes go along (MF4 attachment and header comment, Parquet schema metadata) and so do the
events (an MF4 attachment, `PREFIX.events.csv` beside the CSV files; Parquet has no place for them:
they stay in the session file). Rows are read and written CHUNK_ROWS at a time, so memory stays
flat for any length of session. Enumerations (criterion, mode) stay integer codes with their names:
an MF4 value-to-text conversion, the names in the Parquet field metadata (CSV: the codes only).
A group whose columns hold different numbers of rows (a recovered or damaged file) is exported to
the shortest, and said so. Existing files are not overwritten unless asked (`overwrite=True`).
"""

from __future__ import annotations

import csv
import datetime as dt
import json
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from .channels import CRITERIA, MODES
from .session import open_session

FORMATS = ("mf4", "parquet", "csv")
GROUP_ORDER = ("signals", "estimates", "control", "timing", "truth")
CHUNK_ROWS = 1 << 16  # 65 536 rows a chunk: 0.5 MB a float column
CSV_CHUNK_ROWS = 1 << 13  # numpy's text columns take 128 bytes a value
READ_CACHE_BYTES = 1 << 18  # each dataset is read once, front to back: a chunk's worth of cache
ENUM_NAMES = {"criterion": CRITERIA, "mode": MODES}
SESSION_ATTRS = ("format", "format_version", "created", "software_version", "mode", "backend", "sample_rate_hz")


class _Group:
    """One tabular group: its datasets by column name, time first (/truth has one value per sample
    of /signals and takes its time from there), and the rows every column holds."""

    def __init__(self, f: h5py.File, name: str):
        g = f[name]
        time = g["time"] if "time" in g else f["signals/time"]
        self.name = name
        self.datasets = {"time": time}
        self.datasets.update({c: g[c] for c in g if c != "time" and g[c].ndim == 1})
        self.columns = list(self.datasets)
        lengths = {c: ds.shape[0] for c, ds in self.datasets.items()}
        self.rows = min(lengths.values())
        longer = {c: n for c, n in lengths.items() if n > self.rows}
        self.warning = (f"/{name}: exported to its shortest column ({self.rows} rows); longer: "
                        + ", ".join(f"{c} ({n})" for c, n in longer.items())) if longer else ""

    def __getitem__(self, column: str) -> h5py.Dataset:
        return self.datasets[column]


def _groups(f: h5py.File) -> list[_Group]:
    """The session's tabular groups that hold rows, in GROUP_ORDER."""
    out = []
    for name in GROUP_ORDER:
        if name in f and ("time" in f[name] or (name == "truth" and "signals/time" in f)):
            group = _Group(f, name)
            if group.rows:
                out.append(group)
    return out


def _unit(ds: h5py.Dataset) -> str:
    u = ds.attrs.get("unit", "")
    return u.decode() if isinstance(u, bytes) else str(u)


def _description(name: str, ds: h5py.Dataset) -> str:
    d = ds.attrs.get("description", "")
    d = d.decode() if isinstance(d, bytes) else str(d)
    if name in ENUM_NAMES:
        d += " (" + ", ".join(f"{i} = {n}" for i, n in enumerate(ENUM_NAMES[name])) + ")"
    return d


def _column(ds: h5py.Dataset, start: int, stop: int) -> np.ndarray:
    """Rows of one column as a plain numpy array (enums as their integer codes, booleans as uint8)."""
    a = ds[start:stop]
    if a.dtype == np.bool_:
        return a.astype(np.uint8)
    # h5py's enum dtype carries its names as metadata, which asammdf and pyarrow do not expect
    return a.view(np.dtype(a.dtype.str)) if a.dtype.metadata else a


def _attrs(f: h5py.File) -> dict[str, str]:
    out = {}
    for key in SESSION_ATTRS:
        if key in f.attrs:
            v = f.attrs[key]
            out[key] = v.decode() if isinstance(v, bytes) else str(v)
    return out


def _events(f: h5py.File) -> list[tuple[float, str, str, str]]:
    if "events" not in f:
        return []
    rows = []
    for e in f["events"][()]:
        def text(v):
            return v.decode(errors="replace") if isinstance(v, bytes) else str(v)
        rows.append((float(e["time"]), text(e["level"]), text(e["source"]), text(e["message"])))
    return rows


def output_path(session: Path, fmt: str, out: str | Path | None = None) -> Path:
    """MF4: a file (default SESSION.mf4); Parquet and CSV: the prefix of one file per group (default
    SESSION: SESSION.signals.csv, ...). An existing directory (or a path ending in /) means: in it,
    named after the session."""
    if out is None:
        base = session.with_suffix("")
    else:
        text = str(out)
        base = Path(out)
        if base.is_dir() or text.endswith(("/", "\\")):
            base = base / session.stem
        elif fmt == "mf4" and base.suffix.lower() in (".mf4", ".mdf"):
            return base
        elif fmt != "mf4":
            return base
    return base.with_name(base.name + ".mf4") if fmt == "mf4" else base


def part_path(prefix: Path, part: str, ext: str) -> Path:
    """Parquet and CSV: PREFIX.PART.EXT, one file per group (and the CSV's events)."""
    return prefix.parent / f"{prefix.name}.{part}.{ext}"


def planned_files(groups: list[_Group], fmt: str, out: Path) -> list[Path]:
    if fmt == "mf4":
        return [out]
    files = [part_path(out, g.name, fmt) for g in groups]
    return files + ([part_path(out, "events", "csv")] if fmt == "csv" else [])


def export(session: str | Path, fmt: str, out: str | Path | None = None,
           progress: Callable[[int, int], None] | None = None, overwrite: bool = False,
           warn: Callable[[str], None] | None = None) -> list[Path]:
    """Write the session in `fmt`; returns the files written. `progress(rows_done, rows_total)`;
    `warn(message)` hears of what was not exported whole."""
    session = Path(session)
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    out = output_path(session, fmt, out)
    with open_session(session, cache_bytes=READ_CACHE_BYTES) as f:
        groups = _groups(f)
        if not groups:
            raise ValueError(f"{session}: the session holds no rows to export")
        existing = [p for p in planned_files(groups, fmt, out) if p.exists()]
        if existing and not overwrite:
            more = f" (and {len(existing) - 1} more of the files to write)" if len(existing) > 1 else ""
            raise FileExistsError(f"{existing[0]} exists{more}; --force overwrites")
        for g in groups:
            if g.warning and warn is not None:
                warn(g.warning)
        total = sum(g.rows * len(g.columns) for g in groups)
        done = [0]

        def advance(n):
            done[0] += n
            if progress is not None:
                progress(done[0], total)

        writer = {"mf4": _write_mf4, "parquet": _write_parquet, "csv": _write_csv}[fmt]
        return writer(f, groups, out, advance)


def _chunks(rows: int, size: int = 0):
    size = size or CHUNK_ROWS
    for start in range(0, rows, size):
        yield start, min(start + size, rows)


# --- MF4 -----------------------------------------------------------------------------------------

def _write_mf4(f: h5py.File, groups, out: Path, advance) -> list[Path]:
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    created = f.attrs.get("created")
    if created is not None:
        text = created.decode() if isinstance(created, bytes) else str(created)
        mdf.header.start_time = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    attrs = _attrs(f)
    mdf.header.comment = ("<HDcomment><TX>rig session " + json.dumps(attrs) + "</TX></HDcomment>")
    config = f.attrs.get("config_toml", "")
    config = config.decode() if isinstance(config, bytes) else str(config)
    mdf.attach(config.encode(), file_name="config.toml", comment="the session's configuration",
               mime="text/plain")
    events = _events(f)
    mdf.attach(_events_csv_text(events).encode(), file_name="events.csv",
               comment="the session's events (time s, level, source, message)", mime="text/csv")
    for g in groups:
        name, columns, rows = g.name, g.columns, g.rows
        index = None
        for start, stop in _chunks(rows):
            t = g["time"][start:stop].astype(np.float64)
            data = [_column(g[c], start, stop) for c in columns[1:]]
            if index is None:
                signals = []
                for c, a in zip(columns[1:], data, strict=True):
                    conversion = None
                    if c in ENUM_NAMES:
                        conversion = {}
                        for i, label in enumerate(ENUM_NAMES[c]):
                            conversion[f"val_{i}"] = i
                            conversion[f"text_{i}"] = label
                    signals.append(Signal(a, t, unit=_unit(g[c]), name=f"{name}.{c}",
                                          comment=_description(c, g[c]), conversion=conversion))
                mdf.append(signals, acq_name=name, comment=f"/{name} of the session")
                index = len(mdf.groups) - 1
            else:
                mdf.extend(index, [(t, None)] + [(a, None) for a in data])
            advance((stop - start) * len(columns))
    out.parent.mkdir(parents=True, exist_ok=True)
    # compression 2 (transposed deflate): 2-4 x smaller, read by every MDF 4.1 tool
    mdf.save(out, overwrite=True, compression=2)
    mdf.close()
    return [out]


# --- Parquet -------------------------------------------------------------------------------------

def _write_parquet(f: h5py.File, groups, prefix: Path, advance) -> list[Path]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    written = []
    meta = {"rig.session": json.dumps(_attrs(f))}
    config = f.attrs.get("config_toml", "")
    meta["rig.config_toml"] = config.decode() if isinstance(config, bytes) else str(config)
    for g in groups:
        name, columns, rows = g.name, g.columns, g.rows
        fields = []
        for c in columns:
            m = {"unit": _unit(g[c]), "description": _description(c, g[c])}
            if c in ENUM_NAMES:
                m["names"] = json.dumps(list(ENUM_NAMES[c]))
            fields.append(pa.field(c, pa.from_numpy_dtype(_column(g[c], 0, 1).dtype), metadata=m))
        schema = pa.schema(fields, metadata=meta)
        path = part_path(prefix, name, "parquet")
        path.parent.mkdir(parents=True, exist_ok=True)
        with pq.ParquetWriter(path, schema) as writer:
            for start, stop in _chunks(rows):
                arrays = [pa.array(_column(g[c], start, stop)) for c in columns]
                writer.write_table(pa.Table.from_arrays(arrays, schema=schema))
                advance((stop - start) * len(columns))
        written.append(path)
    return written


# --- CSV -----------------------------------------------------------------------------------------

def _events_csv_text(events) -> str:
    lines = ["time [s],level,source,message"]
    for t, level, source, message in events:
        quoted = '"' + message.replace('"', '""') + '"'
        lines.append(f"{t!r},{level},{source},{quoted}")
    return "\n".join(lines) + "\n"


def _write_csv(f: h5py.File, groups, prefix: Path, advance) -> list[Path]:
    written = []
    for g in groups:
        name, columns, rows = g.name, g.columns, g.rows
        path = part_path(prefix, name, "csv")
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([f"{c} [{_unit(g[c])}]" if _unit(g[c]) else c for c in columns])
            for start, stop in _chunks(rows, CSV_CHUNK_ROWS):
                data = [_column(g[c], start, stop) for c in columns]
                # numpy's str of a float64 is its shortest repr, which reads back exactly
                text = [a.astype(str) for a in data]
                w.writerows(zip(*text, strict=True))
                advance((stop - start) * len(columns))
        written.append(path)
    path = part_path(prefix, "events", "csv")
    path.write_text(_events_csv_text(_events(f)))
    written.append(path)
    return written
