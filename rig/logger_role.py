"""The logger role: consumes the real-time process's rings (and the emulator's truth) into the session
file, in SWMR mode, flushed twice a second. A slow disk makes it lose ring blocks (counted in the
status and in /events), never delays a command."""

from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import numpy as np

from daq.channels import TRUTH_STATES
from daq.parent import ParentWatch
from daq.queues import drain
from daq.ring import RingConsumer
from daq.session import SessionWriter

from . import rt_shared as rs
from .lockstep import software_version

ORPHAN_TIMEOUT_S = 90.0  # the longest taper and then some
FLUSH_INTERVAL_S = 0.5  # a crash of any role loses at most this much of the file (plus a loop)


def main(out_path: str, config_toml: str, sample_rate_hz: float, backend: str, ring_names: dict,
         truth_ring: str | None, truth_columns: tuple | None, status, events, done_event,
         recording_id: str = "", ready_event=None, viewer_events=None) -> None:
    consumers = {name: RingConsumer(ring) for name, ring in ring_names.items()}
    truth = RingConsumer(truth_ring) if truth_ring else None
    truth_inputs: list[np.ndarray] = []
    truth_states: list[np.ndarray] = []
    rows_written = 0
    lost_reported = 0
    first_sequence = None  # truth rows before the session's first sample are not the session's
    parent = ParentWatch()
    orphaned_at = None  # the supervisor is gone: log until the real-time process has ended, then close
    ended_at = 0.0
    writer = SessionWriter(out_path, mode="realtime", backend=backend, sample_rate_hz=sample_rate_hz,
                           config_toml=config_toml, software_version=software_version(),
                           truth_states=TRUTH_STATES if truth else None, chunk_rows=4096,
                           flush_interval_s=FLUSH_INTERVAL_S,
                           extra_attrs={"recording_id": recording_id})
    if viewer_events is not None:
        viewer_events.cancel_join_thread()  # never wait at exit for a viewer that stopped reading
    if ready_event is not None:
        ready_event.set()
    try:
        finishing = False
        while True:
            if done_event.is_set():
                finishing = True  # one more pass drains what is left
            if orphaned_at is None and parent.gone():
                orphaned_at = time.monotonic()
                writer.event(math.nan, "fault", "logger", "the supervisor is gone: logging until the session ends")
            if orphaned_at is not None and not ended_at:
                rt_ended = int(status[rs.S_STATE]) in (rs.CLOSED, rs.FAULT)
                if rt_ended or time.monotonic() - orphaned_at > ORPHAN_TIMEOUT_S:
                    ended_at = time.monotonic()
            if ended_at and time.monotonic() - ended_at > 0.5:  # the real-time process's last blocks
                finishing = True
            for t, level, source, message in drain(events):
                writer.event(float(t), level, source, message)
                if viewer_events is not None:  # the live dashboard's event log
                    try:
                        viewer_events.put_nowait((t, level, source, message))
                    except Exception:  # noqa: BLE001 - the viewer may lose events, the file may not
                        pass
            sig = consumers["signals"].pop_rows()
            if sig.size:
                cols = rs.SIGNAL_RING
                writer.append("signals", **{name: sig[:, cols.index(name)] for name in
                                            ("time", "a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input")})
                rows_written += len(sig)
                if first_sequence is None:
                    first_sequence = sig[0, cols.index("sequence")]
                if truth:
                    truth_inputs.append(sig[:, [cols.index("truth_frequency_hz"), cols.index("truth_amplitude_m"),
                                                cols.index("setpoint_m")]])
            est = consumers["estimates"].pop_rows()
            if est.size:
                writer.append("estimates", time=est[:, 0], frequency_hz=est[:, 1], amplitude=est[:, 2],
                              valid=est[:, 3] > 0.5)
            ctl = consumers["control"].pop_rows()
            if ctl.size:
                writer.append("control", time=ctl[:, 0], damping=ctl[:, 1], criterion=ctl[:, 2].astype(np.uint8),
                              mode=ctl[:, 3].astype(np.uint8))
            tim = consumers["timing"].pop_rows()
            if tim.size:
                writer.append("timing", time=tim[:, 0], latency_s=tim[:, 1], overrun=tim[:, 2] > 0.5)
            if truth:
                seq_col = truth_columns.index("sequence")
                for b in truth.pop():
                    if first_sequence is not None:
                        truth_states.append(b[b[:, seq_col] >= first_sequence])
                # plant states and inputs are one row per sample each: write them in step
                n_in = sum(len(x) for x in truth_inputs)
                n_st = sum(len(x) for x in truth_states) if truth_states else 0
                n = min(n_in, n_st)
                if n:
                    inputs = np.vstack(truth_inputs)
                    states = np.vstack(truth_states)
                    writer.append("truth", frequency_hz=inputs[:n, 0], amplitude_m=inputs[:n, 1],
                                  setpoint_m=inputs[:n, 2],
                                  **{c.name: states[:n, truth_columns.index(c.name)] for c in TRUTH_STATES})
                    truth_inputs = [inputs[n:]]
                    truth_states = [states[n:]]
            lost = sum(c.lost for c in consumers.values())
            if lost > lost_reported:
                writer.event(math.nan, "warning", "logger", f"lost {lost - lost_reported} ring blocks (disk too slow)")
                lost_reported = lost
            status[rs.S_LOGGER_LOST] = lost
            status[rs.S_LOGGER_ROWS] = rows_written
            writer.flush_if_due()
            if finishing:
                break
            time.sleep(0.02)
    except (OSError, RuntimeError) as exc:  # disk full, file too large, I/O error (h5py raises either)
        status[rs.S_LOGGER_ERRNO] = write_errno(exc)  # the supervisor says it and stops the session
        raise SystemExit(1) from None
    finally:
        if orphaned_at is not None:
            _status_after_orphaned(out_path, status)
        for c in consumers.values():
            c.close()
        if truth:
            truth.close()
        try:
            writer.close()
        except Exception:
            if not status[rs.S_LOGGER_ERRNO]:
                raise
            # after a failed write the file holds what its last flush wrote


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
