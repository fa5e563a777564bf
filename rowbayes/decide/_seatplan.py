"""The next seat-racing piece: which swap most raises the probability of choosing the right crew.

Stages of :func:`plan_seatrace`: the additive model's posterior → its Gaussian approximation
(:func:`seatrace_belief`) → candidate pieces (the last piece's lineups with one pair swapped)
→ preposterior simulation of each candidate's times and the closed-form update of the belief
→ P(correct top-k selection) and expected regret before and after, per candidate; for K
pieces, greedily one piece after another.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd

from .._errors import InputError
from ._probabilities import rank_probabilities
from ._seatrace import _groups, crew_matrix, effect_seconds

__all__ = [
    "Boat",
    "Belief",
    "SeatPlan",
    "seatrace_belief",
    "piece_rows",
    "update_belief",
    "contention_ids",
    "plan_seatrace",
    "format_plan",
    "CONTENTION",
]

#: An athlete whose P(in the top k) lies strictly inside this range is in contention.
CONTENTION = (0.05, 0.95)
#: A gain counts only when it exceeds this many of its Monte Carlo standard errors.
GAIN_MCSE = 2.0


class Boat(NamedTuple):
    """One boat of a piece: the shell's name, its lane ("" or None without lanes) and the
    crew's athlete ids, bow first."""

    name: str
    lane: str | None
    crew: tuple[str, ...]


@dataclass(frozen=True)
class Belief:
    """Gaussian approximation N(mean, cov) of the posterior of the additive model's linear
    effects: the athletes' a (first), then the shells' and the lanes' effects [log-speed].

    Attributes
    ----------
    athletes, shells, lanes : names, the order of the state (shells / lanes empty where the
        model has no such effect).
    mean : [state]; cov : [state, state] (singular: the sum-to-zero effects).
    noise_var : E[σ²], the boat noise variance the update assumes [log-speed²].
    """

    athletes: tuple[str, ...]
    shells: tuple[str, ...]
    lanes: tuple[str, ...]
    mean: np.ndarray
    cov: np.ndarray
    noise_var: float

    def __post_init__(self):
        d = len(self.athletes) + len(self.shells) + len(self.lanes)
        if np.shape(self.mean) != (d,) or np.shape(self.cov) != (d, d):
            raise ValueError(
                f"Belief: mean {np.shape(self.mean)} and cov {np.shape(self.cov)} for {d} effects"
            )
        if not (np.isfinite(self.mean).all() and np.isfinite(self.cov).all()):
            raise ValueError("Belief: mean and cov must be finite")
        if not self.noise_var > 0:
            raise ValueError(f"Belief: noise_var {self.noise_var} must be positive")

    @property
    def sd(self) -> np.ndarray:
        """Marginal sd of each effect [state]."""
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))


def seatrace_belief(fit) -> Belief:
    """The Gaussian approximation of a :class:`~rowbayes.decide.SeatraceFit`: the mean and
    covariance of its draws of (a, shell, lane), and the mean of its σ² draws."""
    flat = _state_draws(fit)
    return Belief(
        athletes=fit.athletes,
        shells=fit.shells if fit.shell is not None else (),
        lanes=fit.lanes if fit.lane is not None else (),
        mean=flat.mean(0),
        cov=np.cov(flat, rowvar=False),
        noise_var=float(np.mean(fit.sigma**2)),
    )


def _state_draws(fit) -> np.ndarray:
    """[chain × draw, state]: the fit's draws in :class:`Belief` order."""
    parts = [fit.athlete, *(x for x in (fit.shell, fit.lane) if x is not None)]
    chains, draws = fit.athlete.shape[:2]
    return np.concatenate([x.reshape(chains * draws, -1) for x in parts], axis=1)


