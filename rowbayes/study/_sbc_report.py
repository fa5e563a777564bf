"""Tables, plots and summaries of a simulation-based calibration study (``rowbayes design sbc``)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..infer import ModelSpec
from ._sbc import LEVELS, LOG_LIKELIHOOD, METRIC, binomial_range, pit_uniformity

__all__ = ["coverage_table", "uniformity_table", "replicates_table", "write_sbc_outputs"]

#: A replicate whose largest R-hat exceeds this has not mixed (the fit's gate asks 1.01).
UNCONVERGED_RHAT = 1.05

#: The coverage table's binomial range: the central 99 % of covered counts at nominal rate.
COVERAGE_RANGE = 0.99
#: Rank-uniformity p-values below this read as "not uniform" in the summary.
P_FLAG = 0.01


def _quantities(ranks: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(ranks["quantity"]))


def coverage_table(ranks: pd.DataFrame) -> pd.DataFrame:
    """Per quantity and nominal level: intervals, how many covered the truth, the fraction,
    and the central 99 % binomial range of the count for a calibrated posterior (it treats
    the athletes of one replicate as independent, which they nearly are)."""
    out = []
    for name in _quantities(ranks):
        g = ranks[(ranks["quantity"] == name) & (ranks["rank"] >= 0)]
        for level in LEVELS:
            covered = int(g[f"covered_{round(100 * level)}"].sum())
            lo, hi = binomial_range(len(g), level, COVERAGE_RANGE)
            out.append(
                {
                    "quantity": name,
                    "level": level,
                    "intervals": len(g),
                    "covered": covered,
                    "fraction": covered / len(g) if len(g) else float("nan"),
                    "expected_lo": lo,
                    "expected_hi": hi,
                    "ok": lo <= covered <= hi,
                }
            )
    return pd.DataFrame(out)


def uniformity_table(ranks: pd.DataFrame) -> pd.DataFrame:
    """Per quantity: the chi-square p-value of its PIT values in 10 bins
    (:func:`~rowbayes.study.pit_uniformity`), the ranks' count, the fewest and median kept
    draws, and the median contraction and |z|."""
    out = []
    for name in _quantities(ranks):
        g = ranks[(ranks["quantity"] == name) & (ranks["rank"] >= 0)]
        out.append(
            {
                "quantity": name,
                "ranks": len(g),
                "n_ranks_min": int(g["n_ranks"].min()) if len(g) else 0,
                "n_ranks_median": float(g["n_ranks"].median()) if len(g) else float("nan"),
                "rank_p_value": pit_uniformity(g["pit"].to_numpy()) if len(g) else float("nan"),
                "median_contraction": float(g["contraction"].median()),
                "median_abs_z": float(g["z"].abs().median()),
                "not_finite": int((ranks["quantity"] == name).sum() - len(g)),
            }
        )
    return pd.DataFrame(out)


#: Per-replicate columns of a study through the pipeline (see PipelineReplicates).
LOSSES = ("strokes_lost", "strokes_flagged", "cells_masked")


def replicates_table(ranks: pd.DataFrame) -> pd.DataFrame:
    """Per replicate: divergences, R-hat max, min bulk ESS, the kept draws and, through the
    pipeline, the strokes it lost and flagged and the cells masked."""
    columns = ("divergences", "rhat_max", "ess_min", "n_ranks")
    columns += tuple(c for c in LOSSES if c in ranks.columns)
    return (
        ranks.groupby("replicate", sort=True)
        .agg(**{c: (c, "first") for c in columns})
        .reset_index()
    )


def _pits(ranks: pd.DataFrame) -> dict:
    """Quantity -> its finite PIT values."""
    out = {}
    for name in _quantities(ranks):
        pit = ranks.loc[ranks["quantity"] == name, "pit"].to_numpy(float)
        out[name] = pit[np.isfinite(pit)]
    return out


def _summary(uniformity: pd.DataFrame, coverage: pd.DataFrame, reps: pd.DataFrame) -> dict:
    def entry(name):
        u = uniformity.set_index("quantity").loc[name]
        c = coverage[coverage["quantity"] == name]
        out = {
            "rank_p_value": u["rank_p_value"],
            "coverage": {f"{round(100 * lv)}": f for lv, f in zip(c["level"], c["fraction"])},
            "median_abs_z": u["median_abs_z"],
        }
        if np.isfinite(u["median_contraction"]):
            out["median_contraction"] = u["median_contraction"]
        return out

    names = list(uniformity["quantity"])
    losses = {c: int(reps[c].sum()) for c in LOSSES if c in reps.columns}
    return {
        **({"pipeline_losses": losses} if losses else {}),
        "parameters": {n: entry(n) for n in names if n not in (LOG_LIKELIHOOD, METRIC)},
        "test_quantities": {n: entry(n) for n in names if n in (LOG_LIKELIHOOD, METRIC)},
        "replicates": len(reps),
        "divergences": int(reps["divergences"].sum()),
        "replicates_with_divergences": int((reps["divergences"] > 0).sum()),
        "rhat_max": float(reps["rhat_max"].max()),
        "replicates_unconverged": int((reps["rhat_max"] > UNCONVERGED_RHAT).sum()),
    }


def _markdown(
    summary: dict,
    spec: ModelSpec,
    reps: pd.DataFrame,
    misspecified: bool,
    pipeline=None,
    seconds_per_replicate: float | None = None,
) -> str:
    lines = [
        f"# Simulation-based calibration of {spec.name}",
        "",
        f"{summary['replicates']} replicates drawn from the prior"
        + (
            " of another config than the one fitted (a deliberately mis-specified study)"
            if misspecified
            else ""
        )
        + f", each fitted with NUTS ({int(reps['n_ranks'].median())} draws kept per replicate "
        "for ranks, thinned to its effective sample size). If the fit is calibrated, each "
        "truth's rank among its posterior draws is uniform and each central interval covers "
        "the truth at its nominal rate.",
        "",
    ]
    if pipeline is not None:
        lines += [_pipeline_line(summary, reps, pipeline), ""]
    lines += [
        "| quantity | ranks uniform? (p) | coverage 50 / 80 / 90 / 95 % "
        "| median contraction | median abs z |",
        "|---|---|---|---|---|",
    ]
    for group in ("parameters", "test_quantities"):
        for name, e in summary[group].items():
            p = e["rank_p_value"]
            verdict = "yes" if p >= P_FLAG else "**no**"
            cov = " / ".join(f"{100 * f:.0f}" for f in e["coverage"].values())
            con = e.get("median_contraction")
            lines.append(
                f"| {name} | {verdict} ({p:.2g}) | {cov} | "
                f"{'' if con is None else f'{con:.2f}'} | {e['median_abs_z']:.2f} |"
            )
    bad = [
        n
        for g in ("parameters", "test_quantities")
        for n, e in summary[g].items()
        if e["rank_p_value"] < P_FLAG
    ]
    lines += [""]
    if bad:
        lines.append(
            f"Ranks are not uniform (p < {P_FLAG}) for {', '.join(bad)}: the posterior of these "
            "is biased or too narrow or too wide under this config and design; its intervals "
            "cannot be taken at their stated probability."
        )
    else:
        lines.append(
            f"No quantity's ranks depart from uniform at p < {P_FLAG}: at this number of "
            "replicates the fits look calibrated (a small study detects only large errors)."
        )
    lines += [
        "",
        "Contraction is 1 − posterior variance / prior variance on the sampling scale: near 1 "
        "the design's data pin the parameter down, near 0 the answer is the prior's. "
        "|z| above 2 in many replicates with high contraction means an over-confident fit.",
        "",
        f"Divergent transitions: {summary['divergences']} in "
        f"{summary['replicates_with_divergences']} of {summary['replicates']} replicates; "
        f"largest R-hat {summary['rhat_max']:.3f}.",
    ]
    bad = summary["replicates_unconverged"]
    if 10 * bad > summary["replicates"]:  # more than a tenth
        lines.append(
            f"WARNING: {bad} of {summary['replicates']} replicates have R-hat above "
            f"{UNCONVERGED_RHAT}: their chains had not mixed, so the ranks and coverage above "
            "measure the short chains as much as the model; rerun with more --draws and "
            "--warmup before reading them as calibration."
        )
    if METRIC in summary["test_quantities"]:
        lines.append(
            f"`{METRIC}` is the ranking metric (seconds lost per 2000 m at the preset's rate "
            "and the draws' median thrust)."
        )
    if seconds_per_replicate is not None:
        lines += [
            "",
            f"Seconds per replicate (this run, compilation included): {seconds_per_replicate:.1f}"
            + (" (simulation, pipeline and fit)." if pipeline is not None else "."),
        ]
    return "\n".join(lines) + "\n"


def _pipeline_line(summary: dict, reps: pd.DataFrame, corruption) -> str:
    from ..sim import SEED_MOCK_REAL

    name = (
        "the seed's mock-real corruption (SEED_MOCK_REAL)"
        if corruption == SEED_MOCK_REAL
        else (f"the corruption {corruption}")
    )
    loss = summary["pipeline_losses"]
    return (
        "Through the pipeline: each replicate's sessions were simulated with the multibody "
        f"simulator, corrupted with {name}, and analysed as `rowbayes analyze` reads a file; "
        "the log-likelihood is not a test quantity (the data have no true noise scale). "
        f"The pipeline lost {loss['strokes_lost']} of the design's strokes (most in one "
        f"replicate: {int(reps['strokes_lost'].max())}), flagged {loss['strokes_flagged']} "
        f"and {loss['cells_masked']} observed cells were masked (lost, missing or outliers)."
    )


def write_sbc_outputs(
    ranks: pd.DataFrame,
    folder,
    spec: ModelSpec,
    misspecified: bool = False,
    pipeline=None,
    seconds_per_replicate: float | None = None,
) -> str:
    """Write a study's tables, plots and summaries from its rows; returns summary.md's text.
    ``pipeline``: the corruption of a study through the pipeline (None: from the likelihood).
    ``seconds_per_replicate`` goes to summary.md only (summary.json holds results only)."""
    ranks = ranks.sort_values(["replicate"], kind="stable").reset_index(drop=True)
    coverage = coverage_table(ranks)
    uniformity = uniformity_table(ranks)
    reps = replicates_table(ranks)
    folder.write_table("ranks.csv", ranks)
    folder.write_table("coverage.csv", coverage)
    folder.write_table("uniformity.csv", uniformity)
    folder.write_table("replicates.csv", reps)
    plots = folder.path / "plots"
    plots.mkdir(exist_ok=True)
    from ..report import pit_ecdf_plot, z_contraction_figure

    pit_ecdf_plot(_pits(ranks), plots / "pit_ecdf.png")
    folder.write_figure("plots/z_contraction.png", z_contraction_figure(ranks))
    summary = _summary(uniformity, coverage, reps)
    folder.write_json("summary.json", summary)
    text = _markdown(summary, spec, reps, misspecified, pipeline, seconds_per_replicate)
    folder.write_text("summary.md", text)
    return text
