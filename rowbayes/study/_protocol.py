"""`rowbayes design protocol`: what a protocol a coach can choose would settle, before it is
rowed.

A protocol is a sensor set, stroke rates (one rate, or rate steps with the strokes split
evenly), strokes per athlete per session, a sensor noise factor (on the design table's stroke
noise) and a number of sessions. The fitted model gives each athlete one offset per feature
for all their strokes, so to it more sessions are more strokes, never fresh offsets (a model
with one offset per session would gain more; rowbayes does not fit one). For each, over
``replicates`` cohorts drawn from the config's hierarchical prior
(the design table's number of athletes), with the linearised model of
:mod:`rowbayes.study._local`:

- the expected posterior sd of each per-athlete parameter (Laplace) over the prior's, and of
  the ranking metric (seconds lost per 2000 m at the reference rate and thrust, by the delta
  method) [s];
- P(correct top k): the chance that the k athletes whose metric is best at their posterior
  mean parameters are the true top k. Each athlete's posterior mean is the linear-Gaussian
  one, m = μ₀ + Σ (F (u − μ₀) + w) with w ~ N(0, F) (the data's score): shrunk to the prior
  where the data say little, so a prior-dominated metric ranks at chance, as in a fit;
- the expected information gain about one athlete's parameters [nats], bracketed by the
  prior-contrastive lower bound and the nested Monte Carlo upper bound (Foster et al. 2020)
  with the exact likelihood of the per-rate mean features (not linearised), and the Laplace
  value ½ log det(I + P⁻¹ F) beside them.

The answer a coach asks for comes last: per sensor set, the smallest protocol (fewest strokes
per athlete over all sessions) whose P(correct top k) reaches the target, with its Monte Carlo
error; or that none in the grid does. The population's own learning in a hierarchical fit is
left out (each athlete against the prior), which makes these numbers a little pessimistic
about well-measured parameters and not about prior-dominated ones.

Rate steps gain because the fitted model gives each athlete one offset per feature for the
whole session, at every rate: differences between rates are then free of it. How much of the
error budget's offsets change with the rate was not measured; where they do, the steps gain
less than these numbers say, and the summary says so.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import math
from dataclasses import dataclass
from dataclasses import replace as dc_replace

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from scipy.special import logsumexp

from .._errors import InputError
from ..decide import reference_rate, reference_stroke, seconds_lost
from ..infer import ModelSpec, to_natural, to_sampling
from ._executor import require_study_settings, run_tasks
from ._local import LocalModel, fisher, local_model, posterior_cov, sensor_sets

__all__ = ["protocol_study", "protocol_unit", "ProtocolJob", "parse_rates"]

#: Outer and inner draws of the information-gain bounds (the lower bound cannot exceed
#: log(inner + 1) nats).
_EIG_OUTER, _EIG_INNER = 256, 1023


def parse_rates(text: str, table: pd.DataFrame) -> list[tuple[float, ...]]:
    """Rate protocols from ``--rates``: ``one`` is the design table's median stroke rate;
    otherwise comma-separated rates [strokes/min]; protocols separated by ``;``."""
    out = []
    for item in text.split(";"):
        item = item.strip()
        if item == "one":
            rate = pd.to_numeric(table["stroke_rate_spm"], errors="coerce").median()
            out.append((round(float(rate), 1),))
            continue
        try:
            rates = tuple(float(r) for r in item.split(","))
        except ValueError:
            raise InputError(
                f"--rates: {item!r} is not 'one' or comma-separated stroke rates",
                fix="e.g. --rates 'one;20,24,28,32'",
            ) from None
        out.append(rates)
    return out


@dataclass(frozen=True, eq=False)
class ProtocolJob:
    """Everything a worker needs to compute a protocol study's units of work (picklable):
    the config and design table, the sensor sets [(name, features)], the grid's axes, the
    k of P(correct top k), the cohorts and the seed, and the posterior (or None)."""

    spec: ModelSpec
    table: pd.DataFrame
    sets: tuple
    rate_sets: tuple
    strokes: tuple
    noise: tuple
    sessions: tuple
    top: int
    replicates: int
    seed: int
    tree: object = None

    def key(self) -> str:
        """What the shared computation is made of (equal keys: equal results)."""
        h = hashlib.sha256()
        h.update(pd.util.hash_pandas_object(self.table, index=False).to_numpy().tobytes())
        h.update(repr((self.spec, self.sets, self.rate_sets, self.replicates, self.seed)).encode())
        if self.tree is not None:
            post = self.tree["posterior"].to_dataset()
            for name in sorted(post.data_vars):
                h.update(name.encode() + np.ascontiguousarray(post[name].values).tobytes())
        return h.hexdigest()


@dataclass(frozen=True)
class _Shared:
    """What every protocol of a study shares: the linearised model, the cohorts u
    [replicate, athlete, param], their metric and its gradient, which points solved (``ok``,
    per point; ``keep``, per cohort), the feature Jacobians per rate, the common random
    numbers of P(top k) and the information-gain bounds' draws."""

    model: LocalModel
    u: np.ndarray
    metric: np.ndarray
    grad: np.ndarray
    ok: np.ndarray
    keep: np.ndarray
    J: dict
    z_w: np.ndarray
    mu: dict
    eig_pool: np.ndarray
    eig_noise: tuple


