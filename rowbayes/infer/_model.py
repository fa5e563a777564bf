"""The hierarchical model: per-athlete simulator parameters -> per-stroke features.

One model signature, ``rowing_model(data, spec, obs=None)``: with ``obs=None`` it draws
observations (prior predictive, design studies); with ``obs`` it conditions on them. Model code
never reads files.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
import pandas as pd
from numpyro.distributions.transforms import AffineTransform, SoftplusTransform

from .._errors import InputError
from ..features import channel_features, simulated_channels
from ..sim import KinematicsBasis, kinematics_basis, replace, steady_state
from ._config import PARAMETERS, ModelSpec

__all__ = [
    "DRIVE_FRACTION_CENTRES",
    "CohortData",
    "cohort_data",
    "outlier_cells",
    "rowing_model",
    "observation_model",
    "predict_features",
    "features_at",
    "to_natural",
    "to_sampling",
    "params_at",
    "param_values",
    "population_sd",
    "PriorDraws",
    "prior_draws",
]


@dataclass(frozen=True)
class CohortData:
    """Per-stroke observations of a cohort, arranged for the model.

    Strokes of one athlete are grouped into stroke-rate bins (``rate_bin_spm`` wide); the
    simulator runs once per (athlete, bin) *pair*, at the bin's mean rate.

    Attributes
    ----------
    athlete_ids : athlete names (the ``athlete`` coordinate).
    features : observed feature names (the ``feature`` coordinate).
    obs : float array [stroke, feature]; NaN where not measured.
    mask : bool array [stroke, feature]; True where observed.
    stroke_athlete, stroke_pair : int arrays [stroke].
    pair_athlete : int array [pair]; pair_rate : float array [pair] [strokes/min].
    feature_scale : float array [feature]: a robust spread of each feature (median absolute
        deviation × 1.4826 over all strokes), the unit of the noise prior.
    feature_level : float array [feature]: each feature's typical size (|median| over all
        strokes), the unit of the discrepancy's budget.
    pair_drive_fraction : float array [pair] or None: each pair's mean measured drive fraction
        [-] (None without a ``drive_fraction`` column): where a model that infers the drive
        fraction centres each pair's kinematics basis.
    kinematics : (key, KinematicsBasis [pair, ...]) or None: each pair's forcing and pitch,
        solved once by :func:`cohort_data` for the spec it was given (``key``). The model uses
        it when its spec has the same key and infers only drag and thrust parameters; else it
        solves the kinematics inside the likelihood (the same strokes, slower).
    outliers : how many cells :func:`cohort_data` masked as outliers (``OUTLIER_SDS``).
    """

    athlete_ids: tuple[str, ...]
    features: tuple[str, ...]
    obs: np.ndarray
    mask: np.ndarray
    stroke_athlete: np.ndarray
    stroke_pair: np.ndarray
    pair_athlete: np.ndarray
    pair_rate: np.ndarray
    feature_scale: np.ndarray
    feature_level: np.ndarray
    pair_drive_fraction: np.ndarray | None = None
    kinematics: tuple | None = None
    outliers: int = 0

    @property
    def n_athletes(self) -> int:
        return len(self.athlete_ids)

    @property
    def n_strokes(self) -> int:
        return int(self.obs.shape[0])

    def obs_filled(self) -> jnp.ndarray:
        """Observations with masked cells set to 0 (their likelihood is masked out)."""
        return jnp.asarray(np.where(self.mask, self.obs, 0.0))


def cohort_data(table: pd.DataFrame, spec: ModelSpec, source: str = "features table") -> CohortData:
    """Arrange a features table (one row per stroke, from ``rowbayes analyze``) for ``spec``."""
    need = ["athlete_id", "stroke_rate_spm"]
    for col in need:
        if col not in table.columns:
            raise InputError(
                "missing column",
                path=source,
                column=col,
                fix="use a table written by `rowbayes analyze`",
            )
    missing = [f for f in spec.features if f not in table.columns]
    if missing:
        raise InputError(
            f"model {spec.name!r} observes {', '.join(missing)}, not in the table",
            path=source,
            fix="choose a model whose features the sensors provide",
        )
    rate = pd.to_numeric(table["stroke_rate_spm"], errors="coerce").to_numpy(float)
    obs = table[list(spec.features)].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    keep = np.isfinite(rate) & np.isfinite(obs).any(axis=1)
    if not keep.any():
        raise InputError("no stroke has a stroke rate and an observed feature", path=source)
    table, rate, obs = table[keep], rate[keep], obs[keep]
    ids, stroke_athlete = np.unique(table["athlete_id"].astype(str).to_numpy(), return_inverse=True)
    bins = np.round(rate / spec.rate_bin_spm).astype(int)
    pairs, stroke_pair = np.unique(np.stack([stroke_athlete, bins], 1), axis=0, return_inverse=True)
    stroke_pair = stroke_pair.ravel()
    pair_rate = np.array([rate[stroke_pair == k].mean() for k in range(len(pairs))])
    outlier = outlier_cells(obs, stroke_athlete, stroke_pair, pairs[:, 0])
    obs = np.where(outlier, np.nan, obs)
    pair_drive = _pair_drive_fraction(table, stroke_pair, len(pairs))
    mask = np.isfinite(obs)
    empty = [f for f, m in zip(spec.features, mask.T, strict=True) if not m.any()]
    if empty:
        raise InputError(
            f"model {spec.name!r} observes {', '.join(empty)}, but no stroke has a value",
            path=source,
            fix="choose a model whose features the sensors provide",
        )
    med = np.nanmedian(obs, axis=0)
    mad = 1.4826 * np.nanmedian(np.abs(obs - med), axis=0)
    scale = np.where(np.isfinite(mad) & (mad > 0), mad, np.nanstd(obs, axis=0))
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    level = np.where(np.abs(med) > 0, np.abs(med), scale)
    return CohortData(
        athlete_ids=tuple(str(i) for i in ids),
        features=tuple(spec.features),
        obs=obs,
        mask=mask,
        stroke_athlete=stroke_athlete.astype(np.int32),
        stroke_pair=stroke_pair.astype(np.int32),
        pair_athlete=pairs[:, 0].astype(np.int32),
        pair_rate=pair_rate,
        feature_scale=scale,
        feature_level=level,
        pair_drive_fraction=pair_drive,
        kinematics=_pair_kinematics(pair_rate, pair_drive, spec),
        outliers=int(outlier.sum()),
    )


#: A cell further than this many robust sds from its athlete's median is an outlier [-].
OUTLIER_SDS = 6.0
#: Strokes a rate bin needs to be its own reference for the outlier test.
_MIN_BIN = 5


def outlier_cells(obs, stroke_athlete, stroke_pair, pair_athlete) -> np.ndarray:
    """Cells [stroke, feature] that are no stroke the simulator could row: further than
    :data:`OUTLIER_SDS` robust sds (MAD × 1.4826) from the median of the athlete's strokes in
    the same rate bin (when it has at least 5), else of all the athlete's strokes (whose
    spread then includes the rate's effect, so a legitimate stroke at another rate passes).
    A truncated last stroke or a missed catch gives such cells; the normal likelihood that
    the discrepancy needs would let one of them pull an athlete's parameters anywhere."""
    out = np.zeros(obs.shape, dtype=bool)

    def test(rows):
        x = obs[rows]
        with warnings.catch_warnings():
            # a feature the pipeline lost in all of these strokes: NaN median, no cell flagged
            warnings.filterwarnings("ignore", "All-NaN slice", RuntimeWarning)
            med = np.nanmedian(x, axis=0)
            sd = 1.4826 * np.nanmedian(np.abs(x - med), axis=0)
        with np.errstate(invalid="ignore"):
            return np.abs(x - med) > OUTLIER_SDS * np.where(sd > 0, sd, np.inf)

    for a in np.unique(stroke_athlete):
        mine = stroke_athlete == a
        if mine.sum() < _MIN_BIN:
            continue
        whole = test(mine)
        out[mine] = whole
        for k in np.flatnonzero(pair_athlete == a):
            rows = stroke_pair == k
            if rows.sum() >= _MIN_BIN:
                out[rows] = test(rows)
    return out


