"""The sensor link under faults: a stalled stream, bit errors at 1e-4 to 1e-2, lost frames (sequence
gaps), a board clocked at the wrong rate. What the link can bridge it bridges (counted, and the
identifier kept on its time base); what it cannot, stops the session safely, saying why."""

from __future__ import annotations

import time

import numpy as np
import pytest

from rig.stop_sequence import REST_S

from .harness import assert_contiguous, read_session, record, start_session

pytestmark = pytest.mark.timeout(120)


def faulted(tmp_path, case, inject, expect, after_s=2.0, **kwargs):
    """Inject into a running session; it must stop on a fault saying `expect`, in the safe state."""
    s = start_session(tmp_path, duration_s=20.0, **kwargs)
    s.run_for(after_s)
    s.inject(lambda sup: sup.emulator.inject(**inject))
    s.watch()
    assert s.sup.fault is not None and expect in s.sup.fault, s.sup.fault
    f = read_session(s.sup.session_path)
    t_fault, message = f.first_fault()
    detected = t_fault - s.injected_session_time
    safe = s.bus.safe_after(s.injected_at)
    assert safe is not None and safe < detected + 0.5  # commanded at once; the vibrator ramps down
    assert expect in message
    record(case, detected_s=detected, safe_s=safe, kept=f"{len(f.signals['time'])} rows to the fault",
           outcome=message[:48])
    return s, f, detected


def test_a_stalled_stream_stops_within_the_stale_data_time(tmp_path):
    s, f, detected = faulted(tmp_path, "sensor stall", {"stall": True}, "stale data")
    stale = s.sup.config.run.stale_data_s
    assert stale - 0.03 < detected < stale + 0.1
    # the last sample before the stall is there
    assert float(f.signals["time"][-1]) > s.injected_session_time - 0.05
    assert_contiguous(f.signals["time"])


@pytest.mark.parametrize("ber", [1e-3, 1e-2])
def test_bit_errors_that_ruin_the_link_stop_the_session(tmp_path, ber):
    _, f, detected = faulted(tmp_path, f"bit-error rate {ber:g}", {"bit_error_rate": ber}, "sensor link")
    assert detected < 2.5  # judged over whole seconds


def test_bit_errors_the_link_can_bear_are_counted_and_bridged(tmp_path):
    s = start_session(tmp_path, "emulator.seed=7", duration_s=8.0)
    s.inject(lambda sup: sup.emulator.inject(bit_error_rate=1e-4))
    s.watch()
    assert s.sup.fault is None
    counters = s.sup.status_dict()["counters"]
    f = read_session(s.sup.session_path)
    n = len(f.signals["time"])
    # every frame the CRC rejected is a sample missing from the file, and counted
    assert counters["bad_frames"] > 0 and counters["frames_missed"] > 0
    expected = round((8.0 + 2.0 + REST_S) * 1000.0)  # the session, its taper and the rest after it
    assert n + counters["frames_missed"] == pytest.approx(expected, abs=5)
    share = counters["frames_missed"] / expected
    assert 0.01 < share < 0.06  # 1 - (1 - 1e-4)^(8 x 42 bytes) = 3.3 %
    record("bit-error rate 1e-4", kept=f"{n} rows, {100 * share:.1f} % frames lost", outcome="completes, counted")


def test_lost_frames_leave_gaps_the_identifier_does_not_feel(tmp_path):
    s = start_session(tmp_path, "emulator.seed=3", duration_s=16.0)
    s.inject(lambda sup: sup.emulator.inject(drop_fraction=0.05))
    s.watch()
    assert s.sup.fault is None
    f = read_session(s.sup.session_path)
    with_est = read_session_estimates(s.sup.session_path)
    missed = s.sup.status_dict()["counters"]["frames_missed"]
    assert 0.03 < missed / 18_000 < 0.07
    steps = np.diff(f.signals["time"])
    assert np.sum(steps > 1.5e-3) > 100  # the gaps are in the file, not papered over
    # the identifier is fed the lost samples interpolated: its time base holds, the estimate has no
    # 5 % bias (fed only what arrived, it would read 5 % high)
    t, est, valid = with_est
    sig_t, truth_f = f.signals["time"], f.truth["frequency_hz"][: len(f.signals["time"])]
    m = (t > 5.0) & (t < 15.0) & valid
    from ..conftest import offline_identifier_lag_periods

    # on a sweep the estimate lags the truth by the identifier's own latency, measured offline on the
    # same input without gaps: what is left is what the gaps did
    f_now = np.interp(t[m], sig_t, truth_f)
    f_true = np.interp(t[m] - offline_identifier_lag_periods(5.0, 15.0, 16.0) / f_now, sig_t, truth_f)
    err = np.median(est[m] / f_true - 1)
    assert abs(err) < 0.01, err  # without the fault: 0.05 %
    record("5 % of frames lost (sequence gaps)", kept=f"{len(sig_t)} rows, {missed} gaps counted",
           outcome=f"completes; frequency bias {100 * err:+.2f} %")


def read_session_estimates(path):
    from daq.session import open_session, read_group

    with open_session(path) as fh:
        est = read_group(fh, "estimates")
    return est["time"], est["frequency_hz"], est["valid"].astype(bool)


def test_hiccups_delivered_in_bursts_are_not_a_wrong_rate(tmp_path):
    # six times 150 ms of frames held back, then sent at once: each shorter than the stale-data
    # limit, so the session rides them out; counting arrivals per window would read a board
    # running 30 % slow and then fast wherever a hold straddles two windows
    s = start_session(tmp_path, duration_s=7.0)
    s.run_for(2.0)

    def hiccups(sup):
        for _ in range(6):
            sup.emulator.inject(hold_s=0.15)
            time.sleep(0.35)

    s.inject(hiccups)
    s.watch()
    assert s.sup.fault is None, s.sup.fault
    f = read_session(s.sup.session_path)
    assert s.sup.status_dict()["counters"]["frames_missed"] == 0
    assert_contiguous(f.signals["time"])  # every held frame is in the file, in order
    assert s.sup.emulator.final_counters["frames_sent"] >= 9000
    record("6 x 150 ms holds, each then a burst", kept=f"{len(f.signals['time'])} rows (all)", outcome="completes")


@pytest.mark.parametrize("scale", [0.8, 1.25])
def test_a_board_at_the_wrong_rate_stops_the_session(tmp_path, scale):
    _, _, detected = faulted(tmp_path, f"board clock x {scale:g} (wrong rate)", {"rate_scale": scale}, "wrong rate")
    assert detected < 2.5
