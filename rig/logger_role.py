"""The logger role: consumes the real-time process's rings (and the emulator's truth) into the session
file, in SWMR mode, flushed twice a second. A slow disk makes it lose ring blocks (counted in the
status and in /events), never delays a command."""

from __future__ import annotations

import contextlib
import gc
import io
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from daq.channels import TRUTH_STATES
from daq.parent import ParentWatch, leave_interrupts_to_the_supervisor
from daq.queues import drain
from daq.ring import RingConsumer
from daq.session import SessionWriter

from . import rt_shared as rs
from .lockstep import software_version
from .rt_safety import SIGNAL_NAMES

ORPHAN_TIMEOUT_S = 90.0  # the longest taper and then some
# at the end, the last plant states are waited for this long: the emulator publishes them a block of
# 100 rows (0.1 s at 1 kHz) at a time and runs until the logger has ended; a session's last rows,
# after the last full block, were left out of the truth group when the logger ended first
TRUTH_WAIT_S = 0.5
FLUSH_INTERVAL_S = 0.5  # a crash of any role loses at most this much of the file (plus a loop)


@dataclass(frozen=True)
class LoggerContext:
    """Everything the logger role is given (picklable: it crosses to the role's process)."""

    out_path: str
    config_toml: str
    sample_rate_hz: float
    backend: str
    ring_names: dict  # ring name -> shared-memory name, one per rs.RINGS entry
    status: object  # the shared status array
    events: object  # the roles' events (queue), into /events
    done_event: object  # set by the supervisor: drain what is left and close
    recording_id: str = ""
    truth_ring: str | None = None  # the emulator's plant states (mock hardware only)
    truth_columns: tuple | None = None
    ready_event: object = None
    viewer_events: object = None  # the live dashboard's event log, fed from here
    can_log: str = "none"  # "blf" | "asc" | "none": the CAN traffic log beside the session file


def by_name(rows: np.ndarray, ring: str) -> dict[str, np.ndarray]:
    """A ring's popped rows as named columns (rs.RINGS gives each ring's column names)."""
    return {name: rows[:, i] for i, name in enumerate(rs.RINGS[ring])}


CAN_LOG_FORMATS = ("blf", "asc")
CAN_LOG_CONTAINER_BYTES = 16 * 1024  # about 340 frames: 0.15 s of a 1 kHz loop's traffic


class CanLog:
    """The CAN traffic log, with python-can's own writers. A frame's time is the session's (s since its
    first tick); the file gets absolute times, the session's start on the wall clock plus that."""

    def __init__(self, path: Path, status):
        self.path = path
        self.status = status
        self.writer = None
        self.epoch_start = 0.0

    def write(self, rows: np.ndarray) -> None:
        import can

        if self.writer is None:
            # the real-time process's t_start is on its monotonic clock: the same clock here
            self.epoch_start = time.time() - (time.monotonic() - float(self.status[rs.S_T_START]))
            self.writer = can.BLFWriter(self.path) if self.path.suffix == ".blf" else can.ASCWriter(self.path)
            if isinstance(self.writer, can.BLFWriter):
                # small containers, so that a crash loses a fraction of a second, not python-can's
                # 128 KiB (seconds of traffic)
                self.writer.max_container_size = CAN_LOG_CONTAINER_BYTES
        c = by_name(rows, "can")
        data = rows[:, 4:12].astype(np.uint8)
        for i in range(len(rows)):
            dlc = int(c["dlc"][i])
            self.writer.on_message_received(can.Message(
                timestamp=self.epoch_start + float(c["time"][i]), arbitration_id=int(c["arbitration_id"][i]),
                is_extended_id=False, data=bytes(data[i, :dlc]), dlc=dlc, is_rx=bool(c["direction"][i] > 0.5),
                channel=0))
        self.writer.file.flush()  # to the OS every pass of the logger (20 ms)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.stop()


