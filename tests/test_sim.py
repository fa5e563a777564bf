"""Simulator: reference problems, convergence orders, steady state, gradients, presets."""

import dataclasses
import re
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from scipy.integrate import quad

from rowbayes.sim import (
    PARAM_RANGES,
    PRESET_SOURCES,
    PRESETS,
    Params,
    forcing_at_time,
    kinematics_basis,
    preset,
    replace,
    shape_mean,
    simulate,
    steady_state,
    thrust_scale,
    thrust_shape,
)
from rowbayes.sim._dynamics import N_STATE, V, rk4_step
from rowbayes.sim._forcing import recovery_forcing

# --- parameters ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, bad",
    [
        ("m_hull", -1.0),
        ("m_crew", -5.0),
        ("k_drag", 0.0),
        ("drive_fraction", 1.0),
        ("drive_fraction", 0.0),
        ("recovery_blend", 2.5),
        ("beta_a", 1.0),
        ("Iyy", 0.0),
        ("alpha", -0.1),
        ("stroke_rate_spm", 200.0),
        ("k_theta", np.nan),
    ],
)
def test_bad_parameter_names_itself_and_its_range(name, bad):
    with pytest.raises(ValueError, match=rf"{name}=.*outside its range"):
        Params(**{name: bad})


def test_bad_choice_and_unknown_name():
    with pytest.raises(ValueError, match="thrust_kind='triangle' must be one of"):
        Params(thrust_kind="triangle")
    with pytest.raises(ValueError, match="unknown parameter 'foo'"):
        replace(Params(), foo=1.0)
    # the listing's names are accepted
    assert replace(Params(), alpha_pitch=1.25, beta_pitchrate=0.5).beta == 0.5


