"""Resampling, sample-quality masks, robust clipping, zero-phase filters and static gyro bias."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.signal import butter, sosfiltfilt

__all__ = [
    "block_mean",
    "runs",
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


def block_mean(x, q: int, axis: int = 0) -> np.ndarray:
    """Means of consecutive blocks of ``q`` samples along ``axis`` (a remainder is dropped).

    A boxcar low-pass and decimation in one step: its nulls fall on multiples of the new sample
    rate, so what it aliases onto low frequencies is small. Used where only slow content is
    needed (calibration, orientation drift, rate estimation), to keep those stages cheap.
    With ``axis=-1`` on channels stored as rows the blocks are contiguous and nothing is copied.
    """
    x = np.asarray(x, dtype=float)
    if q <= 1:
        return x
    x = np.moveaxis(x, axis, -1)
    m = x.shape[-1] // q
    # einsum sums the short block axis in one pass over the data
    out = np.einsum("...mq->...m", x[..., : m * q].reshape(x.shape[:-1] + (m, q))) / q
    return np.moveaxis(out, -1, axis)


def runs(mask) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (exclusive) indices of the runs of True in a 1-D boolean array.

    Examples
    --------
    >>> [a.tolist() for a in runs([True, True, False, True])]
    [[0, 3], [2, 4]]
    """
    edges = np.diff(np.concatenate(([0], np.asarray(mask, dtype=bool).view(np.int8), [0])))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def _upsample_centres(c: np.ndarray, q: int, n: int, slope=None) -> np.ndarray:
    """Linear interpolation from block centres back to every sample, along the last axis.

    ``c[..., k]`` belongs to the centre ``(k + 1/2) q - 1/2`` of block k (:func:`block_mean`);
    the result at sample i in 0..n-1 is ``np.interp(i, centres, c)`` (constant beyond the first
    and last centre), computed with repeats instead of a search per sample. With ``slope``
    (per sample, one per row) the ends continue along that slope instead of staying constant,
    so that a linear trend added to ``c`` comes back exactly.
    """
    out = _upsample_hold(c, q, n)
    if slope is not None and n:
        m = c.shape[-1]
        o = 0.5 * (q - 1) if q > 1 else 0.0
        first = int(np.floor(o)) + 1 if q > 1 else 1
        stop = min(n, first + (m - 1) * max(q, 1)) if q > 1 else min(n, m)
        s = np.asarray(slope, dtype=float)[..., None]
        i = np.arange(n, dtype=float)
        out[..., :first] += s * (i[:first] - o)
        out[..., stop:] += s * (i[stop:] - (o + (m - 1) * max(q, 1)))
    return out


