"""The seed paper's simulator figures 1–8, its synthetic-IMU figure 9, its identification
figure 10 (now a posterior with intervals) and its advanced-models script's cohort figures 11
and 12 (its point disturbance index beside the posterior's rank probabilities), regenerated."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from ..features import channel_features, simulated_channels
from ..sim import (
    SEED_MOCK_REAL,
    Params,
    Trajectory,
    preset,
    replace,
    shape_mean,
    simulate,
    steady_state,
    synthetic_session,
)

if TYPE_CHECKING:
    from ..decide import RankResult

__all__ = [
    "make_figures",
    "FIGURES",
    "COHORT_FIGURES",
    "figure_files",
    "figure_params",
    "smoothness_sweep",
    "CohortRanking",
    "cohort_ranking",
    "cohort_feature_space_figure",
    "cohort_robustness_figure",
]

#: File name and caption of each figure, in the paper's numbering.
FIGURES = {
    1: ("fig1_baseline_speed_profile.png", "Baseline 1D surge model speed profile (Part I)"),
    2: ("fig2_energy_budget.png", "Cumulative energy input, drag dissipation and kinetic energy"),
    3: ("fig3_kd_rate_sweep.png", "Baseline sweep over effective drag k_d and stroke rate"),
    4: ("fig4_baseline_speed_time.png", "Baseline surge speed from rest into the limit cycle"),
    5: ("fig5_energy_accounting.png", "Energy accounting E_in = E_drag + ΔE_k"),
    6: ("fig6_sensitivity.png", "Sensitivity to drag coefficient, mass and stroke rate"),
    7: ("fig7_multibody_pitch_speed.png", "Multibody surrogate: surge speed, pitch, pitch rate"),
    8: ("fig8_smoothness_sweep.png", "Recovery smoothness sweep in the multibody surrogate"),
    9: ("fig9_synthetic_vs_mock_real_imu.png", "Hull IMU, synthetic and with mock-real errors"),
    10: ("fig10_identification_posterior.png", "Identification as a posterior, against the truth"),
    11: ("fig11_cohort_feature_space.png", "Seed cohort feature space: point DRI vs P(top k)"),
    12: ("fig12_cohort_robustness.png", "Cohort DRI: synthetic vs mock-real, and posterior ranks"),
}
#: Figures of the advanced-models script's cohort, drawn for the ``seed`` preset only (its
#: cohort is the seed preset's: :func:`rowbayes.study.seed_cohort`).
COHORT_FIGURES = (11, 12)

#: The hull-IMU config fitted in figure 10, per preset (``rowbayes/_data/models``).
SYSID_CONFIGS = {"seed": "seed_hull_imu", "8+": "eight_hull_imu", "1x": "single_hull_imu"}

# run_all.py's overrides of the listing defaults for the paper figures (seed preset only).
_RUN_ALL = {"F_peak": 3200.0, "beta_a": 2.6, "beta_b": 3.2}
_RUN_ALL_MULTIBODY = {"recovery_shape": "blend", "recovery_blend": 0.25}


def figure_params(preset_name: str, model: str) -> Params:
    """Parameters the figures use: run_all.py's overrides for ``seed``, the preset otherwise."""
    if preset_name != "seed":
        return preset(preset_name)
    over = dict(_RUN_ALL)
    if model == "multibody":
        over |= _RUN_ALL_MULTIBODY
    return preset("seed", **over)


def smoothness_sweep(p: Params, blends) -> dict[str, np.ndarray]:
    """Steady-state disturbance metrics over the recovery blend (0 = cosine, 1 = quintic).

    Returns mean speed [m/s], disturbance work per metre [J/m], input work per metre [J/m],
    pitch and pitch-rate RMS over the stroke [rad, rad/s], jerk RMS [m/s³] and speed CV [-],
    one per blend. The jerk is :func:`rowbayes.features.stroke_features`' ``jerk_rms`` of the
    stroke as the hull IMU pipeline measures it (:func:`rowbayes.features.simulated_channels`).
    """
    p = replace(p, recovery_shape="blend")

    def one(w):
        q = replace(p, recovery_blend=w)
        st = steady_state(q)
        dt = jnp.diff(st.t)
        mean = lambda x: jnp.sum(0.5 * (x[1:] + x[:-1]) * dt) / st.period  # noqa: E731
        feats = channel_features(
            *simulated_channels(st, q), st.period, st.drive_fraction, n_drive=st.n_drive
        )
        v_mean = st.v_mean
        return {
            "v_mean": v_mean,
            "disturbance_per_m": st.disturbance_per_distance,
            "cost_per_m": st.cost_per_distance,
            "theta_rms": jnp.sqrt(mean(st.theta**2)),
            "omega_rms": jnp.sqrt(mean(st.omega**2)),
            "jerk_rms": feats["jerk_rms"],
            "cv_v": jnp.sqrt(mean((st.v - v_mean) ** 2)) / v_mean,
        }

    out = jax.jit(jax.vmap(one))(jnp.asarray(blends, dtype=float))
    return {k: np.asarray(v) for k, v in out.items()}


