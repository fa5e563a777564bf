"""Write result files atomically and never overwrite without permission."""

from __future__ import annotations

import os
import stat
import tempfile
import threading
from collections.abc import Callable, Iterable
from pathlib import Path

from ._errors import InputError

__all__ = [
    "check_writable",
    "check_folder",
    "atomic_write",
    "write_table",
    "remove_pending",
    "TABLE_SUFFIXES",
]

#: Output file name endings :func:`write_table` understands.
TABLE_SUFFIXES = (".csv", ".parquet", ".pq")

# Temporary files being written right now; a signal handler removes them (remove_pending)
# because an exit on a signal skips the ``finally`` of atomic_write. The lock is held while a
# temporary file is created and registered, and by remove_pending until the process exits, so
# no temporary file is created after (or unregistered while) the cleanup runs.
_PENDING: set[str] = set()
_PENDING_LOCK = threading.Lock()


def check_writable(path: str | Path, force: bool, suffixes: Iterable[str] | None = None) -> Path:
    """Fail early (before any work) unless a new regular file can be written at ``path``.

    Refused: an existing path without ``force``; an existing path that is not a regular file
    (a folder, a device, a pipe, a dangling symbolic link), even with ``force``; a name
    without one of ``suffixes``; a missing or unwritable folder.
    """
    path = Path(path)
    if os.path.lexists(path):
        try:
            mode = os.stat(path).st_mode
        except OSError:  # a dangling or looping symbolic link
            raise InputError(
                "output is a broken symbolic link; it is never replaced",
                path=path,
                fix="remove it or choose another name",
            ) from None
        if not stat.S_ISREG(mode):
            kind = "a folder" if stat.S_ISDIR(mode) else "not a regular file"
            raise InputError(
                f"output exists and is {kind}; it is never replaced",
                path=path,
                fix="give the name of a new or a regular file",
            )
        if not force:
            raise InputError("output exists", path=path, fix="pass --force to overwrite it")
    if suffixes is not None:
        suffixes = tuple(suffixes)
        if path.suffix.lower() not in suffixes:
            raise InputError(
                f"unknown output format '{path.suffix}'",
                path=path,
                fix=f"use a {' or '.join(suffixes)} file name",
            )
    check_folder(path.parent)
    return path


def check_folder(folder: str | Path) -> Path:
    """An existing folder we may create files in, or an InputError saying what to do."""
    folder = Path(folder)
    if not folder.exists():
        raise InputError("output folder does not exist", path=folder, fix="create it first")
    if not folder.is_dir():
        raise InputError("is not a folder", path=folder, fix="give a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError("output folder is not writable", path=folder, fix="choose another folder")
    return folder


def atomic_write(path: str | Path, write: Callable[[Path], None], force: bool = False) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it into place.

    A crash, an error or a signal handled by the CLI leaves no partial ``path`` behind.
    """
    path = check_writable(path, force)
    with _PENDING_LOCK:
        try:
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        except OSError as exc:  # e.g. a read-only folder or file system, a full disk
            raise InputError(
                f"cannot write there ({exc.strerror or exc})",
                path=path,
                fix="choose another folder",
            ) from None
        _PENDING.add(tmp)
    os.close(fd)
    try:
        try:
            write(Path(tmp))
            # mkstemp creates 0600; give the result the permissions a plain open() would
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
            os.replace(tmp, path)
        except OSError as exc:
            raise InputError(
                f"cannot write the file ({exc.strerror or exc})",
                path=path,
                fix="check the free space and permissions there",
            ) from None
    finally:
        with _PENDING_LOCK:
            _PENDING.discard(tmp)
            if os.path.exists(tmp):
                os.unlink(tmp)
    return path


def remove_pending() -> None:
    """Delete the temporary files of writes in progress, for a signal handler that then ends
    the process: the lock stays held, so any later :func:`atomic_write` waits for the exit."""
    _PENDING_LOCK.acquire()
    for tmp in list(_PENDING):
        try:
            os.unlink(tmp)
        except OSError:
            pass
        _PENDING.discard(tmp)


def write_table(df, path: str | Path, force: bool = False) -> Path:
    """Write a pandas DataFrame as CSV or Parquet (by extension), atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return atomic_write(path, lambda p: df.to_csv(p, index=False), force)
    if suffix in (".parquet", ".pq"):
        return atomic_write(path, lambda p: df.to_parquet(p, index=False), force)
    raise InputError(
        f"unknown output format '{suffix}'", path=path, fix="use a .csv or .parquet file name"
    )
