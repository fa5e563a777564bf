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


@pytest.fixture(scope="module")
def misspecified_fit():
    table = pd.read_csv(COHORT / "features.csv", dtype={"athlete_id": str})
    truth = pd.read_csv(COHORT / "truth.csv", dtype={"athlete_id": str}).set_index("athlete_id")
    spec = load_model_spec(ROOT / "models" / "seed_hull_imu.toml")
    fit = fit_table(table, spec, chains=2, draws=400, warmup=300, seed=0, progress=False)
    return fit, truth


def test_intervals_cover_the_truth_of_another_generator(misspecified_fit):
    fit, truth = misspecified_fit
    cover = truth_coverage(fit.summary, truth[PARAMETERS])
    assert set(cover["parameter"]) == set(PARAMETERS)
    assert (cover["athletes"].groupby(cover["parameter"]).sum() == len(truth)).all()
    bad = cover[~cover["ok"]]
    assert bad.empty, f"coverage outside the 99% binomial range:\n{bad.to_string()}"


def test_every_athlete_parameter_has_a_verdict(misspecified_fit):
    fit, _ = misspecified_fit
    rows = fit.summary[fit.summary["parameter"].isin(PARAMETERS)]
    assert set(rows["verdict"]) <= set(VERDICTS)
    # hull IMU alone: alpha's effect on the features is inside the budget of what the
    # sensors cannot see (docs/error_budget.md), so no athlete's alpha is reported as measured
    assert (rows.loc[rows["parameter"] == "alpha", "verdict"].isin(["prior", "fragile"])).all()
