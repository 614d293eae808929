"""What the fault cases share: a mock-hardware session to inject into, a listener on the emulator's CAN
bus that sees the devices reach their safe states, and the session file read back afterwards."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from daq.can_protocol import DAMPER_MODE_SAFE, DAMPER_STATUS, VIB_STATUS
from daq.devices import CanDevices
from daq.session import open_session, read_group
from rig import rt_shared as rs
from rig.config import load_config
from rig.supervisor import Supervisor

from ..conftest import CONFIGS, REPO

RESULTS: list[dict] = []  # one row per case, printed as a table at the end of the run (conftest)


def record(case: str, **row) -> None:
    RESULTS.append({"case": case, **row})


@dataclass
class BusSample:
    at: float  # time.monotonic()
    damper_level: float
    damper_mode: int
    damper_faults: int
    vib_enabled: int
    vib_displacement: float
    vib_interlock: int


class BusWatch(threading.Thread):
    """A second client on the emulator's CAN bus: every device status it hears, with its arrival time."""

    def __init__(self, config, port: int):
        super().__init__(daemon=True)
        self.can = CanDevices(config.daq.can, port=port).open()
        self.safe_level = config.emulator.damper_safe_level
        self.samples: list[BusSample] = []
        self.running = True
        self.start()

    def run(self) -> None:
        seen = None
        while self.running:
            try:
                self.can.poll(0.005)
            except Exception:  # noqa: BLE001 - the bus went away (the emulator was killed)
                return
            d, v = self.can.status.get(DAMPER_STATUS), self.can.status.get(VIB_STATUS)
            if d is None or v is None or (d.received_monotonic, v.received_monotonic) == seen:
                continue
            seen = (d.received_monotonic, v.received_monotonic)
            dv, vv = d.values, v.values
            self.samples.append(BusSample(max(seen), float(dv["level_actual"]), int(dv["mode_actual"]),
                                          int(dv["faults"]), int(vv["enabled"]), float(vv["displacement_actual"]),
                                          int(vv["interlock"])))

    def stop(self) -> None:
        self.running = False
        self.join(5)
        try:
            self.can.close()
        except Exception:  # noqa: BLE001
            pass

    def is_safe(self, s: BusSample) -> bool:
        return (abs(s.damper_level - self.safe_level) < 0.01 and s.damper_mode == DAMPER_MODE_SAFE
                and s.vib_enabled == 0 and abs(s.vib_displacement) < 1e-4)

    def safe_after(self, t0: float) -> float | None:
        """Seconds from t0 until the devices reported their safe states and stayed in them."""
        after = [s for s in self.samples if s.at >= t0]
        first = None
        for s in after:
            if self.is_safe(s):
                first = s.at if first is None else first
            else:
                first = None
        return None if first is None or not after or not self.is_safe(after[-1]) else first - t0


@dataclass
class Session:
    """A session supervised in this process: the test injects, then lets the supervisor watch."""

    sup: Supervisor
    bus: BusWatch | None = None
    injected_at: float = 0.0  # time.monotonic() of the injection

    @property
    def injected_session_time(self) -> float:
        return self.injected_at - float(self.sup.status[rs.S_T_START])

    def run_for(self, seconds: float) -> None:
        """Wait until the session has run `seconds` more of its own samples (not of wall time: on a
        loaded machine the session may lag the clock), so an injection meets a session in full swing."""
        status, fs = self.sup.status, self.sup.config.session.sample_rate_hz
        target = float(status[rs.S_SAMPLES]) + seconds * fs
        wait_for(lambda: float(status[rs.S_SAMPLES]) >= target, 30.0 + 3.0 * seconds,
                 f"the session did not run {seconds:g} s of samples")

    def inject(self, action) -> None:
        self.injected_at = time.monotonic()
        action(self.sup)

    def watch(self, before_finish=None) -> None:
        try:
            self.sup.watch(None, lambda: None)
        finally:
            if before_finish is not None:
                before_finish(self.sup)
            time.sleep(0.3)  # the last status frames
            self.sup.finish()
            if self.bus is not None:
                self.bus.stop()
        roles = {name: pid for name, pid in self.sup.status_dict()["pid"].items() if name != "supervisor"}
        wait_for(lambda: not any(alive(pid) for pid in roles.values()), 10,
                 f"roles left running after the session: {[n for n, p in roles.items() if alive(p)]}")


def start_session(tmp_path: Path, *sets: str, duration_s: float = 20.0, viewer: str = "none",
                  watch_bus: bool = True) -> Session:
    config = load_config(CONFIGS / "mock.toml", list(sets), duration_s=duration_s)
    sup = Supervisor(config, tmp_path / "s", viewer=viewer)
    sup.start()
    wait_for(lambda: sup.status_dict()["state"] == "running", 30, "the session never ran")
    bus = BusWatch(config, sup.emulator.endpoints["can_port"]) if watch_bus else None
    return Session(sup, bus)


def wait_for(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(what)
        time.sleep(0.02)


def run_cli(out: Path, *args: str, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rig", "run", "--out", str(out), *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


def status_of(out: Path) -> dict | None:
    try:
        return json.loads((out / "status.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    try:  # a zombie is dead too
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@dataclass
class SessionFile:
    signals: dict
    truth: dict | None
    events: list[tuple[float, str, str, str]]  # (time, level, source, message)
    attrs: dict

    def messages(self, level: str | None = None) -> list[str]:
        return [m for _, lv, _, m in self.events if level is None or lv == level]

    def first_fault(self) -> tuple[float, str]:
        return next((t, m) for t, lv, _, m in self.events if lv == "fault")


def read_session(path: Path) -> SessionFile:
    """Directly, or in SWMR mode if its writer was killed (as `rig recover` reads it)."""
    with open_session(path) as f:
        sig = read_group(f, "signals")
        truth = read_group(f, "truth") if "truth" in f else None
        events = [(float(e["time"]), e["level"].decode(), e["source"].decode(), e["message"].decode())
                  for e in f["events"][()]]
        attrs = dict(f.attrs)
    return SessionFile(sig, truth, events, attrs)


def assert_contiguous(times: np.ndarray, fs: float = 1000.0) -> None:
    """The sample clock without gaps: nothing lost in the middle of what the file holds."""
    steps = np.diff(times)
    assert np.all(np.abs(steps - 1.0 / fs) < 1e-6), f"{int(np.sum(np.abs(steps - 1 / fs) > 1e-6))} gaps"
