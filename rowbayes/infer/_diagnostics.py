"""Convergence gate and posterior summary tables for posterior ``DataTree`` files.

All numbers come from ``arviz_stats`` (ArviZ 1.x): rank-normalised split R-hat, bulk and tail
ESS (``summary(kind="diagnostics", fmt="xarray")``), BFMI (``bfmi``) and equal-tailed
intervals (``eti``); divergences are counted from ``sample_stats["diverging"]``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import xarray as xr

__all__ = [
    "ElementDiagnostic",
    "GateReport",
    "check_convergence",
    "convergence_diagnostics",
    "record_gate",
    "format_gate",
    "summary_table",
]

SAMPLE_DIMS = ("chain", "draw")
MCMC_METHODS = ("nuts", "hmc", "mcmc")
_SUMMARY_KEYS = ("mean", "sd", "r_hat", "ess_bulk", "ess_tail")
MAX_LISTED = 5  # offending elements listed per (variable, check); the rest are counted

ADVICE = {
    "rhat": (
        "chains disagree (R-hat): run more warmup and draws (rowbayes fit --warmup 2000 "
        "--draws 2000; num_warmup, num_samples in NumPyro); if it persists, look for "
        "multimodality or a poorly identified parameter (rank plots) and tighten its prior"
    ),
    "ess": (
        "too few effective draws (ESS): increase num_samples or num_chains; strong "
        "autocorrelation usually means awkward geometry - use a non-centred parameterisation "
        "or rescale the parameters"
    ),
    "divergent": (
        "divergent transitions bias the posterior: raise the target acceptance and re-run "
        "(rowbayes fit --target-accept 0.95, or 0.99; target_accept_prob in NumPyro)"
    ),
    "noncentred": (
        "use a non-centred parameterisation of the per-athlete effects "
        "(numpyro.infer.reparam.LocScaleReparam(centered=0)), especially when athletes have "
        "few strokes"
    ),
    "priors": (
        "check the priors of the scale parameters (*_scale, noise): heavy tails or much mass "
        "near zero create funnels; prior predictive checks help"
    ),
    "bfmi": (
        "low BFMI (poor energy exploration): reparameterise (non-centred), tighten heavy-tailed "
        "priors and use a longer warmup"
    ),
    "nonfinite": (
        "non-finite draws: look for overflow or NaN in the model (transforms, initial values, "
        "extreme priors)"
    ),
    "stats": (
        'record the sampler statistics: mcmc.run(..., extra_fields=("num_steps", "energy", '
        '"diverging"))'
    ),
}


@dataclass(frozen=True)
class ElementDiagnostic:
    """Convergence numbers of one element of one posterior variable (e.g. ``alpha[A07]``)."""

    parameter: str
    label: str
    rhat: float
    ess_bulk: float
    ess_tail: float


@dataclass(frozen=True)
class GateReport:
    """Outcome of :func:`check_convergence`.

    Attributes
    ----------
    passed : True when no check failed (always True, with ``checked`` False, for SVI and
        least squares).
    problems : one line per failed check, naming the offending element.
    advice : what to try, one line each (empty when passed).
    notes : remarks that do not fail the gate (e.g. transitions at the maximum tree depth).
    checked : False when the posterior is not from MCMC (convergence checks do not apply).
    method : the ``method`` root attribute of the tree (nuts / svi / least_squares).
    elements : per-element R-hat and ESS of every checked variable element.
    bfmi : per-chain BFMI (empty when energy was not recorded).
    """

    passed: bool
    problems: list[str]
    advice: list[str]
    notes: list[str] = field(default_factory=list)
    checked: bool = True
    method: str = "nuts"
    num_chains: int = 0
    num_draws: int = 0
    n_divergent: int = 0
    n_max_treedepth: int = 0
    bfmi: tuple[float, ...] = ()
    max_rhat: float = math.nan
    min_ess_bulk: float = math.nan
    min_ess_tail: float = math.nan
    rhat_max: float = 1.01
    ess_min: float = 400
    bfmi_min: float = 0.3
    elements: tuple[ElementDiagnostic, ...] = ()

    def as_attrs(self) -> dict[str, str | int | float]:
        """Flat NetCDF-safe attributes (``gate_*``) for the posterior file's root."""
        return {
            "gate_passed": int(self.passed),
            "gate_checked": int(self.checked),
            "gate_method": self.method,
            "gate_problems": "; ".join(self.problems),
            "gate_advice": "; ".join(self.advice),
            "gate_notes": "; ".join(self.notes),
            "gate_n_divergent": int(self.n_divergent),
            "gate_n_max_treedepth": int(self.n_max_treedepth),
            "gate_max_rhat": float(self.max_rhat),
            "gate_min_ess_bulk": float(self.min_ess_bulk),
            "gate_min_ess_tail": float(self.min_ess_tail),
            "gate_min_bfmi": float(min(self.bfmi)) if self.bfmi else math.nan,
            "gate_rhat_max": float(self.rhat_max),
            "gate_ess_min": float(self.ess_min),
            "gate_bfmi_min": float(self.bfmi_min),
        }


