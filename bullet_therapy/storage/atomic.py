"""Atomic file writes: a reader sees the old file or the new one, never half of one."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def current_umask():
    """The process's umask (reading it means setting it: set it straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def honour_umask(fd):
    """Give a file made by ``tempfile.mkstemp`` (always 0600) the mode an ordinary ``open``
    would have given it, 0666 less the umask: study data is for colleagues to read too."""
    with contextlib.suppress(OSError, AttributeError):   # Windows has no fchmod
        os.fchmod(fd, 0o666 & ~current_umask())


@contextlib.contextmanager
def atomic_file(path, mode="wb", encoding=None):
    """Open a temporary file beside ``path`` for writing; on a clean exit it is flushed,
    fsynced and renamed over ``path``, on an exception it is removed.

    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "x.txt"
    >>> with atomic_file(p, "w", encoding="utf-8") as f:
    ...     _ = f.write("hello")
    >>> p.read_text()
    'hello'
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    honour_umask(fd)
    try:
        with os.fdopen(fd, mode, encoding=encoding) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_atomic(path, data):
    """Write ``data`` (bytes or str, UTF-8) to ``path`` atomically; returns the path."""
    path = Path(path)
    if isinstance(data, str):
        with atomic_file(path, "w", encoding="utf-8") as f:
            f.write(data)
    else:
        with atomic_file(path, "wb") as f:
            f.write(data)
    return path
