"""Seat racing as evidence: the additive-speed model of piece times, and the classic point
answers (one-swap margins, the two-swaps / matrix sum of times) beside it.

Stages of :func:`seatrace_table`: pieces → model arrays → NUTS → effect draws [s per 2000 m]
→ rank probabilities (per side for a sweep squad) → the classic methods and where they order
pairs the posterior cannot.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .._errors import InputError
from ._metric import RACE_DISTANCE
from ._probabilities import Ranking, rank_probabilities
from ._rank import UNSURE, rankability_reading

__all__ = [
    "SeatraceFit",
    "SeatraceResult",
    "seatrace_data",
    "crew_matrix",
    "effect_seconds",
    "seatrace_model",
    "fit_seatrace",
    "one_swap",
    "matrix_method",
    "seatrace_table",
    "format_seatrace",
    "SEATRACE_PRIORS",
]

#: Prior scales of the additive model, on log-speed [log(m/s)]: the piece condition (wide, so
#: it absorbs whatever the boats of a piece share), the athletes' spread τ ~ HalfNormal, the
#: shell and lane effects (sum-to-zero) and the noise sd σ ~ HalfNormal.
SEATRACE_PRIORS = {"condition": 0.2, "tau": 0.1, "shell": 0.05, "lane": 0.05, "sigma": 0.05}
#: A fit whose R-hat, bulk ESS or divergences miss these is flagged in the summary.
GATE = {"rhat": 1.01, "ess": 400}


def _index(values) -> tuple[np.ndarray, tuple[str, ...]]:
    names = tuple(dict.fromkeys(str(v) for v in values))
    lookup = {n: i for i, n in enumerate(names)}
    return np.array([lookup[str(v)] for v in values], dtype=np.int32), names


def crew_matrix(crews, athletes) -> np.ndarray:
    """[boat, athlete]: 1/N for the N athletes of each boat's crew, so ``crew @ a`` is the mean
    of the crew's athlete effects (the model's crew term)."""
    seat = {a: i for i, a in enumerate(athletes)}
    crew = np.zeros((len(crews), len(athletes)))
    for r, members in enumerate(crews):
        crew[r, [seat[a] for a in members]] = 1.0 / len(members)
    return crew


def seatrace_data(pieces) -> tuple[dict, tuple[int, int, int, int]]:
    """The model's arrays for a :class:`~rowbayes.io.Pieces`, and its static sizes
    (pieces, shells, lanes, athletes); lanes is 0 without a ``lane`` column.

    ``crew`` [row, athlete] holds 1/N for the N athletes of each row's boat, so ``crew @ a``
    is the mean of the crew's athlete effects."""
    piece, _ = _index(pieces.piece)
    shell, shells = _index(pieces.boat)
    lanes = 0
    data = {}
    if pieces.lane is not None:
        lane, names = _index(pieces.lane)
        lanes = len(names)
        data["lane"] = lane
    crew = crew_matrix(pieces.crews, pieces.athletes)
    y = np.log(pieces.speed)
    data.update(piece=piece, shell=shell, crew=crew, mu=np.asarray(y.mean()))
    sizes = (len(pieces.pieces), len(shells), lanes, len(pieces.athletes))
    return data, sizes


