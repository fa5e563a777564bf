"""One self-contained HTML page a coach can read: the diagnostics gate in words, the cohort's
estimates with their verdicts, ranks, lineups, posterior predictive checks and the data
cleaning. Every figure is embedded as a base64 PNG data URI; the page loads nothing (no
network, no external CSS or script, no script at all) and escapes every text it shows."""

from __future__ import annotations

import base64
import io
import warnings
from datetime import UTC, datetime
from html import escape

import numpy as np
import pandas as pd

from .._errors import InputError
from ..infer import NOT_MEASURED
from ._figures import _pyplot
from ._lineups import lineup_bars
from ._ranks import metric_forest, pairwise_matrix, rank_heatmap

__all__ = ["report_html", "REPORT_SECTIONS", "VERDICT_WORDS", "DESIGN_COLUMNS"]

#: Section ids and headings, in page order.
REPORT_SECTIONS = {
    "glance": "At a glance",
    "diagnostics": "Diagnostics: can these numbers be trusted?",
    "cohort": "The cohort: each athlete's estimates",
    "ranks": "Ranks",
    "lineups": "Lineups",
    "ppc": "Posterior predictive checks: does the model reproduce the strokes?",
    "design": "What the sensors can tell (design study)",
    "cleaning": "Data cleaning",
}
#: Columns of ``rowbayes design identifiability``'s ``identifiability.csv`` the report reads.
DESIGN_COLUMNS = ("sensors", "parameter", "verdict", "sd_ratio", "sd_ratio_q10", "sd_ratio_q90")

#: What each identifiability verdict means, in words (docs/inference.md#what-the-data-can-tell).
VERDICT_WORDS = {
    "identified": "identified: the athlete's strokes narrowed it well below the prior",
    "weak": "weak: narrowed, but not much, or known mostly through the cohort",
    "prior": "PRIOR, not measured: the posterior is about the prior; these sensors cannot "
    "tell this parameter from what sessions differ by anyway",
    "fragile": "FRAGILE, not measured: the answer rests on the simulator being right to "
    "within what real sessions are known to miss",
}
_SHOWN_PROBLEMS = 8  # gate problems listed before the rest fold away
_BADGE = {
    "identified": "identified",
    "weak": "weak",
    "prior": "PRIOR · not measured",
    "fragile": "FRAGILE · not measured",
}

_LABELS = {
    "alpha": "α (drag per pitch²)",
    "beta": "β (drag per pitch rate²)",
    "recovery_blend": "recovery blend (0 cosine, 1 quintic)",
    "thrust_scale": "thrust scale",
    "drive_fraction": "drive fraction",
}

