"""One call that runs the whole analysis of a study: :func:`analyze_study`.

The result, :class:`StudyAnalysis`, holds every table as a DataFrame (for the report, the exports
and notebooks) and serialises to the CLI's JSON contract with :meth:`StudyAnalysis.to_json_dict`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from study_app.analysis.anova import MIXED_COLUMNS, SS_TYPES, complete_subjects, mixed_anova, rm_anova
from study_app.analysis.descriptives import describe_scores
from study_app.analysis.posthoc import (
    PADJUST_METHODS,
    PAIRWISE_COLUMNS,
    family_comparisons,
    friedman_test,
    pairwise_comparisons,
)
from study_app.analysis.reliability import POOLED, RELIABILITY_THRESHOLD, reliability_tables
from study_app.analysis.scoring import reverse_key, scale_scores
from study_app.analysis.tidy import validate_tidy

RM_ANOVA_COLUMNS = [
    "scale", "n", "k", "F", "df1", "df2", "p", "np2", "ges", "SS_effect", "SS_subjects", "SS_error",
    "mauchly_W", "mauchly_chi2", "mauchly_dof", "mauchly_p", "eps_gg", "p_gg", "eps_hf", "p_hf", "reason",
    "sphericity_reason",
]
MIXED_TABLE_COLUMNS = ["scale", *MIXED_COLUMNS]
LEFT_OUT_COLUMNS = ["scale", "participant", "reason"]

# Fewer complete subjects than this and the report warns: below 6, the Wilcoxon signed-rank test
# cannot reach p < .05 at all (its smallest two-sided exact p with 5 pairs is 2 / 2^5 = .0625), and
# the normality the t-tests and ANOVAs rest on cannot be judged from a handful of differences.
MIN_SUBJECTS = 6

SS_TYPE_NAMES = {3: "type III", 2: "type II"}


@dataclass
class StudyAnalysis:
    """Everything :func:`analyze_study` computed. Tables are long DataFrames with a ``scale`` column.

    ``n`` everywhere: descriptives and reliability use every available score; the tests (rm and
    mixed ANOVA, pairwise, Friedman, the family) use complete cases, the participants with a score
    in every condition (and, with a mixed ANOVA, a between-group value). ``left_out`` lists per scale
    who is missing from the tests and why.
    """

    conditions: list[str]
    scales: list[str]
    items: dict[str, list[str]]
    within_label: str
    between_label: str | None
    padjust: str
    n_subjects: int
    n_excluded: int
    value_range: tuple[float, float]
    threshold: float
    tidy: pd.DataFrame
    scores: pd.DataFrame
    reliability: pd.DataFrame
    item_statistics: pd.DataFrame
    descriptives: pd.DataFrame
    rm_anova: pd.DataFrame
    mixed_anova: pd.DataFrame | None
    pairwise: pd.DataFrame
    friedman: pd.DataFrame | None
    family: pd.DataFrame
    orders: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    ss_type: int = 3
    min_subjects: int = MIN_SUBJECTS
    missing_between: list[str] = field(default_factory=list)
    left_out: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=LEFT_OUT_COLUMNS))
    groups: dict[str, dict[str, int]] = field(default_factory=dict)  # scale -> group -> complete subjects

    def to_json_dict(self) -> dict[str, Any]:
        """The CLI contract: numbers at full double precision, NaN as null, a reason where not estimable."""
        result: dict[str, Any] = {
            "n_subjects": int(self.n_subjects),
            "ss_type": self.ss_type,
            "min_subjects": self.min_subjects,
            "scales": {scale: self._scale_json(scale) for scale in self.scales},
            "family": {
                "padjust": self.padjust,
                "n_tests": int(self.family["p_unc"].notna().sum()),
                "tests": [
                    {key: _json_value(row[key])
                     for key in ("scale", "a", "b", "n", "t", "dof", "p_unc", "p_corr", "reason")}
                    for row in self.family.to_dict("records")
                ],
            },
            "notes": list(self.notes),
        }
        if self.between_label is not None:
            result["missing_between"] = {"n": len(self.missing_between), "subjects": list(self.missing_between)}
        return result

    def _scale_json(self, scale: str) -> dict[str, Any]:
        left_out = self.left_out[self.left_out["scale"] == scale]
        entry: dict[str, Any] = {
            "n_complete": int(self.rm_anova.set_index("scale").loc[scale, "n"]),
            "left_out": [{"participant": row["participant"], "reason": row["reason"]}
                         for row in left_out.to_dict("records")],
            "reliability": self._reliability_json(scale),
            "descriptives": {
                row["condition"]: {key: _json_value(row[key]) for key in ("mean", "sd", "n")}
                for row in self.descriptives[self.descriptives["scale"] == scale].to_dict("records")
            },
            "rm_anova": self._rm_anova_json(scale),
        }
        if self.mixed_anova is not None:
            rows = self.mixed_anova[self.mixed_anova["scale"] == scale]
            three_or_more = len(self.conditions) >= 3
            entry["mixed_anova"] = {
                _effect_name(row["effect"], self.between_label, self.within_label): {
                    key: _json_value(row[key])
                    for key in ("SS", "df1", "df2", "F", "p", "np2", "ges", "n", "ss_type", "reason")
                    + (("eps_gg", "p_gg", "eps_hf", "p_hf", "mauchly_W", "mauchly_p", "sphericity_reason")
                       if three_or_more and row["effect"] != "between" else ())
                }
                for row in rows.to_dict("records")
            }
            entry["groups"] = dict(self.groups.get(scale, {}))
        entry["pairwise"] = [
            {key: _json_value(row[key])
             for key in ("a", "b", "n", "mean_diff", "ci_low", "ci_high", "t", "dof", "p_unc", "p_corr", "dz",
                         "hedges_g", "reason", "wilcoxon_W", "wilcoxon_p", "wilcoxon_reason")}
            for row in self.pairwise[self.pairwise["scale"] == scale].to_dict("records")
        ]
        if self.friedman is not None:
            rows = self.friedman[self.friedman["scale"] == scale]
            if not rows.empty:
                entry["friedman"] = {key: _json_value(rows.iloc[0][key])
                                     for key in ("chi2", "dof", "p", "kendall_w", "n", "reason")}
        return entry

    def _reliability_json(self, scale: str) -> dict[str, Any] | None:
        rows = self.reliability[self.reliability["scale"] == scale]
        if rows.empty:
            return None
        return {
            row["group"]: {key: _json_value(row[key]) for key in ("alpha", "ci_low", "ci_high", "n", "k_items")}
            for row in rows.to_dict("records")
        }

    def _rm_anova_json(self, scale: str) -> dict[str, Any]:
        row = self.rm_anova.set_index("scale").loc[scale]
        keys = ["F", "df1", "df2", "p", "np2", "ges", "n", "reason"]
        if len(self.conditions) >= 3:
            keys += ["eps_gg", "p_gg", "eps_hf", "p_hf", "mauchly_W", "mauchly_p", "sphericity_reason"]
        return {key: _json_value(row[key]) for key in keys}

    def scale_table(self, table: str, scale: str) -> pd.DataFrame:
        """Rows of one of the long tables (e.g. ``"pairwise"``) for one scale."""
        frame = getattr(self, table)
        if not isinstance(frame, pd.DataFrame) or "scale" not in frame.columns:
            raise ValueError(f"{table!r} is not a per-scale table of this analysis")
        return frame[frame["scale"] == scale]


def _effect_name(effect: str, between: str | None, within: str) -> str:
    return {"between": str(between), "within": within, "interaction": f"{between}:{within}"}[effect]


def _json_value(value: Any) -> Any:
    """Plain JSON types: NaN/NA -> None, integral floats that count things stay numbers."""
    if value is None or value is pd.NA:
        return None
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        number = float(value)
        return None if math.isnan(number) or math.isinf(number) else number
    return str(value)


def _apply_reverse_keys(tidy: pd.DataFrame, reverse: Mapping[str, tuple[int, int]]) -> pd.DataFrame:
    unknown = sorted(set(reverse) - set(tidy["item"]))
    if unknown:
        raise ValueError(f"reverse-keyed item(s) {unknown} are not in the data")
    tidy = tidy.copy()
    for item, (low, high) in reverse.items():
        rows = tidy["item"] == item
        tidy.loc[rows, "value"] = reverse_key(tidy.loc[rows, "value"], low=low, high=high)
    return tidy


def _resolve_conditions(tidy: pd.DataFrame, conditions: Sequence[str] | None) -> list[str]:
    present = list(pd.unique(tidy["condition"]))
    if conditions is None:
        return present
    conditions = [str(condition) for condition in conditions]
    unknown = [c for c in conditions if c not in present]
    if unknown:
        raise ValueError(f"condition(s) {unknown} are not in the data; it has {present}")
    return conditions


def _participant_attributes(tidy: pd.DataFrame) -> pd.DataFrame:
    """Order per participant and period per participant x condition, to join onto scores."""
    return tidy.drop_duplicates(["participant", "condition"])[["participant", "condition", "order", "period"]]


def _score_table(tidy: pd.DataFrame, min_fraction: float) -> pd.DataFrame:
    scores = scale_scores(tidy, subject="participant", within="condition", scale="scale",
                          value="value", item="item", min_fraction=min_fraction)
    scores = scores.merge(_participant_attributes(tidy), on=["participant", "condition"], how="left")
    return scores[["participant", "condition", "period", "order", "scale", "score", "n_items"]]


def _left_out_of_tests(
    scores: pd.DataFrame, tidy: pd.DataFrame, *, conditions: list[str], missing_between: list[str],
    between_label: str | None, min_fraction: float,
) -> pd.DataFrame:
    """Per scale, who is missing from the tests (complete cases) and why; descriptives keep them."""
    records = []
    blank = set(missing_between)
    for scale in pd.unique(scores["scale"]):
        part = scores[scores["scale"] == scale]
        k_items = tidy.loc[tidy["scale"] == scale, "item"].nunique()
        answered = part.set_index(["participant", "condition"])["n_items"].to_dict()
        has_score = part.dropna(subset=["score"]).groupby("participant")["condition"].agg(set).to_dict()
        for participant in pd.unique(tidy["participant"]):
            reasons = []
            for condition in conditions:
                if condition in has_score.get(participant, set()):
                    continue
                given = int(answered.get((participant, condition), 0))
                if given == 0:
                    reasons.append(f"no answers in {condition}")
                else:
                    reasons.append(f"{given} of {k_items} items answered in {condition} "
                                   f"(needs at least {min_fraction:.0%})")
            if participant in blank:
                reasons.append(f"no value in '{between_label}'")
            if reasons:
                records.append({"scale": str(scale), "participant": str(participant), "reason": "; ".join(reasons)})
    return pd.DataFrame(records, columns=LEFT_OUT_COLUMNS)


def _analyze_scale(
    scale: str,
    scores: pd.DataFrame,
    *,
    conditions: list[str],
    padjust: str,
    ci: float,
    run_mixed: bool,
    ss_type: int,
    notes: list[str],
) -> tuple[dict[str, Any], pd.DataFrame | None, pd.DataFrame, dict[str, Any] | None]:
    """rm ANOVA, mixed ANOVA, pairwise tests and Friedman for one scale's scores (the tests' sample)."""
    keys: dict[str, Any] = {"dv": "score", "within": "condition", "subject": "participant",
                            "conditions": conditions}
    rm_row = {"scale": scale, **rm_anova(scores, **keys)}
    n_complete = int(rm_row["n"])
    if n_complete < MIN_SUBJECTS:
        notes.append(
            f"{scale}: only {n_complete} participant{'s' if n_complete != 1 else ''} with a score in every "
            f"condition, fewer than the {MIN_SUBJECTS} this report asks for: too few to test. Below "
            f"{MIN_SUBJECTS} the Wilcoxon test cannot reach p < .05 and the t-tests' and ANOVAs' normality "
            "cannot be judged; read these tests as descriptions, not evidence."
        )
    mixed = None
    if run_mixed:
        try:
            mixed = mixed_anova(scores, between="order", ss_type=ss_type, **keys).assign(scale=scale)
        except ValueError as error:
            notes.append(f"{scale}: no mixed ANOVA ({error}).")
    pairwise = pairwise_comparisons(scores, padjust=padjust, ci=ci, **keys).assign(scale=scale)
    friedman = {"scale": scale, **friedman_test(scores, **keys)} if len(conditions) >= 3 else None
    return rm_row, mixed, pairwise, friedman


def _not_estimable_notes(rm_table: pd.DataFrame, mixed: pd.DataFrame | None, pairwise: pd.DataFrame) -> list[str]:
    """One line per kind of test that could not be estimated, and where sphericity was skipped."""
    notes = []
    for row in rm_table.itertuples():
        if isinstance(row.reason, str):
            notes.append(f"{row.scale}: repeated-measures ANOVA not estimable ({row.reason}).")
        elif isinstance(row.sphericity_reason, str):
            notes.append(f"{row.scale}: sphericity not fully tested ({row.sphericity_reason}); "
                         "the Greenhouse-Geisser corrected p is reported.")
    if mixed is not None:
        for row in mixed.itertuples():
            if isinstance(row.reason, str):
                notes.append(f"{row.scale}: mixed ANOVA {row.source} not estimable ({row.reason}).")
    for row in pairwise.itertuples():
        if isinstance(row.reason, str):
            notes.append(f"{row.scale}: t-test {row.a} − {row.b} not estimable ({row.reason}); "
                         "left out of the correction family.")
    return notes


def analyze_study(
    tidy: pd.DataFrame,
    *,
    padjust: str = "bonf",
    conditions: Sequence[str] | None = None,
    within_label: str = "condition",
    between_label: str = "order",
    mixed: bool | None = None,
    reverse: Mapping[str, tuple[int, int]] | None = None,
    min_fraction: float = 0.5,
    value_range: tuple[float, float] | None = None,
    threshold: float = RELIABILITY_THRESHOLD,
    ci: float = 0.95,
    ss_type: int = 3,
) -> StudyAnalysis:
    """Reliability, descriptives, ANOVAs and pairwise comparisons of every scale of a tidy table.

    - Excluded participants are dropped first; ``reverse`` maps item -> (low, high) to reverse-key.
    - ``conditions`` fixes the order of conditions (default: order of first appearance); pairwise
      tests compare a minus b for a before b.
    - ``mixed``: run the mixed ANOVA with ``order`` as the between factor (default: when the data
      have two or more orders). ``within_label``/``between_label`` name the factors in the JSON.
      ``ss_type`` 3 (default; SPSS, JASP, afex) or 2 for its within effect with unbalanced groups.
    - With a mixed ANOVA, participants without an ``order`` are left out of every test of every
      scale (rm and mixed ANOVA, pairwise, Friedman), so all tests share one sample, and are
      listed in ``missing_between``; descriptives and reliability keep them.
    - ``padjust`` corrects the pairwise p values within each scale and across the family of
      scales (estimable tests only); Bonferroni and Holm are always reported too.
    """
    if padjust not in PADJUST_METHODS:
        raise ValueError(f"padjust must be one of {list(PADJUST_METHODS)}; got {padjust!r}")
    if ss_type not in SS_TYPES:
        raise ValueError(f"ss_type must be 2 or 3; got {ss_type!r}")
    clean = validate_tidy(tidy)
    n_excluded = int(clean.loc[clean["excluded"], "participant"].nunique())
    included = clean[~clean["excluded"]]
    if included.empty:
        raise ValueError("no participants left after exclusions")
    if reverse:
        included = _apply_reverse_keys(included, reverse)
    condition_list = _resolve_conditions(included, conditions)
    if POOLED in condition_list:
        raise ValueError(f"a condition may not be named '{POOLED}': the reliability tables use that name")
    included = included[included["condition"].isin(condition_list)]
    if len(condition_list) < 2:
        raise ValueError(f"needs at least two conditions; the data have {condition_list}")
    scale_list = [str(scale) for scale in pd.unique(included["scale"])]
    items = {s: [str(i) for i in pd.unique(included.loc[included["scale"] == s, "item"])] for s in scale_list}
    people = included.drop_duplicates("participant")
    orders = people["order"].dropna().value_counts(sort=False)
    run_mixed = len(orders) >= 2 if mixed is None else mixed
    if run_mixed and len(orders) < 2:
        raise ValueError(f"the mixed ANOVA needs two or more groups in '{between_label}'; got {len(orders)}")
    missing_between = [str(p) for p in people.loc[people["order"].isna(), "participant"]] if run_mixed else []

    notes: list[str] = []
    if missing_between:
        notes.append(
            f"{len(missing_between)} participant{'s' if len(missing_between) != 1 else ''} without a value in "
            f"'{between_label}' ({', '.join(missing_between)}) {'are' if len(missing_between) != 1 else 'is'} left "
            "out of every test (repeated-measures and mixed ANOVA, pairwise and Friedman tests), so that all "
            "tests share one sample; the descriptives and reliability include them."
        )
    scores = _score_table(included, min_fraction)
    tested = scores[~scores["participant"].isin(missing_between)]
    reliability, item_stats = reliability_tables(included, conditions=condition_list, threshold=threshold, ci=ci)
    descriptives = describe_scores(scores, dv="score", by=["scale", "condition"])
    descriptives = _in_design_order(descriptives, scale_list, condition_list)

    rm_rows, mixed_frames, pairwise_frames, friedman_rows = [], [], {}, []
    for scale, scale_scores_frame in tested.groupby("scale", sort=False):
        rm_row, mixed_frame, pairwise_frame, friedman_row = _analyze_scale(
            str(scale), scale_scores_frame, conditions=condition_list, padjust=padjust, ci=ci,
            run_mixed=run_mixed, ss_type=ss_type, notes=notes,
        )
        rm_rows.append(rm_row)
        if mixed_frame is not None:
            mixed_frames.append(mixed_frame)
        pairwise_frames[str(scale)] = pairwise_frame
        if friedman_row is not None:
            friedman_rows.append(friedman_row)

    pairwise = pd.concat(pairwise_frames.values(), ignore_index=True)[["scale", *PAIRWISE_COLUMNS]]
    mixed_table = None
    if run_mixed:
        mixed_table = (
            pd.concat(mixed_frames, ignore_index=True)[MIXED_TABLE_COLUMNS]
            if mixed_frames
            else pd.DataFrame(columns=MIXED_TABLE_COLUMNS)
        )
    rm_table = pd.DataFrame(rm_rows).reindex(columns=RM_ANOVA_COLUMNS)
    notes.extend(_not_estimable_notes(rm_table, mixed_table, pairwise))
    groups: dict[str, dict[str, int]] = {}
    if run_mixed:
        keys = {"dv": "score", "within": "condition", "subject": "participant", "conditions": condition_list}
        for scale, frame in tested.groupby("scale", sort=False):
            complete = complete_subjects(frame, **keys).drop_duplicates("participant")
            groups[str(scale)] = {str(g): int(c) for g, c in complete["order"].value_counts(sort=False).items()}
    low, high = value_range or (float(np.nanmin(included["value"])), float(np.nanmax(included["value"])))
    return StudyAnalysis(
        conditions=condition_list,
        scales=scale_list,
        items=items,
        within_label=within_label,
        between_label=between_label if run_mixed else None,
        padjust=padjust,
        n_subjects=int(included["participant"].nunique()),
        n_excluded=n_excluded,
        value_range=(low, high),
        threshold=threshold,
        tidy=included,
        scores=scores,
        reliability=reliability,
        item_statistics=item_stats,
        descriptives=descriptives,
        rm_anova=rm_table,
        mixed_anova=mixed_table,
        pairwise=pairwise,
        friedman=pd.DataFrame(friedman_rows) if friedman_rows else None,
        family=family_comparisons(pairwise_frames, padjust=padjust),
        orders={str(order): int(count) for order, count in orders.items()},
        notes=notes,
        ss_type=ss_type,
        missing_between=missing_between,
        left_out=_left_out_of_tests(scores, included, conditions=condition_list, missing_between=missing_between,
                                    between_label=between_label, min_fraction=min_fraction),
        groups=groups,
    )


def _in_design_order(table: pd.DataFrame, scales: list[str], conditions: list[str]) -> pd.DataFrame:
    rank = {(s, c): i for i, (s, c) in enumerate((s, c) for s in scales for c in conditions)}
    keys = [rank.get((s, c), len(rank)) for s, c in zip(table["scale"], table["condition"], strict=True)]
    return table.assign(_rank=keys).sort_values("_rank", kind="stable").drop(columns="_rank").reset_index(drop=True)


__all__ = ["MIN_SUBJECTS", "POOLED", "StudyAnalysis", "analyze_study"]
