"""Seat racing joined with an IMU posterior: piece times and sensor features in one posterior.

Stages of :func:`effect_prior`: the IMU fit's per-athlete parameters, draw by draw → each
athlete's boat-moving effect by the crew simulation (:func:`rowbayes.decide.crew_speed`: the
athlete in an N-seat crew of the squad's average athlete, against that average crew) → their
Gaussian approximation over the squad → the prior of the athlete effects of
:func:`rowbayes.decide.seatrace_model`. The pieces then update it like any other evidence.

In the seat-racing model a boat's log-speed is μ + condition + shell + lane + (1/N) Σ a_i over
its crew. With the IMU posterior, a_i = N log(V_i / V̄): V_i the steady mean speed of a crew
of N − 1 average athletes and athlete i, V̄ the average crew's, at the reference rate (so
``effect_seconds(a)`` is the time the athlete saves or costs a crew, as without the IMU).
Stated approximations (docs/decisions.md#seat-racing-with-the-imu-posterior):

- **Two stages.** The IMU posterior enters through its effects' mean and covariance over the
  squad, not through its features: exact when those effects are jointly Gaussian.
- **Crews add.** A crew's log-speed is the mean of its athletes' effects: the crew simulation
  to first order (:func:`crew_linearity` measures the error on a squad's crews).

An athlete of the pieces who is not in the IMU fit is a new member of its population (the
fit's ``{name}_loc`` and ``{name}_scale`` draws, or the config's hyperpriors without them).
With ``imu=False`` every athlete's parameters come from the config's prior: the pieces alone,
with the same physics linking parameters to speed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from ..infer import NOT_MEASURED, read_config, spec_from_config, to_natural, to_sampling
from ..sim import BOATS
from ._lineup import crew_speed
from ._metric import (
    RACE_DISTANCE,
    _posterior,
    athlete_values,
    chunked,
    gate_warning,
    reference_rate,
)
from ._rank import _verdict_table
from ._seatrace import SEATRACE_PRIORS

__all__ = [
    "EffectPrior",
    "effect_prior",
    "fit_joint",
    "crew_linearity",
    "seat_boat",
    "SIGMA_GRID",
]

#: Draws of the config's prior (``imu=False``) and of a population without a posterior.
PRIOR_DRAWS = 4000


@dataclass(frozen=True)
class EffectPrior:
    """What the IMU posterior says about the athletes' effects, as the seat-racing model's
    prior: a ~ N(mean, cov) [log-speed × N, :mod:`module docstring <._seatjoint>`].

    Attributes
    ----------
    athletes : ids, the order of ``mean`` and ``cov``.
    mean : [athlete]; cov : [athlete, athlete].
    boat, rate_spm : the boat class and the stroke rate [strokes/min] of the simulation.
    v_avg : the average crew's mean speed over the draws [m/s].
    measured : athletes whose parameters come from the IMU posterior (the others: from its
        population, or all from the config's prior with ``source == "model prior"``).
    source : "IMU posterior" or "model prior".
    notes : what a reader must know (a failed IMU gate, athletes without IMU data,
        parameters the IMU fit did not measure), in words.
    dropped : draws without a steady stroke for some athlete's crew (left out).
    """

    athletes: tuple[str, ...]
    mean: np.ndarray
    cov: np.ndarray
    boat: str
    rate_spm: float
    v_avg: float
    measured: tuple[str, ...]
    source: str
    notes: tuple[str, ...] = ()
    dropped: int = 0

    def __post_init__(self):
        n = len(self.athletes)
        if np.shape(self.mean) != (n,) or np.shape(self.cov) != (n, n):
            raise ValueError(f"EffectPrior: mean {np.shape(self.mean)}, cov {np.shape(self.cov)}")
        if not (np.isfinite(self.mean).all() and np.isfinite(self.cov).all()):
            raise ValueError("EffectPrior: mean and cov must be finite")

    @property
    def chol(self) -> np.ndarray:
        """A lower Cholesky factor of ``cov``, with a jitter of 1e-9 of the largest variance
        on the diagonal: effects relative to the squad's average sum to nearly zero, so
        ``cov`` is close to singular."""
        jitter = 1e-9 * max(float(np.max(np.diag(self.cov))), 1e-12)
        return np.linalg.cholesky(self.cov + jitter * np.eye(len(self.athletes)))


def _population(post, ps, draws: int, rng):
    """Draws [draw] of a parameter's population location and spread on its sampling scale:
    the fit's own ``{name}_loc`` and ``{name}_scale``, else the config's hyperpriors."""
    if post is not None and f"{ps.name}_loc" in post and f"{ps.name}_scale" in post:
        loc = np.asarray(post[f"{ps.name}_loc"].values, dtype=float).reshape(-1)
        scale = np.asarray(post[f"{ps.name}_scale"].values, dtype=float).reshape(-1)
        return loc, scale
    loc = ps.loc.loc + ps.loc.scale * rng.standard_normal(draws)
    scale = ps.scale_min + np.abs((ps.scale_prior or 0.0) * rng.standard_normal(draws))
    return loc, scale


def squad_values(spec, athletes, post=None, *, seed: int = 0) -> tuple[dict, tuple[str, ...]]:
    """Every parameter of config ``spec`` per draw and athlete of ``athletes``: name ->
    natural-scale values [draw, athlete]; the IMU posterior ``post``'s draws (chains
    concatenated) for the athletes in it, new members of its population for the others.
    With ``post=None``, :data:`PRIOR_DRAWS` draws of the config's hierarchical prior.
    Also returns the athletes taken from ``post``."""
    rng = np.random.default_rng(seed)
    athletes = tuple(athletes)
    known: dict[str, int] = {}
    fitted = {}
    if post is not None:
        ids = [str(a) for a in post["athlete"].values]
        known = {a: ids.index(a) for a in athletes if a in ids}
        draws = post.sizes["chain"] * post.sizes["draw"]
        fitted = {k: v.reshape(draws, -1) for k, v in athlete_values(post, spec).items()}
    else:
        draws = PRIOR_DRAWS
    cols = [i for i, a in enumerate(athletes) if a in known]
    rows = [known[athletes[i]] for i in cols]
    out = {}
    for ps in spec.parameters:
        if ps.level == "fixed":
            out[ps.name] = np.full((draws, len(athletes)), ps.value, dtype=float)
            continue
        if ps.level == "pooled":
            u = ps.loc.loc + ps.loc.scale * rng.standard_normal(draws)
            x = np.asarray(to_natural(ps.transform, u))[:, None]
            if post is not None:  # the fit's draw, the same for every athlete
                x = fitted[ps.name][:, :1]
            out[ps.name] = np.repeat(x, len(athletes), axis=1)
            continue
        loc, scale = _population(post, ps, draws, rng)
        u = loc[:, None] + scale[:, None] * rng.standard_normal((draws, len(athletes)))
        x = np.array(to_natural(ps.transform, u), dtype=float)
        if cols:
            x[:, cols] = fitted[ps.name][:, rows]
        out[ps.name] = x
    return out, tuple(a for a in athletes if a in known)


def _average(values: dict, spec) -> dict:
    """The squad's average athlete per draw: each parameter's mean over the athletes on its
    sampling scale (log α's mean, not α's) [draw]."""
    out = {}
    for ps in spec.parameters:
        x = values[ps.name]
        if ps.level == "fixed":
            out[ps.name] = x[:, 0]
        else:
            out[ps.name] = to_natural(ps.transform, jnp.mean(to_sampling(ps.transform, x), -1))
    return out


def _blend(values: dict, spec):
    if "recovery_blend" in values:
        return jnp.mean(values["recovery_blend"])
    return spec.base_params().recovery_blend


@partial(jax.jit, static_argnums=(1, 2, 3))
def _effect_chunk(chunk: dict, spec, rate, boat: str):
    """Per draw [batch]: each athlete's crew speed (N − 1 average athletes and the athlete,
    all seat factors 1: the seat order's average) [batch, athlete], the average crew's speed
    [batch] and whether every solve held [batch]; ``chunk``: name -> [batch, athlete]."""
    seats = BOATS[boat]["seats"]
    avg = _average(chunk, spec)

    def one(vals, ref):
        def crew_of(i):
            crew = {k: jnp.full(seats, ref[k]).at[-1].set(vals[k][i]) for k in vals}
            return crew_speed(crew, _blend(crew, spec), rate, spec, boat)

        v, ok = jax.vmap(crew_of)(jnp.arange(next(iter(vals.values())).shape[0]))
        same = {k: jnp.full(seats, ref[k]) for k in ref}
        v0, ok0 = crew_speed(same, _blend(same, spec), rate, spec, boat)
        return v, v0, jnp.all(ok) & ok0

    return jax.vmap(one)(chunk, avg)


def effect_prior(
    tree,
    athletes,
    *,
    boat: str,
    rate_spm: float | None = None,
    imu: bool = True,
    seed: int = 0,
    source: str | None = None,
) -> EffectPrior:
    """The athletes' effects from the IMU posterior file ``tree`` (``rowbayes fit``'s) in
    boat class ``boat`` at the stroke rate ``rate_spm`` (default the config preset's), as a
    Gaussian over ``athletes`` (module docstring). ``imu=False``: from the config's prior
    instead (the same physics, no IMU evidence)."""
    if boat not in BOATS:
        raise InputError(f"unknown boat {boat!r}", fix=f"choose one of {', '.join(BOATS)}")
    post = _posterior(tree, source)
    spec = dataclasses.replace(spec_from_config(read_config(tree), source or ""), source="")
    rate = reference_rate(spec, rate_spm)
    values, measured = squad_values(spec, athletes, post if imu else None, seed=seed)
    v, v0, ok = chunked(lambda c: _effect_chunk(c, spec, rate, boat), values)
    if ok.mean() < 0.5:
        raise InputError(
            f"{int((~ok).sum())} of {ok.size} draws have no steady stroke for some athlete's "
            f"crew at {rate:g} spm",
            path=source,
            fix="choose another --rate, or fit the IMU data with a config whose prior suits it",
        )
    n = BOATS[boat]["seats"]
    a = n * np.log(v[ok] / v0[ok, None])
    notes = _notes(tree, athletes, measured, spec) if imu else []
    if not ok.all():
        notes.append(
            f"NOTE: {int((~ok).sum())} of {ok.size} parameter draws give some athlete's crew no "
            f"steady stroke at {rate:g} spm: left out of the athletes' prior"
        )
    return EffectPrior(
        athletes=tuple(athletes),
        mean=a.mean(axis=0),
        cov=np.atleast_2d(np.cov(a, rowvar=False)),
        boat=boat,
        rate_spm=rate,
        v_avg=float(np.mean(v0[ok])),
        measured=measured,
        source="IMU posterior" if imu else "model prior",
        notes=tuple(notes),
        dropped=int((~ok).sum()),
    )


def crew_linearity(tree, crews, *, boat: str, rate_spm=None, draws: int = 200, seed: int = 0):
    """How far the crews' simulated log-speed is from the mean of their athletes' effects
    (the seat-racing model's "crews add"), on ``draws`` draws of the IMU posterior: the rms
    over draws and crews of log V_crew − log V̄ − (1/N) Σ a_i, and the rms spread of the exact
    log-speed between crews, both [log-speed]. ``crews``: athlete ids per crew, bow first."""
    post = _posterior(tree, None)
    spec = dataclasses.replace(spec_from_config(read_config(tree), ""), source="")
    rate = reference_rate(spec, rate_spm)
    ids = tuple(str(a) for a in post["athlete"].values)
    values, _ = squad_values(spec, ids, post, seed=seed)
    pick = np.random.default_rng(seed).choice(len(next(iter(values.values()))), draws)
    values = {k: x[pick] for k, x in values.items()}
    v, v0, _ = chunked(lambda c: _effect_chunk(c, spec, rate, boat), values)
    n = BOATS[boat]["seats"]
    a = n * np.log(v / v0[:, None])
    index = np.array([[ids.index(m) for m in c] for c in crews])
    exact = _crew_log_speed(values, index, spec, rate, boat)  # [draw, crew]
    additive = np.log(v0)[:, None] + a[:, index].mean(axis=-1)
    err = exact - additive
    spread = exact - exact.mean(axis=1, keepdims=True)
    return float(np.sqrt(np.mean(err**2))), float(np.sqrt(np.mean(spread**2)))


def _crew_log_speed(values: dict, index: np.ndarray, spec, rate, boat) -> np.ndarray:
    """log V [draw, crew] of each crew (athlete indices [crew, seat], all seat factors 1)."""

    def per_draw(vals):
        crews = {k: x[index] for k, x in vals.items()}  # [crew, seat]
        blend = jax.vmap(lambda c: _blend(c, spec))(crews)
        v, _ = jax.vmap(lambda c, b: crew_speed(c, b, rate, spec, boat))(crews, blend)
        return jnp.log(v)

    return np.asarray(jax.jit(jax.vmap(per_draw))(values))


def seat_boat(pieces, sides=None, boat: str | None = None) -> str:
    """The boat class of a matrix's crews: ``boat`` if its seats are the crews' (else an
    InputError), by default the sweep boat of their size with ``sides``, else the sculling one
    (eights are always the 8+)."""
    seats = {int(n) for n in pieces.crew_size}
    if len(seats) != 1:
        raise InputError(
            f"--posterior needs one crew size; the pieces have {sorted(seats)} seats",
            path=pieces.source,
            fix="give the boats of one class, or leave --posterior out",
        )
    n = seats.pop()
    if boat is not None:
        if boat not in BOATS or BOATS[boat]["seats"] != n:
            raise InputError(
                f"--boat {boat} does not seat the pieces' crews of {n}",
                path=pieces.source,
                fix="give the boat class the pieces were rowed in",
            )
        return boat
    for name, b in BOATS.items():
        if b["seats"] == n and (b["sweep"] == (sides is not None) or n == 8):
            return name
    raise InputError(f"no boat class has {n} seats", path=pieces.source)


def _notes(tree, athletes, measured, spec) -> list[str]:
    """What the reader of a fit with the IMU posterior must know: the IMU fit's failed gate,
    athletes without IMU data, parameters the IMU fit did not measure."""
    notes = []
    gate = gate_warning(tree, "the athletes' prior from the IMU posterior")
    if gate:
        notes.append(gate)
    missing = [a for a in athletes if a not in measured]
    if missing:
        shown = ", ".join(missing[:6]) + (", ..." if len(missing) > 6 else "")
        notes.append(
            f"NOTE: no IMU data for {len(missing)} of {len(athletes)} athletes ({shown}): "
            "their prior is the IMU fit's population, so only their pieces measure them"
        )
    verdicts = _verdict_table(tree)
    if verdicts is not None:
        bad = verdicts[verdicts.verdict.isin(NOT_MEASURED)]
        params = [ps.name for ps in spec.parameters if ps.name in set(bad.parameter)]
        if params:
            notes.append(
                f"NOTE: the IMU fit did not measure {', '.join(params)} for some athletes "
                f"(verdict {'/'.join(NOT_MEASURED)}): their share of the effects is the IMU "
                "config's prior until the pieces measure it"
            )
    return notes


#: The grid of the noise sd σ [log-speed] on which the joint fit integrates it: log-spaced,
#: cells 0.5 % wide, from far below any boat's timing noise to 6 prior sds.
_GRID_STEP = 0.005
SIGMA_GRID = np.exp(np.arange(np.log(1e-5), np.log(0.3), _GRID_STEP))


def _prior_state(prior: EffectPrior, pieces_n: int, shells_n: int, lanes_n: int):
    """Mean and covariance of the linear effects (a, conditions, shells, lanes) under
    :func:`seatrace_model`'s priors with the IMU effects: a ~ N(prior), c ~ N(0, 0.2),
    shells and lanes ZeroSumNormal(0.05) (covariance s² (I − J / n)) where there are ≥ 2."""
    p = SEATRACE_PRIORS
    blocks = [prior.cov, p["condition"] ** 2 * np.eye(pieces_n)]
    for n, key in ((shells_n, "shell"), (lanes_n, "lane")):
        if n > 1:
            blocks.append(p[key] ** 2 * (np.eye(n) - 1.0 / n))
    d = sum(len(b) for b in blocks)
    cov = np.zeros((d, d))
    i = 0
    for b in blocks:
        cov[i : i + len(b), i : i + len(b)] = b
        i += len(b)
    mean = np.concatenate([prior.mean, np.zeros(d - len(prior.mean))])
    return mean, cov


def _design(data: dict, sizes) -> np.ndarray:
    """[row, state]: each boat-row's log-speed − μ = row · (a, conditions, shells, lanes)."""
    pieces_n, shells_n, lanes_n, _ = sizes
    parts = [data["crew"], np.eye(pieces_n)[data["piece"]]]
    if shells_n > 1:
        parts.append(np.eye(shells_n)[data["shell"]])
    if lanes_n > 1:
        parts.append(np.eye(lanes_n)[data["lane"]])
    return np.concatenate(parts, axis=1)


def fit_joint(pieces, prior: EffectPrior, *, chains: int = 4, draws: int = 1000, seed: int = 0):
    """The joint model's posterior (:func:`~rowbayes.decide.seatrace_model` with the IMU
    effects ``prior``) in closed form, as :class:`~rowbayes.decide.SeatraceFit` draws.

    Given σ the model is linear and Gaussian, y = μ + X β + ε: its marginal likelihood
    N(y − μ; X m, X P Xᵀ + σ² I) is evaluated on :data:`SIGMA_GRID` (one eigendecomposition
    of X P Xᵀ), σ is drawn from that posterior (times its HalfNormal prior; uniform within a
    cell), and β given each σ by Matheron's rule: β = β₀ + P Xᵀ (X P Xᵀ + σ² I)⁻¹
    (y − μ − X β₀ − ε) with β₀ ~ N(m, P), ε ~ N(0, σ² I), an exact posterior draw. The draws
    are independent: no warmup, no divergences, ESS = draws. With ``pieces=None``, exact
    draws of the prior (the IMU posterior's effects alone).
    """
    from numpyro.diagnostics import effective_sample_size, split_gelman_rubin

    from ._seatrace import SeatraceFit, _index, effect_seconds, seatrace_data

    rng = np.random.default_rng(seed)
    n_athletes = len(prior.athletes)
    seats = BOATS[prior.boat]["seats"]
    total = chains * draws
    if pieces is None:
        a = prior.mean + rng.standard_normal((total, n_athletes)) @ prior.chol.T
        sigma = np.zeros(total)
        shell = lane = None
        mean_speed, shells, lanes = prior.v_avg, (), ()
    else:
        if tuple(prior.athletes) != tuple(pieces.athletes):
            raise ValueError("fit_joint: the prior's athletes are not the pieces' athletes")
        seat_boat(pieces, boat=prior.boat)
        data, sizes = seatrace_data(pieces)
        pieces_n, shells_n, lanes_n, _ = sizes
        x = _design(data, sizes)
        m, p = _prior_state(prior, pieces_n, shells_n, lanes_n)
        y = np.log(pieces.speed) - data["mu"]
        lam, u = np.linalg.eigh(x @ p @ x.T)
        lam = np.clip(lam, 0.0, None)
        sigma = _sigma_draws((u.T @ (y - x @ m)) ** 2, lam, total, rng, pieces.source)
        root = _psd_root(p)
        beta0 = m + rng.standard_normal((total, len(m))) @ root.T
        eps = sigma[:, None] * rng.standard_normal((total, len(y)))
        gain = p @ x.T @ u  # [state, row] in the eigenbasis
        innovation = y[None, :] - beta0 @ x.T - eps  # y − μ − X β₀ − ε
        v = innovation @ u / (lam[None, :] + sigma[:, None] ** 2)
        beta = beta0 + v @ gain.T
        a = beta[:, :n_athletes]
        i = n_athletes + pieces_n
        shell = beta[:, i : i + shells_n] if shells_n > 1 else None
        i += shells_n if shells_n > 1 else 0
        lane = beta[:, i : i + lanes_n] if lanes_n > 1 else None
        mean_speed = float(pieces.speed.mean())
        shells = _index(pieces.boat)[1] if shells_n > 1 else ()
        lanes = _index(pieces.lane)[1] if lanes_n > 1 else ()
    by_chain = lambda z: None if z is None else z.reshape(chains, draws, *z.shape[1:])  # noqa: E731
    a = by_chain(a)
    time_2k = RACE_DISTANCE / mean_speed
    checked = a if pieces is None else np.concatenate([a, by_chain(sigma)[..., None]], axis=-1)
    rhat = float(np.nanmax(split_gelman_rubin(checked))) if chains > 1 else float("nan")
    return SeatraceFit(
        athletes=tuple(prior.athletes),
        athlete=a,
        effect_s=effect_seconds(a, time_2k, seats),
        crew_size=seats,
        mean_speed=mean_speed,
        time_2k=time_2k,
        tau=a.std(axis=-1),
        sigma=by_chain(sigma),
        rhat_max=rhat,
        ess_min=float(np.nanmin(effective_sample_size(checked))),
        divergences=0,
        shells=shells,
        shell=by_chain(shell),
        lanes=lanes,
        lane=by_chain(lane),
        model="joint",
    )


def _sigma_draws(r2: np.ndarray, lam: np.ndarray, n: int, rng, source) -> np.ndarray:
    """``n`` draws of the noise sd σ from its posterior on :data:`SIGMA_GRID`: the marginal
    likelihood of the residuals whose squares in the eigenbasis of X P Xᵀ are ``r2`` (its
    eigenvalues ``lam``), times σ's HalfNormal prior and σ (the grid is logarithmic), then
    uniform on log σ within the drawn cell. An InputError when the posterior reaches an end
    of the grid."""
    var = lam[None, :] + SIGMA_GRID[:, None] ** 2  # [grid, row]
    log_post = -0.5 * np.sum(np.log(var) + r2 / var, axis=1)
    log_post += -0.5 * (SIGMA_GRID / SEATRACE_PRIORS["sigma"]) ** 2 + np.log(SIGMA_GRID)
    w = np.exp(log_post - log_post.max())
    if w[0] > 1e-9 or w[-1] > 1e-9:
        raise InputError(
            "the pieces' noise sd is at the end of the range the joint fit integrates over "
            f"({SIGMA_GRID[0]:.0e}-{SIGMA_GRID[-1]:.1f} in log-speed)",
            path=source,
            fix="check the piece times (a boat timed twice, or a wrong distance)",
        )
    cell = rng.choice(len(SIGMA_GRID), size=n, p=w / w.sum())
    return SIGMA_GRID[cell] * np.exp(_GRID_STEP * (rng.random(n) - 0.5))


def _psd_root(cov: np.ndarray) -> np.ndarray:
    """R with R Rᵀ = cov for a positive semi-definite ``cov`` (the zero-sum blocks are
    singular: no Cholesky factor)."""
    lam, u = np.linalg.eigh((cov + cov.T) / 2)
    return u * np.sqrt(np.clip(lam, 0.0, None))
