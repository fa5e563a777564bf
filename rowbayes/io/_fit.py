"""FIT activity files (Garmin / NK) -> DataFrame of ``record`` messages, via fitdecode."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd

from .._errors import InputError
from ._common import read_bytes, snake_case

__all__ = ["read_fit_strokes"]

_SEMICIRCLE_DEG = 180.0 / 2**31

# Standard record fields -> (column, factor to SI). Speed and altitude prefer the "enhanced"
# 32-bit versions when both are present.
_STANDARD = {
    "distance": ("distance_m", 1.0),
    "enhanced_speed": ("speed_mps", 1.0),
    "speed": ("speed_mps", 1.0),
    "cadence": ("stroke_rate_spm", 1.0),  # FIT 'rpm'; for rowing it is strokes per minute
    "heart_rate": ("heart_rate_bpm", 1.0),
    "power": ("power_w", 1.0),
    "total_cycles": ("total_strokes", 1.0),
    "enhanced_altitude": ("altitude_m", 1.0),
    "altitude": ("altitude_m", 1.0),
    "temperature": ("temperature_c", 1.0),
    "position_lat": ("latitude_deg", _SEMICIRCLE_DEG),
    "position_long": ("longitude_deg", _SEMICIRCLE_DEG),
}
_PREFERRED = {"speed": "enhanced_speed", "altitude": "enhanced_altitude"}

# Developer fields whose declared unit is known to be wrong: NK's effective length is the oar
# arc in degrees (values 28..90 in test_export_nk_oarlock.fit), but that file declares 'm'.
_UNIT_CORRECTIONS = {("EffectiveLength", "m"): "deg"}

# FIT unit string -> (column suffix, factor to that unit). Unknown units are kept as is.
_UNIT_SUFFIX = {
    "ms": ("s", 1e-3),
    "s": ("s", 1.0),
    "m/s": ("mps", 1.0),
    "m": ("m", 1.0),
    "deg": ("deg", 1.0),
    "degrees": ("deg", 1.0),
    "n": ("n", 1.0),
    "lbs": ("lbs", 1.0),
    "w": ("w", 1.0),
    "watts": ("w", 1.0),
    "j": ("j", 1.0),
    "bpm": ("bpm", 1.0),
    "spm": ("spm", 1.0),
    "rpm": ("spm", 1.0),
}


def read_fit_strokes(path: str | Path) -> pd.DataFrame:
    """Read the ``record`` messages of a FIT file, one row each (per stroke for NK devices).

    Parameters
    ----------
    path : str or Path
        The ``.fit`` file.

    Returns
    -------
    pandas.DataFrame
        In file order, with ``time_s`` (seconds since the first record; FIT time stamps have
        1 s resolution, so consecutive strokes can share one), ``timestamp_utc`` (NaT for a
        file with device-relative time stamps), and where
        present: ``distance_m``, ``speed_mps`` (enhanced speed if available), ``stroke_rate_spm``
        (FIT cadence), ``heart_rate_bpm``, ``power_w``, ``total_strokes``, ``latitude_deg``,
        ``longitude_deg``, ``altitude_m``, ``temperature_c``. Developer fields (e.g. the NK
        oarlock export's ``StrokeDriveTime``, ``Catch``, ``AverageDriveForceN``) become
        snake_case columns with the unit as suffix, ``ms`` converted to ``s``:
        ``stroke_drive_time_s``, ``catch_deg``, ``average_drive_force_n``,
        ``average_boat_speed_mps``... Their ``scale`` and ``offset`` from the FIT
        field_description are applied (fitdecode leaves developer fields raw). A missing or
        invalid value is NaN.

        ``df.attrs`` holds ``path``, ``start_time_utc``, ``developer_fields`` (column ->
        FIT name, units, scale, offset), ``duplicate_timestamps`` (records sharing the previous
        record's time stamp, kept), ``skipped_fields`` (non-numeric or array fields) and
        ``unit_corrections`` (developer fields with a known wrong unit: NK ``EffectiveLength``
        declared in m is the oar arc in degrees, column ``effective_length_deg``).

    Raises
    ------
    InputError
        Not a FIT file, corrupt or truncated (CRC, header), no ``record`` messages, a record
        without time stamp, or time stamps going backwards.
    """
    import fitdecode

    path_s = str(path)
    raw = read_bytes(path)
    if len(raw) < 12 or raw[8:12] != b".FIT":
        raise InputError(
            "not a FIT file (no '.FIT' signature in the header)",
            path=path_s,
            fix="pass a .fit activity file",
        )
    dev_desc: dict[tuple[int, int], dict] = {}
    records: list[dict] = []
    skipped: set[str] = set()
    try:
        with fitdecode.FitReader(
            io.BytesIO(raw),
            check_crc=fitdecode.CrcCheck.RAISE,
            error_handling=fitdecode.ErrorHandling.RAISE,
        ) as reader:
            for frame in reader:
                if not isinstance(frame, fitdecode.FitDataMessage):
                    continue
                if frame.name == "field_description":
                    d = {f.name: f.value for f in frame.fields}
                    key = (d.get("developer_data_index"), d.get("field_definition_number"))
                    dev_desc[key] = d
                elif frame.name == "record":
                    records.append(_record(frame, dev_desc, skipped))
    except InputError:
        raise
    except Exception as exc:  # fitdecode raises assorted errors on damaged files
        raise InputError(
            f"corrupt or truncated FIT file ({type(exc).__name__}: {str(exc)[:100]})",
            path=path_s,
        ) from None
    if not records:
        raise InputError("FIT file has no 'record' messages", path=path_s)
    return _frame(records, path_s, dev_desc, skipped)


def _record(frame, dev_desc, skipped) -> dict:
    """One record message -> {column: value} (raw dev values scaled here)."""
    rec: dict = {}
    std: dict[str, object] = {}
    for f in frame.fields:
        fdef = f.field_def
        if fdef is not None and fdef.is_dev:
            d = dev_desc.get((fdef.dev_data_index, fdef.def_num), {})
            name = d.get("field_name") or getattr(f, "name", None) or f"dev_{fdef.def_num}"
            v = f.value
            if v is None:
                val = np.nan
            elif isinstance(v, bool) or not isinstance(v, (int, float)):
                skipped.add(str(name))
                continue
            else:
                scale = d.get("scale") or 1
                offset = d.get("offset") or 0
                val = float(v) / scale - offset
            rec[("dev", str(name), d.get("units"), d.get("scale"), d.get("offset"))] = val
        else:
            std[f.name] = f.value
    ts = std.get("timestamp")
    rec["timestamp"] = ts
    for name, value in std.items():
        if name == "timestamp":
            continue
        if name in _PREFERRED and std.get(_PREFERRED[name]) is not None:
            continue
        if name in _STANDARD:
            col, factor = _STANDARD[name]
            if value is None:
                rec.setdefault(col, np.nan)
            elif isinstance(value, (int, float)) and not isinstance(value, bool):
                rec[col] = float(value) * factor
            else:
                skipped.add(name)
        elif value is not None and not isinstance(value, (int, float)):
            skipped.add(name)
    # fractional_cadence refines cadence to 1/128 strokes per minute when present
    frac = std.get("fractional_cadence")
    if isinstance(frac, (int, float)) and "stroke_rate_spm" in rec:
        rec["stroke_rate_spm"] = rec["stroke_rate_spm"] + float(frac)
    return rec


def _dev_column(name: str, units: str | None, taken: set[str]) -> tuple[str, float]:
    snake = snake_case(name)
    suffix, factor = _UNIT_SUFFIX.get((units or "").strip().lower(), (None, 1.0))
    if suffix is None and units:
        suffix = snake_case(units)
    if suffix and not snake.endswith("_" + suffix):
        if units and units.strip().lower() == "ms" and snake.endswith("_ms"):
            snake = snake[:-3]  # 'DriveTimeMs' in ms -> drive_time_s
        snake = f"{snake}_{suffix}"
    col = snake
    while col in taken:  # never let a developer field overwrite a standard column
        col = "dev_" + col
    return col, factor


def _seconds(t) -> float | None:
    """FIT time stamp -> seconds: UTC datetimes, or plain numbers (FIT 'system time', seconds
    since the device started, which fitdecode leaves as int)."""
    if hasattr(t, "timestamp"):
        return float(t.timestamp())
    if isinstance(t, (int, float)) and not isinstance(t, bool):
        return float(t)
    return None


def _frame(records, path, dev_desc, skipped) -> pd.DataFrame:
    ts = [r.get("timestamp") for r in records]
    secs = np.empty(len(ts))
    for i, t in enumerate(ts):
        s = _seconds(t)
        if s is None:
            raise InputError(f"record {i + 1} has no time stamp", path=path)
        secs[i] = s
    dt = np.diff(secs)
    back = np.flatnonzero(dt < 0)
    if back.size:
        i = int(back[0]) + 1
        raise InputError(
            f"record {i + 1}: time stamp {ts[i]} is before the previous record's {ts[i - 1]}",
            path=path,
            fix="the reader does not sort; the file is damaged or concatenated",
        )
    absolute = all(hasattr(t, "timestamp") for t in ts)
    std_cols: list[str] = []
    dev_keys: list[tuple] = []
    for r in records:
        for k in r:
            if k == "timestamp":
                continue
            if isinstance(k, tuple):
                if k not in dev_keys:
                    dev_keys.append(k)
            elif k not in std_cols:
                std_cols.append(k)
    data: dict[str, object] = {
        "time_s": secs - secs[0],
        "timestamp_utc": pd.to_datetime(secs, unit="s", utc=True)
        if absolute
        else pd.Series(pd.NaT, index=range(len(secs)), dtype="datetime64[ns, UTC]"),
    }
    for c in std_cols:
        data[c] = np.array([r.get(c, np.nan) for r in records], dtype=np.float64)
    taken = set(data)
    dev_info = {}
    corrections = {}
    for key in dev_keys:
        _, name, units, scale, offset = key
        fixed = _UNIT_CORRECTIONS.get((name, units))
        col, factor = _dev_column(name, fixed or units, taken)
        if fixed:
            corrections[col] = f"declared {units!r}, read as {fixed!r}"
        taken.add(col)
        data[col] = np.array([r.get(key, np.nan) for r in records], dtype=np.float64) * factor
        dev_info[col] = {"name": name, "units": units, "scale": scale, "offset": offset}
    for col, v in data.items():
        if isinstance(v, np.ndarray) and np.isinf(v).any():
            i = int(np.argmax(np.isinf(v)))
            raise InputError(f"record {i + 1}: infinite value", path=path, column=col)
    df = pd.DataFrame(data)
    df.attrs = {
        "path": path,
        "start_time_utc": ts[0] if absolute else None,
        "developer_fields": dev_info,
        "duplicate_timestamps": int((dt == 0).sum()),
        "skipped_fields": sorted(skipped),
        "unit_corrections": corrections,
    }
    return df
