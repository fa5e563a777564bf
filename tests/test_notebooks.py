"""Notebooks are jupytext percent-format scripts; each runs here with small settings."""

import os
import subprocess
import sys
from pathlib import Path

import jupytext
import pytest

NOTEBOOK_DIR = Path(__file__).parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.py"))


def test_every_notebook_is_run_here():
    """Nothing in notebooks/ escapes test_notebook_runs (an .ipynb or another format would), and
    each notebook is a percent-format script that honours the small settings it is run with."""
    files = sorted(
        p for p in NOTEBOOK_DIR.iterdir() if not p.name.startswith(".") and p.name != "__pycache__"
    )
    assert files, "notebooks/ is empty"
    assert files == NOTEBOOKS, f"not run by the tests: {sorted(set(files) - set(NOTEBOOKS))}"
    for path in NOTEBOOKS:
        text = path.read_text()
        assert "format_name: percent" in text, path.name
        assert "ROWBAYES_QUICK" in text, f"{path.name} ignores ROWBAYES_QUICK"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, tmp_path):
    nb = jupytext.read(path)
    assert any(c.cell_type == "markdown" for c in nb.cells)
    env = dict(os.environ, ROWBAYES_QUICK="1", MPLBACKEND="Agg")
    env.pop("XLA_FLAGS", None)
    res = subprocess.run(
        [sys.executable, str(path)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-3000:]
