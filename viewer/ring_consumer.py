"""The viewer role: consumes the session's rings at a viewer's pace and, with a sink, logs them to
Rerun in columnar batches (about 25 a second) under the session's recording id. Falling behind loses
ring blocks (counted), never time in the real-time process."""

from __future__ import annotations

import time
from dataclasses import dataclass

from daq.parent import ParentWatch, leave_interrupts_to_the_supervisor
from daq.queues import drain
from daq.ring import RingConsumer

BATCH_PERIOD_S = 0.04  # 25 batches a second
BLOCK_ROWS = 100  # rows per ring block, for the count of blocks consumed


@dataclass(frozen=True)
class ViewerContext:
    """Everything the viewer role is given (picklable: it crosses to the role's process)."""

    ring_names: dict  # ring name -> shared-memory name
    columns: dict  # ring name -> its column names
    status: object  # the shared status array
    blocks_slot: int  # the status slot that receives the ring blocks consumed
    stop_event: object
    rrd_path: str | None = None  # None: consume and count only (no Rerun)
    recording_id: str | None = None
    amplitude_gate: float = 0.0
    ready_event: object = None
    events: object = None  # the session's events, for the dashboard's log
    cpu_slots: tuple[int, int] | None = None  # (cpu, wall): the role's CPU seconds and the wall seconds they were over
    grpc_url: str | None = None  # a live viewer's proxy as well


def main(ctx: ViewerContext) -> None:
    """Process entry (a role of the session, forked from rig's fork server)."""
    leave_interrupts_to_the_supervisor()
    ring_names, columns, status, stop_event, events = (ctx.ring_names, ctx.columns, ctx.status, ctx.stop_event,
                                                       ctx.events)
    consumers = {name: RingConsumer(ring) for name, ring in ring_names.items()}
    parent = ParentWatch()  # the live view ends with its supervisor; the session file is the logger's
    dash = None
    if ctx.rrd_path is not None:
        from .dashboard import DashboardLogger

        dash = DashboardLogger(ctx.recording_id, ctx.amplitude_gate, rrd_path=ctx.rrd_path, grpc_url=ctx.grpc_url)
    if ctx.ready_event is not None:
        ctx.ready_event.set()  # set up (rerun imported, sink open): the session may start
    blocks = 0
    last_gain = 0.0
    last_t = 0.0
    cpu0, wall0 = time.process_time(), time.monotonic()
    try:
        while not stop_event.is_set() and not parent.gone():
            t0 = time.monotonic()
            popped = {name: c.pop_rows() for name, c in consumers.items()}
            blocks += sum(len(rows) for rows in popped.values()) // BLOCK_ROWS
            if dash is not None:
                last_t = _log(dash, popped, columns) or last_t
                _events(dash, events)
                now = time.monotonic()
                if now - last_gain > 1.0:  # the live gain curve, once a second
                    dash.publish_gain(last_t)
                    last_gain = now
            status[ctx.blocks_slot] = blocks
            if ctx.cpu_slots is not None:
                status[ctx.cpu_slots[0]] = time.process_time() - cpu0
                status[ctx.cpu_slots[1]] = time.monotonic() - wall0
            time.sleep(max(0.0, BATCH_PERIOD_S - (time.monotonic() - t0)))
        if dash is not None:  # what is left when the session ends
            last_t = _log(dash, {name: c.pop_rows() for name, c in consumers.items()}, columns) or last_t
            _events(dash, events)
            dash.publish_gain(last_t)
    finally:
        if dash is not None:
            dash.close()
        for c in consumers.values():
            c.close()


def _events(dash, events) -> None:
    if events is None:
        return
    for t, level, source, message in drain(events):
        dash.event(float(t), level, source, message)


def _log(dash, popped: dict, columns: dict) -> float | None:
    """Log what was popped; returns the latest sample time seen."""
    latest = None
    est = popped.get("estimates")
    if est is not None and len(est):
        c = columns["estimates"]
        dash.estimates(est[:, c.index("time")], est[:, c.index("frequency_hz")], est[:, c.index("amplitude")],
                       est[:, c.index("valid")] > 0.5)
    sig = popped.get("signals")
    if sig is not None and len(sig):
        c = columns["signals"]
        t = sig[:, c.index("time")]
        dash.signals(t, {n: sig[:, c.index(n)] for n in ("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input")})
        dash.truth(t, sig[:, c.index("truth_frequency_hz")], sig[:, c.index("truth_amplitude_m")])
        latest = float(t[-1])
    ctl = popped.get("control")
    if ctl is not None and len(ctl):
        c = columns["control"]
        dash.control(ctl[:, c.index("time")], ctl[:, c.index("damping")])
    tim = popped.get("timing")
    if tim is not None and len(tim):
        c = columns["timing"]
        dash.timing(tim[:, c.index("time")], tim[:, c.index("latency_s")], tim[:, c.index("overrun")] > 0.5)
    return latest
