"""Stroke segmentation of hull surge acceleration: catches, finishes, and the StrokeSet.

Event definitions (both are events of the hull's surge acceleration, so that measured and
simulated strokes are cut the same way):

- **Catch** (stroke start, phase 0): the corner of the catch dip where the drive's rise begins
  — the break of a two-piece fit (a parabola for the bottom of the dip, a line for the start of
  the rise, a jump allowed between them) to the stroke-averaged acceleration. At the end of the
  recovery the crew's sternward slide is stopped and the blade enters, which gives the deepest
  deceleration of the cycle; the propulsive rise follows. On the water the dip is a sharp V
  and the break is its vertex (its minimum); in the simulator the slide acceleration jumps at
  t = k·T, so the acceleration has a step there and the break is the step — for the ``seed``
  preset the minimum is at the step, for ``8+`` the minimum is ≈ 13 ms earlier on a flat
  bottom and would be ill-defined in noise, which is why the break and not the minimum is
  used. Each stroke is timed by least-squares alignment of its catch region to a template
  (precision near the Cramér–Rao bound, a few ms); the break is found once on the template.
  A zero crossing would sit 0.2–0.3 s later, at a point that moves with the force profile.
- **Finish** (end of the drive): the largest jump of the surge acceleration in the middle of
  the stroke, between two one-sided line fits. When the blade leaves the water the propulsive
  force stops and the slide reverses, so the acceleration changes abruptly; in the simulator
  the thrust ends and the slide acceleration jumps there. Zero crossings or pitch-rate extrema
  do not mark it (in the simulator the acceleration stays positive well into the recovery).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.fft import irfft, next_fast_len, rfft
from scipy.ndimage import correlate1d, median_filter, uniform_filter1d
from scipy.signal import find_peaks

from ..signal import block_mean, runs, zero_phase_bandpass, zero_phase_lowpass
from ._means import stroke_means
from ._strokeset import QUALITY_FLAGS, StrokeSet, phase_grid

__all__ = ["detect_catches", "detect_finishes", "finish_step", "segment"]

_SAMPLES_PER_CYCLE = 64  # resolution of the rate-warped time axis used to find catch candidates


def _check_rate_range(rate_range) -> tuple[float, float]:
    lo, hi = (float(r) for r in rate_range)
    if not 0 < lo < hi:
        raise ValueError(f"rate_range={rate_range!r} spm must be increasing and positive")
    return lo, hi


def _vertex_offset(y0, y1, y2, *, maximum: bool = False) -> np.ndarray:
    """Offset in [-1/2, 1/2] of the vertex of the parabola through (-1, y0), (0, y1), (1, y2)
    from the middle point: its minimum (or ``maximum``); 0 where the points do not bend so."""
    curv = y0 - 2 * y1 + y2
    bends = curv < 0 if maximum else curv > 0
    delta = np.where(bends, 0.5 * (y0 - y2) / np.where(bends, curv, 1.0), 0.0)
    return np.clip(delta, -0.5, 0.5)


def _local_period(x: np.ndarray, fs: float, rate_range, window_s: float, hop_s: float):
    """Stroke period and periodicity per sample, from windowed autocorrelation.

    Returns the period [s] and a periodicity score in [0, 1] (the unbiased normalised
    autocorrelation at that period; ~1 for steady rowing, ~0 for noise), both interpolated from
    the window centres to every sample.
    """
    n = x.size
    lo, hi = rate_range
    lag_lo, lag_hi = int(np.floor(0.9 * fs * 60.0 / hi)), int(np.ceil(1.1 * fs * 60.0 / lo))
    W = min(n, int(round(window_s * fs)))
    if W <= lag_hi + 2:
        return np.full(n, np.nan), np.zeros(n)
    H = max(1, int(round(hop_s * fs)))
    starts = np.arange(0, n - W + 1, H)
    if starts[-1] != n - W:
        starts = np.append(starts, n - W)
    frames = sliding_window_view(x, W)[starts]
    frames = frames - frames.mean(axis=1, keepdims=True)
    # Zero padding to W + the longest lag needed is enough for a linear autocorrelation there.
    nfft = next_fast_len(W + lag_hi + 2)
    acf = irfft(np.abs(rfft(frames, nfft, axis=1)) ** 2, nfft, axis=1)[:, : lag_hi + 2]
    acf = acf / np.maximum(acf[:, :1], 1e-300)
    seg = acf[:, lag_lo : lag_hi + 1]
    k = np.argmax(seg, axis=1) + lag_lo
    rows = np.arange(k.size)
    y0, y1, y2 = acf[rows, k - 1], acf[rows, k], acf[rows, np.minimum(k + 1, lag_hi + 1)]
    # A maximum at the edge of the lag range is not a period (rate outside the range).
    interior = (k > lag_lo) & (k < lag_hi) & (y1 >= y0) & (y1 >= y2)
    lag = k + _vertex_offset(y0, y1, y2, maximum=True)
    score = np.where(interior, y1 / (1.0 - lag / W), 0.0)
    centres = starts + 0.5 * (W - 1)
    idx = np.arange(n)
    good = score > 0
    if not good.any():
        return np.full(n, np.nan), np.zeros(n)
    period = np.interp(idx, centres[good], lag[good] / fs)
    return period, np.clip(np.interp(idx, centres, score), 0.0, 1.0)


def _refine_minima(lp: np.ndarray, i_c: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Index of the minimum of ``lp`` within ±half[k] samples of i_c[k], with a parabolic
    sub-sample offset; returns fractional indices."""
    n = lp.size
    h = int(np.max(half)) if half.size else 0
    offs = np.arange(-h, h + 1)
    idx = np.clip(i_c[:, None] + offs, 0, n - 1)
    w = np.where(np.abs(offs)[None, :] <= half[:, None], lp[idx], np.inf)
    i = idx[np.arange(i_c.size), np.argmin(w, axis=1)]
    i = np.clip(i, 1, n - 2)
    return i + _vertex_offset(lp[i - 1], lp[i], lp[i + 1])


