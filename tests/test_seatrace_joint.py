"""Seat racing with the IMU posterior (issue 20's joint model): the IMU posterior's effects as
the prior of the athlete effects, updated by the pieces.

The squad's IMU posterior is a synthetic DataTree (test_lineup's, Gaussian about each
athlete's value with a posterior-sized error in its mean); the piece times come from the exact
crew simulation of the true parameters (``rowbayes.sim.crew_stroke`` with the boat's seat
factors and the real seat order), not from the model's sum of athlete effects."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from test_lineup import _tree
from test_seatrace import swap_design

from rowbayes.cli import main
from rowbayes.decide import (
    crew_linearity,
    effect_prior,
    effect_seconds,
    fit_seatrace,
    seatrace_table,
)
from rowbayes.infer import load_model_spec, params_at, save_datatree
from rowbayes.io import read_pieces
from rowbayes.sim import boat_params, crew_stroke, seat_factors

MODEL = "models/seed_hull_imu.toml"
BOAT, SEATS, RATE = "4x", 4, 30.0
GRID = {"n_drive": 16, "n_recovery": 16}
N = 8
IDS = [f"A{i:02d}" for i in range(N)]
#: The synthetic IMU posterior's sd per parameter (natural scale; α, β on the log scale).
SPREAD = {"thrust_scale": 0.01, "recovery_blend": 0.05, "drive_fraction": 0.005}
FIT = {"chains": 2, "draws": 500, "warmup": 500}


def _truth(rng) -> dict[str, np.ndarray]:
    return {
        "alpha": 2.2 * np.exp(0.3 * rng.standard_normal(N)),
        "beta": np.full(N, 0.15),
        "recovery_blend": np.linspace(0.2, 0.8, N)[rng.permutation(N)],
        "thrust_scale": 1.0 + 0.03 * rng.standard_normal(N),
        "drive_fraction": 0.46 + 0.01 * rng.standard_normal(N),
    }


@functools.lru_cache(maxsize=2)
def _crew_program(seated: bool):
    """log mean speed of crews [crew] (athlete indices [crew, seat], bow first) of a squad's
    values (name -> [athlete]) by rowbayes.sim.crew_stroke, each seat's Params built as the
    fit builds them and scaled to the boat; ``seated``: with the boat's seat factors."""
    spec = load_model_spec(MODEL)
    factors = jnp.asarray(seat_factors(BOAT)) if seated else None

    def one(values, idx):
        vals = {k: v[idx] for k, v in values.items()}
        seats = jax.vmap(lambda v: boat_params(params_at(v, RATE, spec), BOAT))(vals)
        return jnp.log(crew_stroke(seats, factors, **GRID).v_mean)

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def _crew_log_speed(values: dict, crews, seated: bool = False) -> np.ndarray:
    values = {k: jnp.asarray(v, dtype=float) for k, v in values.items()}
    return np.asarray(_crew_program(seated)(values, jnp.asarray(crews)))


def _effects_of(values: dict) -> np.ndarray:
    """a_i = N log(V_i / V̄) of one draw's parameters (name -> [athlete]): athlete i with
    N − 1 average athletes (the mean of log α, log β, logit drive fraction, log thrust and the
    blend over the squad), written here from the config's transforms."""
    logit = lambda p: np.log(p / (1 - p))  # noqa: E731
    scale = {"alpha": (np.log, np.exp), "beta": (np.log, np.exp),
             "thrust_scale": (np.log, np.exp), "recovery_blend": (lambda x: x, lambda x: x),
             "drive_fraction": (logit, lambda u: 1 / (1 + np.exp(-u)))}  # fmt: skip
    avg = {k: scale[k][1](np.mean(scale[k][0](v))) for k, v in values.items()}
    squad = {k: np.append(v, avg[k]) for k, v in values.items()}  # the average is index N
    crews = [[N] * (SEATS - 1) + [i] for i in range(N)] + [[N] * SEATS]
    log_v = _crew_log_speed(squad, crews)
    return SEATS * (log_v[:N] - log_v[N])


@pytest.fixture(scope="module")
def squad():
    """(truth, IMU posterior tree, pieces, true effects [s per 2000 m])."""
    rng = np.random.default_rng(11)
    truth = _truth(rng)
    sd = {"alpha": 0.4, "beta": 0.3, **SPREAD}
    log = ("alpha", "beta")
    centres = {  # the posterior's mean misses the truth by a draw of its own sd
        k: v * np.exp(sd[k] * rng.standard_normal(N)) if k in log
        else v + sd[k] * rng.standard_normal(N)
        for k, v in truth.items()
    }  # fmt: skip
    tree = _tree(n=N, chains=2, draws=500, seed=3, centres=centres, spread=SPREAD)
    design = swap_design(rng, N, SEATS, 6)  # 12 pieces, two boats each
    rows = []
    for p, boats in enumerate(design):
        condition = rng.normal(0.0, 0.02)
        log_v = _crew_log_speed(truth, boats, seated=True)
        for b, crew in enumerate(boats):
            v = np.exp(log_v[b] + condition + rng.normal(0.0, 0.002))
            row = {"piece": f"p{p + 1}", "boat": f"B{b + 1}", "distance_m": 1000.0}
            row["time_s"] = 1000.0 / v
            row |= {f"seat_{k + 1}": IDS[i] for k, i in enumerate(crew)}
            rows.append(row)
    table = pd.DataFrame(rows)
    time_2k = 2000.0 / (table.distance_m / table.time_s).mean()
    true_s = pd.Series(effect_seconds(_effects_of(truth), time_2k, SEATS), IDS)
    return truth, tree, table, true_s


