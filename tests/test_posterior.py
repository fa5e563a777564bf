"""Posterior files (DataTree <-> NetCDF) and the convergence gate, on small real NumPyro fits.

Two fits, each a few seconds (compilation dominates): a well-behaved non-centred hierarchy of
5 athletes x 10 strokes x 2 features, and a deliberately broken centred funnel (20 warmup steps)
whose gate must fail. Their draws and sampler statistics become posterior trees the way
``fit_table`` builds them (``to_datatree_from_samples``).
"""

from __future__ import annotations

import datetime as dt_
import json
import os
from pathlib import Path

import arviz as az
import jax
import numpy as np
import numpyro
import numpyro.distributions as dist
import pandas as pd
import pytest
import xarray as xr
from numpyro.infer import MCMC, NUTS, Predictive

from rowbayes._errors import InputError
from rowbayes.infer._diagnostics import (
    GateReport,
    check_convergence,
    convergence_diagnostics,
    format_gate,
    record_gate,
    summary_table,
)
from rowbayes.infer._fit import tree_stats
from rowbayes.infer._posterior import (
    load_datatree,
    read_config,
    save_datatree,
    to_datatree_from_samples,
)

N_ATH, N_PER, N_FEAT = 5, 10, 2
N_STROKE = N_ATH * N_PER
IDS = [f"A{i:02d}" for i in range(N_ATH)]
FEATURES = ["drive_time", "boat_speed"]
THRUST_PRIOR_SD = 0.2
CONFIG = {"model": "toy", "draws": 1000, "target_accept": 0.8, "features": FEATURES}


def _cohort():
    rng = np.random.default_rng(1)
    ath = np.repeat(np.arange(N_ATH), N_PER)
    y = rng.normal(0.0, 1.0, N_ATH)[ath][:, None] + np.array([0.0, 0.5])[None, :]
    y = y + rng.normal(0.0, 1.0, (N_STROKE, N_FEAT))
    mask = np.ones_like(y, dtype=bool)
    mask[[3, 17, 40], [1, 0, 1]] = False
    return ath, np.where(mask, y, np.nan), mask


def good_model(ath, y, mask):
    """Non-centred hierarchy; thrust_scale is not in the likelihood (its posterior = prior)."""
    loc = numpyro.sample("alpha_loc", dist.Normal(0.0, 1.0))
    scale = numpyro.sample("alpha_scale", dist.LogNormal(0.0, 0.5))
    with numpyro.plate("athlete", N_ATH):
        z = numpyro.sample("alpha_z", dist.Normal(0.0, 1.0))
        numpyro.sample("thrust_scale", dist.Normal(1.0, THRUST_PRIOR_SD))
    alpha = numpyro.deterministic("alpha", loc + scale * z)
    beta = numpyro.sample("beta", dist.Normal(0.0, 1.0).expand([N_FEAT]).to_event(1))
    sigma = numpyro.sample("sigma", dist.HalfNormal(2.0))
    mu = alpha[ath][:, None] + beta[None, :]
    with numpyro.plate("stroke", N_STROKE, dim=-2), numpyro.plate("feat", N_FEAT, dim=-1):
        with numpyro.handlers.mask(mask=mask):
            numpyro.sample("obs", dist.Normal(mu, sigma), obs=y)


def funnel_model(ath, y):
    """Centred hierarchy with a heavy-tailed scale and weak data: Neal's funnel."""
    loc = numpyro.sample("alpha_loc", dist.Normal(0.0, 5.0))
    scale = numpyro.sample("alpha_scale", dist.HalfCauchy(5.0))
    with numpyro.plate("athlete", N_ATH):
        alpha = numpyro.sample("alpha", dist.Normal(loc, scale))
    with numpyro.plate("stroke", N_STROKE, dim=-2), numpyro.plate("feat", 1, dim=-1):
        numpyro.sample("obs", dist.Normal(alpha[ath][:, None], 10.0), obs=y)


EXTRA = ("num_steps", "energy", "diverging")


