"""Synthetic hull IMU: sensor conventions, rigid-body kinematics, field corruption."""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rowbayes.constants import G
from rowbayes.sim import (
    SEED_MOCK_REAL,
    Corruption,
    corrupt_imu,
    preset,
    replace,
    simulate,
    synthetic_imu,
    synthetic_session,
)


def _still(n=50):
    z = jnp.zeros(n)
    return SimpleNamespace(t=jnp.arange(n) * 0.01, a=z, theta=z, omega=z, omega_dot=z)


def test_a_sensor_at_rest_reads_plus_g_up():
    imu = synthetic_imu(_still(), preset("seed"))
    np.testing.assert_allclose(imu["az"], G)
    np.testing.assert_allclose(imu["ax"], 0.0)


def test_the_seed_convention_reads_minus_g_as_the_listing_does():
    imu = synthetic_imu(_still(), preset("seed"), convention="seed")
    np.testing.assert_allclose(imu["az"], -G)


def test_bow_up_pitch_rate_reads_negative_gy_in_the_flu_frame():
    imu, tr = synthetic_session(None, preset("seed"), 4.0, fs=1000.0, return_motion=True)
    np.testing.assert_allclose(imu["gy"], -tr.omega)


def test_synthetic_session_is_the_simulated_imu_plus_the_requested_noise():
    p = preset("8+")
    fs = 50.0
    noise_only = Corruption(0.2, 0.015, 0.0, 0.0, 0.0, 0.0)
    clean, tr = synthetic_session(None, p, 30.0, fs=fs, return_motion=True)
    noisy = synthetic_session(jax.random.key(0), p, 30.0, noise_only, fs=fs)
    np.testing.assert_allclose(np.diff(clean["t"]), 1.0 / fs, rtol=1e-9)
    assert clean["t"][-1] == pytest.approx(30.0) and tuple(clean) == tuple(noisy)
    np.testing.assert_array_equal(clean["ax"], np.asarray(synthetic_imu(tr, p)["ax"]))
    np.testing.assert_array_equal(noisy["t"], clean["t"])
    n = clean["t"].size
    for name, sd in (("ax", 0.2), ("az", 0.2), ("gy", 0.015)):
        # sample SD of n Gaussians: relative standard error 1/√(2n); allow 4 of them
        assert abs(np.std(noisy[name] - clean[name]) / sd - 1) < 4 / np.sqrt(2 * n)


def test_specific_force_matches_differentiated_sensor_position():
    """Independent check of the kinematics: move the sensor point in the world, differentiate
    its position twice, subtract gravity, rotate into the pitched body axes."""
    p = replace(preset("seed"), imu_x=2.0, imu_z=0.4)
    dt = 1e-3
    tr = simulate(p, 6.0, dt)
    th, X = np.asarray(tr.theta), np.asarray(tr.x)
    x, z = p.imu_x, p.imu_z
    # world position of the sensor: body x axis (cos θ, sin θ), body z axis (−sin θ, cos θ)
    px = X + x * np.cos(th) - z * np.sin(th)
    pz = x * np.sin(th) + z * np.cos(th)
    ax_w = np.gradient(np.gradient(px, dt), dt)
    az_w = np.gradient(np.gradient(pz, dt), dt) + G
    fx = ax_w * np.cos(th) + az_w * np.sin(th)
    fz = -ax_w * np.sin(th) + az_w * np.cos(th)
    imu = synthetic_imu(tr, p)
    inner = slice(1000, -1000)
    # np.gradient twice is second order: agreement to O(dt²·|jerk'|), far from the kinks
    kink = np.abs(np.gradient(np.asarray(tr.s_ddot), dt)) > 50  # slide jerk jumps at events
    kink = np.convolve(kink, np.ones(7), mode="same") > 0  # the double gradient smears ±3
    smooth = ~kink[inner]
    np.testing.assert_allclose(np.asarray(imu["ax"])[inner][smooth], fx[inner][smooth], atol=2e-3)
    np.testing.assert_allclose(np.asarray(imu["az"])[inner][smooth], fz[inner][smooth], atol=2e-3)


