"""Where the sample data and model configs shipped inside the package are."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from ._errors import InputError

__all__ = ["sample_data"]


def sample_data(name: str = "") -> Path:
    """Path of a file or folder shipped with rowbayes; ``name`` is relative to the shipped
    data folder, and ``""`` gives the folder itself.

    What ships (the repository's ``data/`` and ``models/`` are links to these folders):

    - ``samples/synthetic_session_A01.csv``: two minutes of mock-real hull IMU (``8+`` preset).
    - ``samples/seed_cohort_features.csv``, ``samples/seed_cohort_truth.csv``: the seed paper's
      36-athlete cohort, analysed (:func:`rowbayes.study.seed_cohort`), and its truth.
    - ``samples/demo_cohort/A01.parquet`` …: six of those athletes as raw hull-IMU sessions,
      with ``samples/demo_cohort_truth.csv`` (what ``rowbayes demo`` fits).
    - ``samples/seatrace_example.csv``, ``…_sides.csv``, ``…_truth.csv``: a seat-racing matrix.
    - ``samples/rowingdata/quiske_per_stroke_new.csv``: a real Quiske export (MIT, with its
      ``LICENSE``).
    - ``models/*.toml``: the model configs (``models/seed_hull_imu.toml``,
      ``models/eight_hull_imu.toml``, …; docs/inference.md).

    Raises :class:`~rowbayes.InputError` for a name that is not shipped, or when rowbayes is
    installed inside a zip archive (its files then have no path on disk).

    >>> sample_data("models/seed_hull_imu.toml").name
    'seed_hull_imu.toml'
    """
    root = files("rowbayes") / "_data"
    if not isinstance(root, Path):
        raise InputError(
            "rowbayes is installed inside a zip archive, where its sample data has no path",
            fix="install it unpacked (pip install rowbayes)",
        )
    path = (root / name).resolve()
    if path.exists() and path.is_relative_to(root.resolve()):
        return path
    folder = (root / name).parent
    if not folder.resolve().is_relative_to(root.resolve()) or not folder.is_dir():
        folder = root
    shipped = sorted(
        str(p.relative_to(root)) for p in folder.iterdir() if not p.name.startswith(("_", "."))
    )
    raise InputError(f"no sample data named {name!r}", fix=f"choose one of: {', '.join(shipped)}")