def _tree(mcmc, model_args, **kwargs):
    """The posterior tree of a NumPyro run, built as ``fit_table`` builds one from its draws
    and sampler statistics (tree depth counted by ``tree_stats``, NumPyro's default depth 10)."""
    extra = mcmc.get_extra_fields(group_by_chain=True)
    stats = {
        "diverging": np.asarray(extra["diverging"]),
        "energy": np.asarray(extra["energy"]),
        **tree_stats(np.asarray(extra["num_steps"]), max_depth=10),
    }
    samples = mcmc.get_samples(group_by_chain=True)
    return to_datatree_from_samples(
        {k: np.asarray(v) for k, v in samples.items()},
        method="nuts",
        sample_stats=stats,
        model=mcmc.sampler.model,
        model_args=model_args,
        **kwargs,
    )


@pytest.fixture(scope="module")
def good_fit():
    ath, y, mask = _cohort()
    mcmc = MCMC(
        NUTS(good_model),
        num_warmup=500,
        num_samples=1000,
        num_chains=2,
        chain_method="sequential",
        progress_bar=False,
    )
    mcmc.run(jax.random.PRNGKey(0), ath, np.where(mask, y, 0.0), mask, extra_fields=EXTRA)
    return mcmc, ath, y, mask


@pytest.fixture(scope="module")
def good_dt(good_fit):
    mcmc, ath, y, mask = good_fit
    ppc = Predictive(good_model, posterior_samples=mcmc.get_samples(), return_sites=["obs"])(
        jax.random.PRNGKey(1), ath, None, mask
    )["obs"]
    ppc = np.asarray(ppc).reshape(2, 1000, N_STROKE, N_FEAT)
    return _tree(
        mcmc,
        (ath, np.where(mask, y, 0.0), mask),
        athlete_ids=IDS,
        feature_names=FEATURES,
        obs=y,
        obs_mask=mask,
        stroke_athlete=ath,
        posterior_predictive={"obs": ppc},
        config=CONFIG,
        model_name="toy-hierarchy",
        dims={"alpha": ["athlete"], "beta": ["feature"]},
        extra_attrs={"num_warmup": 500, "seed": 0, "sensor": "speedcoach", "fast": True},
    )


@pytest.fixture(scope="module")
def broken_dt():
    rng = np.random.default_rng(2)
    ath = np.repeat(np.arange(N_ATH), N_PER)
    y = rng.normal(0.0, 1.0, N_ATH)[ath][:, None] + rng.normal(0.0, 10.0, (N_STROKE, 1))
    mcmc = MCMC(
        NUTS(funnel_model),
        num_warmup=20,
        num_samples=200,
        num_chains=2,
        chain_method="sequential",
        progress_bar=False,
    )
    mcmc.run(jax.random.PRNGKey(0), ath, y, extra_fields=EXTRA)
    return _tree(
        mcmc,
        (ath, y),
        athlete_ids=IDS,
        feature_names=["boat_speed"],
        obs=y,
        stroke_athlete=[IDS[i] for i in ath],
        config={},
        model_name="funnel",
        log_likelihood=False,
    )


# ---------------------------------------------------------------------------------------------
# building the tree


def test_datatree_layout(good_dt):
    dt = good_dt
    assert set(dt.children) == {
        "posterior",
        "sample_stats",
        "log_likelihood",
        "posterior_predictive",
        "observed_data",
    }
    post = dt["posterior"]
    assert post["alpha"].dims == ("chain", "draw", "athlete")
    assert post["alpha_z"].dims == ("chain", "draw", "athlete")  # from the plate
    assert post["beta"].dims == ("chain", "draw", "feature")
    assert post["alpha_loc"].dims == ("chain", "draw")
    assert list(post["athlete"].values) == IDS
    assert list(post["feature"].values) == FEATURES
    assert post.sizes["chain"] == 2 and post.sizes["draw"] == 1000

    stats = dt["sample_stats"]
    for name in ("diverging", "energy", "n_steps", "tree_depth"):
        assert name in stats
    assert stats["diverging"].dtype == bool

    ath, y, mask = _cohort()
    obs = dt["observed_data"]["obs"]
    assert obs.dims == ("stroke", "feature")
    np.testing.assert_array_equal(obs["stroke"].values, np.arange(N_STROKE))
    np.testing.assert_array_equal(np.isnan(obs.values), ~mask)
    np.testing.assert_allclose(obs.values[mask], y[mask])
    assert list(obs["stroke_athlete"].values) == [IDS[i] for i in ath]

    ll = dt["log_likelihood"]["obs"]
    assert ll.dims == ("chain", "draw", "stroke", "feature")
    cells = np.isfinite(ll.values).all(axis=(0, 1))
    np.testing.assert_array_equal(cells, mask)  # NaN exactly in the masked cells
    assert "stroke_athlete" in ll.coords
    ppc = dt["posterior_predictive"]["obs"]
    assert ppc.dims == ("chain", "draw", "stroke", "feature")

    attrs = dt.attrs
    assert attrs["model_name"] == "toy-hierarchy"
    assert attrs["method"] == "nuts"
    assert attrs["rowbayes_version"]
    assert json.loads(attrs["config"]) == CONFIG
    assert dt_.datetime.fromisoformat(attrs["created"]).tzinfo is not None
    assert (attrs["num_chains"], attrs["num_draws"], attrs["num_warmup"]) == (2, 1000, 500)
    assert (attrs["seed"], attrs["sensor"], attrs["fast"]) == (0, "speedcoach", 1)


