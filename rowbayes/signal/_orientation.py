"""Orientation: the x-io Fusion AHRS (imufusion), and a zero-phase complementary tilt filter.

Frames: the sensor (body) frame is FLU (x forward, y to port, z up; ``rowbayes.sim._imu``); the
earth frame of Fusion is NWU with the initial heading taken as north. Both are z-up and
right-handed, so a still, level sensor has the identity quaternion.

Angle conventions used throughout ``rowbayes.signal``: roll [rad] is the right-hand rotation about
the forward axis (port side up positive); pitch [rad] is **bow-up positive**, i.e. minus the
right-hand rotation about the port axis (a bow-up rate reads ``gy = -θ̇``); yaw [rad] is the
right-hand rotation about the up axis (a turn to port positive).
"""

from __future__ import annotations

from dataclasses import dataclass

import imufusion
import numpy as np
from scipy.spatial.transform import Rotation

from ..constants import G
from ._preprocess import (
    _upsample_centres,
    as_acc_gyro,
    as_imu_arrays,
    block_mean,
    zero_phase_lowpass,
)

__all__ = [
    "Orientation",
    "orientation",
    "quaternion_to_matrix",
    "quaternion_to_euler",
    "Tilt",
    "tilt_complementary",
]


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation matrices of unit quaternions ``(w, x, y, z)``.

    Parameters
    ----------
    q : array (..., 4)

    Returns
    -------
    array (..., 3, 3)
        ``R`` with ``v_earth = R @ v_sensor`` for the sensor-to-earth quaternion.
    """
    return Rotation.from_quat(np.asarray(q, dtype=float), scalar_first=True).as_matrix()


def quaternion_to_euler(q) -> np.ndarray:
    """Roll, bow-up pitch and yaw [rad] of sensor-to-earth quaternions (z-y-x sequence).

    Parameters
    ----------
    q : array (..., 4)
        ``(w, x, y, z)``.

    Returns
    -------
    array (..., 3)
        ``(roll, pitch, yaw)`` in the conventions of this module's docstring. The aerospace
        z-y-x pitch is a right-hand rotation about +y, which in FLU is bow-*down*; we negate it.
    """
    rot = Rotation.from_quat(np.asarray(q, dtype=float), scalar_first=True)
    yaw, pitch_about_y, roll = np.moveaxis(rot.as_euler("ZYX"), -1, 0)
    return np.stack([roll, -pitch_about_y, yaw], axis=-1)


@dataclass(frozen=True)
class Orientation:
    """Output of :func:`orientation` (all arrays have n rows).

    Attributes
    ----------
    quaternion : array (n, 4)
        Sensor-to-earth unit quaternion ``(w, x, y, z)``.
    linear_acc : array (n, 3)
        Accelerometer with the estimated gravity reaction removed, sensor frame [m/s²].
    euler : array (n, 3)
        ``(roll, pitch, yaw)`` [rad], pitch bow-up positive (module docstring).
    """

    quaternion: np.ndarray
    linear_acc: np.ndarray
    euler: np.ndarray

    @property
    def pitch(self) -> np.ndarray:
        """Bow-up pitch [rad]."""
        return self.euler[:, 1]

    @property
    def roll(self) -> np.ndarray:
        """Roll, port side up positive [rad]."""
        return self.euler[:, 0]


def orientation(
    t,
    acc,
    gyro,
    fs: float,
    *,
    gain: float = 0.5,
    acceleration_rejection: float = 0.0,
    rejection_timeout: int = 0,
    gyro_bias=None,
    g: float = G,
) -> Orientation:
    """Quaternion orientation from a 6-axis IMU with the x-io Fusion AHRS (``imufusion``).

    Fusion is a Mahony-type complementary filter in compiled C: the gyroscope is integrated and
    the accelerometer pulls the estimated gravity direction back with a proportional ``gain``
    (about ``gain / 2π`` Hz crossover), after a 3 s start-up with a high gain. It is causal and
    general (any orientation), but in a rowing hull the surge acceleration tilts the apparent
    gravity by up to ~25° every stroke, which leaks into the estimate by about
    ``gain / (2π f_stroke)`` of that; the zero-phase :func:`tilt_complementary` is better for
    small hull angles. The per-sample update is a Python loop around the C call.

    Parameters
    ----------
    t : array (n,)
        Sample times [s]; used for the per-sample period when not uniform at ``fs``.
    acc : array (n, 3)
        Accelerometer, specific force [m/s²] (still sensor: ``(0, 0, +g)``); converted to g.
    gyro : array (n, 3)
        Gyroscope [rad/s]; converted to deg/s for Fusion.
    fs : float
        Nominal sample rate [Hz].
    gain : float
        Fusion's accelerometer gain [-] (Fusion's default 0.5).
    acceleration_rejection : float
        Fusion's acceleration rejection threshold [deg]; 0 disables it (the default here:
        stroke accelerations are sustained, and Fusion's recovery would snap to the
        accelerometer after ``rejection_timeout`` samples).
    rejection_timeout : int
        Fusion's rejection timeout / recovery trigger period [samples].
    gyro_bias : array (3,), optional
        Subtracted from ``gyro`` first [rad/s].
    g : float
        Gravity used for ``linear_acc`` and the unit conversion [m/s²].

    Returns
    -------
    Orientation
    """
    t, acc, gyro = as_imu_arrays(t, acc, gyro, gyro_bias)
    n = t.size
    settings = imufusion.AhrsSettings(
        sample_rate=float(fs),
        convention=imufusion.CONVENTION_NWU,
        gain=float(gain),
        gyroscope_range=0.0,
        acceleration_rejection=float(acceleration_rejection),
        magnetic_rejection=0.0,
        rejection_timeout=int(rejection_timeout),
    )
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    ahrs.set_sample_period(1.0 / fs)
    gyro_deg = list(np.degrees(gyro))
    acc_g = list(acc / g)
    update, get_q = ahrs.update_no_magnetometer, ahrs.get_quaternion
    dt = np.diff(t, prepend=t[0] - 1.0 / fs) if n else t
    if n and np.allclose(dt, 1.0 / fs, rtol=1e-3, atol=0.0):
        # The C update is cheap beside Python's per-call overhead; a comprehension keeps it low.
        q = [(update(w, a), get_q())[1] for w, a in zip(gyro_deg, acc_g, strict=True)]
    else:
        set_dt = ahrs.set_sample_period
        q = [
            (set_dt(h), update(w, a), get_q())[2]
            for h, w, a in zip(np.maximum(dt, 1e-6).tolist(), gyro_deg, acc_g, strict=True)
        ]
    quat = np.asarray(q, dtype=float).reshape(n, 4)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    gravity_sensor = quaternion_to_matrix(quat)[:, 2, :]  # R^T e_z: earth up seen in the sensor
    return Orientation(
        quaternion=quat,
        linear_acc=acc - g * gravity_sensor,
        euler=quaternion_to_euler(quat),
    )


@dataclass(frozen=True)
class Tilt:
    """Output of :func:`tilt_complementary` (arrays of shape (n,)).

    Attributes
    ----------
    roll, pitch : roll (port up) and bow-up pitch [rad] relative to the frame's z axis.
    roll_rate, pitch_rate : their time derivatives [rad/s].
    """

    roll: np.ndarray
    pitch: np.ndarray
    roll_rate: np.ndarray
    pitch_rate: np.ndarray


def tilt_complementary(
    acc, gyro, fs: float, crossover_hz: float = 0.1, order: int = 3, gyro_bias=None
) -> Tilt:
    """Roll and pitch of a near-level frame by a zero-phase complementary filter.

    ``angle = LP(accelerometer tilt) + HP(∫ gyro rate)`` with forward-backward Butterworth
    filters of the same corner and order, whose magnitudes add up to exactly one, so nothing is
    lost or counted twice and there is no phase lag. The accelerometer side sees the stroke's
    surge acceleration as a tilt of up to ~25°, but that is at the stroke rate and above and
    the low-pass removes it (by ``(f_c/f)^(2·order)``: ≈ 3e-3 at 16 spm for the defaults); the
    gyroscope side drifts with bias and its random walk, which are slow, and the high-pass of
    order 3 (two passes) removes constants, ramps and the integrated random walk. Offline only:
    it uses the future.

    Parameters
    ----------
    acc : array (n, 3)
        Specific force in a frame whose z axis is close to vertical on average (e.g. the hull
        frame from :func:`rowbayes.signal.mount_alignment`) [m/s²].
    gyro : array (n, 3)
        Angular rate in the same frame [rad/s].
    fs : float
        Sample rate [Hz] (uniform).
    crossover_hz : float
        Corner of both filters [Hz]; well below the lowest stroke rate (16 spm = 0.27 Hz).
    order : int
        Butterworth order of each pass.
    gyro_bias : array (3,), optional
        Subtracted first [rad/s]. A constant roll/pitch-rate bias is removed in any case: the
        ramp it puts into ∫rate is fitted against the accelerometer tilt (both angles are
        bounded, so a long-run trend of ∫rate can only be bias).

    Returns
    -------
    Tilt

    Notes
    -----
    The rates are converted to Euler-angle rates with the first-pass angles,
    φ̇ = p + (q sin φ + r cos φ) tan θ', θ̇' = q cos φ − r sin φ (θ' the aerospace pitch = −θ),
    so that yawing (turns) does not leak into roll and pitch; then the filter runs again.
    Large angles (> ~20°) need :func:`orientation` instead. The low-pass runs on block means at
    100 × ``crossover_hz`` and is interpolated back, which changes nothing below the crossover
    and keeps the filter cheap on long recordings.
    """
    acc, gyro = as_acc_gyro(acc, gyro, gyro_bias)
    n = acc.shape[0]
    # Channels as rows: every stage below is a pass over contiguous samples when the caller
    # holds them that way (rowbayes.signal.to_hull does).
    ax, ay, az = acc.T
    # sqrt, not hypot: cheaper, and the readers bound accelerations far below overflow
    tilt_acc = np.stack([np.arctan2(ay, az), np.arctan2(ax, np.sqrt(ay * ay + az * az))])
    u = np.linspace(-1.0, 1.0, n)
    uu = float(np.einsum("i,i->", u, u))  # einsum: BLAS's threads slow a dot on a loaded machine
    # The low-pass keeps < ~2 crossover_hz: run it on block means at ≥ 100 × crossover_hz
    # (10 Hz for the default) and interpolate back; the result is smooth at that scale.
    dec = max(1, int(fs / (100.0 * crossover_hz)))
    u_blocks = block_mean(u, dec, axis=-1)

    def fuse(rates: np.ndarray, with_rate: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        # angle = ∫rate + LP(tilt_acc − ∫rate), which equals LP(tilt_acc) + HP(∫rate) because
        # HP = 1 − LP for this pair; the difference is a slow drift plus the stroke-rate surge
        # contamination, so after removing its linear trend (the gyro bias, exactly) an even
        # extension at the ends is smooth and the edge transient stays small.
        ang = np.empty_like(rates)
        ang[:, 0] = 0.0
        np.cumsum(rates[:, 1:] + rates[:, :-1], axis=1, out=ang[:, 1:])
        ang *= 0.5 / fs
        d = tilt_acc - ang
        slope = np.einsum("ki,i->k", d, u) / uu
        mean = d.mean(axis=1)
        # Block means of d − trend, the trend's (it is linear in u) taken analytically.
        trend = mean[:, None] + slope[:, None] * u_blocks
        low = zero_phase_lowpass(
            block_mean(d, dec, axis=-1) - trend,
            fs / dec,
            crossover_hz,
            order,
            axis=1,
            padtype="even",
        )
        # The trend goes back with the low-passed part: interpolating a line is exact, and the
        # ends continue along it, so angle = ∫rate + trend + LP(d − trend) in one pass.
        du = 2.0 / max(n - 1, 1)  # u per sample
        angle = _upsample_centres(low + trend, dec, n, slope=slope * du)
        angle += ang
        if not with_rate:
            return angle, None
        low_rate = np.gradient(low, axis=1) * (fs / dec)
        rate = _upsample_centres(low_rate + (slope * du * fs)[:, None], dec, n)
        rate += rates
        return angle, rate

    p, q, r = gyro.T
    angles, _ = fuse(np.stack([p, -q]), with_rate=False)  # first pass: angles only
    phi, theta = angles
    # Euler-angle rates (aerospace pitch θ' = −θ); bow-up θ̇ = −θ̇'.
    sin_phi, cos_phi = np.sin(phi), np.cos(phi)
    roll_rate_e = p - (q * sin_phi + r * cos_phi) * np.tan(theta)
    pitch_rate_e = r * sin_phi - q * cos_phi
    angles, rates = fuse(np.stack([roll_rate_e, pitch_rate_e]))
    return Tilt(angles[0], angles[1], rates[0], rates[1])