def seatrace_model(data: dict, sizes: tuple[int, int, int, int], obs=None) -> None:
    """Additive-speed model of seat-racing piece times (NumPyro).

    log v_b = μ + c_p(b) + s_shell(b) [+ l_lane(b)] + (1/N) Σ_{i in b} a_i + ε_b,
    ε_b ~ N(0, σ), with v_b = distance / time of boat-row b [m/s].

    μ is fixed at the data's mean log-speed and every piece's condition c_p ~ N(0, 0.2) is
    nearly unshrunk, so it absorbs what the boats of a piece share (wind, current, fatigue).
    Athlete effects are sum-to-zero, a ~ ZeroSumNormal(τ) with τ ~ HalfNormal(0.1) (centred: a
    few pieces already measure them well):
    only differences between athletes are measured (a crew of N average athletes has
    Σ a / N = 0). Shell and lane effects are ZeroSumNormal(0.05) when there are two or more;
    σ ~ HalfNormal(0.05). ``obs`` is the log-speed [row]; None draws it (prior predictive).

    With ``a_mean`` and ``a_chol`` in ``data`` (an :class:`~rowbayes.decide.EffectPrior`'s
    mean and Cholesky factor), a ~ N(a_mean, a_chol a_cholᵀ) instead, non-centred: the IMU
    posterior's effects, which the pieces update (the joint model). Given σ that model is
    linear and Gaussian: :func:`~rowbayes.decide.fit_joint` computes its posterior in closed
    form (a test checks it against NUTS on this model).
    """
    import numpyro
    import numpyro.distributions as dist

    pieces, shells, lanes, athletes = sizes
    p = SEATRACE_PRIORS
    condition = numpyro.sample(
        "condition", dist.Normal(0.0, p["condition"]).expand([pieces]).to_event(1)
    )
    if "a_mean" in data:  # the IMU posterior's effects (rowbayes.decide.effect_prior)
        z = numpyro.sample("z", dist.Normal(0.0, 1.0).expand([athletes]).to_event(1))
        a = numpyro.deterministic("athlete", data["a_mean"] + data["a_chol"] @ z)
    else:
        tau = numpyro.sample("tau", dist.HalfNormal(p["tau"]))
        a = numpyro.sample("athlete", dist.ZeroSumNormal(tau, event_shape=(athletes,)))
    mean = data["mu"] + condition[data["piece"]] + data["crew"] @ a
    if shells > 1:
        shell = numpyro.sample("shell", dist.ZeroSumNormal(p["shell"], event_shape=(shells,)))
        mean = mean + shell[data["shell"]]
    if lanes > 1:
        lane = numpyro.sample("lane", dist.ZeroSumNormal(p["lane"], event_shape=(lanes,)))
        mean = mean + lane[data["lane"]]
    sigma = numpyro.sample("sigma", dist.HalfNormal(p["sigma"]))
    numpyro.sample("log_speed", dist.Normal(mean, sigma).to_event(1), obs=obs)


@functools.lru_cache(maxsize=8)
def _sampler(sizes, chains: int, draws: int, warmup: int, method: str):
    """One compiled sampler per model shape and settings: replicates of one design reuse it
    (``jit_model_args``), which is most of the time of a study over many matrices."""
    from numpyro.infer import MCMC, NUTS

    kernel = NUTS(functools.partial(seatrace_model, sizes=sizes))
    return MCMC(
        kernel,
        num_warmup=warmup,
        num_samples=draws,
        num_chains=chains,
        chain_method=method,
        progress_bar=False,
        jit_model_args=True,
    )


@dataclass(frozen=True)
class SeatraceFit:
    """The additive model's posterior.

    Attributes
    ----------
    athletes : ids, the order of every athlete axis.
    athlete : draws of a_i [chain, draw, athlete] [log-speed, sum-to-zero].
    effect_s : draws of each athlete's effect [chain, draw, athlete] [s per 2000 m]: the time
        change of a ``crew_size`` crew at the squad's mean speed when this athlete replaces an
        average one, T (exp(−a_i / N) − 1) with T = 2000 m / mean speed. Negative = faster.
    crew_size : N, the most common crew size of the file.
    mean_speed : the mean of the boats' speeds [m/s]; time_2k : 2000 m at it [s].
    tau, sigma : draws [chain, draw] of the athletes' spread and the noise sd [log-speed].
    rhat_max, ess_min, divergences : over a, τ, σ and the conditions.
    shells, lanes : the shell and lane names, the order of ``shell`` and ``lane``.
    shell, lane : draws [chain, draw, shell] and [chain, draw, lane] [log-speed, sum-to-zero];
        None where the model has no such effect (one shell, or fewer than two lanes).
    model : "additive" (:func:`fit_seatrace`) or "joint" (with an IMU posterior,
        :func:`~rowbayes.decide.fit_seatrace_joint`: ``athlete`` is then N log(V_i / V_avg)
        from the crew simulation, near but not exactly sum-to-zero).
    """

    athletes: tuple[str, ...]
    athlete: np.ndarray
    effect_s: np.ndarray
    crew_size: int
    mean_speed: float
    time_2k: float
    tau: np.ndarray
    sigma: np.ndarray
    rhat_max: float
    ess_min: float
    divergences: int
    shells: tuple[str, ...] = ()
    shell: np.ndarray | None = None
    lanes: tuple[str, ...] = ()
    lane: np.ndarray | None = None
    model: str = "additive"

    @property
    def problems(self) -> list[str]:
        """What misses :data:`GATE`, in words (empty: the fit passed)."""
        out = []
        if not np.isfinite(self.rhat_max):
            out.append("R-hat needs at least 2 chains (--chains)")
        elif not self.rhat_max <= GATE["rhat"]:
            out.append(f"R-hat {self.rhat_max:.3f} > {GATE['rhat']}")
        if not self.ess_min >= GATE["ess"]:
            out.append(f"bulk ESS {self.ess_min:.0f} < {GATE['ess']}")
        if self.divergences:
            out.append(f"{self.divergences} divergent transitions")
        return out


