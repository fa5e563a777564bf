"""Cohorts of the simulator's own with known truth, through the pipeline a user runs:
simulate → field-corrupted hull IMU → ``rowbayes analyze``'s pipeline → features table.

The configs' model is right for them up to the pipeline and the sensor's noise, so a fit that
does not cover their truth is not calibrated even where the model holds (the misspecified
cohorts of ``tests/misspecified.py`` test the rest).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from ..sim import (
    SEED_MOCK_REAL,
    Corruption,
    logger_channels,
    preset,
    replace,
    synthetic_session,
)

__all__ = ["draw_cohort", "simulated_cohort"]


def draw_cohort(preset_name: str, n: int, seed: int = 0) -> pd.DataFrame:
    """Truth of ``n`` athletes about a preset: α and β log-normal about the preset's (sd 0.5
    in log), recovery blend U(0.05, 0.95), drive fraction the preset's + N(0, 0.03) within
    0.40–0.60, thrust scale 1 + N(0, 0.05), stroke rate the preset's + N(0, 1) spm.
    Indexed by athlete id (``B01`` …)."""
    base = preset(preset_name)
    rng = np.random.default_rng(seed)
    return pd.DataFrame(
        {
            "alpha": np.exp(rng.normal(np.log(base.alpha), 0.5, n)),
            "beta": np.exp(rng.normal(np.log(base.beta), 0.5, n)),
            "recovery_blend": rng.uniform(0.05, 0.95, n),
            "drive_fraction": np.clip(base.drive_fraction + rng.normal(0.0, 0.03, n), 0.4, 0.6),
            "thrust_scale": 1.0 + 0.05 * rng.standard_normal(n),
            "stroke_rate_spm": base.stroke_rate_spm + rng.normal(0.0, 1.0, n),
        },
        index=pd.Index([f"B{k + 1:02d}" for k in range(n)], name="athlete_id"),
    )


def simulated_cohort(
    preset_name: str,
    truth: pd.DataFrame,
    *,
    seconds: float = 50.0,
    transient: float = 20.0,
    corruption: Corruption | None = SEED_MOCK_REAL,
    seed: int = 0,
    gps_rate: float | None = None,
    gps_noise: float = 0.1,
    power_rate: float | None = None,
    power_noise: float = 0.02,
) -> pd.DataFrame:
    """Features table of one simulated session per athlete of ``truth`` (:func:`draw_cohort`).

    Each session: the multibody simulator from rest with the athlete's parameters (blend
    recovery), ``transient + seconds`` [s] of hull IMU with ``corruption`` (default the seed's
    mock-real noise, None for a clean stream; PRNG key ``seed + k`` for athlete k), written
    as the IMU CSV a logger gives and read by :func:`rowbayes.pipeline.analyze_file`; the
    strokes of the first ``transient`` seconds are dropped. ``gps_rate``, ``power_rate`` [Hz]:
    the file also carries a logger's GPS ``speed`` and oarlock ``power`` columns
    (:func:`~rowbayes.sim.logger_channels`: white noise of sd ``gps_noise`` [m/s] and
    ``power_noise`` [fraction]; PRNG key ``seed + 1000 + k``), each update at the IMU row
    nearest its time, so the table has each stroke's ``gps_speed`` and ``stroke_power``.
    """
    import jax

    from ..pipeline import analyze_file

    base = preset(preset_name)
    frames = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (athlete, a) in enumerate(truth.iterrows()):
            p = replace(
                base,
                alpha=float(a.alpha),
                beta=float(a.beta),
                recovery_blend=float(a.recovery_blend),
                drive_fraction=float(a.drive_fraction),
                F_peak=float(base.F_peak * a.thrust_scale),
                stroke_rate_spm=float(a.stroke_rate_spm),
                recovery_shape="blend",
            )
            imu, motion = synthetic_session(
                jax.random.key(seed + k), p, transient + seconds, corruption, return_motion=True
            )
            frame = pd.DataFrame(imu)
            if gps_rate is not None or power_rate is not None:
                logger = logger_channels(
                    jax.random.key(seed + 1000 + k),
                    motion,
                    gps_rate=gps_rate,
                    speed_noise=gps_noise,
                    power_rate=power_rate,
                    power_noise=power_noise,
                )
                for name, column in logger.items():
                    frame[name] = _at_nearest_rows(
                        np.asarray(frame["t"]), np.asarray(motion.t), column
                    )
            path = Path(tmp) / f"{athlete}_session.csv"
            frame.to_csv(path, index=False)
            frames.append(analyze_file(path, skip_start=transient)[0])
    return pd.concat(frames, ignore_index=True)


def _at_nearest_rows(t_rows: np.ndarray, t_values: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A sparse channel on the grid ``t_values`` (NaN between updates) moved onto rows at times
    ``t_rows`` (an IMU's, with its jitter and dropped samples): each update at the nearest row,
    NaN elsewhere."""
    out = np.full(t_rows.size, np.nan)
    have = np.isfinite(values)
    i = np.clip(np.searchsorted(t_rows, t_values[have]), 1, t_rows.size - 1)
    nearer_left = (t_values[have] - t_rows[i - 1]) < (t_rows[i] - t_values[have])
    out[np.where(nearer_left, i - 1, i)] = values[have]
    return out
