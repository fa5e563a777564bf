"""Per-stroke features in JAX: one implementation for measured and simulated strokes.

A stroke is its curves on the StrokeSet phase grid (``n_drive`` drive points from the catch,
then the recovery points, see :func:`rowbayes.strokes.phase_grid`) plus its period T and drive
fraction δ. Measured strokes come from :mod:`rowbayes.strokes`; simulated ones from
:func:`simulated_curves`, which turns a steady-state :class:`~rowbayes.sim.Stroke` into what an
ideal hull IMU pipeline would measure. Both then go through :func:`stroke_features`.

Time weights: drive steps last δT/n_drive seconds and recovery steps (1 − δ)T/n_recovery, so
every mean and integral below is a time mean or integral (trapezoid rule, periodic across the
catch).
"""

from __future__ import annotations

from functools import cache, partial

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "FEATURES",
    "FEATURE_UNITS",
    "stroke_features",
    "channel_features",
    "features_table",
    "simulated_curves",
    "simulated_channels",
    "disturbance_index",
    "DRI_WEIGHTS",
]

#: Feature names, in column order, with units.
FEATURE_UNITS = {
    "recovery_pitch_rate_rms": "rad/s",
    "recovery_pitch_rms": "rad",
    "recovery_pitch_p2p": "rad",
    "check_area": "m/s",
    "acc_rms": "m/s^2",
    "jerk_rms": "m/s^3",
    "pitch_rate_hf_energy": "-",
    "recovery_speed_loss": "m/s",
    "drive_fraction": "-",
    "stroke_rate_spm": "1/min",
}
FEATURES = tuple(FEATURE_UNITS)

#: Weights of the seed's disturbance index over z-scored components (listing E.2).
DRI_WEIGHTS = {
    "recovery_pitch_rate_rms": 0.35,
    "recovery_pitch_rms": 0.35,
    "pitch_rate_hf_energy": 0.15,
    "recovery_speed_loss": 0.15,
}

HF_BAND_HZ = (2.5, 10.0)  # the listing's "high-frequency" band
JERK_BAND_HZ = 5.0  # jerk of the stroke-scale surge acceleration: below sensor vibration
_N_HARMONICS = 40  # stroke harmonics evaluated: 10 Hz at strokes up to 4 s (15 spm)


@cache
def _rules(n_drive: int, n_phase: int) -> dict[str, np.ndarray]:
    """The phase grid's quadrature rules as constant vectors and matrices, each a coefficient
    of the drive step h_d = δT/n_drive or the recovery step h_r = (1 − δ)T/n_recovery.

    Written out once here, every integral below is a product with a stroke's values: no
    shifted copies of them, which on a batch of strokes (the likelihood's gradient) would be
    many small kernels. Step i runs from point i to point i + 1 (the last back to point 0).
    """
    n_rec = n_phase - n_drive
    j = np.arange(n_phase)
    step_d = (j < n_drive).astype(float)  # steps of length h_d, the others h_r
    # periodic trapezoid weight of each point, (w_{j-1} + w_j) / 2, as a·h_d + b·h_r
    node_d = 0.5 * (step_d + np.roll(step_d, 1))
    node_r = 0.5 * ((1.0 - step_d) + np.roll(1.0 - step_d, 1))
    # ∫ over the recovery (finish to the next catch, point 0) per h_r: the trapezoid rule
    # with its Euler–Maclaurin end correction −h²/12 (x'(b) − x'(a)), x' by one-sided
    # second-order differences at the finish (points n_drive…+2) and the catch (0, -1, -2)
    rec = np.zeros(n_phase)
    rec[n_drive + 1 :] = 1.0
    rec[n_drive] = rec[0] = 0.5
    slope_start = np.zeros(n_phase)
    slope_start[[n_drive, n_drive + 1, n_drive + 2]] = (-3.0, 4.0, -1.0)
    slope_end = np.zeros(n_phase)
    slope_end[[0, n_phase - 1, n_phase - 2]] = (3.0, -4.0, 1.0)
    # speed from the acceleration a at the recovery's points n_drive…: v_k = Σ_{i<k} w_i
    # (a_i + a_{i+1}) / 2 (the trapezoid rule from the catch), rows as a·h_d + b·h_r
    speed_d = np.zeros((n_rec, n_phase))
    speed_r = np.zeros((n_rec, n_phase))
    for row, k in enumerate(range(n_drive, n_phase)):
        for i in range(k):
            target = speed_d if i < n_drive else speed_r
            target[row, i] += 0.5
            target[row, i + 1] += 0.5
    return {
        "node_d": node_d,
        "node_r": node_r,
        "rec_integral": rec - (slope_end - slope_start) / 24.0,
        "rec_interior": (j > n_drive).astype(float),  # the recovery's points inside it
        "time_d": np.minimum(j, n_drive).astype(float),  # t_j = Σ_{i<j} w_i
        "time_r": np.maximum(j - n_drive, 0).astype(float),
        "speed_d": speed_d,
        "speed_r": speed_r,
        "n_rec": n_rec,
    }


