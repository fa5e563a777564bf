"""Notebooks are jupytext percent-format scripts; each runs here with small settings."""

import os
import subprocess
import sys
from pathlib import Path

import jupytext
import pytest

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.py"))


def test_there_are_notebooks():
    assert NOTEBOOKS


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