#: Range of the drive fractions [-] about which pairs' kinematics bases are built: rowing's
#: (a shorter drive does almost no propulsive work).
DRIVE_FRACTION_CENTRES = (0.33, 0.62)


def _pair_drive_fraction(table, stroke_pair, n_pairs: int):
    """Each pair's mean measured drive fraction [pair], or None without any. A pair none of
    whose strokes has one takes the cohort's median."""
    if "drive_fraction" not in table.columns:
        return None
    df = pd.to_numeric(table["drive_fraction"], errors="coerce").to_numpy(float)
    df = np.where((df > 0.2) & (df < 0.8), df, np.nan)  # outside: a failed event, not rowing
    if not np.isfinite(df).any():
        return None
    sums = np.bincount(stroke_pair, np.nan_to_num(df), minlength=n_pairs)
    counts = np.bincount(stroke_pair, np.isfinite(df), minlength=n_pairs)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = sums / counts
    out = np.where(counts > 0, out, np.nanmedian(df))
    # The basis is exact only near its centre; a pair's mean reading far outside rowing's
    # drive fractions (a noisy or biased pipeline) must not put it where the stroke fails.
    return np.clip(out, *DRIVE_FRACTION_CENTRES)


#: Natural value from its transformed value, and back, per config transform.
_INVERSE = {"log": jnp.exp, "logit": jax.nn.sigmoid, "linear": lambda u: u}
_FORWARD = {"log": jnp.log, "logit": jax.scipy.special.logit, "linear": lambda x: x}


