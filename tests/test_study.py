"""Simulation-based calibration of the hierarchical model (prior -> features -> NUTS -> ranks).

Replicates draw every parameter from the prior and the features from the model, so the ranks
of the truths among posterior draws must be uniform and the 90% intervals must cover at 90%.
Both are checked with fixed seeds against stated bounds: a chi-square p-value above 0.001,
and a covered count inside the 99.9% binomial range. The athletes of one replicate share its
population parameters, which the binomial range ignores; with 3 athletes per replicate that
correlation is small next to the 99.9% margin.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from rowbayes.infer import cohort_data, load_model_spec
from rowbayes.study import binomial_range, interval_coverage, rank_uniformity, sbc

MODELS = Path(__file__).parents[1] / "models"
COHORT = Path(__file__).parent / "data" / "misspecified_cohort" / "features.csv"
REPLICATES = 24
CHAINS, DRAWS = 2, 100
N_RANKS = 19  # 19 of the 200 draws, every 10th: far apart enough to be nearly independent


@pytest.fixture(scope="module", params=["hull_imu_gps_power"])
def calibration(request):
    """SBC of a shipped config as it ships (its grid, parametrisation, likelihood and error
    budget, two chains) on a real design: the first three athletes of the shipped cohort,
    eight strokes each, whose feature values set the noise and budget units and whose drive
    fractions centre the kinematics bases as in a user's fit (the values themselves are
    replaced by the prior's simulations). The config with GPS speed and oarlock power on the
    seed preset, whose scales the cohort has. The hull-IMU config's calibration is
    tests/test_design_sbc.py's study (the same replicate engine, 40 replicates of 2 athletes x
    5 strokes, shorter chains)."""
    spec = load_model_spec(MODELS / f"{request.param}.toml")
    table = pd.read_csv(COHORT, dtype={"athlete_id": str})
    first = sorted(table["athlete_id"].unique())[:3]
    table = table[table["athlete_id"].isin(first)].groupby("athlete_id").head(8)
    data = cohort_data(table, spec)
    result = sbc(
        data,
        spec,
        replicates=REPLICATES,
        draws=DRAWS,
        warmup=150,
        chains=CHAINS,
        n_ranks=N_RANKS,
    )
    return spec, data, result


def test_ranks_are_uniform_and_intervals_cover(calibration):
    spec, data, result = calibration
    assert data.n_athletes == 3 and data.kinematics is not None  # the shipped fit's path
    cov = interval_coverage(result).set_index("parameter")
    names = [p.name for p in spec.parameters if p.level == "athlete"]
    assert sorted(cov.index) == sorted(names)
    for name, row in cov.iterrows():
        assert row.intervals == 3 * REPLICATES
        assert row.expected_lo <= row.covered <= row.expected_hi, (name, row.to_dict())
        assert row.rank_p_value > 1e-3, (name, row.to_dict())


def test_no_divergences_in_calibration_fits(calibration):
    """The calibration fits' divergence rate is below 0.3 % at 99 % confidence (one-sided
    Clopper–Pearson bound over the 24 x 2 x 100 transitions: up to 5 divergences pass, 6
    fail). The count itself depends on floating point: one machine saw 1 where another saw
    0."""
    _, _, result = calibration
    n = REPLICATES * CHAINS * DRAWS
    k = int(result.divergences.sum())
    assert result.divergences.shape == (REPLICATES,)
    assert stats.beta.ppf(0.99, k + 1, n - k) < 0.003, k


def test_rank_uniformity_detects_a_biased_posterior():
    """The test has power: ranks from a posterior shifted by one sd fail it."""
    rng = np.random.default_rng(0)
    truth = rng.normal(size=120)  # prior N(0, 1)
    shifted = rng.normal(1.0, 1.0, size=(120, N_RANKS))
    assert rank_uniformity((shifted < truth[:, None]).sum(axis=1), N_RANKS) < 1e-3
    calibrated = rng.normal(0.0, 1.0, size=(120, N_RANKS))
    assert rank_uniformity((calibrated < truth[:, None]).sum(axis=1), N_RANKS) > 1e-3


def test_binomial_range_matches_the_nominal_rate():
    lo, hi = binomial_range(120, 0.9, 0.999)
    assert lo < 108 < hi and 95 <= lo <= 100 and 114 <= hi <= 118
    with pytest.raises(ValueError, match="multiple of bins"):
        rank_uniformity(np.zeros(5, int), 20)
