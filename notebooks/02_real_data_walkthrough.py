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
# # Real data: a Quiske export and a raw hull-IMU session, from file to what they can tell
#
# Two files shipped inside the package: a real Quiske per-stroke export (phone accelerometer
# curves and GPS speed, no gyroscope) and a synthetic raw hull-IMU session with the paper's
# mock-real corruption. Each is read and cleaned by the pipeline, its strokes segmented and
# turned into features; the Quiske strokes are then fitted with the config made for what a
# phone measures (`single_phone_gps`), and the posterior predictive is checked against the
# measured strokes. Set `ROWBAYES_QUICK=1` for the small settings the test suite runs with.

# %%
import os

# four CPU devices before JAX starts, so that four chains run in parallel (as `rowbayes fit`
# does); on one device they are vectorized, which compiles twice as long
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rowbayes import sample_data  # noqa: E402
from rowbayes.infer import (  # noqa: E402
    fit_table,
    format_gate,
    load_model_spec,
    not_measured,
    predictive_checks,
)
from rowbayes.pipeline import analyze_file  # noqa: E402

QUICK = os.environ.get("ROWBAYES_QUICK") == "1"
DATA = sample_data()  # the sample data and configs shipped in the package
SAMPLES, MODELS = DATA / "samples", DATA / "models"

# %% [markdown]
# ## A raw hull-IMU session (synthetic, with real sensors' errors)
# 100 Hz accelerometer and gyroscope in the sensor's frame. The pipeline removes the static
# bias, aligns the sensor to the hull, finds the catches and finishes and computes each
# stroke's features; its report says what it cleaned and flagged.

# %%
imu, report = analyze_file(SAMPLES / "synthetic_session_A01.csv")
print({k: v for k, v in report.items() if k.startswith(("strokes", "flag_", "direction"))})
print(imu[["stroke_rate_spm", "drive_fraction", "check_area", "recovery_pitch_rms"]].describe())
fig, ax = plt.subplots(1, 2, figsize=(9, 3))
ax[0].plot(imu.t_start, imu.drive_fraction, ".")
ax[0].set(xlabel="t (s)", ylabel="drive fraction")
ax[1].plot(imu.t_start, np.degrees(imu.recovery_pitch_rms), ".")
ax[1].set(xlabel="t (s)", ylabel="recovery pitch rms (deg)")
fig.tight_layout()
# the session rows at 38 spm (the synthetic 8+ preset's rate); a gyroscope gives pitch
assert len(imu) > 50 and abs(imu.stroke_rate_spm.median() - 38.0) < 1.0
assert imu.recovery_pitch_rms.notna().all()

# %% [markdown]
# ## A real Quiske export
# One row per stroke with the acceleration curve sampled over the stroke, and GPS speed. There
# is no gyroscope, so the pitch features are missing (NaN), not zero: a model that observed
# them would be told nothing, and the config for a phone does not observe them.

# %%
quiske, qreport = analyze_file(SAMPLES / "rowingdata" / "quiske_per_stroke_new.csv")
print(f"{len(quiske)} strokes, {qreport.get('flag_no_finish', 0)} without a detected finish")
cols = ["stroke_rate_spm", "drive_fraction", "check_area", "gps_speed", "recovery_pitch_rms"]
print(quiske[cols].describe().loc[["count", "mean", "std"]])
assert quiske.recovery_pitch_rms.isna().all() and quiske.gps_speed.notna().mean() > 0.9

# %% [markdown]
# ## What a phone can inform: the fit
# `single_phone_gps` observes the drive fraction, the check area, the recovery's speed loss
# and GPS speed.
# The summary's verdicts say, per parameter, whether the strokes measured it or the prior
# speaks; α and β act here only through the drag augmentation, which these channels barely
# see.

# %%
spec = load_model_spec(MODELS / "single_phone_gps.toml")
draws = 150 if QUICK else 1000
# every 4th stroke is left out of the likelihood, for the predictive check below
fit = fit_table(
    quiske,
    spec,
    chains=2 if QUICK else 4,
    draws=draws,
    warmup=draws,
    holdout_every=4,
    progress=False,
)
cols = ["parameter", "athlete", "mean", "q05", "q95", "rhat", "ess_bulk", "verdict"]
print(fit.summary[cols].to_string(index=False, float_format=lambda x: f"{x:.4g}"))
print(format_gate(fit.gate))  # with the quick settings' 150 draws it fails: too few draws
for line in not_measured(fit.tree):
    print(line)
verdicts = fit.tree["identifiability"].to_dataset()["verdict"].to_series()
for name in ("alpha", "beta"):  # said, not hidden: the phone does not measure pitch drag
    assert set(verdicts.xs(name, level="parameter")) <= {"prior", "fragile"}, name

# %% [markdown]
# ## Posterior predictive check on strokes the fit did not see
# Each held-out stroke's measured features against the fitted model's predictive draws: the
# share inside the 90 % interval, with the range a calibrated model would give for that many
# strokes, and the PIT values' uniformity. On real data the model is only an approximation;
# what matters is whether its intervals are honest about the strokes.

# %%
checks = predictive_checks(fit.tree)
print(checks.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
feature = list(spec.features).index("gps_speed")
ppc = np.asarray(fit.tree["posterior_predictive"]["obs"])[..., feature]
lo, hi = np.nanquantile(ppc.reshape(-1, ppc.shape[-1]), [0.05, 0.95], axis=0)
observed = np.asarray(fit.tree["observed_data"]["obs"])[:, feature]
held = np.asarray(fit.tree["observed_data"]["holdout"]).astype(bool)
fig, ax = plt.subplots(figsize=(9, 3))
order = np.arange(len(observed))
ax.fill_between(order, lo, hi, alpha=0.3, label="90 % predictive")
ax.plot(order[~held], observed[~held], ".", ms=3, c="0.5", label="fitted strokes")
ax.plot(order[held], observed[held], "o", ms=4, label="held-out strokes")
ax.set(xlabel="stroke", ylabel="GPS speed (m/s)")
ax.legend()
# GPS speed is what this config measures best: a calibrated model's 90 % intervals cover the
# held-out strokes within the binomial range (measured: the range holds for every feature)
speed = checks.set_index("feature").loc["gps_speed"]
assert speed.coverage_lo <= speed.coverage <= speed.coverage_hi, speed.to_dict()