def piece_rows(belief: Belief, boats) -> np.ndarray:
    """[boat, state]: each boat's row of the model, log-speed − μ − condition = row · state
    (the crew's mean athlete effect, its shell's and its lane's effect)."""
    boats = [Boat(*b) for b in boats]
    unknown = [a for b in boats for a in b.crew if a not in belief.athletes]
    if unknown:
        raise InputError(f"athlete {unknown[0]} has no effect in the fit")
    parts = [crew_matrix([b.crew for b in boats], belief.athletes)]
    for names, key in ((belief.shells, "name"), (belief.lanes, "lane")):
        onehot = np.zeros((len(boats), len(names)))
        for r, b in enumerate(boats):
            if getattr(b, key) in names:
                onehot[r, names.index(getattr(b, key))] = 1.0
        parts.append(onehot)
    return np.concatenate(parts, axis=1)


def _contrasts(boats: int) -> np.ndarray:
    """[boat − 1, boat]: each boat's log-speed minus the piece's mean, all but the last. The
    piece's condition cancels in them; any full-rank set of differences updates alike."""
    return np.eye(boats)[:-1] - 1.0 / boats


def _gain(cov, h, noise):
    """W [obs, state] of the conjugate update: mean' = mean + (y − h mean) W and
    cov' = cov − (h cov)ᵀ W, for observations y = h state + e, e ~ N(0, noise)."""
    import jax.numpy as jnp

    hp = h @ cov
    return jnp.linalg.solve(hp @ h.T + noise, hp)


def update_belief(belief: Belief, boats, log_speed) -> Belief:
    """The belief after one piece of ``boats`` (:class:`Boat`\\ s) with boat log-speeds
    ``log_speed`` [log(m/s)], in closed form.

    The piece's condition is integrated out under a flat prior: only the differences between
    its boats are used (the model's N(0, 0.2) condition prior is that flat to within
    (σ / 0.2)² ≈ 10⁻³). Exact for the linear-Gaussian model with σ² fixed at
    ``belief.noise_var``; an approximation of the model's posterior otherwise (see
    :func:`plan_seatrace`).
    """
    y = np.asarray(log_speed, dtype=float)
    boats = list(boats)
    if y.shape != (len(boats),):
        raise ValueError(f"{y.shape} log-speeds for {len(boats)} boats")
    d = _contrasts(len(boats))
    h = d @ piece_rows(belief, boats)
    noise = belief.noise_var * d @ d.T
    w = np.asarray(_gain(belief.cov, h, noise))
    mean = belief.mean + (d @ y - h @ belief.mean) @ w
    cov = belief.cov - (h @ belief.cov).T @ w
    return Belief(
        belief.athletes, belief.shells, belief.lanes, mean, (cov + cov.T) / 2, belief.noise_var
    )


def _top_mask(a, groups, k: int):
    """[group, athlete]: the k largest a [athlete] within each group's members (``groups``
    [group, athlete] bool)."""
    import jax.numpy as jnp

    scores = jnp.where(groups, a[None, :], -jnp.inf)
    kth = jnp.sort(scores, axis=1)[:, -k]
    return groups & (scores >= kth[:, None])


def _score(h, mean, cov, noise, groups, state, noise_obs, effect, truth, *, k: int):
    """One candidate design ``h`` [obs, state]: per replicate, whether the updated belief's
    top-k (by posterior mean) is the true top-k, and the selection's regret [s per 2000 m].

    ``state`` [rep, state] true effects, ``noise_obs`` [rep, obs] the observations' noise,
    ``effect`` [rep, athlete] the true effects in seconds, ``truth`` [rep, group, athlete]."""
    import jax
    import jax.numpy as jnp

    n = effect.shape[1]
    w = _gain(cov, h, noise)[:, :n]
    y = state @ h.T + noise_obs
    post = mean[None, :n] + (y - (h @ mean)[None, :]) @ w
    chosen = jax.vmap(_top_mask, in_axes=(0, None, None))(post, groups, k)
    correct = jnp.all(chosen == truth, axis=(1, 2))
    regret = jnp.sum((chosen.astype(effect.dtype) - truth) * effect[:, None, :], axis=(1, 2))
    return correct, regret


