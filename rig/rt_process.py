"""The real-time process: one tick per sample period, read -> update -> write, on absolute deadlines.

    read(time, period)    what the board sent since the last tick
    update(time, period)  the damping controller on every new sample (the same kernel as lockstep),
                          the limits, the devices' and the link's checks, how the session ends
    write(time, period)   the damper command and the vibrator set-point (from the same profile
                          code as lockstep), and the tick's rows for the rings
    then, with the commands out: the devices' status frames (for the next tick's checks, whose
    timeouts are 50 ms and more: reading them first delayed every tenth tick's commands by 100 us),
    the tick's timing, the status now and then, and Python's cycle collector (`rt_collector`)

Timing per stage, lateness and overruns are measured on every tick (`tick_clock`); nothing here
touches the disk, the viewer or the network beyond the devices: samples, estimates, commands and
timing go to shared-memory rings, read by the logger and the viewer.

Lifecycle: armed (devices checked and tared, no command sent) -> running -> stopping (the input
tapers to zero, then the damper goes to its safe level and the vibrator is disabled: `stop_sequence`)
-> closed; any fault (`rt_safety.Fault`) goes to the safe state at once and ends the process with
EXIT_FAULT.
"""

from __future__ import annotations

import math
import signal
import time
import tomllib

import numpy as np

from controller.damping_controller import Decision
from daq.backend import RigBackend
from daq.can_protocol import DAMPER_STATUS, VIB_STATUS
from daq.channels import CRITERIA, MODES
from daq.parent import ParentWatch, leave_interrupts_to_the_supervisor
from daq.realtime import try_realtime
from daq.ring import RingProducer
from hil.profiles import make_profile

from . import rt_shared as rs
from . import rt_status
from .config import build_config
from .rt_collector import TickCollector
from .rt_safety import SIGNAL_NAMES, DeviceChecks, Fault, Limits
from .stop_sequence import StopSequence
from .strategies import make_damping
from .tick_clock import TickClock

MAX_GAP_FILL = 50  # samples; a longer silence is stale data or a link fault, not something to bridge
STATUS_EVERY = 100  # ticks between status publications
# and at least this often: a starved loop that runs few ticks still answers the supervisor's
# heartbeat, which is for a loop that stopped (a slow one is the overrun fault's)
STATUS_INTERVAL_S = 0.1
_NO_BYTES = (0,) * 8  # a CAN log row's unused data bytes


class RingBlock:
    """Rows collected for one ring, pushed whole (unused rows: time NaN)."""

    def __init__(self, ring: RingProducer):
        self.ring = ring
        self.block = np.full((rs.BLOCK_ROWS, ring.layout.n_cols), np.nan)
        self.n = 0

    def add(self, row) -> None:
        self.block[self.n] = row
        self.n += 1
        if self.n == rs.BLOCK_ROWS:
            self.flush()

    def flush(self) -> None:
        if self.n:
            self.ring.push(self.block)
            self.block[:] = np.nan
            self.n = 0


