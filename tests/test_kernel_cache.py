"""numba's cache directory is named by the sources (controller/kernel_cache.py): a kernel that calls
into another module must never run that module's old code."""

from __future__ import annotations

import os
import time

import numba

from controller import kernel_cache


def _tree(root, text="from numba import njit\nx = 1\n"):
    for package in kernel_cache.PACKAGES:
        (root / package).mkdir(parents=True, exist_ok=True)
        (root / package / "mod.py").write_text(text if package == "hil" else "import numba\n")


def test_any_change_of_a_kernel_module_moves_the_cache(tmp_path):
    _tree(tmp_path)
    before = kernel_cache.source_hash(tmp_path)
    assert kernel_cache.source_hash(tmp_path) == before  # stable
    (tmp_path / "hil" / "mod.py").write_text("from numba import njit\nx = 2\n")  # a callee's module
    assert kernel_cache.source_hash(tmp_path) != before
    (tmp_path / "hil" / "mod.py").write_text("from numba import njit\nx = 1\n")
    assert kernel_cache.source_hash(tmp_path) == before
    (tmp_path / "rig" / "new.py").write_text("import numba\n")  # a new kernel module too
    assert kernel_cache.source_hash(tmp_path) != before
    (tmp_path / "rig" / "new.py").unlink()
    (tmp_path / "rig" / "new.py").write_text("import math, numba\n")  # however it is imported
    assert kernel_cache.source_hash(tmp_path) != before
    (tmp_path / "rig" / "new.py").unlink()
    (tmp_path / "rig" / "new.py").write_text("import math as m, numba as nb\n")
    assert kernel_cache.source_hash(tmp_path) != before
    (tmp_path / "rig" / "new.py").write_text("x = 1\nfrom numba.core import types\n")
    assert kernel_cache.source_hash(tmp_path) != before
    (tmp_path / "rig" / "new.py").unlink()
    (tmp_path / "rig" / "cli.py").write_text("print('no kernels here')\n")  # not every edit recompiles
    assert kernel_cache.source_hash(tmp_path) == before
    # nor a module that only names numba (a help text, a docstring, a comment, another package)
    (tmp_path / "rig" / "cli.py").write_text('"""compiles the numba kernels"""\nimport numbalsoda\n# numba\n')
    assert kernel_cache.source_hash(tmp_path) == before


def test_this_process_uses_the_directory_of_these_sources():
    assert kernel_cache.CACHE_DIR is not None
    assert numba.config.CACHE_DIR == str(kernel_cache.CACHE_DIR)
    root = kernel_cache.Path(kernel_cache.__file__).resolve().parent.parent
    assert kernel_cache.CACHE_DIR.name == kernel_cache.source_hash(root)


def test_old_trees_are_pruned(tmp_path):
    for i in range(5):
        d = tmp_path / f"{i:016d}"
        d.mkdir()
        os.utime(d, (time.time() - 100 * (5 - i),) * 2)
    current = tmp_path / ("f" * 16)
    current.mkdir()
    kernel_cache._prune(tmp_path, current)
    kept = sorted(p.name for p in tmp_path.iterdir())
    assert kept == sorted([f"{3:016d}", f"{4:016d}", "f" * 16])  # the newest KEEP - 1 and the current
