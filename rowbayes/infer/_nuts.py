"""NUTS chains with a warmup that pools what all chains have seen.

The transitions are BlackJAX's NUTS kernel (``blackjax.nuts.build_kernel``: multinomial,
iterative, with the step size and inverse mass passed per call), and the step size follows
BlackJAX's dual averaging; the one part written here is the mass adaptation:

* **Step size**, per chain: dual averaging towards the target acceptance probability
  (Hoffman & Gelman 2014), restarted at 10 ε after each mass update; the final step is the
  run's averaged log step, as in Stan.
* **Inverse mass**, shared by all chains: at the end of each window, from the window's draws
  and gradients *of every chain together* (gathered over the chain axis), BlackJAX's
  ``fisher_score_low_rank``: the diagonal √(Var[x] / Var[∇U]) of Seyboldt's nutpie (exact
  for a Gaussian, far less noisy than Var[x] alone), times a low-rank correction along the
  few directions where the scaled draws and gradients say the posterior is much wider or
  narrower than the diagonal allows (Seyboldt 2026). A hierarchical cohort has such
  directions: with the cohort-wide offsets integrated out, every athlete's parameter and
  its population location can move together, and a diagonal mass makes NUTS crawl along
  that line (the seed cohort's drive fraction: bulk ESS 32 in 2800 draws). Where no
  direction stands out the correction is the identity and the mass is diagonal.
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
from functools import partial
from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.adaptation.metric_estimators import (
    fisher_score_diagonal,
    fisher_score_low_rank,
)
from blackjax.adaptation.step_size import (
    DualAveragingAdaptationState,
    dual_averaging_adaptation,
)
from blackjax.mcmc.hmc import HMCState
from blackjax.mcmc.metrics import LowRankInverseMassMatrix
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
_MAX_RANK = 10  # directions of the mass's low-rank correction (nutpie's default)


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
    """The kernel's parameters during warmup: ``step_size`` [], ``inverse_mass`` (diagonal
    scale [dim], low-rank directions [dim, _MAX_RANK] and their eigenvalues [_MAX_RANK], shared
    by the chains) and the step size's dual-averaging state."""

    step_size: jax.Array
    inverse_mass: LowRankInverseMassMatrix
    dual: DualAveragingAdaptationState


class Window(NamedTuple):
    """One chain's draws ``x`` and gradients of log p ``g`` [slot, dim] in the current mass
    window (slot = iteration - the window's start)."""

    x: jax.Array
    g: jax.Array

    @classmethod
    def zeros(cls, slots: int, dim: int, dtype) -> Window:
        z = jnp.zeros((slots, dim), dtype)
        return cls(z, z)


def _identity_mass(dim: int, dtype) -> LowRankInverseMassMatrix:
    return LowRankInverseMassMatrix(
        jnp.ones(dim, dtype), jnp.zeros((dim, _MAX_RANK), dtype), jnp.ones(_MAX_RANK, dtype)
    )


class ChainState(NamedTuple):
    """What one chain carries from iteration to iteration."""

    hmc: HMCState
    tuning: Tuning
    window: Window


class Schedule(NamedTuple):
    """Per iteration [warmup + draws]: ``collect``, the draw enters the current mass window
    at ``slot``; ``update``, the window ends with this draw (the mass is re-estimated after
    it) and ``window`` is its index in :func:`adaptation_windows`."""

    collect: jax.Array
    update: jax.Array
    slot: jax.Array
    window: jax.Array

    @classmethod
    def make(cls, warmup: int, draws: int) -> Schedule:
        n = warmup + draws
        collect, update = np.zeros(n, bool), np.zeros(n, bool)
        slot, window = np.zeros(n, np.int32), np.zeros(n, np.int32)
        for k, (a, b) in enumerate(adaptation_windows(warmup)):
            collect[a:b] = True
            update[b - 1] = True
            slot[a:b] = np.arange(b - a)
            window[a:b] = k
        return cls(*map(jnp.asarray, (collect, update, slot, window)))


