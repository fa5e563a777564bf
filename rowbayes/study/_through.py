"""SBC replicates through the pipeline: prior draw -> simulated session -> ``analyze`` -> features.

Each (athlete, rate bin) pair of the design is one simulated session at the bin's rate: the
multibody simulator from rest (:func:`rowbayes.sim.simulate`, every lane of a chunk in one
vectorized call), the hull IMU with field corruption (:func:`rowbayes.sim.synthetic_imu`,
:func:`rowbayes.sim.corrupt_imu`), the logger's GPS speed and power where the config observes
them (:func:`rowbayes.sim.logger_channels`), written to a CSV and read back by
:func:`rowbayes.pipeline.analyze_file`, as ``rowbayes analyze`` reads a file. The strokes that
start in the first :data:`TRANSIENT_S` seconds (the boat getting up to speed) are dropped and
the next ones fill the design's strokes of that pair, in order; strokes the pipeline did not
find, cells it left NaN and cells the fit's outlier test rejects are masked.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from .._errors import InputError
from ..infer import CohortData, ModelSpec, outlier_cells, params_at
from ..sim import (
    SEED_MOCK_REAL,
    Corruption,
    corrupt_imu,
    logger_channels,
    simulate,
    synthetic_imu,
)

__all__ = ["PipelineReplicates", "session_key", "TRANSIENT_S", "SPARE_STROKES", "FS"]

#: Start-up transient dropped from every simulated session [s] (as the shipped seed cohort).
TRANSIENT_S = 10.0
#: Strokes simulated beyond a pair's count: the pipeline drops a truncated last stroke.
SPARE_STROKES = 3
#: IMU sample rate of the simulated sessions [Hz] (the simulator's step is 1 / FS).
FS = 100.0
#: ``fold_in`` datum of the sessions' keys under a replicate's key (its prior draw and
#: chains use ``split`` of the same key).
_SESSION_DATUM = 2**32 - 2


def session_key(replicate_key, pair: int):
    """The corruption key of a replicate's session of design pair ``pair``."""
    return jax.random.fold_in(jax.random.fold_in(replicate_key, _SESSION_DATUM), pair)


@dataclass(frozen=True)
class _Session:
    """One simulated session: its pair, Params and IMU columns (with logger columns)."""

    pair: int
    params: object
    frame: pd.DataFrame | None  # None: the draw is outside the simulator's ranges


