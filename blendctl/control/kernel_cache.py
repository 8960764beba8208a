"""Whether numba's on-disk cache holds the compiled kernels, told without importing numba.

The kernels (``control/kernels.py``, ``sim/contacts.py``, ``sim/fixtures/base.py``) are compiled
when first imported and cached (``cache=True``); a fresh install compiles them once, for about
15 s, and ``blendctl run`` says so while it waits. The check is cheap and may say "cached" for
a cache that numba then finds stale (an edited source): it looks for each file's index
(``<file>.<function>-<line>.py<ver>.nbi``) where numba keeps it: ``NUMBA_CACHE_DIR`` if set,
else the ``__pycache__`` beside the source if writable, else the user-wide cache
(``~/.cache/numba``).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

KERNEL_SOURCES = ("control/kernels.py", "sim/contacts.py", "sim/fixtures/base.py")
"""Modules of the package with cached numba kernels, relative to the package folder."""


def _cache_dir(source: Path) -> Path:
    """Where numba keeps ``source``'s cache: the first of its locators that can write there."""
    folder = source.resolve().parent
    sub = f"{folder.name}_{hashlib.sha1(str(folder).encode()).hexdigest()}"  # numba's subpath
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]) / sub
    in_tree = folder / "__pycache__"
    if os.access(in_tree if in_tree.is_dir() else folder, os.W_OK):
        return in_tree
    user = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(user) / "numba" / sub


def kernels_cached() -> bool:
    """Whether every kernel module has a numba cache index for this Python version."""
    package = Path(__file__).resolve().parents[1]
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    for rel in KERNEL_SOURCES:
        source = package / rel
        folder = _cache_dir(source)
        if not folder.is_dir() or next(folder.glob(f"{source.stem}.*.{tag}.nbi"), None) is None:
            return False
    return True
