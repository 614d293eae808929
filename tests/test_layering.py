"""DESIGN.md's import rules, read from the source: `controller` and `daq` import no other package
of the project, `hil` and `viewer` only `daq`, no package of the service imports `rig` (the
harnesses round it, the benchmarks and these tests, do), and `rig` does not import the benchmarks
(they register `rig bench` through the `rig.commands` entry point)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("controller", "daq", "hil", "viewer", "rig", "bench")
ALLOWED = {
    "controller": set(),
    "daq": set(),
    "hil": {"daq"},
    "viewer": {"daq"},
    "rig": {"controller", "daq", "hil", "viewer"},
}


def project_imports(package: str, root: Path = ROOT) -> dict[str, set[str]]:
    """Per module of the package: the other project packages it imports (anywhere in the file,
    function-level imports included)."""
    found = {}
    for path in sorted((root / package).glob("*.py")):
        names = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
        found[path.name] = {n for n in names if n in PACKAGES and n != package}
    return found


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_each_package_imports_only_what_the_design_allows(package):
    imports = project_imports(package)
    assert imports, f"no modules found in {package}/"
    wrong = {module: sorted(names - ALLOWED[package]) for module, names in imports.items() if names - ALLOWED[package]}
    assert not wrong, f"{package}/ imports outside DESIGN.md's rules: {wrong}"


def test_the_rule_reader_sees_function_level_imports(tmp_path):
    # the reader must not miss the lazy imports the commands use (`from bench.runner import ...` inside
    # a function was how rig once reached the benchmarks)
    pkg = tmp_path / "rig"
    pkg.mkdir()
    (pkg / "cli.py").write_text("def f():\n    from bench.runner import run_all\n    import hil.plant\n")
    assert project_imports("rig", tmp_path) == {"cli.py": {"bench", "hil"}}


def test_rig_bench_comes_from_the_benchmarks_entry_point_and_a_broken_one_is_named(monkeypatch, capsys):
    import importlib.metadata

    from rig import cli

    names = {ep.name: ep.value for ep in importlib.metadata.entry_points(group="rig.commands")}
    assert names.get("bench") == "bench.command:register"  # installed with the package (pip install -e .)
    assert "bench" in cli.build_parser()._subparsers._group_actions[0].choices

    class Broken:
        name, value = "broken", "nowhere:register"

        def load(self):
            raise ImportError("No module named 'nowhere'")

    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: [Broken()])
    parser = cli.build_parser()  # the rest of rig still works
    assert "run" in parser._subparsers._group_actions[0].choices
    err = capsys.readouterr().err
    assert "the command 'broken' (nowhere:register) could not be loaded: No module named 'nowhere'" in err
