"""What a ranking orders: one value per posterior draw and athlete.

The default, ``seconds_lost``, is computed by the simulator for every draw at a reference
condition shared by all athletes (a stated stroke rate and the cohort's median thrust scale),
so that it reflects technique, not force or the rate an athlete happened to row:

    seconds lost per 2000 m = 2000 / v(athlete) − 2000 / v(athlete with α = β = 0)   [s]

with v the mean speed of the periodic steady stroke and every other per-athlete parameter
(recovery blend, drive fraction) the athlete's own. ``w_dist_per_m`` (disturbance work per
metre) and ``speed`` come from the same strokes. Any per-athlete posterior variable can be
ranked too, and the seed's disturbance index (a point value per athlete) for comparison.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from .._errors import InputError
from ..features import DRI_WEIGHTS, disturbance_index
from ..infer import ModelSpec, params_at, read_config, spec_from_config
from ..sim import kinematics, replace, steady_state

__all__ = [
    "SIMULATED_METRICS",
    "MetricDraws",
    "metric_draws",
    "metric_names",
    "athlete_dri",
    "gate_warning",
    "RACE_DISTANCE",
    "athlete_values",
    "chunked",
    "CHUNK",
    "reference_stroke",
    "reference_rate",
    "seconds_lost",
    "simulated_metric",
]

RACE_DISTANCE = 2000.0  # [m]

#: Metrics the simulator computes at the reference condition: (unit, lower is better,
#: description).
SIMULATED_METRICS = {
    "seconds_lost": (
        "s",
        True,
        "seconds lost per 2000 m to disturbance (the athlete vs the same athlete with "
        "alpha = beta = 0)",
    ),
    "w_dist_per_m": ("J/m", True, "disturbance work per metre"),
    "speed": ("m/s", False, "mean boat speed"),
}
#: The seed's disturbance index, athlete mean over the cohort's z-scored strokes [-].
DRI = "dri"
#: Parameters whose verdicts a simulated metric rests on (thrust is set to the reference).
_SIMULATED_PARAMETERS = ("alpha", "beta", "recovery_blend", "drive_fraction")
#: Per-athlete variables for which more is better (the rest: less is better, see docs).
_HIGHER_IS_BETTER = frozenset({"thrust_scale"})
# Strokes per vectorized simulator call: larger chunks fall out of cache (several times slower
# per stroke on CPU), smaller ones pay more dispatch.
CHUNK = 1024


@dataclass(frozen=True)
class MetricDraws:
    """A metric's value for every posterior draw and athlete.

    Attributes
    ----------
    name : the metric (``seconds_lost``, a posterior variable, ``dri``, ...).
    values : float array [chain, draw, athlete], in ``unit``.
    athletes : athlete ids (the ``athlete`` coordinate).
    unit : e.g. ``"s"``; ``"-"`` for a dimensionless value.
    lower_is_better : the direction of "better".
    description : one line for the output.
    parameters : the per-athlete parameters the metric rests on (their verdicts matter).
    reference : the shared condition of a simulated metric (``stroke_rate_spm``,
        ``thrust_scale``); empty otherwise.
    point : True for a point value without posterior uncertainty (the DRI).
    invalid : athlete-draws whose steady stroke failed (simulated metrics; NaN there).
    """

    name: str
    values: np.ndarray
    athletes: tuple[str, ...]
    unit: str
    lower_is_better: bool
    description: str
    parameters: tuple[str, ...] = ()
    reference: dict = field(default_factory=dict)
    point: bool = False
    invalid: int = 0

    @property
    def better(self) -> str:
        """``"lower"`` or ``"higher"``."""
        return "lower" if self.lower_is_better else "higher"


def _posterior(tree, source):
    if "posterior" not in tree.children:
        raise InputError("the file has no posterior group", path=source)
    post = tree["posterior"].to_dataset()
    if "athlete" not in post.dims or post.sizes["athlete"] == 0:
        raise InputError(
            "the posterior has no athletes (no `athlete` dimension)",
            path=source,
            fix="use a posterior written by `rowbayes fit`",
        )
    return post


def gate_warning(tree, decision: str) -> str | None:
    """A WARNING line when the posterior file records a failed diagnostics gate (``rowbayes
    fit``'s R-hat, ESS, divergence and BFMI checks), a NOTE when its draws were not checked
    (SVI, least squares), else None: a decision computed from such draws inherits their
    problems, so it says so where it is shown."""
    attrs = tree.attrs
    if "gate_checked" in attrs and not int(attrs["gate_checked"]):
        method = attrs.get("gate_method", "not MCMC")
        return (
            f"NOTE: the fit is {method}, not NUTS: no convergence check applies to its draws "
            f"and their intervals may be too narrow; these {decision} inherit that"
        )
    if "gate_passed" not in attrs or int(attrs["gate_passed"]):
        return None
    problems = str(attrs.get("gate_problems", "")).split("; ")
    shown = "; ".join(problems[:2]) + ("; ..." if len(problems) > 2 else "")
    return (
        f"WARNING: the fit's diagnostics gate failed ({shown}): these {decision} come from "
        "draws that are not trustworthy yet; refit (more --draws and --warmup, or what the "
        "fit's gate suggests) before deciding on them"
    )


def _athlete_variables(post) -> list[str]:
    """Per-athlete posterior variables a user ranks on: dims exactly (chain, draw, athlete),
    not the sampler's latent coordinates (``*_z``, ``*_u``)."""
    return [
        str(k)
        for k, v in post.data_vars.items()
        if v.dims == ("chain", "draw", "athlete") and not str(k).endswith(("_z", "_u"))
    ]


def metric_names(tree, source: str | None = None) -> list[str]:
    """Every metric :func:`metric_draws` accepts for ``tree``, the default first."""
    post = _posterior(tree, source)
    return [*SIMULATED_METRICS, *_athlete_variables(post), DRI]


def metric_draws(
    tree,
    metric: str = "seconds_lost",
    *,
    rate_spm: float | None = None,
    lower_is_better: bool | None = None,
    features: pd.DataFrame | None = None,
    source: str | None = None,
) -> MetricDraws:
    """The values of ``metric`` for every posterior draw and athlete of ``tree``.

    Parameters
    ----------
    tree : posterior DataTree from ``rowbayes fit``.
    metric : one of :func:`metric_names`: ``seconds_lost`` (default), ``w_dist_per_m``,
        ``speed``, a per-athlete posterior variable, or ``dri``.
    rate_spm : reference stroke rate [strokes/min] of a simulated metric; default the model
        preset's rate.
    lower_is_better : override the metric's direction (default: less time lost, less
        disturbance work, less α and β, and for any other variable less, are better; more
        speed and more thrust scale are better).
    features : the features table (from ``rowbayes analyze``) for ``dri`` when the file's
        observed data lack its components.
    source : file name for error messages.
    """
    post = _posterior(tree, source)
    athletes = tuple(str(a) for a in post["athlete"].values)
    if metric in SIMULATED_METRICS:
        # without its source: the compiled simulator is keyed on the spec
        spec = dataclasses.replace(spec_from_config(read_config(tree), source or ""), source="")
        values, reference, invalid = simulated_metric(post, spec, metric, rate_spm, source)
        unit, lower, text = SIMULATED_METRICS[metric]
        text = (
            f"{text} at {reference['stroke_rate_spm']:g} spm and thrust scale "
            f"{reference['thrust_scale']:.3g} (the cohort's median)"
        )
        used = tuple(p for p in _SIMULATED_PARAMETERS if _per_athlete(spec, p))
        return MetricDraws(
            metric,
            values,
            athletes,
            unit,
            lower if lower_is_better is None else lower_is_better,
            text,
            used,
            reference,
            invalid=invalid,
        )
    if metric == DRI:
        dri, reason = athlete_dri(tree, features)
        if dri is None:
            raise InputError(f"--metric dri: {reason}", path=source)
        missing = [a for a in athletes if a not in dri.index]
        if missing:
            raise InputError(
                f"--metric dri: no strokes of athlete {missing[0]} in the features",
                path=source,
                fix="give the features table the posterior was fitted to",
            )
        row = dri.loc[list(athletes)].to_numpy(float)
        shape = (post.sizes["chain"], post.sizes["draw"], len(athletes))
        return MetricDraws(
            DRI,
            np.broadcast_to(row, shape).copy(),
            athletes,
            "-",
            True if lower_is_better is None else lower_is_better,
            "the seed's disturbance index (a point value: no posterior uncertainty)",
            point=True,
        )
    variables = _athlete_variables(post)
    if metric not in variables:
        raise InputError(
            f"unknown metric {metric!r}",
            path=source,
            fix=f"choose from {', '.join([*SIMULATED_METRICS, *variables, DRI])}",
        )
    lower = metric not in _HIGHER_IS_BETTER
    return MetricDraws(
        metric,
        np.asarray(post[metric].transpose("chain", "draw", "athlete").values, dtype=float),
        athletes,
        "-",
        lower if lower_is_better is None else lower_is_better,
        f"posterior {metric}",
        (metric,),
    )


def _per_athlete(spec: ModelSpec, name: str) -> bool:
    return any(p.name == name and p.level == "athlete" for p in spec.parameters)


def reference_rate(spec: ModelSpec, rate_spm=None) -> float:
    """The reference stroke rate [strokes/min]: ``rate_spm``, or the preset's; an InputError
    when the simulator does not accept it."""
    base = spec.base_params()
    rate = float(base.stroke_rate_spm if rate_spm is None else rate_spm)
    try:
        replace(base, stroke_rate_spm=rate)
    except ValueError as err:
        raise InputError(f"--rate {rate:g}: {err}") from None
    return rate


def simulated_metric(post, spec: ModelSpec, metric: str, rate_spm=None, source=None, thrust=None):
    """[chain, draw, athlete] values of a simulated metric (one of :data:`SIMULATED_METRICS`)
    for the natural-scale draws in the dataset ``post``, the reference condition and the
    number of athlete-draws whose steady stroke failed. ``thrust``: the reference thrust scale,
    default the cohort's median in ``post`` (a calibration study passes its draws' to the
    truth's)."""
    rate = reference_rate(spec, rate_spm)
    chains, draws, n = post.sizes["chain"], post.sizes["draw"], post.sizes["athlete"]
    values = {
        k: x.reshape(-1)
        for k, x in athlete_values(post, spec, source).items()
        if k != "thrust_scale"  # set to the reference below
    }
    if thrust is None:
        thrust = _reference_thrust(post, spec)
    v, v_clean, w_dist, valid = _reference_strokes(values, rate, thrust, spec)
    out = {
        "seconds_lost": seconds_lost(v, v_clean),
        "w_dist_per_m": w_dist,
        "speed": v,
    }[metric]
    out = np.where(valid, out, np.nan).reshape(chains, draws, n)
    reference = {"stroke_rate_spm": rate, "thrust_scale": thrust}
    return out, reference, int((~valid).sum())


def athlete_values(post, spec: ModelSpec, source=None) -> dict[str, np.ndarray]:
    """Every parameter the model ``spec`` has, per draw and athlete of the posterior dataset
    ``post``: name -> natural-scale values [chain, draw, athlete] (a fixed parameter's value
    and a pooled one's draw repeated over the athletes), as :func:`~rowbayes.infer.params_at`
    takes them."""
    chains, draws, n = post.sizes["chain"], post.sizes["draw"], post.sizes["athlete"]
    values = {}
    for ps in spec.parameters:
        if ps.level == "fixed":
            x = np.full((chains, draws, n), ps.value, dtype=float)
        elif ps.name not in post:
            raise InputError(
                f"the posterior lacks {ps.name}, which its model infers",
                path=source,
                fix="use a posterior written by `rowbayes fit`",
            )
        else:
            da = post[ps.name]
            if "athlete" not in da.dims:  # pooled: one value per draw for every athlete
                da = da.expand_dims(athlete=post["athlete"].values)
            x = np.asarray(da.transpose("chain", "draw", "athlete").values, dtype=float)
        values[ps.name] = x
    return values


def chunked(fn, values: dict, chunk: int = CHUNK) -> tuple:
    """``fn`` (a jitted, vectorized function of a dict of equal-length arrays that returns a
    tuple of arrays over the same axis) applied in fixed-size chunks, the last one padded:
    larger batches fall out of cache on a CPU, and one chunk size compiles once."""
    size = len(next(iter(values.values())))
    pad = -size % chunk
    padded = {
        k: jnp.asarray(np.concatenate([v, np.repeat(v[:1], pad, axis=0)]))
        for k, v in values.items()
    }
    outs = [
        fn({k: x[i : i + chunk] for k, x in padded.items()}) for i in range(0, size + pad, chunk)
    ]
    return tuple(
        np.concatenate([np.asarray(o[j]) for o in outs])[:size] for j in range(len(outs[0]))
    )


def _reference_thrust(post, spec: ModelSpec) -> float:
    """The cohort's median thrust scale: the median over athletes of each athlete's posterior
    median (a fixed or pooled thrust scale: its value, or its posterior median)."""
    for ps in spec.parameters:
        if ps.name != "thrust_scale":
            continue
        if ps.level == "fixed":
            return float(ps.value)
        da = post["thrust_scale"]
        if "athlete" in da.dims:
            return float(np.median(da.median(("chain", "draw")).values))
        return float(da.median().values)
    return 1.0


def _reference_strokes(values: dict, rate: float, thrust: float, spec: ModelSpec):
    """Of every athlete-draw in ``values`` (name -> natural-scale values [athlete-draw]) at
    ``rate`` and the thrust scale ``thrust``: the steady stroke's mean speed [m/s], the same
    stroke's with α = β = 0, its disturbance work per metre [J/m] and whether both solves
    held, in chunks through one compiled, vectorized solve (:func:`chunked`)."""
    return chunked(lambda chunk: _stroke_chunk(chunk, rate, thrust, spec), values)


@partial(jax.jit, static_argnums=3)
def _stroke_chunk(values: dict, rate, thrust, spec: ModelSpec):
    return jax.vmap(lambda vals: reference_stroke(vals, rate, thrust, spec))(values)


def reference_stroke(values: dict, rate, thrust, spec: ModelSpec):
    """One athlete's steady stroke at the reference condition (``rate`` [strokes/min], thrust
    scale ``thrust``; ``values``: the other parameters, natural scale, as the model builds its
    Params): its mean speed [m/s], the same stroke's with α = β = 0, its disturbance work per
    metre [J/m] and whether both solves held. Differentiable in ``values``."""
    grid = {"n_drive": spec.n_drive, "n_recovery": spec.n_recovery}
    q = params_at({**values, "thrust_scale": thrust}, rate, spec)
    kin = kinematics(q, **grid)  # pitch does not depend on drag: shared by both strokes
    st = steady_state(q, kinematics=kin, **grid)
    clean = steady_state(replace(q, alpha=0.0, beta=0.0), kinematics=kin, **grid)
    return st.v_mean, clean.v_mean, st.disturbance_per_distance, st.valid & clean.valid


def seconds_lost(v, v_clean):
    """Seconds lost per 2000 m to disturbance from a stroke's mean speed and the same stroke's
    with α = β = 0 [m/s]."""
    return RACE_DISTANCE / v - RACE_DISTANCE / v_clean


def athlete_dri(tree, features: pd.DataFrame | None = None):
    """The seed's disturbance index per athlete (:func:`rowbayes.features.disturbance_index`
    z-scored over all the cohort's strokes, then each athlete's mean; lower = less
    disturbance), from ``features`` if given, else from the file's observed data.

    Returns ``(pd.Series indexed by athlete id, "")`` or ``(None, reason)`` when a component
    is missing (the shipped hull-IMU models do not observe ``pitch_rate_hf_energy``).
    """
    need = list(DRI_WEIGHTS)
    if features is not None:
        missing = [c for c in ["athlete_id", *need] if c not in features.columns]
        if missing:
            return None, f"the features table lacks {', '.join(missing)}"
        ids = features["athlete_id"].astype(str).to_numpy()
        table = {c: pd.to_numeric(features[c], errors="coerce").to_numpy(float) for c in need}
    else:
        if "observed_data" not in tree.children:
            return None, "the file has no observed data (pass the features table: --features)"
        obs = tree["observed_data"].to_dataset()
        name = next((k for k, v in obs.data_vars.items() if "feature" in v.dims), None)
        names = [] if name is None else [str(f) for f in obs[name]["feature"].values]
        missing = [c for c in need if c not in names]
        if name is None or missing or "stroke_athlete" not in obs.coords:
            what = ", ".join(missing) or "the strokes' athletes"
            return None, (f"the model did not observe {what} (pass the features table: --features)")
        da = obs[name]
        table = {c: np.asarray(da.sel(feature=c).values, dtype=float) for c in need}
        ids = np.asarray(obs["stroke_athlete"].values).astype(str)
    index = disturbance_index(table)
    return pd.Series(index).groupby(ids).mean(), ""
