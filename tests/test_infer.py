"""Inference end to end: recovery of known parameters, the diagnostics gate, the posterior file,
the seed's least-squares path and the fit command."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
import xarray as xr

from rowbayes.cli import main
from rowbayes.infer import (
    check_convergence,
    cohort_data,
    fit_nuts,
    fit_table,
    load_datatree,
    load_model_spec,
    predict_features,
    prior_predictive,
    save_datatree,
)
from rowbayes.infer._fit import tree_stats
from rowbayes.infer._model import _forward, _inverse

MODELS = Path(__file__).parents[1] / "models"
PARAMS = ("alpha", "recovery_blend", "thrust_scale", "drive_fraction", "beta")


def _small_spec():
    """seed_hull_imu with a coarser simulator grid (v_mean within 2e-4) to keep tests quick."""
    spec = load_model_spec(MODELS / "seed_hull_imu.toml")
    return dataclasses.replace(spec, n_drive=8, n_recovery=8)


def _student_spec():
    """The small spec with a Student-t likelihood and no discrepancy: the other family."""
    return dataclasses.replace(_small_spec(), likelihood="student_t", nu=5.0, discrepancy=None)


def _cohort(spec, n_athletes, n_strokes, seed):
    """A cohort whose truth is one draw from the prior, its features from the model."""
    rng = np.random.default_rng(seed)
    tab = pd.DataFrame(
        {
            "athlete_id": np.repeat([f"A{i:02d}" for i in range(n_athletes)], n_strokes),
            "stroke_rate_spm": 30.0 + rng.normal(0.0, 0.4, n_athletes * n_strokes),
        }
    )
    # the noise and offsets scale with the features' spread and level: take them from the
    # seed cohort's pipeline features
    real = pd.read_csv(Path(__file__).parents[1] / "data" / "seed_cohort_features.csv")
    for f in spec.features:
        tab[f] = rng.choice(real[f].dropna().to_numpy(), len(tab))
    draw = prior_predictive(jax.random.key(seed), cohort_data(tab, spec), spec, draws=1)
    obs = np.asarray(draw["obs"][0])
    for j, f in enumerate(spec.features):
        tab[f] = obs[:, j]
    truth = {k: np.asarray(draw[k][0]) for k in PARAMS}
    return tab, truth


@pytest.fixture(scope="module")
def recovery():
    spec = _small_spec()
    tab, truth = _cohort(spec, n_athletes=4, n_strokes=8, seed=3)
    fit = fit_table(tab, spec, chains=2, draws=200, warmup=200, seed=0, progress=False)
    return spec, tab, truth, fit


def test_posterior_narrows_where_the_fisher_information_says(recovery):
    """Expected Fisher information of each transformed parameter at the prior median,
    I = Σ_f (∂μ_f/∂u)² / (σ_f²/n + s_f²) for an athlete's mean of n strokes, σ_f the stroke
    noise and s_f the budget's per-athlete offset: where I·prior_var ≫ 1 the data must shrink
    the posterior well below the prior; where ≪ 1 the posterior stays near the prior."""
    spec, tab, _, fit = recovery
    data = fit.data
    sigma = data.feature_scale * 1.0  # noise prior scale: typical σ_f
    offset = np.asarray(data.feature_level) * np.asarray(spec.discrepancy.athlete)
    rate = float(np.mean(data.pair_rate))
    u0 = {p.name: p.loc.loc for p in spec.inferred}

    def mu(u):
        vals = {k: _inverse(spec.param(k).transform, u[i]) for i, k in enumerate(PARAMS)}
        return predict_features(vals, rate, spec)

    J = jax.jacfwd(mu)(jnp.array([u0[k] for k in PARAMS]))
    n_per = data.n_strokes / data.n_athletes
    var = sigma**2 / n_per + offset**2
    info = np.sum(np.asarray(J) ** 2 / var[:, None], axis=0)
    prior_var = np.array(
        [spec.param(k).loc.scale ** 2 + spec.param(k).scale_prior ** 2 for k in PARAMS]
    )
    ratio = dict(zip(PARAMS, info * prior_var, strict=True))
    # measured: posterior sd / prior sd of the transformed parameter, median over athletes
    post, prior = fit.tree["posterior"].to_dataset(), fit.tree["prior"].to_dataset()

    def transformed(k, x):
        return np.asarray(_forward(spec.param(k).transform, x)).reshape(-1, 4)

    shrink = {
        k: float(
            np.median(
                transformed(k, post[k].values).std(axis=0)
                / transformed(k, prior[k].values).std(axis=0)
            )
        )
        for k in PARAMS
    }
    ess = min(fit.gate.min_ess_bulk, 400.0)
    se = 1 / np.sqrt(2 * ess)  # relative standard error of a posterior sd estimate
    # hull IMU features barely see the pitch-drag coefficient: uninformed, its posterior stays
    # as wide as a Gaussian prior x likelihood of that information says
    assert ratio["alpha"] < 0.5, ratio
    gaussian = 1 / np.sqrt(1 + ratio["alpha"])
    assert shrink["alpha"] > gaussian * (1 - 3 * se), (ratio, shrink, gaussian)
    # the most informed parameter narrows most, and well below its prior
    most = max(PARAMS, key=ratio.get)
    assert ratio[most] > 1.0, ratio
    assert shrink[most] == min(shrink.values()) and shrink[most] < 0.7, (ratio, shrink)


def test_predictive_and_loglik_come_from_the_recorded_draws():
    """Posterior predictive and log-likelihood from the recorded ``mu_pair`` and ``noise``
    draws: the log-likelihood equals NumPyro's on the model, and the predictive draws are
    Student-t(ν) around μ with scale σ (Kolmogorov–Smirnov, fixed seed)."""
    import numpyro
    from scipy import stats

    from rowbayes.infer._fit import _predictive_and_loglik
    from rowbayes.infer._model import observation_model, rowing_model

    spec = _student_spec()
    tab, _ = _cohort(spec, n_athletes=3, n_strokes=6, seed=2)
    data = cohort_data(tab, spec)
    data = dataclasses.replace(data, mask=data.mask & (np.arange(data.n_strokes) % 5 != 0)[:, None])
    draws = prior_predictive(jax.random.key(4), data, spec, draws=40)
    flat = {k: v for k, v in draws.items() if k != "obs"}
    ppc, ll = _predictive_and_loglik(jax.random.key(5), data, spec, flat, chains=2)
    assert ppc.shape == ll.shape == (2, 20, data.n_strokes, len(spec.features))
    ref = numpyro.infer.log_likelihood(rowing_model, flat, data, spec, obs=data.obs_filled())["obs"]
    ref = np.where(data.mask[None], np.asarray(ref), np.nan).reshape(ll.shape)
    np.testing.assert_allclose(ll, ref, rtol=1e-12)
    assert np.isnan(ll[..., ~data.mask]).all()
    lik = observation_model(data, spec, flat["mu_pair"], flat["noise"])
    z = (ppc.reshape(lik.batch_shape) - np.asarray(lik.loc)) / np.asarray(lik.scale)
    assert stats.kstest(z.ravel(), stats.t(spec.nu).cdf).pvalue > 1e-3


def test_precomputed_kinematics_give_the_same_likelihood_and_gradient():
    """The model's potential and its gradient with each pair's kinematics solved once
    (``CohortData.kinematics``) equal those solving them inside the likelihood; a spec whose
    kinematics differ from the ones the data were arranged for does not use them."""
    from numpyro.infer.util import potential_energy

    from rowbayes.infer._model import _basis_for, prior_draws, rowing_model

    # the drive fraction fixed: the basis is then exact (inferred, it is a second-order Taylor
    # expansion, tests/test_sim.py)
    small = _small_spec()
    fixed = dataclasses.replace(small.param("drive_fraction"), level="fixed", value=0.45)
    params = tuple(fixed if p.name == "drive_fraction" else p for p in small.parameters)
    spec = dataclasses.replace(small, parameters=params)
    tab, _ = _cohort(small, n_athletes=3, n_strokes=6, seed=2)
    data = cohort_data(tab, spec)
    assert _basis_for(data, spec) is not None
    plain = dataclasses.replace(data, kinematics=None)

    def potential(d):
        # jitted whole: NumPyro's initialize_model runs the model op by op (this test 43 -> 25 s)
        obs = {"obs": d.obs_filled()}
        return jax.jit(
            jax.value_and_grad(lambda z: potential_energy(rowing_model, (d, spec), obs, z))
        )

    z = {
        k: v[0] for k, v in prior_draws(jax.random.key(0), data, spec, 15).initial_params(1).items()
    }
    with_basis, without = potential(data), potential(plain)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x = jax.tree.map(lambda v: v + 0.3 * rng.standard_normal(np.shape(v)), z)
        (a, ga), (b, gb) = with_basis(x), without(x)
        assert float(a) == pytest.approx(float(b), rel=1e-12)
        for k in ga:
            np.testing.assert_allclose(ga[k], gb[k], rtol=1e-9, atol=1e-9 * float(jnp.abs(a)))
    # the preset's overrides set the basis key: other force-curve values must not reuse it
    overrides = tuple((k, 2.4) if k == "beta_a" else (k, v) for k, v in spec.overrides)
    assert _basis_for(data, dataclasses.replace(spec, overrides=overrides)) is None
    # a spec that infers a parameter the basis cannot carry (a force-curve shape) has none
    shape = dataclasses.replace(
        spec.param("beta"), name="beta_a", loc=type(spec.param("beta").loc)(0.96, 0.1)
    )
    params = (*spec.parameters, shape)
    tab8 = tab.assign(**{f: 0.0 for f in spec.features})
    assert cohort_data(tab8, dataclasses.replace(spec, parameters=params)).kinematics is None


def test_stroke_power_is_the_thrust_work_over_the_period():
    """``stroke_power`` [W] is the mean of F_thrust · v over the stroke (eq. 6 over T): the
    config's 16-point prediction, with and without a kinematics basis, against a trapezoid
    mean on a 64-point stroke (second order: 8e-5 apart)."""
    from rowbayes.infer import features_at
    from rowbayes.sim import kinematics_basis, steady_state

    spec = load_model_spec(MODELS / "hull_imu_gps_power.toml")
    q = spec.base_params()
    i = spec.features.index("stroke_power")
    fine = steady_state(q, n_drive=64, n_recovery=64)
    reference = np.trapezoid(np.asarray(fine.F_thrust * fine.v), np.asarray(fine.t))
    reference /= float(fine.period)
    basis = kinematics_basis(q, n_drive=spec.n_drive, n_recovery=spec.n_recovery)
    for b in (None, basis):
        assert float(features_at(q, spec, b)[i]) == pytest.approx(reference, rel=3e-4)


def test_svi_draws_carry_predictive_and_loglik():
    """The SVI path records mu_pair for each guide draw, so its posterior predictive and
    log-likelihood come out like NUTS's: finite where observed, NaN where masked."""
    from rowbayes.infer._fit import fit_svi

    spec = _small_spec()
    tab, _ = _cohort(spec, n_athletes=3, n_strokes=6, seed=1)
    data = cohort_data(tab, spec)
    data = dataclasses.replace(data, mask=data.mask & (np.arange(data.n_strokes) % 4 != 0)[:, None])
    with jax.numpy_rank_promotion("allow"):  # NumPyro's AutoNormal.sample_posterior promotes
        res = fit_svi(data, spec, draws=50, steps=300, progress=False)
    shape = (1, 50, data.n_strokes, len(spec.features))
    assert res.posterior_predictive.shape == res.log_likelihood.shape == shape
    assert np.isfinite(res.posterior_predictive).all()
    assert np.isfinite(res.log_likelihood[..., data.mask]).all()
    assert np.isnan(res.log_likelihood[..., ~data.mask]).all()


