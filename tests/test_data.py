"""The sample data shipped in data/ is what data/make_samples.py generates, found by
rowbayes.sample_data."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

DATA = Path(__file__).parents[1] / "data"


def test_synthetic_session_regenerates():
    spec = importlib.util.spec_from_file_location("make_samples", DATA / "make_samples.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    fresh = mod.synthetic_session()
    shipped = pd.read_csv(DATA / "synthetic_session_A01.csv")
    assert list(shipped.columns) == ["t", "ax", "ay", "az", "gx", "gy", "gz"]
    np.testing.assert_allclose(shipped.to_numpy(), fresh.to_numpy(), atol=2e-6)


def test_real_samples_are_unchanged_licensed_copies():
    """data/rowingdata/ holds files of the rowingdata package, byte for byte the copies under
    tests/data/rowingdata/ (whose README records their source), with the same MIT licence."""
    here, source = DATA / "rowingdata", Path(__file__).parent / "data" / "rowingdata"
    licence = (here / "LICENSE").read_text()
    assert licence.startswith("MIT License") and "Sander Roosendaal" in licence
    assert licence == (source / "LICENSE").read_text()
    samples = sorted(p.name for p in here.iterdir() if p.name != "LICENSE")
    assert "quiske_per_stroke_new.csv" in samples  # what `rowbayes demo` analyses
    for name in samples:
        assert (here / name).read_bytes() == (source / name).read_bytes(), name


def test_sample_data_finds_what_ships_and_names_what_does_not():
    from rowbayes import InputError, sample_data

    root = sample_data()
    assert root.is_dir() and sorted(p.name for p in root.iterdir() if p.is_dir())[-2:] == [
        "models",
        "samples",
    ]
    assert sample_data("samples") == DATA.resolve()
    features = sample_data("samples/seed_cohort_features.csv")
    assert features.read_bytes() == (DATA / "seed_cohort_features.csv").read_bytes()
    assert sample_data("models/seed_hull_imu.toml").read_text().startswith("# Seed preset")
    with pytest.raises(InputError, match="no sample data named 'models/x.toml'") as err:
        sample_data("models/x.toml")
    assert "models/seed_hull_imu.toml" in str(err.value) and "\n" not in str(err.value)
    for outside in ("../cli.py", "/etc/hostname", "nope"):
        with pytest.raises(InputError, match="choose one of: models, samples"):
            sample_data(outside)


def test_seed_cohort_regenerates():
    """rowbayes.study.seed_cohort (what make_samples.py writes) gives the shipped cohort."""
    from rowbayes.study import seed_cohort

    fresh, truth = seed_cohort()
    shipped = pd.read_csv(DATA / "seed_cohort_features.csv", dtype={"athlete_id": str})
    assert list(fresh.columns) == list(shipped.columns)
    assert (fresh.athlete_id.to_numpy() == shipped.athlete_id.to_numpy()).all()
    numbers = shipped.columns.drop(["athlete_id", "session_id"])
    got, want = fresh[numbers].to_numpy(float), shipped[numbers].to_numpy(float)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-8, equal_nan=True)
    pd.testing.assert_frame_equal(truth, pd.read_csv(DATA / "seed_cohort_truth.csv"))
