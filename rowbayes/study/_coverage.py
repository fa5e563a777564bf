"""Coverage of a fit's intervals on a cohort with known truth, by identifiability verdict."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..infer import NOT_MEASURED
from ._sbc import binomial_range

__all__ = ["truth_coverage", "FLAGGED"]

#: Verdicts under which a value is not reported as measured: their intervals only have to
#: cover at least at the nominal rate (wide and honest), not inside the binomial range.
FLAGGED = NOT_MEASURED


def truth_coverage(
    summary: pd.DataFrame,
    truth: pd.DataFrame,
    *,
    prob: float = 0.90,
    level: float = 0.99,
) -> pd.DataFrame:
    """How often a fit's central ``prob`` intervals cover the truth, per parameter and verdict
    group.

    Parameters
    ----------
    summary : DataFrame
        A fit's summary (:attr:`rowbayes.infer.Fit.summary`): ``parameter``, ``athlete``,
        ``verdict`` and the interval columns ``q05`` / ``q95`` (for ``prob = 0.9``).
    truth : DataFrame
        Indexed by athlete id, one column per parameter on the natural scale. Parameters
        without a column are skipped.
    prob : float
        The intervals' probability.
    level : float
        Probability of the binomial range of the covered count at nominal ``prob``.

    Returns
    -------
    DataFrame
        One row per parameter and group (``measured``: identified or weak; ``flagged``:
        prior or fragile): ``athletes``, ``covered``, ``expected_lo``, ``expected_hi`` (the
        central ``level`` range) and ``ok``: inside the range where measured, at least its
        lower end where flagged.
    """
    lo_name = f"q{round(50 * (1 - prob)):02d}"
    hi_name = f"q{round(50 * (1 + prob)):02d}"
    rows = summary[summary["athlete"].astype(str) != ""]
    rows = rows[rows["parameter"].isin(truth.columns)]
    value = np.array(
        [truth.at[a, p] for a, p in zip(rows["athlete"].astype(str), rows["parameter"])]
    )
    frame = rows.assign(
        truth=value,
        covered=(rows[lo_name].to_numpy() <= value) & (value <= rows[hi_name].to_numpy()),
        group=rows["verdict"].isin(FLAGGED).map({True: "flagged", False: "measured"}),
    )
    out = []
    for (name, group), g in frame.groupby(["parameter", "group"], sort=False):
        lo, hi = binomial_range(len(g), prob, level)
        covered = int(g["covered"].sum())
        out.append(
            {
                "parameter": name,
                "group": group,
                "verdicts": ",".join(sorted(set(g["verdict"]))),
                "athletes": len(g),
                "covered": covered,
                "expected_lo": lo,
                "expected_hi": hi,
                "ok": lo <= covered <= hi if group == "measured" else covered >= lo,
            }
        )
    return pd.DataFrame(out)