def _inverse(transform: str, u):
    return _INVERSE[transform](u)


def _forward(transform: str, x):
    return _FORWARD[transform](x)


def params_at(values: dict, rate, spec: ModelSpec):
    """One boat's Params for ``spec``: the preset with its overrides, the stroke rate ``rate``
    [strokes/min] and the natural-scale parameter ``values`` (name -> value; ``thrust_scale``
    multiplies the preset's F_peak). Every simulator call of the model builds its Params here."""
    base = spec.base_params()
    changes = {"stroke_rate_spm": rate}
    for name, v in values.items():
        field = PARAMETERS[name][1]
        changes[field] = base.F_peak * v if name == "thrust_scale" else v
    return replace(base, **changes)


def predict_features(values: dict, rate, spec: ModelSpec, basis: KinematicsBasis | None = None):
    """Simulator prediction of ``spec.features`` for one athlete at one stroke rate.

    Parameters
    ----------
    values : dict of parameter name -> natural-scale value (``thrust_scale`` multiplies F_peak)
    rate : stroke rate [strokes/min]
    basis : the stroke's kinematics basis at this rate (``CohortData.kinematics``), or None
        to solve the kinematics from the parameters
    """
    q = params_at(values, rate, spec)
    return features_at(q, spec, basis)


def features_at(q, spec: ModelSpec, basis: KinematicsBasis | None = None):
    """Simulator prediction of ``spec.features`` [feature] for one boat's Params ``q``: the
    features of its periodic steady stroke as an ideal hull-IMU pipeline measures them, its
    mean speed as ``gps_speed`` [m/s] and its propulsive power, the thrust's work per stroke
    over the period (eq. 6), as ``stroke_power`` [W]."""
    kin = None if basis is None else basis.at(q)
    st = steady_state(q, n_drive=spec.n_drive, n_recovery=spec.n_recovery, kinematics=kin)
    channels = simulated_channels(st, q)
    f = channel_features(*channels, st.period, st.drive_fraction, n_drive=st.n_drive)
    f["gps_speed"] = st.v_mean
    f["stroke_power"] = st.E_in[-1] / st.period
    return jnp.stack([f[name] for name in spec.features])


def to_natural(transform: str, u):
    """A parameter's natural value from its value on the config's ``transform`` scale."""
    return _inverse(transform, u)


def to_sampling(transform: str, x):
    """A parameter's value on the config's ``transform`` scale (where NUTS samples it and its
    prior is Normal) from its natural value: the inverse of :func:`to_natural`."""
    return _forward(transform, x)


