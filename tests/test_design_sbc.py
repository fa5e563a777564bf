"""`rowbayes design sbc`: the calibration study, its resume, its backends and its command.

One tiny design (2 athletes x 5 strokes of the shipped misspecified cohort, the shipped hull
IMU config, 2 chains of 60 warmup + 50 draws, chunks of 4 replicates) so that every study
here shares one compiled sampler: the correctly specified study, the mis-specified one (its
data drawn from another prior, fitted with the shipped config), the resumed one and the
command; the Dask cluster's worker is a thread of this process and shares it too.

Statistical bounds: with 40 replicates x 2 athletes = 80 ranks per parameter, a calibrated
fit's chi-square p-value is below 1e-3 with probability 1e-3 per quantity (7 quantities:
under 1 % for the study, at a fixed seed either always or never); its covered count at each
level lies in the central 99.9 % binomial range except with probability 1e-3 per (quantity,
level). The athletes of one replicate share its population parameters, which the binomial
range ignores; with 2 athletes per replicate the correlation is small next to the margin.
"""

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from rowbayes._jax import STUDY_HOST_DEVICES
from rowbayes.cli import main
from rowbayes.infer import load_model_spec
from rowbayes.infer._config import Normal
from rowbayes.study import LEVELS, StudyFolder, binomial_range, run_tasks, sbc_study

MODELS = Path(__file__).parents[1] / "models"
CONFIG = MODELS / "seed_hull_imu.toml"
COHORT = Path(__file__).parent / "data" / "misspecified_cohort" / "features.csv"
REPLICATES = 40
OPTIONS = dict(
    seed=0,
    replicates=REPLICATES,
    athletes=2,
    strokes=5,
    chains=2,
    draws=50,
    warmup=60,
    chunk=4,
)
PARAMETERS = ("alpha", "recovery_blend", "thrust_scale", "drive_fraction", "beta")


def _ranks(folder):
    out = pd.read_csv(folder.path / "ranks.csv", dtype={"athlete": str})
    return out.fillna({"athlete": ""})  # the cohort-level quantities' athlete is ""


def _table():
    return pd.read_csv(COHORT, dtype={"athlete_id": str})


def _run(path, spec, fit_spec=None, **changes):
    options = {**OPTIONS, **changes}
    settings = {k: v for k, v in options.items() if k not in ("backend", "workers", "scheduler")}
    folder = StudyFolder(path, "sbc", settings | {"fit": fit_spec is not None})
    text = sbc_study(spec, _table(), folder, progress=False, fit_spec=fit_spec, **options)
    return folder, text


@pytest.fixture(scope="module")
def spec():
    return load_model_spec(CONFIG)


@pytest.fixture(scope="module")
def calibrated(spec, tmp_path_factory):
    return _run(tmp_path_factory.mktemp("sbc") / "study", spec)


