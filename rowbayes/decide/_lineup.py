"""Lineups: which athletes in which seats, by the predicted 2000 m time of every posterior draw.

Each crew-draw's stroke is :func:`rowbayes.sim.crew_stroke`'s: every seat's Params built as
the model builds them (:func:`rowbayes.infer.params_at` on the file's config, each athlete's
own α, β, blend, drive fraction and thrust scale, one shared stroke rate), scaled to the boat
class (:func:`rowbayes.sim.boat_params`). The search, in stages (docs/decisions.md#lineups):

1. **Crews** (which athletes, seat order aside): every feasible crew when there are at most
   ``max_crews`` of them, else a local search (the individually fastest feasible crew, then
   best-improvement swaps of one member for one non-member until none helps). Each crew is
   scored on a thinned subsample of the draws with its pitch at the crew's mean blend: the
   seat order's average when the seat factors are all 1, and exact then.
2. **Seat orders** of the ``keep`` best crews (by screened expected time, and by screened
   P(best)): the order enters the stroke only through the seat-weighted blend
   w̄_c = Σ c_i w_i / N, so each draw's time is solved exactly at three values of w̄_c
   spanning the feasible orders, interpolated (quadratic) for every feasible order, and the
   order with the least expected time is chosen.
3. The chosen lineups are solved exactly on every draw; P(best), expected regret and the
   time's mean and interval are computed from those times, each with its MCSE.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import partial

import jax
import numpy as np
import pandas as pd

from .._errors import InputError
from ..infer import params_at, read_config, spec_from_config
from ..sim import (
    BOATS,
    boat_params,
    crew_kinematics,
    crew_params,
    kinematics_basis,
    seat_factors,
    seat_sides,
    steady_state,
)
from ._metric import (
    RACE_DISTANCE,
    _posterior,
    athlete_values,
    chunked,
    gate_warning,
    reference_rate,
)
from ._probabilities import INTERVAL, mean_mcse

__all__ = ["LineupResult", "lineup_table", "format_lineups", "crew_speed", "SIDES"]

#: Sides an athlete can row in a sweep boat.
SIDES = ("port", "starboard", "both")
_GROUP = 64  # crews per batch built in memory


@dataclass(frozen=True)
class LineupResult:
    """What ``rowbayes lineup`` reports.

    Attributes
    ----------
    table : one row per reported lineup, least expected time first: ``rank, seat_1 …
        seat_N`` (athlete ids, bow first), ``expected_time_s, expected_time_s_mcse,
        time_lo90_s, time_hi90_s, p_best, p_best_mcse, expected_regret_s,
        expected_regret_s_mcse, screen_time_s`` (stage 1's expected time of the crew).
    times : 2000 m time [chain, draw, lineup] of every evaluated lineup (table order for the
        first rows).
    lineups : athlete ids in seat order, one tuple per evaluated lineup.
    boat : the boat class; crews : feasible crews; screened : crews scored in stage 1;
    search : ``"exhaustive"`` or ``"swap search"``; screen_draws : draws of stage 1.
    notes : lines for the output, in words.
    """

    table: pd.DataFrame
    times: np.ndarray
    lineups: tuple[tuple[str, ...], ...]
    boat: str
    crews: int
    screened: int
    search: str
    screen_draws: int
    notes: tuple[str, ...]


# --- crews and seat orders -------------------------------------------------------------------


def _check_constraints(athletes, boat, sides, fixed, include, exclude, source):
    n = BOATS[boat]["seats"]
    known = set(athletes)
    for what, ids in (("--include", include), ("--exclude", exclude), ("--fix", fixed)):
        bad = [a for a in ids if a not in known]
        if bad:
            raise InputError(f"{what}: athlete {bad[0]} is not in the posterior", path=source)
    both = set(include) & set(exclude)
    if both:
        raise InputError(f"athlete {sorted(both)[0]} is both included and excluded")
    if set(fixed) & set(exclude):
        raise InputError(f"athlete {sorted(set(fixed) & set(exclude))[0]} is fixed and excluded")
    seats = list(fixed.values())
    for a, s in fixed.items():
        if not 1 <= s <= n:
            raise InputError(f"--fix {a}={s}: a {boat} has seats 1 (bow) to {n} (stroke)")
    if len(set(seats)) < len(seats):
        raise InputError("--fix: two athletes fixed to the same seat")
    sweep = BOATS[boat]["sweep"]
    sides = {a: sides.get(a, "both") for a in athletes} if sides else {a: "both" for a in athletes}
    bad = [s for s in sides.values() if s not in SIDES]
    if bad:
        raise InputError(f"side {bad[0]!r} is not one of {', '.join(SIDES)}")
    if sweep:
        rig = seat_sides(boat)
        for a, s in fixed.items():
            if sides[a] not in ("both", rig[s - 1]):
                raise InputError(
                    f"--fix {a}={s}: seat {s} rows {rig[s - 1]}, {a} rows {sides[a]}",
                    fix="fix the athlete to a seat of their side",
                )
    else:
        sides = {a: "both" for a in athletes}
    pool = [a for a in athletes if a not in set(exclude)]
    required = list(dict.fromkeys([*fixed, *include]))
    if len(required) > n:
        raise InputError(f"{len(required)} athletes are required in a {n}-seat boat")
    if len(pool) < n:
        raise InputError(f"{len(pool)} candidate athletes for a {n}-seat boat")
    return sides, pool, required


def _feasible(crew, boat, sides, fixed) -> bool:
    """Whether the crew (athlete ids; a partial crew too) can be seated: fixed seats taken,
    no more athletes of one side than that side's free seats."""
    if not BOATS[boat]["sweep"]:
        return True
    rig = seat_sides(boat)
    free = [rig[s - 1] for s in range(1, len(rig) + 1) if s not in fixed.values()]
    loose = [a for a in crew if a not in fixed]
    port = sum(sides[a] == "port" for a in loose)
    star = sum(sides[a] == "starboard" for a in loose)
    return port <= free.count("port") and star <= free.count("starboard")


def _orders(crew, boat, sides, fixed, factors) -> np.ndarray:
    """Seat orders of ``crew`` that respect sides and fixed seats, one per distinct
    assignment of seat factors to athletes: [order, seat] indices into ``crew``."""
    n = len(crew)
    rig = seat_sides(boat)
    perms = np.array(list(itertools.permutations(range(n))), dtype=np.int8)  # [order, seat]
    ok = np.ones(len(perms), dtype=bool)
    for seat in range(n):
        allowed = [
            j
            for j, a in enumerate(crew)
            if sides[a] in ("both", rig[seat])
            and (a not in fixed or fixed[a] == seat + 1)
            and (seat + 1 not in fixed.values() or fixed.get(a) == seat + 1)
        ]
        ok &= np.isin(perms[:, seat], allowed)
    perms = perms[ok]
    # the factor each athlete gets: orders with equal factors give the same stroke
    got = np.empty(perms.shape)
    np.put_along_axis(got, perms.astype(np.int64), np.broadcast_to(factors, perms.shape), 1)
    _, first = np.unique(np.round(got, 12), axis=0, return_index=True)
    return perms[np.sort(first)]


# --- the simulator over crew-draws -------------------------------------------------------------


def crew_speed(vals: dict, pitch_blend, rate, spec, boat: str):
    """One crew's steady mean speed [m/s] and whether its solve held: ``vals`` holds each
    seat's natural-scale parameter values name -> [seat] (as :func:`rowbayes.infer.params_at`
    takes them), ``pitch_blend`` the seat-weighted blend w̄_c that sets its pitch, ``rate``
    the stroke rate [strokes/min], ``spec`` the fitted model's config and ``boat`` the boat
    class. Differentiable in ``vals``; written for one crew (batch with ``jax.vmap``)."""
    grid = {"n_drive": spec.n_drive, "n_recovery": spec.n_recovery}
    seats = jax.vmap(lambda v: boat_params(params_at(v, rate, spec), boat))(vals)
    crew, _ = crew_params(seats)
    # a basis (two blends in one vectorized pitch solve) costs about one direct solve
    basis = kinematics_basis(crew, **grid)
    st = steady_state(crew, kinematics=crew_kinematics(basis, crew, pitch_blend), **grid)
    return st.v_mean, st.valid


@partial(jax.jit, static_argnums=(2, 3))
def _speed_chunk(chunk: dict, rate, spec, boat: str):
    """Mean speeds [m/s] and validity of crew-draws: ``chunk`` holds per-seat values
    name -> [batch, seat] and the seat-weighted blend ``pitch_blend`` [batch] that sets each
    crew-draw's pitch."""
    vals = {k: x for k, x in chunk.items() if k != "pitch_blend"}
    return jax.vmap(lambda v, b: crew_speed(v, b, rate, spec, boat))(vals, chunk["pitch_blend"])


class _Evaluator:
    """Crew-draw 2000 m times, in batches of crews (member indices in seat order)."""

    def __init__(self, values, rate, spec, boat):
        self.values, self.rate, self.spec, self.boat = values, rate, spec, boat

    def batch(self, crews: np.ndarray, sel: np.ndarray) -> dict:
        out = {}
        for k, x in self.values.items():
            y = x[:, sel, :][..., crews]  # [chain, draw, crew, seat]
            out[k] = np.moveaxis(y, 2, 0).reshape(-1, crews.shape[1])
        return out

    def times(self, crews: np.ndarray, sel: np.ndarray, blends=None) -> np.ndarray:
        """[crew, chain, draw] times [s] of ``crews`` on the draws ``sel``; ``blends``
        [crew, chain, draw]: the pitch's seat-weighted blends (None: each crew's mean blend,
        the seat orders' average when the seat factors are 1)."""
        chains = next(iter(self.values.values())).shape[0]
        out = []
        for g in range(0, len(crews), _GROUP):
            part = crews[g : g + _GROUP]
            b = self.batch(part, sel)
            if blends is None:
                b["pitch_blend"] = b["recovery_blend"].mean(axis=1)
            else:
                b["pitch_blend"] = blends[g : g + _GROUP].reshape(-1)
            v, valid = chunked(lambda c: _speed_chunk(c, self.rate, self.spec, self.boat), b)
            if not valid.all():
                raise InputError(
                    f"{int((~valid).sum())} crew-draws have no valid steady stroke at "
                    f"{self.rate:g} spm",
                    fix="choose another --rate",
                )
            out.append((RACE_DISTANCE / v).reshape(len(part), chains, len(sel)))
        return np.concatenate(out)


# --- the search ------------------------------------------------------------------------------


def _thin(draws: int, target: int) -> np.ndarray:
    if target >= draws:
        return np.arange(draws)
    return np.unique(np.linspace(0, draws - 1, target).round().astype(int))


def _p_best(t: np.ndarray) -> np.ndarray:
    """P(best) of each lineup from times [lineup, chain, draw], without MCSEs."""
    best = np.argmin(t, axis=0)
    return np.bincount(best.ravel(), minlength=len(t)) / best.size


def _search(pool, required, n, score, feasible):
    """Best-improvement swap search over crews from ``pool`` (``required`` always in):
    from the individually best feasible crew, swap one member for one non-member while the
    best swap lowers ``score``. Returns the crews scored (tuple -> score) and the best."""
    scores: dict[tuple, float] = {}

    def s(crew):
        key = tuple(sorted(crew))
        if key not in scores:
            scores[key] = score([key])[0]
        return scores[key]

    solo = score([(a,) * n for a in pool])  # each athlete as a whole crew
    ranked = [a for _, a in sorted(zip(solo, pool, strict=True))]
    crew = list(required)
    for a in ranked:
        if len(crew) < n and a not in crew and feasible([*crew, a]):
            crew.append(a)
    if len(crew) < n or not feasible(crew):
        raise InputError("no feasible crew found from the individually best athletes")
    while True:
        current = s(crew)
        moves = [
            [*(m for m in crew if m != out), inn]
            for out in crew
            if out not in required
            for inn in pool
            if inn not in crew
        ]
        moves = [m for m in moves if feasible(m)]
        new = [m for m in moves if tuple(sorted(m)) not in scores]
        if new:
            for m, v in zip(new, score(new), strict=True):
                scores[tuple(sorted(m))] = v
        best = min(moves, key=s, default=None)
        if best is None or s(best) >= current:
            return scores, tuple(sorted(crew))
        crew = best


def lineup_table(
    tree,
    boat: str = "8+",
    *,
    athletes=None,
    sides: dict | None = None,
    fixed: dict | None = None,
    include=(),
    exclude=(),
    top: int = 10,
    rate_spm: float | None = None,
    screen_draws: int = 1000,
    keep: int = 12,
    max_crews: int = 5000,
    factors=None,
    source: str | None = None,
) -> LineupResult:
    """Rank the lineups of a posterior's athletes in a boat by predicted 2000 m time.

    Parameters
    ----------
    tree : posterior DataTree from ``rowbayes fit``.
    boat : boat class, one of :data:`rowbayes.sim.BOATS` (the fitted hull, an eight, scaled
        to it by :func:`rowbayes.sim.boat_params`).
    athletes : candidate athlete ids (default all the posterior's).
    sides : athlete -> ``"port"``, ``"starboard"`` or ``"both"`` (sweep boats; default both).
    fixed : athlete -> seat (1 = bow … N = stroke).
    include, exclude : athletes who must / must not be in the boat.
    top : lineups in the table (the most probable best is added if it is not among them).
    rate_spm : the crew's stroke rate [strokes/min]; default the model preset's.
    screen_draws : draws (thinned evenly in each chain) of stage 1's crew scores.
    keep : crews kept by each of stage 1's two orders (expected time, P(best)) for stages 2–3.
    max_crews : exhaustive over crews up to this many feasible crews, else the swap search.
    factors : seat factors [seat] with mean 1 (default :func:`rowbayes.sim.seat_factors`).
    source : file name for error messages.
    """
    import dataclasses

    if boat not in BOATS:
        raise InputError(f"unknown boat {boat!r}", fix=f"choose one of {', '.join(BOATS)}")
    post = _posterior(tree, source)
    ids = tuple(str(a) for a in post["athlete"].values)
    spec = dataclasses.replace(spec_from_config(read_config(tree), source or ""), source="")
    rate = reference_rate(spec, rate_spm)
    cand = list(ids) if athletes is None else list(dict.fromkeys(str(a) for a in athletes))
    missing = [a for a in cand if a not in ids]
    if missing:
        raise InputError(f"--athletes: {missing[0]} is not in the posterior", path=source)
    fixed = dict(fixed or {})
    n = BOATS[boat]["seats"]
    c = seat_factors(boat) if factors is None else np.asarray(factors, dtype=float)
    if c.shape != (n,) or abs(c.mean() - 1.0) > 1e-12 or (c < 0).any():
        raise InputError(f"seat factors must be {n} non-negative numbers with mean 1")
    sides, pool, required = _check_constraints(cand, boat, sides, fixed, include, exclude, source)
    index = {a: i for i, a in enumerate(ids)}
    values = athlete_values(post, spec, source)
    chains, draws = post.sizes["chain"], post.sizes["draw"]
    ev = _Evaluator(values, rate, spec, boat)
    sel = _thin(draws, max(1, -(-screen_draws // chains)))

    def feasible(crew):  # also for a partial crew: no side over-full
        return _feasible(crew, boat, sides, fixed)

    def score(crews):
        arr = np.array([[index[a] for a in crew] for crew in crews])
        return ev.times(arr, sel).mean(axis=(1, 2))

    free = [a for a in pool if a not in required]
    total = math.comb(len(free), n - len(required))
    if total <= max_crews:
        crews = [
            tuple(sorted([*required, *rest]))
            for rest in itertools.combinations(free, n - len(required))
        ]
        crews = [cr for cr in crews if feasible(cr)]
        if not crews:
            raise InputError("no crew satisfies the sides and seats given")
        t_screen = ev.times(np.array([[index[a] for a in cr] for cr in crews]), sel)
        screened = dict(zip(crews, t_screen.mean(axis=(1, 2)), strict=True))
        p_screen = dict(zip(crews, _p_best(t_screen), strict=True))
        search, n_crews = "exhaustive", len(crews)
    else:
        screened, _ = _search(pool, required, n, score, feasible)
        crews = list(screened)
        t_screen = ev.times(np.array([[index[a] for a in cr] for cr in crews]), sel)
        p_screen = dict(zip(crews, _p_best(t_screen), strict=True))
        search, n_crews = "swap search", total
    by_time = sorted(screened, key=screened.get)[:keep]
    by_p = sorted(p_screen, key=lambda k: -p_screen[k])[:keep]
    kept = list(dict.fromkeys([*by_time, *(k for k in by_p if p_screen[k] > 0)]))
    outside = 1.0 - sum(p_screen[k] for k in kept)

    # stage 2: seat orders through the seat-weighted blend
    all_draws = np.arange(draws)
    blend = values["recovery_blend"]  # [chain, draw, athlete]
    lineups, orders_n = [], []
    for crew in kept:
        orders = _orders(list(crew), boat, sides, fixed, c)
        members = np.array([index[a] for a in crew])
        w = blend[..., members]  # [chain, draw, member]
        got = np.zeros((len(orders), n))
        np.put_along_axis(got, orders.astype(np.int64), np.broadcast_to(c, orders.shape), 1)
        wc = np.einsum("om,cdm->ocd", got, w) / n  # [order, chain, draw]
        if len(orders) == 1 or np.ptp(wc, axis=0).max() < 1e-12:
            choice = 0
        else:
            lo, hi = wc.min(axis=0), wc.max(axis=0)
            t0, t1, t2 = (
                ev.times(members[None], all_draws, w[None])[0] for w in (lo, 0.5 * (lo + hi), hi)
            )
            x = (wc - lo) / np.where(hi > lo, hi - lo, 1.0) * 2.0 - 1.0  # in [-1, 1]
            quad = t1 + 0.5 * (t2 - t0) * x + 0.5 * (t2 - 2 * t1 + t0) * x**2
            choice = int(np.argmin(quad.mean(axis=(1, 2))))
        lineups.append(tuple(crew[j] for j in orders[choice]))
        orders_n.append(len(orders))

    # stage 3: exact times of the chosen lineups on every draw
    seat_w = np.stack([values["recovery_blend"][..., [index[a] for a in lu]] for lu in lineups])
    wc = (seat_w * c).sum(axis=-1) / n  # [lineup, chain, draw]
    t = ev.times(np.array([[index[a] for a in lu] for lu in lineups]), all_draws, wc)
    times = np.moveaxis(t, 0, -1)  # [chain, draw, lineup]
    table = _summary(times, lineups, [screened[tuple(sorted(lu))] for lu in lineups], n, top)
    order = table.attrs.pop("order")
    notes = [
        f"{search} over {n_crews} feasible crews, {len(screened)} scored on "
        f"{chains * len(sel)} draws with seat order averaged; seat orders of the "
        f"{len(kept)} best ({min(orders_n)}-{max(orders_n)} distinct orders each) chosen by "
        f"expected time, then solved exactly on {chains * draws} draws",
        f"P(best) and regret are among the {len(kept)} evaluated lineups; the crews left out "
        f"held P(best) = {max(outside, 0.0):.3f} in stage 1",
    ]
    gate = gate_warning(tree, "lineup probabilities")
    if gate:
        notes.insert(0, gate)
    return LineupResult(
        table=table,
        times=times[..., order],
        lineups=tuple(lineups[i] for i in order),
        boat=boat,
        crews=n_crews,
        screened=len(screened),
        search=search,
        screen_draws=chains * len(sel),
        notes=tuple(notes),
    )


def _summary(times, lineups, screen, n, top) -> pd.DataFrame:
    """The table from times [chain, draw, lineup]."""
    mean, mean_se = mean_mcse(times)
    best = times.argmin(axis=-1)
    onehot = best[..., None] == np.arange(times.shape[-1])
    p, p_se = mean_mcse(onehot)
    regret, regret_se = mean_mcse(times - times.min(axis=-1, keepdims=True))
    tail = (1.0 - INTERVAL) / 2
    q = np.quantile(times.reshape(-1, times.shape[-1]), [tail, 1.0 - tail], axis=0)
    order = list(np.lexsort((np.arange(len(mean)), mean)))
    shown = order[:top]
    most = int(np.argmax(p))
    if most not in shown:
        shown.append(most)
    rest = [i for i in order if i not in shown]
    order = shown + rest
    cols = {"rank": np.arange(1, len(shown) + 1)}
    for s in range(n):
        cols[f"seat_{s + 1}"] = [lineups[i][s] for i in shown]
    for name, x in (
        ("expected_time_s", mean),
        ("expected_time_s_mcse", mean_se),
        ("time_lo90_s", q[0]),
        ("time_hi90_s", q[1]),
        ("p_best", p),
        ("p_best_mcse", p_se),
        ("expected_regret_s", regret),
        ("expected_regret_s_mcse", regret_se),
        ("screen_time_s", np.asarray(screen)),
    ):
        cols[name] = np.asarray(x)[shown]
    df = pd.DataFrame(cols)
    df.attrs["order"] = order
    return df


def format_lineups(result: LineupResult, rows: int = 10) -> str:
    """Terminal text: the top lineups, the most probable best and the best on average, and
    the notes."""
    t = result.table
    seats = [c for c in t.columns if c.startswith("seat_")]
    lines = [f"{result.boat} lineups by expected 2000 m time (seat_1 = bow):"]
    cols = [*seats, "expected_time_s", "time_lo90_s", "time_hi90_s", "p_best"]
    cols.append("expected_regret_s")
    lines.append(t[cols].head(rows).to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    i_best = int(t.p_best.to_numpy().argmax())
    if i_best != 0:
        lines.append(
            f"the most probable best lineup (rank {t['rank'].iloc[i_best]}, P(best) "
            f"{t.p_best.iloc[i_best]:.2f}) is not the best on average: rank 1 is "
            f"{t.expected_time_s.iloc[i_best] - t.expected_time_s.iloc[0]:.2f} s faster in "
            f"expectation (expected regret {t.expected_regret_s.iloc[0]:.2f} s vs "
            f"{t.expected_regret_s.iloc[i_best]:.2f} s)"
        )
    lines.extend(result.notes)
    return "\n".join(lines)