@functools.lru_cache(maxsize=4)
def _scorer(k: int):
    """``_score`` vmapped over candidate designs (the first argument) and compiled, per k."""
    import jax

    return jax.jit(jax.vmap(functools.partial(_score, k=k), in_axes=(0, *([None] * 8))))


@functools.lru_cache(maxsize=4)
def _masks(k: int):
    """``_top_mask`` vmapped over replicates [rep, athlete] and compiled, per k."""
    import jax

    return jax.jit(jax.vmap(functools.partial(_top_mask, k=k), in_axes=(0, None)))


class _Replicates(NamedTuple):
    """One set of preposterior replicates: true states drawn from the posterior draws, and
    each future piece's boat noise."""

    state: np.ndarray  # [rep, state]
    noise: np.ndarray  # [rep, piece, boat] (σ of the replicate's draw × N(0, 1))
    effect: np.ndarray  # [rep, athlete] [s per 2000 m]
    truth: np.ndarray  # [rep, group, athlete]


@dataclass(frozen=True)
class SeatPlan:
    """What ``rowbayes seatrace --plan K`` reports.

    Attributes
    ----------
    table : one row per candidate piece and planned piece (``piece`` 1..K, ``rank`` 1 = the
        best by P(correct) after it, then expected regret): the swap (``athlete_id`` moves
        from ``boat_a`` to ``boat_b``, ``other_id`` the other way, each into the other's
        seat; empty for re-rowing the lineups as they are), ``lineup_<boat>`` (bow first),
        ``p_correct_before`` / ``p_correct_after`` (before and after this piece, the earlier
        planned pieces rowed), ``gain`` (after − before), ``gain_over_rerow`` (after − the
        re-row's after), ``regret_before_s`` / ``regret_after_s`` / ``regret_reduction_s``
        [s per 2000 m], each with its ``*_mcse``.
    k : the k of the top-k selection (per group).
    groups : group → its athletes in contention.
    best : the planned pieces, each a tuple of :class:`Boat`.
    p_now, p_now_mcse, regret_now_s : the selection now.
    replicates : preposterior replicates per candidate.
    """

    table: pd.DataFrame
    k: int
    groups: dict[str, tuple[str, ...]]
    best: tuple[tuple[Boat, ...], ...]
    p_now: float
    p_now_mcse: float
    regret_now_s: float
    replicates: int


def contention_ids(athletes, ids) -> tuple[str, ...]:
    """``ids`` (e.g. ``--contention``) checked against the squad ``athletes``: an
    :class:`~rowbayes._errors.InputError` names the first unknown one."""
    known = set(athletes)
    ids = tuple(str(i).strip() for i in ids)
    for i in ids:
        if i not in known:
            raise InputError(
                f"--contention: athlete {i!r} is not in the pieces",
                fix="give ids from the piece-times table, comma-separated",
            )
    if not ids:
        raise InputError("--contention: no athlete ids", fix="give ids, comma-separated")
    return ids


def _last_piece(pieces) -> tuple[Boat, ...]:
    last = pieces.pieces[-1]
    rows = np.flatnonzero(pieces.piece == last)
    lanes = pieces.lane if pieces.lane is not None else [None] * pieces.rows
    return tuple(Boat(str(pieces.boat[r]), lanes[r], pieces.crews[r]) for r in rows)


def _swaps(base, movable, side):
    """The re-row (None) and every swap of one athlete pair between two boats of ``base``
    with at least one of them ``movable`` and both of one side (``side`` athlete → side)."""
    out = [(None, base)]
    for i, a in enumerate(base):
        for j in range(i + 1, len(base)):
            b = base[j]
            for si, x in enumerate(a.crew):
                for sj, y in enumerate(b.crew):
                    if x not in movable and y not in movable:
                        continue
                    if side(x) != side(y):
                        continue
                    ca, cb = list(a.crew), list(b.crew)
                    ca[si], cb[sj] = y, x
                    boats = list(base)
                    boats[i], boats[j] = a._replace(crew=tuple(ca)), b._replace(crew=tuple(cb))
                    out.append(((x, a.name, y, b.name), tuple(boats)))
    return out


