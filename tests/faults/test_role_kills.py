"""SIGKILL of each role of a mock-hardware session in turn: the devices reach their safe states (by
their own watchdogs where nothing can command them any more), the file keeps every sample up to at
most a second before the kill and opens, directly or through `rig recover`."""

from __future__ import annotations

import os
import signal
import time

import h5py
import numpy as np
import pytest

from rig.cli import main as rig_main

from .harness import (
    alive,
    assert_contiguous,
    read_session,
    record,
    run_cli,
    start_session,
    status_of,
    wait_for,
)

pytestmark = pytest.mark.timeout(120)


def kill(role: str):
    def action(sup):
        pid = sup.emulator.process.pid if role == "emulator" else sup.roles[role].pid
        os.kill(pid, signal.SIGKILL)
    return action


def kept(f, killed_at_s: float) -> str:
    last = float(f.signals["time"][-1])
    return f"{len(f.signals['time'])} rows, last {killed_at_s - last:+.3f} s before"


def test_sigkill_of_the_realtime_process(tmp_path):
    s = start_session(tmp_path, duration_s=20.0)
    s.run_for(2.0)
    s.inject(kill("rt"))
    s.watch()
    assert s.sup.fault is not None and "died (signal 9)" in s.sup.fault
    # nothing commands them now: the damper's and the vibrator's own command timeouts did it
    safe = s.bus.safe_after(s.injected_at)
    assert safe is not None and safe < 1.5
    assert s.bus.samples[-1].damper_faults & 1  # the damper says it timed out
    f = read_session(s.sup.session_path)
    assert any("died" in m for m in f.messages("fault"))
    at = s.injected_session_time
    assert float(f.signals["time"][-1]) > at - 1.0
    assert_contiguous(f.signals["time"])
    record("SIGKILL real-time process", detected_s=None, safe_s=safe, kept=kept(f, at),
           outcome="fault recorded; device watchdogs")


def test_sigkill_of_the_logger(tmp_path):
    s = start_session(tmp_path, "run.taper_s=0.5", duration_s=20.0)
    s.run_for(2.0)
    s.inject(kill("logger"))
    s.watch()
    assert s.sup.fault is not None and "logger died" in s.sup.fault
    safe = s.bus.safe_after(s.injected_at)
    assert safe is not None and safe < 2.5  # noticed within a watch cycle, then a 0.5 s taper
    at = s.injected_session_time
    f = read_session(s.sup.session_path)  # left open by the killed writer: read in SWMR mode
    assert float(f.signals["time"][-1]) > at - 1.0
    assert_contiguous(f.signals["time"])
    out = tmp_path / "recovered.h5"
    assert rig_main(["recover", str(s.sup.session_path), "--out", str(out)]) == 0
    with h5py.File(out, "r") as clean:
        assert clean["signals/time"].shape[0] == len(f.signals["time"])
    record("SIGKILL logger", detected_s=None, safe_s=safe, kept=kept(f, at), outcome="tapered stop; recover")


def test_sigkill_of_the_viewer_restarts_it_and_the_session_goes_on(tmp_path):
    s = start_session(tmp_path, duration_s=8.0, viewer="rrd")
    s.run_for(2.0)
    s.inject(kill("viewer"))
    s.watch()
    assert s.sup.fault is None and s.sup.viewer_restarts == 1
    assert (s.sup.out_dir / "session.1.rrd").stat().st_size > 0
    f = read_session(s.sup.session_path)
    assert any("viewer died" in m for m in f.messages("warning"))
    assert len(f.signals["time"]) == pytest.approx(10_000, abs=50)  # 8 s and the 2 s taper: all of it
    assert_contiguous(f.signals["time"])
    record("SIGKILL viewer", kept=f"{len(f.signals['time'])} rows (all)", outcome="restarted; session completes")


