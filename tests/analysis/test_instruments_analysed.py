"""SUS, raw NASA-TLX (and its six subscales) and Godspeed analysed like every other scale (issue 19, item 4).

Every expected value is computed here independently: SUS by Brooke's hand formula (odd items x - 1,
even items 5 - x, summed, times 2.5), TLX as the plain mean of its six ratings, Cronbach's alpha by
the variance formula, the ANOVAs by scipy's t-tests and statsmodels' AnovaRM, the mixed ANOVA's
between effect and interaction as Student t-tests on subject means and on differences.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from statsmodels.stats.anova import AnovaRM

from study_app.analysis.descriptives import demographics_table
from study_app.analysis.exports import latex_header, latex_tables
from study_app.analysis.report import render_html_report, report_figures, report_tables
from study_app.analysis.study import analyze_study

SUS_ITEMS = [f"q{i}" for i in range(1, 11)]
TLX_ITEMS = ["mental_demand", "physical_demand", "temporal_demand", "performance", "effort", "frustration"]
SAFETY = ["safe_anxious_relaxed", "safe_agitated_calm", "safe_quiescent_surprised"]  # the last reverse-keyed


def answers(n: int, conditions: tuple[str, ...], seed: int) -> dict[tuple[str, str], dict[str, float]]:
    """Random answers per (participant, condition): SUS 1-5, TLX 0-100 in steps of 5, safety 1-5,
    with a condition effect on SUS so that the tests have something to find."""
    rng = np.random.default_rng(seed)
    data = {}
    for p in range(n):
        for c_index, condition in enumerate(conditions):
            shift = c_index  # later conditions: higher odd (positive) SUS items
            sus = {f"q{i}": float(np.clip(rng.integers(1, 6) + (shift if i % 2 else -shift), 1, 5))
                   for i in range(1, 11)}
            tlx = {key: float(rng.integers(0, 21) * 5) for key in TLX_ITEMS}
            safety = {key: float(rng.integers(1, 6)) for key in SAFETY}
            data[(f"P{p + 1:02d}", condition)] = {**sus, **tlx, **safety}
    return data


def tidy_of(data: dict[tuple[str, str], dict[str, float]], orders: dict[str, str] | None = None) -> pd.DataFrame:
    scale_of = {**{i: "sus.usability" for i in SUS_ITEMS}, **{i: "nasa_tlx.workload" for i in TLX_ITEMS},
                **{i: "godspeed.perceived_safety" for i in SAFETY}}
    prefix = {**{i: "sus." for i in SUS_ITEMS}, **{i: "nasa_tlx." for i in TLX_ITEMS},
              **{i: "godspeed." for i in SAFETY}}
    return pd.DataFrame([
        {"participant": p, "condition": c, "period": None, "order": (orders or {}).get(p),
         "item": prefix[item] + item, "scale": scale_of[item], "value": value, "excluded": False}
        for (p, c), values in data.items() for item, value in values.items()
    ])


def analyse(tidy: pd.DataFrame, **options: object):  # type: ignore[no-untyped-def]
    """The instruments' scoring as the report's service passes it (reports.service.scoring_plan)."""
    return analyze_study(
        tidy,
        scoring={"sus.usability": "sus", "nasa_tlx.workload": "tlx_raw"},
        subscales={f"nasa_tlx.workload.{key}": [f"nasa_tlx.{key}"] for key in TLX_ITEMS},
        reverse={**{f"sus.q{i}": (1, 5) for i in range(2, 11, 2)}, "godspeed.safe_quiescent_surprised": (1, 5)},
        item_ranges={**{f"sus.{i}": (1.0, 5.0) for i in SUS_ITEMS}, **{f"nasa_tlx.{i}": (0.0, 100.0) for i in TLX_ITEMS},
                     **{f"godspeed.{i}": (1.0, 5.0) for i in SAFETY}},
        **options,
    )


def hand_sus(values: dict[str, float]) -> float:
    odd = sum(values[f"q{i}"] - 1 for i in (1, 3, 5, 7, 9))
    even = sum(5 - values[f"q{i}"] for i in (2, 4, 6, 8, 10))
    return (odd + even) * 2.5


def score_of(analysis, scale: str) -> pd.Series:  # type: ignore[no-untyped-def]
    rows = analysis.scores[analysis.scores["scale"] == scale]
    return rows.set_index(["participant", "condition"])["score"]


def hand_alpha(items: np.ndarray) -> float:
    k = items.shape[1]
    return k / (k - 1) * (1 - items.var(axis=0, ddof=1).sum() / items.sum(axis=1).var(ddof=1))


@pytest.fixture(scope="module")
def two_conditions() -> dict[tuple[str, str], dict[str, float]]:
    return answers(12, ("remote", "gestures"), seed=4)


def test_sus_is_brookes_formula_and_tested_like_any_scale(two_conditions) -> None:  # type: ignore[no-untyped-def]
    analysis = analyse(tidy_of(two_conditions))
    sus = score_of(analysis, "sus.usability")
    for key, values in two_conditions.items():
        assert sus[key] == pytest.approx(hand_sus(values), abs=1e-12)
    assert sus.between(0, 100).all() and analysis.scale_range("sus.usability") == (0.0, 100.0)
    # Paired t-test and the rm ANOVA (F = t^2 with two conditions) on the hand-computed scores.
    wide = pd.DataFrame({c: [hand_sus(two_conditions[(f"P{p:02d}", c)]) for p in range(1, 13)]
                         for c in ("remote", "gestures")})
    t, p = stats.ttest_rel(wide["remote"], wide["gestures"])
    row = analysis.pairwise.query("scale == 'sus.usability'").iloc[0]
    assert (row["a"], row["b"]) == ("remote", "gestures")
    assert row["t"] == pytest.approx(t, rel=1e-9) and row["p_unc"] == pytest.approx(p, rel=1e-9)
    assert row["n"] == 12
    anova = analysis.rm_anova.set_index("scale").loc["sus.usability"]
    assert anova["F"] == pytest.approx(t**2, rel=1e-9) and anova["n"] == 12
    descriptives = analysis.descriptives.query("scale == 'sus.usability' and condition == 'gestures'").iloc[0]
    assert descriptives["mean"] == pytest.approx(wide["gestures"].mean(), rel=1e-12) and descriptives["n"] == 12


def test_sus_reliability_uses_the_recoded_items(two_conditions) -> None:  # type: ignore[no-untyped-def]
    analysis = analyse(tidy_of(two_conditions))
    # Alpha over the ten items with the even (negatively worded) ones reversed, 6 - x, all cases pooled.
    recoded = np.array([[v[f"q{i}"] if i % 2 else 6 - v[f"q{i}"] for i in range(1, 11)]
                        for v in two_conditions.values()])
    pooled = analysis.reliability.query("scale == 'sus.usability' and group == 'pooled'").iloc[0]
    assert pooled["alpha"] == pytest.approx(hand_alpha(recoded), rel=1e-9)
    assert pooled["k_items"] == 10 and pooled["n"] == 24
    # The exports keep the answers as given, the analysis its reversed copy.
    raw = analysis.answers.query("item == 'sus.q2'")["value"].to_numpy()
    scored = analysis.tidy.query("item == 'sus.q2'")["value"].to_numpy()
    np.testing.assert_array_equal(scored, 6 - raw)


def test_a_sus_item_left_blank_leaves_no_score_and_says_why(two_conditions) -> None:  # type: ignore[no-untyped-def]
    tidy = tidy_of(two_conditions)
    tidy.loc[(tidy["participant"] == "P03") & (tidy["condition"] == "gestures") & (tidy["item"] == "sus.q7"),
             "value"] = np.nan
    analysis = analyse(tidy)
    assert np.isnan(score_of(analysis, "sus.usability")[("P03", "gestures")])
    left_out = analysis.left_out.query("scale == 'sus.usability'")
    assert left_out.to_dict("records") == [{"scale": "sus.usability", "participant": "P03",
                                            "reason": "9 of 10 items answered in gestures (needs all)"}]
    assert analysis.rm_anova.set_index("scale").loc["sus.usability", "n"] == 11
    # A mean scale with one item of three missing still has a score (two thirds answered).
    assert not np.isnan(score_of(analysis, "godspeed.perceived_safety")[("P03", "gestures")])


def test_raw_tlx_and_its_six_subscales_against_statsmodels() -> None:
    conditions = ("a", "b", "c")
    data = answers(9, conditions, seed=8)
    analysis = analyse(tidy_of(data))
    expected = ["sus.usability", "nasa_tlx.workload", *[f"nasa_tlx.workload.{k}" for k in TLX_ITEMS],
                "godspeed.perceived_safety"]
    assert analysis.scales == expected
    tlx = score_of(analysis, "nasa_tlx.workload")
    for key, values in data.items():
        assert tlx[key] == pytest.approx(statistics.fmean(values[k] for k in TLX_ITEMS), abs=1e-12)
        assert score_of(analysis, "nasa_tlx.workload.effort")[key] == values["effort"]
    long = pd.DataFrame([{"s": p, "c": c, "y": statistics.fmean(v[k] for k in TLX_ITEMS)}
                         for (p, c), v in data.items()])
    reference = AnovaRM(long, depvar="y", subject="s", within=["c"]).fit().anova_table.iloc[0]
    row = analysis.rm_anova.set_index("scale").loc["nasa_tlx.workload"]
    assert row["F"] == pytest.approx(reference["F Value"], rel=1e-9)
    assert row["p"] == pytest.approx(reference["Pr > F"], rel=1e-9)
    assert (row["df1"], row["df2"]) == (2, 16) and np.isfinite(row["eps_gg"])
    effort = pd.DataFrame([{"s": p, "c": c, "y": v["effort"]} for (p, c), v in data.items()])
    reference = AnovaRM(effort, depvar="y", subject="s", within=["c"]).fit().anova_table.iloc[0]
    assert analysis.rm_anova.set_index("scale").loc["nasa_tlx.workload.effort", "F"] == pytest.approx(
        reference["F Value"], rel=1e-9)
    result = analysis.to_json_dict()
    workload = result["scales"]["nasa_tlx.workload"]
    assert workload["score"] == {"rule": "tlx_raw", "range": [0, 100], "k_items": 6}
    assert workload["reliability"]["pooled"]["k_items"] == 6
    assert result["scales"]["nasa_tlx.workload.effort"]["reliability"] is None  # one item: no alpha
    assert len(result["scales"]["nasa_tlx.workload.effort"]["pairwise"]) == 3
    json.dumps(result, allow_nan=False)


def test_godspeed_safety_reverses_quiescent_surprised(two_conditions) -> None:  # type: ignore[no-untyped-def]
    analysis = analyse(tidy_of(two_conditions))
    safety = score_of(analysis, "godspeed.perceived_safety")
    for key, values in two_conditions.items():
        hand = (values["safe_anxious_relaxed"] + values["safe_agitated_calm"] + 6 - values["safe_quiescent_surprised"]) / 3
        assert safety[key] == pytest.approx(hand, abs=1e-12)
    assert analysis.scale_range("godspeed.perceived_safety") == (1.0, 5.0)


def test_a_participant_attribute_drives_the_mixed_anova(two_conditions) -> None:  # type: ignore[no-untyped-def]
    experience: dict[str, str | None] = {f"P{p:02d}": ("none" if p % 3 else "some") for p in range(1, 13)}
    experience["P12"] = None  # blank: left out of every test, named
    analysis = analyse(tidy_of(two_conditions), between_label="experience", between_values=experience)
    assert analysis.between_label == "experience" and analysis.missing_between == ["P12"]
    mixed = analysis.mixed_anova.query("scale == 'sus.usability'").set_index("effect")
    people = [f"P{p:02d}" for p in range(1, 12)]
    wide = pd.DataFrame({c: [hand_sus(two_conditions[(p, c)]) for p in people] for c in ("remote", "gestures")},
                        index=people)
    group = pd.Series(experience).loc[people]
    means, differences = wide.mean(axis=1), wide["remote"] - wide["gestures"]
    t_between = stats.ttest_ind(means[group == "none"], means[group == "some"]).statistic
    t_interaction = stats.ttest_ind(differences[group == "none"], differences[group == "some"]).statistic
    assert mixed.loc["between", "F"] == pytest.approx(t_between**2, rel=1e-9)
    assert mixed.loc["interaction", "F"] == pytest.approx(t_interaction**2, rel=1e-9)
    assert mixed.loc["between", "n"] == 11
    result = analysis.to_json_dict()
    entry = result["scales"]["sus.usability"]
    assert set(entry["mixed_anova"]) == {"experience", "condition", "experience:condition"}
    assert entry["groups"] == {"none": 8, "some": 3}  # P03, P06, P09 have some
    assert result["missing_between"] == {"n": 1, "subjects": ["P12"]}
    assert {"participant": "P12", "reason": "no value in 'experience'"} in entry["left_out"]
    # The same sample for the rm ANOVA (all tests share it).
    assert analysis.rm_anova.set_index("scale").loc["sus.usability", "n"] == 11
    with pytest.raises(ValueError, match="column of the scores table"):
        analyse(tidy_of(two_conditions), between_label="scale", between_values=experience)


def test_a_between_factor_with_one_group_gives_no_mixed_anova_and_says_so(two_conditions) -> None:  # type: ignore[no-untyped-def]
    analysis = analyse(tidy_of(two_conditions), between_label="gender",
                       between_values={f"P{p:02d}": "Woman" for p in range(1, 13)})
    assert analysis.mixed_anova is None and analysis.between_label is None
    assert any("No mixed ANOVA: 'gender' has 1 group" in note for note in analysis.notes)


def test_unknown_scoring_rule_or_scale_is_refused(two_conditions) -> None:  # type: ignore[no-untyped-def]
    tidy = tidy_of(two_conditions)
    with pytest.raises(ValueError, match="unknown rule"):
        analyze_study(tidy, scoring={"sus.usability": "median"})
    with pytest.raises(ValueError, match="nope"):
        analyze_study(tidy, scoring={"nope": "sus"})
    with pytest.raises(ValueError, match="SUS items needs exactly 10 columns"):
        analyze_study(tidy, scoring={"godspeed.perceived_safety": "sus"})
    with pytest.raises(ValueError, match="not in the data"):
        analyze_study(tidy, subscales={"x": ["missing.item"]})


def test_demographics_table_counts_by_hand() -> None:
    demographics = pd.DataFrame({
        "participant": ["P1", "P2", "P3", "P4", "P5"],
        "age": [21, 34, None, 40, 29],
        "gender": pd.Categorical(["Woman", "Man", "Woman", None, "Woman"],
                                 categories=["Woman", "Man", "Another gender"]),
        "occupation": ["student", "nurse", "student", None, "student"],
    })
    groups = {"P1": "a-b", "P2": "b-a", "P3": "a-b", "P4": "b-a", "P5": None}
    table = demographics_table(demographics, groups=groups)
    age = table.query("variable == 'age'").set_index("group")
    assert age.loc["all", "mean"] == pytest.approx(statistics.fmean([21, 34, 40, 29]))
    assert age.loc["all", "sd"] == pytest.approx(statistics.stdev([21, 34, 40, 29]))
    assert (age.loc["all", "min"], age.loc["all", "max"], age.loc["all", "missing"]) == (21, 40, 1)
    assert age.loc["b-a", "mean"] == pytest.approx(37.0) and age.loc["a-b", "n"] == 1
    gender = table.query("variable == 'gender'")
    # Categories in the question's order, only those given, and the blank as "not stated".
    assert list(pd.unique(gender["category"])) == ["Woman", "Man", "not stated"]
    women = gender.query("category == 'Woman'").set_index("group")
    assert women.loc["all", "count"] == 3 and women.loc["all", "percent"] == pytest.approx(60.0)
    assert women.loc["a-b", "count"] == 2 and women.loc["a-b", "percent"] == pytest.approx(100.0)
    assert women.loc["b-a", "count"] == 0
    students = table.query("variable == 'occupation' and category == 'student'").set_index("group")
    assert students.loc["all", "count"] == 3


def test_report_and_latex_show_the_instruments_demographics_and_reasons() -> None:
    data = answers(8, ("a", "b", "c"), seed=2)
    for values in data.values():
        values["effort"] = 50.0  # every subject the same in every condition: no error variance
    analysis = analyse(tidy_of(data, orders={f"P{p:02d}": "abc" if p % 2 else "cba" for p in range(1, 9)}))
    effort = analysis.rm_anova.set_index("scale").loc["nasa_tlx.workload.effort"]
    assert np.isnan(effort["F"]) and "no within-subject error variance" in effort["reason"]
    demographics = pd.DataFrame({"participant": [f"P{p:02d}" for p in range(1, 9)],
                                 "age": [20 + p for p in range(8)],
                                 "gender": pd.Categorical(["Woman", "Man"] * 4, categories=["Woman", "Man"])})
    html = render_html_report(analysis, title="All", demographics=demographics)
    assert 'id="demographics"' in html and "Sample characteristics" in html
    assert "sus.usability was scored as the System Usability Scale" in html
    assert "nasa_tlx.workload as the raw NASA-TLX" in html and "were single items" in html
    figures = report_figures(analysis)
    assert {"ratings", "ratings-2", "items", "order", "order-2"} <= set(figures)  # 0-100 and 1-5 apart
    tables = report_tables(analysis, demographics=demographics)
    text = latex_tables(analysis, demographics=demographics).decode()
    for table in tables:  # every HTML table, with every row and column
        assert rf"\label{{tab:{table.anchor}}}" in text
        block = text.split(rf"\label{{tab:{table.anchor}}}")[1]
        if r"\endfoot" in block.split(r"\end{table}")[0]:  # a longtable: the rows follow its foot
            body = block.split(r"\endfoot")[1].split(r"\end{longtable}")[0]
        else:
            body = block.split(r"\end{tabular}")[0].split(r"\midrule")[1].split(r"\bottomrule")[0]
        rows = [line for line in body.splitlines() if line.strip().endswith(r"\\")]
        assert len(rows) == len(table.rows)
        assert all(row.count(" & ") == len(table.headers) - 1 for row in rows)
    assert "not estimable (no within-subject error variance" in text
    assert r"$\varepsilon_{\mathrm{GG}}$" in text and r"$p_{\mathrm{HF}}$" in text and "$n$" in text
    assert "type III sums of squares" in text
    assert r"\begin{longtable}" in text  # the item statistics: 76 rows, more than a page
    assert latex_header("<i>η</i>²<sub>p</sub>") == r"$\eta^{2}_{\mathrm{p}}$"
    assert "$$" not in text.replace(r"\$$", "")


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex is not installed")
def test_latex_tables_compile(tmp_path: Path, two_conditions) -> None:  # type: ignore[no-untyped-def]
    analysis = analyse(tidy_of(two_conditions, orders={f"P{p:02d}": "x" if p % 2 else "y" for p in range(1, 13)}))
    demographics = pd.DataFrame({"participant": [f"P{p:02d}" for p in range(1, 13)], "age": range(20, 32)})
    (tmp_path / "tables.tex").write_bytes(latex_tables(analysis, demographics=demographics))
    (tmp_path / "main.tex").write_text("\\documentclass{article}\\usepackage[T1]{fontenc}\\usepackage{booktabs}\\usepackage{longtable}"
                                       "\\begin{document}\\input{tables}\\end{document}\n")
    done = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "main.tex"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-2000:]


def test_exact_wilcoxon_with_ties_is_scipys_at_once() -> None:
    # SUS and TLX scores tie often; for n <= 13 SciPy then runs a permutation test one sign flip at a time
    # (seconds per test). posthoc computes the same exact p over all 2^n flips at once: same numbers.
    from study_app.analysis.posthoc import wilcoxon_signed_rank

    rng = np.random.default_rng(11)
    for trial in range(80):  # SciPy's own call is the slow part here: small n, and a few at 13 and 16
        n = int(rng.integers(2, 10)) if trial % 20 else (13 if trial % 40 else 16)
        d = rng.normal(size=n) if trial % 4 == 1 else rng.integers(-3, 4, size=n) * 2.5
        if not np.any(d != 0):
            continue
        reference = stats.wilcoxon(d)
        w, p = wilcoxon_signed_rank(d)
        assert w == pytest.approx(float(reference.statistic), abs=1e-12)
        assert p == pytest.approx(float(reference.pvalue), abs=1e-13), d