def test_round_trip_netcdf(good_dt, tmp_path):
    path = tmp_path / "posterior.nc"
    dt = record_gate(good_dt.copy(), check_convergence(good_dt))
    assert save_datatree(dt, path) == path
    back = load_datatree(path)
    assert set(back.children) == set(dt.children)
    assert back.attrs == dt.attrs
    assert type(back.attrs["num_draws"]) is int
    assert read_config(back) == CONFIG
    for group in dt.children:
        xr.testing.assert_identical(back[group].to_dataset(), dt[group].to_dataset())
    assert list(back["posterior"]["athlete"].values) == IDS
    assert list(back["observed_data"]["feature"].values) == FEATURES
    assert back["sample_stats"]["diverging"].dtype == bool
    # the file is closed: it can be replaced right away
    save_datatree(back, path, force=True)
    assert sorted(os.listdir(tmp_path)) == ["posterior.nc"]


def test_from_samples_svi_and_least_squares(good_fit, tmp_path):
    mcmc, ath, y, mask = good_fit
    flat = {k: np.asarray(v) for k, v in mcmc.get_samples().items()}
    svi = {k: v[None] for k, v in flat.items()}  # [1, 2000, ...] like draws from a guide
    dt = to_datatree_from_samples(
        svi,
        method="svi",
        sample_stats={"elbo_loss": np.linspace(10.0, 1.0, 50)},
        athlete_ids=IDS,
        feature_names=FEATURES,
        obs=y,
        obs_mask=mask,
        stroke_athlete=ath,
        model=good_model,
        model_args=(ath, np.where(mask, y, 0.0), mask),
        config=CONFIG,
        model_name="toy-hierarchy",
        dims={"alpha": ["athlete"], "beta": ["feature"]},
    )
    assert dt.attrs["method"] == "svi"
    assert dt["posterior"]["alpha_z"].dims == ("chain", "draw", "athlete")
    assert dt["sample_stats"]["elbo_loss"].dims == ("svi_step",)
    ll = dt["log_likelihood"]["obs"]
    assert ll.shape == (1, 2000, N_STROKE, N_FEAT)
    np.testing.assert_array_equal(np.isfinite(ll.values).all(axis=(0, 1)), mask)

    report = check_convergence(dt)
    assert report.passed and not report.checked
    assert format_gate(report).startswith("Diagnostics gate skipped")
    assert "svi" in report.notes[0]

    save_datatree(dt, tmp_path / "svi.nc")
    back = load_datatree(tmp_path / "svi.nc")
    xr.testing.assert_identical(back["posterior"].to_dataset(), dt["posterior"].to_dataset())

    point = {k: v[:1][None] for k, v in flat.items()}  # [1, 1, ...]
    dt_ls = to_datatree_from_samples(
        point,
        method="least_squares",
        athlete_ids=IDS,
        feature_names=FEATURES,
        obs=y,
        obs_mask=mask,
        stroke_athlete=ath,
        model_name="toy-hierarchy",
        dims={"alpha": ["athlete"]},
    )
    assert dt_ls.attrs["method"] == "least_squares"
    assert set(dt_ls.children) == {"posterior", "observed_data"}
    assert not check_convergence(dt_ls).checked