def fit_seatrace(
    pieces,
    *,
    chains: int = 4,
    draws: int = 1000,
    warmup: int = 1000,
    seed: int = 0,
    prior=None,
) -> SeatraceFit:
    """Fit :func:`seatrace_model` to a piece-times matrix with NumPyro's NUTS (target accept
    0.8), chains in parallel when there are enough JAX devices, else one after another.

    ``prior``: an :class:`~rowbayes.decide.EffectPrior` over the pieces' athletes: the joint
    model, by :func:`~rowbayes.decide.fit_joint` (exact draws, no MCMC; ``warmup`` unused);
    ``pieces`` may then be None (the prior itself)."""
    import jax
    from numpyro.diagnostics import effective_sample_size, split_gelman_rubin

    if pieces is None and prior is None:
        raise ValueError("fit_seatrace: give the pieces, a prior, or both")
    if prior is not None:
        from ._seatjoint import fit_joint

        return fit_joint(pieces, prior, chains=chains, draws=draws, seed=seed)
    data, sizes = seatrace_data(pieces)
    method = "parallel" if jax.local_device_count() >= chains else "sequential"
    mcmc = _sampler(sizes, chains, draws, warmup, method)
    obs = np.log(pieces.speed)
    mcmc.run(jax.random.PRNGKey(seed), data, obs=obs, extra_fields=("diverging",))
    s = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    a = s["athlete"]
    sizes_per_row = pieces.crew_size
    n = int(np.bincount(sizes_per_row).argmax())
    mean_speed = float(pieces.speed.mean())
    time_2k = RACE_DISTANCE / mean_speed
    checked = [a, s["tau"][..., None], s["sigma"][..., None], s["condition"]]
    flat = np.concatenate([x.reshape(chains, draws, -1) for x in checked], axis=-1)
    if chains > 1:
        rhat = float(np.nanmax(split_gelman_rubin(flat)))
    else:
        rhat = float("nan")
    # a sum-to-zero vector of two athletes moves as one: every element's ESS is finite
    ess = float(np.nanmin(effective_sample_size(flat)))
    div = int(np.asarray(mcmc.get_extra_fields()["diverging"]).sum())
    _, shells = _index(pieces.boat)
    lanes = _index(pieces.lane)[1] if pieces.lane is not None else ()
    return SeatraceFit(
        athletes=pieces.athletes,
        athlete=a,
        effect_s=effect_seconds(a, time_2k, n),
        crew_size=n,
        mean_speed=mean_speed,
        time_2k=time_2k,
        tau=s["tau"],
        sigma=s["sigma"],
        rhat_max=rhat,
        ess_min=ess,
        divergences=div,
        shells=shells,
        shell=s.get("shell"),
        lanes=lanes,
        lane=s.get("lane"),
    )


def effect_seconds(a, time_2k: float, crew_size: int):
    """An athlete effect a [log-speed] as seconds per 2000 m: T (exp(−a / N) − 1), the time
    change of an N-seat crew at T = 2000 m / mean speed [s] when this athlete replaces an
    average one (negative = faster)."""
    return time_2k * np.expm1(-np.asarray(a) / crew_size)


def _per_2k(pieces) -> np.ndarray:
    return pieces.time_s * RACE_DISTANCE / pieces.distance_m


