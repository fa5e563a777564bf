"""Calibration on data the model did not generate: the shipped misspecified cohort.

``tests/data/misspecified_cohort`` comes from ``tests/misspecified.py`` (the seed listing's
equations, its own integrator and rigid-body sensor, sensor position and mount, drag, force
curve, drive fraction and crew mass varying per athlete; none of rowbayes' simulator). The
shipped config fits it as a user would, and each parameter's 90% intervals must cover the
truth inside the 99% binomial range where the verdict reports it as measured, and at least at
that range's lower end where the verdict flags it (``prior``, ``fragile``).
"""

import ast
from pathlib import Path

import pandas as pd
import pytest

from rowbayes.infer import VERDICTS, fit_table, load_model_spec
from rowbayes.study import truth_coverage

ROOT = Path(__file__).resolve().parents[1]
COHORT = Path(__file__).parent / "data" / "misspecified_cohort"
PARAMETERS = ["alpha", "beta", "recovery_blend", "thrust_scale", "drive_fraction"]


def test_generator_shares_no_code_with_the_fitting_simulator():
    tree = ast.parse((Path(__file__).parent / "misspecified.py").read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module)
        elif isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
    assert not {m for m in imported if m.startswith(("rowbayes.sim", "rowbayes.infer"))}
    assert "seed_listing" in imported  # the listing's slide and force-curve equations


#: hull IMU alone, and with GPS speed and oarlock power (the generator writes both)
CONFIGS = ("seed_hull_imu", "hull_imu_gps_power")


@pytest.fixture(scope="module")
def fits():
    """Each config's fit of the shipped cohort, made once when a test first asks for it."""
    table = pd.read_csv(COHORT / "features.csv", dtype={"athlete_id": str})
    truth = pd.read_csv(COHORT / "truth.csv", dtype={"athlete_id": str}).set_index("athlete_id")
    made = {}

    def fit(name: str):
        if name not in made:
            spec = load_model_spec(ROOT / "models" / f"{name}.toml")
            made[name] = fit_table(
                table, spec, chains=2, draws=400, warmup=300, seed=0, progress=False
            )
        return made[name], truth

    return fit


@pytest.mark.parametrize("config", CONFIGS)
def test_intervals_cover_the_truth_of_another_generator(fits, config):
    fit, truth = fits(config)
    cover = truth_coverage(fit.summary, truth[PARAMETERS])
    assert set(cover["parameter"]) == set(PARAMETERS)
    assert (cover["athletes"].groupby(cover["parameter"]).sum() == len(truth)).all()
    bad = cover[~cover["ok"]]
    assert bad.empty, f"coverage outside the 99% binomial range:\n{bad.to_string()}"


@pytest.mark.parametrize("config", CONFIGS)
def test_every_athlete_parameter_has_a_verdict(fits, config):
    fit, _ = fits(config)
    rows = fit.summary[fit.summary["parameter"].isin(PARAMETERS)]
    assert set(rows["verdict"]) <= set(VERDICTS)
    # with hull IMU, and with GPS and power too, alpha's effect on the per-stroke features is
    # inside the budget of what the sensors cannot see (docs/error_budget.md), so no
    # athlete's alpha is reported as measured, and each says why in numbers
    alpha = fit.tree["identifiability"].to_dataset().to_dataframe().reset_index()
    alpha = alpha[alpha["parameter"] == "alpha"]
    assert alpha["verdict"].isin(["prior", "fragile"]).all()
    assert alpha["reason"].str.contains(r"sd \d\.\d\d").all()


def test_oarlock_power_pins_the_force_level(fits):
    """Power measures the thrust the athlete delivers, so the thrust scale's posterior is
    narrower with it than from hull IMU alone (measured: median sd ratio 0.20 against 0.30;
    docs/error_budget.md#which-sensors-identify-what)."""

    def ratio(name):
        v = fits(name)[0].tree["identifiability"].to_dataset().to_dataframe().reset_index()
        return v.loc[v["parameter"] == "thrust_scale", "sd_ratio"].median()

    assert ratio("hull_imu_gps_power") < 0.8 * ratio("seed_hull_imu")