def stroke_features(curves, period, drive_fraction, *, n_drive: int) -> dict[str, jax.Array]:
    """Features of one stroke.

    Parameters
    ----------
    curves : array [phase, 3]
        Surge acceleration [m/s²] (forward positive, gravity removed), pitch [rad] and pitch rate
        [rad/s] (bow-up positive) on the StrokeSet phase grid.
    period : float
        Stroke period T [s].
    drive_fraction : float
        δ = drive time / T [-].
    n_drive : int
        Number of drive points on the phase axis.

    Returns
    -------
    dict of scalars, keys :data:`FEATURES` (units in :data:`FEATURE_UNITS`):

    - ``recovery_pitch_rate_rms``: RMS of θ̇ over the recovery (targets β θ̇², eq. 16).
    - ``recovery_pitch_rms``, ``recovery_pitch_p2p``: RMS about the stroke-mean pitch and
      peak-to-peak of θ over the recovery (targets α θ²). The stroke mean is removed because an
      IMU's absolute pitch carries its mounting and trim offset.
    - ``check_area``: −∫_recovery min(a, 0) dt, the negative surge impulse of the recovery,
      with the window's end values (at the finish and catch jumps) extrapolated from inside.
    - ``acc_rms``: time RMS of surge acceleration over the stroke.
    - ``jerk_rms``: RMS of the time derivative of surge acceleration band-limited to 5 Hz
      (stroke harmonics, Parseval). The model's acceleration jumps at catch and finish, so an
      unlimited jerk grows without bound with resolution; below 5 Hz it converges with the
      phase grid and ignores hull vibration in measured data.
    - ``pitch_rate_hf_energy``: fraction of the pitch-rate power (stroke harmonics) in
      2.5–10 Hz, the listing's band.
    - ``recovery_speed_loss``: Δv_rec, speed at the finish minus the lowest speed of the
      recovery, with speed the drift-free (trapezoid) integral of surge acceleration, the
      stroke-mean acceleration removed, as a steady stroke has none.
    - ``drive_fraction``, ``stroke_rate_spm``: the stroke's timing.

    Integrals use the trapezoid rule on the non-uniform grid (second order; the recovery RMS
    integrals with the Euler–Maclaurin end correction, fourth order; the check area with end
    values extrapolated from inside its window, second order across the catch and finish
    jumps; both need at least 3 recovery points): recovery windows run from the finish to the
    next catch (the stroke's first point, periodically); stroke-wide means and the harmonic
    transform are periodic.
    """
    return channel_features(
        curves[:, 0], curves[:, 1], curves[:, 2], period, drive_fraction, n_drive=n_drive
    )


