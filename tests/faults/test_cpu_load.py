"""Both cores loaded by other processes. Under SCHED_FIFO the loop keeps its deadlines and counts the
overruns it has; at normal priority against hogs that out-weigh it the consecutive-overrun fault trips
at the configured count and the session stops safely."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from contextlib import contextmanager

import numpy as np
import pytest

from daq.session import open_session, read_group

from .harness import read_session, record, start_session

# the first test's time includes the warm-up session below: 68 s with numba's cache cold on a 2 GHz VM
pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module", autouse=True)
def compiled_kernels(tmp_path_factory):
    """A short session without load first. In a clean clone the first session compiles numba's kernels
    (then cached on disk); compiled under the hogs they took this module's first test 90 s of its 120 s.
    What these tests measure is the loop under load, not the compiler."""
    warm = start_session(tmp_path_factory.mktemp("warm"), duration_s=1.0, watch_bus=False)
    warm.watch()
    assert warm.sup.fault is None, warm.sup.fault


@contextmanager
def hogs(count: int, nice: int):
    """Busy processes on every core; `nice` < 0 needs root and is skipped without it."""
    def renice():
        os.nice(nice)

    procs = []
    try:
        for _ in range(count):
            procs.append(subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=renice,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        time.sleep(0.3)
        for p in procs:
            if p.poll() is not None:
                pytest.skip(f"cannot start a hog at nice {nice}: {p.stderr.read().decode().strip()[-200:]}")
        yield lambda *_: stop(procs)
    finally:
        stop(procs)


def stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(5)


def overruns_in_file(path) -> int:
    with open_session(path) as f:
        return int(np.sum(read_group(f, "timing")["overrun"]))


def test_loaded_cores_overruns_are_counted_and_the_session_completes(tmp_path):
    # loaded from before the start: the other roles start slowly, the loop waits for them reading
    # the devices, and the emulated devices (SCHED_FIFO below the loop) do not pause. At normal
    # priority they paused 112 ms, longer than the CAN status timeout; with the devices left unread
    # while waiting, the backlog arrived later as a board running 73 % fast.
    cores = os.cpu_count() or 2
    with hogs(2 * cores, 0) as unload:
        s = start_session(tmp_path, duration_s=8.0)
        s.watch(before_finish=unload)
    status = s.sup.status_dict()
    assert s.sup.fault is None, s.sup.fault
    overruns = status["counters"]["overruns"]
    assert overruns == overruns_in_file(s.sup.session_path)  # every one in the file, as counted
    ticks = s.sup.report["ticks"]
    stall = s.sup.emulator.final_counters["longest_stall_ms"]
    record(f"{2 * cores} hogs at nice 0 from the start, loop SCHED_FIFO",
           kept=f"{overruns} overruns / {ticks} ticks ({100 * overruns / ticks:.2f} %)",
           outcome=f"completes; devices' longest pause {stall:.1f} ms")


def test_starved_loop_trips_the_consecutive_overrun_fault(tmp_path):
    cores = os.cpu_count() or 2
    limit = 5
    # normal scheduling, and stale data and silent devices only after a second (the starved loop
    # reads them late), so it is the overrun count that trips
    s = start_session(tmp_path, "run.realtime_priority=0", f"run.max_consecutive_overruns={limit}",
                      "run.max_missed_fraction=1.0", "run.stale_data_s=1.0", "daq.can.status_timeout_s=1.0",
                      duration_s=20.0)
    s.injected_at = time.monotonic()
    with hogs(cores, -20) as unload:
        s.watch(before_finish=unload)
    assert s.sup.fault is not None and f"consecutive overruns (limit {limit})" in s.sup.fault, s.sup.fault
    assert f"{limit + 1} consecutive" in s.sup.fault  # trips on the first count past the limit
    f = read_session(s.sup.session_path)
    t_fault, message = f.first_fault()
    detected = t_fault - s.injected_session_time
    safe = s.bus.safe_after(s.injected_at)
    # commanded at the fault; the starved loop is slow to send it, and the bus watcher (a thread of
    # this test) slow to hear the devices say so
    assert safe is not None and safe < detected + 3.0
    record(f"{cores} hogs at nice -20, loop at normal priority", detected_s=detected,
           safe_s=safe, kept=f"{len(f.signals['time'])} rows to the fault", outcome=message[:48])


def test_a_starved_loop_trips_on_its_missed_ticks_however_high_the_overrun_limit(tmp_path):
    # a starved loop's overruns are each followed by a tick on time (it skips what it missed), so
    # the count in a row can stay low while the ticks come hundreds of ms apart; the share of the last
    # second's ticks it skipped catches it. The default limit of 50 in a row is sometimes reached
    # first (51 in one CI run), so the count is set out of reach here: this test is of the missed
    # share alone. Stale data, silent devices and the sensor link's loss only after a second or not
    # at all (the starved host fills the board's buffer too), and the supervisor's heartbeat only
    # after 10 s (a loop at nice 0 beside two hogs at -20 once counted no tick for 2 s, and the
    # heartbeat ended it first)
    s = start_session(tmp_path, "run.realtime_priority=0", "run.stale_data_s=1.0", "daq.can.status_timeout_s=1.0",
                      "run.max_frame_loss=1.0", "run.max_consecutive_overruns=1000000",
                      "run.heartbeat_timeout_s=10.0", duration_s=20.0)
    s.injected_at = time.monotonic()
    with hogs(os.cpu_count() or 2, -20) as unload:
        s.watch(before_finish=unload)
    assert s.sup.fault is not None and "of its ticks over the last second (limit 50 %)" in s.sup.fault, s.sup.fault
    f = read_session(s.sup.session_path)
    t_fault, message = f.first_fault()
    detected = t_fault - s.injected_session_time
    safe = s.bus.safe_after(s.injected_at)
    assert safe is not None and safe < detected + 3.0
    record("2 hogs at nice -20, loop at normal priority, no overrun limit", detected_s=detected, safe_s=safe,
           kept=f"{len(f.signals['time'])} rows to the fault", outcome=message[:48])
