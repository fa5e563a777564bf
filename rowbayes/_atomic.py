"""Write result files atomically and never overwrite without permission."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from ._errors import InputError

__all__ = ["check_writable", "atomic_write", "write_table"]


def check_writable(path: str | Path, force: bool) -> Path:
    """Fail early (before any work) if ``path`` exists and ``force`` is not set."""
    path = Path(path)
    if path.exists() and not force:
        raise InputError("output exists", path=path, fix="pass --force to overwrite it")
    if not path.parent.exists():
        raise InputError("output folder does not exist", path=path, fix="create it first")
    return path


def atomic_write(path: str | Path, write: Callable[[Path], None], force: bool = False) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it into place.

    A crash or an error leaves no partial ``path`` behind.
    """
    path = check_writable(path, force)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        # mkstemp creates 0600; give the result the permissions a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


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
