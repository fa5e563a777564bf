"""Resampling, sample-quality masks, robust clipping, zero-phase filters and static gyro bias."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.signal import butter, sosfiltfilt

__all__ = [
    "block_mean",
    "resample_uniform",
    "gap_mask",
    "saturation_mask",
    "clip_outliers",
    "zero_phase_lowpass",
    "zero_phase_highpass",
    "zero_phase_bandpass",
    "StaticBias",
    "static_bias",
]

_MAD_TO_SD = 1.482602218505602  # 1 / Φ⁻¹(3/4): MAD of a normal sample -> its standard deviation


def block_mean(x: np.ndarray, q: int) -> np.ndarray:
    """Means of consecutive blocks of ``q`` samples along axis 0 (a remainder is dropped).

    A boxcar low-pass and decimation in one step: its nulls fall on multiples of the new sample
    rate, so what it aliases onto low frequencies is small. Used where only slow content is
    needed (calibration, orientation drift, rate estimation), to keep those stages cheap.
    """
    x = np.asarray(x, dtype=float)
    if q <= 1:
        return x
    m = x.shape[0] // q
    return x[: m * q].reshape((m, q) + x.shape[1:]).mean(axis=1)


def _clean_time(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sort by time, drop repeated timestamps and rows with a non-finite value."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if x.shape[0] != t.shape[0]:
        raise ValueError(f"t has {t.shape[0]} samples but x has {x.shape[0]}")
    ok = np.isfinite(t) & np.all(np.isfinite(x.reshape(x.shape[0], -1)), axis=1)
    t, x = t[ok], x[ok]
    if np.any(np.diff(t) <= 0):
        # Loggers occasionally write out-of-order or duplicated rows; keep the first of each time.
        order = np.argsort(t, kind="stable")
        t, x = t[order], x[order]
        first = np.concatenate([[True], np.diff(t) > 0])
        t, x = t[first], x[first]
    return t, x


def resample_uniform(t, x, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation onto a uniform time grid.

    Parameters
    ----------
    t : array (n,)
        Sample times [s]; need not be sorted or unique (repeats keep their first row) and
        non-finite rows are dropped.
    x : array (n,) or (n, c)
        Samples, one row per time.
    fs : float
        Output sample rate [Hz].

    Returns
    -------
    t_u : array (m,)
        ``t[0] + k / fs`` for k = 0 .. floor((t[-1] - t[0]) fs) [s].
    x_u : array (m,) or (m, c)
        ``x`` linearly interpolated at ``t_u``.

    Examples
    --------
    >>> t_u, x_u = resample_uniform([0.0, 0.3, 1.0], [0.0, 3.0, 10.0], fs=4.0)
    >>> t_u.tolist(), x_u.tolist()
    ([0.0, 0.25, 0.5, 0.75, 1.0], [0.0, 2.5, 5.0, 7.5, 10.0])
    """
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs={fs!r} Hz must be positive")
    t, x = _clean_time(t, x)
    if t.size < 2:
        raise ValueError("need at least two finite, distinct samples to resample")
    # The small tolerance keeps the last sample when (t[-1] - t[0]) fs is an integer up to rounding.
    n = int(np.floor((t[-1] - t[0]) * fs + 1e-9)) + 1
    t_u = t[0] + np.arange(n) / fs
    if x.ndim == 1:
        return t_u, np.interp(t_u, t, x)
    flat = x.reshape(x.shape[0], -1)
    out = np.column_stack([np.interp(t_u, t, flat[:, j]) for j in range(flat.shape[1])])
    return t_u, out.reshape((n,) + x.shape[1:])


def gap_mask(t, t_u, max_gap: float) -> np.ndarray:
    """Which uniform samples were interpolated across a gap in the original stream.

    Parameters
    ----------
    t : array (n,)
        Original (finite) sample times [s].
    t_u : array (m,)
        Uniform times, e.g. from :func:`resample_uniform` [s].
    max_gap : float
        Largest spacing of original samples that still counts as continuous [s].

    Returns
    -------
    bool array (m,)
        True where ``t_u`` lies strictly inside an original interval longer than ``max_gap``.
    """
    t = np.unique(np.asarray(t, dtype=float)[np.isfinite(t)])
    t_u = np.asarray(t_u, dtype=float)
    j = np.clip(np.searchsorted(t, t_u, side="right"), 1, t.size - 1)
    # A uniform sample on (or within rounding of) an original one is measured, not bridged.
    eps = 1e-6 * max_gap
    return ((t[j] - t[j - 1]) > max_gap) & (t_u - t[j - 1] > eps) & (t[j] - t_u > eps)