#: This process's shared computations, by ProtocolJob.key (a worker runs several units of one
#: study; the main process makes it before any unit runs).
_SHARED: dict[str, _Shared] = {}


def _shared(job: ProtocolJob) -> _Shared:
    """``job``'s shared computation, made once per process (the last study's is kept)."""
    key = job.key()
    if key not in _SHARED:
        _SHARED.clear()
        _SHARED[key] = _compute_shared(job)
    return _SHARED[key]


def _compute_shared(job: ProtocolJob) -> _Shared:
    """The cohorts, their metric, Jacobians and random numbers, in one fixed order of draws
    from ``job.seed`` (so every process makes the same)."""
    features = [f for _, feats in job.sets for f in feats]
    model = local_model(job.spec, job.table, features, job.tree)
    n_athletes = job.table["athlete_id"].astype(str).nunique()
    rng = np.random.default_rng(job.seed)
    if job.tree is None:
        u = _cohorts(model, rng, job.replicates, n_athletes)  # [replicate, athlete, param]
    else:
        u = _posterior_cohorts(model, job.tree, job.replicates)
    flat = u.reshape(-1, u.shape[-1])
    all_rates = sorted({r for rs in job.rate_sets for r in rs})
    J = {r: model.at(flat, np.full(len(flat), r))[1] for r in all_rates}
    metric, grad = _metric(model, flat)
    ok = (
        np.isfinite(metric)
        & np.isfinite(grad).all(-1)
        & np.all([np.isfinite(J[r]).all((1, 2)) for r in all_rates], axis=0)
    )
    keep = ok.reshape(job.replicates, n_athletes).all(axis=1)  # cohorts whose strokes solved
    if not keep.any():
        raise InputError(
            "no simulated cohort's strokes could be solved at these rates",
            fix="check --rates against the preset's stroke rates",
        )
    # unsolved athletes carry no information (their cohorts are left out of P(top k))
    J = {r: np.where(ok[:, None, None], j, 0.0) for r, j in J.items()}
    grad = np.where(ok[:, None], grad, 0.0)
    z_w = rng.standard_normal(u.shape)  # common random numbers for every protocol
    # the information-gain bounds: their own prior draws of one athlete, a fixed number
    eig_rng = np.random.default_rng([job.seed, 1])
    eig_u = model.prior_points(eig_rng, _EIG_OUTER + _EIG_INNER)
    mu = {r: model.at(eig_u, np.full(len(eig_u), r))[0] for r in all_rates}
    eig_ok = np.all([np.isfinite(m).all(1) for m in mu.values()], axis=0)
    eig_noise = (  # ε per (feature, rate) and ζ per feature of the outer draws' data
        eig_rng.standard_normal((_EIG_OUTER, len(model.features), max(map(len, job.rate_sets)))),
        eig_rng.standard_normal((_EIG_OUTER, len(model.features))),
    )
    return _Shared(model, u, metric, grad, ok, keep, J, z_w, mu, np.flatnonzero(eig_ok), eig_noise)