def _steady_slice(n: int, frac: float = 0.35) -> slice:
    return slice(int(frac * n), n)


def _pyplot():
    """pyplot on the file-only Agg backend (imported when a figure is drawn, not at import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> None:
    """Write atomically: a figure is either complete or absent."""
    from .._atomic import atomic_write

    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"), force=True)
    _pyplot().close(fig)


def figure_files(preset_name: str) -> list[str]:
    """File names :func:`make_figures` writes for a preset: figures 1–10, and for ``seed`` the
    cohort figures 11 and 12 too."""
    return [
        name for k, (name, _) in FIGURES.items() if preset_name == "seed" or k not in COHORT_FIGURES
    ]


def make_figures(out_dir: str | Path, preset_name: str = "seed", quick: bool = False) -> list[Path]:
    """Regenerate figures 1–10 as PNGs in ``out_dir``, and for the ``seed`` preset figures 11
    and 12 (:func:`figure_files`); returns their paths.

    Transients use the listing's settings (baseline 20 s at dt = 2 ms, multibody 18 s at
    dt = 4 ms, the first 35 % discarded in the steady-segment plots); the sweeps use the
    periodic steady state instead of the listing's short transients, so they show the limit
    cycle rather than a partly settled start. Figure 9 is the multibody model's hull IMU
    from rest, clean and with the paper's mock-real bias, drift and noise (PRNG key 7, as the
    listing's ``_mock_real_imu(seed=7)``). Figure 10 fits the preset's hull-IMU config
    (:data:`SYSID_CONFIGS`) to one such session through the pipeline, 2 NUTS chains of 400
    draws (``quick``: 50), and shows what it identifies against the truth. Figures 11 and 12
    fit the seed cohort (:func:`cohort_ranking`: 4 chains of 1000 draws; ``quick``: 2 of 50 on
    every third athlete) and
    set the seed's point disturbance index beside the posterior's ranks; the other presets
    have no such cohort and skip them.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pb = figure_params(preset_name, "baseline")
    pm = figure_params(preset_name, "multibody")
    name = f"{preset_name} preset"
    base = simulate(pb, 20.0, 2e-3, model="baseline")
    draw = {
        1: lambda: _speed_profile_figure(base, name),
        2: lambda: _energy_budget_figure(base),
        3: lambda: _kd_rate_sweep_figure(pb),
        4: lambda: _speed_from_rest_figure(base, pb),
        5: lambda: _energy_accounting_figure(base),
        6: lambda: _sensitivity_figure(pb),
        7: lambda: _multibody_figure(simulate(pm, 18.0, 4e-3, model="multibody"), name),
        8: lambda: _smoothness_figure(pm),
        9: lambda: _imu_figure(pm, name),
        10: lambda: _identification_figure(preset_name, pm, name, 50 if quick else 400),
    }
    if preset_name == "seed":
        # one fit for both, made when figure 11 is drawn (after figures 1-10 are written)
        cohort = functools.cache(
            lambda: cohort_ranking(**({"chains": 2, "draws": 50, "every": 3} if quick else {}))
        )
        draw[11] = lambda: cohort_feature_space_figure(cohort())
        draw[12] = lambda: cohort_robustness_figure(cohort())
    paths = []
    for k, figure in draw.items():
        paths.append(out / FIGURES[k][0])
        save_figure(figure(), paths[-1])
    return paths


