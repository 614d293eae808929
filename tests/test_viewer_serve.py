"""`--viewer serve`: every listening socket of every role of the session (the supervisor, the emulator,
the real-time process, the logger, the viewer, the web viewer and their children) is on 127.0.0.1, and
the web viewer answers."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import time
import urllib.request

import psutil
import pytest

from rig.config import load_config
from rig.supervisor import Supervisor

from .conftest import CONFIGS
from .faults.harness import alive, run_cli, status_of, wait_for

pytestmark = pytest.mark.timeout(150)


def listening(pid):
    try:
        proc = psutil.Process(pid)
        procs = [proc, *proc.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []
    out = []
    for p in procs:
        try:
            # TCP sockets that listen, and every bound UDP socket (UDP has no listening state)
            out += [c.laddr for c in p.net_connections(kind="inet")
                    if c.status == psutil.CONN_LISTEN or (c.type == socket.SOCK_DGRAM and c.laddr)]
        except psutil.NoSuchProcess:
            pass
    return out


def serve_session(tmp_path, check, duration_s: float = 6.0):
    config = load_config(CONFIGS / "mock.toml", duration_s=duration_s)
    sup = Supervisor(config, tmp_path / "s", viewer="serve")
    sup.start()
    try:
        t0 = time.monotonic()
        while sup.status_dict()["state"] != "running" and time.monotonic() - t0 < 60:
            time.sleep(0.1)
        pids = sup.status_dict()["pid"]
        assert "web_viewer" in pids
        sockets = [addr for pid in pids.values() for addr in listening(pid)]
        assert sockets, "nothing listens at all"
        assert all(addr.ip == "127.0.0.1" for addr in sockets), sockets
        ports = {addr.port for addr in sockets}
        assert sup.web.web_port in ports and sup.web.grpc_port in ports
        assert sup.emulator.endpoints["can_port"] in ports
        with urllib.request.urlopen(f"http://127.0.0.1:{sup.web.web_port}/", timeout=5) as r:
            assert r.status == 200
            assert b"rerun" in r.read().lower()
        # the `rerun` launcher runs the viewer binary as its child: both must end with the session
        launcher = psutil.Process(sup.web.process.pid)
        web_procs = [launcher, *launcher.children(recursive=True)]
        assert len(web_procs) >= 2
        check(sup)
        sup.watch(None, lambda: None)
    finally:
        sup.finish()
    assert sup.fault is None
    assert (tmp_path / "s" / "session.rrd").stat().st_size > 10_000
    assert sup.web.process.poll() is not None  # stopped with the session ...
    assert not [p.pid for p in web_procs if alive(p.pid)], "the web viewer's binary outlived the session"


def test_serve_binds_loopback_only_and_the_page_answers(tmp_path):
    serve_session(tmp_path, lambda sup: None)


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
SERIES_HUES = 4  # the dashboard's series colours: 7 hues measured with data, 1 on the empty viewer
if os.environ.get("RIG_REQUIRE_BROWSER") and not (CHROMIUM and CHROMEDRIVER):  # CI installs them (make tools)
    raise RuntimeError("chromium and chromium-driver are not installed although RIG_REQUIRE_BROWSER is set "
                       "(apt-get install chromium chromium-driver)")


def _pixels(png: bytes):
    import io

    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def _series_hues(png: bytes) -> int:
    """How many distinct hues (30 degree bins) strongly coloured pixels take, each on at least 0.05 %
    of the picture: the plotted series. The viewer's chrome is greys and white but for a logo, a
    warning and a button (one hue of 30 degrees on its welcome page, measured)."""
    import numpy as np

    rgb = _pixels(png)[40:]  # below the top bar
    mx, mn = rgb.max(axis=2), rgb.min(axis=2)
    colourful = (mx - mn) > 80
    r, g, b = (rgb[..., i][colourful].astype(float) for i in range(3))
    hue = np.degrees(np.arctan2(np.sqrt(3.0) * (g - b), 2.0 * r - g - b)) % 360.0
    counts = np.bincount((hue // 30).astype(int), minlength=12)
    return int(np.sum(counts >= 0.0005 * mx.size))


@pytest.mark.skipif(CHROMIUM is None or CHROMEDRIVER is None,
                    reason="needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver; "
                           "make tools installs them)")
def test_a_browser_draws_the_live_dashboard(tmp_path):
    """A real browser (headless Chromium driven by Selenium, WebGL on SwiftShader) opens the served
    URL, the WASM viewer starts (its canvas takes the window, the loading text goes), it draws the
    session's series (many hues of strongly coloured lines, where the empty viewer has one), and
    nothing in the viewer panics. (Not checked: that the plots move while the session runs. On 2
    cores the software-rendered page answers the driver only every 20-30 s while the session runs,
    so a screenshot "during" the session is not one.)"""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    seen: dict = {}

    def browse(sup):
        options = webdriver.ChromeOptions()
        for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                    "--window-size=1280,800", "--disable-background-networking", "--disable-component-update",
                    "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}"):
            options.add_argument(arg)
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
        # the browser renders WebGL in software (SwiftShader), on every core it can get: at normal
        # priority it starved the session's real-time loop into its fault on 2 cores. Niced, the
        # processes it starts later (renderers, the GPU process) inherit it
        for p in psutil.Process(driver.service.process.pid).children(recursive=True):
            try:
                p.nice(19)
            except psutil.Error:
                pass
        try:
            driver.set_page_load_timeout(60)
            driver.get(sup.web.url)
            state = {}
            deadline = time.monotonic() + 60.0  # a software rasteriser on 2 busy cores
            while time.monotonic() < deadline:
                state = driver.execute_script(
                    "const c = document.querySelector('canvas');"
                    "return {w: c ? c.width : 0, h: c ? c.height : 0, text: document.body.innerText};")
                started = state["w"] >= 1000 and "loading" not in state["text"].lower()
                if started and _series_hues(driver.get_screenshot_as_png()) >= SERIES_HUES:
                    break
                time.sleep(0.5)
            seen["state"] = state
            seen["shot"] = driver.get_screenshot_as_png()
            seen["log"] = driver.get_log("browser")
        finally:
            driver.quit()

    serve_session(tmp_path, browse, duration_s=12.0)
    assert seen["state"]["w"] >= 1000 and "loading" not in seen["state"]["text"].lower(), seen["state"]
    assert _series_hues(seen["shot"]) >= SERIES_HUES, "the viewer started but drew no series"
    panics = [e["message"] for e in seen["log"] if "panic" in e["message"].lower()]
    assert not panics, panics


def test_connect_streams_to_a_viewer_already_running(tmp_path, capsys):
    from rig.cli import main
    from viewer.web_viewer import start_web_viewer

    web = start_web_viewer()  # "a viewer already running"
    try:
        out = tmp_path / "s"
        assert main(["run", "--out", str(out), "--duration", "2", "--viewer", "connect",
                     "--viewer-url", web.grpc_url]) == 0
        assert (out / "session.rrd").stat().st_size > 10_000
        assert web.process.poll() is None  # the session leaves someone else's viewer running
    finally:
        web.stop()
    assert main(["run", "--out", str(tmp_path / "t"), "--viewer", "connect"]) == 2
    assert "--viewer-url" in capsys.readouterr().err


def test_the_web_viewer_ends_when_the_supervisor_is_killed(tmp_path):
    # the rerun launcher and its viewer binary watch nothing: their guard (viewer/web_guard.py) ends
    # them when the supervisor is gone, SIGKILL included, so no server is left on the ports
    out = tmp_path / "s"
    proc = run_cli(out, "--duration", "30", "--viewer", "serve", "--set", "run.taper_s=0.5")
    web: list[psutil.Process] = []
    try:
        wait_for(lambda: (status_of(out) or {}).get("state") == "running", 60, "the session never ran")
        guard = psutil.Process(status_of(out)["pid"]["web_viewer"])
        web = [guard, *guard.children(recursive=True)]
        assert len(web) >= 3, web  # the guard, rerun's launcher and the viewer binary
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        wait_for(lambda: not any(alive(p.pid) for p in web), 30, "the web viewer outlived the supervisor")
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in [p.pid for p in web] + list((status_of(out) or {}).get("pid", {}).values()):
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
