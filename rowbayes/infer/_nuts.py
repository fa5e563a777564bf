"""NUTS chains with a warmup that pools what all chains have seen.

The transitions are NumPyro's (its functional ``hmc(potential_fn, algo="NUTS")`` kernel, with
NumPyro's own adaptation switched off); the warmup that tunes them is written here:

* **Step size**, per chain: dual averaging towards the target acceptance probability
  (Hoffman & Gelman 2014, NumPyro's ``dual_averaging``), restarted at 10 ε after each mass
  update; the final step is the run's averaged log step, as in Stan and NumPyro.
* **Diagonal inverse mass**, shared by all chains: at the end of each window, from the
  window's draws *of every chain together* (a collective over the chain axis), as
  √(Var[x] / Var[∇U]) per coordinate, U the potential. That is the gradient-informed estimate
  of Seyboldt's nutpie: exact for a Gaussian (Var x = σ², Var ∇U = 1/σ²) and far less noisy
  than Var[x] alone from the same draws. Stan's regularisation follows:
  n/(n + 5) · v + 10⁻³ · 5/(n + 5).
* **Windows** (:func:`adaptation_windows`) start at the first iteration and double in length
  (10, 20, 40, …), the last one running to a final buffer of step-size adaptation only.
  Stan's per-chain estimate needs a 75-iteration start buffer and windows of 25 and 50 draws
  before its mass matrix helps; four chains' pooled draws and gradients do not.

On the seed cohort (4 chains, seed 1) this took the warmup's trees from 27.4 to 14.8 leapfrog
steps per iteration at 300 warmup iterations, and 200 iterations now do what 300 did (16.5–16.9
steps per iteration; at 4 × 700 draws the gate passed in 8 of 8 seeds; README, Benchmarks).

Sampling after warmup uses fixed step sizes and masses, so the draws are plain NUTS
transitions: the adaptation changes how fast the chains mix, never what they sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from numpyro.infer.hmc import hmc
from numpyro.infer.hmc_util import dual_averaging
from numpyro.infer.util import ParamInfo

__all__ = [
    "NutsDraws",
    "sample_nuts",
    "nuts_chain",
    "adaptation_windows",
    "tree_depths",
    "CHAIN_AXIS",
]

CHAIN_AXIS = "chain"  # the axis name nuts_chain pools its mass estimate over
_FIRST_WINDOW = 10  # draws per chain in the first mass window
_FINAL_BUFFER = 50  # warmup iterations after the last mass update (step size only)
_MIN_WARMUP = 20  # shorter warmups adapt the step size only
# The start is not evaluated on its own: its potential and gradient would be a second copy of
# the model's gradient in the compiled program (on the seed cohort 1.5 s of compilation and
# 0.3 s of tracing). The first warmup transition starts instead from potential 1e100 and a
# zero gradient, with a step of 1e-3: its first leapfrog step is a drift of 1e-3 M^-1 r, and
# every later point of its tree carries its true potential and gradient. Each of those has
# far lower energy than the start, so the transition moves to one of them (within ~0.03 of
# the start) and from then on the chain's state is consistent. That one warmup transition is
# not a NUTS transition; warmup transitions are discarded. (At a first step of 1 the drift
# carried the chains far from their starts and the warmup did not recover: R-hat 2.07.)
_START_POTENTIAL = 1e100
_START_STEP = 1e-3


def adaptation_windows(warmup: int) -> list[tuple[int, int]]:
    """Mass-adaptation windows ``[(start, stop), ...]`` (iterations, stop exclusive).

    The first window has 10 iterations and each next one twice the previous (the last one
    cut at the end of the slow phase); a window is stretched to that end when less than its
    own length would remain after it. The slow phase ends ``min(50, warmup // 5)``
    iterations before the warmup does, so the step size adapts to the final mass. A warmup
    shorter than 20 adapts the step size only (no windows). For 300: (0, 10), (10, 30),
    (30, 70), (70, 150), (150, 250).
    """
    if warmup < _MIN_WARMUP:
        return []
    end = warmup - min(_FINAL_BUFFER, warmup // 5)
    windows, start, size = [], 0, _FIRST_WINDOW
    while start < end:
        stop = min(start + size, end)
        if end - stop < size:  # too little left for a window of its own
            stop = end
        windows.append((start, stop))
        start, size = stop, 2 * size
    return windows


def tree_depths(max_tree_depth: int | tuple[int, int]) -> tuple[int, int]:
    """``(warmup, sampling)`` maximum tree depths from one depth for both, or a pair."""
    if isinstance(max_tree_depth, tuple):
        return max_tree_depth
    return (max_tree_depth, max_tree_depth)


@dataclass(frozen=True)
class NutsDraws:
    """Draws of :func:`sample_nuts`.

    ``z``: flat unconstrained draws [chain, draw, dim]; ``stats``: per transition
    [chain, draw]: ``n_steps`` (leapfrog steps), ``diverging``, ``energy`` (the Hamiltonian,
    for BFMI), ``acceptance_rate`` (the tree's mean Metropolis acceptance) and ``step_size``;
    ``inverse_mass``: the adapted diagonal inverse mass [dim], shared by the chains;
    ``values``: ``values(z)`` of every draw [chain, draw, ...] when :func:`sample_nuts` was
    given a ``values`` function, else None.
    """

    z: np.ndarray
    stats: dict[str, np.ndarray]
    inverse_mass: np.ndarray
    values: object = None


def sample_nuts(
    potential,
    start,
    key,
    *,
    warmup: int,
    draws: int,
    target_accept: float = 0.8,
    max_tree_depth: int | tuple[int, int] = (5, 8),
    values=None,
    progress: bool = False,
) -> NutsDraws:
    """Run NUTS chains on ``potential`` (a scalar function of one flat vector) from
    ``start`` [chain, dim], with the pooled warmup of this module.

    Chains run in parallel over the local devices (``jax.pmap``; on a CPU, host devices) when
    there are enough, else vectorized (``jax.vmap``) on one; the mass estimate is a
    collective over the chains either way. ``max_tree_depth``: one depth, or (warmup, sampling).
    ``values``: a function of one flat draw (a pytree of arrays), evaluated for every draw
    inside the chains' program, e.g. a model's constrained and deterministic sites.
    """
    start = jnp.asarray(start)
    chains, dim = start.shape
    parallel = chains > 1 and jax.local_device_count() >= chains
    # a callback under pmap runs once per chain, under vmap once for all of them
    bar = _Progress(chains * (warmup + draws), chains, parallel) if progress else None
    chain_fn = nuts_chain(
        potential,
        dim,
        warmup=warmup,
        draws=draws,
        target_accept=target_accept,
        max_tree_depth=max_tree_depth,
        values=values,
        report=None if bar is None else bar.tick,
    )
    keys = jax.random.split(key, chains)
    if parallel:
        run = jax.pmap(chain_fn, axis_name=CHAIN_AXIS)
    else:
        run = jax.jit(jax.vmap(chain_fn, axis_name=CHAIN_AXIS))
    try:
        out = run(keys, start)
        # one transfer from the chains' devices (waits for the chains)
        out = jax.tree.map(np.asarray, out)
    finally:
        if bar is not None:
            bar.close()
    return NutsDraws(out["z"], out["stats"], out["inverse_mass"][0], out.get("values"))


def nuts_chain(
    potential,
    dim: int,
    *,
    warmup: int,
    draws: int,
    target_accept: float = 0.8,
    max_tree_depth: int | tuple[int, int] = (5, 8),
    values=None,
    report=None,
):
    """One chain's warmup and sampling, ``chain(key, x0) -> {"z", "stats", "inverse_mass",
    ("values")}`` with arrays [draw, ...]: written for one chain, to be mapped over chains
    with ``jax.pmap`` or ``jax.vmap`` and ``axis_name=CHAIN_AXIS`` (the mass estimate is a
    collective over that axis). :func:`sample_nuts` runs it; a study that vectorizes whole
    fits (simulation-based calibration) maps it itself. ``report``: a host callback made
    every few iterations, or None."""
    init_kernel, sample_kernel = hmc(potential_fn=potential, algo="NUTS")
    da_init, da_update = dual_averaging()
    total = warmup + draws
    ends = np.zeros(total, bool)  # a mass update after this iteration
    collect = np.zeros(total, bool)  # the iteration's draw enters the current window
    for a, b in adaptation_windows(warmup):
        ends[b - 1] = True
        collect[a:b] = True
    schedule = (jnp.asarray(ends), jnp.asarray(collect))

    def record(state, step):
        out = {
            "z": state.z,
            "stats": {
                "n_steps": state.num_steps.astype(jnp.int32),
                "diverging": state.diverging,
                "energy": state.energy,
                "acceptance_rate": state.accept_prob,
                "step_size": step,
            },
        }
        if values is not None:
            out["values"] = values(state.z)
        return out

    def chain(key, x0):
        # NumPyro's adaptation off: its warmup count only selects the warmup tree depth
        if warmup > 0:  # see _START_POTENTIAL
            x0 = ParamInfo(x0, jnp.asarray(_START_POTENTIAL, x0.dtype), jnp.zeros_like(x0))
        state = init_kernel(
            x0,
            num_warmup=warmup,
            adapt_step_size=False,
            adapt_mass_matrix=False,
            target_accept_prob=target_accept,
            max_tree_depth=tree_depths(max_tree_depth),
            rng_key=key,
        )
        zeros = jnp.zeros(dim)
        step0 = _START_STEP if warmup > 0 else 1.0
        tune = (jnp.asarray(step0), jnp.ones(dim), da_init(jnp.log(10.0)))  # step, inverse mass
        moments = (jnp.zeros(()), zeros, zeros, zeros, zeros)  # n, mean/M2 of x, of ∇U
        shapes = jax.eval_shape(record, state, tune[0])
        buffers = jax.tree.map(lambda v: jnp.zeros((draws, *v.shape), v.dtype), shapes)

        def body(i, carry):
            state, tune, moments, buffers = carry
            step, inverse_mass, _ = tune
            adapt = state.adapt_state._replace(
                step_size=step,
                inverse_mass_matrix=inverse_mass,
                mass_matrix_sqrt=1.0 / jnp.sqrt(inverse_mass),
                mass_matrix_sqrt_inv=jnp.sqrt(inverse_mass),
            )
            state = sample_kernel(state._replace(adapt_state=adapt))
            tune, moments = _adapt(
                i, state, tune, moments, warmup, target_accept, schedule, (da_init, da_update)
            )
            j = jnp.maximum(i - warmup, 0)  # warmup iterations write slot 0, later overwritten
            buffers = jax.tree.map(lambda b, v: b.at[j].set(v), buffers, record(state, step))
            if report is not None:
                every = i % _EVERY == _EVERY - 1
                lax.cond(every, lambda: jax.debug.callback(report), lambda: None)
            return state, tune, moments, buffers

        _, tune, _, out = lax.fori_loop(0, total, body, (state, tune, moments, buffers))
        return {**out, "inverse_mass": tune[1]}

    return chain


def _adapt(i, state, tune, moments, warmup, target_accept, schedule, dual):
    """One warmup iteration's adaptation (a no-op once ``i >= warmup``)."""
    step, inverse_mass, da = tune
    ends, collect = schedule
    da_init, da_update = dual
    warm = i < warmup
    da_new = da_update(target_accept - state.accept_prob, da)
    log_step, log_step_avg = da_new[0], da_new[1]
    step_new = jnp.exp(jnp.where(i == warmup - 1, log_step_avg, log_step))
    step_new = jnp.clip(step_new, jnp.finfo(step.dtype).tiny, jnp.finfo(step.dtype).max)

    # Welford moments of the window's draws and potential gradients
    n, mx, m2x, mg, m2g = moments
    n1 = n + 1.0
    dx, dg = state.z - mx, state.z_grad - mg
    mx1, mg1 = mx + dx / n1, mg + dg / n1
    updated = (n1, mx1, m2x + dx * (state.z - mx1), mg1, m2g + dg * (state.z_grad - mg1))
    moments_new = jax.tree.map(lambda a, b: jnp.where(collect[i], a, b), updated, moments)

    # the predicate is the same on every chain, so the collective runs on all or none
    inverse_new = lax.cond(ends[i], _pooled_inverse_mass, lambda m, v: v, moments_new, inverse_mass)
    restart = ends[i]
    moments_new = jax.tree.map(lambda x: jnp.where(restart, jnp.zeros_like(x), x), moments_new)
    da_new = jax.tree.map(
        lambda a, b: jnp.where(restart, a, b), da_init(jnp.log(10.0 * step_new)), da_new
    )
    new = (step_new, inverse_new, da_new)
    return (
        jax.tree.map(lambda a, b: jnp.where(warm, a, b), new, tune),
        jax.tree.map(lambda a, b: jnp.where(warm, a, b), moments_new, moments),
    )


def _pooled_inverse_mass(moments, previous):
    """√(Var[x] / Var[∇U]) per coordinate over the window's draws of all chains, regularised
    as Stan does; coordinates whose draws or gradients did not vary keep ``previous``."""
    n, mx, m2x, mg, m2g = moments
    total = lax.psum(n, CHAIN_AXIS)

    def pooled_var(mean, m2):  # Chan et al.'s combination of per-chain moments
        grand = lax.psum(n * mean, CHAIN_AXIS) / total
        spread = lax.psum(m2, CHAIN_AXIS) + lax.psum(n * (mean - grand) ** 2, CHAIN_AXIS)
        return spread / (total - 1.0)

    vx, vg = pooled_var(mx, m2x), pooled_var(mg, m2g)
    ok = (vx > 0) & (vg > 0) & jnp.isfinite(vx) & jnp.isfinite(vg)
    estimate = jnp.sqrt(jnp.where(ok, vx, 1.0) / jnp.where(ok, vg, 1.0))
    regularised = (total / (total + 5.0)) * estimate + 1e-3 * (5.0 / (total + 5.0))
    return jnp.where(ok, regularised, previous)


# -- progress ------------------------------------------------------------------------------

_EVERY = 20  # iterations per chain between progress updates


class _Progress:
    """A tqdm bar over all chains' iterations; :meth:`tick` is the compiled chains' callback."""

    def __init__(self, total: int, chains: int, per_chain_callbacks: bool):
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, desc=f"NUTS, {chains} chains", unit="it")
        self.step = _EVERY if per_chain_callbacks else _EVERY * chains

    def tick(self):
        self.bar.update(self.step)

    def close(self):
        self.bar.update(self.bar.total - self.bar.n)
        self.bar.close()
