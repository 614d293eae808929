"""Malformed configuration files and overrides given to `rig run`: each one clear message (where, which
key, what was expected), exit code 2, and nothing started: no process, no session directory. Values are
data: a string that looks like code is a wrong type, never run."""

from __future__ import annotations

import multiprocessing as mp

import pytest

from rig.cli import main as rig_main

from ..conftest import CONFIGS
from ..test_config import BAD_FILES, BAD_OVERRIDES

pytestmark = pytest.mark.timeout(60)

RUN_OVERRIDES = [
    ('run.damping="fixed:2"', "run.damping", "within [0, 1]"),
    ('run.damping="hover"', "run.damping", "run.damping"),
    ("run.max_frame_loss=1.5", "run.max_frame_loss", "<= 1"),
    ("run.realtime_priority=100", "run.realtime_priority", "<= 99"),
    ("run.cpu=-2", "run.cpu", ">= -1"),
    ("run.arm_s=0", "run.arm_s", "> 0 s"),
    ("run.taper_s=-1", "run.taper_s", "> 0 s"),
    ("run.heartbeat_timeout_s=0.0001", "run.heartbeat_timeout_s", ">= 0.5 s"),  # (below what the supervisor sees)
    ('run.limits=[{signal="nope",low=0.0,high=1.0,persistence_s=0.1,action="hold"}]', "run.limits[0].signal",
     "one of"),
    ('run.limits=[{signal="a_body",low=1.0,high=0.0,persistence_s=0.1,action="hold"}]', "run.limits[0].high",
     "above low"),
    ('run.limits=[{signal="a_body",low=0.0,high=1.0,persistence_s=0.1,action="explode"}]', "run.limits[0].action",
     "one of"),
    ("emulator.noise_std=[0.1]", "emulator.noise_std", "six values"),
    ("emulator.realtime_priority=50", "emulator.realtime_priority", "below run.realtime_priority (50)"),
    ("daq.can.port=70000", "daq.can.port", "<= 65535"),
    ("daq.serial.baudrate=0", "daq.serial.baudrate", "> 0"),
    ('controller.identifier="magic"', "controller.identifier", "one of"),
    ('session.duration_s="__import__(\'os\').system(\'touch pwned\')"', "session.duration_s", "expected a number"),
    ('session.backend="__import__(\'os\')"', "session.backend", "one of"),
]

CASES = ([("--set", *c) for c in BAD_OVERRIDES + RUN_OVERRIDES]
         + [("file", *c) for c in BAD_FILES])


@pytest.mark.parametrize(("how", "value", "key", "expected"), CASES, ids=[f"{c[0]}:{c[2] or c[3]}" for c in CASES])
def test_a_bad_configuration_is_one_clear_message_and_starts_nothing(tmp_path, capsys, monkeypatch, how, value, key,
                                                                     expected):
    monkeypatch.chdir(tmp_path)  # a value that were run as code would leave its file here
    out = tmp_path / "session"
    if how == "--set":
        args = ["run", "--out", str(out), "--set", value]
    else:
        path = tmp_path / "bad.toml"
        standalone = value.startswith(("include", "not toml"))
        path.write_text(value if standalone else f"include = [{str(CONFIGS / 'mock.toml')!r}]\n" + value)
        args = ["run", "--config", str(path), "--out", str(out)]
    assert rig_main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err  # one message, no traceback
    assert err[0].startswith("rig run: error: ")
    assert key in err[0] and expected in err[0]
    assert not out.exists()
    assert mp.active_children() == []
    assert sorted(p.name for p in tmp_path.iterdir()) == (["bad.toml"] if how == "file" else [])

