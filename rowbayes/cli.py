"""``rowbayes`` command line: a thin shell over the library.

User mistakes print one line, ``rowbayes: error: ...``, and exit with status 2. Ctrl-C
(SIGINT) and SIGTERM print one line, remove the temporary files of writes in progress and exit
with status 130 and 143.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import math
import os
import signal
import sys
import threading
from pathlib import Path

from ._errors import InputError
from ._jax import STUDY_HOST_DEVICES

# the process's JAX settings live in ._jax (a study's workers make them too); the old names stay
from ._jax import compilation_cache_dir as _compilation_cache_dir  # noqa: F401
from ._jax import configure_jax as _configure_jax
from ._jax import unsafe_cache as _unsafe_cache  # noqa: F401

__all__ = ["main", "run"]

EXIT_USAGE = 2
EXIT_GATE = 3  # --strict and the diagnostics gate failed
FIT_DRAWS = 1000  # `rowbayes fit`'s draws and warmup per chain, which the demo fits with too
#: Exit status per signal that ends a command: 128 + the signal number, as a shell reports it.
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}
#: ``simulate`` refuses to produce more rows than this without ``--max-rows``.
MAX_ROWS = 4_000_000
MIN_STEPS = 4  # fewest RK4 steps / phase-grid points per stroke phase
MAX_STEPS = 10_000  # most: far finer than any use, and a bound on memory and time


def _parse_set(items: list[str]) -> dict[str, object]:
    """``name=value`` pairs from ``--set``; numbers become floats, other values stay strings
    (for the parameters that take a name, e.g. ``recovery_shape=blend``)."""
    out: dict[str, object] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise InputError(f"--set {item!r} is not name=value", fix="e.g. --set alpha=1.5")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            out[name.strip()] = value.strip()
    return out


def _params(preset_name: str, overrides: dict[str, object]):
    from .sim import preset

    base = preset(preset_name)
    for name, value in overrides.items():
        default = getattr(base, name, None)
        if isinstance(value, str) and default is not None and not isinstance(default, str):
            raise InputError(
                f"--set {name}={value!r}: parameter {name} takes a number",
                fix=f"e.g. --set {name}={float(default):g}",
            )
    try:
        return preset(preset_name, **overrides)
    except (ValueError, TypeError) as err:
        raise InputError(
            str(err), fix="see `rowbayes simulate --help` and docs/simulator.md#presets"
        )


def _check_size(duration: float, dt: float, max_rows: int) -> None:
    """Refuse a transient run whose table would not fit in memory, before allocating it."""
    import math

    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration {duration:g} s must be a positive number of seconds")
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(f"--dt {dt:g} s must be a positive number of seconds")
    rows = math.floor(duration / dt) + 1
    if rows > max_rows:
        raise InputError(
            f"--duration {duration:g} s at --dt {dt:g} s is {rows:,} rows "
            f"(about {rows * _BYTES_PER_ROW / 1e9:.3g} GB in memory), above the limit of "
            f"{max_rows:,} rows",
            fix="shorten --duration, raise --dt, or raise the limit with --max-rows",
        )


# Memory a transient simulation needs per output row [bytes]: its 20 float64 columns as JAX
# arrays, NumPy copies and the DataFrame, and the integrator's state history.
_BYTES_PER_ROW = 1000


# ---------------------------------------------------------------------------------------------
def _cmd_simulate(args) -> int:
    import jax
    import pandas as pd

    from ._atomic import TABLE_SUFFIXES, check_writable, write_table
    from .sim import (
        SEED_MOCK_REAL,
        corrupt_imu,
        logger_channels,
        simulate,
        steady_state,
        synthetic_imu,
    )

    out = check_writable(args.out, args.force, TABLE_SUFFIXES)
    for flag, given in (
        ("--mock-real", args.mock_real is not None),
        ("--gps-rate", args.gps_rate is not None),
        ("--power", args.power is not None),
    ):
        if given and args.steady:
            raise InputError(f"{flag} needs a transient run", fix="drop --steady")
    for flag, rate in (("--gps-rate", args.gps_rate), ("--power", args.power)):
        if rate is not None and not 0 < rate <= 1.0 / args.dt:
            raise InputError(
                f"{flag} {rate:g} Hz must be positive and at most the simulation's rate "
                f"1/--dt = {1.0 / args.dt:g} Hz"
            )
    for flag, sd in (("--gps-noise", args.gps_noise), ("--power-noise", args.power_noise)):
        if not sd >= 0:
            raise InputError(f"{flag} {sd:g} must be >= 0")
    if not args.steady:
        _check_size(args.duration, args.dt, args.max_rows)
    p = _params(args.preset, _parse_set(args.set))
    try:
        if args.steady:
            motion = steady_state(
                p, n_drive=args.n_drive, n_recovery=args.n_recovery, model=args.model
            )
        else:
            motion = simulate(p, args.duration, args.dt, model=args.model)
    except ValueError as err:
        raise InputError(str(err)) from None
    cols = motion.columns()
    imu = synthetic_imu(motion, p, convention=args.imu_convention)
    if args.mock_real is not None:
        imu = corrupt_imu(jax.random.key(args.mock_real), imu, SEED_MOCK_REAL)
    df = pd.DataFrame(cols)
    for k in ("ax", "ay", "az", "gx", "gy", "gz"):
        df[k] = pd.Series(imu[k]).to_numpy()
    if args.gps_rate is not None or args.power is not None:
        logger = logger_channels(
            jax.random.key(args.logger_seed),
            motion,
            gps_rate=args.gps_rate,
            speed_noise=args.gps_noise,
            power_rate=args.power,
            power_noise=args.power_noise,
        )
        for k, col in logger.items():
            df[k] = col
    write_table(df, out, force=args.force)
    if args.steady:
        msg = (
            f"steady stroke: v_mean={float(motion.v_mean):.4f} m/s, "
            f"power={float(motion.power):.0f} W, "
            f"W_dist/E_in={float(motion.disturbance_fraction):.4f}, "
            f"residual={float(motion.residual):.1e}"
        )
    else:
        msg = f"{df.shape[0]} rows, {float(df.t.iloc[-1]):.2f} s simulated"
    print(f"wrote {out}: {msg}", file=sys.stderr)
    return 0


def _cmd_figures(args) -> int:
    from .report import figure_files, make_figures

    out = _output_folder(args.out)
    names = figure_files(args.preset)
    if out.exists() and not args.force:
        clash = [n for n in names if (out / n).exists()]
        if clash:
            raise InputError(
                f"figures already there ({clash[0]}, ...)",
                path=out,
                fix="pass --force to overwrite them",
            )
    _check_outputs_in(out, names, args.force)
    for path in make_figures(out, args.preset, quick=args.quick):
        print(path)
    return 0


def _output_folder(raw: str) -> Path:
    """``--out`` of a command that writes a folder of files: an existing folder, or a new one
    whose nearest existing parent is a folder we may write in."""
    from ._atomic import check_folder

    out = Path(raw)
    if os.path.lexists(out) and not out.is_dir():
        kind = "a file" if out.is_file() else "not a regular file"
        raise InputError(
            f"--out is {kind}, not a folder; it is never replaced",
            path=out,
            fix="give a folder name",
        )
    parent = out
    while not parent.exists():
        parent = parent.parent
    check_folder(parent)
    return out


def _check_outputs_in(out: Path, files, force: bool, folders=()) -> None:
    """Before the work of a command that writes a folder of files: each of ``files`` (paths
    in ``out``) must be new or, with ``force``, a regular file; each of ``folders`` new or
    a folder."""
    from ._atomic import check_writable

    for sub in folders:
        p = out / sub
        if os.path.lexists(p) and not p.is_dir():
            raise InputError(
                "exists and is not a folder; it is never replaced",
                path=p,
                fix="remove it, or choose another --out",
            )
    for name in files:
        if os.path.lexists(out / name):
            check_writable(out / name, force)


#: `demo`'s record in its --out folder: its settings and, per finished step, the sha256 of
#: each file the step wrote (see _demo_done).
_DEMO_MANIFEST = "demo.json"
_DEMO_FIGURES = {"figures/seed": "seed", "figures/8plus": "8+"}  # folder -> preset
_DEMO_STUDY = "identifiability"
_DEMO_MODEL = "seed_hull_imu"  # a model config in rowbayes/_data/models (the top-level models/)


def _demo_steps() -> dict:
    """The demo's steps in order: name -> (the step, the files it writes in --out, the steps
    whose files it reads). A step is redone when one of those was redone in the same run."""
    from .report import figure_files

    figures = [f"{d}/{n}" for d, preset in _DEMO_FIGURES.items() for n in figure_files(preset)]
    study = [f"{_DEMO_STUDY}/{n}" for n in ("identifiability.csv", "summary.md", "summary.json")]
    return {
        "figures": (_demo_figures, figures, ()),
        "steady state": (_demo_steady_state, ["steady_state_summary.csv"], ()),
        "mock-real session": (_demo_mock_real, ["synthetic_session_mock_real.csv"], ()),
        "analyze samples": (_demo_samples, ["features.csv"], ()),
        "analyze cohort": (_demo_cohort, ["demo_cohort_features.csv"], ()),
        "fit": (_demo_fit, ["demo_cohort_posterior.nc"], ("analyze cohort",)),
        "rank": (_demo_rank, ["ranks.csv", "ranks.pairwise.csv"], ("fit",)),
        "lineup": (_demo_lineup, ["lineups.csv"], ("fit",)),
        "identifiability": (_demo_identifiability, study, ("analyze cohort",)),
        "report": (
            _demo_report,
            ["report.html"],
            ("analyze cohort", "fit", "rank", "lineup", "identifiability"),
        ),
    }


def _cmd_demo(args) -> int:
    import time

    from ._samples import sample_data

    out = _output_folder(args.out)
    settings = {"quick": args.quick, "rowbayes": importlib.metadata.version("rowbayes")}
    done, skipped = _demo_done(out, settings, args.force)
    steps = _demo_steps()
    written = [f for _, outputs, _ in steps.values() for f in outputs]
    # the folder is new, an earlier demo's or given with --force: the demo's files in it may be
    # replaced, never a folder, link or device where one of them belongs
    folders = ("figures", *_DEMO_FIGURES, _DEMO_STUDY)
    _check_outputs_in(out, [_DEMO_MANIFEST, *written], True, folders)
    out.mkdir(parents=True, exist_ok=True)
    record = {"settings": settings, "done": done, "skipped": skipped}
    redone: set[str] = set()
    # the sample data and model configs ship inside the package: found wherever it is installed
    data = sample_data()
    for i, (name, (step, outputs, needs)) in enumerate(steps.items(), 1):
        head = f"[demo {i}/{len(steps)}] {name}"
        if name in done and not redone.intersection(needs):
            why = record["skipped"].get(name)
            was = f"skipped before: {why}" if why else f"{len(done[name])} files, unchanged"
            print(f"{head}: reused ({was})")
            continue
        print(f"\n{head}")
        record["done"].pop(name, None)  # until it has finished again
        record["skipped"].pop(name, None)
        _write_demo_record(out, record)
        for f in outputs:  # an earlier run's, which a later step must not take for this one's
            (out / f).unlink(missing_ok=True)
        t0 = time.perf_counter()
        skipped = step(out, data, args.quick)
        if skipped:
            record["skipped"][name] = skipped
            print(f"{head}: skipped: {skipped}")
        record["done"][name] = {f: _digest(out / f) for f in outputs if (out / f).is_file()}
        _write_demo_record(out, record)
        redone.add(name)
        print(f"{head}: done in {time.perf_counter() - t0:.0f} s")
    print(f"\nreport: {out / 'report.html'} (self-contained: open it in a browser)")
    return 0


def _demo_done(out: Path, settings: dict, force: bool) -> tuple[dict, dict]:
    """The steps of an earlier demo run in ``out`` with these settings whose files are all as
    it wrote them (by sha256): what a rerun reuses. A folder that is not empty and holds no
    demo run, or one with other settings, is refused without ``force``; ``force`` reuses
    nothing. Also returns why the reused steps that were skipped were skipped."""
    import json

    if not out.is_dir() or not any(out.iterdir()):
        return {}, {}
    try:
        record = json.loads((out / _DEMO_MANIFEST).read_text())
    except (OSError, ValueError):
        record = None
    if force:
        return {}, {}
    if not isinstance(record, dict) or not isinstance(record.get("done"), dict):
        raise InputError(
            "demo output folder is not empty and holds no demo run",
            path=out,
            fix="pass --force to write the demo's files into it, or choose another --out",
        )
    if record.get("settings") != settings:
        raise InputError(
            "demo output folder holds a demo run with other settings (or another version)",
            path=out,
            fix="pass --force to redo it, or choose another --out",
        )
    done = {
        name: files
        for name, files in record["done"].items()
        if isinstance(files, dict)
        and all((out / f).is_file() and _digest(out / f) == d for f, d in files.items())
    }
    skipped = record.get("skipped") if isinstance(record.get("skipped"), dict) else {}
    return done, {k: v for k, v in skipped.items() if k in done}


def _write_demo_record(out: Path, record: dict) -> None:
    import json

    from ._atomic import atomic_write

    text = json.dumps(record, indent=2, sort_keys=True) + "\n"
    atomic_write(out / _DEMO_MANIFEST, lambda p: p.write_text(text), force=True)


def _demo_command(argv: list[str], refusable: bool = False) -> str | None:
    """A step of the demo as the command a user would type, with that command's defaults,
    checks and output; the line is printed so that it can be typed again. With
    ``refusable``, the command's refusal of its input is returned (the step is skipped)
    rather than raised: a decision the posterior does not support ends no demo."""
    import shlex

    print(f"$ rowbayes {shlex.join(argv)}")
    args = _parser().parse_args(argv)
    try:
        args.func(args)
    except InputError as err:
        if not refusable:
            raise
        return f"`rowbayes {argv[0]}` refused: {err}"
    return None


def _demo_figures(out: Path, data: Path, quick: bool) -> None:
    from .report import make_figures

    for folder, name in _DEMO_FIGURES.items():
        paths = make_figures(out / folder, name, quick=quick)
        print(f"[{name}] {len(paths)} figures in {out / folder}")


def _demo_steady_state(out: Path, data: Path, quick: bool) -> None:
    import pandas as pd

    from ._atomic import write_table
    from .sim import preset, steady_state

    rows = []
    for name in ("seed", "8+"):
        p = preset(name)
        st = steady_state(p)
        rows.append(
            {
                "preset": name,
                "stroke_rate_spm": float(p.stroke_rate_spm),
                "v_mean_mps": float(st.v_mean),
                "v_min_mps": float(st.v.min()),
                "v_max_mps": float(st.v.max()),
                "split_500m_s": 500.0 / float(st.v_mean),
                "power_w": float(st.power),
                "pitch_pp_deg": float((st.theta.max() - st.theta.min()) * 180 / math.pi),
                "W_dist_over_E_in": float(st.disturbance_fraction),
            }
        )
    summary = pd.DataFrame(rows)
    write_table(summary, out / "steady_state_summary.csv", force=True)
    print(summary.to_string(index=False, float_format=lambda x: f"{x:.4g}"))


def _demo_mock_real(out: Path, data: Path, quick: bool) -> None:
    import jax
    import pandas as pd

    from ._atomic import write_table
    from .sim import SEED_MOCK_REAL, corrupt_imu, preset, simulate, synthetic_imu

    p = preset("seed")
    session = 12.0 if quick else 60.0
    imu = corrupt_imu(
        jax.random.key(7), synthetic_imu(simulate(p, session, 0.01), p), SEED_MOCK_REAL
    )
    write_table(pd.DataFrame(imu), out / "synthetic_session_mock_real.csv", force=True)
    print(f"synthetic mock-real IMU session: {out / 'synthetic_session_mock_real.csv'}")


def _demo_inputs(data: Path) -> list[Path]:
    """The shipped sample files the demo analyses besides its cohort (data/make_samples.py)."""
    samples = data / "samples"
    files = [
        samples / "synthetic_session_A01.csv",
        samples / "rowingdata" / "quiske_per_stroke_new.csv",
    ]
    missing = [f for f in files if not f.exists()]
    if missing:
        raise InputError(
            "demo sample missing from the installed package",
            path=missing[0],
            fix="reinstall rowbayes (in a checkout: run `python data/make_samples.py`)",
        )
    return files


def _demo_samples(out: Path, data: Path, quick: bool) -> None:
    """analyze: the shipped synthetic session and the real Quiske export."""
    import pandas as pd

    from ._atomic import write_table
    from .pipeline import analyze_file

    frames = []
    for path in _demo_inputs(data):
        df, report = analyze_file(path)
        frames.append(df)
        print(
            f"[analyze] {path.name}: {report['strokes']} strokes, "
            f"{report.get('flag_no_finish', 0)} without a detected finish"
        )
    table = pd.concat(frames, ignore_index=True)
    write_table(table, out / "features.csv", force=True)
    cols = [
        "stroke_rate_spm",
        "drive_fraction",
        "check_area",
        "recovery_pitch_rate_rms",
        "gps_speed",
    ]
    print(table.groupby("session_id")[cols].median().to_string(float_format=lambda x: f"{x:.4g}"))


def _demo_cohort(out: Path, data: Path, quick: bool) -> None:
    """analyze: the shipped six-athlete cohort (one hull-IMU session per athlete)."""
    import pandas as pd

    from ._atomic import write_table
    from .pipeline import analyze_file

    folder = data / "samples" / "demo_cohort"
    files = sorted(folder.glob("*.parquet"))
    if not files:
        raise InputError(
            "demo cohort missing from the installed package",
            path=folder,
            fix="reinstall rowbayes (in a checkout: run `python data/make_samples.py`)",
        )
    # the simulated sessions start from rest
    table = pd.concat([analyze_file(f, skip_start=10.0)[0] for f in files], ignore_index=True)
    write_table(table, out / "demo_cohort_features.csv", force=True)
    print(
        f"[analyze] demo cohort: {len(table)} strokes of {len(files)} athletes -> "
        f"{out / 'demo_cohort_features.csv'}"
    )


def _demo_fit(out: Path, data: Path, quick: bool) -> None:
    """fit -> summary on the cohort's features, against its known truth."""
    import pandas as pd

    from .infer import fit_table, load_model_spec, save_datatree

    # the fit's own defaults: at 500 draws this cohort's fit failed the gate (ESS 365 < 400)
    draws = 25 if quick else FIT_DRAWS
    spec = load_model_spec(data / "models" / f"{_DEMO_MODEL}.toml")
    features, posterior = out / "demo_cohort_features.csv", out / "demo_cohort_posterior.nc"
    table, source = _fit_inputs([str(features)], posterior, ["stroke_rate_spm", *spec.features])
    fit = fit_table(table, spec, chains=4, draws=draws, warmup=draws, seed=0, source=source)
    save_datatree(fit.tree, posterior, force=True)
    print(f"[fit] {spec.name}: NUTS 4 x {draws} draws -> {posterior}")
    truth_path = data / "samples" / "demo_cohort_truth.csv"
    t = pd.read_csv(truth_path).set_index("athlete_id")
    truth = {(p, a): t.at[a, p] for p in t.columns for a in t.index if p != "stroke_rate_spm"}
    _print_fit(fit, truth)


