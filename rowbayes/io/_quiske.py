"""Quiske per-stroke CSV exports -> :class:`QuiskeStrokes`.

Two dialects exist (both: one already-segmented stroke per row, curves as one quoted cell of
comma-separated numbers):

``"new"``
    ``;``-separated, first line ``Quiske;<session id>``. Every curve has 200 time-normalised
    points over the stroke.
``"old"``
    ``,``-separated, first line ``Quiske,<session url>``. The oar angle velocity and seat curves
    have 200 time-normalised points; the boat acceleration curve holds the raw 100 Hz samples
    of the stroke (about 60/SPM x 100 points), which this reader resamples to 200 points.

Quirks seen in real files: some tools cut long text fields at 255 characters (every curve of
``quiske_per_stroke_left.csv``), and old exports repeat the latitude in the longitude column.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from .._errors import InputError
from ..constants import G
from ._common import csv_rows, decode_text, fit_width, parse_float_cells, read_bytes

__all__ = ["QuiskeStrokes", "read_quiske"]

N_POINTS = 200

# header (lower-cased) -> our name; the first four plus the boat acceleration are required.
_SCALARS = {
    "timestamp(s)": "timestamp",
    "distance(m)": "distance",
    "spm (strokes per minute)": "stroke_rate_spm",
    "speed (m/s)": "gps_speed",
}
_EXTRAS = {
    "latitude": "latitude_deg",
    "longitude": "longitude_deg",
    "stroke angle (deg)": "stroke_angle_deg",
    "max drive speed (deg/s)": "max_oar_angle_velocity_dps",
    "max seat speed (m/s)": "max_seat_speed_mps",
    "max seat recovery speed (m/s)": "max_seat_recovery_speed_mps",
}
_CURVES = {
    "boat accelerator curve": "boat_acc",
    "oar angle velocity curve": "oar_angle_velocity",
    "seat curve": "seat_speed",
}
# Plausible ranges of the per-stroke scalars; outside them the cell is corrupt.
_RANGES = {
    "timestamp": (0.0, 1e11),  # unix seconds
    "latitude_deg": (-90.0, 90.0),
    "longitude_deg": (-180.0, 180.0),
    "stroke_rate_spm": (0.0, 100.0),
    "gps_speed": (0.0, 15.0),
    "distance": (0.0, 1e6),
}
# Largest plausible |value| per curve (g, deg/s, m/s); real curves stay far below.
_CURVE_MAX = {"boat_acc": 50.0, "oar_angle_velocity": 5000.0, "seat_speed": 50.0}
# Some exports cut text fields at 255 characters (seen in quiske_per_stroke_left.csv).
_TRUNCATED_LEN = 255
# The old dialect's raw boat acceleration is sampled at ~100 Hz; points x SPM / 60 far from
# that means a damaged curve.
_RAW_RATE_HZ = (50.0, 150.0)
_MIN_RAW_POINTS = 50


@dataclass(frozen=True, eq=False)
class QuiskeStrokes:
    """Per-stroke data of one Quiske export, one entry per stroke (row) in file order.

    Attributes
    ----------
    path : str or None
        File it was read from.
    session : str
        Session id (new dialect) or session URL (old dialect) from the first line.
    dialect : {"new", "old"}
        See the module docstring.
    start_unix_s : float
        Unix time of the first stroke [s].
    t_start : float64 array (n,)
        Stroke time stamp [s] since the first stroke; strictly increasing.
    stroke_rate_spm : float64 array (n,)
        Stroke rate [strokes/min]; NaN where the cell is empty.
    gps_speed : float64 array (n,)
        GPS boat speed [m/s]; NaN where empty.
    distance : float64 array (n,)
        Distance [m] as exported (it restarts at 0 with each piece in some files).
    boat_acc : float64 array (n, 200)
        Boat acceleration curve over the stroke [m/s²] (exported in g, times 9.80665).
    boat_acc_points : int array (n,)
        Number of points the file had for each boat acceleration curve (200, or the raw
        sample count that was resampled to 200 in the old dialect; 0 for a bad curve).
    oar_angle_velocity : float64 array (n, 200) or None
        Oar angular velocity curve [deg/s], as exported; None if the file has none.
    seat_speed : float64 array (n, 200) or None
        Seat speed curve [m/s]; None if the file has none.
    extras : dict of str -> float64 array (n,)
        Other per-stroke columns present: ``latitude_deg``, ``longitude_deg``,
        ``stroke_angle_deg``, ``max_oar_angle_velocity_dps``, ``max_seat_speed_mps``,
        ``max_seat_recovery_speed_mps``; NaN where empty.
    cleaning : dict of str -> int
        ``boat_acc_resampled`` (curves resampled to 200 points), ``bad_curves_set_nan``
        (curves replaced by NaN with ``on_bad_curve="nan"``), ``longitude_set_nan`` (strokes
        whose longitude was a copy of the latitude, an old-export bug).
    ignored_columns : tuple of str
        Columns of the file that were not used.

    A curve row is either all finite or (only with ``on_bad_curve="nan"``) all NaN. All arrays
    are read-only.
    """

    path: str | None
    session: str
    dialect: str
    start_unix_s: float
    t_start: np.ndarray
    stroke_rate_spm: np.ndarray
    gps_speed: np.ndarray
    distance: np.ndarray
    boat_acc: np.ndarray
    boat_acc_points: np.ndarray
    oar_angle_velocity: np.ndarray | None = None
    seat_speed: np.ndarray | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    cleaning: dict[str, int] = field(default_factory=dict)
    ignored_columns: tuple[str, ...] = ()

    N_POINTS: ClassVar[int] = N_POINTS

    def __post_init__(self):
        for name in (
            "t_start",
            "stroke_rate_spm",
            "gps_speed",
            "distance",
            "boat_acc",
            "boat_acc_points",
            "oar_angle_velocity",
            "seat_speed",
        ):
            a = getattr(self, name)
            if a is not None:
                a = np.array(a)
                a.setflags(write=False)
                object.__setattr__(self, name, a)
        extras = {}
        for k, v in self.extras.items():
            v = np.array(v, dtype=np.float64)
            v.setflags(write=False)
            extras[k] = v
        object.__setattr__(self, "extras", extras)

    def __len__(self) -> int:
        return int(self.t_start.shape[0])


def read_quiske(path: str | Path, *, on_bad_curve: str = "raise") -> QuiskeStrokes:
    """Read a Quiske per-stroke export (either dialect) with every stroke in it.

    Parameters
    ----------
    path : str or Path
        The ``.csv`` export.
    on_bad_curve : {"raise", "nan"}
        What to do with a curve that cannot be used: unparsable or non-finite numbers, a wrong
        number of points (200 expected; for the old dialect's raw boat acceleration, at least
        50 points at about 100 Hz), a field cut at 255 characters by the exporting tool, or an
        empty curve where the column has curves in other rows. ``"raise"``: InputError naming
        the row and column. ``"nan"``: keep the stroke, set that curve to NaN and count it in
        ``cleaning["bad_curves_set_nan"]``.

    Returns
    -------
    QuiskeStrokes

    Raises
    ------
    InputError
        Not a Quiske file (first line must start with ``Quiske;`` or ``Quiske,``), missing
        columns (lists those found), rows with a wrong number of fields, non-numeric or
        out-of-range per-stroke values, missing or non-increasing time stamps, bad curves (see
        ``on_bad_curve``), no strokes. Messages name the file, 1-based line and column.
    """
    if on_bad_curve not in ("raise", "nan"):
        raise InputError(
            f"unknown on_bad_curve={on_bad_curve!r}",
            column="on_bad_curve",
            fix="use 'raise' or 'nan'",
        )
    path_s = str(path)
    text = decode_text(read_bytes(path), path_s, kind="Quiske CSV")
    sep, session, rest = _first_line(text, path_s)
    dialect = "new" if sep == ";" else "old"
    table = _table(rest, sep, path_s)
    scalars = _scalars(table)
    ts = scalars.pop("timestamp")
    cleaning = {"boat_acc_resampled": 0, "bad_curves_set_nan": 0, "longitude_set_nan": 0}
    curves, boat_points = _curves(
        table, dialect, scalars["stroke_rate_spm"], on_bad_curve, cleaning
    )
    _drop_copied_longitude(scalars, cleaning)
    return QuiskeStrokes(
        path=path_s,
        session=session,
        dialect=dialect,
        start_unix_s=float(ts[0]),
        t_start=ts - ts[0],
        stroke_rate_spm=scalars["stroke_rate_spm"],
        gps_speed=scalars["gps_speed"],
        distance=scalars["distance"],
        boat_acc=curves["boat_acc"] * G,
        boat_acc_points=boat_points,
        oar_angle_velocity=curves["oar_angle_velocity"],
        seat_speed=curves["seat_speed"],
        extras={k: v for k, v in scalars.items() if k in _EXTRAS.values()},
        cleaning=cleaning,
        ignored_columns=table.ignored,
    )


def _first_line(text: str, path: str) -> tuple[str, str, str]:
    """The separator and the session id (or URL) from ``Quiske;<id>`` / ``Quiske,<url>``,
    and the rest of the text."""
    first, _, rest = text.partition("\n")
    if not first.startswith("Quiske"):
        raise InputError(
            f"not a Quiske export: the first line is {first[:40]!r}, expected 'Quiske;...' or "
            "'Quiske,...'",
            path=path,
            row=1,
        )
    sep = first[6:7]
    if sep not in (";", ","):
        if first.strip() != "Quiske":
            raise InputError(
                "not a Quiske export: expected ';' or ',' after 'Quiske'", path=path, row=1
            )
        sep = ";" if ";" in rest.partition("\n")[0] else ","
    return sep, first[7:].split(sep)[0].strip(), rest


@dataclass(frozen=True)
class _Table:
    """The rows of an export below its first line, as text cells."""

    path: str
    header: list[str]  # as written
    col: dict[str, int]  # lower-cased header -> index
    ignored: tuple[str, ...]
    records: list[list[str]]  # the data rows, each cut to the header's width
    lines: np.ndarray  # 1-based file line of each record

    def cells(self, h: str) -> list[str]:
        j = self.col[h]
        return [r[j] for r in self.records]

    def name(self, h: str) -> str:
        """The column's name as written in the file (for messages)."""
        return self.header[self.col[h]].strip()