def test_posterior_file_round_trip(recovery, tmp_path):
    spec, _, _, fit = recovery
    path = save_datatree(fit.tree, tmp_path / "post.nc")
    dt = load_datatree(path)
    for g in (
        "posterior",
        "sample_stats",
        "observed_data",
        "posterior_predictive",
        "log_likelihood",
        "prior",
    ):
        assert g in dt.children, g
    post = dt["posterior"].to_dataset()
    assert list(post["alpha"].dims) == ["chain", "draw", "athlete"]
    assert list(post["athlete"].values) == list(fit.data.athlete_ids)
    assert list(dt["observed_data"]["feature"].values) == list(spec.features)
    assert dt.attrs["model_name"] == "seed_hull_imu" and "gate_passed" in dt.attrs
    assert "rowbayes_version" in dt.attrs and "config" in dt.attrs
    np.testing.assert_allclose(post["alpha"].values, fit.tree["posterior"]["alpha"].values)


def test_tree_depth_counts_doublings_as_numpyro_does():
    """A depth-d tree has 2^(d-1) ... 2^d - 1 leapfrog steps (NumPyro's max_tree_depth=5 stops
    at 31); ArviZ's NumPyro converter counts the same depths."""
    steps = np.array([1, 2, 3, 4, 7, 8, 15, 16, 31, 255])
    got = tree_stats(steps, max_depth=5)
    np.testing.assert_array_equal(got["tree_depth"], [1, 2, 2, 3, 3, 4, 4, 5, 5, 8])
    np.testing.assert_array_equal(got["reached_max_tree_depth"], steps >= 16)
    np.testing.assert_array_equal(got["n_steps"], steps)


