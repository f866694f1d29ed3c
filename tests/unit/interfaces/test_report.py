"""report.html is a real page (issue 15): structure, escaping, offline, the summary card in
notebooks, and the page rendered by headless Chromium (skipped only where chromium is missing).
Everything is rendered from the typed RunResult (issue 18 item 5)."""

import base64
import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from netbarrier.enums import BoundSide, GuaranteeStatus
from netbarrier.interfaces.model_file import loads_model
from netbarrier.interfaces.outputs import write_outputs
from netbarrier.interfaces.report import html_report, summary_card
from netbarrier.math.rounding import format_bound
from netbarrier.orchestration.runner import RunOptions, run

ROOT = Path(__file__).resolve().parents[3]
PNG = b"\x89PNG\r\n\x1a\n"
pytestmark = pytest.mark.slow  # every test shares one run of the pipeline (the module fixture)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """A 3-vehicle ACC platoon, approach A, assumed domain, 100 runs, written to a directory."""
    text = (ROOT / "examples" / "acc_platoon.toml").read_text()
    text = (text.replace('name = "acc_platoon"', 'name = "<script>alert(1)</script> & \\"platoon\\""')
            .replace("count = 1000", "count = 3").replace("runs = 1000", "runs = 100")
            .replace('domain = "strict"', 'domain = "assumed"')
            .replace('approaches = ["A", "B"]', 'approaches = ["A"]'))
    model = loads_model(text, "acc3.toml")
    out = tmp_path_factory.mktemp("report")
    written = write_outputs(run(model, RunOptions(runs=100, witness_seconds=5)), out)
    return written.result, out, written.report.read_text(encoding="utf-8")


def test_model_name_is_escaped(report):
    result, _, page = report
    assert result.model_name == '<script>alert(1)</script> & "platoon"'
    assert result.to_dict()["model"] == result.model_name
    assert "<script" not in page.lower()
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &quot;platoon&quot;" in page


def test_order_card_tables_figures_warnings(report):
    _, _, page = report
    card = page.index('class="nb-card"')
    first_table = page.index("<table")
    figures = page.index('id="figures"')
    first_image = page.index("<img")
    assert card < first_table < figures < first_image
    assert page.index('id="guarantees"') < page.index('id="certificates"') < page.index('id="monte-carlo"') < figures
    # the paper's constants only for the paper's model (a 3-vehicle chain of the paper's vehicle is one)
    assert figures < page.index('id="published"')
    assert 'id="warnings"' in page  # the paper-max warnings at least
    assert page[page.rindex("<section"):].startswith('<section id="warnings"'), "warnings come last"


def test_no_markdown_and_real_tables(report):
    _, _, page = report
    assert "```" not in page and "|---" not in page and "![" not in page
    assert not re.search(r"^\s*\|.*\|\s*$", page, flags=re.M), "a raw Markdown table row"
    assert page.count("<table") >= 4  # guarantees, local certificates, Monte Carlo, contradictions, timings
    for header in ("binding condition", "&delta;<sub>i</sub>", "&gamma; initial", "certified bound"):
        assert header in page
    assert "B(x, x&#770;)" in page  # the certificate kind of approach A


