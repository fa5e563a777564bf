"""Surge + slide + pitch dynamics (seed eqs. 2, 13–18) and the transient RK4 simulator."""

from __future__ import annotations

from functools import partial
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._forcing import forcing_at_time
from ._params import Params

__all__ = ["Trajectory", "simulate", "rhs", "drag_augmentation", "check_model"]

Model = Literal["baseline", "multibody"]
MODELS = ("baseline", "multibody")

# State layout: the three mechanical states, then running integrals carried by the same RK4 so
# that the energy budget closes to the integrator's accuracy rather than a rectangle rule's.
V, THETA, OMEGA, X, E_IN, E_DRAG, E_INT, W_DIST = range(8)
N_STATE = 8


def check_model(model: str) -> None:
    if model not in MODELS:
        raise ValueError(f"model={model!r} must be one of {', '.join(MODELS)}")


def drag_augmentation(theta, omega, p: Params):
    """Drag multiplier 1 + αθ² + βθ̇² (eq. 16) or 1 + α|θ| (extended appendix) [-]."""
    if p.drag_law == "abs":
        return 1.0 + p.alpha * jnp.abs(theta)
    return 1.0 + p.alpha * theta**2 + p.beta * omega**2


def rhs(y, forcing, p: Params, model: Model = "multibody"):
    """Time derivative of the state ``y`` = (v, θ, θ̇, x, E_in, E_drag, E_internal, W_dist).

    Parameters
    ----------
    y : array (8,)
        Surge speed [m/s], pitch [rad], pitch rate [rad/s], distance [m] and the running
        integrals of thrust power, drag power, internal (slide) power and disturbance power [J].
    forcing : tuple (F, s, s_ddot)
        Thrust [N], slide position [m] and slide acceleration [m/s²] at this instant.

    Notes
    -----
    Multibody (eq. 13–16): M v̇ = F − k_d v|v| a(θ, θ̇) − m_crew s̈ and
    I θ̈ = k_trim (s − s_max/2) − k_θ θ − c_θ θ̇. Baseline (eq. 2): m v̇ = F − k_d v|v| with
    m = M, no slide term and no pitch. The disturbance power k_d v²|v| (a − 1) integrates to
    W_dist (eq. 18).
    """
    F, s, s_ddot = forcing
    v, theta, omega = y[V], y[THETA], y[OMEGA]
    base_drag = p.k_drag * v * jnp.abs(v)
    if model == "baseline":
        aug = 1.0
        slide = 0.0
        omega_dot = 0.0 * omega
        theta_dot = 0.0 * omega
    else:
        aug = drag_augmentation(theta, omega, p)
        slide = p.m_crew * s_ddot
        omega_dot = (p.k_trim * (s - 0.5 * p.s_max) - p.k_theta * theta - p.c_theta * omega) / p.Iyy
        theta_dot = omega
    drag = base_drag * aug
    v_dot = (F - drag - slide) / p.m_total
    return jnp.stack(
        [
            v_dot,
            theta_dot,
            omega_dot,
            v,
            F * v,
            drag * v,
            -slide * v,
            base_drag * (aug - 1.0) * v,
        ]
    )


def rk4_step(y, h, f0, fm, f1, p: Params, model: Model):
    """One classical RK4 step with forcing given at the start, middle and end of the step."""
    k1 = rhs(y, f0, p, model)
    k2 = rhs(y + 0.5 * h * k1, fm, p, model)
    k3 = rhs(y + 0.5 * h * k2, fm, p, model)
    k4 = rhs(y + h * k3, f1, p, model)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class Trajectory(eqx.Module):
    """A simulated time series on the grid ``t`` (all arrays of shape (n,)).

    Attributes
    ----------
    t [s], x [m], v [m/s], a (= v̇, exact from the equations) [m/s²], theta [rad], omega [rad/s],
    omega_dot [rad/s²], s [m], s_dot [m/s], s_ddot [m/s²], F_thrust [N], F_drag [N],
    E_in, E_drag, E_internal, E_k, W_dist [J] (integrals from t = 0; E_k = M v²/2).
    """

    t: jax.Array
    x: jax.Array
    v: jax.Array
    a: jax.Array
    theta: jax.Array
    omega: jax.Array
    omega_dot: jax.Array
    s: jax.Array
    s_dot: jax.Array
    s_ddot: jax.Array
    F_thrust: jax.Array
    F_drag: jax.Array
    E_in: jax.Array
    E_drag: jax.Array
    E_internal: jax.Array
    E_k: jax.Array
    W_dist: jax.Array

    def columns(self) -> dict[str, np.ndarray]:
        """All series as NumPy arrays, in a stable column order."""
        return {f: np.asarray(getattr(self, f)) for f in self.__dataclass_fields__}