def channel_features(acc, pitch, rate, period, drive_fraction, *, n_drive: int):
    """:func:`stroke_features` of the curves' three channels given apart ([phase] each).

    The simulator's likelihood calls this: stacking the channels into one [phase, 3] array
    only to slice them again would cost its gradient a [pair, phase, 3] cotangent with a minor
    axis of 3, a slow layout.
    """
    n_phase = acc.shape[0]
    q = _rules(n_drive, n_phase)
    h_d = drive_fraction * period / n_drive  # the drive's and the recovery's steps [s]
    h_r = (1.0 - drive_fraction) * period / q["n_rec"]
    wn = h_d * q["node_d"] + h_r * q["node_r"]  # periodic trapezoid weight of each point
    rec = jnp.arange(n_phase) >= n_drive
    t_rec = q["n_rec"] * h_r

    def tmean(x):
        return jnp.sum(wn * x) / period

    def rec_integral(x):
        """∫ x dt over the recovery, finish to the next catch (x[0]), for an x smooth inside
        it: the trapezoid rule with its Euler–Maclaurin end correction, fourth order where
        the plain trapezoid is second (0.2 stroke-noise sd of pitch-rate RMS at 16 points per
        phase)."""
        return h_r * jnp.dot(q["rec_integral"], x)

    pitch_c = pitch - tmean(pitch)
    rec_rate_rms = jnp.sqrt(rec_integral(rate**2) / t_rec)
    rec_pitch_rms = jnp.sqrt(rec_integral(pitch_c**2) / t_rec)
    pitch_rec = jnp.where(rec | (jnp.arange(n_phase) == 0), pitch, jnp.nan)
    rec_p2p = jnp.nanmax(pitch_rec) - jnp.nanmin(pitch_rec)
    # The check area's window ends at the finish and the next catch, where the model's surge
    # acceleration jumps (a measured one changes within a few samples) and the curve holds the
    # mean of both sides: taken as the window's end values, that makes the trapezoid first
    # order, so the model's 16-point grid and the pipeline's 32 would disagree. The
    # end values are extrapolated from the two nearest recovery points instead: second order
    # for any piecewise-smooth acceleration, on the model's grid as on the pipeline's.
    neg = jnp.minimum(acc, 0.0)
    at_finish = jnp.minimum(2.0 * acc[n_drive + 1] - acc[n_drive + 2], 0.0)
    at_catch = jnp.minimum(2.0 * acc[-1] - acc[-2], 0.0)
    check = -h_r * (0.5 * (at_finish + at_catch) + jnp.dot(q["rec_interior"], neg))
    acc_rms = jnp.sqrt(tmean(acc**2))

    # Spectra on the stroke harmonics f_k = k / T (a DFT on the non-uniform phase grid), up to
    # 10 Hz or the grid's Nyquist frequency, whichever is lower.
    t = h_d * q["time_d"] + h_r * q["time_r"]
    f = jnp.arange(1, _N_HARMONICS + 1) / period
    f_nyq = jnp.minimum(
        0.5 * n_drive / (drive_fraction * period),
        0.5 * (n_phase - n_drive) / ((1.0 - drive_fraction) * period),
    )
    usable = f <= jnp.minimum(f_nyq, HF_BAND_HZ[1])
    cos = jnp.cos(2.0 * jnp.pi * f[:, None] * t[None, :])
    sin = jnp.sin(2.0 * jnp.pi * f[:, None] * t[None, :])

    # |∫ x e^{-iωt} dt|² per harmonic, of acceleration and pitch rate together: one pass over
    # the cos/sin tables (XLA would otherwise recompute them for each signal's reductions).
    wx = jnp.stack([wn * (x - tmean(x)) for x in (acc, rate)])[:, None, :]
    p_acc, p_rate = jnp.sum(wx * cos[None], axis=2) ** 2 + jnp.sum(wx * sin[None], axis=2) ** 2

    # Jerk from the band-limited acceleration (Parseval): the model's slide acceleration jumps
    # at catch and finish, so a pointwise derivative would grow without bound with resolution.
    jerk_band = f <= jnp.minimum(f_nyq, JERK_BAND_HZ)
    jerk_ms = 2.0 * jnp.sum(jnp.where(jerk_band, (2.0 * jnp.pi * f) ** 2 * p_acc, 0.0))
    jerk_rms = jnp.sqrt(jerk_ms) / period
    hf = usable & (f >= HF_BAND_HZ[0])
    hf_energy = jnp.sum(jnp.where(hf, p_rate, 0.0)) / jnp.sum(jnp.where(usable, p_rate, 0.0))

    # drift-free speed change within the stroke (trapezoid rule from the catch) at the
    # recovery's points; it ends at the next catch, where the speed returns to its start, 0
    a0 = acc - tmean(acc)
    v_rec = h_d * (q["speed_d"] @ a0) + h_r * (q["speed_r"] @ a0)
    speed_loss = v_rec[0] - jnp.minimum(jnp.min(v_rec), 0.0)

    return {
        "recovery_pitch_rate_rms": rec_rate_rms,
        "recovery_pitch_rms": rec_pitch_rms,
        "recovery_pitch_p2p": rec_p2p,
        "check_area": check,
        "acc_rms": acc_rms,
        "jerk_rms": jerk_rms,
        "pitch_rate_hf_energy": hf_energy,
        "recovery_speed_loss": speed_loss,
        "drive_fraction": jnp.asarray(drive_fraction, dtype=acc.dtype),
        "stroke_rate_spm": 60.0 / period,
    }