def check_convergence(
    dt: xr.DataTree,
    var_names: Sequence[str] | None = None,
    *,
    rhat_max: float = 1.01,
    ess_min: float = 400,
    bfmi_min: float = 0.3,
    diagnostics: xr.Dataset | None = None,
) -> GateReport:
    """Check an MCMC posterior: R-hat, bulk / tail ESS per element, divergences, BFMI per chain.

    Parameters
    ----------
    dt : posterior ``DataTree`` (see :mod:`rowbayes.infer._posterior`)
    var_names : variables of the ``posterior`` group to check; default all of them.
        Elements whose draws are all identical (fixed values) are skipped.
    rhat_max : largest acceptable rank-normalised split R-hat.
    ess_min : smallest acceptable bulk and tail effective sample size (whole run).
    bfmi_min : smallest acceptable Bayesian fraction of missing information, per chain.
    diagnostics : :func:`convergence_diagnostics` of these variables, when already computed.

    For posteriors that are not from MCMC (root attr ``method`` svi or least_squares) the
    checks do not apply: the report has ``checked=False``, ``passed=True`` and a note saying so.
    """
    post = _posterior(dt)
    names = _var_names(post, var_names)
    method = str(dt.attrs.get("method", "nuts" if "sample_stats" in dt.children else "unknown"))
    common = {
        "method": method,
        "num_chains": int(post.sizes.get("chain", 1)),
        "num_draws": int(post.sizes.get("draw", 1)),
        "rhat_max": float(rhat_max),
        "ess_min": float(ess_min),
        "bfmi_min": float(bfmi_min),
    }
    if method not in MCMC_METHODS and method != "unknown":
        note = (
            f"{method} posterior: an approximation, not MCMC draws - R-hat, ESS, divergence and "
            "BFMI checks do not apply; refit with NUTS for a checked posterior"
        )
        return GateReport(True, [], [], [note], checked=False, **common)

    stats = dt["sample_stats"].to_dataset() if "sample_stats" in dt.children else xr.Dataset()
    n_total = common["num_chains"] * common["num_draws"]
    diag = convergence_diagnostics(dt, names) if diagnostics is None else diagnostics
    n_div, divergences = _check_divergences(stats, n_total)
    bfmi_values, energy = _check_bfmi(dt, stats, bfmi_min)
    elements, per_element = _check_elements(post, names, diag, rhat_max, ess_min)
    n_tree, notes = _note_tree_depth(stats, n_total)

    problems: list[str] = []
    advice: list[str] = []
    for finding in (divergences, energy, per_element):
        problems.extend(finding.problems)
        for key in finding.advice:
            _add(advice, ADVICE[key])
    return GateReport(
        passed=not problems,
        problems=problems,
        advice=advice,
        notes=notes,
        checked=True,
        n_divergent=n_div,
        n_max_treedepth=n_tree,
        bfmi=bfmi_values,
        max_rhat=_nan_max(e.rhat for e in elements),
        min_ess_bulk=_nan_min(e.ess_bulk for e in elements),
        min_ess_tail=_nan_min(e.ess_tail for e in elements),
        elements=tuple(elements),
        **common,
    )


