"""The folder lock shared by the long commands (record, campaign); atomic writes: :mod:`blendctl.files`."""

from __future__ import annotations

import contextlib
import fcntl
from collections.abc import Iterator
from pathlib import Path

from blendctl.errors import BlendctlError


@contextlib.contextmanager
def folder_lock(folder: Path, command: str) -> Iterator[None]:
    """Hold an exclusive OS lock on ``folder/.lock`` (released when the process ends, however).

    Raises:
        BlendctlError: Another process holds it (named by ``command``, e.g. ``blendctl record``).
    """
    with (folder / ".lock").open("w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise BlendctlError(f"{folder}: another `{command}` is writing here; wait for it") from None
        yield