def test_gate_notes_trees_that_reached_the_maximum_depth(recovery):
    """The file records which transitions reached the sampling trees' maximum depth, and the
    gate counts them in a note (an efficiency warning, not a failure)."""
    _, _, _, fit = recovery
    stats = fit.tree["sample_stats"].to_dataset()
    depth = stats["tree_depth"].values
    max_depth = fit_nuts.__kwdefaults__["max_tree_depth"]
    np.testing.assert_array_equal(stats["reached_max_tree_depth"].values, depth >= max_depth)
    # the same tree with every transition marked as capped: the note counts them all
    capped = fit.tree.copy()
    capped["sample_stats"] = stats.assign(
        reached_max_tree_depth=xr.ones_like(stats["reached_max_tree_depth"])
    )
    gate = check_convergence(capped, ["alpha"])
    assert gate.n_max_treedepth == depth.size
    assert any("maximum tree depth" in n for n in gate.notes)


def divergence_rate_bound(n_divergent: int, n: int, confidence: float = 0.99) -> float:
    """One-sided Clopper–Pearson upper confidence bound on a divergence rate."""
    from scipy import stats

    return float(stats.beta.ppf(confidence, n_divergent + 1, n - n_divergent))


def test_seed_style_cohort_fits_without_divergences():
    """The four corners of the seed cohort's design (pipeline features of mock-real sessions:
    blend 0 and 1 by α 1.2 and 3.4) with the shipped config as it ships
    sample without divergences: their rate is below 1 % at 99 % confidence (no divergence in
    the 800 transitions bounds it at 0.57 %, one at 0.83 %; two fail). (Whether the gate passes
    is measured on the whole 36-athlete cohort by the benchmark.)"""
    table = pd.read_csv(Path(__file__).parents[1] / "data" / "seed_cohort_features.csv")
    table = table[table.athlete_id.isin(["A01", "A06", "A31", "A36"])]
    spec = load_model_spec(MODELS / "seed_hull_imu.toml")
    data = cohort_data(table, spec)
    res = fit_nuts(data, spec, chains=4, draws=200, warmup=200, seed=0, progress=False)
    diverging = res.sample_stats["diverging"]
    assert diverging.shape == (4, 200)
    assert divergence_rate_bound(int(diverging.sum()), diverging.size) < 0.01, diverging.sum()


