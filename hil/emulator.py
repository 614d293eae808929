"""The mock hardware: a process that integrates the plant against the wall clock and speaks the rig's
wire protocols — sensor frames on a pseudo-terminal, CAN through a socketcand server on 127.0.0.1.

The service opens the pty's slave path with its ordinary serial driver and the CAN server with
python-can's `socketcand` interface, so the drivers, codecs and timing paths under test are the real
ones. The loop runs at the sample rate on absolute deadlines (no drift); when it wakes late it steps
the plant through every sample it owes (the physical world does not wait) and counts the lateness.

Fault injection, from tests through `EmulatorProcess.inject(...)`: drop / corrupt a fraction of the
serial frames or flip their bits at a bit-error rate, stall the stream, hold it and release it in a
burst, run the board's clock fast or slow, stop answering on CAN, set damper fault flags, raise the
vibrator interlock, add sensor noise and offsets.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
import tty
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from daq.can_protocol import DAMPER_STATUS, VIB_STATUS, CanCodec
from daq.config import DaqConfig
from daq.parent import ParentWatch, leave_interrupts_to_the_supervisor
from daq.realtime import try_realtime
from daq.ring import RingProducer
from daq.serial_frames import (
    CMD_SET_RATE,
    CMD_START,
    CMD_STOP,
    COMMAND_SIZE,
    SYNC,
    TYPE_ACK,
    ChannelScaling,
    decode_command,
    encode_frame,
)

from . import plant_kernel as pk
from .device_latency import DeviceLatency
from .device_models import DamperEcu, VibratorController
from .emulator_config import EmulatorConfig
from .plant import Plant
from .plant_config import PlantConfig
from .sensors import SensorChain, SensorConfig
from .socketcand_server import SocketcandServer

SIGNAL_COLUMNS = (pk.O_A_BODY, pk.O_A_WHEEL, pk.O_DEFL_SUSP, pk.O_DEFL_TYRE, pk.O_X_INPUT)
# the plant's truth, published per sample on a shared-memory ring: the board's sequence number and
# time, the set-point the vibrator followed, the damper command applied, then every plant output
TRUTH_COLUMNS = ("sequence", "time_s", "setpoint_m", "damper_command") + pk.OUTPUTS
TRUTH_BLOCK_ROWS = 100
PTY_BACKLOG = 1 << 16  # bytes kept for a reader that is behind


@dataclass
class Faults:
    drop_fraction: float = 0.0
    corrupt_fraction: float = 0.0
    bit_error_rate: float = 0.0  # every bit of every frame on the wire flips with this probability
    rate_scale: float = 1.0  # the board's sample clock runs this much fast (>1) or slow (<1)
    delay_s: float = 0.0  # every frame leaves this much later (a slow link, a busy board)
    hold_s: float = 0.0  # once: the frames of the next hold_s are held, then leave in one burst (a hiccup)
    stall: bool = False
    can_silent: bool = False
    damper_faults: int = 0
    interlock: bool = False
    noise_std: list | None = None
    offset: list | None = None


class Emulator:
    """Everything of the mock hardware in one object; `run()` is its real-time loop."""

    def __init__(self, plant_config: PlantConfig, emulator: EmulatorConfig, daq: DaqConfig, sample_rate_hz: float,
                 control=None, sensors: SensorConfig | None = None):
        self.fs = float(sample_rate_hz)
        self.dt = 1.0 / self.fs
        self.plant = Plant(plant_config, self.fs, initial_damping=emulator.damper_safe_level)
        self.cfg = emulator
        self.codec = CanCodec()
        self.damper = DamperEcu(self.codec, emulator.damper_safe_level, emulator.damper_timeout_s)
        self.vibrator = VibratorController(self.codec, plant_config.vibrator.stroke_m, emulator.vibrator_timeout_s,
                                           emulator.vibrator_ramp_s)
        self.scaling = ChannelScaling(tuple(daq.serial.scale), tuple(daq.serial.offset))
        self.master, slave = os.openpty()
        tty.setraw(slave)  # raw at once: in cooked mode no frame survives (platform notes)
        self.slave_path = os.ttyname(slave)
        self._slave = slave  # kept open so the pty lives while the service (re)opens it
        os.set_blocking(self.master, False)
        self.server = SocketcandServer("127.0.0.1", daq.can.port, daq.can.channel)
        self.control = control
        self.faults = Faults(noise_std=list(emulator.noise_std), offset=list(emulator.offset))
        self.rng = np.random.default_rng(emulator.seed)
        self.sensors = SensorChain(sensors or SensorConfig())  # the rig's transducers and ADCs
        self.streaming = False
        self.sequence = 0
        self.sample = 0
        self.rate_phase = 0.0
        self.command_buffer = bytearray()
        self.counters = {"frames_sent": 0, "frames_dropped": 0, "frames_corrupted": 0, "pty_full": 0,
                         "late_wakeups": 0, "samples_caught_up": 0, "longest_stall_ms": 0.0}
        self.out = np.empty((1, pk.N_OUT))
        self.running = True
        self.delayed: deque[tuple[float, bytes, int]] = deque()  # (due, frame, sequence)
        self.latency = DeviceLatency(self.dt)  # frame written -> its command received
        self.hold_until = 0.0
        self.pty_pending = bytearray()
        self.truth = RingProducer(64, TRUTH_BLOCK_ROWS, len(TRUTH_COLUMNS))
        self.truth_block = np.zeros((TRUTH_BLOCK_ROWS, len(TRUTH_COLUMNS)))
        # compile the plant kernel now, not on the first tick of the real-time loop
        rest = self.plant.state.copy()
        self.plant.step(np.zeros(1), np.zeros(1), self.out)
        self.plant.state = rest

    @property
    def endpoints(self) -> dict:
        return {"serial_path": self.slave_path, "can_port": self.server.port, "pid": os.getpid(),
                "truth_ring": self.truth.name, "truth_columns": TRUTH_COLUMNS}

    # --- one sample of the world -----------------------------------------------------------------
    def _host_commands(self) -> None:
        try:
            data = os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return
        self.command_buffer += data
        while True:
            start = self.command_buffer.find(SYNC)
            if start < 0 or len(self.command_buffer) - start < COMMAND_SIZE:
                if start < 0:
                    self.command_buffer.clear()
                return
            frame = bytes(self.command_buffer[start:start + COMMAND_SIZE])
            decoded = decode_command(frame)
            if decoded is None:
                del self.command_buffer[:start + 1]
                continue
            del self.command_buffer[:start + COMMAND_SIZE]
            command, argument = decoded
            result = 0
            if command == CMD_START:
                self.streaming = True
            elif command == CMD_STOP:
                self.streaming = False
            elif command == CMD_SET_RATE:
                result = 0 if abs(argument - self.fs) < 0.5 else 1  # the emulated board runs at the plant's rate
            else:
                result = 2
            self._write(encode_frame(0, 0, [command, result, 0, 0, 0, 0], frame_type=TYPE_ACK))

    def _write(self, frame: bytes, sequence: int | None = None) -> bool:
        """Queue a frame for the pty and write what it takes; a frame is never cut by the emulator
        itself. When the reader falls behind by more than PTY_BACKLOG, whole frames are dropped
        (like a UART overrun, but countable) and show up as sequence gaps."""
        accepted = len(self.pty_pending) <= PTY_BACKLOG
        if accepted:
            self.pty_pending += frame
            if sequence is not None:  # a sample frame (not an acknowledgement)
                self.latency.frame_written(sequence, time.monotonic())
        else:
            self.counters["pty_full"] += 1
        if self.pty_pending:
            try:
                del self.pty_pending[:os.write(self.master, self.pty_pending)]
            except BlockingIOError:
                pass
        return accepted

    def _control(self) -> None:
        if self.control is None:
            return
        while True:
            try:
                if not self.control.poll():
                    return
                msg = self.control.recv()
            except (EOFError, OSError):  # whoever controlled us is gone: run out the orphan's grace time
                self.control = None
                return
            if msg.get("stop"):
                self.running = False
            for key, value in msg.items():
                if hasattr(self.faults, key):
                    setattr(self.faults, key, value)
            self.damper.injected_faults = int(self.faults.damper_faults)
            self.vibrator.interlock = bool(self.faults.interlock)
            self.server.silent = bool(self.faults.can_silent)

    def step_sample(self, now_s: float) -> None:
        if self.faults.hold_s > 0:
            self.hold_until, self.faults.hold_s = now_s + self.faults.hold_s, 0.0
        self._bus(now_s)
        u = self.damper.applied_level(now_s)
        r = self.vibrator.setpoint(now_s, self.dt)
        row = self.plant.step(np.array([r]), np.array([u]), self.out)[0]
        self.sample += 1
        i = (self.sample - 1) % TRUTH_BLOCK_ROWS
        self.truth_block[i, :4] = (self.sequence, now_s, r, u)
        self.truth_block[i, 4:] = row
        if i == TRUTH_BLOCK_ROWS - 1:
            self.truth.push(self.truth_block)
        self.rate_phase += self.faults.rate_scale
        frames_due = int(self.rate_phase)
        self.rate_phase -= frames_due
        if self.streaming and not self.faults.stall:
            for _ in range(frames_due):
                self._send_sample(row, now_s)
        while self.delayed and self.delayed[0][0] <= now_s:
            _, frame, sequence = self.delayed.popleft()
            if self._write(frame, sequence):
                self.counters["frames_sent"] += 1
        every = max(1, int(round(self.cfg.status_period_s * self.fs)))
        if self.sample % every == 0:
            state = self.plant.state
            self.server.send(self.codec.frame_id(DAMPER_STATUS),
                             self.damper.status_frame(now_s, float(state[pk.S_VALVE])))
            self.server.send(self.codec.frame_id(VIB_STATUS),
                             self.vibrator.status_frame(now_s, float(state[pk.S_X_VIB])))

    def _bus(self, now_s: float) -> None:
        """Every CAN frame that has arrived, to the ECUs; commands stamped as received."""
        frames = self.server.poll()
        received = time.monotonic()
        for can_id, data in frames:
            frame_seq = self.damper.on_frame(can_id, data, now_s)
            if frame_seq is not None:
                self.latency.command_received(frame_seq, received)
            self.vibrator.on_frame(can_id, data, now_s)

    def _send_sample(self, row: np.ndarray, now_s: float) -> None:
        """One frame of the board: the sensors now, numbered, with the faults injected on the way."""
        values = np.zeros(6)
        values[:5] = self.sensors.measure(row[None, list(SIGNAL_COLUMNS)])[0]
        noise = self.faults.noise_std
        if any(noise):
            values += self.rng.normal(0.0, 1.0, 6) * np.asarray(noise)
        values += np.asarray(self.faults.offset)
        sequence = self.sequence
        frame = encode_frame(sequence, int(round(self.sample * self.dt * 1e6)),
                             self.scaling.to_counts(values[None, :])[0])
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF  # a dropped frame leaves a sequence gap
        if self.faults.drop_fraction and self.rng.random() < self.faults.drop_fraction:
            self.counters["frames_dropped"] += 1
        else:
            if self.faults.corrupt_fraction and self.rng.random() < self.faults.corrupt_fraction:
                b = bytearray(frame)
                b[int(self.rng.integers(2, len(b)))] ^= 1 << int(self.rng.integers(0, 8))
                frame = bytes(b)
                self.counters["frames_corrupted"] += 1
            if self.faults.bit_error_rate:
                frame = self._flip_bits(frame, self.faults.bit_error_rate)
            if self.faults.delay_s > 0 or self.delayed or now_s < self.hold_until:
                self.delayed.append((max(now_s + self.faults.delay_s, self.hold_until), frame, sequence))
            elif self._write(frame, sequence):
                self.counters["frames_sent"] += 1

    def _flip_bits(self, frame: bytes, ber: float) -> bytes:
        n = int(self.rng.binomial(8 * len(frame), ber))
        if not n:
            return frame
        b = bytearray(frame)
        for bit in self.rng.choice(8 * len(frame), size=n, replace=False):
            b[bit >> 3] ^= 1 << (bit & 7)
        self.counters["frames_corrupted"] += 1
        return bytes(b)

    # --- the loop ------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None, orphan_grace_s: float = 15.0) -> None:
        """`orphan_grace_s`: how long the hardware lives on once the supervisor is gone (killed
        outright), so the real-time process can still taper and command the safe states."""
        start = time.monotonic()
        self.counters["started_monotonic"] = start
        k = 0
        parent = ParentWatch()
        end_at = math.inf
        last_woke, longest = start, 0.0
        while self.running:
            if k % 100 == 0 and end_at == math.inf and parent.gone():
                end_at = time.monotonic() + orphan_grace_s
            if time.monotonic() > end_at:
                break
            deadline = start + (k + 1) * self.dt
            now = time.monotonic()
            if deadline > now:
                while (left := deadline - time.monotonic()) > 0:  # the bus is served while waiting
                    if self.server.wait(left):
                        self._bus(k * self.dt)
            else:
                self.counters["late_wakeups"] += 1
            # the longest time between two wake-ups: the mock hardware was not there (CAN status and
            # sensor frames paused) for as long
            woke = time.monotonic()
            if k and woke - last_woke > longest:
                longest = woke - last_woke
                self.counters["longest_stall_ms"] = round(1000.0 * longest, 3)
            last_woke = woke
            self._control()
            self._host_commands()
            # step every sample that is due: the world's time follows the wall clock
            due = int((time.monotonic() - start) * self.fs)
            steps = max(1, due - k)
            if steps > 1:
                self.counters["samples_caught_up"] += steps - 1
            for _ in range(steps):
                k += 1
                self.step_sample(k * self.dt)
            if duration_s is not None and k * self.dt >= duration_s:
                break

    def close(self) -> None:
        self.server.close()
        self.truth.close()
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


def _main(config_toml: str, ready, control) -> None:
    """Process entry: build from the resolved configuration, report the endpoints, run until told."""
    import tomllib

    leave_interrupts_to_the_supervisor()  # the mock hardware runs until the session stops it

    data = tomllib.loads(config_toml)
    plant = _dataclass_from(PlantConfig, data.get("plant", {}))
    emulator = _dataclass_from(EmulatorConfig, data.get("emulator", {}))
    daq = _dataclass_from(DaqConfig, data.get("daq", {}))
    sensors = _dataclass_from(SensorConfig, data.get("sensors", {}))
    rate = float(data.get("session", {}).get("sample_rate_hz", 1000.0))
    warnings = try_realtime(emulator.realtime_priority)
    emu = Emulator(plant, emulator, daq, rate, control, sensors)
    ready.send({**emu.endpoints, "warnings": warnings})
    try:
        emu.run(orphan_grace_s=float(data.get("run", {}).get("taper_s", 2.0)) + 10.0)
    finally:
        try:
            ready.send({"counters": {**emu.counters, "device_latency": emu.latency.summary()}})
        except (BrokenPipeError, OSError):
            pass
        emu.close()


def _dataclass_from(cls, data: dict):
    """Rebuild an already validated configuration section (it comes from the resolved TOML)."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            tp = hints[f.name]
            values[f.name] = _dataclass_from(tp, data[f.name]) if dataclasses.is_dataclass(tp) else data[f.name]
    return cls(**values)