def test_batched_params_are_validated_elementwise():
    Params(alpha=np.array([0.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match="alpha=-1 is outside"):
        Params(alpha=np.array([0.0, -1.0]))


def test_validation_is_skipped_for_tracers_not_for_values():
    # inside jit the values are tracers; construction must not try to compare them
    f = jax.jit(lambda a: replace(Params(), alpha=a).alpha * 2.0)
    assert float(f(3.0)) == 6.0


def test_time_step_must_be_much_smaller_than_the_stroke():
    with pytest.raises(ValueError, match=r"dt=0.5 s is too coarse"):
        simulate(Params(), 10.0, 0.5)
    with pytest.raises(ValueError, match="duration"):
        simulate(Params(), -1.0, 1e-3)


def test_presets_have_a_source_for_every_value():
    for name, values in PRESETS.items():
        assert set(values) == set(PRESET_SOURCES[name])
        preset(name)  # validates
    with pytest.raises(ValueError, match="unknown preset"):
        preset("4x")


def test_seed_preset_is_the_listing_defaults():
    # MultibodyParams defaults of listing E.1 (Table 1: F_peak 3000 N, beta 2.5/3.0, cosine)
    p = preset("seed")
    assert (p.m_total, p.k_drag, p.F_peak, p.beta_a, p.beta_b) == (750.0, 40.0, 3000.0, 2.5, 3.0)
    assert (p.stroke_rate_spm, p.drive_fraction, p.recovery_shape) == (30.0, 0.45, "cosine")
    assert (p.Iyy, p.k_theta, p.c_theta, p.k_trim) == (1200.0, 5.0e4, 2.5e3, 1.8e4)


def test_eight_preset_is_plausible():
    """8+ winners row 6.21–6.28 m/s at 37–40 spm (World Rowing); pitch of the order of a degree."""
    st = steady_state(preset("8+"))
    assert 5.9 < float(st.v_mean) < 6.3
    per_rower = float(st.power) / 8
    assert 250 < per_rower < 450  # propulsive W per rower (≈ 400–700 W at the handle)
    pitch_pp = np.degrees(float(jnp.max(st.theta) - jnp.min(st.theta)))
    assert 0.3 < pitch_pp < 2.0
    v_range = float(jnp.max(st.v) - jnp.min(st.v)) / float(st.v_mean)
    assert 0.1 < v_range < 0.4  # Atkinson's single: ±19 %; an eight fluctuates less
    assert 0.002 < float(st.disturbance_fraction) < 0.03


def _minutes(text: str) -> float:
    m, sec = text.split(":")
    return 60.0 * int(m) + int(sec)


def _atkinson_single(data_dir) -> dict[str, float]:
    """Numbers of Atkinson's heavy men's single run (rowingphysics' atkinson_details.txt)."""
    text = (data_dir / "rowingphysics" / "atkinson_details.txt").read_text()

    def number(label):
        return float(re.search(re.escape(label) + r"\s*(-?[\d.]+)", text).group(1))

    return {
        "k_drag": number("Resist. facts. KWa,KA,KTa-"),
        "displacement": number("T="),
        "drive_s": number("Drive period-"),
        "rate_spm": number("Rating-"),
        "friction_over_handle": -number("Shell friction work-") / number("Total oarhandle work-"),
    }


def test_single_preset_rows_the_kleshnev_tables_speed(data_dir):
    """Kleshnev's 1x table: a 90 kg sculler with a 5:50 erg rows 2 km in 6:38 (5.025 m/s).
    F_peak is set for that cell, so the test checks the preset sits on it: 0.5 % is the
    table's rounding to whole seconds (0.13 %) plus F_peak's to whole newtons, and under a
    third of one table step (5 s of erg score moves the 2 km time by 6–7 s, 1.6 %). What is
    not tuned: the power this takes. The drag power at that speed, turned into handle power
    by Atkinson's single's ratio of shell friction to handle work, is within 15 % below the
    erg score's power (Concept2: P = 2.8 / (s per m)³), as on-water power is, and not above."""
    table = pd.read_csv(data_dir / "rowingphysics" / "1x_kleshnev.csv", dtype=str)
    t2k = _minutes(table.set_index("erg score").loc["05:50", "90kg"])
    p = preset("1x")
    assert p.m_crew == 90.0 and t2k == 398.0
    st = steady_state(p)
    assert float(st.v_mean) == pytest.approx(2000.0 / t2k, rel=5e-3)
    atk = _atkinson_single(data_dir)
    assert (p.k_drag, p.m_total) == (atk["k_drag"], atk["displacement"])
    drag_power = float(st.E_drag[-1] / st.period)
    handle_power = drag_power / atk["friction_over_handle"]
    erg_power = 2.8 / (_minutes("05:50") / 2000.0) ** 3
    assert 0.85 < handle_power / erg_power < 1.0, (handle_power, erg_power)


def test_single_preset_is_plausible(data_dir):
    """Speed range as Atkinson's single (±19 % of the mean); pitch above what the sculler's
    weight alone gives (0.4° peak-to-peak) and below a few degrees; drive time as
    Atkinson's single less 15 ms per spm (BioRow)."""
    p = preset("1x")
    st = steady_state(p)
    v_range = float(jnp.max(st.v) - jnp.min(st.v)) / float(st.v_mean)
    assert 0.25 < v_range < 0.45
    pitch_pp = np.degrees(float(jnp.max(st.theta) - jnp.min(st.theta)))
    assert 0.5 < pitch_pp < 2.5
    static_pp = np.degrees(p.m_crew * 9.81 * p.s_max / p.k_theta)
    assert 0.3 < static_pp < 0.5 < pitch_pp
    assert 0.002 < float(st.disturbance_fraction) < 0.03
    atk = _atkinson_single(data_dir)
    drive = atk["drive_s"] - 0.015 * (p.stroke_rate_spm - atk["rate_spm"])
    assert p.drive_fraction * p.period == pytest.approx(drive, abs=0.01)


# --- forcing ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "over",
    [
        {"thrust_kind": "square"},
        {"thrust_kind": "sine", "sine_gamma": 1.0},
        {"thrust_kind": "sine", "sine_gamma": 2.0},
        {"thrust_kind": "sine", "sine_gamma": 3.5},
        {"thrust_kind": "beta", "beta_a": 2.5, "beta_b": 3.0},
        {"thrust_kind": "beta", "beta_a": 4.0, "beta_b": 1.5},
    ],
)
def test_shape_mean_matches_quadrature(over):
    p = Params(**over)
    num, _ = quad(lambda u: float(thrust_shape(jnp.asarray(u), p)), 0.0, 1.0, limit=200)
    assert float(shape_mean(p)) == pytest.approx(num, rel=1e-7)
    # peak normalisation: the shape's maximum is 1
    u = jnp.linspace(0.0, 1.0, 20001)
    assert float(jnp.max(thrust_shape(u, p))) == pytest.approx(1.0, abs=1e-6)


def test_appendix_eq3_prints_the_wrong_gamma():
    """Appendix eq. (3) has Γ(γ+1) in the numerator; the exact mean of sin^γ has Γ((γ+1)/2)."""
    from scipy.special import gamma

    g = 2.0
    printed = gamma(g + 1) / (np.sqrt(np.pi) * gamma(g / 2 + 1))
    assert printed == pytest.approx(1.128, abs=1e-3)
    assert float(shape_mean(Params(thrust_kind="sine", sine_gamma=g))) == pytest.approx(0.5)


@pytest.mark.parametrize("kind", ["square", "sine", "beta"])
def test_impulse_normalisation_gives_the_requested_impulse(kind):
    p = Params(thrust_kind=kind, thrust_norm="impulse", impulse=1234.0, stroke_rate_spm=33.0)
    t = jnp.linspace(0.0, p.period, 400001)
    F = forcing_at_time(t, p)[0]
    J = float(jnp.sum(0.5 * (F[1:] + F[:-1]) * jnp.diff(t)))
    assert J == pytest.approx(1234.0, rel=2e-4)  # trapezoid error at the square wave's jumps
    assert float(thrust_scale(p)) > 0


def test_slide_derivatives_are_consistent():
    """s_dot and s_ddot are the time derivatives of s (central differences, all shapes)."""
    for shape, blend in (("cosine", 0.0), ("poly", 0.0), ("blend", 0.3)):
        p = Params(recovery_shape=shape, recovery_blend=blend)
        t = jnp.linspace(0.01, 1.99, 397)  # avoid the catch/finish kinks in s_ddot
        t = t[jnp.abs(jnp.mod(t, p.period) / p.period - p.drive_fraction) > 0.01]
        h = 1e-5
        _, s_p, sd_p, _ = forcing_at_time(t + h, p)
        _, s_m, sd_m, _ = forcing_at_time(t - h, p)
        _, s, sd, sdd = forcing_at_time(t, p)
        np.testing.assert_allclose((s_p - s_m) / (2 * h), sd, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose((sd_p - sd_m) / (2 * h), sdd, rtol=1e-5, atol=1e-6)
        # the slide returns to the catch: periodic position and velocity
        _, s0, v0, _ = forcing_at_time(jnp.array([0.0, p.period - 1e-12]), p)
        np.testing.assert_allclose(s0[0], s0[1], atol=1e-9)
        np.testing.assert_allclose(v0[0], v0[1], atol=1e-8)


@pytest.mark.parametrize(
    "blend, overshoot",
    [(-1.0, 0.0), (0.0, 0.0), (1.0, 0.0), (1.1, 1.925e-5), (1.5, 1.477e-3), (2.0, 7.35e-3)],
)
def test_blends_outside_zero_one_extrapolate_the_slide_as_documented(blend, overshoot):
    """Params' docstring: the blended recovery slide is monotone for w <= 1 and for w > 1
    overshoots its ends by the stated fraction of s_max (fine grid over the recovery)."""
    p = Params(recovery_shape="blend", recovery_blend=blend)
    u = jnp.linspace(0.0, 1.0, 200001)
    s = np.asarray(recovery_forcing(u, p)[1]) / p.s_max
    assert np.max(s) - 1.0 == pytest.approx(overshoot, rel=1e-3, abs=1e-12)
    assert -np.min(s) == pytest.approx(overshoot, rel=1e-3, abs=1e-12)  # symmetric at the catch
    assert np.all(np.diff(s) <= 1e-15) == (overshoot == 0.0)


# --- reference problems -------------------------------------------------------------------


def test_constant_thrust_reaches_the_analytic_terminal_speed():
    """m v' = F − k v² from rest: v(t) = v∞ tanh(t √(F k)/m), v∞ = √(F/k)."""
    p = preset("seed")
    F, dt, n = 900.0, 1e-2, 6000  # 60 s: tanh(15.2) = 1 - 1e-13
    f = (jnp.asarray(F), jnp.asarray(0.0), jnp.asarray(0.0))

    def step(y, _):
        y = rk4_step(y, dt, f, f, f, p, "baseline")
        return y, y[V]

    _, v = jax.lax.scan(step, jnp.zeros(N_STATE), None, length=n)
    t = dt * jnp.arange(1, n + 1)
    v_inf = np.sqrt(F / p.k_drag)
    exact = v_inf * np.tanh(np.asarray(t) * np.sqrt(F * p.k_drag) / p.m_total)
    np.testing.assert_allclose(v, exact, rtol=1e-9, atol=1e-10)
    assert float(v[-1]) == pytest.approx(v_inf, rel=1e-9)


@pytest.mark.parametrize("name", ["seed", "8+", "1x"])
def test_energy_closes_on_a_fine_step(name):
    p = preset(name)
    tr = simulate(p, 20.0, 1e-3, model="baseline")
    dEk = tr.E_k - tr.E_k[0]
    closure = jnp.abs(tr.E_in - tr.E_drag - dEk)[-1] / tr.E_in[-1]
    assert float(closure) < 1e-6
    mb = simulate(p, 20.0, 1e-3, model="multibody")
    closure = jnp.abs(mb.E_in - mb.E_drag + mb.E_internal - (mb.E_k - mb.E_k[0]))[-1] / mb.E_in[-1]
    assert float(closure) < 1e-6
    assert float(mb.W_dist[-1]) > 0


def _order(errors):
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


@pytest.mark.parametrize("model", ["baseline", "multibody"])
def test_transient_rk4_is_fourth_order(model):
    """Smooth sine² thrust; dt halves and the catch/finish stay on grid nodes (T = 2 s)."""
    p = preset("seed", thrust_kind="sine")
    ref = float(simulate(p, 4.0, 1e-4, model=model).v[-1])
    errs = [abs(float(simulate(p, 4.0, dt, model=model).v[-1]) - ref) for dt in (0.02, 0.01, 0.005)]
    assert np.all(np.abs(_order(errs) - 4.0) < 0.3), errs


def test_listing_stage_convention_loses_order_at_the_slide_jump():
    """What the seed's forcing evaluation does: first order once the slide term is on."""
    p = preset("seed", thrust_kind="sine")
    ref = float(simulate(p, 4.0, 1e-4, stages="inside").v[-1])
    errs = [
        abs(float(simulate(p, 4.0, dt, stages="listing").v[-1]) - ref) for dt in (0.02, 0.01, 0.005)
    ]
    assert np.all(np.abs(_order(errs) - 1.0) < 0.3), errs


@pytest.mark.parametrize("model", ["baseline", "multibody"])
def test_steady_state_is_fourth_order_for_smooth_thrust(model):
    p = preset("seed", thrust_kind="sine")
    ref = float(steady_state(p, n_drive=1024, n_recovery=1024, model=model).v_mean)
    errs = [
        abs(float(steady_state(p, n_drive=n, n_recovery=n, model=model).v_mean) / ref - 1)
        for n in (16, 32, 64)
    ]
    assert np.all(np.abs(_order(errs) - 4.0) < 0.35), errs


def test_beta_thrust_order_is_limited_by_its_catch_singularity():
    """Beta(2.5, 3) rises as u^1.5 from the catch, so RK4 converges at order ≈ 2.5, not 4."""
    p = preset("seed")
    ref = float(steady_state(p, n_drive=1024, n_recovery=1024).v_mean)
    errs = [
        abs(float(steady_state(p, n_drive=n, n_recovery=n).v_mean) / ref - 1) for n in (16, 32, 64)
    ]
    assert np.all(np.abs(_order(errs) - 2.5) < 0.3), errs
    assert errs[0] < 1e-4  # still well inside the 0.1 % the benchmark promises at n = 16


def _fourier_pitch(p: Params, t_eval, n=2**16):
    """Periodic pitch of I θ'' + c θ' + k θ = k_trim (s − s_max/2) by its Fourier series."""
    t = np.arange(n) * p.period / n
    s = np.asarray(forcing_at_time(jnp.asarray(t), p)[1])
    rhs = np.fft.rfft(p.k_trim * (s - 0.5 * p.s_max)) / n
    w = 2 * np.pi * np.arange(rhs.size) / p.period
    theta_k = rhs / (p.k_theta - p.Iyy * w**2 + 1j * p.c_theta * w)
    ph = np.exp(1j * np.outer(np.asarray(t_eval), w))
    coef = theta_k * np.where(np.arange(rhs.size) == 0, 1.0, 2.0)
    return np.real(ph @ coef)


@pytest.mark.parametrize("name", ["seed", "8+", "1x"])
def test_pitch_matches_the_analytic_periodic_oscillator(name):
    p = preset(name)
    st = steady_state(p, n_drive=128, n_recovery=128)
    exact = _fourier_pitch(p, st.t)
    amp = np.max(np.abs(exact))
    np.testing.assert_allclose(np.asarray(st.theta), exact, atol=1e-6 * amp)


@pytest.mark.parametrize("name", ["seed", "8+", "1x"])
@pytest.mark.parametrize("model", ["baseline", "multibody"])
@pytest.mark.parametrize("method", ["riccati", "shooting"])
def test_steady_state_is_periodic(model, method, name):
    st = steady_state(preset(name), model=model, method=method)
    assert float(st.residual) < 1e-9
    assert bool(st.valid)
    # a full stroke: input work is paid out as drag and slide work, ΔE_k = 0
    bal = st.E_in[-1] - st.E_drag[-1] + st.E_internal[-1]
    assert abs(float(bal / st.E_in[-1])) < 1e-6


@pytest.mark.parametrize("name", ["seed", "8+", "1x"])
def test_riccati_and_shooting_agree(name):
    a = steady_state(preset(name), method="riccati")
    b = steady_state(preset(name), method="shooting")
    # two RK4 discretisations of one orbit (linearised vs nonlinear stages): O(h⁴) apart
    np.testing.assert_allclose(a.v, b.v, rtol=1e-7)
    np.testing.assert_allclose(a.W_dist[-1], b.W_dist[-1], rtol=1e-6)


def test_long_transient_settles_onto_the_steady_orbit():
    p = preset("seed", thrust_kind="sine")  # smooth: both discretisations are accurate
    tr = simulate(p, 60.0, 1e-3)  # 30 strokes; the orbit attracts by ≈ 0.4 per stroke
    st = steady_state(p, n_drive=256, n_recovery=256)
    assert float(tr.v[-1]) == pytest.approx(float(st.v[0]), rel=1e-6)
    assert float(tr.theta[-1]) == pytest.approx(float(st.theta[0]), rel=1e-5)
    last = slice(-2001, None)
    v_mean = float(jnp.mean(tr.v[last][:-1]))
    assert v_mean == pytest.approx(float(st.v_mean), rel=1e-5)


# --- differentiation and batching ---------------------------------------------------------


def _features(st):
    return jnp.stack(
        [st.v_mean, st.W_dist[-1], jnp.sqrt(jnp.mean(st.omega[:-1] ** 2)), jnp.min(st.a)]
    )


#: parameter -> the value its derivatives are checked at
_GRADIENT_POINTS = {
    "alpha": 2.5,
    "beta": 0.15,
    "recovery_blend": 0.4,
    "drive_fraction": 0.45,
    "F_peak": 3000.0,
    "k_drag": 40.0,
}


@pytest.mark.parametrize("method", ["riccati", "shooting"])
def test_steady_state_gradients_match_finite_differences(method):
    """Each parameter's derivative of the features against a central difference at step
    1e-5 max(|x|, 1), at the point where all six take the values above. The derivatives
    come from one compiled Jacobian and the differences from one compiled forward solve (as
    twelve op-by-op tests, one per parameter and method, they took ~82 s of the suite)."""
    base = preset("seed", recovery_shape="blend")
    names = list(_GRADIENT_POINTS)
    x0 = jnp.array([_GRADIENT_POINTS[n] for n in names])

    def f(x):
        p = replace(base, **{n: x[i] for i, n in enumerate(names)})
        return _features(steady_state(p, method=method))

    diff = jax.jacfwd if method == "shooting" else jax.jacrev
    jac = np.asarray(jax.jit(diff(f))(x0))  # [feature, parameter]
    forward = jax.jit(f)
    for i, name in enumerate(names):
        h = 1e-5 * max(abs(float(x0[i])), 1.0)
        step = jnp.zeros_like(x0).at[i].set(h)
        fd = np.asarray((forward(x0 + step) - forward(x0 - step)) / (2 * h))
        np.testing.assert_allclose(
            jac[:, i], fd, rtol=2e-5, atol=1e-9 * float(np.max(np.abs(fd))), err_msg=name
        )


def test_vmap_equals_a_python_loop():
    base = preset("8+")
    alphas = jnp.array([0.0, 50.0, 200.0, 800.0])
    blends = jnp.array([0.0, 0.3, 0.6, 1.0])

    def one(a, b):
        return _features(steady_state(replace(base, alpha=a, recovery_blend=b)))

    batched = jax.vmap(one)(alphas, blends)
    looped = jnp.stack([one(a, b) for a, b in zip(alphas, blends, strict=True)])
    np.testing.assert_allclose(batched, looped, rtol=1e-12)


def test_vmap_over_a_batched_params_pytree():
    p = Params(
        alpha=np.array([1.0, 2.0]), recovery_blend=np.array([0.0, 1.0]), recovery_shape="blend"
    )
    axes = jax.tree.map(lambda x: 0 if np.ndim(x) else None, p)
    v = jax.vmap(lambda q: steady_state(q).v_mean, in_axes=(axes,))(p)
    for i in range(2):
        q = Params(
            alpha=float(p.alpha[i]),
            recovery_blend=float(p.recovery_blend[i]),
            recovery_shape="blend",
        )
        assert float(v[i]) == pytest.approx(float(steady_state(q).v_mean), rel=1e-12)


@pytest.mark.parametrize("model", ["baseline", "multibody"])
@pytest.mark.parametrize("method", ["riccati", "shooting"])
@pytest.mark.parametrize("norm", ["peak", "impulse"])
def test_kinematics_basis_gives_the_same_strokes(model, method, norm):
    """Two pitch solves (blend 0 and 1) reproduce the kinematics at any blend and thrust, so
    the steady stroke from the basis equals the one solved from the Params (to rounding)."""
    base = preset("seed", recovery_shape="blend", thrust_norm=norm)
    basis = kinematics_basis(base, n_drive=16, n_recovery=16, model=model)
    for alpha, beta, blend, f_peak in [
        (2.5, 0.15, 0.4, 3000.0),
        (0.8, 0.0, -0.6, 2500.0),  # blends outside [0, 1] (the linear extension)
        (4.0, 0.4, 1.7, 3600.0),
    ]:
        q = replace(base, alpha=alpha, beta=beta, recovery_blend=blend, F_peak=f_peak)
        a = steady_state(q, n_drive=16, n_recovery=16, model=model, method=method)
        b = steady_state(
            q, n_drive=16, n_recovery=16, model=model, method=method, kinematics=basis.at(q)
        )
        for field in ("v", "a", "a_left", "theta", "omega", "omega_dot", "s", "s_ddot"):
            x, y = np.asarray(getattr(a, field)), np.asarray(getattr(b, field))
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-12 * max(np.max(np.abs(x)), 1e-300))
        for field in ("E_in", "W_dist", "x"):
            np.testing.assert_allclose(getattr(b, field), getattr(a, field), rtol=1e-12)


def test_kinematics_basis_carries_the_drive_fraction_to_second_order():
    """With the drive fraction's Taylor terms, the basis gives the stroke at a drive fraction
    up to 0.04 from its centre: speed, pitch and the hull's acceleration within 0.1 % of their
    range of a direct solve (measured 0.08 %), less nearer the centre, and at the centre
    itself the direct solve; the fit's features within 0.05 %."""
    from rowbayes.infer import features_at, load_model_spec

    base = preset("seed", recovery_shape="blend", F_peak=3200.0, beta_a=2.6, beta_b=3.2)
    basis = kinematics_basis(base, n_drive=16, n_recovery=16, drive_derivative=True)
    errors = {}
    for e in (0.0, 0.02, -0.04, 0.04):
        q = replace(base, drive_fraction=base.drive_fraction + e, recovery_blend=0.7, alpha=3.0)
        a = steady_state(q, n_drive=16, n_recovery=16)
        b = steady_state(q, n_drive=16, n_recovery=16, kinematics=basis.at(q))
        err = 0.0
        for field in ("v", "theta", "a"):
            x, y = np.asarray(getattr(a, field)), np.asarray(getattr(b, field))
            err = max(err, float(np.max(np.abs(y - x)) / np.ptp(x)))
        errors[e] = err
    assert errors[0.0] < 1e-10
    assert max(errors.values()) < 1e-3, errors
    assert errors[0.02] < errors[0.04] / 2, errors
    # the features a fit compares, through the same basis
    spec = load_model_spec(Path(__file__).parents[1] / "models" / "seed_hull_imu.toml")
    q = replace(base, drive_fraction=base.drive_fraction - 0.04, stroke_rate_spm=30.0)
    direct = np.asarray(features_at(q, spec))
    via = np.asarray(
        features_at(
            q,
            spec,
            kinematics_basis(
                replace(q, drive_fraction=base.drive_fraction),
                n_drive=16,
                n_recovery=16,
                drive_derivative=True,
            ),
        )
    )
    np.testing.assert_allclose(via, direct, rtol=5e-4)


def test_kinematics_basis_batches_and_checks_its_grid():
    rates = jnp.array([24.0, 30.0, 36.0])
    base = preset("seed", recovery_shape="blend")
    basis = jax.vmap(
        lambda r: kinematics_basis(replace(base, stroke_rate_spm=r), n_drive=8, n_recovery=8)
    )(rates)
    assert basis.base.h.shape == (3, 16)

    def v_mean(r, b):
        q = replace(base, stroke_rate_spm=r, recovery_blend=0.3)
        return steady_state(q, n_drive=8, n_recovery=8, kinematics=b.at(q)).v_mean

    got = jax.vmap(v_mean)(rates, basis)
    want = [
        steady_state(
            replace(base, stroke_rate_spm=r, recovery_blend=0.3), n_drive=8, n_recovery=8
        ).v_mean
        for r in rates
    ]
    np.testing.assert_allclose(got, want, rtol=1e-13)
    # a batched basis and batched Params without vmap: the same kinematics, term by term
    blends = jnp.array([0.0, 0.3, 1.2])
    q = replace(base, stroke_rate_spm=rates, recovery_blend=blends, F_peak=base.F_peak * 1.1)
    whole = basis.at(q)
    for i in range(3):
        pick = partial(jax.tree.map, lambda a, i=i: a[i] if jnp.ndim(a) else a)
        one = pick(basis).at(pick(q))
        for x, y in zip(jax.tree.leaves(whole), jax.tree.leaves(one), strict=True):
            np.testing.assert_allclose(x[i], y, rtol=1e-14, atol=1e-14 * float(np.max(np.abs(y))))
    # its terms as Kinematics: blend 0, and the change from 0 to 1
    at0 = basis.at(replace(q, recovery_blend=jnp.zeros(3), F_peak=base.F_peak))
    np.testing.assert_allclose(basis.base.theta_nodes, at0.theta_nodes, rtol=1e-15, atol=0)
    one = kinematics_basis(base, n_drive=8, n_recovery=8)
    with pytest.raises(ValueError, match="kinematics has 16 steps"):
        steady_state(base, n_drive=16, n_recovery=16, kinematics=one.at(base))


# --- the seed's claims, as property tests -------------------------------------------------


def test_mean_speed_falls_with_drag():
    p = preset("seed")
    kd = jnp.linspace(20.0, 80.0, 13)
    v = jax.vmap(lambda k: steady_state(replace(p, k_drag=k), model="baseline").v_mean)(kd)
    assert np.all(np.diff(np.asarray(v)) < 0)
    # quadratic drag: v ∝ k_d^(-1/2) to within the fluctuation correction
    slope = np.polyfit(np.log(np.asarray(kd)), np.log(np.asarray(v)), 1)[0]
    assert slope == pytest.approx(-0.5, abs=0.02)


def test_mean_speed_rises_with_rate_at_fixed_impulse():
    p = preset("seed", thrust_norm="impulse", impulse=1500.0)
    rates = jnp.linspace(20.0, 40.0, 11)
    st = jax.vmap(lambda r: steady_state(replace(p, stroke_rate_spm=r), model="baseline"))(rates)
    assert np.all(np.diff(np.asarray(st.v_mean)) > 0)
    # What the model does with the oscillation (the paper says it "can" shrink): at fixed
    # impulse and drive fraction the speed range stays within ±1 % over 20–40 spm.
    rng = np.asarray(jnp.max(st.v, axis=1) - jnp.min(st.v, axis=1))
    assert np.ptp(rng) / rng.mean() < 0.02


def test_mass_changes_the_transient_more_than_the_steady_speed():
    p = preset("seed")
    light, heavy = replace(p, m_hull=200.0, m_crew=400.0), replace(p, m_hull=300.0, m_crew=600.0)
    v_l = float(steady_state(light, model="baseline").v_mean)
    v_h = float(steady_state(heavy, model="baseline").v_mean)
    assert abs(v_h / v_l - 1) < 0.01  # +50 % mass: < 1 % steady speed

    def rise_time(q):
        tr = simulate(q, 20.0, 2e-3, model="baseline")
        vbar = float(steady_state(q, model="baseline").v_mean)
        return float(tr.t[np.argmax(np.asarray(tr.v) > 0.9 * vbar)])

    assert rise_time(heavy) > 1.3 * rise_time(light)


def test_smoothness_sweep_does_what_the_model_does():
    """The paper says a smoother recovery lowers pitch-rate RMS and disturbance cost. In its own
    model the quintic recovery has a *higher* peak slide acceleration than the cosine
    (10/√3 vs π²/2 in units of s_max / T_r²), so jerk rises and pitch activity barely moves."""
    from rowbayes.report import figure_params, smoothness_sweep

    sw = smoothness_sweep(figure_params("seed", "multibody"), [0.0, 1.0])
    # features.jerk_rms (5 Hz band): +33 % here; the pointwise derivative at the solver's nodes
    # rises ~90 %, but that grows without bound with resolution at the slide's jumps.
    assert sw["jerk_rms"][1] > 1.25 * sw["jerk_rms"][0]
    assert abs(sw["omega_rms"][1] / sw["omega_rms"][0] - 1) < 0.01
    assert abs(sw["disturbance_per_m"][1] / sw["disturbance_per_m"][0] - 1) < 0.02
    assert sw["theta_rms"][1] > sw["theta_rms"][0]


def test_fields_cover_the_listing():
    names = {f.name for f in dataclasses.fields(Params)}
    assert set(PARAM_RANGES) <= names
