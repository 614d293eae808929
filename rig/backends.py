"""Choosing the hardware by configuration: `session.backend = "rig" | "mock"`, one registry that the
supervisor uses. A backend is the hardware side of a session: what must be started for the drivers
to have something to open, and the endpoints they open (the real-time process opens them itself).
The lab's rig needs nothing started (the drivers open the configured port and bus); the mock starts
the emulator process and points the drivers at it."""

from __future__ import annotations

from daq.backend import RigBackend
from hil.emulator import EmulatorProcess

from .config import Config


class RigHardware:
    """The lab's devices: the configured serial port and CAN bus, nothing to start."""

    emulator = None

    def __init__(self, config: Config, ctx=None):
        self.config = config

    def start(self) -> dict:
        return {}

    def stop(self) -> None:
        pass


class MockHardware:
    """The emulator process: the sensor board, the damper ECU and the vibrator controller on a
    simulated plant, plus the plant's own states (the truth ring) for the session file."""

    def __init__(self, config: Config, ctx=None):
        self.config = config
        self.ctx = ctx
        self.emulator: EmulatorProcess | None = None

    def start(self) -> dict:
        self.emulator = EmulatorProcess(self.config.to_toml(), ctx=self.ctx)
        return self.emulator.endpoints

    def stop(self) -> None:
        if self.emulator is not None:
            self.emulator.stop()


BACKENDS = {"rig": RigHardware, "mock": MockHardware}


def hardware_for(config: Config, ctx=None) -> RigHardware | MockHardware:
    """`ctx`: the multiprocessing context a process it starts is started with (spawn without one)."""
    return BACKENDS[config.session.backend](config, ctx)


class LocalBackend(RigBackend):
    """Drivers and their hardware in one process (tools and tests): the hardware is started with the
    drivers and stopped when they close."""

    def __init__(self, config: Config):
        self.hardware = hardware_for(config)
        endpoints = self.hardware.start()
        self.emulator = self.hardware.emulator
        super().__init__(config.daq, endpoints.get("serial_path"), endpoints.get("can_port"))

    def _close(self) -> None:
        try:
            super()._close()
        finally:
            self.hardware.stop()


def make_backend(config: Config) -> RigBackend:
    return LocalBackend(config)