def saturation_mask(x, limit: float | None = None, min_run: int = 3) -> np.ndarray:
    """Samples at a sensor's range limit.

    Parameters
    ----------
    x : array (n,) or (n, c)
        Raw sensor samples (before any rotation or filtering).
    limit : float, optional
        Known full-scale range; samples with ``|x| >= limit`` are saturated. Without it, runs of
        at least ``min_run`` consecutive samples exactly at a channel's maximum or minimum are
        taken as saturated (a clipped sensor repeats its extreme value; real signals do not).
    min_run : int
        Shortest run at the extreme that counts as saturation when ``limit`` is None.

    Returns
    -------
    bool array (n,)
        True where any channel is saturated.
    """
    x = np.asarray(x, dtype=float)
    x2 = x.reshape(x.shape[0], -1)
    if limit is not None:
        return np.any(np.abs(x2) >= limit * (1.0 - 1e-9), axis=1)
    n = x2.shape[0]
    marks = np.zeros(n + 1, dtype=np.int64)
    for col in x2.T:  # a handful of channels; each pass touches only the extreme samples
        hi, lo = np.nanmax(col), np.nanmin(col)
        if not hi > lo:
            continue  # a constant channel (e.g. an axis the logger does not fill) is not clipped
        for idx in (np.flatnonzero(col == hi), np.flatnonzero(col == lo)):
            # Runs of consecutive indices; mark the long ones (+1 at start, -1 after the end).
            breaks = np.flatnonzero(np.diff(idx) != 1)
            starts = np.concatenate([[0], breaks + 1])
            stops = np.concatenate([breaks + 1, [idx.size]])
            long = (stops - starts) >= min_run
            np.add.at(marks, idx[starts[long]], 1)
            np.add.at(marks, idx[stops[long] - 1] + 1, -1)
    return np.cumsum(marks[:-1]) > 0


