"""Rank probabilities (issue 19): their algebra, their Monte Carlo errors, their calibration on
cohorts with known truth, the simulated metric, the honesty notes and ``rowbayes rank``.

No MCMC here: posteriors are synthetic draws (exact conjugate-normal posteriors for the
calibration) or small DataTrees built the way ``rowbayes fit`` builds them.
"""

import argparse

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from scipy import stats

from rowbayes.cli import main
from rowbayes.decide import (
    UNSURE,
    format_ranking,
    mean_mcse,
    metric_draws,
    rank_probabilities,
    rank_table,
    rankability,
)
from rowbayes.features import DRI_WEIGHTS
from rowbayes.infer import load_model_spec, params_at, save_datatree
from rowbayes.infer._posterior import to_datatree_from_samples
from rowbayes.sim import replace, steady_state

MODEL = "models/seed_hull_imu.toml"
PARAMS = ("alpha", "beta", "recovery_blend", "thrust_scale", "drive_fraction")
Z = 3.5  # two-sided normal bound of the statistical checks: false alarm ≈ 5e-4 per check


def _tree(
    n=4,
    chains=2,
    draws=3,
    *,
    alpha=None,
    beta=None,
    verdict="prior",
    dri=True,
    seed=0,
):
    """A posterior file's tree as ``fit_table`` writes it, for the seed hull-IMU config:
    per-athlete draws [chain, draw, athlete], the config, observed data (with the DRI's
    components when ``dri``) and an ``identifiability`` group with ``verdict`` for α and β."""
    spec = load_model_spec(MODEL)
    rng = np.random.default_rng(seed)
    shape = (chains, draws, n)
    a = np.exp(0.8 + 0.5 * rng.standard_normal(shape)) if alpha is None else alpha
    samples = {
        "alpha": np.broadcast_to(a, shape).copy(),
        "beta": np.broadcast_to(
            np.exp(-1.9 + 0.3 * rng.standard_normal(shape)) if beta is None else beta, shape
        ).copy(),
        "recovery_blend": np.linspace(0.2, 0.8, n) + 0.05 * rng.standard_normal(shape),
        "thrust_scale": np.exp(0.05 * rng.standard_normal(shape)),
        "drive_fraction": 0.46 + 0.01 * rng.standard_normal(shape),
    }
    ids = [f"A{i:02d}" for i in range(n)]
    feats = list(DRI_WEIGHTS) if dri else list(spec.features)
    per = 6
    obs = 1.0 + 0.1 * rng.standard_normal((n * per, len(feats)))
    tree = to_datatree_from_samples(
        samples,
        athlete_ids=ids,
        feature_names=feats,
        obs=obs,
        stroke_athlete=np.repeat(np.arange(n), per),
        method="nuts",
        config=spec.as_dict(),
        model_name=spec.name,
        dims={k: ["athlete"] for k in samples},
    )
    verdicts = verdict if isinstance(verdict, dict) else {}
    rows = [
        (p, aid, verdicts.get(aid, verdict) if p in ("alpha", "beta") else "identified")
        for p in PARAMS
        for aid in ids
    ]
    v = pd.DataFrame(rows, columns=["parameter", "athlete", "verdict"])
    tree["identifiability"] = xr.Dataset.from_dataframe(v.set_index(["parameter", "athlete"]))
    return tree


# --- the algebra of rank probabilities -------------------------------------------------------


