"""The emulator in its own process, driven through the real drivers: the serial board on its pty and
python-can's socketcand client on its CAN server."""

from __future__ import annotations

import time

import numpy as np
import pytest

from daq.can_protocol import DAMPER_FAULT_OVERCURRENT, DAMPER_FAULT_TIMEOUT, DAMPER_STATUS, VIB_STATUS
from daq.devices import CanDevices, DeviceError, SerialBoard
from hil.emulator import EmulatorProcess
from rig.config import load_config

from .conftest import CONFIGS

pytestmark = pytest.mark.timeout(90)


@pytest.fixture(scope="module")
def rig():
    config = load_config(CONFIGS / "mock.toml")
    emu = EmulatorProcess(config.to_toml())
    board = SerialBoard(config.daq.serial, url=emu.endpoints["serial_path"]).open()
    can = CanDevices(config.daq.can, port=emu.endpoints["can_port"]).open()
    board.start()
    yield emu, board, can
    can.close()
    board.close()
    emu.stop()
    assert not emu.process.is_alive()


def run_for(board, can, seconds, damper=None, vibrator=None):
    """Read frames and keep commanding for a while; returns the blocks read."""
    blocks = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        blocks.append(board.read(0.005))
        if damper is not None:
            can.send_damper(damper, 1)
        if vibrator is not None:
            can.send_vibrator(vibrator, True)
        can.poll()
    return blocks


def test_frames_arrive_in_order_at_the_rate(rig):
    emu, board, can = rig
    run_for(board, can, 0.3)  # settle
    before = board.decoder.counters.frames
    t0 = time.monotonic()
    blocks = run_for(board, can, 1.5)
    elapsed = time.monotonic() - t0
    seq = np.concatenate([b.sequence for b in blocks]).astype(np.int64)
    assert np.all(np.diff(seq) == 1)
    got = board.decoder.counters.frames - before
    assert got == pytest.approx(elapsed * 1000.0, rel=0.1)
    stamps = np.concatenate([b.board_time_s for b in blocks])
    np.testing.assert_allclose(np.diff(stamps), 1e-3, atol=1e-6)  # the board's clock: one frame per sample
    assert board.decoder.counters.bad_crc == 0


def test_damper_command_comes_back_in_the_status_and_silence_gives_the_safe_level(rig):
    emu, board, can = rig
    run_for(board, can, 0.4, damper=0.8)
    status = can.status[DAMPER_STATUS].values
    assert status["level_actual"] == pytest.approx(0.8, abs=0.01)
    assert status["faults"] & DAMPER_FAULT_TIMEOUT == 0
    run_for(board, can, 0.4)  # no more commands
    status = can.status[DAMPER_STATUS].values
    assert status["faults"] & DAMPER_FAULT_TIMEOUT
    assert status["level_actual"] == pytest.approx(0.5, abs=0.01)  # the configured safe level


def test_a_misspelt_fault_is_an_error_not_a_fault_never_injected(rig):
    emu, board, can = rig
    with pytest.raises(ValueError, match="unknown fault 'can_silence'.*can_silent"):
        emu.inject(can_silence=True)
    emu.inject(can_silent=False)  # a known one still goes


def test_vibrator_follows_and_ramps_down_on_interlock(rig):
    emu, board, can = rig
    run_for(board, can, 0.5, vibrator=0.01)
    assert can.status[VIB_STATUS].values["displacement_actual"] == pytest.approx(0.01, abs=5e-4)
    emu.inject(interlock=True)
    run_for(board, can, 0.2, vibrator=0.01)
    assert can.status[VIB_STATUS].values["interlock"] == 1
    moving = can.status[VIB_STATUS].values["displacement_actual"]
    assert 0.0 < moving < 0.0099  # ramping (stroke / 1 s), not stepping
    run_for(board, can, 0.4, vibrator=0.01)
    assert abs(can.status[VIB_STATUS].values["displacement_actual"]) < 1e-4
    emu.inject(interlock=False)


def test_corruption_and_drops_are_detected(rig):
    emu, board, can = rig
    c = board.decoder.counters
    bad0, missed0 = c.bad_crc + c.bad_header, c.frames_missed
    emu.inject(corrupt_fraction=0.05, drop_fraction=0.05)
    run_for(board, can, 1.0)
    emu.inject(corrupt_fraction=0.0, drop_fraction=0.0)
    assert c.bad_crc + c.bad_header - bad0 > 10
    assert c.frames_missed - missed0 > 10


