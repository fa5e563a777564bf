"""From a sensor file to a per-stroke features table: read → signal → strokes → features.

Entry points part-way down: :func:`analyze_file` (a file), :func:`strokes_from_recording` (an
IMU recording already read), :func:`strokes_from_quiske` (a Quiske export already read) and
:func:`features_frame` (a StrokeSet).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from . import io
from ._errors import InputError
from .features import FEATURES, features_table
from .strokes import QUALITY_FLAGS, StrokeSet, stroke_means

__all__ = [
    "analyze_file",
    "analyze_files",
    "features_frame",
    "strokes_from_recording",
    "strokes_from_quiske",
    "TABLE_COLUMNS",
    "FORWARD_AXES",
]

#: Columns of a features table, in order.
TABLE_COLUMNS = (
    "athlete_id",
    "session_id",
    "stroke_index",
    "t_start",
    "stroke_rate_spm",
    "drive_fraction",
    "quality",
    *(f for f in FEATURES if f not in ("stroke_rate_spm", "drive_fraction")),
    "gps_speed",
    "stroke_power",
)
#: Per-stroke covariates of a features table [m/s, W] (NaN where the file has none) and the
#: :attr:`Recording.aux <rowbayes.io.Recording>` channel each comes from in an IMU file.
COVARIATE_OF_CHANNEL = {"speed": "gps_speed", "power": "stroke_power"}
_QUISKE_FS = 100.0  # rate at which Quiske's time-normalised curves are laid end to end [Hz]


#: Axis names for ``forward``: the sensor axis that points (roughly) to the bow.
FORWARD_AXES = {
    f"{sign}{axis}": (1.0 if sign == "+" else -1.0) * np.eye(3)[i]
    for i, axis in enumerate("xyz")
    for sign in "+-"
}


def _forward_vector(forward):
    """``forward`` as a sensor-frame vector (3,) or None (estimated)."""
    if forward is None:
        return None
    if isinstance(forward, str):
        if forward not in FORWARD_AXES:
            raise ValueError(f"forward={forward!r} must be one of {', '.join(FORWARD_AXES)}")
        return FORWARD_AXES[forward]
    v = np.asarray(forward, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or not v.any():
        raise ValueError(f"forward must be a nonzero finite 3-vector, got {forward!r}")
    return v


def _drive_timing(ss: StrokeSet) -> tuple[float, float, float]:
    """The median drive fraction [-] of a session's found finishes in strokes within 10 % of
    its median rate (not those of a start or a rate change), the share of those strokes with
    a found finish [-], and that rate [spm]; NaN for fewer than 5 strokes."""
    if ss.n_strokes < 5:
        return float("nan"), float("nan"), float("nan")
    T = float(np.median(ss.period))
    steady = np.abs(ss.period / T - 1) < 0.1
    found = steady & ((ss.quality & QUALITY_FLAGS["no_finish"]) == 0)
    df = float(np.median(ss.drive_fraction[found])) if found.any() else float("nan")
    return df, found.sum() / max(steady.sum(), 1), 60.0 / T


# Below 34 spm drives are shorter than recoveries on the water (drive fractions 0.3-0.5,
# Kleshnev's rhythm): there a session's drive timing tells its direction of travel, and a
# reading the other way with a longer drive confirms a direction the asymmetry gives only
# weakly (benchmarks/direction_sweep.py measures it).
_TIMING_RATE_SPM = 34.0


def _clean_timing(df: float, found: float, rate: float) -> bool:
    """Whether a first reading's drive timing (:func:`_drive_timing`) below 34 spm is a slow
    stroke's as it stands, so that it is not read the other way: a finish in over 90 % of its
    strokes and a drive under 0.4 of the stroke below 30 spm, under 0.5 from 30 spm, where
    drives are longer (read backwards, a drive of d reads about 1 - d)."""
    return bool(df < (0.4 if rate < 30.0 else 0.5) and found > 0.9)


#: Forward asymmetry (rowbayes.signal.forward_asymmetry) weaker than this is reported as an
#: uncertain direction of travel when the drive timing does not settle it either.
WEAK_ASYMMETRY = 0.1


def _confirms(first: tuple, other: tuple) -> bool:
    """Whether the other direction's reading confirms the first reading of a session below
    34 spm (drive fractions there are at most about 0.5): read that way its drive is longer by
    over 0.05 of the stroke, with no more of its finishes found (within 10 %). ``first`` and
    ``other``: the readings' :func:`_drive_timing`."""
    (df, found, _), (df_o, found_o, _) = first, other
    return bool(df_o > df + 0.05 and found_o <= found + 0.1)


