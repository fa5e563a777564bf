"""Regenerate the synthetic sample data in data/ (deterministic; run from the repository root).

    python data/make_samples.py [--force] [--only seatrace]

- ``synthetic_session_A01.csv``: two minutes of hull IMU at 100 Hz (seed CSV schema: t [s],
  ax, ay, az [m/s²], gx, gy, gz [rad/s]; FLU sensor frame, az ≈ +9.81 at rest) from the
  calibrated ``8+`` preset, with the seed's mock-real corruption (PRNG key 7).
- ``seed_cohort_features.csv`` and ``seed_cohort_truth.csv``: the seed's cohort of
  rowing_advanced_models.py — 36 athletes, 6 recovery blends (0…1) × 6 α values (1.2…3.4),
  stroke rate N(30, 1) spm and F_peak × (1 + N(0, 0.05)) per athlete — each a 50 s hull-IMU
  session of the seed preset (run_all's thrust, blend recovery) with the advanced listing's
  mock-real noise (σ_a 0.25 m/s², σ_g 0.018 rad/s, fixed biases, random walks), analysed by
  ``rowbayes.pipeline`` (strokes after the first 10 s): ``rowbayes.study.seed_cohort``. The
  truth table holds each athlete's simulator parameters.
- ``demo_cohort/``: six athletes of that cohort as raw 40 s hull-IMU sessions (Parquet,
  float32 channels), one file per athlete (``A01.parquet`` ...), with their truth in
  ``demo_cohort_truth.csv``:
  what ``rowbayes demo`` analyses, fits and summarises.
- ``seatrace_example.csv`` (with ``seatrace_example_sides.csv`` and
  ``seatrace_example_truth.csv``): a seat-racing matrix for ``rowbayes seatrace`` — 16 athletes
  (8 port, 8 starboard; standard rig, even seats port), 4 coxed fours (shells S1–S4 in lanes
  1–4, rotating) and 12 pieces of 1500 m in pairs: a piece with freshly drawn crews, then the
  same crews with one port athlete swapped between S1 and S2 and one starboard athlete between
  S3 and S4. Boat speed = 5.0 m/s × exp(condition + shell + lane + mean of the crew's athlete
  effects + noise): athlete effects N(0, 0.03), piece conditions N(0, 0.02) (wind, current,
  fatigue), shells N(0, 0.005), lanes N(0, 0.003), noise N(0, 0.003), all on log-speed (numpy
  seed 20). The truth table holds each athlete's effect a (centred) and its seconds per 2000 m
  for a four at the matrix's mean speed, T (exp(−a/4) − 1).
- ``rowingdata/``: a real Quiske export copied from rowingdata (MIT, with its LICENSE).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).parent
SESSION = HERE / "synthetic_session_A01.csv"


def synthetic_session():
    import jax
    import numpy as np
    import pandas as pd

    from rowbayes.sim import preset, synthetic_session

    imu = synthetic_session(jax.random.key(7), preset("8+"), 120.0)  # seed mock-real noise
    return pd.DataFrame({k: np.round(v, 6) for k, v in imu.items()})


COHORT = HERE / "seed_cohort_features.csv"
TRUTH = HERE / "seed_cohort_truth.csv"

DEMO_COHORT = HERE / "demo_cohort"
DEMO_TRUTH = HERE / "demo_cohort_truth.csv"
#: The demo's six athletes: the diagonal of the seed grid (blend and alpha rise together) and
#: two off-diagonal corners, so both parameters vary independently.
DEMO_ATHLETES = (1, 6, 15, 22, 31, 36)


def demo_cohort(seconds: float = 40.0):
    """Raw hull-IMU sessions (Parquet, float32) of six athletes of the seed cohort, for
    ``rowbayes demo`` to analyse and fit: {file name: table}, and the truth table."""
    import numpy as np
    import pandas as pd

    from rowbayes.study import seed_cohort_grid, seed_cohort_session

    files, rows = {}, []
    for k, b, a in seed_cohort_grid():
        if k not in DEMO_ATHLETES:
            continue
        imu, truth = seed_cohort_session(k, b, a, seconds)
        files[f"{truth['athlete_id']}.parquet"] = pd.DataFrame(
            {c: np.asarray(v, dtype=np.float64 if c == "t" else np.float32) for c, v in imu.items()}
        )
        rows.append(truth)
    return files, pd.DataFrame(rows)


SEATRACE = HERE / "seatrace_example.csv"
SEATRACE_SIDES = HERE / "seatrace_example_sides.csv"
SEATRACE_TRUTH = HERE / "seatrace_example_truth.csv"


def seatrace_example(seed: int = 20):
    """The seat-racing matrix, its sides and its truth (see the module docstring); numpy only,
    independent of rowbayes' model code."""
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(seed)
    port = [f"P{i:02d}" for i in range(1, 9)]
    starboard = [f"S{i:02d}" for i in range(1, 9)]
    athletes = port + starboard
    a = rng.normal(0.0, 0.03, len(athletes))
    a -= a.mean()
    effect = dict(zip(athletes, a, strict=True))
    shells = ["S1", "S2", "S3", "S4"]
    shell = dict(zip(shells, rng.normal(0.0, 0.005, 4), strict=True))
    lane = rng.normal(0.0, 0.003, 4)
    distance, v0 = 1500.0, 5.0
    rows = []
    for pair in range(6):
        p_perm, s_perm = rng.permutation(port), rng.permutation(starboard)
        # crews[b] = [seat_1 (bow, starboard), seat_2 (port), seat_3 (starboard), seat_4 (port)]
        crews = [
            [s_perm[2 * b], p_perm[2 * b], s_perm[2 * b + 1], p_perm[2 * b + 1]] for b in range(4)
        ]
        for half in range(2):
            if half == 1:  # one port swap between S1 and S2, one starboard between S3 and S4
                i, j = rng.integers(0, 2, 2)
                crews[0][1 + 2 * i], crews[1][1 + 2 * j] = crews[1][1 + 2 * j], crews[0][1 + 2 * i]
                i, j = rng.integers(0, 2, 2)
                crews[2][2 * i], crews[3][2 * j] = crews[3][2 * j], crews[2][2 * i]
            piece = 2 * pair + half + 1
            condition = rng.normal(0.0, 0.02)
            for b, name in enumerate(shells):
                lane_no = (b + piece) % 4  # lanes rotate, so a shell is not a lane
                log_v = np.log(v0) + condition + shell[name] + lane[lane_no]
                log_v += np.mean([effect[x] for x in crews[b]]) + rng.normal(0.0, 0.003)
                rows.append(
                    {
                        "piece": piece,
                        "boat": name,
                        "time_s": round(distance / np.exp(log_v), 2),
                        "distance_m": distance,
                        **{f"seat_{k + 1}": x for k, x in enumerate(crews[b])},
                        "lane": lane_no + 1,
                        "start": "rolling",
                    }
                )
    table = pd.DataFrame(rows)
    mean_speed = (table.distance_m / table.time_s).mean()
    sides = pd.DataFrame({"athlete_id": athletes, "side": ["port"] * 8 + ["starboard"] * 8})
    truth = pd.DataFrame(
        {
            "athlete_id": athletes,
            "a": a,
            "effect_s": (2000.0 / mean_speed) * np.expm1(-a / 4),
        }
    )
    return table, sides, truth


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="overwrite existing files")
    ap.add_argument("--only", choices=("seatrace",), help="regenerate only these files")
    args = ap.parse_args(argv)
    from rowbayes._atomic import write_table

    table, sides, truth = seatrace_example()
    write_table(table, SEATRACE, force=args.force)
    write_table(sides, SEATRACE_SIDES, force=args.force)
    write_table(truth.round(8), SEATRACE_TRUTH, force=args.force)
    print(f"wrote {SEATRACE} ({len(table)} rows), {SEATRACE_SIDES} and {SEATRACE_TRUTH}")
    if args.only == "seatrace":
        return 0
    import jax

    jax.config.update("jax_enable_x64", True)

    from rowbayes.study import seed_cohort

    write_table(synthetic_session(), SESSION, force=args.force)
    print(f"wrote {SESSION}")
    features, truth = seed_cohort()
    write_table(features.round(8), COHORT, force=args.force)
    write_table(truth, TRUTH, force=args.force)
    print(f"wrote {COHORT} ({len(features)} strokes) and {TRUTH}")
    files, truth = demo_cohort()
    DEMO_COHORT.mkdir(exist_ok=True)
    for name, table in files.items():
        write_table(table, DEMO_COHORT / name, force=args.force)
    write_table(truth, DEMO_TRUTH, force=args.force)
    print(f"wrote {len(files)} sessions to {DEMO_COHORT} and {DEMO_TRUTH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
