"""Where numba caches the project's compiled kernels: a directory named by a hash of the sources.

Why: numba's cache checks only the file of the cached function, so a kernel that calls into another
module (the controller's `step`, the closed loop) would run stale code after that module changed,
and so those were left uncached and compiled again in every process (about two seconds each: every
real-time process, emulator, campaign worker and test that starts one). Keyed by the hash of every
module of the project's packages that uses numba, a changed kernel module means a new directory and
a full compile, and an unchanged tree finds every kernel compiled, cross-module ones included.

The directory is `$NUMBA_CACHE_DIR/<hash>` if that is set, else `~/.cache/rig-service/numba/<hash>`
(`$XDG_CACHE_HOME` honoured); the oldest trees beyond KEEP are removed when a new one is made.
`configure()` runs when `controller` is imported, before any of its kernels is defined; every module
with a kernel that calls across modules imports `controller` first.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
from pathlib import Path

import numba

PACKAGES = ("controller", "hil", "daq", "rig", "bench", "viewer")  # siblings of this package's directory
KEEP = 3


def tree_hash(root: Path, packages, seed: str, only=lambda text: True) -> str:
    """sha256 of `seed`, then of each module (its name and bytes) of the packages for which
    `only(bytes)` holds, in a fixed order."""
    h = hashlib.sha256(seed.encode())
    for package in packages:
        for path in sorted((root / package).glob("*.py")):
            text = path.read_bytes()
            if only(text):
                h.update(f"{package}/{path.name}".encode())
                h.update(text)
    return h.hexdigest()


# a module that imports numba, however it is written (`import numba`, `import math, numba as nb`,
# `from numba import njit`, `from numba.core import types`)
IMPORTS_NUMBA = re.compile(rb"^[ \t]*(?:from[ \t]+numba\b"
                           rb"|import[ \t]+(?:[\w.]+(?:[ \t]+as[ \t]+\w+)?[ \t]*,[ \t]*)*numba\b)", re.MULTILINE)


def source_hash(root: Path) -> str:
    """Over every module of the packages that imports numba (kernels, and the constants they
    freeze, live there): editing a module that does not does not cost a full compile. Not every
    module that mentions it: the CLI's and the supervisor's help texts did, and each edit of them
    threw every compiled kernel away."""
    return tree_hash(root, PACKAGES, numba.__version__, lambda text: IMPORTS_NUMBA.search(text) is not None)[:16]


def _base() -> Path:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rig-service" / "numba"


def _prune(base: Path, current: Path) -> None:
    trees = sorted((p for p in base.iterdir() if p.is_dir() and p != current and len(p.name) == 16),
                   key=lambda p: p.stat().st_mtime, reverse=True)
    for old in trees[KEEP - 1:]:
        shutil.rmtree(old, ignore_errors=True)


def configure() -> Path | None:
    """Point numba's cache at this tree's directory; None (numba's default) if it cannot be made."""
    root = Path(__file__).resolve().parent.parent
    try:
        base = _base()
        directory = base / source_hash(root)
        new = not directory.exists()
        directory.mkdir(parents=True, exist_ok=True)
        os.utime(directory)  # in use: the trees pruned are the ones used longest ago
        if new:
            _prune(base, directory)
    except OSError:  # a read-only home: numba's own default (next to the sources) still works
        return None
    numba.config.CACHE_DIR = str(directory)
    return directory


CACHE_DIR = configure()


def is_warm() -> bool:
    """Whether this tree's cache holds compiled kernels (`rig compile` has run, or a session has):
    what preloads a process's kernels only loads them then, never compiles them."""
    return CACHE_DIR is not None and next(CACHE_DIR.rglob("*.nbi"), None) is not None
