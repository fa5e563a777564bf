"""File -> features: real exports, and the simulate -> IMU -> pipeline round trip."""

from pathlib import Path

import jax
import numpy as np
import pandas as pd
import pytest

from rowbayes.cli import main
from rowbayes.features import FEATURES, simulated_curves, stroke_features
from rowbayes.io import read_quiske
from rowbayes.pipeline import TABLE_COLUMNS, analyze_file
from rowbayes.sim import SEED_MOCK_REAL, preset, replace, steady_state, synthetic_session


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


# --------------------------------------------------------------------------------------------
# per-stroke GPS speed and oarlock power from logger columns of an IMU file


def test_stroke_means_reference_values():
    """Exact on piecewise-linear channels; NaN without a sample in the stroke or across a gap
    over 2 s; the first and last sample held beyond the ends."""
    from rowbayes.strokes import stroke_means

    t = np.array([0.0, 1.0, 2.0, 3.0, 6.0, 7.0])
    v = np.array([0.0, 2.0, 2.0, 4.0, 4.0, 0.0])
    t0 = np.array([-1.0, 0.5, 1.0, 2.5, 5.5, 6.5, 3.2])
    T = np.array([2.0, 1.0, 2.0, 1.0, 1.0, 1.5, 0.5])
    got = stroke_means(t, v, t0, T)
    # [-1, 1]: 0 held, then 0 -> 2: (0 + 1) / 2; [0.5, 1.5]: 1.5 / 1 (0.75 + 1 over halves);
    # [1, 3]: (2 + 3) / 2; [2.5, 3.5] overlaps the 3 s gap 3 -> 6: NaN; [5.5, 6.5] too;
    # [6.5, 8]: 2 -> 0 over [6.5, 7] (0.5) then 0 held: 0.5 / 1.5; [3.2, 3.7] has no sample.
    np.testing.assert_allclose(got, [0.5, 1.75, 2.5, np.nan, np.nan, 1 / 3, np.nan])
    assert np.isnan(stroke_means([], [], [0.0], [1.0])).all()


def _logger_session(tmp_path, seconds=60.0):
    """A clean simulated 8+ at 100 Hz with analytic speed (5 Hz) and power (50 Hz) columns,
    a 3.5 s GPS outage at 30 s; also the same IMU without them."""
    imu = pd.DataFrame(synthetic_session(None, preset("8+"), seconds, None))
    t = imu.t.to_numpy()
    speed = 4.0 + 0.3 * np.sin(2 * np.pi * 0.37 * t) + 0.01 * t
    power = 1500.0 + 800.0 * np.sin(2 * np.pi * 1.1 * t)
    gps = (np.arange(t.size) % 20 == 0) & ~((t > 30.0) & (t < 33.5))
    with_cols = imu.assign(
        speed=np.where(gps, speed, np.nan),
        power=np.where(np.arange(t.size) % 2 == 0, power, np.nan),
    )
    a, b = tmp_path / "A01_logger.csv", tmp_path / "A01_imu.csv"
    with_cols.to_csv(a, index=False)
    imu.to_csv(b, index=False)
    return a, b


