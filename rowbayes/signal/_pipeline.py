"""Raw hull IMU stream -> uniform hull-frame surge acceleration, pitch and pitch rate."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from ._mount import mount_alignment, to_hull
from ._preprocess import (
    _resample_rows,
    as_imu_arrays,
    clip_outliers,
    saturation_mask,
    static_bias,
    zero_phase_lowpass,
)

__all__ = ["HullSignals", "hull_signals"]


@dataclass(frozen=True)
class HullSignals:
    """Uniformly sampled hull-frame signals from :func:`hull_signals`.

    Attributes
    ----------
    t : array (n,)
        Uniform sample times [s] (the recording's clock).
    fs : float
        Sample rate [Hz].
    surge_acc : array (n,)
        Horizontal surge acceleration, gravity removed, forward positive [m/s²].
    pitch, pitch_rate : arrays (n,)
        Bow-up pitch relative to the mean trim [rad] and its rate [rad/s].
    roll, roll_rate : arrays (n,)
        Roll, port side up positive [rad], and its rate [rad/s].
    gap : bool array (n,)
        Samples interpolated across a gap longer than ``max_gap`` in the raw stream.
    saturated : bool array (n,)
        Samples next to a raw sample at the accelerometer's or gyroscope's range.
    R : array (3, 3)
        Sensor-to-hull rotation used, ``hull = R @ sensor``.
    report : dict
        What each stage did (see :func:`hull_signals`).
    """

    t: np.ndarray
    fs: float
    surge_acc: np.ndarray
    pitch: np.ndarray
    pitch_rate: np.ndarray
    roll: np.ndarray
    roll_rate: np.ndarray
    gap: np.ndarray
    saturated: np.ndarray
    R: np.ndarray
    report: dict = field(default_factory=dict)


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [deg] of the hull-to-sensor rotation R.T = Rz(yaw) Ry(pitch) Rx(roll)."""
    yaw, pitch, roll = Rotation.from_matrix(R.T).as_euler("ZYX", degrees=True)
    return float(roll), float(pitch), float(yaw)


def hull_signals(
    t,
    acc,
    gyro,
    fs: float = 100.0,
    *,
    R=None,
    forward=None,
    acc_range: float | None = None,
    gyro_range: float | None = None,
    clip_k: float = 8.0,
    max_gap: float = 0.1,
    orientation_method: Literal["complementary", "imufusion"] = "complementary",
    crossover_hz: float = 0.1,
    lowpass_hz: float | None = None,
    lever_arm: tuple[float, float] = (0.0, 0.0),
    saturated=None,
) -> HullSignals:
    """Hull surge acceleration, pitch and pitch rate from a raw 6-axis hull IMU stream.

    Stages, in order (each is a public function of :mod:`rowbayes.signal`):

    1. :func:`resample_uniform` onto ``fs``; :func:`gap_mask` and :func:`saturation_mask` on
       the raw stream, carried to the uniform grid.
    2. :func:`static_bias`: gyro bias from still segments (start/end at rest), if any.
    3. :func:`clip_outliers` per channel (median ± ``clip_k`` robust s.d.).
    4. :func:`mount_alignment` (unless ``R`` is given): up from mean gravity, forward from the
       surge-acceleration axis and its catch asymmetry.
    5. Orientation in the hull frame (:func:`tilt_complementary`, or :func:`orientation` with
       ``orientation_method="imufusion"``), 6. gravity removal and 7. hull-frame surge, pitch
       and pitch rate (:func:`to_hull`), then a zero-phase low-pass at ``lowpass_hz``.

    Parameters
    ----------
    t : array (n,)
        Raw sample times [s]; may be jittered, have dropped samples or repeats.
    acc : array (n, 3)
        Accelerometer, sensor frame, specific force (still: ``(0, 0, +9.81)``) [m/s²].
    gyro : array (n, 3)
        Gyroscope, sensor frame [rad/s].
    fs : float
        Output sample rate [Hz].
    R : array (3, 3), optional
        Known sensor-to-hull rotation; skips stage 4.
    forward : array (3,), optional
        Rough forward direction in the sensor frame, to fix the sign of the estimated forward
        axis (see :func:`mount_alignment`).
    acc_range, gyro_range : float, optional
        Sensor full scale [m/s²], [rad/s]; without them saturation is detected as runs at a
        channel's extreme value.
    clip_k : float
        Outlier clipping half-width [robust s.d.].
    max_gap : float
        Longest raw-sample spacing not flagged as a gap [s].
    orientation_method : ``"complementary"`` or ``"imufusion"``
    crossover_hz : float
        Complementary-filter corner [Hz].
    lowpass_hz : float or None
        Final zero-phase low-pass of the outputs [Hz]; None (default) keeps the full
        bandwidth, which :func:`rowbayes.strokes.detect_catches` times the catch at (a low-pass
        below ~25 Hz moves the surge minimum by 5–30 ms); :func:`rowbayes.strokes.segment`
        anti-aliases the curves itself.
    lever_arm : (float, float)
        Sensor position (forward, up) relative to the pitch axis [m], if known.
    saturated : bool array (n,), optional
        Raw samples already known to be saturated (e.g. :attr:`rowbayes.io.Recording.saturated`,
        found the same way); replaces the detection from ``acc_range`` and ``gyro_range``.

    Returns
    -------
    HullSignals
        With ``report`` keys: ``n_raw``, ``fs``, ``duration_s``, ``gap_samples``,
        ``max_gap_s``, ``saturated_samples``, ``bias_found``, ``gyro_bias``,
        ``still_samples``, ``clipped`` (per channel ax..gz), ``mount`` (``estimated`` or
        ``given``, ``rpy_deg``, ``anisotropy``, ``forward_asymmetry``), ``orientation``,
        ``crossover_hz``, ``lowpass_hz``, ``lever_arm``.
    """
    t_raw, acc, gyro = as_imu_arrays(t, acc, gyro)
    report: dict = {"n_raw": int(t_raw.size), "fs": float(fs)}
    # Every stage works on the six channels as rows (ax, ay, az, gx, gy, gz): contiguous passes.
    # The stages take (n, 3) arrays; they get transposed views of these rows, no copies.
    raw = np.concatenate([acc.T, gyro.T])

    # 1. Resample; keep track of which samples are interpolated across gaps or saturated.
    if saturated is None:
        saturated = saturation_mask(acc, acc_range) | saturation_mask(gyro, gyro_range)
    elif np.shape(saturated) != t_raw.shape:
        raise ValueError(f"saturated must have shape {t_raw.shape}, got {np.shape(saturated)}")
    res = _resample_rows(t_raw, raw, fs, max_gap, flag=saturated)
    t_u, gap, saturated = res.t, res.gap, res.flag
    report |= {
        "duration_s": float(t_u[-1] - t_u[0]),
        "gap_samples": int(np.count_nonzero(gap)),
        "max_gap_s": res.max_step,
        "saturated_samples": int(np.count_nonzero(saturated)),
    }

    # 2. Gyro bias from rest, where there is any.
    imu = res.x  # this function's own array (raw above, or the interpolated copy): in place
    sb = static_bias(t_u, imu[:3].T, imu[3:].T, fs=fs)
    if sb.found:
        imu[3:] -= sb.gyro_bias[:, None]
    report |= {
        "bias_found": sb.found,
        "gyro_bias": sb.gyro_bias.tolist(),
        "still_samples": int(sb.still.sum()),
    }

    # 3. Robust clipping of spikes (in place too).
    samples = imu.T  # (n, 6) view
    _, n_clip = clip_outliers(samples, clip_k, out=samples, return_counts=True)
    report["clipped"] = dict(
        zip(("ax", "ay", "az", "gx", "gy", "gz"), n_clip.tolist(), strict=True)
    )
    acc_u, gyro_u = imu[:3].T, imu[3:].T

    # 4. Mounting rotation; at rest the accelerometer is a cleaner up reference than the mean.
    if R is None:
        up = sb.acc_mean if sb.found else None
        R, info = mount_alignment(acc_u, fs, up=up, forward=forward, return_info=True)
        report["mount"] = {"estimated": True, **info}
    else:
        R = np.asarray(R, dtype=float)
        report["mount"] = {"estimated": False}
    report["mount"]["rpy_deg"] = _rpy(R)

    # 5.-7. Orientation, gravity removal, hull-frame channels.
    hm = to_hull(
        acc_u,
        gyro_u,
        R,
        fs,
        method=orientation_method,
        crossover_hz=crossover_hz,
        lever_arm=lever_arm,
    )
    out = [hm.surge_acc, hm.pitch, hm.pitch_rate, hm.roll, hm.roll_rate]
    if lowpass_hz is not None:
        out = list(zero_phase_lowpass(np.stack(out), fs, lowpass_hz, order=4, axis=1))
    report |= {
        "orientation": orientation_method,
        "crossover_hz": float(crossover_hz),
        "lowpass_hz": lowpass_hz,
        "lever_arm": tuple(lever_arm),
    }
    return HullSignals(
        t=t_u,
        fs=float(fs),
        surge_acc=out[0],
        pitch=out[1],
        pitch_rate=out[2],
        roll=out[3],
        roll_rate=out[4],
        gap=gap,
        saturated=saturated,
        R=R,
        report=report,
    )
