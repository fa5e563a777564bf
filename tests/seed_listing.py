"""The seed paper's own numpy code, transcribed: an independent reference implementation.

Test- and benchmark-only. ``rowbayes`` never imports this module; the tests import it to
check that the JAX simulator and IMU pipeline agree with the seed (to 1e-6 where the maths is
the same), and ``benchmarks/run.py`` times it as "the seed's numpy approach".

Source: the seed paper (``shared/seed/000_fe0dcfa6cd60f843.txt``), Appendix E:

* E.1 ``rowing_simulator.py``: :func:`_rk4_step`, :func:`_beta_pdf`, :func:`thrust_profile`,
  :func:`smooth_slide_trajectory`, :class:`BaselineParams`, :class:`MultibodyParams`,
  :func:`simulate_baseline`, :func:`simulate_multibody`, :func:`disturbance_metrics`;
* E.2 ``imu_analysis.py``: :class:`IMUData`, :func:`load_csv`, :func:`_butter_bandpass`,
  :func:`_butter_lowpass`, :func:`resample_to_uniform`, :func:`clip_outliers`,
  :func:`complementary_orientation`, :func:`segment_strokes`, :func:`_band_energy`,
  :func:`stroke_features`, :func:`disturbance_risk_index`, :func:`process_imu_csv`,
  :func:`summarize_risk`;
* E.3 ``run_all.py``: :func:`_steady_slice`, :func:`_mock_real_imu`, the Part I / Part II
  parameter sets of ``main()`` (:func:`run_all_baseline_params`,
  :func:`run_all_multibody_params`) and its grey-box SysID block (:func:`seed_sysid`);
* E.5 ``rowing_advanced_models.py``: :func:`_mock_real_imu_advanced` (the listing's
  ``_mock_real_imu``), :func:`_athlete_params`, :func:`_features_from_imu` and the cohort
  grid of its ``main()`` (:data:`ADVANCED_BLENDS`, :data:`ADVANCED_ALPHAS`,
  :func:`advanced_athlete`).

The arithmetic, the loops and the per-step Python function calls are kept as printed: the
per-sample Python-loop RK4 (which calls ``smooth_slide_trajectory`` and ``thrust_profile`` on
one-element arrays four times per step) is the point of the reference, so nothing here is
vectorised or sped up. Only the following differ from the printed text; each is marked
``# transcription:`` where it happens:

* page-break artefacts of the text extraction (repeated line numbers, broken lines) removed;
* ``typing.Dict``/``Tuple``/``Callable`` spelled ``dict``/``tuple``/``collections.abc`` (the
  project's ruff ``UP`` rules); unused imports (``resample``, ``Iterable``, ``Optional``,
  matplotlib) dropped;
* ``simulate_multibody`` returns ``"E_k": Ek`` but the printed function never defines ``Ek``
  (a ``NameError`` as printed; a line is lost around listing line 449). Reconstructed as the
  surge kinetic energy ``0.5 * (m_hull + m_crew) * v**2``, the mass of its momentum balance
  (equal to the baseline's ``0.5 * m_total * v**2`` for the listing's defaults);
* ``segment_strokes``'s last line is cut off in the text; it returns ``peaks[keep]``;
* E.5 ``_athlete_params`` lost its first lines (listing lines ~99-115); reconstructed, see
  its docstring.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from math import lgamma
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.fft import rfft, rfftfreq
from scipy.optimize import least_squares
from scipy.signal import butter, filtfilt, find_peaks

Array = NDArray[np.float64]


# =============================================================================================
# E.1 rowing_simulator.py
# =============================================================================================

# -----
# Utility functions
# -----


def _rk4_step(f: Callable[[float, Array], Array], t: float, y: Array, dt: float) -> Array:
    """One step of classic RK4."""
    k1 = f(t, y)
    k2 = f(t + 0.5 * dt, y + 0.5 * dt * k1)
    k3 = f(t + 0.5 * dt, y + 0.5 * dt * k2)
    k4 = f(t + dt, y + dt * k3)
    return y + (dt / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def _beta_pdf(u: Array, a: float, b: float) -> Array:
    """Beta PDF on (0,1) without SciPy (for Overleaf-friendly code listings).

    Uses log-gamma for numerical stability.
    """
    # transcription: the listing imports lgamma inside the function; imported at the top here.
    u = np.clip(u, 1e-9, 1 - 1e-9)
    logB = lgamma(a) + lgamma(b) - lgamma(a + b)
    return np.exp((a - 1) * np.log(u) + (b - 1) * np.log(1 - u) - logB)


def thrust_profile(
    t: float,
    T: float,
    drive_fraction: float,
    kind: Literal["square", "sine", "beta"] = "beta",
    F_peak: float = 3000.0,
    sine_gamma: float = 2.0,
    beta_a: float = 2.5,
    beta_b: float = 3.0,
) -> float:
    """Periodic thrust forcing F_thrust(t).

    Parameters
    ----------
    T : stroke period [s]
    drive_fraction : drive duty cycle delta
    kind : 'square'/'sine'/'beta'
    F_peak : scale parameter. For beta/sine this is *approximately* peak.

    Notes
    -----
    - Square: constant F_peak during drive.
    - Sine: F_peak * sin(pi*phi/delta)^gamma on drive.
    - Beta: scaled beta PDF on drive, normalized so max equals ~F_peak.
    """
    phi = (t % T) / T
    if phi >= drive_fraction:
        return 0.0

    u = phi / drive_fraction  # map drive to [0,1]

    if kind == "square":
        return float(F_peak)
    if kind == "sine":
        return float(F_peak * (np.sin(np.pi * u) ** sine_gamma))
    if kind == "beta":
        # scale beta pdf to have approximate peak 1, then multiply
        # a,b>1 so peak is interior.
        a, b = beta_a, beta_b
        # mode of beta
        mode = (a - 1) / (a + b - 2)
        peak_val = _beta_pdf(np.array([mode]), a, b)[0]
        val = _beta_pdf(np.array([u]), a, b)[0] / peak_val
        return float(F_peak * val)

    raise ValueError(f"Unknown thrust kind: {kind}")


def smooth_slide_trajectory(
    phi: Array,
    drive_fraction: float,
    s_max: float = 0.85,
    recovery_shape: Literal["cosine", "poly", "blend"] = "cosine",
    recovery_blend: float = 0.0,
) -> tuple[Array, Array, Array]:
    """Prescribed slide displacement s(phi) with smooth velocity/acceleration.

    Convention: s=0 at catch, increases during drive toward finish.

    Parameters
    ----------
    phi : stroke phase in [0,1)
    drive_fraction : delta
    s_max : max seat travel [m]

    Returns
    -------
    s, s_dot_phase, s_ddot_phase
        Derivatives are w.r.t phase (not time). Convert using
        s_dot = (1/T) * ds/dphi and s_ddot = (1/T^2) * d2s/dphi2.
    """
    s = np.zeros_like(phi)
    ds = np.zeros_like(phi)
    d2s = np.zeros_like(phi)

    # Drive: smooth rise 0 -> s_max using half cosine.
    drive = phi < drive_fraction
    u = np.zeros_like(phi)
    u[drive] = phi[drive] / drive_fraction

    s[drive] = 0.5 * s_max * (1 - np.cos(np.pi * u[drive]))
    ds[drive] = 0.5 * s_max * (np.pi / drive_fraction) * np.sin(np.pi * u[drive])
    d2s[drive] = 0.5 * s_max * (np.pi / drive_fraction) ** 2 * np.cos(np.pi * u[drive])

    # Recovery: return s_max -> 0
    rec = ~drive
    ur = np.zeros_like(phi)
    ur[rec] = (phi[rec] - drive_fraction) / (1 - drive_fraction)

    def _cosine_rec(u: Array) -> tuple[Array, Array, Array]:
        s_r = 0.5 * s_max * (1 + np.cos(np.pi * u))
        ds_r = -0.5 * s_max * (np.pi / (1 - drive_fraction)) * np.sin(np.pi * u)
        d2s_r = -0.5 * s_max * (np.pi / (1 - drive_fraction)) ** 2 * np.cos(np.pi * u)
        return s_r, ds_r, d2s_r

    def _poly_rec(u: Array) -> tuple[Array, Array, Array]:
        # 5th-order smoothstep for position, with analytic derivatives.
        # p(0)=1, p(1)=0
        p = 1 - (10 * u**3 - 15 * u**4 + 6 * u**5)
        dp = -(30 * u**2 - 60 * u**3 + 30 * u**4)
        d2p = -(60 * u - 180 * u**2 + 120 * u**3)
        s_r = s_max * p
        ds_r = s_max * dp / (1 - drive_fraction)
        d2s_r = s_max * d2p / (1 - drive_fraction) ** 2
        return s_r, ds_r, d2s_r

    if recovery_shape == "cosine":
        s_r, ds_r, d2s_r = _cosine_rec(ur[rec])
    elif recovery_shape == "poly":
        s_r, ds_r, d2s_r = _poly_rec(ur[rec])
    elif recovery_shape == "blend":
        w = float(np.clip(recovery_blend, 0.0, 1.0))
        s_c, ds_c, d2s_c = _cosine_rec(ur[rec])
        s_p, ds_p, d2s_p = _poly_rec(ur[rec])
        s_r = (1 - w) * s_c + w * s_p
        ds_r = (1 - w) * ds_c + w * ds_p
        d2s_r = (1 - w) * d2s_c + w * d2s_p
    else:
        raise ValueError("Unknown recovery_shape")

    s[rec] = s_r
    ds[rec] = ds_r
    d2s[rec] = d2s_r

    return s, ds, d2s


# -----
# Parameter sets
# -----


@dataclass
class BaselineParams:
    m_total: float = 750.0
    k_drag: float = 40.0

    # Stroke
    stroke_rate_spm: float = 30.0
    drive_fraction: float = 0.45

    # Thrust
    thrust_kind: Literal["square", "sine", "beta"] = "beta"
    F_peak: float = 3000.0
    sine_gamma: float = 2.0
    beta_a: float = 2.5
    beta_b: float = 3.0


@dataclass
class MultibodyParams(BaselineParams):
    # Mass split (hull+riggers vs crew)
    m_hull: float = 250.0
    m_crew: float = 500.0

    # Slide motion
    s_max: float = 0.85
    recovery_shape: Literal["cosine", "poly", "blend"] = "cosine"
    recovery_blend: float = 0.0

    # Pitch surrogate
    Iyy: float = 1200.0  # kg m^2 (effective)
    k_theta: float = 5.0e4  # N m / rad
    c_theta: float = 2.5e3  # N m s / rad
    k_trim: float = 1.8e4  # N m / m, torque per slide displacement

    # Drag augmentation due to pitch
    # multiplier: k_drag_eff = k_drag * (1 + alpha*theta^2 + beta*omega^2)
    alpha_pitch: float = 2.5
    beta_pitchrate: float = 0.15

    # IMU sensor location in hull coordinates (x forward, z up)
    imu_x: float = 0.0
    imu_z: float = 0.25


# -----
# Simulation engines
# -----


def simulate_baseline(
    p: BaselineParams,
    t_end: float = 20.0,
    dt: float = 1e-3,
    v0: float = 0.0,
) -> dict[str, Array]:
    """Simulate baseline 1D surge ODE."""

    T = 60.0 / p.stroke_rate_spm

    def f(t: float, y: Array) -> Array:
        v = y[0]
        F = thrust_profile(
            t,
            T=T,
            drive_fraction=p.drive_fraction,
            kind=p.thrust_kind,
            F_peak=p.F_peak,
            sine_gamma=p.sine_gamma,
            beta_a=p.beta_a,
            beta_b=p.beta_b,
        )
        Fd = p.k_drag * v * abs(v)
        dv = (F - Fd) / p.m_total
        return np.array([dv], dtype=np.float64)

    n = int(np.floor(t_end / dt)) + 1
    t = np.linspace(0.0, t_end, n)
    y = np.zeros((n, 1), dtype=np.float64)
    y[0, 0] = v0

    for i in range(n - 1):
        y[i + 1] = _rk4_step(f, t[i], y[i], dt)

    v = y[:, 0]
    a = np.gradient(v, dt)
    x = np.cumsum(v) * dt

    F = np.array(
        [
            thrust_profile(
                ti,
                T=T,
                drive_fraction=p.drive_fraction,
                kind=p.thrust_kind,
                F_peak=p.F_peak,
                sine_gamma=p.sine_gamma,
                beta_a=p.beta_a,
                beta_b=p.beta_b,
            )
            for ti in t
        ],
        dtype=np.float64,
    )
    Fd = p.k_drag * v * np.abs(v)

    # Energy accounting
    P_in = F * v
    P_drag = Fd * v
    E_in = np.cumsum(P_in) * dt
    E_drag = np.cumsum(P_drag) * dt
    Ek = 0.5 * p.m_total * v**2

    return {
        "t": t,
        "x": x,
        "v": v,
        "a": a,
        "F_thrust": F,
        "F_drag": Fd,
        "E_in": E_in,
        "E_drag": E_drag,
        "E_k": Ek,
        "T": np.array([T], dtype=np.float64),
    }


def simulate_multibody(
    p: MultibodyParams,
    t_end: float = 20.0,
    dt: float = 1e-3,
    v0: float = 0.0,
    theta0: float = 0.0,
    omega0: float = 0.0,
) -> dict[str, Array]:
    """Simulate surge + slide-coupling + pitch surrogate."""

    T = 60.0 / p.stroke_rate_spm

    # state y = [v, theta, omega]
    # slide trajectory is prescribed by phase.

    def effective_k_drag(v: float, theta: float, omega: float) -> float:
        return p.k_drag * (1.0 + p.alpha_pitch * theta**2 + p.beta_pitchrate * omega**2)

    def f(t: float, y: Array) -> Array:
        v, theta, omega = float(y[0]), float(y[1]), float(y[2])

        # Stroke phase
        phi = (t % T) / T
        s, ds_dphi, d2s_dphi2 = smooth_slide_trajectory(
            np.array([phi]),
            drive_fraction=p.drive_fraction,
            s_max=p.s_max,
            recovery_shape=p.recovery_shape,
            recovery_blend=p.recovery_blend,
        )
        s = float(s[0])
        s_dot = float(ds_dphi[0] / T)  # noqa: F841  (computed, unused, as in the listing)
        s_ddot = float(d2s_dphi2[0] / (T**2))

        # Forces
        F = thrust_profile(
            t,
            T=T,
            drive_fraction=p.drive_fraction,
            kind=p.thrust_kind,
            F_peak=p.F_peak,
            sine_gamma=p.sine_gamma,
            beta_a=p.beta_a,
            beta_b=p.beta_b,
        )
        k_eff = effective_k_drag(v, theta, omega)
        Fd = k_eff * v * abs(v)

        # Momentum balance with internal acceleration term
        m_total = p.m_hull + p.m_crew
        dv = (F - Fd - p.m_crew * s_ddot) / m_total

        # Pitch surrogate dynamics
        M_trim = p.k_trim * (s - 0.5 * p.s_max)  # centered about mid-slide
        domega = (M_trim - p.k_theta * theta - p.c_theta * omega) / p.Iyy
        dtheta = omega

        return np.array([dv, dtheta, domega], dtype=np.float64)

    n = int(np.floor(t_end / dt)) + 1
    t = np.linspace(0.0, t_end, n)
    y = np.zeros((n, 3), dtype=np.float64)
    y[0] = np.array([v0, theta0, omega0], dtype=np.float64)

    for i in range(n - 1):
        y[i + 1] = _rk4_step(f, t[i], y[i], dt)

    v = y[:, 0]
    theta = y[:, 1]
    omega = y[:, 2]
    a = np.gradient(v, dt)
    x = np.cumsum(v) * dt

    # Slide time series
    phi = (t % T) / T
    s, ds_dphi, d2s_dphi2 = smooth_slide_trajectory(
        phi,
        drive_fraction=p.drive_fraction,
        s_max=p.s_max,
        recovery_shape=p.recovery_shape,
        recovery_blend=p.recovery_blend,
    )
    s_dot = ds_dphi / T
    s_ddot = d2s_dphi2 / (T**2)

    F = np.array(
        [
            thrust_profile(
                ti,
                T=T,
                drive_fraction=p.drive_fraction,
                kind=p.thrust_kind,
                F_peak=p.F_peak,
                sine_gamma=p.sine_gamma,
                beta_a=p.beta_a,
                beta_b=p.beta_b,
            )
            for ti in t
        ],
        dtype=np.float64,
    )

    k_eff = p.k_drag * (1.0 + p.alpha_pitch * theta**2 + p.beta_pitchrate * omega**2)
    Fd = k_eff * v * np.abs(v)

    # Energy accounting
    P_in = F * v
    P_drag = Fd * v
    E_in = np.cumsum(P_in) * dt
    E_drag = np.cumsum(P_drag) * dt

    # Internal "check" power proxy from crew acceleration term
    # (This is not metabolic cost; it's the inertial power transfer between crew/hull.)
    P_internal = -p.m_crew * s_ddot * v
    E_internal = np.cumsum(P_internal) * dt
    # transcription: the printed function returns "E_k": Ek without ever defining Ek (a
    # NameError as printed; a line is lost here). Reconstructed as the surge kinetic energy
    # with the momentum balance's mass (= 0.5 * p.m_total * v**2 for the listing defaults).
    Ek = 0.5 * (p.m_hull + p.m_crew) * v**2

    # Synthetic IMU at a hull-mounted point (x,z) in body frame with pitch theta
    # In 2D (surge + pitch): sensor acceleration in inertial frame:
    # a_sensor = a_surge * i_hat + alpha x r terms from pitch.
    # We approximate: ax ~ a + (-omega^2 * x) + (-domega * z)???
    # Using planar rigid body kinematics with rotation about y-axis.
    domega = np.gradient(omega, dt)
    ax_body = a - (omega**2) * p.imu_x - domega * p.imu_z
    az_body = -(omega**2) * p.imu_z + domega * p.imu_x

    # Add gravity in body coordinates (pitch rotates gravity)
    g = 9.80665
    # gravity components in body frame for pitch theta (x forward, z up)
    g_x = -g * np.sin(theta)
    g_z = -g * np.cos(theta)
    ax_meas = ax_body + g_x
    az_meas = az_body + g_z

    # Provide a minimal IMU: ax, az, gyro_y
    imu = {
        "t": t,
        "ax": ax_meas,
        "ay": np.zeros_like(t),
        "az": az_meas,
        "gx": np.zeros_like(t),
        "gy": omega,
        "gz": np.zeros_like(t),
    }

    return {
        "t": t,
        "x": x,
        "v": v,
        "a": a,
        "theta": theta,
        "omega": omega,
        "s": s,
        "s_dot": s_dot,
        "s_ddot": s_ddot,
        "F_thrust": F,
        "F_drag": Fd,
        "k_drag_eff": k_eff,
        "E_in": E_in,
        "E_drag": E_drag,
        "E_internal": E_internal,
        "E_k": Ek,
        "imu": imu,
        "T": np.array([T], dtype=np.float64),
    }


def disturbance_metrics(sim: dict[str, Array], dt: float) -> dict[str, float]:
    """Compute a small set of disturbance/loss metrics from a simulation."""
    v = sim["v"]
    a = sim["a"]
    theta = sim.get("theta", np.zeros_like(v))
    omega = sim.get("omega", np.zeros_like(v))

    v_mean = float(np.mean(v[int(0.2 * len(v)) :]))
    v_std = float(np.std(v[int(0.2 * len(v)) :]))

    # Excess drag power compared to constant-speed reference
    Fd = sim["F_drag"]
    P_drag = Fd * v
    P_ref = float(np.mean(P_drag[int(0.2 * len(v)) :]))

    # roughness (jerk RMS)
    jerk = np.gradient(a, dt)

    return {
        "v_mean": v_mean,
        "v_std": v_std,
        "cv_v": v_std / max(v_mean, 1e-9),
        "jerk_rms": float(np.sqrt(np.mean(jerk**2))),
        "theta_rms": float(np.sqrt(np.mean(theta**2))),
        "omega_rms": float(np.sqrt(np.mean(omega**2))),
        "drag_power_mean": P_ref,
    }


# =============================================================================================
# E.2 imu_analysis.py
# =============================================================================================

G = 9.80665


@dataclass
class IMUData:
    t: np.ndarray
    a: np.ndarray  # shape (N,3)
    w: np.ndarray  # shape (N,3)


def load_csv(path: str, delimiter: str = ",") -> IMUData:
    """Load an IMU CSV with columns: t, ax, ay, az, gx, gy, gz."""
    raw = np.genfromtxt(path, delimiter=delimiter, names=True)
    t = np.asarray(raw["t"], dtype=float)
    a = np.vstack([raw["ax"], raw["ay"], raw["az"]]).T.astype(float)
    w = np.vstack([raw["gx"], raw["gy"], raw["gz"]]).T.astype(float)
    # Drop NaNs
    ok = np.isfinite(t) & np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(w), axis=1)
    t, a, w = t[ok], a[ok], w[ok]
    # Enforce monotonic time
    order = np.argsort(t)
    return IMUData(t=t[order], a=a[order], w=w[order])


def _butter_bandpass(low_hz: float, high_hz: float, fs: float, order: int = 4):
    nyq = 0.5 * fs
    low = max(low_hz / nyq, 1e-6)
    high = min(high_hz / nyq, 0.999999)
    return butter(order, [low, high], btype="band")


def _butter_lowpass(cut_hz: float, fs: float, order: int = 4):
    nyq = 0.5 * fs
    cut = min(cut_hz / nyq, 0.999999)
    return butter(order, cut, btype="low")


def resample_to_uniform(imu: IMUData, fs: float) -> IMUData:
    """Resample to uniform sample rate fs (Hz)."""
    t0, tf = float(imu.t[0]), float(imu.t[-1])
    n = int(np.floor((tf - t0) * fs)) + 1
    t_u = t0 + np.arange(n) / fs
    # Interpolate each channel
    a_u = np.column_stack([np.interp(t_u, imu.t, imu.a[:, i]) for i in range(3)])
    w_u = np.column_stack([np.interp(t_u, imu.t, imu.w[:, i]) for i in range(3)])
    return IMUData(t=t_u, a=a_u, w=w_u)


def clip_outliers(x: np.ndarray, k: float = 6.0) -> np.ndarray:
    """Soft clip using median absolute deviation."""
    med = np.median(x, axis=0)
    mad = np.median(np.abs(x - med), axis=0) + 1e-12
    z = (x - med) / (1.4826 * mad)
    return med + np.clip(z, -k, k) * (1.4826 * mad)


def complementary_orientation(
    a: np.ndarray,
    w: np.ndarray,
    fs: float,
    alpha: float = 0.02,
) -> tuple[np.ndarray, np.ndarray]:
    """Estimate orientation (roll, pitch) and gravity-compensated acceleration.

    We use a minimal complementary filter:
        - Integrate gyro to get roll/pitch
        - Correct slowly toward accel-derived roll/pitch

    Returns:
        euler: (N,2) roll,pitch in radians
        a_lin: (N,3) linear acceleration in the sensor frame (gravity removed)

    Assumes the dominant acceleration direction over long windows is gravity.
    """
    dt = 1.0 / fs
    N = a.shape[0]
    roll = np.zeros(N)
    pitch = np.zeros(N)

    # Initialize from accelerometer
    ax0, ay0, az0 = a[0]
    roll[0] = np.arctan2(ay0, az0)
    pitch[0] = np.arctan2(-ax0, np.sqrt(ay0**2 + az0**2))

    for k in range(1, N):
        gx, gy, gz = w[k]
        # Small-angle integration (good for modest angles)
        roll_g = roll[k - 1] + gx * dt
        pitch_g = pitch[k - 1] + gy * dt

        ax, ay, az = a[k]
        roll_a = np.arctan2(ay, az)
        pitch_a = np.arctan2(-ax, np.sqrt(ay**2 + az**2))

        roll[k] = (1 - alpha) * roll_g + alpha * roll_a
        pitch[k] = (1 - alpha) * pitch_g + alpha * pitch_a

    # Estimate gravity in sensor frame from roll/pitch
    # g_s = R^T * [0,0,g] with yaw neglected
    g_s = np.zeros_like(a)
    cr = np.cos(roll)
    sr = np.sin(roll)
    cp = np.cos(pitch)
    sp = np.sin(pitch)

    # With yaw=0, gravity in sensor frame:
    # gx = -g*sp
    # gy = g*sr*cp
    # gz = g*cr*cp
    g_s[:, 0] = -G * sp
    g_s[:, 1] = G * sr * cp
    g_s[:, 2] = G * cr * cp

    a_lin = a - g_s
    euler = np.column_stack([roll, pitch])
    return euler, a_lin


def segment_strokes(
    t: np.ndarray,
    a_lin: np.ndarray,
    fs: float,
    expected_rate_spm: tuple[float, float] = (16.0, 44.0),
) -> np.ndarray:
    """Return indices of stroke boundaries (catch-like events).

    A robust proxy for drive onset is a peak in the bandpassed linear acceleration
    magnitude.

    Returns
    -------
    idx : array of indices into t marking catch events.
    """
    amag = np.sqrt(np.sum(a_lin**2, axis=1))

    # Bandpass around stroke frequency range
    f_lo = expected_rate_spm[0] / 60.0
    f_hi = expected_rate_spm[1] / 60.0
    b, a = _butter_bandpass(0.6 * f_lo, 3.0 * f_hi, fs, order=3)
    z = filtfilt(b, a, amag)

    # Peak distance in samples
    min_period = 60.0 / expected_rate_spm[1]
    max_period = 60.0 / expected_rate_spm[0]
    min_dist = int(0.6 * min_period * fs)

    # Adaptive threshold: robust scale
    thr = np.median(z) + 0.8 * np.std(z)
    peaks, _ = find_peaks(z, height=thr, distance=min_dist)

    # Remove peaks that imply unrealistic periods
    if peaks.size < 3:
        return peaks

    # Keep peaks with plausible intervals
    dt_peaks = np.diff(t[peaks])
    ok = (dt_peaks > 0.6 * min_period) & (dt_peaks < 1.4 * max_period)
    # Always keep the first peak
    keep = np.concatenate([[True], ok])
    # transcription: this last line is cut off in the text.
    return peaks[keep]


def _band_energy(x: np.ndarray, fs: float, f1: float, f2: float) -> float:
    X = np.abs(rfft(x)) ** 2
    f = rfftfreq(x.size, d=1.0 / fs)
    m = (f >= f1) & (f <= f2)
    return float(X[m].sum() / (X.sum() + 1e-12))


def stroke_features(
    t: np.ndarray,
    a_lin: np.ndarray,
    w: np.ndarray,
    euler_rp: np.ndarray,
    idx: np.ndarray,
    fs: float,
) -> dict[str, np.ndarray]:
    """Compute per-stroke feature vectors."""
    if idx.size < 2:
        return {}

    feats = {
        "dt": [],
        "a_rms": [],
        "a_jerk_rms": [],
        "pitch_rms": [],
        "pitch_rate_rms": [],
        "hi_freq_energy": [],
        "gyro_hi_energy": [],
    }

    for k in range(idx.size - 1):
        i0, i1 = int(idx[k]), int(idx[k + 1])
        if i1 <= i0 + 5:
            continue
        tt = t[i0:i1]
        aa = a_lin[i0:i1]
        ww = w[i0:i1]
        pitch = euler_rp[i0:i1, 1]

        dt = float(tt[-1] - tt[0])
        feats["dt"].append(dt)

        amag = np.sqrt(np.sum(aa**2, axis=1))
        feats["a_rms"].append(float(np.sqrt(np.mean(amag**2))))

        jerk = np.gradient(amag, 1.0 / fs)
        feats["a_jerk_rms"].append(float(np.sqrt(np.mean(jerk**2))))

        feats["pitch_rms"].append(float(np.sqrt(np.mean(pitch**2))))
        feats["pitch_rate_rms"].append(float(np.sqrt(np.mean(ww[:, 1] ** 2))))

        # Energy in high-frequency band (proxy for abrupt motion)
        feats["hi_freq_energy"].append(_band_energy(amag - amag.mean(), fs, 2.5, 10.0))
        feats["gyro_hi_energy"].append(_band_energy(ww[:, 1] - ww[:, 1].mean(), fs, 2.5, 10.0))

    return {k: np.asarray(v) for k, v in feats.items()}


def disturbance_risk_index(features: dict[str, np.ndarray]) -> np.ndarray:
    """Composite disturbance risk index per stroke.

    This is a dimensionless, z-scored combination of:
        - acceleration jerk (abrupt internal motion)
        - pitch RMS (attitude disturbance)
        - high-frequency energy (vibration/instability)

    Lower is "smoother".
    """
    if not features:
        return np.array([])

    comps = [
        features["a_jerk_rms"],
        features["pitch_rms"],
        features["hi_freq_energy"],
        features["gyro_hi_energy"],
    ]

    Z = []
    for x in comps:
        mu = np.mean(x)
        sd = np.std(x) + 1e-12
        Z.append((x - mu) / sd)
    Z = np.vstack(Z).T

    # Weights can be tuned or estimated; default equal.
    w = np.array([0.35, 0.35, 0.15, 0.15])
    return Z @ w


def process_imu_csv(
    path: str,
    fs: float = 100.0,
    expected_rate_spm: tuple[float, float] = (16.0, 44.0),
) -> dict[str, object]:
    """Full pipeline: load, resample, filter, segment, features."""
    imu = load_csv(path)
    imu = resample_to_uniform(imu, fs=fs)
    imu = IMUData(
        t=imu.t,
        a=clip_outliers(imu.a, k=8.0),
        w=clip_outliers(imu.w, k=8.0),
    )

    euler, a_lin = complementary_orientation(imu.a, imu.w, fs=fs, alpha=0.03)
    idx = segment_strokes(imu.t, a_lin, fs=fs, expected_rate_spm=expected_rate_spm)
    feats = stroke_features(imu.t, a_lin, imu.w, euler, idx, fs=fs)
    R = disturbance_risk_index(feats)

    out = {
        "t": imu.t,
        "a_raw": imu.a,
        "w": imu.w,
        "euler_rp": euler,
        "a_lin": a_lin,
        "stroke_idx": idx,
        "features": feats,
        "risk": R,
    }

    return out


def summarize_risk(risk: np.ndarray) -> dict[str, float]:
    if risk.size == 0:
        return {"risk_mean": float("nan"), "risk_std": float("nan"), "risk_p90": float("nan")}
    return {
        "risk_mean": float(np.mean(risk)),
        "risk_std": float(np.std(risk)),
        "risk_p90": float(np.quantile(risk, 0.90)),
    }


# =============================================================================================
# E.3 run_all.py
# =============================================================================================


def _steady_slice(t: np.ndarray, frac_discard: float = 0.35) -> slice:
    i0 = int(frac_discard * len(t))
    return slice(i0, len(t))


def _mock_real_imu(imu: dict, seed: int = 7) -> dict:
    """Return a corrupted copy of IMU streams (bias + random-walk drift + noise)."""
    rng = np.random.default_rng(seed)
    t = imu["t"]
    dt = float(np.median(np.diff(t)))

    # Noise levels: modest, plausible for consumer-grade IMUs
    sigma_a = 0.20  # m/s^2
    sigma_g = 0.015  # rad/s

    # Bias + drift (random walk)
    bias_ax = rng.normal(0.0, 0.15)
    bias_az = rng.normal(0.0, 0.15)
    bias_gy = rng.normal(0.0, 0.01)

    # rw_ax is drawn (it advances the generator) but never used: the listing adds rw_az to ax
    # below, so ax and az share one random walk. A bug in the listing, kept on purpose.
    rw_ax = np.cumsum(rng.normal(0.0, 0.02, size=len(t))) * np.sqrt(dt)  # noqa: F841
    rw_az = np.cumsum(rng.normal(0.0, 0.02, size=len(t))) * np.sqrt(dt)
    rw_gy = np.cumsum(rng.normal(0.0, 0.002, size=len(t))) * np.sqrt(dt)

    ax = imu["ax"] + bias_ax + rw_az + rng.normal(0.0, sigma_a, size=len(t))  # (sic) rw_az
    az = imu["az"] + bias_az + rw_az + rng.normal(0.0, sigma_a, size=len(t))
    gy = imu["gy"] + bias_gy + rw_gy + rng.normal(0.0, sigma_g, size=len(t))

    out = dict(imu)
    out["ax"] = ax
    out["az"] = az
    out["gy"] = gy
    out["label"] = "mock_real"
    return out


def run_all_baseline_params() -> BaselineParams:
    """Part I parameters of ``run_all.main()`` (listing lines 85-94)."""
    return BaselineParams(
        m_total=750.0,
        k_drag=40.0,
        stroke_rate_spm=30.0,
        drive_fraction=0.45,
        thrust_kind="beta",
        F_peak=3200.0,
        beta_a=2.6,
        beta_b=3.2,
    )


def run_all_multibody_params() -> MultibodyParams:
    """Part II parameters of ``run_all.main()`` (listing lines 160-173)."""
    p = run_all_baseline_params()
    return MultibodyParams(
        **p.__dict__,
        m_hull=250.0,
        m_crew=500.0,
        s_max=0.85,
        recovery_shape="blend",
        recovery_blend=0.25,
        Iyy=1200.0,
        k_theta=5.0e4,
        c_theta=2.5e3,
        k_trim=1.8e4,
        alpha_pitch=2.5,
        beta_pitchrate=0.15,
    )


def seed_sysid(
    imu_real: dict,
    mp: MultibodyParams,
    sl: slice | None = None,
    *,
    step: int = 5,
    dt: float = 4e-3,
    q0: tuple[float, float] = (1.5, 1.0e4),
    max_nfev: int = 6,
) -> dict[str, object]:
    """The grey-box SysID block of ``run_all.main()`` (listing lines 240-283) as a function.

    Fits (alpha_pitch, k_trim) of ``mp`` to the ``ax`` and ``gy`` streams of ``imu_real`` by
    ``least_squares(residual, q0, bounds=bounds, max_nfev=6)``; each residual re-simulates
    from rest to the window's end at ``dt`` and samples the model IMU at the window's times.

    Parameters
    ----------
    imu_real : the (mock) measured IMU dict, with keys ``t``, ``ax``, ``gy``.
    mp : the multibody parameters the fit starts from (``run_all``: its Part II ``mp``).
    sl : the fit window into ``imu_real``; default ``_steady_slice(imu_real["t"], 0.35)``
        (``run_all``: ``sl2``, the last 65 % of ``mout["t"]``).
    step, dt, q0, max_nfev : the listing's 5, 4e-3 s, [1.5, 1.0e4] and 6.

    Returns
    -------
    dict with ``alpha_hat``, ``ktrim_hat``, ``res`` (the ``OptimizeResult``), ``t_fit``,
    ``ax_meas``, ``gy_meas``, ``ax_hat``, ``gy_hat`` (the model at the estimate).
    """
    if sl is None:
        sl = _steady_slice(imu_real["t"], 0.35)
    t_fit = imu_real["t"][sl]
    ax_meas = imu_real["ax"][sl]
    gy_meas = imu_real["gy"][sl]

    # Downsample for faster fitting
    t_fit = t_fit[::step]
    ax_meas = ax_meas[::step]
    gy_meas = gy_meas[::step]

    def simulate_for_params(alpha_pitch: float, k_trim: float) -> tuple[np.ndarray, np.ndarray]:
        mpi = replace(mp, alpha_pitch=float(alpha_pitch), k_trim=float(k_trim))
        so = simulate_multibody(mpi, t_end=float(t_fit[-1]), dt=dt)
        # Align by truncation
        t0 = so["t"]
        imu0 = so["imu"]
        # sample at t_fit indices using nearest
        # (the listing's comment says "nearest"; searchsorted gives the left insertion point)
        idx = np.searchsorted(t0, t_fit)
        idx = np.clip(idx, 0, len(t0) - 1)
        return imu0["ax"][idx], imu0["gy"][idx]

    def residual(q: np.ndarray) -> np.ndarray:
        alpha, ktrim = q
        ax_hat, gy_hat = simulate_for_params(alpha, ktrim)
        # Normalize residual components to balance units
        r1 = (ax_hat - ax_meas) / 0.5
        r2 = (gy_hat - gy_meas) / 0.05
        return np.concatenate([r1, r2])

    q0_arr = np.array(q0, dtype=float)
    bounds = (
        np.array([0.0, 1.0e3], dtype=float),
        np.array([10.0, 6.0e4], dtype=float),
    )

    res = least_squares(residual, q0_arr, bounds=bounds, max_nfev=max_nfev)
    alpha_hat, ktrim_hat = res.x

    ax_hat, gy_hat = simulate_for_params(alpha_hat, ktrim_hat)
    return {
        "alpha_hat": float(alpha_hat),
        "ktrim_hat": float(ktrim_hat),
        "res": res,
        "t_fit": t_fit,
        "ax_meas": ax_meas,
        "gy_meas": gy_meas,
        "ax_hat": ax_hat,
        "gy_hat": gy_hat,
    }


# =============================================================================================
# E.5 rowing_advanced_models.py
# =============================================================================================


def _mock_real_imu_advanced(imu: dict[str, np.ndarray], seed: int = 7) -> dict[str, np.ndarray]:
    """Corrupt synthetic IMU with bias/drift/noise to mimic field recordings.

    (E.5's ``_mock_real_imu``: fixed biases, smaller drift, and no ``label`` key.)
    """
    rng = np.random.default_rng(seed)
    t = imu["t"]
    dt = float(np.mean(np.diff(t)))

    sigma_a = 0.25
    sigma_g = 0.018
    bias_ax = 0.12
    bias_az = -0.08
    bias_g = 0.004

    rw_ax = np.cumsum(rng.normal(0.0, 0.008, size=len(t))) * np.sqrt(dt)
    rw_az = np.cumsum(rng.normal(0.0, 0.008, size=len(t))) * np.sqrt(dt)
    rw_g = np.cumsum(rng.normal(0.0, 0.00035, size=len(t))) * np.sqrt(dt)

    ax = imu["ax"] + bias_ax + rw_ax + rng.normal(0.0, sigma_a, size=len(t))
    az = imu["az"] + bias_az + rw_az + rng.normal(0.0, sigma_a, size=len(t))
    gy = imu["gy"] + bias_g + rw_g + rng.normal(0.0, sigma_g, size=len(t))

    out = dict(imu)
    out["ax"] = ax
    out["az"] = az
    out["gy"] = gy
    return out


def _athlete_params(seed: int, blend: float, alpha_pitch: float) -> MultibodyParams:
    """One synthetic athlete of the E.5 cohort.

    transcription: the listing's lines ~99-115 (the ``def`` line and the start of the body)
    are missing from the text; only the ``MultibodyParams(**p.__dict__, ...)`` tail survives.
    The module docstring of E.5 says the cohort has "slight random variation in stroke rate
    and peak force", and the tail needs a ``BaselineParams`` ``p``. Reconstructed as
    ``run_all``'s Part I parameters (F_peak 3200 N, Beta(2.6, 3.2) drive) with, from
    ``np.random.default_rng(seed)``, stroke rate ~ N(30, 1) spm and F_peak scaled by
    (1 + N(0, 0.05)), drawn in that order. The spreads (1 spm, 5 %) are our choice.
    """
    rng = np.random.default_rng(seed)
    spm = float(30.0 + rng.normal(0.0, 1.0))
    F_peak = float(3200.0 * (1.0 + rng.normal(0.0, 0.05)))
    p = BaselineParams(
        m_total=750.0,
        k_drag=40.0,
        stroke_rate_spm=spm,
        drive_fraction=0.45,
        thrust_kind="beta",
        F_peak=F_peak,
        beta_a=2.6,
        beta_b=3.2,
    )
    # From here on as printed.
    mp = MultibodyParams(
        **p.__dict__,
        m_hull=250.0,
        m_crew=500.0,
        s_max=0.85,
        recovery_shape="blend",
        recovery_blend=float(blend),
        Iyy=1200.0,
        k_theta=5.0e4,
        c_theta=2.5e3,
        k_trim=1.8e4,
        alpha_pitch=float(alpha_pitch),
        beta_pitchrate=0.15,
    )
    return mp


def _features_from_imu(
    imu: dict[str, np.ndarray], fs_hz: float = 100.0
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Run the IMU pipeline and return (stroke-level features, DRI)."""
    t = imu["t"].astype(float)
    z = np.zeros_like(t)
    a = np.column_stack([imu["ax"], imu.get("ay", z), imu["az"]]).astype(float)
    w = np.column_stack([imu.get("gx", z), imu["gy"], imu.get("gz", z)]).astype(float)

    data = IMUData(t=t, a=a, w=w)
    data = resample_to_uniform(data, fs=fs_hz)

    euler, a_lin = complementary_orientation(data.a, data.w, fs=fs_hz, alpha=0.03)
    idx = segment_strokes(data.t, a_lin, fs=fs_hz)
    feats = stroke_features(data.t, a_lin, data.w, euler, idx, fs=fs_hz)
    dri = disturbance_risk_index(feats)

    return feats, dri


#: The E.5 cohort grid (its ``main()``): 6 x 6 = 36 athletes, blend outer, alpha inner.
ADVANCED_BLENDS = np.linspace(0.0, 1.0, 6)
ADVANCED_ALPHAS = np.linspace(1.2, 3.4, 6)


def advanced_athlete(
    athlete_id: int, blend: float, alpha_pitch: float
) -> tuple[dict[str, object], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """One iteration of E.5 ``main()``'s cohort loop: ``(sim, imu_syn, imu_real)``.

    ``athlete_id`` counts from 1 (blend outer, alpha inner), as in the listing.
    """
    mp = _athlete_params(seed=1000 + athlete_id, blend=float(blend), alpha_pitch=float(alpha_pitch))
    out = simulate_multibody(mp, t_end=18.0, dt=0.012)
    imu_syn = out["imu"]
    imu_real = _mock_real_imu_advanced(imu_syn, seed=2000 + athlete_id)
    return out, imu_syn, imu_real