def protocol_unit(job: ProtocolJob, set_name: str) -> pd.DataFrame:
    """The rows of every protocol of one sensor set (``protocols.csv``'s columns): the unit
    of work of :func:`protocol_study`, run on any backend. It depends on its arguments only:
    the shared computation is remade, the same, in a process that lacks it."""
    require_study_settings()
    sh = _shared(job)
    model, u, ok = sh.model, sh.u, sh.ok
    feats = dict(job.sets)[set_name]
    idx = model.select(feats)
    grid = itertools.product(job.rate_sets, job.strokes, job.noise, job.sessions)
    rows = []
    for rs, n, factor, n_sessions in grid:
        counts = np.full(len(rs), n / len(rs))
        jac = np.stack([sh.J[r][:, idx] for r in rs], axis=1)  # [point, rate, feature, param]
        sigma = factor * model.sigma[idx]
        # the fit gives an athlete one offset per feature for all their strokes: more sessions
        # are more strokes to it, not fresh offsets
        info = fisher(jac, counts * n_sessions, sigma, model.offset[idx])
        cov = posterior_cov(info, model.prior_sd)
        sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))
        metric_sd = np.sqrt(np.einsum("np,npq,nq->n", sh.grad, cov, sh.grad))
        p, se = _p_top_k(model, u, sh.metric, info, cov, sh.z_w, sh.keep, job.top)
        lower, lower_se, upper, upper_se = _eig_bounds(
            model, sh.mu, rs, idx, counts, sigma, n_sessions, sh.eig_pool, sh.eig_noise
        )
        laplace = (
            0.5
            * np.linalg.slogdet(
                info * np.multiply.outer(*[model.prior_sd] * 2) + np.eye(len(model.prior_sd))
            )[1]
        )
        row = {
            "sensors": set_name,
            "rates": ",".join(f"{r:g}" for r in rs),
            "strokes": int(n),
            "noise": float(factor),
            "sessions": int(n_sessions),
            "strokes_total": int(n * n_sessions),
        }
        row |= {
            f"sd_ratio_{name}": float(np.median(sd[ok, i] / model.prior_sd[i]))
            for i, name in enumerate(model.names)
        }
        spread = np.std(sh.metric.reshape(u.shape[:2])[sh.keep], axis=1)
        row |= {
            "metric_sd_s": float(np.median(metric_sd[ok])),
            "metric_spread_s": float(np.median(spread)),
            "p_top_k": p,
            "p_top_k_se": se,
            "eig_lower_nats": lower,
            "eig_lower_se": lower_se,
            "eig_upper_nats": upper,
            "eig_upper_se": upper_se,
            "eig_laplace_nats": float(np.median(laplace[ok])),
        }
        rows.append(row)
    return pd.DataFrame(rows)


def protocol_study(
    spec: ModelSpec,
    table: pd.DataFrame,
    folder,
    *,
    progress: bool = True,
    sensors: str | None = None,
    strokes_per_athlete=(10, 20, 50, 100, 200),
    rates: str = "one",
    noise=(1.0,),
    sessions=(1,),
    top: int = 3,
    target: float = 0.9,
    replicates: int = 400,
    seed: int = 0,
    tree=None,
    backend: str = "vmap",
    workers: int = 2,
    scheduler: str | None = None,
) -> str:
    """Run the study (module docstring) into ``folder`` and return its Markdown summary.
    Writes ``protocols.csv`` (one row per protocol), ``smallest.csv``, ``summary.json``,
    ``summary.md`` and ``p_top_k.png``. With ``tree`` (a posterior of ``spec`` fitted to
    ``table``) the cohorts are its draws (the given cohort, as uncertain as the fit says) and
    its noise, offsets and population stand in for the budget and the prior.

    Each sensor set's protocols are a unit of work (:func:`protocol_unit`), written to
    ``folder.parts`` as it finishes and skipped by a rerun with the same settings, on the
    executor's ``backend`` (``vmap``: this process; ``processes``; ``dask``, or the cluster at
    ``scheduler``; see :mod:`rowbayes.study._executor`). Every worker first remakes the
    computation the protocols share (the cohorts' Jacobians and metric), as this process
    does before any unit runs."""
    if scheduler is not None:
        backend = "dask"
    sets = sensor_sets(spec, table, sensors)
    rate_sets = parse_rates(rates, table)
    for rs in rate_sets:
        for r in rs:
            reference_rate(spec, r)  # an InputError for a rate the simulator cannot row
    n_athletes = table["athlete_id"].astype(str).nunique()
    if top >= n_athletes:
        raise InputError(
            f"--top {top}: the design table has {n_athletes} athletes",
            fix=f"use a k below {n_athletes}",
        )
    if not 0 < target < 1:
        raise InputError(f"--target {target:g} is not a probability", fix="e.g. --target 0.9")
    job = ProtocolJob(
        dc_replace(spec, source=""),
        table,
        tuple((name, tuple(feats)) for name, feats in sets.items()),
        tuple(rate_sets),
        tuple(strokes_per_athlete),
        tuple(noise),
        tuple(sessions),
        top,
        replicates,
        seed,
        tree,
    )
    shared = _shared(job)  # here, so that a design no cohort of which solves fails here
    tasks = {f"sensors-{name}": (job, name) for name, _ in job.sets}
    parts = run_tasks(
        protocol_unit,
        tasks,
        folder,
        backend=backend,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        desc="sensor sets",
    )
    result = pd.concat(list(parts.values()), ignore_index=True)
    smallest = _smallest(result, target)
    folder.write_table("protocols.csv", result)
    folder.write_table("smallest.csv", smallest)
    _plot(result, top, target, folder)
    chance = 1.0 / math.comb(n_athletes, top)
    cohorts = int(shared.keep.sum())
    summary = {
        "study": "protocol",
        "athletes": n_athletes,
        "top_k": top,
        "target": target,
        "cohorts": cohorts,
        "chance": chance,
        "protocols": result.to_dict(orient="records"),
        "smallest": smallest.to_dict(orient="records"),
    }
    folder.write_json("summary.json", summary)
    origin = "the config's prior" if tree is None else "the posterior's draws"
    text = _markdown(result, smallest, n_athletes, top, target, cohorts, chance, origin)
    folder.write_text("summary.md", text)
    return text


