"""`rig run`: the supervisor of a real-time session.

It starts the roles as separate processes, forked from a server that imported them once
(`fork_server`): on mock hardware the emulator; the real-time
process; the logger; the viewer. It owns the session lifecycle (configured -> armed -> running ->
stopping -> closed, or fault), rewrites status.json atomically twice a second, shows the operator a
live status, and stops the session safely when anything goes wrong: Ctrl-C and SIGTERM ask the
real-time process for a tapered stop; if the real-time process dies, the devices' own watchdogs take
the damper and vibrator to their safe states and the fault is recorded; if the logger dies, the
session is stopped (nothing may run unrecorded).
"""

from __future__ import annotations

import errno
import math
import multiprocessing as mp
import os
import signal
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil
from rich.console import Console
from rich.live import Live
from rich.progress import BarColumn, Progress, TextColumn
from rich.table import Table

from hil.emulator import EmulatorProcess
from viewer import ring_consumer
from viewer.rrd_file import Optimized, optimize_rrd

from . import fork_server, logger_role, rt_process
from . import rt_shared as rs
from .backends import hardware_for
from .config import Config

VIEWER_MIN_LIFE_S = 10.0  # a viewer replaced at the memory cap has run at least this long


@dataclass
class RunResult:
    exit_code: int
    state: str
    fault: str | None
    out_dir: Path
    session_path: Path
    report: dict = field(default_factory=dict)
    status: dict = field(default_factory=dict)


