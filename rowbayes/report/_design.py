"""Figures of the design studies: predicted posterior sd per sensor set, profile
likelihoods, P(correct top k) per protocol."""

from __future__ import annotations

import numpy as np

from ._figures import _pyplot

__all__ = [
    "sd_ratio_figure",
    "profile_figure",
    "protocol_figure",
    "pit_ecdf_plot",
    "z_contraction_figure",
]


def sd_ratio_figure(result):
    """Bars of the predicted posterior sd over the prior's per parameter and sensor set
    (10–90 % over the design points as error bars), with the verdicts' thresholds."""
    plt = _pyplot()
    sets = list(dict.fromkeys(result["sensors"]))
    params = list(dict.fromkeys(result["parameter"]))
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(params), 3.2))
    width = 0.8 / len(sets)
    for k, s in enumerate(sets):
        g = result[result["sensors"] == s].set_index("parameter").loc[params]
        x = np.arange(len(params)) + (k - (len(sets) - 1) / 2) * width
        ax.bar(x, g["sd_ratio"], width, label=s)
        spread = [g["sd_ratio"] - g["sd_ratio_q10"], g["sd_ratio_q90"] - g["sd_ratio"]]
        ax.errorbar(x, g["sd_ratio"], spread, fmt="none", ecolor="k", lw=0.8)
    for y, label in ((0.8, "prior"), (0.5, "weak")):
        ax.axhline(y, color="0.5", lw=0.8, ls="--")
        ax.text(len(params) - 0.5, y, label, va="bottom", ha="right", fontsize=7, color="0.4")
    ax.set_xticks(range(len(params)), params, rotation=20)
    ax.set_ylabel("predicted posterior sd / prior sd")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    return fig


def profile_figure(profiles, threshold: float):
    """Profile deviance of each profiled parameter per sensor set, with the 95 % line."""
    plt = _pyplot()
    targets = list(dict.fromkeys(profiles["parameter"]))
    fig, axes = plt.subplots(1, len(targets), figsize=(3.4 * len(targets), 3), squeeze=False)
    for ax, p in zip(axes[0], targets, strict=True):
        for s, g in profiles[profiles["parameter"] == p].groupby("sensors", sort=False):
            ax.plot(g["prior_sds"], g["deviance"] - g["deviance"].min(), marker=".", label=s)
        ax.axhline(threshold, color="0.5", lw=0.8, ls="--")
        ax.set_xlabel(f"{p}: prior sds from the prior median")
        ax.set_ylabel("profile deviance")
        ax.legend(fontsize=7)
    return fig


def protocol_figure(result, top: int, target: float):
    """P(correct top k) against strokes per athlete, one line per sensor set, rates, noise
    and sessions (± 2 Monte Carlo standard errors), with the target."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    for (s, r, f, n), g in result.groupby(["sensors", "rates", "noise", "sessions"], sort=False):
        g = g.sort_values("strokes")
        label = f"{s}, rates {r}" + (f", noise ×{f:g}" if f != 1 else "")
        label += f", {n} sessions" if n != 1 else ""
        ax.errorbar(g["strokes"], g["p_top_k"], 2 * g["p_top_k_se"], marker=".", label=label)
    ax.axhline(target, color="0.5", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_xlabel("strokes per athlete per session")
    ax.set_ylabel(f"P(correct top {top})")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=6)
    return fig


def pit_ecdf_plot(pits: dict, path) -> None:
    """The PIT-ECDF difference plot of every quantity (``pits``: name -> PIT values) as the
    PNG ``path``: arviz-plots' ``plot_ecdf_pit``, the ECDF of the PIT values less the uniform
    CDF, with its simultaneous test. Written atomically."""
    import arviz_plots as azp
    import xarray as xr

    from .._atomic import atomic_write

    plt = _pyplot()
    data = {name: ((f"{name}_sample",), x) for name, x in pits.items()}
    dt = xr.DataTree.from_dict({"prior_sbc": xr.Dataset(data)})
    pc = azp.plot_ecdf_pit(
        dt, sample_dims=[f"{n}_sample" for n in data], backend="matplotlib", col_wrap=4
    )
    atomic_write(path, lambda tmp: pc.savefig(tmp, format="png"), force=True)
    plt.close("all")


def z_contraction_figure(ranks):
    """Posterior z-score against contraction per parameter of an SBC study's rows (Schad,
    Betancourt & Vasishth 2021): calibrated fits scatter in |z| ≲ 2; contraction near 1
    means the data inform the parameter, near 0 that the posterior is the prior."""
    plt = _pyplot()
    names = [
        n
        for n in dict.fromkeys(ranks["quantity"])
        if ranks.loc[ranks["quantity"] == n, "contraction"].notna().any()
    ]
    fig, axes = plt.subplots(
        1, max(len(names), 1), figsize=(3.2 * max(len(names), 1), 3.0), squeeze=False
    )
    for ax, name in zip(axes[0], names, strict=False):
        g = ranks[ranks["quantity"] == name]
        ax.scatter(g["contraction"], g["z"], s=8, alpha=0.6)
        ax.axhline(2.0, color="grey", lw=0.8, ls="--")
        ax.axhline(-2.0, color="grey", lw=0.8, ls="--")
        ax.set_xlim(min(-0.05, float(g["contraction"].min()) - 0.05), 1.05)
        ax.set_title(name)
        ax.set_xlabel("posterior contraction")
    axes[0][0].set_ylabel("posterior z-score")
    return fig