def clip_outliers(x, k: float = 8.0, max_stat_samples: int = 65536) -> np.ndarray:
    """Clip each channel to median ± k robust standard deviations (MAD-based).

    Parameters
    ----------
    x : array (n,) or (n, c)
    k : float
        Half-width of the kept band in robust standard deviations (1.4826 MAD).
    max_stat_samples : int
        The median and MAD are taken from at most this many evenly spaced samples (all of them
        for shorter series): their sampling error is then < 1 %, far below what ``k`` means.

    Returns
    -------
    array like ``x``
        A copy with values outside the band set to its edge; a channel whose MAD is zero is
        returned unchanged (clipping it would flatten it).

    Examples
    --------
    >>> np.round(clip_outliers([1.0, 2.0, 3.0, 2.0, 1e6], k=3.0), 3).tolist()
    [1.0, 2.0, 3.0, 2.0, 6.448]
    """
    if not k > 0:
        raise ValueError(f"k={k!r} must be positive")
    x = np.asarray(x, dtype=float)
    sub = x[:: max(1, -(-x.shape[0] // max_stat_samples))]
    med = np.median(sub, axis=0)
    sd = _MAD_TO_SD * np.median(np.abs(sub - med), axis=0)
    half = np.where(sd > 0, k * sd, np.inf)
    return np.clip(x, med - half, med + half)


def _sos(fs: float, cutoff, btype: str, order: int) -> np.ndarray:
    edges = np.atleast_1d(np.asarray(cutoff, dtype=float))
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs={fs!r} Hz must be positive")
    if np.any(edges <= 0) or np.any(edges >= fs / 2) or np.any(np.diff(edges) <= 0):
        raise ValueError(f"cutoff {cutoff!r} Hz must be increasing and in (0, fs/2 = {fs / 2:g})")
    return butter(order, cutoff, btype=btype, fs=fs, output="sos")


def _filtfilt(sos: np.ndarray, x, fs: float, f_low: float, axis: int, padtype: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    n = x.shape[axis]
    # Pad by ~3 time constants of the lowest corner so the edge transient is mostly in the pad.
    padlen = int(min(n - 1, max(3 * (2 * len(sos) + 1), 3.0 * fs / f_low)))
    return sosfiltfilt(sos, x, axis=axis, padtype=padtype, padlen=padlen)


def zero_phase_lowpass(
    x, fs: float, cutoff_hz: float, order: int = 4, axis: int = 0, padtype: str = "odd"
) -> np.ndarray:
    """Forward-backward Butterworth low-pass (no phase shift; magnitude ``|H|²``).

    Parameters
    ----------
    x : array
    fs : float
        Sample rate [Hz].
    cutoff_hz : float
        -3 dB point of each pass (-6 dB of the combined filter) [Hz].
    order : int
        Butterworth order of each pass.
    axis : int
        Time axis.
    padtype : ``"odd"``, ``"even"`` or ``"constant"``
        Extension at the ends (``scipy.signal.sosfiltfilt``), ~3 time constants long: odd
        continues trends, even suits oscillations about a level.
    """
    return _filtfilt(_sos(fs, cutoff_hz, "lowpass", order), x, fs, cutoff_hz, axis, padtype)


def zero_phase_highpass(
    x, fs: float, cutoff_hz: float, order: int = 4, axis: int = 0, padtype: str = "odd"
) -> np.ndarray:
    """Forward-backward Butterworth high-pass; see :func:`zero_phase_lowpass`.

    With the same ``cutoff_hz`` and ``order``, the low- and high-pass magnitudes add up to one
    (``1/(1+r²ⁿ) + r²ⁿ/(1+r²ⁿ)``, r = f/f_c): a complementary pair.
    """
    return _filtfilt(_sos(fs, cutoff_hz, "highpass", order), x, fs, cutoff_hz, axis, padtype)


def zero_phase_bandpass(
    x,
    fs: float,
    low_hz: float,
    high_hz: float,
    order: int = 2,
    axis: int = 0,
    padtype: str = "odd",
) -> np.ndarray:
    """Forward-backward Butterworth band-pass between ``low_hz`` and ``high_hz`` [Hz]."""
    sos = _sos(fs, (low_hz, high_hz), "bandpass", order)
    return _filtfilt(sos, x, fs, low_hz, axis, padtype)


def as_imu_arrays(t, acc, gyro) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``t`` (n,), ``acc`` and ``gyro`` (n, 3) as float arrays, or a ValueError naming shapes."""
    t = np.asarray(t, dtype=float)
    acc = np.asarray(acc, dtype=float)
    gyro = np.asarray(gyro, dtype=float)
    n = t.size
    if acc.shape != (n, 3) or gyro.shape != (n, 3):
        raise ValueError(f"acc and gyro must have shape ({n}, 3), got {acc.shape}, {gyro.shape}")
    return t, acc, gyro


@dataclass(frozen=True)
class StaticBias:
    """Result of :func:`static_bias`.

    Attributes
    ----------
    found : bool
        Whether any still segment at least ``min_duration`` long was found.
    gyro_bias : array (3,)
        Mean gyroscope reading over the still samples [rad/s]; zeros if none was found.
    acc_mean : array (3,)
        Mean accelerometer reading over the still samples (the gravity reaction at rest)
        [m/s²]; NaN if none was found.
    still : bool array (n,)
        The samples used.
    """

    found: bool
    gyro_bias: np.ndarray
    acc_mean: np.ndarray
    still: np.ndarray


def _moving_sd(x: np.ndarray, size: int) -> np.ndarray:
    """Moving standard deviation of the vector samples x (n, 3): sqrt of the summed variances."""
    m = uniform_filter1d(x, size, axis=0, mode="nearest")
    m2 = uniform_filter1d(x * x, size, axis=0, mode="nearest")
    return np.sqrt(np.maximum(m2 - m * m, 0.0).sum(axis=1))


def static_bias(
    t,
    acc,
    gyro,
    *,
    window: float = 1.0,
    min_duration: float = 2.0,
    acc_tol: float = 0.3,
    gyro_tol: float = 0.05,
    lowpass_hz: float = 2.0,
) -> StaticBias:
    """Gyroscope bias from the segments where the sensor is still.

    A sample is still when the moving standard deviations of the acceleration and angular-rate
    vectors (block means at ~4 × ``lowpass_hz``) over ``window`` are below ``acc_tol`` and
    ``gyro_tol``; runs of still samples shorter than ``min_duration`` are ignored (a pause inside
    the stroke cycle is not rest). The low-pass keeps the stroke cycle (≤ 0.75 Hz) and removes
    most sensor noise, so the thresholds need not depend on the sensor. The boat may rock gently
    at rest: rocking averages out of the mean, a constant bias does not.

    Parameters
    ----------
    t : array (n,)
        Uniform sample times [s].
    acc : array (n, 3)
        Accelerometer [m/s²].
    gyro : array (n, 3)
        Gyroscope [rad/s].
    window : float
        Moving-window length [s].
    min_duration : float
        Shortest still segment used [s].
    acc_tol : float
        Threshold on the moving s.d. of the acceleration vector [m/s²]; rowing gives 2–4 m/s².
    gyro_tol : float
        Threshold on the moving s.d. of the angular-rate vector [rad/s].
    lowpass_hz : float
        Bandwidth kept before the moving s.d. [Hz].

    Returns
    -------
    StaticBias
    """
    t, acc, gyro = as_imu_arrays(t, acc, gyro)
    n = t.size
    fs = 1.0 / float(np.median(np.diff(t)))
    # Block means at ~4 × lowpass_hz stand in for the low-pass (and make this stage cheap).
    q = max(1, int(fs / (4.0 * lowpass_hz)))
    smooth = block_mean(np.column_stack([acc, gyro]), q)
    size = max(3, int(round(window * fs / q)))
    quiet_b = (_moving_sd(smooth[:, :3], size) < acc_tol) & (
        _moving_sd(smooth[:, 3:], size) < gyro_tol
    )
    quiet = np.zeros(n, dtype=bool)
    quiet[: quiet_b.size * q] = np.repeat(quiet_b, q)
    # Runs of the quiet mask, vectorised from the edges of its 0/1 sequence.
    edges = np.flatnonzero(np.diff(np.concatenate([[0], quiet.astype(np.int8), [0]])))
    starts, stops = edges[::2], edges[1::2]
    keep = (stops - starts) >= min_duration * fs
    marks = np.zeros(n + 1, dtype=np.int64)
    np.add.at(marks, starts[keep], 1)
    np.add.at(marks, stops[keep], -1)
    still = np.cumsum(marks[:-1]) > 0
    if not still.any():
        return StaticBias(False, np.zeros(3), np.full(3, np.nan), still)
    return StaticBias(True, gyro[still].mean(axis=0), acc[still].mean(axis=0), still)
