"""File -> features: real exports, and the simulate -> IMU -> pipeline round trip."""

import jax
import numpy as np
import pandas as pd
import pytest

from rowbayes.cli import main
from rowbayes.features import FEATURES, simulated_curves, stroke_features
from rowbayes.io import read_quiske
from rowbayes.pipeline import TABLE_COLUMNS, analyze_file
from rowbayes.sim import SEED_MOCK_REAL, preset, steady_state, synthetic_session


@pytest.mark.parametrize("name", ["quiske_per_stroke_new.csv", "quiske_per_stroke_seat.csv"])
def test_quiske_every_stroke_with_the_files_rate(data_dir, name):
    path = data_dir / "rowingdata" / name
    q = read_quiske(path)
    df, rep = analyze_file(path)
    assert len(df) == len(q.stroke_rate_spm) == rep["strokes_in_file"]
    np.testing.assert_allclose(df.stroke_rate_spm, q.stroke_rate_spm, rtol=1e-9)
    np.testing.assert_allclose(df.gps_speed, q.gps_speed)
    assert df.recovery_pitch_rate_rms.isna().all()  # Quiske has no pitch channel: masked
    assert np.isfinite(df.check_area).all() and np.isfinite(df.acc_rms).all()
    found = (df.quality & 8) == 0  # finish detected
    assert found.mean() > 0.5
    assert df.drive_fraction[found].between(0.25, 0.65).all()


def _session(tmp_path, p, corruption, seconds=120.0, seed=0):
    imu = synthetic_session(jax.random.key(seed), p, seconds, corruption)
    path = tmp_path / "A01_test.csv"
    pd.DataFrame(imu).to_csv(path, index=False)
    return path


def _reference(p, n=32):
    st = steady_state(p, n_drive=n, n_recovery=n)
    f = stroke_features(simulated_curves(st, p), st.period, st.drive_fraction, n_drive=n)
    return {k: float(v) for k, v in f.items()}


@pytest.mark.parametrize("name", ["8+", "seed"])
def test_round_trip_clean(tmp_path, name):
    """A clean synthetic session through the whole pipeline reproduces the simulator's own
    steady-state features: timing to 0.5 %, curve features to 3 % (the pipeline's boxcar
    anti-aliasing, orientation filter and mount estimate are the differences)."""
    p = preset(name)
    df, _ = analyze_file(_session(tmp_path, p, None))
    df = df[df.t_start > 20.0]  # after the start-up transient
    ref = _reference(p)
    med = df[list(FEATURES)].median()
    for k in ("stroke_rate_spm", "drive_fraction"):
        assert med[k] == pytest.approx(ref[k], rel=5e-3), k
    for k in (
        "check_area",
        "acc_rms",
        "jerk_rms",
        "recovery_speed_loss",
        "recovery_pitch_rate_rms",
        "recovery_pitch_rms",
    ):
        assert med[k] == pytest.approx(ref[k], rel=0.03), k
    assert df.athlete_id.eq("A01").all() and df.session_id.eq("A01_test").all()


def test_round_trip_mock_real(tmp_path):
    """The seed's mock-real noise (σ_g 0.015 rad/s white gyro noise, random-walk drift):
    surge features stay within 3 %. Noise only adds variance to the pitch channels: pitch-rate
    RMS is inflated by the gyro noise that survives the phase-grid boxcar (< 20 %), and pitch,
    the gyro's integral, by its drift (< 10 %) — a bias the model's noise term must absorb."""
    p = preset("8+")
    df, _ = analyze_file(_session(tmp_path, p, SEED_MOCK_REAL))
    df = df[df.t_start > 20.0]
    ref = _reference(p)
    med = df[list(FEATURES)].median()
    for k in ("stroke_rate_spm", "drive_fraction"):
        assert med[k] == pytest.approx(ref[k], rel=5e-3), k
    for k in ("check_area", "acc_rms", "jerk_rms", "recovery_speed_loss"):
        assert med[k] == pytest.approx(ref[k], rel=0.03), k
    for k, bound in (("recovery_pitch_rate_rms", 1.2), ("recovery_pitch_rms", 1.1)):
        assert ref[k] < med[k] < bound * ref[k], k


def test_analyze_cli(tmp_path, data_dir, capsys):
    out = tmp_path / "features.parquet"
    src = data_dir / "rowingdata"
    args = [
        "analyze",
        str(src / "quiske_per_stroke_new.csv"),
        str(src / "EmpowerSpeedCoachForce.csv"),
        "--athlete",
        "X1",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    df = pd.read_parquet(out)
    for col in (
        "athlete_id",
        "session_id",
        "stroke_index",
        "t_start",
        "stroke_rate_spm",
        "drive_fraction",
        *FEATURES,
    ):
        assert col in df.columns
    assert df.athlete_id.eq("X1").all() and len(df) == 139 + 692
    assert tuple(df.columns) == TABLE_COLUMNS  # curve-feature and per-stroke files alike
    err = capsys.readouterr().err
    assert "strokes=139" in err and "strokes=692" in err
    assert main(args) == 2  # exists, no --force
    assert "--force" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("t,ax\n0,1\n")
    out2 = tmp_path / "f2.csv"
    assert main(["analyze", str(bad), "--out", str(out2)]) == 2
    msg = capsys.readouterr().err.strip()
    assert msg.startswith("rowbayes: error:") and "bad.csv" in msg and "\n" not in msg
    assert not out2.exists()
