"""``read``: one entry point that picks the reader from the file's name and first bytes."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from .._errors import InputError
from ._common import read_bytes
from ._fit import read_fit_strokes
from ._imu import Recording, read_imu
from ._quiske import QuiskeStrokes, read_quiske
from ._speedcoach import read_speedcoach

__all__ = ["read", "sniff_format", "FORMATS", "READER_OPTIONS"]

#: Formats :func:`read` understands (besides ``"auto"``).
FORMATS = ("imu-csv", "parquet", "quiske", "speedcoach", "fit")

_IMU_OPTIONS = (
    "columns",
    "time_unit",
    "accel_unit",
    "gyro_unit",
    "check_units",
    "max_gap",
    "min_rate",
    "min_duration",
)
#: Keyword arguments each format's reader takes through :func:`read` (besides the path).
READER_OPTIONS = {
    "imu-csv": _IMU_OPTIONS,
    "parquet": _IMU_OPTIONS,
    "quiske": ("on_bad_curve",),
    "speedcoach": (),
    "fit": (),
}

# Enough of the file to see a SpeedCoach export's 'Per-Stroke Data:' title (line ~27).
_SNIFF_BYTES = 64 * 1024


def sniff_format(path: str | Path) -> str:
    """Guess the format of ``path`` (one of :data:`FORMATS`).

    ``.fit`` or a FIT header -> ``"fit"``; ``.parquet``/``.pq`` or the ``PAR1`` magic ->
    ``"parquet"``; a first line starting with ``Quiske`` -> ``"quiske"``; a
    ``Per-Stroke Data:`` line or a first line starting with ``Session Information:`` ->
    ``"speedcoach"``; anything else -> ``"imu-csv"`` (whose reader then says what is wrong).
    """
    p = Path(path)
    raw = read_bytes(p, limit=_SNIFF_BYTES)
    ext = p.suffix.lower()
    if ext == ".fit" or raw[8:12] == b".FIT":
        return "fit"
    if ext in (".parquet", ".pq") or raw[:4] == b"PAR1":
        return "parquet"
    head = raw[:_SNIFF_BYTES].lstrip(b"\xef\xbb\xbf")
    first = head.split(b"\n", 1)[0].strip()
    if first.startswith(b"Quiske"):
        return "quiske"
    if first.startswith(b"Session Information:") or any(
        line.strip().startswith(b"Per-Stroke Data:") for line in head.splitlines()
    ):
        return "speedcoach"
    return "imu-csv"


def read(path: str | Path, format: str = "auto", **kw) -> Recording | QuiskeStrokes | pd.DataFrame:
    """Read any supported file; the type of the result depends on the format.

    Parameters
    ----------
    path : str or Path
        The file.
    format : {"auto", "imu-csv", "parquet", "quiske", "speedcoach", "fit"}
        ``"auto"`` uses :func:`sniff_format`.
    **kw
        Passed to the reader (those in :data:`READER_OPTIONS` for the format):
        :func:`read_imu` (``imu-csv``, ``parquet``), :func:`read_quiske`,
        :func:`read_speedcoach`, :func:`read_fit_strokes`.

    Returns
    -------
    Recording (imu-csv, parquet), QuiskeStrokes (quiske), or pandas.DataFrame (speedcoach,
    fit).

    Raises
    ------
    InputError
        Unknown format (the message lists the formats), or whatever the reader raises.
    """
    if format == "auto":
        format = sniff_format(path)
    wrong = [k for k in kw if format in READER_OPTIONS and k not in READER_OPTIONS[format]]
    if wrong:
        raise InputError(
            f"option {wrong[0]} does not apply to a {format} file",
            path=path,
            column=wrong[0],
            fix=f"a {format} file takes {', '.join(READER_OPTIONS[format]) or 'no options'}",
        )
    if format == "imu-csv":
        return read_imu(path, format="csv", **kw)
    if format == "parquet":
        return read_imu(path, format="parquet", **kw)
    if format == "quiske":
        return read_quiske(path, **kw)
    if format == "speedcoach":
        return read_speedcoach(path, **kw)
    if format == "fit":
        return read_fit_strokes(path, **kw)
    raise InputError(
        f"unknown format {format!r}",
        path=path,
        column="format",
        fix=f"use 'auto' or one of {', '.join(map(repr, FORMATS))}",
    )
