"""Nothing destroyed, nothing silently wrong, every exit clean (issue 18's sweep).

Each test names the item of the sweep it covers. Subprocess tests run the console script's
own entry (``rowbayes.cli.run``), as a user's shell does.
"""

import os
import random
import signal
import stat
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rowbayes._errors import InputError
from rowbayes.cli import main

ROOT = Path(__file__).resolve().parents[1]
SESSION = ROOT / "data" / "synthetic_session_A01.csv"
FEATURES = ROOT / "data" / "seed_cohort_features.csv"
MODEL = ROOT / "models" / "seed_hull_imu.toml"
QUISKE_LEFT = ROOT / "tests" / "data" / "rowingdata" / "quiske_per_stroke_left.csv"
# the console script: `rowbayes ARGS` is this with sys.argv = ["rowbayes", *ARGS]
ENTRY = "import sys; sys.argv[0] = 'rowbayes'; from rowbayes.cli import run; run()"


def rowbayes(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", ENTRY, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=kw.pop("timeout", 300),
        **kw,
    )


def one_error_line(err: str, *needles: str) -> str:
    """The single stderr line of a refused command, checked to contain ``needles``."""
    err = err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    assert err.startswith("rowbayes: error: "), err
    for n in needles:
        assert n in err, (n, err)
    return err


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def never_called(*a, **k):
    raise AssertionError("the work ran before the output was checked")


# ------------------------------------------------------------------------------------------
# 1. an existing --out that is not a regular file is never replaced, --force or not


def _fifo(p):
    os.mkfifo(p)


def _folder(p):
    p.mkdir()


def _dangling(p):
    p.symlink_to(p.parent / "nowhere")


def _device(p):
    if os.getuid() != 0:
        pytest.skip("creating a device node needs root")
    os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a /dev/null twin


@pytest.mark.parametrize("make", [_fifo, _folder, _dangling, _device])
@pytest.mark.parametrize("command", ["simulate", "analyze", "fit"])
def test_out_that_is_not_a_regular_file_is_never_replaced(
    tmp_path, capsys, monkeypatch, make, command
):
    out = tmp_path / ("post.nc" if command == "fit" else "out.csv")
    make(out)
    before = os.lstat(out)
    monkeypatch.setattr("rowbayes.infer.fit_table", never_called)
    monkeypatch.setattr("rowbayes.pipeline.analyze_file", never_called)
    args = {
        "simulate": ["simulate", "--duration", "1"],
        "analyze": ["analyze", str(SESSION)],
        "fit": ["fit", str(FEATURES), "--model", str(MODEL)],
    }[command]
    assert main([*args, "--out", str(out), "--force"]) == 2
    one_error_line(capsys.readouterr().err, str(out))
    after = os.lstat(out)
    assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode)
    assert after.st_ino == before.st_ino
    assert leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------------
# 2. athlete ids are text: '01', '1' and '007' are three athletes


def test_athlete_ids_are_read_as_text(tmp_path):
    from rowbayes.cli import _fit_inputs
    from rowbayes.infer import cohort_data, load_model_spec

    table = pd.read_csv(FEATURES).head(60).copy()
    table["athlete_id"] = ["01"] * 15 + ["1"] * 15 + ["007"] * 15 + ["NA"] * 15
    for name, write in (("t.csv", table.to_csv), ("t.parquet", table.to_parquet)):
        path = tmp_path / name
        write(path, index=False)
        spec = load_model_spec(MODEL)
        got, _ = _fit_inputs([str(path)], tmp_path / "post.nc", spec.features)
        assert sorted(set(got["athlete_id"])) == ["007", "01", "1", "NA"]  # "NA": initials
        assert cohort_data(got, spec).athlete_ids == ("007", "01", "1", "NA")


# ------------------------------------------------------------------------------------------
# 3. gyro logged in deg/s is refused (a hull's |ω| is well under 1 rad/s RMS)


