"""`rig run` on mock hardware: a whole session, Ctrl-C, and faults. Each bounded in time."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from daq.session import read_group
from rig.cli import main
from rig.config import load_config
from rig.supervisor import Supervisor

from .conftest import CONFIGS, REPO
from .faults.harness import alive, status_of, wait_for

pytestmark = pytest.mark.timeout(120)


def start_run(out, *args, **popen):
    return subprocess.Popen([sys.executable, "-m", "rig.cli", "run", "--out", str(out), *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


def finished_session(proc, out, timeout_s):
    """Wait for the run to end (killed past timeout_s), check it ended well; the session's groups."""
    try:
        _, stderr = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    with h5py.File(out / "session.h5", "r") as f:
        groups = {name: read_group(f, name) for name in ("signals", "truth", "control", "estimates")}
        groups["events"] = [e["message"].decode() for e in f["events"][()]]
    groups["stderr"] = stderr
    return groups


def demo_arguments():
    """What `make demo` runs: `rig run` on mock hardware (the test shortens it with --duration)."""
    import shlex

    recipe = (REPO / "Makefile").read_text().split("\ndemo:", 1)[1].split("\n")[1].strip()
    words = shlex.split(recipe)
    assert words[0].endswith("/rig") and words[1] == "run"
    return words[2:]


@pytest.mark.timeout(360)
def test_a_session_of_the_default_sweep(tmp_path):
    out = tmp_path / "s"
    args = demo_arguments()
    args[args.index("--out") + 1] = str(out)
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", *args, "--duration", "20"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen_pids = {}
    try:
        deadline = time.monotonic() + 240  # about 35 s with numba's cache warm; a cold one compiles first
        while time.monotonic() < deadline and proc.poll() is None:
            status_file = out / "status.json"
            if status_file.exists():
                status = json.loads(status_file.read_text())
                if status["state"] == "running" and not seen_pids:
                    seen_pids = status["pid"]
                    assert all(alive(pid) for pid in seen_pids.values()), seen_pids
            time.sleep(0.2)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert set(seen_pids) == {"supervisor", "rt", "logger", "viewer", "emulator"}
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "closed"
    assert status["counters"]["frames_missed"] == 0 and status["counters"]["bad_frames"] == 0
    # latency as the devices see it spans the loop's own (frame read -> command sent) and more: the
    # frame's time on the link and in the host's buffer, CAN delivery. Less would be a clock bug
    device = status["mock_hardware"]["device_latency"]
    assert device["commands"] > 0
    assert "overruns" in status["counters"] and "overruns" in stdout
    assert "tick CPU time p99" in stdout
    tick = status["tick"]  # the whole session's, in status.json too: the part before the commands is in the whole
    assert 0 < tick["tick_cpu_to_command_s"]["p50"] <= tick["tick_cpu_s"]["p50"] <= tick["tick_cpu_s"]["p99"]
    assert tick["garbage_collector"]["collections"] >= 15  # a 22 s session, once a second
    with h5py.File(out / "session.h5", "r") as f:  # opens normally
        assert f.attrs["mode"] == "realtime" and f.attrs["backend"] == "mock"
        sig = read_group(f, "signals")
        est = read_group(f, "estimates")
        truth = read_group(f, "truth")
        control = read_group(f, "control")
        events = [e["message"].decode() for e in f["events"][()]]
    n = len(sig["time"])
    assert n == pytest.approx(22_000, abs=100)  # 20 s plus the 2 s taper at 1 kHz
    np.testing.assert_allclose(np.diff(sig["time"]), 1e-3, atol=1e-6)  # the sample clock, no gaps
    assert any("state running" in e for e in events) and any("state closed" in e for e in events)
    with h5py.File(out / "session.h5", "r") as f:
        loop_latency = f["timing/latency_s"][()]
    # the ECU times one command per tick that read a new frame (a tick that caught up two frames
    # after a late wake-up sends one command, for the newer): every such tick's command is counted
    ticks_with_frames = int(np.isfinite(loop_latency).sum())
    # ... and a first tick that read no frame sends its command with frame_seq 0, which the ECU
    # times against the board's frame 0 (written while arming): one command more, at most
    before_any_frame = int(not np.isfinite(loop_latency[0]))
    assert 0.99 * ticks_with_frames <= device["commands"] <= ticks_with_frames + before_any_frame
    assert device["p50_ms"] / 1e3 >= np.nanmedian(loop_latency)
    # estimates track the truth once settled, as well as the same identifier does offline: on a sweep
    # a period estimate is late (the mean of the last period, held to the next crossing, out of a
    # low-pass channel), so it is compared with the truth that much earlier, the lag measured offline
    from .conftest import offline_identifier_lag_periods

    lag = offline_identifier_lag_periods(5.0, 19.0, 20.0)
    t = est["time"]
    m = (t > 5.0) & (t < 19.0) & est["valid"]
    f_now = np.interp(t[m], sig["time"], truth["frequency_hz"][:n])
    f_true = np.interp(t[m] - lag / f_now, sig["time"], truth["frequency_hz"][:n])
    err = np.abs(est["frequency_hz"][m] / f_true - 1)
    assert np.median(err) < 0.02
    # damping in the bands of the safety table (max below 1.66 Hz, min above): the sweep reaches ~3 Hz
    ct = control["time"]
    f_at = np.interp(ct, sig["time"], truth["frequency_hz"][:n])
    assert np.mean(control["damping"][(f_at > 0.8) & (f_at < 1.5) & (ct < 20)]) > 0.9
    assert np.mean(control["damping"][(f_at > 2.0) & (f_at < 9.0) & (ct < 20)]) < 0.1


