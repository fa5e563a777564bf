"""``rowbayes report`` (issue 22): one self-contained HTML file a coach can read, checked as a
file (no network reference, every image a valid embedded PNG/SVG, verdicts shown, user text
escaped, bad inputs refused) and in a real headless browser (Debian's ``chromium``).

No MCMC here: the posterior is built the way ``rowbayes fit`` writes it, from synthetic draws
(as tests/test_rank.py does) over the real strokes of three athletes of
tests/data/misspecified_cohort, with α and β marked ``prior`` as the hull-IMU fit finds them.
"""

import base64
import binascii
import io
import json
import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from html import escape, unescape
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from PIL import Image

from rowbayes.cli import main
from rowbayes.decide import Ranking, rank_probabilities
from rowbayes.infer import check_convergence, load_model_spec, save_datatree
from rowbayes.infer._posterior import to_datatree_from_samples
from rowbayes.report import REPORT_SECTIONS

MODEL = "models/seed_hull_imu.toml"
COHORT = Path(__file__).parent / "data" / "misspecified_cohort" / "features.csv"
PARAMS = ("alpha", "beta", "recovery_blend", "thrust_scale", "drive_fraction")
# athlete ids as a features table may hold them: markup characters must come out as text
IDS = {"M01": "M01", "M02": "M<02>", "M03": "M03&co"}
CHAINS, DRAWS = 4, 300


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A posterior file (gate passing), its features table, and the tables ``rowbayes rank``
    and ``rowbayes lineup`` write for it."""
    root = tmp_path_factory.mktemp("report")
    table = pd.read_csv(COHORT, dtype={"athlete_id": str})
    table = table[table.athlete_id.isin(IDS)].groupby("athlete_id").head(8)
    table = table.assign(athlete_id=table.athlete_id.map(IDS)).reset_index(drop=True)
    features = root / "features.csv"
    table.to_csv(features, index=False)

    spec = load_model_spec(MODEL)
    ids = list(IDS.values())
    n = len(ids)
    rng = np.random.default_rng(4)
    shape = (CHAINS, DRAWS, n)
    samples = {
        "alpha": np.exp(0.8 + 0.5 * rng.standard_normal(shape)),
        "beta": np.exp(-1.9 + 0.3 * rng.standard_normal(shape)),
        "recovery_blend": np.array([0.3, 0.5, 0.7]) + 0.05 * rng.standard_normal(shape),
        "thrust_scale": np.exp(np.array([0.0, 0.03, -0.03]) + 0.01 * rng.standard_normal(shape)),
        "drive_fraction": 0.46 + 0.01 * rng.standard_normal(shape),
    }
    obs = table[list(spec.features)].to_numpy(float)
    spread = np.nanstd(obs, axis=0)
    pp = obs + spread * rng.standard_normal((CHAINS, DRAWS, *obs.shape))
    tree = to_datatree_from_samples(
        samples,
        athlete_ids=ids,
        feature_names=list(spec.features),
        obs=obs,
        stroke_athlete=table.athlete_id.map(ids.index).to_numpy(),
        method="nuts",
        sample_stats={
            "diverging": np.zeros((CHAINS, DRAWS), bool),
            "energy": rng.standard_normal((CHAINS, DRAWS)),
        },
        posterior_predictive={"obs": pp},
        config=spec.as_dict(),
        model_name=spec.name,
        dims={k: ["athlete"] for k in samples},
    )
    rows = []
    for p in PARAMS:
        for i, a in enumerate(ids):
            if p == "alpha" or (p == "beta" and i != 1):
                rows.append((p, a, "prior", f"posterior sd 0.9{i} of the prior's", 0.1 * i))
            elif p == "beta":
                rows.append((p, a, "fragile", "a feature bias moves it 1.4 posterior sd", 0.2))
            else:
                rows.append((p, a, "identified", "posterior sd 0.20 of the prior's", 5.0))
    v = pd.DataFrame(rows, columns=["parameter", "athlete", "verdict", "reason", "signal"])
    tree["identifiability"] = xr.Dataset.from_dataframe(v.set_index(["parameter", "athlete"]))
    gate = check_convergence(tree, list(PARAMS))
    assert gate.passed, gate.problems  # the fixture is meant to pass: see the failing variant
    post = root / "post&1.nc"  # a name that needs escaping in HTML
    save_datatree(tree, post)

    ranks = root / "ranks.csv"
    assert main(["rank", str(post), "--out", str(ranks)]) == 0
    lineups = root / "lineups.csv"
    assert main(["lineup", str(post), "--boat", "2x", "--top", "3", "--out", str(lineups)]) == 0
    design = root / "design"
    argv = ["design", "identifiability", "--model", MODEL, "--table", str(features)]
    assert main([*argv, "--sensors", "config,hull_imu_gps", "--out", str(design)]) == 0
    return {
        "root": root,
        "tree": tree,
        "post": post,
        "features": features,
        "ranks": ranks,
        "lineups": lineups,
        "design": design,
    }


@pytest.fixture(scope="module")
def full_report(files):
    """The report with every optional input given."""
    out = files["root"] / "full.html"
    args = ["report", str(files["post"]), "--ranks", str(files["ranks"])]
    args += ["--lineups", str(files["lineups"]), "--features", str(files["features"])]
    args += ["--design", str(files["design"])]
    assert main([*args, "--out", str(out)]) == 0
    return out


def _images(html: str) -> list[str]:
    return re.findall(r"<img\b[^>]*\bsrc=\"([^\"]*)\"", html)


def _decode_image(uri: str) -> str:
    """The format of a data-URI image after decoding it fully; raises if it is not a valid
    PNG or SVG."""
    m = re.fullmatch(r"data:image/(png|svg\+xml);base64,([A-Za-z0-9+/=]+)", uri)
    assert m, f"not a base64 PNG/SVG data URI: {uri[:60]}"
    raw = base64.b64decode(m.group(2), validate=True)
    if m.group(1) == "png":
        with Image.open(io.BytesIO(raw)) as im:
            im.verify()  # checksums of every chunk
        with Image.open(io.BytesIO(raw)) as im:
            im.load()
            assert im.format == "PNG" and min(im.size) > 10
        return "png"
    root = ET.fromstring(raw)
    assert root.tag.endswith("svg")
    return "svg"


def _cells(html: str, css: str) -> list[str]:
    return re.findall(rf'<td class="{css}">(.*?)</td>', html, flags=re.S)


# --- the file ---------------------------------------------------------------------------------


def test_the_report_is_one_file_that_loads_nothing(files, full_report):
    html = full_report.read_text(encoding="utf-8")
    # nothing else was written beside it (no PNG files, no temporary files left)
    assert sorted(p.name for p in files["root"].iterdir() if p.suffix == ".png") == []
    assert not [p for p in files["root"].iterdir() if p.name.endswith(".tmp")]
    assert not re.search(r"(src|href)\s*=\s*[\"']?\s*(https?:)?//", html, flags=re.I)
    assert "http://" not in html and "https://" not in html
    assert not re.search(r"<(script|link|iframe|object|embed)\b", html, flags=re.I)
    assert not re.search(r"url\(|@import", html)
    for key, heading in REPORT_SECTIONS.items():
        assert f'id="{key}"' in html
        assert f"<h2>{escape(heading)}</h2>" in html
    images = _images(html)
    # five parameter forests, heat map, metric forest, pairwise matrix, lineups, PPC, design
    assert len(images) == 11
    assert {_decode_image(uri) for uri in images} == {"png"}
    assert html.count("<img") == len(images)


def test_a_parameter_the_sensors_do_not_measure_is_flagged_wherever_it_is_shown(full_report):
    html = full_report.read_text(encoding="utf-8")
    flagged = _cells(html, "flag")
    # the cohort table: α for all three athletes, β for all three (prior, prior, fragile)
    cohort = [c for c in flagged if "not measured" in c and "[" in c]
    assert len(cohort) == 6
    assert sum("PRIOR · not measured" in c for c in cohort) == 5
    assert sum("FRAGILE · not measured" in c for c in cohort) == 1
    # the identified parameters are never flagged
    plain = re.findall(r"<td><span title=\"[^\"]*\">(.*?)</span></td>", html, flags=re.S)
    assert len(plain) == 9 and all("identified" in c for c in plain)
    # the summary at the top and the cohort section say why, in words
    assert "NOT MEASURED alpha: prior for 3/3 athletes" in html
    assert "NOT MEASURED beta: fragile/prior for 3/3 athletes" in html
    assert "PRIOR, not measured: the posterior is about the prior" in html
    # the ranks table: seconds lost rests on α and β, so every athlete's verdict is red
    ranks_part = html.split('id="ranks"')[1].split('id="lineups"')[0]
    assert len(_cells(ranks_part, "flag")) == 3
    assert escape("NOTE: for 3/3 athletes the ranks' verdict is prior or fragile") in ranks_part
    lineups_part = html.split('id="lineups"')[1].split('id="ppc"')[0]
    assert "which the sensors do not measure" in lineups_part


def test_every_user_string_is_escaped(files, full_report):
    html = full_report.read_text(encoding="utf-8")
    assert "M&lt;02&gt;" in html and "M03&amp;co" in html
    assert "M<02>" not in html and "M03&co" not in html
    assert "post&amp;1.nc" in html and "post&1.nc" not in html


def test_diagnostics_predictive_checks_and_cleaning_in_words(full_report):
    html = full_report.read_text(encoding="utf-8")
    diag = html.split('id="diagnostics"')[1].split('id="cohort"')[0]
    assert "Passed (nuts, 4 chains × 300 draws)" in diag
    assert diag.count(">passed<") == 5 and "FAILED" not in diag
    ppc = html.split('id="ppc"')[1].split("</section>")[0]
    assert "the strokes the model was fitted to" in ppc
    assert ppc.count("<tr>") == 1 + 5  # header and one row per observed feature
    cleaning = html.split('id="cleaning"')[1]
    # M01's first 8 strokes: 4 without a detected finish (quality 8), the others clean
    row = re.search(r"<td>M01_session</td><td>M01</td>(.*?)</tr>", cleaning).group(1)
    numbers = re.findall(r">(\d+)</td>", row)
    assert numbers == ["8", "4", "0", "0", "0", "4", "0"]


def test_without_optional_tables_the_report_ranks_here_and_says_what_is_missing(files, capsys):
    out = files["root"] / "bare.html"
    assert main(["report", str(files["post"]), "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().err
    html = out.read_text(encoding="utf-8")
    assert "Ranked here from the posterior on the default metric: seconds lost" in html
    assert "rankability" in html and "NOTE: seconds lost rests on alpha, beta" in html
    assert "Not part of this report: no lineups table was given" in html
    assert "Not available: no features table was given" in html
    assert len(_images(html)) == 9  # no lineup figure
    # the same ranks as the table rowbayes rank wrote
    ranks = pd.read_csv(files["ranks"], dtype={"athlete_id": str})
    for a, p in zip(ranks.athlete_id, ranks.p_rank_1, strict=True):
        a = a.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
        assert f"<td>{a}</td>" in html and f">{p:.2g}<" in html


def test_a_failed_gate_is_loud_and_says_what_to_do(files):
    tree = files["tree"].copy()
    stats = tree["sample_stats"].to_dataset()
    div = np.zeros((CHAINS, DRAWS), bool)
    div[0, :7] = True
    tree["sample_stats"] = stats.assign(diverging=(("chain", "draw"), div))
    post = files["root"] / "diverging.nc"
    save_datatree(tree, post)
    out = files["root"] / "diverging.html"
    assert main(["report", str(post), "--ranks", str(files["ranks"]), "--out", str(out)]) == 0
    html = out.read_text(encoding="utf-8")
    assert "The diagnostics gate FAILED" in html
    diag = html.split('id="diagnostics"')[1].split('id="cohort"')[0]
    assert "7 divergent transitions (0.6% of 1200 draws)" in diag and ">FAILED<" in diag
    assert "--target-accept 0.95" in diag  # what to do


def test_ranking_from_its_tables_is_the_ranking(tmp_path):
    draws = np.arange(4.0) + 1.5 * np.random.default_rng(0).standard_normal((2, 200, 4))
    for lower in (True, False):
        r = rank_probabilities(draws, ["a", "b", "c", "d"], lower_is_better=lower)
        table = r.table().sample(frac=1.0, random_state=1)  # row order does not matter
        back = Ranking.from_tables(table, r.pairwise_table(), lower)
        idx = [back.athletes.index(a) for a in r.athletes]
        np.testing.assert_allclose(back.rank_prob[idx], r.rank_prob)
        np.testing.assert_allclose(back.better[np.ix_(idx, idx)], r.better)
        np.testing.assert_allclose(back.metric_mean[idx], r.metric_mean)
        assert back.best_set == r.best_set
        with pytest.raises(ValueError, match="no rank draws"):
            back.p_top(2)
    with pytest.raises(Exception, match="no column p_rank_4"):
        Ranking.from_tables(r.table().drop(columns="p_rank_4"), r.pairwise_table(), True)
    with pytest.raises(Exception, match="no row for the pair"):
        Ranking.from_tables(r.table(), r.pairwise_table().iloc[1:], True)


# --- refusals ---------------------------------------------------------------------------------


def _bad_inputs(files, tmp):
    """(what, argv without --out, file the message must name)"""
    post, ranks = str(files["post"]), files["ranks"]
    not_post = tmp / "not_post.nc"
    not_post.write_text("athlete_id\nA\n")
    alone = tmp / "alone.csv"
    shutil.copy(ranks, alone)  # without its pairwise file beside it
    other = tmp / "other.csv"
    t = pd.read_csv(ranks, dtype={"athlete_id": str})
    t.assign(athlete_id=[f"X{i}" for i in range(len(t))]).to_csv(other, index=False)
    pw = pd.read_csv(files["root"] / "ranks.pairwise.csv", dtype=str)
    pw.to_csv(tmp / "other.pairwise.csv", index=False)
    lineups = tmp / "lineups_bad.csv"
    pd.read_csv(files["lineups"]).drop(columns="p_best").to_csv(lineups, index=False)
    feats = tmp / "feats_other.csv"
    f = pd.read_csv(files["features"], dtype={"athlete_id": str})
    f.assign(athlete_id="Z9").to_csv(feats, index=False)
    return [
        ("missing posterior", ["report", str(tmp / "nope.nc")], "nope.nc"),
        ("not a posterior", ["report", str(not_post)], "not_post.nc"),
        ("no pairwise file", ["report", post, "--ranks", str(alone)], "alone.pairwise.csv"),
        ("ranks of others", ["report", post, "--ranks", str(other)], "other.csv"),
        ("lineups column", ["report", post, "--lineups", str(lineups)], "lineups_bad.csv"),
        ("features of others", ["report", post, "--features", str(feats)], "feats_other.csv"),
        ("missing lineups", ["report", post, "--lineups", str(tmp / "no.csv")], "no.csv"),
        ("no design table", ["report", post, "--design", str(tmp)], str(tmp)),
        ("design column", ["report", post, "--design", str(_bad_design(files, tmp))], "bad"),
    ]


def _bad_design(files, tmp):
    folder = tmp / "bad_design"
    folder.mkdir(exist_ok=True)
    t = pd.read_csv(files["design"] / "identifiability.csv")
    t.drop(columns="sd_ratio").to_csv(folder / "identifiability.csv", index=False)
    return folder


def test_bad_inputs_exit_2_with_one_line_naming_the_file(files, tmp_path, capsys):
    out = tmp_path / "r.html"
    for what, argv, named in _bad_inputs(files, tmp_path):
        assert main([*argv, "--out", str(out)]) == 2, what
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rowbayes: error: "), (what, err)
        assert named in lines[0], (what, lines[0])
        assert not out.exists(), what
    # the output's name and place are checked first
    assert main(["report", str(files["post"]), "--out", str(tmp_path / "r.txt")]) == 2
    assert "html" in capsys.readouterr().err
    # an input is never the output, even with --force
    feats = tmp_path / "features.html"
    shutil.copy(files["features"], feats)
    argv = ["report", str(files["post"]), "--features", str(feats), "--out", str(feats)]
    assert main([*argv, "--force"]) == 2
    assert "input" in capsys.readouterr().err
    assert feats.read_bytes() == files["features"].read_bytes()


def test_an_existing_report_is_kept_without_force(files, tmp_path, capsys):
    out = tmp_path / "r.html"
    out.write_text("keep me")
    argv = ["report", str(files["post"]), "--ranks", str(files["ranks"]), "--out", str(out)]
    assert main(argv) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "keep me"
    assert main([*argv, "--force"]) == 0
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")


# --- a real browser ---------------------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

# Put at the start of <head> of a copy of the report (the report itself has no script): it
# records every error event (a failed image included), console error/warning and unhandled
# rejection, and after the load event writes what it saw into the page for --dump-dom.
_PROBE = """<script>
window.__problems = [];
window.addEventListener("error", (e) => window.__problems.push("error: " + (e.message ||
  (e.target && e.target.tagName))), true);
