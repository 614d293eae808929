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
    for name in bring_up.PROBE_CHECKS:
        assert f"ok   {name}" in out, name
    assert f"{len(bring_up.PROBE_CHECKS)} of {len(bring_up.PROBE_CHECKS)} checks passed" in out


def test_nothing_connected_says_which_check_failed_and_how_to_fix_it(tmp_path, capsys):
    args = ["devices", "--probe", "--set", 'session.backend="rig"', "--set", f'daq.serial.url="{tmp_path}/ttyUSB9"',
            "--set", "daq.can.port=1"]  # socketcand on 127.0.0.1:1, where nothing listens
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "FAIL serial port opens" in out and "fix: is the board plugged in?" in out
    assert "FAIL CAN bus opens" in out
    assert "first failure: serial port opens" in out
    assert "not reached: board answers, board streams" in out  # what the failures kept from running


def test_rates_that_disagree_fail_the_probe(capsys):
    assert main(["devices", "--probe", "--set", 'session.backend="rig"', "--set", "daq.serial.url=\"/nonexistent\"",
                 "--set", "daq.serial.sample_rate_hz=999.5", "--set", "daq.can.port=1"]) == 1
    assert "FAIL rates agree" in capsys.readouterr().out


def test_status_fault_flags_are_problems_but_a_device_at_rest_is_not():
    from daq.can_protocol import DAMPER_STATUS, VIB_STATUS

    assert bring_up._status_problems(DAMPER_STATUS, {"faults": 0b001}) == []  # no command lately: at rest
    assert bring_up._status_problems(DAMPER_STATUS, {"faults": 0b110}) == ["valve overcurrent", "valve open circuit"]
    assert bring_up._status_problems(VIB_STATUS, {"faults": 0, "interlock": 1}) == [
        "the interlock is open (the rig's safety circuit)"]
    assert bring_up._status_problems(VIB_STATUS, {"faults": 0b100, "interlock": 0}) == ["overload"]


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