def test_attrs_are_netcdf_safe_and_inputs_checked(tmp_path):
    ath = np.array([0, 0, 1])
    samples = {"alpha": np.zeros((1, 4, 2)) + np.arange(4.0)[None, :, None]}
    common = dict(athlete_ids=["x", "y"], feature_names=["f"], obs=[[1.0], [2.0], [np.nan]])
    dt = to_datatree_from_samples(
        samples,
        method="least_squares",
        stroke_athlete=ath,
        model_name="m",
        dims={"alpha": ["athlete"]},
        extra_attrs={"flag": False, "opts": {"a": 1}, "ids": ["x", "y"], "none": None},
        **common,
    )
    assert dt.attrs["flag"] == 0
    assert json.loads(dt.attrs["opts"]) == {"a": 1}
    assert dt.attrs["ids"] == ["x", "y"]
    np.testing.assert_array_equal(np.isnan(dt["observed_data"]["obs"].values[:, 0]), [0, 0, 1])
    save_datatree(dt, tmp_path / "m.nc")
    assert load_datatree(tmp_path / "m.nc").attrs["opts"] == '{"a": 1}'

    with pytest.raises(ValueError, match="reserved"):
        to_datatree_from_samples(
            samples, stroke_athlete=ath, model_name="m", extra_attrs={"method": "x"}, **common
        )
    with pytest.raises(ValueError, match="stroke_athlete"):
        to_datatree_from_samples(samples, stroke_athlete=[0, 1], model_name="m", **common)
    with pytest.raises(ValueError, match="not in athlete_ids"):
        to_datatree_from_samples(samples, stroke_athlete=["x", "x", "zz"], model_name="m", **common)


# ---------------------------------------------------------------------------------------------
# saving


def test_save_refuses_overwrite_without_force(good_dt, tmp_path):
    path = tmp_path / "fit.nc"
    save_datatree(good_dt, path)
    before = path.read_bytes()
    with pytest.raises(InputError, match="output exists") as err:
        save_datatree(good_dt, path)
    assert "--force" in str(err.value) and str(path) in str(err.value)
    assert path.read_bytes() == before
    save_datatree(good_dt, path, force=True)
    assert sorted(os.listdir(tmp_path)) == ["fit.nc"]


def test_failed_save_leaves_no_temp_file(good_dt, tmp_path):
    bad = good_dt.copy()
    bad["posterior"].attrs["unstorable"] = {"a": 1}  # NetCDF cannot hold a dict attribute
    with pytest.raises(TypeError):
        save_datatree(bad, tmp_path / "new.nc")
    assert os.listdir(tmp_path) == []

    path = tmp_path / "old.nc"
    save_datatree(good_dt, path)
    before = path.read_bytes()
    with pytest.raises(TypeError):
        save_datatree(bad, path, force=True)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["old.nc"]

    with pytest.raises(InputError, match="folder does not exist"):
        save_datatree(good_dt, tmp_path / "missing" / "x.nc")


# ---------------------------------------------------------------------------------------------
# the gate


def test_gate_passes_on_good_fit(good_dt):
    report = check_convergence(good_dt)
    assert isinstance(report, GateReport)
    assert report.passed, report.problems
    assert report.problems == [] and report.advice == []
    assert report.checked and report.n_divergent == 0
    assert len(report.bfmi) == 2 and min(report.bfmi) > 0.3
    assert report.max_rhat <= 1.01 and report.min_ess_bulk >= 400
    labels = {e.label for e in report.elements}
    assert {"alpha[A00]", "alpha[A04]", "alpha_loc", "beta[boat_speed]"} <= labels
    text = format_gate(report)
    assert text.startswith("Diagnostics gate passed") and "\n" not in text

    attrs = report.as_attrs()
    assert attrs["gate_passed"] == 1 and attrs["gate_problems"] == ""
    assert all(isinstance(v, str | int | float) for v in attrs.values())
    dt = record_gate(good_dt.copy(), report)
    assert dt.attrs["gate_passed"] == 1 and dt.attrs["model_name"] == "toy-hierarchy"