window.addEventListener("unhandledrejection", (e) => window.__problems.push("rejection"));
for (const k of ["error", "warn"]) {
  const f = console[k];
  console[k] = (...a) => { window.__problems.push(k + ": " + a.join(" ")); f.apply(console, a); };
}
window.addEventListener("load", () => {
  const imgs = [...document.images];
  const out = document.createElement("pre");
  out.id = "rowbayes-probe";
  out.textContent = JSON.stringify({
    images: imgs.length,
    loaded: imgs.filter((i) => i.complete && i.naturalWidth > 0).length,
    headings: [...document.querySelectorAll("h2")].map((h) => h.textContent),
    problems: window.__problems,
    height: document.body.scrollHeight,
  });
  document.body.appendChild(out);
});
</script>"""


def _chromium(profile, *args):
    """Headless chromium with no network at all (every host name fails to resolve)."""
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"]
    cmd += [f"--user-data-dir={profile}", "--host-resolver-rules=MAP * ~NOTFOUND"]
    cmd += ["--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _probe(profile, html_path, tmp):
    page = tmp / f"probe_{html_path.name}"
    page.write_text(
        html_path.read_text(encoding="utf-8").replace("<head>", "<head>\n" + _PROBE, 1),
        encoding="utf-8",
    )
    run = _chromium(profile, "--dump-dom", page.as_uri())
    m = re.search(r'<pre id="rowbayes-probe">(.*?)</pre>', run.stdout, flags=re.S)
    assert m, f"the page did not finish loading in chromium:\n{run.stderr[-2000:]}"
    return json.loads(unescape(m.group(1)))


@pytest.fixture(scope="module")
def chromium():
    """The browser, or a skip (a failure where ROWBAYES_REQUIRE_BROWSER is set, as in CI):
    module-scoped so that it is decided before the report is built."""
    if CHROMIUM is None:
        if os.environ.get("ROWBAYES_REQUIRE_BROWSER"):
            pytest.fail("ROWBAYES_REQUIRE_BROWSER is set but chromium is not installed")
        pytest.skip("chromium not installed (apt-get install chromium); CI installs it")
    return CHROMIUM


def test_the_report_renders_in_a_real_headless_browser(chromium, full_report, tmp_path):
    profile = tmp_path / "profile"
    seen = _probe(profile, full_report, tmp_path)
    assert seen["headings"] == list(REPORT_SECTIONS.values())
    assert seen["images"] == len(_images(full_report.read_text(encoding="utf-8")))
    assert seen["loaded"] == seen["images"], seen
    assert seen["problems"] == [] and seen["height"] > 3000

    # the report itself, as a user opens it: no console message at all, and a screenshot
    shot = tmp_path / "shot.png"
    run = _chromium(
        profile, f"--screenshot={shot}", "--window-size=1200,3000", full_report.as_uri()
    )
    assert "CONSOLE" not in run.stderr, run.stderr[-2000:]
    with Image.open(shot) as im:
        assert im.format == "PNG" and im.size == (1200, 3000)
        assert len(np.unique(np.asarray(im.convert("L")))) > 20  # not a blank page

    # the probe notices a broken image: the check above can fail
    broken = tmp_path / "broken.html"
    html = full_report.read_text(encoding="utf-8")
    uri = _images(html)[0]
    broken.write_text(html.replace(uri, uri[:40] + "AAAA" + uri[-200:], 1), encoding="utf-8")
    seen = _probe(profile, broken, tmp_path)
    assert seen["loaded"] == seen["images"] - 1 and seen["problems"]


def test_decode_image_rejects_what_is_not_an_image():
    with pytest.raises((AssertionError, ValueError, OSError, binascii.Error)):
        _decode_image("data:image/png;base64," + base64.b64encode(b"\x89PNG\r\n junk").decode())
    with pytest.raises(AssertionError):
        _decode_image("https://example.com/x.png")


def test_a_posterior_rank_refuses_is_reported_as_not_ranked(files, tmp_path, capsys):
    """Draws without a steady stroke (a chain wandered far into alpha's prior tail) make
    `rowbayes rank` refuse the posterior; the report is still written and says why."""
    from rowbayes.infer import load_datatree, save_datatree

    tree = load_datatree(files["post"])
    post = tree["posterior"].to_dataset()
    alpha = post["alpha"].values.copy()
    alpha[0, :5, 0] = 1500.0
    tree["posterior"] = post.assign(alpha=(post["alpha"].dims, alpha))
    wandered = save_datatree(tree, tmp_path / "wandered.nc")
    assert main(["rank", str(wandered), "--out", str(tmp_path / "ranks.csv")]) == 2
    refusal = capsys.readouterr().err.strip().removeprefix("rowbayes: error: ")
    assert "no steady stroke" in refusal and "prior's far tail" in refusal
    out = tmp_path / "report.html"
    assert main(["report", str(wandered), "--out", str(out)]) == 0
    assert f"Not ranked: {refusal}" in unescape(out.read_text(encoding="utf-8"))


def test_the_design_study_says_what_each_sensor_set_can_tell(files, full_report):
    """The report's design section: one row per sensor set and parameter of the study, its
    verdict badge (α a PRIOR cell: hull IMU does not measure it) and predicted sd ratio, as
    the study's table has them, and the study's figure."""
    html = full_report.read_text()
    section = html.split('<section id="design">')[1].split("</section>")[0]
    study = pd.read_csv(files["design"] / "identifiability.csv")
    assert set(study.sensors) == {"config", "hull_imu_gps"}
    rows = re.findall(r"<tr>(.*?)</tr>", section)[1:]
    assert len(rows) == len(study)
    for row, r in zip(rows, study.itertuples(), strict=True):
        assert f">{r.sensors}<" in row and f"{r.sd_ratio:.2g}" in row
    alpha = study[study.parameter == "alpha"]
    assert (alpha.verdict == "prior").all(), alpha
    assert section.count("PRIOR · not measured") >= len(alpha)
    assert len(_images(section)) == 1