#: Parameters that leave a stroke's kinematics (forcing and pitch) an exact affine function of
#: their values (see :class:`rowbayes.sim.KinematicsBasis`): drag, blend and thrust level; and
#: the drive fraction, to second order about each pair's measured one.
_KINEMATICS_FREE = frozenset({"alpha", "beta", "recovery_blend", "thrust_scale", "drive_fraction"})


def _kinematics_key(spec: ModelSpec) -> tuple | None:
    """What a pair's kinematics basis depends on in a spec, or None when the spec infers a
    parameter that changes the kinematics otherwise: no basis."""
    if any(ps.level != "fixed" and ps.name not in _KINEMATICS_FREE for ps in spec.parameters):
        return None
    fixed = tuple((ps.name, ps.value) for ps in spec.parameters if ps.level == "fixed")
    overrides = tuple((k, repr(v)) for k, v in spec.overrides)
    return (
        spec.preset,
        overrides,
        spec.n_drive,
        spec.n_recovery,
        fixed,
        _infers_drive(spec),
    )


def _infers_drive(spec: ModelSpec) -> bool:
    return any(ps.name == "drive_fraction" and ps.level != "fixed" for ps in spec.parameters)


def _pair_kinematics(pair_rate: np.ndarray, pair_drive, spec: ModelSpec) -> tuple | None:
    """(key, kinematics basis of every pair [pair, ...]), or None (see
    :func:`_kinematics_key`). Solved eagerly, once per data set: the model then never
    re-solves the pitch in its gradient."""
    key = _kinematics_key(spec)
    if key is None:
        return None
    fixed = {ps.name: ps.value for ps in spec.parameters if ps.level == "fixed"}
    q = params_at(fixed, float(pair_rate[0]), spec)
    infers = _infers_drive(spec)
    drive = jnp.full_like(jnp.asarray(pair_rate), q.drive_fraction)
    if infers and pair_drive is not None:  # expand about what each pair measured
        drive = jnp.asarray(pair_drive)
    rates = jnp.asarray(pair_rate)
    return key, _pair_basis(q, rates, drive, spec.n_drive, spec.n_recovery, infers)


def _basis_for(data: CohortData, spec: ModelSpec) -> KinematicsBasis | None:
    """The data's kinematics basis if it was solved for this spec's kinematics, else None."""
    key = _kinematics_key(spec)
    if key is None or data.kinematics is None or data.kinematics[0] != key:
        return None
    return data.kinematics[1]


@partial(jax.jit, static_argnums=(3, 4, 5))
def _pair_basis(q, rates, drive, n_drive: int, n_recovery: int, derivative: bool):
    def one(rate, d):
        p = replace(q, stroke_rate_spm=rate, drive_fraction=d)
        return kinematics_basis(
            p, n_drive=n_drive, n_recovery=n_recovery, drive_derivative=derivative
        )

    return jax.vmap(one)(rates, drive)


def param_values(spec: ModelSpec, n_athletes: int) -> dict:
    """Sample the parameters (inside a model): natural-scale values per athlete [athlete]."""
    out = {}
    for ps in spec.parameters:
        if ps.level == "fixed":
            out[ps.name] = jnp.full(n_athletes, ps.value)
        elif ps.level == "pooled":
            u = numpyro.sample(f"{ps.name}_t", dist.Normal(ps.loc.loc, ps.loc.scale))
            v = numpyro.deterministic(ps.name, _inverse(ps.transform, u))
            out[ps.name] = jnp.broadcast_to(v, (n_athletes,))
        else:
            loc = numpyro.sample(f"{ps.name}_loc", dist.Normal(ps.loc.loc, ps.loc.scale))
            scale = _population_scale(ps)
            with numpyro.plate("athlete", n_athletes):
                if ps.centered:
                    u = numpyro.sample(f"{ps.name}_u", dist.Normal(loc, scale))
                else:
                    u = loc + scale * numpyro.sample(f"{ps.name}_z", dist.Normal(0.0, 1.0))
            out[ps.name] = numpyro.deterministic(ps.name, _inverse(ps.transform, u))
    return out


