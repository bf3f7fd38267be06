"""Files written whole or not at all: a temporary file in the target's folder, renamed over the target.

A write that fails half-way (a full disk, a file-size limit, Ctrl-C) leaves the previous file as it was and
no temporary file behind; a reader that opens the target at any moment sees either the old file or the new
one, never a part of one (`os.replace` is atomic within a file system).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_path", "open_atomic", "write_bytes", "write_text"]

_UMASK = os.umask(0)  # read once (setting it is the only way), so that a new file gets the usual permissions
os.umask(_UMASK)


@contextmanager
def atomic_path(path: str | os.PathLike, *, mode: int | None = None) -> Iterator[Path]:
    """A temporary path beside `path`; whatever is written there replaces `path` when the block ends cleanly.

    On an exception (KeyboardInterrupt included) the temporary file is removed and `path` is left untouched.
    The new file keeps the permissions of the file it replaces, or gets the usual ones of a new file (`mode`
    overrides both).
    """
    target = Path(os.fspath(path))
    folder = target.parent
    folder.mkdir(parents=True, exist_ok=True)
    try:
        handle, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    except OSError as error:  # named by the file asked for, not by the temporary one beside it
        raise OSError(error.errno, error.strerror, str(target)) from error
    os.close(handle)
    temporary = Path(name)
    try:
        yield temporary
        os.chmod(temporary, _mode_for(target) if mode is None else mode)
        _fsync(temporary)
        os.replace(temporary, target)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    _fsync_folder(folder)


@contextmanager
def open_atomic(path: str | os.PathLike, mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
    """`open(path, mode)` for writing ("w", "wb", "x" modes), atomic as `atomic_path`."""
    if not mode.startswith("w"):
        raise ValueError(f"open_atomic writes a whole file: mode must start with 'w', got {mode!r}")
    with atomic_path(path) as temporary, temporary.open(mode, **kwargs) as file:
        yield file


def write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """`Path(path).write_text(text)`, atomically."""
    with open_atomic(path, "w", encoding=encoding) as file:
        file.write(text)
    return Path(os.fspath(path))


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """`Path(path).write_bytes(data)`, atomically."""
    with open_atomic(path, "wb") as file:
        file.write(data)
    return Path(os.fspath(path))


def _mode_for(target: Path) -> int:
    try:
        return target.stat().st_mode & 0o7777
    except FileNotFoundError:
        return 0o666 & ~_UMASK


def _fsync(path: Path) -> None:
    with path.open("rb+") as file:
        os.fsync(file.fileno())


def _fsync_folder(folder: Path) -> None:
    """Make the rename itself durable (where the platform allows opening a folder)."""
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)
