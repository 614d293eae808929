"""The real-time process: read -> identify -> decide -> write, on absolute deadlines.

One tick per sample period. Each tick reads what the board sent, runs the identifier and the policy
on every new sample (the same numba kernels as lockstep), and writes the damper command and the
vibrator set-point (from the same profile code as lockstep). Timing per stage, lateness and overruns
are measured on every tick; a tick that ends after the next deadline is an overrun, and the missed
ticks are skipped and counted, never caught up silently. Nothing here touches the disk, the viewer
or the network beyond the devices: samples, estimates, commands and timing go to shared-memory rings.

Lifecycle: armed (devices checked and tared, no command sent) -> running -> stopping (the input
tapers to zero, then the damper goes to its safe level and the vibrator is disabled) -> closed;
any fault goes to the safe state at once and ends the process with EXIT_FAULT.
"""

from __future__ import annotations

import math
import signal
import time
import tomllib

import numpy as np

from daq.backend import RigBackend
from daq.can_protocol import DAMPER_STATUS, VIB_STATUS
from daq.channels import CRITERIA, MODES
from daq.parent import ParentWatch
from daq.realtime import try_realtime
from daq.ring import RingProducer
from hil.profiles import make_profile

from . import rt_shared as rs
from .clock import sleep_until
from .config import build_config
from .strategies import make_damping
from .watchdog_clock import WatchdogClock

SIGNAL_NAMES = ("a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input")


class Fault(Exception):
    """A condition that ends the session in the safe state."""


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


MAX_GAP_FILL = 50  # samples; a longer silence is stale data or a link fault, not something to bridge
LINK_WINDOW_S = 0.5  # check_link's window: losses over it, the board's rate from one to the next
WATCHDOG_MAX_STEP_S = 0.01  # the most a tick advances the watchdogs' clock: one CAN status period
REST_S = 0.02  # after the taper the input is held at zero this long, so the file's last rows show the rig at rest
LINK_PROMPT_FRAMES = 3  # a tick that read this few frames read them as they came: it times the board


