"""rowbayes.strokes segmentation on simulated sessions whose catches are known: t = k·T.

Each scenario runs the full chain a measured session takes (corrupted sensor-frame IMU ->
hull_signals -> segment) and is scored after the start-up transient (the simulator starts from
rest): stroke-detection F1 with matches within ±T/4, median catch timing error, and every
stroke's rate.
"""

import dataclasses

import jax
import numpy as np
import pytest

from rowbayes.signal import hull_signals
from rowbayes.sim import (
    SEED_MOCK_REAL,
    Corruption,
    corrupt_imu,
    preset,
    replace,
    steady_state,
    synthetic_session,
)
from rowbayes.strokes import (
    QUALITY_FLAGS,
    StrokeSet,
    detect_catches,
    detect_finishes,
    phase_grid,
    segment,
)

FS = 100.0
T_SKIP = 10.0  # start-up transient from rest [s]
MOUNT_RPY = (0.2, -0.15, 0.6)
#: Worse than the seed's mock-real stream in every respect: 1.75× the white noise, 2–3× the
#: biases, 2.5× the random walks, 2 ms timestamp jitter and 5 % dropped samples.
WORSE = Corruption(
    accel_noise=0.35,
    gyro_noise=0.03,
    accel_bias_sd=0.3,
    gyro_bias_sd=0.03,
    accel_rw=0.05,
    gyro_rw=0.005,
    jitter_sd=0.002,
    drop_prob=0.05,
)


@pytest.fixture(scope="module", autouse=True)
def _x64():
    # tests/conftest.py sets this for the suite; repeated here so the module also runs alone.
    jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="module")
def sessions():
    """Clean IMU and true catches of each simulated session (built once)."""
    out = {}
    for name in ("seed", "8+"):
        p = preset(name)
        T = float(p.period)
        catches = np.arange(0.0, 120.0 + 1e-9, T)
        out[name] = (p, synthetic_session(None, p, 120.0, fs=FS), catches, np.full(catches.size, T))
    # A step change of rate: 60 s at one rate, then 60 s at another from the state reached
    # (both pieces hold a whole number of strokes, so the second starts at a catch).
    for name, r1, r2 in (("seed", 24.0, 36.0), ("8+", 28.0, 40.0)):
        p1 = preset(name, stroke_rate_spm=r1)
        p2 = replace(p1, stroke_rate_spm=r2)
        a, tr1 = synthetic_session(None, p1, 60.0, fs=FS, return_motion=True)
        y1 = {f"{k}0": float(getattr(tr1, k)[-1]) for k in ("v", "theta", "omega")}
        b = synthetic_session(None, p2, 60.0, fs=FS, **y1)
        imu = {k: np.concatenate([a[k], b[k][1:] + (60.0 if k == "t" else 0.0)]) for k in a}
        c1, c2 = (
            np.arange(0.0, 60.0 - 1e-9, 60.0 / r1),
            60.0 + np.arange(0.0, 60.0 + 1e-9, 60.0 / r2),
        )
        periods = np.concatenate([np.full(c1.size, 60.0 / r1), np.full(c2.size, 60.0 / r2)])
        out[f"{name} {r1:g}->{r2:g} spm"] = (p1, imu, np.concatenate([c1, c2]), periods)
    return out


def _run(imu, antialias=True, **hull_kw):
    """hull_signals -> segment, the chain a measured session takes."""
    t = imu["t"]
    acc = np.column_stack([imu[k] for k in ("ax", "ay", "az")])
    gyro = np.column_stack([imu[k] for k in ("gx", "gy", "gz")])
    hs = hull_signals(t, acc, gyro, FS, **hull_kw)
    ss = segment(
        hs.t,
        hs.surge_acc,
        hs.pitch,
        hs.pitch_rate,
        hs.fs,
        gap=hs.gap,
        saturated=hs.saturated,
        antialias=antialias,
    )
    return hs, ss


def _score(ss: StrokeSet, true_c, true_T, t_end):
    """F1, catch errors [s] of the matches and per-stroke relative period errors.

    Detected and true catches are matched one-to-one (nearest, within ±T/4) over the whole
    session; the score counts true catches in [T_SKIP, t_end] (misses) and detections in that
    window (false alarms), so no catch is scored against a neighbour outside the window.
    """
    det = np.concatenate([ss.t_start, ss.t_start[-1:] + ss.period[-1:]])
    j = np.clip(np.searchsorted(det, true_c), 1, det.size - 1)
    near = np.where(np.abs(det[j - 1] - true_c) < np.abs(det[j] - true_c), j - 1, j)
    err = det[near] - true_c
    ok = np.abs(err) <= true_T / 4
    ok &= np.concatenate([[True], near[1:] != near[:-1]])  # one detection per true catch
    in_true = (true_c >= T_SKIP) & (true_c <= t_end)
    in_det = (det >= T_SKIP) & (det <= t_end)
    tp = int(np.sum(ok & in_true))
    fn = int(np.sum(in_true)) - tp
    matched = np.zeros(det.size, dtype=bool)
    matched[near[ok]] = True  # matched to any true catch, inside the window or not
    fp = int(np.sum(in_det & ~matched))
    f1 = 2 * tp / (2 * tp + fp + fn)
    s = (ss.t_start >= T_SKIP) & (ss.t_start + ss.period <= t_end)
    k = np.searchsorted(true_c, ss.t_start[s] + 0.25 * ss.period[s]) - 1
    rate_err = np.abs(ss.period[s] / true_T[k] - 1.0)
    return f1, err[ok & in_true], rate_err


