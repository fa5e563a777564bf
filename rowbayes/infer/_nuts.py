"""NUTS chains with a warmup that pools what all chains have seen.

The transitions are BlackJAX's NUTS kernel (``blackjax.nuts.build_kernel``: multinomial,
iterative, with the step size and inverse mass passed per call), and the step size follows
BlackJAX's dual averaging; the one part written here is the mass adaptation:

* **Step size**, per chain: dual averaging towards the target acceptance probability
  (Hoffman & Gelman 2014), restarted at 10 ε after each mass update; the final step is the
  run's averaged log step, as in Stan.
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

Sampling after warmup uses fixed step sizes and masses, so the draws are plain NUTS
transitions: the adaptation changes how fast the chains mix, never what they sample.

Warmup and sampling trees share one maximum depth: the kernel takes it as a compile-time
constant, and a second depth would compile a second copy of the kernel and of the model's
gradient inside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.adaptation.step_size import (
    DualAveragingAdaptationState,
    dual_averaging_adaptation,
)
from blackjax.mcmc.hmc import HMCState
from jax import lax

__all__ = [
    "NutsDraws",
    "sample_nuts",
    "nuts_chain",
    "adaptation_windows",
    "CHAIN_AXIS",
]

CHAIN_AXIS = "chain"  # the axis name nuts_chain pools its mass estimate over
_FIRST_WINDOW = 10  # draws per chain in the first mass window
_FINAL_BUFFER = 50  # warmup iterations after the last mass update (step size only)
_MIN_WARMUP = 20  # shorter warmups adapt the step size only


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


class Tuning(NamedTuple):
    """The kernel's parameters during warmup: ``step_size`` [], ``inverse_mass`` [dim] (the
    diagonal, shared by the chains) and the step size's dual-averaging state."""

    step_size: jax.Array
    inverse_mass: jax.Array
    dual: DualAveragingAdaptationState


class Moments(NamedTuple):
    """Welford moments of one chain's draws in the current mass window: ``n`` draws, and the
    running mean and sum of squared deviations of the position and of ∇ log p (= −∇U)."""

    n: jax.Array
    mean_x: jax.Array
    m2_x: jax.Array
    mean_g: jax.Array
    m2_g: jax.Array

    @classmethod
    def zeros(cls, dim: int) -> Moments:
        z = jnp.zeros(dim)
        return cls(jnp.zeros(()), z, z, z, z)

    def add(self, x: jax.Array, g: jax.Array) -> Moments:
        n = self.n + 1.0
        dx, dg = x - self.mean_x, g - self.mean_g
        mean_x, mean_g = self.mean_x + dx / n, self.mean_g + dg / n
        return Moments(
            n, mean_x, self.m2_x + dx * (x - mean_x), mean_g, self.m2_g + dg * (g - mean_g)
        )


class ChainState(NamedTuple):
    """What one chain carries from iteration to iteration."""

    hmc: HMCState
    tuning: Tuning
    moments: Moments