def _changes(time, values):
    """(time, value) wherever a logged column changes, for a failing assertion's message."""
    v = np.nan_to_num(values, nan=-1.0)
    at = np.concatenate([[0], np.nonzero(np.diff(v))[0] + 1])
    return [(round(float(time[i]), 3), float(values[i])) for i in at]


@pytest.mark.timeout(300)
def test_three_steps_across_both_switching_points_are_right_on_mock_hardware(tmp_path):
    # issue 11: the same as lockstep on mock hardware, with the realistic sensor chain of mock.toml:
    # 1.3 Hz (max), 5 Hz (min), 13 Hz (max) at 3 mm, each the table's setting >= 97 % of the time from
    # 1 s + 2 periods after its step to its end. The last step ends where the profile's 1 s fade-out
    # begins (3 x 6 s): the input fading to nothing, the amplitude gate rightly takes it to minimum
    # damping near 0.2 mm, 0.14 s of the 5.8 s to the session's end
    out = tmp_path / "s"
    proc = start_run(out, "--profile", "stepped", "--viewer", "none",
                     "--set", "profile.frequencies_hz=[1.3, 5.0, 13.0]", "--set", "profile.amplitude_m=0.003",
                     "--set", "profile.settle_s=4.0", "--set", "profile.measure_s=2.0")
    g = finished_session(proc, out, 240)  # a cold numba cache compiles first
    sig, truth, control = g["signals"], g["truth"], g["control"]
    n = len(sig["time"])
    f_true = truth["frequency_hz"][:n]
    ct = control["time"]
    f_at = np.interp(ct, sig["time"], f_true)
    est = g["estimates"]
    fade_out_s = 3 * (4.0 + 2.0)
    for f_step, setting in ((1.3, 1.0), (5.0, 0.0), (13.0, 1.0)):
        in_step = np.nonzero(np.isclose(f_at, f_step))[0]
        start, end = ct[in_step[0]], min(ct[in_step[-1]], fade_out_s)
        window = (ct >= start + 1.0 + 2.0 / f_step) & (ct <= end)
        wrong = np.abs(control["damping"][window] - setting) >= 0.5
        # a failure names when the damping was wrong and what the identifier read then
        when_wrong = ct[window][wrong]
        read_then = np.interp(when_wrong[::max(1, len(when_wrong) // 8)], est["time"], est["frequency_hz"])
        assert np.mean(~wrong) >= 0.97, (f_step, np.mean(~wrong), _changes(ct[window], control["damping"][window]),
                                         list(zip(when_wrong[::max(1, len(when_wrong) // 8)].round(3),
                                                  read_then.round(2), strict=True)))
        # the input amplitude the points in force are for, in the file: the policy's reading (5 %)
        in_window = (est["time"] >= start + 1.0 + 2.0 / f_step) & (est["time"] <= end)
        read = est["points_amplitude_m"][in_window]
        # the first step's first reading takes the lock-in's two periods and 0.3 s of a steady estimate
        assert np.mean(np.isfinite(read)) >= 0.5, f_step
        when = est["time"][in_window][np.isfinite(read)]
        read = read[np.isfinite(read)]
        off = np.abs(read / 0.003 - 1.0) > 0.05
        assert not np.any(off), (f_step, read.min(), read.max(), list(zip(when[off][:5], read[off][:5], strict=True)),
                                 # how the points' amplitude changed over the session, to tell why
                                 _changes(est["time"], est["points_amplitude_m"]))
    # and judged as the robustness matrix judges a case: against fixed min and max on the same steps
    assert main(["score", str(out / "session.h5"), "--criterion", "safety"]) == 0


@pytest.mark.timeout(360)
def test_ctrl_c_is_a_tapered_stop(tmp_path):
    # Ctrl-C as a terminal sends it: SIGINT to every process of the foreground group (its own group
    # here, so that pytest's is left alone), the roles included
    out = tmp_path / "s"
    proc = start_run(out, "--duration", "30", "--set", "run.taper_s=2.0", start_new_session=True)
    try:
        def elapsed():  # the session's own time, from its status (none before it runs)
            status = status_of(out) or {}
            return status.get("timing", {}).get("elapsed_s") or 0.0 if status.get("state") == "running" else 0.0

        # a cold numba cache compiles for over a minute before the session starts
        wait_for(lambda: elapsed() >= 5.0, 240, "the session never ran 5 s")
        os.killpg(proc.pid, signal.SIGINT)
    finally:
        g = finished_session(proc, out, 60)
    sig, truth, events = g["signals"], g["truth"], g["events"]
    assert any("stop requested" in e for e in events)
    assert "Traceback" not in g["stderr"], g["stderr"]  # no role took it as its own KeyboardInterrupt
    assert json.loads((out / "status.json").read_text())["stopped_by"] == "SIGINT"
    n = len(sig["time"])
    assert 6000 < n < 12000  # stopped long before the 30 s
    # the input's amplitude decays over the taper (about 2 s), it is not cut
    amp = truth["amplitude_m"]
    falling = (amp[100:] < 0.97 * amp[:-100]) & (np.arange(len(amp) - 100) > 3000)  # past the fade-in
    start = int(np.argmax(falling)) + 100 - 50  # the taper falls 5 % per 100 ms, the sweep far slower
    start = start - int(np.argmax(np.diff(amp[start::-1]) > 0))  # back to its exact beginning
    taper = amp[start:]
    assert np.all(np.diff(taper) <= 1e-12)
    assert 1.8 < (len(taper)) / 1000.0 < 2.3
    assert taper[len(taper) // 2] == pytest.approx(0.5 * amp[start - 1], rel=0.1)
    # at the very end (the last 20 ms, under 1 % of the taper left) the input is all but at rest
    assert np.max(np.abs(sig["x_input"][-20:])) < 0.05 * np.max(np.abs(sig["x_input"][start - 2000:start]))


def supervise(tmp_path, inject_after_s, inject, **overrides):
    sets = [f"{k}={v}" for k, v in overrides.items()]
    config = load_config(CONFIGS / "mock.toml", sets, duration_s=30.0)
    sup = Supervisor(config, tmp_path / "s")
    sup.start()
    t0 = time.monotonic()
    while sup.status_dict()["state"] != "running" and time.monotonic() - t0 < 30:
        time.sleep(0.05)
    time.sleep(inject_after_s)
    inject(sup)
    return sup


def test_a_bad_configuration_starts_nothing(tmp_path):
    out = tmp_path / "s"
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--out", str(out), "--set", "run.taper_s=-1"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "run.taper_s" in proc.stderr
    assert not out.exists()


def test_a_frozen_realtime_process_is_ended_and_recorded(tmp_path):
    sup = supervise(tmp_path, 1.5, lambda s: os.kill(s.roles["rt"].pid, signal.SIGSTOP))
    try:
        sup.watch(None, lambda: None)
    finally:
        sup.finish()
    assert sup.fault is not None and "stopped answering" in sup.fault
    assert not sup.roles["rt"].is_alive()


class _Interrupted(BaseException):
    """What a test's timeout or a SystemExit looks like to the supervisor: not an Exception."""


def test_an_interrupted_supervisor_leaves_no_role_running(tmp_path, monkeypatch):
    from rig import supervisor as sv

    started = {}

    def interrupted_watch(self, live, view):
        wait_for(lambda: self.status_dict()["state"] == "running", 30, "the session never ran")
        time.sleep(0.5)
        started["pids"] = {name: pid for name, pid in self.status_dict()["pid"].items() if name != "supervisor"}
        raise _Interrupted

    monkeypatch.setattr(sv.Supervisor, "watch", interrupted_watch)
    config = load_config(CONFIGS / "mock.toml", duration_s=30.0)
    with pytest.raises(_Interrupted):
        sv.run_session(config, tmp_path / "s", viewer="none")
    assert set(started["pids"]) >= {"rt", "logger", "viewer", "emulator"}
    left = [name for name, pid in started["pids"].items() if alive(pid)]
    assert left == [], f"still running after the interruption: {left}"
    # and it stopped the safe way: the session file is closed and says why
    status = json.loads((tmp_path / "s" / "status.json").read_text())
    assert status["state"] == "fault"
    with h5py.File(tmp_path / "s" / "session.h5") as f:
        events = [e["message"].decode() for e in f["events"][()]]
    assert any("interrupted" in m for m in events), events
