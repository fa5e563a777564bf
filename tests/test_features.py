"""Per-stroke features: reference values on constructed curves, simulated strokes, gradients."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seed_listing

from rowbayes.features import (
    FEATURES,
    disturbance_index,
    features_table,
    simulated_curves,
    stroke_features,
)
from rowbayes.sim import preset, replace, steady_state
from rowbayes.strokes import StrokeSet

ND, NR = 32, 32


def _grid(T, d):
    """Times of the phase-grid points and a uniform-weights check (d = ND / (ND + NR))."""
    u = np.arange(ND) / ND
    ur = np.arange(NR) / NR
    return np.concatenate([u * d * T, d * T + ur * (1 - d) * T])


def _feats(acc, pitch, rate, T=2.0, d=0.5):
    curves = jnp.stack([jnp.asarray(acc), jnp.asarray(pitch), jnp.asarray(rate)], axis=-1)
    return {k: float(v) for k, v in stroke_features(curves, T, d, n_drive=ND).items()}


def test_rms_and_spectrum_of_known_waves():
    T = 2.0
    t = _grid(T, 0.5)  # uniform in time when δ = ND / (ND + NR)
    A = 3.0
    f1, f2 = 1 / T, 3.0  # 3 Hz is harmonic 6 of a 2 s stroke, inside the 2.5–10 Hz band
    rate = np.sin(2 * np.pi * f1 * t) + 0.5 * np.sin(2 * np.pi * f2 * t)
    acc = A * np.cos(2 * np.pi * 2 * t / T) + 0.2 * np.sin(2 * np.pi * 12.0 * t)
    f = _feats(acc, np.zeros_like(t), rate, T=T)
    assert f["acc_rms"] == pytest.approx(np.sqrt(A**2 / 2 + 0.02), rel=1e-12)
    assert f["pitch_rate_hf_energy"] == pytest.approx(0.25 / 1.25, rel=1e-10)
    assert f["stroke_rate_spm"] == pytest.approx(30.0)
    # jerk of the 5 Hz band-limited acceleration: A ω / √2; the 12 Hz part is outside
    assert f["jerk_rms"] == pytest.approx(A * 2 * np.pi * 2 / T / np.sqrt(2), rel=1e-10)


def test_recovery_windows_against_exact_integrals():
    """Smooth waves on a non-uniform grid (δ = 0.4): trapezoid sums over the recovery match the
    exact integrals to O(h²): h = 1.2 s / 32, h² ω² / 12 ≈ 1.2e-3 relative for ω = π rad/s."""
    from scipy.integrate import quad

    T, d = 2.0, 0.4
    t = _grid(T, d)
    om = 2 * np.pi / T
    f = _feats(np.cos(om * t), 0.01 * np.sin(om * t), np.sin(om * t), T=T, d=d)
    t0 = d * T
    rec = (t0, T)
    exact_rms = np.sqrt(quad(lambda x: np.sin(om * x) ** 2, *rec)[0] / (T - t0))
    assert f["recovery_pitch_rate_rms"] == pytest.approx(exact_rms, rel=3e-3)
    exact_check = -quad(lambda x: min(np.cos(om * x), 0.0), *rec, points=[0.75 * T])[0]
    assert f["check_area"] == pytest.approx(exact_check, rel=3e-3)
    xs = np.linspace(*rec, 100001)
    assert f["recovery_pitch_p2p"] == pytest.approx(np.ptp(0.01 * np.sin(om * xs)), rel=3e-3)
    v = np.sin(om * xs) / om  # speed from the zero-mean acceleration cos(ω t)
    assert f["recovery_speed_loss"] == pytest.approx(v[0] - v.min(), rel=3e-3)
    assert f["drive_fraction"] == pytest.approx(d)


def test_missing_channels_give_nan_not_zero():
    t = _grid(2.0, 0.5)
    f = _feats(np.sin(t), np.full_like(t, np.nan), np.full_like(t, np.nan))
    assert np.isnan(f["recovery_pitch_rms"]) and np.isnan(f["recovery_pitch_rate_rms"])
    assert np.isfinite(f["check_area"]) and np.isfinite(f["acc_rms"])


def _sim_features(p):
    st = steady_state(p, n_drive=ND, n_recovery=NR)
    return st, stroke_features(simulated_curves(st, p), st.period, st.drive_fraction, n_drive=ND)


@pytest.mark.parametrize("name", ["seed", "8+"])
def test_simulated_features_match_the_simulators_own_series(name):
    p = preset(name)
    st, f = _sim_features(p)
    from scipy.integrate import simpson

    om = np.asarray(st.omega[ND:])  # recovery nodes and the next catch: uniform steps
    t = np.asarray(st.t[ND:])
    # both fourth order (Simpson; trapezoid + end correction): they agree to ≈ 3e-6, where
    # the plain trapezoid is 3.4e-4 (seed) and 3.4e-5 (8+) away
    rate_rms = np.sqrt(simpson(om**2, x=t) / (t[-1] - t[0]))
    assert float(f["recovery_pitch_rate_rms"]) == pytest.approx(rate_rms, rel=2e-5)
    assert float(f["stroke_rate_spm"]) == pytest.approx(p.stroke_rate_spm)
    if name == "8+":  # small pitch: the sensor's surge speed is v − z θ̇ to O(θ²) ≈ 1e-4
        v_sensor = np.asarray(st.v) - p.imu_z * np.asarray(st.omega)
        loss = v_sensor[ND] - v_sensor[ND:].min()
        # trapezoid integral of the sampled acceleration vs the simulator's RK4 speed: O(h²)
        assert float(f["recovery_speed_loss"]) == pytest.approx(loss, rel=2e-3)


@pytest.mark.parametrize("name", ["seed", "8+"])
def test_simulated_features_converge_with_the_phase_grid(name):
    """The features are properties of the stroke, not of its sampling: 32 points per phase
    against 256 agree to 1 % (check area, whose integrand min(a, 0) has kinks, is slowest)."""
    p = preset(name)
    coarse = _sim_features(p)[1]
    st = steady_state(p, n_drive=256, n_recovery=256)
    fine = stroke_features(simulated_curves(st, p), st.period, st.drive_fraction, n_drive=256)
    for k in FEATURES:
        # the HF energy is a fraction ≈ 3e-5 here: compare it on an absolute scale
        assert float(coarse[k]) == pytest.approx(float(fine[k]), rel=0.01, abs=2e-5), k


def test_simulated_surge_is_what_the_pipeline_makes_of_the_sensor():
    """Physics and features written once: the model's surge curve is the pipeline's gravity
    removal, (f_x − g sin θ) / cos θ, applied to the synthetic sensor's specific force (the
    pipeline is given no lever arm here), not the hull-axis component a cos θ."""
    from rowbayes.sim import synthetic_imu
    from rowbayes.sim._imu import G

    p = preset("seed", recovery_shape="blend", recovery_blend=0.4, alpha=2.5)
    st = steady_state(p, n_drive=ND, n_recovery=NR)
    imu = synthetic_imu(st, p)
    th = np.asarray(st.theta)
    expected = ((np.asarray(imu["ax"]) - G * np.sin(th)) / np.cos(th))[:-1]
    got = np.asarray(simulated_curves(st, p))[:, 0]
    smooth = (np.asarray(st.a) == np.asarray(st.a_left))[:-1]  # away from the catch and finish
    assert smooth.sum() > 0.8 * (ND + NR)
    np.testing.assert_allclose(got[smooth], expected[smooth], rtol=0, atol=1e-9)


@functools.partial(jax.jit, static_argnums=0)  # one program per grid, shared by the presets
def _check_area(n, p):
    st = steady_state(p, n_drive=n, n_recovery=n)
    f = stroke_features(simulated_curves(st, p), st.period, st.drive_fraction, n_drive=n)
    return f["check_area"]


@pytest.mark.parametrize(
    ("name", "kw"),
    [("seed", {}), ("seed", {"recovery_shape": "blend", "recovery_blend": 1.0}), ("8+", {})],
)
def test_check_area_is_second_order_across_the_catch_and_finish_jumps(name, kw):
    """The check area's window ends where the surge acceleration jumps. Taking the curve's
    mean-of-both-sides value there made it first order (relative error × n² grew from 3 at 16
    to 17 at 128 points per phase on the seed preset); with the end values extrapolated from
    inside the window it is second order: relative error × n² stays below 1.5 (measured ≤ 0.94;
    kinks of min(a, 0) make the sequence irregular, not faster than n⁻²)."""
    p = preset(name, **kw)

    def check_area(n):
        return float(_check_area(n, p))

    ref = check_area(512)
    for n in (16, 32, 64, 128):
        assert abs(check_area(n) - ref) / ref * n**2 < 1.5, n


def test_features_are_differentiable_in_the_technique_parameters():
    base = preset("8+")

    def f(b):
        _, out = _sim_features(replace(base, recovery_blend=b))
        return jnp.stack([out[k] for k in ("check_area", "recovery_pitch_rate_rms", "jerk_rms")])

    jac = jax.jacrev(f)(0.3)
    fd = (f(0.3 + 1e-5) - f(0.3 - 1e-5)) / 2e-5
    np.testing.assert_allclose(jac, fd, rtol=1e-4)
    assert np.all(np.asarray(jac) != 0)  # the blend moves every one of them


def _strokeset(n, rng):
    curves = rng.normal(size=(n, ND + NR, 3))
    return StrokeSet(
        curves=curves,
        n_drive=ND,
        t_start=np.arange(n) * 2.0,
        period=np.full(n, 2.0),
        drive_fraction=np.full(n, 0.45),
        quality=np.zeros(n, dtype=int),
    )


def test_features_table_shapes():
    rng = np.random.default_rng(0)
    tab = features_table(_strokeset(40, rng))
    assert set(tab) == set(FEATURES) and all(v.shape == (40,) for v in tab.values())
    empty = features_table(_strokeset(0, rng))
    assert all(v.shape == (0,) for v in empty.values())


def test_disturbance_index_reference_value():
    """Three strokes worked by hand. Components z-scored with the population sd: [0, 1, 2] and
    [1, 2, 3] give z = [-a, 0, a] with a = sqrt(3/2), [2, 1, 0] gives [a, 0, -a] (cancelling the
    first at equal weight 0.35), and [0, 0, 3] gives [-1, -1, 2] / sqrt(2)."""
    tab = {
        "recovery_pitch_rate_rms": np.array([0.0, 1.0, 2.0]),
        "recovery_pitch_rms": np.array([2.0, 1.0, 0.0]),
        "pitch_rate_hf_energy": np.array([0.0, 0.0, 3.0]),
        "recovery_speed_loss": np.array([1.0, 2.0, 3.0]),
        "acc_rms": np.array([5.0, -7.0, 100.0]),  # not a component: no effect
    }
    a = np.sqrt(1.5)
    want = 0.15 * (np.array([-1.0, -1.0, 2.0]) / np.sqrt(2.0) + np.array([-a, 0.0, a]))
    np.testing.assert_allclose(disturbance_index(tab), want, rtol=1e-12)


def test_disturbance_index_is_the_listings_and_unit_free():
    rng = np.random.default_rng(1)
    tab = features_table(_strokeset(40, rng))
    dri = disturbance_index(tab)
    # The listing's arithmetic (its own components, same z-scoring and weights), fed ours.
    listing = seed_listing.disturbance_risk_index(
        {
            "a_jerk_rms": tab["recovery_pitch_rate_rms"],
            "pitch_rms": tab["recovery_pitch_rms"],
            "hi_freq_energy": tab["pitch_rate_hf_energy"],
            "gyro_hi_energy": tab["recovery_speed_loss"],
        }
    )
    np.testing.assert_allclose(dri, listing, rtol=1e-9, atol=1e-9)
    # Units do not matter: any positive scale and offset of a component leaves it unchanged.
    rescaled = {k: 1e3 * v - 7.0 for k, v in tab.items()}
    np.testing.assert_allclose(disturbance_index(rescaled), dri, rtol=1e-9, atol=1e-12)
    # Z-score a whole cohort, not one athlete (alone, every athlete's mean index is 0): an
    # athlete whose components are all one sd higher ranks above by the weights' sum (1) times
    # that shift in the pooled sd, sqrt(1 + 1/4) sd.
    cohort = disturbance_index({k: np.concatenate([v, v + np.std(v)]) for k, v in tab.items()})
    np.testing.assert_allclose(cohort[40:].mean() - cohort[:40].mean(), 1 / np.sqrt(1.25))
