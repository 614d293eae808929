"""The devices on CAN: a silent bus, the damper's fault flag, the vibrator's interlock. Each is a safe
stop, said in /events; the devices are found in their safe states."""

from __future__ import annotations

import os
import signal
import time

import pytest

from .harness import assert_contiguous, read_session, record, start_session

pytestmark = pytest.mark.timeout(120)


def test_a_silent_can_bus(tmp_path):
    s = start_session(tmp_path, duration_s=20.0)
    s.run_for(1.5)
    s.inject(lambda sup: sup.emulator.inject(can_silent=True))
    s.watch(before_finish=lambda sup: sup.emulator.inject(can_silent=False))  # then look at the devices
    assert s.sup.fault is not None and "CAN: no" in s.sup.fault
    f = read_session(s.sup.session_path)
    t_fault, message = f.first_fault()
    detected = t_fault - s.injected_session_time
    timeout = max(s.sup.config.daq.can.status_timeout_s, 0.05)
    assert timeout - 0.03 < detected < timeout + 0.1
    assert s.bus.is_safe(s.bus.samples[-1])  # when the bus came back: safe level, vibrator disabled
    record("CAN silence", detected_s=detected, kept=f"{len(f.signals['time'])} rows to the fault",
           outcome="safe states found when the bus returned")


@pytest.mark.parametrize("case,inject,expect", [
    ("damper fault flag (overcurrent)", {"damper_faults": 0x02}, "damper ECU reports fault flags 0x02"),
    ("vibrator interlock", {"interlock": True}, "vibrator interlock"),
])
def test_a_device_reporting_a_fault(tmp_path, case, inject, expect):
    s = start_session(tmp_path, duration_s=20.0)
    s.run_for(1.5)
    s.inject(lambda sup: sup.emulator.inject(**inject))
    s.watch()
    assert s.sup.fault is not None and expect in s.sup.fault
    f = read_session(s.sup.session_path)
    t_fault, message = f.first_fault()
    detected = t_fault - s.injected_session_time
    assert detected < 0.1  # the next status frame (every 10 ms)
    safe = s.bus.safe_after(s.injected_at)
    assert safe is not None and safe < 0.5
    record(case, detected_s=detected, safe_s=safe, kept=f"{len(f.signals['time'])} rows to the fault",
           outcome=message[:48])


def test_a_pause_of_the_host_is_not_a_device_silence(tmp_path):
    # the whole machine stops (this VM's vCPUs descheduled: 20-36 ms wake-up gaps seen by an idle
    # SCHED_FIFO loop, and a soak faulted on "no damper status for 0.13 s"): the loop and the mock
    # devices stop together, the loop resumes first and the devices 5 ms after it. What the loop
    # slept through is not the devices' silence (rig/watchdog_clock.py)
    s = start_session(tmp_path, duration_s=6.0)
    s.run_for(1.0)
    pids = s.sup.status_dict()["pid"]

    def pause_the_host(sup):
        for _ in range(3):
            os.kill(pids["rt"], signal.SIGSTOP)
            os.kill(pids["emulator"], signal.SIGSTOP)
            time.sleep(0.15)
            os.kill(pids["rt"], signal.SIGCONT)
            time.sleep(0.005)
            os.kill(pids["emulator"], signal.SIGCONT)
            time.sleep(1.0)

    s.inject(pause_the_host)
    s.watch()
    assert s.sup.fault is None, s.sup.fault
    # the loop did stop, and skips every tick it slept through (150 a pause at 1 kHz, less the one
    # it runs late on waking and the one whose frame has come); the frames the devices then send in
    # a burst do not run it ahead of the clock
    assert s.sup.status_dict()["counters"]["skipped_ticks"] >= 3 * 147
    f = read_session(s.sup.session_path)
    assert_contiguous(f.signals["time"])  # and the devices caught up: every sample is in the file
    record("host paused 3 x 150 ms (loop and devices)", kept=f"{len(f.signals['time'])} rows (all)",
           outcome="completes: not a device silence")