class RealTimeLoop:
    def __init__(self, config, endpoints: dict, status, events, stop_event):
        self.config = config
        self.status = status
        self.events = events
        self.stop_event = stop_event
        self.fs = config.session.sample_rate_hz
        self.backend = RigBackend(config.daq, endpoints.get("serial_path"), endpoints.get("can_port"))
        self.rings = {name: RingProducer(rs.RING_BLOCKS, rs.BLOCK_ROWS, len(cols)) for name, cols in rs.RINGS.items()}
        self.blocks = {name: RingBlock(r) for name, r in self.rings.items()}
        self.profile = make_profile(config.profile, self.fs, config.plant.vibrator)
        self.duration_s = config.session.duration_s or self.profile.duration_s
        self.n_total = int(round(self.duration_s * self.fs))
        self.controller = make_damping(config, config.run.damping)
        self.codes = (CRITERIA.index(self.controller.criterion_in_force), MODES.index(self.controller.mode))
        self.tare = np.zeros(len(SIGNAL_NAMES))
        self.clock = TickClock(self.fs, config.run.max_consecutive_overruns, config.run.pacing,
                               config.run.max_missed_fraction)
        self.safety = DeviceChecks(config, self.backend, self.fs)
        self.limits = Limits(config.run.limits, 1.0 / self.fs, self.event)
        self.ending = StopSequence(self.fs, config.run.taper_s, self.n_total)
        self.record = rt_status.TickRecord(int((self.duration_s + config.run.taper_s + 10.0) * self.fs))
        self.collector = TickCollector()  # Python's cycle collector, between ticks only
        self.parent = ParentWatch()  # the supervisor: if it goes, the session stops by itself
        self.last_warning = -math.inf
        self.published_at = 0.0  # session time of the last status publication
        self.fault: str | None = None
        # what one tick hands to the next stage, and the sample stream's memory across ticks
        self.block = None
        self.decision = Decision(0.0, math.nan, math.nan, False)
        self.action: str | None = None  # the strongest limit action of this tick's samples
        self.samples = 0
        self.board_t0: float | None = None  # the sample clock: the board's time of the session's first sample
        self.t_start = 0.0  # the session's time origin (monotonic), set when the clock starts
        self.by_frames = False  # paced by the board's frames (run.pacing)
        self.last_seq: int | None = None  # the last frame the identifier saw, and its wheel acceleration
        self.last_a_wheel = 0.0
        self.last_a_body = 0.0
        self.stamps = {}  # this tick's stage times (monotonic s)

    @property
    def report(self) -> dict:
        c = self.clock
        return {"overruns": c.overruns, "skipped_ticks": c.skipped, "repeated_ticks": c.repeated, "ticks": c.ticks,
                "overrun_rate": c.overrun_rate, "samples": self.samples, "fault": self.fault,
                "garbage_collector": self.collector.report}

    # --- small helpers ---------------------------------------------------------------------
    def event(self, level: str, message: str, t: float | None = None) -> None:
        t = (time.monotonic() - self.t_start) if t is None and self.t_start else (t or 0.0)
        try:
            self.events.put_nowait((t, level, "rt", message))
        except Exception:  # noqa: BLE001 - an event must never stop the loop
            pass

    def set_state(self, state: int, why: str) -> None:
        self.status[rs.S_STATE] = state
        self.event("fault" if state == rs.FAULT else "info", f"state {rs.STATES[state]}: {why}")

    # --- arming ------------------------------------------------------------------------------
    def arm(self) -> None:
        cfg = self.config.run
        self.controller.warm_up()  # compiled now, not on the first tick
        self.backend.open()
        self.backend.start()
        self.set_state(rs.ARMED, "devices open, checking them at rest")
        values = []
        first = last = None  # (sequence, board time) of the first and the last frame
        t0 = time.monotonic()
        frames0 = self.backend.board.decoder.counters.frames
        while time.monotonic() - t0 < cfg.arm_s:
            block = self.backend.read(0.005)
            if len(block.sequence):
                values.append(block.values[:, :5])
                first = first or (int(block.sequence[0]), float(block.board_time_s[0]))
                last = (int(block.sequence[-1]), float(block.board_time_s[-1]))
        elapsed = time.monotonic() - t0
        frames = self.backend.board.decoder.counters.frames - frames0
        arrived = frames / elapsed
        # the board's rate by its own clock: frames numbered per second of its time stamps. By their
        # arrival the host would judge its own scheduling: on mock hardware arming overlaps the
        # logger's and the viewer's start, and a mock board starved for half a second (and caught up
        # after the window) read as 514 frames/s. A board clock that drifts from the host's is the
        # link check's (`DeviceChecks.link`, every 0.5 s while running)
        if frames < max(10, 0.1 * self.fs * elapsed) or last[1] <= first[1]:
            raise Fault(f"arming: the board sent {frames} frames in {elapsed:.2f} s, the session needs "
                        f"{self.fs:g} a second")
        rate = ((last[0] - first[0]) & 0xFFFFFFFF) / (last[1] - first[1])
        if abs(rate - self.fs) > 0.1 * self.fs:
            raise Fault(f"arming: the board sends {rate:.0f} frames/s by its clock, the session needs {self.fs:g}")
        if abs(arrived - self.fs) > 0.1 * self.fs:
            self.event("warning", f"arming: frames arrived at {arrived:.0f}/s (the board's clock says {rate:.0f}/s): "
                       "the host or the link was slow")
        for name, age in (("damper", self.backend.can.status_age_s(DAMPER_STATUS)),
                          ("vibrator", self.backend.can.status_age_s(VIB_STATUS))):
            if age > self.config.daq.can.status_timeout_s:
                raise Fault(f"arming: no status from the {name} on CAN")
        rest = np.vstack(values)
        noise = rest[:, :2].std(axis=0)
        if np.any(noise > cfg.rest_noise_max_m_s2):
            raise Fault(f"arming: acceleration noise at rest {noise.max():.3f} m/s^2 exceeds "
                        f"{cfg.rest_noise_max_m_s2:g}")
        offsets = rest.mean(axis=0)
        if np.any(np.abs(offsets) > cfg.rest_offset_max):
            i = int(np.argmax(np.abs(offsets)))
            raise Fault(f"arming: {SIGNAL_NAMES[i]} reads {offsets[i]:.4g} at rest (limit {cfg.rest_offset_max:g})")
        self.tare = offsets
        self.event("info", "armed: rate {:.0f}/s, noise {:.4f} m/s^2, tare {}".format(
            rate, noise.max(), ", ".join(f"{n}={o:.3g}" for n, o in zip(SIGNAL_NAMES, offsets, strict=True))))

    def wait_for(self, go, timeout_s: float) -> bool:
        """Wait for `go`, reading the devices meanwhile: at rest, nothing of it is logged, but
        frames left to queue in the tty's buffers arrive later in a burst that looks like a board
        running fast (seen with the other roles starting slowly on a loaded machine)."""
        deadline = time.monotonic() + timeout_s
        while not go.wait(0.005):
            if time.monotonic() > deadline:
                return False
            self.backend.read(0.0)
        return True

    # --- the loop -----------------------------------------------------------------------------
    def run(self) -> int:
        # the input goes on under the taper (a decaying oscillation, never a frozen offset)
        self.setpoints = self.profile.generate(0, self.ending.last_index + 1)
        self.status[rs.S_DURATION] = self.duration_s
        self.status[rs.S_TAPER] = 1.0
        self.set_state(rs.RUNNING, f"{self.profile.config.kind} profile for {self.duration_s:g} s")
        # the session's samples start now: what queued while arming and waiting for the logger and
        # the viewer is at-rest data from before it (read and set aside, not logged)
        for _ in range(1000):
            if not len(self.backend.read(0.0).sequence):
                break
        self.by_frames = by_frames = self.config.run.pacing == "frames"
        if by_frames and self.backend.board.wait_readable(0.1):  # the grid laid on the frames' arrivals
            self.clock.start(first_frame_at=time.monotonic())
        else:
            self.clock.start()
        # the session's time origin; the clock's grid may move from it to follow the board's frames
        self.t_start = self.clock.t_start
        self.status[rs.S_T_START] = self.t_start
        self.backend.can.traffic = []  # the CAN log: every frame from the session's start on
        self.safety.last_frame = self.t_start
        wait_readable = self.backend.board.wait_readable if by_frames else None
        self.collector.start()
        try:
            while not self.ending.done:
                woke, lateness = self.clock.wait(wait_readable)
                time_s, period_s = woke - self.t_start, self.clock.period_s
                self.stamps = {"woke": woke, "lateness": lateness, "cpu0": time.thread_time()}
                self.read(time_s, period_s)
                self.update(time_s, period_s)
                self.write(time_s, period_s)
                self.backend.poll_status()
                self.end_tick(time_s)
                self.collector.after_tick()
                self.record.add_cpu(time.thread_time() - self.stamps["cpu0"])
        finally:
            self.collector.stop()
        self.backend.safe()
        self.log_can_traffic()
        for b in self.blocks.values():
            b.flush()
        self.publish_status(time.monotonic() - self.t_start)
        return rs.EXIT_OK

    def read(self, time_s: float, period_s: float) -> None:
        self.block = self.backend.read_samples(0.0)
        self.stamps["read"] = time.monotonic()
        if len(self.block.sequence):
            self.safety.last_frame = self.block.received_monotonic
            if self.board_t0 is None:
                self.board_t0 = float(self.block.board_time_s[0])
            if self.by_frames:
                self.clock.frame_read(float(self.block.board_time_s[-1]) - self.board_t0)

    def update(self, time_s: float, period_s: float) -> None:
        """The controller and the limits on every new sample, then the checks once per tick and
        whatever makes the session end."""
        block, k = self.block, self.clock.k
        self.action = None
        t_control = 0.0
        for i in range(len(block.sequence)):
            values = block.values[i, :5] - self.tare
            a0 = time.perf_counter()
            self.bridge_gap(int(block.sequence[i]), values[1], values[0])
            self.decision = self.controller.update(float(block.board_time_s[i]) - self.board_t0, values[1],
                                                   values[0], values[2])
            t_control += time.perf_counter() - a0
            act = self.limits.check(values, time_s)
            self.action = act if act is not None else self.action
            self.log_sample(i, values, k)
        self.samples += len(block.sequence)
        self.stamps["control_s"] = t_control
        self.stamps["decided"] = now = time.monotonic()
        self.safety.devices(now)
        self.safety.link(now, len(block.sequence), block.received_monotonic)
        self.decide_ending(k, time_s)

    def bridge_gap(self, seq: int, a_wheel: float, a_body: float) -> None:
        """Frames lost on the link: the identifier and the lock-in count time in samples, so they get
        the missing ones interpolated (the file keeps only what was measured)."""
        gap = (seq - self.last_seq - 1) & 0xFFFFFFFF if self.last_seq is not None else 0
        if 0 < gap <= MAX_GAP_FILL:
            for j in range(1, gap + 1):
                w = j / (gap + 1)
                self.controller.fill((1.0 - w) * self.last_a_wheel + w * a_wheel,
                                     (1.0 - w) * self.last_a_body + w * a_body)
        self.last_seq, self.last_a_wheel, self.last_a_body = seq, a_wheel, a_body

    def log_sample(self, i: int, values: np.ndarray, k: int) -> None:
        block, sp, d = self.block, self.setpoints, self.decision
        t_sample = float(block.board_time_s[i]) - self.board_t0
        truth_i = min(k, self.ending.last_index)
        w = float(self.status[rs.S_TAPER])  # the input as commanded: tapered while stopping
        # rows of Python floats: numpy fills a row from them at half the cost of numpy scalars
        self.blocks["signals"].add((t_sample, *values.tolist(), float(sp.frequency_hz[truth_i]),
                                    w * float(sp.amplitude_m[truth_i]), w * float(sp.setpoint_m[truth_i]),
                                    float(block.sequence[i])))
        self.blocks["estimates"].add((t_sample, d.frequency_hz, d.amplitude, float(d.valid),
                                      self.controller.points_amplitude_m))

    def decide_ending(self, k: int, time_s: float) -> None:
        if self.action == "tapered_stop" and self.ending.request_stop(k):
            self.set_state(rs.STOPPING, "limit exceeded: tapered stop")
        elif self.action == "hold" and self.ending.hold(k):
            self.event("warning", "limit: holding the input where it is", time_s)
        if self.stop_event.is_set() and self.ending.request_stop(k):
            self.set_state(rs.STOPPING, "stop requested: tapered stop")
        if k % 100 == 0 and not self.ending.stopping and self.parent.gone():
            self.ending.request_stop(k)
            self.stop_event.set()  # the logger and the viewer see the session end too
            self.set_state(rs.STOPPING, "the supervisor is gone: tapered stop")
        if k >= self.n_total and self.ending.request_stop(k):
            self.set_state(rs.STOPPING, "profile finished")

    def write(self, time_s: float, period_s: float) -> None:
        k, u = self.clock.k, self.decision.u
        weight = self.ending.weight(k)
        self.status[rs.S_TAPER] = weight
        # the command names the frame it was computed from: the mock ECU times frame -> command with it
        self.backend.command(u, float(self.setpoints.setpoint_m[self.ending.setpoint_index(k)]) * weight, True,
                             self.last_seq or 0)
        self.stamps["written"] = time.monotonic()
        self.stamps["cpu_to_command"] = time.thread_time() - self.stamps["cpu0"]
        self.blocks["control"].add((time_s, u, *self.codes))
        self.ending.after_tick(weight)
        self.log_can_traffic()

    def log_can_traffic(self) -> None:
        """The frames sent and received since the last tick, onto the CAN log's ring (a few rows)."""
        traffic = self.backend.can.traffic
        if traffic:
            block = self.blocks["can"]
            t0 = self.t_start
            for t, received, frame_id, data in traffic:
                data = data[:8]
                block.add((t - t0, received, frame_id, len(data), *data, *_NO_BYTES[len(data):]))
            traffic.clear()

    def end_tick(self, time_s: float) -> None:
        """The tick's timing row, its overrun accounting, and the status now and then."""
        st, block = self.stamps, self.block
        latency = st["written"] - block.received_monotonic if len(block.sequence) else math.nan
        overrun = self.clock.end_tick(st["written"])
        control_s = st["control_s"]
        self.blocks["timing"].add((time_s, latency, float(overrun), st["lateness"], st["read"] - st["woke"],
                                   control_s, st["decided"] - st["read"] - control_s, st["written"] - st["decided"]))
        self.record.add(latency, st["lateness"], st["cpu_to_command"])
        if overrun:
            if self.clock.starved:
                raise Fault(f"the loop skipped {100 * self.clock.missed_fraction:.0f} % of its ticks over the last "
                            f"second (limit {100 * self.config.run.max_missed_fraction:.0f} %): starved of CPU")
            if self.clock.too_many_overruns:
                raise Fault(f"{self.clock.consecutive} consecutive overruns "
                            f"(limit {self.config.run.max_consecutive_overruns})")
            if st["woke"] - self.last_warning > self.config.run.overrun_warning_interval_s:  # throttled
                self.last_warning = st["woke"]
                # an overrun is a tick that ended past the next one's deadline: most often it woke
                # late, and its own work was short ("took 0.21 ms" alone read as no overrun at all)
                self.event("warning", f"overrun: the tick woke {1000 * st['lateness']:.2f} ms late and worked "
                           f"{1000 * (st['written'] - st['woke']):.2f} ms, ending past the next tick's deadline "
                           f"(period {1000 * self.clock.period_s:.2f} ms); {self.clock.overruns} so far", time_s)
        if self.clock.ticks % STATUS_EVERY == 0 or time_s - self.published_at > STATUS_INTERVAL_S:
            self.publish_status(time_s)

    def publish_status(self, elapsed_s: float) -> None:
        self.published_at = elapsed_s
        rt_status.publish(self.status, clock=self.clock, samples=self.samples,
                          counters=self.backend.board.decoder.counters, decision=self.decision,
                          record=self.record, elapsed_s=elapsed_s)

    def close(self) -> None:
        for b in self.blocks.values():
            b.flush()
        try:
            self.backend.close()
        finally:
            for r in self.rings.values():
                r.close()


