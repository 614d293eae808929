"""`rig devices`: the bring-up checklist on mock hardware, and what it says when nothing answers."""

from __future__ import annotations

import os

import pytest

from rig import bring_up
from rig.cli import main


@pytest.mark.timeout(180)  # the emulator compiles the plant on a cold numba cache (its own 60 s wait)
def test_probe_on_mock_hardware_passes_every_check(capsys):
    assert main(["devices", "--probe"]) == 0
    out = capsys.readouterr().out
    for name in ("mock hardware", "serial port opens", "board answers", "board streams", "CAN bus opens",
                 "damper ECU status", "vibrator controller status"):
        assert f"ok   {name}" in out, name
    assert "7 of 7 checks passed" in out


def test_nothing_connected_says_which_check_failed_and_how_to_fix_it(tmp_path, capsys):
    args = ["devices", "--probe", "--set", 'session.backend="rig"', "--set", f'daq.serial.url="{tmp_path}/ttyUSB9"',
            "--set", "daq.can.port=1"]  # socketcand on 127.0.0.1:1, where nothing listens
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "FAIL serial port opens" in out and "fix: is the board plugged in?" in out
    assert "FAIL CAN bus opens" in out
    assert "first failure: serial port opens" in out


def test_a_port_with_no_board_behind_fails_at_the_answer(capsys):
    controller, terminal = os.openpty()  # a port that opens, with nothing that speaks the protocol
    try:
        args = ["devices", "--probe", "--set", 'session.backend="rig"', "--set",
                f'daq.serial.url="{os.ttyname(terminal)}"', "--set", "daq.can.port=1"]
        assert main(args) == 1
    finally:
        os.close(controller)
        os.close(terminal)
    out = capsys.readouterr().out
    assert "ok   serial port opens" in out
    assert "FAIL board answers" in out and "rig firmware" in out


def test_a_broken_can_driver_does_not_hide_the_serial_ports():
    def broken():
        raise OSError("driver crashed")

    found = bring_up.list_devices(detect_can=broken)
    assert isinstance(found["serial"], list)
    assert found["can"][0]["channel"].startswith("detection failed: driver crashed")
