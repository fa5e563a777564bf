"""Peer benchmark: a men's eight (8+) in ``rowingphysics`` 0.5.2 (Sander Roosendaal, MIT).

Benchmark-only helper; the ``rowbayes`` package never imports it.  Install the peer with
``pip install -e '.[bench]'`` (``rowingphysics==0.5.2`` plus ``six``, which it imports
without declaring it).

What the peer is
----------------
A 1D surge model: hull plus one lumped crew mass (``Nrowers * mc``) that moves on the
slide, ITTC-1957 skin friction with a form factor (``alfa = 3.06``), air drag on the crew,
a lift/drag blade model, explicit Euler at ``dt = 0.03 s``.  The core integrator is
``rowingphysics.energybalance(F, crew, rigging, v0, dt, doplot, catchacceler=...)``.  It
simulates ONE stroke cycle for a given mean handle force ``F`` (N, per rower) and returns
a 16-element list; the fields used here are

    [0] dv    CM-speed change over the stroke (0 at steady state)
    [1] vend  CM speed at the end of the stroke (the next stroke's v0)
    [2] vavg  mean HULL speed, ``mean(xdot)`` over the stroke's time samples
    [3] ratio drive time / stroke period (the drive fraction)
    [5] power mechanical power per rower, W (drag + blade slip + crew kinetic losses)
    [6] eff   efficiency (drag work / total work)
    [7] vmax  max hull speed in the stroke,  [8] vmin  min hull speed
    [14] catchacceler  to pass to the next stroke

``energybalance`` returns no time series; with ``doplot=1`` it draws hull, crew and CM speed
with ``pyplot`` (a no-op ``show()`` under Agg), which is how :func:`eight_at` reads the
within-stroke trace back when ``with_trace=True``.

``rowingphysics.constantwatt(watt, crew, rigging)`` returns ``[F, vavg, ratio, power, eff]``
but (a) drops vmin/vmax and (b) finishes with a 10-stroke average that starts from the
state reached at a different force (its last ``while`` never runs), so its ``vavg`` is
slightly off steady state.  :func:`eight_at` therefore drives ``energybalance`` itself:
it runs strokes to a true steady state (two-sided test on ``|dv|``) and solves for the
handle force whose steady power equals the request (safeguarded secant).

Quirks seen in 0.5.2 (see ``notes`` in the result)
--------------------------------------------------
* The stroke is ``aantal = 1 + round(60 / (rate * dt))`` samples of ``linspace(0, T)``, but
  the Euler steps are ``dt`` long, so the simulated period is ``(aantal - 1) * dt`` and the
  rate really simulated is quantised (36 spm -> 35.71, 39 spm -> 39.22).
* The drive ends on a whole step, so the drive fraction moves in steps of about
  ``dt / T``, and power(F) has small jumps where the number of drive steps changes.  Near
  such a jump the stroke-to-stroke map may never settle (it alternates between two drive
  lengths); then the last 20 strokes are averaged and ``converged`` is False.
* ``vavg`` is a plain mean of the samples including both ends (t = 0 and t = T), not the
  distance over time; the difference is a few mm/s.
* ``constantwatt``'s steady-state loop is ``while dv / vend > 0.001``: it stops at once when
  the boat is slowing, so it only converges from below.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import matplotlib

matplotlib.use("Agg")  # the peer imports pyplot/pylab at import time; keep it headless

import rowingphysics as rp  # noqa: E402
from rowingphysics import crew as _Crew  # noqa: E402
from rowingphysics import rigging as _Rigging  # noqa: E402

__all__ = ["eight_at", "make_eight"]

# --- The men's eight, as configured here -------------------------------------------------
# Values follow the peer author's own pickled 8+ rigging (rowingphysics repo, "8+.txt":
# mb 151, lin 1.14, blade 0.1174 m^2 x 0.545 m, catch -0.93 rad, dragform 1) except the oar
# length: that file stores an effective lscull of 3.205 m (an oar of about 3.48 m), short
# for a modern sweep oar, so a 3.75 m oar is used (modern M8+ rigs: 3.70-3.78 m).
HULL_KG = 96.0  # World Rowing minimum for an 8+
COX_KG = 55.0  # minimum cox weight; the peer has no cox, so the cox rides as hull mass
OAR_LENGTH_M = 3.75  # overall; rigging() subtracts half the blade length internally
INBOARD_M = 1.14
SPREAD_M = 0.88  # sweep spread; geometry output only, it does not enter the dynamics
BLADE_AREA_M2 = 0.1174  # one sweep blade ('row' does not double it as 'scull' does)
BLADE_LENGTH_M = 0.545
CATCH_ANGLE_RAD = -0.93  # -53.3 deg
STROKE_LENGTH_M = 1.5  # handle travel along the boat; catch -53.3 deg -> finish +31.3 deg
DT_S = 0.03  # the peer's default time step

_TOL_DV = 1e-7  # steady state: |dv| <= _TOL_DV * vend
_MAX_STROKES = 150
_CYCLE_AVG = 20  # strokes averaged when the stroke map does not settle
_TOL_POWER_W = 0.02


def make_eight(
    rate_spm: float,
    rower_mass_kg: float = 90.0,
    *,
    hull_kg: float = HULL_KG,
    cox_kg: float = COX_KG,
    oar_length_m: float = OAR_LENGTH_M,
    inboard_m: float = INBOARD_M,
    blade_area_m2: float = BLADE_AREA_M2,
    stroke_length_m: float = STROKE_LENGTH_M,
) -> tuple[Any, Any]:
    """Return ``(crew, rigging)`` objects of ``rowingphysics`` for a men's eight."""
    rg = _Rigging(
        lin=inboard_m,
        mb=hull_kg + cox_kg,
        lscull=oar_length_m,
        span=1.60,  # scull-only; unused for 'row'
        spread=SPREAD_M,
        roworscull="row",
        catchangle=CATCH_ANGLE_RAD,
        bladearea=blade_area_m2,
        bladelength=BLADE_LENGTH_M,
        Nrowers=8,
        dragform=1.0,
    )
    # Default force profile (trapezium x1=0.15, x2=0.5, h2=0.9) and sinusoidal recovery.
    cr = _Crew(mc=rower_mass_kg, strokelength=stroke_length_m, tempo=rate_spm)
    return cr, rg


