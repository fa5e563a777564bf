"""Rank probabilities from posterior draws, each with its Monte Carlo standard error.

In every posterior draw the athletes are ranked by the metric (rank 1 = best); the rank
probabilities, pairwise probabilities, top-k probabilities, expected ranks and SUCRA are means
of indicators over the draws. A mean's Monte Carlo standard error is sd / √ESS, with the ESS of
the draws themselves (``arviz_stats.ess(method="mean")`` over their chain and draw structure,
capped at the number of draws), not the raw draw count: for a probability p that is
√(p(1 − p) / ESS), and 0 when the indicator never changes (p = 0 or 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["Ranking", "rank_probabilities", "rankability", "mean_mcse", "BEST_SET_MASS"]

#: Probability mass of the reported set of candidates for the best (:attr:`Ranking.best_set`).
BEST_SET_MASS = 0.9
#: Central interval of the rank and metric intervals.
INTERVAL = 0.9


def mean_mcse(x) -> tuple[np.ndarray, np.ndarray]:
    """Mean over draws and its Monte Carlo standard error, for draws ``x`` [chain, draw, ...].

    MCSE = sd / √ESS with ESS the ``arviz_stats`` "mean" ESS of each trailing element's draws
    (capped at chain × draw); 0 for an element whose draws are all equal.
    """
    import arviz_stats

    x = np.asarray(x, dtype=float)
    chains, draws = x.shape[:2]
    flat = x.reshape(chains, draws, -1)
    mean = flat.mean(axis=(0, 1))
    sd = flat.std(axis=(0, 1))
    mcse = np.zeros_like(mean)
    moving = np.flatnonzero(sd > 0)
    if moving.size:
        if chains * draws < 4:  # too few draws for an ESS: none is claimed
            mcse[moving] = np.nan
        else:
            ess = np.asarray(arviz_stats.ess(flat[:, :, moving], method="mean"), dtype=float)
            ess = np.minimum(np.where(np.isfinite(ess) & (ess > 0), ess, np.nan), chains * draws)
            mcse[moving] = sd[moving] / np.sqrt(ess)
    return mean.reshape(x.shape[2:]), mcse.reshape(x.shape[2:])


def _mean_only(x) -> tuple[np.ndarray, np.ndarray]:
    mean = np.asarray(x, dtype=float).mean(axis=(0, 1))
    return mean, np.full_like(mean, np.nan)


def rankability(draws) -> float:
    """Share of the metric's variance that is between athletes rather than posterior
    uncertainty: var(posterior means) / (var(posterior means) + mean(posterior variances)),
    over athletes, for draws [chain, draw, athlete]. Near 0: the posterior cannot tell the
    athletes apart (rank probabilities near uniform); near 1: their ranks are nearly certain.
    NaN when the metric does not vary at all."""
    x = np.asarray(draws, dtype=float).reshape(-1, np.shape(draws)[-1])
    between = float(np.var(x.mean(axis=0)))
    within = float(np.mean(x.var(axis=0)))
    total = between + within
    return between / total if total > 0 else float("nan")


@dataclass(frozen=True)
class Ranking:
    """Rank probabilities of a cohort; rank 1 is the best. Arrays are indexed by athlete
    (the order of ``athletes``) and, where there is a second axis, by rank k = 1..N or by the
    other athlete; every ``*_mcse`` is the Monte Carlo standard error of the array it names.

    Attributes
    ----------
    athletes, lower_is_better : the athletes and the metric's direction.
    rank_prob : P(rank_i = k) [athlete, rank]; rows and columns sum to one.
    cumulative : P(rank_i ≤ k) [athlete, rank], i.e. P(i in the top k) (the running sum
        of ``rank_prob``; :meth:`p_top` gives one column with its MCSE).
    expected_rank : E[rank_i]; rank_lo90, rank_hi90 : the central 90 % interval of rank_i
        (the ranks where its cumulative probability reaches 0.05 and 0.95).
    sucra : surface under the cumulative ranking curve, (N − E[rank]) / (N − 1): 1 = surely
        the best, 0 = surely the worst.
    better : P(i better than j) [athlete, athlete]; better + betterᵀ = 1 off the diagonal
        (NaN on it).
    metric_mean, metric_lo90, metric_hi90 : the metric's posterior mean and 90 % interval.
    rankability : :func:`rankability` of the draws.
    ranks : every draw's ranks [chain, draw, athlete] (1 = best).
    """

    athletes: tuple[str, ...]
    lower_is_better: bool
    rank_prob: np.ndarray
    rank_prob_mcse: np.ndarray
    expected_rank: np.ndarray
    expected_rank_mcse: np.ndarray
    rank_lo90: np.ndarray
    rank_hi90: np.ndarray
    sucra: np.ndarray
    sucra_mcse: np.ndarray
    better: np.ndarray
    better_mcse: np.ndarray
    metric_mean: np.ndarray
    metric_mean_mcse: np.ndarray
    metric_lo90: np.ndarray
    metric_hi90: np.ndarray
    rankability: float
    ranks: np.ndarray

    @property
    def n(self) -> int:
        return len(self.athletes)

    @property
    def draws(self) -> int:
        """The number of posterior draws (chains × draws per chain)."""
        return int(self.ranks.shape[0] * self.ranks.shape[1])

    @property
    def cumulative(self) -> np.ndarray:
        return np.cumsum(self.rank_prob, axis=1)

    def p_top(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """P(i in the top k) [athlete] and its MCSE (computed on demand: an ESS per athlete)."""
        if self.ranks.size == 0:
            raise ValueError("this Ranking was read from its tables and has no rank draws")
        k = min(max(int(k), 1), self.n)
        return mean_mcse(self.ranks <= k)

    @property
    def best_set(self) -> tuple[str, ...]:
        """The fewest athletes whose probabilities of being the best sum to at least
        :data:`BEST_SET_MASS` (most probable first): a 90 % set of candidates for rank 1."""
        order = np.argsort(-self.rank_prob[:, 0], kind="stable")
        mass = np.cumsum(self.rank_prob[order, 0])
        size = int(np.searchsorted(mass, BEST_SET_MASS - 1e-12) + 1)
        return tuple(self.athletes[i] for i in order[: min(size, self.n)])

    def table(self, top_k: int = 3) -> pd.DataFrame:
        """One row per athlete, best expected rank first: ``athlete_id, metric_mean,
        metric_mean_mcse, metric_lo90, metric_hi90, expected_rank, expected_rank_mcse,
        rank_lo90, rank_hi90, sucra, sucra_mcse, p_top{k}, p_top{k}_mcse, p_rank_1,
        p_rank_1_mcse, ..., p_rank_N, p_rank_N_mcse``."""
        top, top_mcse = self.p_top(top_k)
        cols = {
            "athlete_id": list(self.athletes),
            "metric_mean": self.metric_mean,
            "metric_mean_mcse": self.metric_mean_mcse,
            "metric_lo90": self.metric_lo90,
            "metric_hi90": self.metric_hi90,
            "expected_rank": self.expected_rank,
            "expected_rank_mcse": self.expected_rank_mcse,
            "rank_lo90": self.rank_lo90,
            "rank_hi90": self.rank_hi90,
            "sucra": self.sucra,
            "sucra_mcse": self.sucra_mcse,
            f"p_top{top_k}": top,
            f"p_top{top_k}_mcse": top_mcse,
        }
        for k in range(self.n):
            cols[f"p_rank_{k + 1}"] = self.rank_prob[:, k]
            cols[f"p_rank_{k + 1}_mcse"] = self.rank_prob_mcse[:, k]
        df = pd.DataFrame(cols)
        order = np.lexsort((np.arange(self.n), self.expected_rank))
        return df.iloc[order].reset_index(drop=True)

    @classmethod
    def from_tables(
        cls,
        table: pd.DataFrame,
        pairwise: pd.DataFrame,
        lower_is_better: bool,
        *,
        source: str | None = None,
        pairwise_source: str | None = None,
    ) -> Ranking:
        """The Ranking that :meth:`table` and :meth:`pairwise_table` wrote (``rowbayes rank``'s
        two files, in any row order), for figures and reports. The draws are not in the
        tables: ``ranks`` is empty [0, 0, N] (so :meth:`p_top` is unavailable), ``rankability``
        is NaN and an MCSE column that is absent reads as NaN. Raises
        :class:`~rowbayes._errors.InputError` naming ``source`` / ``pairwise_source`` and the
        column for a table that is not one of these."""
        from .._errors import InputError

        need = ["athlete_id", "metric_mean", "metric_lo90", "metric_hi90", "expected_rank"]
        need += ["rank_lo90", "rank_hi90", "sucra"]
        n = len(table)
        need += [f"p_rank_{k + 1}" for k in range(n)]
        fix = "give the files `rowbayes rank` wrote"
        for name, frame, cols in (
            (source, table, need),
            (pairwise_source, pairwise, ["athlete_id", "other_id", "p_better"]),
        ):
            missing = [c for c in cols if c not in frame.columns]
            if missing:
                raise InputError(f"not a ranks table: no column {missing[0]}", path=name, fix=fix)
        if n == 0:
            raise InputError("the ranks table has no athletes", path=source, fix=fix)
        athletes = tuple(str(a) for a in table["athlete_id"])
        if len(set(athletes)) != n:
            raise InputError("an athlete is listed twice", path=source, column="athlete_id")

        def numbers(frame, col, name):
            x = pd.to_numeric(frame[col], errors="coerce").to_numpy(float)
            if not np.isfinite(x).all():
                row = int(np.argmax(~np.isfinite(x)))
                raise InputError(f"data row {row + 1}: not a number", path=name, column=col)
            return x

        def optional(col):  # an MCSE: NaN where none was claimed
            if col not in table.columns:
                return np.full(n, np.nan)
            return pd.to_numeric(table[col], errors="coerce").to_numpy(float)

        rank_prob = np.stack([numbers(table, f"p_rank_{k + 1}", source) for k in range(n)], 1)
        rank_mcse = np.stack([optional(f"p_rank_{k + 1}_mcse") for k in range(n)], 1)
        index = {a: i for i, a in enumerate(athletes)}
        better = np.full((n, n), np.nan)
        better_mcse = np.full((n, n), np.nan)
        p = numbers(pairwise, "p_better", pairwise_source)
        p_mcse = (
            pd.to_numeric(pairwise["p_better_mcse"], errors="coerce").to_numpy(float)
            if "p_better_mcse" in pairwise.columns
            else np.full(len(pairwise), np.nan)
        )
        for a, b, v, e in zip(
            pairwise["athlete_id"].astype(str), pairwise["other_id"].astype(str), p, p_mcse
        ):
            if a not in index or b not in index:
                raise InputError(
                    f"pair {a}, {b}: an athlete the ranks table does not list",
                    path=pairwise_source,
                    fix="give the pairwise file written beside the ranks table",
                )
            better[index[a], index[b]], better_mcse[index[a], index[b]] = v, e
        off = ~np.eye(n, dtype=bool)
        if np.isnan(better[off]).any():
            i, j = np.argwhere(np.isnan(better) & off)[0]
            raise InputError(
                f"no row for the pair {athletes[i]}, {athletes[j]}",
                path=pairwise_source,
                fix="give the pairwise file written beside the ranks table",
            )
        return cls(
            athletes=athletes,
            lower_is_better=bool(lower_is_better),
            rank_prob=rank_prob,
            rank_prob_mcse=rank_mcse,
            expected_rank=numbers(table, "expected_rank", source),
            expected_rank_mcse=optional("expected_rank_mcse"),
            rank_lo90=numbers(table, "rank_lo90", source).astype(int),
            rank_hi90=numbers(table, "rank_hi90", source).astype(int),
            sucra=numbers(table, "sucra", source),
            sucra_mcse=optional("sucra_mcse"),
            better=better,
            better_mcse=better_mcse,
            metric_mean=numbers(table, "metric_mean", source),
            metric_mean_mcse=optional("metric_mean_mcse"),
            metric_lo90=numbers(table, "metric_lo90", source),
            metric_hi90=numbers(table, "metric_hi90", source),
            rankability=float("nan"),
            ranks=np.zeros((0, 0, n), dtype=np.int32),
        )

    def pairwise_table(self) -> pd.DataFrame:
        """One row per ordered pair (i, j), i ≠ j: ``athlete_id, other_id, p_better``
        (P(i better than j)) and ``p_better_mcse``."""
        i, j = np.nonzero(~np.eye(self.n, dtype=bool))
        ids = np.asarray(self.athletes, dtype=object)
        return pd.DataFrame(
            {
                "athlete_id": ids[i],
                "other_id": ids[j],
                "p_better": self.better[i, j],
                "p_better_mcse": self.better_mcse[i, j],
            }
        )


def rank_probabilities(
    draws, athletes=None, *, lower_is_better: bool = True, seed: int = 0, mcse: bool = True
) -> Ranking:
    """Rank the athletes in every posterior draw and summarise the ranks.

    Parameters
    ----------
    draws : float array [chain, draw, athlete]: the metric's value per draw and athlete
        (finite).
    athletes : athlete ids; default ``"0"``, ``"1"``, ...
    lower_is_better : rank 1 goes to the smallest value (default) or to the largest.
    seed : PRNG seed of the tie-breaking: athletes with equal values in a draw (a point
        metric, a shared value) get their ranks in a random order, so each tie counts as a
        coin flip, not as a win for the first-listed athlete.
    mcse : compute the Monte Carlo standard errors (an ESS per probability, most of the
        time taken); False leaves them NaN, for studies over many replicates.

    Examples
    --------
    >>> import numpy as np
    >>> r = rank_probabilities(np.array([[[0.0, 1.0], [0.0, 1.0], [2.0, 1.0], [0.0, 1.0]]]))
    >>> r.rank_prob[0].tolist(), float(r.better[0, 1])
    ([0.75, 0.25], 0.75)
    """
    x = np.asarray(draws, dtype=float)
    if x.ndim != 3:
        raise ValueError(f"draws have shape {x.shape}; expected [chain, draw, athlete]")
    chains, per_chain, n = x.shape
    if n == 0 or chains * per_chain == 0:
        raise ValueError("no athletes or no draws to rank")
    if not np.isfinite(x).all():
        raise ValueError("draws are not all finite")
    athletes = tuple(str(a) for a in (range(n) if athletes is None else athletes))
    if len(athletes) != n:
        raise ValueError(f"{len(athletes)} athlete ids for {n} athletes")
    key = x if lower_is_better else -x
    tie = np.random.default_rng(seed).random(x.shape)
    order = np.lexsort((tie, key), axis=-1)
    ranks = np.empty(x.shape, dtype=np.int32)
    np.put_along_axis(ranks, order, np.arange(1, n + 1, dtype=np.int32), axis=-1)

    summary = mean_mcse if mcse else _mean_only
    onehot = ranks[..., None] == np.arange(1, n + 1)  # [chain, draw, athlete, rank]
    rank_prob, rank_prob_mcse = summary(onehot)
    cumulative = np.cumsum(rank_prob, axis=1)
    expected, expected_mcse = summary(ranks)
    upper = np.triu_indices(n, 1)
    p_up, p_up_mcse = summary(ranks[..., upper[0]] < ranks[..., upper[1]])
    better = np.full((n, n), np.nan)
    better_mcse = np.full((n, n), np.nan)
    better[upper], better_mcse[upper] = p_up, p_up_mcse
    better[upper[::-1]], better_mcse[upper[::-1]] = 1.0 - p_up, p_up_mcse
    tail = (1.0 - INTERVAL) / 2
    lo = 1 + np.argmax(cumulative >= tail - 1e-12, axis=1)
    hi = 1 + np.argmax(cumulative >= 1.0 - tail - 1e-12, axis=1)
    scale = max(n - 1, 1)
    metric_mean, metric_mcse = summary(x)
    q = np.quantile(x.reshape(-1, n), [tail, 1.0 - tail], axis=0)
    return Ranking(
        athletes=athletes,
        lower_is_better=lower_is_better,
        rank_prob=rank_prob,
        rank_prob_mcse=rank_prob_mcse,
        expected_rank=expected,
        expected_rank_mcse=expected_mcse,
        rank_lo90=lo,
        rank_hi90=hi,
        sucra=(n - expected) / scale if n > 1 else np.ones(n),
        sucra_mcse=expected_mcse / scale,
        better=better,
        better_mcse=better_mcse,
        metric_mean=metric_mean,
        metric_mean_mcse=metric_mcse,
        metric_lo90=q[0],
        metric_hi90=q[1],
        rankability=rankability(x),
        ranks=ranks,
    )
