"""`rig devices`: what is connected, and whether the configured devices answer, before any session.

`list_devices()` names the serial ports (pyserial's list_ports: USB vendor and product, serial
number) and the CAN channels python-can can detect. `probe(config)` opens the configured port and
bus and goes through the bring-up checks one by one, commanding nothing that moves: the sensor board
is asked to set its rate (its acknowledgement names the protocol version), to stream for a moment
(the rate is measured and the frames checked) and to stop; on CAN it only listens for the damper's
and the vibrator's status frames. Each check says what failed and how to fix it. On mock hardware
the emulator is started and probed the same way.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

from daq.can_protocol import DAMPER_STATUS, VIB_STATUS
from daq.devices import CanDevices, DeviceError, SerialBoard
from daq.serial_frames import CMD_SET_RATE, VERSION

from .backends import hardware_for
from .config import Config

ACK_TIMEOUT_S = 0.5
STREAM_S = 0.3  # 300 frames at 1 kHz: the rate to 0.3 %
STATUS_WAIT_S = 1.0
RATE_TOLERANCE = 0.05
# the interfaces a lab's CAN adapter is found by (python-can's virtual and UDP multicast buses are
# always "available" and say nothing about the hardware)
CAN_INTERFACES = ("socketcan", "pcan", "kvaser", "vector", "ixxat", "gs_usb", "nican", "neovi", "etas", "canalystii")


# every check, in order (a failed one skips those that need it)
PROBE_CHECKS = ("rates agree", "mock hardware", "serial port opens", "board answers", "board streams",
                "CAN bus opens", "damper ECU status", "damper ECU reports no fault", "vibrator controller status",
                "vibrator controller reports no fault")


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str
    fix: str = ""


def list_devices(detect_can: Callable[[], list[dict]] | None = None) -> dict[str, list[dict]]:
    """Serial ports and the CAN channels python-can finds (each interface python-can tries; those
    whose driver or hardware is absent are skipped by python-can itself)."""
    from serial.tools import list_ports

    ports = []
    for p in sorted(list_ports.comports(), key=lambda p: p.device):
        ports.append({"device": p.device, "description": p.description or "",
                      "usb": f"{p.vid:04x}:{p.pid:04x}" if p.vid is not None and p.pid is not None else "",
                      "serial_number": p.serial_number or "", "manufacturer": p.manufacturer or ""})
    if detect_can is None:
        def detect_can():
            import logging

            import can

            # python-can logs a warning for every vendor library that is not installed
            previous = logging.getLogger("can").level
            logging.getLogger("can").setLevel(logging.CRITICAL)
            try:
                return can.detect_available_configs(interfaces=list(CAN_INTERFACES))
            finally:
                logging.getLogger("can").setLevel(previous)

    try:
        channels = [{"interface": str(c.get("interface", "")), "channel": str(c.get("channel", ""))}
                    for c in detect_can()]
    except Exception as exc:  # noqa: BLE001 - a broken driver must not hide the serial ports
        channels = [{"interface": "?", "channel": f"detection failed: {exc}"}]
    return {"serial": ports, "can": channels}


def probe(config: Config, progress: Callable[[Check], None] | None = None) -> list[Check]:
    """The bring-up checks, in order; a failed check skips those that need it."""
    checks: list[Check] = []

    def add(check: Check) -> Check:
        checks.append(check)
        if progress is not None:
            progress(check)
        return check

    rate = config.daq.serial.sample_rate_hz
    if rate != round(rate) or rate != config.session.sample_rate_hz:
        add(Check("rates agree", False, f"the board's daq.serial.sample_rate_hz is {rate:g} Hz and the session's "
                  f"session.sample_rate_hz {config.session.sample_rate_hz:g} Hz",
                  "set both to the same whole number of Hz"))
    else:
        add(Check("rates agree", True, f"board and session at {rate:g} Hz"))
    hardware = hardware_for(config)
    started = time.monotonic()
    try:
        try:
            endpoints = hardware.start()
        except Exception as exc:  # noqa: BLE001 - the emulator's own error, said as a check
            add(Check("mock hardware", False, f"the emulator did not start: {exc}", "see the error above"))
            return checks
        if hardware.emulator is not None:
            add(Check("mock hardware", True, f"emulator started in {time.monotonic() - started:.1f} s"))
        # the CAN checks run while the board streams: the emulator's ECUs answer while its plant runs
        _probe_board(config, endpoints, add)
    finally:
        hardware.stop()
    return checks


def _probe_board(config: Config, endpoints: dict, add) -> None:
    scfg = config.daq.serial
    serial_path = endpoints.get("serial_path")
    board = SerialBoard(scfg, url=serial_path)
    where = serial_path or scfg.url
    try:
        board.open()
    except DeviceError as exc:
        add(Check("serial port opens", False, str(exc),
                  f"is the board plugged in? `rig devices` lists the ports; set daq.serial.url (now {scfg.url!r}); "
                  "on Linux the user needs the dialout group"))
        _probe_can(config, endpoints, add)
        return
    add(Check("serial port opens", True, f"{where} at {scfg.baudrate} baud"))
    try:
        rate = int(round(scfg.sample_rate_hz))
        board.send_command(CMD_SET_RATE, rate)
        ack = _wait_ack(board, CMD_SET_RATE)
        if ack is None:
            add(Check("board answers", False, f"no acknowledgement of set-rate within {ACK_TIMEOUT_S:g} s",
                      "is the board flashed with the rig firmware (docs/hardware.md)? does daq.serial.baudrate "
                      "match the firmware's?"))
            _probe_can(config, endpoints, add)
            return
        if ack != 0:
            add(Check("board answers", False, f"the board refused {rate} Hz (result {ack})",
                      "set daq.serial.sample_rate_hz to a rate the firmware supports"))
            _probe_can(config, endpoints, add)
            return
        add(Check("board answers", True, f"protocol version {VERSION}, rate {rate} Hz accepted"))
        board.start(scfg.sample_rate_hz)
        frames0 = board.decoder.counters.frames
        bad0 = board.decoder.counters.bad_crc
        t0 = time.monotonic()
        while time.monotonic() - t0 < STREAM_S:
            board.read(0.01)
        elapsed = time.monotonic() - t0
        frames = board.decoder.counters.frames - frames0
        measured = frames / elapsed
        bad = board.decoder.counters.bad_crc - bad0
        ok = abs(measured - scfg.sample_rate_hz) <= RATE_TOLERANCE * scfg.sample_rate_hz and bad == 0
        add(Check("board streams", ok, f"{frames} frames in {elapsed:.2f} s = {measured:.0f} /s "
                  f"(configured {scfg.sample_rate_hz:g}), {bad} with a bad CRC",
                  "" if ok else "a rate far off: the firmware's timer or the baud rate is too low for the rate; "
                                "bad CRCs: cable, ground, or baud rate"))
        _probe_can(config, endpoints, add)
        board.stop()
    finally:
        board.close()


def _wait_ack(board: SerialBoard, command: int) -> int | None:
    deadline = time.monotonic() + ACK_TIMEOUT_S
    while time.monotonic() < deadline:
        board.read(0.02)
        for cmd, result in board.acks:
            if cmd == command:
                board.acks.clear()
                return int(result)
    return None


def _probe_can(config: Config, endpoints: dict, add) -> None:
    ccfg = config.daq.can
    port = endpoints.get("can_port") or ccfg.port
    if ccfg.interface == "socketcand" and port:
        # python-can's socketcand client retries a refused connection for 10 s; a plain connect
        # says at once whether anything listens there
        try:
            socket.create_connection((ccfg.host, port), timeout=1.0).close()
        except OSError as exc:
            add(Check("CAN bus opens", False, f"no socketcand server at {ccfg.host}:{port} ({exc})",
                      "start socketcand on the CAN host, or set daq.can.host / port"))
            return
    can_devices = CanDevices(ccfg, port=endpoints.get("can_port"))
    try:
        can_devices.open()
    except DeviceError as exc:
        add(Check("CAN bus opens", False, str(exc),
                  f"set daq.can.interface / channel / bitrate (now {ccfg.interface} {ccfg.channel} {ccfg.bitrate}); "
                  f"socketcan: `ip link set {ccfg.channel} up type can bitrate {ccfg.bitrate}`"))
        return
    try:
        add(Check("CAN bus opens", True, f"{ccfg.interface} {ccfg.channel}"))
        deadline = time.monotonic() + STATUS_WAIT_S
        while time.monotonic() < deadline and not all(n in can_devices.status for n in (DAMPER_STATUS, VIB_STATUS)):
            can_devices.poll(0.02)
        for name, who in ((DAMPER_STATUS, "damper ECU"), (VIB_STATUS, "vibrator controller")):
            status = can_devices.status.get(name)
            if status is None:
                add(Check(f"{who} status", False, f"no {name} within {STATUS_WAIT_S:g} s",
                          f"is the {who} powered and on this bus? same bitrate ({ccfg.bitrate})? "
                          "is the bus terminated (120 ohm at both ends)?"))
                continue
            add(Check(f"{who} status", True, f"{name} received"))
            problems = _status_problems(name, status.values)
            add(Check(f"{who} reports no fault", not problems, "; ".join(problems) or "no fault flags",
                      "" if not problems else f"see the {who}'s own diagnostics (docs/hardware.md, section 3)"))
    finally:
        can_devices.close()


# fault bits of the status frames (daq/data/rig.dbc); bit 0 of both is "no command lately", which is
# what a device at rest reports while the probe commands nothing
DAMPER_FAULTS = {1: "valve overcurrent", 2: "valve open circuit"}
VIBRATOR_FAULTS = {1: "stroke limit", 2: "overload"}


def _status_problems(name: str, values: dict) -> list[str]:
    bits = DAMPER_FAULTS if name == DAMPER_STATUS else VIBRATOR_FAULTS
    faults = int(values.get("faults", 0))
    problems = [label for bit, label in bits.items() if faults & (1 << bit)]
    if name == VIB_STATUS and int(values.get("interlock", 0)):
        problems.append("the interlock is open (the rig's safety circuit)")
    return problems