def test_ranks_uniform_and_intervals_cover_when_correctly_specified(calibrated):
    folder, text = calibrated
    ranks = _ranks(folder)
    assert set(ranks["quantity"]) == {*PARAMETERS, "log_likelihood", "seconds_lost"}
    assert ranks["replicate"].nunique() == REPLICATES
    summary = json.loads((folder.path / "summary.json").read_text())
    assert set(summary["parameters"]) == set(PARAMETERS)
    assert set(summary["test_quantities"]) == {"log_likelihood", "seconds_lost"}
    for group in ("parameters", "test_quantities"):
        for name, entry in summary[group].items():
            assert entry["rank_p_value"] > 1e-3, (name, entry)
    # the fits' divergence rate is below 0.3 % at 99 % confidence (one-sided Clopper–Pearson
    # over the 40 x 2 x 50 transitions: up to 4 divergences pass, 5 fail; 0 seen here); the
    # count itself depends on floating point, so it is bounded, not matched
    n = REPLICATES * OPTIONS["chains"] * OPTIONS["draws"]
    k = summary["divergences"]
    assert stats.beta.ppf(0.99, k + 1, n - k) < 0.003, k
    cov = pd.read_csv(folder.path / "coverage.csv")
    for _, row in cov.iterrows():
        lo, hi = binomial_range(int(row.intervals), float(row.level), 0.999)
        assert lo <= row.covered <= hi, row.to_dict()
    assert sorted(cov["level"].unique()) == list(LEVELS)
    # ranks are out of the draws kept after thinning to the ESS, never more than all draws
    assert (ranks["n_ranks"] <= 2 * 50).all() and (ranks["rank"] <= ranks["n_ranks"]).all()
    assert ((ranks["pit"] > 0) & (ranks["pit"] < 1)).all()
    params = ranks[ranks["quantity"].isin(PARAMETERS)]
    assert params["contraction"].notna().all() and (params["contraction"] < 1).all()
    # the drive fraction is pinned down by the strokes; alpha is the prior's (docs/inference.md)
    med = params.groupby("quantity")["contraction"].median()
    assert med["drive_fraction"] > 0.8 > 0.3 > med["alpha"]
    for name in ("ranks.csv", "coverage.csv", "uniformity.csv", "replicates.csv", "summary.md"):
        assert (folder.path / name).is_file(), name
    for name in ("pit_ecdf.png", "z_contraction.png"):
        assert (folder.path / "plots" / name).stat().st_size > 10_000, name
    assert "Simulation-based calibration" in text and "alpha" in text
    assert sorted(p.name for p in folder.parts.iterdir()) == [
        f"chunk-{k:05d}.parquet" for k in range(REPLICATES // 4)
    ]


def test_ranks_not_uniform_when_misspecified(spec, tmp_path):
    """Data drawn with alpha's population location 2 of its prior sds (1.0 on the log scale)
    above the fitted config's: alpha is barely informed by these strokes (contraction about
    0.1), so its posterior stays near the fitted prior and the truths sit in its upper tail.
    If the posterior were the fitted prior exactly, a truth would rank above the 90th
    percentile with probability about 0.5 instead of 0.1: 40 of 80 ranks in the top bin
    where 8 are expected, a chi-square statistic over 100 (p < 1e-15); the test asks for
    p < 1e-3."""
    params = list(spec.parameters)
    k = [p.name for p in params].index("alpha")
    loc = params[k].loc
    params[k] = replace(params[k], loc=Normal(loc.loc + 2 * loc.scale, loc.scale))
    generating = replace(spec, parameters=tuple(params))
    folder, text = _run(tmp_path / "mis", generating, fit_spec=spec)
    summary = json.loads((folder.path / "summary.json").read_text())
    assert summary["parameters"]["alpha"]["rank_p_value"] < 1e-3, summary["parameters"]["alpha"]
    assert "**no**" in text and "mis-specified" in text


def test_resume_after_an_interrupt_gives_identical_results(calibrated, spec, tmp_path):
    folder, _ = calibrated
    copy = tmp_path / "resumed"
    shutil.copytree(folder.path, copy)
    for name in ("ranks.csv", "summary.json"):
        (copy / name).unlink()
    lost = copy / "parts" / "chunk-00003.parquet"
    lost.unlink()  # the chunk that was running when the study was interrupted
    again, _ = _run(copy, spec)
    assert lost.is_file()
    before = pd.read_parquet(folder.part("chunk-00003"))
    pd.testing.assert_frame_equal(pd.read_parquet(lost), before)
    assert (again.path / "summary.json").read_text() == (folder.path / "summary.json").read_text()
    pd.testing.assert_frame_equal(
        pd.read_csv(again.path / "ranks.csv"), pd.read_csv(folder.path / "ranks.csv")
    )


def test_dask_cluster_gives_the_in_process_numbers(calibrated, spec, tmp_path):
    """Eight replicates (two chunks) on a Dask cluster, reached by its scheduler's address as
    `--scheduler` does, against the same eight in this process: replicate i depends only on
    (seed, i) and the chunk size. The cluster's worker is a thread of this process, so it
    reuses the compiled sampler; a worker process compiles its own (≈ 70 s on a 2-core CI
    machine) through the same submission, plugin and result path."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        dask, _ = _run(
            tmp_path / "dask",
            spec,
            replicates=8,
            backend="dask",
            scheduler=cluster.scheduler_address,
        )
    local, _ = _run(tmp_path / "local", spec, replicates=8)
    assert (dask.path / "summary.json").read_text() == (local.path / "summary.json").read_text()
    a, b, full = _ranks(dask), _ranks(local), _ranks(calibrated[0])
    c = full[full["replicate"] < 8].reset_index(drop=True)
    for other in (b, c):
        assert list(a.columns) == list(other.columns)
        for col in a.columns:
            if a[col].dtype.kind == "f":
                assert np.allclose(a[col], other[col], rtol=1e-9, atol=0, equal_nan=True), col
            else:
                assert (a[col] == other[col]).all(), col


def _settings_part(key):
    """A unit of work that reports the settings of the process it runs in (importable by
    worker processes: they get this process's sys.path)."""
    from rowbayes.study import process_settings, require_study_settings

    require_study_settings()
    return pd.DataFrame([{"key": key, "pid": os.getpid(), **process_settings()}])


@pytest.mark.parametrize("backend", ["processes", "dask"])
def test_worker_processes_get_the_study_settings_and_finished_units_are_skipped(backend, tmp_path):
    """The default paths of the two process backends (spawned processes; a LocalCluster of
    worker processes, as `--backend dask` without `--scheduler` starts one): every unit runs
    in another process, in float64 with the study's 4 host devices, and is written as a part.
    A rerun finds every part and calls nothing. The numbers of a real study on them are the
    in-process ones (the thread-worker test above; a worker process compiles its own sampler,
    ≈ 70 s on 2 cores, which is all this test leaves out)."""
    if backend == "dask":
        pytest.importorskip("distributed")
    folder = StudyFolder(tmp_path / backend, "probe", {"backend": backend})
    tasks = {f"unit-{k}": (f"unit-{k}",) for k in range(3)}
    parts = run_tasks(_settings_part, tasks, folder, backend=backend, workers=1, progress=False)
    frame = pd.concat(parts.values(), ignore_index=True)
    assert frame["key"].tolist() == list(tasks)
    assert frame["float64"].all() and frame["worker"].all(), frame
    assert (frame["host_devices"] == STUDY_HOST_DEVICES).all(), frame
    assert (frame["pid"] != os.getpid()).all()
    assert all(folder.has_part(k) for k in tasks)
    calls = []
    run_tasks(lambda k: calls.append(k), tasks, folder, backend="vmap", progress=False)
    assert calls == []


def _small_study(*extra):
    """`rowbayes design sbc` arguments of a small study (2 athletes, 5 strokes, 4 replicates),
    up to the folder that follows ``--out``."""
    return [
        "design",
        "sbc",
        "--model",
        str(CONFIG),
        "--table",
        str(COHORT),
        "--athletes",
        "2",
        "--strokes",
        "5",
        "--replicates",
        "4",
        "--chunk",
        "4",
        "--warmup",
        "60",
        "--draws",
        "50",
        "--quiet",
        *extra,
        "--out",
    ]


def test_cli_writes_the_study_and_refuses_bad_inputs(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = _small_study()
    assert main([*argv, str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["replicates"] == 4 and "alpha" in summary["parameters"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["study"] == "sbc" and "backend" not in manifest["settings"]
    assert "Simulation-based calibration" in capsys.readouterr().out

    bad = [*argv, str(tmp_path / "bad")]
    bad[bad.index("--model") + 1] = str(tmp_path / "missing.toml")
    assert main(bad) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rowbayes: error:") and "\n" not in err

    other = tmp_path / "other"
    StudyFolder(other, "protocol", {"seed": 0}).write_part("done", pd.DataFrame({"x": [1]}))
    assert main([*argv, str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert "holds another study" in err and "\n" not in err

    # a folder of something else is never emptied, not even with --force
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    assert main([*argv, str(mine), "--force"]) == 2
    err = capsys.readouterr().err.strip()
    assert "holds no rowbayes study" in err and "\n" not in err
    assert (mine / "notes.txt").read_text() == "keep me"

    # a chain per device: more chains than the study's devices are refused before any work
    assert main([*_small_study("--chains", "5"), str(tmp_path / "many")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--chains 5" in err and "at most 4" in err and "\n" not in err
    assert not (tmp_path / "many").exists()


def _pipeline_argv(out, *extra):
    return [*_small_study(*extra), str(out)]


def test_cli_through_the_pipeline_and_a_resume_in_the_other_mode_is_refused(tmp_path, capsys):
    """The design of the tests above (so the compiled sampler is shared), each replicate's
    sessions simulated, corrupted and analysed: the same outputs, the mode in the manifest,
    the pipeline's losses per replicate, and no log-likelihood test quantity."""
    out = tmp_path / "through"
    assert main(_pipeline_argv(out, "--through-pipeline")) == 0
    text = capsys.readouterr().out
    assert "Through the pipeline" in text and "SEED_MOCK_REAL" in text
    assert "Seconds per replicate" in text
    for name in ("ranks.csv", "coverage.csv", "uniformity.csv", "replicates.csv", "summary.md"):
        assert (out / name).is_file(), name
    for name in ("pit_ecdf.png", "z_contraction.png"):
        assert (out / "plots" / name).stat().st_size > 10_000, name
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["settings"]["through_pipeline"] is True
    summary = json.loads((out / "summary.json").read_text())
    assert summary["replicates"] == 4 and set(summary["parameters"]) == set(PARAMETERS)
    assert set(summary["test_quantities"]) == {"seconds_lost"}
    reps = pd.read_csv(out / "replicates.csv")
    assert {"strokes_lost", "strokes_flagged", "cells_masked"} <= set(reps.columns)
    assert ((reps["strokes_lost"] >= 0) & (reps["strokes_lost"] <= 10)).all()
    assert summary["pipeline_losses"]["strokes_lost"] == reps["strokes_lost"].sum()
    ranks = pd.read_csv(out / "ranks.csv")
    assert ranks["pit"].between(0, 1).all() and (ranks["rank"] >= 0).all()

    assert main(_pipeline_argv(out)) == 2  # the same folder, from the likelihood
    err = capsys.readouterr().err.strip()
    assert "holds another study" in err and "\n" not in err


def test_a_replicate_through_the_pipeline_is_what_analyze_file_reads(spec, tmp_path):
    """One home: a replicate's session of each design pair, written by synthetic_session
    (one boat, not vmapped) and read by analyze_file, gives the features the study fits,
    stroke for stroke after the start-up transient, and its mask is the fit's."""
    import jax

    from rowbayes.infer import cohort_data, outlier_cells
    from rowbayes.pipeline import analyze_file
    from rowbayes.sim import SEED_MOCK_REAL, synthetic_session
    from rowbayes.study import TRANSIENT_S, PipelineReplicates, session_key
    from rowbayes.study._sbc import _Prior, design_table, replicate_key

    data = cohort_data(design_table(_table(), 2, 5), spec)
    replicates = PipelineReplicates(data, spec)
    keys = jax.vmap(lambda i: replicate_key(0, i))(np.arange(1, dtype=np.uint32))
    sites = _Prior(data, spec)(jax.vmap(jax.random.split)(keys)[:, 0])
    obs, mask, losses = replicates(keys, sites)
    want = np.full(data.obs.shape, np.nan)
    for k, rows in enumerate(replicates.rows):
        p = replicates.params(sites, 0, k)
        imu = synthetic_session(session_key(keys[0], k), p, replicates.seconds, SEED_MOCK_REAL)
        path = tmp_path / f"A_{k}.csv"
        pd.DataFrame(imu).to_csv(path, index=False)
        df, _ = analyze_file(path)
        df = df[df["t_start"] >= TRANSIENT_S].head(len(rows))
        assert len(df) == len(rows)  # the design's strokes, none lost here
        want[rows] = df[list(spec.features)].to_numpy(float)
        # the rate the pipeline read is the pair's, at which the session was simulated
        assert df["stroke_rate_spm"].median() == pytest.approx(data.pair_rate[k], rel=5e-3)
    # masked: what the table lacks and what the fit's outlier test rejects, nothing else
    out = outlier_cells(want, data.stroke_athlete, data.stroke_pair, data.pair_athlete)
    assert (mask[0] == (np.isfinite(want) & data.mask & ~out)).all()
    np.testing.assert_allclose(obs[0][mask[0]], want[mask[0]], rtol=1e-6)
    assert losses["strokes_lost"][0] == 0
    assert losses["cells_masked"][0] == int((data.mask & ~mask[0]).sum())


def test_a_study_of_unconverged_replicates_says_its_ranks_are_not_calibration():
    """More than a tenth of the replicates with R-hat above 1.05: summary.md warns that the
    ranks measure the short chains; none or few: no warning."""
    from rowbayes.infer import load_model_spec
    from rowbayes.study._sbc_report import (
        _markdown,
        _summary,
        coverage_table,
        replicates_table,
        uniformity_table,
    )

    rng = np.random.default_rng(0)
    spec = load_model_spec("models/seed_hull_imu.toml")
    for unconverged, warned in ((0, False), (1, False), (5, True)):
        rows = []
        for rep in range(10):
            for q in ("alpha", "beta"):
                rank = int(rng.integers(0, 11))
                row = {"replicate": rep, "quantity": q, "athlete": "A01", "rank": rank}
                row |= {"n_ranks": 10, "pit": (rank + 0.5) / 11, "z": rng.normal()}
                row |= {f"covered_{lv}": bool(rng.random() < lv / 100) for lv in (50, 80, 90, 95)}
                row |= {"contraction": 0.5, "divergences": 0, "ess_min": 100.0}
                row["rhat_max"] = 1.2 if rep < unconverged else 1.004
                rows.append(row)
        ranks = pd.DataFrame(rows)
        reps = replicates_table(ranks)
        summary = _summary(uniformity_table(ranks), coverage_table(ranks), reps)
        assert summary["replicates_unconverged"] == unconverged
        text = _markdown(summary, spec, reps, False)
        assert ("WARNING: " in text) == warned, text


def test_ranks_are_taken_among_draws_thinned_to_the_ess():
    """Every t-th draw of each chain with t = ceil(chains · draws / ESS) (Talts et al. §5):
    2 chains × 50 draws at ESS 25 keep every 4th, 13 per chain; a given rank count is evenly
    spaced over all draws; without a finite ESS every draw is kept."""
    from rowbayes.study._sbc import _thinned

    x = np.arange(100.0).reshape(2, 50)
    kept = _thinned(x, ess=25.0)
    assert kept.tolist() == [*range(0, 50, 4), *range(50, 100, 4)]
    assert _thinned(x, ess=1000.0).shape == (100,)  # ESS above the draws: t = 1
    assert _thinned(x, ess=float("nan")).shape == (100,)
    assert _thinned(x, n_ranks=5).tolist() == [0.0, 25.0, 50.0, 74.0, 99.0]