def _cohorts(model: LocalModel, rng, replicates: int, n: int) -> np.ndarray:
    """Cohorts from the config's hierarchical prior: per parameter a population location
    ~ N(loc), spread scale_min + |N(0, scale_prior)|, athletes ~ N(location, spread), on the
    sampling scale [replicate, athlete, param]."""
    out = np.empty((replicates, n, len(model.athlete)))
    for i, p in enumerate(model.athlete):
        loc = p.loc.loc + p.loc.scale * rng.standard_normal(replicates)
        spread = p.scale_min + np.abs(p.scale_prior * rng.standard_normal(replicates))
        out[:, :, i] = loc[:, None] + spread[:, None] * rng.standard_normal((replicates, n))
    return out


def _posterior_cohorts(model: LocalModel, tree, replicates: int) -> np.ndarray:
    """``replicates`` posterior draws (evenly spaced over chains and draws) of every athlete's
    parameters on the sampling scale [replicate, athlete, param]."""
    post = tree["posterior"].to_dataset()
    x = np.stack(
        [
            np.asarray(
                to_sampling(p.transform, post[p.name].transpose("chain", "draw", "athlete").values)
            )
            for p in model.athlete
        ],
        axis=-1,
    )
    x = x.reshape(-1, *x.shape[2:])
    return x[np.linspace(0, len(x) - 1, replicates).round().astype(int)]


def _metric(model: LocalModel, u: np.ndarray, grad: bool = True):
    """Seconds lost per 2000 m [point] at the reference rate and the prior median thrust
    scale (NaN where a solve failed), and with ``grad`` its gradient with respect to u
    [point, param]."""
    fn = _metric_fn(model.spec, model.athlete, tuple(sorted(model.fixed.items())), grad)
    out = [fn(jnp.asarray(u[i : i + 256])) for i in range(0, len(u), 256)]
    values = np.concatenate([np.where(np.asarray(ok), np.asarray(s), np.nan) for s, ok, _ in out])
    if not grad:
        return values
    return values, np.concatenate([np.asarray(g) for _, _, g in out])


@functools.cache
def _metric_fn(spec: ModelSpec, athlete: tuple, fixed: tuple, grad: bool):
    rate, thrust = reference_rate(spec), _prior_thrust(spec)
    fixed = {k: v for k, v in fixed if k != "thrust_scale"}

    def one(x):
        values = {p.name: to_natural(p.transform, x[i]) for i, p in enumerate(athlete)}
        values = {k: v for k, v in values.items() if k != "thrust_scale"} | fixed
        v, v_clean, _, valid = reference_stroke(values, rate, thrust, spec)
        s = seconds_lost(v, v_clean)
        return s, (s, valid)

    if grad:
        jac = jax.jacfwd(one, has_aux=True)
        return jax.jit(jax.vmap(lambda x: (lambda g, aux: (*aux, g))(*jac(x))))
    return jax.jit(jax.vmap(lambda x: (*one(x)[1], None)))


