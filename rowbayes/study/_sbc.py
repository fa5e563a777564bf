"""Simulation-based calibration: prior -> simulated features -> NUTS fit -> rank of the truth.

If the inference is calibrated, the rank of each true parameter among (thinned) posterior
draws is uniform on 0..L over replicates (Talts et al. 2018), and every central interval
covers the truth at its nominal rate.

Replicate i draws its parameters and data, and runs its chains, from the key
``fold_in(key(seed), i)``: which replicates it runs with does not change it (the chunk size
and the number of devices can, in the last bits, which the chains amplify). A
batch of replicates runs one chain per device, each replicate's warmup pooling its own
chains (:class:`_Fit`, compiled once and reused for every batch); :func:`sbc` runs one batch,
:func:`sbc_study` runs chunks of ``chunk`` replicates as the units of work of a resumable
study on any executor backend.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass
from dataclasses import replace as dc_replace
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from jax.flatten_util import ravel_pytree
from numpyro.handlers import substitute, trace
from numpyro.infer import Predictive
from numpyro.infer.util import constrain_fn, potential_energy
from scipy import stats

from .._errors import InputError
from .._jax import STUDY_HOST_DEVICES
from ..infer import (
    CHAIN_AXIS,
    CohortData,
    ModelSpec,
    cohort_data,
    nuts_chain,
    prior_draws,
    rowing_model,
    to_sampling,
)
from ..sim import SEED_MOCK_REAL, Corruption
from ._executor import require_study_settings, run_tasks
from ._through import PipelineReplicates

__all__ = [
    "SBCResult",
    "sbc",
    "sbc_study",
    "rank_uniformity",
    "pit_uniformity",
    "interval_coverage",
    "binomial_range",
    "LEVELS",
]

#: Nominal levels of the central intervals whose coverage a study reports.
LEVELS = (0.5, 0.8, 0.9, 0.95)
#: Test quantities beside the per-athlete parameters.
LOG_LIKELIHOOD = "log_likelihood"
METRIC = "seconds_lost"
#: ``fold_in`` datum of the key of the chains' common start; no replicate index reaches it.
_START_DATUM = 2**32 - 1


def replicate_key(seed: int, i):
    """Replicate ``i``'s key: its prior draw and its chains' keys come from it alone."""
    return jax.random.fold_in(jax.random.key(seed), i)


class _Prior:
    """The generating program: ``prior(keys [n]) -> sites``, every site of the model of
    ``spec`` drawn from its prior for each key, ``obs`` with masked cells set to 0."""

    def __init__(self, data: CohortData, spec: ModelSpec):
        generate = partial(rowing_model, data, spec)
        mask = jnp.asarray(data.mask)

        def one(key):
            sites = {k: v[0] for k, v in Predictive(generate, num_samples=1)(key).items()}
            return {**sites, "obs": jnp.where(mask, sites["obs"], 0.0)}

        self._run = jax.jit(jax.vmap(one))

    def __call__(self, keys):
        return self._run(keys)


class _Fit:
    """The fitting program: ``fit(keys [n], obs [n, ...], truth sites, mask [n, ...] or
    None) -> (draws, divergences [n], truth's log-likelihood [n])``, NumPy arrays; ``draws``:
    name -> [n, chain, draw, ...] natural-scale values of every free parameter of
    ``fit_spec`` and the log-likelihood of the replicate's data at each draw.

    The mask of observed cells is an argument (the design's when None): a replicate through
    the pipeline loses cells the design has, and still runs this one compiled program.

    A replicate's chains are chains of the sampler of ``fit_nuts`` (the chain of
    :func:`rowbayes.infer.nuts_chain`, its warmup pooling the replicate's chains) with the
    observations a traced argument; they run one per device under ``jax.pmap`` (host devices
    on a CPU: ``rowbayes.cli`` makes at least 4), the chains of ``devices // chains``
    replicates side by side on the mapped axis, each replicate pooling its own: one
    compilation, each chain a thread of its own and its own tree lengths (vectorized chains
    step in lockstep, each transition as long as the longest tree). ``max_tree_depth`` caps a
    tree (a capped tree is still a valid NUTS transition, only a shorter one). Each chain
    starts at the median of its own 15 prior draws (from a key of ``seed``, the same for every
    replicate), as ``fit_nuts`` starts.

    The log-likelihood is the fitted model's (with the error budget's offsets integrated
    out, as the fit conditions on them): a function of the parameters and the data, so a
    test quantity of SBC as any parameter is.
    """

    def __init__(
        self,
        data: CohortData,
        fit_spec: ModelSpec,
        *,
        warmup: int,
        draws: int,
        chains: int,
        target_accept: float,
        max_tree_depth: int,
        seed: int,
    ):
        self.free = tuple(ps.name for ps in fit_spec.parameters if ps.level != "fixed")
        key = jax.random.fold_in(jax.random.key(seed), _START_DATUM)
        init = prior_draws(key, data, fit_spec, 15 * chains).initial_params(chains)
        self.latent = tuple(init)
        _, unravel = ravel_pytree({k: jnp.asarray(v[0]) for k, v in init.items()})
        start = jnp.stack(
            [ravel_pytree({k: v[c] for k, v in init.items()})[0] for c in range(chains)]
        )
        self._mask = np.asarray(data.mask)

        def log_likelihood(data, sites, y):
            model = substitute(partial(rowing_model, data, fit_spec), data=sites)
            total = jnp.zeros((), start.dtype)
            for site in trace(model).get_trace(obs=y).values():
                if site["type"] == "sample" and site["is_observed"]:
                    lp = site["fn"].log_prob(site["value"])
                    if site.get("mask") is not None:
                        lp = jnp.where(site["mask"], lp, 0.0)
                    total = total + jnp.sum(lp)
            return total

        devices = jax.local_device_count()
        if chains > devices:  # sbc_study refuses these settings before any worker starts
            raise ValueError(f"{chains} chains need as many devices; this process has {devices}")
        self._width = devices // chains  # replicates per call, a chain per device
        groups = [list(range(r * chains, (r + 1) * chains)) for r in range(self._width)]
        self._chains, self._start = chains, start

        def lane(key, y, mask, x0):
            # rowing_model reads the mask only through jnp.asarray: a traced one works
            replicate = dc_replace(data, mask=mask)
            args, kwargs = (replicate, fit_spec), {"obs": y}

            def values(x):
                sites = constrain_fn(rowing_model, args, kwargs, unravel(x), True)
                return {
                    **{k: sites[k] for k in self.free},
                    LOG_LIKELIHOOD: log_likelihood(
                        replicate, {k: sites[k] for k in self.latent}, y
                    ),
                }

            chain = nuts_chain(
                lambda x: potential_energy(rowing_model, args, kwargs, unravel(x)),
                start.shape[1],
                warmup=warmup,
                draws=draws,
                target_accept=target_accept,
                max_tree_depth=max_tree_depth,
                values=values,
                axis_index_groups=groups,
            )
            out = chain(key, x0)
            return out["values"], out["stats"]["diverging"].sum()

        # A chain per device: vectorized in lockstep, a replicate's chains each waited for the
        # longer tree (benchmarks/LOG.md). The draws differ in the last bits with the number
        # of devices, which a study fixes (STUDY_HOST_DEVICES).
        self._run = jax.pmap(lane, axis_name=CHAIN_AXIS)
        self._truth_ll = jax.jit(
            jax.vmap(lambda y, truth, mask: log_likelihood(dc_replace(data, mask=mask), truth, y))
        )

    def __call__(self, keys, obs, truth, mask=None):
        truth = {k: truth[k] for k in self.latent}
        if mask is None:
            mask = np.broadcast_to(self._mask, np.shape(obs))
        obs, mask = jnp.asarray(obs), jnp.asarray(mask)
        n, width, chains = len(keys), self._width, self._chains
        chain_keys = jax.vmap(lambda k: jax.random.split(k, chains))(keys)  # [n, chain]
        parts = []
        # every device busy (a short group padded with copies of its last replicate): a pmap
        # over fewer devices would be another compiled program
        for first in range(0, n, width):
            idx = np.repeat(np.minimum(np.arange(first, first + width), n - 1), chains)
            lanes = (
                chain_keys[idx, np.tile(np.arange(chains), width)],
                obs[idx],
                mask[idx],
                jnp.tile(self._start, (width, 1)),
            )
            values, diverging = self._run(*lanes)
            k = min(width, n - first)
            values = jax.tree.map(
                lambda a: np.asarray(a).reshape(width, chains, *a.shape[1:])[:k], values
            )
            diverging = np.asarray(diverging).reshape(width, chains).sum(axis=1)[:k]
            parts.append((values, diverging))
        draws, divergences = jax.tree.map(lambda *a: np.concatenate(a), *parts)
        return draws, divergences, np.asarray(self._truth_ll(obs, truth, mask))


def _replicates(prior: _Prior, fit: _Fit, seed: int, indices: np.ndarray, pipeline=None):
    """Replicates ``indices``: (truth, draws, divergences, losses) as NumPy arrays
    [replicate, ...]; ``truth``: every free parameter's natural value and the log-likelihood
    at them. With ``pipeline`` (a :class:`~rowbayes.study._through.PipelineReplicates`) the
    data are the prior draw's sessions through the pipeline instead of the likelihood's draw,
    and ``losses`` its per-replicate stroke losses (else empty)."""
    replicate = jax.vmap(lambda i: replicate_key(seed, i))(jnp.asarray(indices, jnp.uint32))
    keys = jax.vmap(jax.random.split)(replicate)
    sites = prior(keys[:, 0])
    obs, mask, losses = sites["obs"], None, {}
    if pipeline is not None:
        obs, mask, losses = pipeline(replicate, sites)
    draws, divergences, truth_ll = fit(keys[:, 1], obs, sites, mask)
    truth = {k: np.asarray(sites[k]) for k in fit.free}
    return {**truth, LOG_LIKELIHOOD: truth_ll}, draws, divergences, losses


def _check_same_structure(spec: ModelSpec, fit_spec: ModelSpec) -> None:
    """The fitted spec may differ from the generating one in its priors, not in its sites."""
    shape = [(p.name, p.level, p.transform, p.centered) for p in spec.parameters]
    if shape != [(p.name, p.level, p.transform, p.centered) for p in fit_spec.parameters] or (
        spec.features,
        spec.likelihood,
        spec.discrepancy is None,
    ) != (fit_spec.features, fit_spec.likelihood, fit_spec.discrepancy is None):
        raise ValueError(
            "fit_spec must have the generating spec's parameters (names, levels, transforms, "
            "parametrisation), features and likelihood; only priors and values may differ"
        )


def _thinned(x: np.ndarray, *, ess: float | None = None, n_ranks: int | None = None):
    """The draws ranks are taken among, from ``x`` [chain, draw, ...]: ``n_ranks`` evenly
    spaced over all draws, or every t-th draw of each chain with t = ceil(chains · draws /
    ess), so that about ``ess`` nearly independent draws are kept (Talts et al. 2018, §5).
    Returns [kept, ...]."""
    chains, draws = x.shape[:2]
    flat = x.reshape(chains * draws, *x.shape[2:])
    if n_ranks is not None:
        return flat[np.linspace(0, chains * draws - 1, n_ranks).round().astype(int)]
    t = 1 if not np.isfinite(ess) or ess <= 0 else max(1, math.ceil(chains * draws / ess))
    return x[:, ::t].reshape(-1, *x.shape[2:])


@dataclass(frozen=True, eq=False)
class SBCJob:
    """Everything a worker needs to run chunks of a study (picklable): the design table and
    specs, and the sampler settings."""

    table: pd.DataFrame
    spec: ModelSpec
    fit_spec: ModelSpec
    seed: int
    replicates: int
    chunk: int
    warmup: int
    draws: int
    chains: int
    target_accept: float
    max_tree_depth: int
    metric: bool
    #: Simulate each replicate through the pipeline with this corruption (None: from the
    #: likelihood).
    pipeline: Corruption | None = None


#: This process's compiled programs (a worker runs many chunks of one study; a test runs
#: several studies on one design), a few of each kind, by what they are built from.
_CACHE: dict[str, dict] = {"data": {}, "prior": {}, "fit": {}, "pipeline": {}}
_CACHED = 3


def _cached(kind: str, key, make):
    store = _CACHE[kind]
    if key not in store:
        while len(store) >= _CACHED:
            store.pop(next(iter(store)))
        store[key] = make()
    return store[key]


def _digest(*parts) -> str:
    h = hashlib.sha256()
    for part in parts:
        h.update(part if isinstance(part, bytes) else repr(part).encode())
    return h.hexdigest()


def _data_digest(data: CohortData) -> str:
    """What a compiled program's constants are made of (equal data: one program)."""
    arrays = [data.obs, data.mask, data.stroke_athlete, data.stroke_pair, data.pair_athlete]
    arrays += [data.pair_rate, data.feature_scale, data.feature_level]
    if data.pair_drive_fraction is not None:
        arrays.append(data.pair_drive_fraction)
    blobs = [np.ascontiguousarray(a).tobytes() for a in arrays]
    return _digest(data.athlete_ids, data.features, *blobs)


def _programs(job: SBCJob):
    table_key = _digest(
        pd.util.hash_pandas_object(job.table, index=False).to_numpy().tobytes(), job.fit_spec
    )
    data = _cached(
        "data", table_key, lambda: cohort_data(job.table, job.fit_spec, source="design table")
    )
    data_key = _data_digest(data)
    prior = _cached("prior", (data_key, repr(job.spec)), lambda: _Prior(data, job.spec))
    settings = (job.warmup, job.draws, job.chains, job.target_accept, job.max_tree_depth)
    fit = _cached(
        "fit",
        (data_key, repr(job.fit_spec), settings, job.seed),
        lambda: _Fit(
            data,
            job.fit_spec,
            warmup=job.warmup,
            draws=job.draws,
            chains=job.chains,
            target_accept=job.target_accept,
            max_tree_depth=job.max_tree_depth,
            seed=job.seed,
        ),
    )
    pipeline = None
    if job.pipeline is not None:
        pipeline = _cached(
            "pipeline",
            (data_key, repr(job.spec), job.pipeline),
            lambda: PipelineReplicates(data, job.spec, job.pipeline),
        )
    return data, prior, fit, pipeline


def sbc_chunk(job: SBCJob, index: int) -> pd.DataFrame:
    """The rows of replicates ``index · chunk`` … (at most ``chunk`` of them) of the study
    ``job``: the unit of work of :func:`sbc_study` (see :func:`_replicate_rows` for the
    columns). A short last chunk is padded with copies of its last replicate, so that every
    chunk runs the same compiled program; the copies are dropped."""
    require_study_settings()
    data, prior, fit, pipeline = _programs(job)
    start = index * job.chunk
    stop = min(start + job.chunk, job.replicates)
    idx = np.minimum(np.arange(start, start + job.chunk), stop - 1)
    truth, draws, divergences, losses = _replicates(prior, fit, job.seed, idx, pipeline)
    rows = []
    for j, r in enumerate(range(start, stop)):
        mine = _replicate_rows(
            job.fit_spec,
            data.athlete_ids,
            r,
            {k: v[j] for k, v in truth.items()},
            {k: v[j] for k, v in draws.items()},
            int(divergences[j]),
            seed=job.seed,
            metric=job.metric,
            log_likelihood=pipeline is None,
        )
        rows += [row | {k: int(v[j]) for k, v in losses.items()} for row in mine]
    return pd.DataFrame(rows)


def _replicate_rows(
    spec: ModelSpec,
    athletes,
    replicate: int,
    truth: dict,
    draws: dict,
    divergences: int,
    *,
    seed: int,
    metric: bool = True,
    n_ranks: int | None = None,
    log_likelihood: bool = True,
) -> list[dict]:
    """One replicate's rows, one per (quantity, athlete): each per-athlete parameter of
    ``spec``, the log-likelihood (athlete "", unless not ``log_likelihood``: through the
    pipeline the noise and offset scales have no true values to take it at) and, with
    ``metric``, the ranking metric (seconds lost per 2000 m,
    :func:`rowbayes.decide.simulated_metric`).

    Columns: ``truth`` (natural scale), ``truth_sampling``, ``mean`` and ``sd`` (posterior, on
    the sampling scale: log α, not α), ``z`` = (mean − truth) / sd, ``contraction`` = 1 −
    sd² / prior sd² (parameters only), ``rank`` (kept draws below the truth, 0 …
    ``n_ranks``), ``pit`` = (rank + U) / (n_ranks + 1) with U ~ Uniform(0, 1) seeded by
    (seed, replicate): uniform on (0, 1) when the ranks are, whatever ``n_ranks`` each
    replicate kept; ``covered_50`` … ``covered_95`` (the central intervals of all draws);
    ``lo90``, ``hi90`` (natural scale); and the replicate's ``divergences``, ``rhat_max`` and
    ``ess_min`` (over its parameters and log-likelihood, on the sampling scale).
    ``n_ranks`` given: that many draws, evenly spaced, instead of thinning to the ESS.
    """
    from arviz_stats.base import array_stats

    quantities = []  # (name, athlete index or None, truth, truth on sampling scale, draws)
    for ps in spec.parameters:
        if ps.level != "athlete":
            continue
        x = np.asarray(draws[ps.name], float)  # [chain, draw, athlete]
        t = np.asarray(truth[ps.name], float)
        u, tu = np.asarray(to_sampling(ps.transform, x)), np.asarray(to_sampling(ps.transform, t))
        for a in range(len(athletes)):
            quantities.append((ps.name, a, t[a], tu[a], u[..., a], x[..., a], ps.prior_sd))
    ll = np.asarray(draws[LOG_LIKELIHOOD], float)
    tll = float(truth[LOG_LIKELIHOOD])
    quantities.append((LOG_LIKELIHOOD, None, tll, tll, ll, ll, None))
    sampled = np.stack([q[4] for q in quantities])  # [quantity, chain, draw]
    ess = array_stats.ess(sampled, chain_axis=1, draw_axis=2, method="bulk")
    rhat = array_stats.rhat(sampled, chain_axis=1, draw_axis=2)
    ess_min = float(np.nanmin(ess)) if np.isfinite(ess).any() else float("nan")
    rhat_max = float(np.nanmax(rhat)) if np.isfinite(rhat).any() else float("nan")
    if not log_likelihood:  # still in the ESS and R-hat above: it is a function of the draws
        quantities.pop()
    if metric:
        for a, (tm, xm) in enumerate(_metric_values(spec, truth, draws, len(athletes))):
            quantities.append((METRIC, a, tm, tm, xm, xm, None))
    rng = np.random.default_rng([seed, replicate])
    rows = []
    for name, a, t, tu, u, x, prior_sd in quantities:
        kept = _thinned(u, ess=ess_min, n_ranks=n_ranks)
        finite = bool(np.isfinite(u).all() and np.isfinite(tu))
        rank = int((kept < tu).sum())
        jitter = rng.uniform()
        mean, sd = float(u.mean()), float(u.std(ddof=1))
        row = {
            "replicate": replicate,
            "quantity": name,
            "athlete": "" if a is None else athletes[a],
            "truth": float(t),
            "truth_sampling": float(tu),
            "mean": mean,
            "sd": sd,
            "z": (mean - tu) / sd if sd > 0 else float("nan"),
            "contraction": 1.0 - sd**2 / prior_sd**2 if prior_sd else float("nan"),
            "rank": rank if finite else -1,
            "n_ranks": len(kept),
            "pit": (rank + jitter) / (len(kept) + 1) if finite else float("nan"),
        }
        for level in LEVELS:
            lo, hi = np.quantile(u, [(1 - level) / 2, (1 + level) / 2])
            row[f"covered_{round(100 * level)}"] = bool(lo <= tu <= hi) if finite else False
        row["lo90"], row["hi90"] = (float(q) for q in np.quantile(x, [0.05, 0.95]))
        row.update(divergences=divergences, rhat_max=rhat_max, ess_min=ess_min)
        rows.append(row)
    return rows


def _metric_values(spec: ModelSpec, truth: dict, draws: dict, n_athletes: int):
    """Per athlete: (the truth's, the draws' [chain, draw]) seconds lost per 2000 m at the
    reference condition of the ranking (the preset's rate, the draws' median thrust scale)."""
    import xarray as xr

    from ..decide import simulated_metric

    spec = dc_replace(spec, source="")  # the compiled simulator is keyed on the spec

    def dataset(vals, chains, n):
        out = {}
        for ps in spec.parameters:
            if ps.level == "fixed":
                continue
            v = np.asarray(vals[ps.name], float).reshape(chains, n, -1)
            if ps.level == "athlete":
                out[ps.name] = (("chain", "draw", "athlete"), v)
            else:
                out[ps.name] = (("chain", "draw"), v[..., 0])
        return xr.Dataset(out, coords={"athlete": np.arange(n_athletes)})

    chains, n = np.asarray(draws[LOG_LIKELIHOOD]).shape
    post, reference, _ = simulated_metric(dataset(draws, chains, n), spec, METRIC)
    true, _, _ = simulated_metric(
        dataset(truth, 1, 1), spec, METRIC, thrust=reference["thrust_scale"]
    )
    return [(float(true[0, 0, a]), post[..., a]) for a in range(n_athletes)]


@dataclass(frozen=True)
class SBCResult:
    """Ranks and interval checks of every replicate.

    ``table``: one row per (replicate, parameter, athlete) with ``truth``, ``rank`` (number of
    the ``n_ranks`` thinned posterior draws below the truth, 0..n_ranks), ``lo90``/``hi90``
    (the central 90% interval) and ``covered``. ``divergences``: per replicate.
    """

    table: pd.DataFrame
    n_ranks: int
    divergences: np.ndarray


def sbc(
    data: CohortData,
    spec: ModelSpec,
    *,
    replicates: int,
    draws: int = 200,
    warmup: int = 200,
    chains: int = 2,
    n_ranks: int = 99,
    seed: int = 0,
    target_accept: float = 0.9,
    max_tree_depth: int = 6,
) -> SBCResult:
    """Run ``replicates`` prior -> data -> NUTS fits on the design of ``data`` (its athletes,
    strokes and rate bins; its observed values are not used), as one batch of the program
    :func:`sbc_study` runs in chunks (:class:`_Prior`, :class:`_Fit`; replicate i from
    :func:`replicate_key` (seed, i)).

    Per-athlete parameters (natural scale) are ranked among ``n_ranks`` draws taken evenly
    from the ``chains × draws`` posterior draws.
    """
    total = chains * draws
    if n_ranks > total:
        raise ValueError(f"n_ranks={n_ranks} exceeds the {total} posterior draws")
    fit = _Fit(
        data,
        spec,
        warmup=warmup,
        draws=draws,
        chains=chains,
        target_accept=target_accept,
        max_tree_depth=max_tree_depth,
        seed=seed,
    )
    truth, post, diverging, _ = _replicates(_Prior(data, spec), fit, seed, np.arange(replicates))
    rows = []
    for r in range(replicates):
        rows += _replicate_rows(
            spec,
            data.athlete_ids,
            r,
            {k: v[r] for k, v in truth.items()},
            {k: v[r] for k, v in post.items()},
            int(diverging[r]),
            seed=seed,
            metric=False,
            n_ranks=n_ranks,
        )
    table = pd.DataFrame(rows)
    table = table[table["quantity"] != LOG_LIKELIHOOD].rename(
        columns={"quantity": "parameter", "covered_90": "covered"}
    )
    table = table[["replicate", "parameter", "athlete", "truth", "rank", "lo90", "hi90", "covered"]]
    return SBCResult(table.reset_index(drop=True), n_ranks, np.asarray(diverging))


def rank_uniformity(ranks: np.ndarray, n_ranks: int, bins: int = 10) -> float:
    """p-value of a chi-square test that ``ranks`` (0..n_ranks) are uniform, in ``bins``
    equal-width bins (``n_ranks + 1`` must be a multiple of ``bins``); ranks below 0 (a
    replicate whose draws were not finite) are left out."""
    if (n_ranks + 1) % bins:
        raise ValueError(f"n_ranks + 1 = {n_ranks + 1} is not a multiple of bins={bins}")
    ranks = np.asarray(ranks)
    counts = np.bincount(ranks[ranks >= 0] * bins // (n_ranks + 1), minlength=bins)
    return float(stats.chisquare(counts).pvalue)


def binomial_range(n: int, p: float = 0.9, level: float = 0.999) -> tuple[int, int]:
    """Central ``level`` range of the number of successes of ``n`` Bernoulli(p) trials."""
    tail = (1.0 - level) / 2.0
    return int(stats.binom.ppf(tail, n, p)), int(stats.binom.isf(tail, n, p))


def interval_coverage(result: SBCResult) -> pd.DataFrame:
    """Per parameter: intervals, how many covered the truth, and the 99.9% binomial range
    of that count for nominal 90% coverage."""
    out = []
    for name, g in result.table.groupby("parameter", sort=False):
        lo, hi = binomial_range(len(g))
        out.append(
            {
                "parameter": name,
                "intervals": len(g),
                "covered": int(g["covered"].sum()),
                "expected_lo": lo,
                "expected_hi": hi,
                "rank_p_value": rank_uniformity(g["rank"].to_numpy(), result.n_ranks),
            }
        )
    return pd.DataFrame(out)


def pit_uniformity(pit: np.ndarray, bins: int = 10) -> float:
    """p-value of a chi-square test that ``pit`` values are uniform on (0, 1), in ``bins``
    equal-width bins: the test of ranks out of a different number of kept draws per
    replicate, each made continuous as (rank + U) / (L + 1) with a seeded U ~ Uniform(0, 1)
    (uniform exactly when the rank is uniform on 0 … L)."""
    pit = np.asarray(pit, float)
    pit = pit[np.isfinite(pit)]
    counts = np.bincount(np.minimum((pit * bins).astype(int), bins - 1), minlength=bins)
    return float(stats.chisquare(counts).pvalue)


def design_table(table: pd.DataFrame, athletes: int | None, strokes: int | None) -> pd.DataFrame:
    """The design a study simulates: the table's first ``athletes`` athletes (by id) and each
    one's first ``strokes`` strokes (all of them where None)."""
    if "athlete_id" not in table.columns:
        raise InputError("missing column", column="athlete_id", fix="use a table from analyze")
    ids = sorted(table["athlete_id"].astype(str).unique())
    if athletes is not None:
        if athletes > len(ids):
            raise InputError(
                f"--athletes {athletes}: the table has only {len(ids)} athletes",
                fix=f"give at most {len(ids)}",
            )
        ids = ids[:athletes]
    out = table[table["athlete_id"].astype(str).isin(ids)]
    if strokes is not None:
        out = out.groupby("athlete_id", sort=False).head(strokes)
    return out.reset_index(drop=True)


def sbc_study(
    spec: ModelSpec,
    table: pd.DataFrame,
    folder,
    *,
    progress: bool = True,
    seed: int = 0,
    replicates: int = 100,
    athletes: int | None = None,
    strokes: int | None = None,
    chains: int = 2,
    draws: int = 300,
    warmup: int = 400,
    chunk: int = 8,
    backend: str = "vmap",
    workers: int = 2,
    scheduler: str | None = None,
    fit_spec: ModelSpec | None = None,
    target_accept: float = 0.9,
    max_tree_depth: int = 6,
    metric: bool = True,
    through_pipeline: bool = False,
    corruption: Corruption = SEED_MOCK_REAL,
) -> str:
    """Simulation-based calibration of ``spec`` on the design of ``table``, written to
    ``folder`` (a :class:`~rowbayes.study.StudyFolder`); returns the Markdown summary.

    ``through_pipeline``: each replicate's features are its prior draw's sessions simulated
    with the multibody simulator, corrupted by ``corruption`` and read by the IMU pipeline
    (:class:`~rowbayes.study._through.PipelineReplicates`), instead of a draw from the
    model's likelihood; the fit is the same. The rows then carry each replicate's
    ``strokes_lost``, ``strokes_flagged`` and ``cells_masked``, and the log-likelihood is
    not a test quantity (the data have no true noise scale).

    ``replicates`` replicates, in chunks of ``chunk`` (one chain per device, see
    :class:`_Fit`; called from Python, the process's device count is the caller's, while the
    CLI and every worker make ``STUDY_HOST_DEVICES``), are the units of work of the
    executor (``backend``: ``vmap``, ``processes`` or ``dask``, see
    :mod:`rowbayes.study._executor`); each finished chunk is written to ``folder.parts`` at
    once, and a rerun with the same settings skips the finished ones and gives the same
    results. ``fit_spec``: fit with another config than the
    one generating the data (the same sites, other priors): a deliberately mis-specified
    study, whose ranks must not be uniform. ``metric``: rank the ranking metric (seconds lost
    per 2000 m) too.

    Writes ``ranks.csv`` (one row per replicate, quantity and athlete: see
    :func:`_replicate_rows`), ``replicates.csv``, ``coverage.csv``, ``uniformity.csv``,
    ``plots/pit_ecdf.png``, ``plots/z_contraction.png``, ``summary.md`` and ``summary.json``.
    """
    from ._sbc_report import write_sbc_outputs

    if scheduler is not None:
        backend = "dask"
    design = design_table(table, athletes, strokes)
    cohort_data(design, spec, source="design table")  # a bad design fails here, not in a worker
    devices = jax.local_device_count() if backend == "vmap" else STUDY_HOST_DEVICES
    if chains > devices:  # a chain per device (see _Fit)
        raise InputError(
            f"--chains {chains}: a study runs one chain per device, and has {devices}",
            fix=f"use at most {devices} chains per replicate",
        )
    job = SBCJob(
        design,
        dc_replace(spec, source=""),
        dc_replace(fit_spec or spec, source=""),
        seed=seed,
        replicates=replicates,
        chunk=min(chunk, replicates),
        warmup=warmup,
        draws=draws,
        chains=chains,
        target_accept=target_accept,
        max_tree_depth=max_tree_depth,
        metric=metric,
        pipeline=corruption if through_pipeline else None,
    )
    if through_pipeline:  # a config the pipeline cannot serve fails here, not in a worker
        PipelineReplicates(
            cohort_data(design, job.spec, source="design table"), job.spec, corruption
        )
    n_chunks = math.ceil(replicates / job.chunk)
    tasks = {f"chunk-{k:05d}": (job, k) for k in range(n_chunks)}
    todo = sum(
        min(job.chunk, replicates - job.chunk * k)
        for k in range(n_chunks)
        if not folder.has_part(f"chunk-{k:05d}")
    )
    started = time.perf_counter()
    parts = run_tasks(
        sbc_chunk,
        tasks,
        folder,
        backend=backend,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        desc="sbc chunks",
    )
    seconds = (time.perf_counter() - started) / todo if todo else None
    ranks = pd.concat(list(parts.values()), ignore_index=True)
    return write_sbc_outputs(
        ranks,
        folder,
        job.fit_spec,
        misspecified=fit_spec is not None and fit_spec != spec,
        pipeline=job.pipeline,
        seconds_per_replicate=seconds,
    )
