"""rowbayes reproduces the seed's own numpy listing (tests/seed_listing.py) where the maths is
the same: same grid, same forcing evaluation (``stages="listing"``), same RK4."""

from types import SimpleNamespace

import numpy as np
import pytest
import seed_listing

from rowbayes.sim import preset, replace, simulate, synthetic_imu


def _ours(mp: seed_listing.MultibodyParams):
    """The same parameters as a rowbayes Params."""
    return replace(
        preset("seed"),
        m_hull=mp.m_hull,
        m_crew=mp.m_crew,
        k_drag=mp.k_drag,
        stroke_rate_spm=mp.stroke_rate_spm,
        drive_fraction=mp.drive_fraction,
        thrust_kind=mp.thrust_kind,
        F_peak=mp.F_peak,
        sine_gamma=mp.sine_gamma,
        beta_a=mp.beta_a,
        beta_b=mp.beta_b,
        s_max=mp.s_max,
        recovery_shape=mp.recovery_shape,
        recovery_blend=mp.recovery_blend,
        Iyy=mp.Iyy,
        k_theta=mp.k_theta,
        c_theta=mp.c_theta,
        k_trim=mp.k_trim,
        alpha_pitch=mp.alpha_pitch,
        beta_pitchrate=mp.beta_pitchrate,
        imu_x=mp.imu_x,
        imu_z=mp.imu_z,
    )


CASES = {
    "listing defaults": seed_listing.MultibodyParams(),
    "run_all figures": seed_listing.run_all_multibody_params(),
    "sine thrust, poly recovery": seed_listing.MultibodyParams(
        thrust_kind="sine", recovery_shape="poly"
    ),
    "square thrust": seed_listing.MultibodyParams(thrust_kind="square", imu_x=1.5),
}


@pytest.fixture(scope="module", params=list(CASES))
def pair(request):
    mp = CASES[request.param]
    ref = seed_listing.simulate_multibody(mp, t_end=6.0, dt=4e-3)
    ours = simulate(_ours(mp), 6.0, 4e-3, stages="listing")
    return mp, ref, ours


def _rounding(n_steps: int, scale: float) -> float:
    """Bound on two float64 runs of one scheme that differ only in rounding: one rounding error
    per step, accumulated linearly, with a 10x margin for reordered operations (the measured
    difference is below 5e-15 of the signal's maximum over 1500 steps)."""
    return 10 * n_steps * np.finfo(float).eps * scale


def test_multibody_trajectory_matches_the_listing(pair):
    _, ref, ours = pair
    n_steps = ref["t"].size - 1
    for name in ("v", "theta", "omega", "s", "s_dot", "s_ddot", "F_thrust", "F_drag"):
        atol = _rounding(n_steps, np.max(np.abs(ref[name])))
        np.testing.assert_allclose(getattr(ours, name), ref[name], rtol=0, atol=atol, err_msg=name)


def test_seed_imu_convention_matches_the_listing(pair):
    """Same formula; the listing differentiates with np.gradient, so feed it ours the same way."""
    mp, ref, ours = pair
    dt = 4e-3
    motion = SimpleNamespace(
        t=ours.t,
        a=np.gradient(np.asarray(ours.v), dt),
        theta=ours.theta,
        omega=ours.omega,
        omega_dot=np.gradient(np.asarray(ours.omega), dt),
    )
    imu = synthetic_imu(motion, _ours(mp), convention="seed")
    for name in ("ax", "az", "gy"):
        np.testing.assert_allclose(imu[name], ref["imu"][name], rtol=1e-6, atol=1e-6, err_msg=name)


def test_baseline_matches_the_listing():
    bp = seed_listing.run_all_baseline_params()
    ref = seed_listing.simulate_baseline(bp, t_end=8.0, dt=2e-3)
    p = replace(
        preset("seed"),
        m_hull=250.0,
        m_crew=bp.m_total - 250.0,
        k_drag=bp.k_drag,
        F_peak=bp.F_peak,
        beta_a=bp.beta_a,
        beta_b=bp.beta_b,
    )
    ours = simulate(p, 8.0, 2e-3, model="baseline", stages="listing")
    n_steps = ref["t"].size - 1
    for name in ("v", "F_thrust"):
        atol = _rounding(n_steps, np.max(np.abs(ref[name])))
        np.testing.assert_allclose(getattr(ours, name), ref[name], rtol=0, atol=atol, err_msg=name)
    # the listing integrates energy with a rectangle rule; ours with RK4: close, not equal
    np.testing.assert_allclose(ours.E_in[-1], ref["E_in"][-1], rtol=2e-3)
