"""A real-time session writer killed with SIGKILL: every row flushed up to a second before is readable,
and `rig recover` makes a copy that opens normally."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from daq.session import open_session
from rig.cli import main

from .conftest import REPO

WRITER = textwrap.dedent("""
    import json, sys, time
    import numpy as np
    from daq.session import SessionWriter
    path, status = sys.argv[1], sys.argv[2]
    w = SessionWriter(path, mode="realtime", backend="mock", sample_rate_hz=1000.0, config_toml="",
                      software_version="test", chunk_rows=1000, flush_interval_s=0.2)
    w.event(0.0, "info", "test", "started")
    k = 0
    while True:
        t = (k + np.arange(50)) / 1000.0
        w.append("signals", time=t, a_body=t, a_wheel=t, defl_susp=t, defl_tyre=t, x_input=t)
        k += 50
        if w.flush_if_due():
            with open(status + ".tmp", "w") as fh:
                json.dump({"flushed_rows": k, "at": time.monotonic()}, fh)
            import os; os.replace(status + ".tmp", status)
        time.sleep(0.005)
""")


@pytest.mark.timeout(60)
def test_sigkill_keeps_flushed_rows_and_recover_makes_a_normal_file(tmp_path):
    path = tmp_path / "session.h5"
    status = tmp_path / "status.json"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(status)], cwd=REPO,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if status.exists() and json.loads(status.read_text())["flushed_rows"] > 3000:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the writer never flushed")
        time.sleep(0.5)
        snapshot_one_second_before = json.loads(status.read_text())  # at most ~0.2 s old
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    with open_session(path) as f:  # SWMR fallback
        t = f["signals/time"][()]
        assert len(t) >= snapshot_one_second_before["flushed_rows"]
        np.testing.assert_array_equal(t, np.arange(len(t)) / 1000.0)
        assert f["events"][0]["message"] == b"started"
    out = tmp_path / "clean.h5"
    assert main(["recover", str(path), "--out", str(out)]) == 0
    with h5py.File(out, "r") as f:  # opens normally
        assert f["signals/time"].shape[0] == len(t)
        assert f.attrs["format"] == "rig-session"
        assert f.attrs["recovered_from"] == str(path)


def test_recover_refuses_to_overwrite_its_source(tmp_path, capsys):
    from daq.channels import TRUTH_STATES
    from daq.session import SessionWriter

    path = tmp_path / "s.h5"
    with SessionWriter(path, mode="realtime", backend="mock", sample_rate_hz=1000.0, config_toml="",
                       software_version="t", truth_states=TRUTH_STATES):
        pass
    assert main(["recover", str(path), "--out", str(path)]) == 1
    assert "copy" in capsys.readouterr().err
