"""Side-by-side benchmarks: rowbayes against the seed's numpy code and a peer simulator.

Run as ``make bench`` (``.venv/bin/python benchmarks/run.py --out benchmarks/RESULTS.md``).
Each measure prints one line ending in ``ratio=<rowbayes/other>``; for speed measures a
ratio above 1 means rowbayes is faster. The same lines, with the machine they ran on, go to
the ``--out`` Markdown file (written atomically). See ``benchmarks/README.md``.

Adding a measure: write a function ``(cfg: Config) -> str`` that returns its result line,
and append ``Measure(name, function)`` to :data:`MEASURES`.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import functools
import inspect
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

# As `rowbayes fit` does (rowbayes.cli._configure_jax): 4 host devices, so the cohort fit's 4
# NUTS chains run in parallel on the cores instead of vectorized in one thread. Set before JAX
# creates its CPU backend; the single-stroke measures use one device either way.
_flags = os.environ.get("XLA_FLAGS", "")
if "xla_force_host_platform_device_count" not in _flags:
    os.environ["XLA_FLAGS"] = f"{_flags} --xla_force_host_platform_device_count=4".strip()

import jax  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "benchmarks"))

import seed_listing  # noqa: E402  (tests/seed_listing.py: the seed paper's numpy code)

SEED_DT = 1e-3  # [s] the seed's default RK4 step
SEED_T_END = 2.0  # [s] seed transient length timed (it is slow; one 2 s stroke is enough)
ROWBAYES_T_END = 20.0  # [s] rowbayes transient length timed
STEADY_REF_N = 1024  # steps per phase of the reference steady stroke (accuracy check)
STEADY_TARGET = 50_000.0  # [strokes/s] at 1024 athletes
SEED_TRANSIENT_STROKES = 10  # strokes from rest before the seed's stroke is steady


@dataclass(frozen=True)
class Config:
    min_time: float = 1.0  # [s] keep repeating a timed call until this much has elapsed
    min_repeats: int = 3


@dataclass(frozen=True)
class Timing:
    best: float  # [s]
    median: float  # [s]
    repeats: int


def time_call(fn: Callable[[], object], cfg: Config) -> Timing:
    """Time ``fn()`` (already warmed up) until ``cfg.min_time`` has elapsed."""
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < cfg.min_repeats or time.perf_counter() - start < cfg.min_time:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return Timing(best=min(times), median=statistics.median(times), repeats=len(times))


def first_call(fn: Callable[[], object]) -> float:
    """Wall time of the first call (JIT compilation included) [s]."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _fmt(x: float) -> str:
    """A rate or ratio with about three significant figures."""
    if x >= 100:
        return f"{x:,.0f}".replace(",", "")
    if x >= 10:
        return f"{x:.1f}"
    return f"{x:.3g}"


# ---- the seed's transient simulator (shared by the measures that compare with it) ----------


@functools.cache
def _seed_multibody_2s(cfg: Config) -> Timing:
    """Wall time of seed_listing.simulate_multibody(MultibodyParams(), t_end=2, dt=1e-3)."""
    p = seed_listing.MultibodyParams()

    def run():
        return seed_listing.simulate_multibody(p, t_end=SEED_T_END, dt=SEED_DT)

    run()  # warm caches (imports, allocator) so that the first repeat is not an outlier
    return time_call(run, cfg)


# ---- measures --------------------------------------------------------------------------


def measure_transient(cfg: Config) -> str:
    """Transient multibody simulation: simulated seconds per wall second at dt = 1 ms."""
    from rowbayes import sim as rs

    p = rs.preset("seed")

    def run():
        return rs.simulate(p, ROWBAYES_T_END, SEED_DT, model="multibody").v.block_until_ready()

    compile_s = first_call(run)
    ours = time_call(run, cfg)
    listing = _seed_multibody_2s(cfg)
    ours_rate = ROWBAYES_T_END / ours.best
    listing_rate = SEED_T_END / listing.best
    return (
        f"transient multibody dt=1ms: rowbayes {_fmt(ours_rate)} sim-s/s "
        f"({ROWBAYES_T_END:g} s simulated, first call incl. JIT {compile_s:.2f} s), "
        f"seed {_fmt(listing_rate)} sim-s/s ({SEED_T_END:g} s simulated), "
        f"ratio={_fmt(ours_rate / listing_rate)}"
    )


@functools.cache
def _steady_reference_error(n: int) -> float:
    """|v_mean(n) / v_mean(STEADY_REF_N) - 1| for the seed preset."""
    from rowbayes import sim as rs

    p = rs.preset("seed")
    ref = float(rs.steady_state(p, n_drive=STEADY_REF_N, n_recovery=STEADY_REF_N).v_mean)
    got = float(rs.steady_state(p, n_drive=n, n_recovery=n).v_mean)
    return abs(got / ref - 1.0)


