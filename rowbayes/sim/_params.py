"""Boat, crew and stroke parameters as one validated, frozen pytree."""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import equinox as eqx
import jax
import numpy as np

__all__ = ["Params", "replace", "PARAM_RANGES", "ALIASES"]

ThrustKind = Literal["square", "sine", "beta"]
ThrustNorm = Literal["peak", "impulse"]
RecoveryShape = Literal["cosine", "poly", "blend"]
DragLaw = Literal["quadratic", "abs"]

_INF = math.inf

#: Allowed range of every numeric parameter: (low, high, low_inclusive, high_inclusive).
PARAM_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "m_hull": (0.0, _INF, False, False),
    "m_crew": (0.0, _INF, True, False),
    "k_drag": (0.0, _INF, False, False),
    "stroke_rate_spm": (5.0, 80.0, True, True),
    "drive_fraction": (0.0, 1.0, False, False),
    "F_peak": (0.0, _INF, False, False),
    "impulse": (0.0, _INF, False, False),
    "sine_gamma": (0.0, _INF, False, False),
    "beta_a": (1.0, _INF, False, False),
    "beta_b": (1.0, _INF, False, False),
    "s_max": (0.0, 2.0, True, True),
    "recovery_blend": (-1.0, 2.0, True, True),
    "Iyy": (0.0, _INF, False, False),
    "k_theta": (0.0, _INF, False, False),
    "c_theta": (0.0, _INF, True, False),
    "k_trim": (-_INF, _INF, False, False),
    "alpha": (0.0, _INF, True, False),
    "beta": (0.0, _INF, True, False),
    "imu_x": (-_INF, _INF, False, False),
    "imu_z": (-_INF, _INF, False, False),
}

_CHOICES = {
    "thrust_kind": ("square", "sine", "beta"),
    "thrust_norm": ("peak", "impulse"),
    "recovery_shape": ("cosine", "poly", "blend"),
    "drag_law": ("quadratic", "abs"),
}

#: Names used by the seed listing (``MultibodyParams``) that map onto ours.
ALIASES = {"alpha_pitch": "alpha", "beta_pitchrate": "beta", "m_total": None}


def _range_text(lo, hi, lo_inc, hi_inc) -> str:
    left = "[" if lo_inc else "("
    right = "]" if hi_inc else ")"
    return f"{left}{lo:g}, {hi:g}{right}"


def _check(name: str, value) -> None:
    if isinstance(value, jax.core.Tracer):
        return  # inside jit/vmap/grad: validated where the concrete values were built
    arr = np.asarray(value, dtype=float)
    lo, hi, lo_inc, hi_inc = PARAM_RANGES[name]
    ok = np.isfinite(arr)
    ok &= (arr >= lo) if lo_inc else (arr > lo)
    ok &= (arr <= hi) if hi_inc else (arr < hi)
    if not np.all(ok):
        bad = float(arr[~ok].ravel()[0])
        raise ValueError(
            f"parameter {name}={bad:g} is outside its range {_range_text(lo, hi, lo_inc, hi_inc)}"
        )


