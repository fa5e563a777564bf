"""Periodic steady state: one stroke whose end state equals its start.

The forcing depends on time only and pitch does not depend on speed (eq. 14–15 of the seed
paper), so nothing here needs to iterate towards the periodic orbit:

1. **Pitch** is linear with a time-only input. Each RK4 step is an affine map
   y_{k+1} = R_k y_k + g_k; their composition over the stroke, y(T) = Φ y(0) + c, is a product
   of the step maps, and the periodic start solves (I − Φ) y(0) = c: exact for the discrete
   scheme, no iteration.
2. **Surge**, with the pitch stage values fixed, is the scalar Riccati equation
   v̇ = c(t) − d(t) v² (for v > 0), c = (F − m_crew s̈)/M, d = k_d (1 + αθ² + βθ̇²)/M. With
   v = p/q it becomes the *linear* system p' = c q, q' = d p, whose RK4 step matrices compose
   into a 2×2 monodromy matrix. The periodic orbit is its dominant
   eigenvector (the attracting one; the other eigenvalue is ≈ 1/λ), in closed form, so
   gradients are exact and cheap.
3. ``method="shooting"`` solves the same orbit by Newton's method on v(T) − v(0) with the
   nonlinear RK4 in a scan and ``jax.lax.custom_root`` for implicit gradients. It is slower,
   but it does not need v > 0, and it cross-checks the Riccati path in the tests.

Pitch and forcing do not involve drag or the surge: they are the stroke's :class:`Kinematics`.
The thrust is linear in the peak force, the slide affine in the recovery blend and the periodic
pitch linear in the slide, so :class:`KinematicsBasis` (two solves, at blend 0 and 1) gives the
kinematics at any blend and thrust exactly, and a likelihood that varies only α, β, the blend
and the thrust never re-solves the pitch (``steady_state(..., kinematics=basis.at(p))``).

The products are prefix scans (:func:`_prefix`) of 2×2 matrices held as component tuples
(:func:`_mm`): on CPU both are several times faster than a parallel-prefix scan of stacked
matrices, forward and in the gradient.

The grid puts ``n_drive`` equal steps on the drive and ``n_recovery`` on the recovery, so the
catch and the finish, where thrust and slide acceleration may jump, are always grid nodes and
RK4 keeps its fourth order whatever the drive fraction.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._dynamics import Model, check_model, drag_augmentation
from ._forcing import drive_forcing, recovery_forcing, thrust_scale
from ._params import Params, replace

__all__ = [
    "Stroke",
    "steady_state",
    "Kinematics",
    "KinematicsBasis",
    "kinematics",
    "kinematics_basis",
]

_NEWTON_TOL = 1e-13  # on |v(T) − v(0)| relative to v(0)
_NEWTON_MAXITER = 40


class Stroke(eqx.Module):
    """One periodic steady-state stroke.

    Node arrays have shape (n_drive + n_recovery + 1,): ``n_drive`` drive nodes from the catch,
    ``n_recovery`` recovery nodes from the finish, and the next catch (equal to the first node).

    Attributes
    ----------
    t [s], phase (t / T) [-], x [m], v [m/s], a [m/s²], theta [rad], omega [rad/s],
    omega_dot [rad/s²], s [m], s_dot [m/s], s_ddot [m/s²], F_thrust [N], F_drag [N] : nodes,
    each the limit from after the node (the listing's convention: the finish belongs to the
    recovery). ``a_left`` is the surge acceleration's limit from before the node; it differs
    from ``a`` only where thrust or slide acceleration jumps (catch, finish).
    E_in, E_drag, E_internal, W_dist [J] : integrals from the catch (eqs. 6, 7, 18), at nodes;
    the last node holds the per-stroke total.
    period [s], drive_fraction [-], n_drive : stroke timing.
    residual : max |y(T) − y(0)| over (v, θ, θ̇) of the solved orbit.
    valid : the solver's assumptions held (Riccati: v > 0 everywhere; shooting: converged).
    """

    t: jax.Array
    phase: jax.Array
    x: jax.Array
    v: jax.Array
    a: jax.Array
    a_left: jax.Array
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
    W_dist: jax.Array
    period: jax.Array
    drive_fraction: jax.Array
    residual: jax.Array
    valid: jax.Array
    m_total: jax.Array
    n_drive: int = eqx.field(static=True)

    @property
    def distance(self):
        """Distance covered in one stroke [m]."""
        return self.x[..., -1]

    @property
    def v_mean(self):
        """Mean speed, distance / T [m/s]."""
        return self.x[..., -1] / self.period

    @property
    def E_k(self):
        """Surge kinetic energy M v² / 2 at the nodes [J]."""
        return 0.5 * self.m_total * self.v**2

    @property
    def cost_per_distance(self):
        """Input work per metre, E_in / distance [J/m]."""
        return self.E_in[..., -1] / self.distance

    @property
    def disturbance_per_distance(self):
        """Disturbance work per metre, W_dist / distance [J/m]."""
        return self.W_dist[..., -1] / self.distance

    @property
    def disturbance_fraction(self):
        """Disturbance work per stroke as a fraction of input work, W_dist / E_in [-]."""
        return self.W_dist[..., -1] / self.E_in[..., -1]

    @property
    def power(self):
        """Mean propulsive power, E_in / T [W]."""
        return self.E_in[..., -1] / self.period

    def columns(self) -> dict[str, np.ndarray]:
        """Node series as NumPy arrays, in the same column order as :class:`Trajectory`."""
        names = (
            "t",
            "phase",
            "x",
            "v",
            "a",
            "theta",
            "omega",
            "omega_dot",
            "s",
            "s_dot",
            "s_ddot",
            "F_thrust",
            "F_drag",
            "E_in",
            "E_drag",
            "E_internal",
            "E_k",
            "W_dist",
        )
        return {n: np.asarray(getattr(self, n)) for n in names}


def _grid(p: Params, n_drive: int, n_recovery: int):
    """Step sizes [s] and forcing (F, s, s_dot, s_ddot) at the RK4 stage times, per step."""
    T, d = p.period, p.drive_fraction
    kd = jnp.arange(n_drive)
    kr = jnp.arange(n_recovery)

    def stages(fn, k, n):
        u0, um, u1 = k / n, (k + 0.5) / n, (k + 1.0) / n
        return [jnp.stack(fn(u, p), axis=-1) for u in (u0, um, u1)]  # each (n, 4)

    sd = stages(drive_forcing, kd, n_drive)
    sr = stages(recovery_forcing, kr, n_recovery)
    f = [jnp.concatenate([a, b]) for a, b in zip(sd, sr, strict=True)]  # 3 × (N, 4)
    h = jnp.concatenate(
        [jnp.full(n_drive, d * T / n_drive), jnp.full(n_recovery, (1.0 - d) * T / n_recovery)]
    )
    return h, f


def _mm(X, Y):
    """Product of 2×2 matrices held as component tuples (m00, m01, m10, m11) of equal-shape
    arrays: elementwise arithmetic, which XLA fuses, instead of many tiny matrix products."""
    return (
        X[0] * Y[0] + X[1] * Y[2],
        X[0] * Y[1] + X[1] * Y[3],
        X[2] * Y[0] + X[3] * Y[2],
        X[2] * Y[1] + X[3] * Y[3],
    )


def _mv(X, p, q):
    """A component-tuple 2×2 matrix applied to the vector (p, q)."""
    return X[0] * p + X[1] * q, X[2] * p + X[3] * q


def _prefix(fn, elems, identity):
    """Inclusive prefix composition with the identity prepended: N steps -> N + 1 nodes.

    A sequential scan. An associative (parallel-prefix) scan gives the same products, but on
    CPU, for strokes of tens of steps, its slicing and interleaving cost more than the N small
    sequential steps, forward and in the gradient.
    """

    def step(acc, x):
        nxt = fn(acc, x)
        return nxt, nxt

    _, scanned = jax.lax.scan(step, identity, elems)
    return jax.tree.map(lambda i, x: jnp.concatenate([i[None], x]), identity, scanned)


def _periodic_pitch(h, f, p: Params):
    """Periodic (θ, θ̇) of the discrete RK4 map: node values (θ, θ̇), each (N + 1,), and the
    four RK4 stage values of each step, 4 × (θ, θ̇) of (N,) arrays.

    2×2 matrices and 2-vectors are component tuples of (N,) arrays (see :func:`_mm`).
    """
    a10, a11 = -p.k_theta / p.Iyy, -p.c_theta / p.Iyy  # A = [[0, 1], [a10, a11]]

    def Ax(x0, x1):  # A applied to the vector (x0, x1)
        return x1, a10 * x0 + a11 * x1

    zero, one = jnp.zeros_like(h), jnp.ones_like(h)

    def torque(fk):  # θ̈ forcing k_trim (s − s_max/2) / I from (F, s, s_dot, s_ddot) rows
        return p.k_trim * (fk[..., 1] - 0.5 * p.s_max) / p.Iyy

    b0, bm, b1 = (torque(fk) for fk in f)

    # One RK4 step y -> R y + g; R = Σ (hA)^j / j!, g is the step taken from y = 0.
    hA = (zero, h, a10 * h, a11 * h)
    hA2 = _mm(hA, hA)
    hA3 = _mm(hA2, hA)
    hA4 = _mm(hA2, hA2)
    ident = (one, zero, zero, one)
    R = tuple(
        i + x + x2 / 2.0 + x3 / 6.0 + x4 / 24.0
        for i, x, x2, x3, x4 in zip(ident, hA, hA2, hA3, hA4, strict=True)
    )
    k1 = (zero, b0)
    k2 = Ax(0.5 * h * k1[0], 0.5 * h * k1[1])
    k2 = (k2[0], k2[1] + bm)
    k3 = Ax(0.5 * h * k2[0], 0.5 * h * k2[1])
    k3 = (k3[0], k3[1] + bm)
    k4 = Ax(h * k3[0], h * k3[1])
    k4 = (k4[0], k4[1] + b1)
    g = tuple(
        h / 6.0 * (w + 2.0 * x + 2.0 * y + z) for w, x, y, z in zip(k1, k2, k3, k4, strict=True)
    )

    def compose(first, second):  # (R, g) of y -> R2 (R1 y + g1) + g2
        (R1, g1), (R2, g2) = first, second
        Rg = _mv(R2, *g1)
        return _mm(R2, R1), (Rg[0] + g2[0], Rg[1] + g2[1])

    scalar_eye = (jnp.ones(()), jnp.zeros(()), jnp.zeros(()), jnp.ones(()))
    Rs, gs = _prefix(compose, (R, g), (scalar_eye, (jnp.zeros(()), jnp.zeros(()))))
    # periodic start: (I − Φ) y0 = c, a 2×2 system in closed form
    m = (1.0 - Rs[0][-1], -Rs[1][-1], -Rs[2][-1], 1.0 - Rs[3][-1])
    c0, c1 = gs[0][-1], gs[1][-1]
    det = m[0] * m[3] - m[1] * m[2]
    y0 = ((m[3] * c0 - m[1] * c1) / det, (m[0] * c1 - m[2] * c0) / det)
    n0, n1 = _mv(Rs, *y0)
    n0, n1 = n0 + gs[0], n1 + gs[1]  # (N + 1,)

    # Stage states of each step, as the coupled RK4 sees them.
    y = (n0[:-1], n1[:-1])

    def stage(scale, x, b):  # y + scale (A x + [0, b])
        ax = Ax(*x)
        return y[0] + scale * ax[0], y[1] + scale * (ax[1] + b)

    y2 = stage(0.5 * h, y, b0)
    y3 = stage(0.5 * h, y2, bm)
    y4 = stage(h, y3, bm)
    return (n0, n1), (y, y2, y3, y4)


class Kinematics(eqx.Module):
    """The drag-free part of a steady stroke on the simulator's grid: step sizes, forcing and
    the periodic pitch (which does not depend on speed). Computed by :func:`steady_state` from
    its Params, or taken from :meth:`KinematicsBasis.at`.

    Attributes
    ----------
    N = n_drive + n_recovery steps; "stage times" are each step's start, middle and end.

    h : step sizes [s], (N,).
    thrust : F [N] at the stage times, 3 × (N,).
    slide_acc : slide acceleration s̈ [m/s²] at the stage times, 3 × (N,).
    slide, slide_vel : s [m] and ṡ [m/s] at each step's start, (N,) each.
    theta, omega : θ [rad] and θ̇ [rad/s] at RK4's four stages of each step, 4 × (N,) each.
    theta_nodes, omega_nodes : θ and θ̇ at the N + 1 nodes (periodic: the last is the first).
    """

    h: jax.Array
    thrust: tuple
    slide_acc: tuple
    slide: jax.Array
    slide_vel: jax.Array
    theta: tuple
    omega: tuple
    theta_nodes: jax.Array
    omega_nodes: jax.Array


def _kinematics(p: Params, n_drive: int, n_recovery: int, model: Model) -> Kinematics:
    h, f = _grid(p, n_drive, n_recovery)
    if model == "baseline":
        zeros = jnp.zeros_like(h)
        nodes = (jnp.zeros(h.shape[0] + 1),) * 2
        stages = ((zeros, zeros),) * 4
    else:
        nodes, stages = _periodic_pitch(h, f, p)
    return Kinematics(
        h=h,
        thrust=tuple(fk[:, 0] for fk in f),
        slide_acc=tuple(fk[:, 3] for fk in f),
        slide=f[0][:, 1],
        slide_vel=f[0][:, 2],
        theta=tuple(st[0] for st in stages),
        omega=tuple(st[1] for st in stages),
        theta_nodes=nodes[0],
        omega_nodes=nodes[1],
    )


def kinematics(
    p: Params, *, n_drive: int = 32, n_recovery: int = 32, model: Model = "multibody"
) -> Kinematics:
    """``p``'s forcing and periodic pitch on the steady-state grid: what
    :func:`steady_state` solves before the surge. Pass it as ``steady_state(q,
    kinematics=...)`` for any ``q`` that differs from ``p`` only in drag (k_drag, α, β) to
    solve only the surge. Written for one boat; batch with ``jax.vmap``."""
    check_model(model)
    return _kinematics(p, n_drive, n_recovery, model)


class KinematicsBasis(eqx.Module):
    """Kinematics at every recovery blend and thrust level of one stroke timing, exactly, and
    near one drive fraction to first order.

    The thrust is linear in the peak force (:func:`~rowbayes.sim.thrust_scale`), the slide
    affine in the recovery blend, and the periodic pitch (a linear system driven by the slide)
    affine in the slide, so the kinematics at blend w are ``base + w · delta`` with ``base``
    solved at w = 0 and ``delta`` the change to w = 1, and the thrust scales with the peak
    force. With ``drive_derivative=True`` (:func:`kinematics_basis`) the basis also holds the
    first and second derivatives of ``base`` and ``delta`` in the drive fraction δ at its δ₀
    (central differences over ±0.03), and :meth:`at` adds their Taylor terms: a drive
    fraction within a few hundredths of δ₀ costs no pitch solve either (features within
    0.05 % of a direct solve at δ₀ ± 0.04 on the seed preset). Batch it over leading axes like
    Params.

    The terms are one array, each term's Kinematics flattened into a row, so that :meth:`at`
    is one contraction of the terms' coefficients with it. Its gradient in the blend, the
    drive fraction and the thrust is then one product, where a sum per field and term would
    be some hundred small kernels in a likelihood's gradient.
    """

    # [..., term, length]: base, delta (then ∂base/∂δ, ∂delta/∂δ, ½ ∂²base/∂δ², ½ ∂²delta/∂δ²)
    terms: jax.Array
    peak_force: jax.Array  # thrust_scale(p) [N] of the Params the basis was solved for
    drive0: jax.Array  # δ₀ [-], the drive fraction the basis was solved at
    layout: tuple = eqx.field(static=True)  # (treedef of a Kinematics, size of each leaf)

    @classmethod
    def from_terms(cls, terms: list[Kinematics], peak_force, drive0) -> KinematicsBasis:
        """The basis of the Kinematics ``terms`` [base, delta] or [base, delta, ∂base/∂δ,
        ∂delta/∂δ, ½ ∂²base/∂δ², ½ ∂²delta/∂δ²] (leaves with the same leading axes)."""
        leaves, treedef = jax.tree.flatten(terms[0])
        sizes = tuple(leaf.shape[-1] for leaf in leaves)
        rows = [jnp.concatenate(jax.tree.leaves(t), axis=-1) for t in terms]
        return cls(
            jnp.stack(rows, axis=-2), jnp.asarray(peak_force), jnp.asarray(drive0), (treedef, sizes)
        )

    def _unflatten(self, flat) -> Kinematics:
        treedef, sizes = self.layout
        cuts = np.cumsum(sizes)[:-1]
        return jax.tree.unflatten(treedef, jnp.split(flat, cuts, axis=-1))

    def term(self, i: int) -> Kinematics:
        """Term ``i`` as a Kinematics (0 base, 1 delta, 2–5 the drive fraction's terms)."""
        return self._unflatten(self.terms[..., i, :])

    @property
    def base(self) -> Kinematics:
        """The kinematics at recovery blend 0 (and the basis' thrust and drive fraction)."""
        return self.term(0)

    @property
    def delta(self) -> Kinematics:
        """The change of the kinematics from recovery blend 0 to 1."""
        return self.term(1)

    @property
    def drive_derivative(self) -> bool:
        """Whether the basis holds the drive fraction's Taylor terms."""
        return self.terms.shape[-2] == 6

    def at(self, p: Params) -> Kinematics:
        """The kinematics of ``p``, which must differ from the basis' Params only in α, β,
        k_drag, the recovery blend, the peak force and, if the basis has its derivatives, the
        drive fraction (none of this is checked)."""
        w = jnp.asarray(p.recovery_blend, dtype=self.terms.dtype)
        if not self.drive_derivative:
            scale = thrust_scale(p) / self.peak_force
            coef = [jnp.ones_like(w), w]
        else:  # the thrust's change with δ is in the drive terms (an impulse norm's too)
            scale = thrust_scale(replace(p, drive_fraction=self.drive0)) / self.peak_force
            e = p.drive_fraction - self.drive0
            coef = [jnp.ones_like(w), w, e, e * w, e * e, e * e * w]
        coef = jnp.stack(jnp.broadcast_arrays(*coef), axis=-1)  # [..., term]
        k = self._unflatten(jnp.einsum("...t,...tl->...l", coef, self.terms))
        scale = jnp.expand_dims(scale, -1)
        return dataclasses.replace(k, thrust=tuple(scale * F for F in k.thrust))


def kinematics_basis(
    p: Params,
    *,
    n_drive: int = 32,
    n_recovery: int = 32,
    model: Model = "multibody",
    drive_derivative: bool = False,
) -> KinematicsBasis:
    """The :class:`KinematicsBasis` of ``p``'s stroke timing, thrust shape and hull (two
    pitch solves, at recovery blend 0 and 1; with ``drive_derivative``, four more at δ₀ ± 0.03
    for the drive fraction's Taylor terms). Written for one boat; batch with ``jax.vmap``."""
    check_model(model)
    return _basis(p, n_drive, n_recovery, model, drive_derivative)


@partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _basis(
    p: Params, n_drive: int, n_recovery: int, model: Model, drive_derivative: bool
) -> KinematicsBasis:
    def both(d):  # both blends in one vectorized solve: one copy of the kinematics to compile
        return jax.vmap(
            lambda w: _kinematics(
                replace(p, recovery_blend=w, drive_fraction=d), n_drive, n_recovery, model
            )
        )(jnp.array([0.0, 1.0]))

    d0 = jnp.asarray(p.drive_fraction, dtype=float)

    def split(t):
        return jax.tree.map(lambda a: a[0], t), jax.tree.map(lambda a: a[1] - a[0], t)

    if not drive_derivative:
        return KinematicsBasis.from_terms(list(split(both(d0))), thrust_scale(p), d0)
    h = _DRIVE_STEP
    lo, mid, hi = (split(k) for k in _unstack(jax.vmap(both)(d0 + jnp.array([-h, 0.0, h]))))
    d1 = jax.tree.map(lambda a, b: (b - a) / (2 * h), lo, hi)
    d2 = jax.tree.map(lambda a, m, b: (a - 2 * m + b) / (2 * h * h), lo, mid, hi)
    return KinematicsBasis.from_terms([*mid, *d1, *d2], thrust_scale(p), d0)


_DRIVE_STEP = 0.03  # central-difference half-width in the drive fraction [-]


def _unstack(tree, n: int = 3):
    return [jax.tree.map(lambda a, i=i: a[i], tree) for i in range(n)]


def _surge_coefficients(kin: Kinematics, p: Params, model: Model):
    """v̇ = c − d v|v| at each RK4 stage: c = (F − m_crew s̈)/M, d = k_d aug/M, with F, the
    slide force m_crew s̈ and the drag augmentation: five 4-tuples of (N,) arrays (RK4's
    stages sit at each step's start, middle, middle and end)."""

    def stages(x):
        return x[0], x[1], x[1], x[2]

    F = stages(kin.thrust)
    if model == "baseline":
        one = jnp.ones_like(kin.h)
        aug = (one,) * 4
        slide = (jnp.zeros_like(kin.h),) * 4
    else:
        aug = tuple(map(lambda th, om: drag_augmentation(th, om, p), kin.theta, kin.omega))
        slide = tuple(p.m_crew * a for a in stages(kin.slide_acc))
    M = p.m_total
    c = tuple((f - sl) / M for f, sl in zip(F, slide, strict=True))
    d = tuple(p.k_drag * a / M for a in aug)
    return c, d, F, slide, aug


def _surge_end(v0, h, c, d):
    """v(T) from v(0) by RK4 with stage coefficients (the shooting map)."""

    def step(v, inp):
        hk, ck, dk = inp
        k1 = ck[0] - dk[0] * v * jnp.abs(v)
        v2 = v + 0.5 * hk * k1
        k2 = ck[1] - dk[1] * v2 * jnp.abs(v2)
        v3 = v + 0.5 * hk * k2
        k3 = ck[2] - dk[2] * v3 * jnp.abs(v3)
        v4 = v + hk * k3
        k4 = ck[3] - dk[3] * v4 * jnp.abs(v4)
        return v + (hk / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), None

    vT, _ = jax.lax.scan(step, v0, (h, c, d))
    return vT


def _newton(f, x0):
    """Scalar Newton iteration to |f(x)| < tol·|x| (derivative by forward-mode AD)."""

    def cond(state):
        x, r, i = state
        return (jnp.abs(r) > _NEWTON_TOL * jnp.maximum(jnp.abs(x), 1.0)) & (i < _NEWTON_MAXITER)

    def body(state):
        x, _, i = state
        r, dr = jax.jvp(f, (x,), (jnp.ones_like(x),))
        return x - r / dr, r, i + 1

    x, _, _ = jax.lax.while_loop(cond, body, (x0, jnp.full_like(x0, jnp.inf), 0))
    return x


def _surge_full(v0, h, c, d, F, slide, aug, p: Params):
    """Final pass from the periodic v(0): (v, x, E_in, E_drag, E_internal, W_dist) at nodes."""
    k = p.k_drag

    def rates(v, j, ck, dk, Fk, sk, ak):
        v_dot = ck[j] - dk[j] * v * jnp.abs(v)
        drag_power = k * ak[j] * v * v * jnp.abs(v)
        return jnp.stack(
            [
                v_dot,
                v,
                Fk[j] * v,
                drag_power,
                -sk[j] * v,
                drag_power * (ak[j] - 1.0) / ak[j],
            ]
        )

    def step(y, inp):
        hk, ck, dk, Fk, sk, ak = inp
        k1 = rates(y[0], 0, ck, dk, Fk, sk, ak)
        k2 = rates(y[0] + 0.5 * hk * k1[0], 1, ck, dk, Fk, sk, ak)
        k3 = rates(y[0] + 0.5 * hk * k2[0], 2, ck, dk, Fk, sk, ak)
        k4 = rates(y[0] + hk * k3[0], 3, ck, dk, Fk, sk, ak)
        y_next = y + (hk / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return y_next, y_next

    y0 = jnp.zeros(6).at[0].set(v0)
    _, ys = jax.lax.scan(step, y0, (h, c, d, F, slide, aug))
    return jnp.concatenate([y0[None], ys])


def _riccati_orbit(h, c, d, F, slide, aug, p: Params):
    """Periodic surge orbit from the linearised Riccati system (see module docstring).

    ``c``, ``d``, ``F``, ``slide``, ``aug``: RK4-stage 4-tuples of (N,) arrays
    (:func:`_surge_coefficients`). Returns the node speeds v (N + 1,), the integrals
    (x, E_in, E_drag, E_internal, W_dist) at the nodes (N + 1, 5), and whether the orbit
    stayed in v > 0, where v|v| = v² and the linearisation holds.
    """
    zero, one = jnp.zeros_like(h), jnp.ones_like(h)

    def A(j):  # the system matrix [[0, c], [d, 0]] at stage j of every step
        return (zero, c[j], d[j], zero)

    def eye_plus(scale, K):  # I + scale K
        return (one + scale * K[0], scale * K[1], scale * K[2], one + scale * K[3])

    # RK4 step matrix of (p, q)' = A (p, q): M = I + h/6 (K1 + 2 K2 + 2 K3 + K4)
    K1 = A(0)
    E1 = eye_plus(0.5 * h, K1)
    K2 = _mm(A(1), E1)
    E2 = eye_plus(0.5 * h, K2)
    K3 = _mm(A(2), E2)
    E3 = eye_plus(h, K3)
    K4 = _mm(A(3), E3)
    M = eye_plus(
        h / 6.0,
        tuple(a + 2.0 * b + 2.0 * c_ + e for a, b, c_, e in zip(K1, K2, K3, K4, strict=True)),
    )
    ident = (jnp.ones(()), jnp.zeros(()), jnp.zeros(()), jnp.ones(()))
    P = _prefix(lambda first, second: _mm(second, first), M, ident)  # each (N + 1,)

    # Dominant eigenvector (v0, 1) of the monodromy Φ, written to avoid cancellation:
    # v0 = (h + r)/Φ₁₀ = Φ₀₁/(r − h) with h = (Φ₀₀ − Φ₁₁)/2, r = √(h² + Φ₀₁Φ₁₀).
    phi = tuple(x[-1] for x in P)
    half = 0.5 * (phi[0] - phi[3])
    r = jnp.sqrt(half**2 + phi[1] * phi[2])
    v0 = jnp.where(
        half >= 0.0,
        (half + r) / phi[2],
        phi[1] / jnp.where(half >= 0.0, 1.0, r - half),
    )

    pn, qn = _mv(P, v0, 1.0)  # (N + 1,)
    y = (pn[:-1], qn[:-1])
    stages = [y, _mv(E1, *y), _mv(E2, *y), _mv(E3, *y)]  # (p, q) at RK4's stages
    vs = [ps / qs for ps, qs in stages]
    k = p.k_drag

    def integrands(v, f, sl, a):  # rates of (x, E_in, E_drag, E_internal, W_dist) at a stage
        drag_power = k * a * v**2 * jnp.abs(v)
        return v, f * v, drag_power, -sl * v, drag_power * (a - 1.0) / a

    rates = [integrands(*x) for x in zip(vs, F, slide, aug, strict=True)]
    steps = jnp.stack(
        [h / 6.0 * (r0 + 2.0 * r1 + 2.0 * r2 + r3) for r0, r1, r2, r3 in zip(*rates, strict=True)],
        axis=1,
    )  # (N, 5)
    totals = jnp.concatenate([jnp.zeros((1, 5)), jnp.cumsum(steps, axis=0)])
    valid = jnp.all(jnp.array([jnp.min(qs) for _, qs in stages] + [jnp.min(v) for v in vs]) > 0)
    return pn / qn, totals, valid


def _shooting_orbit(h, c, d, F, slide, aug, p: Params):
    """Periodic surge orbit by Newton shooting on the nonlinear RK4 (implicit gradients)."""
    v_guess = jnp.sqrt(jnp.maximum(jnp.sum(h * c[0]), 1e-12) / jnp.sum(h * d[0]))
    v0 = jax.lax.custom_root(
        lambda v: _surge_end(v, h, c, d) - v,
        v_guess,
        _newton,
        lambda g, y: y / g(jnp.ones_like(y)),
    )
    ys = _surge_full(v0, h, c, d, F, slide, aug, p)
    converged = jnp.abs(ys[-1, 0] - ys[0, 0]) <= 1e-9 * jnp.maximum(jnp.abs(ys[0, 0]), 1.0)
    return ys[:, 0], ys[:, 1:], converged


_METHODS = {"riccati": _riccati_orbit, "shooting": _shooting_orbit}


def steady_state(
    p: Params,
    *,
    n_drive: int = 32,
    n_recovery: int = 32,
    model: Model = "multibody",
    method: str = "riccati",
    kinematics: Kinematics | None = None,
) -> Stroke:
    """The periodic steady-state stroke of ``p``.

    Written for one boat; batch with ``jax.vmap`` (over a Params whose leaves carry a leading
    axis, or over a function that builds Params from arrays). Differentiable: the Riccati
    method's orbit is in closed form; the shooting method's gradients use the implicit function
    theorem.

    Parameters
    ----------
    p : Params
    n_drive, n_recovery : int
        RK4 steps on the drive and on the recovery.
    model : ``"baseline"`` or ``"multibody"``
    method : ``"riccati"`` (default; needs v > 0 throughout, reported in ``Stroke.valid``) or
        ``"shooting"`` (Newton on the nonlinear RK4 map).
    kinematics : Kinematics, optional
        ``p``'s forcing and periodic pitch on this grid and for this ``model``, precomputed
        (``KinematicsBasis.at(p)``); by default solved from ``p``. Only the surge is then
        solved here.

    Returns
    -------
    Stroke
    """
    check_model(model)
    if method not in _METHODS:
        raise ValueError(f"method={method!r} must be one of {', '.join(_METHODS)}")
    if n_drive < 4 or n_recovery < 4:
        raise ValueError(f"n_drive={n_drive} and n_recovery={n_recovery} must be at least 4")
    if kinematics is not None and kinematics.h.shape[-1] != n_drive + n_recovery:
        raise ValueError(
            f"kinematics has {kinematics.h.shape[-1]} steps, not n_drive + n_recovery = "
            f"{n_drive + n_recovery}"
        )
    return _steady_state(p, n_drive, n_recovery, model, method, kinematics)


@partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _steady_state(
    p: Params, n_drive: int, n_recovery: int, model: Model, method: str, kin: Kinematics | None
) -> Stroke:
    T, d = p.period, p.drive_fraction
    if kin is None:
        kin = _kinematics(p, n_drive, n_recovery, model)
    h = kin.h
    c, dcoef, F, slide, aug = _surge_coefficients(kin, p, model)
    # Materialise the surge coefficients (and, through the barrier's AD rules, their tangents
    # and cotangents): otherwise XLA fuses their element-wise chain into every per-parameter
    # reduction of the gradient and recomputes it there (timings in benchmarks/LOG.md).
    c, dcoef = jax.lax.optimization_barrier((c, dcoef))
    v_nodes, totals, valid = _METHODS[method](h, c, dcoef, F, slide, aug, p)

    # Node values (the first stage of each step is its start node); close the orbit with node 0.
    def close(x):
        return jnp.concatenate([x, x[:1]])

    theta, omega = kin.theta_nodes, kin.omega_nodes
    s, s_dot = close(kin.slide), close(kin.slide_vel)
    s_ddot, F_n = close(kin.slide_acc[0]), close(kin.thrust[0])
    aug_n = close(aug[0])
    v = v_nodes
    drag = p.k_drag * aug_n * v * jnp.abs(v)

    # One-sided limits from before each node (the end stage of the previous step): thrust and
    # slide acceleration may jump at catch and finish, and so may the surge acceleration.
    def before(x):  # node k <- end of step k - 1 (periodic at 0)
        return jnp.concatenate([x[-1:], x])

    F_left, sdd_left = before(kin.thrust[2]), before(kin.slide_acc[2])
    if model == "baseline":
        a = (F_n - drag) / p.m_total
        a_left = (F_left - drag) / p.m_total
        omega_dot = jnp.zeros_like(v)
    else:
        a = (F_n - drag - p.m_crew * s_ddot) / p.m_total
        a_left = (F_left - drag - p.m_crew * sdd_left) / p.m_total
        omega_dot = (p.k_trim * (s - 0.5 * p.s_max) - p.k_theta * theta - p.c_theta * omega) / p.Iyy
    t = jnp.cumsum(jnp.concatenate([jnp.zeros(1), h]))
    residual = jnp.maximum(
        jnp.abs(v_nodes[-1] - v_nodes[0]),
        jnp.maximum(jnp.abs(theta[-1] - theta[0]), jnp.abs(omega[-1] - omega[0])),
    )
    return Stroke(
        t=t,
        phase=t / T,
        v=v,
        a=a,
        a_left=a_left,
        theta=theta,
        omega=omega,
        omega_dot=omega_dot,
        s=s,
        s_dot=s_dot,
        s_ddot=s_ddot,
        F_thrust=F_n,
        F_drag=drag,
        x=totals[:, 0],
        E_in=totals[:, 1],
        E_drag=totals[:, 2],
        E_internal=totals[:, 3],
        W_dist=totals[:, 4],
        period=jnp.asarray(T),
        drive_fraction=jnp.asarray(d),
        residual=residual,
        valid=valid,
        m_total=jnp.asarray(p.m_total),
        n_drive=n_drive,
    )
