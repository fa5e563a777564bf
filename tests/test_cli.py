"""The command line: outputs, overwrite protection, one-line errors with exit status 2."""

import argparse

import numpy as np
import pandas as pd
import pytest

from rowbayes.cli import main

REQUIRED = [
    "t",
    "x",
    "v",
    "a",
    "theta",
    "omega",
    "s",
    "s_ddot",
    "F_thrust",
    "F_drag",
    "E_in",
    "E_drag",
    "E_k",
    "W_dist",
    "ax",
    "ay",
    "az",
    "gx",
    "gy",
    "gz",
]


def test_simulate_writes_the_documented_columns(tmp_path):
    out = tmp_path / "run.csv"
    assert (
        main(
            [
                "simulate",
                "--preset",
                "8+",
                "--duration",
                "5",
                "--dt",
                "0.002",
                "--set",
                "alpha=100",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    df = pd.read_csv(out)
    assert set(REQUIRED) <= set(df.columns)
    assert len(df) == 2501
    assert df.t.iloc[-1] == pytest.approx(5.0)
    assert np.all(np.isfinite(df.to_numpy()))


def test_simulate_steady_writes_one_periodic_stroke(tmp_path):
    out = tmp_path / "stroke.parquet"
    assert main(["simulate", "--steady", "--model", "baseline", "--out", str(out)]) == 0
    df = pd.read_parquet(out)
    assert set(REQUIRED) <= set(df.columns)
    assert df.t.iloc[-1] == pytest.approx(2.0)  # one 30 spm stroke
    assert df.v.iloc[-1] == pytest.approx(df.v.iloc[0], rel=1e-9)


def test_simulate_the_1x_preset(tmp_path):
    from rowbayes.sim import preset, steady_state

    out = tmp_path / "stroke.csv"
    assert main(["simulate", "--preset", "1x", "--steady", "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert set(REQUIRED) <= set(df.columns)
    assert df.t.iloc[-1] == pytest.approx(60.0 / 34.0)  # one stroke at the 1x's 34 spm
    assert df.x.iloc[-1] / df.t.iloc[-1] == pytest.approx(
        float(steady_state(preset("1x")).v_mean), rel=1e-3
    )


def test_refuses_to_overwrite_without_force(tmp_path, capsys):
    out = tmp_path / "run.csv"
    out.write_text("precious\n")
    assert main(["simulate", "--duration", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--force" in err and str(out) in err
    assert out.read_text() == "precious\n"
    assert main(["simulate", "--duration", "1", "--out", str(out), "--force"]) == 0
    assert out.read_text() != "precious\n"


@pytest.mark.parametrize(
    "args, expect",
    [
        (["--set", "drive_fraction=1.2"], "drive_fraction=1.2 is outside its range (0, 1)"),
        (["--set", "nonsense=1"], "unknown parameter 'nonsense'"),
        (["--set", "alpha"], "is not name=value"),
        (["--dt", "0.5"], "dt=0.5 s is too coarse"),
        (["--out-format-typo"], None),
    ],
)
def test_bad_input_is_one_line_exit_2_and_no_file(tmp_path, capsys, args, expect):
    out = tmp_path / "run.csv"
    if expect is None:  # argparse's own usage errors also exit 2
        with pytest.raises(SystemExit) as exc:
            main(["simulate", *args, "--out", str(out)])
        assert exc.value.code == 2
    else:
        assert main(["simulate", *args, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("rowbayes: error:") and expect in err and "\n" not in err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary left behind either


def test_unknown_output_format(tmp_path, capsys):
    assert main(["simulate", "--duration", "1", "--out", str(tmp_path / "run.xlsx")]) == 2
    assert ".csv or .parquet" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_figures_writes_the_presets_pngs_and_protects_them(tmp_path, capsys, monkeypatch):
    """The command's wiring and its refusal to overwrite. What `make_figures` draws (every
    figure of the seed and 8+ presets, `--quick`, as valid PNGs) is checked from an installed
    wheel in tests/test_demo_wheel.py, whose demo makes the same calls; drawing them again
    here took 80 s of the suite."""
    import rowbayes.report as report
    from rowbayes.report import figure_files

    calls = []

    def make_figures(out, preset_name, quick=False):
        calls.append((preset_name, quick))
        paths = [out / n for n in figure_files(preset_name)]
        for p in paths:
            p.write_bytes(b"\x89PNG\r\n\x1a\n")
        return paths

    monkeypatch.setattr(report, "make_figures", make_figures)
    assert main(["figures", "--preset", "8+", "--out", str(tmp_path), "--quick"]) == 0
    assert calls == [("8+", True)]
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    # the seed cohort's figures 11 and 12 are the seed preset's only
    assert len(pngs) == 10 and pngs == sorted(figure_files("8+"))
    assert capsys.readouterr().out.split() == [str(tmp_path / n) for n in figure_files("8+")]
    assert main(["figures", "--preset", "8+", "--out", str(tmp_path)]) == 2
    assert "--force" in capsys.readouterr().err
    assert len(calls) == 1  # refused before drawing anything
    assert main(["figures", "--preset", "8+", "--out", str(tmp_path), "--force"]) == 0
    assert calls[-1] == ("8+", False)


def test_help_for_every_subcommand(capsys):
    from rowbayes.cli import _parser

    (sub,) = [a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction)]
    assert set(sub.choices) == {
        "simulate",
        "figures",
        "analyze",
        "fit",
        "rank",
        "lineup",
        "seatrace",
        "design",
        "report",
        "demo",
    }
    studies = [f"design {s}" for s in ("identifiability", "sbc", "protocol")]
    for cmd in [*sub.choices, *studies]:
        with pytest.raises(SystemExit) as exc:
            main([*cmd.split(), "--help"])
        assert exc.value.code == 0
        assert f"usage: rowbayes {cmd}" in capsys.readouterr().out


def test_demo_never_writes_into_a_folder_that_holds_no_demo_run(tmp_path, capsys):
    """Every step of the demo runs in tests/test_demo_wheel.py, from an installed wheel."""
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("precious")
    assert main(["demo", "--out", str(out), "--quick"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(out) in err and "holds no demo run" in err and "--force" in err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "precious"


def test_compilation_cache_folder_from_the_environment(monkeypatch, tmp_path):
    from rowbayes.cli import _compilation_cache_dir

    monkeypatch.setenv("ROWBAYES_COMPILE_CACHE", "off")
    assert _compilation_cache_dir() is None
    monkeypatch.setenv("ROWBAYES_COMPILE_CACHE", str(tmp_path / "c"))
    assert _compilation_cache_dir() == str(tmp_path / "c")
    monkeypatch.delenv("ROWBAYES_COMPILE_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _compilation_cache_dir() == str(tmp_path / "xdg" / "rowbayes" / "jax")


def test_the_cli_keeps_small_compiled_programs_in_its_cache(tmp_path):
    """In a fresh process (the settings are global): the CLI's JAX setup points the persistent
    cache at the folder, keeps programs however quickly they compiled, and bounds the cache (a
    bounded cache is also one that JAX locks, so concurrent processes never read each other's
    half-written entries)."""
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json, jax; from rowbayes.cli import _configure_jax; _configure_jax(); "
        "print(json.dumps([jax.config.jax_compilation_cache_dir, "
        "jax.config.jax_persistent_cache_min_compile_time_secs, jax.config.jax_enable_x64, "
        "jax.config.jax_compilation_cache_max_size]))"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["ROWBAYES_COMPILE_CACHE"] = str(tmp_path / "cache")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    settings = json.loads(out.stdout.strip().splitlines()[-1])
    assert settings == [str(tmp_path / "cache"), 0.0, True, 2 * 1024**3]


def test_cli_keeps_compiled_programs_between_runs(tmp_path):
    """A fresh `rowbayes` process writes its compiled programs to the cache folder (private),
    and a second identical run reads them instead of compiling (JAX's cache-hit counter)."""
    import os
    import subprocess
    import sys

    cache = tmp_path / "cache"
    env = {
        **os.environ,
        "ROWBAYES_COMPILE_CACHE": str(cache),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",  # cache even quick compilations
    }
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    script = (
        "import sys, jax.monitoring as m; hits = []; "
        "m.register_event_listener(lambda e, **k: hits.append(e) if e.endswith('cache_hits') "
        "else None); from rowbayes.cli import main; "
        "r = main(['simulate', '--steady', '--model', 'baseline', '--out', sys.argv[1]]); "
        "print('hits', len(hits)); sys.exit(r)"
    )
    runs = []
    for name in ("a.csv", "b.csv"):
        out = subprocess.run(
            [sys.executable, "-c", script, str(tmp_path / name)],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert out.returncode == 0, out.stderr
        runs.append(int(out.stdout.split("hits")[-1]))
        assert any(cache.iterdir())
    assert (cache.stat().st_mode & 0o077) == 0
    assert runs[0] == 0 and runs[1] > 0
