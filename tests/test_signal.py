"""rowbayes.signal: resampling, masks, filters, calibration, orientation, mount, hull pipeline.

Reference problems with known answers (static tilts, constant rotations, the simulator's own
pitch, pitch rate and surge) and tolerances from the stated noise of the inputs.
"""

import dataclasses

import jax
import numpy as np
import pytest

from rowbayes.signal import (
    G,
    block_mean,
    clip_outliers,
    forward_asymmetry,
    gap_mask,
    hull_signals,
    mount_alignment,
    orientation,
    quaternion_to_euler,
    quaternion_to_matrix,
    resample_uniform,
    runs,
    saturation_mask,
    static_bias,
    tilt_complementary,
    to_hull,
    zero_phase_bandpass,
    zero_phase_highpass,
    zero_phase_lowpass,
)
from rowbayes.sim import (
    SEED_MOCK_REAL,
    Corruption,
    corrupt_imu,
    preset,
    synthetic_session,
)

FS = 100.0
NOISELESS = Corruption(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
MOUNT_RPY = (0.2, -0.15, 0.6)


@pytest.fixture(scope="module", autouse=True)
def _x64():
    # tests/conftest.py sets this for the suite; repeated here so the module also runs alone.
    jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="module", params=["seed", "8+"])
def session(request):
    """120 s from rest at 100 Hz: params, trajectory and clean sensor-convention IMU."""
    p = preset(request.param)
    imu, tr = synthetic_session(None, p, 120.0, fs=FS, return_motion=True)
    return p, tr, imu


