"""`rig soak`, shortened: a row per interval with every role's memory, the counters and the file sizes,
and the fitted trends (the ten-minute run is a command, not a test)."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from rig.cli import main

pytestmark = pytest.mark.timeout(120)


def test_a_short_soak_prints_rows_and_trends(tmp_path, capsys):
    out = tmp_path / "soak"
    report = tmp_path / "soak.json"
    assert main(["soak", "--minutes", "0.3", "--interval-s", "4", "--out", str(out), "--json", str(report)]) == 0
    result = json.loads(report.read_text())
    rows = result["rows"]
    assert len(rows) >= 4  # 18 s of session plus the taper, a row every 4 s
    for r in rows:
        assert set(r["rss_mib"]) >= {"supervisor", "emulator", "rt", "logger", "viewer"}
        assert all(v > 10 for v in r["rss_mib"].values())  # real processes, measured
    sizes = [r["session_mib"] for r in rows]
    assert sizes[-1] > sizes[0]  # the file grows as the session runs
    assert [r["samples"] for r in rows] == sorted(r["samples"] for r in rows)
    assert result["fault"] is None and result["trends"]["lost_ring_blocks"] == 0
    text = capsys.readouterr().out
    assert "rig soak" in text and "trends per minute" in text
    with h5py.File(out / "session.h5", "r") as f:  # the road input ran the whole soak, not a 40 s sweep
        x = f["signals/x_input"][()]
    assert np.std(x[-5000:]) > 0.2 * np.std(x[2000:7000])


def test_soak_refuses_a_nonsense_length(capsys):
    assert main(["soak", "--minutes", "0"]) == 2
    assert "--minutes" in capsys.readouterr().err