def matrix_method(pieces) -> pd.DataFrame:
    """The two-swaps / matrix method: each boat's time per 2000 m minus its piece's mean boat
    time, summed over the pieces an athlete rowed and divided by their number (so athletes
    who rowed different numbers of pieces compare). One row per athlete: ``athlete_id,
    pieces_rowed, matrix_s`` [s per 2000 m; negative = faster than the piece's average boat],
    ``matrix_rank`` (1 = the smallest)."""
    t = _per_2k(pieces)
    rel = t - pd.Series(t).groupby(pieces.piece).transform("mean").to_numpy()
    total = dict.fromkeys(pieces.athletes, 0.0)
    count = dict.fromkeys(pieces.athletes, 0)
    for r, crew in enumerate(pieces.crews):
        for a in crew:
            total[a] += rel[r]
            count[a] += 1
    out = pd.DataFrame(
        {
            "athlete_id": list(pieces.athletes),
            "pieces_rowed": [count[a] for a in pieces.athletes],
            "matrix_s": [total[a] / count[a] for a in pieces.athletes],
        }
    )
    out["matrix_rank"] = out.matrix_s.rank(method="min").astype(int)
    return out


def one_swap(pieces) -> pd.DataFrame:
    """The one-swap method: for each pair of consecutive pieces (in the file's order) and each
    two boats in both where exactly one athlete moved each way between them, the change in
    margin credited to the swapped pair.

    One row per swap: ``piece_before, piece_after, boat_a, boat_b, athlete_id`` (moved from
    boat a to boat b), ``other_id`` (moved from b to a), ``margin_before_s`` and
    ``margin_after_s`` (boat b's time minus boat a's, per 2000 m), ``swing_s`` = before −
    after (what boat a gained with ``athlete_id`` instead of ``other_id``, at the cost of the
    same in boat b), ``diff_s`` = swing / 2 (by how much ``athlete_id`` is faster than
    ``other_id`` in one crew, per 2000 m; the additive model's ``effect(other) −
    effect(athlete)``) and ``boat_a_change_s`` (boat a's own time after − before: the naive
    reading across pieces that a change in conditions between the pieces moves)."""
    t = _per_2k(pieces)
    by_piece: dict[str, dict[str, int]] = {}
    for r, (p, b) in enumerate(zip(pieces.piece, pieces.boat, strict=True)):
        by_piece.setdefault(p, {})[b] = r
    rows = []
    for before, after in zip(pieces.pieces, pieces.pieces[1:], strict=False):
        p, q = by_piece[before], by_piece[after]
        boats = [b for b in p if b in q]
        for i, a in enumerate(boats):
            for b in boats[i + 1 :]:
                a0, a1 = set(pieces.crews[p[a]]), set(pieces.crews[q[a]])
                b0, b1 = set(pieces.crews[p[b]]), set(pieces.crews[q[b]])
                out_a, in_a = a0 - a1, a1 - a0
                if len(out_a) != 1 or len(in_a) != 1 or (b0 - b1) != in_a or (b1 - b0) != out_a:
                    continue
                m0 = t[p[b]] - t[p[a]]
                m1 = t[q[b]] - t[q[a]]
                rows.append(
                    {
                        "piece_before": before,
                        "piece_after": after,
                        "boat_a": a,
                        "boat_b": b,
                        "athlete_id": next(iter(out_a)),
                        "other_id": next(iter(in_a)),
                        "margin_before_s": m0,
                        "margin_after_s": m1,
                        "swing_s": m0 - m1,
                        "diff_s": (m0 - m1) / 2,
                        "boat_a_change_s": t[q[a]] - t[p[a]],
                    }
                )
    cols = ["piece_before", "piece_after", "boat_a", "boat_b", "athlete_id", "other_id"]
    cols += ["margin_before_s", "margin_after_s", "swing_s", "diff_s", "boat_a_change_s"]
    return pd.DataFrame(rows, columns=cols)