def _demo_rank(out: Path, data: Path, quick: bool) -> None:
    """rank on the rank command's default metric (seconds lost per 2000 m)."""
    posterior = str(out / "demo_cohort_posterior.nc")
    return _demo_command(["rank", posterior, "--out", str(out / "ranks.csv"), "--force"], True)


def _demo_lineup(out: Path, data: Path, quick: bool) -> str | None:
    """lineup in the largest sculling boat the cohort fills (the demo has no sides table,
    which a sweep boat needs to be real), or why there is none."""
    from .sim import BOATS

    posterior = out / "demo_cohort_posterior.nc"
    n = _load_posterior(str(posterior))["posterior"].sizes["athlete"]
    boats = [b for b, v in BOATS.items() if not v["sweep"] and v["seats"] <= n]
    if not boats:
        return f"no sculling boat has at most {n} seats"
    boat = max(boats, key=lambda b: BOATS[b]["seats"])
    print(f"{boat}: the largest sculling boat {n} athletes fill")
    lineups = str(out / "lineups.csv")
    return _demo_command(
        ["lineup", str(posterior), "--boat", boat, "--out", lineups, "--force"], True
    )


def _demo_identifiability(out: Path, data: Path, quick: bool) -> None:
    """design identifiability of the fit's model on the cohort's table."""
    model = data / "models" / f"{_DEMO_MODEL}.toml"
    table = out / "demo_cohort_features.csv"
    study = out / _DEMO_STUDY
    _demo_command(
        [
            "design",
            "identifiability",
            "--model",
            str(model),
            "--table",
            str(table),
            "--out",
            str(study),
            "--force",
        ]
    )


