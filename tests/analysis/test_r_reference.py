"""The app's numbers against R's (afex, car, psych, stats), committed as fixtures.

`r_reference/make_reference.R` analysed the designs in `r_reference/*.csv` (written by
`make_designs.py`) and wrote `r_reference/reference.json`; R is not needed to run these tests. Each
design goes through the same path as `study-app analyze` (CSV -> tidy -> analyze_study -> JSON),
so what is compared is what a user gets. Where the method is the same the numbers agree to 1e-6
(in practice to 1e-12); where they differ on purpose (a statistic R computes from no error
variance) the test says so.
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path
from typing import Any

import pytest

from study_app.analysis.study import analyze_study
from study_app.analysis.tidy import tidy_from_csv

HERE = Path(__file__).parent / "r_reference"
REFERENCE = json.loads((HERE / "reference.json").read_text(encoding="utf-8"))
DESIGNS = REFERENCE["designs"]
TOLERANCE = {"rel": 1e-6, "abs": 1e-9}


@cache
def app_json(design: str, ss_type: int = 3) -> dict[str, Any]:
    """The CLI's JSON for one design (the between factor is `group` where the design has one)."""
    reference = DESIGNS[design]
    has_groups = any("mixed_type3" in scale for scale in reference["scales"].values())
    tidy = tidy_from_csv(HERE / f"{design}.csv", subject="subject", within="condition", scale="scale", item="item",
                         value="value", between="group" if has_groups else None)
    analysis = analyze_study(tidy, within_label="condition", between_label="group", mixed=has_groups,
                             ss_type=ss_type)
    return json.loads(json.dumps(analysis.to_json_dict(), allow_nan=False))


def scales_of(*designs: str) -> list[tuple[str, str]]:
    return [(design, scale) for design in designs for scale in DESIGNS[design]["scales"]]


ALL = scales_of(*DESIGNS)
MIXED = [(d, s) for d, s in ALL if "mixed_type3" in DESIGNS[d]["scales"][s]]
THREE_OR_MORE = [(d, s) for d, s in ALL if len(DESIGNS[d]["conditions"]) >= 3]
REGULAR = [(d, s) for d, s in ALL if d != "constant_difference_2"]


def close(app: float | None, r: float | None) -> bool:
    if r is None:
        return app is None
    return app is not None and app == pytest.approx(r, **TOLERANCE)


def test_the_fixtures_cover_the_designs_the_issue_names() -> None:
    assert REFERENCE["made_with"].startswith("R version 4.")
    assert {len(DESIGNS[d]["conditions"]) for d in DESIGNS} == {2, 3, 4}
    assert DESIGNS["unbalanced_3"]["scales"]["trust"]["groups"] == {"G1": 9, "G2": 16}
    assert len(MIXED) >= 5 and len(THREE_OR_MORE) >= 5


@pytest.mark.parametrize(("design", "scale"), ALL)
def test_descriptives_and_who_is_tested(design: str, scale: str) -> None:
    reference, app = DESIGNS[design]["scales"][scale], app_json(design)["scales"][scale]
    for condition, expected in reference["descriptives"].items():
        got = app["descriptives"][condition]
        assert got["n"] == expected["n"]
        assert close(got["mean"], expected["mean"]) and close(got["sd"], expected["sd"])
    assert app["n_complete"] == reference["n_complete"] == app["rm_anova"]["n"]
    assert sorted(entry["participant"] for entry in app["left_out"]) == sorted(reference["left_out"])


@pytest.mark.parametrize(("design", "scale"), REGULAR)
def test_repeated_measures_anova_as_afex(design: str, scale: str) -> None:
    reference = DESIGNS[design]["scales"][scale]["rm_anova"]
    app = app_json(design)["scales"][scale]["rm_anova"]
    for key in ("F", "df1", "df2", "p", "ges"):
        assert close(app[key], reference[key]), key
    for key in ("eps_gg", "p_gg", "eps_hf", "p_hf", "mauchly_W", "mauchly_p"):
        if key in reference:  # afex has them only for 3+ levels and a regular error matrix
            assert close(app[key], reference[key]), key


@pytest.mark.parametrize(("design", "scale"), THREE_OR_MORE)
def test_greenhouse_geisser_as_base_r(design: str, scale: str) -> None:
    """stats::anova.mlm(test = "Spherical") also corrects when the error matrix is singular."""
    reference = DESIGNS[design]["scales"][scale]["rm_spherical"]
    app = app_json(design)["scales"][scale]["rm_anova"]
    assert close(app["eps_gg"], reference["eps_gg"])
    assert close(app["p_gg"], reference["p_gg"])
    assert close(app["p_hf"], reference["p_hf"])