def _measure_steady(cfg: Config, n: int, athletes: int) -> str:
    import jax.numpy as jnp

    from rowbayes import sim as rs

    p = rs.preset("seed")
    rng = np.random.default_rng(0)
    alpha = jnp.asarray(rng.uniform(1.0, 3.5, athletes))
    blend = jnp.asarray(rng.uniform(0.0, 1.0, athletes))

    def one(a, b):
        q = rs.replace(p, alpha=a, recovery_blend=b, recovery_shape="blend")
        return rs.steady_state(q, n_drive=n, n_recovery=n).v_mean

    batched = jax.jit(jax.vmap(one))

    def run():
        return batched(alpha, blend).block_until_ready()

    compile_s = first_call(run)
    ours = time_call(run, cfg)
    rel_err = _steady_reference_error(n)
    listing = _seed_multibody_2s(cfg)  # one simulated 2 s stroke at dt = 1 ms
    ours_rate = athletes / ours.best
    listing_rate = 1.0 / listing.best
    line = (
        f"steady-state strokes N={n}/phase, {athletes} athlete{'s' * (athletes != 1)}: "
        f"rowbayes {_fmt(ours_rate)} strokes/s (first call incl. JIT {compile_s:.2f} s; "
        f"seed-preset v_mean rel. err {rel_err:.1e} vs N={STEADY_REF_N}: "
        f"{'< 0.1%' if rel_err < 1e-3 else 'NOT < 0.1%'}), "
        f"seed {_fmt(listing_rate)} strokes/s (per simulated 2 s stroke at dt=1ms; a steady "
        f"stroke needs ~{SEED_TRANSIENT_STROKES} more from rest, not counted)"
    )
    if athletes >= 1024:
        met = "met" if ours_rate >= STEADY_TARGET else "NOT met"
        line += f"; target >= {STEADY_TARGET:.0f} strokes/s: {met}"
    return line + f", ratio={_fmt(ours_rate / listing_rate)}"


def measure_peer_eight(cfg: Config) -> str:
    """Accuracy side by side: rowbayes '8+' preset vs rowingphysics at the same power."""
    from rowbayes import sim as rs

    try:
        import peer_rowingphysics as peer
    except ImportError as exc:  # the peer is an optional extra: pip install -e '.[bench]'
        return f"8+ vs rowingphysics: skipped ({exc}; pip install -e '.[bench]'), ratio=nan"

    p = rs.preset("8+")
    rate = float(p.stroke_rate_spm)

    def run():
        return rs.steady_state(p).v.block_until_ready()

    first_call(run)
    ours_t = time_call(run, cfg)
    st = rs.steady_state(p)
    v = np.asarray(st.v)
    v_mean = float(st.v_mean)
    # Compare at the same power dissipated by hull drag (per rower): ours is E_drag / T; the
    # peer reports the handle power and eff = drag work / total work, so solve P · eff(P) = ours.
    drag_watts = float(st.E_drag[-1] / st.period) / 8.0
    watts = drag_watts
    for _ in range(4):  # fixed point; eff varies slowly with power
        res = peer.eight_at(rate, watts)
        watts = drag_watts / res["efficiency"]
    # The peer's cost of one simulated stroke: one energybalance call at the solved force.
    cr, rg = peer.make_eight(rate)

    def peer_stroke():
        return peer.rp.energybalance(
            res["force_handle_n"], cr, rg, res["v_mean"], peer.DT_S, 0, catchacceler=5.0
        )

    peer_stroke()
    peer_t = time_call(peer_stroke, cfg)
    return (
        f"8+ at {rate:g} spm, equal hull-drag power {drag_watts:.0f} W/rower (peer handle "
        f"power {res['power_w_per_rower']:.0f} W, eff {res['efficiency']:.3f}): "
        f"mean speed rowbayes {v_mean:.3f} m/s "
        f"(range {v.min():.2f}-{v.max():.2f}), rowingphysics {res['v_mean']:.3f} m/s "
        f"(range {res['v_min']:.2f}-{res['v_max']:.2f}, converged {res['converged']}); "
        f"wall per stroke rowbayes {ours_t.best * 1e3:.2f} ms (one periodic steady stroke), "
        f"rowingphysics {peer_t.best * 1e3:.2f} ms (one transient stroke; "
        f"{res['wall_s']:.1f} s to solve power + steady state); "
        f"ratio={v_mean / res['v_mean']:.3f} (mean speeds rowbayes/peer, accuracy not speed)"
    )