def plan_seatrace(
    fit,
    pieces,
    sides: dict[str, str] | None = None,
    *,
    top_k: int,
    pieces_ahead: int = 1,
    contention=None,
    replicates: int = 4000,
    seed: int = 0,
) -> SeatPlan:
    """Plan the next ``pieces_ahead`` pieces of a seat race: for each, the swap of one
    athlete pair between two boats of the lineups before it (the last piece's, then the
    planned ones) that most raises P(correct top-k selection), k = ``top_k`` per group (per
    side with ``sides``, athlete → port / starboard / both; a swap keeps the rig: both
    athletes of one side). ``fit`` is :func:`~rowbayes.decide.fit_seatrace`'s posterior of
    ``pieces`` (:class:`~rowbayes.io.Pieces`).

    Candidates: re-rowing the lineups as they are, and every swap involving an athlete in
    contention (``contention`` ids, or those with P(in the top k) within :data:`CONTENTION`).

    Objective, by preposterior simulation: a replicate draws the true effects and σ from the
    posterior draws, simulates the candidate piece's boat times (conditions cancel), updates
    the belief and chooses the top k by updated posterior mean (the choice that minimises the
    expected sum of the chosen athletes' effects); it scores whether that is the true top k,
    and the regret = the chosen crew's effects minus the true best's [s per 2000 m, first
    order: the athletes' effects summed]. The same replicates serve every candidate (common
    random numbers), so gains have paired Monte Carlo errors. Candidates are ranked on one set
    of ``replicates`` and reported on a second, independent set: the best's reported gain is
    not inflated by taking the largest of noisy estimates.

    Approximation: the update is the closed-form (Kalman) update of the Gaussian
    approximation of the posterior of (athletes, shells, lanes) (:func:`seatrace_belief`)
    with σ² fixed at its posterior mean — exact for a Gaussian posterior, off where the
    posterior is not (few pieces: τ and σ poorly known, heavy tails). Greedy for K > 1:
    each piece is chosen given the earlier ones, not the K jointly.
    """
    import jax.numpy as jnp

    if int(pieces_ahead) != pieces_ahead or pieces_ahead < 1:
        raise InputError(f"--plan {pieces_ahead}: plan at least one piece", fix="give K >= 1")
    if int(replicates) != replicates or replicates < 100:
        raise InputError(f"{replicates} preposterior replicates; give at least 100")
    k = int(top_k)
    members = _groups(fit.athletes, sides)
    smallest = min(len(m) for m in members.values())
    if not 1 <= k < smallest:
        raise InputError(f"top {k}: choose 1 <= k < {smallest}, the smallest group's size")
    belief = seatrace_belief(fit)
    n = len(fit.athletes)
    index = {a: i for i, a in enumerate(fit.athletes)}
    groups = np.zeros((len(members), n), dtype=bool)
    chosen_groups: dict[str, tuple[str, ...]] = {}
    explicit = None if contention is None else set(contention_ids(fit.athletes, contention))
    for g, (name, ids) in enumerate(members.items()):
        cols = [index[a] for a in ids]
        groups[g, cols] = True
        if explicit is None:
            # P(in the top k) from the rank machinery, on the effects the tables rank
            r = rank_probabilities(fit.effect_s[..., cols], ids, mcse=False)
            p = r.cumulative[:, k - 1]
            lo, hi = CONTENTION
            chosen_groups[name] = tuple(a for a, q in zip(ids, p, strict=True) if lo < q < hi)
        else:
            chosen_groups[name] = tuple(a for a in ids if a in explicit)
    movable = {a for m in chosen_groups.values() for a in m}

    base = _last_piece(pieces)
    boats = len(base)
    draws = _state_draws(fit)
    sigma = fit.sigma.reshape(-1)
    rng = np.random.default_rng(seed)
    score = _scorer(k)
    jgroups = jnp.asarray(groups)

    def replicate_set() -> _Replicates:
        i = rng.integers(0, len(draws), replicates)
        state = draws[i]
        noise = sigma[i, None, None] * rng.standard_normal((replicates, pieces_ahead, boats))
        effect = effect_seconds(state[:, :n], fit.time_2k, fit.crew_size)
        truth = np.asarray(_masks(k)(jnp.asarray(state[:, :n]), jgroups), dtype=float)
        return _Replicates(state, noise, effect, truth)

    sets = {"select": replicate_set(), "report": replicate_set()}
    d = _contrasts(boats)
    m_a = belief.mean[:n]
    now = np.asarray(_top_mask(jnp.asarray(m_a), jgroups, k))

    def evaluate(rep: _Replicates, designs, steps: int):
        """correct [cand, rep], regret [cand, rep] after ``steps`` pieces of ``designs``."""
        noise = np.kron(np.eye(steps), belief.noise_var * d @ d.T)
        obs = np.concatenate([rep.noise[:, p] @ d.T for p in range(steps)], axis=1)
        fixed = (belief.mean, belief.cov, noise, groups, rep.state, obs, rep.effect, rep.truth)
        # padded to a power of two: a handful of compiled shapes serve any candidate count
        size = 1 << (len(designs) - 1).bit_length()
        batch = np.stack([*designs, *[designs[0]] * (size - len(designs))])
        c, r = score(jnp.asarray(batch), *(jnp.asarray(x) for x in fixed))
        return np.asarray(c, dtype=float)[: len(designs)], np.asarray(r)[: len(designs)]

    def now_scores(rep: _Replicates):
        c = np.all(now[None] == rep.truth.astype(bool), axis=(1, 2)).astype(float)
        r = np.sum((now[None].astype(float) - rep.truth) * rep.effect[:, None, :], axis=(1, 2))
        return c, r

    before = {key: now_scores(rep) for key, rep in sets.items()}
    p_now = before["report"][0].mean()
    regret_now = before["report"][1].mean()
    rows, best = [], []
    planned_h: list[np.ndarray] = []
    lineup = base
    for step in range(pieces_ahead):
        candidates = _swaps(lineup, movable, (lambda a: sides[a]) if sides else (lambda a: ""))
        designs = [
            np.concatenate([*planned_h, d @ piece_rows(belief, b)], axis=0) for _, b in candidates
        ]
        scored = {key: evaluate(rep, designs, step + 1) for key, rep in sets.items()}
        c_sel, r_sel = scored["select"]
        order = np.lexsort((r_sel.mean(1), -c_sel.mean(1)))
        c, r = scored["report"]
        c0, r0 = before["report"]
        rerow = c[0]
        for rank, ci in enumerate(order, start=1):
            swap, lineup_c = candidates[ci]
            row = {"piece": step + 1, "rank": rank}
            row.update(
                zip(
                    ("athlete_id", "boat_a", "other_id", "boat_b"),
                    swap or ("", "", "", ""),
                    strict=True,
                )
            )
            row.update({f"lineup_{b.name}": " ".join(b.crew) for b in lineup_c})
            row.update(_summary(c[ci], r[ci], c0, r0, rerow))
            rows.append(row)
        win = int(order[0])
        lineup = candidates[win][1]
        best.append(lineup)
        planned_h.append(designs[win][-(boats - 1) :])
        before = {key: (scored[key][0][win], scored[key][1][win]) for key in sets}
    table = pd.DataFrame(rows)
    return SeatPlan(
        table=table,
        k=k,
        groups=chosen_groups,
        best=tuple(best),
        p_now=float(p_now),
        p_now_mcse=float(np.sqrt(p_now * (1 - p_now) / replicates)),
        regret_now_s=float(regret_now),
        replicates=replicates,
    )


