"""The Rerun dashboard: one entity per quantity, the blueprint declared beside the logging.

Used the same way live (the viewer role, fed from the rings) and in replay (from a session file),
so both give the same entities and the same layout. Everything is sent in columns
(`send_columns`), a batch per call.

A live viewer (gRPC) gets each batch as it comes. The .rrd file gets its own stream of the same
recording, which gathers `FILE_BATCH_S` of sample time per entity into one chunk: `send_columns`
bypasses the SDK's batcher, so batch by batch a 10-minute file held ~200,000 chunks, slow to open
and to optimise (36 s; gathered, ~4,000 chunks and about a second). A viewer killed outright loses
at most that span of its file; the session file has everything, and `rig replay` rebuilds the
recording from it.
"""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

TIMELINE = "time"
SIGNALS = ("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input")
# the live gain curve: bins of input frequency, log-spaced over the sweep's range
GAIN_BINS_HZ = np.geomspace(0.5, 20.0, 41)
GAIN_OUTPUT = "defl_tyre"

FILE_BATCH_S = 2.0  # sample time per chunk of the .rrd file (what a viewer killed outright loses)
FILE_CHUNK_ROWS = 1 << 17  # ...or this many rows (2 MiB of time and value), Rerun's own chunk target

COLORS = {"estimate": (214, 39, 40), "truth": (90, 90, 90), "gate": (255, 127, 14), "damping": (31, 119, 180)}


def blueprint(window_s: float = 20.0) -> rrb.Blueprint:
    """The operator's dashboard; time views scroll over the last `window_s` seconds."""
    scroll = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-window_s),
                                  end=rrb.TimeRangeBoundary.cursor_relative())

    def ts(name, contents):
        return rrb.TimeSeriesView(name=name, origin="/", contents=contents, time_ranges=scroll)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                ts("input frequency: estimate and truth (Hz)", ["/estimate/frequency_hz", "/truth/frequency_hz"]),
                ts("amplitude of a_wheel and the gate (m/s²)", ["/estimate/amplitude", "/estimate/amplitude_gate"]),
                ts("damping command (0 min .. 1 max)", ["/control/damping"]),
                ts("loop latency (s) and overruns", ["/timing/**"]),
            ),
            rrb.Vertical(
                ts("accelerations (m/s²)", ["/signals/a_body", "/signals/a_wheel"]),
                ts("deflections and input (m)", ["/signals/defl_susp", "/signals/defl_tyre", "/signals/x_input"]),
                rrb.BarChartView(name="gain of tyre deflection per input-frequency bin (live fig. 8)",
                                 origin="/gain"),
                rrb.TextLogView(name="events", origin="/events"),
            ),
        ),
        collapse_panels=True,
    )


class GainAccumulator:
    """Gain of one output over x_input per bin of estimated frequency, as the sweep runs:
    RMS(output) / RMS(input) over every sample that fell in the bin (mean-removed)."""

    def __init__(self, bins_hz: np.ndarray = GAIN_BINS_HZ):
        self.bins = bins_hz
        n = len(bins_hz) - 1
        self.sum_out = np.zeros(n)
        self.sum_in = np.zeros(n)
        self.count = np.zeros(n)

    def add(self, frequency_hz: np.ndarray, output: np.ndarray, x_input: np.ndarray) -> None:
        ok = np.isfinite(frequency_hz)
        idx = np.searchsorted(self.bins, frequency_hz[ok]) - 1
        inside = (idx >= 0) & (idx < len(self.count))
        idx = idx[inside]
        np.add.at(self.sum_out, idx, output[ok][inside] ** 2)
        np.add.at(self.sum_in, idx, x_input[ok][inside] ** 2)
        np.add.at(self.count, idx, 1)

    def gains(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.sqrt(self.sum_out / self.sum_in)
        return np.where((self.count > 50) & np.isfinite(g), g, 0.0)

    def centres_hz(self) -> np.ndarray:
        return np.sqrt(self.bins[:-1] * self.bins[1:])


class _Output:
    """One recording stream of the dashboard and how it batches columns: with `batch_s` 0 each
    batch is sent as it comes, otherwise gathered per entity over `batch_s` of sample time."""

    def __init__(self, rec: rr.RecordingStream, batch_s: float):
        self.rec = rec
        self.batch_s = batch_s
        self.pending: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.pending_rows: dict[str, int] = {}

    def columns(self, path: str, t: np.ndarray, values: np.ndarray) -> None:
        if len(t) == 0:
            return
        if self.batch_s <= 0:
            self._send(path, t, values)
            return
        parts = self.pending.setdefault(path, [])
        parts.append((np.array(t, dtype=np.float64), np.array(values, dtype=np.float64)))
        self.pending_rows[path] = self.pending_rows.get(path, 0) + len(t)
        if t[-1] - parts[0][0][0] >= self.batch_s or self.pending_rows[path] >= FILE_CHUNK_ROWS:
            self._send_pending(path)

    def _send_pending(self, path: str) -> None:
        parts = self.pending.pop(path)
        self.pending_rows.pop(path)
        self._send(path, np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))

    def _send(self, path: str, t: np.ndarray, values: np.ndarray) -> None:
        self.rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                              columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))

    def close(self) -> None:
        for path in list(self.pending):
            self._send_pending(path)
        self.rec.flush()
        self.rec.disconnect()


