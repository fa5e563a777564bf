"""`rowbayes demo` from a wheel installed in a fresh venv outside the checkout: the package
finds its sample data and model configs wherever it is installed, goes from sensor files to
the report, and a rerun reuses the steps whose files are unchanged.

One demo run (its tiny settings, ``--quick``) serves every test here; its dependencies come
from the environment running the tests, on ``sys.path`` after the venv's own site-packages,
so ``rowbayes`` itself can only come from the wheel."""

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from rowbayes.report import figure_files

ROOT = Path(__file__).parents[1]
STEPS = 10  # the demo's steps, as it numbers them: [demo i/10]

pytestmark = pytest.mark.slow


def _run(args, cwd, env, check=True):
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    if check and done.returncode != 0:
        raise AssertionError(f"{args} exited {done.returncode}:\n{done.stdout}\n{done.stderr}")
    return done


def _files(folder: Path) -> dict[str, int]:
    """Every file under ``folder`` -> its modification time [ns]."""
    return {
        str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()
    }


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    # build from a copy of what the wheel is made of: the build leaves no build/ in the checkout
    src = base / "src"
    shutil.copytree(
        ROOT / "rowbayes", src / "rowbayes", ignore=shutil.ignore_patterns("__pycache__")
    )
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    pip = [sys.executable, "-m", "pip"]
    _run([*pip, "wheel", "--no-deps", "-q", "-w", str(base / "dist"), str(src)], base, None)
    (wheel,) = (base / "dist").glob("rowbayes-*.whl")
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], base, None)
    python = venv / "bin" / "python"
    _run(
        [*pip, "--python", str(python), "install", "--no-deps", "--no-index", "-q", str(wheel)],
        base,
        None,
    )
    site = Path(
        _run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
            base,
            None,
        ).stdout.strip()
    )
    # a .pth appends the test environment's packages after the venv's own (PYTHONPATH would
    # put them first); its editable-install hooks are not run from there
    deps = dict.fromkeys([sysconfig.get_path("purelib"), sysconfig.get_path("platlib")])
    (site / "test_dependencies.pth").write_text("".join(f"{p}\n" for p in deps))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "XLA_FLAGS")}
    env["ROWBAYES_COMPILE_CACHE"] = str(base / "jax-cache")  # the reruns compile less
    work = base / "work"  # the working directory: nowhere near the checkout
    work.mkdir()
    where = _run([str(python), "-c", "import rowbayes; print(rowbayes.__file__)"], work, env)
    command = [str(venv / "bin" / "rowbayes"), "demo", "--out", "out", "--quick"]
    first = _run(command, work, env)
    files = _files(work / "out")
    again = _run(command, work, env)
    return {
        "venv": venv,
        "work": work,
        "out": work / "out",
        "env": env,
        "command": command,
        "where": Path(where.stdout.strip()),
        "first": first,
        "files": files,
        "again": again,
    }


def test_rowbayes_comes_from_the_installed_wheel(demo):
    assert demo["where"].is_relative_to(demo["venv"])
    assert not demo["where"].is_relative_to(ROOT)
    # the demo's model config is the package's copy, in the venv
    (line,) = [s for s in demo["first"].stdout.splitlines() if s.startswith("$ rowbayes design")]
    model = Path(line.split("--model ")[1].split()[0])
    assert model.is_relative_to(demo["venv"]) and model.name == "seed_hull_imu.toml"


def test_demo_goes_from_sensor_files_to_the_report(demo):
    stdout = demo["first"].stdout
    assert stdout.rstrip().splitlines()[-1].startswith(f"report: {Path('out') / 'report.html'}")
    for i in range(1, STEPS + 1):
        assert f"[demo {i}/{STEPS}]" in stdout
    for command in ("rank", "lineup", "design identifiability", "report"):
        assert f"$ rowbayes {command} " in stdout
    out = demo["out"]
    html = (out / "report.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and "<script" not in html
    written = set(demo["files"])
    pngs = {p for p in written if p.endswith(".png") and p.startswith("figures/")}
    assert len(pngs) == 12 + 10  # figures 1-12 for the seed preset, 1-10 for the 8+
    for folder, preset in (("seed", "seed"), ("8plus", "8+")):  # `rowbayes figures` draws these
        assert {f"figures/{folder}/{n}" for n in figure_files(preset)} <= pngs
    for p in pngs:
        assert (out / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p
    assert {
        "demo.json",
        "steady_state_summary.csv",
        "synthetic_session_mock_real.csv",
        "features.csv",
        "demo_cohort_features.csv",
        "demo_cohort_posterior.nc",
        "ranks.csv",
        "ranks.pairwise.csv",
        "lineups.csv",
        "identifiability/summary.md",
        "report.html",
    } <= written
    import pandas as pd

    from rowbayes.sim import BOATS

    cohort = sorted(p.stem for p in (ROOT / "data" / "demo_cohort").glob("*.parquet"))
    ranks = pd.read_csv(out / "ranks.csv", dtype={"athlete_id": str})
    assert sorted(ranks.athlete_id) == cohort
    (boat,) = [s.split(":")[0] for s in stdout.splitlines() if ": the largest sculling boat" in s]
    seats = [c for c in pd.read_csv(out / "lineups.csv", dtype=str) if c.startswith("seat_")]
    assert len(seats) == BOATS[boat]["seats"] and not BOATS[boat]["sweep"]
    feats = pd.read_csv(out / "features.csv")
    assert set(feats.session_id) == {"synthetic_session_A01", "quiske_per_stroke_new"}


def test_a_rerun_reuses_every_finished_step(demo):
    stdout = demo["again"].stdout
    assert stdout.count(": reused (") == STEPS, stdout
    assert "$ rowbayes" not in stdout  # no command ran
    assert _files(demo["out"]) == demo["files"]  # none rewritten, demo.json included


def test_other_settings_are_refused_and_a_changed_file_redoes_its_step(demo):
    full = [c for c in demo["command"] if c != "--quick"]
    refused = _run(full, demo["work"], demo["env"], check=False)
    assert refused.returncode == 2
    assert "other settings" in refused.stderr and "--force" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    out = demo["out"]
    # what a write that is not atomic leaves when interrupted: a truncated table
    pairwise = out / "ranks.pairwise.csv"
    pairwise.write_text(pairwise.read_text()[:40])
    before = _files(out)
    again = _run(demo["command"], demo["work"], demo["env"]).stdout
    redone = {
        line.split("] ")[1]
        for line in again.splitlines()
        if line.startswith("[demo ") and ": done in " in line
    }
    redone = {r.split(":")[0] for r in redone}
    assert redone == {"rank", "report"}, again
    after = _files(out)
    changed = {f for f in after if after[f] != before.get(f)}
    assert changed == {"ranks.csv", "ranks.pairwise.csv", "report.html", "demo.json"}