@dataclass(frozen=True)
class SeatraceResult:
    """What ``rowbayes seatrace`` reports.

    Attributes
    ----------
    fit : the additive model's posterior (:class:`SeatraceFit`).
    rankings : group → :class:`~rowbayes.decide.Ranking` of the effect draws (lower = faster):
        ``{"all": ...}``, or per side ``{"port": ..., "starboard": ...}`` (an athlete who rows
        both sides is ranked in both).
    ranks : the rankings' tables (``Ranking.table`` columns, ``side`` first with sides).
    effects : one row per athlete: ``athlete_id, [side,] pieces_rowed, effect_mean_s,
        effect_sd_s, effect_q05_s, effect_q95_s`` [s per 2000 m, negative = faster] and the
        log-speed ``a_mean``.
    pairwise : P(athlete faster than other) for every ordered pair (``Ranking.pairwise_table``)
        with ``matrix_better`` and ``matrix_unsure`` (the matrix method orders the pair, the
        posterior cannot: P within :data:`UNSURE`).
    classic : the matrix method per athlete (:func:`matrix_method`) with its rank in the
        group, the posterior's expected rank there, and the one-swap totals ``swaps`` and
        ``swap_net_s`` (the sum of the athlete's one-swap ``diff_s``, + = faster).
    swaps : :func:`one_swap`'s rows with ``p_faster`` (the posterior's P(athlete faster than
        other)) and ``posterior`` (agrees / unsure / opposite).
    top_k : the k of the ``p_top{k}`` column.
    notes : WARNING and NOTE lines about the IMU posterior of the joint model, in words.
    """

    fit: SeatraceFit
    rankings: dict[str, Ranking]
    ranks: pd.DataFrame
    effects: pd.DataFrame
    pairwise: pd.DataFrame
    classic: pd.DataFrame
    swaps: pd.DataFrame
    top_k: int
    notes: tuple[str, ...] = ()

    @property
    def matrix_unsure(self) -> pd.DataFrame:
        """Pairs the matrix method orders that the posterior cannot, each once (the matrix
        method's faster first); with sides, only pairs who compete for a seat (one side, or
        either rows both)."""
        p = self.pairwise
        return p[p.matrix_unsure & p.matrix_better & self._rivals]

    @property
    def compared_pairs(self) -> int:
        """How many pairs :attr:`matrix_unsure` is drawn from."""
        p = self.pairwise
        return int((self._rivals & (p.athlete_id < p.other_id)).sum())

    @property
    def _rivals(self) -> pd.Series:
        p = self.pairwise
        if "athlete_side" not in p:
            return pd.Series(True, index=p.index)
        a, b = p.athlete_side, p.other_side
        return (a == b) | (a == "both") | (b == "both")


def _groups(athletes, sides) -> dict[str, list[str]]:
    if sides is None:
        return {"all": list(athletes)}
    out = {}
    for side in ("port", "starboard"):
        members = [a for a in athletes if sides[a] in (side, "both")]
        if members:
            out[side] = members
    return out