def _read_backwards(first: tuple, other: tuple) -> bool:
    """Whether a slow session (below 34 spm) read one way was read backwards, judged from its
    reading the other way (``first``, ``other``: the readings' :func:`_drive_timing`).

    Read backwards, a slow session shows a longer drive (about 1 - d for a drive fraction d,
    or the catch put at the drive's peak) and finishes that are missing or scatter. So the
    other reading is taken where its drive fraction is a slow stroke's (0.25 to 0.5) and it
    finds the finish in over 20 % more of the strokes, or in as many (within 10 %) with a
    drive shorter by over 0.05 of the stroke.
    """
    (df, found, _), (df_o, found_o, _) = first, other
    if not 0.25 < df_o < 0.5:
        return False
    return bool(
        found_o > found + 0.2 or (found_o >= found - 0.1 and (np.isnan(df) or df_o < df - 0.05))
    )


def strokes_from_recording(rec, *, n_drive: int = 32, n_recovery: int = 32, forward=None):
    """Segment an IMU :class:`~rowbayes.io.Recording` (every gap-free segment of it).

    Returns the StrokeSet (strokes of all segments, in time order) and a report of counts.
    The recording's logger channels (``rec.aux``: GPS speed, oarlock power) become the
    covariates ``gps_speed`` [m/s] and ``stroke_power`` [W]: each stroke's time-weighted mean
    from catch to next catch (:func:`~rowbayes.strokes.stroke_means`, NaN where the channel
    has a gap over 2 s), from all of the channel's samples, across IMU segments.

    ``forward`` is the sensor axis that points to the bow (a name of :data:`FORWARD_AXES`
    such as ``"+x"``, or a rough direction (3,) in the sensor frame). Without it the direction
    of travel is taken from the acceleration's asymmetry (the catch dip is the deepest
    excursion: :func:`~rowbayes.signal.mount_alignment`) and checked against the drive's
    timing: below 34 spm, where drives are shorter than recoveries, a segment read with a
    drive over 0.4 of the stroke (0.5 from 30 spm), finishes missing in over 10 % of its
    strokes or a weak asymmetry is also read the other way, and that reading is taken where
    its finishes and drive say so (:func:`_read_backwards`; the report counts
    ``direction_from_timing``). A segment whose direction neither settles (an asymmetry
    weaker than :data:`WEAK_ASYMMETRY`, and no reading the other way below 34 spm that
    confirms it with a longer drive: :func:`_confirms`) is counted in ``direction_uncertain``,
    and one whose mean stroke has no step at the finish (:func:`~rowbayes.strokes.finish_step`:
    its drive fractions are bends' readings) in ``finish_without_step``.
    """
    from .signal import hull_signals
    from .strokes import finish_step, segment

    forward = _forward_vector(forward)

    def cut(part, fwd):
        # The reader's saturation mask: runs at the recording's extremes (its range), also
        # right for a segment whose own extremes are lower.
        hs = hull_signals(
            part.t, part.acc, part.gyro, fs=100.0, saturated=part.saturated, forward=fwd
        )
        try:
            ss = segment(
                hs.t,
                hs.surge_acc,
                hs.pitch,
                hs.pitch_rate,
                hs.fs,
                n_drive=n_drive,
                n_recovery=n_recovery,
                gap=hs.gap,
                saturated=hs.saturated,
            )
        except ValueError as err:
            raise InputError(
                f"stroke segmentation failed ({err})",
                path=rec.path,
                fix="check that the file is an on-water hull IMU session",
            ) from None
        return hs, ss

    sets, report = [], Counter()
    for part in rec.split():
        if part.duration < 10.0:
            report["segments_too_short"] += 1
            continue
        hs, ss = cut(part, forward)
        if forward is None:
            timing = _drive_timing(ss)
            df, found, rate = timing
            weak = abs(hs.report["mount"]["forward_asymmetry"]) < WEAK_ASYMMETRY
            slow = rate < _TIMING_RATE_SPM
            if slow and (weak or not _clean_timing(df, found, rate)):
                hs_o, ss_o = cut(part, -hs.R[0])
                timing_o = _drive_timing(ss_o)
                if _read_backwards(timing, timing_o):
                    hs, ss = hs_o, ss_o
                    report["direction_from_timing"] += 1
                elif weak and not _confirms(timing, timing_o):
                    report["direction_uncertain"] += 1
            elif weak and not slow:
                report["direction_uncertain"] += 1
        report["segments"] += 1
        if finish_step(hs.t, hs.surge_acc, ss.t_start, ss.period, hs.fs) is None:
            report["finish_without_step"] += 1
        report["gyro_bias_calibrated"] += int(bool(hs.report.get("bias_found", False)))
        sets.append(ss)
    if not sets:
        raise InputError("no segment of at least 10 s to analyse", path=rec.path)
    ss = _concat(sets)
    covariates = dict(ss.covariates)
    for channel, (t_ch, v_ch) in rec.aux.items():
        covariates[COVARIATE_OF_CHANNEL[channel]] = stroke_means(t_ch, v_ch, ss.t_start, ss.period)
        report[f"{channel}_samples"] = int(t_ch.size)
    if rec.aux:
        ss = dataclasses.replace(ss, covariates=covariates)
    return ss, dict(report)


