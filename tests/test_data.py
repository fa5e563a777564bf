"""The sample data shipped in data/ is what data/make_samples.py generates."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd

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
