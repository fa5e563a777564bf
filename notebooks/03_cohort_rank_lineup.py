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
# # A cohort from sensor files to rank probabilities and a lineup
#
# Six athletes' raw hull-IMU sessions (the sample cohort shipped inside the package, simulated
# with known technique parameters and the paper's mock-real sensor corruption) are analyzed,
# fitted with the hierarchical model for hull IMU (`seed_hull_imu`), ranked on seconds lost per
# 2000 m to disturbance, and put into the best double-sculled four. The point is what the
# output says when the sensors cannot tell: with hull IMU alone, α and β are the prior's, so
# the ranking is near uniform and the output says so. Set `ROWBAYES_QUICK=1` for the small
# settings the test suite runs with.

# %%
import os

# four CPU devices before JAX starts, so that four chains run in parallel (as `rowbayes fit`
# does); on one device they are vectorized, which compiles twice as long
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from rowbayes import sample_data  # noqa: E402
from rowbayes.decide import format_lineups, format_ranking, lineup_table, rank_table  # noqa: E402
from rowbayes.infer import fit_table, format_gate, load_model_spec  # noqa: E402
from rowbayes.pipeline import analyze_files  # noqa: E402

QUICK = os.environ.get("ROWBAYES_QUICK") == "1"
DATA = sample_data()  # the sample data and configs shipped in the package

# %% [markdown]
# ## Sensor files → features
# One Parquet file per athlete; the athlete id is the file name. The sessions start from rest,
# so the strokes of the first 10 s are dropped.

# %%
paths = sorted((DATA / "samples" / "demo_cohort").glob("*.parquet"))
table, reports = analyze_files(paths, skip_start=10.0)
print(table.groupby("athlete_id")[["stroke_rate_spm", "drive_fraction", "check_area"]].mean())
truth = pd.read_csv(DATA / "samples" / "demo_cohort_truth.csv").set_index("athlete_id")

# %% [markdown]
# ## The fit, with each parameter's verdict
# The summary's `verdict` says whether the strokes measured a parameter (`identified`, `weak`)
# or the prior speaks (`prior`, `fragile`).

# %%
spec = load_model_spec(DATA / "models" / "seed_hull_imu.toml")
draws = 150 if QUICK else 1000
fit = fit_table(table, spec, chains=4, draws=draws, warmup=draws, progress=False)
print(format_gate(fit.gate))
s = fit.summary[fit.summary.athlete != ""]
s = s.assign(
    truth=[truth.at[a, p] if p in truth else np.nan for p, a in zip(s.parameter, s.athlete)]
)
print(s[["parameter", "athlete", "mean", "q05", "q95", "truth", "verdict"]].to_string(index=False))
blend = s[s.parameter == "recovery_blend"]
fig, ax = plt.subplots(figsize=(5, 3))
ax.errorbar(blend.truth, blend["mean"], yerr=[blend["mean"] - blend.q05, blend.q95 - blend["mean"]],
            fmt="o")  # fmt: skip
ax.plot([0, 1], [0, 1], "k--", lw=0.8)
ax.set(xlabel="true recovery blend", ylabel="posterior mean, 90 % interval")
assert set(s[s.parameter == "alpha"].verdict) <= {"prior", "fragile"}  # hull IMU: not measured
assert (s[s.parameter == "recovery_blend"].verdict != "prior").sum() >= 4  # the blend is

# %% [markdown]
# ## Rank probabilities instead of a point index
# Every posterior draw ranks the athletes on seconds lost per 2000 m (the simulator at a shared
# reference rate and thrust, the athlete's parameters against the same athlete without pitch
# drag). The rank matrix P(rank = k), the 90 % set for rank 1 and the rankability say how sure
# the ranking is; the NOTE says why it is not.

# %%
ranked = rank_table(fit.tree)
print(format_ranking(ranked))
r = ranked.ranking
fig, ax = plt.subplots(figsize=(5, 3.5))
im = ax.imshow(r.rank_prob, vmin=0, vmax=1, cmap="viridis")
ax.set(xticks=range(r.n), xticklabels=range(1, r.n + 1), yticks=range(r.n),
       yticklabels=r.athletes, xlabel="rank", ylabel="athlete")  # fmt: skip
fig.colorbar(im, label="P(rank)")
np.testing.assert_allclose(r.rank_prob.sum(axis=0), 1.0)
np.testing.assert_allclose(r.rank_prob.sum(axis=1), 1.0)
assert any("do not measure" in note for note in ranked.notes)
assert r.rankability < 0.2  # the honest answer: these sensors cannot tell the athletes apart

# %% [markdown]
# ## The best quad under uncertainty
# Every feasible crew and seat order is scored by its predicted 2000 m time on the posterior's
# draws: the expected time, P(best) and the expected regret (seconds lost against the best
# lineup of each draw).

# %%
lineups = lineup_table(fit.tree, "4x", top=5)
print(format_lineups(lineups))
t = lineups.table
assert t.p_best.sum() <= 1.0 + 1e-9 and (np.diff(t.expected_time_s) >= 0).all()
