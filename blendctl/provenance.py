"""What produced a run: the entries of a log's metadata that name the code, the environment, the
command, the recipe and the learned models.

Every value is a string (a log's metadata is a str -> str map); structured ones are JSON. The
writer (:func:`run_provenance`) and the reader of the models entry (:func:`model_hashes`) live
here together, so the format is said once. Imports nothing heavy: versions come from the installed
distributions' metadata, never from importing torch or mujoco.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
import platform
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

from blendctl import code_dirty
from blendctl.files import parse_json

DEPENDENCIES = ("mujoco", "pin", "torch", "numpy", "numba")
"""Distributions whose versions every log records (``pin`` is pinocchio's; numba compiles the
controller's kernels)."""

NOT_INSTALLED = "not installed"
"""The version recorded for a dependency that is not installed (torch is optional at run time)."""

KEYS = ("code_dirty", "versions", "platform", "command_line", "recipe_sha256", "models")
"""The metadata keys :func:`run_provenance` writes (``code_version`` is the executor's own)."""

CHUNK_BYTES = 1 << 20
"""Read size when hashing a file [B]."""


def sha256_text(text: str) -> str:
    """Hex SHA-256 of ``text`` as UTF-8 (a recipe's: its ``recipe_yaml`` entry hashes to it)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of the bytes of ``path``."""
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        while chunk := fh.read(CHUNK_BYTES):
            digest.update(chunk)
    return digest.hexdigest()


@functools.cache
def versions() -> dict[str, str]:
    """Python's version and each of :data:`DEPENDENCIES`' (:data:`NOT_INSTALLED` where absent)."""
    found = {"python": platform.python_version()}
    for name in DEPENDENCIES:
        try:
            found[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            found[name] = NOT_INSTALLED
    return found


@functools.cache
def platform_name() -> str:
    """OS, kernel, machine and C library, e.g. ``Linux-6.1.0-x86_64-with-glibc2.36``."""
    return platform.platform()


def command_line() -> list[str]:
    """The command that runs, ``sys.argv`` with the program by its name (``blendctl``, not the path
    of a venv's script: a log names no file of the machine that wrote it but those asked for)."""
    if not sys.argv:
        return []
    return [Path(sys.argv[0]).name, *sys.argv[1:]]


def model_files(paths: Iterable[Path]) -> dict[str, dict[str, str]]:
    """Per model file name (``establish_contact.safetensors``), its absolute path and SHA-256."""
    return {p.name: {"path": str(p.resolve()), "sha256": sha256_file(p)} for p in paths}


def run_provenance(recipe_text: str, model_paths: Iterable[Path] = ()) -> dict[str, str]:
    """The provenance entries of a run's metadata (:data:`KEYS`).

    Args:
        recipe_text: The recipe YAML the run used (its ``recipe_yaml`` entry).
        model_paths: The learned model files the run loaded (none for other methods).
    """
    dirty = code_dirty()
    return {
        "code_dirty": "unknown" if dirty is None else str(dirty).lower(),
        "versions": json.dumps(versions()),
        "platform": platform_name(),
        "command_line": json.dumps(command_line()),
        "recipe_sha256": sha256_text(recipe_text),
        "models": json.dumps(model_files(model_paths)),
    }


def model_hashes(metadata: Mapping[str, str]) -> dict[str, str]:
    """Per model file name, the SHA-256 a log's metadata records (empty: none, or an older log).

    Raises:
        ValueError: The ``models`` entry is not the JSON :func:`run_provenance` writes.
    """
    entry = parse_json(metadata.get("models", "{}"))
    try:
        return {str(name): str(file["sha256"]) for name, file in entry.items()}
    except (AttributeError, TypeError, KeyError):
        raise ValueError(f"the models entry is not a map of file name to path and sha256: {entry}") from None