def test_identical_athletes_rank_uniformly_within_mcse():
    n = 5
    draws = np.random.default_rng(1).standard_normal((4, 500, n))
    r = rank_probabilities(draws)
    # n² + n(n − 1)/2 + n checked values: a Bonferroni bound keeps the false alarm at 1e-3
    z = stats.norm.isf(1e-3 / 2 / (n * n + n * (n - 1) // 2 + n))
    assert np.all(np.abs(r.rank_prob - 1 / n) <= z * r.rank_prob_mcse)
    off = ~np.eye(n, dtype=bool)
    assert np.all(np.abs(r.better[off] - 0.5) <= z * r.better_mcse[off])
    assert np.all(np.abs(r.expected_rank - (n + 1) / 2) <= z * r.expected_rank_mcse)
    assert rankability(draws) < 0.01
    assert len(r.best_set) >= n - 1  # no athlete can be ruled out as the best


def test_a_clearly_separated_cohort_has_near_certain_ranks():
    n = 4
    draws = 10.0 * np.arange(n) + np.random.default_rng(2).standard_normal((2, 300, n))
    r = rank_probabilities(draws, ["a", "b", "c", "d"])
    np.testing.assert_array_equal(r.rank_prob, np.eye(n))
    np.testing.assert_array_equal(r.rank_prob_mcse, 0.0)  # a constant indicator: no MC error
    np.testing.assert_allclose(r.sucra, [1, 2 / 3, 1 / 3, 0])
    assert r.best_set == ("a",) and r.rankability > 0.98
    assert list(r.table().athlete_id) == ["a", "b", "c", "d"]
    up = rank_probabilities(draws, ["a", "b", "c", "d"], lower_is_better=False)
    assert list(up.table().athlete_id) == ["d", "c", "b", "a"]


def test_rank_matrix_rows_and_columns_sum_to_one_and_pairs_complement():
    rng = np.random.default_rng(3)
    n = 6
    draws = rng.integers(0, 3, (3, 200, n)).astype(float)  # many ties: each is a coin flip
    draws[..., 0] = draws[..., 1]  # two athletes always equal
    r = rank_probabilities(draws)
    np.testing.assert_allclose(r.rank_prob.sum(axis=0), 1.0, atol=1e-12)
    np.testing.assert_allclose(r.rank_prob.sum(axis=1), 1.0, atol=1e-12)
    off = ~np.eye(n, dtype=bool)
    np.testing.assert_allclose((r.better + r.better.T)[off], 1.0, atol=1e-12)
    np.testing.assert_allclose(r.cumulative[:, -1], 1.0, atol=1e-12)
    np.testing.assert_allclose(r.expected_rank, r.rank_prob @ np.arange(1, n + 1))
    assert abs(r.better[0, 1] - 0.5) <= Z * r.better_mcse[0, 1]  # ties split evenly
    assert np.all(r.rank_lo90 <= np.round(r.expected_rank)) and np.all(
        np.round(r.expected_rank) <= r.rank_hi90
    )
    top, top_mcse = r.p_top(3)
    np.testing.assert_allclose(top, r.cumulative[:, 2])
    assert np.all(top_mcse > 0)


def test_mcse_comes_from_the_ess_not_the_draw_count():
    """Autocorrelated chains (AR(1), ρ = 0.9) carry fewer independent draws than their count:
    the MCSE of a rank probability must be well above the naive √(p(1 − p)/S), and for
    independent draws close to it."""
    rng = np.random.default_rng(4)
    chains, s, n, rho = 4, 2000, 3, 0.9
    eps = rng.standard_normal((chains, s, n))
    ar = np.empty_like(eps)
    ar[:, 0] = eps[:, 0]
    for t in range(1, s):
        ar[:, t] = rho * ar[:, t - 1] + np.sqrt(1 - rho**2) * eps[:, t]
    for draws, low, high in ((ar, 2.0, 10.0), (eps, 0.8, 1.25)):
        r = rank_probabilities(draws)
        p = r.rank_prob
        naive = np.sqrt(p * (1 - p) / (chains * s))
        ratio = r.rank_prob_mcse / naive
        assert np.all((low < ratio) & (ratio < high)), ratio
    mean, mcse = mean_mcse(np.ones((2, 10, 3)))
    np.testing.assert_array_equal(mcse, 0.0)


def test_rankability_is_the_between_athlete_share_of_the_variance():
    rng = np.random.default_rng(5)
    draws = np.array([-1.0, 1.0]) + rng.standard_normal((4, 5000, 2))  # between 1, within 1
    assert rankability(draws) == pytest.approx(0.5, abs=0.02)


# --- calibration on cohorts with known truth -------------------------------------------------


def _binomial_z(hits, probs) -> float:
    """(events − Σ p) / √Σ p(1 − p): standard normal when each event happens with its p."""
    probs = np.asarray(probs, dtype=float)
    var = np.sum(probs * (1 - probs))
    return float((np.sum(hits) - probs.sum()) / np.sqrt(var))


def test_rank_probabilities_are_calibrated_on_a_conjugate_normal_cohort():
    """Truth θ_i ~ N(0, 1), one observation y_i ~ N(θ_i, σ_i²) per athlete; the posterior
    N(y_i/(1 + σ_i²), σ_i²/(1 + σ_i²)) is exact, so an event given probability p must happen
    at rate p. Each replicate gives one of each event (independent across replicates), and
    the count must lie within Z binomial sds of Σ p: P(athlete 0 better than 1), P(athlete 0
    is the best), P(athlete 0 in the top 2), and the true best in the reported 90 % set
    (nominal rate: the set's mass). Per-bin checks of the pairwise probability too."""
    rng = np.random.default_rng(6)
    reps, n, s = 600, 4, 400
    sigma = np.array([0.5, 1.0, 1.0, 2.0])
    events = {k: ([], []) for k in ("pair", "best", "top2", "set")}
    for _ in range(reps):
        theta = rng.standard_normal(n)
        y = theta + sigma * rng.standard_normal(n)
        mean, sd = y / (1 + sigma**2), sigma / np.sqrt(1 + sigma**2)
        draws = mean + sd * rng.standard_normal((1, s, n))
        r = rank_probabilities(draws, mcse=False)
        true_rank = np.argsort(np.argsort(theta)) + 1
        best = int(np.argmin(theta))
        events["pair"][0].append(theta[0] < theta[1])
        events["pair"][1].append(r.better[0, 1])
        events["best"][0].append(best == 0)
        events["best"][1].append(r.rank_prob[0, 0])
        events["top2"][0].append(true_rank[0] <= 2)
        events["top2"][1].append(r.cumulative[0, 1])
        chosen = [r.athletes.index(a) for a in r.best_set]
        events["set"][0].append(best in chosen)
        events["set"][1].append(r.rank_prob[chosen, 0].sum())
    for name, (hits, probs) in events.items():
        z = _binomial_z(hits, probs)
        assert abs(z) < Z, (name, z)
    assert np.mean(events["set"][1]) >= 0.9
    hits, probs = map(np.asarray, events["pair"])
    for lo in np.arange(0.0, 1.0, 0.2):
        sel = (probs >= lo) & (probs < lo + 0.2)
        if sel.sum() >= 20:
            assert abs(_binomial_z(hits[sel], probs[sel])) < Z, lo
    # the check has power: the same events against miscalibrated probabilities fail it
    assert abs(_binomial_z(hits, np.clip(probs + 0.1, 0, 1))) > Z


# --- the simulated metric ----------------------------------------------------------------------


def test_seconds_lost_is_the_simulators_time_difference_and_zero_without_pitch_drag():
    """A loop of direct steady_state calls gives the same seconds lost as the vectorized
    metric; α = β = 0 loses nothing; more α loses more (and ranks worse)."""
    n, chains, draws = 4, 2, 3
    alpha = np.array([0.5, 1.0, 2.0, 4.0])
    tree = _tree(n, chains, draws, alpha=alpha)
    m = metric_draws(tree, rate_spm=32.0)
    assert m.values.shape == (chains, draws, n) and m.lower_is_better and m.unit == "s"
    post = tree["posterior"].to_dataset()
    spec = load_model_spec(MODEL)
    thrust = float(np.median(post.thrust_scale.median(("chain", "draw")).values))
    assert m.reference == {"stroke_rate_spm": 32.0, "thrust_scale": pytest.approx(thrust)}
    for c, d, a in ((0, 0, 0), (1, 2, 3)):
        vals = {k: float(post[k].values[c, d, a]) for k in PARAMS} | {"thrust_scale": thrust}
        q = params_at(vals, 32.0, spec)
        ss = dict(n_drive=spec.n_drive, n_recovery=spec.n_recovery)
        v = float(steady_state(q, **ss).v_mean)
        v0 = float(steady_state(replace(q, alpha=0.0, beta=0.0), **ss).v_mean)
        assert m.values[c, d, a] == pytest.approx(2000 / v - 2000 / v0, rel=1e-9)
    assert np.all(m.values > 0)
    assert np.all(np.diff(m.values.mean(axis=(0, 1))) > 0)  # beta is random, alpha dominates
    r = rank_table(tree, "seconds_lost", rate_spm=32.0)
    assert list(r.table.athlete_id) == ["A00", "A01", "A02", "A03"]
    assert set(r.table.verdict) == {"prior"}
    clean = _tree(n, chains, draws, alpha=np.zeros(n), beta=np.zeros(n))
    flat = metric_draws(clean, "seconds_lost", rate_spm=32.0)
    np.testing.assert_allclose(flat.values, 0.0, atol=1e-9)
    speed = metric_draws(tree, "speed", rate_spm=32.0)
    assert not speed.lower_is_better and np.all(np.diff(speed.values.mean(axis=(0, 1))) < 0)


# --- verdicts, notes and the seed's DRI ---------------------------------------------------


def test_the_note_says_in_words_when_the_metric_rests_on_unmeasured_parameters():
    r = rank_table(_tree(6, verdict="prior"), "alpha")
    (note,) = r.notes
    assert note.startswith("NOTE: alpha rests on alpha") and "6/6 athletes (verdict prior)" in note
    assert "near uniform are the honest answer" in note
    assert set(r.table.verdict) == {"prior"}
    assert rank_table(_tree(6, verdict="identified"), "alpha").notes == ()
    few = rank_table(
        _tree(6, verdict={f"A0{i}": "identified" for i in range(6)} | {"A02": "fragile"}),
        "beta",
    )
    (note,) = few.notes
    assert "1/6 athletes (A02)" in note and "verdict fragile" in note
    assert dict(zip(few.table.athlete_id, few.table.verdict, strict=True))["A02"] == "fragile"


def test_a_failed_gate_is_said_where_the_ranks_are_shown():
    """Ranks from a fit whose diagnostics gate failed carry a WARNING naming its first
    problems; a passed gate, or a file without one, adds nothing."""
    tree = _tree(4, verdict="identified")
    assert rank_table(tree, "alpha").notes == ()
    tree.attrs.update(gate_passed=1, gate_problems="")
    assert rank_table(tree, "alpha").notes == ()
    problems = "alpha: R-hat 1.05 > 1.01; alpha: bulk ESS 80 < 400; noise: tail ESS 90 < 400"
    tree.attrs.update(gate_passed=0, gate_problems=problems)
    r = rank_table(tree, "alpha")
    (note,) = r.notes
    assert note.startswith(
        "WARNING: the fit's diagnostics gate failed (alpha: R-hat 1.05 > 1.01; alpha: bulk ESS "
        "80 < 400; ...): these rank probabilities"
    )
    assert note in format_ranking(r)
    tree.attrs.update(gate_passed=1, gate_checked=0, gate_method="svi")
    (note,) = rank_table(tree, "alpha").notes
    assert note.startswith("NOTE: the fit is svi, not NUTS: no convergence check applies")


def test_the_dri_point_ranking_is_shown_beside_and_its_overconfident_pairs_counted():
    tree = _tree(5, chains=2, draws=50)
    r = rank_table(tree, "alpha")
    assert r.dri_reason == "" and {"dri_mean", "dri_rank"} <= set(r.table)
    assert sorted(r.table.dri_rank) == [1, 2, 3, 4, 5]
    pw = r.pairwise
    lo, hi = UNSURE
    unsure_pairs = pw[(pw.athlete_id < pw.other_id) & pw.p_better.between(lo, hi)]
    assert len(r.dri_overconfident) == len(unsure_pairs) > 0
    # the DRI orders every pair one way: of (i, j) and (j, i) exactly one has dri_better
    key = [min(a, b) + max(a, b) for a, b in zip(pw.athlete_id, pw.other_id, strict=True)]
    assert (pw.groupby(key).dri_better.sum() == 1).all()
    without = rank_table(_tree(5, dri=False), "alpha")
    assert "pitch_rate_hf_energy" in without.dri_reason and "dri_rank" not in without.table
    features = pd.DataFrame(
        {"athlete_id": np.repeat([f"A{i:02d}" for i in range(5)], 3)}
        | {c: np.arange(15.0) for c in DRI_WEIGHTS}
    )
    with_table = rank_table(_tree(5, dri=False), "alpha", features=features)
    assert list(with_table.table.sort_values("dri_rank").athlete_id) == [
        f"A{i:02d}" for i in range(5)
    ]
    point = rank_table(_tree(5, dri=False), "dri", features=features)
    np.testing.assert_array_equal(point.ranking.rank_prob, np.eye(5))
    assert any("point value" in note for note in point.notes)


# --- the command line ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def posterior(tmp_path_factory):
    path = tmp_path_factory.mktemp("rank") / "posterior.nc"
    save_datatree(_tree(4, chains=2, draws=5), path)
    return path


def test_rank_writes_the_table_and_the_pairwise_file(posterior, tmp_path, capsys):
    out = tmp_path / "ranks.csv"
    assert main(["rank", str(posterior), "--out", str(out), "--rate", "28"]) == 0
    table = pd.read_csv(out)
    need = ["athlete_id", "metric_mean", "metric_lo90", "metric_hi90", "expected_rank"]
    need += ["rank_lo90", "rank_hi90", "sucra", "p_top3", "p_rank_1", "p_rank_4", "verdict"]
    need += [f"{c}_mcse" for c in ("metric_mean", "expected_rank", "sucra", "p_top3", "p_rank_1")]
    assert set(need) <= set(table.columns) and len(table) == 4
    pairwise = pd.read_csv(tmp_path / "ranks.pairwise.csv")
    assert len(pairwise) == 12 and {"p_better", "p_better_mcse"} <= set(pairwise)
    text = capsys.readouterr().out
    assert "seconds lost per 2000 m" in text and "better = lower" in text
    assert "rankability" in text and "NOTE: seconds lost rests on alpha, beta" in text
    # again: refused without --force (nothing changed), then overwritten with it
    before = out.read_text()
    assert main(["rank", str(posterior), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == before
    assert main(["rank", str(posterior), "--metric", "alpha", "--out", str(out), "--force"]) == 0
    parquet = tmp_path / "ranks.parquet"
    assert main(["rank", str(posterior), "--metric", "beta", "--plots", "--out", str(parquet)]) == 0
    assert len(pd.read_parquet(tmp_path / "ranks.pairwise.parquet")) == 12
    for suffix in (".rank_heatmap.png", ".forest.png", ".pairwise.png"):
        assert (tmp_path / f"ranks{suffix}").read_bytes()[:4] == b"\x89PNG"


def test_the_pairwise_file_is_protected_too(posterior, tmp_path, capsys):
    (tmp_path / "ranks.pairwise.csv").write_text("precious\n")
    assert (
        main(["rank", str(posterior), "--metric", "alpha", "--out", str(tmp_path / "ranks.csv")])
        == 2
    )
    assert "ranks.pairwise.csv" in capsys.readouterr().err
    assert not (tmp_path / "ranks.csv").exists()


def _no_athletes(path):
    tree = to_datatree_from_samples(
        {"mu": np.zeros((2, 5))},
        athlete_ids=[],
        feature_names=["f"],
        obs=np.zeros((0, 1)),
        stroke_athlete=np.zeros(0, dtype=int),
        model_name="empty",
    )
    save_datatree(tree, path)


@pytest.mark.parametrize(
    "case, needle",
    [
        ("missing", "file not found"),
        ("not_netcdf", "not a readable posterior file"),
        ("no_athletes", "the posterior has no athletes"),
        ("unknown_metric", "unknown metric 'speedy'; choose from seconds_lost, w_dist_per_m"),
        ("rate", "stroke_rate_spm=95 is outside its range"),
        ("format", "unknown output format '.xlsx'"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_no_file(posterior, tmp_path, capsys, case, needle):
    src, out = str(posterior), tmp_path / "ranks.csv"
    extra = []
    if case == "missing":
        src = str(tmp_path / "nope.nc")
    elif case == "not_netcdf":
        src = str(tmp_path / "features.csv")
        (tmp_path / "features.csv").write_text("athlete_id,x\nA,1\n")
    elif case == "no_athletes":
        src = str(tmp_path / "empty.nc")
        _no_athletes(src)
    elif case == "unknown_metric":
        extra = ["--metric", "speedy"]
    elif case == "rate":
        extra = ["--rate", "95"]
    elif case == "format":
        out = tmp_path / "ranks.xlsx"
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["rank", src, *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rowbayes: error:") and "\n" not in err and needle in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no output, no temporary


def test_rank_help(capsys):
    from rowbayes.cli import _parser

    (sub,) = [a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction)]
    assert "rank" in sub.choices
    with pytest.raises(SystemExit) as exc:
        main(["rank", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "usage: rowbayes rank" in text and "--metric" in text and "pairwise" in text


@pytest.mark.parametrize(
    "config", ["seed_hull_imu", "hull_imu_gps", "eight_hull_imu_gps", "eight_hull_imu"]
)
def test_the_stored_config_gives_back_the_model_spec(config):
    from rowbayes.infer import spec_from_config

    spec = load_model_spec(f"models/{config}.toml")
    back = spec_from_config(spec.as_dict(), spec.source)
    assert back == spec
    # the sampler's setting is not part of equality: checked apart
    assert back.target_accept == spec.target_accept == (0.9 if config == "eight_hull_imu" else 0.8)