class SessionLogger:
    def __init__(self, ctx: LoggerContext):
        self.ctx = ctx
        self.consumers = {name: RingConsumer(ring) for name, ring in ctx.ring_names.items()}
        self.truth = RingConsumer(ctx.truth_ring) if ctx.truth_ring else None
        self.truth_inputs: list[np.ndarray] = []
        self.truth_states: list[np.ndarray] = []
        self.rows_written = 0
        self.lost_reported = 0
        self.first_sequence = None  # truth rows before the session's first sample are not the session's
        self.parent = ParentWatch()
        self.orphaned_at = None  # the supervisor is gone: log until the real-time process has ended, then close
        self.ended_at = 0.0
        self.can_log = CanLog(Path(ctx.out_path).with_name(f"can.{ctx.can_log}"), ctx.status) \
            if ctx.can_log in CAN_LOG_FORMATS else None
        self.writer = SessionWriter(ctx.out_path, mode="realtime", backend=ctx.backend,
                                    sample_rate_hz=ctx.sample_rate_hz, config_toml=ctx.config_toml,
                                    software_version=software_version(),
                                    truth_states=TRUTH_STATES if self.truth else None, chunk_rows=4096,
                                    flush_interval_s=FLUSH_INTERVAL_S, extra_attrs={"recording_id": ctx.recording_id})

    def run(self) -> None:
        while True:
            finishing = self.ctx.done_event.is_set() or self.session_over()  # one more pass drains the rest
            self.events()
            self.groups()
            if self.truth:
                self.truth_rows()
            self.counters()
            self.writer.flush_if_due()
            if finishing:
                break
            time.sleep(0.02)
        if self.truth:
            deadline = time.monotonic() + TRUTH_WAIT_S
            while self.truth_rows() and time.monotonic() < deadline:
                time.sleep(0.02)

    def session_over(self) -> bool:
        """Without a supervisor: over once the real-time process has ended (and its last blocks came)."""
        status = self.ctx.status
        if self.orphaned_at is None and self.parent.gone():
            self.orphaned_at = time.monotonic()
            self.writer.event(math.nan, "fault", "logger", "the supervisor is gone: logging until the session ends")
        if self.orphaned_at is not None and not self.ended_at:
            rt_ended = int(status[rs.S_STATE]) in (rs.CLOSED, rs.FAULT)
            if rt_ended or time.monotonic() - self.orphaned_at > ORPHAN_TIMEOUT_S:
                self.ended_at = time.monotonic()
        return bool(self.ended_at) and time.monotonic() - self.ended_at > 0.5

    def events(self) -> None:
        viewer = self.ctx.viewer_events
        for t, level, source, message in drain(self.ctx.events):
            self.writer.event(float(t), level, source, message)
            if viewer is not None:  # the live dashboard's event log
                try:
                    viewer.put_nowait((t, level, source, message))
                except Exception:  # noqa: BLE001 - the viewer may lose events, the file may not
                    pass

    def groups(self) -> None:
        w = self.writer
        sig = self.consumers["signals"].pop_rows()
        if sig.size:
            c = by_name(sig, "signals")
            w.append("signals", **{name: c[name] for name in ("time", *SIGNAL_NAMES)})
            self.rows_written += len(sig)
            if self.first_sequence is None:
                self.first_sequence = c["sequence"][0]
            if self.truth:
                self.truth_inputs.append(np.column_stack([c["truth_frequency_hz"], c["truth_amplitude_m"],
                                                          c["setpoint_m"]]))
        est = self.consumers["estimates"].pop_rows()
        if est.size:
            c = by_name(est, "estimates")
            w.append("estimates", time=c["time"], frequency_hz=c["frequency_hz"], amplitude=c["amplitude"],
                     valid=c["valid"] > 0.5, points_amplitude_m=c["points_amplitude_m"])
        ctl = self.consumers["control"].pop_rows()
        if ctl.size:
            c = by_name(ctl, "control")
            w.append("control", time=c["time"], damping=c["damping"], criterion=c["criterion"].astype(np.uint8),
                     mode=c["mode"].astype(np.uint8))
        frames = self.consumers["can"].pop_rows()
        if frames.size and self.can_log is not None:
            self.can_log.write(frames)
        tim = self.consumers["timing"].pop_rows()
        if tim.size:
            c = by_name(tim, "timing")
            w.append("timing", time=c["time"], latency_s=c["latency_s"], overrun=c["overrun"] > 0.5)

    def truth_rows(self) -> int:
        """Plant states (from the emulator) and inputs (from the real-time process) are one row per
        sample each: written in step, as far as both have come. Returns how many inputs wait for
        their states."""
        columns = self.ctx.truth_columns
        seq_col = columns.index("sequence")
        for b in self.truth.pop():
            if self.first_sequence is not None:
                self.truth_states.append(b[b[:, seq_col] >= self.first_sequence])
        n_in = sum(len(x) for x in self.truth_inputs)
        n_st = sum(len(x) for x in self.truth_states)
        n = min(n_in, n_st)
        if n:
            inputs = np.vstack(self.truth_inputs)
            states = np.vstack(self.truth_states)
            self.writer.append("truth", frequency_hz=inputs[:n, 0], amplitude_m=inputs[:n, 1], setpoint_m=inputs[:n, 2],
                               **{c.name: states[:n, columns.index(c.name)] for c in TRUTH_STATES})
            self.truth_inputs = [inputs[n:]]
            self.truth_states = [states[n:]]
        return n_in - n

    def counters(self) -> None:
        lost = sum(c.lost for c in self.consumers.values())
        if lost > self.lost_reported:
            self.writer.event(math.nan, "warning", "logger", f"lost {lost - self.lost_reported} ring blocks "
                              "(disk too slow)")
            self.lost_reported = lost
        self.ctx.status[rs.S_LOGGER_LOST] = lost
        self.ctx.status[rs.S_LOGGER_ROWS] = self.rows_written

    def close(self) -> None:
        try:
            if self.can_log is not None:
                self.can_log.close()  # on a full disk this raises too: the session file closes all the same
        finally:
            for c in self.consumers.values():
                c.close()
            if self.truth:
                self.truth.close()
            self.writer.close()


