"""Sensor mounting rotation relative to the hull, and hull-frame surge, pitch and pitch rate."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ._orientation import orientation, tilt_complementary
from ._preprocess import as_acc_gyro, block_mean, zero_phase_bandpass, zero_phase_lowpass

__all__ = ["mount_alignment", "HullMotion", "to_hull", "forward_asymmetry"]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def forward_asymmetry(x, q: float = 0.02) -> float:
    """Quantile asymmetry of a surge acceleration, ``(q_lo + q_hi − 2 median) / (q_hi − q_lo)``.

    Negative when the lower tail is the longer one. A rowing hull decelerates harder at the
    catch than it ever accelerates in the drive: on-water boat-acceleration curves (Quiske,
    ``tests/data/rowingdata/quiske_per_stroke_new.csv``: −0.14 over its 139 strokes at 18–38
    spm, negative for 138 of them singly; a single at 32 spm reaches −9.8 vs +4.0 m/s² in
    rowingphysics' ``31spmdata.csv``) and the ``8+`` preset at 20–44 spm all give a
    negative value, so a positive one means the forward axis points to the stern.

    Parameters
    ----------
    x : array (n,)
        Band-limited surge acceleration [m/s²].
    q : float
        Tail probability of the quantiles [-].

    Returns
    -------
    float in [-1, 1]
    """
    lo, med, hi = np.quantile(np.asarray(x, dtype=float), [q, 0.5, 1.0 - q])
    return float((lo + hi - 2.0 * med) / (hi - lo)) if hi > lo else 0.0


def mount_alignment(
    acc,
    fs: float,
    *,
    up=None,
    forward=None,
    band_hz: tuple[float, float] = (0.1, 5.0),
    return_info: bool = False,
):
    """Rotation from the sensor frame to the hull frame (FLU), ``hull = R @ sensor``.

    1. **Up** is the direction of the mean specific force (over a session the surge
       acceleration averages out, gravity does not) — or ``up`` if given, e.g. the mean
       accelerometer of a still segment. The hull's mean trim is therefore pitch 0.
    2. **Forward** is the principal axis of the horizontal part of the band-passed acceleration:
       the stroke's surge acceleration (±3–10 m/s²) dominates sway and yaw.
    3. **Its sign**: the catch check is the deepest excursion of a rowing hull's acceleration,
       so the forward axis is the one along which the acceleration's lower tail is the longer
       (:func:`forward_asymmetry` < 0). This holds for on-water data and the ``8+`` preset at
       20–44 spm; the simulator violates it where its drive peak outgrows the catch dip (the
       ``8+`` preset below ~18 spm, whose slide accelerations scale with the rate squared), so
       pass ``forward`` when the mounting direction is known.

    Parameters
    ----------
    acc : array (n, 3)
        Accelerometer, sensor frame, uniform at ``fs`` [m/s²].
    fs : float
        Sample rate [Hz].
    up : array (3,), optional
        Known up direction in the sensor frame (any length).
    forward : array (3,), optional
        Rough forward direction in the sensor frame; only the sign of its projection on the
        estimated axis is used.
    band_hz : (float, float)
        Band of the dynamic acceleration used for the forward axis [Hz].
    return_info : bool
        Also return what the estimate rests on.

    Returns
    -------
    R : array (3, 3)
        Proper rotation (det +1); rows are the hull's forward, port and up axes in sensor
        coordinates.
    info : dict
        Only with ``return_info``: ``anisotropy`` (ratio of the horizontal acceleration's
        larger to smaller principal variance [-]), ``forward_asymmetry`` (of the surge, after
        the sign is fixed) and ``forward_from`` (``"given"`` or ``"asymmetry"``).
    """
    acc = np.asarray(acc, dtype=float)
    if acc.ndim != 2 or acc.shape[1] != 3:
        raise ValueError(f"acc must have shape (n, 3), got {acc.shape}")
    rows = acc.T  # channels as rows: contiguous when the caller holds them that way
    mean = rows.mean(axis=1)
    z = _unit(mean if up is None else np.asarray(up, dtype=float))
    # Any orthonormal pair spanning the horizontal plane, to express the 2-D covariance in.
    helper = np.eye(3)[np.argmin(np.abs(z))]
    e1 = _unit(np.cross(helper, z))
    e2 = np.cross(z, e1)
    # The band ends at 5 Hz: block means at ~25 Hz lose nothing and make this stage cheap.
    q = max(1, int(fs / (5.0 * band_hz[1])))
    # Horizontal dynamic force (2, m): projected first, so that only two channels are filtered.
    h = np.einsum("kj,jm->km", np.stack([e1, e2]), block_mean(rows, q, axis=-1) - mean[:, None])
    h = zero_phase_bandpass(h, fs / q, *band_hz, axis=1)
    evals, evecs = np.linalg.eigh(np.cov(h))
    x = _unit(evecs[0, 1] * e1 + evecs[1, 1] * e2)  # largest eigenvalue comes last
    asym = forward_asymmetry(evecs[0, 1] * h[0] + evecs[1, 1] * h[1])
    if forward is not None:
        flip = float(np.dot(x, np.asarray(forward, dtype=float))) < 0
    else:
        flip = asym > 0
    if flip:
        x, asym = -x, -asym
    R = np.vstack([x, np.cross(z, x), z])
    if not return_info:
        return R
    info = {
        "anisotropy": float(evals[1] / max(evals[0], 1e-300)),
        "forward_asymmetry": asym,
        "forward_from": "given" if forward is not None else "asymmetry",
    }
    return R, info


@dataclass(frozen=True)
class HullMotion:
    """Hull-frame motion from :func:`to_hull` (arrays of shape (n,)).

    Attributes
    ----------
    surge_acc : horizontal surge acceleration of the hull, gravity removed, forward positive
        [m/s²].
    pitch, pitch_rate : bow-up pitch relative to the mean trim [rad] and its rate [rad/s].
    roll, roll_rate : roll (port up) [rad] and its rate [rad/s].
    """

    surge_acc: np.ndarray
    pitch: np.ndarray
    pitch_rate: np.ndarray
    roll: np.ndarray
    roll_rate: np.ndarray


def to_hull(
    acc,
    gyro,
    R,
    fs: float,
    *,
    method: Literal["complementary", "imufusion"] = "complementary",
    crossover_hz: float = 0.1,
    lever_arm: tuple[float, float] = (0.0, 0.0),
    gyro_bias=None,
    g: float | None = None,
    fusion_gain: float = 0.5,
) -> HullMotion:
    """Hull surge acceleration, pitch and pitch rate from sensor-frame IMU samples.

    Parameters
    ----------
    acc : array (n, 3)
        Accelerometer, sensor frame, uniform at ``fs`` [m/s²].
    gyro : array (n, 3)
        Gyroscope, sensor frame [rad/s].
    R : array (3, 3)
        Sensor-to-hull rotation from :func:`mount_alignment`.
    fs : float
        Sample rate [Hz].
    method : ``"complementary"`` or ``"imufusion"``
        Orientation estimate: the zero-phase :func:`tilt_complementary` (default; offline,
        drift-free, vectorised) or the causal Fusion AHRS :func:`orientation`.
    crossover_hz : float
        Complementary-filter corner [Hz].
    lever_arm : (float, float)
        Sensor position (x forward, z up) relative to the pitch axis [m]; corrects the
        tangential and centripetal terms ``−z θ̈ − x θ̇²`` of the measured surge. (0, 0) when
        unknown: the error is then ``z θ̈``, e.g. ≈ 0.5 m/s² peak for the seed preset's 11°
        pitch and 0.25 m, negligible for an eight.
    gyro_bias : array (3,), optional
        Sensor-frame gyro bias to subtract [rad/s].
    g : float, optional
        Gravity [m/s²]; default the mean vertical specific force (the hull-frame force projected
        on the estimated up direction), so an accelerometer scale error does not leave a
        ``Δg sin θ`` residue. Not the magnitude of the mean hull-frame force: with the hull
        pitching, that is g cos θ + a sin θ + ... on average, a few per cent low.
    fusion_gain : float
        Fusion gain for ``method="imufusion"``.

    Returns
    -------
    HullMotion

    Notes
    -----
    With bow-up pitch θ, the hull-x specific force is ``f_x = a cos θ − z θ̈ − x θ̇² + g sin θ``
    (``rowbayes.sim.synthetic_imu``), so ``a = (f_x − g sin θ + z θ̈ + x θ̇²) / cos θ``; heave
    is neglected.
    """
    acc, gyro = as_acc_gyro(acc, gyro, gyro_bias)
    R = np.asarray(R, dtype=float)
    # Hull-frame channels as rows (3, n), so that every later stage passes over contiguous data.
    acc_h = R @ acc.T
    gyro_h = R @ gyro.T
    if method == "complementary":
        tilt = tilt_complementary(acc_h.T, gyro_h.T, fs, crossover_hz, 3)
        pitch, pitch_rate, roll, roll_rate = tilt.pitch, tilt.pitch_rate, tilt.roll, tilt.roll_rate
    elif method == "imufusion":
        # Fusion has no bias state; the mean roll/pitch rate is the bias (the angles are bounded).
        bias = np.array([*gyro_h[:2].mean(axis=1), 0.0])
        t = np.arange(acc_h.shape[1]) / fs
        # Fusion scales its accelerometer input by gravity before any orientation exists: a
        # provisional estimate (the vertical one below needs the orientation).
        g_fusion = float(np.linalg.norm(acc_h.mean(axis=1))) if g is None else float(g)
        ori = orientation(t, acc_h.T, gyro_h.T, fs, gain=fusion_gain, gyro_bias=bias, g=g_fusion)
        roll, pitch = ori.euler[:, 0], ori.euler[:, 1]
        roll_rate, pitch_rate = gyro_h[0] - bias[0], -(gyro_h[1] - bias[1])
    else:
        raise ValueError(f"method={method!r} must be 'complementary' or 'imufusion'")
    if g is None:
        # Gravity is the mean *vertical* specific force: a hull's vertical acceleration averages
        # out over a session, its pitching does not. The magnitude of the mean hull-frame force
        # is not g: a pitching hull sees g cos θ + a sin θ + ... there, ≈ 3 % low for the seed
        # preset's 8° RMS pitch, which would leave (g − g_est) tan θ in the surge. Up in the
        # hull frame is (sin θ, cos θ sin φ, cos θ cos φ) (bow-up θ, port-up φ).
        cos_p = np.cos(pitch)
        up = np.stack([np.sin(pitch), cos_p * np.sin(roll), cos_p * np.cos(roll)])
        g_est = float(np.einsum("kn,kn->", acc_h, up) / max(acc_h.shape[1], 1))
    else:
        g_est = float(g)
    x_arm, z_arm = lever_arm
    f_x = acc_h[0]
    if x_arm or z_arm:
        # Differentiating the raw gyro would turn its white noise into ~fs × σ of θ̈; the pitch
        # motion itself is slow, so the lever-arm terms use a 5 Hz low-passed rate.
        rate = zero_phase_lowpass(pitch_rate, fs, min(5.0, 0.4 * fs))
        f_x = f_x + z_arm * np.gradient(rate) * fs + x_arm * rate**2
    surge = (f_x - g_est * np.sin(pitch)) / np.cos(pitch)
    return HullMotion(surge, pitch, pitch_rate, roll, roll_rate)