def test_logger_columns_give_per_stroke_means(tmp_path):
    """Per-stroke means of speed (5 Hz) and power (50 Hz) in a 100 Hz IMU file equal the
    analytic means over each detected stroke, within the linear-interpolation error bound
    h² max|f''| / 8 (0.0085 m/s and 1.9 W); strokes overlapping the GPS outage get NaN; the
    IMU features are those of the same file without the columns, exactly."""
    with_cols, without = _logger_session(tmp_path)
    df, rep = analyze_file(with_cols, session_id="s")
    ref, _ = analyze_file(without, session_id="s")
    assert rep["speed_samples"] == 301 - 17 and rep["power_samples"] == 3001  # 6001 rows
    t0 = df.t_start.to_numpy()
    t1 = t0 + 60.0 / df.stroke_rate_spm.to_numpy()
    w1, w2 = 2 * np.pi * 0.37, 2 * np.pi * 1.1

    def speed_integral(t):
        return 4.0 * t - 0.3 / w1 * np.cos(w1 * t) + 0.005 * t**2

    def power_integral(t):
        return 1500.0 * t - 800.0 / w2 * np.cos(w2 * t)

    v_true = (speed_integral(t1) - speed_integral(t0)) / (t1 - t0)
    p_true = (power_integral(t1) - power_integral(t0)) / (t1 - t0)
    outage = (t1 > 30.0) & (t0 < 33.6)  # strokes overlapping the gap between updates
    assert outage.sum() >= 2 and df.gps_speed[outage].isna().all()
    assert df.gps_speed[~outage].notna().all() and len(df) > 25
    bound_v = 0.2**2 * 0.3 * w1**2 / 8
    bound_p = 0.02**2 * 800.0 * w2**2 / 8
    np.testing.assert_allclose(df.gps_speed[~outage], v_true[~outage], rtol=0, atol=bound_v)
    np.testing.assert_allclose(df.stroke_power, p_true, rtol=0, atol=bound_p)
    # Without the columns: the same strokes and features, gps_speed and stroke_power NaN.
    assert tuple(ref.columns) == TABLE_COLUMNS
    assert ref.gps_speed.isna().all() and ref.stroke_power.isna().all()
    same = [c for c in TABLE_COLUMNS if c not in ("gps_speed", "stroke_power")]
    pd.testing.assert_frame_equal(df[same], ref[same])
    # The CLI maps them like the IMU columns; an optional one given no name is not read.
    out = tmp_path / "f.csv"
    assert main(["analyze", str(with_cols), "--columns", "power=", "--out", str(out)]) == 0
    cli = pd.read_csv(out)
    assert cli.stroke_power.isna().all()
    np.testing.assert_allclose(cli.gps_speed, df.gps_speed, rtol=1e-12)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--steady", "--gps-rate", "5"], "--gps-rate needs a transient run"),
        (["--steady", "--power"], "--power needs a transient run"),
        (["--gps-rate", "2000"], "--gps-rate 2000 Hz must be positive and at most"),
        (["--power", "0"], "--power 0 Hz must be positive"),
        (["--gps-rate", "5", "--gps-noise", "-1"], "--gps-noise -1 must be >= 0"),
    ],
)
def test_simulate_logger_options_are_checked(tmp_path, capsys, args, words):
    out = tmp_path / "sim.csv"
    assert main(["simulate", "--duration", "1", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err and not out.exists()


def test_simulate_gps_and_power_round_trip(tmp_path):
    """`simulate --gps-rate 5 --power` -> `analyze`: each stroke's gps_speed and stroke_power
    match the simulator's own mean over that stroke (Δx / T and ΔE_in / T from the written
    table) within 4.5 sd of the stated noise (0.1 m/s per GPS update, 2 % per power sample).

    A stroke mean weighs each sample by at most h / T (h the update interval), so its noise sd
    is at most σ sqrt(h / T) for speed and 0.02 sqrt(h / T · mean(P²)) for power. The
    interpolation error without noise is far below that (measured: 0.0014 m/s, 0.007 %), and
    is allowed for with 0.1 sd. The strokes after 40 s, when the boat is at its steady state,
    average to the steady stroke's v_mean and E_in / T within 4 sd / sqrt(n).
    """
    sim, out = tmp_path / "sim.csv", tmp_path / "features.csv"
    base = ["--preset", "8+", "--duration", "60", "--dt", "0.01"]
    assert main(["simulate", *base, "--gps-rate", "5", "--power", "--out", str(sim)]) == 0
    assert main(["analyze", str(sim), "--out", str(out)]) == 0
    s, f = pd.read_csv(sim), pd.read_csv(out)
    assert s.speed.notna().sum() == 301 and s.power.notna().sum() == 3001
    t0 = f.t_start.to_numpy()
    T = 60.0 / f.stroke_rate_spm.to_numpy()
    t1 = t0 + T

    def mean_over(col):
        return (np.interp(t1, s.t, s[col]) - np.interp(t0, s.t, s[col])) / T

    v_true, p_true = mean_over("x"), mean_over("E_in")
    p2 = (s.F_thrust * s.v) ** 2
    p_rms = np.array([np.sqrt(p2[(s.t >= a) & (s.t < b)].mean()) for a, b in zip(t0, t1)])
    sd_v = 0.1 * np.sqrt(0.2 / T)
    sd_p = 0.02 * np.sqrt(0.02 / T) * p_rms
    assert len(f) >= 30
    assert (np.abs(f.gps_speed - v_true) <= 4.6 * sd_v).all()
    assert (np.abs(f.stroke_power - p_true) <= 4.6 * sd_p).all()
    st = steady_state(preset("8+"))
    late = t0 > 40.0
    n = late.sum()
    for got, truth, steady, sd in (
        (f.gps_speed, v_true, float(st.v_mean), sd_v),
        (f.stroke_power, p_true, float(st.E_in[-1] / st.period), sd_p),
    ):
        # the simulated transient itself is within the tolerance's remainder of steady state
        tol = 4 * np.sqrt(np.mean(sd[late] ** 2) / n) + abs(np.mean(truth[late]) - steady)
        assert abs(np.mean(got[late]) - steady) <= tol


# --------------------------------------------------------------------------------------------
# the real Quiske samples end to end: analyze → fit with the single-scull phone config


def test_a_finish_without_a_step_is_warned(tmp_path, capsys):
    """With a drive of 0.50 the simulator's mean stroke has no step at the finish (the 8+ at
    31 spm), so the detector takes a bend of the drive and the drive fraction reads short:
    `analyze` says so. With a drive of 0.45 (the seed preset at 30 spm) the step is there
    and nothing is said."""
    half = replace(preset("8+"), stroke_rate_spm=31.0, drive_fraction=0.50)
    path = _session(tmp_path, half, SEED_MOCK_REAL, seconds=60.0, seed=31)
    df, rep = analyze_file(path)
    assert rep["finish_without_step"] == 1
    assert df[df.t_start > 15.0].drive_fraction.median() < 0.47  # the bias it warns of
    out = tmp_path / "half.csv"
    assert main(["analyze", str(path), "--out", str(out)]) == 0
    assert "WARNING the mean stroke has no step at the finish" in capsys.readouterr().err
    usual = replace(preset("seed"), stroke_rate_spm=30.0, drive_fraction=0.45)
    path = _session(tmp_path, usual, SEED_MOCK_REAL, seconds=60.0, seed=30)
    df, rep = analyze_file(path)
    assert "finish_without_step" not in rep
    assert df[df.t_start > 15.0].drive_fraction.median() == pytest.approx(0.45, abs=0.01)


def test_quiske_samples_fit_the_single_1x_phone_config(tmp_path, data_dir, capsys):
    """All four shipped Quiske exports (assumed one single sculler, docs/inference.md#configs;
    `_left.csv`'s curves are all cut at 255 characters, so only its rate and speed count)
    through `rowbayes analyze` and `rowbayes fit --model models/single_phone_gps.toml`, one
    small NUTS fit: a posterior is written, every athlete parameter has a verdict, and α and β,
    which act here only through the drag augmentation, are not reported as measured."""
    from pathlib import Path

    from rowbayes.infer import VERDICTS, load_datatree

    files = sorted(str(p) for p in (data_dir / "rowingdata").glob("quiske_per_stroke_*.csv"))
    assert len(files) == 4
    table = tmp_path / "quiske.csv"
    assert main(["analyze", *files, "--on-bad-curve", "nan", "--out", str(table)]) == 0
    df = pd.read_csv(table)
    assert df.recovery_pitch_rms.isna().all()  # no gyro in a Quiske export
    assert df.gps_speed.notna().mean() > 0.9 and df.check_area.notna().sum() > 200
    capsys.readouterr()
    model = Path(__file__).parents[1] / "models" / "single_phone_gps.toml"
    out = tmp_path / "post.nc"
    args = ["fit", str(table), "--model", str(model), "--out", str(out), "--quiet"]
    assert main([*args, "--chains", "2", "--draws", "150", "--warmup", "150", "--seed", "0"]) == 0
    printed = capsys.readouterr().out
    ident = load_datatree(out)["identifiability"].to_dataset()
    params = {"alpha", "beta", "recovery_blend", "drive_fraction", "thrust_scale"}
    assert set(ident["parameter"].values) == params
    assert set(np.ravel(ident["verdict"].values)) <= set(VERDICTS)
    for name in ("alpha", "beta"):
        assert set(np.ravel(ident["verdict"].sel(parameter=name).values)) <= {"prior", "fragile"}
        assert f"NOT MEASURED {name}" in printed


def _phase_error(df, period):
    """Median distance of the detected catches from the simulator's (at t = k T) [periods]."""
    return float(((df.t_start / period + 0.5) % 1.0 - 0.5).median())


@pytest.mark.parametrize(
    ("name", "rate", "drive", "blend"),
    [
        ("8+", 20.0, 0.36, 0.5),
        ("1x", 18.0, 0.28, 0.0),
        ("seed", 31.0, 0.32, None),
        ("1x", 32.0, 0.40, None),
    ],
)
def test_slow_sessions_are_not_read_backwards(tmp_path, name, rate, drive, blend):
    """The simulator's 8+ at 20 spm has a drive peak above its catch dip, so the acceleration's
    asymmetry points the forward axis to the stern; its 1x at 18 spm with a short drive reads
    scattered finishes that way. Read backwards, the catch sat at the finish (drive fraction
    0.65 instead of 0.36) or at the drive's peak. The drive's timing turns them round, up to
    34 spm: when the timing was checked below 30 spm only, the seed preset at 31 spm with a
    drive of 0.32 read 0.68 without a warning, the 1x at 32 spm with 0.40 read 0.60 with one."""
    p = replace(preset(name), stroke_rate_spm=rate, drive_fraction=drive)
    if blend is not None:
        p = replace(p, recovery_blend=blend)
    path = _session(tmp_path, p, SEED_MOCK_REAL, seconds=60.0, seed=int(rate))
    df, rep = analyze_file(path)
    df = df[df.t_start > 20.0]
    assert abs(_phase_error(df, p.period)) < 0.01
    assert df.drive_fraction.median() == pytest.approx(drive, rel=0.02)
    assert rep["direction_from_timing"] == 1 and not rep.get("direction_uncertain")
    # the mounting given: the same reading; given the wrong way round: read backwards
    given, rep_given = analyze_file(path, forward="+x")
    assert given.drive_fraction.median() == pytest.approx(drive, rel=0.02)
    assert "direction_from_timing" not in rep_given
    wrong, _ = analyze_file(path, forward="-x")
    assert abs(_phase_error(wrong[wrong.t_start > 20.0], p.period)) > 0.1


def test_analyze_forward_option(tmp_path, capsys):
    p = replace(preset("8+"), stroke_rate_spm=20.0, drive_fraction=0.36)
    path = _session(tmp_path, p, None, seconds=40.0)
    out = tmp_path / "f.csv"
    assert main(["analyze", str(path), "--forward=-x", "--out", str(out)]) == 0
    backwards = pd.read_csv(out)
    assert main(["analyze", str(path), "--forward", "+x", "--out", str(out), "--force"]) == 0
    right = pd.read_csv(out)
    assert right.drive_fraction.median() == pytest.approx(0.36, rel=0.02)
    assert backwards.drive_fraction.median() > 0.5
    with pytest.raises(SystemExit) as exc:
        main(["analyze", str(path), "--forward", "x", "--out", str(out), "--force"])
    assert exc.value.code == 2
    with pytest.raises(ValueError, match="forward"):
        analyze_file(path, forward="up")


def test_a_longer_drive_the_other_way_confirms_a_weak_direction():
    """The demo's A06 (seed preset, 31 spm) has a weak asymmetry (-0.08); read the other way
    its drive is 0.55 of the stroke against 0.45, which confirms the direction: no warning."""
    root = Path(__file__).resolve().parents[1]
    df, rep = analyze_file(root / "data" / "demo_cohort" / "A06.parquet")
    assert "direction_uncertain" not in rep and "direction_from_timing" not in rep
    assert df.drive_fraction.median() == pytest.approx(0.45, abs=0.01)


def test_skip_start_drops_the_strokes_of_each_files_first_seconds(tmp_path, capsys):
    """`--skip-start S` keeps exactly the strokes that start at S s or later in each file,
    counts the rest on the file's line, and refuses one that would leave a file empty."""
    root = Path(__file__).resolve().parents[1] / "data" / "demo_cohort"
    files = [str(root / "A01.parquet"), str(root / "A06.parquet")]
    everything, some = tmp_path / "all.csv", tmp_path / "some.csv"
    assert main(["analyze", *files, "--out", str(everything)]) == 0
    capsys.readouterr()
    assert main(["analyze", *files, "--skip-start", "10", "--out", str(some)]) == 0
    err = capsys.readouterr().err
    full, kept = pd.read_csv(everything), pd.read_csv(some)
    expected = full[full.t_start >= 10.0].reset_index(drop=True)
    pd.testing.assert_frame_equal(kept, expected)
    lines = {ln.split(": ")[0].rsplit("/", 1)[-1]: ln for ln in err.splitlines() if ": " in ln}
    for athlete, rows in full.groupby("athlete_id"):
        early = int((rows.t_start < 10.0).sum())
        assert early > 0 and f"skipped_at_start={early}" in lines[f"{athlete}.parquet"]
    # measured from the file's first sample, not from its clock's zero
    shifted = pd.read_parquet(files[0])
    shifted["t"] += 1000.0
    shifted.to_parquet(tmp_path / "A01.parquet")
    late, rep = analyze_file(tmp_path / "A01.parquet", skip_start=10.0)
    first = kept[kept.athlete_id == "A01"]
    assert rep["skipped_at_start"] == int((full[full.athlete_id == "A01"].t_start < 10).sum())
    np.testing.assert_allclose(late.t_start, first.t_start + 1000.0, rtol=1e-12)
    assert rep["strokes"] == len(late) == len(first)
    assert main(["analyze", *files, "--skip-start", "1e4", "--out", str(tmp_path / "x.csv")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "no stroke starts after the first 10000 s" in line and "A01.parquet" in line
    assert not (tmp_path / "x.csv").exists()
    with pytest.raises(SystemExit) as exc:
        main(["analyze", *files, "--skip-start", "-1", "--out", str(tmp_path / "x.csv")])
    assert exc.value.code == 2
    capsys.readouterr()
    # `fit` given sensor files analyses them with the same option, before any sampling
    model = Path(__file__).resolve().parents[1] / "models" / "seed_hull_imu.toml"
    fit = ["fit", *files, "--model", str(model), "--out", str(tmp_path / "p.nc")]
    assert main([*fit, "--skip-start", "1e4"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "no stroke starts after the first 10000 s" in line and "A01.parquet" in line
    assert not (tmp_path / "p.nc").exists()