def _stream(recording_id: str, sink, batcher: rr.ChunkBatcherConfig | None = None) -> rr.RecordingStream:
    """One application id for the project, one recording id per session (shared by every process
    and stream, so Rerun shows them as one recording)."""
    rec = rr.RecordingStream("rig-session", recording_id=recording_id, batcher_config=batcher)
    rec.set_sinks(sink)
    return rec


class DashboardLogger:
    """Logs session data under the dashboard's entity paths: to an .rrd file, to a viewer's gRPC
    proxy, or both. Call `close()` at the end: it writes what the file's stream still gathers."""

    def __init__(self, recording_id: str, amplitude_gate: float, rrd_path: str | None = None,
                 grpc_url: str | None = None, file_batch_s: float = FILE_BATCH_S):
        self.outputs: list[_Output] = []
        if grpc_url is not None:
            self.outputs.append(_Output(_stream(recording_id, rr.GrpcSink(grpc_url)), 0.0))
        if rrd_path is not None:
            # rows logged one by one (events, the gain chart once a second) gathered the same way
            # (file_batch_s 0: every batch its own chunk, as a live viewer gets them)
            batcher = (rr.ChunkBatcherConfig(flush_tick=dt.timedelta(seconds=file_batch_s), flush_num_bytes=2 << 20)
                       if file_batch_s > 0 else None)
            self.outputs.append(_Output(_stream(recording_id, rr.FileSink(rrd_path), batcher), file_batch_s))
        self.gate = amplitude_gate
        self.gain = GainAccumulator()
        self.pending_f: np.ndarray | None = None
        names = {"/estimate/frequency_hz": ("estimate", COLORS["estimate"]),
                 "/truth/frequency_hz": ("truth", COLORS["truth"]),
                 "/estimate/amplitude": ("amplitude", COLORS["estimate"]),
                 "/estimate/amplitude_gate": ("gate", COLORS["gate"]),
                 "/control/damping": ("damping", COLORS["damping"])}
        for path, (name, color) in names.items():
            self._log(path, rr.SeriesLines(names=[name], colors=[color]), static=True)
        for name in SIGNALS:
            self._log(f"/signals/{name}", rr.SeriesLines(names=[name]), static=True)
        for out in self.outputs:
            out.rec.send_blueprint(blueprint())

    def _log(self, path: str, entity, static: bool = False, t: float | None = None) -> None:
        for out in self.outputs:
            if t is not None:
                out.rec.set_time(TIMELINE, duration=t)
            out.rec.log(path, entity, static=static)

    def _columns(self, path: str, t: np.ndarray, values: np.ndarray) -> None:
        for out in self.outputs:
            out.columns(path, t, values)

    def signals(self, t: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        for name in SIGNALS:
            self._columns(f"/signals/{name}", t, columns[name])
        if self.pending_f is not None and len(self.pending_f) == len(t):
            self.gain.add(self.pending_f, columns[GAIN_OUTPUT], columns["x_input"])
            self.pending_f = None

    def estimates(self, t: np.ndarray, frequency_hz: np.ndarray, amplitude: np.ndarray, valid: np.ndarray) -> None:
        f = np.where(valid, frequency_hz, np.nan)
        self._columns("/estimate/frequency_hz", t, f)
        self._columns("/estimate/amplitude", t, amplitude)
        self._columns("/estimate/amplitude_gate", t, np.full(len(t), self.gate))
        self.pending_f = f

    def control(self, t: np.ndarray, damping: np.ndarray) -> None:
        self._columns("/control/damping", t, damping)

    def timing(self, t: np.ndarray, latency_s: np.ndarray, overrun: np.ndarray) -> None:
        self._columns("/timing/latency_s", t, latency_s)
        self._columns("/timing/overrun", t, overrun.astype(np.float64))

    def truth(self, t: np.ndarray, frequency_hz: np.ndarray, amplitude_m: np.ndarray) -> None:
        self._columns("/truth/frequency_hz", t, frequency_hz)
        self._columns("/truth/amplitude_m", t, amplitude_m)

    def event(self, t: float, level: str, source: str, message: str) -> None:
        self._log("/events", rr.TextLog(f"[{source}] {message}", level=level.upper()),
                  t=t if math.isfinite(t) else None)

    def publish_gain(self, t: float) -> None:
        self._log("/gain/defl_tyre", rr.BarChart(self.gain.gains(), abscissa=self.gain.centres_hz()), t=t)

    def close(self) -> None:
        for out in self.outputs:
            out.close()
