"""Atomic file writes: a reader (or a process killed mid-write) sees the old file or the new one, never half.

Write to a temporary file in the same directory, fsync it, ``os.replace`` it over the target, then
fsync the directory so the rename itself survives a power cut.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator

__all__ = ['atomic_writer', 'atomic_write_bytes', 'atomic_write_text', 'fsync_dir']


def fsync_dir(directory) -> None:
    """Flush a directory entry (after a rename) to disk; a no-op where directories cannot be opened."""
    try:
        fd = os.open(str(directory), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_writer(path, mode: str = 'wb', encoding: str | None = None) -> Iterator[IO]:
    """Context manager yielding a file object whose content replaces ``path`` atomically on success.

    On any exception (or KeyboardInterrupt) the temporary file is removed and ``path`` is untouched.
    The new file gets the usual ``0666 & ~umask`` permissions (``mkstemp`` would leave 0600).
    """
    if mode not in ('w', 'wb'):
        raise ValueError(f"mode: must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix='.' + path.name + '.', suffix='.tmp', dir=str(path.parent))
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, mode, encoding=encoding if mode == 'w' else None) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def atomic_write_bytes(path, data: bytes) -> None:
    """Replace ``path`` with ``data`` atomically."""
    with atomic_writer(path, 'wb') as f:
        f.write(data)


def atomic_write_text(path, text: str, encoding: str = 'utf-8') -> None:
    """Replace ``path`` with ``text`` atomically."""
    with atomic_writer(path, 'w', encoding=encoding) as f:
        f.write(text)