class RealTimeLoop:
    def __init__(self, config, endpoints: dict, status, events, stop_event):
        self.config = config
        self.status = status
        self.events = events
        self.stop_event = stop_event
        self.fs = config.session.sample_rate_hz
        self.dt = 1.0 / self.fs
        self.backend = RigBackend(config.daq, endpoints.get("serial_path"), endpoints.get("can_port"))
        self.rings = {name: RingProducer(rs.RING_BLOCKS, rs.BLOCK_ROWS, len(cols)) for name, cols in rs.RINGS.items()}
        self.blocks = {name: RingBlock(r) for name, r in self.rings.items()}
        self.profile = make_profile(config.profile, self.fs, config.plant.vibrator)
        self.duration_s = config.session.duration_s or self.profile.duration_s
        self.damping = make_damping(config, config.run.damping)
        self.tare = np.zeros(len(SIGNAL_NAMES))
        self.t_start = 0.0
        self.last_frame = 0.0
        self.limit_state = [0.0] * len(config.run.limits)
        self.last_warning = -math.inf
        # every tick's latency and lateness (a session's worth: for the report and the benchmark)
        capacity = int((self.duration_s + config.run.taper_s + 10.0) * self.fs)
        self.latencies = np.full(capacity, np.nan)
        self.lateness = np.full(capacity, np.nan)
        self.n_lat = 0
        self.report = {"overruns": 0, "skipped_ticks": 0, "ticks": 0, "samples": 0, "fault": None}
        self.watchdog = WatchdogClock(WATCHDOG_MAX_STEP_S)
        # check_link's window: (since, frames, frames missed, least-delay clock offset), and the
        # least offset in the window so far
        self.link_window: tuple[float, int, int, float] | None = None
        self.link_least = math.inf
        self.parent = ParentWatch()  # the supervisor: if it goes, the session stops by itself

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
    def warm_up(self) -> None:
        """Compile the controller's kernels now (on copies of its state), not on the first tick."""
        self.damping.warm_up()

    def arm(self) -> None:
        cfg = self.config.run
        self.warm_up()
        self.backend.open()
        self.backend.start()
        self.set_state(rs.ARMED, "devices open, checking them at rest")
        values = []
        t0 = time.monotonic()
        frames0 = self.backend.board.decoder.counters.frames
        while time.monotonic() - t0 < cfg.arm_s:
            block = self.backend.read(0.005)
            if len(block.sequence):
                values.append(block.values[:, :5])
        elapsed = time.monotonic() - t0
        frames = self.backend.board.decoder.counters.frames - frames0
        rate = frames / elapsed
        if abs(rate - self.fs) > 0.1 * self.fs:
            raise Fault(f"arming: the board sends {rate:.0f} frames/s, the session needs {self.fs:g}")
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

    # --- safety -----------------------------------------------------------------------------
    def check_devices(self, now: float) -> None:
        """Once per tick. Silences are timed on the watchdog clock: a pause of the host is not a
        device's silence (see rig/watchdog_clock.py)."""
        can_cfg = self.config.daq.can
        self.watchdog.tick(now)
        silent = self.watchdog.age("sensor board", self.last_frame)
        if silent > self.config.run.stale_data_s:
            raise Fault(f"stale data: no sensor frame for {1000 * silent:.0f} ms")
        for name, device in ((DAMPER_STATUS, "damper"), (VIB_STATUS, "vibrator")):
            status = self.backend.can.status.get(name)
            silent = self.watchdog.age(name, status.received_monotonic if status is not None else None)
            if silent > max(can_cfg.status_timeout_s, 0.05):
                raise Fault(f"CAN: no {device} status for {silent:.2f} s")
        dstat = self.backend.can.status.get(DAMPER_STATUS)
        if dstat is not None and dstat.values["faults"] & 0xFE:  # bit 0 is the timeout we may cause ourselves
            raise Fault(f"damper ECU reports fault flags 0x{int(dstat.values['faults']):02x}")
        vstat = self.backend.can.status.get(VIB_STATUS)
        if vstat is not None and vstat.values["interlock"]:
            raise Fault("vibrator interlock")

    def check_link(self, now: float, n_new: int, received: float) -> None:
        """Every LINK_WINDOW_S: the sensor link's losses, and the rate at which the board's sequence
        advances. The rate is the drift of the board's count against the host clock, taken at the
        frame of each window that arrived with the least delay: a backlog delivered in a burst (a
        tty buffer drained late, a USB hiccup) moves the arrival times but not that lower envelope,
        while a board clock off by 10 % moves it by 50 ms per window. A window without a prompt read
        (a starved loop reading backlogs) says nothing of the board's rate."""
        c = self.backend.board.decoder.counters
        count = c.frames + c.frames_missed  # the board numbers every frame it sends
        if 0 < n_new <= LINK_PROMPT_FRAMES:  # a read of a backlog says when we read, not when it came
            self.link_least = min(self.link_least, received - count / self.fs)
        if self.link_window is None:
            self.link_window = (now, c.frames, c.frames_missed, math.nan)
            return
        since, frames0, missed0, least0 = self.link_window
        window = now - since
        if window < LINK_WINDOW_S:
            return
        least, self.link_least = self.link_least, math.inf
        self.link_window = (now, c.frames, c.frames_missed, least)
        got, missed = c.frames - frames0, c.frames_missed - missed0
        sent = got + missed  # gaps are what never arrived whole
        if sent and missed / sent > self.config.run.max_frame_loss:
            raise Fault(f"sensor link: {100 * missed / sent:.1f} % of frames lost or corrupt over the last "
                        f"{window:.1f} s (limit {100 * self.config.run.max_frame_loss:g} %)")
        if math.isfinite(least) and math.isfinite(least0):
            rate = self.fs * (1.0 - (least - least0) / window)
            if abs(rate - self.fs) > 0.1 * self.fs:
                raise Fault(f"wrong rate: the board sends {rate:.0f} frames/s, the session needs {self.fs:g}")

    def check_limits(self, values: np.ndarray, t: float) -> str | None:
        """Persistence-filtered limit detectors; returns the strongest action due."""
        action = None
        for i, lim in enumerate(self.config.run.limits):
            v = values[SIGNAL_NAMES.index(lim.signal)]
            if v < lim.low or v > lim.high:
                self.limit_state[i] += self.dt
                if self.limit_state[i] >= lim.persistence_s:
                    stronger = action is None or (lim.action == "hold" and action == "indicate")
                    if lim.action == "tapered_stop" or stronger:
                        action = lim.action
                    if self.limit_state[i] - self.dt < lim.persistence_s:
                        self.event("warning", f"limit: {lim.signal} = {v:.4g} outside [{lim.low:g}, {lim.high:g}] "
                                   f"for {lim.persistence_s:g} s -> {lim.action}", t)
            else:
                self.limit_state[i] = 0.0
        return action

    # --- the loop -----------------------------------------------------------------------------
    def run(self) -> int:
        cfg = self.config.run
        d = self.damping
        mode_code, crit_code = MODES.index(d.mode), CRITERIA.index(d.criterion_in_force)
        n_total = int(round(self.duration_s * self.fs))
        taper_ticks = max(1, int(cfg.taper_s * self.fs))
        # the input goes on under the taper (a decaying oscillation, never a frozen offset)
        setpoints = self.profile.generate(0, n_total + taper_ticks + 2)
        last_index = n_total + taper_ticks + 1
        self.status[rs.S_DURATION] = self.duration_s
        self.status[rs.S_TAPER] = 1.0
        self.set_state(rs.RUNNING, f"{self.profile.config.kind} profile for {self.duration_s:g} s")
        # the session's samples start now: what queued while arming and waiting for the logger and
        # the viewer is at-rest data from before it (read and set aside, not logged)
        for _ in range(1000):
            if not len(self.backend.read(0.0).sequence):
                break
        self.t_start = time.monotonic()
        self.status[rs.S_T_START] = self.t_start
        self.last_frame = self.t_start
        u = 0.0
        f = amp = math.nan
        valid = False
        k = 0               # tick index, also the profile's sample index
        taper_from = None   # tick at which the taper started
        rest_ticks = max(1, int(round(REST_S * self.fs)))
        at_rest = 0         # ticks run with the input commanded to zero after the taper
        hold = False
        consecutive = 0
        hold_index = 0
        board_t0 = None  # the sample clock: the board's time of the session's first sample
        last_seq, last_a_wheel = None, 0.0  # the last frame the identifier saw
        while True:
            deadline = self.t_start + k * self.dt
            sleep_until(deadline)
            woke = time.monotonic()
            lateness = woke - deadline
            # read
            block = self.backend.read(0.0)
            t_read = time.monotonic()
            n_new = len(block.sequence)
            if n_new:
                self.last_frame = block.received_monotonic
            # identify and decide on every new sample
            t = woke - self.t_start
            action = None
            t_ident = 0.0
            if n_new and board_t0 is None:
                board_t0 = float(block.board_time_s[0])
            for i in range(n_new):
                values = block.values[i, :5] - self.tare
                t_sample = float(block.board_time_s[i]) - board_t0
                a0 = time.perf_counter()
                seq = int(block.sequence[i])
                gap = (seq - last_seq - 1) & 0xFFFFFFFF if last_seq is not None else 0
                if 0 < gap <= MAX_GAP_FILL:
                    # frames lost on the link: the identifier counts time in samples, so it gets
                    # the missing ones interpolated (the file keeps only what was measured)
                    for j in range(1, gap + 1):
                        w = j / (gap + 1)
                        d.fill((1.0 - w) * last_a_wheel + w * values[1])
                last_seq, last_a_wheel = seq, values[1]
                u, f, amp, valid = d.update(t_sample, values[1], values[0], values[2])
                t_ident += time.perf_counter() - a0
                act = self.check_limits(values, t)
                action = act if act is not None else action
                truth_i = min(k, last_index)
                w = self.status[rs.S_TAPER]  # the input as commanded: tapered while stopping
                self.blocks["signals"].add((t_sample, *values, setpoints.frequency_hz[truth_i],
                                            w * setpoints.amplitude_m[truth_i], w * setpoints.setpoint_m[truth_i],
                                            float(block.sequence[i])))
                self.blocks["estimates"].add((t_sample, f, amp, float(valid)))
            t_decide_end = time.monotonic()
            # safety
            self.check_devices(t_decide_end)
            self.check_link(t_decide_end, n_new, block.received_monotonic)
            if action == "tapered_stop" and taper_from is None:
                taper_from = k
                self.set_state(rs.STOPPING, "limit exceeded: tapered stop")
            elif action == "hold" and not hold:
                hold, hold_index = True, k
                self.event("warning", "limit: holding the input where it is", t)
            if self.stop_event.is_set() and taper_from is None:
                taper_from = k
                self.set_state(rs.STOPPING, "stop requested: tapered stop")
            if k % 100 == 0 and taper_from is None and self.parent.gone():
                taper_from = k
                self.stop_event.set()  # the logger and the viewer see the session end too
                self.set_state(rs.STOPPING, "the supervisor is gone: tapered stop")
            if k >= n_total and taper_from is None:
                taper_from = k
                self.set_state(rs.STOPPING, "profile finished")
            # write
            index = hold_index if hold else min(k, last_index)
            weight = 1.0 if taper_from is None else max(0.0, 1.0 - (k - taper_from) / taper_ticks)
            self.status[rs.S_TAPER] = weight
            self.backend.command(u, float(setpoints.setpoint_m[index]) * weight, True)
            t_write = time.monotonic()
            latency = t_write - block.received_monotonic if n_new else math.nan
            self.blocks["control"].add((t, u, crit_code, mode_code))
            # timing and overruns
            next_deadline = self.t_start + (k + 1) * self.dt
            overrun = t_write > next_deadline
            self.blocks["timing"].add((t, latency, float(overrun), lateness, t_read - woke, t_ident,
                                       t_decide_end - t_read - t_ident, t_write - t_decide_end))
            self.report["ticks"] += 1
            self.report["samples"] += n_new
            if self.n_lat < len(self.lateness):
                self.latencies[self.n_lat] = latency
                self.lateness[self.n_lat] = lateness
                self.n_lat += 1
            if overrun:
                consecutive += 1
                self.report["overruns"] += 1
                # skip the ticks already missed (explicit policy: never catch up silently)
                skipped = int((time.monotonic() - self.t_start) / self.dt) - k
                self.report["skipped_ticks"] += max(skipped, 0)
                k += max(skipped, 0)
                if consecutive > cfg.max_consecutive_overruns:
                    raise Fault(f"{consecutive} consecutive overruns (limit {cfg.max_consecutive_overruns})")
                if woke - self.last_warning > cfg.overrun_warning_interval_s:  # throttled for real
                    self.last_warning = woke
                    self.event("warning", f"overrun: tick took {1000 * (t_write - woke):.2f} ms; "
                               f"{self.report['overruns']} so far", t)
            else:
                consecutive = 0
            k += 1
            if k % 100 == 0:
                self.publish_status(block, f, amp, u, valid, consecutive, t)
            # the last samples of the taper arrive a frame or two after their tick: run on at zero so
            # they, and some at rest, are logged (ticks counted as run, an overrun's skip cannot cut it)
            at_rest += weight == 0.0
            if at_rest > rest_ticks:
                break
        self.backend.safe()
        for b in self.blocks.values():
            b.flush()
        self.publish_status(block, f, amp, u, valid, consecutive, time.monotonic() - self.t_start)
        return rs.EXIT_OK

    def publish_status(self, block, f, amp, u, valid, consecutive, t) -> None:
        s = self.status
        c = self.backend.board.decoder.counters
        s[rs.S_SAMPLES] = self.report["samples"]
        s[rs.S_OVERRUNS] = self.report["overruns"]
        s[rs.S_SKIPPED] = self.report["skipped_ticks"]
        s[rs.S_BAD_FRAMES] = c.bad_crc + c.bad_header
        s[rs.S_FRAMES_MISSED] = c.frames_missed
        s[rs.S_FREQUENCY] = f
        s[rs.S_AMPLITUDE] = amp
        s[rs.S_DAMPING] = u
        s[rs.S_VALID] = float(valid)
        n = self.n_lat
        lo = max(0, n - 5000)  # the last five seconds
        lat = self.latencies[lo:n]
        lat = lat[np.isfinite(lat)]
        s[rs.S_LATENCY_P99] = float(np.percentile(lat, 99)) if lat.size else math.nan
        s[rs.S_LATENESS_P99] = float(np.percentile(self.lateness[lo:n], 99)) if n > lo else math.nan
        s[rs.S_ELAPSED] = t
        s[rs.S_TICKS] = self.report["ticks"]
        s[rs.S_MAX_CONSECUTIVE] = max(s[rs.S_MAX_CONSECUTIVE], consecutive)

    def close(self) -> None:
        for b in self.blocks.values():
            b.flush()
        try:
            self.backend.close()
        finally:
            for r in self.rings.values():
                r.close()


