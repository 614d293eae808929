"""`--viewer serve`: the Rerun web viewer and its gRPC proxy, bound to 127.0.0.1 only.

Rerun's own `serve_grpc()` / `serve_web_viewer()` listen on 0.0.0.0; the `rerun` command line takes
`--bind`, so the viewer is that program, started here with loopback addresses and free ports. The
viewer role then streams to the proxy (and keeps writing session.rrd beside it). It runs under
`viewer.web_guard`, which ends it when the supervisor dies."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from . import web_guard

LOOPBACK = "127.0.0.1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def rerun_executable() -> str:
    beside = Path(sys.executable).parent / "rerun"
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun program (from rerun-sdk) is not installed")
    return found


@dataclass
class WebViewer:
    process: subprocess.Popen
    grpc_port: int
    web_port: int

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{LOOPBACK}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """What the operator opens in a browser."""
        return f"http://{LOOPBACK}:{self.web_port}/?url=rerun%2Bhttp://{LOOPBACK}:{self.grpc_port}/proxy"

    def stop(self) -> None:
        """The whole process group: the `rerun` on PATH is rerun-sdk's Python launcher, which runs
        the viewer binary as its child, and ending the launcher alone left that child serving. The
        guard (`process`) ends the group; what it leaves after its grace time is killed here."""
        try:
            self.process.terminate()
            self.process.wait(web_guard.GRACE_S + 5)
        except subprocess.TimeoutExpired:
            self._signal_group(signal.SIGKILL)
            self.process.wait(5)
        deadline = time.monotonic() + 10.0
        while self._group_alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        if self._group_alive():
            self._signal_group(signal.SIGKILL)

    def _signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.process.pid, sig)
        except ProcessLookupError:
            pass

    def _group_alive(self) -> bool:
        try:
            os.killpg(self.process.pid, 0)
        except ProcessLookupError:
            return False
        return True


def start_web_viewer(timeout_s: float = 30.0) -> WebViewer:
    grpc_port, web_port = _free_port(), _free_port()
    env = {**os.environ, "RERUN_ANALYTICS": "0"}  # no network here: no usage reports
    # the guard runs rerun and ends it, with the binary it starts, when this process is gone
    rerun = [rerun_executable(), "--serve-web", "--bind", LOOPBACK, "--port", str(grpc_port),
             "--web-viewer-port", str(web_port), "--hide-welcome-screen"]
    proc = subprocess.Popen([sys.executable, "-m", "viewer.web_guard", *rerun],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, env=env,
                            start_new_session=True)  # its own group, which the guard leads
    viewer = WebViewer(proc, grpc_port, web_port)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the rerun web viewer exited at start (status {proc.returncode})")
        try:
            with urllib.request.urlopen(f"http://{LOOPBACK}:{web_port}/", timeout=1) as r:
                if r.status == 200:
                    return viewer
        except OSError:
            time.sleep(0.2)
    viewer.stop()
    raise RuntimeError("the rerun web viewer did not answer in time")