# (session, corruption, key, rate check). "all": every stroke's rate within 1 %. "bound": at
# the WORSE noise the catch timing of an eight is at its Cramér–Rao bound of ~3.4 ms (σ of a
# period ≈ 4.9 ms), which puts 1 % of a 1.58 s period at ~3.3σ: every stroke within 1 % here
# (at most 0.63 % and 0.76 % for these keys), though 3 of 50 other noise draws of these
# ~67-stroke sessions have one stroke just above it (1.01–1.07 %). "step": the 8+ at 28 spm has
# a shallow catch and the stroke across the step change of rate is half one rate, half the
# other: ≥ 95 % within 1 %, all within 2 %.
SCENARIOS = [
    ("seed", SEED_MOCK_REAL, 0, "all"),
    ("seed", SEED_MOCK_REAL, 1, "all"),
    ("seed", WORSE, 2, "all"),
    ("seed", dataclasses.replace(SEED_MOCK_REAL, mount_rpy=MOUNT_RPY), 3, "all"),
    ("seed", dataclasses.replace(WORSE, mount_rpy=MOUNT_RPY), 4, "all"),
    ("8+", SEED_MOCK_REAL, 0, "all"),
    ("8+", SEED_MOCK_REAL, 1, "all"),
    ("8+", WORSE, 2, "bound"),
    ("8+", dataclasses.replace(SEED_MOCK_REAL, mount_rpy=MOUNT_RPY), 3, "all"),
    ("8+", dataclasses.replace(WORSE, mount_rpy=MOUNT_RPY), 4, "bound"),
    ("seed 24->36 spm", SEED_MOCK_REAL, 5, "all"),
    ("seed 24->36 spm", WORSE, 6, "all"),
    ("8+ 28->40 spm", SEED_MOCK_REAL, 7, "step"),
]
RATE_CHECKS = {"all": (1.0, 0.01), "bound": (1.0, 0.01), "step": (0.95, 0.02)}


def _scenario_id(s):
    name, corr, key, _ = s
    noise = "mock" if corr.accel_noise == SEED_MOCK_REAL.accel_noise else "worse"
    mount = "+mount" if corr.mount_rpy != (0.0, 0.0, 0.0) else ""
    return f"{name}-{noise}{mount}-key{key}"


@pytest.mark.parametrize("scenario", SCENARIOS, ids=_scenario_id)
def test_catch_detection_rate_and_timing(sessions, scenario):
    name, corr, key, check = scenario
    p, imu, true_c, true_T = sessions[name]
    hs, ss = _run(corrupt_imu(jax.random.key(key), imu, corr))
    f1, err, rate_err = _score(ss, true_c, true_T, t_end=hs.t[-1] - true_T.max())
    assert f1 >= 0.99
    assert abs(np.median(err)) <= 0.020  # s
    assert np.quantile(np.abs(err), 0.95) <= 0.040  # s
    share, worst = RATE_CHECKS[check]
    assert np.mean(rate_err <= 0.01) >= share
    assert rate_err.max() <= worst
    assert np.mean(ss.quality == 0) >= 0.8


@pytest.mark.parametrize("name", ["seed", "8+"])
def test_drive_fraction_and_finish(sessions, name):
    p, imu, true_c, true_T = sessions[name]
    hs, ss = _run(corrupt_imu(jax.random.key(8), imu, SEED_MOCK_REAL))
    s = ss.t_start > T_SKIP
    found = (ss.quality[s] & QUALITY_FLAGS["no_finish"]) == 0
    assert found.mean() >= 0.9
    d = ss.drive_fraction[s][found]
    # The simulator's finish is a jump of the surge acceleration: timed to ~5 ms per stroke.
    assert abs(np.median(d) - float(p.drive_fraction)) <= 0.005
    assert np.quantile(np.abs(d - float(p.drive_fraction)), 0.9) <= 0.02


