"""Drivers of the rig's devices: the sensor board (serial) and the damper / vibrator (CAN).

In the spirit of python-can's BusABC: `Device` owns opening, closing, the context manager and the
health counters; each device overrides a small hook. Which device sits behind a driver is pure
configuration (a serial URL, a python-can interface and channel), so the mock hardware's emulator
and the real rig are driven by the same code.

Drivers never raise into the caller on bad bytes: they count them (bad CRCs, resynchronisations,
sequence gaps, counter jumps) and go on. Opening a port or a bus that is not there raises one
DeviceError that says which and why.
"""

from __future__ import annotations

import os
import select
import socket
import time
from dataclasses import asdict, dataclass

import numpy as np

from .can_protocol import (
    DAMPER_CMD,
    DAMPER_STATUS,
    VIB_SETPOINT,
    VIB_STATUS,
    CanCodec,
    MessageChecker,
)
from .config import CanConfig, SerialConfig
from .serial_frames import (
    CMD_SET_RATE,
    CMD_START,
    CMD_STOP,
    ChannelScaling,
    FrameDecoder,
    encode_command,
)


class DeviceError(Exception):
    """A device could not be opened or stopped answering."""


class Device:
    """Base of the drivers: lifecycle and context manager; subclasses implement `_open` / `_close`."""

    name = "device"

    def __init__(self) -> None:
        self.is_open = False

    def open(self) -> Device:
        if not self.is_open:
            self._open()
            self.is_open = True
        return self

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            self._close()

    def health(self) -> dict:
        raise NotImplementedError

    def _open(self) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class SampleBlock:
    """Samples decoded from the board: board time (s), sequence numbers, SI values (n x 6)."""

    board_time_s: np.ndarray
    sequence: np.ndarray
    values: np.ndarray
    received_monotonic: float


