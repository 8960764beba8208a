"""Files blendctl writes and reads: the one atomic write, the proof that a path stays in its
folder, and reading a file within a size limit.

Pure Python (no numpy, torch or numba): the campaign, the recorder, the labeller and the model
writer all use it.
"""

from __future__ import annotations

import errno
import json
import os
import secrets
import stat
from pathlib import Path
from typing import Any

from blendctl.errors import BlendctlError

MAX_JSON_BYTES = 16 << 20
"""Largest JSON file blendctl reads by default [bytes] (a campaign file, a result, a sidecar: kB)."""


def write_atomic(path: Path, data: bytes | str, scratch: Path | None = None) -> None:
    """Write ``data`` to ``path`` so that it is either absent, as before, or whole.

    The bytes (a ``str`` as UTF-8) go to a new temporary file, are flushed to the disk
    (``fsync``) and then replace ``path`` in one ``os.replace``; a failed write removes its
    temporary file. The parent folder is created. The file gets the mode any new file of the
    process gets (0666 less the umask), not ``mkstemp``'s private 0600.

    Args:
        path: The file to write.
        data: Its whole content.
        scratch: Folder of the temporary file (default: ``path``'s own); it must be on the
            same file system as ``path``. A command that empties its scratch folder at start
            also clears what a killed process left there.

    Raises:
        OSError: The folder cannot be created or written, or the disk is full.
    """
    blob = data.encode("utf-8") if isinstance(data, str) else data
    path.parent.mkdir(parents=True, exist_ok=True)
    folder = scratch or path.parent
    while True:  # a fresh name; O_EXCL never opens another process's file
        tmp = folder / f".{path.name}.{secrets.token_hex(6)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(blob)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def inside(folder: Path, path: Path, what: str) -> Path:
    """``path`` if it lies inside ``folder`` once both are resolved (``..`` and links followed).

    Every file a command writes under its output folder (``--log-dir``, ``--out``) goes through
    this: a name from a recipe or an option that would climb out of it is refused, not followed.

    Args:
        folder: The command's output folder.
        path: A path under it, built from names.
        what: The option naming ``folder`` (``--log-dir``), for the message.

    Raises:
        BlendctlError: ``path`` resolves outside ``folder``.
    """
    base, target = folder.resolve(), path.resolve()
    if not target.is_relative_to(base):
        raise BlendctlError(f"{what} {folder}: {path} would be written outside it ({target}); refused")
    return path


def read_limited(path: Path, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path``, refused when it is larger than ``max_bytes``.

    Raises:
        OSError: Missing, not a regular file, unreadable, or too large (a :class:`ValueError`
            would hide behind callers' ``OSError`` handling, so the size is an ``OSError`` too).
    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO must not block the reader
    with os.fdopen(fd, "rb") as fh:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise OSError(errno.EINVAL, "not a regular file", str(path))
        if info.st_size > max_bytes:
            raise OSError(
                errno.EFBIG,
                f"{info.st_size} bytes, larger than the {max_bytes} such a file may have",
                str(path),
            )
        return fh.read(max_bytes + 1)[:max_bytes]


def parse_json(text: str | bytes) -> Any:
    """JSON text as Python data; any problem, deep nesting included, as one ``ValueError``.

    Raises:
        ValueError: Not UTF-8, not JSON, or nested too deeply for the parser (``RecursionError``).
    """
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError("nested too deeply to be a blendctl file") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 text ({exc.reason})") from None


def read_json(path: Path, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """The JSON file at ``path``, read within ``max_bytes`` and parsed within the parser's depth.

    Raises:
        OSError: Missing, unreadable or too large.
        ValueError: Not UTF-8 JSON, or nested too deeply.
    """
    return parse_json(read_limited(path, max_bytes))