def seatrace_table(
    pieces,
    sides: dict[str, str] | None = None,
    *,
    top_k: int = 3,
    seed: int = 0,
    chains: int = 4,
    draws: int = 1000,
    warmup: int = 1000,
    prior=None,
) -> SeatraceResult:
    """Fit the additive model to ``pieces`` (:class:`~rowbayes.io.Pieces`), rank the athletes
    by their effect in seconds per 2000 m (rank 1 = the fastest; per side with ``sides``,
    athlete → port / starboard / both) and put the classic point answers beside it.

    ``prior``: an :class:`~rowbayes.decide.EffectPrior` from an IMU posterior
    (:func:`~rowbayes.decide.effect_prior`): the joint model, whose effects table also shows
    what the IMU posterior alone says (``imu_*`` columns) and the additive model on the
    pieces alone (``additive_*``, a second fit)."""
    groups = _groups(sorted(pieces.athletes), sides)
    smallest = min(len(m) for m in groups.values())
    if top_k >= smallest:
        raise InputError(
            f"--top {top_k}: the smallest group ranked has {smallest} athletes",
            fix=f"use a k below {smallest}",
        )
    fit = fit_seatrace(pieces, chains=chains, draws=draws, warmup=warmup, seed=seed, prior=prior)
    index = {a: i for i, a in enumerate(fit.athletes)}
    rankings, tables = {}, []
    for group, members in _groups(fit.athletes, sides).items():
        cols = [index[a] for a in members]
        r = rank_probabilities(fit.effect_s[..., cols], members, seed=seed)
        rankings[group] = r
        t = r.table(top_k)
        if sides is not None:
            t.insert(0, "side", group)
        tables.append(t)
    ranks = pd.concat(tables, ignore_index=True)

    matrix = matrix_method(pieces)
    e = fit.effect_s.reshape(-1, len(fit.athletes))
    effects = pd.DataFrame(
        {
            "athlete_id": list(fit.athletes),
            "pieces_rowed": matrix.pieces_rowed.to_numpy(),
            "effect_mean_s": e.mean(0),
            "effect_sd_s": e.std(0),
            "effect_q05_s": np.quantile(e, 0.05, axis=0),
            "effect_q95_s": np.quantile(e, 0.95, axis=0),
            "a_mean": fit.athlete.reshape(e.shape).mean(0),
        }
    )
    notes = []
    if prior is not None:
        alone = fit_seatrace(None, chains=1, draws=4000, seed=seed, prior=prior).effect_s[0]
        effects["imu_data"] = [a in prior.measured for a in fit.athletes]
        effects["imu_effect_mean_s"] = alone.mean(0)
        effects["imu_effect_sd_s"] = alone.std(0)
        # the pieces alone, beside: the additive model learns the squad's spread from them
        base = fit_seatrace(pieces, chains=chains, draws=draws, warmup=warmup, seed=seed)
        b = base.effect_s.reshape(-1, len(base.athletes))
        effects["additive_effect_mean_s"] = b.mean(0)
        effects["additive_effect_sd_s"] = b.std(0)
        notes = [*prior.notes, *_joint_notes(effects)]
    if sides is not None:
        effects.insert(1, "side", [sides[a] for a in fit.athletes])

    overall = rank_probabilities(fit.effect_s, fit.athletes, seed=seed, mcse=True)
    pairwise = overall.pairwise_table()
    score = dict(zip(matrix.athlete_id, matrix.matrix_s, strict=True))
    sa = pairwise.athlete_id.map(score).to_numpy(float)
    sb = pairwise.other_id.map(score).to_numpy(float)
    lo, hi = UNSURE
    pairwise["matrix_better"] = sa < sb
    pairwise["matrix_unsure"] = (sa != sb) & pairwise.p_better.between(lo, hi).to_numpy()
    if sides is not None:
        pairwise.insert(1, "athlete_side", pairwise.athlete_id.map(sides))
        pairwise.insert(3, "other_side", pairwise.other_id.map(sides))

    swaps = one_swap(pieces)
    p_faster = overall.better[
        swaps.athlete_id.map(index).to_numpy(int), swaps.other_id.map(index).to_numpy(int)
    ]
    swaps["p_faster"] = p_faster
    swaps["posterior"] = np.where(
        (swaps.swing_s > 0) == (p_faster > 0.5),
        np.where((p_faster > lo) & (p_faster < hi), "unsure", "agrees"),
        np.where((p_faster > lo) & (p_faster < hi), "unsure", "opposite"),
    )
    swaps.loc[swaps.swing_s == 0, "posterior"] = "no margin"

    classic = _classic(matrix, swaps, rankings, sides)
    return SeatraceResult(
        fit, rankings, ranks, effects, pairwise, classic, swaps, top_k, tuple(notes)
    )


def _joint_notes(effects: pd.DataFrame) -> list[str]:
    """A NOTE when the joint posterior is wider, on average, than the pieces-only additive
    model's: the IMU fit's population is then wider than the spread the pieces show."""
    joint, additive = effects.effect_sd_s.mean(), effects.additive_effect_sd_s.mean()
    if joint <= additive:
        return []
    return [
        f"NOTE: the joint effects are wider than the pieces-only additive model's (mean sd "
        f"{joint:.2f} s against {additive:.2f} s, effects.csv additive_*): the IMU fit's "
        f"population of athletes (mean sd {effects.imu_effect_sd_s.mean():.2f} s alone) is "
        "wider than the squad's spread the pieces show; the additive model learns that spread "
        "from the pieces, the joint model keeps the IMU fit's"
    ]