def measure_pipeline(cfg: Config) -> str:
    """Read -> features on one hour of 100 Hz hull IMU (seed mock-real noise), both pipelines.

    Both are timed the same way: best of at least 5 repeats (the seed's take seconds each,
    so the default 1 s minimum would give it 3 tries on a busy machine); rowbayes' first call
    in the process, which compiles the JAX features, is reported separately.
    """
    import tempfile

    import jax
    import pandas as pd
    import seed_listing

    from rowbayes import sim as rs
    from rowbayes.pipeline import analyze_file

    p = rs.preset("8+")
    seconds = 60.0 if cfg.min_time < 1.0 else 3600.0  # --quick: one minute
    imu = rs.corrupt_imu(
        jax.random.key(0), rs.synthetic_imu(rs.simulate(p, seconds, 0.01), p), rs.SEED_MOCK_REAL
    )
    n = int(np.asarray(imu["t"]).size)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "A01_hour.csv"
        pd.DataFrame({k: np.asarray(v) for k, v in imu.items()}).to_csv(path, index=False)
        first_s = first_call(lambda: analyze_file(path))  # JIT compilation of the features
        df, _ = analyze_file(path)
        reps = Config(cfg.min_time, max(cfg.min_repeats, 5)) if cfg.min_time >= 1.0 else cfg
        ours = time_call(lambda: analyze_file(path), reps).best
        out = seed_listing.process_imu_csv(str(path), fs=100.0)
        theirs = time_call(lambda: seed_listing.process_imu_csv(str(path), fs=100.0), reps).best
    return (
        f"pipeline read->features, {seconds / 3600:.3g} h at 100 Hz ({n} samples): rowbayes "
        f"{ours:.3f} s ({n / ours / 1e6:.2f} M samples/s, {len(df)} strokes; first call incl. "
        f"JIT {first_s:.2f} s), seed {theirs:.2f} s ({n / theirs / 1e6:.2f} M samples/s, "
        f"{out['stroke_idx'].size} catches); target one hour < 1 s and >= 10x: "
        f"{'met' if ours < 1.0 and theirs / ours >= 10 else 'NOT met'}, ratio={theirs / ours:.1f}"
    )


def measure_cohort_fit(cfg: Config) -> str:
    """The seed cohort (36 athletes, ~19 strokes each, mock-real noise): hierarchical NUTS
    (4 chains) vs the seed's least-squares SysID of one athlete (max_nfev=6). Also reports how
    often the 90% intervals cover the cohort's true parameters (features from the pipeline,
    so this measures the model's fit to real-pipeline data, not only the sampler)."""
    import pandas as pd
    import seed_listing

    from rowbayes.infer import fit_table, load_model_spec

    root = Path(__file__).resolve().parents[1]
    table = pd.read_csv(root / "data" / "seed_cohort_features.csv")
    truth = pd.read_csv(root / "data" / "seed_cohort_truth.csv").set_index("athlete_id")
    spec = load_model_spec(root / "models" / "seed_hull_imu.toml")
    from rowbayes.cli import FIT_DRAWS

    # `rowbayes fit`'s defaults: at 4 x 700 (+300 warmup) the gate passed for 1 of 3 PRNG seeds
    # (the blend's spread: bulk ESS 298-434), benchmarks/LOG.md
    quick = cfg.min_time < 1.0
    draws = warmup = 100 if quick else FIT_DRAWS
    prng_seeds = (0,) if quick else (0, 1, 2)  # the gate's verdict varies between runs: show it
    runs = []
    for s in prng_seeds:
        jax.clear_caches()  # each fit compiles afresh, as in a new process
        t0 = time.perf_counter()
        fit = fit_table(table, spec, chains=4, draws=draws, warmup=warmup, seed=s, progress=False)
        runs.append((time.perf_counter() - t0, fit))
    ours = statistics.median(t for t, _ in runs)
    gates = [f.gate for _, f in runs]
    fit = runs[0][1]
    ess_s = statistics.median(g.min_ess_bulk / t for (t, _), g in zip(runs, gates, strict=True))
    cover = _coverage_text(fit, truth)

    mp = seed_listing.run_all_multibody_params()
    out = seed_listing.simulate_multibody(mp, t_end=18.0, dt=4e-3)
    real = seed_listing._mock_real_imu(out["imu"], seed=7)
    t0 = time.perf_counter()
    seed_listing.seed_sysid(real, mp)
    theirs = time.perf_counter() - t0

    def each(values) -> str:
        return "/".join(values)

    return (
        f"seed cohort, 36 athletes x ~19 strokes: rowbayes NUTS 4 chains x {draws} draws "
        f"(+{warmup} warmup, chains parallel on {jax.local_device_count()} host devices), "
        f"PRNG seeds {each(map(str, prng_seeds))}: {each(f'{t:.1f}' for t, _ in runs)} s "
        f"incl. compile "
        f"(median {ours:.1f} s), gate passed {sum(g.passed for g in gates)}/{len(gates)} "
        f"(max R-hat {each(f'{g.max_rhat:.3f}' for g in gates)}, min bulk ESS "
        f"{each(f'{g.min_ess_bulk:.0f}' for g in gates)}, divergences "
        f"{each(str(g.n_divergent) for g in gates)}), median {ess_s:.2f} min-ESS/s, "
        f"90% intervals (PRNG seed {prng_seeds[0]}) cover the truth: {cover}; seed "
        f"least_squares SysID of ONE athlete (max_nfev=6, point estimate) {theirs:.1f} s; "
        f"target cohort <= one seed fit: {'met' if ours <= theirs else 'NOT met'}, "
        f"ratio={theirs / ours:.3f}"
    )