def test_least_squares_is_the_seeds_sysid_per_athlete():
    """The seed's SysID path: per athlete, the optimiser fits the data at least as well as the
    truth does, and its Gauss–Newton covariance reports what the features cannot identify."""
    from rowbayes.infer import fit_sysid

    spec = _small_spec()
    tab, truth = _cohort(spec, n_athletes=3, n_strokes=15, seed=7)
    data = cohort_data(tab, spec)
    res, est = fit_sysid(data, spec, bootstrap=3)
    assert res.samples["alpha"].shape == (1, 3, 3)
    for a in range(3):
        rows = data.stroke_athlete == a
        vals = {k: truth[k][a] for k in PARAMS}
        mu = np.stack([np.asarray(predict_features(vals, r, spec)) for r in data.pair_rate])
        res_t = np.where(
            data.mask[rows], (data.obs[rows] - mu[data.stroke_pair[rows]]) / data.feature_scale, 0.0
        )
        assert est.cost[a] <= 0.5 * np.sum(res_t**2) * (1 + 1e-6)
    sd = np.sqrt(np.diagonal(est.gn_cov, axis1=1, axis2=2))
    prior_sd = np.array([np.hypot(p.loc.scale, p.scale_prior) for p in spec.inferred])
    # relative to its prior, α stays poorly identified, while the drive fraction, which the
    # pipeline measures directly, is pinned down (where α and β trade, the Gauss-Newton
    # covariance of the others can blow up: the seed's intervals are not to be trusted)
    ratio = dict(zip(est.names, (sd / prior_sd).T, strict=True))
    assert np.all(ratio["alpha"] > 0.3), ratio
    assert np.all(ratio["drive_fraction"] < 0.1), ratio
    # the pairs' precomputed kinematics give the strokes of solving them in every residual, to
    # the basis' second order in the drive fraction (features within 0.05 %): the estimates
    # agree to 0.002 on the sampling scale (measured 7e-4: 0.07 % in α, the blend, ...)
    assert data.kinematics is not None
    _, est_solved = fit_sysid(dataclasses.replace(data, kinematics=None), spec, bootstrap=3)
    np.testing.assert_allclose(est_solved.estimate, est.estimate, rtol=0, atol=2e-3)
    # the posterior file of the path, for one of these athletes (the same residual shapes)
    one = tab[tab.athlete_id == "A00"]
    fit = fit_table(one, spec, method="least_squares", seed=0, progress=False)
    assert fit.tree.attrs["method"] == "least_squares" and not fit.gate.checked
    assert fit.tree["posterior"]["alpha"].shape == (1, 30, 1)  # 30 bootstrap replicates
    with pytest.warns(FutureWarning, match="least_squares"):  # the deprecated name
        old = fit_table(one, spec, method="map", seed=0, progress=False)
    assert old.tree.attrs["method"] == "least_squares"