def _rotation(rpy):
    """Rz(yaw) Ry(pitch) Rx(roll) from the elementary rotations (an independent reference)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _arrays(imu):
    acc = np.column_stack([np.asarray(imu[k]) for k in ("ax", "ay", "az")])
    gyro = np.column_stack([np.asarray(imu[k]) for k in ("gx", "gy", "gz")])
    return np.asarray(imu["t"]), acc, gyro


def _truth(tr, t):
    tt = np.asarray(tr.t)
    keys = ("theta", "omega", "omega_dot", "a")
    return {k: np.interp(t, tt, np.asarray(getattr(tr, k))) for k in keys}


# --- resampling and masks ---------------------------------------------------------------------


def test_resample_uniform_is_exact_for_linear_signals():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 10.0, 500))
    x = np.column_stack([3.0 * t - 1.0, -0.5 * t])
    t_u, x_u = resample_uniform(t, x, FS)
    assert np.allclose(np.diff(t_u), 1.0 / FS)
    assert t_u[0] == t[0] and t_u[-1] <= t[-1] < t_u[-1] + 1.0 / FS
    np.testing.assert_allclose(x_u, np.column_stack([3.0 * t_u - 1.0, -0.5 * t_u]), atol=1e-12)


def test_resample_uniform_sorts_drops_repeats_and_nan():
    t = np.array([0.0, 0.2, 0.1, 0.1, 0.3, np.nan, 0.4])
    x = np.array([0.0, 2.0, 1.0, 99.0, np.nan, 5.0, 4.0])
    t_u, x_u = resample_uniform(t, x, 10.0)
    # 0.1 keeps its first row (1.0); the NaN rows are gone, 0.3 is interpolated between 0.2, 0.4.
    np.testing.assert_allclose(t_u, [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-12)
    np.testing.assert_allclose(x_u, [0.0, 1.0, 2.0, 3.0, 4.0], atol=1e-12)
    with pytest.raises(ValueError, match="fs"):
        resample_uniform(t, x, 0.0)


def test_resample_uniform_on_its_own_grid():
    """Samples already on the grid come back as they are (as a copy); jittered ones are
    interpolated with the same result as np.interp."""
    t = 3.0 + np.arange(400) / FS
    x = np.column_stack([np.sin(t), np.cos(3 * t)])
    t_u, x_u = resample_uniform(t, x, FS)
    np.testing.assert_array_equal(x_u, x)
    assert not np.shares_memory(x_u, x)
    rng = np.random.default_rng(3)
    tj = np.sort(t + rng.uniform(-2e-3, 2e-3, t.size))
    t_u, x_u = resample_uniform(tj, np.column_stack([np.sin(tj), np.cos(3 * tj)]), FS)
    for j, f in enumerate((np.sin, lambda s: np.cos(3 * s))):
        np.testing.assert_allclose(x_u[:, j], np.interp(t_u, tj, f(tj)), rtol=0, atol=1e-14)


def test_gap_mask_flags_only_long_gaps():
    t = np.concatenate([np.arange(0.0, 1.0, 0.01), np.arange(1.3, 2.0, 0.01)])
    t_u = np.arange(0.0, 1.99, 0.01)
    gap = gap_mask(t, t_u, max_gap=0.1)
    inside = (t_u > 0.99 + 1e-9) & (t_u < 1.3 - 1e-9)
    assert np.array_equal(gap, inside)


def test_saturation_mask_by_limit_and_by_flat_extremes():
    x = np.sin(np.linspace(0, 20, 2000))[:, None] * [4.0, 1.0]
    clipped = np.clip(x, -3.0, 3.0)
    expected = np.abs(x[:, 0]) >= 3.0
    assert np.array_equal(saturation_mask(clipped, limit=3.0), expected)
    assert np.array_equal(saturation_mask(clipped), expected)  # runs at the channel extremes
    assert not saturation_mask(x).any()  # an unclipped sine touches its maximum only once
    assert not saturation_mask(np.zeros((50, 3))).any()  # constant channels are not saturated


def test_clip_outliers_clips_spikes_only():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5000, 2))
    x[100, 0] = 50.0
    x[200, 1] = -80.0
    y = clip_outliers(x, k=6.0)
    assert y[100, 0] < 7.0 and y[200, 1] > -7.0
    untouched = np.ones_like(x, dtype=bool)
    untouched[100, 0] = untouched[200, 1] = False
    np.testing.assert_array_equal(y[untouched], x[untouched])
    np.testing.assert_array_equal(clip_outliers(np.ones(10)), np.ones(10))  # MAD 0: unchanged
    # In place on channel rows (how hull_signals calls it), counting what was clipped.
    rows = np.ascontiguousarray(x.T)
    same, counts = clip_outliers(rows.T, k=6.0, out=rows.T, return_counts=True)
    assert np.shares_memory(same, rows) and counts.tolist() == [1, 1]
    np.testing.assert_array_equal(rows.T, y)


def test_block_mean_and_runs():
    x = np.arange(14.0).reshape(7, 2)  # 7 samples of 2 channels
    np.testing.assert_array_equal(block_mean(x, 3), [[2.0, 3.0], [8.0, 9.0]])
    np.testing.assert_array_equal(block_mean(x.T, 3, axis=-1), block_mean(x, 3).T)
    np.testing.assert_array_equal(block_mean(x, 1), x)
    starts, stops = runs(np.array([1, 1, 0, 0, 1, 0, 1, 1, 1], dtype=bool))
    assert starts.tolist() == [0, 4, 6] and stops.tolist() == [2, 5, 9]
    assert [a.size for a in runs(np.zeros(5, dtype=bool))] == [0, 0]


# --- filters ----------------------------------------------------------------------------------


def test_zero_phase_filters_keep_phase_and_are_complementary():
    t = np.arange(0.0, 60.0, 1.0 / FS)
    slow, fast = np.sin(2 * np.pi * 0.02 * t), np.sin(2 * np.pi * 2.0 * t + 0.3)
    x = slow + fast
    mid = slice(2000, -2000)  # away from the ends
    np.testing.assert_allclose(zero_phase_lowpass(x, FS, 0.3)[mid], slow[mid], atol=2e-3)
    np.testing.assert_allclose(zero_phase_highpass(x, FS, 0.3)[mid], fast[mid], atol=2e-3)
    band = zero_phase_bandpass(x + np.sin(2 * np.pi * 20.0 * t), FS, 0.5, 5.0)
    np.testing.assert_allclose(band[mid], fast[mid], atol=0.02)
    # Same corner and order: |H_LP|² + |H_HP|² = 1, so the two parts add back up to x.
    both = zero_phase_lowpass(x, FS, 0.5, 3) + zero_phase_highpass(x, FS, 0.5, 3)
    np.testing.assert_allclose(both[mid], x[mid], atol=1e-6)
    with pytest.raises(ValueError, match="cutoff"):
        zero_phase_lowpass(x, FS, 60.0)


# --- static bias ------------------------------------------------------------------------------


def test_static_bias_recovers_gyro_bias_at_rest(session):
    p, tr, imu = session
    t, acc, gyro = _arrays(imu)
    rng = np.random.default_rng(2)
    bias = np.array([0.01, -0.02, 0.005])
    n_rest = int(5 * FS)
    # 5 s at rest before and after the session, with the seed's sensor noise.
    rest_acc = np.array([0.3, -0.2, G]) + 0.2 * rng.normal(size=(2 * n_rest, 3))
    rest_gyro = bias + 0.015 * rng.normal(size=(2 * n_rest, 3))
    acc_all = np.vstack([rest_acc[:n_rest], acc, rest_acc[n_rest:]])
    gyro_all = np.vstack([rest_gyro[:n_rest], gyro + bias, rest_gyro[n_rest:]])
    t_all = np.arange(acc_all.shape[0]) / FS
    sb = static_bias(t_all, acc_all, gyro_all)
    assert sb.found
    # All rest samples and no rowing ones (up to the moving-window edges).
    assert 2 * n_rest - 2 * FS <= sb.still.sum() <= 2 * n_rest
    assert not sb.still[n_rest + int(FS) : -n_rest - int(FS)].any()
    # The mean of ~1000 samples of 0.015 rad/s noise: 5 standard errors.
    np.testing.assert_allclose(sb.gyro_bias, bias, atol=5 * 0.015 / np.sqrt(sb.still.sum()))
    # The sample rate given (as hull_signals does) instead of taken from t: the same answer.
    given = static_bias(t_all, acc_all, gyro_all, fs=FS)
    np.testing.assert_array_equal(given.still, sb.still)
    np.testing.assert_allclose(given.gyro_bias, sb.gyro_bias, rtol=1e-12)
    assert not static_bias(t, acc, gyro).found  # rowing from the first sample: no rest


# --- orientation ------------------------------------------------------------------------------


def _tilted_specific_force(roll, pitch):
    """Specific force of a still sensor at (roll, bow-up pitch), FLU sensor frame."""
    return G * np.array([np.sin(pitch), np.sin(roll) * np.cos(pitch), np.cos(roll) * np.cos(pitch)])


@pytest.mark.parametrize("roll, pitch", [(0.0, 0.2), (0.3, 0.0), (-0.25, -0.4), (0.5, 0.35)])
def test_orientation_static_tilt(roll, pitch):
    n = int(6 * FS)  # Fusion's 3 s start-up with a high gain, then settled
    acc = np.tile(_tilted_specific_force(roll, pitch), (n, 1))
    ori = orientation(np.arange(n) / FS, acc, np.zeros((n, 3)), FS)
    # Fusion works in float32: 1e-4 rad is ~20 float32 ulps of the quaternion.
    np.testing.assert_allclose(ori.euler[-1, :2], [roll, pitch], atol=1e-4)
    np.testing.assert_allclose(ori.linear_acc[-1], 0.0, atol=2e-3)
    tilt = tilt_complementary(acc, np.zeros((n, 3)), FS)
    np.testing.assert_allclose([tilt.roll[n // 2], tilt.pitch[n // 2]], [roll, pitch], atol=1e-9)


@pytest.mark.parametrize("axis, rate", [(0, 0.5), (1, -0.4), (1, 0.3)])
def test_orientation_integrates_gyro(axis, rate):
    """With no accelerometer (all zeros) Fusion integrates the gyro alone: roll = ∫gx dt and
    bow-up pitch = ∫(−gy) dt (the sensor convention)."""
    n = int(2 * FS)
    gyro = np.zeros((n, 3))
    gyro[:, axis] = rate
    ori = orientation(np.arange(n) / FS, np.zeros((n, 3)), gyro, FS)
    expected = rate * n / FS if axis == 0 else -rate * n / FS
    assert ori.euler[-1, axis] == pytest.approx(expected, abs=2e-4)
    assert np.abs(ori.euler[-1, 1 - axis]) < 1e-5


def test_quaternion_helpers_agree():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(20, 4))
    R = quaternion_to_matrix(q)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    roll, pitch, yaw = quaternion_to_euler(q).T
    # z-y-x: R = Rz(yaw) Ry(−pitch) Rx(roll), pitch bow-up = minus the rotation about +y.
    np.testing.assert_allclose(
        R, [_rotation((r, -p, y)) for r, p, y in zip(roll, pitch, yaw, strict=True)], atol=1e-12
    )


# --- mount alignment --------------------------------------------------------------------------


def _rotation_angle(R):
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def test_mount_alignment_recovers_the_mounting_rotation(session):
    p, tr, imu = session
    corr = dataclasses.replace(SEED_MOCK_REAL, mount_rpy=MOUNT_RPY)
    t, acc, gyro = _arrays(corrupt_imu(jax.random.key(4), imu, corr))
    R = mount_alignment(acc, FS)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # corrupt_imu makes sensor = R_mount @ hull, so R should be R_mount.T. What is left is the
    # mean trim and the accelerometer bias seen as a tilt (0.15 m/s² s.d. per axis ≈ 0.9°).
    assert _rotation_angle(R @ _rotation(MOUNT_RPY)) < 2.0
    # A rough forward direction overrides the sign rule.
    flipped = mount_alignment(acc, FS, forward=-R[0])
    np.testing.assert_allclose(flipped[0], -R[0], atol=1e-12)
    np.testing.assert_allclose(flipped[2], R[2], atol=1e-12)
    # What the estimate rests on: surge dominates the horizontal plane, its lower tail longer.
    R2, info = mount_alignment(acc, FS, return_info=True)
    np.testing.assert_array_equal(R2, R)
    assert info["anisotropy"] > 10 and info["forward_asymmetry"] < 0
    assert info["forward_from"] == "asymmetry"


def test_forward_asymmetry_sign_on_water(data_dir):
    """On-water boat acceleration (Quiske export, 139 strokes at 18–38 spm): the catch dip is
    the longer tail, so the statistic is negative, and flipping the axis flips it."""
    from rowbayes.io import read_quiske

    acc = read_quiske(data_dir / "rowingdata" / "quiske_per_stroke_new.csv").boat_acc
    assert forward_asymmetry(acc.ravel()) < -0.1 < 0.1 < forward_asymmetry(-acc.ravel())
    assert np.mean([forward_asymmetry(c) < 0 for c in acc]) > 0.95


# --- hull-frame signals vs the simulator ------------------------------------------------------


def _hp_error_floor(sigma_g, sigma_a, fc=0.1, order=3):
    """RMS of the pitch error above fc [rad] from white gyro and accelerometer noise.

    The gyro's angle noise S_g / (2πf)² passes the high-pass |H_H|², the accelerometer's tilt
    noise (σ_a / g)² passes the low-pass; the test then high-passes the error once more.
    """
    f = np.geomspace(1e-4, FS / 2, 200_000)
    r = (f / fc) ** (2 * order)
    lp, hp = 1.0 / (1.0 + r), r / (1.0 + r)
    psd = 2.0 / FS * (sigma_g**2 / (2 * np.pi * f) ** 2 * hp + (sigma_a / G) ** 2 * lp) * hp
    return float(np.sqrt(np.trapezoid(psd, f)))


@pytest.mark.parametrize("noisy", [False, True])
def test_hull_pitch_rate_and_surge_match_the_simulator(session, noisy):
    p, tr, imu = session
    corr = dataclasses.replace(SEED_MOCK_REAL if noisy else NOISELESS, mount_rpy=MOUNT_RPY)
    t, acc, gyro = _arrays(corrupt_imu(jax.random.key(5), imu, corr))
    hs = hull_signals(t, acc, gyro, FS, lever_arm=(float(p.imu_x), float(p.imu_z)))
    truth = _truth(tr, hs.t)
    m = (hs.t > 20.0) & (hs.t < 110.0)  # after the start from rest, away from the filter ends
    err = hs.pitch - truth["theta"]
    err_hp = zero_phase_highpass(err, FS, 0.1, 3)[m]
    rate_err = (hs.pitch_rate - truth["omega"])[m]
    surge_err = (hs.surge_acc - truth["a"])[m]
    if not noisy:
        # The method alone: pitch within 0.05° of the simulator once its constant offset (the
        # mean trim is pitch 0 by construction) is removed, the rate within 1e-3 rad/s, the
        # surge within 0.05 m/s² (the lever-arm correction uses a 5 Hz low-passed rate).
        assert np.degrees(np.std(err[m])) < 0.05
        assert np.sqrt(np.mean(rate_err**2)) < 1e-3
        assert np.sqrt(np.mean(surge_err**2)) < 0.05
        return
    # With noise, the slow part of the pitch error is the accelerometer's random walk
    # (0.02 m/s²/√s → ~±0.2 m/s² over the session, ±1.2° of apparent tilt), which no IMU can
    # tell from a trim change. Above the 0.1 Hz crossover the error must be at the noise floor
    # of the gyro and accelerometer white noise: within 1.5× of it.
    floor = _hp_error_floor(SEED_MOCK_REAL.gyro_noise, SEED_MOCK_REAL.accel_noise)
    assert np.std(err_hp) < 1.5 * floor
    assert np.degrees(np.std(err[m])) < 1.0
    # The rate is the gyro at full bandwidth: its white noise, no drift (within 20 %).
    assert np.sqrt(np.mean(rate_err**2)) < 1.2 * SEED_MOCK_REAL.gyro_noise
    assert np.sqrt(np.mean(surge_err**2)) < 1.3 * SEED_MOCK_REAL.accel_noise
    assert abs(np.mean(surge_err)) < 0.1


def test_gravity_estimate_is_unbiased_on_a_pitching_hull():
    """The seed preset pitches 8° RMS: the magnitude of the mean hull-frame specific force is
    ≈ 0.3 m/s² below g there, and taking it for g left (g − g_est) tan θ in the surge (+0.45
    stroke-noise sd of check area on the seed cohort). The error's slope against tan θ is
    that residue: it must be far below 0.3 m/s²."""
    p = preset("seed", recovery_shape="blend", recovery_blend=0.4, alpha=2.5)
    imu, tr = synthetic_session(None, p, 60.0, fs=FS, return_motion=True)
    t, acc, gyro = _arrays(imu)
    hs = hull_signals(t, acc, gyro, FS, R=np.eye(3))
    truth = _truth(tr, hs.t)
    th = truth["theta"]
    surge = truth["a"] - (p.imu_z * truth["omega_dot"] + p.imu_x * truth["omega"] ** 2) / np.cos(th)
    m = (hs.t > 15.0) & (hs.t < 45.0)
    slope = np.polyfit(np.tan(th[m]), (hs.surge_acc - surge)[m], 1)[0]
    assert abs(slope) < 0.05


def test_hull_signals_report_and_masks(session):
    p, tr, imu = session
    corr = dataclasses.replace(
        SEED_MOCK_REAL, jitter_sd=0.002, drop_prob=0.05, accel_range=4.0, mount_rpy=MOUNT_RPY
    )
    c = corrupt_imu(jax.random.key(6), imu, corr)
    keep = (c["t"] < 50.0) | (c["t"] > 50.5)  # a 0.5 s logging gap
    t, acc, gyro = _arrays({k: v[keep] for k, v in c.items()})
    hs = hull_signals(t, acc, gyro, FS, acc_range=4.0)
    assert np.allclose(np.diff(hs.t), 1.0 / FS)
    assert hs.gap[(hs.t > 50.02) & (hs.t < 50.48)].all()
    assert hs.report["gap_samples"] == int(hs.gap.sum()) >= 45
    sat_raw = np.any(np.abs(acc) >= 4.0, axis=1)
    assert hs.report["saturated_samples"] >= sat_raw.sum() > 0
    rep = hs.report
    assert rep["n_raw"] == t.size and rep["mount"]["estimated"] and rep["bias_found"] is False
    assert set(rep["clipped"]) == {"ax", "ay", "az", "gx", "gy", "gz"}
    spiked = acc.copy()
    spiked[[1000, 2000], 1] = 1e3  # two knocks on the port axis
    clipped = hull_signals(t, spiked, gyro, FS, acc_range=4.0).report["clipped"]
    assert clipped["ay"] >= rep["clipped"]["ay"] + 2
    assert rep["orientation"] == "complementary" and rep["max_gap_s"] >= 0.5
    # A given rotation is used as is.
    hs2 = hull_signals(t, acc, gyro, FS, R=hs.R)
    np.testing.assert_allclose(hs2.surge_acc, hs.surge_acc)
    assert hs2.report["mount"]["estimated"] is False


def test_hull_signals_takes_a_given_saturation_mask(session):
    """A raw mask from the reader (rowbayes.io.Recording.saturated) is carried to the grid
    like the detected one; a mask of the wrong length is an error."""
    p, tr, imu = session
    corr = dataclasses.replace(SEED_MOCK_REAL, jitter_sd=0.002, drop_prob=0.05, accel_range=4.0)
    t, acc, gyro = _arrays(corrupt_imu(jax.random.key(6), imu, corr))
    detected = hull_signals(t, acc, gyro, FS)
    raw = saturation_mask(acc) | saturation_mask(gyro)
    assert raw.any()
    given = hull_signals(t, acc, gyro, FS, saturated=raw)
    np.testing.assert_array_equal(given.saturated, detected.saturated)
    np.testing.assert_array_equal(given.surge_acc, detected.surge_acc)
    none = hull_signals(t, acc, gyro, FS, saturated=np.zeros(t.size, dtype=bool))
    assert not none.saturated.any() and none.report["saturated_samples"] == 0
    with pytest.raises(ValueError, match="saturated"):
        hull_signals(t, acc, gyro, FS, saturated=raw[1:])


def test_imufusion_orientation_path(session):
    """The causal Fusion AHRS path runs and tracks pitch, but the surge acceleration leaks into
    its gravity estimate (module docs): it is the less accurate option for a hull."""
    p, tr, imu = session
    t, acc, gyro = _arrays(corrupt_imu(jax.random.key(7), imu, SEED_MOCK_REAL))
    R = mount_alignment(acc, FS)
    fused = to_hull(acc, gyro, R, FS, method="imufusion")
    zero_phase = to_hull(acc, gyro, R, FS)
    theta = _truth(tr, t)["theta"]
    m = (t > 20.0) & (t < 110.0)

    def hp_rms(x):
        return float(np.std(zero_phase_highpass(x - theta, FS, 0.1, 3)[m]))

    # Measured: 0.07° vs 2.0° (seed), 0.07° vs 1.8° (8+) above 0.1 Hz at Fusion's gain 0.5.
    assert 5 * hp_rms(zero_phase.pitch) < hp_rms(fused.pitch)
    if np.std(theta) > 0.05:  # the seed preset's ±11°: Fusion still follows it
        assert np.corrcoef(fused.pitch[m], theta[m])[0, 1] > 0.95
    with pytest.raises(ValueError, match="method"):
        to_hull(acc, gyro, R, FS, method="kalman")