def _coverage_text(fit, truth) -> str:
    """Per parameter: covered/athletes of the 90 % intervals, the verdicts, and whether the
    count is inside the 99 % binomial range (measured) or above its lower end (flagged)."""
    from rowbayes.study import truth_coverage

    names = ("alpha", "beta", "recovery_blend", "thrust_scale", "drive_fraction")
    cover = truth_coverage(fit.summary, truth[[c for c in names if c in truth.columns]])
    return ", ".join(
        f"{r.parameter} {r.covered}/{r.athletes} ({r.verdicts}; "
        f"{'ok' if r.ok else 'OUTSIDE'} {r.expected_lo}-{r.expected_hi})"
        for r in cover.itertuples()
    )


def measure_misspecified_fit(cfg: Config) -> str:
    """The shipped misspecified cohort (tests/data/misspecified_cohort: 24 athletes from an
    independent generator with sensor position, mount, drag, force curve, drive fraction and
    mass varying per athlete): the seed hull-IMU config's fit time, gate and per-parameter
    coverage, beside the seed cohort's line."""
    import pandas as pd

    from rowbayes.infer import fit_table, load_model_spec

    root = Path(__file__).resolve().parents[1]
    cohort = root / "tests" / "data" / "misspecified_cohort"
    table = pd.read_csv(cohort / "features.csv", dtype={"athlete_id": str})
    truth = pd.read_csv(cohort / "truth.csv", dtype={"athlete_id": str}).set_index("athlete_id")
    spec = load_model_spec(root / "models" / "seed_hull_imu.toml")
    quick = cfg.min_time < 1.0
    draws, warmup = (100, 100) if quick else (700, 300)
    jax.clear_caches()
    t0 = time.perf_counter()
    fit = fit_table(table, spec, chains=4, draws=draws, warmup=warmup, seed=0, progress=False)
    took = time.perf_counter() - t0
    g = fit.gate
    return (
        f"misspecified cohort, {fit.data.n_athletes} athletes x ~"
        f"{fit.data.n_strokes // fit.data.n_athletes} strokes (independent generator): "
        f"rowbayes NUTS 4 chains x {draws} draws (+{warmup} warmup) {took:.1f} s incl. compile, "
        f"gate {'passed' if g.passed else 'FAILED'} (max R-hat {g.max_rhat:.3f}, min bulk ESS "
        f"{g.min_ess_bulk:.0f}, divergences {g.n_divergent}); 90% intervals cover the truth: "
        f"{_coverage_text(fit, truth)}"
    )


def measure_boat_fits(cfg: Config) -> str:
    """Real boats end to end (issue 23): for the 8+ and the 1x, 12 athletes of the simulator's
    own (rowbayes.study.draw_cohort) through field-corrupted hull IMU and the pipeline
    (~30 strokes each), fitted with the shipped hull-IMU config: time, gate and coverage."""
    from rowbayes.cli import FIT_DRAWS
    from rowbayes.infer import fit_table, load_model_spec
    from rowbayes.study import draw_cohort, simulated_cohort

    quick = cfg.min_time < 1.0
    # `rowbayes fit`'s defaults: what a user's fit gets (at 4 x 500 the 8+'s thrust-scale spread
    # had bulk ESS 360, under the gate's 400)
    draws = warmup = 100 if quick else FIT_DRAWS
    out = []
    for preset, config in (("8+", "eight_hull_imu"), ("1x", "single_hull_imu")):
        truth = draw_cohort(preset, 12, seed=3)
        table = simulated_cohort(preset, truth, seconds=50.0, seed=100)
        spec = load_model_spec(REPO / "models" / f"{config}.toml")
        jax.clear_caches()
        t0 = time.perf_counter()
        fit = fit_table(table, spec, chains=4, draws=draws, warmup=warmup, seed=0, progress=False)
        took = time.perf_counter() - t0
        g = fit.gate
        out.append(
            f"{preset} cohort ({config}), {fit.data.n_athletes} athletes x ~"
            f"{fit.data.n_strokes // fit.data.n_athletes} strokes (simulate -> IMU -> analyze): "
            f"NUTS 4 chains x {draws} draws (+{warmup} warmup) {took:.1f} s incl. compile, gate "
            f"{'passed' if g.passed else 'FAILED'} (max R-hat {g.max_rhat:.3f}, min bulk ESS "
            f"{g.min_ess_bulk:.0f}, divergences {g.n_divergent}); 90% intervals cover the "
            f"truth: {_coverage_text(fit, truth)}"
        )
    return "\n".join(out)