def _one_stroke(F: float, cr: Any, rg: Any, v0: float, ca: float, dt: float) -> list[float]:
    res = rp.energybalance(F, cr, rg, v0, dt, 0, catchacceler=ca)
    return [float(x) for x in res]


def _steady(F: float, cr: Any, rg: Any, v0: float, ca: float, dt: float) -> dict[str, Any]:
    """Run strokes at handle force F until the stroke repeats itself."""
    hist: list[list[float]] = []
    starts: list[tuple[float, float]] = []
    v, c = v0, ca
    for k in range(_MAX_STROKES):
        starts.append((v, c))
        r = _one_stroke(F, cr, rg, v, c, dt)
        hist.append(r)
        v, c = r[1], r[14]
        if not all(math.isfinite(x) for x in r[:9]):
            raise FloatingPointError(f"rowingphysics returned non-finite values at F={F:.1f} N")
        if abs(r[0]) <= _TOL_DV * abs(r[1]):
            return {
                "F": F,
                "vavg": r[2],
                "ratio": r[3],
                "power": r[5],
                "eff": r[6],
                "vmax": r[7],
                "vmin": r[8],
                "converged": True,
                "strokes": k + 1,
                "start": starts[-1],
                "next": (v, c),
            }
    last = hist[-_CYCLE_AVG:]
    n = len(last)
    return {
        "F": F,
        "vavg": sum(r[2] for r in last) / n,
        "ratio": sum(r[3] for r in last) / n,
        "power": sum(r[5] for r in last) / n,
        "eff": sum(r[6] for r in last) / n,
        "vmax": sum(r[7] for r in last) / n,
        "vmin": sum(r[8] for r in last) / n,
        "vmax_abs": max(r[7] for r in last),
        "vmin_abs": min(r[8] for r in last),
        "converged": False,
        "strokes": _MAX_STROKES,
        "start": starts[-1],
        "next": (v, c),
    }