def test_fit_cli(tmp_path, capsys):
    """`rowbayes fit` end to end: a fit too short to converge fails the gate loudly and says so
    in the posterior file; an existing output, a bad config and bad options are refused."""
    spec = _small_spec()
    tab, _ = _cohort(spec, n_athletes=2, n_strokes=4, seed=9)
    table = tmp_path / "features.csv"
    tab.to_csv(table, index=False)
    cfg = tmp_path / "small.toml"
    cfg.write_text(
        (MODELS / "seed_hull_imu.toml")
        .read_text()
        .replace("n_drive = 16", "n_drive = 8")
        .replace("n_recovery = 16", "n_recovery = 8")
    )
    out = tmp_path / "post.nc"
    args = [
        "fit",
        str(table),
        "--model",
        str(cfg),
        "--out",
        str(out),
        "--chains",
        "2",
        "--draws",
        "20",
        "--warmup",
        "5",
        "--target-accept",
        "0.85",
        "--quiet",
    ]
    assert main([*args, "--strict"]) == 3  # too short to converge: the gate fails loudly
    captured = capsys.readouterr()
    assert "DIAGNOSTICS GATE FAILED" in captured.err and out.exists()
    # and the posterior file records the failure and its reasons
    attrs = load_datatree(out).attrs
    assert attrs["target_accept"] == 0.85
    assert attrs["gate_passed"] == 0
    assert "R-hat" in attrs["gate_problems"] or "ESS" in attrs["gate_problems"]
    assert "alpha" in captured.out and "A00" in captured.out
    assert main(args) == 2  # exists
    assert "--force" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[model]\npreset = 'seed'\n")
    assert main(["fit", str(table), "--model", str(bad), "--out", str(tmp_path / "x.nc")]) == 2
    assert "likelihood.features" in capsys.readouterr().err
    for option, value in [("--target-accept", "1.5"), ("--draws", "0"), ("--chains", "two")]:
        with pytest.raises(SystemExit) as exc:  # argparse: one usage line naming the option
            main(
                [
                    "fit",
                    str(table),
                    "--model",
                    str(cfg),
                    "--out",
                    str(tmp_path / "y.nc"),
                    option,
                    value,
                ]
            )
        assert exc.value.code == 2 and option in capsys.readouterr().err
    assert not (tmp_path / "y.nc").exists()