def _speed_profile_figure(base: Trajectory, name: str):
    """Figure 1: surge speed over the steady segment of the baseline transient."""
    fig, ax = _pyplot().subplots()
    t, v = np.asarray(base.t), np.asarray(base.v)
    sl = _steady_slice(t.size)
    ax.plot(t[sl], v[sl])
    ax.set(xlabel="time (s)", ylabel="surge speed v (m/s)", title=f"Baseline surge speed ({name})")
    return fig


def _energy_budget_figure(base: Trajectory):
    """Figure 2: cumulative energies over the steady segment of the baseline transient."""
    fig, ax = _pyplot().subplots()
    sl = _steady_slice(np.asarray(base.t).size)
    t = np.asarray(base.t)[sl]
    ax.plot(t, np.asarray(base.E_in)[sl], label=r"$E_{in}$")
    ax.plot(t, np.asarray(base.E_drag)[sl], label=r"$E_{drag}$")
    ax.plot(t, np.asarray(base.E_k)[sl], label=r"$E_k$")
    ax.set(xlabel="time (s)", ylabel="energy (J)", title="Energy accounting (baseline)")
    ax.legend()
    return fig


def _kd_rate_sweep_figure(pb: Params):
    """Figure 3: steady-state mean speed and dissipation per metre over k_d × stroke rate."""
    kd = pb.k_drag * np.linspace(25.0, 70.0, 24) / 40.0
    spm = np.linspace(22.0, 40.0, 24)
    KD, SPM = np.meshgrid(kd, spm, indexing="ij")

    def sweep(k, r):
        st = steady_state(replace(pb, k_drag=k, stroke_rate_spm=r), model="baseline")
        return st.v_mean, st.E_drag[-1] / st.distance

    # Sweeps are jitted: one compiled program, not the vmapped solver dispatched op by op.
    vm, diss = jax.jit(jax.vmap(sweep))(jnp.asarray(KD.ravel()), jnp.asarray(SPM.ravel()))
    vm, diss = np.asarray(vm).reshape(KD.shape), np.asarray(diss).reshape(KD.shape)
    fig, axs = _pyplot().subplots(1, 2, figsize=(10, 4))
    ext = [spm[0], spm[-1], kd[0], kd[-1]]
    for a_, z, lab in ((axs[0], vm, "mean speed (m/s)"), (axs[1], diss, "dissipation (J/m)")):
        im = a_.imshow(z, aspect="auto", origin="lower", extent=ext)
        a_.set(xlabel="stroke rate (spm)", ylabel=r"$k_d$ (N s$^2$ m$^{-2}$)")
        fig.colorbar(im, ax=a_, label=lab)
    axs[0].set_title("Mean speed (baseline, steady state)")
    axs[1].set_title("Drag dissipation per metre")
    return fig


def _speed_from_rest_figure(base: Trajectory, pb: Params):
    """Figure 4: the whole baseline transient from rest, with the steady-state mean speed."""
    fig, ax = _pyplot().subplots()
    ax.plot(np.asarray(base.t), np.asarray(base.v))
    st_base = steady_state(pb, model="baseline")
    ax.axhline(float(st_base.v_mean), ls="--", c="k", lw=0.8, label="steady-state mean")
    ax.set(xlabel="time (s)", ylabel="surge speed v (m/s)", title="Baseline surge from rest")
    ax.legend()
    return fig


def _energy_accounting_figure(base: Trajectory):
    """Figure 5: E_in, E_drag, ΔE_k and the closure residual of the baseline transient."""
    fig, axs = _pyplot().subplots(2, 1, sharex=True, figsize=(6.4, 6))
    t = np.asarray(base.t)
    dEk = np.asarray(base.E_k - base.E_k[0])
    axs[0].plot(t, np.asarray(base.E_in), label=r"$E_{in}$")
    axs[0].plot(t, np.asarray(base.E_drag), label=r"$E_{drag}$")
    axs[0].plot(t, dEk, label=r"$\Delta E_k$")
    axs[0].set(ylabel="energy (J)", title="Energy accounting, RK4 quadrature")
    axs[0].legend()
    resid = (np.asarray(base.E_in - base.E_drag) - dEk) / np.maximum(np.asarray(base.E_in), 1.0)
    axs[1].plot(t, resid)
    axs[1].set(xlabel="time (s)", ylabel=r"$(E_{in}-E_{drag}-\Delta E_k)/E_{in}$")
    return fig