def _pieces(tmp_path, table):
    path = tmp_path / "pieces.csv"
    table.to_csv(path, index=False)
    return read_pieces(path)


def test_without_pieces_the_joint_posterior_is_the_imu_posteriors_effects(squad):
    """No pieces: the joint posterior is its prior, whose effects must be the IMU posterior's
    own, draw by draw through the crew simulation (written here with sim.crew_stroke). The
    Gaussian's draws are fresh: the means agree within 4 Monte Carlo standard errors and the
    sds within 4 standard errors of an sd (1/√(2n) relative)."""
    _, tree, _, _ = squad
    prior = effect_prior(tree, IDS, boat=BOAT, rate_spm=RATE)
    fit = fit_seatrace(None, prior=prior, chains=2, draws=2000)
    joint = fit.athlete.reshape(-1, N)
    post = tree["posterior"].to_dataset()
    picks = np.random.default_rng(0).choice(post.sizes["chain"] * post.sizes["draw"], 300)
    flat = {
        k: np.asarray(post[k].values).reshape(-1, N)[picks] for k in _truth(np.random.default_rng())
    }
    exact = np.stack([_effects_of({k: v[d] for k, v in flat.items()}) for d in range(300)])
    se = np.sqrt(exact.var(0) / len(exact) + joint.var(0) / len(joint))
    assert np.all(np.abs(joint.mean(0) - exact.mean(0)) < 4 * se)
    ratio = joint.std(0) / exact.std(0)
    assert np.all(np.abs(ratio - 1) < 4 / np.sqrt(2 * len(exact)))
    assert fit.model == "joint" and prior.measured == tuple(IDS)


def test_crews_add_to_within_two_percent_of_their_spread(squad):
    """The model's crew term is the mean of its athletes' effects: on the squad's posterior
    draws the exact crew simulation is that sum to within 2 % of how much crews differ."""
    _, tree, table, _ = squad
    crews = table[[f"seat_{k + 1}" for k in range(SEATS)]].to_numpy().tolist()
    err, spread = crew_linearity(tree, crews, boat=BOAT, rate_spm=RATE, draws=50)
    assert err < 0.02 * spread


def test_imu_evidence_and_pieces_each_only_narrow_the_effects(squad, tmp_path):
    """Adding the IMU posterior to the pieces never widens an athlete's effect (against the
    same model with the config's prior instead), nor do the pieces widen the IMU posterior's;
    each within 3 standard errors of an sd estimate (ESS ≥ 200: 15 %). The joint intervals
    cover the true effects at a rate inside the 99 % binomial range of 90 %."""
    from rowbayes.study import binomial_range

    _, tree, table, true_s = squad
    pieces = _pieces(tmp_path, table)
    with_imu = effect_prior(tree, pieces.athletes, boat=BOAT, rate_spm=RATE)
    without = effect_prior(tree, pieces.athletes, boat=BOAT, rate_spm=RATE, imu=False)
    fits = {}
    for name, prior in (("joint", with_imu), ("pieces", without)):
        fits[name] = fit_seatrace(pieces, prior=prior, **FIT)
        f = fits[name]
        assert f.ess_min >= 200, (name, f.ess_min)  # the sd tolerance below assumes it
    sd = {k: f.effect_s.reshape(-1, N).std(0) for k, f in fits.items()}
    alone = fit_seatrace(None, prior=with_imu, chains=1, draws=4000).effect_s.reshape(-1, N)
    tol = 1 + 3 / np.sqrt(2 * 200)
    assert np.all(sd["joint"] <= tol * sd["pieces"])
    assert np.all(sd["joint"] <= tol * alone.std(0))
    e = fits["joint"].effect_s.reshape(-1, N)
    lo, hi = np.quantile(e, [0.05, 0.95], axis=0)
    truth = true_s.loc[list(pieces.athletes)].to_numpy()
    covered = int(np.sum((lo <= truth) & (truth <= hi)))
    low, _ = binomial_range(N, 0.9, 0.99)
    assert covered >= low, (covered, low)