def _solve_power(target: float, cr: Any, rg: Any, dt: float) -> tuple[dict[str, Any], int]:
    """Handle force whose steady-state power per rower is ``target`` (safeguarded secant)."""
    v, c = 5.0, 5.0
    evals: list[dict[str, Any]] = []

    def ev(F: float) -> dict[str, Any]:
        nonlocal v, c
        s = _steady(F, cr, rg, v, c, dt)
        v, c = s["next"]  # warm start the next evaluation
        evals.append(s)
        return s

    a = ev(max(target, 20.0))
    b = ev(a["F"] * target / a["power"])
    lo = hi = None  # bracket: power(lo) < target < power(hi)
    for s in (a, b):
        if s["power"] < target:
            lo = s if lo is None or s["F"] > lo["F"] else lo
        else:
            hi = s if hi is None or s["F"] < hi["F"] else hi
    for _ in range(30):
        best = min(evals, key=lambda s: abs(s["power"] - target))
        if abs(best["power"] - target) <= _TOL_POWER_W:
            break
        if lo is not None and hi is not None and hi["F"] - lo["F"] < 1e-6:
            break  # a jump in power(F) straddles the target
        if b["power"] != a["power"]:
            F = b["F"] + (target - b["power"]) * (b["F"] - a["F"]) / (b["power"] - a["power"])
        else:
            F = b["F"] * target / b["power"]
        if lo is not None and hi is not None and not (lo["F"] < F < hi["F"]):
            F = 0.5 * (lo["F"] + hi["F"])
        F = min(max(F, 0.3 * b["F"]), 3.0 * b["F"])
        a, b = b, ev(F)
        if b["power"] < target:
            lo = b if lo is None or b["F"] > lo["F"] else lo
        else:
            hi = b if hi is None or b["F"] < hi["F"] else hi
    best = min(evals, key=lambda s: abs(s["power"] - target))
    return best, len(evals)


def _trace(F: float, cr: Any, rg: Any, start: tuple[float, float], dt: float):
    """Hull-speed trace of one stroke, read back from the peer's own doplot=1 figure."""
    from matplotlib import pyplot

    fig = pyplot.figure()
    try:
        rp.energybalance(F, cr, rg, start[0], dt, 1, catchacceler=start[1])
        lines = {ln.get_label(): ln for ln in pyplot.gcf().axes[0].get_lines()}
        ln = lines["Boat velocity"]
        return [float(x) for x in ln.get_xdata()], [float(x) for x in ln.get_ydata()]
    finally:
        pyplot.close(fig)