class Params(eqx.Module):
    """Parameters of the seed's baseline and multibody rowing models (Parts I–II).

    Every numeric field may be a float or, for batched use, an array; they are checked against
    :data:`PARAM_RANGES` at construction (outside ``jit``) and a value out of range raises a
    ``ValueError`` naming the parameter and its range.

    Attributes
    ----------
    m_hull : hull, rigging and the non-moving part of the crew [kg] (seed ``m_hull``).
    m_crew : crew mass moving on the slide [kg]; total mass M = m_hull + m_crew (eq. 13).
    k_drag : effective quadratic drag coefficient k_d [N s² m⁻²] (eq. 3).
    stroke_rate_spm : stroke rate [strokes/min]; period T = 60 / rate [s].
    drive_fraction : drive duration / T, δ ∈ (0, 1) [-].
    F_peak : thrust scale [N]: the peak force of the drive shape (``thrust_norm="peak"``).
    impulse : thrust impulse per stroke [N s], used instead of F_peak when
        ``thrust_norm="impulse"`` (appendix eq. 3), so that shapes compare at equal impulse.
    sine_gamma : exponent γ of the sine^γ drive shape [-].
    beta_a, beta_b : Beta(a, b) drive-shape exponents, a, b > 1 (eq. 5) [-].
    s_max : slide travel of the crew centre of mass [m].
    recovery_blend : weight w of the quintic recovery in the ``blend`` shape, 0 = cosine,
        1 = quintic smoothstep [-]. Values in [−1, 2] extrapolate the family linearly, so a
        model may put an athlete at either end as an interior point: the slide stays monotone
        for w ≤ 1 (down to w ≈ −5) and for w > 1 overshoots its ends near the catch and finish
        by 1.9e-5 (w = 1.1), 1.5e-3 (w = 1.5) and 7.4e-3 (w = 2) of ``s_max``.
    Iyy : pitch inertia I_θ [kg m²] (eq. 14).
    k_theta : pitch restoring stiffness k_θ [N m rad⁻¹].
    c_theta : pitch damping c_θ [N m s rad⁻¹].
    k_trim : pitch moment per metre of slide offset from mid-slide [N m m⁻¹]
        (the listing's form of eq. 15: τ = k_trim (s − s_max / 2)).
    alpha : pitch drag augmentation α [rad⁻²] (``drag_law="quadratic"``, eq. 16) or [rad⁻¹]
        (``drag_law="abs"``, the extended appendix's k_d (1 + α|θ|)).
    beta : pitch-rate drag augmentation β [s² rad⁻²] (eq. 16; unused by the ``abs`` law).
    imu_x, imu_z : hull-IMU position forward of / above the pitch axis [m].
    thrust_kind : ``"square"``, ``"sine"`` or ``"beta"`` drive force shape (eqs. 4–5).
    thrust_norm : ``"peak"`` (F_peak is the shape's maximum, as in the listing) or
        ``"impulse"`` (``impulse`` is the impulse per stroke).
    recovery_shape : ``"cosine"``, ``"poly"`` (quintic) or ``"blend"`` slide recovery.
    drag_law : ``"quadratic"`` (1 + αθ² + βθ̇², eq. 16) or ``"abs"`` (1 + α|θ|).
    """

    m_hull: float = 250.0
    m_crew: float = 500.0
    k_drag: float = 40.0
    stroke_rate_spm: float = 30.0
    drive_fraction: float = 0.45
    F_peak: float = 3000.0
    impulse: float = 1500.0
    sine_gamma: float = 2.0
    beta_a: float = 2.5
    beta_b: float = 3.0
    s_max: float = 0.85
    recovery_blend: float = 0.0
    Iyy: float = 1200.0
    k_theta: float = 5.0e4
    c_theta: float = 2.5e3
    k_trim: float = 1.8e4
    alpha: float = 2.5
    beta: float = 0.15
    imu_x: float = 0.0
    imu_z: float = 0.25
    thrust_kind: ThrustKind = eqx.field(default="beta", static=True)
    thrust_norm: ThrustNorm = eqx.field(default="peak", static=True)
    recovery_shape: RecoveryShape = eqx.field(default="cosine", static=True)
    drag_law: DragLaw = eqx.field(default="quadratic", static=True)

    def __check_init__(self):
        for name in PARAM_RANGES:
            _check(name, getattr(self, name))
        for name, choices in _CHOICES.items():
            if getattr(self, name) not in choices:
                raise ValueError(
                    f"parameter {name}={getattr(self, name)!r} must be one of {', '.join(choices)}"
                )

    @property
    def period(self):
        """Stroke period T [s]."""
        return 60.0 / self.stroke_rate_spm

    @property
    def m_total(self):
        """Total mass M = m_hull + m_crew [kg]."""
        return self.m_hull + self.m_crew


def replace(params: Params, **changes) -> Params:
    """A copy of ``params`` with some fields changed (validated like the constructor).

    Seed-listing names (``alpha_pitch``, ``beta_pitchrate``) are accepted as aliases; an unknown
    name raises ``ValueError`` listing the valid ones.

    >>> replace(Params(), alpha_pitch=1.0).alpha
    1.0
    """
    fields = {f.name for f in dataclasses.fields(Params)}
    out = {}
    for name, value in changes.items():
        target = ALIASES.get(name, name)
        if target is None or target not in fields:
            raise ValueError(
                f"unknown parameter {name!r}; valid parameters: {', '.join(sorted(fields))}"
            )
        out[target] = value
    return dataclasses.replace(params, **out)
