"""`rowbayes design identifiability`: what each sensor set can tell about each per-athlete
parameter, from the linearised model of :mod:`rowbayes.study._local`.

For every sensor set, at prior draws of one athlete's parameters (each given the stroke rates
and stroke counts of one of the design table's athletes):

- the predicted posterior sd over the prior's (Laplace), its floor with unlimited strokes in
  one session (the per-athlete offsets do not average out), and the strokes that would bring
  it to 0.5;
- the verdict the fit would give (:func:`rowbayes.infer.verdict`, the same thresholds), with
  the most telling feature and its signal;
- the error budget's leverage: how far a budget-sized bias of one feature moves the
  posterior mean, in posterior sds;
- the eigen-analysis of the expected Fisher information in prior-precision units and the
  posterior correlations;
- expected-data profile likelihoods of α and β: at the prior median, the deviance of the
  best fit of the other parameters with α (β) held at each grid value.

Global checks over prior draws with the real sampler (contraction, z-scores) are the
calibration study's (`rowbayes design sbc`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import optimize, stats

from ..infer import ModelSpec, error_budget, to_natural, verdict
from ._local import (
    SENSOR_SETS,
    LocalModel,
    feature_fisher,
    fisher,
    local_model,
    posterior_cov,
    sensor_sets,
)

__all__ = ["SENSOR_SETS", "identifiability_study", "design_points"]

#: Prior draws of one athlete at which the information is evaluated.
POINTS = 128
#: Strokes standing for "unlimited" in one session (the floor of the posterior sd).
_UNLIMITED = 1e6
#: Profile grid: the parameter's prior median ± this many prior sds.
_PROFILE_SDS = 3.0
_PROFILE_POINTS = 13
#: Deviance above the minimum outside a 95 % profile-likelihood interval (χ²₁).
_PROFILE_95 = float(stats.chi2.ppf(0.95, 1))


def design_points(model: LocalModel, table: pd.DataFrame, n: int, seed: int):
    """``n`` prior draws u [point, param], each with one design-table athlete's stroke rates
    (rate bins) and counts: rates [point, bin], counts [point, bin] (bins padded with count
    0 to the most any athlete has)."""
    rng = np.random.default_rng(seed)
    rate = pd.to_numeric(table["stroke_rate_spm"], errors="coerce")
    keep = rate.notna()
    bins = np.round(rate[keep] / model.spec.rate_bin_spm)
    g = pd.DataFrame({"a": table.loc[keep, "athlete_id"].astype(str), "b": bins, "r": rate[keep]})
    per = [grp.groupby("b")["r"].agg(["mean", "size"]).to_numpy() for _, grp in g.groupby("a")]
    width = max(len(p) for p in per)
    rates = np.zeros((len(per), width))
    counts = np.zeros((len(per), width))
    for i, p in enumerate(per):
        rates[i], counts[i] = p[0, 0], 0.0
        rates[i, : len(p)], counts[i, : len(p)] = p[:, 0], p[:, 1]
    which = np.arange(n) % len(per)
    return model.prior_points(rng, n), rates[which], counts[which]


def identifiability_study(
    spec: ModelSpec,
    table: pd.DataFrame,
    folder,
    *,
    progress: bool = True,
    sensors: str | None = None,
    seed: int = 0,
    replicates: int = POINTS,
    tree=None,
) -> str:
    """Run the study (module docstring) into ``folder`` (a :class:`StudyFolder`) and return
    its Markdown summary; with ``tree`` (a posterior of ``spec`` fitted to ``table``) the
    fit's noise, offsets and population stand in for the budget and the prior
    (:func:`~rowbayes.study._local.local_model`). Tables: ``identifiability.csv`` (per
    sensor set and parameter), ``sensitivity.csv`` (per feature and parameter),
    ``budget.csv``, ``eigen.csv``, ``correlations.csv``, ``profiles.csv``; plots
    ``sd_ratio.png`` and ``profiles.png``."""
    from tqdm import tqdm

    sets = sensor_sets(spec, table, sensors)
    model = local_model(spec, table, [f for feats in sets.values() for f in feats], tree)
    u, rates, counts = design_points(model, table, replicates, seed)
    n_bins = rates.shape[1]
    mu, J = model.at(np.repeat(u, n_bins, 0), rates.ravel())
    J = J.reshape(replicates, n_bins, *J.shape[1:])
    valid = np.isfinite(J).all(axis=(1, 2, 3))
    rows, budget_rows, eigen_rows, corr_rows, profile_rows = [], [], [], [], []
    sensitivity_rows = []
    names = model.names
    budget = error_budget(spec.preset)
    for set_name, feats in tqdm(
        sets.items(), desc="sensor sets", unit="set", disable=not progress, leave=False
    ):
        idx = model.select(feats)
        Jf, sig, off = J[valid][:, :, idx], model.sigma[idx], model.offset[idx]
        cnt = counts[valid]
        info = np.stack([fisher(j, c, sig, off) for j, c in zip(Jf, cnt, strict=True)])
        floor = np.stack(
            [fisher(j, (c > 0) * _UNLIMITED, sig, off) for j, c in zip(Jf, cnt, strict=True)]
        )
        cov = posterior_cov(info, model.prior_sd)
        sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))
        ratio = sd / model.prior_sd
        ratio_floor = np.sqrt(np.diagonal(posterior_cov(floor, model.prior_sd), 0, -2, -1))
        ratio_floor = ratio_floor / model.prior_sd
        per_feature = np.stack(
            [feature_fisher(j, c, sig, off) for j, c in zip(Jf, cnt, strict=True)]
        )  # [point, feature, param]
        signal = np.median(np.sqrt(np.maximum(per_feature, 0.0)), axis=0) * model.prior_sd
        # |dμ_f/du_p| for a prior sd of u_p, in stroke-noise sds, averaged over each point's
        # strokes (its rate bins weighted by their counts)
        weights = cnt / np.maximum(cnt.sum(axis=1, keepdims=True), 1.0)
        slope = np.abs(Jf) * model.prior_sd / sig[:, None]  # [point, bin, feature, param]
        sensitivity = np.median(np.einsum("nb,nbfp->nfp", weights, slope), axis=0)
        for j, f in enumerate(feats):
            for i, name in enumerate(names):
                sensitivity_rows.append(
                    {
                        "sensors": set_name,
                        "feature": f,
                        "parameter": name,
                        "noise_sds_per_prior_sd": float(sensitivity[j, i]),
                        "signal": float(signal[j, i]),
                    }
                )
        shift_unmodelled = _bias_shift(Jf, cnt, sig, off, cov, model.unmodelled[idx])
        shift_budget = _bias_shift(Jf, cnt, sig, off, cov, model.budget_bias[idx])
        strokes_half = _strokes_to(Jf, cnt, sig, off, model.prior_sd, 0.5)
        for i, name in enumerate(names):
            best = int(np.argmax(signal[:, i]))
            r50 = float(np.median(ratio[:, i]))
            v, reason = verdict(
                r50,
                np.nan,
                float(np.median(shift_unmodelled.max(axis=1)[:, i])),
                float(signal[best, i]),
                feats[best],
                budget.get(feats[best], (0.0, 0.0))[0],
            )
            rows.append(
                {
                    "sensors": set_name,
                    "parameter": name,
                    "verdict": v,
                    "sd_ratio": r50,
                    "sd_ratio_q10": float(np.quantile(ratio[:, i], 0.1)),
                    "sd_ratio_q90": float(np.quantile(ratio[:, i], 0.9)),
                    "sd_ratio_floor": float(np.median(ratio_floor[:, i])),
                    "strokes_for_half": strokes_half[i],
                    "predicted_sd": float(np.median(sd[:, i])),
                    "prior_sd": float(model.prior_sd[i]),
                    "most_telling": feats[best],
                    "signal": float(signal[best, i]),
                    "reason": reason,
                }
            )
            for j, f in enumerate(feats):
                budget_rows.append(
                    {
                        "sensors": set_name,
                        "parameter": name,
                        "feature": f,
                        "shift_posterior_sds": float(np.median(shift_budget[:, j, i])),
                    }
                )
        scaled = info * np.multiply.outer(model.prior_sd, model.prior_sd)
        values, vectors = np.linalg.eigh(scaled.mean(axis=0))
        for k in range(len(values)):
            eigen_rows.append(
                {"sensors": set_name, "eigenvalue": float(values[k])}
                | {f"load_{n}": float(vectors[i, k]) for i, n in enumerate(names)}
            )
        corr = np.median(cov / (sd[:, :, None] * sd[:, None, :]), axis=0)
        for i, a in enumerate(names):
            for j, b in enumerate(names):
                if j > i:
                    corr_rows.append(
                        {"sensors": set_name, "a": a, "b": b, "correlation": float(corr[i, j])}
                    )
        profile_rows += _profiles(model, idx, set_name, table)
    result = pd.DataFrame(rows)
    folder.write_table("identifiability.csv", result)
    folder.write_table("sensitivity.csv", pd.DataFrame(sensitivity_rows))
    folder.write_table("budget.csv", pd.DataFrame(budget_rows))
    folder.write_table("eigen.csv", pd.DataFrame(eigen_rows))
    folder.write_table("correlations.csv", pd.DataFrame(corr_rows))
    profiles = pd.DataFrame(profile_rows)
    folder.write_table("profiles.csv", profiles)
    _plots(result, profiles, folder)
    summary = {
        "study": "identifiability",
        "points": int(valid.sum()),
        "sensors": {
            s: {
                r.parameter: {
                    "verdict": r.verdict,
                    "predicted_sd": r.predicted_sd,
                    "prior_sd": r.prior_sd,
                    "predicted_sd_ratio": r.sd_ratio,
                    "sd_ratio_floor": r.sd_ratio_floor,
                    "strokes_for_half": r.strokes_for_half,
                }
                for r in g.itertuples()
            }
            for s, g in result.groupby("sensors", sort=False)
        },
        "profiles": _profile_widths(profiles),
    }
    folder.write_json("summary.json", summary)
    text = _markdown(result, profiles, sets, int(valid.sum()), table)
    folder.write_text("summary.md", text)
    return text


def _bias_shift(J, counts, sigma, offset, cov, bias):
    """|Δu| / sd [point, feature, param] of a bias ``bias`` [feature] of one feature at a
    time: Δu = Σ Jᵀ C⁻¹ b (the bias is the same at every rate)."""
    out = np.zeros((len(J), len(bias), J.shape[-1]))
    sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))
    for f in range(len(bias)):
        # Jᵀ C⁻¹ (b e_f 1): the cross term of the Fisher information of J with a column of 1s
        g = np.stack(
            [_cross(j, c, sigma, offset, f) * bias[f] for j, c in zip(J, counts, strict=True)]
        )  # [point, param]
        out[:, f, :] = np.abs(np.einsum("npq,nq->np", cov, g)) / sd
    return out


def _cross(J, counts, sigma, offset, f):
    """J_fᵀ C_f⁻¹ 1 [param] of feature f (rates with no strokes carry nothing)."""
    d_inv = np.asarray(counts, float) / sigma[f] ** 2  # [rate]
    k = offset[f] ** 2 / (1.0 + offset[f] ** 2 * d_inv.sum())
    a = d_inv @ J[:, f, :]  # [param]
    return a - k * d_inv.sum() * a


def _strokes_to(J, counts, sigma, offset, prior_sd, target: float) -> list:
    """Per parameter: the least strokes per athlete (the design's rate mix, one session) at
    which the median predicted sd ratio reaches ``target``, or NaN if no count up to 10 000
    does."""
    share = counts / counts.sum(axis=1, keepdims=True)
    out = []
    grid = np.unique(np.round(np.geomspace(2, 10_000, 40)))
    ratios = []
    for n in grid:
        info = np.stack([fisher(j, s * n, sigma, offset) for j, s in zip(J, share, strict=True)])
        sd = np.sqrt(np.diagonal(posterior_cov(info, prior_sd), 0, -2, -1))
        ratios.append(np.median(sd / prior_sd, axis=0))
    ratios = np.array(ratios)  # [grid, param]
    for i in range(len(prior_sd)):
        hit = np.flatnonzero(ratios[:, i] <= target)
        out.append(float(grid[hit[0]]) if hit.size else np.nan)
    return out


def _profiles(model: LocalModel, idx, set_name: str, table) -> list[dict]:
    """Expected-data profile deviance of α and β (where per-athlete) at the prior median and
    the table's median stroke rate and stroke count per athlete."""
    rate = float(pd.to_numeric(table["stroke_rate_spm"], errors="coerce").median())
    n = float(table.groupby(table["athlete_id"].astype(str)).size().median())
    u0 = model.prior_mean()
    mu0, _ = model.at(u0[None], np.array([rate]))
    scale = np.sqrt(model.sigma[idx] ** 2 / n + model.offset[idx] ** 2)  # one rate: C_f scalar
    rows = []
    for target in ("alpha", "beta"):
        if target not in model.names:
            continue
        t = model.names.index(target)
        others = [i for i in range(len(u0)) if i != t]

        def resid(x, value):
            u = u0.copy()
            u[t], u[others] = value, x
            mu, J = model.at(u[None], np.array([rate]))
            r = (mu[0, idx] - mu0[0, idx]) / scale
            return r, J[0][idx][:, others] / scale[:, None]

        x = u0[others].copy()
        lo = u0[others] - 5 * model.prior_sd[others]
        hi = u0[others] + 5 * model.prior_sd[others]
        grid = u0[t] + model.prior_sd[t] * np.linspace(-_PROFILE_SDS, _PROFILE_SDS, _PROFILE_POINTS)
        for value in grid:
            fit = optimize.least_squares(
                lambda x, v=value: resid(x, v)[0],
                np.clip(x, lo, hi),
                jac=lambda x, v=value: resid(x, v)[1],
                bounds=(lo, hi),
                max_nfev=50,
            )
            x = fit.x
            rows.append(
                {
                    "sensors": set_name,
                    "parameter": target,
                    "prior_sds": (value - u0[t]) / model.prior_sd[t],
                    "value": float(to_natural(model.athlete[t].transform, value)),
                    "deviance": float(2 * fit.cost),
                }
            )
    return rows


def _profile_widths(profiles: pd.DataFrame) -> dict:
    """Per sensor set and parameter: the 95 % profile interval's width in prior sds (the
    grid's whole width when the deviance never leaves it: flat)."""
    out = {}
    for (s, p), g in profiles.groupby(["sensors", "parameter"], sort=False):
        inside = g[g["deviance"] - g["deviance"].min() < _PROFILE_95]["prior_sds"]
        width = float(inside.max() - inside.min())
        flat = bool(len(inside) == len(g))
        out.setdefault(s, {})[p] = {"interval_prior_sds": width, "flat": flat}
    return out


def _plots(result: pd.DataFrame, profiles: pd.DataFrame, folder) -> None:
    from ..report import profile_figure, sd_ratio_figure

    folder.write_figure("sd_ratio.png", sd_ratio_figure(result))
    if not profiles.empty:
        folder.write_figure("profiles.png", profile_figure(profiles, _PROFILE_95))


def _markdown(result: pd.DataFrame, profiles, sets, points: int, table) -> str:
    athletes = table["athlete_id"].astype(str).nunique()
    strokes = int(table.groupby(table["athlete_id"].astype(str)).size().median())
    lines = [
        "# Identifiability",
        "",
        f"Linearised model at {points} draws of one athlete from the prior (or the fitted "
        "population, with --posterior), each with the stroke rates "
        f"and counts of one of the design table's {athletes} athletes (median {strokes} "
        "strokes). sd ratio: predicted posterior sd / prior sd (sampling scale); floor: with "
        "unlimited strokes in one session.",
        "",
        "| sensors | parameter | verdict | sd ratio (10–90 %) | floor | strokes for 0.5 |",
        "|---|---|---|---|---|---|",
    ]
    for r in result.itertuples():
        half = "never" if not np.isfinite(r.strokes_for_half) else f"{r.strokes_for_half:.0f}"
        lines.append(
            f"| {r.sensors} | {r.parameter} | {r.verdict.upper()} | {r.sd_ratio:.2f} "
            f"({r.sd_ratio_q10:.2f}–{r.sd_ratio_q90:.2f}) | {r.sd_ratio_floor:.2f} | {half} |"
        )
    lines += ["", "## In words", ""]
    for name, g in result.groupby("parameter", sort=False):
        parts = []
        for r in g.itertuples():
            text = f"{r.verdict} from {r.sensors} (sd ratio {r.sd_ratio:.2f})"
            if r.verdict in ("prior", "fragile"):
                text += f": {r.reason}"
            elif r.strokes_for_half <= 2:
                text += ", sd ≤ 0.5 of the prior's from 2 strokes on"
            elif np.isfinite(r.strokes_for_half):
                text += f", sd ≤ 0.5 of the prior's at ≥ {r.strokes_for_half:.0f} strokes"
            parts.append(text)
        lines.append(f"- **{name}**: " + "; ".join(parts) + ".")
    widths = _profile_widths(profiles)
    if widths:
        lines += ["", "## Profile likelihoods (expected data, at the prior median)", ""]
        for s, per in widths.items():
            for p, w in per.items():
                shape = (
                    f"flat over the whole ±{_PROFILE_SDS:g} prior sd grid: not identified"
                    if w["flat"]
                    else f"95 % interval {w['interval_prior_sds']:.2f} prior sds wide"
                )
                lines.append(f"- {s}, {p}: {shape}")
    lines += [
        "",
        "Cohort-wide offsets and the population's learning are not in these numbers; the "
        "calibration study (`rowbayes design sbc`) checks the real sampler over prior draws.",
        "",
    ]
    return "\n".join(lines)