def _clean(n=20000, fs=100.0):
    t = np.arange(n) / fs
    z = np.zeros(n)
    return {"t": t, "ax": z, "ay": z, "az": z + G, "gx": z, "gy": z, "gz": z}


def test_white_noise_and_bias_have_the_requested_size():
    c = Corruption(
        accel_noise=0.2,
        gyro_noise=0.015,
        accel_bias_sd=0.0,
        gyro_bias_sd=0.0,
        accel_rw=0.0,
        gyro_rw=0.0,
    )
    out = corrupt_imu(jax.random.key(0), _clean(), c)
    n = out["t"].size
    for name, sd in (("ax", 0.2), ("gy", 0.015)):
        s = np.std(out[name])
        # sample SD of n Gaussians: relative standard error 1/√(2n); allow 4 of them
        assert abs(s / sd - 1) < 4 / np.sqrt(2 * n)


def test_random_walk_grows_like_sqrt_time():
    c = Corruption(
        accel_noise=0.0,
        gyro_noise=0.0,
        accel_bias_sd=0.0,
        gyro_bias_sd=0.0,
        accel_rw=0.02,
        gyro_rw=0.0,
    )
    finals = np.array(
        [corrupt_imu(jax.random.key(k), _clean(n=10000), c)["ax"][-1] for k in range(200)]
    )
    expected = 0.02 * np.sqrt(100.0)  # 100 s
    # SD of 200 draws: relative standard error 1/√400 = 0.05; allow 4 of them
    assert abs(np.std(finals) / expected - 1) < 0.2


def test_dropped_samples_follow_the_binomial_bound():
    c = Corruption(drop_prob=0.05)
    out = corrupt_imu(jax.random.key(1), _clean(), c)
    n = 20000
    kept = out["t"].size
    sd = np.sqrt(n * 0.05 * 0.95)
    assert abs((n - kept) - 0.05 * n) < 4 * sd
    assert np.all(np.diff(out["t"]) > 0)


def test_saturation_and_jitter():
    clean = _clean()
    clean["ax"] = 30.0 * np.sin(np.arange(clean["t"].size) / 50)
    c = Corruption(accel_range=16.0, jitter_sd=0.004, channels=())
    out = corrupt_imu(jax.random.key(2), clean, c)
    assert np.max(np.abs(out["ax"])) == pytest.approx(16.0)
    assert np.all(np.diff(out["t"]) > 0)  # jitter is kept below half a sample
    assert 0.0 < np.std(out["t"] - clean["t"]) <= 0.004


def test_mounting_rotation_preserves_magnitudes_and_moves_gravity():
    c = Corruption(mount_rpy=(0.2, -0.15, 0.6), channels=())
    out = corrupt_imu(jax.random.key(3), _clean(), c)
    mag = np.sqrt(out["ax"] ** 2 + out["ay"] ** 2 + out["az"] ** 2)
    np.testing.assert_allclose(mag, G)
    # Z–Y–X rotation: the sensor's z axis sees g cos(roll) cos(pitch)
    np.testing.assert_allclose(out["az"], G * np.cos(0.2) * np.cos(-0.15))


def test_seed_mock_real_only_touches_the_listings_channels():
    out = corrupt_imu(jax.random.key(4), _clean(), SEED_MOCK_REAL)
    np.testing.assert_array_equal(out["ay"], 0.0)
    assert np.std(out["az"]) > 0.1


def test_bad_corruption_settings_raise():
    with pytest.raises(ValueError, match="drop_prob"):
        Corruption(drop_prob=1.0)
    with pytest.raises(ValueError, match="accel_noise"):
        Corruption(accel_noise=-1.0)