RANK_ATHLETES = 36
RANK_CHAINS, RANK_DRAWS = 4, 1000  # 4,000 posterior draws
RANK_TARGET_S = 5.0  # [s] wall time including compilation


def _rank_posterior(n: int, chains: int, draws: int):
    """A posterior tree of the seed hull-IMU model's layout with ``n`` athletes: draws from
    the config's priors (alpha and beta as a hull-IMU fit leaves them, the prior's), the
    recovery blend, thrust scale and drive fraction narrow about per-athlete values."""
    import pandas as pd
    import xarray as xr

    from rowbayes.infer import load_model_spec
    from rowbayes.infer._posterior import to_datatree_from_samples

    spec = load_model_spec(REPO / "models" / "seed_hull_imu.toml")
    rng = np.random.default_rng(0)
    shape = (chains, draws, n)

    def around(centre, sd):
        return centre + sd * rng.standard_normal(shape)

    samples = {
        "alpha": np.exp(around(0.8, 0.7)),
        "beta": np.exp(around(-1.9, 0.8)),
        "recovery_blend": around(rng.uniform(0.0, 1.0, n), 0.1),
        "thrust_scale": np.exp(around(rng.normal(0.0, 0.1, n), 0.04)),
        "drive_fraction": around(rng.uniform(0.42, 0.5, n), 0.01),
    }
    ids = [f"A{i:02d}" for i in range(n)]
    tree = to_datatree_from_samples(
        samples,
        athlete_ids=ids,
        feature_names=list(spec.features),
        obs=np.ones((n, len(spec.features))),
        stroke_athlete=np.arange(n),
        method="nuts",
        config=spec.as_dict(),
        model_name=spec.name,
        dims={k: ["athlete"] for k in samples},
    )
    rows = [
        (p, a, "prior" if p in ("alpha", "beta") else "identified") for p in samples for a in ids
    ]
    v = pd.DataFrame(rows, columns=["parameter", "athlete", "verdict"])
    tree["identifiability"] = xr.Dataset.from_dataframe(v.set_index(["parameter", "athlete"]))
    return tree


def _seed_dri_sort(cfg: Config, top: int | None = None):
    """The seed's way of choosing: the point DRI of the seed cohort's strokes, averaged per
    athlete and sorted (its ``top`` first). Returns (strokes, athletes, Timing)."""
    import pandas as pd

    from rowbayes.features import DRI_WEIGHTS, disturbance_index

    table = pd.read_csv(REPO / "data" / "seed_cohort_features.csv")
    cols = {c: table[c].to_numpy(float) for c in DRI_WEIGHTS}
    ids = table["athlete_id"].astype(str).to_numpy()

    def seed_way():
        dri = pd.Series(disturbance_index(cols)).groupby(ids).mean()
        return dri.sort_values().index[:top]

    seed_way()
    return len(table), len(set(ids)), time_call(seed_way, cfg)


def measure_rank(cfg: Config) -> str:
    """``rank_table`` (seconds lost per 2000 m by the simulator for every draw, rank
    probabilities with ESS-based MCSEs, pairwise probabilities) for 36 athletes x 4,000
    draws, wall time including compilation, beside the seed's way: the point DRI of the seed
    cohort's strokes, averaged per athlete and sorted."""

    from rowbayes.decide import rank_table

    tree = _rank_posterior(RANK_ATHLETES, RANK_CHAINS, RANK_DRAWS)
    jax.clear_caches()  # compiled afresh, as in a new process without the compile cache
    t0 = time.perf_counter()
    result = rank_table(tree)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    rank_table(tree)
    warm = time.perf_counter() - t0

    strokes, _, theirs = _seed_dri_sort(cfg)
    met = "met" if first < RANK_TARGET_S else "NOT met"
    return (
        f"rank {RANK_ATHLETES} athletes x {RANK_CHAINS * RANK_DRAWS} draws (seconds lost by "
        f"the simulator, {2 * RANK_ATHLETES * RANK_CHAINS * RANK_DRAWS} steady strokes, rank "
        f"probabilities + pairwise with ESS-based MCSEs): rowbayes {first:.2f} s incl. "
        f"compile ({warm:.2f} s warm; rankability {result.ranking.rankability:.2f}); seed point "
        f"DRI sort of {strokes} strokes {1e3 * theirs.best:.2f} ms (no uncertainty); "
        f"target < {RANK_TARGET_S:g} s incl. compile: {met}, ratio={theirs.best / first:.2g}"
    )