def test_the_command_fits_the_joint_model_and_says_what_the_imu_lacks(squad, tmp_path, capsys):
    _, tree, table, _ = squad
    # one athlete without IMU data: the posterior holds seven
    post = tree["posterior"].to_dataset().isel(athlete=slice(0, N - 1))
    tree = tree.copy()
    tree["posterior"] = post
    save_datatree(tree, tmp_path / "imu.nc")
    table.to_csv(tmp_path / "pieces.csv", index=False)
    out = tmp_path / "out"
    argv = ["seatrace", str(tmp_path / "pieces.csv"), "--posterior", str(tmp_path / "imu.nc")]
    argv += ["--rate", str(RATE), "--chains", "2", "--draws", "300", "--warmup", "300"]
    plan = ["--plan", "1", "--plan-replicates", "500"]
    assert main([*argv, *plan, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("joint model")
    assert (out / "plan.csv").is_file()  # the planner plans from the joint posterior
    assert f"no IMU data for 1 of {N} athletes ({IDS[-1]})" in text
    effects = pd.read_csv(out / "effects.csv")
    assert effects.set_index("athlete_id").imu_data.to_dict() == {a: a != IDS[-1] for a in IDS}
    assert (effects.imu_effect_sd_s > 0).all()
    # the pieces measured the athlete the IMU did not see: its interval narrows
    last = effects.set_index("athlete_id").loc[IDS[-1]]
    assert last.effect_sd_s < last.imu_effect_sd_s
    # a boat class whose seats are not the crews' is a one-line error, exit 2, no output
    bad = tmp_path / "bad"
    assert main([*argv, "--boat", "2x", "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--boat 2x" in err
    assert not bad.exists()
    assert main(["seatrace", str(tmp_path / "pieces.csv"), "--boat", "4x", "--out", str(bad)]) == 2
    assert "--posterior" in capsys.readouterr().err


def test_seatrace_table_with_the_imu_prior_ranks_and_compares(squad, tmp_path):
    _, tree, table, _ = squad
    pieces = _pieces(tmp_path, table)
    prior = effect_prior(tree, pieces.athletes, boat=BOAT, rate_spm=RATE)
    result = seatrace_table(pieces, top_k=2, prior=prior, **FIT)
    assert result.fit.model == "joint"
    assert set(result.ranks.athlete_id) == set(IDS)
    assert {"imu_effect_mean_s", "imu_effect_sd_s", "imu_data"} <= set(result.effects)
    # the pieces-only additive model beside it, and a NOTE exactly when the joint is wider
    e = result.effects
    assert (e.additive_effect_sd_s > 0).all()
    wider = e.effect_sd_s.mean() > e.additive_effect_sd_s.mean()
    assert any("wider than the pieces-only" in n for n in result.notes) == wider
    assert len(result.classic) == N


def test_the_closed_form_is_the_numpyro_models_posterior(squad, tmp_path):
    """fit_joint's exact draws against NUTS on seatrace_model itself (with the IMU effects
    as its prior), on times with more noise, where NUTS mixes: the athletes' effects and σ
    agree in mean within 4 Monte Carlo standard errors and in sd within 20 % (4 standard
    errors of an sd at the smallest ESS, ≥ 200)."""
    import functools

    from numpyro.diagnostics import effective_sample_size
    from numpyro.infer import MCMC, NUTS

    from rowbayes.decide import seatrace_data, seatrace_model

    _, tree, table, _ = squad
    noisy = table.assign(
        time_s=table.time_s * np.exp(np.random.default_rng(5).normal(0, 0.01, len(table)))
    )
    pieces = _pieces(tmp_path, noisy)
    prior = effect_prior(tree, pieces.athletes, boat=BOAT, rate_spm=RATE)
    exact = fit_seatrace(pieces, prior=prior, chains=1, draws=8000)
    data, sizes = seatrace_data(pieces)
    data.update(a_mean=prior.mean, a_chol=prior.chol)
    kernel = NUTS(functools.partial(seatrace_model, sizes=sizes), dense_mass=True)
    mcmc = MCMC(kernel, num_warmup=800, num_samples=1000, num_chains=2,
                chain_method="sequential", progress_bar=False)  # fmt: skip
    mcmc.run(jax.random.PRNGKey(1), data, obs=np.log(pieces.speed))
    s = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    for name, ref, got in (("athlete", s["athlete"], exact.athlete),
                           ("sigma", s["sigma"][..., None], exact.sigma[..., None])):  # fmt: skip
        ess = effective_sample_size(ref)
        assert ess.min() >= 200, (name, ess.min())
        ref, got = ref.reshape(-1, ref.shape[-1]), got.reshape(-1, got.shape[-1])
        mcse = np.sqrt(ref.var(0) / ess + got.var(0) / len(got))
        assert np.all(np.abs(ref.mean(0) - got.mean(0)) < 4 * mcse), name
        assert np.all(np.abs(got.std(0) / ref.std(0) - 1) < 0.2), name