def strokes_from_quiske(q, *, n_drive: int = 32, n_recovery: int = 32):
    """Quiske strokes (already segmented, 200-point time-normalised boat acceleration) as a
    StrokeSet. The curves are laid end to end in time at their own stroke periods and go through
    the same finish detection and phase-grid resampling as an IMU session; the catches are the
    export's. Quiske has no pitch channel: pitch and pitch rate are NaN (masked downstream).
    The report says ``finish_without_step`` where the mean stroke has no step at the finish.
    """
    from .strokes import finish_step, segment

    period = 60.0 / np.asarray(q.stroke_rate_spm, dtype=float)
    n = period.size
    good = np.isfinite(period) & np.all(np.isfinite(q.boat_acc), axis=1)
    starts = np.concatenate([[0.0], np.cumsum(period)])
    t = np.arange(0.0, starts[-1], 1.0 / _QUISKE_FS)
    k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, n - 1)
    u = (t - starts[k]) / period[k]
    m = q.boat_acc.shape[1]
    pos = u * m
    j0 = np.clip(np.floor(pos).astype(int), 0, m - 1)
    j1 = np.clip(j0 + 1, 0, m - 1)
    frac = pos - np.floor(pos)
    acc = (1 - frac) * q.boat_acc[k, j0] + frac * q.boat_acc[k, j1]
    acc = np.where(good[k], acc, np.nan)
    filled = np.nan_to_num(acc)
    nan = np.full_like(t, np.nan)
    ss = segment(
        t,
        filled,
        nan,
        nan,
        _QUISKE_FS,
        n_drive=n_drive,
        n_recovery=n_recovery,
        catches=starts,
    )
    t_seg, period_seg = ss.t_start, ss.period  # on the clock of t, for finish_step
    # a stroke without a rate is dropped; one whose curve the reader set to NaN keeps its rate
    # and speed, with NaN curve features
    keep = np.isfinite(period)[: ss.n_strokes]
    bad = ~good[: ss.n_strokes]
    cov = {"gps_speed": np.asarray(q.gps_speed, dtype=float)[: ss.n_strokes]}
    ss = StrokeSet(
        curves=np.where(bad[:, None, None], np.nan, ss.curves)[keep],
        n_drive=ss.n_drive,
        t_start=np.asarray(q.t_start, dtype=float)[: ss.n_strokes][keep],
        period=ss.period[keep],
        drive_fraction=np.where(bad, np.nan, ss.drive_fraction)[keep],
        quality=ss.quality[keep],
        covariates={k_: v[keep] for k_, v in cov.items()},
        channels=ss.channels,
    )
    report = {"strokes_in_file": int(n), "strokes_with_bad_curves": int(n - good.sum())}
    if finish_step(t, filled, t_seg, period_seg, _QUISKE_FS) is None:
        report["finish_without_step"] = 1
    return ss, report


