"""The session writer: whole-chunk appends, the contract's layout, nothing lost when a run fails."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from daq.channels import FORMAT, GROUPS, TRUTH_STATES
from daq.session import SessionWriter, open_session, read_group


def _writer(path, **kw):
    return SessionWriter(path, mode="lockstep", backend="mock", sample_rate_hz=1000.0, config_toml="x = 1\n",
                         software_version="test", truth_states=TRUTH_STATES, **kw)


def _signals(start, n):
    t = (start + np.arange(n)) / 1000.0
    return {"time": t, "a_body": t * 2, "a_wheel": t * 3, "defl_susp": -t, "defl_tyre": t + 1, "x_input": t * 0.5}


def test_appends_across_chunk_boundaries_keep_every_row(tmp_path):
    path = tmp_path / "s.h5"
    with _writer(path, chunk_rows=100) as w:
        for k in range(7):
            w.append("signals", **_signals(70 * k, 70))
        assert w.rows("signals") == 490
        # only whole chunks have reached the file so far
        assert w.groups["signals"].datasets["time"].shape[0] == 400
    with open_session(path) as f:
        sig = read_group(f, "signals")
        np.testing.assert_array_equal(sig["time"], np.arange(490) / 1000.0)
        np.testing.assert_array_equal(sig["defl_tyre"], np.arange(490) / 1000.0 + 1)
        assert f["signals/time"].chunks == (100,)


def test_layout_units_and_attributes(tmp_path):
    path = tmp_path / "s.h5"
    with _writer(path):
        pass
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == FORMAT
        for attr in ("format_version", "created", "software_version", "mode", "backend", "sample_rate_hz",
                     "config_toml"):
            assert attr in f.attrs
        for group, columns in GROUPS.items():
            for c in columns:
                ds = f[f"{group}/{c.name}"]
                assert ds.attrs["unit"] == c.unit
                assert ds.attrs["description"]
                assert ds.maxshape == (None,)
        assert "truth/frequency_hz" in f and "truth/tyre_force_n" in f
        assert f["events"].dtype.names == ("time", "level", "source", "message")


def test_columns_must_match_the_contract(tmp_path):
    with _writer(tmp_path / "s.h5") as w:
        cols = _signals(0, 10)
        del cols["a_body"]
        with pytest.raises(ValueError, match="missing"):
            w.append("signals", **cols)
        with pytest.raises(ValueError, match="unknown"):
            w.append("signals", **_signals(0, 10), extra=np.zeros(10))
        with pytest.raises(ValueError, match="one length"):
            w.append("signals", **{**_signals(0, 10), "time": np.zeros(3)})
        with pytest.raises(ValueError, match="no group"):
            w.append("nothing", time=np.zeros(1))
        with pytest.raises(ValueError, match="level"):
            w.event(0.0, "loud", "test", "no such level")


def test_a_failing_run_keeps_its_rows_and_says_why(tmp_path):
    path = tmp_path / "s.h5"
    with pytest.raises(RuntimeError), _writer(path, chunk_rows=64) as w:
        w.append("signals", **_signals(0, 100))
        raise RuntimeError("plant exploded")
    with open_session(path) as f:
        assert f["signals/time"].shape == (100,)
        last = f["events"][-1]
        assert last["level"].decode() == "error"
        assert "plant exploded" in last["message"].decode()
        assert last["time"] == pytest.approx(0.099)


def test_open_session_refuses_other_files(tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(ValueError, match="not a rig session"):
        open_session(other)
    with pytest.raises(FileNotFoundError):
        open_session(tmp_path / "missing.h5")
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"not hdf5")
    with pytest.raises(OSError, match="not a readable"):
        open_session(garbage)


def test_a_long_session_writer_holds_no_more_memory_than_a_few_chunks(tmp_path):
    """rig soak found the logger's memory growing by the file's rate (HDF5's default chunk cache
    keeping partial chunks): three minutes of a 1 kHz session must not grow the process by its file."""
    import psutil

    from daq.channels import TRUTH_STATES

    w = SessionWriter(tmp_path / "s.h5", mode="realtime", backend="mock", sample_rate_hz=1000.0, config_toml="",
                      software_version="t", truth_states=TRUTH_STATES, chunk_rows=4096, flush_interval_s=0.5)
    columns = {g: b.columns for g, b in w.groups.items()}

    def one_second():
        for _ in range(2):  # the logger's half-second flushes, partial chunks each time
            for g, cols in columns.items():
                w.append(g, **{name: np.zeros(500, dtype=c.dtype) for name, c in cols.items()})
            w.flush()

    for _ in range(20):
        one_second()
    rss0 = psutil.Process().memory_info().rss
    for _ in range(180):
        one_second()
    grown = psutil.Process().memory_info().rss - rss0
    written = (tmp_path / "s.h5").stat().st_size
    w.close()
    assert written > 30e6
    assert grown < 0.2 * written, f"grew {grown / 1e6:.1f} MB while writing {written / 1e6:.1f} MB"