def _paired(x, y) -> tuple[float, float]:
    """mean(x − y) and its Monte Carlo standard error, replicates paired."""
    diff = x - y
    return float(diff.mean()), float(diff.std(ddof=1) / np.sqrt(len(diff)))


def _summary(correct, regret, correct0, regret0, rerow) -> dict[str, float]:
    reps = len(correct)
    p, p0 = correct.mean(), correct0.mean()
    gain, gain_mcse = _paired(correct, correct0)
    over, over_mcse = _paired(correct, rerow)
    drop, drop_mcse = _paired(regret0, regret)
    return {
        "p_correct_before": p0,
        "p_correct_before_mcse": np.sqrt(p0 * (1 - p0) / reps),
        "p_correct_after": p,
        "p_correct_after_mcse": np.sqrt(p * (1 - p) / reps),
        "gain": gain,
        "gain_mcse": gain_mcse,
        "gain_over_rerow": over,
        "gain_over_rerow_mcse": over_mcse,
        "regret_before_s": regret0.mean(),
        "regret_after_s": regret.mean(),
        "regret_after_mcse_s": regret.std(ddof=1) / np.sqrt(reps),
        "regret_reduction_s": drop,
        "regret_reduction_mcse_s": drop_mcse,
    }


def _lineup_text(boats) -> str:
    return "; ".join(f"{b.name} = {' '.join(b.crew)}" for b in boats)