def _demo_report(out: Path, data: Path, quick: bool) -> None:
    """report of the posterior with the decisions made (a skipped one: the report says why)."""
    argv = ["report", str(out / "demo_cohort_posterior.nc")]
    if (out / "ranks.csv").is_file():
        argv += ["--ranks", str(out / "ranks.csv")]
    if (out / "lineups.csv").is_file():
        argv += ["--lineups", str(out / "lineups.csv")]
    argv += ["--features", str(out / "demo_cohort_features.csv")]
    if (out / _DEMO_STUDY / "identifiability.csv").is_file():
        argv += ["--design", str(out / _DEMO_STUDY)]
    _demo_command([*argv, "--out", str(out / "report.html"), "--force"])


def _distinct_inputs(paths, out: Path) -> None:
    """Refuse an input given twice (it would count twice) and an output that is an input."""
    seen = {}
    for p in paths:
        try:
            st = os.stat(p)
        except OSError:
            continue  # the reader says what is wrong with it
        key = (st.st_dev, st.st_ino)
        if key in seen:
            also = "" if str(seen[key]) == str(p) else f" (also as {seen[key]})"
            raise InputError(
                f"the same file is given twice{also}; its strokes would count twice",
                path=p,
                fix="give each file once",
            )
        seen[key] = p
    if out.exists():
        st = os.stat(out)
        if (st.st_dev, st.st_ino) in seen:
            raise InputError(
                "--out is one of the input files; it is never replaced",
                path=out,
                fix="write the result to another file",
            )


# `analyze` options -> keyword arguments of the readers (io.READER_OPTIONS)
_READ_FLAGS = {
    "columns": "--columns",
    "time_unit": "--time-unit",
    "accel_unit": "--accel-unit",
    "gyro_unit": "--gyro-unit",
    "check_units": "--no-unit-check",
    "on_bad_curve": "--on-bad-curve",
}


def _read_options(args, path) -> dict:
    """The reader options given on the command line, checked against ``path``'s format."""
    from . import io

    given = {
        "columns": args.columns,
        "time_unit": args.time_unit,
        "accel_unit": args.accel_unit,
        "gyro_unit": args.gyro_unit,
        "check_units": False if args.no_unit_check else None,
        "on_bad_curve": args.on_bad_curve,
    }
    given = {k: v for k, v in given.items() if v is not None}
    if not given:
        return {}
    fmt = io.sniff_format(path) if args.format == "auto" else args.format
    wrong = [k for k in given if k not in io.READER_OPTIONS[fmt]]
    if wrong:
        takers = sorted(f for f, opts in io.READER_OPTIONS.items() if wrong[0] in opts)
        raise InputError(
            f"{_READ_FLAGS[wrong[0]]} applies to {' and '.join(takers)} files, not to this "
            f"{fmt} file",
            path=path,
            fix=f"drop {_READ_FLAGS[wrong[0]]}, or analyze the {fmt} files separately",
        )
    return given


def _cmd_analyze(args) -> int:
    from ._atomic import TABLE_SUFFIXES, check_writable, write_table
    from .pipeline import analyze_file

    out = check_writable(args.out, args.force, TABLE_SUFFIXES)
    _distinct_inputs(args.files, out)
    import pandas as pd

    frames = []
    for path in args.files:
        df, report = analyze_file(
            path,
            athlete_id=args.athlete,
            format=args.format,
            n_drive=args.n_drive,
            n_recovery=args.n_recovery,
            read_options=_read_options(args, path),
            forward=args.forward,
            skip_start=args.skip_start,
        )
        frames.append(df)
        cleaned = ", ".join(
            f"{k}={v}" for k, v in report.items() if k != "file" and (v or k == "skipped_at_start")
        )
        print(f"{path}: {cleaned}", file=sys.stderr)
        _warn_about(path, report)
    table = pd.concat(frames, ignore_index=True)
    write_table(table, out, force=args.force)
    print(f"wrote {out}: {len(table)} strokes from {len(args.files)} file(s)", file=sys.stderr)
    return 0


def _warn_about(path, report: dict) -> None:
    """The warnings of an analysed sensor file's report (:func:`~rowbayes.pipeline.analyze_file`)
    that make its features doubtful, one line each on stderr."""
    if report.get("direction_uncertain"):
        print(
            f"{path}: WARNING the direction of travel is uncertain from the acceleration "
            "and the drive timing; a session read backwards has every feature wrong: pass "
            "--forward AXIS (the sensor axis pointing to the bow, e.g. +x) if the mounting "
            "is known",
            file=sys.stderr,
        )
    if report.get("finish_without_step"):
        print(
            f"{path}: WARNING the mean stroke has no step at the finish, so each finish is "
            "the sharpest bend of its drive, which may come before the finish: drive "
            "fractions near 0.5 can read up to 0.12 short, and the recovery features with "
            "them (a model that observes the drive fraction then infers it short)",
            file=sys.stderr,
        )


def _fit_inputs(paths: list[str], out: Path, columns, skip_start: float = 0.0):
    """A features table from the inputs: feature tables as they are (athlete ids as text,
    ``columns`` checked to be numbers), sensor files analysed (``skip_start``: as
    ``analyze --skip-start``)."""
    import pandas as pd

    from .infer import check_table
    from .pipeline import analyze_file

    frames, files = [], []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            files += sorted(f for f in p.iterdir() if f.is_file() and not f.name.startswith("."))
        elif not p.exists():
            raise InputError("input not found", path=p)
        else:
            files.append(p)
    _distinct_inputs(files, out)
    text_ids = {"athlete_id": str, "session_id": str}  # '007' stays '007', not 7
    for f in files:
        table = None
        if f.suffix.lower() in (".csv", ".parquet", ".pq"):
            try:
                head = (
                    pd.read_parquet(f)
                    if f.suffix.lower() != ".csv"
                    else pd.read_csv(f, nrows=5, dtype=text_ids)
                )
            except (ValueError, OSError, UnicodeDecodeError, pd.errors.ParserError):
                head = None
            if head is not None and "athlete_id" in head.columns:
                if f.suffix.lower() == ".csv":
                    try:
                        table = pd.read_csv(f, dtype=text_ids)
                        # the ids exactly as written: an athlete "NA" or "null" is not missing
                        ids = [c for c in text_ids if c in table.columns]
                        raw = pd.read_csv(f, usecols=ids, dtype=str, keep_default_na=False)
                        table[ids] = raw[ids].to_numpy()
                    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as exc:
                        raise InputError(f"not a readable features table ({exc})", path=f) from None
                else:
                    table = head
                table = check_table(table, columns, str(f))
        if table is None:
            table, report = analyze_file(f, skip_start=skip_start)
            skipped = report.get("skipped_at_start")
            print(
                f"analysed {f}: {report['strokes']} strokes"
                + (f" ({skipped} at the start skipped)" if skipped is not None else ""),
                file=sys.stderr,
            )
            _warn_about(f, report)
        frames.append(table)
    if not frames:
        raise InputError("no input files", fix="give a features table, sensor files or a folder")
    return pd.concat(frames, ignore_index=True), ", ".join(str(f) for f in files)