def test_a_viewer_past_its_memory_cap_is_replaced_without_losing_the_live_view(tmp_path):
    from ..test_viewer import entities, scalars

    # a cap every viewer is past: the first is replaced once it has run its minimum life (10 s)
    s = start_session(tmp_path, "run.viewer_memory_cap_mib=1", duration_s=11.0, viewer="rrd")
    s.watch()
    assert s.sup.fault is None and s.sup.viewer_restarts == 0 and s.sup.viewer_files == 1
    f = read_session(s.sup.session_path)
    assert any("continuing in session.1.rrd" in m for m in f.messages("info"))
    # the two files overlap where the successor started before the old one stopped: together they
    # hold every sample of the session file
    times = np.concatenate([scalars(entities(s.sup.out_dir / name)["/signals/a_wheel"])[0]
                            for name in ("session.rrd", "session.1.rrd")])
    assert np.isin(np.round(f.signals["time"], 6), np.round(times, 6)).all()
    record("viewer past its memory cap", kept=f"{len(f.signals['time'])} rows in session.rrd + session.1.rrd",
           outcome="replaced; nothing lost")


def test_sigkill_of_the_emulator(tmp_path):
    s = start_session(tmp_path, duration_s=20.0, watch_bus=False)
    s.run_for(2.0)
    s.inject(kill("emulator"))
    s.watch()
    assert s.sup.fault is not None
    f = read_session(s.sup.session_path)
    faults = [(t, m) for t, lv, _, m in f.events if lv == "fault"]
    assert faults
    at = s.injected_session_time
    detected = faults[0][0] - at
    assert detected < 1.0
    assert float(f.signals["time"][-1]) > at - 1.0
    assert_contiguous(f.signals["time"])
    # the mock's devices die with it: there is nothing left to reach a safe state
    record("SIGKILL emulator (the mock hardware)", detected_s=detected, kept=kept(f, at),
           outcome=faults[0][1][:40])


def test_sigkill_of_the_supervisor_the_roles_end_the_session_themselves(tmp_path):
    out = tmp_path / "s"
    proc = run_cli(out, "--duration", "30", "--viewer", "rrd", "--set", "run.taper_s=1.0")
    try:
        wait_for(lambda: (status_of(out) or {}).get("state") == "running", 60, "the session never ran")
        time.sleep(5.0)  # the real-time process's report outgrows a pipe's buffer: its exit must not wait on it
        pids = status_of(out)["pid"]
        elapsed = status_of(out)["timing"]["elapsed_s"]
        killed_at = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        # every role ends by itself: the real-time process tapers and commands the safe states, the
        # logger closes the file, the viewer stops, the emulator outlives them by its grace time
        for role in ("rt", "logger", "viewer"):
            wait_for(lambda r=role: not alive(pids[r]), 30, f"the {role} outlived the supervisor")
        ended = time.monotonic() - killed_at
        wait_for(lambda: not alive(pids["emulator"]), 30, "the emulator outlived the supervisor")
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in (status_of(out) or {}).get("pid", {}).values():
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
    final = status_of(out)  # the logger says how it ended, the supervisor being gone
    assert final["state"] == "closed" and "supervisor died" in final["fault"]
    with h5py.File(out / "session.h5", "r") as raw:  # closed by the logger: opens normally
        assert raw["signals/time"].shape[0] > 0
    f = read_session(out / "session.h5")
    assert any("supervisor is gone: tapered stop" in m for m in f.messages())
    assert float(f.signals["time"][-1]) > elapsed  # logged on past the kill, through the taper
    assert_contiguous(f.signals["time"])
    # the input tapered to rest and the damper went to its safe level: the last truth rows
    x = f.truth["setpoint_m"]
    assert abs(x).max() > 1e-4 and x[-1] == 0.0  # tapered to zero, held there (REST_S) and logged
    record("SIGKILL supervisor", safe_s=ended, kept=f"{len(f.signals['time'])} rows (past the kill)",
           outcome="all roles tapered, closed, exited by then")
