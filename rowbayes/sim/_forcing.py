"""Time-only forcing: drive thrust and prescribed slide kinematics (seed eqs. 4–5, §5.4).

Nothing here depends on the boat's state, so the simulator evaluates it on the whole time grid
before the integration loop.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax.scipy.special import gammaln

from ._params import Params

__all__ = [
    "thrust_shape",
    "shape_mean",
    "thrust_scale",
    "drive_forcing",
    "recovery_forcing",
    "forcing_at_time",
]

_U_EPS = 1e-9  # the listing clips u to [1e-9, 1 - 1e-9] in its Beta pdf; so do we


def thrust_shape(u, p: Params):
    """Drive force shape on the drive, normalised to a maximum of 1 [-].

    Parameters
    ----------
    u : array
        Position within the drive, 0 at the catch and 1 at the finish [-].

    Notes
    -----
    square: 1; sine: sin(πu)^γ; beta: the Beta(a, b) pdf divided by its value at the mode
    (a − 1)/(a + b − 2), which is the listing's peak normalisation (eq. 5).
    """
    if p.thrust_kind == "square":
        return jnp.ones_like(u)
    if p.thrust_kind == "sine":
        return jnp.sin(jnp.pi * jnp.clip(u, 0.0, 1.0)) ** p.sine_gamma
    a, b = p.beta_a, p.beta_b
    mode = (a - 1.0) / (a + b - 2.0)
    uc = jnp.clip(u, _U_EPS, 1.0 - _U_EPS)
    return jnp.exp((a - 1.0) * jnp.log(uc / mode) + (b - 1.0) * jnp.log((1.0 - uc) / (1.0 - mode)))


def shape_mean(p: Params):
    """Mean of :func:`thrust_shape` over the drive, ∫₀¹ shape(u) du [-].

    The impulse per stroke is J = F_peak · δ T · shape_mean. For sine^γ this is
    Γ((γ+1)/2) / (√π Γ(γ/2 + 1)); the appendix's eq. (3) prints Γ(γ+1) in the numerator, which
    agrees only at γ = 1 (γ = 2 gives 1.128 instead of the exact 1/2).

    >>> round(float(shape_mean(Params(thrust_kind="sine", sine_gamma=2.0))), 12)
    0.5
    """
    if p.thrust_kind == "square":
        return jnp.asarray(1.0)
    if p.thrust_kind == "sine":
        g = p.sine_gamma
        return jnp.exp(gammaln((g + 1.0) / 2.0) - gammaln(g / 2.0 + 1.0)) / jnp.sqrt(jnp.pi)
    a, b = p.beta_a, p.beta_b
    mode = (a - 1.0) / (a + b - 2.0)
    log_pdf_mode = (
        (a - 1.0) * jnp.log(mode)
        + (b - 1.0) * jnp.log(1.0 - mode)
        - (gammaln(a) + gammaln(b) - gammaln(a + b))
    )
    return jnp.exp(-log_pdf_mode)


def thrust_scale(p: Params):
    """Peak drive force [N] implied by the thrust normalisation."""
    if p.thrust_norm == "peak":
        return p.F_peak
    return p.impulse / (p.drive_fraction * p.period * shape_mean(p))


def drive_forcing(u, p: Params):
    """Thrust and slide kinematics during the drive.

    Parameters
    ----------
    u : array
        Position within the drive [-], 0 at the catch, 1 at the finish.

    Returns
    -------
    F, s, s_dot, s_ddot : arrays
        Thrust [N], slide position [m] (0 at the catch), velocity [m/s], acceleration [m/s²].
        The drive slide is the listing's half cosine, s = s_max (1 − cos πu) / 2.
    """
    T, d = p.period, p.drive_fraction
    w = jnp.pi / (d * T)  # d(πu)/dt [rad/s]
    F = thrust_scale(p) * thrust_shape(u, p)
    s = 0.5 * p.s_max * (1.0 - jnp.cos(jnp.pi * u))
    s_dot = 0.5 * p.s_max * w * jnp.sin(jnp.pi * u)
    s_ddot = 0.5 * p.s_max * w**2 * jnp.cos(jnp.pi * u)
    return F, s, s_dot, s_ddot


def recovery_forcing(u, p: Params):
    """Thrust (zero) and slide kinematics during the recovery.

    Parameters
    ----------
    u : array
        Position within the recovery [-], 0 at the finish, 1 at the next catch.

    Returns
    -------
    F, s, s_dot, s_ddot : arrays
        As :func:`drive_forcing`. The slide returns from s_max to 0 with the cosine, the quintic
        smoothstep p(u) = 1 − (10u³ − 15u⁴ + 6u⁵), or their blend (1 − w) cosine + w quintic.
    """
    T, d = p.period, p.drive_fraction
    tr = (1.0 - d) * T  # recovery duration [s]
    cos_s = 0.5 * p.s_max * (1.0 + jnp.cos(jnp.pi * u))
    cos_v = -0.5 * p.s_max * (jnp.pi / tr) * jnp.sin(jnp.pi * u)
    cos_a = -0.5 * p.s_max * (jnp.pi / tr) ** 2 * jnp.cos(jnp.pi * u)
    poly_s = p.s_max * (1.0 - (10.0 * u**3 - 15.0 * u**4 + 6.0 * u**5))
    poly_v = -p.s_max * (30.0 * u**2 - 60.0 * u**3 + 30.0 * u**4) / tr
    poly_a = -p.s_max * (60.0 * u - 180.0 * u**2 + 120.0 * u**3) / tr**2
    if p.recovery_shape == "cosine":
        w = 0.0
    elif p.recovery_shape == "poly":
        w = 1.0
    else:
        w = p.recovery_blend
    s = (1.0 - w) * cos_s + w * poly_s
    s_dot = (1.0 - w) * cos_v + w * poly_v
    s_ddot = (1.0 - w) * cos_a + w * poly_a
    return jnp.zeros_like(u), s, s_dot, s_ddot


def forcing_at_time(t, p: Params):
    """Thrust and slide kinematics at times ``t`` [s] from the first catch (t = 0).

    The phase is φ = (t mod T) / T; φ < δ is drive, as in the listing (so the finish instant
    itself belongs to the recovery).
    """
    T, d = p.period, p.drive_fraction
    phi = jnp.mod(t, T) / T
    drive = phi < d
    fd = drive_forcing(jnp.where(drive, phi / d, 0.0), p)
    fr = recovery_forcing(jnp.where(drive, 0.0, (phi - d) / (1.0 - d)), p)
    return tuple(jnp.where(drive, a, b) for a, b in zip(fd, fr, strict=True))