def _prior_thrust(spec: ModelSpec) -> float:
    for p in spec.parameters:
        if p.name == "thrust_scale":
            return float(p.value if p.level == "fixed" else to_natural(p.transform, p.loc.loc))
    return 1.0


def _p_top_k(model, u, metric, info, cov, z_w, keep, k: int):
    """P(the k best posterior-mean metrics are the true k best) over the cohorts ``keep``,
    and its binomial standard error (module docstring: the linear-Gaussian posterior mean)."""
    shape = u.shape
    mu0 = model.prior_mean()
    flat_u = u.reshape(-1, shape[-1])
    vals, vecs = np.linalg.eigh(info)
    root = vecs * np.sqrt(np.maximum(vals, 0.0))[:, None, :]  # F = root rootᵀ
    w = np.einsum("npq,nq->np", root, z_w.reshape(-1, shape[-1]))
    m = mu0 + np.einsum("npq,nq->np", cov, np.einsum("npq,nq->np", info, flat_u - mu0) + w)
    estimate = _metric(model, m, grad=False)  # the metric at the posterior mean
    truth = metric.reshape(shape[:2])[keep]
    est = np.nan_to_num(estimate.reshape(shape[:2])[keep], nan=np.inf)
    best_true = np.sort(np.argsort(truth, axis=1)[:, :k], axis=1)
    best_est = np.sort(np.argsort(est, axis=1)[:, :k], axis=1)
    hit = np.all(best_true == best_est, axis=1)
    p = float(hit.mean())
    return p, float(np.sqrt(max(p * (1 - p), 1.0 / len(hit)) / len(hit)))


def _eig_bounds(model, mu, rates, idx, counts, sigma, sessions, pool, noise):
    """Prior-contrastive lower and nested Monte Carlo upper bounds on the expected
    information gain about one athlete's parameters [nats], each with its Monte Carlo
    standard error. The data: the per-rate mean features of all ``sessions`` sessions'
    strokes ~ N(μ(u), C_f), one offset for all of them (as the fit has). ``noise``:
    (ε [outer, feature, rate], ζ [outer, feature]) standard normals, y = μ + D^½ ε + s ζ 1."""
    outer, inner = pool[:_EIG_OUTER], pool[_EIG_OUTER:]
    noise = (noise[0][: len(outer)], noise[1][: len(outer)])
    means = np.stack([mu[r][:, idx] for r in rates], axis=-1)  # [point, feature, rate]
    d_inv = sessions * counts[None, :] / sigma[:, None] ** 2  # [feature, rate]
    s2 = model.offset[idx] ** 2  # one offset for all sessions, as the fit has
    k = s2 / (1.0 + s2 * d_inv.sum(axis=1))  # [feature]
    eps, zeta = noise[0][:, idx, : len(rates)], noise[1][:, idx]
    y = means[outer] + eps / np.sqrt(d_inv)[None] + (np.sqrt(s2) * zeta)[:, :, None]
    ll_own = -0.5 * _quad(y - means[outer], d_inv, k)  # [outer]
    ll = -0.5 * _quad(y[:, None] - means[inner][None], d_inv, k)  # [outer, inner]
    ll = np.where(np.isfinite(ll), ll, -np.inf)
    both = np.concatenate([ll_own[:, None], ll], axis=1)
    lower = ll_own - logsumexp(both, axis=1) + np.log(len(inner) + 1)
    upper = ll_own - logsumexp(ll, axis=1) + np.log(len(inner))
    good = np.isfinite(lower) & np.isfinite(upper)
    lo, up = lower[good], upper[good]
    n = max(len(lo), 1)
    return (
        float(lo.mean()),
        float(lo.std() / np.sqrt(n)),
        float(up.mean()),
        float(up.std() / np.sqrt(n)),
    )


def _quad(x, d_inv, k):
    """xᵀ C⁻¹ x summed over features for x [..., feature, rate] (Sherman–Morrison)."""
    a = np.sum(d_inv * x**2, axis=-1) - k * np.sum(d_inv * x, axis=-1) ** 2
    return a.sum(axis=-1)


def _smallest(result: pd.DataFrame, target: float) -> pd.DataFrame:
    """Per sensor set: the protocol with the fewest strokes per athlete (over all sessions)
    whose P(correct top k) reaches ``target`` (ties: the lower noise factor is not assumed,
    the first in the grid), or a row saying none does."""
    rows = []
    for s, g in result.groupby("sensors", sort=False):
        ok = g[g["p_top_k"] >= target].sort_values(
            ["strokes_total", "p_top_k"], ascending=[True, False]
        )
        if ok.empty:
            best = g.sort_values("p_top_k", ascending=False).iloc[0]
            rows.append({"sensors": s, "reached": False} | best.drop("sensors").to_dict())
        else:
            rows.append({"sensors": s, "reached": True} | ok.iloc[0].drop("sensors").to_dict())
    return pd.DataFrame(rows)


