"""Posterior predictive checks per feature: PIT and interval coverage (held-out strokes)."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.stats import kstest

__all__ = ["predictive_checks"]


def predictive_checks(tree, *, prob: float = 0.90, held_out: bool | None = None) -> pd.DataFrame:
    """Calibration of the posterior predictive, one row per feature.

    For each observed cell, the PIT value is the fraction of posterior predictive draws below
    the observation (uniform on [0, 1] when the model is calibrated) and the cell is *covered*
    when it falls inside the central ``prob`` predictive interval.

    Parameters
    ----------
    tree : posterior DataTree with ``posterior_predictive`` and ``observed_data``
    prob : central interval probability
    held_out : use only the strokes left out of the fit (``observed_data.holdout``); default:
        those when the file has any, else all strokes (in-sample checks are optimistic).

    Returns
    -------
    DataFrame with ``feature, n, coverage, coverage_lo, coverage_hi, pit_mean, pit_ks_p``:
    ``coverage_lo/hi`` is the central 99 % binomial range of the coverage for n cells of a
    calibrated model, and ``pit_ks_p`` the Kolmogorov–Smirnov p-value of PIT uniformity.
    """
    from scipy.stats import binom

    obs_ds = tree["observed_data"].to_dataset()
    obs = obs_ds["obs"].values  # [stroke, feature]
    pp = tree["posterior_predictive"].to_dataset()["obs"].values  # [chain, draw, stroke, feature]
    draws = pp.reshape(-1, *pp.shape[2:])
    rows = np.ones(obs.shape[0], dtype=bool)
    if "holdout" in obs_ds:
        h = obs_ds["holdout"].values.astype(bool)
        if held_out is None:
            held_out = bool(h.any())
        if held_out:
            rows = h
    elif held_out:
        raise ValueError("the posterior file has no held-out strokes (fit with --holdout-every)")
    lo_q, hi_q = (1 - prob) / 2, (1 + prob) / 2
    out = []
    for j, name in enumerate(obs_ds["feature"].values):
        y = obs[rows, j]
        d = draws[:, rows, j]
        ok = np.isfinite(y)
        y, d = y[ok], d[:, ok]
        n = int(y.size)
        if n == 0:
            out.append({"feature": str(name), "n": 0})
            continue
        pit = np.mean(d < y[None, :], axis=0)
        lo, hi = np.quantile(d, [lo_q, hi_q], axis=0)
        cover = float(np.mean((lo <= y) & (y <= hi)))
        out.append(
            {
                "feature": str(name),
                "n": n,
                "coverage": cover,
                "coverage_lo": binom.ppf(0.005, n, prob) / n,
                "coverage_hi": binom.ppf(0.995, n, prob) / n,
                "pit_mean": float(pit.mean()),
                "pit_ks_p": float(kstest(pit, "uniform").pvalue),
            }
        )
    return pd.DataFrame(out)
