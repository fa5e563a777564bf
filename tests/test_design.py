"""`rowbayes design identifiability` and `rowbayes design protocol`: the linearised model's
algebra against brute force, what more information must do, and the commands' outputs."""

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rowbayes.cli import main
from rowbayes.infer import load_model_spec
from rowbayes.study import SENSOR_SETS, binomial_range, feature_fisher, fisher, posterior_cov

MODELS = Path(__file__).parents[1] / "models"
COHORT = Path(__file__).parent / "data" / "misspecified_cohort" / "features.csv"


def test_fisher_matches_the_stroke_level_gaussian():
    """fisher() (per-rate means, Sherman–Morrison) equals the information of every stroke
    with the athlete's offset shared by all of them: X_fᵀ (σ² I + s² 1 1ᵀ)⁻¹ X_f summed over
    features, X_f each stroke's Jacobian row."""
    rng = np.random.default_rng(1)
    J = rng.normal(size=(3, 4, 2))  # [rate, feature, param]
    counts = np.array([5, 0, 12])
    sigma, offset = rng.uniform(0.5, 2.0, 4), rng.uniform(0.1, 1.0, 4)
    exact = np.zeros((2, 2))
    for f in range(4):
        X = np.concatenate([np.repeat(J[r, f][None], counts[r], 0) for r in range(3)])
        C = sigma[f] ** 2 * np.eye(len(X)) + offset[f] ** 2 * np.ones((len(X), len(X)))
        exact += X.T @ np.linalg.solve(C, X)
    np.testing.assert_allclose(fisher(J, counts, sigma, offset), exact, rtol=1e-10)
    np.testing.assert_allclose(fisher(J, counts, sigma, offset, 3), 3 * exact, rtol=1e-10)
    per = feature_fisher(J, counts, sigma, offset)
    np.testing.assert_allclose(per.sum(0), np.diag(exact), rtol=1e-10)
    # offsets do not average out: a million strokes know at most J²/s² per feature
    big = fisher(J[:1], [1e6], sigma, offset)
    floor = np.einsum("fp,f,fq->pq", J[0], 1 / offset**2, J[0])
    np.testing.assert_allclose(big, floor, rtol=1e-4)
    cov = posterior_cov(exact, [1.0, 2.0])
    np.testing.assert_allclose(cov @ (exact + np.diag([1.0, 0.25])), np.eye(2), atol=1e-12)


def test_every_shipped_config_observes_a_sensor_set():
    sets = set(SENSOR_SETS.values())
    for path in MODELS.glob("*.toml"):
        assert tuple(load_model_spec(path).features) in sets, path.name