@dataclass(frozen=True)
class _Findings:
    """Failed checks of one stage of the gate: problem lines and the ADVICE keys they call."""

    problems: list[str] = field(default_factory=list)
    advice: list[str] = field(default_factory=list)


def _check_divergences(stats: xr.Dataset, n_total: int) -> tuple[int, _Findings]:
    """Divergent transitions counted from ``sample_stats["diverging"]``; any fails the gate."""
    if "diverging" not in stats:
        return 0, _Findings(
            ["sample_stats has no 'diverging': divergences were not checked"], ["stats"]
        )
    n_div = int(stats["diverging"].astype(bool).sum())
    if not n_div:
        return 0, _Findings()
    word = "transition" if n_div == 1 else "transitions"
    pct = 100.0 * n_div / max(n_total, 1)
    line = f"{n_div} divergent {word} ({pct:.1f}% of {n_total} draws)"
    return n_div, _Findings([line], ["divergent", "noncentred", "priors"])


def _check_bfmi(dt: xr.DataTree, stats: xr.Dataset, bfmi_min: float):
    """Per-chain BFMI from ``sample_stats["energy"]``; a chain below ``bfmi_min`` fails."""
    import arviz_stats

    if "energy" not in stats:
        return (), _Findings(["sample_stats has no 'energy': BFMI was not checked"], ["stats"])
    with np.errstate(divide="ignore", invalid="ignore"):
        bf = arviz_stats.bfmi(dt)["energy"]
    bf = bf.to_dataset()["energy"] if isinstance(bf, xr.DataTree) else bf
    chains = bf["chain"].values if "chain" in bf.coords else range(bf.size)
    values = tuple(float(v) for v in np.atleast_1d(bf.values))
    low = [f"BFMI {v:.2f} < {bfmi_min:g} in chain {c}" for c, v in zip(chains, values, strict=True)]
    low = [line for line, v in zip(low, values, strict=True) if not v >= bfmi_min]
    return values, _Findings(low, ["bfmi", "noncentred", "priors"] if low else [])


def _check_elements(post, names, diag, rhat_max, ess_min):
    """R-hat and bulk / tail ESS of every element that varies; non-finite draws fail too.
    Failures are listed worst first, at most ``MAX_LISTED`` per (check, variable)."""
    elements: list[ElementDiagnostic] = []
    bad: dict[tuple[str, str], list[tuple[float, str]]] = {}

    def flag(check, name, badness, line):
        bad.setdefault((check, name), []).append((badness, line))

    for name in names:
        da = post[name]
        values = da.transpose(*SAMPLE_DIMS, ...).values
        finite = np.isfinite(values).all(axis=(0, 1))
        constant = (values == values[:1, :1]).all(axis=(0, 1))
        other = [d for d in da.dims if d not in SAMPLE_DIMS]
        rh, eb, et = (
            diag[name].sel(summary=k, drop=True).transpose(*other).values
            for k in ("r_hat", "ess_bulk", "ess_tail")
        )
        for idx, label in _elements(da):
            r, b, t = float(rh[idx]), float(eb[idx]), float(et[idx])
            if not finite[idx]:
                flag("nonfinite", name, math.inf, f"{label}: non-finite draws")
                continue
            if constant[idx]:
                continue
            elements.append(ElementDiagnostic(name, label, r, b, t))
            if not r <= rhat_max:  # NaN fails too
                flag("rhat", name, _nan_high(r), f"{label}: R-hat {r:.3f} > {rhat_max:g}")
            if not b >= ess_min:
                flag("ess_bulk", name, -_nan_low(b), f"{label}: bulk ESS {b:.0f} < {ess_min:g}")
            if not t >= ess_min:
                flag("ess_tail", name, -_nan_low(t), f"{label}: tail ESS {t:.0f} < {ess_min:g}")

    findings = _Findings()
    kinds = ("nonfinite", "rhat", "ess_bulk", "ess_tail")
    for key in sorted(bad, key=lambda k: (kinds.index(k[0]), names.index(k[1]))):
        items = sorted(bad[key], key=lambda it: it[0], reverse=True)
        findings.problems.extend(line for _, line in items[:MAX_LISTED])
        if len(items) > MAX_LISTED:
            check = key[0].replace("_", " ")
            findings.problems.append(
                f"... and {len(items) - MAX_LISTED} more elements of {key[1]} ({check})"
            )
        findings.advice.append("ess" if key[0].startswith("ess") else key[0])
    return elements, findings


