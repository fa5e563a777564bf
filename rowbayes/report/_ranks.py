"""Figures of a ranking: rank-probability heat map, forest plot of the metric, pairwise
probability matrix. Athletes are ordered by expected rank, the best at the top."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._figures import _pyplot, save_figure

__all__ = ["RANK_FIGURES", "rank_heatmap", "metric_forest", "pairwise_matrix", "rank_figures"]

#: File name suffix of each figure (after the output's stem) and what it shows.
RANK_FIGURES = {
    "heatmap": (".rank_heatmap.png", "P(rank = k) per athlete"),
    "forest": (".forest.png", "the metric's posterior mean and 90 % interval per athlete"),
    "pairwise": (".pairwise.png", "P(row athlete better than column athlete)"),
}


def _order(ranking) -> np.ndarray:
    return np.lexsort((np.arange(ranking.n), ranking.expected_rank))


def _size(n: int) -> float:
    return min(max(3.0, 0.28 * n + 1.5), 16.0)


def rank_heatmap(ranking):
    """Heat map of P(rank_i = k): athletes (rows, best expected rank first) by rank (columns,
    1 = best)."""
    plt = _pyplot()
    order = _order(ranking)
    n = ranking.n
    fig, ax = plt.subplots(figsize=(_size(n) + 1.5, _size(n)))
    im = ax.imshow(ranking.rank_prob[order], vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
    ax.set_xticks(range(n), [str(k + 1) for k in range(n)], fontsize=7)
    ax.set_yticks(range(n), [ranking.athletes[i] for i in order], fontsize=7)
    ax.set_xlabel("rank (1 = best)")
    ax.set_ylabel("athlete")
    ax.set_title(f"rank probabilities (uniform = {1 / n:.2g})")
    fig.colorbar(im, ax=ax, label="P(rank = k)")
    return fig


def metric_forest(ranking, label: str = "metric"):
    """Forest plot: each athlete's posterior mean of the metric and its 90 % interval."""
    plt = _pyplot()
    order = _order(ranking)
    n = ranking.n
    fig, ax = plt.subplots(figsize=(6.5, _size(n)))
    y = np.arange(n)
    mean = ranking.metric_mean[order]
    lo, hi = ranking.metric_lo90[order], ranking.metric_hi90[order]
    ax.errorbar(mean, y, xerr=[mean - lo, hi - mean], fmt="o", ms=4, capsize=2)
    ax.set_yticks(y, [ranking.athletes[i] for i in order], fontsize=7)
    ax.invert_yaxis()
    better = "lower" if ranking.lower_is_better else "higher"
    ax.set_xlabel(f"{label} (better = {better}); mean and 90 % interval")
    ax.grid(axis="x", alpha=0.3)
    return fig


def pairwise_matrix(ranking):
    """P(row athlete better than column athlete), athletes in expected-rank order."""
    plt = _pyplot()
    order = _order(ranking)
    n = ranking.n
    fig, ax = plt.subplots(figsize=(_size(n) + 1.5, _size(n)))
    im = ax.imshow(ranking.better[np.ix_(order, order)], vmin=0, vmax=1, cmap="RdBu_r")
    names = [ranking.athletes[i] for i in order]
    ax.set_xticks(range(n), names, fontsize=7, rotation=90)
    ax.set_yticks(range(n), names, fontsize=7)
    ax.set_title("P(row better than column)")
    fig.colorbar(im, ax=ax, label="probability")
    return fig


def rank_figures(ranking, stem: str | Path, label: str = "metric") -> list[Path]:
    """Write the three figures as PNGs named ``stem`` + :data:`RANK_FIGURES`' suffixes
    (atomically, replacing any old ones); returns their paths."""
    stem = Path(stem)
    draw = {
        "heatmap": lambda: rank_heatmap(ranking),
        "forest": lambda: metric_forest(ranking, label),
        "pairwise": lambda: pairwise_matrix(ranking),
    }
    paths = []
    for key, figure in draw.items():
        paths.append(stem.with_name(stem.name + RANK_FIGURES[key][0]))
        save_figure(figure(), paths[-1])
    return paths
