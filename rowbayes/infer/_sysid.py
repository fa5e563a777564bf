"""The seed's grey-box identification (§7), per athlete, as the point-estimate path.

Weighted nonlinear least squares (eq. 23/25) of each athlete's stroke features against the
steady-state simulator, no pooling: a Latin-hypercube global search, trust-region refinement
(``scipy.optimize.least_squares`` with exact JAX Jacobians), a Gauss–Newton covariance and a
stroke block bootstrap. The bootstrap replicates are stored as the draws of a
``least_squares`` posterior file, so downstream tools read it like any other.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares
from scipy.stats import qmc

from ._config import ModelSpec
from ._fit import FitResult
from ._model import CohortData, _basis_for, _inverse, predict_features

__all__ = ["SysIdEstimate", "fit_sysid"]


@dataclass(frozen=True)
class SysIdEstimate:
    """Per-athlete least-squares results on the transformed (log / logit / linear) scale.

    ``estimate`` [athlete, param], ``gn_cov`` [athlete, param, param] (Gauss–Newton),
    ``bootstrap`` [replicate, athlete, param], ``cost`` [athlete] (½ Σ r²), ``jac_rank``
    [athlete]: the numerical rank of the weighted Jacobian — below the number of parameters
    means some combination is not identifiable from these features.
    """

    names: tuple[str, ...]
    estimate: np.ndarray
    gn_cov: np.ndarray
    bootstrap: np.ndarray
    cost: np.ndarray
    jac_rank: np.ndarray


def _athlete_blocks(data: CohortData):
    """Per-athlete stroke and pair indices, padded to common sizes (one compilation)."""
    rows, pairs = [], []
    for a in range(data.n_athletes):
        rows.append(np.flatnonzero(data.stroke_athlete == a))
        pairs.append(np.flatnonzero(data.pair_athlete == a))
    s_max = max(len(r) for r in rows)
    k_max = max(len(p) for p in pairs)
    return rows, pairs, s_max, k_max


def fit_sysid(
    data: CohortData,
    spec: ModelSpec,
    *,
    n_lhs: int = 64,
    bootstrap: int = 30,
    block: int = 5,
    max_nfev: int = 50,
    seed: int = 0,
) -> tuple[FitResult, SysIdEstimate]:
    """Least-squares identification of every athlete's inferred parameters.

    Residuals are (observed − simulated) / s_f for every observed stroke feature, s_f the
    feature's robust spread (the same unit as the Bayesian model's noise prior). The search box
    is the prior's ±2 sd on the transformed scale.
    """
    inferred = spec.inferred
    names = tuple(p.name for p in inferred)
    fixed = {p.name: p.value for p in spec.parameters if p.level == "fixed"}
    loc = np.array([p.loc.loc for p in inferred])
    sd = np.array([p.prior_sd for p in inferred])
    lo, hi = loc - 2 * sd, loc + 2 * sd
    transforms = [p.transform for p in inferred]
    scale = jnp.asarray(data.feature_scale)
    rows, pairs, s_max, k_max = _athlete_blocks(data)

    def natural(u):
        vals = {n: _inverse(t, u[i]) for i, (n, t) in enumerate(zip(names, transforms))}
        return vals | {k: jnp.asarray(v) for k, v in fixed.items()}

    basis = _basis_for(data, spec)  # each pair's kinematics, solved once (as the model does)

    @jax.jit
    def residual(u, obs, mask, stroke_pair, rates, kin, weight):
        mu = jax.vmap(lambda r, b: predict_features(natural(u), r, spec, b))(rates, kin)
        r = jnp.where(mask, (obs - mu[stroke_pair]) / scale[None, :], 0.0)
        r = r * jnp.sqrt(weight)[:, None]
        return r.ravel()

    jac = jax.jit(jax.jacfwd(residual))
    cost_many = jax.jit(
        jax.vmap(
            lambda u, *a: 0.5 * jnp.sum(residual(u, *a) ** 2),
            in_axes=(0, None, None, None, None, None, None),
        )
    )

    rng = np.random.default_rng(seed)
    lhs = qmc.scale(qmc.LatinHypercube(d=len(names), seed=seed).random(n_lhs), lo, hi)
    P = len(names)
    est = np.zeros((data.n_athletes, P))
    cov = np.full((data.n_athletes, P, P), np.nan)
    boot = np.zeros((bootstrap, data.n_athletes, P))
    cost = np.zeros(data.n_athletes)
    rank = np.zeros(data.n_athletes, dtype=int)
    for a in range(data.n_athletes):
        r_idx, p_idx = rows[a], pairs[a]
        n_s = len(r_idx)
        pad = np.zeros(s_max, dtype=int)
        obs = np.zeros((s_max, len(data.features)))
        mask = np.zeros((s_max, len(data.features)), dtype=bool)
        obs[:n_s] = np.where(data.mask[r_idx], data.obs[r_idx], 0.0)
        mask[:n_s] = data.mask[r_idx]
        local = {k: i for i, k in enumerate(p_idx)}
        pad[:n_s] = [local[k] for k in data.stroke_pair[r_idx]]
        pair = np.full(k_max, p_idx[0])  # the athlete's pairs, padded with its first
        pair[: len(p_idx)] = p_idx
        kin = None if basis is None else jax.tree.map(lambda x, i=pair: x[i], basis)
        args = [*(jnp.asarray(x) for x in (obs, mask, pad, data.pair_rate[pair])), kin]
        ones = jnp.ones(s_max)

        c = np.asarray(cost_many(jnp.asarray(lhs), *args, ones))
        u0 = lhs[int(np.nanargmin(c))]

        def run(u_start, w, nfev):
            return least_squares(
                lambda u: np.asarray(residual(jnp.asarray(u), *args, w)),
                u_start,
                jac=lambda u: np.asarray(jac(jnp.asarray(u), *args, w)),
                bounds=(lo - 2 * sd, hi + 2 * sd),
                method="trf",
                max_nfev=nfev,
            )

        sol = run(u0, ones, max_nfev)
        est[a], cost[a] = sol.x, sol.cost
        J = sol.jac
        m = int(mask.sum())
        rank[a] = np.linalg.matrix_rank(J)
        sigma2 = 2 * sol.cost / max(m - P, 1)
        cov[a] = sigma2 * np.linalg.pinv(J.T @ J)
        # stroke block bootstrap: resample blocks of consecutive strokes with replacement
        n_blocks = int(np.ceil(n_s / block))
        for b in range(bootstrap):
            starts = rng.integers(0, max(n_s - block + 1, 1), size=n_blocks)
            w = np.zeros(s_max)
            for s0 in starts:
                w[s0 : min(s0 + block, n_s)] += 1.0
            boot[b, a] = run(sol.x, jnp.asarray(w), 20).x

    # draws for the posterior file: bootstrap replicates, natural scale, [chain=1, draw, athlete]
    samples = {}
    for i, (n, t) in enumerate(zip(names, transforms)):
        samples[n] = np.asarray(_inverse(t, jnp.asarray(boot[:, :, i])))[None]
    result = FitResult(samples, {}, None, None, "least_squares")
    return result, SysIdEstimate(names, est, cov, boot, cost, rank)