def _print_fit(fit, truth=None) -> None:
    """The summary table on stdout (with a ``truth`` column when known), the gate on stderr."""
    from .infer import format_gate, not_measured

    cols = ["parameter", "athlete", "element", "mean", "q05", "q95", "rhat", "ess_bulk"]
    if not fit.summary["element"].astype(bool).any():  # e.g. a feature, for the discrepancy
        cols.remove("element")
    summary = fit.summary[[c for c in cols if c in fit.summary.columns]].copy()
    # what the data cannot tell, in capitals where the value is not a measurement
    summary["verdict"] = [
        v.upper() if v in ("prior", "fragile") else v for v in fit.summary["verdict"]
    ]
    if truth is not None:
        summary.insert(
            5, "truth", [truth.get((p, a)) for p, a in zip(summary.parameter, summary.athlete)]
        )
    print(summary.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    for line in not_measured(fit.tree):
        print(line)
    if fit.tree.attrs.get("holdout_strokes", 0) and "posterior_predictive" in fit.tree.children:
        from .infer import predictive_checks

        checks = predictive_checks(fit.tree)
        print("\nposterior predictive checks on held-out strokes (90 % intervals):")
        print(checks.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    print(format_gate(fit.gate), file=sys.stderr)


def _cmd_fit(args) -> int:
    from ._atomic import check_writable
    from .infer import fit_table, load_model_spec, save_datatree

    out = check_writable(args.out, args.force, (".nc",))
    spec = load_model_spec(args.model)
    table, source = _fit_inputs(
        args.inputs, out, ["stroke_rate_spm", *spec.features], args.skip_start
    )
    if args.holdout_every:
        from .infer import cohort_data

        n = cohort_data(table, spec).n_strokes  # the strokes the fit would use
        if args.holdout_every > n:
            raise InputError(
                f"--holdout-every {args.holdout_every} holds out no stroke of {n}",
                fix=f"use a K between 2 and {n}, or leave --holdout-every out",
            )
    fit = fit_table(
        table,
        spec,
        method=args.method.replace("-", "_"),
        chains=args.chains,
        draws=args.draws,
        warmup=args.warmup,
        seed=args.seed,
        target_accept=args.target_accept,
        progress=not args.quiet,
        source=source,
        holdout_every=args.holdout_every,
    )
    save_datatree(fit.tree, out, force=args.force)
    _print_fit(fit)
    print(
        f"wrote {out} ({args.method}, {fit.data.n_athletes} athletes, "
        f"{fit.data.n_strokes} strokes)",
        file=sys.stderr,
    )
    if args.strict and not fit.gate.passed:
        print(
            "rowbayes: error: diagnostics gate failed and --strict is set "
            f"(the posterior is saved in {out} with the gate recorded)",
            file=sys.stderr,
        )
        return EXIT_GATE
    return 0


def _load_posterior(path: str):
    """A posterior file from ``rowbayes fit``, or an InputError saying why not."""
    from .infer import load_datatree

    p = Path(path)
    if p.is_dir():
        raise InputError("is a folder, not a posterior file", path=p, fix="give a .nc file")
    try:
        return load_datatree(p)
    except InputError:
        raise
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(
            f"not a readable posterior file ({type(exc).__name__})",
            path=p,
            fix="give a .nc file written by `rowbayes fit`",
        ) from None


def _rank_outputs(out: Path, plots: bool, force: bool) -> tuple[Path, list[Path]]:
    """The pairwise table beside ``--out`` (``ranks.csv`` -> ``ranks.pairwise.csv``) and the
    figures (``ranks.rank_heatmap.png``, ...), each checked before the work."""
    from ._atomic import check_writable
    from .report import RANK_FIGURES

    pairwise = check_writable(out.with_name(f"{out.stem}.pairwise{out.suffix}"), force)
    figures = []
    if plots:
        for suffix, _ in RANK_FIGURES.values():
            figures.append(check_writable(out.with_name(out.stem + suffix), force))
    return pairwise, figures


def _cmd_rank(args) -> int:
    from ._atomic import TABLE_SUFFIXES, check_writable, write_table
    from .decide import format_ranking, rank_table
    from .features import DRI_WEIGHTS

    out = check_writable(args.out, args.force, TABLE_SUFFIXES)
    pairwise_out, figures = _rank_outputs(out, args.plots, args.force)
    for written in (out, pairwise_out, *figures):
        _distinct_inputs([args.posterior, *([args.features] if args.features else [])], written)
    tree = _load_posterior(args.posterior)
    features = None
    if args.features:
        features, _ = _fit_inputs([args.features], out, list(DRI_WEIGHTS))
    lower = None if args.better is None else args.better == "lower"
    result = rank_table(
        tree,
        args.metric,
        rate_spm=args.rate,
        lower_is_better=lower,
        features=features,
        top_k=args.top,
        source=args.posterior,
    )
    write_table(result.table, out, force=args.force)
    write_table(result.pairwise, pairwise_out, force=args.force)
    if figures:
        from .report import rank_figures

        label = f"{result.metric.name} [{result.metric.unit}]"
        rank_figures(result.ranking, out.with_name(out.stem), label)
    print(format_ranking(result))
    written = ", ".join(str(p) for p in (out, pairwise_out, *figures))
    print(
        f"wrote {written} ({result.ranking.n} athletes, {result.ranking.draws} draws)",
        file=sys.stderr,
    )
    return 0


def _read_sides(path: str) -> dict[str, str]:
    """athlete -> side from a table with columns ``athlete_id, side``."""
    import pandas as pd

    from .decide import SIDES

    p = Path(path)
    if not p.is_file():
        raise InputError("sides table not found", path=p)
    try:
        if p.suffix.lower() in (".parquet", ".pq"):
            table = pd.read_parquet(p)
        else:
            table = pd.read_csv(p, dtype=str, keep_default_na=False)  # "NA" is an id
    except (ValueError, OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise InputError(f"not a readable table ({type(exc).__name__})", path=p) from None
    table.columns = [str(c).strip() for c in table.columns]
    table = table.astype(str).map(str.strip)  # ids as the piece-times reader reads them
    missing = [c for c in ("athlete_id", "side") if c not in table.columns]
    if missing:
        raise InputError(
            f"the sides table lacks {', '.join(missing)}",
            path=path,
            fix="give columns athlete_id and side (port, starboard or both)",
        )
    sides = {}
    for a, s in zip(table["athlete_id"].astype(str), table["side"].astype(str), strict=True):
        side = s.strip().lower()
        if side not in SIDES:
            raise InputError(f"athlete {a}: side {s!r} is not one of {', '.join(SIDES)}", path=path)
        if a in sides:
            raise InputError(f"athlete {a} is listed twice", path=path)
        sides[a] = side
    return sides


def _cmd_lineup(args) -> int:
    from ._atomic import TABLE_SUFFIXES, check_writable, write_table
    from .decide import format_lineups, lineup_table

    out = check_writable(args.out, args.force, TABLE_SUFFIXES)
    figure = None
    if args.plots:
        from .report import LINEUP_FIGURE

        figure = check_writable(out.with_name(out.stem + LINEUP_FIGURE), args.force)
    inputs = [args.posterior, *([args.sides] if args.sides else [])]
    for written in (out, *([figure] if figure else [])):
        _distinct_inputs(inputs, written)
    tree = _load_posterior(args.posterior)
    sides = _read_sides(args.sides) if args.sides else None
    result = lineup_table(
        tree,
        args.boat,
        athletes=args.athletes,
        sides=sides,
        fixed=dict(args.fix or []),
        include=args.include or (),
        exclude=args.exclude or (),
        top=args.top,
        rate_spm=args.rate,
        screen_draws=args.screen_draws,
        keep=args.keep,
        source=args.posterior,
    )
    write_table(result.table, out, force=args.force)
    if figure:
        from .report import lineup_figure

        lineup_figure(result, out.with_name(out.stem))
    print(format_lineups(result))
    written = ", ".join(str(p) for p in (out, *([figure] if figure else [])))
    print(f"wrote {written} ({len(result.table)} lineups)", file=sys.stderr)
    return 0


#: What `seatrace` writes in its --out folder (the figures besides, per ranked group).
_SEATRACE_FILES = ("ranks.csv", "effects.csv", "pairwise.csv", "classic.csv", "oneswap.csv")
_SEATRACE_GROUPS = {"all": "ranks", "port": "ranks_port", "starboard": "ranks_starboard"}


def _cmd_seatrace(args) -> int:
    from ._atomic import write_table
    from .decide import contention_ids, format_seatrace, seatrace_table
    from .io import read_pieces
    from .report import RANK_FIGURES

    if args.contention is not None and args.plan is None:
        raise InputError("--contention names the athletes of a plan", fix="add --plan K")
    out = _output_folder(args.out)
    groups = ("port", "starboard") if args.sides else ("all",)
    figures = [_SEATRACE_GROUPS[g] + suffix for g in groups for suffix, _ in RANK_FIGURES.values()]
    files = [*_SEATRACE_FILES, *(["plan.csv"] if args.plan else [])]
    _check_outputs_in(out, [*files, *figures], args.force)
    inputs = [args.pieces, *(f for f in (args.sides, args.posterior) if f)]
    for name in (*files, *figures):
        _distinct_inputs(inputs, out / name)
    if (args.boat is not None or args.rate is not None) and not args.posterior:
        raise InputError("--boat and --rate set the joint model's crews", fix="add --posterior")
    sides = _read_sides(args.sides) if args.sides else None
    pieces = read_pieces(args.pieces, squad=sides, squad_source=args.sides)
    prior = None
    if args.posterior:
        from .decide import effect_prior, seat_boat

        boat = seat_boat(pieces, sides, args.boat)
        prior = effect_prior(
            _load_posterior(args.posterior),
            pieces.athletes,
            boat=boat,
            rate_spm=args.rate,
            seed=args.seed,
            source=args.posterior,
        )
    contention = None
    if args.contention is not None:  # before the fit: an unknown id fails in a second
        contention = contention_ids(pieces.athletes, args.contention.split(","))
    top = args.top
    if top is None:
        # a plan selects the crew: k = its seats (per side with --sides); the table's p_top
        # then shows the same k
        import numpy as np

        seats = int(np.bincount(pieces.crew_size).argmax())
        top = (seats // 2 if sides else seats) if args.plan else 3
    result = seatrace_table(
        pieces,
        sides,
        top_k=top,
        seed=args.seed,
        chains=args.chains,
        draws=args.draws,
        warmup=args.warmup,
        prior=prior,
    )
    out.mkdir(parents=True, exist_ok=True)
    tables = {
        "ranks.csv": result.ranks,
        "effects.csv": result.effects,
        "pairwise.csv": result.pairwise,
        "classic.csv": result.classic,
        "oneswap.csv": result.swaps,
    }
    plan = None
    if args.plan:
        from .decide import plan_seatrace

        plan = plan_seatrace(
            result.fit,
            pieces,
            sides,
            top_k=top,
            pieces_ahead=args.plan,
            contention=contention,
            replicates=args.plan_replicates,
            seed=args.seed,
        )
        tables["plan.csv"] = plan.table
    for name, table in tables.items():
        write_table(table, out / name, force=args.force)
    from .report import rank_figures

    written = [out / name for name in tables]
    for group, ranking in result.rankings.items():
        label = "effect [s per 2000 m; negative = faster]"
        written += rank_figures(ranking, out / _SEATRACE_GROUPS[group], label)
    print(format_seatrace(result))
    if plan is not None:
        from .decide import format_plan

        print(format_plan(plan))
    print(f"wrote {len(written)} files to {out}/ ({pieces.rows} boat-pieces)", file=sys.stderr)
    return 0


def _read_result_table(path: str, what: str):
    """A table another command wrote (CSV or Parquet), ids kept as text exactly as written,
    or an InputError naming the file."""
    import pandas as pd

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{what} not found", path=p, fix=f"give the {what} file")
    try:
        if p.suffix.lower() in (".parquet", ".pq"):
            return pd.read_parquet(p)
        head = pd.read_csv(p, nrows=0)
        ids = [
            c
            for c in head.columns
            if c in ("athlete_id", "other_id", "session_id") or c.startswith("seat_")
        ]
        table = pd.read_csv(p, dtype=dict.fromkeys(ids, str))
        if ids:  # an athlete "NA" or "null" is an athlete, not a missing value
            table[ids] = pd.read_csv(p, usecols=ids, dtype=str, keep_default_na=False)[ids]
        return table
    except (ValueError, OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise InputError(
            f"not a readable {what} ({type(exc).__name__})",
            path=p,
            fix=f"give the {what} as the rowbayes command wrote it",
        ) from None


def _cmd_report(args) -> int:
    from ._atomic import atomic_write, check_writable
    from .report import report_html

    out = check_writable(args.out, args.force, (".html", ".htm"))
    pairwise = None
    if args.ranks:
        r = Path(args.ranks)
        pairwise = str(r.with_name(f"{r.stem}.pairwise{r.suffix}"))
    design_table = str(Path(args.design) / "identifiability.csv") if args.design else None
    inputs = [args.posterior, args.ranks, pairwise, args.lineups, args.features, design_table]
    for given in inputs:
        if given:
            _distinct_inputs([given], out)
    tree = _load_posterior(args.posterior)
    sources = {"posterior": args.posterior}
    ranks = None
    if args.ranks:
        if not Path(pairwise).is_file():
            raise InputError(
                "the pairwise table rowbayes rank writes beside the ranks table is missing",
                path=pairwise,
                fix="keep the two files together, or leave --ranks out to rank here",
            )
        ranks = (
            _read_result_table(args.ranks, "ranks table"),
            _read_result_table(pairwise, "pairwise table"),
        )
        sources |= {"ranks": args.ranks, "pairwise": pairwise}
    lineups = None
    if args.lineups:
        lineups = _read_result_table(args.lineups, "lineups table")
        sources["lineups"] = args.lineups
    features = None
    if args.features:
        features, _ = _fit_inputs([args.features], out, ["quality", "stroke_rate_spm"])
        sources["features"] = args.features
    design = None
    if args.design:
        table = Path(args.design) / "identifiability.csv"
        if not Path(args.design).is_dir() or not table.is_file():
            raise InputError(
                "no identifiability.csv in the folder",
                path=args.design,
                fix="give the folder that `rowbayes design identifiability --out` wrote",
            )
        design = _read_result_table(str(table), "design table")
        sources["design"] = str(table)
    html = report_html(
        tree, ranks=ranks, lineups=lineups, features=features, design=design, sources=sources
    )
    atomic_write(out, lambda tmp: tmp.write_text(html, encoding="utf-8"), force=args.force)
    print(
        f"wrote {out} ({len(html) / 1e6:.1f} MB, self-contained: open it in a browser)",
        file=sys.stderr,
    )
    return 0


# ---------------------------------------------------------------------------------------------
def _int_at_least(low: int, high: int | None = None):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} is below {low}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{value:,} is above {high:,}")
        return value

    return parse


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text} is not a time of 0 s or more")
    return value


def _add_skip_start(parser, prefix: str = "") -> None:
    """``--skip-start SECONDS``, one definition for ``analyze`` and ``fit``."""
    parser.add_argument(
        "--skip-start",
        type=_seconds,
        default=0.0,
        metavar="SECONDS",
        help=f"{prefix}drop each file's strokes that start in its first SECONDS (a start from "
        "rest or a warm-up, whose strokes are not the steady rowing the models describe; "
        "default 0)",
    )


def _holdout(text: str) -> int:
    value = _int_at_least(0)(text)
    if value == 1:
        raise argparse.ArgumentTypeError("1 would hold out every stroke; use 0 (none) or K >= 2")
    return value


def _athlete(text: str) -> str:
    name = text.strip()
    if not name:
        raise argparse.ArgumentTypeError("an athlete id must not be empty")
    if not name.isprintable():
        raise argparse.ArgumentTypeError(f"{text!r} holds a newline or control character")
    return name


def _columns(text: str) -> dict[str, str]:
    """``t=time,ax=acc_x`` -> ``{"t": "time", "ax": "acc_x"}``."""
    from .io import AUX_COLUMNS

    out = {}
    for item in text.split(","):
        ours, sep, theirs = item.partition("=")
        ours, theirs = ours.strip(), theirs.strip()
        if not sep or not ours or not (theirs or ours in AUX_COLUMNS):
            raise argparse.ArgumentTypeError(
                f"{item!r} is not NAME=FILE_COLUMN (e.g. --columns t=time,ax=acc_x)"
            )
        out[ours] = theirs or None  # an optional column given no name is not read
    return out


def _open_unit_interval(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"{value} is not between 0 and 1 (e.g. 0.95)")
    return value


# "seed" as a preset is the seed paper's parameter set; --seed and --mock-real take PRNG seeds.
_PRESET_HELP = (
    "seed: the seed paper's listing defaults (its figures); 8+: a calibrated men's eight; "
    "1x: a calibrated men's single scull (docs/simulator.md#presets)"
)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="rowbayes",
        description="Rowing sensor data to calibrated, uncertainty-aware decisions.",
    )
    sub = ap.add_subparsers(dest="command", required=True)
    for add in (
        _add_simulate,
        _add_figures,
        _add_analyze,
        _add_fit,
        _add_rank,
        _add_lineup,
        _add_seatrace,
        _add_design,
        _add_report,
        _add_demo,
    ):
        add(sub)
    return ap


def _add_grid(p: argparse.ArgumentParser, default: int, what: str) -> None:
    """``--n-drive`` and ``--n-recovery``: ``what`` on each phase (RK4 steps, grid points)."""
    for phase in ("drive", "recovery"):
        p.add_argument(
            f"--n-{phase}",
            type=_int_at_least(MIN_STEPS, MAX_STEPS),
            default=default,
            help=what.format(phase=phase),
        )


def _add_output(p: argparse.ArgumentParser, what: str = "an existing output") -> None:
    """``--out`` (a table) and ``--force``."""
    p.add_argument("--out", required=True, help="output .csv or .parquet")
    p.add_argument("--force", action="store_true", help=f"overwrite {what}")


def _add_simulate(sub) -> None:
    s = sub.add_parser(
        "simulate",
        help="simulate a boat and write a time series table",
        description="Simulate the seed paper's baseline or multibody model and write "
        "one row per time step (or per node of one steady stroke) with a synthetic "
        "hull IMU. Units: SI (s, m, m/s, rad, N, J).",
    )
    s.add_argument("--preset", choices=("seed", "8+", "1x"), default="seed", help=_PRESET_HELP)
    s.add_argument("--model", choices=("baseline", "multibody"), default="multibody")
    s.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    s.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s] (at most T/20)")
    s.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a parameter, e.g. --set alpha=1.5 (repeatable)",
    )
    s.add_argument(
        "--steady",
        action="store_true",
        help="write one periodic steady-state stroke instead of a transient",
    )
    _add_grid(s, 64, "steady state: RK4 steps on the {phase}")
    s.add_argument(
        "--max-rows",
        type=_int_at_least(1),
        default=MAX_ROWS,
        metavar="N",
        help=f"refuse a run longer than N rows = duration/dt + 1 (default {MAX_ROWS:,}, "
        "about an hour at the default step)",
    )
    s.add_argument(
        "--imu-convention",
        choices=("sensor", "seed"),
        default="sensor",
        help="sensor: specific force, az=+9.81 at rest (default); seed: the paper listing's, "
        "az=-9.81 at rest",
    )
    s.add_argument(
        "--mock-real",
        type=int,
        default=None,
        metavar="PRNG_SEED",
        help="corrupt the IMU with the paper's mock-real bias, drift and noise, drawn from "
        "this PRNG seed (an integer)",
    )
    s.add_argument(
        "--gps-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="add a GPS 'speed' column [m/s]: |v| updated at HZ (e.g. 1-10), empty in between "
        "(default: no speed column)",
    )
    s.add_argument(
        "--gps-noise",
        type=float,
        default=0.1,
        metavar="M/S",
        help="standard deviation of the GPS speed's white noise (default 0.1 m/s)",
    )
    s.add_argument(
        "--power",
        type=float,
        nargs="?",
        const=50.0,
        default=None,
        metavar="HZ",
        help="add a 'power' column [W]: the crew's thrust power F_thrust*v, updated at HZ "
        "(default 50), empty in between",
    )
    s.add_argument(
        "--power-noise",
        type=float,
        default=0.02,
        metavar="FRACTION",
        help="standard deviation of the power's white noise as a fraction of the value "
        "(default 0.02)",
    )
    s.add_argument(
        "--logger-seed",
        type=int,
        default=0,
        metavar="PRNG_SEED",
        help="PRNG seed of the GPS speed and power noise (default 0)",
    )
    _add_output(s)
    s.set_defaults(func=_cmd_simulate)