def _population_scale(ps):
    """Sample the between-athlete spread σ = scale_min + HalfNormal(scale_prior) of ``ps``
    (inside a model): as log σ if its athletes are centred (the excess over ``scale_min`` as
    ``{name}_scale_excess`` where there is one), else on :func:`_spread`'s coordinate."""
    if ps.centered and ps.scale_min > 0:
        excess = numpyro.sample(f"{ps.name}_scale_excess", dist.HalfNormal(ps.scale_prior))
        return numpyro.deterministic(f"{ps.name}_scale", ps.scale_min + excess)
    if ps.centered:
        return numpyro.sample(f"{ps.name}_scale", dist.HalfNormal(ps.scale_prior))
    return _spread(f"{ps.name}_scale", ps.scale_prior)


def _spread(name: str, prior_sd: float):
    """Sample the spread σ ~ HalfNormal(prior_sd) of non-centred effects (loc + σ z) as
    ``{name}_w`` with σ = σ₀ softplus(w), σ₀ = prior_sd / 10, and record σ as ``name``.

    On log σ (NumPyro's default for a positive site) the likelihood's curvature grows as σ²,
    since σ moves every effect at once: between posterior draws of α's spread on the seed
    cohort it ranged from ≈ 0 to 47 (in units of the inverse posterior variance), and NUTS's
    step had to suit the steepest draw. w is like log σ below σ₀ and linear above it, where
    the curvature along w stays nearly constant. The same prior, exactly (its density
    carries the transform's Jacobian); only the coordinate NUTS moves in changes.
    """
    s0 = 0.1 * prior_sd
    to_w = [AffineTransform(0.0, 1.0 / s0), SoftplusTransform().inv]
    w = numpyro.sample(f"{name}_w", dist.TransformedDistribution(dist.HalfNormal(prior_sd), to_w))
    return numpyro.deterministic(name, s0 * jax.nn.softplus(w))


def population_sd(tree, spec: ModelSpec, seed: int = 0) -> dict[str, float]:
    """Posterior predictive sd of a new athlete's value of each per-athlete parameter: one
    draw of the transformed value loc + scale · ε (ε ~ N(0, 1)) per posterior draw of the
    hyperparameters, on the natural scale. An athlete whose posterior is about this wide is
    known only through the population, not through their own strokes."""
    post = tree["posterior"].to_dataset()
    rng = np.random.default_rng(seed + 2)
    out = {}
    for ps in spec.parameters:
        loc, scale = f"{ps.name}_loc", f"{ps.name}_scale"
        if ps.level != "athlete" or loc not in post or scale not in post:
            continue
        u = post[loc].values + post[scale].values * rng.standard_normal(post[loc].shape)
        out[ps.name] = float(np.std(np.asarray(_inverse(ps.transform, u))))
    return out


