"""Figures 11 and 12: the seed cohort's point disturbance index beside the posterior's ranks.

One small fit of the cohort (every third athlete, 2 chains of 50 draws, as `figures --quick`)
serves every test here."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rowbayes.report import (
    FIGURES,
    cohort_feature_space_figure,
    cohort_ranking,
    cohort_robustness_figure,
    figure_files,
    save_figure,
)

TRUTH = pd.read_csv(Path(__file__).parents[1] / "data" / "seed_cohort_truth.csv")


@pytest.fixture(scope="module")
def cohort():
    return cohort_ranking(chains=2, draws=50, every=3)  # as `figures --quick`: 12 athletes


def test_cohort_ranking_sets_the_seeds_ranks_beside_the_posteriors(cohort):
    a, k = cohort.athletes, cohort.result.top_k
    # the synthetic and the mock-real DRI are of the same athletes: every third of the 36
    assert sorted(a.athlete_id) == sorted(TRUTH.athlete_id)[::3] and a.athlete_id.is_unique
    assert (
        a[["dri_synthetic", "dri_mock_real", "jerk_rms", "recovery_pitch_rms"]]
        .notna()
        .all(axis=None)
    )
    # each DRI rank is the rank of its DRI (1 = least disturbance), ties sharing the best
    for which in ("synthetic", "mock_real"):
        want = a[f"dri_{which}"].rank(method="min").astype(int)
        assert (a[f"dri_rank_{which}"] == want).all(), which
    # the posterior's rank columns: best expected rank first, each inside its 90 % interval,
    # and the probabilities of a top-k place sum to k over the cohort
    assert (np.diff(a.expected_rank) >= 0).all()
    assert ((a.rank_lo90 <= a.expected_rank) & (a.expected_rank <= a.rank_hi90)).all()
    assert a[f"p_top{k}"].between(0, 1).all()
    np.testing.assert_allclose(a[f"p_top{k}"].sum(), k, rtol=1e-9)
    outside = ~a.dri_rank_mock_real.between(a.rank_lo90, a.rank_hi90)
    assert cohort.outside == outside.sum()
    n = len(a)
    assert 0 <= len(cohort.result.dri_overconfident) <= n * (n - 1) // 2


def test_cohort_figures_are_pngs_that_say_the_fit_failed_its_gate(cohort, tmp_path):
    # 100 draws cannot reach the gate's bulk ESS of 400: the quick fit fails it, and says so
    assert not cohort.gate_passed and "FAILED" in cohort.caption()
    for k, draw in ((11, cohort_feature_space_figure), (12, cohort_robustness_figure)):
        fig = draw(cohort)
        assert "FAILED" in fig.get_suptitle()
        path = tmp_path / FIGURES[k][0]
        save_figure(fig, path)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_only_the_seed_preset_has_the_cohort_figures():
    cohort = {FIGURES[11][0], FIGURES[12][0]}
    assert set(figure_files("seed")) == {name for name, _ in FIGURES.values()}
    for preset in ("8+", "1x"):
        assert len(figure_files(preset)) == 10 and not cohort & set(figure_files(preset))