def detect_catches(
    t,
    surge_acc,
    fs: float,
    rate_range: tuple[float, float] = (16.0, 44.0),
    *,
    lowpass_hz: float = 8.0,
    min_periodicity: float = 0.3,
    min_prominence: float = 1.0,
    window_s: float | None = None,
) -> np.ndarray:
    """Catch times (drive onsets) of a rowing session from hull surge acceleration.

    Coarse stages run on 25 Hz block means:

    1. Band-pass (0.5 × lowest to 4 × highest stroke frequency) to remove drift and noise.
    2. Local stroke period from the autocorrelation peak in sliding windows (6 longest periods
       long, hop a quarter of that), with a periodicity score; stretches scoring below
       ``min_periodicity`` are not rowing.
    3. Warp time to stroke cycles with the local rate, so that one refractory period (0.6
       cycle) and one adaptive threshold (``min_prominence`` × the local RMS over 4 cycles)
       hold through rate changes; the candidates are the prominent minima there, moved to the
       minimum of the ``lowpass_hz`` low-passed signal within ±0.2 period.

    Then at the full rate:

    4. Align each stroke's catch region (−0.25 to +0.5 of the median period) to the mean of
       its ±100 neighbours by least squares (sub-sample, parabolic), and find the catch on the
       mean of the ±25 neighbours' aligned windows (module docstring). Both means stop at a
       step change of the rate; the catch where the rate steps is timed on its own window.

    Parameters
    ----------
    t : array (n,)
        Uniform sample times [s].
    surge_acc : array (n,)
        Hull surge acceleration, forward positive [m/s²], at its full bandwidth (a low-pass
        below ~25 Hz rounds the catch and moves it by 5–30 ms).
    fs : float
        Sample rate [Hz].
    rate_range : (float, float)
        Plausible stroke rates [strokes/min].
    lowpass_hz : float
        Low-pass used for the rough minima of stage 3 [Hz].
    min_periodicity : float
        Periodicity score below which a stretch is not taken as rowing [-].
    min_prominence : float
        Prominence threshold of a catch minimum, in local RMS of the band-passed signal [-].
    window_s : float, optional
        Autocorrelation window [s]; default 6 × the longest period.

    Returns
    -------
    array (k,)
        Catch times [s], increasing.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(surge_acc, dtype=float)
    lo, hi = _check_rate_range(rate_range)
    if x.shape != t.shape:
        raise ValueError(f"t and surge_acc must have the same shape, got {t.shape}, {x.shape}")
    window_s = 6.0 * 60.0 / lo if window_s is None else float(window_s)
    if t.size < 4 * fs * 60.0 / hi:
        return np.empty(0)
    # The coarse stages (rate, candidates, rough minima) need < 8 Hz: run them on block means
    # at ≥ 25 Hz; only the final template alignment uses the full-rate signal.
    q = max(1, int(fs / 25.0))
    fq = fs / q
    xq = block_mean(x, q)
    bp = zero_phase_bandpass(xq, fq, 0.5 * lo / 60.0, min(4.0 * hi / 60.0, 0.45 * fq), order=2)
    lp = zero_phase_lowpass(xq, fq, min(lowpass_hz, 0.45 * fq), order=4)
    period, score = _local_period(bp, fq, (lo, hi), window_s, 0.25 * window_s)
    if not np.any(score >= min_periodicity):
        return np.empty(0)

    cycles = np.concatenate([[0.0], np.cumsum(1.0 / period[:-1])]) / fq
    grid = np.arange(0.0, cycles[-1], 1.0 / _SAMPLES_PER_CYCLE)
    xw = np.interp(grid, cycles, bp)
    rms = np.sqrt(uniform_filter1d(xw * xw, 4 * _SAMPLES_PER_CYCLE, mode="nearest"))
    pk, _ = find_peaks(-xw, distance=int(0.6 * _SAMPLES_PER_CYCLE), prominence=min_prominence * rms)
    iq = np.arange(xq.size)
    i_c = np.interp(grid[pk], cycles, iq)
    i_c = np.round(i_c[np.interp(i_c, iq, score) >= min_periodicity]).astype(np.int64)
    if i_c.size == 0:
        return np.empty(0)
    half = np.maximum(1, np.round(0.2 * period[i_c] * fq)).astype(np.int64)
    i_c = np.round(_refine_minima(lp, i_c, half)).astype(np.int64)
    # Two candidates may refine onto one minimum; keep the first of any closer than 0.4 period.
    i_c = np.unique(i_c)
    if i_c.size > 1:
        close = np.diff(i_c) < 0.4 * period[i_c[1:]] * fq
        i_c = i_c[np.concatenate([[True], ~close])]
    T_ref = float(np.median(np.diff(i_c))) / fq if i_c.size > 1 else 60.0 / hi
    # Block k covers samples kq .. kq + q - 1: its centre, in full-rate samples.
    i_full = np.round(i_c * q + 0.5 * (q - 1)).astype(np.int64)
    fi = _align_to_template(x, i_full, fs, T_ref)
    return t[0] + fi / fs


def _running_mean(a: np.ndarray, half: int, block: np.ndarray | None = None) -> np.ndarray:
    """Mean over rows k - half .. k + half of a 2-D array, clipped at the ends and, if
    ``block`` (a non-decreasing label per row) is given, at the edges of k's block."""
    m = a.shape[0]
    csum = np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0)])
    rows = np.arange(m)
    lo, hi = np.clip(rows - half, 0, m), np.clip(rows + half + 1, 0, m)
    if block is not None:
        first = np.searchsorted(block, block, side="left")
        last = np.searchsorted(block, block, side="right")
        lo, hi = np.maximum(lo, first), np.minimum(hi, last)
    return (csum[hi] - csum[lo]) / (hi - lo)[:, None]