def rowing_model(data: CohortData, spec: ModelSpec, obs=None):
    """Hierarchical model of per-stroke features given per-athlete simulator parameters.

    Each stroke's observed features ~ Student-t(ν, μ, σ_f) (or Normal) around the simulator's
    steady-state prediction μ at its athlete's parameters and rate bin; σ_f = s_f τ_f with
    s_f the feature's robust spread in the data and τ_f ~ HalfNormal(noise_prior) (see
    :func:`observation_model`). Masked cells (features a sensor set does not provide)
    contribute nothing.

    With ``[likelihood.discrepancy]`` in the config (Normal family), μ gains the offsets of a
    measured error budget (:class:`~rowbayes.infer.Discrepancy`): per athlete δ_af ~ N(0, s_f²)
    and shared c_f = L_f b_f z_f, z_f ~ N(0, 1), with s_f = L_f a_f ρ_f, L_f the feature's
    typical value, a_f, b_f the budget's fractions and ρ_f ~ LogNormal(0, 0.5). What the
    simulator cannot say about a session (where the sensor sits, the day's drag, the athlete's
    force curve) then widens the parameters it would otherwise bias. When conditioning, c and
    δ are integrated out exactly (:func:`_offset_marginal`): sampled, each δ_af would be pinned
    by the athlete's strokes to a thin ridge along the parameters it trades with, and c would
    trade with every population location; NUTS would crawl along both. The recorded
    ``mu_pair`` then includes E[c + δ] given the parameters. Generating (``obs=None``), both
    are drawn (``discrepancy_cohort_z``, ``discrepancy_z``).
    """
    values = param_values(spec, data.n_athletes)
    pair_values = {k: v[data.pair_athlete] for k, v in values.items()}
    basis = _basis_for(data, spec)
    mu_pair = _pair_features(pair_values, jnp.asarray(data.pair_rate), basis, spec)
    tau = _noise(data, spec)
    # Materialise the pair predictions: without the barrier XLA fuses the features' last
    # operations into the per-stroke likelihood and recomputes them for every stroke.
    mu_pair = jax.lax.optimization_barrier(mu_pair)
    if spec.discrepancy is not None and obs is not None:
        log_p, delta = _offset_marginal(data, spec, mu_pair, tau, obs)
        numpyro.factor("obs_marginal", log_p)
        numpyro.deterministic("mu_pair", mu_pair + delta[data.pair_athlete])
        return
    if spec.discrepancy is not None:  # generative: draw the cohort's and each athlete's offsets
        offsets = _cohort_offset(data, spec)[None, :] + _athlete_offset(data, spec)
        mu_pair = mu_pair + offsets[data.pair_athlete]
    numpyro.deterministic("mu_pair", mu_pair)
    lik = observation_model(data, spec, mu_pair, tau)
    with (
        numpyro.plate("stroke", data.n_strokes, dim=-2),
        numpyro.plate("feat", len(data.features), dim=-1),
        numpyro.handlers.mask(mask=jnp.asarray(data.mask)),
    ):
        numpyro.sample("obs", lik, obs=obs)


#: sd of log ρ_f, the factor on the budget's per-athlete offset sd (ρ_f ~ LogNormal(0, ·)).
OFFSET_SCALE_SD = 0.5


def _offset_sd(data: CohortData, spec: ModelSpec):
    """Sample s_f = L_f a_f ρ_f [feature], the sd of one athlete's offset of each feature
    (inside a model). ρ_f ~ LogNormal(0, 0.5): the budget sets the size, the cohort may say it
    is a few times smaller or larger. Fixed at ρ = 1, a cohort whose sessions differ less than
    the budget allows would have its athletes' real differences explained away as offsets."""
    with numpyro.plate("feature", len(data.features)):
        rho = numpyro.sample("discrepancy_scale", dist.LogNormal(0.0, OFFSET_SCALE_SD))
    return jnp.asarray(data.feature_level) * jnp.asarray(spec.discrepancy.athlete) * rho


def _offset_marginal(data: CohortData, spec: ModelSpec, mu_pair, tau, obs):
    """log p(obs | μ, σ) with the cohort's offsets c_f ~ N(0, B_f²) and each athlete's
    δ_af ~ N(0, s_f²) integrated out, and E[c + δ | obs, μ, σ] [athlete, feature].

    Given c, an athlete's n strokes of feature f, residuals r_i = y_i − μ_i − c, are jointly
    normal with covariance σ² I + s² 1 1ᵀ: log p_a = −½ [(Σr² − k (Σr)²) / σ² + (n − 1) log σ²
    + log(σ² + n s²) + n log 2π] with k = s² / (σ² + n s²), and E[δ | c] = k Σr. In c this is
    log p_a(0) + c g_a − ½ c² h_a with g_a = Σr / (σ² + n s²), h_a = n / (σ² + n s²), so with
    G = Σ_a g_a, H = Σ_a h_a: log p = Σ_a log p_a(0) + ½ G² B² / (1 + B² H)
    − ½ log(1 + B² H), and E[c] = B² G / (1 + B² H). Sampled, c would trade with every
    population location (a shift of all athletes' features either way) and mix slowly.
    """
    sigma2 = _noise_sd(data, tau)[None, :] ** 2
    s2 = _offset_sd(data, spec)[None, :] ** 2  # samples the offsets' scale factors
    mask = jnp.asarray(data.mask)
    r = jnp.where(mask, jnp.asarray(obs) - mu_pair[jnp.asarray(data.stroke_pair)], 0.0)
    seg = partial(
        jax.ops.segment_sum,
        segment_ids=jnp.asarray(data.stroke_athlete),
        num_segments=data.n_athletes,
    )
    s1, sq, n = seg(r), seg(r**2), seg(mask.astype(r.dtype))
    denom = sigma2 + n * s2
    k = s2 / denom
    log_p = -0.5 * (
        (sq - k * s1**2) / sigma2
        + (n - 1.0) * jnp.log(sigma2)
        + jnp.log(denom)
        + n * jnp.log(2.0 * jnp.pi)
    )
    # an (athlete, feature) with no observed stroke contributes nothing
    log_p = jnp.sum(jnp.where(n > 0, log_p, 0.0))
    b2 = (jnp.asarray(data.feature_level) * jnp.asarray(spec.discrepancy.cohort)) ** 2
    g, h = jnp.sum(s1 / denom, axis=0), jnp.sum(n / denom, axis=0)  # [feature]
    log_p = log_p + jnp.sum(0.5 * g * g * b2 / (1.0 + b2 * h) - 0.5 * jnp.log1p(b2 * h))
    c = b2 * g / (1.0 + b2 * h)
    return log_p, c[None, :] + k * (s1 - n * c[None, :])