class SerialBoard(Device):
    """The sensor board through pyserial's serial_for_url: read with timeout 0, select and large reads."""

    name = "sensor board"

    def __init__(self, config: SerialConfig, url: str | None = None):
        super().__init__()
        self.config = config
        self.url = url or config.url
        if self.url == "auto":
            raise DeviceError("serial url is 'auto' but no emulator gave its port: set daq.serial.url")
        self.scaling = ChannelScaling(tuple(config.scale), tuple(config.offset))
        self.decoder = FrameDecoder()
        self.port = None
        self.bytes_read = 0
        self.acks: list[tuple[int, int]] = []

    def _open(self) -> None:
        import serial

        try:
            self.port = serial.serial_for_url(self.url, baudrate=self.config.baudrate, timeout=0)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise DeviceError(f"cannot open the sensor board at {self.url}: {exc}") from None

    def _close(self) -> None:
        if self.port is not None:
            try:
                self.port.close()
            finally:
                self.port = None

    def send_command(self, command: int, argument: int = 0) -> None:
        self.port.write(encode_command(command, argument))

    def start(self, rate_hz: float | None = None) -> None:
        self.send_command(CMD_SET_RATE, int(round(rate_hz or self.config.sample_rate_hz)))
        self.send_command(CMD_START)

    def stop(self) -> None:
        self.send_command(CMD_STOP)

    def _read_ready(self, fileno: int) -> bytes:
        """What a descriptor select() called readable holds: one os.read (pyserial's read loops over
        select and read again, a third of a tick's CPU here). Readable but empty is a port gone."""
        try:
            data = os.read(fileno, 1 << 16)
        except BlockingIOError:
            return b""
        except OSError as exc:
            raise DeviceError(f"the sensor board at {self.url} went away: {exc}") from None
        if not data:
            raise DeviceError(f"the sensor board at {self.url} went away (readable, but no data)")
        return data

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until bytes have arrived (or timeout_s has passed); True if they have."""
        import serial

        try:
            fileno = self.port.fileno()
        except (AttributeError, OSError, serial.SerialException):
            time.sleep(min(timeout_s, 0.0005))  # no descriptor (loop://): a short poll
            return self.port.in_waiting > 0
        ready, _, _ = select.select([fileno], [], [], max(timeout_s, 0.0))
        return bool(ready)

    def read(self, timeout_s: float = 0.0) -> SampleBlock:
        """Whatever has arrived (waiting up to timeout_s for the first byte), decoded and scaled."""
        import serial

        data = b""
        try:
            fileno = self.port.fileno()
        except (AttributeError, OSError, serial.SerialException):
            fileno = None  # e.g. loop:// has no descriptor: poll instead
        try:
            if fileno is not None:
                ready, _, _ = select.select([fileno], [], [], timeout_s)
                if ready:
                    data = self._read_ready(fileno)
            else:
                data = self.port.read(1 << 16)
                if not data and timeout_s > 0:
                    time.sleep(min(timeout_s, 0.001))
                    data = self.port.read(1 << 16)
        except serial.SerialException as exc:
            raise DeviceError(f"the sensor board at {self.url} went away: {exc}") from None
        now = time.monotonic()
        self.bytes_read += len(data)
        block = self.decoder.feed(data)
        self.acks.extend(block.acks)
        return SampleBlock(block.timestamp_us.astype(np.float64) * 1e-6, block.sequence,
                           self.scaling.to_si(block.counts), now)

    def health(self) -> dict:
        return {"bytes_read": self.bytes_read, **asdict(self.decoder.counters)}


@dataclass
class DeviceStatus:
    values: dict
    received_monotonic: float


def _damper_values(level: float, mode: int, frame_seq: int) -> dict:
    return {"level": min(max(level, 0.0), 1.0), "mode": mode, "frame_seq": frame_seq & 0xFFFF}


def _vibrator_values(displacement_m: float, enable: bool) -> dict:
    return {"displacement": displacement_m, "enable": int(enable)}


_HEX = tuple(f"{b:x}" for b in range(256))  # each byte's digits, formatted once (the tick formats 16)


def socketcand_send_text(frame_id: int, data: bytes) -> str:
    """socketcand's "send" command for a standard (11-bit) frame, as python-can's socketcand client
    writes it (its convert_can_message_to_ascii_message: the id in 3 upper-case hex digits, the
    length and each byte in hex without padding)."""
    if not 0 <= frame_id <= 0x7FF:
        raise ValueError(f"CAN id {frame_id:#x} is not a standard (11-bit) id")
    return f"< send {frame_id:03X} {len(data):X} {' '.join([_HEX[b] for b in data])} >"



class CanDevices(Device):
    """Damper ECU and vibrator controller on one python-can bus, built from the configuration."""

    name = "CAN bus"

    def __init__(self, config: CanConfig, port: int | None = None):
        super().__init__()
        self.config = config
        self.port = port if port is not None else config.port
        self.codec = CanCodec()
        self.checker = MessageChecker(self.codec)
        self.bus = None
        self._socket_send = None  # socketcand: its TCP socket's sendall (see send_together)
        self.counters = {DAMPER_CMD: 0, VIB_SETPOINT: 0}
        self.status: dict[str, DeviceStatus] = {}
        self.sent = 0
        # every frame sent and received, (time.monotonic(), received, arbitration id, data), while
        # a list: the real-time process moves them to the CAN log's ring each tick
        self.traffic: list | None = None

    def _bus_kwargs(self) -> dict:
        cfg = self.config
        if cfg.interface == "socketcand":
            if self.port == 0:
                raise DeviceError("CAN socketcand port is 0 but no emulator gave its port: set daq.can.port")
            # tcp_tune: TCP_NODELAY (and quick ACKs). Without it Nagle's algorithm held each tick's
            # second frame until the first was acknowledged: 5 ms median from frame to command at
            # the mock ECU against 0.4 ms read to sent inside the loop
            return {"interface": "socketcand", "channel": cfg.channel, "host": cfg.host, "port": self.port,
                    "tcp_tune": True}
        return {"interface": cfg.interface, "channel": cfg.channel, "bitrate": cfg.bitrate}

    def _open(self) -> None:
        import logging

        import can

        # python-can's socketcand client logs a warning for every TCP read that ends mid-message,
        # which is normal on a stream; real problems reach us as exceptions or as counted frames
        logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
        kwargs = self._bus_kwargs()
        try:
            self.bus = can.Bus(**kwargs)
        except Exception as exc:  # noqa: BLE001 - python-can raises many kinds; one clear error
            where = ", ".join(f"{k}={v}" for k, v in kwargs.items())
            raise DeviceError(f"cannot open the CAN bus ({where}): {exc}") from None
        sock = getattr(self.bus, "_SocketCanDaemonBus__socket", None)  # python-can < 5, pinned
        self._socket_send = sock.sendall if isinstance(sock, socket.socket) else None

    def _close(self) -> None:
        if self.bus is not None:
            try:
                self.bus.shutdown()
            finally:
                self.bus = None

    def _frame(self, name: str, values: dict) -> tuple[int, bytes]:
        """(arbitration id, data) of the message, its rolling counter advanced."""
        data = self.codec.encode(name, values, self.counters[name])
        self.counters[name] = (self.counters[name] + 1) & 0x0F
        return self.codec.frame_id(name), data

    def _send(self, name: str, values: dict) -> None:
        self.send_together([self._frame(name, values)])

    def send_together(self, frames: list[tuple[int, bytes]]) -> None:
        """Frames (arbitration id, data) of one tick. On socketcand (TCP) they go in one write: a
        loopback sendall costs tens of microseconds of the tick's CPU each. python-can has no batch
        send: the protocol text (`socketcand_send_text`, as its client writes it) goes straight to
        its bus's socket (python-can < 5, pinned), without a can.Message per frame and without its
        _tcp_send's debug message, formatted on every call, and TCP_QUICKACK set again after every
        write (a system call; quick ACKs are for what this end receives, and its recv sets them).
        A bus without that socket gets the frames one by one."""
        if self._socket_send is not None:
            self._socket_send("".join([socketcand_send_text(frame_id, data) for frame_id, data in frames])
                              .encode("ascii"))
        else:
            import can

            for frame_id, data in frames:
                self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
        self.sent += len(frames)
        if self.traffic is not None:
            now = time.monotonic()
            self.traffic.extend((now, False, frame_id, data) for frame_id, data in frames)

    def send_commands(self, level: float, mode: int, frame_seq: int, displacement_m: float, enable: bool) -> None:
        """The damper command and the vibrator set-point of one tick, sent together."""
        self.send_together([self._frame(DAMPER_CMD, _damper_values(level, mode, frame_seq)),
                            self._frame(VIB_SETPOINT, _vibrator_values(displacement_m, enable))])

    def send_damper(self, level: float, mode: int, frame_seq: int = 0) -> None:
        """`frame_seq`: the sensor frame the level was computed from (its sequence; the low 16 bits go)."""
        self._send(DAMPER_CMD, _damper_values(level, mode, frame_seq))

    def send_vibrator(self, displacement_m: float, enable: bool) -> None:
        self._send(VIB_SETPOINT, _vibrator_values(displacement_m, enable))

    def poll(self, timeout_s: float = 0.0) -> int:
        """Take every frame that has arrived; returns how many were valid."""
        valid = 0
        wait = timeout_s
        while True:
            msg = self.bus.recv(timeout=wait)
            if msg is None:
                return valid
            wait = 0.0
            data = bytes(msg.data)
            if self.traffic is not None:
                self.traffic.append((time.monotonic(), True, msg.arbitration_id, data))
            result = self.checker.check(msg.arbitration_id, data)
            if result is not None:
                name, values = result
                if name in (DAMPER_STATUS, VIB_STATUS):
                    self.status[name] = DeviceStatus(values, time.monotonic())
                    valid += 1

    def status_age_s(self, name: str, now: float | None = None) -> float:
        s = self.status.get(name)
        if s is None:
            return float("inf")
        return (time.monotonic() if now is None else now) - s.received_monotonic

    def health(self) -> dict:
        return {"sent": self.sent, **asdict(self.checker.counters)}