def _add_figures(sub) -> None:
    f = sub.add_parser(
        "figures",
        help="regenerate the seed paper's figures 1-12",
        description="Regenerate the seed paper's simulator figures 1-8, its synthetic vs "
        "mock-real IMU figure 9, its identification figure 10 (a posterior fit of one "
        "simulated session, about a minute) and, for --preset seed only, its advanced-models "
        "cohort figures 11 (feature space) and 12 (robustness), with the posterior's rank "
        "probabilities of the 36-athlete cohort beside the seed's point ranks (one more fit, "
        "a minute or two), as PNGs.",
    )
    f.add_argument("--preset", choices=("seed", "8+", "1x"), default="seed", help=_PRESET_HELP)
    f.add_argument("--out", required=True, help="output folder")
    f.add_argument("--force", action="store_true", help="overwrite existing figures")
    f.add_argument(
        "--quick",
        action="store_true",
        help="the fits of figures 10-12 with 50 draws, 11-12 on every third athlete (a smoke "
        "test; the figures say when the fit failed its diagnostics gate)",
    )
    f.set_defaults(func=_cmd_figures)


def _add_analyze(sub) -> None:
    a = sub.add_parser(
        "analyze",
        help="sensor files -> per-stroke features table",
        description="Read IMU (CSV/Parquet), Quiske, SpeedCoach or FIT files, segment strokes and "
        "write one row per stroke with athlete_id, session_id, stroke_index, t_start, "
        "stroke_rate_spm, drive_fraction, quality flags and the features. A cleaning summary "
        "goes to stderr.",
    )
    a.add_argument("files", nargs="+", metavar="FILE")
    who = a.add_mutually_exclusive_group()
    who.add_argument("--athlete", type=_athlete, help="athlete id for every file")
    who.add_argument(
        "--athlete-from-filename",
        action="store_true",
        help="athlete id = file name up to the first '_' (the default)",
    )
    a.add_argument(
        "--format",
        default="auto",
        choices=("auto", "imu-csv", "parquet", "quiske", "speedcoach", "fit"),
    )
    _add_grid(a, 32, "phase-grid points on the {phase}")
    a.add_argument(
        "--columns",
        type=_columns,
        metavar="NAME=COL,...",
        help="IMU files: the file's column for t, ax, ay, az, gx, gy or gz, or the optional "
        "speed [m/s], power [W], lat, lon [deg], where its name differs (e.g. "
        "t=time_ms,gx=gyro_x,speed=gps_mps); an optional one with no name (power=) is not read",
    )
    a.add_argument(
        "--time-unit", choices=("s", "ms", "us", "ns"), help="IMU files: unit of the time column"
    )
    a.add_argument("--accel-unit", choices=("m/s2", "g"), help="IMU files: accelerometer unit")
    a.add_argument("--gyro-unit", choices=("rad/s", "deg/s"), help="IMU files: gyro unit")
    a.add_argument(
        "--no-unit-check",
        action="store_true",
        help="IMU files: skip the check that values look like m/s² with gravity and rad/s",
    )
    a.add_argument(
        "--forward",
        choices=("+x", "-x", "+y", "-y", "+z", "-z"),
        help="IMU files: the sensor axis that points (roughly) to the bow (a negative one as "
        "--forward=-x); default: from the acceleration's shape, checked against the drive's "
        "timing",
    )
    a.add_argument(
        "--on-bad-curve",
        choices=("raise", "nan"),
        help="Quiske files: a damaged curve is an error (raise, the default) or leaves that "
        "stroke's curve features empty (nan)",
    )
    _add_skip_start(a)
    _add_output(a)
    a.set_defaults(func=_cmd_analyze)


