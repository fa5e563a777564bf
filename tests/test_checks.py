"""Posterior predictive checks: calibrated predictions pass, overconfident ones are caught."""

import numpy as np
import xarray as xr

from rowbayes.infer import predictive_checks


def _tree(obs, pp, holdout=None):
    od = {"obs": (("stroke", "feature"), obs)}
    if holdout is not None:
        od["holdout"] = ("stroke", holdout)
    coords = {"feature": ["a", "b"]}
    return xr.DataTree.from_dict(
        {
            "observed_data": xr.Dataset(od, coords=coords),
            "posterior_predictive": xr.Dataset(
                {"obs": (("chain", "draw", "stroke", "feature"), pp)}, coords=coords
            ),
        }
    )


def test_calibrated_predictions_pass_and_overconfident_ones_fail():
    rng = np.random.default_rng(0)
    n = 400
    pp = rng.normal(size=(2, 500, n, 2))
    obs = rng.normal(size=(n, 2))
    obs[:, 1] *= 3.0  # feature b: the model is three times too confident
    checks = predictive_checks(_tree(obs, pp)).set_index("feature")
    a, b = checks.loc["a"], checks.loc["b"]
    assert a.coverage_lo <= a.coverage <= a.coverage_hi  # 99 % binomial range
    assert a.pit_ks_p > 1e-3
    assert b.coverage < b.coverage_lo and b.pit_ks_p < 1e-6


def test_held_out_strokes_are_used_when_present():
    rng = np.random.default_rng(1)
    pp = rng.normal(size=(1, 200, 10, 2))
    obs = rng.normal(size=(10, 2))
    obs[5:] = np.nan
    hold = np.arange(10) < 4
    checks = predictive_checks(_tree(obs, pp, hold))
    assert list(checks.n) == [4, 4]
    assert list(predictive_checks(_tree(obs, pp, hold), held_out=False).n) == [5, 5]