def _scaled_gyro(src: Path, dst: Path, factor: float) -> Path:
    df = pd.read_parquet(src) if src.suffix == ".parquet" else pd.read_csv(src)
    for c in ("gx", "gy", "gz"):
        df[c] = df[c] * factor
    df.to_parquet(dst, index=False) if dst.suffix == ".parquet" else df.to_csv(dst, index=False)
    return dst


DEMO_COHORT = sorted((ROOT / "data" / "demo_cohort").glob("*.parquet"))


@pytest.mark.parametrize("src", [SESSION, *DEMO_COHORT], ids=lambda p: p.name)
def test_gyro_in_deg_per_s_is_refused(tmp_path, src):
    from rowbayes.io import read_imu

    read_imu(src)  # the shipped sample itself passes
    deg = _scaled_gyro(src, tmp_path / f"deg{src.suffix}", 180 / np.pi)
    with pytest.raises(InputError, match="look like deg/s") as err:
        read_imu(deg)
    assert "--gyro-unit deg/s" in str(err.value)
    rec = read_imu(deg, gyro_unit="deg/s")
    assert np.allclose(rec.gyro, read_imu(src).gyro)


# ------------------------------------------------------------------------------------------
# 4. --out equal to an input, and an input given twice


def test_out_that_is_an_input_is_refused(tmp_path, capsys, monkeypatch):
    raw = tmp_path / "session.csv"
    raw.write_bytes(SESSION.read_bytes())
    monkeypatch.setattr("rowbayes.pipeline.analyze_file", never_called)
    assert main(["analyze", str(raw), "--out", str(raw), "--force"]) == 2
    one_error_line(capsys.readouterr().err, "one of the input files")
    assert raw.read_bytes() == SESSION.read_bytes()
    post = tmp_path / "post.nc"
    post.write_bytes(b"precious")
    monkeypatch.setattr("rowbayes.infer.fit_table", never_called)
    assert main(["fit", str(post), "--model", str(MODEL), "--out", str(post), "--force"]) == 2
    one_error_line(capsys.readouterr().err, "one of the input files")
    assert post.read_bytes() == b"precious"


def test_an_input_given_twice_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("rowbayes.pipeline.analyze_file", never_called)
    other = tmp_path / "link.csv"
    other.symlink_to(SESSION)  # another name for the same file
    out = tmp_path / "f.csv"
    for second in (SESSION, other):
        assert main(["analyze", str(SESSION), str(second), "--out", str(out)]) == 2
        one_error_line(capsys.readouterr().err, "given twice", "count twice")
    monkeypatch.setattr("rowbayes.infer.fit_table", never_called)
    post = tmp_path / "post.nc"
    args = ["fit", str(FEATURES), str(FEATURES), "--model", str(MODEL), "--out", str(post)]
    assert main(args) == 2
    one_error_line(capsys.readouterr().err, "given twice")
    assert list(tmp_path.iterdir()) == [other]


# ------------------------------------------------------------------------------------------
# 5. --holdout-every 1 holds out every stroke; a K beyond the strokes holds out none


def test_holdout_every_one_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["fit", str(FEATURES), "--model", str(MODEL), "--out", str(tmp_path / "p.nc"),
              "--holdout-every", "1"])  # fmt: skip
    assert exc.value.code == 2
    assert "every stroke" in capsys.readouterr().err


def test_holdout_beyond_the_strokes_is_refused_in_the_cli_terms(tmp_path, capsys, monkeypatch):
    path = tmp_path / "features.csv"
    pd.read_csv(FEATURES).head(30).to_csv(path, index=False)
    monkeypatch.setattr("rowbayes.infer.fit_table", never_called)
    out = tmp_path / "p.nc"
    args = ["fit", str(path), "--model", str(MODEL), "--out", str(out), "--holdout-every"]
    assert main([*args, "31"]) == 2
    err = one_error_line(capsys.readouterr().err, "--holdout-every 31 holds out no stroke of 30")
    assert "holdout_every" not in err  # the option's name, not the library argument's
    assert not out.exists()