_CHUNK = 128  # strokes per call of the batched features in features_table


@partial(jax.jit, static_argnames=("n_drive",))
def _batched(curves, period, drive_fraction, n_drive: int):
    return jax.vmap(partial(stroke_features, n_drive=n_drive))(curves, period, drive_fraction)


def features_table(strokes) -> dict[str, np.ndarray]:
    """Features of every stroke of a :class:`~rowbayes.strokes.StrokeSet` (columns of arrays).

    Channels missing from the recording are NaN in the curves and give NaN features (masked
    downstream, never zero-filled).
    """
    from .strokes import CHANNELS

    if tuple(strokes.channels) != CHANNELS:
        raise ValueError(f"StrokeSet channels {strokes.channels} must be {CHANNELS}")
    m = strokes.n_strokes
    if m == 0:
        return {name: np.zeros(0) for name in FEATURES}
    # Fixed-size chunks (the last one padded with a harmless dummy stroke): one compilation
    # for recordings of every length, and intermediates (chunk × harmonics × phase) that stay
    # in cache, faster than one batch of all strokes. Per stroke the result is the same.
    size = -(-m // _CHUNK) * _CHUNK
    curves = np.zeros((size,) + strokes.curves.shape[1:])
    curves[:m] = strokes.curves
    period = np.ones(size)
    period[:m] = strokes.period
    frac = np.full(size, 0.5)
    frac[:m] = strokes.drive_fraction
    outs = [
        _batched(
            curves[i : i + _CHUNK], period[i : i + _CHUNK], frac[i : i + _CHUNK], strokes.n_drive
        )
        for i in range(0, size, _CHUNK)
    ]
    return {name: np.concatenate([np.asarray(o[name]) for o in outs])[:m] for name in FEATURES}


def simulated_curves(stroke, p):
    """A steady-state stroke as an ideal hull-IMU pipeline measures it: [phase, 3] curves.

    Surge acceleration is what :func:`rowbayes.signal.to_hull` makes of the sensor's hull-x
    specific force f_x = a cos θ − z θ̈ − x θ̇² + g sin θ: gravity removed and the result
    divided by cos θ, (f_x − g sin θ) / cos θ = a − (z θ̈ + x θ̇²) / cos θ, the horizontal surge
    plus the lever-arm terms of an IMU mounted off the pitch axis, as they are seen on water
    (the pipeline does not know the lever arm). Not the hull-axis component a cos θ: at the
    seed preset's pitch that reads the catch 2 % shallower than the pipeline does.
    Where the acceleration jumps (catch, finish) the curve takes the mean of its two one-sided
    limits, as a band-limited sensor sampling the jump does. The last node (the next catch) is
    dropped: the StrokeSet grid is half-open.
    """
    return jnp.stack(simulated_channels(stroke, p), axis=-1)


def simulated_channels(stroke, p):
    """:func:`simulated_curves` as its three channels (acceleration, pitch, pitch rate),
    [phase] each, for :func:`channel_features`."""
    th, om, om_dot = stroke.theta[:-1], stroke.omega[:-1], stroke.omega_dot[:-1]
    # At a jump (catch, finish) a band-limited sensor passes through the mean of both sides.
    a = 0.5 * (stroke.a[:-1] + stroke.a_left[:-1])
    acc = a - (p.imu_z * om_dot + p.imu_x * om**2) / jnp.cos(th)
    return acc, th, om


def disturbance_index(table: dict[str, np.ndarray]) -> np.ndarray:
    """The seed's per-stroke disturbance index, eq. (21) with the listing's z-scoring.

    R = Σ w_i z_i over recovery pitch-rate RMS, recovery pitch RMS, pitch-rate HF energy and
    recovery speed loss, each z-scored over **all strokes passed** (weights
    :data:`DRI_WEIGHTS`). Pass a whole cohort: z-scoring within one athlete's strokes makes
    every athlete's mean index zero (what the listing's per-athlete ranking does). A point
    index, kept for comparison with the posterior rank probabilities.
    """
    total = 0.0
    for name, weight in DRI_WEIGHTS.items():
        x = np.asarray(table[name], dtype=float)
        sd = np.nanstd(x)
        total = total + weight * (x - np.nanmean(x)) / (sd if sd > 0 else 1.0)
    return np.asarray(total)