def main(ctx: LoggerContext) -> None:
    """Process entry (a role of the session: see fork_server)."""
    leave_interrupts_to_the_supervisor()
    logger = SessionLogger(ctx)
    if ctx.viewer_events is not None:
        ctx.viewer_events.cancel_join_thread()  # never wait at exit for a viewer that stopped reading
    if ctx.ready_event is not None:
        ctx.ready_event.set()
    try:
        logger.run()
    except (OSError, RuntimeError) as exc:  # disk full, file too large, I/O error (h5py raises either)
        ctx.status[rs.S_LOGGER_ERRNO] = write_errno(exc)  # the supervisor says it and stops the session
    finally:
        if logger.orphaned_at is not None:
            _status_after_orphaned(ctx.out_path, ctx.status)
        if not ctx.status[rs.S_LOGGER_ERRNO]:
            logger.close()
    if ctx.status[rs.S_LOGGER_ERRNO]:
        _exit_after_a_failed_write(logger)


def _exit_after_a_failed_write(logger: SessionLogger) -> None:
    """After a failed write HDF5 cannot release its handles: each close and each finaliser printed a
    "Can't decrement id ref count" traceback (twenty on a file-size limit), and the interpreter's
    teardown then crashed in free(). The file holds what its last flush wrote (SWMR, at least once a
    second; `rig recover` makes a clean copy) and the supervisor gives the one clear message, so the
    closes are tried quietly and the process ends (exit status 1) without finalisers."""
    sys.stdout.flush()
    with contextlib.redirect_stderr(io.StringIO()):
        try:
            logger.close()
        except Exception:  # noqa: BLE001 - the failed write is the error reported
            pass
        gc.collect()
    sys.stderr.flush()
    os._exit(1)


def write_errno(exc: Exception) -> int:
    """The errno of a failed write; HDF5 often has it only in its message ("errno = 28")."""
    if getattr(exc, "errno", None):
        return int(exc.errno)
    m = re.search(r"errno = (\d+)", str(exc))
    return int(m.group(1)) if m else -1


def _status_after_orphaned(session_path: str, status) -> None:
    """The supervisor that kept status.json is gone: say how the session ended there, last."""
    path = Path(session_path).with_name("status.json")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        data = {}
    state = rs.STATES[int(status[rs.S_STATE])]
    data.update({"state": state, "fault": "the supervisor died; the roles ended the session by themselves"
                 + ("" if state == "closed" else f" (state {state})"), "updated": time.time()})
    try:
        rs.write_status_file(path, data)
    except OSError:
        pass