def _table(rest: str, sep: str, path: str) -> _Table:
    """Header (required columns checked) and data rows of the text after the first line."""
    rows = csv_rows(rest, sep, path)
    try:
        rel, header = next(rows)
    except StopIteration:
        raise InputError("no header line after the first line", path=path, row=2) from None
    header_line = rel + 1
    low = [h.strip().lower() for h in header]
    col = {}
    for i, h in enumerate(low):
        if not h:
            continue  # unnamed (padding) columns
        if h in col:
            raise InputError(
                "column appears twice in the header", path=path, row=header_line, column=h
            )
        col[h] = i
    missing = [h for h in (*_SCALARS, "boat accelerator curve") if h not in col]
    if missing:
        raise InputError(
            f"missing column(s) {', '.join(map(repr, missing))}; columns found: "
            f"{', '.join(repr(h.strip()) for h in header)}",
            path=path,
            row=header_line,
        )
    known = {**_SCALARS, **_EXTRAS, **_CURVES}
    ignored = tuple(header[i].strip() for i, h in enumerate(low) if h not in known and h)
    records: list[list[str]] = []
    lines: list[int] = []
    for rel, row in rows:
        line = rel + 1
        if not row or all(not c.strip() for c in row):
            continue
        fix = "check the delimiter and the quotes around the curve fields"
        records.append(fit_width(row, len(header), path, line, fix))
        lines.append(line)
    if not records:
        raise InputError("no strokes (no data rows after the header)", path=path)
    return _Table(path, header, col, ignored, records, np.asarray(lines, dtype=np.int64))


