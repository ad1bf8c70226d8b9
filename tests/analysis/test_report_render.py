"""The standalone HTML report, its generated results paragraph, and the PDF."""

from __future__ import annotations

import re

import pandas as pd
import pytest

from study_app.analysis import apa
from study_app.analysis.agreement import wizard_model_agreement
from study_app.analysis.narrative import results_paragraph
from study_app.analysis.report import render_html_report, render_pdf
from study_app.analysis.simulate import simulate_demographics, simulate_study, simulate_wizard_decisions
from study_app.analysis.study import StudyAnalysis, analyze_study


@pytest.fixture(scope="module")
def analysis() -> StudyAnalysis:
    return analyze_study(simulate_study(15, seed=3))


@pytest.fixture(scope="module")
def html(analysis: StudyAnalysis) -> str:
    demographics = simulate_demographics(sorted(analysis.tidy["participant"].unique()))
    agreement = wizard_model_agreement(simulate_wizard_decisions(120))
    return render_html_report(analysis, title="Gestures vs remote <demo>", design={"Seed": 3},
                              demographics=demographics, agreement=agreement)


def test_the_report_stands_alone(html: str) -> None:
    assert html.startswith("<!DOCTYPE html>")
    assert "<script" not in html and "<link" not in html and "<img" not in html
    # The only URLs are XML namespaces inside the inline SVG, never something to fetch.
    for url in re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)""", html):
        assert url.startswith("#"), url
    assert "url(http" not in html and "@import" not in html
    assert html.count("<svg") == 3  # ratings, item bars, order interaction


def test_the_title_is_escaped_and_every_section_is_there(html: str) -> None:
    assert "Gestures vs remote &lt;demo&gt;" in html
    for anchor in ("design", "sample", "results", "reliability", "descriptives", "anova", "mixed", "pairwise",
                   "family", "agreement", "confusion", "items"):
        assert f'id="{anchor}"' in html
    assert "took part" in html and "Seed" in html


def test_tables_carry_the_analysis_numbers(analysis: StudyAnalysis, html: str) -> None:
    rm = analysis.rm_anova.set_index("scale").loc["comfort"]
    assert f"<td>{apa.number(rm['F'])}</td>" in html
    alpha = analysis.reliability.query("scale == 'sociability' and group == 'pooled'").iloc[0]["alpha"]
    assert f"<td>{apa.bounded(alpha)}</td>" in html


def test_results_paragraph_is_filled_from_the_analysis(analysis: StudyAnalysis) -> None:
    text = results_paragraph(analysis)
    pair = analysis.pairwise.set_index("scale").loc["naturalness"]
    assert f"t({pair['dof']:.0f}) = {apa.number(pair['t'])}" in text
    assert "Bonferroni" in text
    assert "surpassed the commonly used 0.7 level" in text or "fell below" in text
    assert "For all four scales, pairwise comparison with Bonferroni demonstrated a difference" in text
    rm = analysis.rm_anova.set_index("scale").loc["security"]
    assert apa.f_test(rm["F"], rm["df1"], rm["df2"], rm["p"]) in text


def test_a_null_result_is_reported_as_such() -> None:
    null = analyze_study(simulate_study(15, effects={"gestures": 0.0, "remote": 0.0}, period_effect=0, seed=12))
    text = results_paragraph(null)
    not_significant = null.pairwise[null.pairwise["p_corr"] >= 0.05]
    assert len(not_significant) >= 1
    for row in not_significant.itertuples():
        assert f"{row.scale} ratings did not differ between {row.a} and {row.b}" in text
    assert "For all four scales" not in text


def test_three_conditions_report_sphericity_and_friedman() -> None:
    analysis = analyze_study(simulate_study(18, conditions=("a", "b", "c"), effects={"a": 1.0}, seed=2))
    page = render_html_report(analysis, title="Three")
    assert 'id="friedman"' in page and "Mauchly" in page and "<sub>GG</sub>" in page


def test_rendering_is_reproducible(analysis: StudyAnalysis) -> None:
    assert render_html_report(analysis, title="x") == render_html_report(analysis, title="x")


def test_pdf_of_the_report(analysis: StudyAnalysis) -> None:
    pdf = render_pdf(render_html_report(analysis, title="PDF"))
    assert pdf.startswith(b"%PDF-")
    assert len(pdf) > 20_000
    assert pdf.rstrip().endswith(b"%%EOF")


def test_notes_reach_the_page() -> None:
    tidy = simulate_study(2, seed=1)
    tidy.loc[(tidy["participant"] == "P2") & (tidy["scale"] == "comfort"), "value"] = float("nan")
    analysis = analyze_study(tidy, mixed=False)
    page = render_html_report(analysis, title="Tiny")
    assert "comfort: only 1 participant with a score in every condition" in page
    assert "not estimable (fewer than two complete subjects)" in page
    assert isinstance(analysis.scores, pd.DataFrame)


def test_carry_over_is_named_when_order_interacts() -> None:
    carried = analyze_study(simulate_study(16, period_effect=1.5, seed=2))
    flagged = carried.mixed_anova.query("effect == 'interaction' and p < 0.05")
    assert len(flagged) >= 1
    text = results_paragraph(carried)
    assert "showed an interaction of order and condition on" in text
    for scale in flagged["scale"]:
        assert scale in text.split("interaction of order and condition on", 1)[1]