def _upsample_hold(c: np.ndarray, q: int, n: int) -> np.ndarray:
    """:func:`_upsample_centres` with constant ends."""
    m = c.shape[-1]
    lead = c.shape[:-1]
    out = np.empty(lead + (n,))
    if m == 1 or q <= 1:
        if q <= 1 and m > 1:
            # Centres are the samples themselves.
            out[..., :m] = c
            out[..., m:] = c[..., -1:]
            return out
        out[...] = c[..., :1]
        return out
    o = 0.5 * (q - 1)  # first centre
    first = int(np.floor(o)) + 1  # first sample after it
    stop = min(n, first + (m - 1) * q)
    k = stop - first
    # Between centres j and j + 1 the weight of the right one runs through the same q values;
    # repeat/tile keep every pass long and contiguous (a (m, q) broadcast would loop over q).
    w = np.tile((np.arange(q) + first - o) / q, m - 1)[:k]
    body = out[..., first:stop]
    np.multiply(np.repeat(np.diff(c, axis=-1), q, axis=-1)[..., :k], w, out=body)
    body += np.repeat(c[..., :-1], q, axis=-1)[..., :k]
    out[..., :first] = c[..., :1]
    out[..., stop:] = c[..., -1:]
    return out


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
        ``x`` linearly interpolated at ``t_u``. Where ``t`` is already that grid, to within
        1e-6 of a step at every sample, ``x`` itself (interpolating would change it by less
        than 1e-6 of a sample-to-sample difference).

    Examples
    --------
    >>> t_u, x_u = resample_uniform([0.0, 0.3, 1.0], [0.0, 3.0, 10.0], fs=4.0)
    >>> t_u.tolist(), x_u.tolist()
    ([0.0, 0.25, 0.5, 0.75, 1.0], [0.0, 2.5, 5.0, 7.5, 10.0])
    """
    x = np.asarray(x, dtype=float)
    t = np.asarray(t, dtype=float)
    if x.shape[0] != t.shape[0]:
        raise ValueError(f"t has {t.shape[0]} samples but x has {x.shape[0]}")
    rows = x.reshape(x.shape[0], -1).T
    r = _resample_rows(t, rows, fs)
    out = r.x.T.reshape((r.t.size,) + x.shape[1:])
    return r.t, out.copy() if r.x is rows else out  # never a view of the caller's array


@dataclass(frozen=True)
class _Resampled:
    """Result of :func:`_resample_rows`."""

    t: np.ndarray  # (m,) uniform times [s]
    x: np.ndarray  # (c, m) channels as rows on t (may be the input itself: do not modify)
    gap: np.ndarray  # (m,) inside a raw interval longer than max_gap (see gap_mask)
    flag: np.ndarray | None  # (m,) next to a flagged raw sample, if a flag was given
    max_step: float  # longest raw sample spacing [s]


def _resample_rows(t, x, fs: float, max_gap: float = np.inf, flag=None) -> _Resampled:
    """:func:`resample_uniform` of the rows of ``x`` (c, n), with :func:`gap_mask` and a
    raw-sample flag carried to the grid (True where either neighbour is flagged, as for a
    0/1 channel interpolated and tested > 0). One search for all channels, none at all when
    the raw samples already lie on the grid."""
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs={fs!r} Hz must be positive")
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    flag = None if flag is None else np.asarray(flag, dtype=bool)
    dt = np.diff(t)
    if not (t.size >= 2 and dt.min() > 0 and np.isfinite(t[-1] - t[0] + x.sum())):
        # Not sorted, repeats or non-finite rows: the general cleaning (a copy).
        stacked = x.T if flag is None else np.column_stack([x.T, flag])
        t, stacked = _clean_time(t, stacked)
        x = np.ascontiguousarray(stacked[:, : x.shape[0]].T)
        flag = None if flag is None else stacked[:, -1] > 0
        if t.size < 2:
            raise ValueError("need at least two finite, distinct samples to resample")
        dt = np.diff(t)
    # The small tolerance keeps the last sample when (t[-1] - t[0]) fs is an integer up to rounding.
    m = int(np.floor((t[-1] - t[0]) * fs + 1e-9)) + 1
    t_u = t[0] + np.arange(m) / fs
    max_step = float(dt.max())
    if m == t.size and float(np.max(np.abs(t - t_u))) * fs <= 1e-6:
        gap = np.zeros(m, dtype=bool) if max_step <= max_gap else gap_mask(t, t_u, max_gap)
        return _Resampled(t_u, x, gap, flag, max_step)
    j = np.clip(np.searchsorted(t, t_u, side="right") - 1, 0, t.size - 2)
    left, right = t[j], t[j + 1]
    frac = (t_u - left) / (right - left)
    x0 = x[:, j]
    x_u = x0 + frac * (x[:, j + 1] - x0)
    gap = np.zeros(m, dtype=bool) if max_step <= max_gap else _bridged(left, right, t_u, max_gap)
    if flag is not None:
        flag = (flag[j] & (frac < 1.0)) | (flag[j + 1] & (frac > 0.0))
    return _Resampled(t_u, x_u, gap, flag, max_step)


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
    return _bridged(t[j - 1], t[j], t_u, max_gap)


def _bridged(left, right, t_u, max_gap: float) -> np.ndarray:
    """Whether ``t_u`` lies strictly inside its raw interval [left, right] longer than
    ``max_gap``; a uniform sample on (or within rounding of) a raw one is measured."""
    eps = 1e-6 * max_gap
    return ((right - left) > max_gap) & (t_u - left > eps) & (right - t_u > eps)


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
    sat = np.zeros(x2.shape[0], dtype=bool)
    for col in x2.T:  # a handful of channels; the extremes usually occur once
        hi, lo = np.nanmax(col), np.nanmin(col)
        if not hi > lo:
            continue  # a constant channel (e.g. an axis the logger does not fill) is not clipped
        for at_extreme in (col == hi, col == lo):
            if np.count_nonzero(at_extreme) < min_run:
                continue
            starts, stops = runs(at_extreme)
            for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
                if b - a >= min_run:
                    sat[a:b] = True
    return sat


def clip_outliers(
    x, k: float = 8.0, max_stat_samples: int = 65536, *, out=None, return_counts: bool = False
):
    """Clip each channel to median ± k robust standard deviations (MAD-based).

    Parameters
    ----------
    x : array (n,) or (n, c)
    k : float
        Half-width of the kept band in robust standard deviations (1.4826 MAD).
    max_stat_samples : int
        The median and MAD are taken from at most this many evenly spaced samples (all of them
        for shorter series): their sampling error is then < 1 %, far below what ``k`` means.
    out : array like ``x``, optional
        Where to write the result; may be ``x`` itself (clipping in place).
    return_counts : bool
        Also return how many values of each channel were clipped.

    Returns
    -------
    array like ``x``
        A copy (or ``out``) with values outside the band set to its edge; a channel whose MAD
        is zero is returned unchanged (clipping it would flatten it).
    counts : int array (c,)
        Only with ``return_counts``.

    Examples
    --------
    >>> np.round(clip_outliers([1.0, 2.0, 3.0, 2.0, 1e6], k=3.0), 3).tolist()
    [1.0, 2.0, 3.0, 2.0, 6.448]
    """
    if not k > 0:
        raise ValueError(f"k={k!r} must be positive")
    x = np.asarray(x, dtype=float)
    if out is None:
        out = x.copy()
    elif out is not x:
        out[...] = x
    # Channels as rows: contiguous passes when x is itself a transposed (c, n) array.
    rows, out_rows = x.reshape(x.shape[0], -1).T, out.reshape(x.shape[0], -1).T
    sub = rows[:, :: max(1, -(-rows.shape[1] // max_stat_samples))]
    med = np.median(sub, axis=1, keepdims=True)
    sd = _MAD_TO_SD * np.median(np.abs(sub - med), axis=1, keepdims=True)
    half = np.where(sd > 0, k * sd, np.inf)
    lo, hi = (med - half)[:, 0], (med + half)[:, 0]
    # Spikes are rare: channels whose extremes are inside the band need neither count nor clip.
    counts = np.zeros(rows.shape[0], dtype=np.int64)
    inside = (rows.min(axis=1) >= lo) & (rows.max(axis=1) <= hi)
    for i in np.flatnonzero(~inside).tolist():
        counts[i] = np.count_nonzero(rows[i] < lo[i]) + np.count_nonzero(rows[i] > hi[i])
        np.clip(rows[i], lo[i], hi[i], out=out_rows[i])
    return (out, counts) if return_counts else out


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


def as_acc_gyro(acc, gyro, gyro_bias=None, n: int | None = None):
    """``acc`` and ``gyro`` as (n, 3) float arrays, ``gyro_bias`` (3,) [rad/s] subtracted from
    the gyro if given; a ValueError naming the shapes otherwise. No copies of float input."""
    acc = np.asarray(acc, dtype=float)
    gyro = np.asarray(gyro, dtype=float)
    if n is None:
        n = acc.shape[0] if acc.ndim else -1
    if acc.shape != (n, 3) or gyro.shape != (n, 3):
        raise ValueError(f"acc and gyro must have shape ({n}, 3), got {acc.shape}, {gyro.shape}")
    if gyro_bias is not None:
        gyro = gyro - np.asarray(gyro_bias, dtype=float)
    return acc, gyro


def as_imu_arrays(t, acc, gyro, gyro_bias=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``t`` (n,) and :func:`as_acc_gyro` of ``acc`` and ``gyro`` with n samples."""
    t = np.asarray(t, dtype=float)
    return (t, *as_acc_gyro(acc, gyro, gyro_bias, n=t.size))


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
    """Moving standard deviation of the vector samples x (3, n), channels as rows: sqrt of the
    summed variances."""
    m = uniform_filter1d(x, size, axis=1, mode="nearest")
    m2 = uniform_filter1d(x * x, size, axis=1, mode="nearest")
    return np.sqrt(np.maximum(m2 - m * m, 0.0).sum(axis=0))