def _concat(sets: list[StrokeSet]) -> StrokeSet:
    if len(sets) == 1:
        return sets[0]
    keys = set.intersection(*(set(s.covariates) for s in sets))
    return StrokeSet(
        curves=np.concatenate([s.curves for s in sets]),
        n_drive=sets[0].n_drive,
        t_start=np.concatenate([s.t_start for s in sets]),
        period=np.concatenate([s.period for s in sets]),
        drive_fraction=np.concatenate([s.drive_fraction for s in sets]),
        quality=np.concatenate([s.quality for s in sets]),
        covariates={k: np.concatenate([s.covariates[k] for s in sets]) for k in keys},
        channels=sets[0].channels,
    )


def _table(athlete_id, session_id, t_start, quality, features: dict) -> pd.DataFrame:
    """A features table in :data:`TABLE_COLUMNS` order; ``features`` holds features and
    covariates, and those it lacks are NaN."""
    n = len(t_start)
    nan = np.full(n, np.nan)
    cols = {
        "athlete_id": athlete_id,
        "session_id": session_id,
        "stroke_index": np.arange(n),
        "t_start": np.asarray(t_start, dtype=float),
        "quality": np.asarray(quality, dtype=np.int64),
    }
    for name in (*FEATURES, *COVARIATE_OF_CHANNEL.values()):
        cols[name] = np.asarray(features.get(name, nan), dtype=float)
    return pd.DataFrame({name: cols[name] for name in TABLE_COLUMNS}, index=pd.RangeIndex(n))


def features_frame(strokes: StrokeSet, athlete_id: str, session_id: str) -> pd.DataFrame:
    """One row per stroke: identifiers, timing, quality flags, features, GPS speed and stroke
    power (the last two NaN where not measured)."""
    cov = strokes.covariates
    extra = {k: cov[k] for k in COVARIATE_OF_CHANNEL.values() if k in cov}
    return _table(
        athlete_id,
        session_id,
        strokes.t_start,
        strokes.quality,
        features_table(strokes) | extra,
    )


def _per_stroke_frame(df: pd.DataFrame, athlete_id, session_id, rate_col, speed_col, t_col):
    """SpeedCoach / FIT per-stroke rows: stroke rate and speed, no curve features. Their power
    is one oarlock's, not the crew's: ``stroke_power`` stays NaN."""

    def num(col):
        return pd.to_numeric(df[col], errors="coerce").to_numpy(float)

    return _table(
        athlete_id,
        session_id,
        num(t_col),
        np.zeros(len(df), dtype=np.int64),
        {"stroke_rate_spm": num(rate_col), "gps_speed": num(speed_col)},
    )


