"""The Rerun dashboard: the live .rrd of a short mock session and `rig replay` of its file agree with it."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from rerun.chunk import RrdReader

from daq.session import read_group
from rig.cli import main

pytestmark = pytest.mark.timeout(120)

EXPECTED = {"/signals/a_body", "/signals/a_wheel", "/signals/defl_susp", "/signals/defl_tyre", "/signals/x_input",
            "/estimate/frequency_hz", "/estimate/amplitude", "/estimate/amplitude_gate", "/control/damping",
            "/timing/latency_s", "/timing/overrun", "/truth/frequency_hz", "/events", "/gain/defl_tyre"}


def entities(path):
    """entity path -> (rows, {column: values}) of a recording read back from disk."""
    out: dict[str, list] = {}
    for ch in RrdReader(str(path)).stream():
        rb = ch.to_record_batch()
        out.setdefault(ch.entity_path, []).append(rb)
    return out


def scalars(batches, timeline="time"):
    t, v = [], []
    for rb in batches:
        names = rb.schema.names
        if "Scalars:scalars" not in names or timeline not in names:
            continue
        t.append(rb.column(timeline).to_numpy().astype("timedelta64[ns]").astype(np.int64) / 1e9)
        v.append(np.array([x[0] if x is not None else np.nan for x in rb.column("Scalars:scalars").to_pylist()],
                          dtype=float))
    if not t:
        return np.array([]), np.array([])
    t, v = np.concatenate(t), np.concatenate(v)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


@pytest.fixture
def session(short_mock_run):
    return short_mock_run


def test_the_live_rrd_matches_the_session_file(session):
    reader = RrdReader(str(session / "session.rrd"))
    with h5py.File(session / "session.h5", "r") as f:
        recording_id = f.attrs["recording_id"]
        sig = read_group(f, "signals")
        est = read_group(f, "estimates")
    recs = reader.recordings()
    assert [r.recording_id for r in recs] == [recording_id]
    assert reader.blueprints(), "the blueprint is stored"
    got = entities(session / "session.rrd")
    assert EXPECTED <= set(got)
    t, a = scalars(got["/signals/a_wheel"])
    assert len(t) == len(sig["time"])
    np.testing.assert_allclose(a, sig["a_wheel"], rtol=1e-12, atol=1e-12)
    t, f_est = scalars(got["/estimate/frequency_hz"])
    expected = np.where(est["valid"], est["frequency_hz"], np.nan)
    np.testing.assert_allclose(f_est, expected, rtol=1e-12, equal_nan=True)


def test_replay_gives_the_same_entities_and_values(session, tmp_path, capsys):
    rrd = tmp_path / "replay.rrd"
    assert main(["replay", str(session / "session.h5"), "--rrd", str(rrd)]) == 0
    capsys.readouterr()
    live = entities(session / "session.rrd")
    again = entities(rrd)
    assert EXPECTED <= set(again)
    with h5py.File(session / "session.h5", "r") as f:
        assert [r.recording_id for r in RrdReader(str(rrd)).recordings()] == [f.attrs["recording_id"]]
    for path in ("/signals/a_wheel", "/estimate/frequency_hz", "/control/damping", "/signals/defl_tyre"):
        t1, v1 = scalars(live[path])
        t2, v2 = scalars(again[path])
        np.testing.assert_allclose(t1, t2)
        np.testing.assert_allclose(v1, v2, equal_nan=True)


def test_replay_of_a_lockstep_session(tmp_path, capsys):
    h5 = tmp_path / "s.h5"
    assert main(["sim", "--damping", "adaptive", "--duration", "5", "--out", str(h5)]) == 0
    assert main(["replay", str(h5), "--rrd", str(tmp_path / "s.rrd")]) == 0
    capsys.readouterr()
    got = entities(tmp_path / "s.rrd")
    t, v = scalars(got["/signals/x_input"])
    assert len(t) == 5000
    assert "/truth/frequency_hz" in got


def test_recordings_are_optimised_at_the_end_of_a_session_and_after_replay(session, tmp_path, capsys):
    import json

    from viewer.rrd_file import chunk_stats

    status = json.loads((session / "status.json").read_text())
    (done,) = status["recordings"]
    assert done["file"] == "session.rrd" and done["error"] is None
    effective, bound = chunk_stats(session / "session.rrd")
    assert effective <= 4 * bound, (effective, bound)
    assert (done["chunks"], done["lower_bound"]) == (effective, bound)
    rrd = tmp_path / "replay.rrd"
    assert main(["replay", str(session / "session.h5"), "--rrd", str(rrd)]) == 0
    assert "x the lower bound" in capsys.readouterr().out
    effective, bound = chunk_stats(rrd)
    assert effective <= 4 * bound, (effective, bound)
    assert not list(tmp_path.glob("*.optimizing")) and not list(session.glob("*.optimizing"))


def test_the_file_stream_gathers_live_batches_into_few_chunks_and_loses_nothing(tmp_path):
    from viewer.dashboard import FILE_BATCH_S, DashboardLogger

    rng = np.random.default_rng(3)
    path = tmp_path / "live.rrd"
    dash = DashboardLogger("gathered", 0.5, rrd_path=str(path))
    fs, batch, seconds = 1000, 37, 65.0  # batches as the viewer role pops them, an odd size
    n = int(seconds * fs)
    t_all = np.arange(n) / fs
    v_all = rng.normal(size=n)
    for i in range(0, n, batch):
        dash.control(t_all[i:i + batch], v_all[i:i + batch])
        if i % 1000 == 0:
            dash.publish_gain(float(t_all[i]))
    dash.close()
    got = entities(path)
    t, v = scalars(got["/control/damping"])
    np.testing.assert_array_equal(v, v_all)
    np.testing.assert_allclose(t, t_all, atol=1e-9)
    # one chunk per FILE_BATCH_S of sample time (and the rest), not one per batch
    assert len(got["/control/damping"]) <= int(np.ceil(seconds / FILE_BATCH_S)) + 1
    assert len(got["/gain/defl_tyre"]) < 65 / 4  # rows logged one by one are gathered too


def test_a_recording_written_batch_by_batch_is_optimised_and_an_interrupted_optimisation_leaves_no_trace(
        tmp_path, monkeypatch):
    import subprocess as sp

    from viewer import rrd_file
    from viewer.dashboard import DashboardLogger

    path = tmp_path / "live.rrd"
    dash = DashboardLogger("batch-by-batch", 0.5, rrd_path=str(path), file_batch_s=0.0)  # as a live viewer gets it
    t = np.arange(30_000) / 1000
    for i in range(0, len(t), 40):
        dash.control(t[i:i + 40], np.sin(t[i:i + 40]))
    dash.close()
    original = path.read_bytes()
    real_run = sp.run

    def interrupted(cmd, **kw):
        if "optimize" in cmd:
            (tmp_path / "live.rrd.optimizing").write_bytes(b"half")
            raise KeyboardInterrupt
        return real_run(cmd, **kw)

    monkeypatch.setattr(rrd_file.subprocess, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        rrd_file.optimize_rrd(path)
    assert path.read_bytes() == original and list(tmp_path.iterdir()) == [path]
    monkeypatch.setattr(rrd_file.subprocess, "run", real_run)
    result = rrd_file.optimize_rrd(path)
    assert result.optimized and result.error is None
    assert result.chunks_before > 4 * result.lower_bound >= result.chunks_after
    assert list(tmp_path.iterdir()) == [path]
    again = rrd_file.optimize_rrd(path)  # compact now: left as it is
    assert not again.optimized and again.bytes_after == result.bytes_after


def test_a_recording_the_optimiser_cannot_read_is_left_as_it_was(tmp_path):
    from viewer.rrd_file import optimize_rrd

    path = tmp_path / "broken.rrd"
    path.write_bytes(b"not a recording" * 1000)
    result = optimize_rrd(path)
    assert result.error is not None and "left as recorded" in result.describe()
    assert path.read_bytes() == b"not a recording" * 1000
    assert list(tmp_path.iterdir()) == [path]


def test_recordings_an_earlier_session_left_in_the_directory_are_not_touched(tmp_path):
    import json
    import os
    import subprocess
    import sys

    from .conftest import REPO

    out = tmp_path / "s"
    out.mkdir()
    stale = out / "session.1.rrd"  # a restarted viewer's file of an earlier session here
    stale.write_bytes(b"an earlier session's recording")
    os.utime(stale, (1_000_000_000, 1_000_000_000))
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--out", str(out), "--duration", "1"], cwd=REPO,
                          capture_output=True, text=True, timeout=100)
    assert proc.returncode == 0, proc.stderr
    assert stale.read_bytes() == b"an earlier session's recording" and stale.stat().st_mtime == 1_000_000_000
    status = json.loads((out / "status.json").read_text())
    assert [r["file"] for r in status["recordings"]] == ["session.rrd"]
    assert "session.1.rrd" not in proc.stdout


def test_a_recording_its_viewer_never_closed_is_still_optimised(tmp_path):
    # a viewer killed outright leaves its file without the chunk index (rrd stats cannot count it);
    # the optimiser reads the stream regardless
    import subprocess
    import sys

    from viewer.rrd_file import chunk_stats, optimize_rrd

    from .conftest import REPO

    path = tmp_path / "killed.rrd"
    script = f"""