def test_a_stalled_stream_and_a_silent_bus_are_seen(rig):
    emu, board, can = rig
    emu.inject(stall=True, can_silent=True)
    time.sleep(0.1)
    run_for(board, can, 0.05)
    before = board.decoder.counters.frames
    run_for(board, can, 0.5)
    assert board.decoder.counters.frames == before
    assert can.status_age_s(DAMPER_STATUS) > 0.4
    emu.inject(stall=False, can_silent=False)
    run_for(board, can, 0.3)
    assert board.decoder.counters.frames > before
    assert can.status_age_s(DAMPER_STATUS) < 0.1


def test_a_damper_fault_flag_is_reported(rig):
    emu, board, can = rig
    emu.inject(damper_faults=DAMPER_FAULT_OVERCURRENT)
    run_for(board, can, 0.3, damper=0.9)
    status = can.status[DAMPER_STATUS].values
    assert status["faults"] & DAMPER_FAULT_OVERCURRENT
    assert status["level_actual"] == pytest.approx(0.5, abs=0.01)  # it went to its safe level
    emu.inject(damper_faults=0)


def test_sensor_noise_and_offset_show_in_the_signals(rig):
    emu, board, can = rig
    run_for(board, can, 0.3)
    before = np.vstack([b.values for b in run_for(board, can, 0.3)])  # at rest (friction may hold a deflection)
    emu.inject(noise_std=[0.0, 0.5, 0.0, 0.0, 0.0, 0.0], offset=[0.0, 0.0, 0.0, 0.0, 0.001, 0.0])
    run_for(board, can, 0.2)
    values = np.vstack([b.values for b in run_for(board, can, 0.5)])
    emu.inject(noise_std=[0.0] * 6, offset=[0.0] * 6)
    # the plant may still be moving a little: compare variances and the resting vibrator's channel
    assert np.var(values[:, 1]) - np.var(before[:, 1]) == pytest.approx(0.25, rel=0.3)
    assert np.mean(values[:, 4]) - np.mean(before[:, 4]) == pytest.approx(0.001, abs=2e-5)


def test_opening_what_is_not_there_gives_one_clear_error():
    config = load_config(CONFIGS / "mock.toml")
    with pytest.raises(DeviceError, match="/dev/does-not-exist"):
        SerialBoard(config.daq.serial, url="/dev/does-not-exist").open()
    with pytest.raises(DeviceError, match="CAN bus"):
        CanDevices(config.daq.can, port=1).open()  # nothing listens on port 1


def test_delayed_frames_arrive_later_and_truth_is_published(rig):
    from daq.ring import RingConsumer

    emu, board, can = rig
    truth = RingConsumer(emu.endpoints["truth_ring"])
    try:
        run_for(board, can, 0.3)
        emu.inject(delay_s=0.2)
        time.sleep(0.05)
        board.read(0.0)
        t0 = time.monotonic()
        first = None
        while time.monotonic() - t0 < 1.0 and first is None:
            if len(board.read(0.005).sequence) == 0:
                continue
            first = time.monotonic() - t0
        emu.inject(delay_s=0.0)
        assert first is not None and first > 0.1  # nothing came for about the delay
        blocks = truth.pop()
        assert blocks, "no truth blocks"
        cols = emu.endpoints["truth_columns"]
        rows = np.vstack(blocks)
        assert np.all(np.diff(rows[:, cols.index("time_s")]) > 0)
        assert np.all(np.isfinite(rows[:, cols.index("a_wheel")]))
    finally:
        truth.close()


def test_the_mock_backend_is_chosen_by_configuration_and_cleans_up():
    from rig.backends import make_backend

    config = load_config(CONFIGS / "mock.toml")
    backend = make_backend(config)
    with backend:
        backend.start()
        got = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:
            got += len(backend.read(0.005).sequence)
            backend.command(0.3, 0.0, True)
        health = backend.health()
        assert got > 300
        assert health["serial"]["bad_crc"] == 0 and health["damper_status_age_s"] < 0.1
        backend.safe()
    assert not backend.emulator.process.is_alive()


def test_the_rig_backend_says_which_port_is_missing():
    from rig.backends import make_backend

    config = load_config(CONFIGS / "rig.toml", ["daq.serial.url=/dev/ttyRIG-NOT-HERE"])
    with pytest.raises(DeviceError, match="ttyRIG-NOT-HERE"):
        make_backend(config).open()
