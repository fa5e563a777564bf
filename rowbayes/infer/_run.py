"""Fit a features table with a model config: the stages ``rowbayes fit`` runs."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import jax
import numpy as np
import pandas as pd

from .._errors import InputError
from ._config import ModelSpec
from ._diagnostics import (
    GateReport,
    check_convergence,
    convergence_diagnostics,
    record_gate,
    summary_table,
)
from ._fit import fit_nuts, fit_svi
from ._model import CohortData, PriorDraws, cohort_data, population_sd, prior_draws
from ._posterior import to_datatree_from_samples
from ._sysid import fit_sysid
from ._verdict import identifiability

__all__ = ["Fit", "fit_table", "check_table", "parameter_names", "METHODS"]

METHODS = ("nuts", "svi", "least_squares")
PRIOR_DRAWS = 400  # draws in the posterior file's `prior` group


@dataclass(frozen=True)
class Fit:
    """A finished fit: the posterior tree, its diagnostics gate and the summary table."""

    tree: object
    gate: GateReport
    summary: pd.DataFrame
    data: CohortData


def parameter_names(spec: ModelSpec) -> list[str]:
    """Posterior variables a user reads: per-athlete parameters, then population ones."""
    per = [p.name for p in spec.parameters if p.level == "athlete"]
    pooled = [p.name for p in spec.parameters if p.level == "pooled"]
    hyper = [
        f"{p.name}_{k}" for p in spec.parameters if p.level == "athlete" for k in ("loc", "scale")
    ]
    return per + pooled + hyper


def check_table(table: pd.DataFrame, columns, source: str = "features table") -> pd.DataFrame:
    """``table`` with text athlete ids, or an InputError naming the data row and column.

    Refused, as ``rowbayes analyze`` never writes them: a missing ``athlete_id``, and in the
    numeric ``columns`` a text cell or an infinite value (an empty cell is a missing value).
    Athlete ids are compared as text: ``01`` and ``1`` are two athletes.
    """
    fix = "fix the cell, or leave it empty for a missing value"
    if "athlete_id" in table.columns:
        ids = table["athlete_id"]
        missing = ids.isna().to_numpy() | (ids.astype(str).str.strip() == "").to_numpy()
        if missing.any():
            i = int(np.argmax(missing))
            raise InputError(
                f"data row {i + 1}: missing athlete id",
                path=source,
                column="athlete_id",
                fix="give every stroke its athlete",
            )
        table = table.assign(athlete_id=ids.astype(str).to_numpy())
    for col in columns:
        if col not in table.columns:
            continue  # cohort_data names the missing columns
        raw = table[col]
        num = pd.to_numeric(raw, errors="coerce").to_numpy(float)
        filled = raw.notna().to_numpy()
        if not pd.api.types.is_numeric_dtype(raw):
            blank = raw.astype(str).str.strip().str.lower().isin(("", "nan")).to_numpy()
            filled = filled & ~blank
        text = filled & np.isnan(num)
        bad = text | np.isinf(num)
        if bad.any():
            i = int(np.argmax(bad))
            kind = "non-numeric" if text[i] else "non-finite"
            raise InputError(
                f"data row {i + 1}: {kind} value {str(raw.iloc[i])[:40]!r}",
                path=source,
                column=col,
                fix=fix,
            )
    return table


def _dims(spec: ModelSpec) -> dict:
    dims = {
        "obs": ["stroke", "feature"],
        "noise": ["feature"],
        "mu_pair": ["pair", "feature"],
        "discrepancy_scale": ["feature"],
        "discrepancy_z": ["athlete", "feature"],
    }
    for p in spec.parameters:
        if p.level == "athlete":
            dims[p.name] = ["athlete"]
            dims[f"{p.name}_{'u' if p.centered else 'z'}"] = ["athlete"]
    return dims


def fit_table(
    table: pd.DataFrame,
    spec: ModelSpec,
    *,
    method: str = "nuts",
    chains: int = 4,
    draws: int = 1000,
    warmup: int = 1000,
    seed: int = 0,
    target_accept: float | None = None,
    progress: bool = True,
    source: str = "features table",
    holdout_every: int = 0,
) -> Fit:
    """Features table -> posterior tree with diagnostics, prior draws and posterior predictive.

    ``target_accept`` is NUTS's target acceptance probability (default: the config's
    ``[sampler] target_accept``, else 0.8; raise it when the gate reports
    divergent transitions). ``holdout_every = k > 0`` leaves every k-th stroke out of the
    likelihood (their cells are masked) so the posterior predictive can be checked on strokes
    the fit has not seen.
    """
    if method == "map":  # the old name of least squares
        warnings.warn('method="map" is deprecated: use "least_squares"', FutureWarning, 2)
        method = "least_squares"
    if method not in METHODS:
        raise ValueError(f"method={method!r} must be one of {', '.join(METHODS)}")
    if holdout_every == 1 or holdout_every < 0:
        raise InputError(
            f"holdout_every={holdout_every} "
            + ("would hold out every stroke" if holdout_every == 1 else "is negative"),
            column="holdout_every",
            fix="use 0 (no holdout) or K >= 2 (every K-th stroke held out)",
        )
    if target_accept is None:
        target_accept = spec.target_accept
    table = check_table(table, ["stroke_rate_spm", *spec.features], source)
    data = cohort_data(table, spec, source)
    fit_data = data
    held = np.zeros(data.n_strokes, dtype=bool)
    if holdout_every > 0:
        held[holdout_every - 1 :: holdout_every] = True
        if not held.any():
            raise InputError(
                f"holdout_every={holdout_every} holds out no stroke of the {data.n_strokes}",
                column="holdout_every",
                fix=f"use a K between 2 and {data.n_strokes}, or 0 for no holdout",
            )
        fit_data = CohortData(**{**data.__dict__, "mask": data.mask & ~held[:, None]})
    extra = {
        "chains": chains,
        "draws": draws,
        "warmup": warmup,
        "seed": seed,
        "target_accept": target_accept,
        "holdout_every": holdout_every,
        "source": str(source),
    }
    sysid = None
    # prior draws for the `prior` group, and the NUTS chains' starting points
    prior = prior_draws(jax.random.key(seed + 1), data, spec, PRIOR_DRAWS)
    if method == "nuts":
        res = fit_nuts(
            fit_data,
            spec,
            chains=chains,
            draws=draws,
            warmup=warmup,
            seed=seed,
            target_accept=target_accept,
            init_params=prior.initial_params(chains),
            progress=progress,
        )
    elif method == "svi":
        res = fit_svi(fit_data, spec, draws=draws, seed=seed, progress=progress)
    else:
        res, sysid = fit_sysid(fit_data, spec, seed=seed)
    keep = set(parameter_names(spec)) | {
        k
        for k in res.samples
        if k.endswith(("_z", "_u", "_w")) or k in ("noise", "discrepancy_scale")
    }
    samples = {k: v for k, v in res.samples.items() if k in keep}
    tree = to_datatree_from_samples(
        samples,
        athlete_ids=data.athlete_ids,
        feature_names=data.features,
        obs=data.obs,
        obs_mask=data.mask,
        stroke_athlete=np.asarray(data.athlete_ids)[data.stroke_athlete],
        method=method,
        sample_stats=res.sample_stats or None,
        posterior_predictive=None
        if res.posterior_predictive is None
        else {"obs": res.posterior_predictive},
        log_likelihood=res.log_likelihood if res.log_likelihood is not None else False,
        config=spec.as_dict(),
        model_name=spec.name,
        dims=_dims(spec),
        extra_attrs=extra,
    )
    _add_prior(tree, data, prior, _dims(spec))
    if holdout_every > 0:
        tree.attrs["holdout_strokes"] = int(held.sum())
        tree["observed_data"] = tree["observed_data"].to_dataset().assign(holdout=("stroke", held))
    if sysid is not None:
        tree.attrs["sysid_jacobian_rank"] = ",".join(map(str, sysid.jac_rank))
    names = [n for n in parameter_names(spec) if n in samples]  # least squares: no population level
    diagnostics = convergence_diagnostics(tree, names)  # read by the gate and the summary
    gate = check_convergence(tree, names, diagnostics=diagnostics)
    record_gate(tree, gate)
    prior = tree["prior"].to_dataset()
    prior_sd = {k: float(prior[k].std()) for k in names if k in prior}
    pop_sd = population_sd(tree, spec, seed)
    summary = summary_table(
        tree,
        names,
        prob=0.90,
        prior_sd=prior_sd,
        population_sd=pop_sd,
        diagnostics=diagnostics,
    )
    verdicts = identifiability(tree, data, spec)
    _add_verdicts(tree, verdicts)
    summary = summary.merge(
        verdicts[["parameter", "athlete", "verdict"]], on=["parameter", "athlete"], how="left"
    )
    summary["verdict"] = summary["verdict"].fillna("")
    return Fit(tree, gate, summary, data)


def _add_verdicts(tree, verdicts: pd.DataFrame) -> None:
    """An ``identifiability`` group: each per-athlete parameter's verdict and its numbers
    [parameter, athlete] (see :func:`rowbayes.infer.identifiability`)."""
    import xarray as xr

    if verdicts.empty:
        return
    ds = xr.Dataset.from_dataframe(verdicts.set_index(["parameter", "athlete"]))
    for name in ("verdict", "reason"):
        ds[name] = ds[name].astype(str)
    tree["identifiability"] = ds


def _add_prior(tree, data: CohortData, prior: PriorDraws, dims: dict) -> None:
    """A ``prior`` group: parameter draws from the prior (the parameters alone: no simulator
    calls), so summaries can say how much narrower than its prior each posterior is."""
    import xarray as xr

    ds = {k: (("chain", "draw", *dims.get(k, ())), v[None]) for k, v in prior.values.items()}
    coords = {"athlete": list(data.athlete_ids), "feature": list(data.features)}
    tree["prior"] = xr.Dataset(ds, coords=coords)
