"""The linearised model of one athlete's mean features: what identifiability and protocol
studies compute with.

Under the fitted model an athlete's strokes at one rate have the simulator's features μ(u)
plus one offset per athlete and feature (the error budget's δ_f ~ N(0, s_f²), shared by all
the athlete's strokes) plus stroke noise ε ~ N(0, σ_f²). The per-rate means ȳ_r of n_r strokes
are then sufficient, and jointly normal with covariance C_f = diag(σ_f² / n_r) + s_f² 1 1ᵀ:
more strokes shrink the first term, never the second. The Fisher information about the
athlete's parameters u (on their sampling scale: log α, not α) is Σ_f J_fᵀ C_f⁻¹ J_f with
J_f = ∂μ_f/∂u at each rate, and with the prior's precision P = diag(1 / prior_sd²) the
Laplace posterior covariance is (F + P)⁻¹.

σ_f is measured in the design table (the robust spread of each stroke about its athlete's and
rate bin's median), s_f = L_f a_f with L_f the feature's typical value and a_f the model's
per-athlete discrepancy (the measured error budget). The cohort-wide offsets and the
population's own learning are left out: the predictions are those of one athlete's strokes
against the prior, as the fit's verdicts compare them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import jax.numpy as jnp
import numpy as np
import pandas as pd

from .._errors import InputError
from ..infer import (
    Discrepancy,
    ModelSpec,
    cohort_data,
    error_budget,
    feature_jacobians,
    population_spread,
    to_natural,
)

__all__ = [
    "SENSOR_SETS",
    "LocalModel",
    "local_model",
    "fisher",
    "posterior_cov",
    "sensor_sets",
    "design_information",
]

_HULL_IMU = (
    "recovery_pitch_rate_rms",
    "recovery_pitch_rms",
    "check_area",
    "recovery_speed_loss",
    "drive_fraction",
)
#: Sensor sets by the features they give (the shipped configs' feature lists; a test checks
#: each config observes one of them): a hull IMU, with GPS speed, with GPS and oarlock power,
#: and a phone or logger (accelerometer and GPS, no gyro: no pitch features).
SENSOR_SETS: dict[str, tuple[str, ...]] = {
    "hull_imu": _HULL_IMU,
    "hull_imu_gps": (*_HULL_IMU, "gps_speed"),
    "hull_imu_gps_power": (*_HULL_IMU, "gps_speed", "stroke_power"),
    "phone_gps": ("check_area", "recovery_speed_loss", "drive_fraction", "gps_speed"),
}
#: Points evaluated per simulator call (one compiled shape for every study).
_CHUNK = 128


def sensor_sets(spec: ModelSpec, table: pd.DataFrame, names: str | None) -> dict:
    """Sensor set name -> features: ``names`` (comma-separated; ``config`` is the model's own
    features), or by default the config's and every set whose columns the table has values
    of. A named set the table cannot serve is an error naming the missing column."""
    have = {c for c in table.columns if pd.to_numeric(table[c], errors="coerce").notna().any()}
    chosen = {"config": tuple(spec.features)}

    def check(name, feats):
        missing = [f for f in feats if f not in have]
        if missing:
            raise InputError(
                f"sensor set {name} needs {', '.join(missing)}, which the design table lacks",
                column=missing[0],
                fix="give a table with those columns, or leave that set out of --sensors",
            )

    if names is None:
        check("config", chosen["config"])
        for name, feats in SENSOR_SETS.items():
            if set(feats) <= have and feats != chosen["config"]:
                chosen[name] = feats
        return chosen
    out = {}
    for name in (n.strip() for n in names.split(",")):
        if name != "config" and name not in SENSOR_SETS:
            raise InputError(
                f"unknown sensor set {name!r}",
                fix=f"use config or {', '.join(SENSOR_SETS)}",
            )
        feats = chosen["config"] if name == "config" else SENSOR_SETS[name]
        check(name, feats)
        out[name] = feats
    return out


@dataclass(frozen=True)
class LocalModel:
    """One athlete's linearised features for a config and a design table (module docstring).

    ``spec`` observes ``features`` (every feature of the sensor sets studied, for one compiled
    simulator); ``athlete``: the per-athlete ParamSpecs, ``prior_sd`` [param] their prior sds
    on the sampling scale; ``fixed``: natural-scale values of the others (pooled ones at their
    prior median); ``sigma`` [feature] the stroke noise sd, ``offset`` [feature] the
    per-athlete offset sd s_f, ``level`` [feature] the typical values; ``budget_bias``
    [feature]: a bias of the error budget's per-athlete size, ``unmodelled`` [feature]: the
    part of the budget the config's discrepancy does not allow for (what the fit's
    ``fragile`` verdict tests); ``prior_loc`` [param]: the prior's (or the fitted
    population's) location on the sampling scale.
    """

    spec: ModelSpec
    athlete: tuple
    prior_sd: np.ndarray
    fixed: dict
    sigma: np.ndarray
    offset: np.ndarray
    level: np.ndarray
    budget_bias: np.ndarray
    unmodelled: np.ndarray
    prior_loc: np.ndarray

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.athlete]

    @property
    def features(self) -> tuple[str, ...]:
        return self.spec.features

    def prior_mean(self) -> np.ndarray:
        return self.prior_loc

    def prior_points(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws [point, param] of one athlete's parameters from the prior's marginal
        on the sampling scale (each N(prior_loc, prior_sd), independent)."""
        return self.prior_mean() + self.prior_sd * rng.standard_normal((n, len(self.athlete)))

    def at(self, u: np.ndarray, rates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Features ``mu`` [point, feature] and ``J`` [point, feature, param] at the points
        ``u`` [point, param] and ``rates`` [point] [strokes/min], in fixed-size chunks."""
        u, rates = np.atleast_2d(u), np.broadcast_to(rates, (len(u),))
        mus, jacs = [], []
        for i in range(0, len(u), _CHUNK):
            uu, rr = u[i : i + _CHUNK], rates[i : i + _CHUNK]
            pad = _CHUNK - len(uu)
            uu = np.concatenate([uu, np.repeat(uu[-1:], pad, 0)])
            rr = np.concatenate([rr, np.repeat(rr[-1:], pad)])
            mu, J = feature_jacobians(
                jnp.asarray(uu), jnp.asarray(rr), None, self.spec, self.athlete, self.fixed
            )
            mus.append(np.asarray(mu)[: _CHUNK - pad])
            jacs.append(np.asarray(J)[: _CHUNK - pad])
        return np.concatenate(mus), np.concatenate(jacs)

    def select(self, features) -> np.ndarray:
        """Indices of ``features`` in :attr:`features`."""
        return np.array([self.features.index(f) for f in features])


def local_model(spec: ModelSpec, table: pd.DataFrame, features, tree=None) -> LocalModel:
    """The :class:`LocalModel` of ``spec`` observing ``features``, its noise measured in the
    design ``table`` (which must have each feature's column).

    With ``tree``, a posterior of ``spec`` fitted to ``table``, what the fit learned replaces
    the budget and the prior where it can: each observed feature's stroke noise (τ_f s_f) and
    offset sd (ρ_f s_f, posterior means), and the fitted population's spread as each
    athlete's prior sd; features the fit did not observe keep the table's noise and the
    budget's offsets.
    """
    features = tuple(dict.fromkeys(features))
    own = dict(zip(spec.features, _athlete_budget(spec), strict=True))
    modelled = spec.discrepancy is not None
    full = error_budget(spec.preset)
    frac = np.array([own.get(f, full.get(f, (0.0, 0.0))[0] if modelled else 0.0) for f in features])
    sigma, level = stroke_noise(table, features, spec.rate_bin_spm)
    budget = np.array([full.get(f, (0.0, 0.0)) for f in features])
    cohort = np.array(
        [
            _cohort_budget(spec).get(f, budget[i, 1] if modelled else 0.0)
            for i, f in enumerate(features)
        ]
    )
    unmodelled = np.sqrt(np.maximum(np.hypot(*budget.T) ** 2 - frac**2 - cohort**2, 0.0))
    discrepancy = Discrepancy(tuple(frac), tuple(cohort)) if modelled else None
    wide = replace(spec, features=features, discrepancy=discrepancy)
    athlete = tuple(p for p in spec.parameters if p.level == "athlete")
    fixed = {p.name: p.value for p in spec.parameters if p.level == "fixed"}
    fixed |= {
        p.name: float(to_natural(p.transform, p.loc.loc))
        for p in spec.parameters
        if p.level == "pooled"
    }
    prior_sd = np.array([p.prior_sd for p in athlete])
    prior_loc = np.array([p.loc.loc for p in athlete])
    offset = frac * level
    if tree is not None:
        sigma, offset, prior_sd, prior_loc = _learned(
            tree, spec, table, features, sigma, offset, prior_sd, prior_loc
        )
    return LocalModel(
        spec=wide,
        athlete=athlete,
        prior_sd=prior_sd,
        fixed=fixed,
        sigma=sigma,
        offset=offset,
        level=level,
        budget_bias=budget[:, 0] * level,
        unmodelled=unmodelled * level,
        prior_loc=prior_loc,
    )


def _learned(tree, spec: ModelSpec, table, features, sigma, offset, prior_sd, prior_loc):
    """Noise, offsets and prior sds of :func:`local_model` from a fit (its docstring)."""
    post = tree["posterior"].to_dataset()
    data = cohort_data(table, spec, "design table")
    fitted = [str(a) for a in post["athlete"].values]
    if sorted(fitted) != sorted(data.athlete_ids):
        raise InputError(
            f"the design table's athletes are not the posterior's ({len(fitted)} athletes)",
            fix="give the features table the posterior was fitted to",
        )
    sigma, offset = sigma.copy(), offset.copy()
    n = len(spec.features)
    tau = post["noise"].values.reshape(-1, n).mean(0) if "noise" in post else None
    rho = (
        post["discrepancy_scale"].values.reshape(-1, n).mean(0)
        if "discrepancy_scale" in post
        else np.ones(n)
    )
    for j, f in enumerate(spec.features):
        if f not in features:  # a sensor set studied without this observed feature
            continue
        i = features.index(f)
        if tau is not None:
            sigma[i] = tau[j] * data.feature_scale[j]
        if spec.discrepancy is not None:
            offset[i] = rho[j] * spec.discrepancy.athlete[j] * data.feature_level[j]
    athlete = [p for p in spec.parameters if p.level == "athlete"]
    pop = population_spread(post, athlete)
    loc = np.array(
        [
            float(post[f"{p.name}_loc"].mean()) if f"{p.name}_loc" in post else np.nan
            for p in athlete
        ]
    )
    return (
        sigma,
        offset,
        np.where(np.isfinite(pop), pop, prior_sd),
        np.where(np.isfinite(loc), loc, prior_loc),
    )


def _athlete_budget(spec: ModelSpec) -> tuple:
    if spec.discrepancy is None:
        return (0.0,) * len(spec.features)
    return spec.discrepancy.athlete


def _cohort_budget(spec: ModelSpec) -> dict:
    if spec.discrepancy is None:
        return {}
    return dict(zip(spec.features, spec.discrepancy.cohort, strict=True))


def stroke_noise(table: pd.DataFrame, features, rate_bin_spm: float):
    """Each feature's stroke-to-stroke noise sd σ_f (1.4826 × the median absolute deviation
    of every stroke from its athlete's and rate bin's median, pooled over the table) and its
    typical value L_f (|median|), from a features table [feature units]."""
    rate = pd.to_numeric(table["stroke_rate_spm"], errors="coerce")
    group = [table["athlete_id"].astype(str), np.round(rate / rate_bin_spm)]
    sigma, level = [], []
    for f in features:
        x = pd.to_numeric(table[f], errors="coerce")
        resid = (x - x.groupby(group).transform("median")).abs().dropna()
        sigma.append(1.4826 * float(resid.median()) if len(resid) else np.nan)
        level.append(abs(float(x.median())))
    sigma, level = np.array(sigma), np.array(level)
    bad = [f for f, s in zip(features, sigma, strict=True) if not (np.isfinite(s) and s > 0)]
    if bad:
        raise InputError(
            f"the design table has no stroke-to-stroke spread of {bad[0]} (too few strokes "
            "per athlete and rate bin)",
            column=bad[0],
            fix="give a table with several strokes per athlete",
        )
    return sigma, level


def fisher(J, counts, sigma, offset, sessions: int = 1) -> np.ndarray:
    """Fisher information [..., param, param] about u from ``sessions`` sessions, each with
    ``counts`` [rate] strokes at each rate, given J [..., rate, feature, param], the stroke
    noise ``sigma`` [feature] and the per-athlete offset sd ``offset`` [feature] (one offset
    per session: C_f = diag(σ_f² / n_r) + s_f² 1 1ᵀ, inverted by Sherman–Morrison)."""
    counts = np.asarray(counts, float)
    d_inv = counts[:, None] / sigma[None, :] ** 2  # [rate, feature]: 1 / (σ² / n)
    s2 = offset**2
    k = s2 / (1.0 + s2 * d_inv.sum(axis=0))  # [feature]
    # C⁻¹ = D⁻¹ − k (D⁻¹ 1)(D⁻¹ 1)ᵀ per feature
    a = np.einsum("...rfp,rf->...fp", J, d_inv)  # (D⁻¹ 1)ᵀ J  [..., f, p]
    info = np.einsum("...rfp,rf,...rfq->...pq", J, d_inv, J)
    info = info - np.einsum("...fp,f,...fq->...pq", a, k, a)
    return sessions * info


def feature_fisher(J, counts, sigma, offset) -> np.ndarray:
    """Each feature's own diagonal Fisher information [..., feature, param] (see
    :func:`fisher`): how much each feature alone says about each parameter."""
    counts = np.asarray(counts, float)
    d_inv = counts[:, None] / sigma[None, :] ** 2
    s2 = offset**2
    k = s2 / (1.0 + s2 * d_inv.sum(axis=0))
    a = np.einsum("...rfp,rf->...fp", J, d_inv)
    return np.einsum("...rfp,rf,...rfp->...fp", J, d_inv, J) - k[:, None] * a**2


def posterior_cov(info, prior_sd) -> np.ndarray:
    """The Laplace posterior covariance (F + diag(1 / prior_sd²))⁻¹ [..., param, param]."""
    return np.linalg.inv(info + np.diag(1.0 / np.asarray(prior_sd) ** 2))


def design_information(model: LocalModel, u, rates, counts, features=None) -> np.ndarray:
    """Fisher information [point, param, param] at the points ``u`` [point, param], each
    with its own design: ``rates`` and ``counts`` [point, bin] (bins with count 0 carry
    nothing), from ``features`` (default: all the model's)."""
    idx = model.select(features or model.features)
    rates, counts = np.atleast_2d(rates), np.atleast_2d(counts)
    n, bins = rates.shape
    _, J = model.at(np.repeat(np.atleast_2d(u), bins, 0), rates.ravel())
    J = J.reshape(n, bins, *J.shape[1:])[:, :, idx]
    sigma, offset = model.sigma[idx], model.offset[idx]
    return np.stack([fisher(j, c, sigma, offset) for j, c in zip(J, counts, strict=True)])