class PipelineReplicates:
    """``replicates(keys [n], sites) -> (obs [n, stroke, feature], mask [n, stroke, feature],
    losses)``: replicate j's features of the design of ``data`` through the pipeline, its
    parameters the prior draw ``sites`` (natural values, [n, athlete]) of ``spec`` and its
    sessions' keys from ``keys[j]`` (:func:`session_key`). ``losses``: per replicate the
    design strokes the pipeline did not deliver (``strokes_lost``), those it flagged
    (``strokes_flagged``) and the observed cells masked (``cells_masked``)."""

    def __init__(self, data: CohortData, spec: ModelSpec, corruption: Corruption = SEED_MOCK_REAL):
        self.data, self.spec, self.corruption = data, spec, corruption
        self.rows = [np.flatnonzero(data.stroke_pair == k) for k in range(len(data.pair_rate))]
        period = 60.0 / np.asarray(data.pair_rate, float)
        self.seconds = float(
            TRANSIENT_S + max((len(r) + SPARE_STROKES) * T for r, T in zip(self.rows, period))
        )
        self.gps = "gps_speed" in spec.features
        self.power = "stroke_power" in spec.features
        if (self.gps or self.power) and corruption.drop_prob > 0:
            raise InputError(
                "through the pipeline, GPS speed and power need an IMU stream without dropped "
                "samples (the logger columns share its rows)",
                fix="use a corruption with drop_prob = 0",
            )

    def params(self, sites: dict, j: int, pair: int):
        """Replicate ``j``'s simulator Params of ``pair`` (its athlete's drawn values)."""
        a = int(self.data.pair_athlete[pair])
        values = {}
        for ps in self.spec.parameters:
            if ps.level == "fixed":
                continue
            v = np.asarray(sites[ps.name][j], float)
            values[ps.name] = float(v[a] if v.ndim else v)
        return params_at(values, float(self.data.pair_rate[pair]), self.spec)

    def sessions(self, keys, sites) -> list[list[_Session]]:
        """Every replicate's sessions, one per design pair, all simulated in one vmap."""
        n, pairs = len(keys), len(self.rows)
        lanes, params = [], []
        for j in range(n):
            for k in range(pairs):
                try:
                    params.append(self.params(sites, j, k))
                    lanes.append((j, k))
                except ValueError:  # a prior draw outside the simulator's ranges
                    pass
        motion = None
        if params:
            stacked = jax.tree.map(lambda *x: jnp.stack(x), *params)
            motion = jax.vmap(lambda q: simulate(q, self.seconds, 1.0 / FS))(stacked)
        out = [[_Session(k, None, None) for k in range(pairs)] for _ in range(n)]
        for lane, ((j, k), p) in enumerate(zip(lanes, params)):
            one = jax.tree.map(lambda x, i=lane: x[i], motion)
            key = session_key(keys[j], k)
            imu = corrupt_imu(key, synthetic_imu(one, p), self.corruption)
            if self.gps or self.power:
                aux = logger_channels(
                    jax.random.fold_in(key, 1),
                    one,
                    gps_rate=5.0 if self.gps else None,
                    power_rate=50.0 if self.power else None,
                )
                imu = imu | aux
            out[j][k] = _Session(k, p, pd.DataFrame(imu))
        return out

    def tables(self, keys, sites) -> list[list[pd.DataFrame | None]]:
        """Every replicate's sessions through :func:`rowbayes.pipeline.analyze_file`: the
        features table of each pair's session (None where there is none)."""
        from ..pipeline import analyze_file

        out = []
        with tempfile.TemporaryDirectory() as tmp:
            for j, sessions in enumerate(self.sessions(keys, sites)):
                tables = []
                for s in sessions:
                    athlete = self.data.athlete_ids[int(self.data.pair_athlete[s.pair])]
                    if s.frame is None:
                        tables.append(None)
                        continue
                    path = Path(tmp) / f"{athlete}_pair{s.pair}.csv"
                    s.frame.to_csv(path, index=False, na_rep="")
                    try:
                        df, _ = analyze_file(path, athlete_id=athlete, session_id=path.stem)
                    except InputError:  # no strokes found: every stroke of the pair is lost
                        df = None
                    tables.append(df)
                out.append(tables)
        return out

    def __call__(self, keys, sites):
        data, features = self.data, list(self.spec.features)
        n = len(keys)
        obs = np.full((n, *data.obs.shape), np.nan)
        lost, flagged = np.zeros(n, int), np.zeros(n, int)
        for j, tables in enumerate(self.tables(keys, sites)):
            for k, df in enumerate(tables):
                rows = self.rows[k]
                if df is None:
                    lost[j] += len(rows)
                    continue
                df = df[df["t_start"] >= TRANSIENT_S].head(len(rows))
                obs[j, rows[: len(df)]] = df[features].to_numpy(float)
                lost[j] += len(rows) - len(df)
                flagged[j] += int((df["quality"].to_numpy() != 0).sum())
        mask = np.isfinite(obs) & data.mask[None]
        for j in range(n):  # the fit's own outlier test, as cohort_data applies it to a table
            out = outlier_cells(obs[j], data.stroke_athlete, data.stroke_pair, data.pair_athlete)
            mask[j] &= ~out
        cells = (data.mask[None] & ~mask).sum(axis=(1, 2))
        losses = {"strokes_lost": lost, "strokes_flagged": flagged, "cells_masked": cells}
        return np.where(mask, obs, 0.0), mask, losses
