"""Model configs: the shipped ones load; a bad one names the offending key."""

import dataclasses
import tomllib
from pathlib import Path

import jax
import numpy as np
import numpyro.distributions as dist
import pandas as pd
import pytest
from numpyro.handlers import seed, trace

from rowbayes._errors import InputError
from rowbayes.infer import (
    cohort_data,
    error_budget,
    load_model_spec,
    parse_model_spec,
    prior_predictive,
    rowing_model,
)

MODELS = sorted((Path(__file__).parents[1] / "models").glob("*.toml"))


@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.name)
def test_shipped_configs_load(path):
    spec = load_model_spec(path)
    assert spec.inferred and spec.features
    spec.base_params()
    assert parse_model_spec(tomllib.loads(path.read_text()), str(path)) == spec


@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.name)
def test_shipped_configs_carry_the_measured_budget_and_beta_per_athlete(path):
    spec = load_model_spec(path)
    assert spec.likelihood == "normal" and spec.discrepancy is not None
    for i, f in enumerate(spec.features):
        budget = error_budget(spec.preset)[f]
        assert (spec.discrepancy.athlete[i], spec.discrepancy.cohort[i]) == budget, f
    level = {p.name: p.level for p in spec.parameters}
    assert level["alpha"] == level["beta"] == level["drive_fraction"] == "athlete"


def test_the_three_required_configs_exist():
    names = {p.stem for p in MODELS}
    assert {"seed_hull_imu", "hull_imu_gps", "eight_hull_imu_gps"} <= names


def _centred_blend_and_thrust(spec):
    """The spec with the blend and the thrust scale centred and the rest non-centred (the
    shipped configs centre the drive fraction alone): both parametrisations in one spec. On a
    coarse simulator grid: the tests here check the prior, which the grid does not change, and
    thousands of prior-predictive simulations at the shipped grid took 20 s each."""
    params = tuple(
        dataclasses.replace(p, centered=p.name in ("recovery_blend", "thrust_scale"), scale_min=0.0)
        for p in spec.parameters
    )
    return dataclasses.replace(spec, parameters=params, n_drive=8, n_recovery=8)


def _base():
    return tomllib.loads((Path(__file__).parents[1] / "models" / "seed_hull_imu.toml").read_text())


@pytest.mark.parametrize(
    "edit, key, words",
    [
        (lambda d: d["model"].update(preset="4x"), "model.preset", "is not a preset"),
        (lambda d: d.update(extra={}), "extra", "unknown key"),
        (
            lambda d: d["likelihood"].update(features=["speed"]),
            "likelihood.features",
            "not a feature",
        ),
        (lambda d: d["likelihood"].update(nu=-1), "likelihood.nu", "must be positive"),
        (lambda d: d.update(sampler={"target_accept": 1.2}), "sampler.target_accept", "(0, 1)"),
        (lambda d: d.update(sampler={"max_depth": 5}), "sampler.max_depth", "unknown key"),
        (
            lambda d: d["likelihood"].update(discrepancy=0.5),
            "likelihood.discrepancy",
            "must be a table",
        ),
        (
            lambda d: d["likelihood"]["discrepancy"]["athlete"].update(check_area=-0.1),
            "likelihood.discrepancy.athlete.check_area",
            "must be >= 0",
        ),
        (
            lambda d: d["likelihood"]["discrepancy"]["cohort"].update(acc_rms=0.1),
            "likelihood.discrepancy.cohort.acc_rms",
            "unknown key",
        ),
        (
            lambda d: d["likelihood"].update(family="student_t"),
            "likelihood.family",
            "needs the normal family",
        ),
        (
            lambda d: d["parameters"].update(gamma={"level": "fixed", "value": 1}),
            "parameters.gamma",
            "unknown parameter",
        ),
        (
            lambda d: d["parameters"]["alpha"].update(level="team"),
            "parameters.alpha.level",
            "unknown",
        ),
        (lambda d: d["parameters"]["alpha"].update(loc=[1.0]), "parameters.alpha.loc", "must be"),
        (lambda d: d["parameters"]["alpha"].pop("scale"), "parameters.alpha.scale", "missing"),
        (
            lambda d: d["model"].update(overrides={"alpha": -1.0}),
            "model.overrides",
            "outside its range",
        ),
        (lambda d: d["model"].update(overrides={}), "model.overrides", "not 'blend'"),
        (
            lambda d: d["parameters"]["alpha"].update(transform="linear"),
            "parameters.alpha.transform",
            "use 'log'",
        ),
        (
            lambda d: d["parameters"]["alpha"].update(centered="yes"),
            "parameters.alpha.centered",
            "true or false",
        ),
        (
            lambda d: d["parameters"].update(
                alpha={"level": "pooled", "loc": [0.8, 0.5], "centered": True}
            ),
            "parameters.alpha.centered",
            "only athlete-level",
        ),
        (
            lambda d: d["parameters"]["alpha"].update(centered=False, scale_min=0.02),
            "parameters.alpha.scale_min",
            "only centred",
        ),
        (
            lambda d: d["parameters"]["alpha"].update(centered=True, scale_min=-0.1),
            "parameters.alpha.scale_min",
            "positive",
        ),
    ],
)
def test_bad_config_names_the_key(edit, key, words):
    d = _base()
    edit(d)
    with pytest.raises(InputError) as err:
        parse_model_spec(d, "models/x.toml")
    msg = str(err.value)
    assert f"column '{key}'" in msg and words in msg and "models/x.toml" in msg


