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

__all__ = [
    "draw_cohort",
    "simulated_cohort",
    "ADVANCED_MOCK_REAL",
    "ADVANCED_BIASES",
    "seed_cohort_grid",
    "seed_cohort_session",
    "seed_cohort",
]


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


#: rowing_advanced_models.py's ``_mock_real_imu``: white noise and random walks on ax, az and
#: gy, plus the fixed biases of :data:`ADVANCED_BIASES` (added after, as the listing does).
ADVANCED_MOCK_REAL = Corruption(
    accel_noise=0.25,
    gyro_noise=0.018,
    accel_bias_sd=0.0,
    gyro_bias_sd=0.0,
    accel_rw=0.008,
    gyro_rw=0.00035,
    channels=("ax", "az", "gy"),
)
#: The listing's fixed biases [m/s², m/s², rad/s].
ADVANCED_BIASES = {"ax": 0.12, "az": -0.08, "gy": 0.004}


def seed_cohort_grid() -> list[tuple[int, float, float]]:
    """rowing_advanced_models.py's cohort: (k, recovery blend, α) for 6 blends (0…1) × 6 α
    values (1.2…3.4 rad⁻²), athlete k = 1…36 (blend-major, as the listing's loops)."""
    blends, alphas = np.linspace(0.0, 1.0, 6), np.linspace(1.2, 3.4, 6)
    return [(6 * i + j + 1, b, a) for i, b in enumerate(blends) for j, a in enumerate(alphas)]


def seed_cohort_session(
    k: int, blend: float, alpha: float, seconds: float = 50.0, *, mock_real: bool = True
) -> tuple[dict[str, np.ndarray], dict]:
    """Athlete ``k`` of the seed cohort (:func:`seed_cohort_grid`): ``seconds`` [s] of hull IMU
    from rest and the athlete's truth row.

    The seed preset with run_all.py's thrust and a blend recovery; stroke rate N(30, 1) spm and
    F_peak × (1 + N(0, 0.05)) drawn from numpy seed ``1000 + k``. ``mock_real``: with
    :data:`ADVANCED_MOCK_REAL` (PRNG key ``2000 + k``) and :data:`ADVANCED_BIASES`; otherwise
    the simulator's clean stream of the same motion.
    """
    import jax

    rng = np.random.default_rng(1000 + k)
    rate = 30.0 + rng.normal(0.0, 1.0)
    scale = 1.0 + 0.05 * rng.normal()
    p = preset(
        "seed",
        F_peak=3200.0 * scale,
        beta_a=2.6,
        beta_b=3.2,
        recovery_shape="blend",
        recovery_blend=float(blend),
        alpha=float(alpha),
        stroke_rate_spm=rate,
    )
    corruption = ADVANCED_MOCK_REAL if mock_real else None
    imu = synthetic_session(jax.random.key(2000 + k), p, seconds, corruption)
    if mock_real:
        for ch, bias in ADVANCED_BIASES.items():
            imu[ch] = imu[ch] + bias
    truth = {
        "athlete_id": f"A{k:02d}",
        "recovery_blend": float(blend),
        "alpha": float(alpha),
        "stroke_rate_spm": rate,
        "thrust_scale": scale,
    }
    return imu, truth


def seed_cohort(
    seconds: float = 50.0, *, mock_real: bool = True, skip_start: float = 10.0
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The seed's 36-athlete cohort analysed: (features table, truth table).

    Each athlete's :func:`seed_cohort_session`, written as an IMU CSV and read by
    :func:`rowbayes.pipeline.analyze_file`; strokes starting before ``skip_start`` [s] are
    dropped. With the defaults this is the shipped ``data/seed_cohort_features.csv``;
    ``mock_real=False`` gives the same athletes' clean synthetic IMU through the same pipeline.
    """
    from ..pipeline import analyze_file

    rows, frames = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k, b, a in seed_cohort_grid():
            imu, truth = seed_cohort_session(k, b, a, seconds, mock_real=mock_real)
            path = Path(tmp) / f"{truth['athlete_id']}_session.csv"
            pd.DataFrame(imu).to_csv(path, index=False)
            df, _ = analyze_file(path)
            frames.append(df[df.t_start >= skip_start])
            rows.append(truth)
    return pd.concat(frames, ignore_index=True), pd.DataFrame(rows)
