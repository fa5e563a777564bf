"""Seat racing (`rowbayes seatrace`): the additive model on simulated matrices with known athlete
effects and piece conditions, the classic methods beside it, the input's validation and the
command's outputs.

The matrices come from the generator below, written here and independent of the model code:
boat speed = v0 × exp(condition_p + shell_b + mean of the crew's athlete effects + noise)."""

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rowbayes.cli import main
from rowbayes.decide import mean_mcse, seatrace_table
from rowbayes.io import read_pieces
from rowbayes.study import binomial_range

DATA = Path(__file__).resolve().parents[1] / "data"
FAST = {"chains": 2, "draws": 200, "warmup": 200}
#: One chain per replicate: the replicates of one design reuse one compiled sampler.
ONE = {"chains": 1, "draws": 250, "warmup": 150}


def simulate(
    rng, crews, a, *, condition_sd=0.02, shell_sd=0.005, noise=0.003, distance=1500.0, v0=5.0
):
    """A piece-times table for ``crews`` (one list of boats per piece, each a list of athlete
    indices, bow first) and athlete effects ``a`` [log-speed]; returns the table and the
    true effects in seconds per 2000 m (centred, at the table's mean speed)."""
    shells = rng.normal(0.0, shell_sd, max(len(p) for p in crews))
    rows = []
    for p, boats in enumerate(crews):
        c = rng.normal(0.0, condition_sd)
        for b, crew in enumerate(boats):
            log_v = np.log(v0) + c + shells[b] + np.mean(a[crew]) + rng.normal(0.0, noise)
            row = {"piece": f"p{p + 1}", "boat": f"B{b + 1}", "distance_m": distance}
            row["time_s"] = distance / np.exp(log_v)
            row.update({f"seat_{k + 1}": f"A{i:02d}" for k, i in enumerate(crew)})
            rows.append(row)
    table = pd.DataFrame(rows)
    speed = (table.distance_m / table.time_s).mean()
    size = len(crews[0][0])
    centred = a - a.mean()
    truth = pd.Series(
        2000.0 / speed * np.expm1(-centred / size), [f"A{i:02d}" for i in range(len(a))]
    )
    return table, truth