def _note_tree_depth(stats: xr.Dataset, n_total: int) -> tuple[int, list[str]]:
    """Transitions that stopped at the maximum tree depth: a note, not a failure."""
    if "reached_max_tree_depth" not in stats:
        return 0, []
    n_tree = int(stats["reached_max_tree_depth"].astype(bool).sum())
    if not n_tree:
        return 0, []
    note = (
        f"{n_tree} of {n_total} transitions stopped at the maximum tree depth "
        "(efficiency, not validity: raise max_tree_depth or reparameterise)"
    )
    return n_tree, [note]


def convergence_diagnostics(dt: xr.DataTree, var_names: Sequence[str] | None = None) -> xr.Dataset:
    """Rank-normalised split R-hat and bulk / tail ESS of every element of the posterior's
    ``var_names`` (ArviZ's ``summary(kind="diagnostics")``), as a Dataset with a ``summary``
    dimension: what :func:`check_convergence` and :func:`summary_table` read. Compute it once
    and pass it to both (they take ``diagnostics=``) to spare the second computation."""
    import arviz_stats

    post = _posterior(dt)
    names = _var_names(post, var_names)
    with np.errstate(divide="ignore", invalid="ignore"):  # constant draws: 0/0 inside R-hat
        return arviz_stats.summary(post[names], kind="diagnostics", fmt="xarray", round_to="none")


def record_gate(dt: xr.DataTree, report: GateReport) -> xr.DataTree:
    """Write ``report.as_attrs()`` into ``dt.attrs`` (in place); returns ``dt``."""
    dt.attrs.update(report.as_attrs())
    return dt


def format_gate(report: GateReport) -> str:
    """Terminal text: one line when the gate passed, a loud block when it failed."""
    if not report.checked:
        return "Diagnostics gate skipped: " + "; ".join(report.notes)
    if report.passed:
        line = (
            f"Diagnostics gate passed: max R-hat {report.max_rhat:.3f} (<= {report.rhat_max:g}), "
            f"min ESS bulk {report.min_ess_bulk:.0f} / tail {report.min_ess_tail:.0f} "
            f"(>= {report.ess_min:g}), 0 divergences"
        )
        if report.bfmi:
            line += f", min BFMI {min(report.bfmi):.2f} (>= {report.bfmi_min:g})"
        for note in report.notes:
            line += f"\n  note: {note}"
        return line
    bar = "!" * 78
    lines = [
        bar,
        "DIAGNOSTICS GATE FAILED - the posterior is not trustworthy yet",
        f"({report.method}, {report.num_chains} chains x {report.num_draws} draws)",
        "",
        "Problems:",
        *(f"  - {p}" for p in report.problems),
    ]
    if report.advice:
        lines += ["", "What to try:", *(f"  - {a}" for a in report.advice)]
    if report.notes:
        lines += ["", "Notes:", *(f"  - {n}" for n in report.notes)]
    lines.append(bar)
    return "\n".join(lines)