def test_figures_embedded_and_offline(report):
    result, out, page = report
    images = re.findall(r'<img alt="[^"]*" src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == len(result.figures) >= 4
    for data in images:
        assert base64.b64decode(data)[:8] == PNG
    stems = {Path(p).stem for p in result.figures.values()}
    assert {"brackets", "bound_vs_n", "state_plane_A", "trajectories_A"} <= stems
    for path in result.figures.values():
        assert Path(path).parent == out and Path(path).stat().st_size > 10_000
    assert not re.search(r'(src|href)\s*=\s*"(https?:)?//', page), "the page must not load anything remote"
    assert "@import" not in page and "url(" not in page


def test_summary_card_content(report):
    result, _, page = report
    card = summary_card(result)
    assert card in page  # the same card in the page and in a notebook (IPython.display.HTML(card))
    for text in ("Instances N", "Horizon T", "Domain mode", "assumed", "Approach A", "Bracket: the failure "
                 "probability is"):
        assert text in card
    g = next(g for g in result.guarantees if g.sound)
    if g.verified:  # rounded up (issue 19 item 1): the nearest .6g could print a number below the bound
        assert f"at most <b>{format_bound(g.failure_probability_upper_bound, BoundSide.UPPER, 6)}</b>" in card
    assert "NOT a guarantee" in card  # the paper-max line says what it is


def test_published_section_only_for_the_paper(report):
    result, _, _ = report
    other = dataclasses.replace(result, published=None, figures={})
    page = html_report(other)
    assert 'id="published"' not in page and "printed" not in page
    page = html_report(dataclasses.replace(result, figures={}))
    assert 'id="published"' in page
    # ours beside the printed numbers, and why they differ (issue 23 item 5)
    section = page[page.index('id="published"'):]
    section = section[:section.index("</section>")]
    g = next(g for g in result.guarantees if g.sound)
    assert "Ours, approach A: " in section and "the paper prints 87.12 %" in section
    assert ("safety &gt;= " in section) == g.verified and "They differ because" in section
    assert "SPEC 4.1" in section and "SPEC 4.2" in section


def test_trivial_bound_says_why(report):
    result, _, _ = report
    g = next(g for g in result.guarantees if g.sound)
    per = dict(g.constants["per_certificate"][0], delta_i=1.0, gamma=1.2)
    trivial = dataclasses.replace(g.guarantee, status=GuaranteeStatus.NO_USEFUL_BOUND,
                                  safety_probability_lower_bound=None,
                                  constants=dict(g.constants, per_certificate=[per]))
    g = dataclasses.replace(g, guarantee=trivial)
    assert g.failure_probability_upper_bound is None and g.safety_probability_lower_bound is None
    card = summary_card(dataclasses.replace(result, guarantees=(g,)))
    assert "No guarantee" in card and "γ = 1.2 ≥ λ = 1" in card and "cannot separate" in card


def _chromium(*args, tmp):
    cmd = ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-dev-shm-usage", "--hide-scrollbars", f"--user-data-dir={tmp / 'profile'}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180)


@pytest.mark.skipif(shutil.which("chromium") is None,
                    reason="Debian's chromium is not installed (.ci/run installs it); the browser check is skipped")
def test_page_renders_in_headless_chromium(report, tmp_path):
    _, out, page = report
    shot = tmp_path / "page.png"
    done = _chromium(f"--screenshot={shot}", "--window-size=1280,2000", (out / "report.html").as_uri(), tmp=tmp_path)
    assert shot.exists(), done.stderr[-2000:]
    data = shot.read_bytes()
    assert data[:8] == PNG and len(data) > 50_000  # a rendered page, not a blank one
    # the same page plus a probe that writes each image's decoded width into the DOM
    probe = tmp_path / "probe.html"
    probe.write_text(page.replace("</body>", "<script>addEventListener('load', () => document.body.setAttribute("
                                             "'data-widths', [...document.images].map(i => i.naturalWidth).join(',')))"
                                             "</script></body>"), encoding="utf-8")
    dom = _chromium("--dump-dom", "--virtual-time-budget=5000", probe.as_uri(), tmp=tmp_path).stdout
    assert dom.count("<table") >= 4 and "<td" in dom
    assert dom.count("<img") == page.count("<img")
    widths = re.search(r'data-widths="([0-9,]*)"', dom)
    assert widths, "the probe did not run"
    assert [int(w) > 300 for w in widths.group(1).split(",")] == [True] * page.count("<img")


def test_report_md_lists_each_rung_of_the_local_search(report):
    result, out, _ = report
    md = (out / "report.md").read_text(encoding="utf-8")
    rungs = result.local_certificates[0].solver["rungs"]
    assert rungs and all(r["variables"] > 0 and r["largest_block"] > 0 and r["total_s"] > 0 for r in rungs)
    assert "Each rung of the local searches" in md
    first = rungs[0]
    assert f"degree {first['degree']}, κ̃ {first['kappa']:g}: " in md and f"{first['variables']} variables" in md