def node_outputs(t, ys, forcing_nodes, s_dot_nodes, p: Params, model: Model) -> Trajectory:
    """Derived series at the grid nodes from the integrated states."""
    derivs = jax.vmap(lambda y, F, s, sdd: rhs(y, (F, s, sdd), p, model))(ys, *forcing_nodes)
    F, s, s_ddot = forcing_nodes
    v = ys[:, V]
    return Trajectory(
        t=t,
        x=ys[:, X],
        v=v,
        a=derivs[:, V],
        theta=ys[:, THETA],
        omega=ys[:, OMEGA],
        omega_dot=derivs[:, OMEGA],
        s=s,
        s_dot=s_dot_nodes,
        s_ddot=s_ddot,
        F_thrust=F,
        F_drag=derivs[:, E_DRAG] / jnp.where(v == 0.0, 1.0, v),
        E_in=ys[:, E_IN],
        E_drag=ys[:, E_DRAG],
        E_internal=ys[:, E_INT],
        E_k=0.5 * p.m_total * v**2,
        W_dist=ys[:, W_DIST],
    )


def _check_step(p: Params, duration: float, dt: float) -> None:
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration={duration!r} s must be positive")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt={dt!r} s must be positive")
    if isinstance(p.stroke_rate_spm, jax.core.Tracer):
        return
    t_min = float(np.min(60.0 / np.asarray(p.stroke_rate_spm)))
    if dt > t_min / 20.0:
        raise ValueError(
            f"dt={dt:g} s is too coarse for a {t_min:g} s stroke; use dt <= T/20 = {t_min / 20:g} s"
        )
    if dt > duration:
        raise ValueError(f"dt={dt:g} s must be smaller than duration={duration:g} s")


def simulate(
    p: Params,
    duration: float = 20.0,
    dt: float = 1e-3,
    *,
    model: Model = "multibody",
    v0: float = 0.0,
    theta0: float = 0.0,
    omega0: float = 0.0,
    stages: Literal["inside", "listing"] = "inside",
) -> Trajectory:
    """Transient simulation from an initial state (the seed's ``simulate_*`` functions).

    Parameters
    ----------
    p : Params
    duration : float
        Simulated time [s].
    dt : float
        RK4 step [s]; at most T/20.
    model : ``"baseline"`` (Part I) or ``"multibody"`` (Part II)
    v0, theta0, omega0 : initial surge speed [m/s], pitch [rad], pitch rate [rad/s].
    stages : ``"inside"`` or ``"listing"``
        Where the RK4 stages read the forcing. ``"listing"``: exactly at ``t_i``, ``t_i + dt/2``
        and ``t_i + dt``, as the seed does; a catch or finish that falls on a grid node is then
        read from the wrong side by one stage, and the slide acceleration's jump there makes the
        scheme first order. ``"inside"`` (default): the first and last stage read the forcing
        ``1e-9 dt`` inside the step, so each step sees only its own side and RK4 keeps its
        fourth order when the stroke's events fall on grid nodes.

    Returns
    -------
    Trajectory
        On the listing's grid ``t = linspace(0, duration, floor(duration/dt) + 1)``.
    """
    check_model(model)
    if stages not in ("inside", "listing"):
        raise ValueError(f"stages={stages!r} must be 'inside' or 'listing'")
    _check_step(p, duration, dt)
    n = int(np.floor(duration / dt)) + 1
    t = np.linspace(0.0, duration, n)
    y0 = jnp.zeros(N_STATE).at[V].set(v0).at[THETA].set(theta0).at[OMEGA].set(omega0)
    eps = _INSIDE if stages == "inside" else 0.0
    return _simulate(p, jnp.asarray(t), dt, eps, y0, model)


_INSIDE = 1e-9  # fraction of a step by which the first/last RK4 stages read inside the step


@partial(jax.jit, static_argnames=("model",))
def _simulate(p: Params, t, dt, eps, y0, model: Model) -> Trajectory:
    ts = t[:-1]
    # Forcing depends on time only: evaluate it for every RK4 stage before the loop.
    f0 = forcing_at_time(ts + eps * dt, p)
    fm = forcing_at_time(ts + 0.5 * dt, p)
    f1 = forcing_at_time(ts + (1.0 - eps) * dt, p)

    stages = tuple(jnp.stack(_fss(f), axis=1) for f in (f0, fm, f1))  # each (n-1, 3)

    def step(y, stage):
        a0, am, a1 = stage
        y1 = rk4_step(y, dt, tuple(a0), tuple(am), tuple(a1), p, model)
        return y1, y1

    _, ys = jax.lax.scan(step, y0, stages)
    ys = jnp.concatenate([y0[None], ys], axis=0)
    F, s, s_dot, s_ddot = forcing_at_time(t, p)
    return node_outputs(t, ys, (F, s, s_ddot), s_dot, p, model)


def _fss(f):
    """(F, s, s_dot, s_ddot) -> (F, s, s_ddot), the forcing the equations of motion use."""
    return (f[0], f[1], f[3])