class Supervisor:
    def __init__(self, config: Config, out_dir: Path, console: Console | None = None, viewer: str = "rrd",
                 viewer_url: str | None = None):
        self.config = config
        self.viewer_mode = viewer
        self.viewer_url = viewer_url  # --viewer connect: a viewer already running
        self.recording_id = str(uuid.uuid4())  # one per session, shared by every process that logs
        self.viewer_restarts = 0  # after the viewer died
        self.viewer_files = 0  # rrd files begun after the first (after a death or at the memory cap)
        self.viewer_started_at = 0.0
        self.viewer_checked_at = 0.0
        self.retiring: list[mp.Process] = []  # viewers told to stop after their successor started
        self.handover = None  # (old viewer, its stop event): stopped once the successor is ready
        self.out_dir = Path(out_dir).absolute()  # the roles run in the fork server's directory
        self.session_path = self.out_dir / "session.h5"
        self.status_path = self.out_dir / "status.json"
        self.console = console or Console(stderr=True)
        self.ctx = fork_server.context(fork_server.FOR_SESSIONS)
        self.status = self.ctx.Array("d", rs.STATUS_SLOTS, lock=False)
        self.events = self.ctx.Queue()
        self.viewer_events = self.ctx.Queue()
        self.stop_event = self.ctx.Event()
        self.logger_done = self.ctx.Event()
        self.viewer_stop = self.ctx.Event()
        self.go = self.ctx.Event()  # the real-time process starts running once logger and viewer are up
        self.logger_ready = self.ctx.Event()
        self.viewer_ready = self.ctx.Event()
        self.hardware = None  # the backend's hardware side (rig.backends)
        self.emulator: EmulatorProcess | None = None
        self.web = None  # the web viewer of --viewer serve
        self.stopped_by: str | None = None  # the signal that asked for the stop (Ctrl-C: SIGINT)
        self.rrd_files: list[Path] = []  # the .rrd files this session's viewers wrote
        self.recordings: list[Optimized] = []  # what became of them at the end
        self.roles: dict[str, mp.Process] = {}
        self.fault: str | None = None
        self.report: dict = {}
        self.interrupted = 0
        self.status_write_failed = False

    # --- status.json --------------------------------------------------------------------------
    def status_dict(self) -> dict:
        s = self.status
        pids = {"supervisor": os.getpid()}
        if self.emulator is not None:
            pids["emulator"] = self.emulator.process.pid
        if self.web is not None:
            pids["web_viewer"] = self.web.process.pid
        for name, proc in self.roles.items():
            pids[name] = proc.pid
        def num(x):
            return None if isinstance(x, float) and math.isnan(x) else x
        return {
            "state": rs.STATES[int(s[rs.S_STATE])] if self.fault is None else "fault",
            "fault": self.fault,
            "pid": pids,
            "counters": {"samples": int(s[rs.S_SAMPLES]), "overruns": int(s[rs.S_OVERRUNS]),
                         "skipped_ticks": int(s[rs.S_SKIPPED]),
                         "repeated_ticks": int(s[rs.S_REPEATED]), "bad_frames": int(s[rs.S_BAD_FRAMES]),
                         "frames_missed": int(s[rs.S_FRAMES_MISSED]), "lost_ring_blocks": int(s[rs.S_LOGGER_LOST]),
                         "rows_logged": int(s[rs.S_LOGGER_ROWS]), "viewer_blocks": int(s[rs.S_VIEWER_BLOCKS]),
                         "viewer_cpu_s": float(s[rs.S_VIEWER_CPU]), "viewer_wall_s": float(s[rs.S_VIEWER_WALL])},
            "estimates": {"frequency_hz": num(s[rs.S_FREQUENCY]), "amplitude": num(s[rs.S_AMPLITUDE]),
                          "valid": bool(s[rs.S_VALID]), "damping": num(s[rs.S_DAMPING])},
            # the live figures are over the last five seconds (the final table's over the whole session)
            "timing": {"loop_latency_p99_last_5s_s": num(s[rs.S_LATENCY_P99]),
                       "lateness_p99_last_5s_s": num(s[rs.S_LATENESS_P99]),
                       "elapsed_s": num(s[rs.S_ELAPSED]), "duration_s": num(s[rs.S_DURATION])},
            "session": str(self.session_path),
            "stopped_by": self.stopped_by,
            "recordings": self._recordings(),
            "updated": time.time(),
            **({"mock_hardware": self.emulator.final_counters}
               if self.emulator is not None and self.emulator.final_counters else {}),
            **({"tick": self._tick_summary()} if self.report.get("tick_cpu_s") else {}),
        }

    def _tick_summary(self) -> dict:
        """The real-time process's final report, the whole session: its ticks' CPU time and the
        cycle collector's work (after the session only)."""
        r = self.report
        out = {}
        for key in ("tick_cpu_s", "tick_cpu_to_command_s"):
            x = np.asarray(r.get(key, []))
            if x.size:
                out[key] = {f"p{q:g}": float(np.percentile(x, q)) for q in (50, 99, 100)}
        out["garbage_collector"] = r.get("garbage_collector")
        return out

    def _recordings(self) -> list[dict]:
        """This session's .rrd files (not those an earlier session left in the directory) and, once
        optimised, what became of them."""
        done = {r.path: r for r in self.recordings}
        out = []
        for path in self.rrd_files:
            r = done.get(path)
            out.append({"file": path.name, "description": r.describe() if r else None,
                        **({"optimized": r.optimized, "seconds": r.seconds, "chunks": r.chunks_after,
                            "lower_bound": r.lower_bound, "error": r.error} if r else {})})
        return out

    def write_status(self) -> None:
        try:
            rs.write_status_file(self.status_path, self.status_dict())
        except OSError as exc:  # a full disk: the session is stopped by the logger's error, not by this
            if not self.status_write_failed:
                self.status_write_failed = True
                self.event("warning", f"cannot write {self.status_path}: {exc.strerror or exc}")

    def event(self, level: str, message: str) -> None:
        self.events.put((float(self.status[rs.S_ELAPSED]), level, "supervisor", message))

    # --- the session --------------------------------------------------------------------------
    def start(self) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.status[rs.S_STATE] = rs.CONFIGURED
        self.write_status()
        self.hardware = hardware_for(self.config, self.ctx)
        endpoints = self.hardware.start()
        self.emulator = self.hardware.emulator  # mock hardware only (its faults, pid and counters)
        for warning in endpoints.get("warnings", []):
            self.event("warning", f"emulator: {warning}")
        truth_ring = endpoints.get("truth_ring")
        truth_columns = tuple(endpoints["truth_columns"]) if truth_ring else None
        if self.viewer_mode == "serve":
            from viewer.web_viewer import start_web_viewer

            self.web = start_web_viewer()
            self.console.print(f"live dashboard: {self.web.url}", markup=False, highlight=False)
        ready_parent, ready_child = self.ctx.Pipe()
        # the final report on a one-way pipe, not a Queue: a child holding a Queue holds its read end
        # too, so with the supervisor gone its exit would wait forever on a full pipe
        self.results, results_writer = self.ctx.Pipe(duplex=False)
        toml = self.config.to_toml()
        rt = self.ctx.Process(target=rt_process.main, name="rig-rt",
                              args=(toml, endpoints, self.status, self.events, self.stop_event, ready_child,
                                    results_writer, self.go))
        rt.start()
        results_writer.close()  # the real-time process holds the only writer: its death is EOF here
        self.roles["rt"] = rt
        if not ready_parent.poll(60):
            raise RuntimeError("the real-time process did not start")
        rings = ready_parent.recv()
        if "error" in rings:
            raise RuntimeError(f"the real-time process could not start: {rings['error']}")
        self.roles["logger"] = self.ctx.Process(target=logger_role.main, name="rig-logger", args=(
            logger_role.LoggerContext(
                str(self.session_path), toml, self.config.session.sample_rate_hz, self.config.session.backend,
                rings, self.status, self.events, self.logger_done, recording_id=self.recording_id,
                truth_ring=truth_ring, truth_columns=truth_columns, ready_event=self.logger_ready,
                viewer_events=self.viewer_events if self.viewer_mode != "none" else None,
                can_log=self.config.run.can_log),))
        self.rings = rings
        self.roles["logger"].start()
        self.start_viewer()
        deadline = time.monotonic() + 60
        while not (self.logger_ready.is_set() and self.viewer_ready.is_set()):
            if not rt.is_alive():  # e.g. arming failed: say why, not that the others did not start
                self._take_report(timeout_s=2.0)
                raise RuntimeError(self.report.get("fault") or f"the real-time process ended (exit {rt.exitcode})")
            if time.monotonic() > deadline or not self.roles["logger"].is_alive():
                raise RuntimeError("the logger or the viewer did not start")
            time.sleep(0.02)
        self.go.set()
        self.write_status()

    def _next_rrd_file(self) -> str:
        """The next viewer's file, session.N.rrd: never one an earlier session left in the directory."""
        self.viewer_files += 1
        while (self.out_dir / f"session.{self.viewer_files}.rrd").exists():
            self.viewer_files += 1
        return f"session.{self.viewer_files}.rrd"

    def start_viewer(self) -> None:
        rrd = str(self.out_dir / "session.rrd") if self.viewer_mode in ("rrd", "serve", "connect") else None
        if rrd and self.viewer_files:
            # a restarted viewer: its own file, the same recording id (Rerun opens them as one)
            rrd = str(self.out_dir / f"session.{self.viewer_files}.rrd")
        if rrd:
            self.rrd_files.append(Path(rrd))
        self.viewer_stop = self.ctx.Event()  # each viewer its own: a retired one stops, its successor runs
        if self.roles.get("viewer") is not None:
            self.viewer_ready = self.ctx.Event()  # the successor's own: the handover waits for it
        self.viewer_started_at = time.monotonic()
        self.roles["viewer"] = self.ctx.Process(
            target=ring_consumer.main, name="rig-viewer", args=(ring_consumer.ViewerContext(
                {name: ring for name, ring in self.rings.items() if name in rs.VIEWER_RINGS}, rs.RINGS, self.status,
                rs.S_VIEWER_BLOCKS, self.viewer_stop, rrd, self.recording_id,
                self.config.controller.amplitude_gate_m_s2, self.viewer_ready, self.viewer_events,
                (rs.S_VIEWER_CPU, rs.S_VIEWER_WALL), self.web.grpc_url if self.web else self.viewer_url),))
        self.roles["viewer"].start()

    def request_stop(self, signum=None, _frame=None):
        self.interrupted += 1
        if self.stopped_by is None and signum is not None:
            self.stopped_by = signal.Signals(signum).name
        self.stop_event.set()

    def watch(self, live: Live | None, view) -> None:
        last_status = 0.0
        rt = self.roles["rt"]
        self.report = {}
        heartbeat, heartbeat_at = -1.0, time.monotonic()
        while rt.is_alive():
            rt.join(0.1)
            # a real-time process that stops ticking while running is as good as dead: end it, the
            # devices' watchdogs take them to their safe states
            ticks = float(self.status[rs.S_TICKS])
            if ticks != heartbeat or int(self.status[rs.S_STATE]) != rs.RUNNING:
                heartbeat, heartbeat_at = ticks, time.monotonic()
            elif time.monotonic() - heartbeat_at > self.config.run.heartbeat_timeout_s and self.fault is None:
                self.fault = f"the real-time process stopped answering for {self.config.run.heartbeat_timeout_s:g} s"
                self.event("fault", self.fault + ": ended; the devices' watchdogs took over")
                rt.kill()
            # take the final report while the process lives: it cannot exit before it was read
            self._take_report()
            if not self.roles["logger"].is_alive() and not self.stop_event.is_set():
                self.fault = self.fault or self._logger_fault()
                self.event("fault", self.fault + ": stopping the session")
                self.stop_event.set()
            viewer = self.roles["viewer"]
            if not viewer.is_alive() and not self.viewer_stop.is_set() and self.viewer_restarts < 3:
                self.viewer_restarts += 1  # a viewer may fail; the session goes on and it comes back
                name = self._next_rrd_file()
                self.event("warning", f"the viewer died (exit {viewer.exitcode}); restarting it into {name}")
                self.start_viewer()
            self._check_viewer_memory()
            if self.emulator is not None and not self.emulator.process.is_alive() and self.fault is None:
                self.fault = "the emulator died"
                self.event("fault", self.fault)
            now = time.monotonic()
            if now - last_status >= 0.5:
                self.write_status()
                last_status = now
                if live is not None:
                    live.update(view())
        code = rt.exitcode
        if not self.report:
            self._take_report(timeout_s=2.0)
        if code != 0:
            reason = self.report.get("fault") if self.report else None
            if code < 0:
                reason = f"the real-time process died (signal {-code}); the devices' watchdogs took over"
            self.fault = self.fault or reason or f"the real-time process ended with exit {code}"
            self.event("fault", self.fault)

    def _check_viewer_memory(self) -> None:
        """The viewer's memory grows with the rerun SDK (about 6 MiB a minute, rig soak): past the
        cap it is replaced by a fresh one writing the next rrd file. The successor starts first and
        the old one drains its rings and closes its file after, so the live view loses nothing."""
        cap = self.config.run.viewer_memory_cap_mib
        now = time.monotonic()
        self.retiring = [p for p in self.retiring if p.is_alive()]
        if self.handover is not None:
            old, old_stop = self.handover
            if self.viewer_ready.is_set() or not self.roles["viewer"].is_alive():
                old_stop.set()  # the successor reads the rings now: the old one drains and closes
                self.retiring.append(old)
                self.handover = None
            return
        if cap <= 0 or now - self.viewer_checked_at < 1.0 or self.viewer_stop.is_set():
            return
        self.viewer_checked_at = now
        viewer = self.roles["viewer"]
        if not viewer.is_alive() or now - self.viewer_started_at < VIEWER_MIN_LIFE_S:
            return
        try:
            rss_mib = psutil.Process(viewer.pid).memory_info().rss / 2**20
        except psutil.Error:
            return
        if rss_mib <= cap:
            return
        old_stop = self.viewer_stop
        name = self._next_rrd_file()
        self.event("info", f"the viewer uses {rss_mib:.0f} MiB (run.viewer_memory_cap_mib = {cap:g}): "
                           f"continuing in {name} with a fresh one")
        self.start_viewer()
        self.handover = (viewer, old_stop)

    def _logger_fault(self) -> str:
        code = int(self.status[rs.S_LOGGER_ERRNO])
        if code > 0:
            name = errno.errorcode.get(code, str(code))
            return f"the logger could not write {self.session_path}: {os.strerror(code)} ({name})"
        if code < 0:
            return f"the logger could not write {self.session_path}"
        return f"the logger died (exit {self.roles['logger'].exitcode})"

    def _take_report(self, timeout_s: float = 0.0) -> None:
        try:
            if self.results.poll(timeout_s):
                self.report = self.results.recv()
        except (EOFError, OSError):  # the real-time process died without a report
            pass

    def abort(self, why: str) -> None:
        """The supervisor itself failed: stop the session the safe way (a taper), then end the roles."""
        if self.fault is None:
            self.event("fault", why + ": stopping the session")
        self.fault = self.fault or why
        self.stop_event.set()
        rt = self.roles.get("rt")
        if rt is not None:
            deadline = time.monotonic() + self.config.run.taper_s + 5.0
            while rt.is_alive() and time.monotonic() < deadline:
                self._take_report(timeout_s=0.1)  # it cannot exit before its report is read
            if rt.is_alive():
                rt.kill()  # the devices' watchdogs take over
                rt.join(5)

    def finish(self, optimize_recordings: bool = True) -> None:
        self.logger_done.set()
        self.viewer_stop.set()
        if self.handover is not None:
            self.handover[1].set()
            self.retiring.append(self.handover[0])
        for proc in [self.roles.get("logger"), self.roles.get("viewer"), *self.retiring]:
            if proc is not None:
                proc.join(20)
                if proc.is_alive():
                    proc.kill()
                    proc.join(5)
        if self.hardware is not None:
            self.hardware.stop()
        if self.web is not None:
            self.web.stop()
        self.status[rs.S_STATE] = rs.FAULT if self.fault else rs.CLOSED
        self.write_status()  # the session is over: what follows only tidies its files
        if optimize_recordings:
            self.optimize_recordings()
            self.write_status()

    def optimize_recordings(self) -> None:
        """Every role has stopped and the rig is at rest: compact the dashboard's .rrd files (about a
        second for a 10-minute session); a failure leaves a file as recorded and says so."""
        for path in self.rrd_files:
            if not path.exists():  # its viewer never got to open it
                continue
            with self.console.status(f"optimising the dashboard recording {path.name}"):
                result = optimize_rrd(path)
            self.recordings.append(result)
            if result.error is not None:
                self.console.print(f"[yellow]warning:[/] {result.describe()}")