class EmulatorProcess:
    """Starts the emulator in its own process and talks to it; stop() ends it. `ctx`: the
    multiprocessing context to start it with (spawn without one)."""

    def __init__(self, config_toml: str, start_timeout_s: float = 60.0, ctx=None):
        ctx = ctx if ctx is not None else mp.get_context("spawn")
        self._ready_parent, ready_child = ctx.Pipe()
        self._control_parent, control_child = ctx.Pipe()
        self.process = ctx.Process(target=_main, args=(config_toml, ready_child, control_child),
                                   name="rig-emulator", daemon=True)
        self.process.start()
        if not self._ready_parent.poll(start_timeout_s):
            self.process.kill()
            raise RuntimeError("the emulator did not start in time")
        self.endpoints = self._ready_parent.recv()
        self.final_counters: dict | None = None

    def inject(self, **faults) -> None:
        """Set faults of the mock hardware (the fields of `Faults`); a name it does not know is an
        error here, not a fault silently never injected."""
        known = {f.name for f in fields(Faults)}
        unknown = sorted(set(faults) - known)
        if unknown:
            raise ValueError(f"unknown fault {', '.join(map(repr, unknown))}; the emulator knows "
                             f"{', '.join(sorted(known))}")
        self._control_parent.send(faults)

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.process.is_alive():
            try:
                self._control_parent.send({"stop": True})
            except (BrokenPipeError, OSError):
                pass
            if self._ready_parent.poll(timeout_s):
                msg = self._ready_parent.recv()
                self.final_counters = msg.get("counters")
            self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5)

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