def _rate_blocks(i_c: np.ndarray, jump: float = 0.08, n: int = 5) -> np.ndarray:
    """Label runs of strokes at one rate (a non-decreasing label per catch).

    Catch k is a candidate step where the median of the ``n`` periods after it differs from the
    median of the ``n`` before it by more than ``jump`` (relative): rough catches scatter by
    tens of ms, so single periods are not trusted. Medians mark a run of neighbouring
    candidates around each step; the step is the one whose own last and first periods sit
    closest to the medians before and after it.
    """
    m = i_c.size
    if m < 2 * n + 1:
        return np.zeros(m, dtype=np.int64)
    logp = np.log(np.diff(i_c).astype(float))  # logp[k]: catch k to k + 1
    pad = np.concatenate([np.full(n, logp[0]), logp, np.full(n, logp[-1])])
    win = sliding_window_view(pad, n)  # win[j] = pad[j : j + n]
    k = np.arange(m)
    before = np.median(win[k], axis=1)  # periods k - n .. k - 1
    after = np.median(win[k + n], axis=1)  # periods k .. k + n - 1
    cand = np.abs(after - before) > np.log1p(jump)
    fit = np.abs(pad[k + n - 1] - before) + np.abs(pad[np.minimum(k + n, pad.size - 1)] - after)
    step = np.zeros(m, dtype=bool)
    for start, stop in zip(*runs(cand), strict=True):  # one per rate change
        step[start + np.argmin(fit[start:stop])] = True
    return np.cumsum(step)


