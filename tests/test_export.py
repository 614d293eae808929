"""`rig export`: MF4, Parquet and CSV open in their own libraries with the session's values and units."""

from __future__ import annotations

import csv
import json

import h5py
import numpy as np
import pytest

from daq import export as ex
from rig.cli import main


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "s.h5"
    assert main(["sim", "--duration", "3", "--damping", "adaptive", "--out", str(path)]) == 0
    return path


@pytest.fixture(autouse=True)
def small_chunks(monkeypatch):
    # many chunks for a short session: the appending path (asammdf's extend, Parquet row groups) is used
    monkeypatch.setattr(ex, "CHUNK_ROWS", 700)
    monkeypatch.setattr(ex, "CSV_CHUNK_ROWS", 450)


def _expected(path):
    """Every exported column of the session: {group: {column: (values, unit)}}, /truth on /signals' time."""
    out = {}
    with h5py.File(path, "r") as f:
        for group in ("signals", "estimates", "control", "timing", "truth"):
            if group not in f:
                continue
            g = f[group]
            cols = {"time": g["time"] if "time" in g else f["signals/time"]}
            cols.update({c: g[c] for c in g if c != "time"})
            if cols["time"].shape[0] == 0:
                continue
            out[group] = {c: (np.asarray(ds[()]).astype(np.float64), ds.attrs.get("unit", ""))
                          for c, ds in cols.items()}
    return out


def test_mf4_opens_in_asammdf_with_units_start_time_and_configuration(session, tmp_path):
    from asammdf import MDF

    out = tmp_path / "s"
    assert main(["export", str(session), "--format", "mf4", "--out", str(out)]) == 0
    expected = _expected(session)
    with h5py.File(session, "r") as f:
        config = f.attrs["config_toml"]
        created = f.attrs["created"]
    mdf = MDF(tmp_path / "s.mf4")  # the suffix is added
    try:
        for group, cols in expected.items():
            for name, (values, unit) in cols.items():
                if name == "time":
                    continue
                sig = mdf.get(f"{group}.{name}", raw=True)
                assert sig.unit == unit, (group, name)
                assert sig.comment, (group, name)
                np.testing.assert_array_equal(sig.samples.astype(np.float64), values, err_msg=f"{group}.{name}")
                np.testing.assert_array_equal(sig.timestamps, cols["time"][0])
        mode = mdf.get("control.mode")  # the enumeration keeps its names
        assert set(np.unique(mode.samples)) <= {m.encode() for m in ex.MODES}
        assert mdf.header.start_time.isoformat().startswith(created.replace("Z", "")[:19])
        files = {a.file_name.name if hasattr(a.file_name, "name") else str(a.file_name): i
                 for i, a in enumerate(mdf.attachments)}
        data, _, _ = mdf.extract_attachment(files["config.toml"])
        assert data.decode() == config
    finally:
        mdf.close()


def test_parquet_opens_in_pyarrow_with_units_in_the_schema(session, tmp_path):
    import pyarrow.parquet as pq

    prefix = tmp_path / "p"
    assert main(["export", str(session), "--format", "parquet", "--out", str(prefix)]) == 0
    for group, cols in _expected(session).items():
        table = pq.read_table(tmp_path / f"p.{group}.parquet")
        assert table.num_rows == len(cols["time"][0])
        for name, (values, unit) in cols.items():
            field = table.schema.field(name)
            assert field.metadata[b"unit"].decode() == unit
            np.testing.assert_array_equal(table.column(name).to_numpy().astype(np.float64), values)
        session_attrs = json.loads(table.schema.metadata[b"rig.session"])
        assert session_attrs["format"] == "rig-session"


def test_csv_opens_in_the_csv_module_with_names_and_units(session, tmp_path):
    prefix = tmp_path / "c"
    assert main(["export", str(session), "--format", "csv", "--out", str(prefix)]) == 0
    for group, cols in _expected(session).items():
        with open(tmp_path / f"c.{group}.csv", newline="") as fh:
            rows = list(csv.reader(fh))
        header, body = rows[0], rows[1:]
        assert header == [f"{c} [{u}]" if u else c for c, (_, u) in cols.items()]
        assert len(body) == len(cols["time"][0])
        got = np.array(body, dtype=np.float64)
        for k, (values, _) in enumerate(cols.values()):
            np.testing.assert_array_equal(got[:, k], values)  # the shortest repr reads back exactly
    with open(tmp_path / "c.events.csv", newline="") as fh:
        events = list(csv.reader(fh))
    assert events[0] == ["time [s]", "level", "source", "message"] and len(events) > 1


def test_export_refuses_what_it_cannot_read(tmp_path, capsys):
    assert main(["export", str(tmp_path / "none.h5"), "--format", "csv"]) == 1
    assert "no such session file" in capsys.readouterr().err
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.zeros(3)
    assert main(["export", str(other), "--format", "mf4"]) == 1
    assert "not a rig session file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", str(other), "--format", "xlsx"])


def test_out_names_a_directory_and_nothing_is_overwritten_unasked(session, tmp_path, capsys):
    out_dir = tmp_path / "exports"
    out_dir.mkdir()
    assert main(["export", str(session), "--format", "csv", "--out", str(out_dir)]) == 0
    assert (out_dir / "s.signals.csv").is_file() and (out_dir / "s.events.csv").is_file()
    assert main(["export", str(session), "--format", "mf4", "--out", f"{out_dir}/"]) == 0
    assert (out_dir / "s.mf4").is_file()
    before = (out_dir / "s.mf4").stat().st_mtime_ns
    assert main(["export", str(session), "--format", "mf4", "--out", str(out_dir)]) == 1
    assert "exists" in capsys.readouterr().err and (out_dir / "s.mf4").stat().st_mtime_ns == before
    assert main(["export", str(session), "--format", "mf4", "--out", str(out_dir), "--force"]) == 0


def test_a_group_with_a_short_column_is_exported_to_it_and_said_so(session, tmp_path, capsys):
    import shutil

    damaged = tmp_path / "damaged.h5"
    shutil.copy(session, damaged)
    with h5py.File(damaged, "a") as f:
        f["signals/a_body"].resize((1000,))
    assert main(["export", str(damaged), "--format", "parquet", "--out", str(tmp_path / "d")]) == 0
    err = capsys.readouterr().err
    assert "warning: /signals: exported to its shortest column (1000 rows)" in err and "a_wheel" in err
    import pyarrow.parquet as pq

    assert pq.read_table(tmp_path / "d.signals.parquet").num_rows == 1000
