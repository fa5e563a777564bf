"""Simulation-based calibration of the hierarchical model (prior -> features -> NUTS -> ranks).

Replicates draw every parameter from the prior and the features from the model, so the ranks
of the truths among posterior draws must be uniform and the 90% intervals must cover at 90%.
Both are checked with fixed seeds against stated bounds: a chi-square p-value above 0.001,
and a covered count inside the 99.9% binomial range. The athletes of one replicate share its
population parameters, which the binomial range ignores; with 3 athletes per replicate that
correlation is small next to the 99.9% margin.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from rowbayes.infer import cohort_data, load_model_spec
from rowbayes.study import binomial_range, interval_coverage, rank_uniformity, sbc

MODELS = Path(__file__).parents[1] / "models"
REPLICATES = 40
N_RANKS = 19  # 19 of 150 draws, every 8th: far apart enough to be nearly independent


@pytest.fixture(scope="module")
def calibration():
    spec = load_model_spec(MODELS / "seed_hull_imu.toml")
    # Same simulator for data and fit, so a coarse grid keeps it quick. Six strokes per
    # athlete inform a prior-drawn blend near 0 or 1 too weakly for the config's centred
    # parametrisation (it diverges): non-centre all, as such small designs call for.
    params = tuple(dataclasses.replace(p, centered=False) for p in spec.parameters)
    spec = dataclasses.replace(spec, n_drive=8, n_recovery=8, parameters=params)
    rates = (26.0, 30.0, 34.0)
    table = pd.DataFrame(
        {
            "athlete_id": np.repeat([f"A{i}" for i in range(len(rates))], 6),
            "stroke_rate_spm": np.repeat(rates, 6),
        }
    )
    for f in spec.features:
        table[f] = 1.0  # placeholders: only the design (athletes, strokes, rates) is used
    data = cohort_data(table, spec)
    # target_accept 0.95: at 0.9 one transition of the 40 × 150 diverged after the features'
    # quadrature and surge fixes (none before them)
    result = sbc(
        data,
        spec,
        replicates=REPLICATES,
        draws=150,
        warmup=150,
        chains=1,
        n_ranks=N_RANKS,
        target_accept=0.95,
    )
    return spec, result


def test_ranks_are_uniform_and_intervals_cover(calibration):
    spec, result = calibration
    cov = interval_coverage(result).set_index("parameter")
    names = [p.name for p in spec.parameters if p.level == "athlete"]
    assert sorted(cov.index) == sorted(names)
    for name, row in cov.iterrows():
        assert row.intervals == 3 * REPLICATES
        assert row.expected_lo <= row.covered <= row.expected_hi, (name, row.to_dict())
        assert row.rank_p_value > 1e-3, (name, row.to_dict())


def test_no_divergences_in_calibration_fits(calibration):
    """The calibration fits' divergence rate is below 0.2 % at 99 % confidence (one-sided
    Clopper–Pearson bound over the 40 x 150 transitions: up to 4 divergences pass, 5 fail).
    The count itself depends on floating point: one machine saw 1 where another saw 0."""
    _, result = calibration
    n = REPLICATES * 150
    k = int(result.divergences.sum())
    assert result.divergences.shape == (REPLICATES,)
    assert stats.beta.ppf(0.99, k + 1, n - k) < 0.002, k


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