def _scalars(table: _Table) -> dict[str, np.ndarray]:
    """The per-stroke numbers in their plausible ranges, time stamps increasing."""
    scalars: dict[str, np.ndarray] = {}
    for h, name in {**_SCALARS, **_EXTRAS}.items():
        if h not in table.col:
            continue
        vals = parse_float_cells(
            table.cells(h),
            path=table.path,
            column=table.name(h),
            lines=table.lines,
            allow_missing=name != "timestamp",
        )
        lo_hi = _RANGES.get(name)
        if lo_hi is not None:
            out = np.flatnonzero(~np.isnan(vals) & ((vals < lo_hi[0]) | (vals > lo_hi[1])))
            if out.size:
                i = int(out[0])
                raise InputError(
                    f"value {vals[i]:g} outside the plausible range {lo_hi[0]:g}..{lo_hi[1]:g}",
                    path=table.path,
                    row=int(table.lines[i]),
                    column=table.name(h),
                )
        scalars[name] = vals
    ts = scalars["timestamp"]
    back = np.flatnonzero(np.diff(ts) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise InputError(
            f"stroke time stamp {ts[i]:.10g} s does not increase (previous {ts[i - 1]:.10g} s)",
            path=table.path,
            row=int(table.lines[i]),
            column=table.name("timestamp(s)"),
            fix="the reader does not sort; restore the file's original order",
        )
    return scalars


def _curves(table: _Table, dialect: str, spm: np.ndarray, on_bad_curve: str, cleaning: dict):
    """The curves on the 200-point grid (None for a sensor the export lacks), and the number
    of points each boat acceleration curve had in the file."""
    n = len(table.records)
    curves: dict[str, np.ndarray | None] = {}
    boat_points = np.zeros(n, dtype=np.int64)
    for h, name in _CURVES.items():
        if h not in table.col:
            curves[name] = None
            continue
        cells = table.cells(h)
        if name != "boat_acc" and all(not c.strip() for c in cells):
            curves[name] = None  # the column exists but this export has no such sensor
            continue
        raw_samples = name == "boat_acc" and dialect == "old"
        out = np.full((n, N_POINTS), np.nan)
        for i, cell in enumerate(cells):
            try:
                pts = _parse_curve(cell, raw_samples, spm[i], _CURVE_MAX[name])
            except _BadCurve as exc:
                if on_bad_curve == "raise":
                    raise InputError(
                        str(exc),
                        path=table.path,
                        row=int(table.lines[i]),
                        column=table.name(h),
                        fix="re-export the session, or pass on_bad_curve='nan' (CLI: "
                        "--on-bad-curve nan) to keep the stroke with this curve set to NaN",
                    ) from None
                cleaning["bad_curves_set_nan"] += 1
                continue
            if name == "boat_acc":
                boat_points[i] = pts.size
            if pts.size != N_POINTS:
                cleaning["boat_acc_resampled"] += 1
                # Raw samples are evenly spaced over [catch, next catch): same grid convention.
                pts = np.interp(np.arange(N_POINTS) / N_POINTS, np.arange(pts.size) / pts.size, pts)
            out[i] = pts
        curves[name] = out
    return curves, boat_points


def _drop_copied_longitude(scalars: dict[str, np.ndarray], cleaning: dict) -> None:
    """Old exports wrote the latitude into both columns; a real track never has lat == lon
    for most strokes, so those longitudes are unknown, not data."""
    if "latitude_deg" not in scalars or "longitude_deg" not in scalars:
        return
    lat, lon = scalars["latitude_deg"], scalars["longitude_deg"]
    same = ~np.isnan(lat) & (lat == lon)
    if lat.size >= 2 and same.mean() > 0.5:
        cleaning["longitude_set_nan"] = int(same.sum())
        lon = lon.copy()
        lon[same] = np.nan
        scalars["longitude_deg"] = lon


class _BadCurve(Exception):
    """A curve cell that cannot be used (turned into InputError or NaN by the caller)."""


def _parse_curve(cell: str, raw_samples: bool, spm: float, max_abs: float) -> np.ndarray:
    s = cell.strip()
    if not s:
        raise _BadCurve("empty curve")
    toks = s.split(",")
    try:
        pts = np.array(toks, dtype=np.float64)
    except ValueError:
        for k, tok in enumerate(toks):
            try:
                float(tok)
            except ValueError:
                raise _BadCurve(f"curve value #{k + 1} {tok[:30]!r} is not a number") from None
        raise _BadCurve("unparsable curve") from None  # pragma: no cover (numpy stricter)
    if not np.isfinite(pts).all():
        k = int(np.argmax(~np.isfinite(pts)))
        raise _BadCurve(f"curve value #{k + 1} {toks[k].strip()[:30]!r} is not finite")
    if np.abs(pts).max() > max_abs:
        k = int(np.argmax(np.abs(pts) > max_abs))
        raise _BadCurve(f"curve value #{k + 1} {toks[k].strip()[:30]!r} is implausibly large")
    if len(cell) == _TRUNCATED_LEN and (raw_samples or pts.size != N_POINTS):
        raise _BadCurve(
            f"curve field is exactly {_TRUNCATED_LEN} characters ({pts.size} points): the "
            "exporting tool cut it off"
        )
    if not raw_samples:
        if pts.size != N_POINTS:
            raise _BadCurve(f"curve has {pts.size} points, expected {N_POINTS}")
        return pts
    if pts.size < _MIN_RAW_POINTS:
        raise _BadCurve(
            f"raw boat acceleration curve has only {pts.size} points (< {_MIN_RAW_POINTS})"
        )
    if np.isfinite(spm) and spm > 0:
        rate = pts.size * spm / 60.0
        if not _RAW_RATE_HZ[0] <= rate <= _RAW_RATE_HZ[1]:
            raise _BadCurve(
                f"raw boat acceleration curve has {pts.size} points for a {spm:g} spm stroke "
                f"({rate:.0f} Hz; expected about 100 Hz)"
            )
    return pts
