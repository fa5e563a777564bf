# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # A tour of the rowbayes simulator
#
# The seed paper's thrust–drag and multibody models, run two ways: a transient from rest (the
# paper's figures) and the periodic steady state that inference uses. Set
# `ROWBAYES_QUICK=1` for the small settings the test suite runs with.

# %%
import os

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rowbayes.sim import preset, replace, simulate, steady_state, synthetic_imu  # noqa: E402

QUICK = os.environ.get("ROWBAYES_QUICK") == "1"

# %% [markdown]
# ## An eight at race pace, from rest
# The transient settles onto the periodic orbit within a few strokes; the steady state is that
# orbit, solved directly.

# %%
p = preset("8+")
tr = simulate(p, duration=8.0 if QUICK else 20.0, dt=2e-3)
st = steady_state(p)
print(f"steady mean speed {float(st.v_mean):.3f} m/s, 2 km in {2000 / float(st.v_mean):.0f} s")
print(f"pitch peak-to-peak {np.degrees(float(jnp.ptp(st.theta))):.2f} deg")
fig, ax = plt.subplots()
ax.plot(tr.t, tr.v, label="from rest")
ax.axhline(float(st.v_mean), ls="--", c="k", label="steady mean")
ax.set(xlabel="t (s)", ylabel="v (m/s)")
ax.legend()

# %% [markdown]
# ## The energy budget of one steady stroke
# Thrust work plus the slide's internal work is dissipated by drag; W_dist is the part due to
# pitch-augmented drag (eq. 18).

# %%
E_in, E_drag, E_int, W = (float(x[-1]) for x in (st.E_in, st.E_drag, st.E_internal, st.W_dist))
print(f"E_in {E_in:.0f} J + E_internal {E_int:.0f} J = E_drag {E_drag:.0f} J")
print(f"disturbance work {W:.1f} J = {100 * W / E_in:.2f} % of E_in")
assert abs(E_in + E_int - E_drag) < 1e-6 * E_in

# %% [markdown]
# ## Athletes in a batch, with gradients
# Write for one boat, vmap over athletes; differentiate through the periodic solution.

# %%
n = 8 if QUICK else 64
alphas = jnp.linspace(0.0, 400.0, n)
v_mean = jax.vmap(lambda a: steady_state(replace(p, alpha=a)).v_mean)(alphas)
dv_dalpha = jax.grad(lambda a: steady_state(replace(p, alpha=a)).v_mean)(200.0)
print(f"d v_mean / d alpha at 200: {float(dv_dalpha):.3e} m/s per rad^-2")
fig, ax = plt.subplots()
ax.plot(alphas, v_mean)
ax.set(xlabel=r"$\alpha$ (rad$^{-2}$)", ylabel="mean speed (m/s)")

# %% [markdown]
# ## What a hull IMU sees
# FLU sensor frame, specific force: az ≈ +9.81 m/s² at rest; gy = −pitch rate.

# %%
imu = synthetic_imu(st, p)
print(
    f"az mean {float(jnp.mean(imu['az'])):.3f} m/s^2, gy = -omega: "
    f"{bool(jnp.allclose(imu['gy'], -st.omega))}"
)