def format_plan(plan: SeatPlan) -> str:
    """Terminal text: who is in contention, the selection now, and per planned piece the best
    swap and its gain in words (or that no swap is expected to change the selection)."""
    k = plan.k
    per = "" if list(plan.groups) == ["all"] else " per side"
    lines = [
        f"next piece: P(correct top-{k} selection{per}), {plan.replicates} preposterior "
        "replicates, Gaussian update of the posterior (bow first)"
    ]
    named = [
        f"{g if g != 'all' else ''} {', '.join(m) or 'none'}".strip()
        for g, m in plan.groups.items()
    ]
    lines.append("in contention: " + "; ".join(named))
    lines.append(
        f"now: P(correct) {plan.p_now:.2f} ± {plan.p_now_mcse:.2f}, expected regret "
        f"{plan.regret_now_s:.2f} s per 2000 m"
    )
    t = plan.table
    for step, boats in enumerate(plan.best, start=1):
        top = t[(t.piece == step) & (t["rank"] == 1)].iloc[0]
        what = (
            f"swap {top.athlete_id} ({top.boat_a}) with {top.other_id} ({top.boat_b})"
            if top.athlete_id
            else "re-row the lineups as they are"
        )
        lines.append(f"piece {step}: {what}: {_lineup_text(boats)}")
        lines.append(
            f"  P(correct) {top.p_correct_before:.2f} -> {top.p_correct_after:.2f} ± "
            f"{top.p_correct_after_mcse:.2f} ({top.gain:+.3f} ± {top.gain_mcse:.3f}; "
            f"{top.gain_over_rerow:+.3f} ± {top.gain_over_rerow_mcse:.3f} over re-rowing); "
            f"expected regret {top.regret_before_s:.2f} -> {top.regret_after_s:.2f} s"
        )
        if not top.gain > GAIN_MCSE * top.gain_mcse:
            who = ", ".join(a for m in plan.groups.values() for a in m) or "none in contention"
            lines.append(
                f"  no swap among these athletes is expected to change the selection: the best "
                f"gain {top.gain:+.3f} is within {GAIN_MCSE:g} Monte Carlo errors "
                f"({top.gain_mcse:.3f}) of none ({who})"
            )
        elif top.athlete_id and not top.gain_over_rerow > GAIN_MCSE * top.gain_over_rerow_mcse:
            lines.append(
                "  the gain is the extra piece's, not the swap's: re-rowing the lineups as they "
                "are does as well within Monte Carlo error"
            )
    return "\n".join(lines)