@partial(jax.jit, static_argnums=3)
def _pair_features(pair_values, rates, basis, spec):
    """Every (athlete, rate bin) pair's predicted features [pair, feature]. Jitted so that the
    traces of one fit (the gradient's, every draw's sites) share one trace of the simulator."""
    return jax.vmap(lambda vals, r, b: predict_features(vals, r, spec, b))(
        pair_values, rates, basis
    )


def _noise(data: CohortData, spec: ModelSpec):
    """Sample the noise factors τ_f [feature] (inside a model)."""
    with numpyro.plate("feature", len(data.features)):
        return numpyro.sample("noise", dist.HalfNormal(spec.noise_prior))


def _noise_sd(data: CohortData, tau):
    """σ_f = τ_f s_f [..., feature], each feature's per-stroke noise sd (leading axes of
    ``tau`` broadcast)."""
    tau = jnp.asarray(tau)
    return tau * jnp.asarray(data.feature_scale).reshape((1,) * (tau.ndim - 1) + (-1,))


def _cohort_offset(data: CohortData, spec: ModelSpec):
    """Sample the cohort-wide offsets c_f = L_f b_f z_f [feature] (inside a model)."""
    c = jnp.asarray(data.feature_level) * jnp.asarray(spec.discrepancy.cohort)
    with numpyro.plate("feature", len(data.features)):
        z = numpyro.sample("discrepancy_cohort_z", dist.Normal(0.0, 1.0))
    return z * c


def _athlete_offset(data: CohortData, spec: ModelSpec):
    """Sample each athlete's offsets δ_af = s_f z_af [athlete, feature] (inside a model; the
    fit integrates them out instead, see :func:`_offset_marginal`)."""
    sd = _offset_sd(data, spec)
    with (
        numpyro.plate("athlete_offset", data.n_athletes, dim=-2),  # "athlete" is dim -1
        numpyro.plate("feature", len(data.features), dim=-1),
    ):
        z = numpyro.sample("discrepancy_z", dist.Normal(0.0, 1.0))
    return z * sd[None, :]


@dataclass(frozen=True)
class PriorDraws:
    """Draws from the model's prior of its latent sites and natural-scale parameters.

    ``values``: site name -> array [draw, ...]; ``transforms``: latent site name -> the
    bijection from the site's support to the unconstrained space NUTS samples in.
    """

    values: dict
    transforms: dict

    def initial_params(self, chains: int, per_chain: int = 15) -> dict:
        """A starting point per chain in the unconstrained space [chain, ...]: each latent
        site's median over ``per_chain`` prior draws, a different block of draws for each chain
        (NumPyro's ``init_to_median(per_chain)``, without running the simulator). Blocks wrap
        around when ``chains × per_chain`` exceeds the draws."""
        n = len(next(iter(self.values.values())))
        out = {}
        for name, transform in self.transforms.items():
            x = np.asarray(self.values[name])
            blocks = [x[(np.arange(per_chain) + per_chain * c) % n] for c in range(chains)]
            med = np.stack([np.median(b, axis=0) for b in blocks])
            out[name] = np.asarray(transform(jnp.asarray(med)))
        return out


