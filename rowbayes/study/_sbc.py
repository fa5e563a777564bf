"""Simulation-based calibration: prior -> simulated features -> NUTS fit -> rank of the truth.

If the inference is calibrated, the rank of each true parameter among (thinned) posterior
draws is uniform on 0..L over replicates (Talts et al. 2018), and every central interval
covers the truth at its nominal rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from jax.flatten_util import ravel_pytree
from numpyro.infer import Predictive, init_to_median
from numpyro.infer.util import initialize_model
from scipy import stats

from ..infer import CHAIN_AXIS, CohortData, ModelSpec, nuts_chain, rowing_model

__all__ = ["SBCResult", "sbc", "rank_uniformity", "interval_coverage", "binomial_range"]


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
    strokes and rate bins; its observed values are not used).

    All replicates and chains run as one vectorized NUTS, the sampler of ``fit_nuts`` (the
    chain of :func:`rowbayes.infer._nuts.nuts_chain`, its warmup pooling each replicate's
    chains) under ``jax.vmap`` with the observations a traced argument: one compilation, and
    one batched simulator call per leapfrog step for every lane, far cheaper on a CPU than a
    call per lane.
    Per-athlete parameters (natural scale) are ranked among ``n_ranks`` draws taken evenly
    from the ``chains × draws`` posterior draws.

    Lanes step in lockstep, so each transition costs the longest tree among them:
    ``max_tree_depth`` caps it (a capped tree is still a valid NUTS transition, only a
    shorter one).
    """
    total = chains * draws
    if n_ranks > total:
        raise ValueError(f"n_ranks={n_ranks} exceeds the {total} posterior draws")
    names = [p.name for p in spec.parameters if p.level == "athlete"]
    model = partial(rowing_model, data, spec)
    k_prior, k_init, k_fit = jax.random.split(jax.random.key(seed), 3)
    prior = Predictive(model, num_samples=replicates)(k_prior, obs=None)
    mask = jnp.asarray(data.mask)
    obs = jnp.where(mask[None], prior["obs"], 0.0)  # [replicate, stroke, feature]
    info = initialize_model(
        k_init,
        model,
        init_strategy=init_to_median(num_samples=15),
        dynamic_args=True,
        model_kwargs={"obs": obs[0]},
    )
    flat0, unravel = ravel_pytree(info.param_info.z)

    def one_replicate(keys, y):
        post = info.postprocess_fn(obs=y)
        chain = nuts_chain(
            lambda x: info.potential_fn(obs=y)(unravel(x)),
            flat0.size,
            warmup=warmup,
            draws=draws,
            target_accept=target_accept,
            max_tree_depth=max_tree_depth,
            values=lambda x: {k: v for k, v in post(unravel(x)).items() if k in names},
        )
        out = jax.vmap(chain, in_axes=(0, None), axis_name=CHAIN_AXIS)(keys, flat0)
        return out["values"], out["stats"]["diverging"].sum()

    keys = jax.random.split(k_fit, replicates * chains).reshape(replicates, chains)
    post, diverging = jax.jit(jax.vmap(one_replicate))(keys, obs)  # [replicate, chain, ...]
    pick = np.linspace(0, total - 1, n_ranks).round().astype(int)
    rows = []
    for name in names:
        x = np.asarray(post[name]).reshape(replicates, total, -1)  # [replicate, draw, athlete]
        truth = np.asarray(prior[name])  # [replicate, athlete]
        lo, hi = np.quantile(x, [0.05, 0.95], axis=1)
        rank = (x[:, pick] < truth[:, None, :]).sum(axis=1)
        for r in range(replicates):
            for a, athlete in enumerate(data.athlete_ids):
                rows.append(
                    {
                        "replicate": r,
                        "parameter": name,
                        "athlete": athlete,
                        "truth": float(truth[r, a]),
                        "rank": int(rank[r, a]),
                        "lo90": float(lo[r, a]),
                        "hi90": float(hi[r, a]),
                        "covered": bool(lo[r, a] <= truth[r, a] <= hi[r, a]),
                    }
                )
    table = pd.DataFrame(rows).sort_values(["replicate", "parameter"], kind="stable")
    return SBCResult(table.reset_index(drop=True), n_ranks, np.asarray(diverging))


def rank_uniformity(ranks: np.ndarray, n_ranks: int, bins: int = 10) -> float:
    """p-value of a chi-square test that ``ranks`` (0..n_ranks) are uniform, in ``bins``
    equal-width bins (``n_ranks + 1`` must be a multiple of ``bins``)."""
    if (n_ranks + 1) % bins:
        raise ValueError(f"n_ranks + 1 = {n_ranks + 1} is not a multiple of bins={bins}")
    counts = np.bincount(np.asarray(ranks) * bins // (n_ranks + 1), minlength=bins)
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


def sbc_study(spec, table, folder, *, progress=True, **options):
    raise NotImplementedError  # placeholder on the branch: being written