def test_gate_fails_on_broken_fit(broken_dt):
    report = check_convergence(broken_dt)
    assert not report.passed
    n_div = int(broken_dt["sample_stats"]["diverging"].sum())
    assert n_div > 0 and report.n_divergent == n_div
    assert any(p.startswith(f"{n_div} divergent transitions") for p in report.problems)
    rhat_lines = [p for p in report.problems if "R-hat" in p]
    assert rhat_lines and all(
        p.startswith(("alpha[A", "alpha_loc", "alpha_scale")) for p in rhat_lines
    )
    assert any(p.startswith("alpha_scale: ") for p in report.problems)
    assert any("target_accept_prob" in a for a in report.advice)
    assert any("non-centred" in a for a in report.advice)

    text = format_gate(report)
    assert text.splitlines()[1] == "DIAGNOSTICS GATE FAILED - the posterior is not trustworthy yet"
    for p in report.problems:
        assert p in text
    attrs = report.as_attrs()
    assert attrs["gate_passed"] == 0
    assert attrs["gate_problems"] == "; ".join(report.problems)


def test_divergences_counted_from_sample_stats(good_dt):
    dt = good_dt.copy()
    div = dt["sample_stats"]["diverging"].values.copy()
    div[0, [5, 50]] = True
    div[1, 7] = True
    # (DataTree.__setitem__ stores a (dims, values) tuple as an object scalar: assign a Dataset)
    dt["sample_stats"] = dt["sample_stats"].to_dataset().assign(diverging=(("chain", "draw"), div))
    report = check_convergence(dt)
    assert not report.passed and report.n_divergent == 3
    assert report.problems == ["3 divergent transitions (0.1% of 2000 draws)"]


def test_low_bfmi_names_the_chain(good_dt):
    dt = good_dt.copy()
    energy = dt["sample_stats"]["energy"].values.copy()
    energy[1] = np.cumsum(np.random.default_rng(3).normal(size=energy.shape[1]))  # random walk
    dt["sample_stats"] = dt["sample_stats"].to_dataset().assign(energy=(("chain", "draw"), energy))
    report = check_convergence(dt)
    assert not report.passed
    assert len(report.problems) == 1
    assert report.problems[0].startswith("BFMI ") and report.problems[0].endswith(
        "< 0.3 in chain 1"
    )


def test_gate_thresholds_and_var_names(good_dt):
    report = check_convergence(good_dt, ["alpha"], ess_min=1e6)
    assert not report.passed
    assert {e.parameter for e in report.elements} == {"alpha"}
    bulk = [p for p in report.problems if "bulk ESS" in p]
    assert len(bulk) == N_ATH  # one line per athlete
    with pytest.raises(KeyError, match="not in the posterior"):
        check_convergence(good_dt, ["nope"])


# ---------------------------------------------------------------------------------------------
# summary table


def test_shared_diagnostics_give_the_same_gate_and_summary(good_dt, broken_dt):
    """fit_table computes R-hat and ESS once for the gate and the summary: passing them in
    changes nothing, for a passing and a failing posterior."""
    for dt in (good_dt, broken_dt):
        diag = convergence_diagnostics(dt)
        assert check_convergence(dt, diagnostics=diag) == check_convergence(dt)
        pd.testing.assert_frame_equal(summary_table(dt, diagnostics=diag), summary_table(dt))
    assert check_convergence(good_dt).passed and not check_convergence(broken_dt).passed