def summary_table(
    dt: xr.DataTree,
    var_names: Sequence[str] | None = None,
    *,
    prob: float = 0.90,
    prior_sd: Mapping[str, float] | None = None,
    population_sd: Mapping[str, float] | None = None,
    diagnostics: xr.Dataset | None = None,
) -> pd.DataFrame:
    """One row per (parameter, athlete) element of the posterior.

    Columns: ``parameter``, ``athlete`` ("" for population parameters), ``element`` (labels of
    any other dims, e.g. a feature; "" when none), ``mean``, ``sd``, the equal-tailed ``prob``
    interval (``q05`` / ``q95`` for 0.90), ``rhat``, ``ess_bulk``, ``ess_tail``, ``prior_sd``,
    ``shrinkage`` (= sd / prior_sd), ``prior_dominated`` (shrinkage > 0.9: the data taught
    us little about it), ``population_sd`` and ``population_dominated`` (sd / population_sd >
    0.9: the athlete's interval is the fitted population's, their own strokes add little to it).

    ``prior_sd`` maps a parameter to its prior standard deviation; parameters it does not name
    take theirs from the tree's ``prior`` group when there is one, else NaN.
    ``population_sd`` maps a per-athlete parameter to the posterior predictive standard
    deviation of a new athlete's value (the hierarchy's population distribution); NaN for the
    others. ``diagnostics``: :func:`convergence_diagnostics` of these variables, when already
    computed (e.g. for the gate).
    """
    import arviz_stats

    if not 0.0 < prob < 1.0:
        raise ValueError(f"prob must be in (0, 1), got {prob}")
    post = _posterior(dt)
    names = _var_names(post, var_names)
    prior = dt["prior"].to_dataset() if "prior" in dt.children else None
    prior_sd = dict(prior_sd or {})
    population_sd = dict(population_sd or {})
    if diagnostics is None:
        diagnostics = convergence_diagnostics(dt, names)
    with np.errstate(divide="ignore", invalid="ignore"):
        stats = arviz_stats.summary(
            post[names], kind="stats", ci_prob=prob, ci_kind="eti", fmt="xarray", round_to="none"
        )
    lo_name, hi_name = _quantile_names(prob)
    # ArviZ names the interval's bounds e.g. eti90_lb / eti90_ub; the table, q05 / q95
    keys = [str(k) for k in stats["summary"].values]
    keys = [lo_name if k.endswith("_lb") else hi_name if k.endswith("_ub") else k for k in keys]
    stats = stats.assign_coords(summary=keys)
    summ = xr.concat([stats, diagnostics[names]], dim="summary")

    frames = []
    for name in names:
        template = post[name].isel(chain=0, draw=0, drop=True)
        if name in prior_sd:
            psd = xr.full_like(template, float(prior_sd[name]), dtype=float)
        elif prior is not None and name in prior:
            psd = prior[name].std(dim=[d for d in SAMPLE_DIMS if d in prior[name].dims])
        else:
            psd = xr.full_like(template, math.nan, dtype=float)
        frame = _element_frame(summ[name], template)
        frame.insert(0, "parameter", name)
        frame["prior_sd"] = psd.broadcast_like(template).transpose(*template.dims).values.ravel()
        frame["population_sd"] = (
            float(population_sd.get(name, math.nan)) if "athlete" in template.dims else math.nan
        )
        frames.append(frame)
    table = pd.concat(frames, ignore_index=True).rename(columns={"r_hat": "rhat"})
    with np.errstate(divide="ignore", invalid="ignore"):
        table["shrinkage"] = (table.sd / table.prior_sd).where(table.prior_sd > 0)
        pooled = (table.sd / table.population_sd).where(table.population_sd > 0)
    table["prior_dominated"] = table.shrinkage > 0.9  # NaN compares False
    table["population_dominated"] = pooled > 0.9
    columns = ["parameter", "athlete", "element", "mean", "sd", lo_name, hi_name, "rhat"]
    columns += ["ess_bulk", "ess_tail", "prior_sd", "shrinkage", "prior_dominated"]
    columns += ["population_sd", "population_dominated"]
    return table[columns]


