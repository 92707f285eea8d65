"""Atomic file writes: results, models, caches and figures are never seen half-written."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Iterator


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """Open a temporary file beside ``path`` for binary writing; on success it is flushed,
    fsynced, given the usual ``0o666 & ~umask`` permissions and renamed onto ``path``.
    On error the temporary file is removed and ``path`` is left as it was."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path) as handle:
        handle.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _probe_folder(folder: Path, name: str, value: str) -> None:
    """``folder`` exists or can be made, is a folder, and a file can be created in it."""
    from foreco.errors import ConfigError

    existing = folder
    while not existing.exists():         # the deepest part of the path that exists
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(f"'{name}' = {value!r}: {str(existing)!r} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"'{name}' = {value!r}: the folder {str(existing)!r} is not writable")


def check_output_file(path: str | os.PathLike[str], name: str = "output",
                      inputs: tuple[str | os.PathLike[str], ...] = ()) -> Path:
    """Fail before any work if ``path`` cannot be written as a file: a folder, under a file,
    in a folder that is not writable, or one of the ``inputs`` (which it would overwrite).

    Raises
    ------
    ConfigError
        Naming ``name`` and the value.
    """
    from foreco.errors import ConfigError

    target = Path(path)
    if target.is_dir():
        raise ConfigError(f"'{name}' = {str(path)!r} is a folder; give a file name")
    if target.exists() and not os.access(target, os.W_OK):
        raise ConfigError(f"'{name}' = {str(path)!r} exists and is not writable")
    for item in inputs:
        if item is not None and Path(item).exists() and target.exists() \
                and Path(item).resolve() == target.resolve():
            raise ConfigError(f"'{name}' = {str(path)!r} is the input file: it would be "
                              "overwritten; choose another output")
    _probe_folder(target.parent if str(target.parent) else Path("."), name, str(path))
    return target


def check_output_folder(path: str | os.PathLike[str], name: str = "output_dir") -> Path:
    """Fail before any work if ``path`` cannot be used as an output folder (a file, under a
    file, or not writable). Raises ConfigError naming ``name`` and the value."""
    from foreco.errors import ConfigError

    target = Path(path)
    if target.exists() and not target.is_dir():
        raise ConfigError(f"'{name}' = {str(path)!r} is a file, not a folder")
    _probe_folder(target, name, str(path))
    return target


def new_run_dir(root: str | os.PathLike[str], prefix: str = "") -> Path:
    """Create and return a new folder ``root/<prefix>YYYYmmdd-HHMMSS`` (``-1``, ``-2``, ...
    appended when that name is taken): each run writes into a folder of its own, never over
    an earlier run's files. ``root`` is created if needed."""
    from datetime import datetime

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    stamp = f"{prefix}{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    run_dir, suffix = root / stamp, 1
    while True:
        try:
            run_dir.mkdir()                # atomic: two runs in the same second get two folders
            return run_dir
        except FileExistsError:
            run_dir = root / f"{stamp}-{suffix}"
            suffix += 1
