"""Writing a file so that a reader never sees half of it: the package's one atomic write.

Pure Python (no numpy, torch or numba): the campaign, the recorder, the labeller and the model
writer all use it.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomic(path: Path, data: bytes | str, scratch: Path | None = None) -> None:
    """Write ``data`` to ``path`` so that it is either absent, as before, or whole.

    The bytes (a ``str`` as UTF-8) go to a new temporary file, are flushed to the disk
    (``fsync``) and then replace ``path`` in one ``os.replace``; a failed write removes its
    temporary file. The parent folder is created.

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
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=scratch or path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(blob)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
