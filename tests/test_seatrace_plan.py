"""The next seat-racing piece (`rowbayes seatrace --plan`): the planned swap against a random
one on simulated squads, the Gaussian update against a NUTS refit, no gain from swapping
athletes whose selection is settled, and the command's plan.csv and errors.

The squads come from ``tests/test_seatrace.py``'s generator (independent of the model code);
their posteriors are the exact conjugate posteriors of a linear-Gaussian model drawn here, so
the study of many squads needs no NUTS fit per squad. The Gaussian update's agreement with the
model's own posterior is checked by a refit of the shipped example."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_seatrace import simulate

from rowbayes.cli import main
from rowbayes.decide import (
    Boat,
    SeatraceFit,
    effect_seconds,
    fit_seatrace,
    mean_mcse,
    piece_rows,
    plan_seatrace,
    seatrace_belief,
    update_belief,
)
from rowbayes.io import read_pieces
from rowbayes.study import binomial_range

DATA = Path(__file__).resolve().parents[1] / "data"
#: One setting for every NUTS fit here: the refit and the command share one compiled sampler.
FIT = {"chains": 1, "draws": 600, "warmup": 300}
EXAMPLE = DATA / "seatrace_example.csv"


def _sides() -> dict[str, str]:
    t = pd.read_csv(DATA / "seatrace_example_sides.csv", dtype=str)
    return dict(zip(t.athlete_id, t.side, strict=True))


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """The shipped example's first 11 pieces and their fit: the planner's posterior."""
    folder = tmp_path_factory.mktemp("plan")
    table = pd.read_csv(EXAMPLE, dtype=str)
    first = table[table.piece.astype(int) <= 11]
    path = folder / "pieces11.csv"
    first.to_csv(path, index=False)
    sides = _sides()
    pieces = read_pieces(path, squad=sides)
    fit = fit_seatrace(pieces, seed=3, **FIT)
    return {"folder": folder, "table": first, "pieces": pieces, "sides": sides, "fit": fit}


def conjugate_fit(pieces, prior_mean, prior_sd, sigma: float, draws: int, rng) -> SeatraceFit:
    """The exact posterior of a ~ N(prior_mean, diag(prior_sd²)) given the pieces'
    within-piece differences (each
    boat's log-speed minus the piece's first boat's; σ known, equal shells), as a
    :class:`SeatraceFit` of ``draws`` draws: the linear-Gaussian textbook formula, written
    here independently of the planner's update."""
    n = len(pieces.athletes)
    col = {a: i for i, a in enumerate(pieces.athletes)}
    x = np.zeros((pieces.rows, n))
    for r, crew in enumerate(pieces.crews):
        for a in crew:
            x[r, col[a]] = 1.0 / len(crew)
    y = np.log(pieces.speed)
    prior_mean = np.broadcast_to(prior_mean, (n,))
    precision = np.diag(1.0 / np.broadcast_to(prior_sd, (n,)) ** 2)
    shift = precision @ prior_mean
    for p in pieces.pieces:
        rows = np.flatnonzero(pieces.piece == p)
        h = x[rows[1:]] - x[rows[0]]
        z = y[rows[1:]] - y[rows[0]]
        r_inv = np.linalg.inv(sigma**2 * (np.eye(len(z)) + 1.0))
        precision += h.T @ r_inv @ h
        shift += h.T @ r_inv @ z
    cov = np.linalg.inv(precision)
    a = rng.multivariate_normal(cov @ shift, cov, size=draws)[None]
    speed = float(pieces.speed.mean())
    t2k = 2000.0 / speed
    size = len(pieces.crews[0])
    return SeatraceFit(
        athletes=pieces.athletes,
        athlete=a,
        effect_s=effect_seconds(a, t2k, size),
        crew_size=size,
        mean_speed=speed,
        time_2k=t2k,
        tau=np.full(a.shape[:2], np.nan),
        sigma=np.full(a.shape[:2], sigma),
        rhat_max=float("nan"),
        ess_min=float(draws),
        divergences=0,
    )


def all_swaps(boats) -> list[tuple[Boat, ...]]:
    """Every lineup one swap of an athlete pair between two boats away (seats exchanged)."""
    out = []
    for i in range(len(boats)):
        for j in range(i + 1, len(boats)):
            for si in range(len(boats[i].crew)):
                for sj in range(len(boats[j].crew)):
                    a, b = list(boats[i].crew), list(boats[j].crew)
                    a[si], b[sj] = b[sj], a[si]
                    new = list(boats)
                    new[i], new[j] = (
                        boats[i]._replace(crew=tuple(a)),
                        boats[j]._replace(crew=tuple(b)),
                    )
                    out.append(tuple(new))
    return out


def test_the_planned_swap_beats_a_random_swap_on_simulated_squads(tmp_path):
    """Squads of 8 with known effects after four pieces of two fours (fresh random crews
    each): the piece the planner picks and a random swap of the last lineups, each rowed
    (simulated from the truth) and the belief updated; how often the top 4 by the updated
    posterior mean is the true four."""
    rng = np.random.default_rng(20)
    tau, sigma, k = 0.03, 0.005, 4
    squads, outcomes = 40, 20
    right = np.zeros((squads, outcomes, 2), dtype=bool)
    for s in range(squads):
        a = rng.normal(0.0, tau, 8)
        design = [[list(o[:4]), list(o[4:])] for o in (rng.permutation(8) for _ in range(4))]
        table, _ = simulate(rng, design, a, shell_sd=0.0, noise=sigma)
        table.to_csv(tmp_path / "squad.csv", index=False)
        pieces = read_pieces(tmp_path / "squad.csv")
        fit = conjugate_fit(pieces, 0.0, tau, sigma, 1000, rng)
        belief = seatrace_belief(fit)
        plan = plan_seatrace(fit, pieces, top_k=k, replicates=1000, seed=s)
        true_a = np.array([a[int(i[1:])] for i in fit.athletes])
        truth = set(np.argsort(-true_a)[:k])
        col = {i: c for c, i in enumerate(fit.athletes)}
        rows = np.flatnonzero(pieces.piece == pieces.pieces[-1])
        swaps = all_swaps([Boat(pieces.boat[r], None, pieces.crews[r]) for r in rows])
        for m in range(outcomes):
            for j, boats in enumerate((plan.best[0], swaps[rng.integers(len(swaps))])):
                speed = [np.mean(true_a[[col[i] for i in b.crew]]) for b in boats]
                y = rng.normal(0.0, 0.02) + np.array(speed) + rng.normal(0.0, sigma, len(boats))
                post = update_belief(belief, boats, y).mean[: len(true_a)]
                right[s, m, j] = set(np.argsort(-post)[:k]) == truth
    planned, rand = right[..., 0], right[..., 1]
    wins, losses = int((planned & ~rand).sum()), int((rand & ~planned).sum())
    # if the plan were no better, each trial the two decide differently would be a fair
    # coin: the planned wins must pass the one-sided 1 % binomial bound of wins + losses at
    # 1/2 (the top of the central 98 % range). The outcomes of one squad share its truth, so
    # the bound is optimistic; at this seed the margin is wide (about 130 wins to 45).
    _, hi = binomial_range(wins + losses, 0.5, 0.98)
    assert wins > hi, (wins, losses, hi, planned.mean(), rand.mean())
    assert planned.mean() > rand.mean()


def _lineups(row, base) -> tuple[Boat, ...]:
    """The boats of a plan.csv row (its ``lineup_<boat>`` columns), in ``base``'s lanes."""
    return tuple(b._replace(crew=tuple(row[f"lineup_{b.name}"].split())) for b in base)


def _last(pieces) -> tuple[Boat, ...]:
    rows = np.flatnonzero(pieces.piece == pieces.pieces[-1])
    return tuple(Boat(pieces.boat[r], pieces.lane[r], pieces.crews[r]) for r in rows)


def test_the_gaussian_update_agrees_with_a_refit(example):
    fit, pieces, sides = example["fit"], example["pieces"], example["sides"]
    belief = seatrace_belief(fit)
    plan = plan_seatrace(fit, pieces, sides, top_k=2, replicates=1000)
    swap = plan.table[plan.table.athlete_id != ""].iloc[0]
    boats = _lineups(swap, _last(pieces))
    # the piece's outcome: the belief's prediction with boat a 2 σ faster and boat b 2 σ slower
    push = {swap.boat_a: 2.0, swap.boat_b: -2.0}
    y = piece_rows(belief, boats) @ belief.mean
    y = y + np.sqrt(belief.noise_var) * np.array([push.get(b.name, 0.0) for b in boats])
    after = update_belief(belief, boats, y)

    mu = np.log(pieces.speed).mean()
    rows = []
    for b, v in zip(boats, y, strict=True):
        row = {"piece": "12", "boat": b.name, "time_s": 1500.0 / np.exp(mu + v)}
        row.update(distance_m=1500.0, lane=b.lane, start="rolling")
        row.update({f"seat_{s + 1}": a for s, a in enumerate(b.crew)})
        rows.append(row)
    path = example["folder"] / "pieces12.csv"
    pd.concat([example["table"], pd.DataFrame(rows)]).to_csv(path, index=False)
    refit = fit_seatrace(read_pieces(path, squad=sides), seed=4, **FIT)
    assert refit.athletes == fit.athletes
    n = len(fit.athletes)
    m_r, e_r = mean_mcse(refit.athlete)
    _, e_b = mean_mcse(fit.athlete)
    sd_r = refit.athlete.reshape(-1, n).std(0)
    # in units of the refit's sd: 4 Monte Carlo errors of the two means (about 0.1 sd at
    # these fits' ESS of a few hundred) plus 0.1 sd for what the Gaussian update leaves out
    # (τ and σ are not fixed in the model); an sd's relative MC error is ≈ 1 / √(2 ESS) per
    # fit (the smallest ESS of each fit, so the bound is loose), 3 of them plus 5 %
    tol = 4 * np.hypot(e_r, e_b) / sd_r + 0.1
    assert np.all(np.abs(after.mean[:n] - m_r) / sd_r < tol), (after.mean[:n] - m_r) / sd_r
    sd_tol = 3 * np.sqrt(1 / (2 * fit.ess_min) + 1 / (2 * refit.ess_min)) + 0.05
    assert np.all(np.abs(after.sd[:n] / sd_r - 1) < sd_tol), (after.sd[:n] / sd_r, sd_tol)
    # the swapped pair's difference, which the piece measures: the update moved it by more
    # than the tolerance, to where the refit put it
    i, j = fit.athletes.index(swap.athlete_id), fit.athletes.index(swap.other_id)
    draws = refit.athlete.reshape(-1, n)
    diff_r = draws[:, i] - draws[:, j]
    m_diff, e_diff = mean_mcse((refit.athlete[..., i] - refit.athlete[..., j])[..., None])
    diff_g = after.mean[i] - after.mean[j]
    sd_g = np.sqrt(after.cov[i, i] + after.cov[j, j] - 2 * after.cov[i, j])
    tol_diff = 4 * float(e_diff[0]) + 0.1 * diff_r.std()
    assert abs(diff_g - float(m_diff[0])) < tol_diff
    assert abs((belief.mean[i] - belief.mean[j]) - diff_g) > 2 * tol_diff
    assert abs(sd_g / diff_r.std() - 1) < sd_tol


def test_swapping_athletes_whose_selection_is_settled_gains_nothing(tmp_path):
    """Two fours; X is surely in the top 3 and Y surely out (posterior sd 0.001 against means
    ±0.1 log-speed), the other six uncertain. Swapping X and Y changes each boat's known part
    only, so the piece tells as much as re-rowing the lineups as they are: the swap's own gain
    (over the re-row) is zero within Monte Carlo error; a swap with an uncertain athlete
    gains."""
    ids = ["X", "C1", "C2", "C3", "Y", "C4", "C5", "C6"]
    rows = [
        {"piece": 1, "boat": boat, "time_s": time, "distance_m": 1500.0}
        | {f"seat_{s + 1}": a for s, a in enumerate(crew)}
        for boat, crew, time in (("A", ids[:4], 300.0), ("B", ids[4:], 302.0))
    ]
    pd.DataFrame(rows).to_csv(tmp_path / "p.csv", index=False)
    pieces = read_pieces(tmp_path / "p.csv")
    rng = np.random.default_rng(7)
    mean = np.array([0.1, 0, 0, 0, -0.1, 0, 0, 0])
    sd = np.array([0.001, 0.02, 0.02, 0.02, 0.001, 0.02, 0.02, 0.02])
    # the posterior after the piece: its boats' difference is known, so re-rowing it adds
    # little and a swap of uncertain athletes much
    fit = conjugate_fit(pieces, mean, sd, 0.003, 4000, rng)
    reps = 10000
    both = plan_seatrace(fit, pieces, top_k=3, contention=["X", "Y"], replicates=reps, seed=1)
    t = both.table
    xy = t[(t.athlete_id == "X") & (t.other_id == "Y")].iloc[0]
    assert abs(xy.gain_over_rerow) <= 3 * xy.gain_over_rerow_mcse + 1e-12
    best = plan_seatrace(fit, pieces, top_k=3, replicates=reps, seed=1).table.iloc[0]
    assert "C" in best.athlete_id + best.other_id  # a swap with an uncertain athlete
    assert best.gain_over_rerow > 3 * best.gain_over_rerow_mcse
    assert abs(xy.gain_over_rerow) < 0.1 * best.gain_over_rerow
    # the candidates are the swaps with X or Y: contention ids restrict them
    assert set(t.athlete_id[t.athlete_id != ""]) | set(t.other_id[t.other_id != ""]) <= set(ids)
    assert all(
        "X" in (r.athlete_id, r.other_id) or "Y" in (r.athlete_id, r.other_id)
        for r in t[t.athlete_id != ""].itertuples()
    )


def test_the_command_writes_the_plan_and_names_the_best_piece(tmp_path, capsys):
    out = tmp_path / "race"
    args = ["seatrace", str(EXAMPLE), "--sides", str(DATA / "seatrace_example_sides.csv")]
    args += ["--chains", "1", "--draws", "600", "--warmup", "300", "--out", str(out)]
    assert main([*args, "--plan", "2", "--plan-replicates", "500"]) == 0
    printed = capsys.readouterr().out
    assert "P(correct top-2 selection per side)" in printed  # k = 2 of a four's seats per side
    assert "piece 1: " in printed and "piece 2: " in printed and "in contention: port" in printed
    plan = pd.read_csv(out / "plan.csv", dtype={"athlete_id": str, "other_id": str})
    assert set(plan.piece) == {1, 2}
    for col in ["rank", "lineup_S1", "lineup_S4", "p_correct_before", "p_correct_after_mcse"]:
        assert col in plan.columns
    assert {"gain", "gain_mcse", "regret_after_s", "regret_reduction_mcse_s"} <= set(plan.columns)
    first = plan[plan.piece == 1]
    assert sorted(first["rank"]) == list(range(1, len(first) + 1))
    assert first.p_correct_before.nunique() == 1  # every candidate starts from the same now
    assert ((plan.p_correct_after >= 0) & (plan.p_correct_after <= 1)).all()
    assert (plan.gain_mcse >= 0).all() and (plan.regret_after_s >= 0).all()
    assert (out / "ranks.csv").exists()


@pytest.mark.parametrize("plan", ["0", "-2", "two"])
def test_a_bad_plan_count_is_an_argparse_error(tmp_path, capsys, plan):
    args = ["seatrace", str(EXAMPLE), "--plan", plan, "--out", str(tmp_path / "o")]
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    assert "--plan" in capsys.readouterr().err.strip().splitlines()[-1]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "extra, expect",
    [
        (["--plan", "1", "--contention", "P01,X99"], "athlete 'X99' is not in the pieces"),
        (["--contention", "P01"], "add --plan K"),
    ],
)
def test_a_bad_contention_is_one_line_exit_2(tmp_path, capsys, extra, expect):
    out = tmp_path / "o"
    assert main(["seatrace", str(EXAMPLE), *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rowbayes: error:") and "\n" not in err and expect in err, err
    assert not out.exists()