def test_holdout_that_holds_out_nothing_is_refused_before_the_fit(monkeypatch):
    from rowbayes.infer import fit_table, load_model_spec

    spec = load_model_spec(MODEL)
    table = pd.read_csv(FEATURES).head(30)
    monkeypatch.setattr("rowbayes.infer._run.fit_nuts", never_called)
    with pytest.raises(InputError, match="every stroke"):
        fit_table(table, spec, holdout_every=1)
    with pytest.raises(InputError, match="holds out no stroke of the 30"):
        fit_table(table, spec, holdout_every=31)


# ------------------------------------------------------------------------------------------
# 6 and 10. text, infinite and missing-id cells of a features table: refused, row and column


@pytest.mark.parametrize(
    "column, cell, needle",
    [
        ("check_area", "abc", "non-numeric value 'abc'"),
        ("recovery_pitch_rms", "inf", "non-finite value"),
        ("stroke_rate_spm", "-inf", "non-finite value"),
        ("stroke_rate_spm", "30 spm", "non-numeric value '30 spm'"),
        ("athlete_id", "", "missing athlete id"),
    ],
)
def test_bad_cells_of_a_features_table_are_refused(
    tmp_path, capsys, monkeypatch, column, cell, needle
):
    table = pd.read_csv(FEATURES, dtype=str).head(40)
    table.loc[2, column] = cell  # data row 3
    path = tmp_path / "features.csv"
    table.to_csv(path, index=False)
    monkeypatch.setattr("rowbayes.infer.fit_table", never_called)
    out = tmp_path / "post.nc"
    assert main(["fit", str(path), "--model", str(MODEL), "--out", str(out)]) == 2
    one_error_line(capsys.readouterr().err, str(path), "data row 3", f"column '{column}'", needle)
    assert not out.exists()


def test_the_library_refuses_bad_cells_too():
    from rowbayes.infer import check_table

    table = pd.DataFrame({"athlete_id": ["a", None], "x": [1.0, 2.0]})
    with pytest.raises(InputError, match="data row 2: missing athlete id"):
        check_table(table, ["x"])
    table = pd.DataFrame({"athlete_id": [1, 2], "x": [1.0, np.inf]})
    with pytest.raises(InputError, match="data row 2: non-finite"):
        check_table(table, ["x"])
    ok = check_table(pd.DataFrame({"athlete_id": [7, 7], "x": ["1.5", ""]}), ["x"])
    assert list(ok["athlete_id"]) == ["7", "7"]  # empty cells stay missing values


# ------------------------------------------------------------------------------------------
# 10. tracebacks that became error lines