def _sensitivity_figure(pb: Params):
    """Figure 6: sensitivity to k_d, mass and stroke rate (rate at fixed impulse per stroke)."""
    impulse = float(pb.F_peak * pb.drive_fraction * pb.period * shape_mean(pb))
    fig, axs = _pyplot().subplots(1, 3, figsize=(12, 3.8))
    kds = jnp.linspace(0.6, 1.8, 25) * pb.k_drag
    v_kd = jax.jit(
        jax.vmap(lambda k: steady_state(replace(pb, k_drag=k), model="baseline").v_mean)
    )(kds)
    axs[0].plot(np.asarray(kds), np.asarray(v_kd))
    axs[0].set(xlabel=r"$k_d$ (N s$^2$ m$^{-2}$)", ylabel="mean speed (m/s)", title="Drag")
    for sc in (0.8, 1.0, 1.2):
        pm_ = replace(pb, m_hull=pb.m_hull * sc, m_crew=pb.m_crew * sc)
        tr = simulate(pm_, 20.0, 2e-3, model="baseline")
        axs[1].plot(np.asarray(tr.t), np.asarray(tr.v), label=f"M = {float(pm_.m_total):.0f} kg")
    axs[1].set(xlabel="time (s)", ylabel="v (m/s)", title="Mass: transient, not steady speed")
    axs[1].legend()
    rates = jnp.linspace(20.0, 40.0, 21)
    pi = replace(pb, thrust_norm="impulse", impulse=impulse)

    def by_rate(r):
        st = steady_state(replace(pi, stroke_rate_spm=r), model="baseline")
        return st.v_mean, jnp.max(st.v) - jnp.min(st.v)

    vr, amp = jax.jit(jax.vmap(by_rate))(rates)
    axs[2].plot(np.asarray(rates), np.asarray(vr), label="mean speed")
    axs[2].set(xlabel="stroke rate (spm)", ylabel="mean speed (m/s)", title="Rate (fixed impulse)")
    ax2 = axs[2].twinx()
    ax2.plot(np.asarray(rates), np.asarray(amp), c="C1", label="speed range")
    ax2.set_ylabel("speed range max − min (m/s)", color="C1")
    return fig


def _multibody_figure(mb: Trajectory, name: str):
    """Figure 7: surge speed, pitch and pitch rate over the steady segment of the multibody
    transient."""
    tm = np.asarray(mb.t)
    sl = _steady_slice(tm.size)
    fig, axs = _pyplot().subplots(2, 1, sharex=True, figsize=(6.4, 6))
    axs[0].plot(tm[sl], np.asarray(mb.v)[sl])
    axs[0].set(ylabel="v (m/s)", title=f"Pitch-coupled multibody simulation ({name})")
    axs[1].plot(tm[sl], np.degrees(np.asarray(mb.theta)[sl]), label=r"pitch $\theta$ (deg)")
    axs[1].plot(tm[sl], np.degrees(np.asarray(mb.omega)[sl]), label=r"pitch rate (deg/s)")
    axs[1].set(xlabel="time (s)")
    axs[1].legend()
    return fig


