"""Repeated-measures and mixed ANOVA against published output and independent implementations."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
import statsmodels.formula.api as smf
from scipy import stats
from statsmodels.stats.anova import AnovaRM

from study_app.analysis.anova import mixed_anova, rm_anova
from study_app.analysis.scoring import scale_scores
from study_app.analysis.simulate import simulate_study


def test_rm_anova_reproduces_fields_spss_output(bushtucker_long: pd.DataFrame) -> None:
    # Field (2009), Discovering Statistics Using SPSS, 3rd ed., section 13.8 (SPSS output):
    # Mauchly's W = .136, chi2(5) = 11.41, p = .047; GG epsilon = .533, HF epsilon = .666;
    # F(3, 21) = 3.79, p = .026; GG-corrected p = .063; HF-corrected p = .048.
    result = rm_anova(bushtucker_long, dv="retch", within="animal", subject="celebrity")
    assert result["F"] == pytest.approx(3.79, abs=0.005)
    assert (result["df1"], result["df2"]) == (3, 21)
    assert result["p"] == pytest.approx(0.026, abs=0.0005)
    assert result["mauchly_W"] == pytest.approx(0.136, abs=0.0005)
    assert result["mauchly_chi2"] == pytest.approx(11.41, abs=0.005)
    assert result["mauchly_dof"] == 5
    assert result["mauchly_p"] == pytest.approx(0.047, abs=0.0005)
    assert result["eps_gg"] == pytest.approx(0.533, abs=0.0005)
    assert result["eps_hf"] == pytest.approx(0.666, abs=0.0005)
    assert result["p_gg"] == pytest.approx(0.063, abs=0.0005)
    assert result["p_hf"] == pytest.approx(0.048, abs=0.0005)


def greenhouse_geisser_by_hand(wide: np.ndarray) -> float:
    """Box's epsilon from orthonormal contrasts of the conditions' covariance matrix."""
    k = wide.shape[1]
    helmert = np.linalg.qr(np.column_stack([np.ones(k), np.eye(k)[:, : k - 1]]))[0][:, 1:]
    transformed = helmert.T @ np.cov(wide, rowvar=False) @ helmert
    return float(np.trace(transformed) ** 2 / ((k - 1) * np.sum(transformed**2)))


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # pingouin 0.5.5 on pandas 3
def test_rm_anova_matches_statsmodels_and_hand_formulas(three_condition_tidy: pd.DataFrame) -> None:
    scores = scale_scores(three_condition_tidy, subject="participant", within="condition", scale="scale",
                          value="value", item="item")
    comfort = scores[scores["scale"] == "comfort"]
    result = rm_anova(comfort, dv="score", within="condition", subject="participant")
    reference = AnovaRM(comfort, depvar="score", subject="participant", within=["condition"]).fit().anova_table
    assert result["F"] == pytest.approx(reference["F Value"].iloc[0], rel=1e-10)
    assert result["df1"] == reference["Num DF"].iloc[0] and result["df2"] == reference["Den DF"].iloc[0]
    assert result["p"] == pytest.approx(reference["Pr > F"].iloc[0], rel=1e-8)

    wide = comfort.pivot(index="participant", columns="condition", values="score").to_numpy()
    grand = wide.mean()
    ss_effect = wide.shape[0] * ((wide.mean(axis=0) - grand) ** 2).sum()
    ss_subjects = wide.shape[1] * ((wide.mean(axis=1) - grand) ** 2).sum()
    ss_error = ((wide - grand) ** 2).sum() - ss_effect - ss_subjects
    assert result["np2"] == pytest.approx(ss_effect / (ss_effect + ss_error), rel=1e-10)
    assert result["ges"] == pytest.approx(ss_effect / (ss_effect + ss_subjects + ss_error), rel=1e-10)
    generalized = pg.rm_anova(comfort, dv="score", within="condition", subject="participant", effsize="ng2")
    assert result["ges"] == pytest.approx(generalized["ng2"].iloc[0], rel=1e-10)

    eps = greenhouse_geisser_by_hand(wide)
    assert result["eps_gg"] == pytest.approx(eps, rel=1e-10)
    assert result["p_gg"] == pytest.approx(stats.f.sf(result["F"], 2 * eps, 2 * (len(wide) - 1) * eps), rel=1e-10)


def test_two_conditions_need_no_sphericity_correction(sleep_long: pd.DataFrame) -> None:
    result = rm_anova(sleep_long, dv="extra", within="drug", subject="patient")
    # R: t.test(extra ~ group, data = sleep, paired = TRUE) gives t = -4.0621, df = 9; F = t^2.
    assert result["F"] == pytest.approx(4.0621**2, abs=5e-3)
    assert "eps_gg" not in result


def test_rm_anova_drops_subjects_missing_a_condition(sleep_long: pd.DataFrame) -> None:
    holed = sleep_long.copy()
    holed.loc[(holed["patient"] == "S1") & (holed["drug"] == "two"), "extra"] = np.nan
    assert rm_anova(holed, dv="extra", within="drug", subject="patient")["n"] == 9
    alone = rm_anova(sleep_long[sleep_long["patient"] == "S1"], dv="extra", within="drug", subject="patient")
    assert alone["n"] == 1 and np.isnan(alone["F"]) and np.isnan(alone["p"])
    assert alone["reason"] == "fewer than two complete subjects"


@pytest.fixture(scope="module")
def crossover_scores() -> pd.DataFrame:
    """A balanced AB/BA crossover (20 per order) with a period effect, scored per scale."""
    tidy = simulate_study(40, period_effect=0.6, seed=21)
    scores = scale_scores(tidy, subject="participant", within="condition", scale="scale", value="value",
                          item="item")
    orders = tidy.drop_duplicates("participant")[["participant", "order"]]
    return scores[scores["scale"] == "sociability"].merge(orders, on="participant")


def test_mixed_anova_equals_the_crossover_t_tests(crossover_scores: pd.DataFrame) -> None:
    table = mixed_anova(crossover_scores, dv="score", within="condition", subject="participant",
                        between="order").set_index("effect")
    wide = crossover_scores.pivot(index="participant", columns="condition", values="score")
    order = crossover_scores.drop_duplicates("participant").set_index("participant")["order"].loc[wide.index]
    means = wide.mean(axis=1)
    differences = wide["gestures"] - wide["remote"]
    groups = list(order.unique())
    # Between-subjects effect = Student's t-test on subject means; interaction = t-test on differences.
    t_between = stats.ttest_ind(means[order == groups[0]], means[order == groups[1]]).statistic
    t_interaction = stats.ttest_ind(differences[order == groups[0]], differences[order == groups[1]]).statistic
    assert table.loc["between", "F"] == pytest.approx(t_between**2, rel=1e-9)
    assert table.loc["interaction", "F"] == pytest.approx(t_interaction**2, rel=1e-9)
    # Within effect: the intercept of the differences regressed on order (sum coding), via statsmodels.
    fit = smf.ols("d ~ C(g, Sum)", data=pd.DataFrame({"d": differences, "g": order})).fit()
    assert table.loc["within", "F"] == pytest.approx(fit.tvalues["Intercept"] ** 2, rel=1e-9)
    assert table.loc["within", "df2"] == 38
    assert table.loc["interaction", "p"] == pytest.approx(
        stats.ttest_ind(differences[order == groups[0]], differences[order == groups[1]]).pvalue, rel=1e-8)


def test_mixed_anova_effect_sizes_by_hand(crossover_scores: pd.DataFrame) -> None:
    table = mixed_anova(crossover_scores, dv="score", within="condition", subject="participant",
                        between="order").set_index("effect")
    data = crossover_scores
    grand = data["score"].mean()
    subject_mean = data.groupby("participant")["score"].transform("mean")
    group_mean = data.groupby("order")["score"].transform("mean")
    cell_mean = data.groupby(["order", "condition"])["score"].transform("mean")
    condition_mean = data.groupby("condition")["score"].transform("mean")
    ss_between = ((group_mean - grand) ** 2).sum()
    ss_subjects_within_groups = ((subject_mean - group_mean) ** 2).sum()
    ss_within = ((condition_mean - grand) ** 2).sum()
    ss_interaction = ((cell_mean - group_mean - condition_mean + grand) ** 2).sum()
    ss_error = ((data["score"] - cell_mean - subject_mean + group_mean) ** 2).sum()
    assert table.loc["between", "SS"] == pytest.approx(ss_between, rel=1e-9)
    assert table.loc["within", "SS"] == pytest.approx(ss_within, rel=1e-9)
    assert table.loc["interaction", "SS"] == pytest.approx(ss_interaction, rel=1e-9)
    assert table.loc["within", "np2"] == pytest.approx(ss_within / (ss_within + ss_error), rel=1e-9)
    denominator = ss_subjects_within_groups + ss_error  # Olejnik & Algina (2003), all factors manipulated
    for effect, ss in (("between", ss_between), ("within", ss_within), ("interaction", ss_interaction)):
        assert table.loc[effect, "ges"] == pytest.approx(ss / (ss + denominator), rel=1e-9)
    assert table.loc["interaction", "source"] == "order:condition"


def test_mixed_anova_refuses_bad_designs(crossover_scores: pd.DataFrame) -> None:
    one_group = crossover_scores.assign(order="AB")
    with pytest.raises(ValueError, match="at least two groups"):
        mixed_anova(one_group, dv="score", within="condition", subject="participant", between="order")
    changing = crossover_scores.copy()
    changing.loc[changing.index[0], "order"] = "other"
    with pytest.raises(ValueError, match="must not change"):
        mixed_anova(changing, dv="score", within="condition", subject="participant", between="order")
