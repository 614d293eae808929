"""The CAN traffic log of `rig run`: every frame the loop sent and every status frame it received,
readable by python-can, decodable with the shipped DBC, and in step with /control."""

from __future__ import annotations

import subprocess
import sys

import can
import cantools
import h5py
import numpy as np
import pytest

from daq.can_protocol import DAMPER_MODE_COMMANDED, DAMPER_MODE_SAFE, DBC_PATH
from rig import rt_shared as rs
from rig.logger_role import CanLog


@pytest.fixture(scope="module")
def dbc():
    return cantools.database.load_file(str(DBC_PATH))


def test_the_blf_holds_every_command_and_status_in_step_with_control(short_mock_run, dbc):
    frames = list(can.LogReader(str(short_mock_run / "can.blf")))
    with h5py.File(short_mock_run / "session.h5", "r") as f:
        control_t = f["control/time"][()]
        control_u = f["control/damping"][()]
    damper = dbc.get_message_by_name("DAMPER_CMD").frame_id
    vibrator = dbc.get_message_by_name("VIB_SETPOINT").frame_id
    sent = [m for m in frames if not m.is_rx and m.arbitration_id == damper]
    # one damper command per tick of /control, then the safe state the session ends with
    assert len(sent) == len(control_t) + 1
    assert len([m for m in frames if not m.is_rx and m.arbitration_id == vibrator]) == len(control_t) + 1
    decoded = [dbc.decode_message(m.arbitration_id, m.data) for m in sent]
    levels = np.array([d["level"] for d in decoded[:-1]])
    np.testing.assert_allclose(levels, control_u, atol=0.0005 + 1e-9)  # the DBC's 0.001 resolution
    assert all(d["mode"] == DAMPER_MODE_COMMANDED for d in decoded[:-1])
    assert decoded[-1]["mode"] == DAMPER_MODE_SAFE and decoded[-1]["level"] == 0.0
    # on the session's clock: the first command's time is the session's start
    t = np.array([m.timestamp for m in sent[:-1]])
    assert np.all(np.diff(t) >= 0)
    assert np.max(np.abs((t - t[0]) - (control_t - control_t[0]))) < 0.1
    for name in ("DAMPER_STATUS", "VIB_STATUS"):  # the ECUs report every 10 ms on the mock
        received = [m for m in frames if m.is_rx and m.arbitration_id == dbc.get_message_by_name(name).frame_id]
        assert len(received) >= 0.5 * (control_t[-1] - control_t[0]) / 0.01, name
        dbc.decode_message(received[0].arbitration_id, received[0].data)


def test_the_blf_replays_with_can_player(short_mock_run):
    proc = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c", "replay",
                           "--ignore-timestamps", str(short_mock_run / "can.blf")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("suffix", ["asc", "blf"])
def test_the_log_writer_round_trips_frames(tmp_path, suffix):
    status = np.zeros(rs.STATUS_SLOTS)
    log = CanLog(tmp_path / f"can.{suffix}", status)
    rows = np.zeros((3, len(rs.CAN_RING)))
    rows[:, 0] = [0.0, 0.001, 0.0015]  # time
    rows[:, 1] = [0, 0, 1]  # sent, sent, received
    rows[:, 2] = [0x100, 0x200, 0x101]
    rows[:, 3] = [8, 8, 8]
    rows[:, 4:12] = np.arange(24).reshape(3, 8)
    log.write(rows)
    log.close()
    back = list(can.LogReader(str(tmp_path / f"can.{suffix}")))
    assert [m.arbitration_id for m in back] == [0x100, 0x200, 0x101]
    assert [bool(m.is_rx) for m in back] == [False, False, True]
    assert bytes(back[2].data) == bytes(range(16, 24))
    assert back[1].timestamp - back[0].timestamp == pytest.approx(0.001, abs=1e-5)
