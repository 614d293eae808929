"""`rig replay`: a session file as a Rerun recording with the dashboard's entities and blueprint."""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np

from daq.session import open_session, read_group

from .dashboard import DashboardLogger

BATCH = 50_000  # rows per send_columns call


def replay(session: str | Path, rrd_path: str | Path, amplitude_gate: float) -> dict:
    """Write the recording; returns rows per group logged."""
    with open_session(session) as f:  # also a crashed (SWMR) session
        recording_id = str(f.attrs.get("recording_id", uuid.uuid5(uuid.NAMESPACE_URL, str(Path(session).resolve()))))
        groups = {g: read_group(f, g) for g in ("signals", "estimates", "control", "timing") if g in f}
        truth = read_group(f, "truth") if "truth" in f else None
        events = f["events"][()] if "events" in f else []
    dash = DashboardLogger(recording_id, amplitude_gate, rrd_path=str(rrd_path))
    sig = groups["signals"]
    est = groups.get("estimates", {})
    n = len(sig["time"])
    for i in range(0, n, BATCH):
        s = slice(i, i + BATCH)
        t = sig["time"][s]
        if est and len(est["time"]) == n:
            dash.estimates(est["time"][s], est["frequency_hz"][s], est["amplitude"][s], est["valid"][s])
        dash.signals(t, {k: sig[k][s] for k in sig if k != "time"})
        if truth is not None and len(truth["frequency_hz"]) >= i:
            m = min(len(truth["frequency_hz"]), i + BATCH)
            dash.truth(sig["time"][i:m], truth["frequency_hz"][i:m], truth["amplitude_m"][i:m])
        dash.publish_gain(float(t[-1]) if len(t) else 0.0)
    if est and len(est["time"]) != n:  # estimates at their own rate
        dash.estimates(est["time"], est["frequency_hz"], est["amplitude"], est["valid"])
    ctl = groups.get("control", {})
    if ctl and len(ctl["time"]):
        dash.control(ctl["time"], ctl["damping"])
    tim = groups.get("timing", {})
    if tim and len(tim["time"]):
        dash.timing(tim["time"], tim["latency_s"], tim["overrun"])
    for e in events:
        dash.event(float(e["time"]), e["level"].decode() if isinstance(e["level"], bytes) else str(e["level"]),
                   _text(e["source"]), _text(e["message"]))
    dash.close()
    return {"recording_id": recording_id, "signals": n, "estimates": len(est.get("time", [])),
            "control": len(ctl.get("time", [])) if ctl else 0, "events": len(events)}


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes | np.bytes_) else str(v)
