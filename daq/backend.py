"""The backend the real-time process talks to: the sensor board and the CAN devices as one device.

`read(timeout)` gives the samples that have arrived (and takes the devices' status frames; the
real-time loop does the two apart, `read_samples` and `poll_status`), `command(damping, displacement, enable)` sends
the damper command and the vibrator set-point, `health()` gathers every counter and the age of each
status. Which hardware is behind it is configuration only: the rig's ports, or the endpoints the
mock hardware's emulator reports (chosen in `rig`, the only package that knows both).
"""

from __future__ import annotations

from .can_protocol import DAMPER_MODE_COMMANDED, DAMPER_MODE_SAFE, DAMPER_STATUS, VIB_STATUS
from .config import DaqConfig
from .devices import CanDevices, Device, SampleBlock, SerialBoard


class RigBackend(Device):
    name = "rig backend"

    def __init__(self, config: DaqConfig, serial_url: str | None = None, can_port: int | None = None):
        super().__init__()
        self.board = SerialBoard(config.serial, url=serial_url)
        self.can = CanDevices(config.can, port=can_port)
        self.sample_rate_hz = config.serial.sample_rate_hz

    def _open(self) -> None:
        self.board.open()
        try:
            self.can.open()
        except Exception:
            self.board.close()
            raise

    def _close(self) -> None:
        try:
            if self.board.is_open:
                try:
                    self.board.stop()
                except Exception:  # noqa: BLE001 - closing anyway; the board may be gone
                    pass
        finally:
            self.board.close()
            self.can.close()

    def start(self) -> None:
        self.board.start(self.sample_rate_hz)

    def read(self, timeout_s: float = 0.0) -> SampleBlock:
        """The board's samples and the devices' status frames."""
        block = self.board.read(timeout_s)
        self.can.poll()
        return block

    def read_samples(self, timeout_s: float = 0.0) -> SampleBlock:
        """The board's samples only (a loop that takes the status frames with `poll_status` later)."""
        return self.board.read(timeout_s)

    def poll_status(self) -> int:
        """The devices' status frames that have arrived; returns how many were valid."""
        return self.can.poll()

    def command(self, damping: float, displacement_m: float, enable: bool, frame_seq: int = 0) -> None:
        """`frame_seq`: the sequence of the sensor frame the damping was computed from."""
        self.can.send_commands(damping, DAMPER_MODE_COMMANDED, frame_seq, displacement_m, enable)

    def safe(self) -> None:
        """Damper to its safe level and the vibrator disabled (it ramps down by itself)."""
        self.can.send_damper(0.0, DAMPER_MODE_SAFE)
        self.can.send_vibrator(0.0, False)

    def health(self) -> dict:
        return {"serial": self.board.health(), "can": self.can.health(),
                "damper_status_age_s": self.can.status_age_s(DAMPER_STATUS),
                "vibrator_status_age_s": self.can.status_age_s(VIB_STATUS)}