LINEUP_ATHLETES, LINEUP_BOAT = 12, "8+"  # 495 crews of 8 from 12
LINEUP_TARGET_S = 30.0  # [s] wall time including compilation


def measure_lineup(cfg: Config) -> str:
    """``lineup_table`` for every crew of 8 from 12 athletes with seat orders, over 4,000
    posterior draws (crews scored on 1,000 thinned draws, the kept crews' orders and times on
    all), wall time including compilation; the swap search on the same case and its gap to
    the exhaustive optimum; beside the seed's way: the 8 best point DRIs, in any order."""

    from rowbayes.decide import lineup_table

    tree = _rank_posterior(LINEUP_ATHLETES, RANK_CHAINS, RANK_DRAWS)
    jax.clear_caches()
    t0 = time.perf_counter()
    full = lineup_table(tree, LINEUP_BOAT)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    search = lineup_table(tree, LINEUP_BOAT, max_crews=1)
    t_search = time.perf_counter() - t0
    best = full.table.iloc[0]
    found = search.table.iloc[0]
    seats = [c for c in full.table.columns if c.startswith("seat_")]
    same = set(best[seats]) == set(found[seats])
    gap = found.expected_time_s - best.expected_time_s

    _, athletes, theirs = _seed_dri_sort(cfg, top=8)
    met = "met" if first < LINEUP_TARGET_S else "NOT met"
    return (
        f"lineup {LINEUP_BOAT} from {LINEUP_ATHLETES} athletes x {RANK_CHAINS * RANK_DRAWS} "
        f"draws ({full.crews} crews on {full.screen_draws} draws, seat orders and exact times "
        f"of {full.times.shape[-1]} on all): rowbayes {first:.2f} s incl. compile; swap search "
        f"{t_search:.2f} s warm, {search.screened} crews scored, best crew "
        f"{'= exhaustive' if same else '!= exhaustive'} (gap {gap:+.3f} s); seed point DRI "
        f"top 8 of {athletes} {1e3 * theirs.best:.2f} ms (no seats, no uncertainty); "
        f"target < {LINEUP_TARGET_S:g} s incl. compile: {met}, ratio={theirs.best / first:.2g}"
    )


SEATRACE_BOAT = "4-"  # the example's crews: four sweep seats (no 4+ class: no coxswain)