def test_offsets_integrated_out_are_the_multivariate_normal():
    """Conditioning, the cohort's offset c_f ~ N(0, B_f²) and each athlete's δ_af ~ N(0, s_f²)
    are integrated out: the factor equals the log-density of all strokes of each feature under
    N(μ, σ²I + s² [same athlete] + B² 11ᵀ) (SciPy), and the recorded shift is E[c + δ_a | y]
    (Gaussian conditioning of the latent (c, δ_1, ..., δ_A))."""
    from numpyro.handlers import seed, substitute
    from scipy import stats

    from rowbayes.infer._model import _noise_sd, _offset_marginal

    spec = _small_spec()
    tab, _ = _cohort(spec, n_athletes=2, n_strokes=5, seed=4)
    tab.loc[tab.index[:2], "stroke_rate_spm"] = 34.0  # athlete A00: two rate bins
    data = cohort_data(tab, spec)
    data = dataclasses.replace(data, mask=data.mask & (np.arange(data.n_strokes) != 3)[:, None])
    nf = len(spec.features)
    rng = np.random.default_rng(1)
    mu_pair = jnp.asarray(data.obs.mean(0) + 0.1 * data.feature_scale * rng.normal(size=(3, nf)))
    tau, rho = jnp.linspace(0.5, 1.5, nf), jnp.linspace(0.7, 1.3, nf)
    marginal = substitute(seed(_offset_marginal, 0), data={"discrepancy_scale": rho})
    log_p, shift = marginal(data, spec, mu_pair, tau, data.obs_filled())
    sigma = np.asarray(_noise_sd(data, tau))
    s = np.asarray(data.feature_level) * np.asarray(spec.discrepancy.athlete) * np.asarray(rho)
    b = np.asarray(data.feature_level) * np.asarray(spec.discrepancy.cohort)
    ref, ref_shift = 0.0, np.zeros((2, nf))
    for f in range(nf):
        rows = data.mask[:, f]
        who = data.stroke_athlete[rows]
        r = data.obs[rows, f] - np.asarray(mu_pair)[data.stroke_pair[rows], f]
        Z = np.column_stack([np.ones(rows.sum()), who == 0, who == 1]).astype(float)
        prior = np.diag([b[f] ** 2, s[f] ** 2, s[f] ** 2])
        cov = sigma[f] ** 2 * np.eye(rows.sum()) + Z @ prior @ Z.T
        ref += stats.multivariate_normal(np.zeros(rows.sum()), cov).logpdf(r)
        latent = prior @ Z.T @ np.linalg.solve(cov, r)  # E[(c, δ_0, δ_1) | r]
        ref_shift[:, f] = latent[0] + latent[1:]
    assert float(log_p) == pytest.approx(ref, rel=1e-10)
    np.testing.assert_allclose(np.asarray(shift), ref_shift, rtol=1e-9)


