"""The `rig` console script's first lines (rig.launch): the fork server started before the command
line's imports, and a Ctrl-C during them ends the command plainly."""

from __future__ import annotations

import sys

import pytest

from rig import launch


@pytest.mark.parametrize(("argv", "expected"), [
    (["run", "--out", "x"], launch.SESSIONS),
    (["campaign", "spec.toml", "--out", "d"], launch.CAMPAIGNS),
    (["campaign", "spec.toml", "--executor", "local"], launch.CAMPAIGNS),
    (["campaign", "spec.toml", "--executor", "dask"], None),  # Dask starts its own workers
    (["campaign", "spec.toml", "--executor=dask", "--jobs", "2"], None),
    (["run", "--help"], None),  # argparse prints and exits: nothing to start
    (["campaign", "-h"], None),
    (["sim", "--out", "x.h5"], None),
    ([], None),
])
def test_the_fork_server_is_started_early_only_for_the_commands_that_use_it(argv, expected):
    assert launch.preload_for(argv) == expected


class _InterruptedImport:
    """A meta path finder that raises KeyboardInterrupt for one module, as a Ctrl-C landing while
    it imports does."""

    def __init__(self, name):
        self.name = name

    def find_spec(self, fullname, path=None, target=None):
        if fullname == self.name:
            raise KeyboardInterrupt
        return None


def test_a_ctrl_c_while_the_command_line_imports_is_a_plain_interrupted(monkeypatch, capsys):
    monkeypatch.delitem(sys.modules, "rig.cli", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_InterruptedImport("rig.cli"), *sys.meta_path])
    monkeypatch.setattr(sys, "argv", ["rig", "sim", "--out", "x.h5"])
    assert launch.main() == 130
    err = capsys.readouterr().err
    assert err.strip() == "rig sim: interrupted"
