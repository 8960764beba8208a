"""File-system safety shared by the long commands (record, campaign): folder locks, atomic writes."""

from __future__ import annotations

import contextlib
import fcntl
import os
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


def write_atomic(path: Path, data: bytes, scratch: Path) -> None:
    """Write ``data`` to ``path`` so that it is either absent, as before, or whole (``os.replace``).

    ``scratch`` must be on the same file system as ``path`` (the temporary file is moved).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = scratch / f"{path.parent.name}-{path.name}.{os.getpid()}.tmp"
    with tmp.open("wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