def _latent_prior(data: CohortData, spec: ModelSpec) -> None:
    """The fitted model's sample statements without the simulator or the likelihood (the
    cohort's and the athletes' offsets are integrated out in the fit: not among them)."""
    param_values(spec, data.n_athletes)
    _noise(data, spec)
    if spec.discrepancy is not None:
        _offset_sd(data, spec)


def prior_draws(key, data: CohortData, spec: ModelSpec, draws: int) -> PriorDraws:
    """``draws`` draws of the parameters (latent sites and natural-scale values) from the
    model's prior; no simulator calls.

    Each latent site's draws are its distribution applied to standard normal variates from
    NumPy (:func:`_from_standard_normal`); the model's arithmetic on them runs vectorized
    over the draws. JAX's own samplers would compile a random-number program per site shape;
    the draws are the same distribution (a test checks them against the prior predictive).
    """
    from numpyro.distributions.transforms import biject_to
    from numpyro.handlers import seed, substitute, trace

    def site_shapes(k):
        with trace() as tr, seed(rng_seed=k):
            _latent_prior(data, spec)
        return {n: s["value"] for n, s in tr.items() if s["type"] == "sample"}

    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)))
    shapes = jax.eval_shape(site_shapes, key)  # abstract: nothing drawn or compiled
    eps = {n: rng.standard_normal((draws, *v.shape)) for n, v in shapes.items()}
    supports = {}  # filled while vmap traces `one` (supports are static)

    def one(e):
        def value(msg):
            if msg["type"] == "sample" and not msg["is_observed"]:
                supports[msg["name"]] = msg["fn"].support
                return _from_standard_normal(msg["fn"], e[msg["name"]])
            return None

        with trace() as tr, substitute(substitute_fn=value):
            _latent_prior(data, spec)
        return {n: s["value"] for n, s in tr.items() if s["type"] in ("sample", "deterministic")}

    values = {k: np.asarray(v) for k, v in jax.vmap(one)(eps).items()}
    transforms = {n: biject_to(support).inv for n, support in supports.items()}
    return PriorDraws(values, transforms)


def _from_standard_normal(fn, eps):
    """A draw of ``fn`` made from standard normal variates ``eps`` of its shape. The model's
    latent sites are normals, half-normals and transforms of them."""
    if isinstance(fn, dist.ExpandedDistribution):  # a site inside a plate
        return _from_standard_normal(fn.base_dist, eps)
    if isinstance(fn, dist.Normal):
        return fn.loc + fn.scale * eps
    if isinstance(fn, dist.HalfNormal):
        return fn.scale * jnp.abs(eps)
    if isinstance(fn, dist.TransformedDistribution):
        x = _from_standard_normal(fn.base_dist, eps)
        for t in fn.transforms:
            x = t(x)
        return x
    raise TypeError(f"prior_draws: no standard-normal construction for {type(fn).__name__}")


def observation_model(data: CohortData, spec: ModelSpec, mu_pair, tau):
    """The likelihood of every (stroke, feature) cell: Student-t(ν, μ, σ_f) or Normal.

    μ is the stroke's (athlete, rate bin) prediction ``mu_pair`` [..., pair, feature] and
    σ_f = τ_f s_f, with ``tau`` [..., feature] the noise factors and s_f the feature's robust
    spread in the data. Leading axes (posterior draws) broadcast, so the fit's posterior
    predictive and log-likelihood come from the recorded ``mu_pair`` and ``noise`` draws
    without running the simulator again.
    """
    sigma = jnp.expand_dims(_noise_sd(data, tau), -2)
    mu = jnp.take(mu_pair, jnp.asarray(data.stroke_pair), axis=-2)
    if spec.likelihood == "student_t":
        return dist.StudentT(spec.nu, mu, sigma)
    return dist.Normal(mu, sigma)