def analyze_file(
    path: str | Path,
    *,
    athlete_id: str | None = None,
    session_id: str | None = None,
    format: str = "auto",
    n_drive: int = 32,
    n_recovery: int = 32,
    read_options: dict | None = None,
    forward=None,
    skip_start: float = 0.0,
) -> tuple[pd.DataFrame, dict]:
    """Features table of one file and a report of what was read, cleaned and flagged.

    ``athlete_id`` defaults to the file name's part before the first ``_``; ``session_id`` to
    the file name without extension. ``read_options`` go to the format's reader (e.g.
    ``time_unit`` for :func:`~rowbayes.io.read_imu`). ``forward``: an IMU file's sensor axis
    that points to the bow (:func:`strokes_from_recording`); other formats ignore it.
    ``skip_start`` [s]: strokes that start within this time of the file's first sample are
    dropped (a start from rest, a warm-up) and counted as ``skipped_at_start``.
    """
    if not (np.isfinite(skip_start) and skip_start >= 0):
        raise ValueError(f"skip_start={skip_start!r} must be a time of 0 s or more")
    path = Path(path)
    athlete_id = athlete_id or path.stem.split("_")[0]
    session_id = session_id or path.stem
    obj = io.read(path, format=format, **(read_options or {}))
    report = {"file": str(path)}
    if isinstance(obj, io.Recording):
        ss, rep = strokes_from_recording(
            obj, n_drive=n_drive, n_recovery=n_recovery, forward=forward
        )
        report |= {f"cleaning_{k}": v for k, v in obj.cleaning.items()} | rep
        df = features_frame(ss, athlete_id, session_id)
    elif isinstance(obj, io.QuiskeStrokes):
        ss, rep = strokes_from_quiske(obj, n_drive=n_drive, n_recovery=n_recovery)
        report |= {f"cleaning_{k}": v for k, v in obj.cleaning.items()} | rep
        df = features_frame(ss, athlete_id, session_id)
    elif "speed_gps_mps" in obj.columns:  # SpeedCoach per-stroke section
        df = _per_stroke_frame(
            obj, athlete_id, session_id, "stroke_rate_spm", "speed_gps_mps", "elapsed_time_s"
        )
    else:  # FIT records
        if "stroke_rate_spm" not in obj.columns or "speed_mps" not in obj.columns:
            raise InputError("FIT file has no cadence/speed records", path=path)
        df = _per_stroke_frame(
            obj, athlete_id, session_id, "stroke_rate_spm", "speed_mps", "time_s"
        )
        if {"stroke_drive_time_s", "stroke_recovery_time_s"} <= set(obj.columns):
            drive = obj["stroke_drive_time_s"].to_numpy(float)
            df["drive_fraction"] = drive / (drive + obj["stroke_recovery_time_s"].to_numpy(float))
    if skip_start > 0 and len(df):
        early = df["t_start"].to_numpy(float) < _first_time(obj, df) + skip_start
        report["skipped_at_start"] = int(early.sum())
        df = df[~early].reset_index(drop=True)
        if df.empty:
            raise InputError(
                f"no stroke starts after the first {skip_start:g} s",
                path=path,
                fix="give a smaller skip_start (--skip-start)",
            )
    report["strokes"] = len(df)
    for flag, bit in QUALITY_FLAGS.items():
        report[f"flag_{flag}"] = int(np.count_nonzero(df["quality"].to_numpy() & bit))
    if len(df) == 0:
        raise InputError(
            "no strokes found", path=path, fix="check the sensor file covers rowing at 16-44 spm"
        )
    return df, report


def _first_time(obj, df: pd.DataFrame) -> float:
    """The time [s] of a file's first sample on the clock of its strokes' ``t_start``: an
    IMU recording's first timestamp (the file's clock, not shifted to 0), a Quiske export's
    0 (its reader shifts it), a per-stroke table's first stroke."""
    if isinstance(obj, io.Recording):
        return float(obj.t[0])
    if isinstance(obj, io.QuiskeStrokes):
        return 0.0
    return float(df["t_start"].min())


def analyze_files(
    paths,
    *,
    athlete_id=None,
    athlete_from_filename=True,
    format="auto",
    n_drive: int = 32,
    n_recovery: int = 32,
    forward=None,
    skip_start: float = 0.0,
):
    """:func:`analyze_file` over several files; one table, one report per file."""
    frames, reports = [], []
    for p in paths:
        df, rep = analyze_file(
            p,
            athlete_id=athlete_id if not athlete_from_filename else None,
            format=format,
            n_drive=n_drive,
            n_recovery=n_recovery,
            forward=forward,
            skip_start=skip_start,
        )
        frames.append(df)
        reports.append(rep)
    return pd.concat(frames, ignore_index=True), reports