def test_unwritable_folder_is_an_error_line(tmp_path, capsys, monkeypatch):
    import tempfile

    def refuse(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    out = tmp_path / "run.csv"
    assert main(["simulate", "--duration", "1", "--out", str(out)]) == 2
    one_error_line(capsys.readouterr().err, str(out), "Permission denied")
    assert not out.exists()


@pytest.mark.skipif(os.getuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_is_refused_before_the_work(tmp_path, capsys, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    monkeypatch.setattr("rowbayes.infer.fit_table", never_called)
    try:
        assert main(["fit", str(FEATURES), "--model", str(MODEL), "--out", str(ro / "p.nc")]) == 2
        one_error_line(capsys.readouterr().err, "not writable")
        assert main(["figures", "--out", str(ro / "figs")]) == 2
        one_error_line(capsys.readouterr().err, "not writable")
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("make", [_fifo, _dangling, _device])
@pytest.mark.parametrize("command", ["figures", "demo"])
def test_folder_output_that_is_not_a_folder_is_never_replaced(tmp_path, capsys, make, command):
    out = tmp_path / "figs"
    make(out)
    before = os.lstat(out)
    assert main([command, "--out", str(out), "--force"]) == 2
    one_error_line(capsys.readouterr().err, str(out), "not a regular file, not a folder")
    after = os.lstat(out)
    assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode)
    assert after.st_ino == before.st_ino
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs"]


@pytest.mark.parametrize(
    "command, inside, make",
    [
        ("figures", "fig3_kd_rate_sweep.png", _fifo),
        ("demo", "features.csv", _fifo),
        ("demo", "demo_cohort_posterior.nc", _dangling),
        ("demo", "figures/8plus/fig1_baseline_speed_profile.png", _folder),
        ("demo", "figures", lambda p: p.write_text("precious")),
    ],
)
def test_files_in_a_folder_output_are_checked_before_the_work(
    tmp_path, capsys, monkeypatch, command, inside, make
):
    from rowbayes.report import FIGURES

    assert "fig3_kd_rate_sweep.png" in [n for n, _ in FIGURES.values()]
    out = tmp_path / "out"
    (out / inside).parent.mkdir(parents=True, exist_ok=True)
    make(out / inside)
    before = os.lstat(out / inside)
    monkeypatch.setattr("rowbayes.report.make_figures", never_called)
    assert main([command, "--out", str(out), "--force"]) == 2
    one_error_line(capsys.readouterr().err, str(out / inside), "never replaced")
    assert os.lstat(out / inside).st_ino == before.st_ino


def test_unwritable_folder_is_refused_before_the_work_as_any_user(tmp_path, capsys, monkeypatch):
    # root may write into a read-only folder: make the permission check say no instead
    ro = tmp_path / "ro"
    ro.mkdir()
    access = os.access
    monkeypatch.setattr(os, "access", lambda p, m, **k: Path(p) != ro and access(p, m, **k))
    for name in ("rowbayes.infer.fit_table", "rowbayes.pipeline.analyze_file",
                 "rowbayes.report.make_figures"):  # fmt: skip
        monkeypatch.setattr(name, never_called)
    for args in (
        ["fit", str(FEATURES), "--model", str(MODEL), "--out", str(ro / "p.nc")],
        ["analyze", str(SESSION), "--out", str(ro / "f.csv")],
        ["simulate", "--duration", "1", "--out", str(ro / "r.csv")],
        ["figures", "--out", str(ro / "figs")],
        ["demo", "--out", str(ro / "demo")],
    ):
        assert main(args) == 2
        one_error_line(capsys.readouterr().err, str(ro), "not writable", "choose another folder")
    assert list(ro.iterdir()) == []


@pytest.mark.parametrize("command", ["figures", "demo"])
def test_folder_output_that_is_a_file_is_refused(tmp_path, capsys, command):
    out = tmp_path / "x.txt"
    out.write_text("precious")
    assert main([command, "--out", str(out), "--force"]) == 2
    one_error_line(capsys.readouterr().err, "is a file, not a folder")
    assert out.read_text() == "precious"


# ------------------------------------------------------------------------------------------
# 11. simulate refuses a run too large for memory, before allocating it


def test_simulate_refuses_a_huge_run_and_names_the_limit(tmp_path, capsys):
    out = tmp_path / "run.csv"
    t0 = time.perf_counter()
    assert main(["simulate", "--duration", "1e6", "--out", str(out)]) == 2
    assert time.perf_counter() - t0 < 5.0  # refused from duration/dt, nothing simulated
    one_error_line(capsys.readouterr().err, "1,000,000,001 rows", "4,000,000 rows", "--max-rows")
    assert main(["simulate", "--duration", "5", "--dt", "0.002", "--max-rows", "2500",
                 "--out", str(out)]) == 2  # fmt: skip
    one_error_line(capsys.readouterr().err, "2,501 rows")
    assert main(["simulate", "--duration", "5", "--dt", "0.002", "--max-rows", "2501",
                 "--out", str(out)]) == 0  # fmt: skip
    assert len(pd.read_csv(out)) == 2501


# ------------------------------------------------------------------------------------------
# 12. the output's folder and extension are checked before the work


@pytest.mark.parametrize(
    "args, needle",
    [
        (["fit", str(FEATURES), "--model", str(MODEL), "--out", "{tmp}/post.h5"], "'.h5'"),
        (["fit", str(FEATURES), "--model", str(MODEL), "--out", "{tmp}/no/post.nc"], "folder"),
        (["analyze", str(SESSION), "--out", "{tmp}/f.xlsx"], "'.xlsx'"),
        (["analyze", str(SESSION), "--out", "{tmp}/no/f.csv"], "folder"),
        (["simulate", "--duration", "1e4", "--out", "{tmp}/run.txt"], "'.txt'"),
        (["fit", str(FEATURES), "--model", str(MODEL), "--out", "{tmp}", "--force"], "a folder"),
        (["analyze", str(SESSION), "--out", "{tmp}", "--force"], "a folder"),
    ],
)
def test_output_checked_before_the_work(tmp_path, capsys, monkeypatch, args, needle):
    monkeypatch.setattr("rowbayes.infer.fit_table", never_called)
    monkeypatch.setattr("rowbayes.pipeline.analyze_file", never_called)
    monkeypatch.setattr("rowbayes.sim.simulate", never_called)
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    assert main(args) == 2
    one_error_line(capsys.readouterr().err, needle)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------
# 13. analyze has the readers' options, and the readers' hints name them


def test_hints_name_the_cli_options(tmp_path, capsys):
    df = pd.read_csv(SESSION)
    cases = {
        "ms.csv": (df.assign(t=df.t * 1000), "--time-unit ms"),
        "g.csv": (
            df.assign(ax=df.ax / 9.80665, ay=df.ay / 9.80665, az=df.az / 9.80665),
            "--accel-unit g",
        ),  # fmt: skip
        "names.csv": (df.rename(columns={"t": "time"}), "--columns t="),
    }
    for name, (table, hint) in cases.items():
        table.to_csv(tmp_path / name, index=False)
        assert main(["analyze", str(tmp_path / name), "--out", str(tmp_path / "o.csv")]) == 2
        one_error_line(capsys.readouterr().err, hint)
    assert main(["analyze", str(QUISKE_LEFT), "--out", str(tmp_path / "o.csv")]) == 2
    one_error_line(capsys.readouterr().err, "--on-bad-curve nan")
    assert not (tmp_path / "o.csv").exists()


def test_reader_options_are_the_readers_keywords():
    import inspect

    from rowbayes import io

    readers = {"imu-csv": io.read_imu, "parquet": io.read_imu, "quiske": io.read_quiske,
               "speedcoach": io.read_speedcoach, "fit": io.read_fit_strokes}  # fmt: skip
    for fmt, reader in readers.items():
        takes = set(inspect.signature(reader).parameters) - {"path", "format"}
        assert set(io.READER_OPTIONS[fmt]) == takes, fmt


def test_analyze_passes_its_options_to_the_readers(tmp_path, capsys):
    df = pd.read_csv(SESSION)
    odd = pd.DataFrame(
        {
            "time_ms": df.t * 1000,
            **{f"acc_{k}": df[f"a{k}"] / 9.80665 for k in "xyz"},
            **{f"rate_{k}": df[f"g{k}"] * 180 / np.pi for k in "xyz"},
        }
    )
    odd.to_csv(tmp_path / "A01_odd.csv", index=False)
    cols = ",".join(
        ["t=time_ms", *(f"a{k}=acc_{k}" for k in "xyz"), *(f"g{k}=rate_{k}" for k in "xyz")]
    )
    args = ["--columns", cols, "--time-unit", "ms", "--accel-unit", "g", "--gyro-unit", "deg/s"]
    odd = str(tmp_path / "A01_odd.csv")
    assert main(["analyze", odd, *args, "--out", str(tmp_path / "a.csv")]) == 0
    assert main(["analyze", str(SESSION), "--out", str(tmp_path / "b.csv")]) == 0
    a, b = pd.read_csv(tmp_path / "a.csv"), pd.read_csv(tmp_path / "b.csv")
    assert len(a) == len(b) > 50
    np.testing.assert_allclose(a.stroke_rate_spm, b.stroke_rate_spm, rtol=1e-9)
    np.testing.assert_allclose(a.recovery_pitch_rms, b.recovery_pitch_rms, rtol=1e-6)
    # the Quiske export whose curves were all cut: its strokes with their rates, curves empty
    out = tmp_path / "q.csv"
    assert main(["analyze", str(QUISKE_LEFT), "--on-bad-curve", "nan", "--out", str(out)]) == 0
    q = pd.read_csv(out)
    assert len(q) == 25 and q.stroke_rate_spm.notna().all() and q.check_area.isna().all()
    # an option for another format is refused, naming it
    x = str(tmp_path / "x.csv")
    capsys.readouterr()
    assert main(["analyze", str(QUISKE_LEFT), "--time-unit", "ms", "--out", x]) == 2
    one_error_line(capsys.readouterr().err, "--time-unit applies to imu-csv and parquet files")


# ------------------------------------------------------------------------------------------
# 14. messages that name what is wrong


def test_set_with_text_names_the_parameter(tmp_path, capsys):
    assert main(["simulate", "--set", "alpha=abc", "--out", str(tmp_path / "r.csv")]) == 2
    one_error_line(capsys.readouterr().err, "alpha", "takes a number")


@pytest.mark.parametrize(
    "args",
    [
        ["analyze", str(SESSION), "--n-drive", "0"],
        ["analyze", str(SESSION), "--n-recovery", "-5"],
        ["simulate", "--steady", "--n-drive", "0"],
        ["simulate", "--steady", "--n-recovery", "100000"],
        ["analyze", str(SESSION), "--n-drive", "100000"],
        ["analyze", str(SESSION), "--athlete", ""],
        ["analyze", str(SESSION), "--athlete", "a\nb"],
        ["analyze", str(SESSION), "--columns", "t"],
    ],
)
def test_bad_options_are_usage_errors(tmp_path, capsys, args):
    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", str(tmp_path / "o.csv")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error: argument" in err and "Traceback" not in err and "reshape" not in err


def test_model_config_messages(tmp_path, capsys):
    from rowbayes.infer import parse_model_spec

    d = {
        "model": {"preset": "seed"},
        "likelihood": {"features": ["check_area"]},
        "parameters": {"drive_fraction": {"level": "pooled", "loc": [0.0, -1.0]}},
    }
    with pytest.raises(InputError) as err:
        parse_model_spec(d, "m.toml")
    assert "parameters.drive_fraction.loc[1]" in str(err.value) and "locs" not in str(err.value)
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    out = str(tmp_path / "p.nc")
    assert main(["fit", str(FEATURES), "--model", str(empty), "--out", out]) == 2
    err = one_error_line(capsys.readouterr().err, "model.preset", "missing")
    assert "None" not in err
    assert main(["fit", str(FEATURES), "--model", str(tmp_path), "--out", out]) == 2
    one_error_line(capsys.readouterr().err, "is a folder")


def test_third_party_errors_are_cut_at_a_word(tmp_path):
    from rowbayes.io import read_imu
    from rowbayes.io._common import brief

    long = ValueError("word " * 60 + "\nsecond line")
    text = brief(long)
    assert text.startswith("ValueError: word") and text.endswith("word ...")
    assert "second line" not in text and len(text) < 180
    bad = tmp_path / "x.parquet"
    bad.write_bytes(b"PAR1" + b"\x00" * 64 + b"PAR1")
    with pytest.raises(InputError, match=r"not a readable Parquet file \(\w+: ") as err:
        read_imu(bad)
    assert "\n" not in str(err.value)


# ------------------------------------------------------------------------------------------
# 15. a compile-cache folder others can write to is not used


def test_unsafe_compile_cache_is_refused(tmp_path):
    from rowbayes.cli import _unsafe_cache

    own = tmp_path / "own"
    own.mkdir(mode=0o700)
    assert _unsafe_cache(str(own)) is None
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    assert "written by others" in _unsafe_cache(str(shared))
    if os.getuid() == 0:
        theirs = tmp_path / "theirs"
        theirs.mkdir(mode=0o700)
        os.chown(theirs, 65534, 65534)
        assert "another user" in _unsafe_cache(str(theirs))
    # the CLI's setup (global JAX settings: a fresh process) warns and compiles without it
    code = (
        "import jax; from rowbayes.cli import _configure_jax; _configure_jax(); "
        "print(repr(jax.config.jax_compilation_cache_dir))"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["ROWBAYES_COMPILE_CACHE"] = str(shared)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "None"
    assert "rowbayes: warning: compile cache" in out.stderr and "not used" in out.stderr


# ------------------------------------------------------------------------------------------
# 8 and 9. signals end the command: one line, exit 130 / 143, no temporary file left

GC_INTERRUPT = """
import gc, os, signal, sys, time
from rowbayes import cli

def command(args):
    # the interrupt lands in a garbage-collection callback, as it did in JAX's
    def callback(phase, info):
        if phase == "start":
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)
    gc.callbacks.append(callback)
    gc.collect()
    gc.callbacks.remove(callback)
    time.sleep(3)
    print("command finished")
    return 0

cli._cmd_simulate = command
sys.argv = ["rowbayes", "simulate", "--out", sys.argv[1]]
cli.run()
"""

SLOW_WRITE = """
import sys, time
import pandas as pd
from rowbayes import cli

def to_csv(self, path, **kw):
    with open(path, "w") as f:
        f.write("t,x\\n0,1\\n")
    print("writing", flush=True)
    time.sleep(60)

pd.DataFrame.to_csv = to_csv
sys.argv = ["rowbayes", "simulate", "--duration", "1", "--out", sys.argv[1]]
cli.run()
"""


def test_interrupt_in_a_gc_callback_is_not_swallowed(tmp_path):
    out = tmp_path / "run.csv"
    res = subprocess.run(
        [sys.executable, "-c", GC_INTERRUPT, str(out)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 130, res.stderr
    assert "command finished" not in res.stdout
    assert "Exception ignored" not in res.stderr and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == ["rowbayes: interrupted by SIGINT; stopped"]


@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_during_a_write_leaves_nothing(tmp_path, sig, status):
    out = tmp_path / "run.csv"
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_WRITE, str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "writing"
        assert len(leftovers(tmp_path)) == 1  # the hidden temporary file, half written
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == status, err
    assert err.strip().splitlines() == [f"rowbayes: interrupted by {sig.name}; stopped"]
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------
# 7. the console entry ends without the interpreter's teardown (where native pools aborted)

TEARDOWN = """
import atexit, sys
atexit.register(lambda: print("teardown ran"))
sys.argv = ["rowbayes", "simulate", "--duration", "x", "--out", "x.csv"]
from rowbayes.cli import run
run()
"""


def test_the_console_entry_skips_the_interpreter_teardown(tmp_path):
    res = subprocess.run(
        [sys.executable, "-c", TEARDOWN], capture_output=True, text=True, cwd=tmp_path, timeout=60
    )
    assert res.returncode == 2, res.stderr
    assert "teardown ran" not in res.stdout  # atexit and C++ static destructors are skipped
    assert "invalid float value: 'x'" in res.stderr
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------
# 8. an interrupt before the command's own work (while it parses its options) is clean too

EARLY_INTERRUPT = """
import os, signal, sys, time
from rowbayes import cli

parser = cli._parser

def interrupted_parser():
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(5)
    return parser()

cli._parser = interrupted_parser
sys.argv = ["rowbayes", "simulate", "--duration", "1", "--out", sys.argv[1]]
cli.run()
"""


def test_interrupt_while_parsing_the_options_is_clean(tmp_path):
    out = tmp_path / "run.csv"
    res = subprocess.run(
        [sys.executable, "-c", EARLY_INTERRUPT, str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 130, res.stderr
    assert res.stderr.strip().splitlines() == ["rowbayes: interrupted by SIGINT; stopped"]
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------
# 9. once the signal's cleanup has started, no write can create a new temporary file

CLEANUP_RACE = """
import sys, threading, time
from pathlib import Path
from rowbayes import _atomic

folder = Path(sys.argv[1])
_atomic.remove_pending()  # what the signal watcher does before it ends the process
writer = threading.Thread(
    target=_atomic.atomic_write, args=(folder / "late.csv", lambda p: p.write_text("x")),
    daemon=True,
)
writer.start()
time.sleep(1.0)
print(sorted(p.name for p in folder.iterdir()))
"""


def test_no_temporary_file_is_created_after_the_cleanup(tmp_path):
    res = subprocess.run(
        [sys.executable, "-c", CLEANUP_RACE, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"  # the late write waits for the exit, creating nothing


# ------------------------------------------------------------------------------------------
# 7, 8 and 9 under load: the concurrent error case and random interrupts, many times, in
# fresh processes started as the console script is (4 at a time, as in the sweep).
# A failure that happens in 1 run of 15 goes unseen in N runs with probability (14/15)^N:
# N = 30 runs of each case (the default) miss it with 12.6 % for one case and with 1.6 % when
# it can happen in all 60 runs; ROWBAYES_STRESS_RUNS=60 misses it with 1.6 % per case. Cost:
# about 2.3 CPU-seconds per run (the imports of JAX and SciPy), so about 70 s on 2 free cores;
# `pytest -m "not slow"` leaves it out.
# The interrupts land at random moments from the start of the command's own code (the
# interpreter's start-up before it is Python's, not ours) through its imports and reading.

N_RUNS = int(os.environ.get("ROWBAYES_STRESS_RUNS", "30"))
AT_ONCE = 4
# the console script with a line on stdout once rowbayes' entry is about to run
ENTRY_STARTED = (
    "import sys; sys.argv[0] = 'rowbayes'; from rowbayes.cli import run; "
    "print('started', flush=True); run()"
)


@pytest.mark.slow
def test_concurrent_errors_and_interrupts_exit_cleanly(tmp_path):
    short = tmp_path / "short.csv"  # 9.99 s: read, then refused as too short
    short.write_text("".join(SESSION.read_text().splitlines(keepends=True)[:1001]))
    rng = random.Random(18)
    delays = [rng.uniform(0.02, 2.0) for _ in range(N_RUNS)]

    def error_case(i):
        res = rowbayes("analyze", short, "--out", tmp_path / f"e{i}.csv", timeout=120)
        return ("error", res.returncode, res.stderr)

    def interrupt_case(i):
        proc = subprocess.Popen(
            [
                sys.executable,
                "-c",
                ENTRY_STARTED,
                "analyze",
                str(SESSION),
                "--out",
                str(tmp_path / f"i{i}.csv"),
            ],  # fmt: skip
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        started = proc.stdout.readline().strip()
        time.sleep(delays[i])
        finished_first = proc.poll() is not None
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        if started != "started" or finished_first:
            return ("not interrupted", proc.returncode, err)
        return ("interrupt", proc.returncode, err)

    jobs = [(error_case, i) for i in range(N_RUNS)] + [(interrupt_case, i) for i in range(N_RUNS)]
    rng.shuffle(jobs)
    with ThreadPoolExecutor(AT_ONCE) as pool:
        results = list(pool.map(lambda job: job[0](job[1]), jobs))
    bad = []
    for kind, rc, err in results:
        lines = err.strip().splitlines()
        if kind == "error":
            ok = rc == 2 and len(lines) == 1 and "is only 9.99 s long" in lines[0]
        else:
            ok = kind == "interrupt" and rc == 130
            ok &= lines == ["rowbayes: interrupted by SIGINT; stopped"]
        if not ok:
            bad.append((kind, rc, err[-300:]))
    assert not bad, f"{len(bad)} of {len(results)} runs did not exit cleanly: {bad[:3]}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.csv"]  # no output, no temp
