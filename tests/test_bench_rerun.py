"""`python -m bench.rerun`: one benchmark measured again goes into the full run's JSON and Markdown."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from bench import rerun

DOCS = Path(__file__).resolve().parent.parent / "docs"


@pytest.mark.timeout(300)
def test_rerun_replaces_one_benchmark_and_says_so(tmp_path):
    src = tmp_path / "benchmarks.json"
    shutil.copy(DOCS / "benchmarks.json", src)
    md = tmp_path / "benchmarks.md"
    before = json.loads(src.read_text())
    others = {b["benchmark"]: b for b in before["benchmarks"] if b["benchmark"] != "estimators"}
    assert rerun.main(["estimators", "--seed", "4", "--why", "a test", "--json", str(src),
                       "--markdown", str(md)]) == 0
    after = json.loads(src.read_text())
    by_name = {b["benchmark"]: b for b in after["benchmarks"]}
    assert by_name["estimators"]["seed"] == 4
    assert {k: v for k, v in by_name.items() if k != "estimators"} == others  # the rest kept as measured
    assert [r["benchmark"] for r in after["reruns"]] == ["estimators"]
    text = md.read_text()
    assert "The `estimators` rows were measured again" in text and "a test" in text
    assert text.count("\n| ") == len(after["summary"]) + 1


def test_rerun_refuses_what_it_cannot_do(tmp_path, capsys):
    assert rerun.main(["estimators", "--why", "x", "--json", str(tmp_path / "none.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    src = tmp_path / "b.json"
    shutil.copy(DOCS / "benchmarks.json", src)
    assert rerun.main(["estimators", "--quick", "--why", "x", "--json", str(src),
                       "--markdown", str(tmp_path / "b.md")]) == 2
    assert "full run" in capsys.readouterr().err
