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
# # What the sensors can identify, before the next session is recorded
#
# The local identifiability study of `rowbayes design identifiability`: at draws of one
# athlete from the prior, with the stroke rates and counts of the shipped seed cohort, the
# Fisher information of each sensor set's features (JAX Jacobians of the steady-state
# simulator and the feature map, the noise and the error budget's offsets as the likelihood's
# spread) gives each parameter's predicted posterior sd against its prior sd, and a verdict in
# words. Set `ROWBAYES_QUICK=1` for the small settings the test suite runs with.

# %%
import os
import tempfile
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from rowbayes import sample_data  # noqa: E402
from rowbayes.infer import load_model_spec  # noqa: E402
from rowbayes.study import StudyFolder, identifiability_study  # noqa: E402

QUICK = os.environ.get("ROWBAYES_QUICK") == "1"
DATA = sample_data()  # the sample data and configs shipped in the package

# %% [markdown]
# ## The study on the seed cohort's design
# The hull-IMU config on the shipped seed cohort's table (36 athletes' stroke rates and
# counts, hull IMU only). A table with GPS speed or oarlock power columns adds those sensor
# sets to the study (`rowbayes design identifiability --sensors ...`); this one has neither,
# so the study says what hull IMU can tell.

# %%
spec = load_model_spec(DATA / "models" / "seed_hull_imu.toml")
table = pd.read_csv(DATA / "samples" / "seed_cohort_features.csv", dtype={"athlete_id": str})
if QUICK:  # a third of the athletes: the same sensors, fewer strokes to read
    table = table[table.athlete_id.isin(sorted(table.athlete_id.unique())[::3])]
out = Path(tempfile.mkdtemp()) / "identifiability"
text = identifiability_study(spec, table, StudyFolder(out, "identifiability", {}), progress=False)
print(text)
ident = pd.read_csv(out / "identifiability.csv")

# %% [markdown]
# ## Predicted posterior sd / prior sd, per parameter
# Near 1 the prior speaks; the verdict says it in words, and the floor column what unlimited
# strokes of one session would reach (the error budget's offsets do not average away).

# %%
config = ident[ident.sensors == "config"].set_index("parameter")
fig, ax = plt.subplots(figsize=(6, 3))
ax.barh(config.index, config.sd_ratio, label="this design")
ax.plot(config.sd_ratio_floor, config.index, "k|", ms=14, label="unlimited strokes")
ax.axvline(1.0, c="k", lw=0.8)
ax.set(xlabel="predicted posterior sd / prior sd")
ax.legend()
plt.tight_layout()
print(
    config[
        ["verdict", "sd_ratio", "sd_ratio_floor", "strokes_for_half", "most_telling"]
    ].to_string()
)
# hull IMU does not measure pitch drag: alpha and beta are the prior's; the drive fraction,
# read from the acceleration's catch and finish, is measured
assert config.verdict["alpha"] in ("prior", "fragile") and config.verdict["beta"] in (
    "prior",
    "fragile",
)
assert config.verdict["drive_fraction"] == "identified"
# more strokes never make a parameter less certain
assert (config.sd_ratio_floor <= config.sd_ratio + 1e-9).all()