def _design_table(tmp_path, athletes=4, strokes=12) -> Path:
    table = pd.read_csv(COHORT, dtype={"athlete_id": str})
    first = sorted(table["athlete_id"].unique())[:athletes]
    table = table[table["athlete_id"].isin(first)].groupby("athlete_id").head(strokes)
    path = tmp_path / "design.csv"
    table.to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def identifiability(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ident")
    table = _design_table(tmp)
    out = tmp / "study"
    args = [
        "design",
        "identifiability",
        "--model",
        str(MODELS / "hull_imu_gps_power.toml"),
        "--table",
        str(table),
        "--sensors",
        "hull_imu,hull_imu_gps,config",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(args) == 0
    return args, out


def test_identifiability_says_what_each_sensor_set_tells(identifiability):
    args, out = identifiability
    summary = json.loads((out / "summary.json").read_text())
    sensors = summary["sensors"]
    order = ["hull_imu", "hull_imu_gps", "config"]  # each set holds the one before it
    assert sorted(sensors) == sorted(order)
    # the pitch drag coefficient moves hull-IMU features by a few % of a session's offset
    # (docs/error_budget.md: measured posterior sd 1.00 of the prior's on this cohort)
    assert sensors["hull_imu"]["alpha"]["verdict"] == "prior"
    assert sensors["hull_imu"]["drive_fraction"]["verdict"] == "identified"
    # information only adds: each added sensor narrows (or keeps) every parameter
    for p in sensors["hull_imu"]:
        r = [sensors[s][p]["predicted_sd_ratio"] for s in order]
        assert r[0] >= r[1] - 1e-3 >= r[2] - 2e-3, (p, r)
        assert sensors["hull_imu"][p]["sd_ratio_floor"] <= r[0] + 1e-3
        # the sd itself beside its ratio (4 significant digits each in the file)
        one = sensors["hull_imu"][p]
        expected = one["predicted_sd_ratio"] * one["prior_sd"]
        assert one["predicted_sd"] == pytest.approx(expected, rel=2e-3)
    # oarlock power pins the force level (measured: 0.26 -> 0.20 of the prior's sd)
    assert (
        sensors["config"]["thrust_scale"]["predicted_sd_ratio"]
        < 0.9 * (sensors["hull_imu_gps"]["thrust_scale"]["predicted_sd_ratio"])
    )
    table = pd.read_csv(out / "identifiability.csv")
    assert set(table["verdict"]) <= {"identified", "weak", "prior", "fragile"}
    assert table.loc[table["verdict"] == "prior", "reason"].str.contains("moves its most").all()
    for name in ("budget.csv", "eigen.csv", "correlations.csv", "profiles.csv"):
        assert len(pd.read_csv(out / name)) > 0, name
    # a prior sd of the drive fraction moves the hull's features by many noise sds, of α by
    # a small part of one (what "prior" and "identified" rest on)
    sens = pd.read_csv(out / "sensitivity.csv")
    imu = sens[sens["sensors"] == "hull_imu"].groupby("parameter")["noise_sds_per_prior_sd"]
    assert imu.max()["drive_fraction"] > 10 * imu.max()["alpha"], imu.max()
    assert set(sens["parameter"]) == set(sensors["hull_imu"])
    assert not sens.duplicated(["sensors", "feature", "parameter"]).any()
    profiles = summary["profiles"]["hull_imu"]
    assert profiles["alpha"]["flat"]  # the expected-data profile of α is flat on hull IMU
    text = (out / "summary.md").read_text()
    assert "**alpha**: prior from hull_imu" in text
    assert (out / "sd_ratio.png").stat().st_size > 1000


def test_identifiability_rerun_is_identical_and_other_studies_are_refused(identifiability, capsys):
    args, out = identifiability
    before = (out / "summary.json").read_text()
    assert main(args) == 0
    assert (out / "summary.json").read_text() == before
    capsys.readouterr()
    other = [a if a != "hull_imu,hull_imu_gps,config" else "config" for a in args]
    assert main(other) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--force" in err and str(out) in err


def test_identifiability_at_fewer_prior_draws(identifiability, tmp_path):
    """`--replicates N`: the study's prior draws of one athlete (128 by default)."""
    args, out = identifiability
    assert json.loads((out / "summary.json").read_text())["points"] == 128
    fewer = [a if a != str(out) else str(tmp_path / "fewer") for a in args]
    assert main([*fewer, "--replicates", "16"]) == 0
    summary = json.loads((tmp_path / "fewer" / "summary.json").read_text())
    assert summary["points"] == 16  # every draw's strokes solve on this design
    assert summary["sensors"]["hull_imu"]["alpha"]["verdict"] == "prior"


def test_design_input_errors_are_one_line(tmp_path, capsys):
    table = _design_table(tmp_path).as_posix()
    seed = str(MODELS / "seed_hull_imu.toml")
    base = ["design", "identifiability", "--model", seed, "--table", table]
    cases = [
        (base + ["--sensors", "radar", "--out", str(tmp_path / "a")], "unknown sensor set"),
        (
            base[:3] + [str(tmp_path / "no.toml")] + base[4:] + ["--out", str(tmp_path / "b")],
            "no.toml",
        ),
    ]
    minimal = tmp_path / "minimal.csv"
    pd.read_csv(table).drop(columns=["stroke_power"]).to_csv(minimal, index=False)
    cases.append(
        (
            [
                "design",
                "identifiability",
                "--model",
                seed,
                "--table",
                str(minimal),
                "--sensors",
                "hull_imu_gps_power",
                "--out",
                str(tmp_path / "c"),
            ],
            "stroke_power",
        )
    )
    # an option the study itself refuses, after the folder was made: no folder is left
    cases.append(
        (
            [
                "design",
                "protocol",
                "--model",
                seed,
                "--table",
                table,
                "--top",
                "99",
                "--out",
                str(tmp_path / "d"),
            ],
            "--top 99",
        )
    )
    for args, needle in cases:
        capsys.readouterr()
        assert main(args) == 2, args
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and needle in err, err
        assert not Path(args[args.index("--out") + 1]).exists(), args


@pytest.fixture(scope="module")
def protocol(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("protocol")
    table = _design_table(tmp, athletes=4)
    out = tmp / "study"
    args = [
        "design",
        "protocol",
        "--model",
        str(MODELS / "hull_imu_gps_power.toml"),
        "--table",
        str(table),
        "--sensors",
        "config",
        "--strokes-per-athlete",
        "10,100",
        "--rates",
        "one;22,28,34",
        "--noise",
        "1,10000",
        "--sessions",
        "1,4",
        "--top",
        "1",
        "--replicates",
        "300",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(args) == 0
    return out, pd.read_csv(out / "protocols.csv"), args


def test_protocol_information_grows_with_strokes_sessions_and_less_noise(protocol):
    _, table, _ = protocol
    assert len(table) == 2 * 2 * 2 * 2
    # more information shrinks the posterior covariance (in the Loewner order), so every
    # parameter's sd and the ranking metric's (a linear function of them) shrink with it
    sd = [c for c in table.columns if c.startswith("sd_ratio_")] + ["metric_sd_s"]
    key = ["rates", "noise", "sessions"]
    for _, g in table.groupby(key):
        few, many = g.sort_values("strokes")[sd].to_numpy()
        assert np.all(many <= few + 1e-9)
    for _, g in table.groupby(["rates", "noise", "strokes"]):
        one, four = g.sort_values("sessions")[sd].to_numpy()
        assert np.all(four <= one + 1e-9)
    quiet = table[table["noise"] == 1].set_index(key[:1] + ["sessions", "strokes"])
    loud = table[table["noise"] == 10000].set_index(key[:1] + ["sessions", "strokes"])
    assert np.all(quiet[sd].to_numpy() <= loud[sd].to_numpy() + 1e-9)


def test_information_gain_bounds_bracket_the_exact_linear_gaussian_value():
    """With features linear in the parameters (μ = A u, prior N(0, I)) the expected
    information gain is exactly ½ log det(I + Aᵀ C⁻¹ A). The prior-contrastive lower and the
    nested Monte Carlo upper bound of the protocol study must bracket it within 3 Monte Carlo
    standard errors, and at 1023 inner draws, far from their log(1024) cap, be close to it."""
    from types import SimpleNamespace

    from rowbayes.study._protocol import _EIG_INNER, _EIG_OUTER, _eig_bounds

    rng = np.random.default_rng(3)
    A = 0.8 * rng.normal(size=(3, 2))  # [feature, param]
    u = rng.standard_normal((_EIG_OUTER + _EIG_INNER, 2))
    sigma, offset, counts = np.array([1.0, 0.5, 2.0]), np.array([0.3, 0.2, 0.5]), np.array([10.0])
    noise = (rng.standard_normal((_EIG_OUTER, 3, 1)), rng.standard_normal((_EIG_OUTER, 3)))
    lo, lo_se, up, up_se = _eig_bounds(
        SimpleNamespace(offset=offset),
        {30.0: u @ A.T},
        (30.0,),
        np.arange(3),
        counts,
        sigma,
        1,
        np.arange(len(u)),
        noise,
    )
    C = sigma**2 / counts[0] + offset**2
    exact = 0.5 * np.linalg.slogdet(np.eye(2) + A.T @ (A / C[:, None]))[1]
    assert 0.5 < exact < 3.0  # a regime where both bounds are informative
    assert lo - 3 * lo_se <= exact <= up + 3 * up_se, (lo, exact, up)
    assert up - lo < 0.5, (lo, up)


def test_protocol_ranks_at_chance_when_the_data_say_nothing(protocol):
    """With the stroke noise 10⁴ times the table's, the posterior is the prior and the best
    posterior mean is the true best no more often than chance (1 in 4 athletes): inside the
    99.9 % binomial range over the 300 cohorts. A ranking of truth plus noise would beat it."""
    out, table, _ = protocol
    n = json.loads((out / "summary.json").read_text())["cohorts"]  # those whose strokes solved
    assert n >= 290
    noisy = table[table["noise"] == 10000]
    lo, hi = binomial_range(n, 0.25, 0.999)
    for p in noisy["p_top_k"]:
        assert lo <= round(p * n) <= hi, p
    quiet = table[(table["noise"] == 1) & (table["rates"] != table["rates"].iloc[0])]
    assert quiet["p_top_k"].max() > hi / n  # rate steps rank better than chance


def test_protocol_summary_names_the_smallest_protocol(protocol):
    out, _, _ = protocol
    summary = json.loads((out / "summary.json").read_text())
    assert summary["top_k"] == 1 and summary["chance"] == 0.25
    assert len(summary["smallest"]) == 1
    text = (out / "summary.md").read_text()
    assert "## The smallest protocol" in text and "config:" in text
    # the grid has rate steps, whose gain rests on offsets that do not change with the rate
    assert "How much of the error budget's offsets change with the rate was not" in text


def test_the_smallest_protocol_is_the_fewest_strokes_that_reach_the_target():
    """A grid with a known answer: 100 strokes in one session do not reach 0.9; 40 in each of
    4 sessions (160 in all) and 200 in one do, so 160 is the smallest total. A sensor set
    that never reaches it reports its best protocol, unreached."""
    from rowbayes.study._protocol import _smallest

    grid = pd.DataFrame(
        {
            "sensors": ["a"] * 4 + ["b"] * 2,
            "strokes": [100, 200, 40, 10, 10, 100],
            "sessions": [1, 1, 4, 4, 1, 1],
            "p_top_k": [0.85, 0.97, 0.91, 0.50, 0.40, 0.70],
        }
    )
    grid["strokes_total"] = grid["strokes"] * grid["sessions"]
    best = _smallest(grid, 0.9).set_index("sensors")
    assert best.loc["a", "reached"] and best.loc["a", "strokes_total"] == 160
    assert not best.loc["b", "reached"] and best.loc["b", "p_top_k"] == 0.70


def test_protocol_resumes_and_a_worker_process_gives_the_same_file(protocol, tmp_path, capsys):
    """Each sensor set's protocols are a part: a rerun with one part lost remakes only it,
    and the study in a spawned worker process (which remakes the shared cohorts itself) writes
    the same summary.json."""
    out, _, args = protocol
    copy = tmp_path / "resumed"
    shutil.copytree(out, copy)
    parts = sorted((copy / "parts").iterdir())
    assert [p.name for p in parts] == ["sensors-config.parquet"]
    kept = pd.read_parquet(parts[0])
    (copy / "summary.json").unlink()
    parts[0].unlink()
    again = [a if a != str(out) else str(copy) for a in args]
    assert main(again) == 0
    assert (copy / "summary.json").read_text() == (out / "summary.json").read_text()
    pd.testing.assert_frame_equal(pd.read_parquet(parts[0]), kept)
    elsewhere = [a if a != str(out) else str(tmp_path / "worker") for a in args]
    assert main([*elsewhere, "--backend", "processes", "--workers", "1"]) == 0
    worker = (tmp_path / "worker" / "summary.json").read_text()
    assert worker == (out / "summary.json").read_text()
    capsys.readouterr()