def _view(sup: Supervisor):
    s = sup.status
    d = sup.status_dict()
    elapsed = s[rs.S_ELAPSED]
    duration = s[rs.S_DURATION] or 1.0
    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[times]}"))
    bar.add_task(d["state"], total=duration, completed=min(elapsed, duration),
                 times=f"{elapsed:5.1f} / {duration:.1f} s")
    t = Table.grid(padding=(0, 2))
    f = s[rs.S_FREQUENCY]
    lat = s[rs.S_LATENCY_P99]
    t.add_row(bar)
    t.add_row(f"f {f:6.2f} Hz  amplitude {s[rs.S_AMPLITUDE]:7.3f} m/s²  valid {bool(s[rs.S_VALID])}  "
              f"damping {s[rs.S_DAMPING]:.2f}  overruns {int(s[rs.S_OVERRUNS])}  "
              f"latency p99 {1000 * lat if math.isfinite(lat) else float('nan'):.2f} ms  "
              f"bad frames {int(s[rs.S_BAD_FRAMES])}  lost blocks {int(s[rs.S_LOGGER_LOST])}")
    return t


def run_session(config: Config, out_dir: Path, console: Console | None = None, viewer: str = "rrd",
                viewer_url: str | None = None) -> RunResult:
    sup = Supervisor(config, out_dir, console, viewer, viewer_url)
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, sup.request_stop)
    signal.signal(signal.SIGTERM, sup.request_stop)
    try:
        try:
            # a first run compiles numba's kernels in every role (make setup caches most of them)
            with sup.console.status("starting the roles: opening the devices, compiling kernels on first use"):
                sup.start()
        except BaseException as exc:  # noqa: BLE001 - nothing may be left running
            sup.fault = str(exc) or type(exc).__name__
            for proc in sup.roles.values():
                if proc.is_alive():
                    proc.kill()
            sup.finish()
            if not isinstance(exc, Exception):
                raise  # interrupted from outside: cleaned up, and the interruption goes on
            return RunResult(1, "fault", sup.fault, sup.out_dir, sup.session_path)
        interrupted = False
        try:
            if sup.console.is_terminal:
                with Live(_view(sup), console=sup.console, refresh_per_second=4, transient=True) as live:
                    sup.watch(live, lambda: _view(sup))
            else:
                sup.watch(None, lambda: None)
        except Exception as exc:  # noqa: BLE001 - whatever broke here, the session still stops safely
            sup.abort(f"the supervisor failed: {type(exc).__name__}: {exc}")
        except BaseException as exc:
            # interrupted from outside (SystemExit, a test's timeout): the session still stops safely
            # and no role is left running, waiting for a stop that would never come; then it goes on
            interrupted = True
            sup.abort(f"the supervisor was interrupted: {type(exc).__name__}")
            raise
        finally:
            sup.finish(optimize_recordings=not interrupted)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    code = 0 if sup.fault is None else 1
    return RunResult(code, "fault" if sup.fault else "closed", sup.fault, sup.out_dir, sup.session_path,
                     sup.report, sup.status_dict())
