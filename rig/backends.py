"""Choosing the hardware by configuration: `session.backend = "rig" | "mock"` (a registry, no `if`
chains in callers). The mock backend starts the emulator process and points the drivers at it."""

from __future__ import annotations

from daq.backend import RigBackend
from hil.emulator import EmulatorProcess

from .config import Config


class MockBackend(RigBackend):
    """The same drivers against the emulator, which this backend starts and stops."""

    def __init__(self, config: Config):
        self.emulator = EmulatorProcess(config.to_toml())
        ep = self.emulator.endpoints
        super().__init__(config.daq, serial_url=ep["serial_path"], can_port=ep["can_port"])

    def _close(self) -> None:
        try:
            super()._close()
        finally:
            self.emulator.stop()


def _rig(config: Config) -> RigBackend:
    return RigBackend(config.daq)


BACKENDS = {"rig": _rig, "mock": MockBackend}


def make_backend(config: Config) -> RigBackend:
    return BACKENDS[config.session.backend](config)