import os, time, numpy as np
from viewer.dashboard import DashboardLogger
dash = DashboardLogger("killed", 0.5, rrd_path={str(path)!r}, file_batch_s=0.0)
t = np.arange(20_000) / 1000
for i in range(0, len(t), 40):
    dash.control(t[i:i + 40], np.sin(t[i:i + 40]))
dash.outputs[0].rec.flush()
os._exit(0)  # as kill -9: no close, no index
"""
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    with pytest.raises(Exception):  # noqa: B017 - what rrd stats says of a file without its index
        chunk_stats(path)
    result = optimize_rrd(path)
    assert result.optimized and result.error is None, result
    assert result.chunks_after <= 4 * result.lower_bound
    t, v = scalars(entities(path)["/control/damping"])
    assert len(t) > 0.9 * 20_000  # what reached the file is kept


def test_a_restarted_viewer_never_writes_over_an_earlier_sessions_file(tmp_path, mock_config):
    from rig.supervisor import Supervisor

    (tmp_path / "session.1.rrd").write_bytes(b"an earlier session's")
    (tmp_path / "session.2.rrd").write_bytes(b"an earlier session's")
    sup = Supervisor(mock_config, tmp_path)
    assert sup._next_rrd_file() == "session.3.rrd"
    assert sup._next_rrd_file() == "session.4.rrd"