def test_generative_offsets_are_budget_sized_and_shared_per_athlete():
    """Generating (obs=None), ``mu_pair`` moves by δ_af + c_f at the same parameters:
    δ_af = L_f a_f ρ_f z_af (the same for every rate bin of an athlete) and c_f = L_f b_f z_f,
    with L_f the feature's typical value and a_f, b_f the budget's fractions."""
    from numpyro.handlers import seed, substitute, trace

    from rowbayes.infer import rowing_model

    spec = _small_spec()
    plain = dataclasses.replace(spec, discrepancy=None)
    tab, _ = _cohort(spec, n_athletes=2, n_strokes=6, seed=4)
    tab.loc[tab.index[:3], "stroke_rate_spm"] = 34.0
    data = cohort_data(tab, spec)
    assert len(data.pair_rate) == 3
    nf = len(spec.features)
    rng = np.random.default_rng(0)
    fixed = {f"{k}_z": rng.normal(size=2) for k in PARAMS} | {
        "discrepancy_scale": np.linspace(0.5, 1.5, nf),
        "discrepancy_z": rng.normal(size=(2, nf)),
        "discrepancy_cohort_z": rng.normal(size=nf),
    }
    fixed = {k: jnp.asarray(v, dtype=float) for k, v in fixed.items()}

    def mu(s):
        model = substitute(seed(rowing_model, 0), data=fixed)
        return np.asarray(trace(model).get_trace(data, s)["mu_pair"]["value"])

    level = np.asarray(data.feature_level)
    delta = (
        level * np.asarray(spec.discrepancy.athlete) * np.asarray(fixed["discrepancy_scale"])
    ) * np.asarray(fixed["discrepancy_z"])
    cohort = level * np.asarray(spec.discrepancy.cohort) * np.asarray(fixed["discrepancy_cohort_z"])
    np.testing.assert_allclose(
        mu(spec) - mu(plain), delta[data.pair_athlete] + cohort, rtol=1e-9, atol=1e-12
    )


def test_fit_records_the_offsets_scale_and_the_cohort_offset(recovery):
    _, _, _, fit = recovery
    post, prior = fit.tree["posterior"].to_dataset(), fit.tree["prior"].to_dataset()
    name = "discrepancy_scale"
    assert post[name].dims == prior[name].dims == ("chain", "draw", "feature")
    assert "discrepancy_z" not in post and "discrepancy_cohort_z" not in post  # integrated out
    ident = fit.tree["identifiability"].to_dataset()
    assert set(np.unique(ident["verdict"].values)) <= {"identified", "weak", "prior", "fragile"}
    assert set(ident["parameter"].values) == set(PARAMS)


def test_outlier_test_flags_the_outlier_and_leaves_a_lost_feature_alone():
    """A feature the pipeline lost in every stroke of an athlete (NaN) flags no cell and
    warns nothing (the suite turns warnings into errors); a cell 20 robust sds out is flagged,
    and it alone."""
    from rowbayes.infer import outlier_cells

    obs = np.random.default_rng(0).normal(size=(12, 3))
    obs[:, 1] = np.nan
    obs[4, 0] = 20.0
    out = outlier_cells(obs, np.zeros(12, int), np.zeros(12, int), np.zeros(1, int))
    assert out[4, 0] and out.sum() == 1