def main(config_toml: str, endpoints: dict, status, events, stop_event, ready, results, go=None) -> None:
    """Process entry (spawn)."""
    # Ctrl-C reaches the whole process group: here it means "taper", which the supervisor requests
    signal.signal(signal.SIGINT, signal.SIG_IGN)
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
            loop.report["fault"] = str(exc)
        else:
            events.put_nowait((0.0, "fault", "rt", str(exc)))
    except Exception as exc:  # noqa: BLE001 - any crash: safe state, reason recorded, non-zero exit
        if loop is not None:
            try:
                loop.backend.safe()
            except Exception:  # noqa: BLE001
                pass
            loop.set_state(rs.FAULT, f"{type(exc).__name__}: {exc}")
            loop.report["fault"] = f"{type(exc).__name__}: {exc}"
        else:
            events.put_nowait((0.0, "fault", "rt", f"{type(exc).__name__}: {exc}"))
            try:
                ready.send({"error": f"{type(exc).__name__}: {exc}"})
            except Exception:  # noqa: BLE001
                pass
        code = code if code != rs.EXIT_OK else rs.EXIT_FAULT
    finally:
        report = dict(loop.report) if loop is not None else {"fault": "did not start"}
        if loop is not None:
            report["health"] = loop.backend.health() if loop.backend.is_open else {}
            n = loop.n_lat
            report["latency_s"] = loop.latencies[:n][np.isfinite(loop.latencies[:n])].tolist()
            report["lateness_s"] = loop.lateness[:n].tolist()
            loop.close()
        report["exit_code"] = code
        try:
            results.send(report)  # blocks until the supervisor reads; a dead one is a broken pipe
        except Exception:  # noqa: BLE001
            pass
    raise SystemExit(code)