@pytest.mark.parametrize("ss_type", [3, 2])
@pytest.mark.parametrize(("design", "scale"), MIXED)
def test_mixed_anova_as_afex(design: str, scale: str, ss_type: int) -> None:
    reference = DESIGNS[design]["scales"][scale][f"mixed_type{ss_type}"]
    app = app_json(design, ss_type)["scales"][scale]
    names = {"between": "group", "within": "condition", "interaction": "group:condition"}
    assert app["groups"] == DESIGNS[design]["scales"][scale]["groups"]
    for effect, expected in reference.items():
        got = app["mixed_anova"][names[effect]]
        assert got["ss_type"] == ss_type and got["n"] == DESIGNS[design]["scales"][scale]["n_complete"]
        for key in ("SS", "df1", "df2", "F", "p", "ges", "eps_gg", "p_gg", "eps_hf", "p_hf", "mauchly_W",
                    "mauchly_p"):
            if key in expected:
                assert close(got[key], expected[key]), (effect, key)


def test_type_ii_and_iii_differ_only_in_the_within_effect_of_unbalanced_groups() -> None:
    type3 = app_json("unbalanced_3", 3)["scales"]["trust"]["mixed_anova"]
    type2 = app_json("unbalanced_3", 2)["scales"]["trust"]["mixed_anova"]
    assert type3["condition"]["SS"] != pytest.approx(type2["condition"]["SS"], rel=0.1)
    for effect in ("group", "group:condition"):
        assert type3[effect]["SS"] == pytest.approx(type2[effect]["SS"], rel=1e-12)
    balanced3 = app_json("balanced_2", 3)["scales"]["comfort"]["mixed_anova"]["condition"]
    balanced2 = app_json("balanced_2", 2)["scales"]["comfort"]["mixed_anova"]["condition"]
    assert balanced3["SS"] == pytest.approx(balanced2["SS"], rel=1e-12)


@pytest.mark.parametrize(("design", "scale"), REGULAR)
def test_pairwise_tests_as_r(design: str, scale: str) -> None:
    reference = DESIGNS[design]["scales"][scale]["pairwise"]
    app = app_json(design)["scales"][scale]["pairwise"]
    assert [(p["a"], p["b"]) for p in app] == [(p["a"], p["b"]) for p in reference]
    for got, expected in zip(app, reference, strict=True):
        assert got["n"] == expected["n"]
        for key in ("mean_diff", "t", "dof", "ci_low", "ci_high"):
            assert close(got[key], expected[key]), key
        assert close(got["p_unc"], expected["p"])
        if expected["wilcoxon_exact"]:  # both exact; with ties R and SciPy use different approximations
            assert close(got["wilcoxon_p"], expected["wilcoxon_p"])


@pytest.mark.parametrize(("design", "scale"), THREE_OR_MORE)
def test_friedman_as_r(design: str, scale: str) -> None:
    reference = DESIGNS[design]["scales"][scale]["friedman"]
    app = app_json(design)["scales"][scale]["friedman"]
    for key in ("chi2", "dof", "p"):
        assert close(app[key], reference[key]), key


@pytest.mark.parametrize(("design", "scale"), [(d, s) for d, s in ALL if "alpha" in DESIGNS[d]["scales"][s]])
def test_alpha_as_psych(design: str, scale: str) -> None:
    reference = DESIGNS[design]["scales"][scale]["alpha"]
    app = app_json(design)["scales"][scale]["reliability"]
    assert set(app) == set(reference)
    for group, expected in reference.items():
        assert app[group]["n"] == expected["n"] and app[group]["k_items"] == expected["k_items"]
        assert close(app[group]["alpha"], expected["alpha"]), group


def test_r_finds_significance_where_there_is_no_error_and_the_app_does_not() -> None:
    """Every difference is +2: R's error SS is rounding noise (4e-16), so afex prints F = 5e16, p = 2e-25."""
    reference = DESIGNS["constant_difference_2"]["scales"]["s"]
    assert reference["rm_anova"]["error_SS"] < 1e-12 and reference["rm_anova"]["p"] < 1e-20
    assert reference["pairwise"][0]["t"] is None  # t.test refuses: "data are essentially constant"
    app = app_json("constant_difference_2")
    rm = app["scales"]["s"]["rm_anova"]
    assert (rm["F"], rm["p"], rm["np2"]) == (None, None, None)
    assert rm["reason"].startswith("no within-subject error variance")
    assert rm["df1"] == 1 and rm["df2"] == 3
    assert math.isclose(rm["ges"], reference["rm_anova"]["ges"], rel_tol=1e-9)  # the effect size is defined
    pair = app["scales"]["s"]["pairwise"][0]
    assert pair["t"] is None and pair["p_unc"] is None and pair["p_corr"] is None and pair["reason"]
    assert app["family"]["n_tests"] == 0


def test_two_subjects_three_conditions_as_afex_and_base_r() -> None:
    reference = DESIGNS["two_subjects_3"]["scales"]["s"]
    rm = app_json("two_subjects_3")["scales"]["s"]["rm_anova"]
    assert (rm["df1"], rm["df2"]) == (2, 2) and close(rm["F"], reference["rm_anova"]["F"])
    assert "eps_gg" not in reference["rm_anova"]  # car: singular error matrix, no corrections
    assert rm["eps_gg"] == pytest.approx(0.5) == reference["rm_spherical"]["eps_gg"]
    assert rm["mauchly_W"] is None and rm["eps_hf"] is None and rm["p_hf"] is None
    assert "need at least 3 complete subjects" in rm["sphericity_reason"]