def _add_fit(sub) -> None:
    fp = sub.add_parser(
        "fit",
        help="fit a hierarchical model to per-stroke features",
        description="Fit a models/*.toml model to a features table from `rowbayes analyze` (or "
        "to IMU files / a folder, analysed first) and write an ArviZ DataTree (NetCDF) with "
        "posterior, sample_stats, observed_data, posterior_predictive, log_likelihood and prior. "
        "Prints a per-athlete summary and the diagnostics gate.",
    )
    fp.add_argument("inputs", nargs="+", metavar="INPUT")
    fp.add_argument("--model", required=True, help="model config, e.g. models/seed_hull_imu.toml")
    fp.add_argument("--out", required=True, help="output posterior (.nc)")
    fp.add_argument("--method", choices=("nuts", "svi", "least-squares"), default="nuts")
    fp.add_argument("--chains", type=_int_at_least(1), default=4)
    fp.add_argument("--draws", type=_int_at_least(1), default=FIT_DRAWS)
    fp.add_argument("--warmup", type=_int_at_least(0), default=FIT_DRAWS)
    fp.add_argument(
        "--seed", type=int, default=0, metavar="PRNG_SEED", help="PRNG seed of the fit (default 0)"
    )
    _add_skip_start(fp, "sensor files given as inputs (features tables are taken as they are): ")
    fp.add_argument(
        "--target-accept",
        type=_open_unit_interval,
        default=None,
        metavar="P",
        help="NUTS target acceptance probability (default: the config's [sampler] "
        "target_accept, else 0.8); raise it (0.9, 0.95) when the gate reports divergent "
        "transitions",
    )
    fp.add_argument(
        "--holdout-every",
        type=_holdout,
        default=0,
        metavar="K",
        help="leave every K-th stroke (K >= 2) out of the fit for predictive checks",
    )
    fp.add_argument(
        "--strict", action="store_true", help="exit with status 3 when the diagnostics gate fails"
    )
    fp.add_argument("--quiet", action="store_true", help="no progress bars")
    fp.add_argument("--force", action="store_true", help="overwrite an existing output")
    fp.set_defaults(func=_cmd_fit)


def _positive_rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value:g} is not a positive stroke rate")
    return value


def _add_rank(sub) -> None:
    r = sub.add_parser(
        "rank",
        help="rank probabilities of the athletes in a posterior",
        description="Rank the athletes of a posterior file (from `rowbayes fit`) in every "
        "posterior draw and write one row per athlete: the metric's mean and 90 %% interval, "
        "expected rank and its 90 %% interval, SUCRA, P(top k), P(rank = k) for every k, each "
        "with its Monte Carlo standard error, and the worst verdict of the parameters the "
        "metric rests on. P(athlete better than other) for every pair goes to "
        "OUT_STEM.pairwise.csv (or .parquet) beside --out. Rank 1 is the best: by default the "
        "fewest seconds lost per 2000 m to disturbance (the athlete vs the same athlete with "
        "alpha = beta = 0, at the reference rate and the cohort's median thrust scale).",
    )
    r.add_argument("posterior", metavar="POSTERIOR", help="posterior file (.nc)")
    r.add_argument(
        "--metric",
        default="seconds_lost",
        help="seconds_lost (default), w_dist_per_m, speed, a per-athlete posterior variable "
        "(alpha, beta, recovery_blend, thrust_scale, drive_fraction, ...) or dri (the seed's "
        "point disturbance index)",
    )
    r.add_argument(
        "--rate",
        type=_positive_rate,
        default=None,
        metavar="SPM",
        help="reference stroke rate of the simulated metrics [strokes/min] (default: the "
        "model preset's)",
    )
    r.add_argument(
        "--better",
        choices=("lower", "higher"),
        default=None,
        help="which direction is better (default per metric: lower for seconds_lost, "
        "w_dist_per_m, dri and posterior variables, higher for speed and thrust_scale)",
    )
    r.add_argument(
        "--top", type=_int_at_least(1), default=3, metavar="K", help="the k of P(top k) (3)"
    )
    r.add_argument(
        "--features",
        metavar="FILE",
        help="the features table the posterior was fitted to: for the seed's DRI beside the "
        "ranks when the model did not observe all its components",
    )
    r.add_argument(
        "--plots",
        action="store_true",
        help="also write OUT_STEM.rank_heatmap.png, .forest.png and .pairwise.png",
    )
    _add_output(r, "existing outputs")
    r.set_defaults(func=_cmd_rank)


def _athlete_list(text: str) -> list[str]:
    return [_athlete(a) for a in text.split(",")]


def _seat_fix(text: str) -> tuple[str, int]:
    name, sep, seat = text.rpartition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"{text!r} is not ATHLETE=SEAT (e.g. --fix A03=8)")
    return _athlete(name), _int_at_least(1)(seat)