@dataclass(frozen=True)
class NutsDraws:
    """Draws of :func:`sample_nuts`.

    ``z``: flat unconstrained draws [chain, draw, dim]; ``stats``: per transition
    [chain, draw]: ``n_steps`` (leapfrog steps), ``diverging``, ``energy`` (the Hamiltonian,
    for BFMI), ``acceptance_rate`` (the tree's mean Metropolis acceptance) and ``step_size``;
    ``inverse_mass``: the adapted inverse mass as a dense matrix [dim, dim], shared by the
    chains;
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
    mass = jax.tree.map(lambda a: a[0], out["inverse_mass"])
    return NutsDraws(out["z"], out["stats"], dense_inverse_mass(mass), out.get("values"))


def dense_inverse_mass(m: LowRankInverseMassMatrix) -> np.ndarray:
    """diag(σ) (I + U (Λ − 1) Uᵀ) diag(σ) [dim, dim] of a low-rank inverse mass."""
    sigma, u, lam = (np.asarray(a) for a in m)
    inner = np.eye(len(sigma)) + (u * (lam - 1.0)) @ u.T
    return sigma[:, None] * inner * sigma[None, :]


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
    axis_index_groups=None,
):
    """One chain's warmup and sampling, ``chain(key, x0) -> {"z", "stats", "inverse_mass",
    ("values")}`` with arrays [draw, ...]: written for one chain, to be mapped over chains
    with ``jax.pmap`` or ``jax.vmap`` and ``axis_name=CHAIN_AXIS`` (the mass estimate is a
    collective over that axis). :func:`sample_nuts` runs it; a study that vectorizes whole
    fits (simulation-based calibration) maps it itself. ``report``: a host callback made
    every few iterations, or None. ``axis_index_groups``: where one mapped axis holds the
    chains of several fits (a study's replicates, a chain per device), the groups of its
    indices that pool their mass estimate (``lax.all_gather``'s), else None: all of them."""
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

    windows = adaptation_windows(warmup)
    slots = max((b - a for a, b in windows), default=1)
    # one estimator per window length: its draws are a static slice of the buffer
    estimators = [
        partial(_pooled_inverse_mass, b - a, groups=axis_index_groups) for a, b in windows
    ]

    def adapt(i, chain: ChainState, acceptance_rate) -> ChainState:
        """One warmup iteration's adaptation of the step size and, at the end of a window,
        of the inverse mass."""
        tuning, window = chain.tuning, chain.window
        dual = dual_update(tuning.dual, acceptance_rate)
        step_size = jnp.where(i == warmup - 1, dual_final(dual), jnp.exp(dual.log_step_size))
        finfo = jnp.finfo(step_size.dtype)
        step_size = jnp.clip(step_size, finfo.tiny, finfo.max)
        slot = schedule.slot[i]
        window = jax.tree.map(
            lambda buf, v: buf.at[slot].set(jnp.where(schedule.collect[i], v, buf[slot])),
            window,
            Window(chain.hmc.position, chain.hmc.logdensity_grad),
        )
        # the predicate is the same on every chain, so the collective runs on all or none
        window_ends = schedule.update[i]
        inverse_mass = tuning.inverse_mass
        if estimators:
            inverse_mass = lax.cond(
                window_ends,
                lambda w, m: lax.switch(schedule.window[i], estimators, w, m),
                lambda w, m: m,
                window,
                inverse_mass,
            )
        # for the new mass, a new step-size search
        dual = jax.tree.map(lambda d0, d: jnp.where(window_ends, d0, d), dual_init(step_size), dual)
        return ChainState(chain.hmc, Tuning(step_size, inverse_mass, dual), window)

    def chain(key, x0):
        # The start's log density and gradient are evaluated at the first iteration, inside
        # the loop (NaN until then, so that no use of them could pass unnoticed): the loop body
        # then holds both evaluations of the model's gradient, which compiles faster than a
        # separate evaluation before the loop.
        step0 = jnp.ones((), x0.dtype)
        start = ChainState(
            HMCState(x0, jnp.full((), jnp.nan, x0.dtype), jnp.full_like(x0, jnp.nan)),
            Tuning(step0, _identity_mass(dim, x0.dtype), dual_init(step0)),
            Window.zeros(slots, dim, x0.dtype),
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


def _pooled_inverse_mass(
    length: int, window: Window, previous: LowRankInverseMassMatrix, *, groups=None
):
    """The low-rank inverse mass from the first ``length`` slots of every chain's window
    (gathered over the chain axis); ``previous`` where the estimate is not finite or a
    coordinate's draws or gradients did not vary.

    With fewer than 2 × dim pooled draws only the diagonal is kept (the support BlackJAX
    names for the estimate): from fewer, the draws' principal directions are mostly noise."""
    dim = window.x.shape[-1]
    gather = partial(lax.all_gather, axis_name=CHAIN_AXIS, axis_index_groups=groups)
    x = gather(window.x[:length]).reshape(-1, dim)
    g = gather(window.g[:length]).reshape(-1, dim)
    if x.shape[0] >= 2 * dim:
        new = fisher_score_low_rank(x, g, _MAX_RANK)
    else:  # the same diagonal, without the decompositions it would discard
        new = previous._replace(
            sigma=jnp.sqrt(fisher_score_diagonal(x, g)),
            U=jnp.zeros_like(previous.U),
            lam=jnp.ones_like(previous.lam),
        )
    ok = (
        jnp.all(jnp.var(x, axis=0) > 0)
        & jnp.all(jnp.var(g, axis=0) > 0)
        & jnp.all(jnp.array([jnp.all(jnp.isfinite(a)) for a in new]))
    )
    return jax.tree.map(lambda n, p: jnp.where(ok, n, p), new, previous)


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