def measure_seatrace(cfg: Config) -> str:
    """``rowbayes seatrace`` on the shipped example (16 athletes, 12 pieces of four 4-seat
    sweep boats, per side): the additive model (NUTS, 4 chains x 1000 draws + 1000 warmup),
    the joint model with a 16-athlete IMU posterior (synthetic, 4 x 1000 draws in the seed
    hull-IMU fit's layout, α and β at their prior: what hull IMU leaves them) from the crew
    simulation to the closed-form fit, and the planner's next piece, each wall time incl.
    compile; beside them the coaches' two-swaps matrix method (point answer)."""
    import pandas as pd

    from rowbayes.decide import effect_prior, fit_seatrace, matrix_method, plan_seatrace
    from rowbayes.io import read_pieces

    samples = REPO / "data"
    sides_table = pd.read_csv(samples / "seatrace_example_sides.csv", dtype=str)
    sides = dict(zip(sides_table.athlete_id, sides_table.side, strict=True))
    pieces = read_pieces(samples / "seatrace_example.csv", squad=sides)
    truth = pd.read_csv(samples / "seatrace_example_truth.csv", dtype={"athlete_id": str})
    tree = _rank_posterior(len(pieces.athletes), RANK_CHAINS, RANK_DRAWS)
    post = tree["posterior"].to_dataset().assign_coords(athlete=list(pieces.athletes))
    tree["posterior"] = post
    tree["identifiability"] = (
        tree["identifiability"].to_dataset().assign_coords(athlete=list(pieces.athletes))
    )
    jax.clear_caches()
    t0 = time.perf_counter()
    additive = fit_seatrace(pieces)
    t_add = time.perf_counter() - t0
    t0 = time.perf_counter()
    prior = effect_prior(tree, pieces.athletes, boat=SEATRACE_BOAT)
    joint = fit_seatrace(pieces, prior=prior)
    t_joint = time.perf_counter() - t0
    t0 = time.perf_counter()
    plan_seatrace(additive, pieces, sides, top_k=2, pieces_ahead=1)
    t_plan = time.perf_counter() - t0
    classic = time_call(lambda: matrix_method(pieces), cfg)
    e = additive.effect_s.reshape(-1, len(additive.athletes))
    lo, hi = np.quantile(e, [0.05, 0.95], axis=0)
    true_s = truth.set_index("athlete_id").effect_s.loc[list(additive.athletes)].to_numpy()
    covered = int(np.sum((lo <= true_s) & (true_s <= hi)))
    alone = fit_seatrace(None, prior=prior)
    sd = {k: f.effect_s.reshape(-1, len(f.athletes)).std(0).mean() for k, f in
          (("additive", additive), ("joint", joint), ("imu", alone))}  # fmt: skip
    exact = joint.athlete.shape[0] * joint.athlete.shape[1]
    gate = "passed" if not additive.problems else "FAILED (" + "; ".join(additive.problems) + ")"
    return (
        f"seatrace 16 athletes, 12-piece matrix in {SEATRACE_BOAT} (48 boat-pieces): additive "
        f"NUTS 4 chains x 1000 draws (+1000 warmup) {t_add:.1f} s incl. compile, gate {gate}, "
        f"90% intervals cover the truth {covered}/16, mean effect sd {sd['additive']:.2f} s; "
        f"joint with a 16-athlete IMU posterior (4000 draws; crew simulation + closed form, "
        f"{exact} exact draws) {t_joint:.1f} s incl. compile, mean effect sd {sd['joint']:.2f} s "
        f"(the IMU posterior alone {sd['imu']:.2f} s); planner next piece (one swap, "
        f"P(correct top 2)) {t_plan:.2f} s incl. compile; coaches' two-swaps matrix method "
        f"{1e3 * classic.best:.2f} ms (point answer, no uncertainty), "
        f"ratio={classic.best / t_add:.2g} (matrix/additive)"
    )


SBC_REPLICATES = 200
SBC_PARALLEL_REPLICATES = 16  # processes / Dask: two chunks, one per worker
SBC_TARGET_S = 600.0  # [s] the in-process study of 200 replicates, compile included


def measure_design_sbc(cfg: Config) -> str:
    """`rowbayes design sbc` of the seed hull-IMU config on 12 athletes x 10 strokes of the
    misspecified cohort (`design sbc`'s defaults: 2 chains, 400 warmup + 300 draws, chunks of
    8): wall time per replicate in-process (200 replicates), in 2 spawned processes and on a
    2-worker Dask LocalCluster (16 replicates each: one chunk per worker, each compiling its
    own sampler)."""
    import pandas as pd

    from rowbayes.infer import load_model_spec
    from rowbayes.study import StudyFolder, sbc_study

    root = Path(__file__).resolve().parents[1]
    table = pd.read_csv(
        root / "tests" / "data" / "misspecified_cohort" / "features.csv", dtype={"athlete_id": str}
    )
    spec = load_model_spec(root / "models" / "seed_hull_imu.toml")
    quick = cfg.min_time < 1.0
    total = 24 if quick else SBC_REPLICATES
    defaults = inspect.signature(sbc_study).parameters  # the study's own defaults, not a copy
    options = dict(seed=0, athletes=12, strokes=10, chunk=8)
    options |= {k: defaults[k].default for k in ("chains", "draws", "warmup")}

    def run(folder, replicates, backend):
        t0 = time.perf_counter()
        study = StudyFolder(folder, "sbc", {**options, "replicates": replicates})
        sbc_study(
            spec, table, study, progress=False, replicates=replicates, backend=backend,
            workers=2, **options,
        )  # fmt: skip
        return time.perf_counter() - t0

    jax.clear_caches()
    with tempfile.TemporaryDirectory() as tmp:
        first = run(Path(tmp) / "first", 8, "vmap")  # compile + one chunk
        rest = run(Path(tmp) / "all", total, "vmap")  # the compiled program reused
        # a fast study of unconverged replicates is no calibration: say how many there are
        summary = json.loads((Path(tmp) / "all" / "summary.json").read_text())
        n = SBC_PARALLEL_REPLICATES
        procs = run(Path(tmp) / "procs", n, "processes")
        dask = run(Path(tmp) / "dask", n, "dask")
    steady = rest / total
    whole = first + rest - 8 * steady  # one study of `total`, compile included
    met = "met" if whole < SBC_TARGET_S else "NOT met"
    return (
        f"design sbc, 12 athletes x 10 strokes, {options['chains']} chains x "
        f"{options['draws']} draws (+{options['warmup']} warmup), chunks of 8: "
        f"in-process {total} replicates {whole:.0f} s incl. compile ({first - 8 * steady:.0f} s "
        f"compile), {steady:.2f} s/replicate compiled, R-hat > 1.05 in "
        f"{summary['replicates_unconverged']}/{total}; processes (2) {n} replicates {procs:.0f} s "
        f"= {procs / n:.2f} s/replicate incl. start and compile; Dask LocalCluster (2) {n} "
        f"replicates {dask:.0f} s = {dask / n:.2f} s/replicate incl. start and compile; "
        f"target {total} in-process < {SBC_TARGET_S:.0f} s: {met}, "
        f"ratio={(procs / n) / steady:.3f} (processes/in-process per replicate), "
        f"{(dask / n) / steady:.3f} (Dask/in-process)"
    )


