"""The README's examples run as written: its console blocks' commands in a shell, one after
another in a fresh folder holding the checkout's `data/` and `models/`, then its Python
block. Each command exits 0, and the first and last output lines shown (the headers, with
spaces normalised since a table's column widths follow its values, and the `wrote ...` lines;
not the floating-point values between them) are what it prints."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
BLOCK = re.compile(r"^```(\w+)\n(.*?)^```", re.S | re.M)

pytestmark = pytest.mark.slow


def _blocks(kind: str) -> list[str]:
    return [body for lang, body in BLOCK.findall((ROOT / "README.md").read_text()) if lang == kind]


def _console_examples() -> list[tuple[str, list[str]]]:
    """(command, the output lines shown under it) of every console block."""
    examples = []
    for body in _blocks("console"):
        for chunk in re.split(r"^\$ ", body, flags=re.M)[1:]:
            command, *shown = chunk.rstrip("\n").split("\n")
            examples.append((command, [s for s in shown if s != "..."]))
    return examples


def test_the_readme_has_the_examples_this_test_runs():
    commands = [c.split()[1] for c, _ in _console_examples()]
    assert commands == ["analyze", "fit", "rank"]  # sensor files to a ranking
    (python,) = _blocks("python")
    assert "fit_table" in python


def test_the_readme_examples_run_as_written(tmp_path):
    for name in ("data", "models"):
        (tmp_path / name).symlink_to(ROOT / name)
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "PYTHONPATH")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["ROWBAYES_COMPILE_CACHE"] = str(tmp_path / "cache")
    for command, shown in _console_examples():
        done = subprocess.run(
            ["bash", "-c", command], cwd=tmp_path, env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, (command, done.stderr[-2000:])
        printed = (done.stdout + done.stderr).splitlines()
        words = [" ".join(p.split()) for p in printed]
        assert " ".join(shown[0].split()) in words, (command, shown[0], printed[:5])
        assert shown[-1] in printed, (command, shown[-1], printed[-5:])
    (python,) = _blocks("python")
    done = subprocess.run(
        [sys.executable, "-c", python], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "posterior_from_python.nc").is_file()
    assert "alpha" in done.stdout and "gate" in done.stdout.lower()