def round_robin(n: int, rng) -> list[list[list[int]]]:
    """The circle method's 1-factorisation of n athletes into pairs: n − 1 pieces of n / 2
    pairs, each athlete rows once with every other; the pairs go to the boats (shells) in a
    random order, so no athlete always rows one shell."""
    rest = list(range(1, n))
    pieces = []
    for _ in range(n - 1):
        ring = [0, *rest]
        pairs = [[ring[i], ring[n - 1 - i]] for i in range(n // 2)]
        pieces.append([pairs[i] for i in rng.permutation(n // 2)])
        rest = rest[-1:] + rest[:-1]
    return pieces


def swap_design(rng, n: int, size: int, pairs: int) -> list[list[list[int]]]:
    """Pairs of pieces with two boats: fresh random crews, then one athlete swapped each way."""
    pieces = []
    for _ in range(pairs):
        order = rng.permutation(n)[: 2 * size]
        boats = [list(order[:size]), list(order[size:])]
        pieces.append([list(b) for b in boats])
        i, j = rng.integers(0, size, 2)
        boats[0][i], boats[1][j] = boats[1][j], boats[0][i]
        pieces.append(boats)
    return pieces


def write(tmp_path, table, name="pieces.csv") -> Path:
    path = tmp_path / name
    table.to_csv(path, index=False)
    return path


def test_intervals_cover_the_truth_at_the_nominal_rate(tmp_path):
    rng = np.random.default_rng(1)
    design = round_robin(8, rng) + round_robin(8, rng)  # 14 pieces of four pairs
    covered = total = 0
    for rep in range(8):
        a = rng.normal(0.0, 0.03, 8)
        table, truth = simulate(rng, design, a, noise=0.004)
        r = seatrace_table(read_pieces(write(tmp_path, table)), seed=rep, **ONE)
        e = r.effects.set_index("athlete_id")
        t = truth.loc[e.index]
        covered += int(((e.effect_q05_s <= t) & (t <= e.effect_q95_s)).sum())
        total += len(t)
    lo, hi = binomial_range(total, 0.9, 0.99)
    assert lo <= covered <= hi, (covered, total, lo, hi)


def test_a_common_slowdown_is_absorbed_by_the_piece_condition(tmp_path):
    rng = np.random.default_rng(2)
    a = np.linspace(-0.12, 0.12, 10)  # 2.2 s per 2000 m apart, noise 0.4 s per boat
    table, _ = simulate(rng, swap_design(rng, 10, 4, 6), a, noise=0.001)
    slow = table.copy()
    hit = slow.piece == "p4"  # the second piece of a swap pair: both boats 5 % slower
    slow.loc[hit, "time_s"] *= 1.05
    before = seatrace_table(read_pieces(write(tmp_path, table, "a.csv")), **FAST)
    after = seatrace_table(read_pieces(write(tmp_path, slow, "b.csv")), **FAST)
    m0, e0 = mean_mcse(before.fit.effect_s)
    m1, e1 = mean_mcse(after.fit.effect_s)
    # the effects move by no more than Monte Carlo error, so the ranking does not change
    assert np.all(np.abs(m1 - m0) < 4 * np.hypot(e0, e1) + 0.02)
    assert list(np.argsort(m0)) == list(np.argsort(m1))
    r0, r1 = before.rankings["all"], after.rankings["all"]
    gap = np.abs(r1.expected_rank - r0.expected_rank)
    assert np.all(gap < 4 * np.hypot(r0.expected_rank_mcse, r1.expected_rank_mcse) + 0.05)
    # read naively across pieces (a boat's own time change), the swap is blamed for the 5 %
    s0 = before.swaps.set_index("piece_after").loc["p4"]
    s1 = after.swaps.set_index("piece_after").loc["p4"]
    t2k = 2000.0 / 5.0
    assert s1.boat_a_change_s - s0.boat_a_change_s > 0.04 * t2k
    # the within-piece margin cancels what both boats share: only its 5 % scale remains
    assert abs(s1.margin_after_s - 1.05 * s0.margin_after_s) < 1e-9
    assert abs(s1.swing_s - s0.swing_s) <= 0.0501 * abs(s0.margin_after_s)


def test_small_noise_additive_ranking_is_the_matrix_ranking(tmp_path):
    rng = np.random.default_rng(3)
    a = rng.permutation(np.linspace(-0.02, 0.02, 8))
    # the matrix method knows no shells: equal shells, as it assumes
    design = round_robin(8, rng) + round_robin(8, rng)
    table, truth = simulate(rng, design, a, shell_sd=0.0, noise=0.0005)
    r = seatrace_table(read_pieces(write(tmp_path, table)), **FAST)
    posterior = r.effects.sort_values("effect_mean_s").athlete_id.tolist()
    matrix = r.classic.sort_values("matrix_s").athlete_id.tolist()
    assert posterior == matrix == truth.sort_values().index.tolist()
    assert r.ranks.athlete_id.tolist() == posterior
    assert not r.pairwise.matrix_unsure.any()


def test_small_noise_one_swap_margins_are_recovered(tmp_path):
    rng = np.random.default_rng(4)
    a = rng.normal(0.0, 0.04, 10)
    noise = 0.0005
    table, _ = simulate(rng, swap_design(rng, 10, 4, 10), a, noise=noise)
    r = seatrace_table(read_pieces(write(tmp_path, table)), **FAST)
    assert len(r.swaps) == 10
    m = r.effects.set_index("athlete_id").effect_mean_s
    model = m.loc[r.swaps.other_id].to_numpy() - m.loc[r.swaps.athlete_id].to_numpy()
    # a swing's noise sd is σ T (four boat times, halved); conditions scale a margin by ≈ 2 %
    tol = 4 * noise * r.fit.time_2k + 0.1 * np.abs(r.swaps.diff_s.to_numpy())
    assert np.all(np.abs(model - r.swaps.diff_s.to_numpy()) < tol)


def _base_table() -> pd.DataFrame:
    rows = []
    for p in (1, 2):
        for b, crew in enumerate((["A", "B"], ["C", "D"])):
            rows.append(
                {
                    "piece": p,
                    "boat": f"B{b}",
                    "time_s": 400.0 + b,
                    "distance_m": 2000,
                    "seat_1": crew[0] if p == 1 else crew[1],
                    "seat_2": crew[1] if p == 1 else crew[0],
                }
            )
    return pd.DataFrame(rows)


def _edit(row, col, value):
    def edit(t):
        t.loc[row, col] = value
        return t

    return edit


@pytest.mark.parametrize(
    "edit, expect",
    [
        (lambda t: t.drop(columns="distance_m"), "column 'distance_m'"),
        (_edit(1, "time_s", "fast"), "data row 2"),
        (_edit(2, "time_s", -3.0), "column 'time_s'"),
        (_edit(3, "distance_m", 0), "not positive"),
        (_edit(0, "seat_1", ""), "seat left empty"),
        (_edit(1, "seat_1", "A"), "two boats of piece 1"),
        (_edit(1, "distance_m", 1500), "1500 m here"),
        (_edit(1, "seat_2", ""), "boats of 1 and 2 seats"),
        (lambda t: t.drop(index=3), "only one boat"),
        (lambda t: t.assign(boat="B0"), "listed twice"),
        (_edit(0, "seat_1", "Z"), "athlete Z is not in"),
    ],
)
def test_bad_pieces_are_one_line_exit_2_and_no_output(tmp_path, capsys, edit, expect):
    table = edit(_base_table().astype(object))
    path = write(tmp_path, table)
    sides = tmp_path / "sides.csv"
    pd.DataFrame({"athlete_id": list("ABCD"), "side": "both"}).to_csv(sides, index=False)
    out = tmp_path / "out"
    assert main(["seatrace", str(path), "--sides", str(sides), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("rowbayes: error:")
    assert str(path) in err and expect in err
    assert not out.exists()


def test_other_columns_are_ignored_with_one_note(tmp_path, capsys):
    path = write(tmp_path, _base_table().assign(weather="windy", coach="X"))
    pieces = read_pieces(path)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ignoring column(s) weather, coach" in err[0]
    assert pieces.athletes == ("A", "B", "C", "D") and pieces.pieces == ("1", "2")


def test_the_command_runs_on_the_shipped_example_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "race"
    args = ["seatrace", str(DATA / "seatrace_example.csv")]
    args += ["--sides", str(DATA / "seatrace_example_sides.csv"), "--out", str(out)]
    args += ["--chains", "2", "--draws", "200", "--warmup", "200", "--top", "2"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "-- port (8 athletes)" in printed and "two-swaps matrix" in printed
    # seats are contested within a side: 2 x 28 pairs, and none of another side named
    (line,) = [s for s in printed.splitlines() if s.startswith("two-swaps matrix")]
    assert " of 56 within-side pairs " in line
    for a, b in re.findall(r"([PS]\d\d) over ([PS]\d\d)", line):
        assert a[0] == b[0], line
    ranks = pd.read_csv(out / "ranks.csv")
    assert sorted(ranks.side.unique()) == ["port", "starboard"] and len(ranks) == 16
    assert {"p_top2", "p_rank_8", "sucra", "expected_rank_mcse"} <= set(ranks.columns)
    for side, g in ranks.groupby("side"):
        assert np.allclose(g[[f"p_rank_{k}" for k in range(1, 9)]].sum(axis=0), 1.0)
    assert len(pd.read_csv(out / "effects.csv")) == 16
    assert len(pd.read_csv(out / "pairwise.csv")) == 16 * 15
    assert len(pd.read_csv(out / "oneswap.csv")) == 12
    assert (out / "ranks_port.rank_heatmap.png").stat().st_size > 0
    stamp = (out / "ranks.csv").stat().st_mtime_ns
    assert main(args) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "ranks.csv").stat().st_mtime_ns == stamp
