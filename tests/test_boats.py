"""Real boats end to end: simulate -> field-corrupted hull IMU -> analyze -> fit with a shipped
config, on a cohort of the simulator's own with known truth (rowbayes.study.simulated_cohort).

The fit must cover the truth of what its verdict calls measured inside the 99 % binomial range
over the athletes, cover at least the range's lower end for what it flags, and flag α and β,
which hull IMU cannot tell (docs/error_budget.md#which-sensors-identify-what).
"""

from pathlib import Path

import numpy as np
import pytest

from rowbayes.infer import fit_table, load_model_spec
from rowbayes.study import FLAGGED, draw_cohort, simulated_cohort, truth_coverage

ROOT = Path(__file__).resolve().parents[1]

ATHLETES = 8


@pytest.mark.parametrize(
    ("preset", "config", "logger"),
    [
        ("8+", "eight_hull_imu", {}),
        ("1x", "single_hull_imu", {}),
        # a logger's 5 Hz GPS speed and 50 Hz oarlock power in the IMU file, through the
        # reader's alignment
        ("1x", "single_hull_imu_gps_power", {"gps_rate": 5.0, "power_rate": 50.0}),
    ],
)
def test_hull_imu_fit_recovers_what_it_calls_measured(preset, config, logger):
    truth = draw_cohort(preset, ATHLETES, seed=3)
    table = simulated_cohort(preset, truth, seconds=30.0, seed=100, **logger)
    assert set(table.athlete_id) == set(truth.index)
    if logger:  # every stroke has its mean speed (the preset: 5 m/s) and propulsive power
        assert table.gps_speed.between(4.0, 6.0).all()
        assert table.stroke_power.between(150.0, 700.0).all()
    spec = load_model_spec(ROOT / "models" / f"{config}.toml")
    fit = fit_table(table, spec, chains=2, draws=300, warmup=300, seed=0, progress=False)
    # the config's own target acceptance (the 8+ fits at 0.9), recorded with the draws
    assert fit.tree.attrs["target_accept"] == spec.target_accept == (0.9 if preset == "8+" else 0.8)
    cov = truth_coverage(fit.summary, truth)
    assert cov.ok.all(), cov.to_string()
    rows = fit.summary[fit.summary.athlete.astype(str) != ""]
    for name in ("alpha", "beta"):
        assert rows[rows.parameter == name].verdict.isin(FLAGGED).all(), name
    # the technique and timing it claims to measure, it measures for most athletes
    for name in ("recovery_blend", "drive_fraction"):
        assert (~rows[rows.parameter == name].verdict.isin(FLAGGED)).mean() >= 0.75, name
    assert float(np.nanmax(fit.summary.rhat)) < 1.05