def _align_to_template(
    x: np.ndarray,
    i_c: np.ndarray,
    fs: float,
    T_ref: float,
    n_align: int = 100,
    n_event: int = 25,
    n_iter: int = 3,
) -> np.ndarray:
    """Refine rough catch indices by aligning each stroke's catch region to a template.

    Each stroke's window (0.2 of the shortest period before its rough catch to 0.4 after, so
    that it holds the drive's rise) is shifted to the least-squares match, both means removed,
    with the mean of its ±``n_align`` neighbours' aligned windows. That template must be wide:
    a narrow running template can drift along the session with its strokes (a shift shared by
    neighbours costs nothing), which would pass its own noise into the periods. The catch is
    then found (:func:`_catch_event`) on the mean of the ±``n_event`` neighbours' aligned
    windows: an average of ~50 strokes needs no smoothing, so the event is timed at the
    signal's own bandwidth, and it follows slow changes of technique. Both means stop at a step
    change of the rate (:func:`_rate_blocks`), where the waveform changes. Returns fractional
    indices.
    """
    n, m = x.size, i_c.size
    before = max(2, int(round(0.25 * T_ref * fs)))
    after = max(2, int(round(0.5 * T_ref * fs)))
    K = max(1, int(np.ceil(0.12 * T_ref * fs)))
    width = before + after + 1
    X = x[np.clip(i_c[:, None] + np.arange(-before - K, after + K + 1), 0, n - 1)]
    views = sliding_window_view(X, width, axis=1)  # (m, 2K + 1, width): lags -K..K, no copy
    # Σ over a window of (v − mean v − tmpl)² = Σv² − (Σv)²/width − 2 v·tmpl + Σtmpl², as
    # tmpl has zero mean; the first two terms come from prefix sums, so no (m, 2K+1, width)
    # temporary is made.
    c1 = np.concatenate([np.zeros((m, 1)), np.cumsum(X, axis=1)], axis=1)
    c2 = np.concatenate([np.zeros((m, 1)), np.cumsum(X * X, axis=1)], axis=1)
    s1 = c1[:, width:] - c1[:, :-width]
    energy = (c2[:, width:] - c2[:, :-width]) - s1 * s1 / width  # (m, 2K + 1)
    rows = np.arange(m)
    block = _rate_blocks(i_c)
    lag = np.zeros(m, dtype=np.int64)
    for _ in range(n_iter):
        al = views[rows, lag + K]
        tmpl = _running_mean(al - al.mean(axis=1, keepdims=True), n_align, block)
        ssd = energy - 2.0 * np.einsum("mlw,mw->ml", views, tmpl)
        new = np.argmin(ssd, axis=1) - K
        if np.array_equal(new, lag):
            break
        lag = new
    j = lag + K
    s0, s1, s2 = ssd[rows, np.maximum(j - 1, 0)], ssd[rows, j], ssd[rows, np.minimum(j + 1, 2 * K)]
    frac = _vertex_offset(s0, s1, s2)
    # Event template on the original scale (levels matter for a minimum).
    tmpl = _running_mean(views[rows, j], n_event, block)
    h = max(2, int(round(0.08 * fs)))
    event = _catch_event(tmpl, before, K, h) - before
    # Neighbouring templates share ~all their strokes, yet template noise can tip the break
    # between two near-equal fits; the catch's place in the stroke changes only with technique,
    # so take the running median of it within each rate block.
    for b in np.unique(block):
        sel = block == b
        event[sel] = _running_median_clipped(event[sel], n_event)
    fi = i_c + lag + frac + event
    # The catch where the rate steps ends a stroke of one rate and starts one of the other, so
    # its window matches neither block's template; time it on its own window instead.
    first = np.flatnonzero(np.diff(block) != 0) + 1
    if first.size:
        own = views[first, K]
        fi[first] = i_c[first] + (_catch_event(own, before, K, h) - before)
    return fi


def _running_median_clipped(x: np.ndarray, half: int) -> np.ndarray:
    """Median of x[k - half .. k + half] for every k, the window cut at the ends.

    Not padded (``median_filter``'s ``mode="nearest"`` would count the first or last value
    ``half`` extra times, so that a few odd values at an end become the median there).
    """
    m = x.size
    out = median_filter(x, size=2 * half + 1, mode="nearest")
    for k in [*range(min(half, m)), *range(max(half, m - half), m)]:
        out[k] = np.median(x[max(0, k - half) : k + half + 1])
    return out


