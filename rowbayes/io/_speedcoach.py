"""NK SpeedCoach / Empower CSV export (section based) -> per-stroke DataFrame."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .._errors import InputError
from ._common import csv_rows, decode_text, fit_width, parse_float_cells, read_bytes

__all__ = ["read_speedcoach", "SPEEDCOACH_COLUMNS"]

# Unit (lower-cased text inside the parentheses of the units row) -> factor to SI, per kind.
_UNITS = {
    "distance": {"meters": 1.0, "kilometers": 1000.0, "km": 1000.0, "miles": 1609.344},
    "speed": {"m/s": 1.0, "km/h": 1 / 3.6, "kph": 1 / 3.6, "mph": 0.44704},
    "time": {"hh:mm:ss.tenths": 1.0},
    "rate": {"spm": 1.0},
    "count": {"interval": 1.0, "strokes": 1.0},
    "hr": {"bpm": 1.0},
    "power": {"watts": 1.0},
    "angle": {"degrees": 1.0},
    "force": {"newtons": 1.0, "pounds": 4.4482216152605, "lbs": 4.4482216152605},
    "work": {"joules": 1.0},
}
_SUFFIX = {
    "distance": "_m",
    "speed": "_mps",
    "time": "_s",
    "rate": "_spm",
    "count": "",
    "hr": "_bpm",
    "power": "_w",
    "angle": "_deg",
    "force": "_n",
    "work": "_j",
}

# File header -> (our base name, kind). Split columns (/500 m times) are dropped: the speed
# columns carry the same information in SI, and a split of 00:00:00.0 (no impeller) is
# not a time.
_COLUMNS = {
    "Interval": ("interval", "count"),
    "Distance (GPS)": ("distance_gps", "distance"),
    "Distance (IMP)": ("distance_imp", "distance"),
    "Elapsed Time": ("elapsed_time", "time"),
    "Speed (GPS)": ("speed_gps", "speed"),
    "Speed (IMP)": ("speed_imp", "speed"),
    "Stroke Rate": ("stroke_rate", "rate"),
    "Total Strokes": ("total_strokes", "count"),
    "Distance/Stroke (GPS)": ("distance_per_stroke_gps", "distance"),
    "Distance/Stroke (IMP)": ("distance_per_stroke_imp", "distance"),
    "Heart Rate": ("heart_rate", "hr"),
    "Power": ("power", "power"),
    "Catch": ("catch", "angle"),
    "Slip": ("slip", "angle"),
    "Finish": ("finish", "angle"),
    "Wash": ("wash", "angle"),
    "Force Avg": ("force_avg", "force"),
    "Work": ("work", "work"),
    "Force Max": ("force_max", "force"),
    "Max Force Angle": ("max_force_angle", "angle"),
    "GPS Lat.": ("gps_lat", "angle"),
    "GPS Lon.": ("gps_lon", "angle"),
}
_DROPPED = ("Split (GPS)", "Split (IMP)")
_REQUIRED = ("Elapsed Time", "Stroke Rate")

#: Output column names, in file order of the known SpeedCoach/Empower columns.
SPEEDCOACH_COLUMNS = tuple(base + _SUFFIX[kind] for base, kind in _COLUMNS.values())

_MISSING = frozenset({"", "---", "nan"})
_TIME = re.compile(r"^\s*(?:(\d+):)?(\d{1,2}):(\d{1,2}(?:\.\d*)?)\s*$")


def read_speedcoach(path: str | Path) -> pd.DataFrame:
    """Read the ``Per-Stroke Data:`` section of an NK SpeedCoach (Empower) CSV export.

    Parameters
    ----------
    path : str or Path
        The CSV export from NK LiNK.

    Returns
    -------
    pandas.DataFrame
        One row per data row of the section, in file order, float64 columns named in SI with
        the unit in the name (see :data:`SPEEDCOACH_COLUMNS`; only the columns present in the
        file): ``interval``, ``distance_gps_m``, ``distance_imp_m``, ``elapsed_time_s`` (from
        ``HH:MM:SS.tenths``), ``speed_gps_mps``, ``speed_imp_mps``, ``stroke_rate_spm``,
        ``total_strokes``, ``distance_per_stroke_gps_m``, ``distance_per_stroke_imp_m``,
        ``heart_rate_bpm``, ``power_w``, ``catch_deg``, ``slip_deg``, ``finish_deg``,
        ``wash_deg``, ``force_avg_n``, ``work_j``, ``force_max_n``, ``max_force_angle_deg``,
        ``gps_lat_deg``, ``gps_lon_deg``. ``---`` or empty cells are NaN. Distances in km or
        miles, speeds in km/h or mph and forces in pounds are converted. The split columns
        (time per 500 m) are dropped; use the speed columns.

        ``df.attrs`` holds ``path``, ``info`` (the key/value pairs of the header blocks, e.g.
        ``info["Session Information"]["Start Time"]``, as text), ``units`` (column -> unit as
        written in the file), ``ignored_columns`` (unknown columns, not read) and ``cleaning``
        (``imp_set_nan``: 1 when every impeller (IMP) value was 0, i.e. no impeller was fitted,
        so those columns were set to NaN).

    Raises
    ------
    InputError
        No ``Per-Stroke Data:`` section, missing header/units rows, missing required columns
        (``Elapsed Time``, ``Stroke Rate``; the message lists those found), an unexpected unit
        (names the units row and column), rows with too few fields, non-numeric cells, elapsed
        time going backwards within an interval, no data rows.
    """
    path_s = str(path)
    text = decode_text(read_bytes(path), path_s, kind="SpeedCoach CSV")
    rows = list(csv_rows(text, ",", path_s))
    sec = _per_stroke_section(rows, path_s)
    out, units, ignored = _columns(sec, path_s)
    cleaning = {"imp_set_nan": int(_drop_absent_impeller(out))}
    _check_time_order(out, sec.lines, path_s)
    df = pd.DataFrame(out)
    df.attrs = {
        "path": path_s,
        "info": _info(rows[: sec.start]),
        "units": units,
        "ignored_columns": ignored,
        "cleaning": cleaning,
    }
    return df


@dataclass(frozen=True)
class _Section:
    """The ``Per-Stroke Data:`` section: header and units rows, data rows as text cells."""

    start: int  # index of the title row in the file's rows
    header: list[str]
    header_line: int
    units: list[str]  # the units row's cells, e.g. '(Meters)'
    units_line: int
    data: list[list[str]]  # each cut to the header's width
    lines: np.ndarray  # 1-based file line of each data row


def _per_stroke_section(rows: list[tuple[int, list[str]]], path: str) -> _Section:
    """Find the section, check its header (required columns) and units rows, and collect its
    data rows: from after the units row up to the first blank line (next section) or EOF."""
    start = next(
        (k for k, (_, r) in enumerate(rows) if r and r[0].strip() == "Per-Stroke Data:"), None
    )
    if start is None:
        raise InputError(
            "no 'Per-Stroke Data:' section: not an NK SpeedCoach/Empower per-stroke export",
            path=path,
            fix="export the session from NK LiNK as CSV with per-stroke data",
        )
    # The header and the units row are the first two non-blank rows after the title.
    nonblank = [k for k in range(start + 1, len(rows)) if any(c.strip() for c in rows[k][1])]
    if len(nonblank) < 2:
        raise InputError(
            "'Per-Stroke Data:' section has no header and units rows",
            path=path,
            row=rows[start][0],
        )
    (h_line, header), (u_line, units_row) = rows[nonblank[0]], rows[nonblank[1]]
    header = [h.strip() for h in header]
    units_row = [u.strip() for u in units_row]
    if not all(u.startswith("(") and u.endswith(")") for u in units_row if u):
        raise InputError(
            "expected the units row (every cell in parentheses, e.g. '(Meters)')",
            path=path,
            row=u_line,
        )
    missing = [c for c in _REQUIRED if c not in header]
    if missing:
        raise InputError(
            f"missing column(s) {', '.join(map(repr, missing))} in 'Per-Stroke Data:'; columns "
            f"found: {', '.join(map(repr, header))}",
            path=path,
            row=h_line,
        )
    data: list[tuple[int, list[str]]] = []
    for ln, r in rows[nonblank[1] + 1 :]:
        if not any(c.strip() for c in r):
            if data:
                break
            continue
        data.append((ln, fit_width(r, len(header), path, ln)))
    if not data:
        raise InputError("'Per-Stroke Data:' section has no data rows", path=path, row=u_line)
    lines = np.array([ln for ln, _ in data], dtype=np.int64)
    return _Section(start, header, h_line, units_row, u_line, [r for _, r in data], lines)


def _columns(sec: _Section, path: str):
    """The known columns in SI (name -> values), their units as written, and the names of the
    unknown columns."""
    out: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    ignored = []
    seen = set()
    for j, name in enumerate(sec.header):
        if not name:
            continue  # unnamed (padding) column
        if name in seen:
            raise InputError(
                "column appears twice in the header", path=path, row=sec.header_line, column=name
            )
        seen.add(name)
        if name in _DROPPED:
            continue
        if name not in _COLUMNS:
            ignored.append(name)
            continue
        base, kind = _COLUMNS[name]
        unit = sec.units[j][1:-1].strip() if j < len(sec.units) else ""
        factor = _UNITS[kind].get(unit.lower())
        if factor is None:
            raise InputError(
                f"unexpected unit '({unit})'",
                path=path,
                row=sec.units_line,
                column=name,
                fix=f"expected one of {', '.join('(' + u + ')' for u in _UNITS[kind])}",
            )
        cells = [r[j] for r in sec.data]
        if kind == "time":
            vals = _parse_times(cells, path=path, column=name, lines=sec.lines)
        else:
            vals = (
                parse_float_cells(cells, path=path, column=name, lines=sec.lines, missing=_MISSING)
                * factor
            )
        col = base + _SUFFIX[kind]
        out[col] = vals
        units[col] = unit
    return out, units, ignored


def _drop_absent_impeller(out: dict[str, np.ndarray]) -> bool:
    """Set the impeller (IMP) columns to NaN where every value is 0 (no impeller fitted);
    returns whether it did."""
    imp = [c for c in ("distance_imp_m", "speed_imp_mps", "distance_per_stroke_imp_m") if c in out]
    if not imp or not all(
        np.nan_to_num(out[c], nan=0.0).max(initial=0) == 0
        and np.nan_to_num(out[c], nan=0.0).min(initial=0) == 0
        for c in imp
    ):
        return False
    for c in imp:
        out[c] = np.full(out[c].size, np.nan)
    return True


def _parse_times(cells, *, path, column, lines) -> np.ndarray:
    """``[H:]MM:SS[.f]`` cells -> seconds; ``---``/empty -> NaN."""
    out = np.full(len(cells), np.nan)
    for i, c in enumerate(cells):
        if c.strip().lower() in _MISSING:
            continue
        m = _TIME.match(c)
        if m is None or float(m.group(3)) >= 60 or (m.group(1) and int(m.group(2)) >= 60):
            raise InputError(
                f"not a time {c[:30]!r} (expected HH:MM:SS.tenths)",
                path=path,
                row=int(lines[i]),
                column=column,
            )
        h = int(m.group(1) or 0)
        out[i] = h * 3600 + int(m.group(2)) * 60 + float(m.group(3))
    return out


def _check_time_order(out, lines, path):
    """Elapsed time never decreases within an interval (the reader does not sort)."""
    t = out.get("elapsed_time_s")
    if t is None:
        return
    interval = out.get("interval", np.zeros_like(t))
    last: dict[float, tuple[float, int]] = {}
    for i in np.flatnonzero(~np.isnan(t)).tolist():
        key = float(interval[i])
        if key in last and t[i] < last[key][0]:
            raise InputError(
                f"elapsed time {t[i]:.1f} s is before the previous stroke's {last[key][0]:.1f} s",
                path=path,
                row=int(lines[i]),
                column="Elapsed Time",
                fix="the reader does not sort; restore the file's original order",
            )
        last[key] = (float(t[i]), i)


def _info(rows) -> dict[str, dict[str, str]]:
    """Key/value pairs of the header blocks (``Name:,value`` cells), grouped by block title.

    The blocks sit side by side in 4-column groups under titles like ``Session Information:``;
    this is metadata only, so anything unexpected is skipped rather than raised.
    """
    info: dict[str, dict[str, str]] = {}
    titles: dict[int, str] = {}
    for _, r in rows:
        cells = [c.strip() for c in r]
        if not any(cells):
            continue
        if cells[0] in ("Session Summary:", "Interval Summaries:"):
            break
        if cells[0].endswith(":") and not any(cells[1:2]):
            # A title row: one or more 'Title:' cells with empty neighbours.
            if all(not c or c.endswith(":") for c in cells):
                titles = {k: c[:-1] for k, c in enumerate(cells) if c}
                continue
        if not titles:
            continue
        for k in range(len(cells) - 1):
            key = cells[k]
            if key.endswith(":") and len(key) > 1:
                group = max((g for g in titles if g <= k), default=None)
                if group is None:
                    continue
                info.setdefault(titles[group], {})[key[:-1]] = cells[k + 1]
    return info
