"""numba's cache directory is named by the sources (controller/kernel_cache.py): a kernel that calls
into another module must never run that module's old code."""

from __future__ import annotations

import os
import time

import numba

from controller import kernel_cache


def _tree(root, text="x = 1\n"):
    for package in kernel_cache.PACKAGES:
        (root / package).mkdir(parents=True, exist_ok=True)
        (root / package / "mod.py").write_text(text if package == "hil" else "")


def test_any_change_of_any_package_moves_the_cache(tmp_path):
    _tree(tmp_path)
    before = kernel_cache.source_hash(tmp_path)
    assert kernel_cache.source_hash(tmp_path) == before  # stable
    (tmp_path / "hil" / "mod.py").write_text("x = 2\n")  # a callee's module, not the caller's
    assert kernel_cache.source_hash(tmp_path) != before
    (tmp_path / "hil" / "mod.py").write_text("x = 1\n")
    (tmp_path / "rig" / "new.py").write_text("")  # a new module too
    assert kernel_cache.source_hash(tmp_path) != before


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