def _add_lineup(sub) -> None:
    from .sim import BOATS

    r = sub.add_parser(
        "lineup",
        help="the best lineups of a posterior's athletes in a boat",
        description="Predict every candidate lineup's 2000 m time in every posterior draw "
        "with the seat-aware crew simulation and write one row per lineup (seats bow first): "
        "expected_time_s, time_lo90_s, time_hi90_s, p_best (P(lineup is the best)), "
        "expected_regret_s (against each draw's best), each mean with its Monte Carlo "
        "standard error. Crews are searched exhaustively when there are at most 5000 of them "
        "(else by swaps), scored on thinned draws, and the best crews' seat orders chosen "
        "and solved on every draw (docs/decisions.md#lineups).",
    )
    r.add_argument("posterior", metavar="POSTERIOR", help="posterior file (.nc)")
    r.add_argument("--boat", required=True, choices=tuple(BOATS), help="boat class")
    r.add_argument(
        "--athletes",
        type=_athlete_list,
        metavar="ID,ID,...",
        help="candidate athletes (default: all the posterior's)",
    )
    r.add_argument(
        "--sides",
        metavar="FILE",
        help="table with athlete_id, side (port, starboard or both) for a sweep boat; "
        "athletes not listed row both",
    )
    r.add_argument(
        "--fix", type=_seat_fix, action="append", metavar="ID=SEAT", help="fix a seat (1 = bow)"
    )
    r.add_argument("--include", type=_athlete, action="append", metavar="ID", help="must row")
    r.add_argument("--exclude", type=_athlete, action="append", metavar="ID", help="must not row")
    r.add_argument("--top", type=_int_at_least(1), default=10, metavar="K", help="rows (10)")
    r.add_argument(
        "--rate",
        type=_positive_rate,
        default=None,
        metavar="SPM",
        help="the crew's stroke rate [strokes/min] (default: the model preset's)",
    )
    r.add_argument(
        "--screen-draws",
        type=_int_at_least(4),
        default=1000,
        metavar="N",
        help="posterior draws used to score crews before their seat orders (1000)",
    )
    r.add_argument(
        "--keep",
        type=_int_at_least(1),
        default=12,
        metavar="K",
        help="crews (best by expected time, and by P(best)) whose seat orders are searched "
        "and that are solved on every draw (12)",
    )
    r.add_argument(
        "--plots", action="store_true", help="also write OUT_STEM.p_best.png (P(best) bars)"
    )
    _add_output(r, "existing outputs")
    r.set_defaults(func=_cmd_lineup)


def _add_seatrace(sub) -> None:
    from .sim import BOATS

    r = sub.add_parser(
        "seatrace",
        help="athlete effects and rank probabilities from seat-racing piece times",
        description="Fit the additive-speed model to a seat-racing matrix (one row per boat per "
        "piece: piece, boat, time_s, distance_m, seat_1 (bow) ... seat_N, optional lane and "
        "start): log-speed = piece condition + shell + lane + the mean of the crew's athlete "
        "effects + noise, by NUTS. Writes to --out: ranks.csv (rank probabilities of each "
        "athlete's effect in seconds per 2000 m, 1 = fastest; per side with --sides), "
        "effects.csv, pairwise.csv (P(athlete faster than other)), classic.csv (the two-swaps "
        "matrix method beside the posterior), oneswap.csv (the one-swap margins) and the rank "
        "figures; with --plan K, plan.csv: the next K pieces (one swap each) that most raise "
        "P(correct top-k selection), by preposterior simulation with a Gaussian update of the "
        "posterior. With --posterior (an IMU fit's posterior.nc) the athlete effects start from "
        "what the IMU posterior says, by the crew simulation of each athlete's parameters "
        "(the joint model), and the pieces update it.",
    )
    r.add_argument("pieces", metavar="PIECES", help="piece-times table (.csv or .parquet)")
    r.add_argument(
        "--posterior",
        metavar="FILE",
        help="posterior.nc of `rowbayes fit` on the squad's IMU data: the joint model (athletes "
        "not in it get its population)",
    )
    r.add_argument(
        "--boat",
        choices=tuple(BOATS),
        help="with --posterior: the boat class of the pieces' crews (default: the sweep boat of "
        "their size with --sides, else the sculling boat)",
    )
    r.add_argument(
        "--rate",
        type=float,
        metavar="SPM",
        help="with --posterior: the stroke rate of the crew simulation (default the IMU "
        "config preset's)",
    )
    r.add_argument(
        "--sides",
        metavar="FILE",
        help="athlete_id, side (port, starboard or both): rank within each side; every "
        "athlete of the pieces must be listed",
    )
    r.add_argument(
        "--top",
        type=_int_at_least(1),
        metavar="K",
        help="the k of P(top k) and, with --plan, of the selection (3; with --plan the crew's "
        "seats, per side with --sides)",
    )
    r.add_argument(
        "--plan",
        type=_int_at_least(1, 20),
        metavar="K",
        help="also plan the next K pieces, each the last lineups with one pair swapped between "
        "two boats, to raise P(correct top-k selection): writes plan.csv",
    )
    r.add_argument(
        "--contention",
        metavar="ID,...",
        help="with --plan: swap only these athletes (default: those with P(in the top k) "
        "between 0.05 and 0.95)",
    )
    r.add_argument(
        "--plan-replicates",
        type=_int_at_least(100),
        default=4000,
        metavar="N",
        help="preposterior replicates per candidate piece (4000)",
    )
    r.add_argument("--chains", type=_int_at_least(1), default=4)
    r.add_argument("--draws", type=_int_at_least(4), default=1000)
    r.add_argument("--warmup", type=_int_at_least(0), default=1000)
    r.add_argument(
        "--seed", type=int, default=0, metavar="PRNG_SEED", help="PRNG seed of the fit (default 0)"
    )
    r.add_argument("--out", required=True, metavar="DIR", help="output folder")
    r.add_argument("--force", action="store_true", help="replace the outputs of an earlier run")
    r.set_defaults(func=_cmd_seatrace)


def _int_list(low: int, high: int | None = None):
    one = _int_at_least(low, high)
    return lambda text: [one(t) for t in text.split(",")]