def test_unreadable_config(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[model\nname=")
    with pytest.raises(InputError, match="invalid TOML"):
        load_model_spec(bad)
    with pytest.raises(InputError, match="not found"):
        load_model_spec(tmp_path / "none.toml")


def test_cohort_data_bins_rates_and_masks_missing_features():
    spec = load_model_spec(MODELS[0].parent / "hull_imu_gps.toml")
    rng = np.random.default_rng(0)
    tab = pd.DataFrame(
        {"athlete_id": ["b", "a", "a", "a", "b"], "stroke_rate_spm": [30.2, 24.1, 24.4, 30.0, 30.6]}
    )
    for f in spec.features:
        tab[f] = rng.normal(size=5)
    tab.loc[1, "gps_speed"] = np.nan
    data = cohort_data(tab, spec)
    assert data.athlete_ids == ("a", "b")
    assert len(data.pair_rate) == 3  # a@24, a@30, b@30
    assert (
        not data.mask[1, spec.features.index("gps_speed")]
        and data.mask.sum() == 5 * len(spec.features) - 1
    )
    with pytest.raises(InputError, match="not in the table"):
        cohort_data(tab.drop(columns="gps_speed"), spec)


def test_prior_predictive_has_the_model_shapes():
    spec = _centred_blend_and_thrust(load_model_spec(MODELS[0].parent / "seed_hull_imu.toml"))
    tab = pd.DataFrame(
        {
            "athlete_id": np.repeat(["a", "b", "c"], 4),
            "stroke_rate_spm": np.tile([28.0, 28.5, 32.0, 32.2], 3),
        }
    )
    for f in spec.features:
        tab[f] = 0.0
    data = cohort_data(tab, spec)
    draws = prior_predictive(jax.random.key(0), data, spec, draws=3)
    assert draws["obs"].shape == (3, 12, len(spec.features))
    assert draws["alpha"].shape == (3, 3) and np.all(np.asarray(draws["alpha"]) > 0)
    # each value is its config transform's inverse of the sampled transformed value
    assert spec.param("recovery_blend").transform == "linear"
    np.testing.assert_array_equal(draws["recovery_blend"], draws["recovery_blend_u"])
    np.testing.assert_allclose(
        draws["alpha"],
        np.exp(draws["alpha_loc"][:, None] + draws["alpha_scale"][:, None] * draws["alpha_z"]),
        rtol=1e-12,
    )
    d = _base()
    d["parameters"]["recovery_blend"].update(transform="logit", loc=[0.0, 1.0], centered=True)
    logit = prior_predictive(jax.random.key(0), data, parse_model_spec(d), draws=3)
    blend = np.asarray(logit["recovery_blend"])
    np.testing.assert_allclose(blend, 1 / (1 + np.exp(-logit["recovery_blend_u"])), rtol=1e-12)
    assert np.all((blend > 0) & (blend < 1))
    assert np.all(np.isfinite(np.asarray(draws["obs"])))


def test_centred_and_non_centred_are_the_same_prior():
    """``centered`` changes the sampler's coordinates, not the model: both give the same prior
    distribution of the per-athlete values (two-sample KS on 2000 draws each, p > 0.001), and
    the population spreads are HalfNormal(scale prior) in both (one-sample KS)."""
    from scipy import stats

    spec = _centred_blend_and_thrust(load_model_spec(MODELS[0].parent / "seed_hull_imu.toml"))
    assert spec.param("recovery_blend").centered and not spec.param("alpha").centered
    flipped = dataclasses.replace(
        spec,
        parameters=tuple(dataclasses.replace(p, centered=not p.centered) for p in spec.parameters),
    )
    tab = pd.DataFrame({"athlete_id": ["a", "b"], "stroke_rate_spm": [30.0, 31.0]})
    for f in spec.features:
        tab[f] = 0.0
    data = cohort_data(tab, spec)
    a = prior_predictive(jax.random.key(1), data, spec, draws=2000)
    b = prior_predictive(jax.random.key(2), data, flipped, draws=2000)
    assert "recovery_blend_u" in a and "recovery_blend_z" in b
    for name in ("alpha", "recovery_blend", "thrust_scale"):
        x, y = np.asarray(a[name])[:, 0], np.asarray(b[name])[:, 0]
        assert stats.ks_2samp(x, y).pvalue > 1e-3, name
    # non-centred, the spread is sampled as w with σ = σ₀ softplus(w): still HalfNormal,
    # its density in w that of σ times the Jacobian dσ/dw = σ₀ sigmoid(w)
    assert "alpha_scale_w" in a and "recovery_blend_scale_w" in b
    site = trace(seed(rowing_model, 0)).get_trace(data, spec)["alpha_scale_w"]
    sd, w = spec.param("alpha").scale_prior, np.linspace(-6.0, 4.0, 11)
    s0 = sd / 10
    sigma = s0 * np.logaddexp(0.0, w)
    expected = stats.halfnorm(scale=sd).logpdf(sigma) + np.log(s0 / (1 + np.exp(-w)))
    np.testing.assert_allclose(site["fn"].log_prob(w), expected, rtol=1e-10)
    for draws in (a, b):
        for p in spec.parameters:
            if p.level == "athlete":
                halfnormal = stats.halfnorm(scale=p.scale_prior).cdf
                x = np.asarray(draws[f"{p.name}_scale"])
                assert stats.kstest(x, halfnormal).pvalue > 1e-3, p.name


def test_prior_draws_are_the_models_prior_and_start_chains_at_block_medians():
    """``prior_draws`` (the model's sample statements without the simulator) draws what the
    full model's prior predictive draws (two-sample KS, p > 0.001), and each chain starts at
    the median of its own block of 15 draws, mapped to the unconstrained space."""
    from scipy import stats

    from rowbayes.infer._model import _from_standard_normal, prior_draws

    spec = _centred_blend_and_thrust(load_model_spec(MODELS[0].parent / "seed_hull_imu.toml"))
    tab = pd.DataFrame({"athlete_id": ["a", "b"], "stroke_rate_spm": [30.0, 31.0]})
    for f in spec.features:
        tab[f] = 0.0
    data = cohort_data(tab, spec)
    prior = prior_draws(jax.random.key(1), data, spec, 2000)
    full = prior_predictive(jax.random.key(2), data, spec, draws=2000)
    assert prior.values["noise"].shape == (2000, len(spec.features))
    assert "obs" not in prior.values and "mu_pair" not in prior.values
    for name in ("alpha", "recovery_blend", "thrust_scale", "alpha_scale", "noise",
                 "discrepancy_scale"):  # fmt: skip
        x, y = (
            prior.values[name].reshape(2000, -1)[:, 0],
            np.asarray(full[name]).reshape(2000, -1)[:, 0],
        )
        assert stats.ks_2samp(x, y).pvalue > 1e-3, name
    # latent sites only, each with its map to the unconstrained space
    # (the cohort's and the athletes' offsets are integrated out in a fit: not among them)
    assert set(prior.transforms) == {
        "alpha_loc", "alpha_scale_w", "alpha_z", "recovery_blend_loc", "recovery_blend_scale",
        "recovery_blend_u", "thrust_scale_loc", "thrust_scale_scale", "thrust_scale_u", "noise",
        "drive_fraction_loc", "drive_fraction_scale_w", "drive_fraction_z", "beta_loc",
        "beta_scale_w", "beta_z", "discrepancy_scale",
    }  # fmt: skip
    init = prior.initial_params(chains=3)
    assert init["alpha_z"].shape == (3, 2) and init["noise"].shape == (3, len(spec.features))
    scale = prior.values["recovery_blend_scale"]
    for c in range(3):  # positive site: log of the block's median
        np.testing.assert_allclose(
            init["recovery_blend_scale"][c],
            np.log(np.median(scale[15 * c : 15 * (c + 1)])),
            rtol=1e-12,
        )
    assert len(set(init["recovery_blend_scale"].tolist())) == 3  # each chain its own start
    with pytest.raises(TypeError, match="Gamma"):  # draws are built from normals only
        _from_standard_normal(dist.Gamma(2.0), np.zeros(3))
    w = prior.values["alpha_scale_w"]  # a real site: its own median
    np.testing.assert_allclose(init["alpha_scale_w"][1], np.median(w[15:30]), rtol=1e-12)
    small = prior_draws(jax.random.key(3), data, spec, 20)
    block = np.r_[15:20, 0:10]  # the second chain's block wraps around the 20 draws
    np.testing.assert_allclose(
        small.initial_params(chains=2)["noise"][1],
        np.log(np.median(small.values["noise"][block], axis=0)),
        rtol=1e-12,
    )


def test_discrepancy_is_optional_and_round_trips():
    d = _base()
    spec = parse_model_spec(d)
    budget = spec.as_dict()["likelihood"]["discrepancy"]
    assert (
        budget["athlete"]["check_area"] == d["likelihood"]["discrepancy"]["athlete"]["check_area"]
    )
    del d["likelihood"]["discrepancy"]["cohort"]["check_area"]  # left out: no offset
    spec = parse_model_spec(d)
    assert spec.discrepancy.cohort[spec.features.index("check_area")] == 0.0
    hash(spec)  # a static jit argument
    del d["likelihood"]["discrepancy"]
    assert parse_model_spec(d).discrepancy is None


def test_prior_sd_is_the_athlete_values_spread_on_the_sampling_scale():
    """loc + scale·z, loc ~ N(m, 0.5²), scale ~ HalfNormal(0.5): variance 0.5² + 0.5²."""
    spec = load_model_spec(MODELS[0].parent / "seed_hull_imu.toml")
    assert spec.param("alpha").prior_sd == pytest.approx(np.sqrt(0.5), rel=1e-12)
    rng = np.random.default_rng(0)
    n = 200_000
    u = rng.normal(0.8, 0.5, n) + np.abs(rng.normal(0.0, 0.5, n)) * rng.normal(size=n)
    assert u.std() == pytest.approx(spec.param("alpha").prior_sd, rel=0.01)  # MC se ≈ 0.2 %
    fixed = dataclasses.replace(spec.param("alpha"), level="fixed", loc=None, value=2.0)
    with pytest.raises(ValueError, match="fixed"):
        fixed.prior_sd
    # a least spread: scale = 0.02 + HalfNormal(0.2) (the shipped drive fraction's)
    df = spec.param("drive_fraction")
    assert df.centered and df.scale_min == 0.02
    scale = 0.02 + np.abs(rng.normal(0.0, 0.2, n))
    u = rng.normal(-0.16, 0.3, n) + scale * rng.normal(size=n)
    assert u.std() == pytest.approx(df.prior_sd, rel=0.01)


def test_least_spread_is_the_models_prior_and_round_trips():
    """The model draws the spread as scale_min + HalfNormal (prior_draws, which start the
    chains, agree), and a posterior file's config gives the same spec back."""
    from rowbayes.infer import cohort_data
    from rowbayes.infer._config import spec_from_config
    from rowbayes.infer._model import prior_draws

    spec = load_model_spec(MODELS[0].parent / "seed_hull_imu.toml")
    assert spec_from_config(spec.as_dict()) == dataclasses.replace(spec, source="")
    tab = pd.DataFrame(
        {"athlete_id": ["a", "b"], "stroke_rate_spm": [30.0, 30.0]}
        | {f: [1.0, 1.1] for f in spec.features}
    )
    draws = prior_draws(jax.random.key(0), cohort_data(tab, spec), spec, 4000).values
    scale = draws["drive_fraction_scale"]
    assert scale.min() >= 0.02
    # the excess is HalfNormal(0.2): mean 0.2 √(2/π) = 0.160, sd 0.121 → MC se 0.0019
    assert scale.mean() - 0.02 == pytest.approx(0.2 * np.sqrt(2 / np.pi), abs=4 * 0.0019)
