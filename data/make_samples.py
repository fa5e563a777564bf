"""Regenerate the synthetic sample data in data/ (deterministic; run from the repository root).

    python data/make_samples.py [--force]

- ``synthetic_session_A01.csv``: two minutes of hull IMU at 100 Hz (seed CSV schema: t [s],
  ax, ay, az [m/s²], gx, gy, gz [rad/s]; FLU sensor frame, az ≈ +9.81 at rest) from the
  calibrated ``8+`` preset, with the seed's mock-real corruption (PRNG key 7).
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

    from rowbayes.sim import SEED_MOCK_REAL, corrupt_imu, preset, simulate, synthetic_imu

    p = preset("8+")
    imu = corrupt_imu(jax.random.key(7), synthetic_imu(simulate(p, 120.0, 0.01), p), SEED_MOCK_REAL)
    return pd.DataFrame({k: np.round(np.asarray(v), 6) for k, v in imu.items()})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="overwrite existing files")
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from rowbayes._atomic import write_table

    write_table(synthetic_session(), SESSION, force=args.force)
    print(f"wrote {SESSION}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