@dataclass(frozen=True)
class Measure:
    name: str
    run: Callable[[Config], str]


MEASURES: list[Measure] = [
    Measure("transient", measure_transient),
    *(
        Measure(f"steady_n{n}_a{a}", functools.partial(_measure_steady, n=n, athletes=a))
        for n in (16, 32)
        for a in (1, 36, 1024)
    ),
    Measure("peer_8plus", measure_peer_eight),
    Measure("pipeline", measure_pipeline),
    Measure("cohort_fit", measure_cohort_fit),
    Measure("misspecified_fit", measure_misspecified_fit),
    Measure("boat_fits", measure_boat_fits),
    Measure("rank", measure_rank),
    Measure("lineup", measure_lineup),
    Measure("seatrace", measure_seatrace),
    Measure("design_sbc", measure_design_sbc),
]


def select(only: str | None) -> list[Measure]:
    """Measures named in ``only`` (comma-separated), or whose name starts with one of its
    names (e.g. ``steady``), in the table's order."""
    if only is None:
        return list(MEASURES)
    picked = set()
    for name in (n.strip() for n in only.split(",")):
        if not name:
            raise SystemExit(f"error: --only {only!r} names an empty measure")
        hits = [m for m in MEASURES if m.name == name] or [
            m for m in MEASURES if m.name.startswith(name)
        ]
        if not hits:
            names = ", ".join(m.name for m in MEASURES)
            raise SystemExit(f"error: no measure named {name!r}; choose from: {names}")
        picked.update(m.name for m in hits)
    return [m for m in MEASURES if m.name in picked]


# ---- output ----------------------------------------------------------------------------


def machine_info() -> list[str]:
    import scipy

    dev = jax.devices()[0]
    return [
        f"date: {_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M:%S UTC')}",
        f"machine: {platform.platform()}, {platform.machine()}, "
        f"{os.cpu_count()} CPUs, {platform.processor() or 'processor n/a'}",
        f"python {platform.python_version()}, jax {jax.__version__} "
        f"({dev.platform}: {dev.device_kind}), numpy {np.__version__}, scipy {scipy.__version__}",
        f"jax_enable_x64: {jax.config.jax_enable_x64}, host devices: {jax.local_device_count()}",
    ]


def write_markdown(path: Path, info: list[str], lines: list[str], cfg: Config, left_out=()) -> None:
    text = "\n".join(
        [
            "# rowbayes benchmarks",
            "",
            "Written by `benchmarks/run.py` (see `benchmarks/README.md`); do not edit by hand.",
            "",
            *(f"- {x}" for x in info),
            f"- timing: best of repeats until >= {cfg.min_time:g} s elapsed "
            f"(at least {cfg.min_repeats}), JIT compilation reported separately",
            *([f"- not run this time (`--only`): {', '.join(left_out)}"] if left_out else []),
            "",
            "```",
            *lines,
            "```",
            "",
        ]
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def main(argv: list[str] | None = None) -> int:
    jax.config.update("jax_enable_x64", True)  # before any JAX computation

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="Markdown file for the results (e.g. RESULTS.md)")
    ap.add_argument(
        "--only",
        help="run these measures (comma-separated; a name runs those that start with it)",
    )
    ap.add_argument("--quick", action="store_true", help="short repeats (smoke test)")
    ap.add_argument("--list", action="store_true", help="list the measures and exit")
    args = ap.parse_args(argv)

    if args.list:
        for m in MEASURES:
            print(m.name)
        return 0
    cfg = Config(min_time=0.05, min_repeats=1) if args.quick else Config()
    chosen = select(args.only)
    info = machine_info()
    for x in info:
        print(f"# {x}")
    lines = []
    for m in chosen:
        line = m.run(cfg)
        print(line, flush=True)
        lines.append(line)
    if args.out is not None:
        left_out = [m.name for m in MEASURES if m not in chosen]
        write_markdown(args.out, info, lines, cfg, left_out)
        print(f"# wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
