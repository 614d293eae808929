"""What a session may touch: it writes only under its session directory, and configuration values are
data — nothing in the service evaluates, unpickles or hands them to a shell. (Every listening socket is
on 127.0.0.1: tests/test_viewer_serve.py enumerates them during a `--viewer serve` session.)"""

from __future__ import annotations

import ast
import os
import subprocess
import sys

import pytest

from controller import kernel_cache

from .conftest import REPO

pytestmark = pytest.mark.timeout(120)

PACKAGES = ("daq", "hil", "controller", "viewer", "rig", "bench")
# numba's compiled-kernel cache beside the sources is the program's, not the session's
IGNORED = (".git", ".venv", ".pytest_cache", ".hypothesis", ".ruff_cache")


def snapshot(root) -> dict[str, int]:
    files = {}
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d not in IGNORED]
        for name in filenames:
            if name.endswith((".nbi", ".nbc", ".pyc")):
                continue
            path = os.path.join(dirpath, name)
            try:
                files[path] = os.stat(path).st_mtime_ns
            except FileNotFoundError:
                pass
    return files


def test_a_session_writes_only_under_its_directory(tmp_path):
    home, tmp, cwd, out = (tmp_path / n for n in ("home", "tmp", "cwd", "out"))
    for d in (home, tmp, cwd):
        d.mkdir()
    before = snapshot(REPO)
    # numba's compiled kernels are the one thing a session may add outside its directory, into the
    # cache this source tree's `make setup` filled (controller/kernel_cache.py): pointed there, so that
    # the empty home stands for every other place
    env = {**os.environ, "HOME": str(home), "TMPDIR": str(tmp), "XDG_CACHE_HOME": str(home / ".cache"),
           "PYTHONPATH": str(REPO), "NUMBA_CACHE_DIR": str(kernel_cache.CACHE_DIR.parent)}
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--out", str(out / "session"), "--duration", "2"],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=100)
    assert proc.returncode == 0, proc.stderr
    written = sorted(p.name for p in (out / "session").iterdir())
    assert written == ["can.blf", "session.h5", "session.rrd", "status.json"]
    for d in (home, tmp, cwd):
        left = [str(p.relative_to(d)) for p in d.rglob("*")]
        assert left == [], f"written outside the session directory, in {d.name}: {left}"
    after = snapshot(REPO)
    changed = sorted(p for p, t in after.items() if before.get(p) != t)
    assert changed == [], f"the session changed files of the program: {changed}"


FORBIDDEN_CALLS = {"eval", "exec", "compile", "__import__"}
FORBIDDEN_ATTRS = {("pickle", "loads"), ("pickle", "load"), ("marshal", "loads"), ("os", "system"),
                   ("os", "popen"), ("yaml", "load")}


def test_no_code_path_can_run_a_configuration_value():
    found = []
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            tree = ast.parse(path.read_text(), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Call):
                    f = node.func
                    if isinstance(f, ast.Name) and f.id in FORBIDDEN_CALLS:
                        found.append(f"{path.relative_to(REPO)}:{node.lineno} {f.id}()")
                    if (isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name)
                            and (f.value.id, f.attr) in FORBIDDEN_ATTRS):
                        found.append(f"{path.relative_to(REPO)}:{node.lineno} {f.value.id}.{f.attr}()")
                    for kw in node.keywords:
                        if kw.arg == "shell" and isinstance(kw.value, ast.Constant) and kw.value.value:
                            found.append(f"{path.relative_to(REPO)}:{node.lineno} shell=True")
    assert found == []


@pytest.mark.parametrize("override", [
    "run.damping=\"fixed:__import__('os').system('touch pwned')\"",
    "session.sample_rate_hz=\"__import__('os').system('touch pwned')\"",
    "profile.kind=\"__import__('os').system('touch pwned')\"",
])
def test_a_value_that_looks_like_code_is_refused_as_data(tmp_path, monkeypatch, override):
    from rig.config import ConfigError, load_config

    from .conftest import CONFIGS

    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as info:
        load_config(CONFIGS / "mock.toml", [override])
    assert "__import__" in info.value.message  # quoted back as the value it is
    assert not (tmp_path / "pwned").exists()
