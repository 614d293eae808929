"""The fuzz targets in CI (short): hypothesis searches each input path and must find nothing; the
drivers themselves find a planted bug and say where."""

from __future__ import annotations

import pytest
from hypothesis import strategies as st

from rig.cli import main as rig_main
from rig.fuzz import TARGETS, Target, fuzz, fuzz_chunk

pytestmark = pytest.mark.timeout(120)


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_hypothesis_finds_nothing(name):
    result = fuzz(TARGETS[name], 400, base_seed=1, batch=200)
    assert result.findings == []
    assert result.inputs >= 400


def test_the_serial_target_sees_frames_and_rejections():
    stats, findings = fuzz_chunk("serial", 300, 5)
    assert findings == {}
    assert stats["inputs"] == 300 and stats["frames decoded"] > 0 and stats["frames rejected (crc)"] > 0


def check_below_1000(x, stats):
    assert x < 1000, f"{x} is not below 1000"


def test_a_planted_bug_is_found_and_shrunk():
    result = fuzz(Target("planted", "integers", st.integers(0, 10**6), check_below_1000), 500)
    assert len(result.findings) == 1
    assert "1000 is not below 1000" in result.findings[0]  # shrunk to the smallest failing input
    assert "drawn=1000" in result.findings[0]  # and the example that shows it


def test_rig_fuzz_prints_what_it_tried(capsys, tmp_path):
    assert rig_main(["fuzz", "--inputs", "90", "--jobs", "1", "--json", str(tmp_path / "f.json")]) == 0
    out = capsys.readouterr().out
    assert "90 inputs" in out and "serial" in out and "config" in out
    assert (tmp_path / "f.json").exists()