def test_summary_table(good_dt):
    given_prior_sd = {"thrust_scale": THRUST_PRIOR_SD, "alpha": 1.6, "alpha_loc": 1.0}
    table = summary_table(
        good_dt,
        ["alpha", "alpha_loc", "thrust_scale", "beta"],
        prior_sd=given_prior_sd,
    )
    assert list(table.columns) == [
        "parameter",
        "athlete",
        "element",
        "mean",
        "sd",
        "q05",
        "q95",
        "rhat",
        "ess_bulk",
        "ess_tail",
        "prior_sd",
        "shrinkage",
        "prior_dominated",
        "population_sd",
        "population_dominated",
    ]
    assert len(table) == 5 + 1 + 5 + 2
    alpha = table[table.parameter == "alpha"]
    assert list(alpha.athlete) == IDS and set(alpha.element) == {""}
    loc = table[table.parameter == "alpha_loc"].iloc[0]
    assert loc.athlete == "" and loc.element == ""
    assert list(table[table.parameter == "beta"].element) == FEATURES

    post = good_dt["posterior"]
    for row in table.itertuples():
        da = post[row.parameter]
        if row.athlete:
            da = da.sel(athlete=row.athlete)
        if row.element:
            da = da.sel(feature=row.element)
        median = float(da.median())
        assert row.q05 < median < row.q95
        np.testing.assert_allclose(row.mean, float(da.mean()))
        np.testing.assert_allclose(row.q05, float(da.quantile(0.05)))
        # shrinkage: the sample sd of the element's draws over the prior sd it was given
        ref = float(np.std(da.values, ddof=1)) / given_prior_sd.get(row.parameter, np.nan)
        assert row.shrinkage == pytest.approx(ref, rel=1e-9, nan_ok=True)

    thrust = table[table.parameter == "thrust_scale"]
    assert thrust.prior_dominated.all()  # not in the likelihood: posterior sd = prior sd
    for row in thrust.itertuples():
        # a sample sd's relative standard error is 1/sqrt(2 n) for Gaussian draws, n the ESS
        # of the squared deviations: 4 standard errors
        x = post["thrust_scale"].sel(athlete=row.athlete).values
        n = float(az.ess((x - x.mean()) ** 2))
        assert abs(row.shrinkage - 1.0) < 4 / np.sqrt(2 * n), (row.athlete, row.shrinkage, n)
    assert not table[table.parameter.isin(["alpha", "alpha_loc"])].prior_dominated.any()
    beta = table[table.parameter == "beta"]
    assert beta.prior_sd.isna().all() and not beta.prior_dominated.any()


def test_population_dominated_athletes_are_flagged():
    """An athlete whose posterior is as wide as the fitted population's spread for a new
    athlete is flagged; one whose strokes pin the value down is not. The population sd is the
    posterior predictive of the hierarchy (checked against the lognormal's closed form)."""
    from rowbayes.infer import load_model_spec
    from rowbayes.infer._model import population_sd

    rng = np.random.default_rng(11)
    n = 4000
    loc, scale = np.full((1, n), 0.8), np.full((1, n), 0.5)
    u_new = loc[..., None] + scale[..., None] * rng.standard_normal((1, n, 2))
    alpha = np.exp(u_new)  # athlete 0: from the population; athlete 1: pinned below
    alpha[..., 1] = rng.normal(2.0, 0.05, (1, n))
    post = xr.Dataset(
        {
            "alpha": (("chain", "draw", "athlete"), alpha),
            "alpha_loc": (("chain", "draw"), loc),
            "alpha_scale": (("chain", "draw"), scale),
        },
        coords={"athlete": ["A", "B"]},
    )
    tree = xr.DataTree.from_dict({"posterior": post})
    spec = load_model_spec(Path(__file__).parents[1] / "models" / "seed_hull_imu.toml")
    pop = population_sd(tree, spec)
    exact = np.sqrt((np.exp(0.25) - 1.0) * np.exp(2 * 0.8 + 0.25))
    # relative standard error of a sample sd, √((κ + 2) / 4n) ≈ 0.022 with the lognormal's
    # excess kurtosis κ ≈ 5.9 at σ = 0.5: 4 standard errors
    assert pop["alpha"] == pytest.approx(exact, rel=0.09)
    table = summary_table(tree, ["alpha", "alpha_loc"], population_sd=pop)
    rows = table.set_index(["parameter", "athlete"])
    assert rows.loc[("alpha", "A"), "population_dominated"]
    assert not rows.loc[("alpha", "B"), "population_dominated"]
    assert not rows.loc[("alpha_loc", ""), "population_dominated"]
    assert np.isnan(rows.loc[("alpha_loc", ""), "population_sd"])


def test_summary_table_interval_and_prior_group(good_dt):
    dt = good_dt.copy()
    rng = np.random.default_rng(4)
    prior = xr.Dataset(
        {"thrust_scale": (("chain", "draw", "athlete"), rng.normal(1.0, 0.2, (1, 4000, N_ATH)))},
        coords={"athlete": IDS},
    )
    dt["prior"] = xr.DataTree(prior)
    table = summary_table(dt, ["thrust_scale"], prob=0.8)
    assert {"q10", "q90"} <= set(table.columns)
    np.testing.assert_allclose(table.prior_sd, 0.2, rtol=0.1)
    assert table.prior_dominated.all()
