"""Lineups (issue 19): the seat-aware crew simulation and ``rowbayes lineup``.

No MCMC: posteriors are small synthetic DataTrees built the way ``rowbayes fit`` builds them.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from rowbayes.cli import main
from rowbayes.decide import format_lineups, lineup_table
from rowbayes.infer import load_model_spec, save_datatree
from rowbayes.infer._posterior import to_datatree_from_samples
from rowbayes.sim import (
    boat_params,
    crew_stroke,
    preset,
    replace,
    seat_factors,
    seat_sides,
    steady_state,
)

MODEL = "models/seed_hull_imu.toml"
GRID = {"n_drive": 16, "n_recovery": 16}


def _tree(n=6, chains=2, draws=40, *, seed=0, centres=None, spread=None):
    """A posterior tree for the seed hull-IMU config: per-athlete draws [chain, draw,
    athlete] about per-athlete centres (name -> [athlete]) with sds ``spread`` (name -> sd
    on the natural scale; α, β: on the log scale)."""
    spec = load_model_spec(MODEL)
    rng = np.random.default_rng(seed)
    shape = (chains, draws, n)
    c = {
        "alpha": np.full(n, 2.2),
        "beta": np.full(n, 0.15),
        "recovery_blend": np.linspace(0.2, 0.8, n),
        "thrust_scale": 1.0 + 0.02 * rng.standard_normal(n),
        "drive_fraction": 0.46 + 0.01 * rng.standard_normal(n),
        **(centres or {}),
    }
    sd = {
        "alpha": 0.4,
        "beta": 0.3,
        "recovery_blend": 0.05,
        "thrust_scale": 0.01,
        "drive_fraction": 0.005,
        **(spread or {}),
    }
    z = {k: rng.standard_normal(shape) for k in c}
    samples = {
        k: (np.exp(np.log(c[k]) + sd[k] * z[k]) if k in ("alpha", "beta") else c[k] + sd[k] * z[k])
        for k in c
    }
    ids = [f"A{i:02d}" for i in range(n)]
    return to_datatree_from_samples(
        samples,
        athlete_ids=ids,
        feature_names=list(spec.features),
        obs=np.ones((n, len(spec.features))),
        stroke_athlete=np.arange(n),
        method="nuts",
        config=spec.as_dict(),
        model_name=spec.name,
        dims={k: ["athlete"] for k in samples},
    )


def _seats(ps):
    """Stack one Params per seat into per-seat Params [seat]."""
    return jax.tree.map(lambda *x: jnp.stack(x), *ps)


# --- the crew simulation -------------------------------------------------------------------


@pytest.mark.parametrize("boat", ["8+", "4-", "1x"])
def test_a_crew_of_identical_athletes_is_the_single_athlete_model(boat):
    p = boat_params(preset("seed", recovery_shape="blend", recovery_blend=0.3), boat)
    n = len(seat_sides(boat))
    one = steady_state(p, **GRID)
    crew = crew_stroke(_seats([p] * n), seat_factors(boat), **GRID)
    for name in ("v", "theta", "omega", "s_ddot", "F_thrust", "E_in", "E_drag", "W_dist"):
        a, b = np.asarray(getattr(crew, name)), np.asarray(getattr(one, name))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max(), err_msg=name)


def test_swapping_two_identical_athletes_changes_nothing():
    base = preset("seed", recovery_shape="blend")
    blends = [0.1, 0.9, 0.4, 0.9, 0.6, 0.2, 0.5, 0.3]  # seats 2 and 4 hold the same athlete
    ps = [replace(base, recovery_blend=w, alpha=1.0 + w, F_peak=3000 + 100 * w) for w in blends]
    c = seat_factors("8+")
    a = crew_stroke(_seats(ps), c, **GRID)
    ps[1], ps[3] = ps[3], ps[1]
    b = crew_stroke(_seats(ps), c, **GRID)
    assert float(a.v_mean) == pytest.approx(float(b.v_mean), rel=1e-14)
    np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=1e-16)


def test_a_crews_pitch_is_the_seat_weighted_blend_and_the_arm_sets_a_disturbers_cost():
    """The pitch is linear in the slide and the slide affine in the blend, so a crew pitches
    as one athlete at w̄_c = Σ c_i w_i / N. A disturbing athlete (one whose own slide, rowed
    by a whole crew, pitches the boat more: more drag augmentation αθ² + βθ̇²) costs more in a
    seat with a longer arm (larger c_i), and a calm one helps more there."""
    base = preset("seed", recovery_shape="blend")
    c = seat_factors("8+")
    assert c[0] > c[3]  # bow seat further from the pitch axis than seat 4

    def augmentation(w):  # mean drag augmentation of the single-athlete stroke at blend w
        st = steady_state(replace(base, recovery_blend=w), **GRID)
        return float(np.mean(base.alpha * st.theta**2 + base.beta * st.omega**2))

    slope = augmentation(0.55) - augmentation(0.45)
    assert slope != 0
    disturber = 0.5 + 0.4 * np.sign(slope)
    calm = 0.5 - 0.4 * np.sign(slope)
    assert augmentation(disturber) > augmentation(0.5) > augmentation(calm)
    for w_x, worse in ((disturber, True), (calm, False)):
        out = {}
        for seat in (0, 3):
            ws = [0.5] * 8
            ws[seat] = w_x
            crew = crew_stroke(_seats([replace(base, recovery_blend=w) for w in ws]), c, **GRID)
            wc = float(np.mean(c * np.array(ws)))
            single = steady_state(replace(base, recovery_blend=wc), **GRID)
            np.testing.assert_allclose(crew.theta, single.theta, rtol=1e-12, atol=1e-15)
            out[seat] = (float(crew.W_dist[-1]), float(crew.v_mean))
        # the longer arm: more disturbance work and a slower boat for the disturber
        assert (out[0][0] > out[3][0]) == worse
        assert (out[0][1] < out[3][1]) == worse


def test_energy_closes_for_a_crew_as_for_one_boat():
    base = preset("seed", recovery_shape="blend")
    ws = [0.0, 1.0, 0.3, 0.7, 0.2, 0.9, 0.5, 0.4]
    ps = [replace(base, recovery_blend=w, F_peak=2800 + 60 * i) for i, w in enumerate(ws)]
    closure = {}
    for n in (32,):
        grid = {"n_drive": n, "n_recovery": n}
        for name, st in (
            ("crew", crew_stroke(_seats(ps), seat_factors("8+"), **grid)),
            ("one", steady_state(base, **grid)),
        ):
            # periodic stroke: E_k returns to its start, so thrust + slide work = drag work
            e = float(st.E_in[-1] + st.E_internal[-1] - st.E_drag[-1]) / float(st.E_in[-1])
            closure[name, n] = abs(e)
    assert closure["crew", 32] < 1e-6 and closure["one", 32] < 1e-6
    # the crew's residual is the integrator's, of the single boat's size
    assert closure["crew", 32] < 10 * max(closure["one", 32], 1e-12)


def test_boat_classes_scale_the_eight():
    p = preset("8+")
    assert boat_params(p, "8+") is p
    q = boat_params(p, "4-")
    assert q.m_crew == pytest.approx(p.m_crew / 2) and q.F_peak == pytest.approx(p.F_peak / 2)
    assert q.m_total < p.m_total and q.k_drag < p.k_drag
    assert seat_sides("4-") == ("starboard", "port", "starboard", "port")
    np.testing.assert_allclose(seat_factors("8+").mean(), 1.0, rtol=1e-15)
    np.testing.assert_array_equal(seat_factors("1x"), [1.0])


# --- lineups ---------------------------------------------------------------------------------


def test_lineup_table_probabilities_and_constraints():
    tree = _tree()
    r = lineup_table(
        tree,
        "4-",
        sides={"A00": "port", "A01": "port", "A02": "starboard"},
        fixed={"A03": 1},
        exclude=["A05"],
        top=3,
    )
    t = r.table
    assert r.search == "exhaustive"
    assert set(t.columns) >= {
        "seat_1",
        "seat_4",
        "expected_time_s",
        "expected_time_s_mcse",
        "time_lo90_s",
        "time_hi90_s",
        "p_best",
        "p_best_mcse",
        "expected_regret_s",
        "expected_regret_s_mcse",
    }
    assert (t.seat_1 == "A03").all()  # fixed
    seats = t[[f"seat_{i}" for i in range(1, 5)]].to_numpy()
    assert not (seats == "A05").any()
    rig = seat_sides("4-")
    side = {"A00": "port", "A01": "port", "A02": "starboard"}
    for row in seats:
        for s, a in enumerate(row):
            assert side.get(a, rig[s]) == rig[s]
    times = r.times
    best = times.argmin(axis=-1)
    p = np.bincount(best.ravel(), minlength=times.shape[-1]) / best.size
    np.testing.assert_allclose(t.p_best, p[: len(t)])
    regret = (times - times.min(axis=-1, keepdims=True)).mean(axis=(0, 1))
    np.testing.assert_allclose(t.expected_regret_s, regret[: len(t)])
    assert (np.diff(t.expected_time_s.to_numpy()) >= 0).all()
    assert (t.time_lo90_s <= t.expected_time_s).all() and (t.expected_time_s <= t.time_hi90_s).all()
    assert "exhaustive" in format_lineups(r)


def test_lineups_from_a_failed_gate_say_so():
    tree = _tree()
    assert not any(n.startswith("WARNING") for n in lineup_table(tree, "2x", top=2).notes)
    tree.attrs.update(gate_passed=0, gate_problems="alpha: R-hat 1.05 > 1.01")
    r = lineup_table(tree, "2x", top=2)
    assert r.notes[0].startswith(
        "WARNING: the fit's diagnostics gate failed (alpha: R-hat 1.05 > 1.01): these lineup "
        "probabilities"
    )
    assert r.notes[0] in format_lineups(r)


def test_the_swap_search_finds_the_exhaustive_optimum():
    tree = _tree(n=7, seed=3)
    full = lineup_table(tree, "4x", top=1, keep=4)
    search = lineup_table(tree, "4x", top=1, keep=4, max_crews=1)
    assert full.search == "exhaustive" and search.search == "swap search"
    assert search.screened < full.screened  # it scored fewer crews
    assert list(search.table.iloc[0, 1:5]) == list(full.table.iloc[0, 1:5])


def test_the_chosen_seat_order_is_the_exact_best():
    """Stage 2's quadratic-in-w̄_c interpolation picks the order that an exact solve of every
    distinct order ranks first."""
    from rowbayes.decide._lineup import _Evaluator, _orders
    from rowbayes.decide._metric import athlete_values
    from rowbayes.infer import read_config, spec_from_config

    tree = _tree(n=4, seed=5, centres={"recovery_blend": np.array([0.0, 1.0, 0.1, 0.9])})
    r = lineup_table(tree, "4x", top=1)
    spec = spec_from_config(read_config(tree), "")
    post = tree["posterior"].to_dataset()
    values = athlete_values(post, spec)
    ev = _Evaluator(values, float(spec.base_params().stroke_rate_spm), spec, "4x")
    crew = ["A00", "A01", "A02", "A03"]
    c = seat_factors("4x")
    orders = _orders(crew, "4x", dict.fromkeys(crew, "both"), {}, c)
    exact = []
    for o in orders:
        w = values["recovery_blend"][..., list(o)]
        t = ev.times(np.array([list(o)]), np.arange(post.sizes["draw"]), (w * c).mean(-1)[None])
        exact.append(t.mean())
    assert len(exact) > 1
    assert r.table.expected_time_s.iloc[0] == pytest.approx(min(exact), rel=1e-12)


def test_lineup_errors_name_the_problem():
    from rowbayes._errors import InputError

    tree = _tree(n=5)
    with pytest.raises(InputError, match="not in the posterior"):
        lineup_table(tree, "4x", include=["B99"])
    with pytest.raises(InputError, match="same seat"):
        lineup_table(tree, "4x", fixed={"A00": 2, "A01": 2})
    with pytest.raises(InputError, match="seat 2 rows port"):
        lineup_table(tree, "4-", sides={"A00": "starboard"}, fixed={"A00": 2})
    with pytest.raises(InputError, match="candidate athletes"):
        lineup_table(tree, "8+")
    with pytest.raises(InputError, match="unknown boat"):
        lineup_table(tree, "3x")


def test_cli_lineup_writes_the_table_and_refuses_to_overwrite(tmp_path, capsys):
    post = tmp_path / "post.nc"
    save_datatree(_tree(n=5), post)
    sides = tmp_path / "sides.csv"
    pd.DataFrame({"athlete_id": ["A00", "A01"], "side": ["port", "starboard"]}).to_csv(
        sides, index=False
    )
    out = tmp_path / "lineups.csv"
    args = [
        "lineup",
        str(post),
        "--boat",
        "2-",
        "--sides",
        str(sides),
        "--top",
        "3",
        "--out",
        str(out),
    ]
    assert main([*args, "--plots"]) == 0
    t = pd.read_csv(out)
    assert len(t) == 3 and {"seat_1", "seat_2", "p_best", "expected_regret_s"} <= set(t.columns)
    assert (tmp_path / "lineups.p_best.png").exists()
    assert main(args) == 2
    assert "exists" in capsys.readouterr().err
    assert main([*args, "--force"]) == 0
    bad = tmp_path / "bad.csv"
    pd.DataFrame({"athlete_id": ["A00"], "side": ["left"]}).to_csv(bad, index=False)
    bad_args = [
        "lineup",
        str(post),
        "--boat",
        "2-",
        "--sides",
        str(bad),
        "--out",
        str(tmp_path / "x.csv"),
    ]
    assert main(bad_args) == 2
    assert "left" in capsys.readouterr().err


def worked_example():
    """docs/decisions.md#worked-example: a double (2x) from three athletes. A00 and A01 are
    well measured (α ≈ 2.2 and 2.4); A02's α has a low median (1.0) and a long tail (log-sd
    1.5), so its posterior mean (3.1) is the worst of the three; 4 × 1000 draws."""
    n = 3
    return _tree(
        n,
        chains=4,
        draws=1000,
        seed=11,
        centres={
            "alpha": np.array([2.2, 2.4, 1.0]),
            "beta": np.full(n, 0.15),
            "recovery_blend": np.full(n, 0.5),
            "thrust_scale": np.ones(n),
            "drive_fraction": np.full(n, 0.46),
        },
        spread={
            "alpha": np.array([0.05, 0.05, 1.5])[None, None, :],
            "beta": 0.05,
            "recovery_blend": 0.0,
            "thrust_scale": 0.0,
            "drive_fraction": 0.0,
        },
    )


def test_worked_example_most_probable_best_is_not_best_on_average():
    r = lineup_table(worked_example(), "2x", top=3)
    t = r.table
    likely = int(t.p_best.to_numpy().argmax())
    assert likely != 0  # the most probable best is not the least expected time
    assert "A02" in set(t.iloc[likely][["seat_1", "seat_2"]])
    assert "A02" not in set(t.iloc[0][["seat_1", "seat_2"]])
    # the differences are beyond Monte Carlo error (3.5 MCSE, as in test_rank)
    assert t.p_best.iloc[likely] - t.p_best.iloc[0] > 3.5 * t.p_best_mcse.iloc[likely]
    gap = t.expected_time_s.iloc[likely] - t.expected_time_s.iloc[0]
    assert gap > 3.5 * max(t.expected_time_s_mcse.iloc[likely], t.expected_time_s_mcse.iloc[0])