def static_bias(
    t,
    acc,
    gyro,
    *,
    fs: float | None = None,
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
    fs : float, optional
        Sample rate [Hz]; default the reciprocal of the median step of ``t``.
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
    if fs is None:
        fs = 1.0 / float(np.median(np.diff(t)))
    acc_rows, gyro_rows = acc.T, gyro.T  # contiguous when the caller holds channels as rows
    n = t.size
    # Block means at ~4 × lowpass_hz stand in for the low-pass (and make this stage cheap).
    q = max(1, int(fs / (4.0 * lowpass_hz)))
    size = max(3, int(round(window * fs / q)))
    quiet = (_moving_sd(block_mean(acc_rows, q, axis=-1), size) < acc_tol) & (
        _moving_sd(block_mean(gyro_rows, q, axis=-1), size) < gyro_tol
    )
    # A run of b quiet blocks is q·b samples (the remainder after the last whole block is
    # never quiet).
    starts, stops = runs(quiet)
    keep = q * (stops - starts) >= min_duration * fs
    still = np.zeros(n, dtype=bool)
    for a, b in zip(starts[keep].tolist(), stops[keep].tolist(), strict=True):
        still[a * q : b * q] = True
    if not keep.any():
        return StaticBias(False, np.zeros(3), np.full(3, np.nan), still)
    return StaticBias(
        True, gyro_rows[:, still].mean(axis=1), acc_rows[:, still].mean(axis=1), still
    )
