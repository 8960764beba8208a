"""Whether numba's on-disk cache holds the compiled kernels, told without importing numba.

The kernels (``control/kernels.py``, ``sim/contacts.py``, ``sim/fixtures/base.py``) are compiled
when first imported and cached (``cache=True``); a fresh install compiles them once, for about
15 s, and ``blendctl run`` says so while it waits. The check is cheap and may say "cached" for
a cache that numba then finds stale (an edited source): it looks for each file's index
(``<file>.<function>-<line>.py<ver>.nbi``) where numba keeps it: ``NUMBA_CACHE_DIR``, else the
``__pycache__`` beside the source, else the user-wide cache (``~/.cache/numba``).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

KERNEL_SOURCES = ("control/kernels.py", "sim/contacts.py", "sim/fixtures/base.py")
"""Modules of the package with cached numba kernels, relative to the package folder."""


def _cache_dirs(source: Path) -> list[Path]:
    """Where numba may keep ``source``'s cache, in the order its locators try."""
    folder = source.resolve().parent
    sub = f"{folder.name}_{hashlib.sha1(str(folder).encode()).hexdigest()}"  # numba's subpath
    user = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    dirs = [folder / "__pycache__", Path(user) / "numba" / sub]
    if os.environ.get("NUMBA_CACHE_DIR"):
        dirs.insert(0, Path(os.environ["NUMBA_CACHE_DIR"]) / sub)
    return dirs


def kernels_cached() -> bool:
    """Whether every kernel module has a numba cache index for this Python version."""
    package = Path(__file__).resolve().parents[1]
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    for rel in KERNEL_SOURCES:
        source = package / rel
        pattern = f"{source.stem}.*.{tag}.nbi"
        if not any(next(d.glob(pattern), None) for d in _cache_dirs(source) if d.is_dir()):
            return False
    return True