def _float_list(text: str) -> list[float]:
    try:
        values = [float(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers")
    if not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: every value must be positive and finite")
    return values


def _design_inputs(args):
    """The config, the design table and the posterior (or None) of a `rowbayes design`
    command, checked."""
    from .infer import load_model_spec, read_config, spec_from_config

    tree = None
    posterior = getattr(args, "posterior", None)
    if posterior is not None:
        if args.model is not None:
            raise InputError(
                "--model and --posterior both given",
                fix="give one: the posterior's model is the one it was fitted with",
            )
        tree = _load_posterior(posterior)
        spec = spec_from_config(read_config(tree), source=posterior)
    elif args.model is None:
        raise InputError("no model", fix="give --model CONFIG (or --posterior FIT.nc)")
    else:
        spec = load_model_spec(args.model)
    table, _ = _fit_inputs([args.table], Path(args.out), ["stroke_rate_spm"])
    return spec, table, tree


def _cmd_design(args) -> int:
    from . import study

    spec, table, tree = _design_inputs(args)
    run = {
        "identifiability": study.identifiability_study,
        "sbc": study.sbc_study,
        "protocol": study.protocol_study,
    }[args.study]
    options = {k: v for k, v in vars(args).items() if k not in _DESIGN_COMMON}
    # where the work runs does not change its results: a study resumes on any backend
    settings = {
        "model": spec.as_dict(),
        "table": _digest(args.table),
        "rowbayes": importlib.metadata.version("rowbayes"),
        **{k: v for k, v in options.items() if k not in _DESIGN_EXECUTION},
    }
    if tree is not None:
        settings["posterior"] = str(args.posterior)
        options["tree"] = tree
    folder = study.StudyFolder(args.out, args.study, settings, force=args.force)
    try:
        summary = run(spec, table, folder, progress=not args.quiet, **options)
    except InputError:
        folder.discard_if_unfinished()
        raise
    print(summary)
    print(f"wrote {folder.path}/ (summary.md, summary.json and tables)", file=sys.stderr)
    return 0


def _digest(path) -> str:
    """sha256 of a file's bytes: a study's manifest names its table by content, not path."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


#: Arguments of every `rowbayes design` study that are not the study's own options.
_DESIGN_COMMON = (
    "func",
    "command",
    "study",
    "model",
    "posterior",
    "table",
    "out",
    "force",
    "quiet",
)
#: Options that say where a study runs, not what it computes (not in its manifest).
_DESIGN_EXECUTION = ("backend", "workers", "scheduler")


def _add_design(sub) -> None:
    d = sub.add_parser(
        "design",
        help="identifiability, calibration and protocol studies of a model config",
        description="Studies of what a model config and its sensors can tell, before (or "
        "beside) a fit: `identifiability` (Fisher information, profiles and verdicts per "
        "sensor set), `sbc` (simulation-based calibration of the config as it ships) and "
        "`protocol` (posterior sd, P(correct top k) and information gain for the protocols a "
        "coach can choose). Each writes tables, plots, summary.md and summary.json to --out; "
        "run again with the same settings, a study resumes its finished work.",
    )
    kinds = d.add_subparsers(dest="study", required=True)
    helps = {
        "identifiability": "what each sensor set identifies: Fisher information, eigen-analysis, "
        "profile likelihoods of alpha and beta, the error budget's leverage, verdicts",
        "sbc": "simulation-based calibration: ranks, coverage at several levels, z-scores and "
        "contraction over prior draws",
        "protocol": "expected posterior sd, P(correct top k) and information gain for stroke "
        "counts, rate steps, sensor sets, noise levels and sessions",
    }
    parsers = {}
    for kind, text in helps.items():
        p = kinds.add_parser(kind, help=text, description=text[0].upper() + text[1:] + ".")
        p.add_argument("--model", metavar="CONFIG", help="model config (.toml)")
        p.add_argument(
            "--table",
            required=True,
            metavar="FEATURES",
            help="a features table (from `rowbayes analyze`) whose athletes, stroke rates and "
            "feature spreads set the design, e.g. data/seed_cohort_features.csv",
        )
        p.add_argument("--seed", type=_int_at_least(0), default=0, help="random seed (0)")
        p.add_argument("--out", required=True, metavar="DIR", help="output folder")
        p.add_argument(
            "--force", action="store_true", help="replace a folder holding another study"
        )
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        p.set_defaults(func=_cmd_design)
        parsers[kind] = p
    for kind in ("identifiability", "protocol"):
        parsers[kind].add_argument(
            "--posterior",
            metavar="FIT.nc",
            help="instead of --model: a posterior from `rowbayes fit` of the --table, whose "
            "learned noise, offsets and population replace the budget and the prior"
            + (" and whose draws are the cohorts" if kind == "protocol" else ""),
        )
        parsers[kind].add_argument(
            "--sensors",
            default=None,
            metavar="SETS",
            help="comma-separated sensor sets: config (the model's own features), hull_imu, "
            "hull_imu_gps, hull_imu_gps_power, phone_gps (default: config and every set the "
            "table has the columns of)",
        )
    parsers["identifiability"].add_argument(
        "--replicates",
        type=_int_at_least(8),
        default=128,
        help="prior draws of one athlete the study is evaluated at (128)",
    )
    s = parsers["sbc"]
    s.add_argument("--replicates", type=_int_at_least(1), default=100, help="replicates (100)")
    s.add_argument(
        "--athletes",
        type=_int_at_least(1),
        default=None,
        metavar="N",
        help="the table's first N athletes (default: all)",
    )
    s.add_argument(
        "--strokes",
        type=_int_at_least(1),
        default=None,
        metavar="N",
        help="each athlete's first N strokes (default: all)",
    )
    s.add_argument(
        "--chains",
        type=_int_at_least(1),
        default=2,
        help=f"chains per replicate (2; at most {STUDY_HOST_DEVICES}, a chain per device)",
    )
    # 2 x (150 + 100) left R-hat above 1.05 in 165 of 200 replicates of a 12-athlete design,
    # 2 x (400 + 300) in 1 of 40 and 16 of 200 (benchmarks/LOG.md): calibration needs mixing
    s.add_argument("--draws", type=_int_at_least(10), default=300, help="draws per chain (300)")
    s.add_argument("--warmup", type=_int_at_least(10), default=400, help="warmup per chain (400)")
    s.add_argument(
        "--chunk",
        type=_int_at_least(1),
        default=8,
        help="replicates per unit of work, one per host device at a time (8); finished "
        "chunks are kept in DIR/parts and skipped by a rerun with the same settings",
    )
    s.add_argument(
        "--through-pipeline",
        action="store_true",
        help="simulate each replicate's sessions with the multibody simulator, the seed's "
        "mock-real IMU corruption and `analyze`, instead of drawing features from the "
        "likelihood: calibrates the tool a user runs (slower: a simulation and the pipeline "
        "per athlete and rate bin per replicate)",
    )
    for kind in ("sbc", "protocol"):  # the studies with units of work
        parsers[kind].add_argument(
            "--backend",
            choices=("vmap", "processes", "dask"),
            default="vmap",
            help="in-process (vmap, default), local processes, or Dask distributed (a "
            "LocalCluster of --workers processes, or the cluster at --scheduler); each worker "
            "compiles its programs once (for sbc's sampler, about a minute)",
        )
        parsers[kind].add_argument(
            "--workers",
            type=_int_at_least(1),
            default=2,
            help="processes or LocalCluster workers (2)",
        )
        parsers[kind].add_argument(
            "--scheduler",
            metavar="ADDRESS",
            default=None,
            help="an existing Dask scheduler (tcp://host:8786); implies --backend dask",
        )
    p = parsers["protocol"]
    p.add_argument(
        "--strokes-per-athlete",
        type=_int_list(2, 10_000),
        default=[10, 20, 50, 100, 200],
        metavar="N,...",
        help="stroke counts per athlete (10,20,50,100,200)",
    )
    p.add_argument(
        "--rates",
        default="one",
        metavar="SPM[,SPM...][;...]",
        help="rate protocols: 'one' (the table's median rate) and/or semicolon-separated "
        "rate steps, e.g. 'one;20,24,28,32' (strokes split evenly across the steps)",
    )
    p.add_argument(
        "--noise",
        type=_float_list,
        default=[1.0],
        metavar="F,...",
        help="sensor noise factors on the table's stroke noise (1)",
    )
    p.add_argument(
        "--sessions",
        type=_int_list(1, 100),
        default=[1],
        metavar="N,...",
        help="sessions per athlete (1); the fit gives an athlete one offset for all their "
        "strokes, so a session adds strokes, not fresh offsets",
    )
    p.add_argument(
        "--top", type=_int_at_least(1), default=3, metavar="K", help="the k of P(correct top k) (3)"
    )
    p.add_argument(
        "--target",
        type=float,
        default=0.9,
        metavar="P",
        help="P(correct top k) the smallest protocol must reach (0.9)",
    )
    p.add_argument(
        "--replicates",
        type=_int_at_least(10),
        default=400,
        help="simulated cohorts per protocol (400)",
    )


def _add_report(sub) -> None:
    r = sub.add_parser(
        "report",
        help="one self-contained HTML report of a posterior for a coach",
        description="Write one HTML file (figures embedded, nothing loaded from the network) "
        "that reads a posterior file from `rowbayes fit`: the diagnostics gate in words, each "
        "athlete's estimates with 90 %% intervals and identifiability verdicts, rank "
        "probabilities (from --ranks, else ranked here on seconds lost), lineups (from "
        "--lineups), posterior predictive checks against the measured strokes, what each "
        "sensor set can tell (from --design) and the data cleaning per file (from --features).",
    )
    r.add_argument("posterior", metavar="POSTERIOR", help="posterior file (.nc)")
    r.add_argument(
        "--ranks",
        metavar="FILE",
        help="ranks table from `rowbayes rank` (its STEM.pairwise file must sit beside it); "
        "default: rank here on the default metric",
    )
    r.add_argument("--lineups", metavar="FILE", help="lineups table from `rowbayes lineup`")
    r.add_argument(
        "--features",
        metavar="FILE",
        help="the features table from `rowbayes analyze` the posterior was fitted to, for the "
        "data-cleaning summary per file",
    )
    r.add_argument(
        "--design",
        metavar="DIR",
        help="the folder of `rowbayes design identifiability`: what each sensor set can tell",
    )
    r.add_argument("--out", required=True, help="output .html")
    r.add_argument("--force", action="store_true", help="overwrite an existing output")
    r.set_defaults(func=_cmd_report)


def _add_demo(sub) -> None:
    d = sub.add_parser(
        "demo",
        help="run the whole job on the sample data shipped in the package",
        description="Figures for both presets, a steady-state summary table, a synthetic "
        "mock-real IMU session, then the shipped six-athlete cohort from sensor files to "
        "decisions: analyze, fit, rank, lineup, design identifiability and one HTML report. "
        "Run again, it reuses the steps whose files are unchanged (demo.json records them).",
    )
    d.add_argument("--out", default="demo_out", help="output folder")
    d.add_argument(
        "--force",
        action="store_true",
        help="redo every step, and write into a folder that holds no demo run",
    )
    # the same steps and files with tiny settings (a short session, a short fit): for tests
    d.add_argument("--quick", action="store_true", help=argparse.SUPPRESS)
    d.set_defaults(func=_cmd_demo)


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (the testable entry point)."""
    # the signals first, before the options are parsed: only the interpreter's start-up and
    # this module's import come before a clean exit on an interrupt
    with _exit_on_signals():
        args = _parser().parse_args(argv)
        _configure_jax(STUDY_HOST_DEVICES if args.command == "design" else None)
        try:
            return args.func(args)
        except InputError as err:
            print(f"rowbayes: error: {err}", file=sys.stderr)
            return EXIT_USAGE


def run() -> None:
    """Entry point of the ``rowbayes`` console script: :func:`main`, then ``os._exit``.

    The process ends without the interpreter's teardown, once output is flushed (every file
    is already closed and renamed into place). That teardown runs the C++ destructors of
    native thread pools, and Arrow's (started by its multi-threaded CSV parser, which the
    IMU reader uses) can still have a worker alive when an error ends the command
    milliseconds after a read: libstdc++ then aborts with "terminate called without an
    active exception" (status 134) after the correct error line. pyarrow offers no call to
    join its pools, so not running the teardown is the one reliable way out.
    """
    try:
        status = main()
    except SystemExit as exc:  # argparse: --help (0) and usage errors (2)
        status = exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 1
        if isinstance(exc.code, str):
            print(exc.code, file=sys.stderr)
    except Exception:  # a bug: the traceback, as an uncaught exception would print it
        import traceback

        traceback.print_exc()
        status = 1
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:  # e.g. stdout piped into `head`, which has exited
        status = status or 1
    os._exit(status)


@contextlib.contextmanager
def _exit_on_signals():
    """While a command runs, SIGINT (Ctrl-C) and SIGTERM end it at once: the temporary files
    of writes in progress are removed, one line goes to stderr, and the exit status is 130 or
    143.

    Python would raise KeyboardInterrupt only between bytecodes of the main thread: not while
    XLA runs the sampler, and lost ("Exception ignored") when it lands in a callback such as
    JAX's garbage-collection hook, after which the command went on and wrote its output. So
    the Python-level handler does nothing, and a watcher thread, woken by the byte the C
    handler writes to the signal wakeup fd, ends the process.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)
    old_fd = signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
    old = {sig: signal.signal(sig, _ignore) for sig in EXIT_SIGNAL}
    watcher = threading.Thread(
        target=_watch_signals, args=(read_end,), name="rowbayes-signals", daemon=True
    )
    watcher.start()
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        signal.set_wakeup_fd(old_fd)
        os.close(write_end)  # the watcher reads end-of-file and returns
        watcher.join()


def _ignore(signum, frame) -> None:
    """Python-level handler: the watcher thread acts on the signal (see _exit_on_signals)."""


def _watch_signals(read_end: int) -> None:
    from ._atomic import remove_pending

    try:
        while data := os.read(read_end, 64):
            for signum in data:
                if signum in EXIT_SIGNAL:
                    remove_pending()
                    name = signal.Signals(signum).name
                    os.write(2, f"\nrowbayes: interrupted by {name}; stopped\n".encode())
                    os._exit(EXIT_SIGNAL[signum])  # see run(): no teardown of native pools
    finally:
        os.close(read_end)


if __name__ == "__main__":
    run()