# from rowbayes/strokes QUALITY_FLAGS, in words
_FLAG_WORDS = {
    "rate_outlier": "stroke period far from its neighbours",
    "gap": "samples interpolated inside the stroke",
    "saturated": "a sensor channel hit its range",
    "no_finish": "finish not detected (drive fraction assumed)",
}

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;
max-width:1100px;padding:0 1.2em 3em;color:#1d1d1f;line-height:1.45}
h1{margin-top:.8em}h2{border-bottom:2px solid #ddd;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f3f3f5}td.num{text-align:right;font-variant-numeric:tabular-nums}
.ci{color:#555;font-size:.9em}
.flag{background:#fde2e1;color:#7a1010}.flag .badge{background:#b3261e;color:#fff}
.badge{display:inline-block;font-size:.78em;font-weight:600;padding:0 .4em;
border-radius:.3em;background:#e6efe6;color:#1e4620}
.box{border-left:6px solid #888;background:#f7f7f9;padding:.5em .9em;margin:.8em 0}
.pass{border-color:#2e7d32;background:#edf7ee}.fail{border-color:#b3261e;background:#fdecea}
.warn{border-color:#b26a00;background:#fff4e5}
.ok{color:#1e6b22;font-weight:600}.bad{color:#b3261e;font-weight:600}
img{max-width:100%;height:auto;border:1px solid #eee;margin:.4em 0}
pre{background:#f6f6f6;padding:.6em;overflow-x:auto;font-size:.85em}
nav a{margin-right:1em}.small{font-size:.88em;color:#444}
"""


def report_html(
    tree,
    *,
    ranks: tuple[pd.DataFrame, pd.DataFrame] | None = None,
    lineups: pd.DataFrame | None = None,
    features: pd.DataFrame | None = None,
    design: pd.DataFrame | None = None,
    sources: dict[str, str] | None = None,
) -> str:
    """The report of a posterior file (from ``rowbayes fit``) as one HTML document.

    Parameters
    ----------
    tree : the posterior ``DataTree`` (:func:`rowbayes.infer.load_datatree`).
    ranks : ``rowbayes rank``'s two tables (ranks, pairwise); ``None``: ranked here with
        :func:`rowbayes.decide.rank_table` on its default metric.
    lineups : ``rowbayes lineup``'s table; ``None``: the section says how to make one.
    features : the features table from ``rowbayes analyze`` (quality flags per stroke), for the
        data-cleaning summary per file; ``None``: the section says it is not available.
    design : ``identifiability.csv`` of ``rowbayes design identifiability`` (what each sensor
        set identifies, before any fit); ``None``: the section says how to make one.
    sources : file names shown on the page and named in errors: keys ``posterior``,
        ``ranks``, ``pairwise``, ``lineups``, ``features``, ``design``.

    Raises :class:`~rowbayes._errors.InputError` for tables that are not what those commands
    write or that belong to other athletes than the posterior's.
    """
    from ..infer import (
        check_convergence,
        convergence_diagnostics,
        parameter_names,
        read_config,
        spec_from_config,
        summary_table,
    )

    sources = dict(sources or {})
    name = sources.get("posterior", "posterior")
    if "posterior" not in tree.children:
        raise InputError("the file has no posterior group", path=name)
    try:
        spec = spec_from_config(read_config(tree), source=name)
    except ValueError as exc:
        raise InputError(f"the file's model config cannot be read ({exc})", path=name) from None
    post = tree["posterior"].to_dataset()
    names = [n for n in parameter_names(spec) if n in post]
    per_athlete = [p.name for p in spec.parameters if p.level == "athlete" and p.name in post]
    if not per_athlete or "athlete" not in post.dims:
        raise InputError("the posterior has no per-athlete parameters", path=name)
    athletes = [str(a) for a in post["athlete"].values]
    diagnostics = convergence_diagnostics(tree, names)
    gate = check_convergence(tree, names, diagnostics=diagnostics)
    summary = summary_table(tree, names, prob=0.90, diagnostics=diagnostics)
    verdicts = _verdicts(tree)

    # the given tables first, before any work on them
    lineup_table = None if lineups is None else _check_lineups(lineups, athletes, sources)
    flags = None if features is None else _check_features(features, athletes, sources)
    design = None if design is None else _check_design(design, sources)
    rank_part = _ranks(tree, ranks, athletes, verdicts, sources)
    ppc = _ppc(tree)
    body = [
        _header(tree, spec, athletes, sources),
        _glance(gate, tree, rank_part, lineup_table, ppc),
        _diagnostics_section(gate),
        _cohort_section(tree, summary, verdicts, per_athlete, athletes),
        rank_part["html"],
        _lineups_section(lineup_table, verdicts, sources),
        ppc["html"],
        _design_section(design, spec),
        _cleaning_section(features, flags, athletes, spec, sources),
    ]
    title = f"rowbayes report: {name}"
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


# --- pieces -----------------------------------------------------------------------------------


def _png(fig, tight: bool = True) -> str:
    """A matplotlib figure as an ``<img>`` data URI (the figure is closed)."""
    plt = _pyplot()
    if tight:
        fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _img(uri: str, alt: str) -> str:
    return f'<img src="{uri}" alt="{escape(alt)}">'


def _fmt(x, digits: int = 3) -> str:
    x = float(x)
    return "–" if not np.isfinite(x) else f"{x:.{digits}g}"


def _section(key: str, *parts: str) -> str:
    head = f'<section id="{key}">\n<h2>{escape(REPORT_SECTIONS[key])}</h2>\n'
    return head + "\n".join(parts) + "\n</section>"


def _para(text: str, cls: str = "") -> str:
    attr = f' class="{cls}"' if cls else ""
    return f"<p{attr}>{escape(text)}</p>"


def _list(items) -> str:
    return "<ul>" + "".join(f"<li>{escape(str(i))}</li>" for i in items) + "</ul>"


def _table(header, rows) -> str:
    """``rows`` of already escaped cells: strings, or (html, css class) pairs; no header row
    when ``header`` is None."""
    out = ["<table>"]
    if header is not None:
        head = "".join(f"<th>{escape(h)}</th>" for h in header)
        out.append(f"<thead><tr>{head}</tr></thead>")
    out.append("<tbody>")
    for row in rows:
        cells = []
        for cell in row:
            html, cls = cell if isinstance(cell, tuple) else (cell, "")
            cells.append(f'<td class="{cls}">{html}</td>' if cls else f"<td>{html}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _badge(verdict: str) -> str:
    return f'<span class="badge">{escape(_BADGE.get(verdict, verdict or "no verdict"))}</span>'


def _verdict_cell(html: str, verdict: str, reason: str = "") -> tuple[str, str]:
    cls = "flag" if verdict in NOT_MEASURED else ""
    title = f' title="{escape(reason)}"' if reason else ""
    return f"<span{title}>{html} {_badge(verdict)}</span>" if verdict else html, cls


def _verdicts(tree) -> pd.DataFrame:
    """The file's ``identifiability`` group as rows (parameter, athlete, verdict, reason)."""
    cols = ["parameter", "athlete", "verdict", "reason"]
    if "identifiability" not in tree.children:
        return pd.DataFrame(columns=cols)
    v = tree["identifiability"].to_dataset().to_dataframe().reset_index()
    if "reason" not in v:
        v["reason"] = ""
    v = v[[c for c in cols if c in v]].astype(str)
    return v


def _verdict_of(verdicts: pd.DataFrame, parameter: str, athlete: str) -> tuple[str, str]:
    hit = verdicts[(verdicts.parameter == parameter) & (verdicts.athlete == athlete)]
    if hit.empty:
        return "", ""
    return str(hit.verdict.iloc[0]), str(hit.reason.iloc[0])


# --- header and the short version -------------------------------------------------------------


def _header(tree, spec, athletes, sources) -> str:
    attrs = tree.attrs
    obs = tree["observed_data"].to_dataset() if "observed_data" in tree.children else None
    strokes = int(obs.sizes.get("stroke", 0)) if obs is not None else 0
    facts = [
        ("posterior file", sources.get("posterior", "")),
        ("model", f"{spec.name} (preset {spec.preset})"),
        ("features observed", ", ".join(spec.features)),
        ("method", f"{attrs.get('method', '?')}"),
        ("athletes", f"{len(athletes)}"),
        ("strokes", f"{strokes}"),
        ("fitted", f"{attrs.get('created', '?')} (rowbayes {attrs.get('rowbayes_version', '?')})"),
        ("report made", f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC"),
    ]
    rows = [[f"<strong>{escape(k)}</strong>", escape(str(v))] for k, v in facts]
    nav = "".join(
        f'<a href="#{k}">{escape(v.split(":")[0])}</a>' for k, v in REPORT_SECTIONS.items()
    )
    return f"<h1>rowbayes report</h1>\n{_table(None, rows)}\n<nav>{nav}</nav>"


def _glance(gate, tree, rank_part, lineup_table, ppc) -> str:
    from ..infer import format_gate, not_measured

    items = []
    if not gate.checked:
        items.append(("warn", format_gate(gate)))
    elif gate.passed:
        items.append(("pass", "The diagnostics gate passed: the sampler explored the posterior."))
    else:
        items.append(
            (
                "fail",
                f"The diagnostics gate FAILED ({len(gate.problems)} problems): the posterior is "
                "not trustworthy yet. Rerun the fit as the diagnostics section says before "
                "acting on any number below.",
            )
        )
    for line in not_measured(tree):
        items.append(("warn", line))
    items.extend(("", line) for line in rank_part["glance"])
    if lineup_table is not None and len(lineup_table):
        best = lineup_table.iloc[0]
        seats = " - ".join(str(best[c]) for c in _seat_columns(lineup_table))
        items.append(
            (
                "",
                f"Least expected 2000 m time: {seats} ({_fmt(best.expected_time_s, 5)} s, "
                f"P(best) {_fmt(best.p_best, 2)}).",
            )
        )
    items.extend(("warn", line) for line in ppc["glance"])
    boxes = "\n".join(f'<div class="box {cls}">{escape(text)}</div>' for cls, text in items)
    return _section("glance", boxes)


# --- diagnostics ------------------------------------------------------------------------------


def _diagnostics_section(gate) -> str:
    from ..infer import format_gate

    text = format_gate(gate)
    if not gate.checked:
        return _section(
            "diagnostics",
            f'<div class="box warn">{escape(text)}</div>',
            _para(
                "The convergence checks apply to MCMC draws only; this posterior is an "
                "approximation. For checked numbers, refit with rowbayes fit --method nuts."
            ),
        )
    checks = [
        (
            "R-hat (do the chains agree?)",
            f"largest {_fmt(gate.max_rhat, 4)}",
            f"at most {gate.rhat_max:g}",
            gate.max_rhat <= gate.rhat_max,
        ),
        (
            "bulk effective draws (enough for means?)",
            f"smallest {_fmt(gate.min_ess_bulk, 4)}",
            f"at least {gate.ess_min:g}",
            gate.min_ess_bulk >= gate.ess_min,
        ),
        (
            "tail effective draws (enough for intervals?)",
            f"smallest {_fmt(gate.min_ess_tail, 4)}",
            f"at least {gate.ess_min:g}",
            gate.min_ess_tail >= gate.ess_min,
        ),
        (
            "divergent transitions (did the sampler break down?)",
            f"{gate.n_divergent}",
            "none",
            gate.n_divergent == 0,
        ),
    ]
    if gate.bfmi:
        checks.append(
            (
                "BFMI (energy exploration, per chain)",
                f"smallest {_fmt(min(gate.bfmi), 3)}",
                f"at least {gate.bfmi_min:g}",
                min(gate.bfmi) >= gate.bfmi_min,
            )
        )
    rows = [
        [
            escape(what),
            escape(value),
            escape(limit),
            ('<span class="ok">passed</span>', "")
            if ok
            else ('<span class="bad">FAILED</span>', "flag"),
        ]
        for what, value, limit, ok in checks
    ]
    if gate.passed:
        banner = (
            f'<div class="box pass">Passed ({escape(gate.method)}, {gate.num_chains} chains × '
            f"{gate.num_draws} draws): the numbers below can be read.</div>"
        )
    else:
        banner = (
            '<div class="box fail"><strong>FAILED</strong>: the posterior is not trustworthy '
            f"yet ({escape(gate.method)}, {gate.num_chains} chains × {gate.num_draws} draws). "
            "Do not act on the estimates, ranks or lineups below until a rerun passes.</div>"
        )
    parts = [banner, _table(["check", "this fit", "needed", "result"], rows)]
    if gate.problems:
        shown = _SHOWN_PROBLEMS
        parts += ["<h3>What failed</h3>", _list(gate.problems[:shown])]
        if len(gate.problems) > shown:
            parts.append(
                f"<details><summary>{len(gate.problems) - shown} more</summary>"
                + _list(gate.problems[shown:])
                + "</details>"
            )
    if gate.advice:
        parts += ["<h3>What to do</h3>", _list(gate.advice)]
    if gate.notes:
        parts += ["<h3>Notes</h3>", _list(gate.notes)]
    parts.append(
        f"<details><summary>as rowbayes fit prints it</summary><pre>{escape(text)}</pre></details>"
    )
    return _section("diagnostics", *parts)


# --- the cohort -------------------------------------------------------------------------------


def _cohort_section(tree, summary, verdicts, per_athlete, athletes) -> str:
    from ..infer import not_measured

    obs = tree["observed_data"].to_dataset() if "observed_data" in tree.children else None
    counts = {}
    if obs is not None and "stroke_athlete" in obs.coords:
        counts = pd.Series(obs["stroke_athlete"].values.astype(str)).value_counts().to_dict()
    rows = []
    s = summary[summary.athlete.astype(str) != ""]
    for a in athletes:
        row = [escape(a), (str(counts.get(a, "–")), "num")]
        for p in per_athlete:
            hit = s[(s.parameter == p) & (s.athlete.astype(str) == a)]
            if hit.empty:
                row.append("–")
                continue
            h = hit.iloc[0]
            value = (
                f'{escape(_fmt(h["mean"]))} <span class="ci">'
                f"[{escape(_fmt(h.q05))}, {escape(_fmt(h.q95))}]</span>"
            )
            verdict, reason = _verdict_of(verdicts, p, a)
            row.append(_verdict_cell(value, verdict, reason))
        rows.append(row)
    header = ["athlete", "strokes", *(_LABELS.get(p, p) for p in per_athlete)]
    legend = _list(VERDICT_WORDS[v] for v in VERDICT_WORDS)
    flagged = not_measured(tree)
    parts = [
        _para(
            "Each cell: the posterior mean and, in brackets, the 90 % interval (the athlete's "
            "value lies there with 90 % probability under the model), and the verdict: how much "
            "the athlete's own strokes told. Red cells are not measurements."
        ),
        legend,
    ]
    if flagged:
        parts.append(
            '<div class="box warn"><strong>Not measured by these sensors:</strong>'
            + _list(flagged)
            + "</div>"
        )
    elif verdicts.empty:
        parts.append(
            '<div class="box warn">The file holds no identifiability verdicts: whether the '
            "sensors measure each parameter is not known here.</div>"
        )
    parts.append(_table(header, rows))
    reasons = verdicts[verdicts.verdict.isin(NOT_MEASURED)]
    if not reasons.empty:
        parts.append(
            "<details><summary>why each red cell is not a measurement</summary>"
            + _table(
                ["parameter", "athlete", "verdict", "reason"],
                [
                    [
                        escape(r.parameter),
                        escape(r.athlete),
                        escape(r.verdict.upper()),
                        escape(r.reason),
                    ]
                    for r in reasons.itertuples()
                ],
            )
            + "</details>"
        )
    pop = summary[summary.athlete.astype(str) == ""]
    if not pop.empty:
        rows = []
        for r in pop.itertuples():
            # a population location or scale of a parameter the athletes' strokes do not
            # measure is the prior's too
            base = r.parameter.removesuffix("_loc").removesuffix("_scale")
            bad = verdicts[(verdicts.parameter == base) & verdicts.verdict.isin(NOT_MEASURED)]
            cell = escape(r.parameter + (f"[{r.element}]" if r.element else ""))
            if not bad.empty:
                n = len(verdicts[verdicts.parameter == base])
                label = f"{base}: not measured for {bad.athlete.nunique()}/{n} athletes"
                cell = (f'{cell} <span class="badge">{escape(label)}</span>', "flag")
            rows.append(
                [
                    cell,
                    (escape(_fmt(r.mean)), "num"),
                    escape(f"[{_fmt(r.q05)}, {_fmt(r.q95)}]"),
                ]
            )
        parts.append(
            "<details><summary>population level: the cohort the athletes are drawn from (on "
            "each parameter's sampling scale: log, logit or linear)</summary>"
            + _table(["parameter", "mean", "90 % interval"], rows)
            + "</details>"
        )
    parts.append("<h3>Forest plot of the per-athlete parameters</h3>")
    parts.append(
        _para(
            "Posterior mean (circle), 50 % (thick) and 90 % (thin) intervals per athlete "
            "(ArviZ plot_forest). Athletes whose value is not measured are labelled PRIOR or "
            "FRAGILE and the panel's title says how many."
        )
    )
    for p in per_athlete:
        parts.append(_img(_forest(tree, p, verdicts), f"forest plot of {p} per athlete"))
    return _section("cohort", *parts)


def _forest(tree, parameter: str, verdicts: pd.DataFrame) -> str:
    """ArviZ's forest plot of one per-athlete parameter, the athletes labelled with the
    verdicts that say their value is not measured."""
    import arviz_plots
    import xarray as xr

    da = tree["posterior"].to_dataset()[parameter]
    labels = []
    flagged = 0
    for a in da["athlete"].values:
        verdict, _ = _verdict_of(verdicts, parameter, str(a))
        if verdict in NOT_MEASURED:
            flagged += 1
            labels.append(f"{a} ({verdict.upper()})")
        else:
            labels.append(str(a))
    label = _LABELS.get(parameter, parameter)
    ds = xr.Dataset({label: da.assign_coords(athlete=labels)})
    _pyplot()
    with warnings.catch_warnings():
        # arviz-plots 1.3 calls the deprecated Dataset.to_array inside plot_forest
        warnings.filterwarnings("ignore", "Dataset.to_array is deprecated", FutureWarning)
        pc = arviz_plots.plot_forest(
            xr.DataTree.from_dict({"posterior": ds}),
            combined=True,
            point_estimate="mean",
            ci_kind="eti",
            ci_probs=(0.5, 0.9),
            labels=["athlete"],
            backend="matplotlib",
            figure_kwargs={"figsize": (7.5, 0.9 + 0.32 * len(labels))},
        )
    fig = pc.get_viz("figure")
    n = len(labels)
    title = f"{label}: not measured for {flagged}/{n} athletes" if flagged else label
    fig.suptitle(title, fontsize=10, color="#b3261e" if flagged else "black")
    return _png(fig, tight=False)


# --- ranks ------------------------------------------------------------------------------------


def _ranks(tree, ranks, athletes, verdicts, sources) -> dict:
    """The ranks section: from ``rowbayes rank``'s tables, or ranked here on the default
    metric. Returns its html and the lines for the summary at the top."""
    from ..decide import Ranking, rank_table, rankability_reading

    if ranks is None:
        try:
            result = rank_table(tree, source=sources.get("posterior"))
        except InputError as err:  # a posterior rank refuses: the report says why, not fails
            line = f"Not ranked: {err}"
            return {"html": _section("ranks", _para(line)), "glance": [line]}
        ranking, table = result.ranking, result.table
        m = result.metric
        where = (
            f"Ranked here from the posterior on the default metric: {m.description} "
            f"[{m.unit}], better = {m.better}; rank 1 is the best. (rowbayes rank makes other "
            "rankings; pass its table with --ranks.)"
        )
        notes = list(result.notes)
        reading = rankability_reading(ranking.rankability)
        label = f"{m.name} [{m.unit}]"
    else:
        table, pairwise = ranks
        extra = sorted(set(table["athlete_id"].astype(str)) - set(athletes)) if len(table) else []
        if "athlete_id" in table.columns and extra:
            raise InputError(
                f"ranks athletes the posterior does not hold ({', '.join(extra[:3])})",
                path=sources.get("ranks"),
                fix="give the ranks made from this posterior file",
            )
        lower = _lower_is_better(table, sources.get("ranks"))
        ranking = Ranking.from_tables(
            table,
            pairwise,
            lower,
            source=sources.get("ranks"),
            pairwise_source=sources.get("pairwise"),
        )
        where = (
            f"From {sources.get('ranks', 'the ranks table')} (rowbayes rank); rank 1 is the "
            "best. The table does not store the metric's name or direction: the direction "
            f"shown ({'lower' if lower else 'higher'} is better) is read from how the "
            "expected ranks follow the metric's means."
        )
        notes = []
        reading = "rankability: not stored in the ranks tables (rowbayes rank prints it)"
        label = "metric (see the ranks table)"
    flagged = int(table.get("verdict", pd.Series(dtype=str)).isin(NOT_MEASURED).sum())
    if ranks is not None and flagged:
        notes.append(
            f"NOTE: for {flagged}/{len(table)} athletes the ranks' verdict is prior or fragile: "
            "the metric rests on parameters the sensors do not measure, so their ranks are the "
            "prior's, not the athletes'"
        )
    best = ranking.best_set
    best_line = (
        f"90 % set for rank 1: {len(best)} of {ranking.n} athletes ({', '.join(best)}): "
        "the fewest athletes whose chances of being the best add up to 90 %."
    )
    top = [c for c in table.columns if c.startswith("p_top") and not c.endswith("_mcse")]
    rows = []
    for r in table.itertuples(index=False):
        verdict = str(getattr(r, "verdict", "") or "")
        verdict = "" if verdict == "nan" else verdict
        cells = [
            escape(str(r.athlete_id)),
            escape(f"{_fmt(r.metric_mean)} [{_fmt(r.metric_lo90)}, {_fmt(r.metric_hi90)}]"),
            escape(f"{_fmt(r.expected_rank)} ({int(r.rank_lo90)}–{int(r.rank_hi90)})"),
            (escape(_fmt(r.p_rank_1, 2)), "num"),
            *[(escape(_fmt(getattr(r, c), 2)), "num") for c in top],
            (escape(_fmt(r.sucra, 2)), "num"),
            _verdict_cell("", verdict) if verdict else "",
        ]
        rows.append(cells)
    header = ["athlete", "metric mean [90 % interval]", "expected rank (90 % interval)"]
    header += ["P(rank 1)", *(c.replace("p_top", "P(top ") + ")" for c in top), "SUCRA"]
    header += ["verdict of what the metric rests on"]
    parts = [_para(where)]
    parts += [f'<div class="box warn">{escape(n)}</div>' for n in notes]
    parts += [_para(reading), _para(best_line), _table(header, rows)]
    parts.append(
        _para(
            "SUCRA: 1 = surely the best, 0 = surely the worst. A red verdict marks an athlete "
            "whose rank rests on parameters the sensors do not measure."
        )
    )
    parts += [
        "<h3>Rank probabilities</h3>",
        _img(_png(rank_heatmap(ranking)), "heat map of P(rank = k) per athlete"),
        "<h3>The metric per athlete</h3>",
        _img(_png(metric_forest(ranking, label)), "forest plot of the ranking metric"),
        "<h3>Who beats whom</h3>",
        _img(_png(pairwise_matrix(ranking)), "P(row athlete better than column athlete)"),
    ]
    glance = [best_line, *(n for n in notes if n.startswith("NOTE"))]
    return {"html": _section("ranks", *parts), "glance": glance}


def _lower_is_better(table: pd.DataFrame, source) -> bool:
    """The direction of a ranks table's metric, which the table does not store: lower is
    better when the expected ranks rise with the metric's means (their rank correlation),
    higher when they fall. A table that cannot tell is refused."""
    need = [c for c in ("metric_mean", "expected_rank") if c not in table.columns]
    if need:
        raise InputError(
            f"not a ranks table: no column {need[0]}",
            path=source,
            fix="give the table `rowbayes rank` wrote",
        )
    m = pd.to_numeric(table["metric_mean"], errors="coerce")
    r = pd.to_numeric(table["expected_rank"], errors="coerce")
    rho = m.rank().corr(r.rank()) if len(table) > 1 else 1.0
    if not np.isfinite(rho) or rho == 0:
        if len(table) > 1 and np.ptp(m.to_numpy(float)) == 0:
            return True  # one value for all: the direction changes nothing shown
        raise InputError(
            "the metric's direction cannot be read from the table (its means do not follow "
            "the expected ranks)",
            path=source,
            fix="rank again with rowbayes rank, or leave --ranks out to rank here",
        )
    return bool(rho > 0)


# --- lineups ----------------------------------------------------------------------------------


def _seat_columns(table: pd.DataFrame) -> list[str]:
    seats = [c for c in table.columns if c.startswith("seat_") and c[5:].isdigit()]
    return sorted(seats, key=lambda c: int(c[5:]))


def _check_lineups(table: pd.DataFrame, athletes, sources) -> pd.DataFrame:
    source = sources.get("lineups")
    fix = "give the table `rowbayes lineup` wrote"
    need = ["expected_time_s", "time_lo90_s", "time_hi90_s", "p_best", "p_best_mcse"]
    need += ["expected_regret_s"]
    missing = [c for c in need if c not in table.columns]
    if missing or not _seat_columns(table):
        what = missing[0] if missing else "seat_1"
        raise InputError(f"not a lineups table: no column {what}", path=source, fix=fix)
    if table.empty:
        raise InputError("the lineups table has no lineups", path=source, fix=fix)
    for col in need:
        if col.endswith("_mcse"):  # NaN where no MCSE was claimed
            continue
        bad = ~np.isfinite(pd.to_numeric(table[col], errors="coerce").to_numpy(float))
        if bad.any():
            row = int(np.argmax(bad))
            raise InputError(f"data row {row + 1}: not a number", path=source, column=col)
    seats = table[_seat_columns(table)].astype(str)
    extra = sorted(set(seats.to_numpy().ravel()) - set(athletes))
    if extra:
        raise InputError(
            f"lineups seat athletes the posterior does not hold ({', '.join(extra[:3])})",
            path=source,
            fix="give the lineups made from this posterior file",
        )
    return table.assign(**{c: seats[c] for c in seats.columns})


def _lineups_section(table, verdicts, sources) -> str:
    if table is None:
        return _section(
            "lineups",
            _para(
                "Not part of this report: no lineups table was given. Make one with "
                "rowbayes lineup POSTERIOR --boat 8+ --out lineups.csv (docs/decisions.md) and "
                "pass it with --lineups lineups.csv."
            ),
        )
    seats = _seat_columns(table)
    rows = []
    for r in table.itertuples(index=False):
        crew = " – ".join(escape(str(getattr(r, s))) for s in seats)
        rows.append(
            [
                escape(str(getattr(r, "rank", ""))),
                crew,
                (escape(_fmt(r.expected_time_s, 5)), "num"),
                escape(f"[{_fmt(r.time_lo90_s, 5)}, {_fmt(r.time_hi90_s, 5)}]"),
                (escape(f"{_fmt(r.p_best, 2)} ± {_fmt(r.p_best_mcse, 1)}"), "num"),
                (escape(_fmt(r.expected_regret_s, 3)), "num"),
            ]
        )
    header = ["rank", "seats, bow to stroke", "expected 2000 m time [s]", "90 % interval [s]"]
    header += ["P(best) ± MCSE", "expected regret [s]"]
    rowing = set(table[seats].to_numpy().ravel())
    flagged = verdicts[verdicts.verdict.isin(NOT_MEASURED) & verdicts.athlete.isin(rowing)]
    parts = [
        _para(
            f"From {sources.get('lineups', 'the lineups table')} (rowbayes lineup), least "
            "expected time first. P(best) is the chance that the lineup is the fastest of the "
            "lineups evaluated; the expected regret is the time it loses on average to each "
            "draw's fastest. The most probable best and the best on average can differ."
        ),
        _table(header, rows),
    ]
    if not flagged.empty:
        params = ", ".join(sorted(set(flagged.parameter)))
        parts.append(
            f'<div class="box warn">The predicted times rest on {escape(params)}, which the '
            f"sensors do not measure for {flagged.athlete.nunique()} of these athletes "
            "(verdict prior or fragile): differences that come from them are the prior's.</div>"
        )
    parts.append(_img(_png(lineup_bars(table)), "P(best) per lineup"))
    return _section("lineups", *parts)


# --- predictive checks ------------------------------------------------------------------------


def _ppc(tree) -> dict:
    """Posterior predictive checks against the measured strokes: the coverage table of
    :func:`rowbayes.infer.predictive_checks` and ArviZ's plot_ppc_dist per feature."""
    from ..infer import predictive_checks

    if "posterior_predictive" not in tree.children or "observed_data" not in tree.children:
        html = _section(
            "ppc",
            _para(
                "Not available: the posterior file has no posterior_predictive group (rowbayes "
                "fit writes one for NUTS fits)."
            ),
        )
        return {"html": html, "glance": []}
    obs_ds = tree["observed_data"].to_dataset()
    held = "holdout" in obs_ds and bool(obs_ds["holdout"].values.astype(bool).any())
    checks = predictive_checks(tree)
    rows, outside = [], []
    for r in checks.itertuples(index=False):
        n = int(r.n)
        if n == 0:
            rows.append([escape(str(r.feature)), ("0", "num"), "no measured value", "", ""])
            continue
        ok = r.coverage_lo <= r.coverage <= r.coverage_hi
        if not ok:
            outside.append(str(r.feature))
        rows.append(
            [
                escape(str(r.feature)),
                (str(n), "num"),
                (escape(f"{100 * r.coverage:.0f} %"), "num"),
                escape(f"{100 * r.coverage_lo:.0f}–{100 * r.coverage_hi:.0f} %"),
                ('<span class="ok">as expected</span>', "")
                if ok
                else ('<span class="bad">outside</span>', "flag"),
            ]
        )
    which = (
        "the strokes held out of the fit"
        if held
        else "the strokes the model was fitted to (in-sample: optimistic; rowbayes fit "
        "--holdout-every K checks on strokes the fit did not see)"
    )
    parts = [
        _para(
            f"Replicated strokes from the fitted model against {which}. If the model "
            "describes the strokes, about 90 % of the measured values fall inside their own "
            "90 % predictive interval."
        ),
        _table(
            ["feature", "measured values", "inside the 90 % interval", "expected range", ""],
            rows,
        ),
    ]
    figure = _ppc_figure(tree, held)
    if figure:
        parts += [
            _para(
                "Distribution of each feature: measured strokes (black) and 50 replicated "
                "data sets (blue), from ArviZ plot_ppc_dist."
            ),
            _img(figure, "posterior predictive distributions against the measured strokes"),
        ]
    glance = []
    if outside:
        glance.append(
            "The model does not reproduce the measured "
            f"{', '.join(outside)} (predictive coverage outside its expected range)."
        )
    return {"html": _section("ppc", *parts), "glance": glance}


def _ppc_figure(tree, held: bool) -> str | None:
    """plot_ppc_dist of every feature with at least two measured values (one variable per
    feature, the strokes without a measured value left out)."""
    import arviz_plots
    import xarray as xr

    obs_ds = tree["observed_data"].to_dataset()
    obs = obs_ds["obs"].values
    pp = tree["posterior_predictive"].to_dataset()["obs"].values
    rows = obs_ds["holdout"].values.astype(bool) if held else np.ones(obs.shape[0], bool)
    predictive, observed = {}, {}
    for j, name in enumerate(obs_ds["feature"].values):
        ok = rows & np.isfinite(obs[:, j]) & np.isfinite(pp[:, :, :, j]).all(axis=(0, 1))
        if ok.sum() < 2:
            continue
        dim = f"stroke_{j}"
        predictive[str(name)] = (("chain", "draw", dim), pp[:, :, ok, j])
        observed[str(name)] = ((dim,), obs[ok, j])
    if not predictive:
        return None
    dt = xr.DataTree.from_dict(
        {
            "posterior_predictive": xr.Dataset(predictive),
            "observed_data": xr.Dataset(observed),
        }
    )
    _pyplot()
    cols = min(len(predictive), 3)
    rows = -(-len(predictive) // cols)
    pc = arviz_plots.plot_ppc_dist(
        dt,
        kind="kde",
        num_samples=50,
        backend="matplotlib",
        col_wrap=cols,
        figure_kwargs={"figsize": (3.6 * cols, 2.6 * rows)},
    )
    return _png(pc.get_viz("figure"), tight=False)


# --- data cleaning ----------------------------------------------------------------------------


def _check_features(features: pd.DataFrame, athletes, sources) -> np.ndarray:
    """The quality flags of a features table from ``rowbayes analyze`` [stroke], or an
    InputError: it must have the identifiers and flags and share athletes with the posterior."""
    source = sources.get("features")
    need = [c for c in ("athlete_id", "session_id", "quality") if c not in features.columns]
    if need:
        raise InputError(
            f"not a features table from rowbayes analyze: no column {need[0]}",
            path=source,
            fix="give the table rowbayes analyze wrote",
        )
    q = pd.to_numeric(features["quality"], errors="coerce")
    bad = (q.isna() | (q < 0) | (q != q.round())).to_numpy()
    if bad.any():
        raise InputError(
            f"data row {int(np.argmax(bad)) + 1}: the quality flags are not a whole number",
            path=source,
            column="quality",
        )
    if not set(features["athlete_id"].astype(str)) & set(athletes):
        raise InputError(
            "the features table shares no athlete with the posterior",
            path=source,
            fix="give the table the posterior was fitted to",
        )
    return q.astype(np.int64).to_numpy()


def _cleaning_section(features, q, athletes, spec, sources) -> str:
    from ..strokes import QUALITY_FLAGS

    if features is None:
        return _section(
            "cleaning",
            _para(
                "Not available: no features table was given. Pass the table rowbayes analyze "
                "wrote (--features features.csv) to see, per file, how many strokes were "
                "flagged and why."
            ),
        )
    source = sources.get("features")
    ids = features["athlete_id"].astype(str)
    model_features = [f for f in spec.features if f in features.columns]
    values = features[model_features].apply(pd.to_numeric, errors="coerce")
    missing_any = values.isna().any(axis=1).to_numpy() if model_features else np.zeros(len(q), bool)
    rows = []
    frame = pd.DataFrame({"file": features["session_id"].astype(str), "athlete": ids})
    for (session, athlete), i in frame.groupby(["file", "athlete"], sort=True).indices.items():
        flags = q[i]
        cells = [
            escape(session),
            escape(athlete) + ("" if athlete in athletes else " (not in the posterior)"),
            (str(len(i)), "num"),
            (str(int((flags == 0).sum())), "num"),
        ]
        for bit in QUALITY_FLAGS.values():
            n = int((flags & bit != 0).sum())
            cells.append((str(n), "num flag" if n else "num"))
        cells.append((str(int(missing_any[i].sum())), "num"))
        rows.append(cells)
    header = ["file (session)", "athlete", "strokes", "clean"]
    header += [_FLAG_WORDS.get(k, k) for k in QUALITY_FLAGS]
    header += ["missing a model feature"]
    parts = [
        _para(
            f"From {source or 'the features table'} (rowbayes analyze), one row per file. A "
            "stroke can carry several flags. Flagged strokes stay in the table and in the fit: "
            "the fit uses every stroke with a stroke rate and at least one of the model's "
            f"features ({', '.join(spec.features)}), and leaves a missing value out."
        ),
        _table(header, rows),
        _para(
            "Not in the table: what the readers repaired inside a file (interpolated samples, "
            "dropped duplicate timestamps, split segments); rowbayes analyze prints those "
            "counts when it runs.",
            "small",
        ),
    ]
    return _section("cleaning", *parts)


# --- design study -----------------------------------------------------------------------------


def _check_design(design: pd.DataFrame, sources) -> pd.DataFrame:
    """The design study's table, or an InputError naming the file: it must have
    :data:`DESIGN_COLUMNS`, a known verdict and a finite sd ratio in every row."""
    name = sources.get("design", "design table")
    missing = [c for c in DESIGN_COLUMNS if c not in design.columns]
    if missing:
        raise InputError(
            f"not a `rowbayes design identifiability` table: no column {missing[0]}",
            path=name,
            fix="give the folder that `rowbayes design identifiability --out` wrote",
        )
    for c in ("sd_ratio", "sd_ratio_q10", "sd_ratio_q90"):
        values = pd.to_numeric(design[c], errors="coerce")
        bad = np.flatnonzero(~np.isfinite(values.to_numpy(float)))
        if bad.size:
            raise InputError(f"row {bad[0] + 1}, column {c}: not a number", path=name)
    unknown = sorted(set(design.verdict.astype(str)) - set(VERDICT_WORDS))
    if unknown:
        raise InputError(f"unknown verdict {unknown[0]!r} in column verdict", path=name)
    return design


def _design_section(design: pd.DataFrame | None, spec) -> str:
    """Per sensor set and parameter: the design study's verdict and predicted posterior sd
    over the prior's (10–90 % over its design points), with the study's bar figure."""
    if design is None:
        return _section(
            "design",
            _para(
                "No design study given. `rowbayes design identifiability --model CONFIG "
                "--table FEATURES --out DIR`, then `--design DIR` here, says what each sensor "
                "set (hull IMU, + GPS, + oarlock power, a phone) can identify before the next "
                "session is recorded.",
                "small",
            ),
        )
    from ._design import sd_ratio_figure

    rows = []
    for r in design.itertuples():
        verdict = str(r.verdict)
        ratio = (
            f"{_fmt(r.sd_ratio, 2)} "
            f'<span class="ci">[{_fmt(r.sd_ratio_q10, 2)}, {_fmt(r.sd_ratio_q90, 2)}]</span>'
        )
        half = getattr(r, "strokes_for_half", np.nan)
        rows.append(
            [
                escape(str(r.sensors)),
                escape(_LABELS.get(str(r.parameter), str(r.parameter))),
                (_badge(verdict), "flag" if verdict in NOT_MEASURED else ""),
                (ratio, "flag" if verdict in NOT_MEASURED else "num"),
                (escape(_fmt(half, 3)) if pd.notna(half) else "never (≤ 10 000)", "num"),
                escape(str(getattr(r, "reason", "") or "")),
            ]
        )
    header = ["sensors", "parameter", "verdict", "predicted sd / prior sd [10–90 %]"]
    header += ["strokes per athlete to halve the prior sd", "why"]
    fig = sd_ratio_figure(design)
    return _section(
        "design",
        _para(
            f"Before any fit: what each sensor set can tell about {spec.name}'s parameters, "
            "from the simulator's sensitivities, the stroke noise and the error budget "
            "(linearised; rowbayes design identifiability). A ratio near 1 means the data "
            "leave the prior as it was: such a parameter is not measured by that sensor set, "
            "however many strokes are recorded."
        ),
        _table(header, rows),
        _img(_png(fig), "predicted posterior sd over the prior's per parameter and sensor set"),
    )
