"""Running inference: NUTS (default), SVI (fast path) and the seed's least-squares SysID."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from jax.flatten_util import ravel_pytree
from numpyro.infer import SVI, Predictive, Trace_ELBO, init_to_median
from numpyro.infer.autoguide import AutoLowRankMultivariateNormal, AutoNormal
from numpyro.infer.util import constrain_fn, potential_energy

from ._config import ModelSpec
from ._model import CohortData, observation_model, prior_draws, rowing_model
from ._nuts import sample_nuts

__all__ = ["FitResult", "fit_nuts", "fit_svi", "prior_predictive"]


@dataclass(frozen=True)
class FitResult:
    """Posterior draws grouped by chain, with what is needed to build the posterior file.

    ``samples``: name -> array [chain, draw, ...]; ``sample_stats``: name -> [chain, draw]
    (NUTS only); ``posterior_predictive`` [chain, draw, stroke, feature]; ``log_likelihood``
    [chain, draw, stroke, feature] (NaN where the cell is masked); ``method``: nuts, svi or
    least_squares.
    """

    samples: dict
    sample_stats: dict
    posterior_predictive: np.ndarray
    log_likelihood: np.ndarray
    method: str


def _group(samples: dict, chains: int) -> dict:
    return {k: np.asarray(v).reshape(chains, -1, *np.shape(v)[1:]) for k, v in samples.items()}


def _predictive_and_loglik(key, data: CohortData, spec: ModelSpec, flat: dict, chains: int):
    """Posterior predictive draws and pointwise log-likelihood [chain, draw, stroke, feature]
    from the recorded ``mu_pair`` and ``noise`` draws (no simulator calls); the
    log-likelihood is NaN where the cell is masked.

    The predictive draws are the likelihood's location plus scale times standard Student-t
    (or normal) variates from NumPy: JAX's Student-t sampler (a gamma rejection loop) takes
    seconds to compile, longer than the draws themselves.
    """
    obs = data.obs_filled()[None]

    @jax.jit  # one small compilation; op by op, the gathers and log-density compiled ~20 times
    def location_scale_loglik(mu_pair, tau):
        lik = observation_model(data, spec, mu_pair, tau)
        df = lik.df if isinstance(lik, dist.StudentT) else None
        ll = jnp.where(jnp.asarray(data.mask)[None], lik.log_prob(obs), jnp.nan)
        return lik.loc, jnp.broadcast_to(lik.scale, lik.batch_shape), df, ll

    loc, scale, df, ll = location_scale_loglik(flat["mu_pair"], flat["noise"])
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)))
    if df is not None:
        ppc = rng.standard_t(np.asarray(df), size=loc.shape)
    else:
        ppc = rng.standard_normal(size=loc.shape)
    ppc *= np.asarray(scale)  # in place: these arrays are draws x strokes x features
    ppc += np.asarray(loc)
    shape = (chains, -1, data.n_strokes, len(data.features))
    return ppc.reshape(shape), np.asarray(ll).reshape(shape)


def tree_stats(num_steps: np.ndarray, max_depth: int) -> dict[str, np.ndarray]:
    """``n_steps``, ``tree_depth`` and ``reached_max_tree_depth`` from NUTS's leapfrog steps.

    A tree of depth d has between 2^(d-1) and 2^d - 1 leapfrog steps (depth 5: 16-31), so
    d = floor(log2(n)) + 1, as ArviZ's NumPyro converter counts it; a transition reached the
    maximum depth when d >= ``max_depth``.
    """
    n = np.asarray(num_steps)
    depth = np.floor(np.log2(np.maximum(n, 1))).astype(int) + 1
    return {"n_steps": n, "tree_depth": depth, "reached_max_tree_depth": depth >= max_depth}


def fit_nuts(
    data: CohortData,
    spec: ModelSpec,
    *,
    chains: int = 4,
    draws: int = 1000,
    warmup: int = 1000,
    seed: int = 0,
    target_accept: float = 0.8,
    max_tree_depth: int = 8,
    init_params: dict | None = None,
    progress: bool = True,
) -> FitResult:
    """NUTS in float64, chains in parallel over the available devices (CPU cores), or
    vectorized when there are fewer devices than chains, with a warmup that pools the
    chains' draws and gradients for the mass matrix (:mod:`rowbayes.infer._nuts`).

    ``max_tree_depth``: the most tree doublings, in warmup and sampling (depth 8: up to 255
    leapfrog steps); a capped tree is still a valid transition, only a shorter one.

    ``init_params``: unconstrained starting points [chain, ...] (``PriorDraws.initial_params``);
    by default each chain starts at the median of 15 prior draws (NumPyro's
    ``init_to_median``, computed here without the simulator, so the compiled sampler holds
    one copy of the model's gradient fewer).

    NUTS moves one flat vector of the unconstrained sites (its leapfrog and U-turn code then
    compiles once, not once per site), and every draw's sites (constrained latents, the
    natural-scale parameters, ``mu_pair``) are computed inside the chains' program, in
    parallel over the chains, not by a second compiled program after sampling.
    """
    key = jax.random.key(seed)
    k_run, k_ppc, k_init = jax.random.split(key, 3)
    if init_params is None:
        init_params = prior_draws(k_init, data, spec, 15 * chains).initial_params(chains)
    model_args, model_kwargs = (data, spec), {"obs": data.obs_filled()}
    init_params = {k: jnp.asarray(v) for k, v in init_params.items()}
    _, unravel = ravel_pytree({k: v[0] for k, v in init_params.items()})
    start = jax.vmap(lambda p: ravel_pytree(p)[0])(init_params)  # [chain, dim]

    def potential(x):
        return potential_energy(rowing_model, model_args, model_kwargs, unravel(x))

    def sites(x):
        return constrain_fn(rowing_model, model_args, model_kwargs, unravel(x), True)

    run = sample_nuts(
        potential,
        start,
        k_run,
        warmup=warmup,
        draws=draws,
        target_accept=target_accept,
        max_tree_depth=max_tree_depth,
        values=sites,
        progress=progress,
    )
    samples = run.values  # [chain, draw, ...]
    flat = {k: v.reshape(-1, *v.shape[2:]) for k, v in samples.items()}
    stats = {
        **{k: v for k, v in run.stats.items() if k != "n_steps"},
        **tree_stats(run.stats["n_steps"], max_tree_depth),
    }
    ppc, ll = _predictive_and_loglik(k_ppc, data, spec, flat, chains)
    return FitResult(samples, stats, ppc, ll, "nuts")


def fit_svi(
    data: CohortData,
    spec: ModelSpec,
    *,
    draws: int = 1000,
    steps: int = 3000,
    lr: float = 0.02,
    low_rank: bool = False,
    seed: int = 0,
    progress: bool = True,
) -> FitResult:
    """Variational fast path: AutoNormal (or low-rank) guide, Adam, then draws from the guide.

    An approximation: its intervals are typically too narrow for hierarchical scales.
    """
    guide_cls = AutoLowRankMultivariateNormal if low_rank else AutoNormal
    guide = guide_cls(rowing_model, init_loc_fn=init_to_median(num_samples=15))
    svi = SVI(rowing_model, guide, numpyro.optim.Adam(lr), Trace_ELBO())
    key = jax.random.key(seed)
    k_run, k_draw, k_ppc = jax.random.split(key, 3)
    res = svi.run(k_run, steps, data, spec, obs=data.obs_filled(), progress_bar=progress)
    # latent draws from the guide, then the model's deterministic sites (the natural-scale
    # parameters) for each of them
    latent = guide.sample_posterior(k_draw, res.params, sample_shape=(draws,))
    sites = [*latent, *(p.name for p in spec.inferred), "mu_pair"]
    flat = Predictive(rowing_model, posterior_samples=latent, return_sites=sites)(
        k_draw, data, spec, obs=None
    )
    samples = _group(flat, 1)
    ppc, ll = _predictive_and_loglik(k_ppc, data, spec, flat, 1)
    stats = {"elbo_loss": np.asarray(res.losses)}
    return FitResult(samples, stats, ppc, ll, "svi")


def prior_predictive(key, data: CohortData, spec: ModelSpec, draws: int = 1) -> dict:
    """Draws of every site (parameters and ``obs``) from the prior predictive."""
    return Predictive(rowing_model, num_samples=draws)(key, data, spec, obs=None)
