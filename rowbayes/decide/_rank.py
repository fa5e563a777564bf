"""``rowbayes rank``'s stages: metric draws → rank probabilities → verdicts and notes → the
seed's point DRI beside them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .._errors import InputError
from ..infer import NOT_MEASURED, VERDICTS
from ._metric import MetricDraws, athlete_dri, gate_warning, metric_draws
from ._probabilities import Ranking, rank_probabilities

__all__ = ["RankResult", "rank_table", "format_ranking", "rankability_reading", "UNSURE"]

#: P(i better than j) in this range: the posterior cannot order the pair.
UNSURE = (0.2, 0.8)


@dataclass(frozen=True)
class RankResult:
    """What ``rowbayes rank`` reports.

    Attributes
    ----------
    metric : the metric's draws (:class:`~rowbayes.decide.MetricDraws`).
    ranking : the rank probabilities (:class:`~rowbayes.decide.Ranking`).
    table : one row per athlete, best expected rank first: :meth:`Ranking.table`'s columns,
        then ``verdict`` (the worst verdict of the parameters the metric rests on; "" when the
        file has none) and, where the DRI could be computed, ``dri_mean`` and ``dri_rank``.
    pairwise : one row per ordered pair: :meth:`Ranking.pairwise_table`'s columns and, with
        the DRI, ``dri_better`` (the DRI ranks the athlete above the other) and
        ``dri_overconfident`` (it does, but the posterior cannot order the pair:
        P(better) within :data:`UNSURE`).
    notes : WARNING (a failed diagnostics gate) and NOTE lines, in words.
    dri_reason : why the DRI comparison is missing ("" when it is there).
    top_k : the k of the table's ``p_top{k}`` column.
    """

    metric: MetricDraws
    ranking: Ranking
    table: pd.DataFrame
    pairwise: pd.DataFrame
    notes: tuple[str, ...]
    dri_reason: str
    top_k: int

    @property
    def dri_overconfident(self) -> pd.DataFrame:
        """Pairs the DRI orders that the posterior cannot, each once (the DRI's better first)."""
        if "dri_overconfident" not in self.pairwise:
            return self.pairwise.iloc[:0]
        return self.pairwise[self.pairwise.dri_overconfident & self.pairwise.dri_better]


def rank_table(
    tree,
    metric: str = "seconds_lost",
    *,
    rate_spm: float | None = None,
    lower_is_better: bool | None = None,
    features: pd.DataFrame | None = None,
    top_k: int = 3,
    source: str | None = None,
) -> RankResult:
    """Rank the athletes of a posterior file on ``metric`` (see
    :func:`~rowbayes.decide.metric_draws` for the metrics and the reference condition).

    Rank 1 is the best: the smallest seconds lost (or the metric's better direction, stated in
    ``RankResult.metric.better``). Raises :class:`~rowbayes._errors.InputError` for a file
    without athletes, an unknown metric or a reference condition the simulator refuses.
    """
    m = metric_draws(
        tree,
        metric,
        rate_spm=rate_spm,
        lower_is_better=lower_is_better,
        features=features,
        source=source,
    )
    if m.invalid:
        bad = np.isnan(m.values).reshape(-1, len(m.athletes)).sum(axis=0)
        worst = int(np.argmax(bad))
        raise InputError(
            f"{m.invalid} of {m.values.size} athlete-draws have no steady stroke at "
            f"{m.reference.get('stroke_rate_spm', 0):g} spm (most: {m.athletes[worst]}, "
            f"{bad[worst]} draws): their parameters lie where the boat cannot hold that rate, "
            "which for a parameter the data do not measure is the prior's far tail",
            path=source,
            fix="rank a fit that passed the diagnostics gate, or choose another --rate or --metric",
        )
    if not np.isfinite(m.values).all():
        raise InputError(f"metric {m.name} is not finite for every athlete", path=source)
    ranking = rank_probabilities(m.values, m.athletes, lower_is_better=m.lower_is_better)
    table = ranking.table(top_k)
    pairwise = ranking.pairwise_table()
    verdicts = _verdicts(tree, m)
    table["verdict"] = table.athlete_id.map(verdicts).fillna("") if verdicts else ""
    notes = _verdict_notes(tree, m)
    gate = gate_warning(tree, "rank probabilities")
    if gate:
        notes.insert(0, gate)
    if m.point:
        notes.append(
            f"NOTE: {m.name} is a point value per athlete: its ranks look certain only because "
            "it carries no uncertainty; compare the posterior's ranks (e.g. --metric "
            "seconds_lost)"
        )
    dri_reason = ""
    if m.name != "dri":
        dri, dri_reason = athlete_dri(tree, features)
        if dri is not None and not set(m.athletes) <= set(dri.index):
            dri, dri_reason = None, "the features table lacks some of the posterior's athletes"
        if dri is not None:
            _add_dri(table, pairwise, dri, m.athletes)
    return RankResult(m, ranking, table, pairwise, tuple(notes), dri_reason, top_k)


def _verdict_table(tree) -> pd.DataFrame | None:
    if "identifiability" not in tree.children:
        return None
    ds = tree["identifiability"].to_dataset()
    if "verdict" not in ds:
        return None
    return ds["verdict"].to_dataframe().reset_index()[["parameter", "athlete", "verdict"]]


def _verdicts(tree, m: MetricDraws) -> dict[str, str]:
    """athlete -> the worst verdict (in :data:`VERDICTS` order) of the metric's parameters."""
    v = _verdict_table(tree)
    if v is None or not m.parameters:
        return {}
    v = v[v.parameter.isin(m.parameters) & v.verdict.isin(VERDICTS)]
    worst = v.assign(order=v.verdict.map(VERDICTS.index)).groupby("athlete").order.max()
    return {str(a): VERDICTS[int(i)] for a, i in worst.items()}


def _verdict_notes(tree, m: MetricDraws) -> list[str]:
    """NOTE lines for the parameters the metric rests on that the verdicts mark ``prior`` or
    ``fragile``: then rank probabilities near uniform are the honest answer."""
    if not m.parameters:
        return []
    v = _verdict_table(tree)
    if v is None:
        return [
            f"NOTE: the file holds no identifiability verdicts: whether the sensors measure "
            f"{', '.join(m.parameters)} is not known here"
        ]
    bad = v[v.parameter.isin(m.parameters) & v.verdict.isin(NOT_MEASURED)]
    if bad.empty:
        return []
    n = len(m.athletes)
    athletes = [a for a in m.athletes if a in set(bad.athlete.astype(str))]
    params = [p for p in m.parameters if p in set(bad.parameter)]
    kinds = "/".join(k for k in NOT_MEASURED if k in set(bad.verdict))
    what = m.name.replace("_", " ")
    if 2 * len(athletes) >= n:
        return [
            f"NOTE: {what} rests on {', '.join(params)}, which the sensors do not measure for "
            f"{len(athletes)}/{n} athletes (verdict {kinds}): rank probabilities near uniform "
            "are the honest answer, and any order shown is the prior's, not the athletes'"
        ]
    shown = ", ".join(athletes[:5]) + (", ..." if len(athletes) > 5 else "")
    return [
        f"NOTE: for {len(athletes)}/{n} athletes ({shown}) {what} rests on "
        f"{', '.join(params)}, which the sensors do not measure for them (verdict {kinds}): "
        "their ranks are the prior's"
    ]


def _add_dri(table: pd.DataFrame, pairwise: pd.DataFrame, dri: pd.Series, athletes) -> None:
    """The seed's point ranking beside the posterior's: DRI per athlete and its rank (1 =
    the least disturbance), and per pair whether the DRI orders it and the posterior cannot."""
    table["dri_mean"] = table.athlete_id.map(dri).astype(float)
    rank = dri.loc[list(athletes)].rank(method="min")
    table["dri_rank"] = table.athlete_id.map(rank).astype(int)
    a = pairwise.athlete_id.map(dri).to_numpy(float)
    b = pairwise.other_id.map(dri).to_numpy(float)
    lo, hi = UNSURE
    pairwise["dri_better"] = a < b
    pairwise["dri_overconfident"] = (a != b) & pairwise.p_better.between(lo, hi).to_numpy()


def format_ranking(result: RankResult, rows: int = 10) -> str:
    """Terminal text: the metric and its direction, the top rows, rankability, the 90 % set
    of candidates for the best, the NOTE lines and the DRI comparison."""
    m, r, t = result.metric, result.ranking, result.table
    k = result.top_k
    lines = [
        f"metric: {m.description} [{m.unit}]; better = {m.better}; rank 1 = best",
    ]
    cols = ["athlete_id", "metric_mean", "metric_lo90", "metric_hi90", "expected_rank"]
    cols += ["rank_lo90", "rank_hi90", "sucra", f"p_top{k}", "p_rank_1", "verdict"]
    cols += [c for c in ("dri_rank",) if c in t]
    shown = t[cols].head(rows)
    lines.append(shown.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    if len(t) > rows:
        lines.append(f"... {len(t) - rows} more athletes in the output file")
    if np.isfinite(r.rankability):
        lines.append(rankability_reading(r.rankability))
    best = r.best_set
    lines.append(
        f"90 % set for rank 1: {len(best)} of {r.n} athletes ({', '.join(best[:8])}"
        f"{', ...' if len(best) > 8 else ''})"
    )
    lines.extend(result.notes)
    if result.dri_reason:
        lines.append(f"seed DRI comparison skipped: {result.dri_reason}")
    elif "dri_overconfident" in result.pairwise:
        over = result.dri_overconfident
        pairs = r.n * (r.n - 1) // 2
        ex = ", ".join(
            f"{row.athlete_id} over {row.other_id} (P={row.p_better:.2f})"
            for row in over.head(3).itertuples()
        )
        lines.append(
            f"seed DRI point ranking: {len(over)} of {pairs} pairs it orders the posterior "
            f"cannot (P(better) within {UNSURE[0]}-{UNSURE[1]})" + (f", e.g. {ex}" if ex else "")
        )
    return "\n".join(lines)


def rankability_reading(share: float) -> str:
    """:func:`~rowbayes.decide.rankability` in words (< 0.2: the athletes cannot be told
    apart; 0.2–0.8: uncertain; > 0.8: clear)."""
    reading = (
        "the posterior cannot tell these athletes apart"
        if share < 0.2
        else "the athletes differ, but many ranks are uncertain"
        if share < 0.8
        else "most ranks are clear"
    )
    return (
        f"rankability {share:.2f}: {100 * share:.0f} % of the metric's variance is between "
        f"athletes, {100 * (1 - share):.0f} % is posterior uncertainty ({reading})"
    )