def _classic(matrix, swaps, rankings, sides) -> pd.DataFrame:
    net = pd.concat(
        [
            swaps[["athlete_id", "diff_s"]],
            swaps[["other_id", "diff_s"]]
            .rename(columns={"other_id": "athlete_id"})
            .assign(diff_s=lambda d: -d.diff_s),
        ]
    )
    count = net.groupby("athlete_id").size()
    total = net.groupby("athlete_id").diff_s.sum()
    parts = []
    for group, r in rankings.items():
        m = matrix.set_index("athlete_id").loc[list(r.athletes)].reset_index()
        m["matrix_rank"] = m.matrix_s.rank(method="min").astype(int)
        m["posterior_expected_rank"] = r.expected_rank
        m["posterior_p_rank_1"] = r.rank_prob[:, 0]
        if sides is not None:
            m.insert(0, "side", group)
        parts.append(m)
    out = pd.concat(parts, ignore_index=True)
    out["swaps"] = out.athlete_id.map(count).fillna(0).astype(int)
    out["swap_net_s"] = out.athlete_id.map(total).fillna(0.0)
    return out


def format_seatrace(result: SeatraceResult, rows: int = 10) -> str:
    """Terminal text: the fit's checks, per group the top rows, rankability and the 90 % set
    for rank 1, then the classic methods and where they order what the posterior cannot."""
    f = result.fit
    model = {
        "additive": "additive-speed model",
        "joint": "joint model (the IMU posterior's effects, by the crew simulation, updated by "
        "the pieces)",
    }[f.model]
    lines = [
        f"{model}: {len(f.athletes)} athletes, effect = seconds per 2000 m for a "
        f"{f.crew_size}-seat crew at {f.mean_speed:.2f} m/s ({f.time_2k:.1f} s) swapping in the "
        "athlete for an average one (negative = faster); rank 1 = fastest",
        *result.notes,
    ]
    problems = f.problems
    if problems:
        lines.append(
            "WARNING: the fit did not pass the checks (" + "; ".join(problems) + "): rerun with "
            "more draws or another --seed before reading the ranks"
        )
    else:
        lines.append(
            f"checks passed: R-hat {f.rhat_max:.3f}, bulk ESS ≥ {f.ess_min:.0f}, no divergences"
        )
    cols = ["athlete_id", "metric_mean", "metric_lo90", "metric_hi90", "expected_rank"]
    cols += ["rank_lo90", "rank_hi90", "p_rank_1"]
    for group, r in result.rankings.items():
        t = result.ranks if group == "all" else result.ranks[result.ranks.side == group]
        top = [c for c in t.columns if c.startswith("p_top") and not c.endswith("mcse")]
        if group != "all":
            lines.append(f"-- {group} ({r.n} athletes)")
        lines.append(
            t[cols + top].head(rows).to_string(index=False, float_format=lambda x: f"{x:.3g}")
        )
        if len(t) > rows:
            lines.append(f"... {len(t) - rows} more athletes in ranks.csv")
        if np.isfinite(r.rankability):
            lines.append(rankability_reading(r.rankability))
        best = r.best_set
        lines.append(f"90 % set for rank 1: {len(best)} of {r.n} ({', '.join(best[:8])})")
    unsure = result.matrix_unsure
    within = " within-side" if "athlete_side" in result.pairwise else ""
    ex = ", ".join(
        f"{row.athlete_id} over {row.other_id} (P={row.p_better:.2f})"
        for row in unsure.head(3).itertuples()
    )
    lines.append(
        f"two-swaps matrix (sum of times per piece): {len(unsure)} of "
        f"{result.compared_pairs}{within} pairs "
        f"it orders the posterior cannot (P within {UNSURE[0]}-{UNSURE[1]})"
        + (f", e.g. {ex}" if ex else "")
    )
    s = result.swaps
    if len(s):
        counts = s.posterior.value_counts()
        lines.append(
            f"one-swap: {len(s)} swaps; the posterior agrees with {counts.get('agrees', 0)}, "
            f"is unsure of {counts.get('unsure', 0)}, opposes {counts.get('opposite', 0)}"
        )
    else:
        lines.append("one-swap: no consecutive pieces with exactly one athlete swapped each way")
    return "\n".join(lines)