@pytest.mark.parametrize("name", ["seed", "8+"])
def test_curves_match_the_periodic_stroke(sessions, name):
    """Noise-free: the StrokeSet curves of the settled strokes are the simulator's periodic
    stroke on the same phase grid: every channel within 2 % of its range RMS (with the sensor's
    lever arm corrected). A catch timed 4 ms off moves the steepest part of the surge curve
    (~2.6 ranges per second in the seed preset) by 1 % of its range."""
    p, imu, *_ = sessions[name]
    # Point values (no cell means): the simulator's steps at the catch and the finish would be
    # averaged over a cell.
    hs, ss = _run(imu, antialias=False, lever_arm=(float(p.imu_x), float(p.imu_z)))
    st = steady_state(p, n_drive=64, n_recovery=64)
    nodes = np.asarray(st.phase)
    u_d, u_r = phase_grid(ss.n_drive, ss.n_recovery)
    d = float(p.drive_fraction)
    phase = np.concatenate([u_d * d, d + u_r * (1 - d)])
    settled = (ss.t_start > 40.0) & (ss.t_start + ss.period < hs.t[-1] - 2.0)
    mean = ss.curves[settled].mean(axis=0)
    surge = np.interp(phase, nodes, np.asarray(st.a))
    rate = np.interp(phase, nodes, np.asarray(st.omega))
    pitch = np.interp(phase, nodes, np.asarray(st.theta))
    scale = np.ptp(np.asarray(st.omega))
    assert np.sqrt(np.mean((mean[:, 0] - surge) ** 2)) < 0.02 * np.ptp(np.asarray(st.a))
    assert np.sqrt(np.mean((mean[:, 2] - rate) ** 2)) < 0.02 * scale
    pitch_err = mean[:, 1] - pitch
    assert np.std(pitch_err) < 0.02 * np.ptp(np.asarray(st.theta))
    assert ss.curves.shape == (ss.n_strokes, ss.n_drive + ss.n_recovery, 3)


def test_quality_flags(sessions):
    p, imu, true_c, true_T = sessions["8+"]
    corr = dataclasses.replace(SEED_MOCK_REAL, accel_range=4.3)
    c = corrupt_imu(jax.random.key(9), imu, corr)
    keep = (c["t"] < 50.0) | (c["t"] > 50.4)  # a 0.4 s logging gap
    c = {k: v[keep] for k, v in c.items()}
    hs, ss = _run(c, acc_range=4.3)
    end = ss.t_start + ss.period
    gap = (QUALITY_FLAGS["gap"] & ss.quality) > 0
    assert np.array_equal(gap, (ss.t_start < 50.4) & (end > 50.0)) and gap.sum() == 1
    # Saturated: exactly the strokes holding a raw sample at the range (±1 sample, as the
    # uniform samples next to a clipped one are flagged).
    t_sat = c["t"][np.abs(np.column_stack([c["ax"], c["ay"], c["az"]])).max(axis=1) >= 4.3]
    has = [
        np.any((t_sat >= a - 0.01) & (t_sat < b + 0.01))
        for a, b in zip(ss.t_start, end, strict=True)
    ]
    core = [
        np.any((t_sat >= a + 0.01) & (t_sat < b - 0.01))
        for a, b in zip(ss.t_start, end, strict=True)
    ]
    sat = (QUALITY_FLAGS["saturated"] & ss.quality) > 0
    assert np.all(sat <= np.array(has)) and np.all(np.array(core) <= sat) and 0 < sat.sum()
    # Leaving out one catch merges two strokes: that stroke alone is a rate outlier.
    cat = np.concatenate([ss.t_start, end[-1:]])
    merged = segment(hs.t, hs.surge_acc, hs.pitch, hs.pitch_rate, FS, catches=np.delete(cat, 40))
    outlier = (merged.quality & QUALITY_FLAGS["rate_outlier"]) > 0
    assert np.flatnonzero(outlier).tolist() == [39]
    assert merged.period[39] == pytest.approx(ss.period[39] + ss.period[40])


def test_no_catches_without_rowing():
    rng = np.random.default_rng(10)
    t = np.arange(0.0, 120.0, 1.0 / FS)
    assert detect_catches(t, 0.2 * rng.normal(size=t.size), FS).size <= 2
    assert detect_catches(t[:100], np.zeros(100), FS).size == 0  # shorter than 4 strokes


def test_no_finish_falls_back_to_default():
    """A sinusoidal 'stroke' has no break: no finish is found and the default fraction is used."""
    t = np.arange(0.0, 60.0, 1.0 / FS)
    x = -np.cos(2 * np.pi * 0.5 * t)
    cat = np.arange(0.0, 58.0, 2.0)
    fin, found = detect_finishes(t, x, cat, FS, default_fraction=0.4)
    assert fin.shape == found.shape == (cat.size - 1,)
    ss = segment(t, x, 0 * x, 0 * x, FS, catches=cat, default_fraction=0.4)
    no_finish = (ss.quality & QUALITY_FLAGS["no_finish"]) > 0
    assert no_finish.mean() > 0.5
    np.testing.assert_allclose(ss.drive_fraction[~found], 0.4, atol=0.08)


