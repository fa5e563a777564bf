"""The error budget study behind the shipped configs' ``[likelihood.discrepancy]``.

    python benchmarks/error_budget.py [--model models/seed_hull_imu.toml] [--athletes 24]

1. The simulator's part: each nuisance of ``rowbayes.study.NUISANCES`` alone and all together
   (sensor position, drag, crew mass, force-curve shape), relative sd of each feature's change.
2. What no run of rowbayes' simulator shows: sessions from another generator
   (``tests/misspecified.py``: the listing's equations, an independent RK4 and rigid-body
   sensor with mounting, bias, drift, noise, jitter; a seed not used by the tests) analysed by
   the pipeline, against rowbayes' steady-state prediction at each athlete's true technique
   and drive fraction:
   - ``known``: the prediction also knows the athlete's nuisances (sensor position, drag, mass,
     force curve): what the integrator, transients, mounting and the pipeline alone leave;
   - ``nominal``: the nuisances at the config's values, as a fit sees them.
   Per feature: the sd over athletes of the relative residual (the per-athlete budget) and its
   mean (a cohort-wide offset).
Results and the chosen budget: docs/error_budget.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def generator_residuals(spec, athletes: int, seed: int) -> pd.DataFrame:
    """Relative residuals (observed mean − prediction) / |prediction| per athlete and feature,
    for the ``known`` and ``nominal`` predictions."""
    import misspecified

    from rowbayes.infer import features_at
    from rowbayes.sim import replace

    features, truth = misspecified.cohort(athletes, 60.0, seed=seed)
    base = spec.base_params()
    rows = []
    for a in truth.itertuples():
        d = features[features.athlete_id == a.athlete_id]
        obs = d[list(spec.features)].median().to_numpy()
        technique = dict(
            stroke_rate_spm=float(d.stroke_rate_spm.median()),
            alpha=a.alpha,
            beta=a.beta,
            recovery_blend=a.recovery_blend,
            F_peak=misspecified.F_REF * a.thrust_scale,
            drive_fraction=a.drive_fraction,
        )
        nuisances = dict(
            k_drag=a.k_drag,
            m_crew=a.m_crew,
            imu_x=a.imu_x,
            imu_z=a.imu_z,
            beta_a=a.beta_a,
            beta_b=a.beta_b,
        )
        for kind, q in (
            ("known", replace(base, **technique, **nuisances)),
            ("nominal", replace(base, **technique)),
        ):
            pred = np.asarray(features_at(q, spec))
            rel = (obs - pred) / np.abs(pred)
            rows.append({"athlete": a.athlete_id, "kind": kind, **dict(zip(spec.features, rel))})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "seed_hull_imu.toml"))
    ap.add_argument("--athletes", type=int, default=24)
    ap.add_argument("--seed", type=int, default=7, help="generator seed (tests use 0 and 1)")
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from rowbayes.infer import load_model_spec
    from rowbayes.study import simulator_budget

    spec = load_model_spec(args.model)
    pd.set_option("display.width", 160)
    print("1. simulator: relative sd of each feature's change under each nuisance [%]")
    print((100 * simulator_budget(spec, draws=128)).round(2).to_string())
    res = generator_residuals(spec, args.athletes, args.seed)
    print(f"\n2. another generator, {args.athletes} athletes: relative residual [%]")
    for kind, grp in res.groupby("kind"):
        stats = 100 * grp[list(spec.features)].agg(["std", "mean"])
        print(f"\n{kind} nuisances (std = per athlete, mean = cohort-wide):")
        print(stats.round(2).to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
