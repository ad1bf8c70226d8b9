"""Degenerate data never crash and never look significant (issue 19, item 1).

Tiny hand-made data whose right answer is derived by hand in the comments: a not-estimable
statistic is null with a reason, is left out of the correction family, and reads "not estimable
(reason)" in the report; sphericity is skipped where it cannot be computed; small samples warn.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from markupsafe import escape

from study_app.analysis.anova import NO_BETWEEN_ERROR, NO_WITHIN_ERROR, mixed_anova, rm_anova
from study_app.analysis.narrative import results_paragraph
from study_app.analysis.posthoc import (
    ALL_DIFFERENCES_ZERO,
    SAME_DIFFERENCE,
    friedman_test,
    pairwise_comparisons,
)
from study_app.analysis.report import render_html_report
from study_app.analysis.study import MIN_SUBJECTS, analyze_study


def long(rows: dict[str, list[float]], conditions: str = "abc", group: dict[str, str] | None = None) -> pd.DataFrame:
    """Scores of one scale: {subject: [score per condition]} as long rows (subject, condition, score, order)."""
    return pd.DataFrame([
        {"s": subject, "c": condition, "y": float(value), "g": (group or {}).get(subject)}
        for subject, values in rows.items() for condition, value in zip(conditions, values, strict=True)
    ])


KEYS = {"dv": "y", "within": "c", "subject": "s"}


def tidy_table(scales: dict[str, dict[str, list[float]]], conditions: str = "ab",
               orders: dict[str, str | None] | None = None) -> pd.DataFrame:
    """A tidy table with one one-item scale per entry: {scale: {participant: [value per condition]}}."""
    return pd.DataFrame([
        {"participant": p, "condition": c, "period": None, "order": (orders or {}).get(p), "item": f"{scale}_1",
         "scale": scale, "value": float(v), "excluded": False}
        for scale, rows in scales.items() for p, values in rows.items()
        for c, v in zip(conditions, values, strict=True)
    ])


# --- repeated-measures ANOVA ---------------------------------------------------------------------

def test_two_subjects_and_three_conditions_give_f_2_2_and_the_lower_bound_epsilon() -> None:
    # Y = [[3, 5, 4], [2, 6, 6]]: grand mean 13/3; condition means 2.5, 5.5, 5 -> SS = 31/3;
    # subject means 4, 14/3 -> SS = 2/3; total 40/3 -> error 7/3. F = (31/6) / (7/6) = 31/7 on (2, 2),
    # p = 1 / (1 + F) = 7/38 for F(2, 2). With 2 subjects the error matrix has rank 1, so Box's epsilon is
    # its lower bound 1/(k-1) = .5 and the corrected test is F(1, 1): p = 1 - (2/pi) atan(sqrt(F)).
    result = rm_anova(long({"S1": [3, 5, 4], "S2": [2, 6, 6]}), **KEYS)
    assert result["F"] == pytest.approx(31 / 7) and (result["df1"], result["df2"]) == (2, 2)
    assert result["p"] == pytest.approx(7 / 38)
    assert (result["SS_effect"], result["SS_subjects"], result["SS_error"]) == pytest.approx((31 / 3, 2 / 3, 7 / 3))
    assert result["eps_gg"] == pytest.approx(0.5)
    assert result["p_gg"] == pytest.approx(1 - 2 / math.pi * math.atan(math.sqrt(31 / 7)))
    assert result["reason"] is None
    assert all(math.isnan(result[key]) for key in ("mauchly_W", "mauchly_p", "eps_hf", "p_hf"))
    assert "need at least 3 complete subjects" in result["sphericity_reason"]


def test_the_same_difference_for_everyone_is_not_estimable_not_infinite() -> None:
    # Differences b - a are +2 for all: condition means 2 and 4 -> SS effect 3 * (1 + 1) = 6; subject means
    # 4, 3, 2 -> SS subjects 2 * 2 = 4; error 0. F = 6 / 0 is not a test; ges = 6 / (6 + 4 + 0) = .6.
    result = rm_anova(long({"S1": [3, 5], "S2": [2, 4], "S3": [1, 3]}, "ab"), **KEYS)
    assert math.isnan(result["F"]) and math.isnan(result["p"]) and math.isnan(result["np2"])
    assert result["reason"] == NO_WITHIN_ERROR
    assert result["SS_effect"] == pytest.approx(6) and result["SS_error"] == pytest.approx(0, abs=1e-12)
    assert result["ges"] == pytest.approx(0.6) and (result["df1"], result["df2"]) == (1, 2)


def test_rounding_noise_is_no_error_term() -> None:
    # 0.1 + 0.2 != 0.3 in binary: the differences are "equal" to 1e-16; F must not become 1e30.
    rows = {"S1": [0.1, 0.1 + 0.2], "S2": [0.3, 0.3 + 0.2], "S3": [0.7, 0.7 + 0.2]}
    result = rm_anova(long(rows, "ab"), **KEYS)
    assert math.isnan(result["F"]) and result["reason"] == NO_WITHIN_ERROR


def test_three_conditions_with_parallel_profiles_skip_sphericity() -> None:
    result = rm_anova(long({"S1": [1, 2, 4], "S2": [2, 3, 5], "S3": [3, 4, 6]}), **KEYS)
    assert result["reason"] == NO_WITHIN_ERROR
    assert all(math.isnan(result[key]) for key in ("F", "p", "eps_gg", "p_gg", "eps_hf", "p_hf", "mauchly_p"))
    assert result["sphericity_reason"] == NO_WITHIN_ERROR


# --- pairwise t and Wilcoxon, Friedman ------------------------------------------------------------

def test_a_constant_difference_has_no_t_but_keeps_its_wilcoxon() -> None:
    # d = -2, -2, -2: no SD, so no t, CI or dz; the signed-rank test is exact: all three ranks negative,
    # two-sided p = 2 / 2^3 = .25. Hedges g uses the conditions' own SDs (1 each): d_av = -2.
    row = pairwise_comparisons(long({"S1": [3, 5], "S2": [2, 4], "S3": [1, 3]}, "ab"), **KEYS).iloc[0]
    assert row["reason"] == SAME_DIFFERENCE
    assert all(math.isnan(row[key]) for key in ("t", "p_unc", "p_corr", "p_bonf", "ci_low", "ci_high", "dz"))
    assert row["n"] == 3 and row["mean_diff"] == -2
    assert row["wilcoxon_p"] == pytest.approx(0.25) and row["wilcoxon_reason"] is None
    assert row["hedges_g"] == pytest.approx(-2 * (1 - 3 / (4 * 6 - 9)))


def test_no_difference_at_all_has_neither_test() -> None:
    row = pairwise_comparisons(long({"S1": [3, 3], "S2": [2, 2], "S3": [5, 5]}, "ab"), **KEYS).iloc[0]
    assert row["reason"] == SAME_DIFFERENCE and row["wilcoxon_reason"] == ALL_DIFFERENCES_ZERO
    assert math.isnan(row["wilcoxon_p"]) and math.isnan(row["rank_biserial"])


def test_one_subject_is_not_estimable_and_does_not_raise() -> None:
    row = pairwise_comparisons(long({"S1": [3, 5]}, "ab"), **KEYS).iloc[0]
    assert row["reason"] == "fewer than two complete subjects" and math.isnan(row["t"])


def test_the_correction_counts_only_estimable_tests() -> None:
    # a-b: d = -1, -1, -1 (not estimable); a-c: d = -1, -2, 0, ... ; b-c estimable. Bonferroni x 2, not x 3.
    data = long({"S1": [1, 2, 3], "S2": [2, 3, 5], "S3": [3, 4, 4], "S4": [5, 6, 6]})
    table = pairwise_comparisons(data, **KEYS).set_index(["a", "b"])
    assert table.loc[("a", "b"), "reason"] == SAME_DIFFERENCE
    for pair in (("a", "c"), ("b", "c")):
        assert table.loc[pair, "p_bonf"] == pytest.approx(min(1, 2 * table.loc[pair, "p_unc"]))
        assert table.loc[pair, "p_corr"] == table.loc[pair, "p_bonf"]


def test_friedman_with_every_rank_tied() -> None:
    result = friedman_test(long({"S1": [2, 2, 2], "S2": [3, 3, 3]}), **KEYS)
    assert math.isnan(result["chi2"]) and math.isnan(result["p"]) and result["reason"]


# --- mixed ANOVA ------------------------------------------------------------------------------------

def test_mixed_with_no_within_error_tests_only_the_between_effect() -> None:
    # G1 differences -1, -1; G2 -3, -3: no variation around the group means -> within and interaction not
    # estimable. Subject means 1.5, 3.5 | 3.5, 5.5, group means 2.5 | 4.5, grand 3.5:
    # SS between = 2 * (2 * 1 + 2 * 1) = 8, error = 2 * (4 * 1) = 8 on 2 df: F = 8 / 4 = 2 on (1, 2),
    # p = 1 - sqrt(2) / 2 (a t on 2 df with t^2 = 2).
    data = long({"S1": [1, 2], "S2": [3, 4], "S3": [2, 5], "S4": [4, 7]}, "ab",
                group={"S1": "G1", "S2": "G1", "S3": "G2", "S4": "G2"})
    table = mixed_anova(data, between="g", **KEYS).set_index("effect")
    assert table.loc["between", "F"] == pytest.approx(2) and table.loc["between", "p"] == pytest.approx(1 - 2**0.5 / 2)
    assert table.loc["between", "SS"] == pytest.approx(8) and pd.isna(table.loc["between", "reason"])
    for effect in ("within", "interaction"):
        assert math.isnan(table.loc[effect, "F"]) and math.isnan(table.loc[effect, "p"])
        assert table.loc[effect, "reason"] == NO_WITHIN_ERROR
    assert (table["n"] == 4).all() and (table["ss_type"] == 3).all()


def test_mixed_with_no_between_error_tests_only_the_within_effects() -> None:
    # Subject means are 2, 2 in G1 and 5, 5 in G2: nothing varies between subjects inside a group.
    data = long({"S1": [1, 3], "S2": [2, 2], "S3": [4, 6], "S4": [6, 4]}, "ab",
                group={"S1": "G1", "S2": "G1", "S3": "G2", "S4": "G2"})
    table = mixed_anova(data, between="g", **KEYS).set_index("effect")
    assert table.loc["between", "reason"] == NO_BETWEEN_ERROR and math.isnan(table.loc["between", "F"])
    assert pd.isna(table.loc["within", "reason"]) and np.isfinite(table.loc["within", "F"])


def test_mixed_refuses_blank_groups_and_bad_ss_types() -> None:
    data = long({"S1": [1, 3], "S2": [2, 5], "S3": [4, 6], "S4": [6, 4]}, "ab",
                group={"S1": "G1", "S2": "G1", "S3": "G2"})
    with pytest.raises(ValueError, match=r"\['S4'\] have no value in 'g'"):
        mixed_anova(data, between="g", **KEYS)
    with pytest.raises(ValueError, match="ss_type must be 2 or 3"):
        mixed_anova(data.dropna(), between="g", ss_type=1, **KEYS)


# --- the whole analysis, its JSON and its report ----------------------------------------------------

@pytest.fixture(scope="module")
def degenerate() -> pd.DataFrame:
    """Three participants; 'flat' has the same difference for everyone, 'real' does not."""
    return tidy_table({"flat": {"P1": [3, 5], "P2": [2, 4], "P3": [1, 3]},
                       "real": {"P1": [1, 2], "P2": [2, 4], "P3": [5, 5]}})


def test_the_json_says_null_and_why(degenerate: pd.DataFrame) -> None:
    result = json.loads(json.dumps(analyze_study(degenerate).to_json_dict(), allow_nan=False))
    flat, real = result["scales"]["flat"], result["scales"]["real"]
    assert real["rm_anova"]["reason"] is None and real["pairwise"][0]["reason"] is None
    assert (flat["rm_anova"]["F"], flat["rm_anova"]["p"]) == (None, None) and flat["rm_anova"]["reason"]
    assert (flat["pairwise"][0]["t"], flat["pairwise"][0]["p_unc"], flat["pairwise"][0]["p_corr"]) == (None,) * 3
    # The family holds two tests, one estimable: Bonferroni multiplies by 1.
    assert result["family"]["n_tests"] == 1
    family = {test["scale"]: test for test in result["family"]["tests"]}
    assert family["flat"]["p_corr"] is None and family["flat"]["reason"] == SAME_DIFFERENCE
    assert family["real"]["p_corr"] == pytest.approx(family["real"]["p_unc"])
    assert all(test["n"] == 3 for test in result["family"]["tests"])
    assert any(f"fewer than the {MIN_SUBJECTS}" in note for note in result["notes"])


def test_the_report_says_not_estimable_and_too_small(degenerate: pd.DataFrame) -> None:
    analysis = analyze_study(degenerate)
    page = render_html_report(analysis, title="Degenerate")
    text = results_paragraph(analysis)
    assert "inf" not in page.replace("info", "")
    assert escape(f"not estimable ({SAME_DIFFERENCE})") in page and escape(f"not estimable ({NO_WITHIN_ERROR})") in page
    assert "Too few participants to test" in text and "not estimable" in text
    assert "flat, F(" not in text and "p < .001" not in text
    assert "family of 1 estimable comparisons" in text and "1 not estimable comparison is not counted" in text
    assert "the family size counts only estimable tests" in page


def test_two_participants_three_conditions_through_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from study_app.cli import main

    data = tmp_path / "two.csv"
    data.write_text("pid,cond,scale,item,value\n" + "".join(
        f"{p},{c},s,i1,{v}\n" for p, values in (("S1", (3, 5, 4)), ("S2", (2, 6, 6)))
        for c, v in zip("abc", values, strict=True)))
    html = tmp_path / "report.html"
    args = ["analyze", str(data), "--subject", "pid", "--within", "cond", "--scale", "scale", "--item", "item",
            "--value", "value", "--json", "-", "--html", str(html)]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    rm = result["scales"]["s"]["rm_anova"]
    assert rm["F"] == pytest.approx(31 / 7) and rm["eps_gg"] == pytest.approx(0.5) and rm["n"] == 2
    assert "Too few participants to test" in html.read_text()
    assert main([*args[:-2], "--ss-type", "2"]) == 0
    capsys.readouterr()
    with pytest.raises(SystemExit) as stopped:
        main([*args[:-2], "--ss-type", "1"])
    assert stopped.value.code == 2


def test_a_blank_group_is_reported_and_left_out_of_every_test() -> None:
    rng = np.random.default_rng(4)
    people = {f"P{i}": list(rng.integers(1, 8, 3).astype(float)) for i in range(1, 9)}
    orders: dict[str, str | None] = {p: ("abc" if i % 2 else "cba") for i, p in enumerate(people)}
    orders["P8"] = None
    tidy = tidy_table({"s": people}, "abc", orders)
    analysis = analyze_study(tidy)
    assert analysis.missing_between == ["P8"]
    assert analysis.rm_anova.loc[0, "n"] == 7 and (analysis.mixed_anova["n"] == 7).all()
    assert (analysis.pairwise["n"] == 7).all() and analysis.friedman.loc[0, "n"] == 7
    assert (analysis.descriptives["n"] == 8).all()  # descriptives keep every available score
    result = analysis.to_json_dict()
    assert result["missing_between"] == {"n": 1, "subjects": ["P8"]}
    assert result["scales"]["s"]["left_out"] == [{"participant": "P8", "reason": "no value in 'order'"}]
    page = render_html_report(analysis, title="Blank group")
    assert "Participants left out of the tests" in page and "no value in &#39;order&#39;" in page
    assert "without a value in &#39;order&#39; (P8)" in page


def test_left_out_says_why_a_score_is_missing() -> None:
    tidy = tidy_table({"s": {f"P{i}": [float(i % 5 + 1), float((i * 3) % 7 + 1)] for i in range(1, 8)}})
    second = tidy.assign(item="s_2")
    tidy = pd.concat([tidy, second, tidy.assign(item="s_3")], ignore_index=True)
    # P2 answers one of three items in b (fewer than half): no score there.
    tidy.loc[(tidy["participant"] == "P2") & (tidy["condition"] == "b") & (tidy["item"] != "s_1"), "value"] = np.nan
    analysis = analyze_study(tidy, mixed=False)
    assert analysis.left_out.to_dict("records") == [
        {"scale": "s", "participant": "P2", "reason": "1 of 3 items answered in b (needs at least 50%)"}]
    assert analysis.rm_anova.loc[0, "n"] == 6
