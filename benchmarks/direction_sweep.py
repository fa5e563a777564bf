"""Does `analyze` read a session the right way round? A sweep of simulated sessions.

For each preset, stroke rate and drive fraction, one 60 s session of the multibody simulator
with the seed's mock-real IMU noise goes through `rowbayes.pipeline.analyze_file` (no
`--forward`), and its median measured drive fraction (strokes after 15 s) is compared with the
truth. A session read backwards measures about 1 - d. Prints one line per session that reads
wrong or that the report marks (`direction_from_timing`, `direction_uncertain`,
`finish_without_step`), then the counts. A measurement, not a test (benchmarks/LOG.md,
2026-12-18 fifth and sixth sessions).

    .venv/bin/python benchmarks/direction_sweep.py [--presets seed,8+,1x]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from rowbayes.pipeline import analyze_file  # noqa: E402
from rowbayes.sim import preset, replace, synthetic_session  # noqa: E402

RATES = (24.0, 28.0, 30.0, 31.0, 32.0, 33.0, 36.0)  # [strokes/min]
DRIVES = (0.32, 0.36, 0.40, 0.45, 0.50)  # drive fractions [-]
WRONG = 0.03  # a median drive fraction further than this from the truth is wrong [-]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", default="seed,8+,1x")
    args = ap.parse_args()
    wrong = backwards = silent = n = 0
    no_step = {True: 0, False: 0}  # sessions without a finish step, by whether they read wrong
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.presets.split(","):
            for rate in RATES:
                for d in DRIVES:
                    p = replace(preset(name), stroke_rate_spm=rate, drive_fraction=d)
                    key = jax.random.key(int(rate * 100 + d * 100))
                    session = synthetic_session(key, p, 60.0)
                    path = Path(tmp) / "session.csv"
                    pd.DataFrame({k: np.asarray(v) for k, v in session.items()}).to_csv(
                        path, index=False
                    )
                    strokes, report = analyze_file(path)
                    measured = strokes[strokes.t_start > 15.0].drive_fraction.median()
                    n += 1
                    bad = abs(measured - d) > WRONG
                    flipped = abs(measured - (1.0 - d)) <= WRONG and d < 0.5
                    warned = bool(report.get("direction_uncertain"))
                    wrong += bad
                    backwards += flipped
                    silent += flipped and not warned
                    stepless = bool(report.get("finish_without_step"))
                    if stepless:
                        no_step[bool(bad)] += 1
                    if bad or warned or stepless or report.get("direction_from_timing"):
                        print(
                            f"{name} {rate:.0f} spm, drive {d:.2f}: measured {measured:.3f}"
                            f"{' WRONG' if bad else ''}{' (backwards)' if flipped else ''}; "
                            f"direction_from_timing={report.get('direction_from_timing', 0)} "
                            f"direction_uncertain={report.get('direction_uncertain', 0)} "
                            f"finish_without_step={report.get('finish_without_step', 0)}"
                        )
    print(f"{n} sessions: {wrong} wrong, {backwards} read backwards ({silent} without a warning)")
    print(
        f"finish without a step: {no_step[True] + no_step[False]} sessions, "
        f"{no_step[True]} of them read wrong, {no_step[False]} right"
    )


if __name__ == "__main__":
    main()