def _imu_figure(pm: Params, name: str):
    """Figure 9: surge acceleration, vertical acceleration and pitch rate of a hull IMU, the
    simulator's clean signal against the same with mock-real errors, over 12 s after the
    start-up, with the simulator's recovery windows (finish to catch) shaded: the windows the
    recovery features are computed over."""
    seconds = 20.0
    pm = replace(pm, recovery_shape="blend")
    clean = synthetic_session(None, pm, seconds, None)
    real = synthetic_session(jax.random.key(7), pm, seconds, SEED_MOCK_REAL)
    t = np.asarray(clean["t"])
    sl = t >= seconds - 12.0
    period = 60.0 / float(pm.stroke_rate_spm)
    fig, axs = _pyplot().subplots(3, 1, sharex=True, figsize=(7.2, 7.5))
    rows = (("ax", "ax (m/s$^2$)"), ("az", "az (m/s$^2$)"), ("gy", "gy (rad/s)"))
    for ax, (ch, label) in zip(axs, rows, strict=True):
        ax.plot(t[sl], np.asarray(real[ch])[sl], lw=0.8, label="mock real")
        ax.plot(t[sl], np.asarray(clean[ch])[sl], lw=1.2, label="synthetic")
        ax.set(ylabel=label)
        for k in range(int(t[sl][0] // period), int(t[-1] // period) + 1):
            finish = (k + float(pm.drive_fraction)) * period
            ax.axvspan(max(finish, t[sl][0]), min((k + 1) * period, t[-1]), color="0.9", lw=0)
    axs[0].legend(loc="upper right")
    axs[0].set(title=f"Synthetic vs mock-real hull IMU ({name}), recovery shaded")
    axs[-1].set(xlabel="time (s)")
    return fig


def _identification_figure(preset_name: str, pm: Params, name: str, draws: int):
    """Figure 10: the seed's system identification as a posterior. One 40 s session of the
    multibody model (mock-real IMU, through the pipeline) fitted with the preset's hull-IMU
    config: per stroke, the measured recovery pitch-rate RMS against the posterior predictive
    90 % band; and the posterior of α, β and the recovery blend against their prior, the truth
    marked, each titled with its verdict: α and β stay the prior's, the blend is measured."""
    import pandas as pd

    from .. import sample_data
    from ..infer import fit_table, load_model_spec
    from ..study import simulated_cohort

    truth = pd.DataFrame(
        {
            "alpha": [float(pm.alpha)],
            "beta": [float(pm.beta)],
            "recovery_blend": [float(pm.recovery_blend)],
            "drive_fraction": [float(pm.drive_fraction)],
            "thrust_scale": [1.0],
            "stroke_rate_spm": [float(pm.stroke_rate_spm)],
        },
        index=pd.Index(["A01"], name="athlete_id"),
    )
    table = simulated_cohort(preset_name, truth, seconds=40.0, seed=7)
    spec = load_model_spec(sample_data(f"models/{SYSID_CONFIGS[preset_name]}.toml"))
    fit = fit_table(table, spec, chains=2, draws=draws, warmup=draws, seed=0, progress=False)
    tree, summary = fit.tree, fit.summary.set_index(["parameter", "athlete"])
    fig, axs = _pyplot().subplots(2, 2, figsize=(8.4, 6.4))
    feature = "recovery_pitch_rate_rms"
    j = list(spec.features).index(feature) if feature in spec.features else 0
    feature = spec.features[j]
    ppc = np.asarray(tree["posterior_predictive"]["obs"])[..., j]
    lo, hi = np.nanquantile(ppc.reshape(-1, ppc.shape[-1]), [0.05, 0.95], axis=0)
    observed = np.asarray(tree["observed_data"]["obs"])[:, j]
    k = np.arange(observed.size)
    axs[0, 0].fill_between(k, lo, hi, alpha=0.3, label="posterior predictive 90 %")
    axs[0, 0].plot(k, observed, "o", ms=3, label="measured")
    axs[0, 0].set(xlabel="stroke", ylabel=feature, title=f"Fit to one session ({name})")
    axs[0, 0].legend(fontsize=8)
    for ax, p in zip((axs[0, 1], axs[1, 0], axs[1, 1]), ("alpha", "beta", "recovery_blend"),
                     strict=True):  # fmt: skip
        post = np.ravel(tree["posterior"][p].values)
        prior = np.ravel(tree["prior"][p].values)
        log = p != "recovery_blend"
        x = (np.log(post), np.log(prior)) if log else (post, prior)
        bins = np.histogram_bin_edges(np.concatenate(x), 40)
        ax.hist(x[1], bins, density=True, alpha=0.4, label="prior")
        ax.hist(x[0], bins, density=True, alpha=0.6, label="posterior")
        ax.axvline(np.log(truth[p].iloc[0]) if log else truth[p].iloc[0], c="k", label="truth")
        verdict = summary.loc[(p, "A01"), "verdict"]
        ax.set(xlabel=f"log {p}" if log else p, title=f"{p}: {verdict}")
    axs[0, 1].legend(fontsize=8)
    return fig


def _smoothness_figure(pm: Params):
    """Figure 8: the recovery smoothness sweep (:func:`smoothness_sweep`), relative to the
    cosine recovery."""
    blends = np.linspace(0.0, 1.0, 11)
    sw = smoothness_sweep(pm, blends)
    fig, ax = _pyplot().subplots()
    for key, lab in (
        ("v_mean", "mean speed"),
        ("disturbance_per_m", "disturbance work per m"),
        ("omega_rms", "pitch-rate RMS"),
        ("theta_rms", r"$\theta$ RMS"),
        ("jerk_rms", "jerk RMS"),
        ("cv_v", "CV(v)"),
    ):
        ax.plot(blends, sw[key] / sw[key][0], label=lab)
    ax.set(
        xlabel="recovery blend (0 = cosine, 1 = quintic)",
        ylabel="relative to cosine recovery",
        title="Recovery smoothness sweep (steady state)",
    )
    ax.legend(fontsize=8)
    return fig


@dataclass(frozen=True)
class CohortRanking:
    """The seed cohort's point disturbance index beside the posterior's ranks (figures 11, 12).

    Attributes
    ----------
    athletes : one row per athlete, the posterior's best expected rank first: ``athlete_id``;
        ``jerk_rms`` [m/s³] and ``recovery_pitch_rms`` [rad], the athlete's means over the
        mock-real strokes; ``dri_synthetic``, ``dri_mock_real`` [-], the seed's index
        (:func:`rowbayes.decide.athlete_dri`) of the clean and of the mock-real cohort, and
        their ranks ``dri_rank_synthetic``, ``dri_rank_mock_real`` (1 = least disturbance);
        the posterior's ``expected_rank``, ``rank_lo90``, ``rank_hi90`` and ``p_top{k}``.
    result : :func:`rowbayes.decide.rank_table` of the mock-real cohort's fit.
    gate_passed : whether that fit passed its diagnostics gate.
    """

    athletes: pd.DataFrame
    result: RankResult
    gate_passed: bool

    @property
    def outside(self) -> int:
        """Athletes whose mock-real DRI rank lies outside the posterior's 90 % rank interval."""
        a = self.athletes
        return int((~a.dri_rank_mock_real.between(a.rank_lo90, a.rank_hi90)).sum())

    def caption(self) -> str:
        """What was ranked and whether the fit may be trusted, for a figure's title."""
        m = self.result.metric
        gate = "" if self.gate_passed else "; the fit FAILED its diagnostics gate"
        return f"posterior ranks on {m.name}, {m.better} is better{gate}"


def cohort_ranking(
    *, chains: int = 4, draws: int = 1000, seed: int = 0, top_k: int = 3, every: int = 1
) -> CohortRanking:
    """Figures 11 and 12's data: the seed cohort's mock-real features as shipped
    (``samples/seed_cohort_features.csv``) fitted with ``models/seed_hull_imu.toml``
    (``chains`` × ``draws``, as many warmup draws) and ranked on seconds lost
    (:func:`rowbayes.decide.rank_table`, which sets the seed's DRI beside the ranks); and
    the same athletes' clean synthetic IMU through the same pipeline
    (:func:`rowbayes.study.seed_cohort` with ``mock_real=False``) for the DRI without sensor
    errors. Each DRI is z-scored over its own cohort's strokes, as the seed's listing does.
    ``every``: only every k-th athlete of the cohort (a smaller, quicker fit)."""
    from .. import sample_data
    from ..decide import athlete_dri, rank_table
    from ..infer import fit_table, load_model_spec
    from ..study import seed_cohort

    features = pd.read_csv(
        sample_data("samples/seed_cohort_features.csv"), dtype={"athlete_id": str}
    )
    clean, _ = seed_cohort(mock_real=False)
    keep = sorted(features.athlete_id.unique())[::every]
    features = features[features.athlete_id.isin(keep)].reset_index(drop=True)
    clean = clean[clean.athlete_id.isin(keep)].reset_index(drop=True)
    spec = load_model_spec(sample_data("models/seed_hull_imu.toml"))
    fit = fit_table(
        features, spec, chains=chains, draws=draws, warmup=draws, seed=seed, progress=False
    )
    result = rank_table(fit.tree, features=features, top_k=top_k)
    dri_synthetic, reason = athlete_dri(fit.tree, clean)
    if dri_synthetic is None:
        raise ValueError(f"no DRI of the synthetic cohort: {reason}")
    table = result.table.set_index("athlete_id")
    means = features.groupby("athlete_id")[["jerk_rms", "recovery_pitch_rms"]].mean()
    athletes = pd.DataFrame(
        {
            "jerk_rms": means.jerk_rms,
            "recovery_pitch_rms": means.recovery_pitch_rms,
            "dri_synthetic": dri_synthetic,
            "dri_mock_real": table.dri_mean,
            "dri_rank_synthetic": dri_synthetic.rank(method="min").astype(int),
            "dri_rank_mock_real": table.dri_rank,
            **{c: table[c] for c in ("expected_rank", "rank_lo90", "rank_hi90", f"p_top{top_k}")},
        }
    ).loc[table.index]
    gate_passed = bool(int(fit.tree.attrs.get("gate_passed", 0)))
    return CohortRanking(athletes.rename_axis("athlete_id").reset_index(), result, gate_passed)


def cohort_feature_space_figure(c: CohortRanking):
    """Figure 11: the seed's feature-space plot (athlete mean jerk RMS against mean recovery
    pitch RMS, coloured by the mean DRI), and the same athletes coloured by the posterior's
    probability of a top-k rank: where the point index spreads the colours, the posterior
    may not."""
    a, k = c.athletes, c.result.top_k
    fig, axs = _pyplot().subplots(1, 2, figsize=(11, 4.3), sharex=True, sharey=True)
    # the probabilities on their whole scale: a near-uniform posterior must look uniform
    for ax, column, label, cmap, lo, hi in (
        (axs[0], "dri_mock_real", "seed DRI, athlete mean (-)", "viridis", None, None),
        (axs[1], f"p_top{k}", f"posterior P(top {k})", "magma", 0.0, 1.0),
    ):
        x, y = a.jerk_rms, a.recovery_pitch_rms
        sc = ax.scatter(x, y, c=a[column], cmap=cmap, vmin=lo, vmax=hi)
        fig.colorbar(sc, ax=ax, label=label)
        ax.set(xlabel="jerk_rms, athlete mean (m/s³)")
    axs[0].set(ylabel="recovery_pitch_rms, athlete mean (rad)", title="Seed: point DRI")
    axs[1].set_title(
        f"Posterior: P(top {k} of {len(a)}), {a[f'p_top{k}'].min():.2f}–"
        f"{a[f'p_top{k}'].max():.2f} (uniform {k / len(a):.2f})"
    )
    fig.suptitle(f"Seed cohort, mock-real IMU: feature space ({c.caption()})", fontsize=10)
    return fig


def cohort_robustness_figure(c: CohortRanking):
    """Figure 12: the seed's robustness plot (each athlete's DRI from the clean synthetic IMU
    against the mock-real one), and per athlete, by the posterior's expected rank, the DRI's
    point ranks on both against the posterior's expected rank and its 90 % interval."""
    a = c.athletes
    n = len(a)
    fig, axs = _pyplot().subplots(1, 2, figsize=(12, 4.6), width_ratios=(1, 1.6))
    axs[0].scatter(a.dri_synthetic, a.dri_mock_real, s=16)
    lim = [
        min(a.dri_synthetic.min(), a.dri_mock_real.min()),
        max(a.dri_synthetic.max(), a.dri_mock_real.max()),
    ]
    axs[0].plot(lim, lim, "k--", lw=0.8, label="y = x")
    axs[0].set(
        xlabel="DRI, synthetic IMU (-)",
        ylabel="DRI, mock-real IMU (-)",
        title="Seed: DRI per athlete, synthetic vs mock-real",
    )
    axs[0].legend()
    x = np.arange(n)
    axs[1].errorbar(
        x,
        a.expected_rank,
        yerr=[a.expected_rank - a.rank_lo90, a.rank_hi90 - a.expected_rank],
        fmt="o",
        ms=4,
        c="0.3",
        capsize=2,
        label="posterior expected rank, 90 % interval",
    )
    axs[1].plot(x, a.dri_rank_synthetic, "x", c="C0", label="DRI rank, synthetic")
    axs[1].plot(x, a.dri_rank_mock_real, "+", c="C3", ms=8, label="DRI rank, mock-real")
    axs[1].set_xticks(x, a.athlete_id, rotation=90, fontsize=6)
    axs[1].set(
        xlabel="athlete, by posterior expected rank", ylabel="rank (1 = best)", ylim=(n + 1, 0)
    )
    pairs = len(c.result.dri_overconfident)
    axs[1].set_title(
        f"{c.outside} of {n} mock-real DRI ranks outside the 90 % interval;\n"
        f"the DRI orders {pairs} of {n * (n - 1) // 2} pairs the posterior cannot",
        fontsize=9,
    )
    axs[1].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncols=3)
    fig.suptitle(f"Seed cohort: point DRI ranks vs {c.caption()}", fontsize=10)
    return fig
