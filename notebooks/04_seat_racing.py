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
# # Seat racing as evidence
#
# The shipped example: a sweep squad of 8 ports and 8 starboards racing coxless fours over
# 1500 m, crews reshuffled and swapped between pieces, with wind and fatigue changing from
# piece to piece. The classic matrix and one-swap methods give point rankings; the additive
# model gives each athlete's effect in seconds per 2000 m with its uncertainty, per side,
# with each piece's conditions absorbed. Then: which swap to row next. The example was
# simulated with known effects, so the answers can be checked. Set `ROWBAYES_QUICK=1` for the
# small settings the test suite runs with.

# %%
import os

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from rowbayes import sample_data  # noqa: E402
from rowbayes.decide import format_plan, format_seatrace, plan_seatrace, seatrace_table  # noqa: E402
from rowbayes.io import read_pieces  # noqa: E402

QUICK = os.environ.get("ROWBAYES_QUICK") == "1"
SAMPLES = sample_data("samples")  # the sample data shipped in the package

# %% [markdown]
# ## The pieces and the posterior
# One row per boat per piece; the sides table says who rows port and who starboard, and the
# ranking is per side (a port is never compared with a starboard for a seat).

# %%
sides_table = pd.read_csv(SAMPLES / "seatrace_example_sides.csv", dtype=str)
sides = dict(zip(sides_table.athlete_id, sides_table.side, strict=True))
pieces = read_pieces(SAMPLES / "seatrace_example.csv", squad=sides)
draws = 300 if QUICK else 1000
result = seatrace_table(pieces, sides, top_k=2, draws=draws, warmup=draws)
print(format_seatrace(result))

# %% [markdown]
# ## Against the truth the example was simulated with
# Each athlete's posterior mean effect and 90 % interval against the true effect, and how
# many intervals cover it.

# %%
truth = pd.read_csv(SAMPLES / "seatrace_example_truth.csv", dtype={"athlete_id": str})
e = result.effects.merge(truth, on="athlete_id")
covered = int(((e.effect_q05_s <= e.effect_s) & (e.effect_s <= e.effect_q95_s)).sum())
print(f"90 % intervals covering the true effect: {covered} of {len(e)}")
fig, ax = plt.subplots(figsize=(5, 4))
ax.errorbar(
    e.effect_s,
    e.effect_mean_s,
    yerr=[e.effect_mean_s - e.effect_q05_s, e.effect_q95_s - e.effect_mean_s],
    fmt="o",
)
lim = [e.effect_s.min() - 1, e.effect_s.max() + 1]
ax.plot(lim, lim, "k--", lw=0.8)
ax.set(xlabel="true effect (s / 2000 m)", ylabel="posterior mean, 90 % interval")
# 16 athletes at 90 %: fewer than 10 covered has probability 0.05 % for calibrated intervals
assert covered >= 10, covered
# the posterior orders the athletes as the truth does, far from a coin toss
rho = np.corrcoef(e.effect_s, e.effect_mean_s)[0, 1]
assert rho > 0.7, rho

# %% [markdown]
# ## The next piece
# Of all the swaps of an athlete in contention for the top two per side (and re-rowing as a
# control), the one that most raises the probability of choosing the right crew, by
# preposterior simulation.

# %%
plan = plan_seatrace(result.fit, pieces, sides, top_k=2, replicates=500 if QUICK else 4000)
print(format_plan(plan))
best = plan.table[plan.table["rank"] == 1].iloc[0]
assert best.p_correct_after >= best.p_correct_before - 3 * best.gain_mcse
