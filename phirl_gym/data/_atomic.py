"""Atomic file replacement shared by the dataset and annotation writers."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


def temp_path_for(path: str | os.PathLike[str]) -> Path:
    """The temporary sibling ``<dir>/.<name>.tmp-<pid>`` that an atomic write of ``path`` goes through."""
    target = Path(path)
    return target.with_name(f".{target.name}.tmp-{os.getpid()}")


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some filesystems refuse fsync on directories
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; on success fsync it and ``os.replace`` it onto ``path``.

    The temporary file lives in the target's directory (so the rename never crosses filesystems) and is
    named ``.<name>.tmp-<pid>``. If the body raises (including ``KeyboardInterrupt``), the temporary
    file is removed and ``path`` is left untouched: it either keeps its old content or does not exist.

    Args:
        path: Final destination.

    Yields:
        The temporary path the caller must write completely and close before the block ends.
    """
    target = Path(path)
    tmp = temp_path_for(target)
    try:
        yield tmp
        _fsync_file(tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    _fsync_dir(target.parent if str(target.parent) else Path("."))


def write_atomic(path: str | os.PathLike[str], data: bytes | str) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` atomically (see :func:`atomic_path`)."""
    payload = data.encode() if isinstance(data, str) else data
    with atomic_path(path) as tmp:
        tmp.write_bytes(payload)
