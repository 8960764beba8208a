"""blendctl: contact-rich manipulation processes on a simulated Franka Panda.

Recipes of basic operations under unified force-impedance control, blended by learned
tactile memory, kept passive by an energy tank, and logged to MCAP.
"""

from __future__ import annotations

import functools
from pathlib import Path

__version__ = "0.1.0"

SOURCE_HASH_CHARS = 12
"""Hex digits of the source hash that stands in for the commit outside a git checkout."""


def code_version() -> str:
    """Package version plus the git commit (``0.1.0+93ba82f-dirty``) when run from a checkout,
    else plus a hash of the package's own source files (``0.1.0+src.1a2b3c4d5e6f``: a wheel or a
    pipx install), so that two builds always differ. Logs and model sidecars carry it."""
    return _code_state()[0]


def code_dirty() -> bool | None:
    """Whether the checkout had uncommitted changes to tracked files; ``None``: not a checkout."""
    return _code_state()[1]


@functools.cache
def _code_state() -> tuple[str, bool | None]:
    # Once per process: the code that runs is the code imported at its start.
    return code_state(Path(__file__).resolve().parent)


def code_state(package_dir: Path) -> tuple[str, bool | None]:
    """``(code version, dirty)`` of the package in ``package_dir`` (see :func:`code_version`)."""
    commit = _git_commit(package_dir)
    if commit:
        return f"{__version__}+{commit}", commit.endswith("-dirty")
    return f"{__version__}+src.{source_hash(package_dir)}", None


def _git_commit(package_dir: Path) -> str:
    """``git describe --always --dirty`` where ``package_dir`` is tracked by git, else ``""``.

    A package installed into a venv that happens to lie inside some git checkout is not tracked
    there, so it gets no commit of that unrelated repository.
    """
    import subprocess

    def git(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["git", *args], cwd=package_dir, capture_output=True, text=True, timeout=5, check=False
        )

    try:
        if git("ls-files", "--error-unmatch", "__init__.py").returncode != 0:
            return ""
        return git("describe", "--always", "--dirty").stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def source_hash(package_dir: Path) -> str:
    """Short SHA-256 over the relative path and bytes of every ``*.py`` file under ``package_dir``."""
    import hashlib

    digest = hashlib.sha256()
    for path in sorted(package_dir.rglob("*.py")):
        digest.update(path.relative_to(package_dir).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:SOURCE_HASH_CHARS]