def _plot(result: pd.DataFrame, top: int, target: float, folder) -> None:
    from ..report import protocol_figure

    folder.write_figure("p_top_k.png", protocol_figure(result, top, target))


def _markdown(result, smallest, n, top, target, cohorts, chance, origin) -> str:
    lines = [
        "# Protocol design",
        "",
        f"{cohorts} cohorts of {n} athletes from {origin}; the ranking metric is "
        "seconds lost per 2000 m to disturbance at the reference rate. P(correct top "
        f"{top}) by chance: {chance:.3g}.",
        "",
        "## The smallest protocol that ranks the top k",
        "",
    ]
    for r in smallest.itertuples():
        p = f"P = {r.p_top_k:.2f} ± {r.p_top_k_se:.2f}"
        what = f"{r.strokes} strokes per athlete at rates {r.rates}"
        if r.sessions != 1:
            what += f" in each of {r.sessions} sessions"
        if r.noise != 1:
            what += f", sensor noise ×{r.noise:g}"
        if r.reached:
            lines.append(f"- {r.sensors}: {what} ({p})")
        else:
            series = result[
                (result["sensors"] == r.sensors)
                & (result["rates"] == r.rates)
                & (result["noise"] == r.noise)
                & (result["sessions"] == r.sessions)
            ].sort_values("strokes")
            gain = series["p_top_k"].iloc[-1] - series["p_top_k"].iloc[0]
            if gain > 2 * np.hypot(*series["p_top_k_se"].iloc[[0, -1]]):
                why = (
                    "P still grows with strokes there: a longer protocol or more sessions "
                    "than the grid's may reach it"
                )
            else:
                why = (
                    "more strokes do not move it: the metric rests on what these sensors "
                    "cannot tell apart from the error budget's offsets (see `rowbayes design "
                    "identifiability`)"
                )
            lines.append(
                f"- {r.sensors}: no protocol in the grid reaches {target:g}; the best is {what} "
                f"({p}); {why}."
            )
    if result["rates"].str.contains(",").any():
        lines += [
            "",
            "Rate steps gain here because the fitted model gives each athlete one offset per "
            "feature for the whole session, at every rate, so differences between rates are "
            "free of it. How much of the error budget's offsets change with the rate was not "
            "measured: where they do, the steps gain less than these numbers say.",
        ]
    names = [c.removeprefix("sd_ratio_") for c in result.columns if c.startswith("sd_ratio_")]
    sd_cols = [f"sd_ratio_{n}" for n in names]
    lines += [
        "",
        "## Every protocol",
        "",
        "| sensors | rates | strokes | noise | sessions | "
        + " | ".join(f"sd {n}" for n in names)
        + " | metric sd [s] | P(top k) | EIG [nats]: Laplace (bounds) |",
        "|---" * (8 + len(sd_cols)) + "|",
    ]
    for r in result.to_dict(orient="records"):
        lines.append(
            f"| {r['sensors']} | {r['rates']} | {r['strokes']} | {r['noise']:g} | "
            f"{r['sessions']} | "
            + " | ".join(f"{r[c]:.2f}" for c in sd_cols)
            + f" | {r['metric_sd_s']:.2f} | {r['p_top_k']:.2f} ± {r['p_top_k_se']:.2f} | "
            f"{r['eig_laplace_nats']:.1f} ({r['eig_lower_nats']:.1f}–{r['eig_upper_nats']:.1f}) |"
        )
    lines += [
        "",
        "sd: predicted posterior sd over the prior's; metric sd: of seconds lost (the cohort's "
        "spread of it is in protocols.csv, metric_spread_s); EIG: bounds on the expected "
        "information gain about one athlete's parameters, linearised (Laplace) and bracketed "
        "without linearising by the prior-contrastive lower bound (at most "
        f"log({_EIG_INNER + 1}) = {np.log(_EIG_INNER + 1):.1f} nats) and the nested Monte "
        "Carlo upper bound (loose where the data say much).",
        "",
    ]
    return "\n".join(lines)