def eight_at(
    rate_spm: float,
    power_w_per_rower: float,
    rower_mass_kg: float = 90.0,
    *,
    with_trace: bool = False,
    dt: float = DT_S,
    **rig: float,
) -> dict[str, Any]:
    """Steady-state men's eight in ``rowingphysics`` at a stroke rate and power per rower.

    Parameters
    ----------
    rate_spm : float
        Stroke rate, strokes per minute (the peer quantises it, see ``rate_simulated_spm``).
    power_w_per_rower : float
        Target mechanical power per rower, W (the peer's ``power``: drag + blade slip +
        crew kinetic losses, per rower; an on-water power, not an erg display).
    rower_mass_kg : float
        Mass of each of the 8 rowers.
    with_trace : bool
        Also return the one-stroke hull-speed trace (``t_s``, ``v_boat``).
    dt : float
        Euler step, s (the peer's default 0.03).
    **rig
        Overrides passed to :func:`make_eight` (``hull_kg``, ``cox_kg``, ``oar_length_m``,
        ``inboard_m``, ``blade_area_m2``, ``stroke_length_m``).

    Returns
    -------
    dict
        ``v_mean``, ``v_min``, ``v_max`` (hull speed, m/s), ``power_w_per_rower``
        (realised), ``drive_fraction``, ``wall_s``, ``notes``, plus ``force_handle_n``,
        ``efficiency``, ``rate_simulated_spm``, ``converged``, ``warnings``.
    """
    t0 = time.perf_counter()
    if not (rate_spm > 0 and power_w_per_rower > 0 and rower_mass_kg > 0 and dt > 0):
        raise ValueError("rate_spm, power_w_per_rower, rower_mass_kg and dt must be > 0")
    cr, rg = make_eight(rate_spm, rower_mass_kg, **rig)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        best, n_eval = _solve_power(float(power_w_per_rower), cr, rg, dt)
        trace = _trace(best["F"], cr, rg, best["start"], dt) if with_trace else None
    n_samples = 1 + int(round(60.0 / (rate_spm * dt)))
    rate_sim = 60.0 / ((n_samples - 1) * dt)
    warn_msgs = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
    settings = {
        "hull_kg": HULL_KG,
        "cox_kg": COX_KG,
        "oar_length_m": OAR_LENGTH_M,
        "inboard_m": INBOARD_M,
        "blade_area_m2": BLADE_AREA_M2,
        "stroke_length_m": STROKE_LENGTH_M,
        **rig,
    }
    notes = (
        f"rowingphysics 0.5.2 energybalance, 8 rowers x {rower_mass_kg:g} kg, sweep ('row'); "
        f"boat mass mb = hull {settings['hull_kg']:g} + cox {settings['cox_kg']:g} kg; "
        f"oar {settings['oar_length_m']:g} m, inboard {settings['inboard_m']:g} m, "
        f"blade {settings['blade_area_m2']:g} m^2 x {BLADE_LENGTH_M:g} m, catch "
        f"{math.degrees(CATCH_ANGLE_RAD):.1f} deg, handle travel "
        f"{settings['stroke_length_m']:g} m; default trapezium force profile, sinusoidal "
        f"recovery, ITTC drag dragform 1.0, crew air drag on, no wind; dt {dt:g} s; "
        f"rate asked {rate_spm:g} spm, simulated {rate_sim:.2f} spm ({n_samples - 1} steps); "
        f"handle force {best['F']:.1f} N/rower from {n_eval} steady-state solves; "
        + (
            "steady state reached"
            if best["converged"]
            else "stroke map did not settle (alternating drive length): last "
            f"{_CYCLE_AVG} strokes averaged"
        )
        + (f"; warnings: {'; '.join(warn_msgs)}" if warn_msgs else "; no warnings")
    )
    out: dict[str, Any] = {
        "v_mean": best["vavg"],
        "v_min": best["vmin"],
        "v_max": best["vmax"],
        "power_w_per_rower": best["power"],
        "drive_fraction": best["ratio"],
        "force_handle_n": best["F"],
        "efficiency": best["eff"],
        "rate_simulated_spm": rate_sim,
        "converged": best["converged"],
        "warnings": warn_msgs,
        "notes": notes,
    }
    if trace is not None:
        out["t_s"], out["v_boat"] = trace
    out["wall_s"] = time.perf_counter() - t0
    return out


def _split(v: float) -> str:
    s = 500.0 / v
    return f"{int(s // 60)}:{s % 60:04.1f}"


if __name__ == "__main__":
    for spm in (36.0, 39.0):
        r = eight_at(spm, 400.0)
        t2k = 2000.0 / r["v_mean"]
        print(
            f"{spm:4.0f} spm, 400 W/rower: v_mean {r['v_mean']:.3f} m/s "
            f"(2 km {int(t2k // 60)}:{t2k % 60:05.2f}, {_split(r['v_mean'])}/500 m), "
            f"v_min {r['v_min']:.3f}, v_max {r['v_max']:.3f}, "
            f"range {r['v_max'] - r['v_min']:.3f} m/s, P {r['power_w_per_rower']:.2f} W, "
            f"drive fraction {r['drive_fraction']:.3f}, F {r['force_handle_n']:.1f} N, "
            f"converged {r['converged']}, {r['wall_s']:.2f} s"
        )
        print("     notes:", r["notes"])
