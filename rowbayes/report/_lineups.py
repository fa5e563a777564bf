"""Figure of a lineup search: P(lineup is the best) per lineup, with its MCSE, beside the
expected time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._figures import _pyplot, save_figure

__all__ = ["LINEUP_FIGURE", "lineup_bars", "lineup_figure"]

#: File name suffix of the figure (after the output's stem).
LINEUP_FIGURE = ".p_best.png"


def lineup_bars(table, boat: str | None = None):
    """Horizontal bars of P(best) ± 2 MCSE for the lineups of ``table`` (``rowbayes lineup``'s:
    ``LineupResult.table`` or its file; least expected time at the top), each labelled with
    its seats (bow first) and expected 2000 m time; ``boat`` names the class in the title."""
    plt = _pyplot()
    t = table
    seats = [c for c in t.columns if c.startswith("seat_")]
    labels = [
        f"{'-'.join(str(a) for a in row[seats])}  {row.expected_time_s:.1f} s"
        for _, row in t.iterrows()
    ]
    n = len(t)
    fig, ax = plt.subplots(figsize=(7.5, min(max(2.5, 0.35 * n + 1.2), 14.0)))
    y = np.arange(n)
    err = 2.0 * np.nan_to_num(t.p_best_mcse.to_numpy(float))
    ax.barh(y, t.p_best, xerr=err, color="tab:blue", capsize=2)
    ax.set_yticks(y, labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(0.0, min(1.0, float((t.p_best + err).max()) * 1.15 + 0.02))
    ax.set_xlabel("P(lineup is the best) ± 2 MCSE")
    what = f"{boat} lineups" if boat else "lineups"
    ax.set_title(f"{what} (seats bow to stroke; expected time)", fontsize=9)
    fig.tight_layout()
    return fig


def lineup_figure(result, stem: str | Path) -> Path:
    """Write :func:`lineup_bars` as ``stem`` + :data:`LINEUP_FIGURE` (atomically)."""
    stem = Path(stem)
    path = stem.with_name(stem.name + LINEUP_FIGURE)
    save_figure(lineup_bars(result.table, result.boat), path)
    return path