def test_segment_covariates_and_grid():
    t = np.arange(0.0, 20.0, 1.0 / FS)
    speed = np.where(t < 10.0, 4.0, 5.0)
    speed[::7] = np.nan  # missing values are skipped, not zeros
    cat = np.arange(0.0, 20.0, 2.0)
    x = -np.cos(np.pi * t)
    ss = segment(
        t,
        x,
        0 * x,
        0 * x,
        FS,
        n_drive=8,
        n_recovery=12,
        catches=cat,
        covariates={"gps_speed": speed},
    )
    assert ss.curves.shape == (9, 20, 3) and ss.n_drive == 8
    # Time-weighted means of the linear interpolant: the stroke [8, 10] ends on the step's
    # last 0.01 s, where the interpolant climbs from 4 to 5 (mean 4 + 0.5 * 0.01 / 2).
    np.testing.assert_allclose(ss.covariates["gps_speed"], [4.0] * 4 + [4.0025] + [5.0] * 4)
    np.testing.assert_allclose(ss.period, 2.0)
    # Curves are cell means: a linear signal is reproduced exactly on the grid.
    lin = segment(t, t, t, t, FS, n_drive=8, n_recovery=12, catches=cat[2:6], antialias=True)
    u_d, u_r = phase_grid(8, 12)
    d = lin.drive_fraction[:, None]
    tq = np.concatenate(
        [
            lin.t_start[:, None] + u_d * d * 2.0,
            lin.t_start[:, None] + d * 2.0 + u_r * (1 - d) * 2.0,
        ],
        axis=1,
    )
    # Exact up to the linear interpolation of the running integral (dt²/8 per cell edge).
    np.testing.assert_allclose(lin.curves[..., 0], tq, atol=5e-4)


@pytest.mark.parametrize(
    ("name", "rate", "drive"), [("8+", 36.0, 0.52), ("1x", 30.0, 0.52), ("8+", 36.0, 0.56)]
)
def test_catch_and_finish_around_a_gentle_recovery(name, rate, drive):
    """A quintic recovery (blend 1) slows the crew before the catch, so the hull's deepest
    deceleration comes ~0.1 period before the simulator's catch (its slide-acceleration step
    at t = k T). Timed on the dip's corner the catch read ~100 ms early and the drive fraction
    +9 to +11 %; the step is the catch. Its finish is a step down followed by a fast rise,
    whose wide-fit lobe (the other sign, ~0.04 period later) was read as the finish, +63 ms at
    a drive fraction of 0.56; the mean stroke's step sets the sign."""
    p = replace(preset(name), stroke_rate_spm=rate, drive_fraction=drive, recovery_blend=1.0)
    imu = synthetic_session(jax.random.key(9), p, 60.0, SEED_MOCK_REAL, fs=FS)
    hs, ss = _run(imu)
    true_c = np.arange(0.0, 60.0 + 1e-9, p.period)
    f1, err, _ = _score(ss, true_c, np.full(true_c.size, p.period), t_end=hs.t[-1] - p.period)
    assert f1 >= 0.99
    assert abs(np.median(err)) <= 0.010  # s
    s = (ss.t_start > T_SKIP) & ((ss.quality & QUALITY_FLAGS["no_finish"]) == 0)
    assert np.median(ss.drive_fraction[s]) == pytest.approx(drive, rel=0.02)


def test_step_is_a_jump_not_a_kink():
    """The catch's step test: a jump is found where it is (to a tenth of a sample); a sharp V
    (the catch on the water: the acceleration's slope reverses, its value does not jump) and a
    smooth dip are not steps."""
    from rowbayes.strokes._segment import _step_near

    k = np.arange(200, dtype=float)
    at = 100.3  # the jump lies between samples 100 and 101
    jump = np.where(k > at, -3.0, 0.0) + 0.02 * k
    vee = 0.08 * np.abs(k - at) - 4.0
    dip = -4.0 * np.exp(-(((k - at) / 12.0) ** 2))
    Y = np.stack([jump, vee, dip])
    lo, hi = np.full(3, 60), np.full(3, 140)
    pos, jump = _step_near(Y, lo, hi, 4, np.full(3, 0.5))
    assert pos[0] == pytest.approx(100.5, abs=0.1)
    assert jump[0] == pytest.approx(-3.0, rel=0.1)
    assert np.isnan(pos[1]) and np.isnan(pos[2])
