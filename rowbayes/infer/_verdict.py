"""What the data can tell: an identifiability verdict per parameter and athlete.

Every fit gets one, stored in the posterior file (group ``identifiability``) and in the summary
(column ``verdict``); ranking, lineups and reports read it. The verdicts, in the order they are
tested:

- ``fragile``: a feature bias of the size of the measured error budget
  (:data:`rowbayes.infer.ERROR_BUDGET`, docs/error_budget.md), less what the model's own
  ``[likelihood.discrepancy]`` already allows for, would move the posterior mean by more than
  one posterior sd — the answer rests on the simulator being right to within what real
  sessions are known to miss;
- ``prior``: the posterior sd is at least 0.8 of the prior's (on the parameter's sampling
  scale: log α, not α): the strokes taught little;
- ``weak``: at least 0.5 of the prior's, or at least 0.9 of the population's (the athlete is
  known through the cohort, not their own strokes);
- ``identified``: otherwise.

All comparisons are on the transformed (log / logit / linear) scale, where the priors are
normal: on the natural scale a log-normal's sd is dominated by its tail.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from ._config import ModelSpec
from ._model import CohortData, _basis_for, _forward, _inverse, predict_features

__all__ = [
    "VERDICTS",
    "ERROR_BUDGET",
    "PRESET_BUDGET",
    "error_budget",
    "identifiability",
    "feature_jacobians",
    "verdict",
    "population_spread",
    "NOT_MEASURED",
    "not_measured",
]

VERDICTS = ("identified", "weak", "prior", "fragile")
#: The verdicts under which a posterior value is not a measurement.
NOT_MEASURED = ("prior", "fragile")

#: Measured error budget (docs/error_budget.md): per feature, the sd of what real sessions move
#: it by and the simulator does not know, as a fraction of its typical value, per athlete
#: (sensor position and mounting, drag, force curve, crew mass) and cohort-wide (integrator,
#: pipeline conventions). The shipped configs' ``[likelihood.discrepancy]`` use these values.
ERROR_BUDGET = {
    "recovery_pitch_rate_rms": (0.018, 0.008),
    "recovery_pitch_rms": (0.009, 0.005),
    "recovery_pitch_p2p": (0.02, 0.015),
    "check_area": (0.12, 0.06),
    "recovery_speed_loss": (0.08, 0.03),
    "acc_rms": (0.06, 0.03),
    "jerk_rms": (0.05, 0.05),
    "drive_fraction": (0.03, 0.015),
    "gps_speed": (0.03, 0.01),
    "stroke_power": (0.06, 0.08),
}

#: Where a preset's strokes move further than the budget above (docs/error_budget.md), added
#: in quadrature to it:
#: - the drive fraction on the 8+ (rms 3.6 % over drive fractions 0.44-0.60 and recovery blends
#:   0-1 at 38 spm, mean +0.3 %; rms 4.8 %, mean +1.8 % on 12 athletes of draw_cohort with
#:   field noise, read +5 to +12 % at blends 0.1-0.5 with drive fractions over 0.5:
#:   #the-pipelines-drive-fraction; the 1x's 2.3 % and the seed's 1.3 % are inside the budget);
#: - the recovery pitch channels under sensor noise of the seed's mock-real level, which an
#:   eight's and a single's small pitch does not drown: pitch-rate RMS +6.7 % (sd 3.0 % over 8
#:   athletes) on the 8+ and +3.7 % (1.9 %) on the 1x, pitch RMS +2.0 % (3.2 %) and +0.3 %
#:   (1.6 %); the seed preset's 8 deg pitch < 0.1 % (#sensor-noise-on-small-pitch).
#: Replaces ERROR_BUDGET's entries.
PRESET_BUDGET = {
    "8+": {
        "drive_fraction": (0.05, 0.02),
        "recovery_pitch_rate_rms": (0.035, 0.067),
        "recovery_pitch_rms": (0.033, 0.021),
    },
    "1x": {
        "recovery_pitch_rate_rms": (0.026, 0.038),
        "recovery_pitch_rms": (0.018, 0.006),
    },
}


def error_budget(preset: str) -> dict:
    """The measured error budget of a preset's configs: feature -> (per athlete, cohort)
    fractions of its typical value."""
    return ERROR_BUDGET | PRESET_BUDGET.get(preset, {})


_PRIOR_RATIO = 0.8
_WEAK_RATIO = 0.5
_POPULATION_RATIO = 0.9


def identifiability(tree, data: CohortData, spec: ModelSpec) -> pd.DataFrame:
    """The verdict of every per-athlete parameter for every athlete.

    Columns: ``parameter``, ``athlete``, ``verdict``, ``sd_ratio`` (posterior / prior sd on
    the sampling scale), ``population_ratio`` (posterior sd / the fitted population's sd),
    ``budget_shift`` (the largest move of the posterior mean, in posterior sds, that a bias of
    one feature causes, by a linearisation: Δu = Σ Jᵀ Λ b with Σ the athlete's posterior
    covariance, J the features' Jacobian, Λ each feature's precision for the athlete's mean
    stroke and b the budget's bias beyond the model's own discrepancy), ``signal`` (the most
    that one prior sd of the parameter moves a feature's athlete mean, in units of Λ^-1/2:
    below about 1 the sensors cannot tell the parameter from what sessions differ by anyway)
    and ``reason``.
    """
    post = tree["posterior"].to_dataset()
    athlete = [p for p in spec.parameters if p.level == "athlete" and p.name in post]
    if not athlete:
        return pd.DataFrame(columns=_COLUMNS)
    u = {
        p.name: np.asarray(_forward(p.transform, post[p.name].values), dtype=float).reshape(
            -1, data.n_athletes
        )
        for p in athlete
    }
    names = [p.name for p in athlete]
    draws = np.stack([u[n] for n in names], axis=-1)  # [draw, athlete, param]
    sd = draws.std(axis=0)
    prior_sd = np.array([p.prior_sd for p in athlete])
    pop_sd = population_spread(post, athlete)
    shift, signal, strongest = _budget_shift(post, data, spec, athlete, draws, prior_sd)
    budget = error_budget(spec.preset)

    rows = []
    for a, aid in enumerate(data.athlete_ids):
        for i, p in enumerate(athlete):
            ratio = sd[a, i] / prior_sd[i]
            pop = sd[a, i] / pop_sd[i] if pop_sd[i] > 0 else np.nan
            feature = data.features[strongest[a, i]]
            allowed = budget.get(feature, (0.0, 0.0))[0]
            v, reason = verdict(ratio, pop, shift[a, i], signal[a, i], feature, allowed)
            rows.append((p.name, aid, v, ratio, pop, shift[a, i], signal[a, i], reason))
    return pd.DataFrame(rows, columns=_COLUMNS)


_COLUMNS = [
    "parameter",
    "athlete",
    "verdict",
    "sd_ratio",
    "population_ratio",
    "budget_shift",
    "signal",
    "reason",
]


def verdict(ratio: float, pop: float, shift: float, signal: float, feature: str, allowed: float):
    """(verdict, reason) from a posterior sd over the prior's (``ratio``) and the population's
    (``pop``, NaN when unknown), the budget's ``shift`` and ``signal`` (see
    :func:`identifiability`), the most telling ``feature`` and its per-athlete budget
    ``allowed`` (a fraction)."""
    if shift > 1.0:
        return "fragile", (
            f"a feature bias within the error budget moves it {shift:.1f} posterior sd"
        )
    if ratio >= _PRIOR_RATIO:
        return "prior", (
            f"posterior sd {ratio:.2f} of the prior's: one prior sd moves its most telling "
            f"feature ({feature}) by {signal:.2f} of what sessions differ by anyway "
            f"(stroke noise and the error budget's ±{100 * allowed:.2g} % per athlete)"
        )
    if ratio >= _WEAK_RATIO:
        return "weak", f"posterior sd {ratio:.2f} of the prior's"
    if pop >= _POPULATION_RATIO:
        return "weak", f"posterior sd {pop:.2f} of the population's: known through the cohort"
    return "identified", f"posterior sd {ratio:.2f} of the prior's"


def population_spread(post, athlete) -> np.ndarray:
    """The fitted population's sd [param] of each of the ``athlete`` ParamSpecs on its
    sampling scale, from a posterior dataset: sqrt(E[scale²] + Var[loc]) (NaN where the
    posterior lacks the hyperparameters)."""
    out = []
    for p in athlete:
        loc, scale = post.get(f"{p.name}_loc"), post.get(f"{p.name}_scale")
        if loc is None or scale is None:
            out.append(np.nan)
            continue
        out.append(float(np.sqrt(np.mean(scale.values**2) + np.var(loc.values))))
    return np.array(out)


def _budget_shift(post, data: CohortData, spec: ModelSpec, athlete, draws, prior_sd):
    """[athlete, param] arrays: the max over features of |Δu| / sd for a budget-sized bias
    (see :func:`identifiability`); the signal, the max over features of the change one prior
    sd of the parameter makes in the athlete's mean feature, in units of that mean's
    uncertainty (stroke noise over n strokes and the modelled per-athlete offset); and the
    index of that feature."""
    level = np.asarray(data.feature_level)
    full = error_budget(spec.preset)
    budget = np.array([np.hypot(*full.get(f, (0.0, 0.0))) for f in data.features])
    modelled = np.zeros(len(data.features))
    if spec.discrepancy is not None:
        modelled = np.hypot(spec.discrepancy.athlete, spec.discrepancy.cohort)
    bias = np.sqrt(np.maximum(budget**2 - modelled**2, 0.0)) * level  # [feature]
    if "noise" in post:
        sigma = post["noise"].values.reshape(-1, len(data.features)).mean(0) * data.feature_scale
    else:
        sigma = np.asarray(data.feature_scale)
    offset = np.zeros(len(data.features))
    if spec.discrepancy is not None:
        rho = np.ones(len(data.features))
        if "discrepancy_scale" in post:
            rho = post["discrepancy_scale"].values.reshape(-1, len(data.features)).mean(0)
        offset = level * np.asarray(spec.discrepancy.athlete) * rho
    fixed = {p.name: p.value for p in spec.parameters if p.level == "fixed"}
    pooled = {
        p.name: float(np.mean(post[p.name].values))
        for p in spec.parameters
        if p.level == "pooled" and p.name in post
    }
    mean_u = draws.mean(axis=0)  # [athlete, param]
    basis = _basis_for(data, spec)
    jac = _jacobians(mean_u, data, spec, tuple(athlete), fixed | pooled, basis)  # [pair, f, p]
    out = np.zeros(mean_u.shape)
    signal = np.zeros(mean_u.shape)
    strongest = np.zeros(mean_u.shape, dtype=int)
    for a in range(data.n_athletes):
        strokes = data.stroke_athlete == a
        pairs = np.flatnonzero(data.pair_athlete == a)
        if not strokes.any() or pairs.size == 0:
            continue
        weight = np.array([np.count_nonzero(data.stroke_pair == k) for k in pairs], float)
        J = np.tensordot(weight / weight.sum(), jac[pairs], axes=1)  # [feature, param]
        n = data.mask[strokes].sum(axis=0)
        prec = np.where(n > 0, 1.0 / (sigma**2 / np.maximum(n, 1) + offset**2), 0.0)
        cov = np.atleast_2d(np.cov(draws[:, a, :], rowvar=False))
        du = cov @ (J.T * (prec * bias))  # [param, feature]: one feature biased at a time
        out[a] = np.max(np.abs(du), axis=1) / np.sqrt(np.diag(cov))
        moved = np.abs(J) * prior_sd * np.sqrt(prec)[:, None]  # [feature, param]
        signal[a], strongest[a] = moved.max(axis=0), moved.argmax(axis=0)
    return out, signal, strongest


def _jacobians(mean_u, data, spec, athlete, fixed, basis) -> np.ndarray:
    """∂ features / ∂ u at each pair's athlete's posterior mean [pair, feature, param]."""
    u_pair = jnp.asarray(mean_u[data.pair_athlete])
    rates = jnp.asarray(data.pair_rate)
    return np.asarray(feature_jacobians(u_pair, rates, basis, spec, athlete, fixed)[1])


@partial(jax.jit, static_argnums=(3, 4))
def feature_jacobians(u, rates, basis, spec: ModelSpec, athlete: tuple, fixed: dict):
    """The simulator's features and their Jacobian at points of the per-athlete parameters.

    ``u`` [point, param]: values of the ``athlete`` ParamSpecs on their sampling scale (log α,
    not α); ``rates`` [point]: stroke rates [strokes/min]; ``basis``: each point's kinematics
    basis or None (kinematics solved from the parameters); ``fixed``: natural-scale values of
    the other parameters. Returns ``(mu [point, feature], J [point, feature, param])`` with
    J = ∂ mu / ∂ u.
    """

    def features(u, rate, b):
        values = {p.name: _inverse(p.transform, u[i]) for i, p in enumerate(athlete)}
        f = predict_features(values | fixed, rate, spec, b)
        return f, f

    jac = jax.jacfwd(features, has_aux=True)
    if basis is None:
        J, mu = jax.vmap(lambda u, r: jac(u, r, None))(u, rates)
    else:
        J, mu = jax.vmap(jac)(u, rates, basis)
    return mu, J


def not_measured(tree) -> list[str]:
    """One ``NOT MEASURED`` line per parameter that some athletes' verdicts flag (``prior``,
    ``fragile``) in a posterior file's ``identifiability`` group: how many athletes, and the
    reason of the athlete whose reason is most typical (the median signal). Empty when the
    file has no verdicts."""
    if "identifiability" not in tree.children:
        return []
    v = tree["identifiability"].to_dataset().to_dataframe().reset_index()
    lines = []
    for name, g in v.groupby("parameter", sort=False):
        flagged = g[g["verdict"].isin(NOT_MEASURED)]
        if flagged.empty:
            continue
        typical = flagged.sort_values("signal").iloc[len(flagged) // 2]
        lines.append(
            f"NOT MEASURED {name}: {'/'.join(sorted(set(flagged['verdict'])))} for "
            f"{len(flagged)}/{len(g)} athletes, e.g. {typical['athlete']}: {typical['reason']}"
        )
    return lines