def test_fisher_predicted_sds_agree_with_the_fit(fits):
    """`rowbayes design`'s linearised model, given what the fit learned (noise, offset scales,
    population), predicts each athlete's posterior sd from their own strokes. It leaves out
    the hyperparameters' and the cohort offsets' uncertainty: the shift every athlete's value
    makes together, which is most of the drive fraction's posterior sd here (0.012 of 0.014 in
    logit). So the prediction may be narrower than the posterior sd but not much wider
    (median predicted / sd ≤ 1.25), and not much narrower than the sd of an athlete's value
    about the cohort's mean draw by draw, the part it models (median ≥ 0.8). Measured on a
    4 x 1000-draw fit: predicted / sd 0.57 (blend), 0.87 (thrust), 0.55 (drive fraction);
    predicted / sd about the mean 0.97, 1.33, 1.01. α and β are left out: there both sides
    are the population's spread whatever the data."""
    import numpy as np

    from rowbayes.infer import to_sampling
    from rowbayes.study import design_information, local_model, posterior_cov

    fit, _ = fits("seed_hull_imu")
    spec = load_model_spec(ROOT / "models" / "seed_hull_imu.toml")
    table = pd.read_csv(COHORT / "features.csv", dtype={"athlete_id": str})
    model = local_model(spec, table, spec.features, fit.tree)
    post = fit.tree["posterior"].to_dataset()
    ids = [str(a) for a in post["athlete"].values]
    u = np.stack(
        [
            to_sampling(p.transform, post[p.name].transpose("chain", "draw", "athlete").values)
            for p in model.athlete
        ],
        axis=-1,
    ).reshape(-1, len(ids), len(model.athlete))
    per = []
    for aid in ids:
        g = table[table["athlete_id"] == aid]
        bins = g.groupby(np.round(g["stroke_rate_spm"] / spec.rate_bin_spm))
        per.append(bins["stroke_rate_spm"].agg(["mean", "size"]).to_numpy())
    width = max(len(x) for x in per)
    rates = np.array([np.pad(x[:, 0], (0, width - len(x)), mode="edge") for x in per])
    counts = np.array([np.pad(x[:, 1], (0, width - len(x))) for x in per])
    info = design_information(model, u.mean(0), rates, counts)
    predicted = np.sqrt(np.diagonal(posterior_cov(info, model.prior_sd), 0, -2, -1))
    to_sd = np.median(predicted / u.std(0), axis=0)
    to_relative = np.median(predicted / (u - u.mean(axis=1, keepdims=True)).std(0), axis=0)
    for name, wide, narrow in zip(model.names, to_sd, to_relative, strict=True):
        if name in ("recovery_blend", "thrust_scale", "drive_fraction"):
            assert wide <= 1.25 and narrow >= 0.8, (name, wide, narrow)


def test_design_studies_from_a_posterior(fits, tmp_path, capsys):
    """`rowbayes design identifiability|protocol --posterior FIT.nc`: the fit's learned noise,
    offsets and population replace the budget and the prior, and the protocol's cohorts are
    the posterior's draws. The drive fraction, which the strokes pin down (above), is
    identified from the fit's own noise too; α stays the population's."""
    import json

    from rowbayes.cli import main
    from rowbayes.infer import save_datatree

    fit, _ = fits("seed_hull_imu")
    posterior = save_datatree(fit.tree, tmp_path / "fit.nc")
    common = ["--posterior", str(posterior), "--table", str(COHORT / "features.csv"), "--quiet"]
    ident = tmp_path / "ident"
    small = ["--sensors", "config", "--replicates", "32"]
    assert main(["design", "identifiability", *common, *small, "--out", str(ident)]) == 0
    config = json.loads((ident / "summary.json").read_text())["sensors"]["config"]
    assert set(config) == set(PARAMETERS)
    assert config["drive_fraction"]["verdict"] == "identified"
    assert config["alpha"]["verdict"] == "prior"
    proto = tmp_path / "proto"
    grid = ["--sensors", "config", "--strokes-per-athlete", "10,200", "--top", "1"]
    assert (
        main(["design", "protocol", *common, *grid, "--replicates", "10", "--out", str(proto)]) == 0
    )
    summary = json.loads((proto / "summary.json").read_text())
    assert summary["cohorts"] == 10 and len(summary["protocols"]) == 2
    few, many = summary["protocols"]
    assert many["sd_ratio_drive_fraction"] < few["sd_ratio_drive_fraction"]
    assert "from the posterior's draws" in (proto / "summary.md").read_text()
    capsys.readouterr()