def _catch_event(tmpl: np.ndarray, centre: int, K: int, h: int) -> np.ndarray:
    """Catch position (fractional index) in each row of the event template.

    The break of the best parabola-then-line fit (:func:`_two_line_break`) over the ``3h + 1``
    samples that end where the template, rising out of its minimum (searched ±K around
    ``centre``), has recovered a quarter of its range: the vertex of the catch dip, or its jump
    where the acceleration jumps there. The fit window ends in the drive's rise, so on a
    flat-bottomed dip it finds where the rise starts, not an arbitrary point of the flat bottom.

    Where the template has a step (:func:`_step_near`) from K/2 before its minimum to 3K/2
    after it, the step is the catch: the simulator's slide acceleration jumps at t = k·T, and
    with a gentle (quintic) end of the recovery its deepest deceleration comes up to 0.1 of a
    period before that, where the fit above would put the catch ~100 ms early.
    """
    m, L = tmpl.shape
    rows = np.arange(m)
    i_min = np.round(_refine_minima_rows(tmpl, np.full(m, centre, dtype=np.int64), K))
    i_min = i_min.astype(np.int64)
    after_min = np.arange(L)[None, :] > i_min[:, None]
    y_min = tmpl[rows, i_min]
    top = np.max(np.where(after_min, tmpl, -np.inf), axis=1)
    r = np.argmax(after_min & (tmpl >= (y_min + 0.25 * (top - y_min))[:, None]), axis=1)
    r = np.clip(r, 3 * h, L - 1)
    seg = tmpl[rows[:, None], r[:, None] + np.arange(-3 * h, 1)]  # (m, 3h + 1)
    brk = r - 3 * h + _two_line_break(seg)
    least = 0.08 * (top - y_min)
    step, _ = _step_near(tmpl, i_min - K // 2, i_min + 3 * K // 2, max(4, h // 2), least)
    return np.where(np.isfinite(step), step, brk)


def _step_near(
    Y: np.ndarray, lo: np.ndarray, hi: np.ndarray, w: int, least: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Position (fractional index) of a step in each row of Y between samples lo and hi, and
    its signed jump; NaN where there is none.

    A step is where the jump between one-sided line fits (:func:`_jump_kernel`) is the same
    for fits on ``w`` and on ``3w/2`` samples (within 30 %) and at least ``least``: a jump does
    not depend on the fits' length, while a kink or a bend moves the lines' extrapolations
    apart in proportion to it (a sharp V, the catch on the water, is a kink, not a step).
    """
    m, L = Y.shape
    J1 = correlate1d(Y, _jump_kernel(w), axis=1, mode="nearest")
    J2 = correlate1d(Y, _jump_kernel(w + w // 2), axis=1, mode="nearest")
    pos = np.arange(L)[None, :]
    inside = (pos >= np.maximum(lo, 2 * w)[:, None]) & (pos <= np.minimum(hi, L - 2 * w)[:, None])
    A = np.where(inside, np.abs(J1), -np.inf)
    j = np.argmax(A, axis=1)
    rows = np.arange(m)
    a1 = A[rows, j]
    ok = (a1 >= least) & (np.abs(J2[rows, j] - J1[rows, j]) <= 0.3 * a1)
    a0, a2 = A[rows, np.maximum(j - 1, 0)], A[rows, np.minimum(j + 1, L - 1)]
    a0, a2 = np.where(np.isfinite(a0), a0, a1), np.where(np.isfinite(a2), a2, a1)
    # The jump at position p lies between samples p - 1 and p.
    pos = np.where(ok, j - 0.5 + _vertex_offset(a0, a1, a2, maximum=True), np.nan)
    return pos, np.where(ok, J1[rows, j], np.nan)


def _refine_minima_rows(Y: np.ndarray, centre: np.ndarray, half: int) -> np.ndarray:
    """Row-wise minimum of Y within ±half of centre, with parabolic sub-sample offset."""
    m, L = Y.shape
    offs = np.arange(-half, half + 1)
    idx = np.clip(centre[:, None] + offs, 1, L - 2)
    rows = np.arange(m)
    i = idx[rows, np.argmin(Y[rows[:, None], idx], axis=1)]
    return i + _vertex_offset(Y[rows, i - 1], Y[rows, i], Y[rows, i + 1])


@functools.cache
def _break_bases(S: int, min_len: int) -> np.ndarray:
    """Orthonormal bases of the two pieces of :func:`_two_line_break` for every break b.

    Returns P (S, B, 5): ``P[:, i, :3]`` spans the polynomials of degree ≤ 2 on samples
    0..b-1 and ``P[:, i, 3:]`` those of degree ≤ 1 on b..S-1 (zero elsewhere), for the
    breaks b = min_len .. S - min_len. They depend on the window only, not on the stroke, so
    each stroke's residuals for all breaks are one matrix product.
    """
    breaks = range(min_len, S - min_len + 1)
    P = np.zeros((S, len(breaks), 5))
    k = np.arange(S, dtype=float)
    for i, b in enumerate(breaks):
        P[:b, i, :3] = np.linalg.qr(np.vander(k[:b] - 0.5 * (b - 1), 3))[0]
        P[b:, i, 3:] = np.linalg.qr(np.vander(k[b:] - 0.5 * (S + b - 1), 2))[0]
    P.setflags(write=False)
    return P


def _two_line_break(seg: np.ndarray, min_len: int = 4) -> np.ndarray:
    """Best break of a two-piece least-squares fit (a jump allowed) of each row of ``seg``:
    a parabola before the break (the curved bottom of the catch dip) and a line after it (the
    start of the drive's rise).

    Returns the break as a fractional index b - 1/2 (between samples b - 1 and b), where the
    left piece covers samples < b; refined by a parabola through the RSS at b - 1, b, b + 1.
    The residual sum of squares of each piece is ``|y|² − |Qᵀy|²`` with Q an orthonormal
    basis of its polynomials (:func:`_break_bases`).
    """
    m, S = seg.shape
    b = np.arange(min_len, S - min_len + 1)
    P = _break_bases(S, min_len)
    # einsum, not matmul: BLAS would start threads for this small product.
    coef = np.einsum("ms,sbc->mbc", seg, P)
    r = np.einsum("ms,ms->m", seg, seg)[:, None] - np.einsum("mbc,mbc->mb", coef, coef)
    j = np.argmin(r, axis=1)
    rows = np.arange(m)
    r0, r1, r2 = r[rows, np.maximum(j - 1, 0)], r[rows, j], r[rows, np.minimum(j + 1, b.size - 1)]
    return b[j] - 0.5 + _vertex_offset(r0, r1, r2)


def _jump_kernel(w: int) -> np.ndarray:
    """Weights (2w,) giving R(τ) − L(τ): the right-side minus the left-side least-squares line,
    each fitted on w samples and extrapolated to the break τ between the halves."""
    k = np.arange(-w, 0, dtype=float)
    kb = k.mean()
    left = 1.0 / w + (k - kb) * (-0.5 - kb) / np.sum((k - kb) ** 2)
    k = np.arange(0, w, dtype=float)
    kb = k.mean()
    right = 1.0 / w + (k - kb) * (-0.5 - kb) / np.sum((k - kb) ** 2)
    return np.concatenate([-left, right])


#: Where :func:`detect_finishes` looks for the finish: fractions of the stroke after its catch.
FINISH_SEARCH = (0.2, 0.75)


def detect_finishes(
    t,
    surge_acc,
    catches,
    fs: float,
    *,
    search: tuple[float, float] = FINISH_SEARCH,
    half_window: float = 0.15,
    tolerance: float = 0.04,
    min_contrast: float = 2.5,
    default_fraction: float = 0.45,
) -> tuple[np.ndarray, np.ndarray]:
    """Finish time (end of the drive) of each stroke between consecutive catches.

    For every break position τ in ``search`` (fractions of the stroke after its catch) a line
    is fitted on each side (``half_window`` each) and the jump ``J(τ) = R(τ) − L(τ)`` between
    their extrapolations is computed; smooth curvature moves both lines alike and cancels, a
    step does not (module docstring: the finish).

    1. The session's finish jump has one sign. Where the mean stroke has a step in
       ``search`` (:func:`_mean_stroke_step`), its sign and place are the sign and the
       reference drive fraction; else the sign is the median sign of each stroke's largest
       ``|J|`` in ``search``, and their running median over 11 strokes is the reference. (A
       step followed by a fast rise, the simulator's finish before a gentle recovery, has a
       larger lobe of the other sign ~0.04 period later in these wide fits.)
    2. Each stroke's largest signed jump within ±0.08 of its reference.
    3. The finish is *found* when the stroke's largest ``|J|`` stands out of its search window
       (≥ ``min_contrast`` × its median ``|J|``: a smooth stroke gives ~1.3, a jump 3–10), its
       jump has the session's sign, is at least half the running median jump, and lies within
       ``tolerance`` of the reference; otherwise the stroke gets the reference fraction and
       ``found`` is False.

    Parameters
    ----------
    t : array (n,)
        Uniform sample times [s].
    surge_acc : array (n,)
        Hull surge acceleration [m/s²].
    catches : array (k,)
        Catch times [s], e.g. from :func:`detect_catches`.
    fs : float
        Sample rate [Hz].
    search : (float, float)
        Earliest and latest finish, as fractions of the stroke period [-].
    half_window : float
        Length of each one-sided line fit [s].
    tolerance : float
        Largest distance of a found finish from the running median drive fraction [-].
    min_contrast : float
        Smallest ratio of the largest to the median ``|J|`` of a stroke's search window [-].
    default_fraction : float
        Drive fraction where no stroke nearby gives one [-].

    Returns
    -------
    finish : array (k - 1,)
        Finish times [s]; where not found, at the running median drive fraction of the found
        ones, or ``default_fraction`` if there are none.
    found : bool array (k - 1,)
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(surge_acc, dtype=float)
    c = np.asarray(catches, dtype=float)
    if c.size < 2:
        return np.empty(0), np.zeros(0, dtype=bool)
    T = np.diff(c)
    n = x.size
    w = max(3, int(round(half_window * fs)))
    # J at every sample at once: J[p] = Σ_k kernel[k + w] x[p + k], k = -w..w-1, the signal
    # continued by its end values (one pass over the signal instead of one per stroke window).
    J_all = correlate1d(x, _jump_kernel(w), mode="nearest")
    rows = np.arange(T.size)

    def scan(f_lo: np.ndarray, f_hi: np.ndarray, sign: float | None):
        p_lo = np.ceil((c[:-1] + f_lo * T - t[0]) * fs).astype(np.int64)
        p_hi = np.maximum(np.floor((c[:-1] + f_hi * T - t[0]) * fs).astype(np.int64), p_lo)
        L = int(np.max(p_hi - p_lo)) + 1
        pos = p_lo[:, None] + np.arange(L)
        J = J_all[np.clip(pos, 0, n - 1)]  # (strokes, L)
        inside = (pos <= p_hi[:, None]) & np.isfinite(J)
        A = np.where(inside, np.abs(J) if sign is None else sign * J, -np.inf)
        j = np.argmax(A, axis=1)
        a0, a1, a2 = A[rows, np.maximum(j - 1, 0)], A[rows, j], A[rows, np.minimum(j + 1, L - 1)]
        a0, a2 = np.where(np.isfinite(a0), a0, a1), np.where(np.isfinite(a2), a2, a1)
        delta = _vertex_offset(a0, a1, a2, maximum=True)
        # The break at position p lies between samples p - 1 and p.
        t_break = t[0] + (pos[rows, j] + delta - 0.5) / fs
        # Median |J| over each window: its valid entries sort first (+inf after them).
        s = np.sort(np.where(inside, np.abs(J), np.inf), axis=1)
        k = np.count_nonzero(inside, axis=1)
        typical = 0.5 * (s[rows, (k - 1) // 2] + s[rows, k // 2])
        return (t_break - c[:-1]) / T, J[rows, j], a1 / np.maximum(typical, 1e-300)

    frac, jump, contrast = scan(np.full(T.size, search[0]), np.full(T.size, search[1]), None)
    step = _mean_stroke_step(t[0], x, c[:-1], T, fs, search)
    if step is None:
        sign = 1.0 if np.median(jump) >= 0 else -1.0
        ref = _running_median(frac, np.ones(T.size, dtype=bool), default_fraction)
    else:
        ref, sign = np.full(T.size, step[0]), step[1]
    frac, jump, _ = scan(np.clip(ref - 0.08, *search), np.clip(ref + 0.08, *search), sign)
    ref = _running_median(frac, np.ones(T.size, dtype=bool), default_fraction)
    size = sign * jump
    found = (
        (contrast >= min_contrast)
        & (size > 0)
        & (size >= 0.5 * median_filter(size, size=11, mode="nearest"))
        & (np.abs(frac - ref) <= tolerance)
    )
    # Strokes without a finish get the running median of the found ones (or the default).
    fill = _running_median(frac, found, default_fraction)
    return c[:-1] + np.where(found, frac, fill) * T, found


def finish_step(t, surge_acc, t_start, period, fs: float) -> tuple[float, float] | None:
    """(drive fraction [-], sign) of a step at the finish in a session's mean stroke (the
    surge acceleration averaged at equal phases of the strokes that start at ``t_start``
    [s] and last ``period`` [s]), or None where it has none.

    :func:`detect_finishes` places each finish near this step. Without one, each finish is
    the sharpest bend of its stroke's drive, which at a drive fraction near 0.5 may come well
    before the finish (drives of 0.50 read 0.38–0.46 in benchmarks/direction_sweep.py).
    """
    t = np.asarray(t, dtype=float)
    return _mean_stroke_step(
        t[0],
        np.asarray(surge_acc, dtype=float),
        np.asarray(t_start, dtype=float),
        np.asarray(period, dtype=float),
        fs,
        FINISH_SEARCH,
    )


def _mean_stroke_step(t0: float, x: np.ndarray, start, T, fs: float, search):
    """(drive fraction [-], sign) of a step in the session's mean stroke (the acceleration
    averaged at equal phases of the strokes starting at ``start`` and lasting ``T``) in
    ``search``, or None where it has none.

    A step, not a kink or a bend (:func:`_step_near`, fits of 40 and 60 ms), of at least a
    tenth of the mean stroke's range there. Strokes whose finish moves between them smear it,
    and then there is none.
    """
    if T.size < 3:
        return None
    L = int(round((search[1] - search[0]) * float(np.median(T)) * fs)) + 1
    phase = np.linspace(search[0], search[1], L)
    mean = _at_times(x[None], t0, fs, start[:, None] + phase * T[:, None])[0].mean(axis=0)
    w = max(3, int(round(0.04 * fs)))
    if L < 6 * w:
        return None
    least = 0.1 * (mean.max() - mean.min())
    pos, jump = _step_near(
        mean[None], np.array([2 * w]), np.array([L - 2 * w]), w, np.array([least])
    )
    if not np.isfinite(pos[0]):
        return None
    return float(np.interp(pos[0], np.arange(L), phase)), 1.0 if jump[0] >= 0 else -1.0


def _running_median(frac: np.ndarray, found: np.ndarray, default: float) -> np.ndarray:
    """Running median (11 strokes) of the found drive fractions, filled across gaps."""
    if not found.any():
        return np.full(frac.size, default)
    idx = np.arange(frac.size)
    filled = np.interp(idx, idx[found], frac[found])
    return median_filter(filled, size=11, mode="nearest")


def _at_times(x: np.ndarray, t0: float, fs: float, tq: np.ndarray) -> np.ndarray:
    """Rows of ``x`` (c, n), sampled at ``t0 + k / fs``, linearly interpolated at the times
    ``tq`` (any shape; constant beyond the ends, as ``np.interp``): (c, *tq.shape).

    Index arithmetic on the uniform grid, one gather for all rows, instead of a binary search
    per query point and row.
    """
    n = x.shape[1]
    pos = (tq - t0) * fs
    i = np.clip(np.floor(pos), 0, max(n - 2, 0)).astype(np.int64)
    frac = np.clip(pos - i, 0.0, 1.0)
    x0 = x[:, i]
    return x0 + frac * (x[:, np.minimum(i + 1, n - 1)] - x0)


def segment(
    t,
    surge_acc,
    pitch,
    pitch_rate,
    fs: float,
    n_drive: int = 32,
    n_recovery: int = 32,
    *,
    rate_range: tuple[float, float] = (16.0, 44.0),
    catches=None,
    gap=None,
    saturated=None,
    covariates: dict | None = None,
    rate_tolerance: float = 0.15,
    default_fraction: float = 0.45,
    antialias: bool = True,
) -> StrokeSet:
    """Segment a session into strokes on the drive/recovery phase grid.

    A stroke runs from one catch to the next. Intervals longer than 1.5 × the longest plausible
    period (pauses) or shorter than 0.5 × the shortest are not strokes and are dropped.

    Parameters
    ----------
    t : array (n,)
        Uniform sample times [s].
    surge_acc, pitch, pitch_rate : arrays (n,)
        Hull surge acceleration [m/s²], bow-up pitch [rad], pitch rate [rad/s]
        (e.g. from :func:`rowbayes.signal.hull_signals`).
    fs : float
        Sample rate [Hz].
    n_drive, n_recovery : int
        Phase-grid points on the drive and on the recovery.
    rate_range : (float, float)
        Plausible stroke rates [strokes/min].
    catches : array, optional
        Catch times [s]; default :func:`detect_catches`.
    gap, saturated : bool arrays (n,), optional
        Sample masks; a stroke containing any flagged sample gets the ``gap`` / ``saturated``
        quality flag.
    covariates : dict of name -> array (n,), optional
        Per-sample series (e.g. GPS speed [m/s]; NaN where there is no sample) averaged over
        each stroke by :func:`stroke_means`.
    rate_tolerance : float
        A stroke whose period differs from the median of its 7 neighbours by more than this
        fraction is flagged ``rate_outlier`` (a missed or spurious catch, a crab) [-].
    default_fraction : float
        Drive fraction where no finish is found anywhere nearby [-].
    antialias : bool
        Each curve value is the mean of the signal over its phase cell (the grid spacing,
        centred on the point) rather than the value at the point, so that noise above the
        grid's rate does not alias; events are always timed on the signals as given.

    Returns
    -------
    StrokeSet
    """
    t = np.asarray(t, dtype=float)
    chans = np.stack([np.asarray(v, dtype=float) for v in (surge_acc, pitch, pitch_rate)])
    if chans.shape[1] != t.size:
        raise ValueError(f"signals must have {t.size} samples like t, got {chans.shape[1]}")
    lo, hi = _check_rate_range(rate_range)
    if catches is None:
        catches = detect_catches(t, chans[0], fs, (lo, hi))
    c = np.asarray(catches, dtype=float)
    t_fin, found = detect_finishes(t, chans[0], c, fs, default_fraction=default_fraction)
    T = np.diff(c)
    ok = (T >= 0.5 * 60.0 / hi) & (T <= 1.5 * 60.0 / lo)
    t0, T, t_fin, found = c[:-1][ok], T[ok], t_fin[ok], found[ok]
    d = np.clip((t_fin - t0) / T, 0.05, 0.95)
    m = t0.size

    quality = np.zeros(m, dtype=np.int64)
    if m:
        ref = median_filter(T, size=7, mode="nearest")
        quality |= np.where(
            np.abs(T / ref - 1.0) > rate_tolerance, QUALITY_FLAGS["rate_outlier"], 0
        )
    quality |= np.where(found, 0, QUALITY_FLAGS["no_finish"])
    # Samples of stroke k: [t0_k, t0_k + T_k), as index ranges into t.
    i0 = np.searchsorted(t, t0, side="left")
    i1 = np.searchsorted(t, t0 + T, side="left")
    for name, mask in (("gap", gap), ("saturated", saturated)):
        if mask is not None and np.any(mask):
            cnt = np.concatenate([[0], np.cumsum(np.asarray(mask, dtype=bool))])
            quality |= np.where(cnt[i1] - cnt[i0] > 0, QUALITY_FLAGS[name], 0)

    u_d, u_r = phase_grid(n_drive, n_recovery)
    dur_d, dur_r = d * T, (1 - d) * T
    if antialias:
        # Each grid value is the mean over its own cell (a boxcar as wide as the grid spacing),
        # from differences of the running integral: no aliasing of noise above the grid's rate.
        # Neighbouring cells of a phase share their edges: n + 1 edges for n points.
        cd, cr = dur_d / n_drive, dur_r / n_recovery
        edges_d = t0[:, None] + (np.arange(n_drive + 1) - 0.5) * cd[:, None]
        edges_r = (t0 + dur_d)[:, None] + (np.arange(n_recovery + 1) - 0.5) * cr[:, None]
        integ = np.empty_like(chans)
        integ[:, 0] = 0.0
        np.cumsum(chans[:, 1:] + chans[:, :-1], axis=1, out=integ[:, 1:])
        integ *= 0.5 / fs
        at_d = _at_times(integ, t[0], fs, edges_d)  # (3, m, n_drive + 1)
        at_r = _at_times(integ, t[0], fs, edges_r)
        curves = np.concatenate(
            [np.diff(at_d, axis=-1) / cd[:, None], np.diff(at_r, axis=-1) / cr[:, None]], axis=-1
        )
    else:
        tq = np.concatenate(
            [t0[:, None] + u_d * dur_d[:, None], (t0 + dur_d)[:, None] + u_r * dur_r[:, None]],
            axis=1,
        )
        curves = _at_times(chans, t[0], fs, tq)
    curves = np.moveaxis(curves, 0, -1)

    covs = {}
    for name, v in (covariates or {}).items():
        v = np.asarray(v, dtype=float)
        fin = np.isfinite(v)
        covs[name] = stroke_means(t[fin], v[fin], t0, T)
    return StrokeSet(
        curves=curves.reshape(m, n_drive + n_recovery, 3),
        n_drive=n_drive,
        t_start=t0,
        period=T,
        drive_fraction=d,
        quality=quality,
        covariates=covs,
    )