class Schedule(NamedTuple):
    """Per iteration [warmup + draws]: ``collect``, the draw enters the current mass window;
    ``update``, the window ends with this draw (the mass is re-estimated after it)."""

    collect: jax.Array
    update: jax.Array

    @classmethod
    def make(cls, warmup: int, draws: int) -> Schedule:
        collect = np.zeros(warmup + draws, bool)
        update = np.zeros(warmup + draws, bool)
        for a, b in adaptation_windows(warmup):
            collect[a:b] = True
            update[b - 1] = True
        return cls(jnp.asarray(collect), jnp.asarray(update))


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
    max_tree_depth: int = 8,
    values=None,
    progress: bool = False,
) -> NutsDraws:
    """Run NUTS chains on ``potential`` (a scalar function of one flat vector) from
    ``start`` [chain, dim], with the pooled warmup of this module.

    Chains run in parallel over the local devices (``jax.pmap``; on a CPU, host devices) when
    there are enough, else vectorized (``jax.vmap``) on one; the mass estimate is a
    collective over the chains either way. ``max_tree_depth``: the most tree doublings
    (a tree of depth d has up to 2^d - 1 leapfrog steps), in warmup and sampling alike.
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
    max_tree_depth: int = 8,
    values=None,
    report=None,
):
    """One chain's warmup and sampling, ``chain(key, x0) -> {"z", "stats", "inverse_mass",
    ("values")}`` with arrays [draw, ...]: written for one chain, to be mapped over chains
    with ``jax.pmap`` or ``jax.vmap`` and ``axis_name=CHAIN_AXIS`` (the mass estimate is a
    collective over that axis). :func:`sample_nuts` runs it; a study that vectorizes whole
    fits (simulation-based calibration) maps it itself. ``report``: a host callback made
    every few iterations, or None."""
    kernel = blackjax.nuts.build_kernel()
    dual_init, dual_update, dual_final = dual_averaging_adaptation(target_accept)
    schedule = Schedule.make(warmup, draws)

    def logdensity(x):
        return -potential(x)

    def record(state: HMCState, info, step_size):
        out = {
            "z": state.position,
            "stats": {
                "n_steps": info.num_integration_steps.astype(jnp.int32),
                "diverging": info.is_divergent,
                "energy": info.energy,
                "acceptance_rate": info.acceptance_rate,
                "step_size": step_size,
            },
        }
        if values is not None:
            out["values"] = values(state.position)
        return out

    def adapt(i, chain: ChainState, acceptance_rate) -> ChainState:
        """One warmup iteration's adaptation of the step size and, at the end of a window,
        of the inverse mass."""
        tuning, moments = chain.tuning, chain.moments
        dual = dual_update(tuning.dual, acceptance_rate)
        step_size = jnp.where(i == warmup - 1, dual_final(dual), jnp.exp(dual.log_step_size))
        finfo = jnp.finfo(step_size.dtype)
        step_size = jnp.clip(step_size, finfo.tiny, finfo.max)
        moments = jax.tree.map(
            lambda new, old: jnp.where(schedule.collect[i], new, old),
            moments.add(chain.hmc.position, chain.hmc.logdensity_grad),
            moments,
        )
        # the predicate is the same on every chain, so the collective runs on all or none
        window_ends = schedule.update[i]
        inverse_mass = lax.cond(
            window_ends, _pooled_inverse_mass, lambda m, v: v, moments, tuning.inverse_mass
        )
        # a new window and, for the new mass, a new step-size search
        moments = jax.tree.map(
            lambda z, m: jnp.where(window_ends, z, m), Moments.zeros(dim), moments
        )
        dual = jax.tree.map(lambda d0, d: jnp.where(window_ends, d0, d), dual_init(step_size), dual)
        return ChainState(chain.hmc, Tuning(step_size, inverse_mass, dual), moments)

    def chain(key, x0):
        # The start's log density and gradient are evaluated at the first iteration, inside
        # the loop (NaN until then, so that no use of them could pass unnoticed): the loop body
        # then holds both evaluations of the model's gradient, which compiles faster than a
        # separate evaluation before the loop.
        step0 = jnp.ones((), x0.dtype)
        start = ChainState(
            HMCState(x0, jnp.full((), jnp.nan, x0.dtype), jnp.full_like(x0, jnp.nan)),
            Tuning(step0, jnp.ones(dim, x0.dtype), dual_init(step0)),
            Moments.zeros(dim),
        )
        dtype = x0.dtype
        stats = {
            "n_steps": jnp.int32,
            "diverging": jnp.bool_,
            "energy": dtype,
            "acceptance_rate": dtype,
            "step_size": dtype,
        }
        buffers = {
            "z": jnp.zeros((draws, dim), dtype),
            "stats": {k: jnp.zeros(draws, t) for k, t in stats.items()},
        }
        if values is not None:
            buffers["values"] = jax.tree.map(
                lambda v: jnp.zeros((draws, *v.shape), v.dtype), jax.eval_shape(values, x0)
            )

        def body(i, carry):
            chain, buffers = carry
            start = lax.cond(
                i == 0, lambda s: blackjax.nuts.init(s.position, logdensity), lambda s: s, chain.hmc
            )
            step_size = chain.tuning.step_size
            hmc, info = kernel(
                jax.random.fold_in(key, i),
                start,
                logdensity,
                step_size,
                chain.tuning.inverse_mass,
                max_tree_depth,
            )
            chain = chain._replace(hmc=hmc)
            if warmup > 0:
                chain = lax.cond(
                    i < warmup, lambda c: adapt(i, c, info.acceptance_rate), lambda c: c, chain
                )
            j = jnp.maximum(i - warmup, 0)  # warmup iterations write slot 0, later overwritten
            buffers = jax.tree.map(
                lambda b, v: b.at[j].set(v), buffers, record(hmc, info, step_size)
            )
            if report is not None:
                every = i % _EVERY == _EVERY - 1
                lax.cond(every, lambda: jax.debug.callback(report), lambda: None)
            return chain, buffers

        chain, out = lax.fori_loop(0, warmup + draws, body, (start, buffers))
        return {**out, "inverse_mass": chain.tuning.inverse_mass}

    return chain


def _pooled_inverse_mass(moments: Moments, previous):
    """√(Var[x] / Var[∇U]) per coordinate over the window's draws of all chains, regularised
    as Stan does; coordinates whose draws or gradients did not vary keep ``previous``."""
    total = lax.psum(moments.n, CHAIN_AXIS)

    def pooled_var(mean, m2):  # Chan et al.'s combination of per-chain moments
        grand = lax.psum(moments.n * mean, CHAIN_AXIS) / total
        spread = lax.psum(m2, CHAIN_AXIS) + lax.psum(moments.n * (mean - grand) ** 2, CHAIN_AXIS)
        return spread / (total - 1.0)

    vx = pooled_var(moments.mean_x, moments.m2_x)
    vg = pooled_var(moments.mean_g, moments.m2_g)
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