def _element_frame(summary: xr.DataArray, template: xr.DataArray) -> pd.DataFrame:
    """One row per element of a variable (its non-sample dims in order, C order), with the
    ``summary`` entries as float columns and the ``athlete`` / ``element`` labels."""
    dims = list(template.dims)
    values = summary.broadcast_like(template).transpose("summary", *dims).values
    frame = pd.DataFrame(
        values.reshape(values.shape[0], -1).T.astype(float),
        columns=[str(k) for k in summary["summary"].values],
    )
    labels = [
        [str(v) for v in template[d].values] if d in template.coords else list(map(str, range(n)))
        for d, n in template.sizes.items()
    ]
    index = pd.MultiIndex.from_product(labels, names=dims) if dims else pd.RangeIndex(1)
    frame["athlete"] = list(index.get_level_values("athlete")) if "athlete" in dims else ""
    rest = [d for d in dims if d != "athlete"]
    frame["element"] = (
        [", ".join(t) for t in zip(*(index.get_level_values(d) for d in rest), strict=True)]
        if rest
        else ""
    )
    return frame


# --------------------------------------------------------------------------------------------
# internals


def _posterior(dt: xr.DataTree) -> xr.Dataset:
    if "posterior" not in dt.children:
        raise ValueError("the DataTree has no 'posterior' group")
    post = dt["posterior"].to_dataset()
    missing = [d for d in SAMPLE_DIMS if d not in post.dims]
    if missing:
        raise ValueError(f"the posterior has no {missing} dimension(s)")
    return post


def _var_names(post: xr.Dataset, var_names: Sequence[str] | None) -> list[str]:
    if var_names is None:
        return [str(v) for v in post.data_vars]
    if isinstance(var_names, str):
        var_names = [var_names]
    unknown = [v for v in var_names if v not in post.data_vars]
    if unknown:
        raise KeyError(f"not in the posterior: {unknown}; it has {sorted(map(str, post))}")
    return list(var_names)


def _elements(da: xr.DataArray) -> Iterable[tuple[tuple[int, ...], str]]:
    """(index over the non-sample dims, label such as ``alpha[A07]``) for every element."""
    other = [d for d in da.dims if d not in SAMPLE_DIMS]
    shape = tuple(da.sizes[d] for d in other)
    labels = [
        [str(v) for v in da[d].values] if d in da.coords else [str(i) for i in range(da.sizes[d])]
        for d in other
    ]
    for idx in np.ndindex(*shape):
        if not other:
            yield idx, str(da.name)
        else:
            inner = ", ".join(labels[k][i] for k, i in enumerate(idx))
            yield idx, f"{da.name}[{inner}]"


def _quantile_names(prob: float) -> tuple[str, str]:
    def name(p: float) -> str:
        pct = round(100.0 * p, 6)
        return f"q{int(pct):02d}" if pct == int(pct) else f"q{pct:g}"

    lo = (1.0 - prob) / 2.0
    return name(lo), name(1.0 - lo)


def _add(items: list[str], text: str | None) -> None:
    if text and text not in items:
        items.append(text)


def _nan_high(x: float) -> float:
    return math.inf if math.isnan(x) else x


def _nan_low(x: float) -> float:
    return -math.inf if math.isnan(x) else x


def _nan_max(xs) -> float:
    vals = [x for x in xs if not math.isnan(x)]
    return max(vals) if vals else math.nan


def _nan_min(xs) -> float:
    vals = [x for x in xs if not math.isnan(x)]
    return min(vals) if vals else math.nan