def final_report(loop: RealTimeLoop) -> dict:
    """What the supervisor gets at the end: the counters, every tick's timing, the devices' health."""
    report = dict(loop.report)
    report["health"] = loop.backend.health() if loop.backend.is_open else {}
    report["latency_s"] = loop.record.latencies().tolist()
    report["lateness_s"] = loop.record.lateness[:loop.record.n].tolist()
    for key, cpu in (("tick_cpu_s", loop.record.cpu), ("tick_cpu_to_command_s", loop.record.cpu_to_command)):
        cpu = cpu[:loop.record.n]  # woke -> the tick's work done; woke -> the commands sent
        report[key] = cpu[np.isfinite(cpu)].tolist()  # (a tick a fault ended has no total)
    return report


def main(config_toml: str, endpoints: dict, status, events, stop_event, ready, results, go=None) -> None:
    """Process entry (a role of the session: see fork_server)."""
    leave_interrupts_to_the_supervisor()  # Ctrl-C means "taper", which the supervisor requests
    signal.signal(signal.SIGTERM, lambda *_: stop_event.set())
    config = build_config(tomllib.loads(config_toml), {}, "session")
    loop = None
    code = rs.EXIT_START_FAILED
    try:
        for warning in try_realtime(config.run.realtime_priority, config.run.cpu):
            events.put_nowait((0.0, "warning", "rt", warning))
        loop = RealTimeLoop(config, endpoints, status, events, stop_event)
        ready.send({name: r.name for name, r in loop.rings.items()})
        code = rs.EXIT_ARMING_FAILED
        loop.arm()
        if go is not None and not loop.wait_for(go, 60.0):  # the logger and the viewer must be up first
            raise Fault("the logger or the viewer did not start: nothing runs unrecorded")
        code = rs.EXIT_FAULT
        code = loop.run()
        loop.set_state(rs.CLOSED, "session complete")
    except Fault as exc:
        if loop is not None:
            try:
                loop.backend.safe()
            except Exception:  # noqa: BLE001 - the devices' own watchdogs take over
                pass
            loop.set_state(rs.FAULT, str(exc))
            loop.fault = str(exc)
        else:
            events.put_nowait((0.0, "fault", "rt", str(exc)))
    except Exception as exc:  # noqa: BLE001 - any crash: safe state, reason recorded, non-zero exit
        if loop is not None:
            try:
                loop.backend.safe()
            except Exception:  # noqa: BLE001
                pass
            loop.set_state(rs.FAULT, f"{type(exc).__name__}: {exc}")
            loop.fault = f"{type(exc).__name__}: {exc}"
        else:
            events.put_nowait((0.0, "fault", "rt", f"{type(exc).__name__}: {exc}"))
            try:
                ready.send({"error": f"{type(exc).__name__}: {exc}"})
            except Exception:  # noqa: BLE001
                pass
        code = code if code != rs.EXIT_OK else rs.EXIT_FAULT
    finally:
        report = final_report(loop) if loop is not None else {"fault": "did not start"}
        if loop is not None:
            loop.close()
        report["exit_code"] = code
        try:
            results.send(report)  # blocks until the supervisor reads; a dead one is a broken pipe
        except Exception:  # noqa: BLE001
            pass
    raise SystemExit(code)
