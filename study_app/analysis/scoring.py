"""Scoring: reverse keys, scale scores, SUS and NASA-TLX.

This is the project's one scoring implementation; the questionnaire package calls it.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import pandas as pd

ArrayLike = TypeVar("ArrayLike", float, int, np.ndarray, pd.Series, pd.DataFrame)

SUS_ITEMS = 10
TLX_SUBSCALES = 6
TLX_COMPARISONS = 15  # 6 choose 2 pairwise comparisons

# How a scale's score is computed: the mean of its items (scale_scores), or a published formula
# over the whole questionnaire; those formulas give a score on a fixed range.
SCORING_RULES = ("mean", "sus", "tlx_raw")
SCORE_RANGES = {"sus": (0.0, 100.0), "tlx_raw": (0.0, 100.0)}


def reverse_key(values: ArrayLike, *, low: int, high: int) -> ArrayLike:
    """Reverse a response on a ``low``..``high`` scale: ``low + high - value`` (NaN stays NaN).

    Works on scalars, NumPy arrays, Series and DataFrames and returns the same kind.
    """
    if not low < high:
        raise ValueError(f"low ({low}) must be smaller than high ({high})")
    if isinstance(values, list | tuple):
        values = np.asarray(values, dtype="float64")
    as_array = np.asarray(values, dtype="float64")
    present = as_array[~np.isnan(as_array)]
    if present.size and (present.min() < low or present.max() > high):
        raise ValueError(
            f"values must lie in [{low}, {high}]; got {present.min():g} to {present.max():g}"
        )
    return low + high - values


def _items_per_scale(
    data: pd.DataFrame, keys: list[str], scale: str, item: str | None
) -> pd.Series:
    """How many items each scale has: distinct item names if known, else the largest group."""
    if item is not None:
        return data.groupby(scale, sort=False)[item].nunique()
    return data.groupby(keys, sort=False).size().groupby(level=scale, sort=False).max()


def scale_scores(
    data: pd.DataFrame,
    *,
    subject: str,
    scale: str,
    value: str,
    within: str | None = None,
    min_fraction: float = 0.5,
    item: str | None = None,
) -> pd.DataFrame:
    """Score every scale as the mean of its answered items, per subject (and condition).

    A score is missing (NaN) when fewer than ``min_fraction`` of the scale's items were answered.
    The scale's item count is the number of distinct ``item`` names of that scale when ``item`` is
    given, else the largest number of rows any subject has for it (unanswered items may be rows
    with NaN). Returns columns ``subject, [within], scale, score, n_items`` (answered items).
    """
    if not 0 < min_fraction <= 1:
        raise ValueError(f"min_fraction must be in (0, 1]; got {min_fraction}")
    needed = [subject, scale, value] + ([within] if within else []) + ([item] if item else [])
    missing = [column for column in needed if column not in data.columns]
    if missing:
        raise ValueError(f"column(s) {missing} not found; columns are {list(data.columns)}")
    if not pd.api.types.is_numeric_dtype(data[value]):
        raise ValueError(f"column '{value}' must be numeric")
    keys = [subject] + ([within] if within else []) + [scale]
    grouped = data.groupby(keys, sort=False, observed=True)[value]
    scores = grouped.agg(["mean", "count"]).rename(columns={"mean": "score", "count": "n_items"})
    k_items = _items_per_scale(data, keys, scale, item)
    scale_k = k_items.reindex(scores.index.get_level_values(scale)).to_numpy()
    too_few = scores["n_items"].to_numpy() < min_fraction * scale_k
    scores.loc[too_few, "score"] = np.nan
    scores["n_items"] = scores["n_items"].astype("int64")
    return scores.reset_index()[keys + ["score", "n_items"]]


def _check_range(frame: pd.DataFrame, low: float, high: float, what: str) -> None:
    present = frame.stack().dropna()
    if present.empty:
        return
    outside = (present < low) | (present > high)
    if outside.any():
        row, column = outside[outside].index[0]
        raise ValueError(
            f"{what} values must lie in [{low:g}, {high:g}]; row {row!r}, column {column!r} "
            f"holds {present[(row, column)]:g}"
        )


def _numeric_frame(frame: pd.DataFrame, n_columns: int, what: str) -> pd.DataFrame:
    if not isinstance(frame, pd.DataFrame):
        raise ValueError(f"{what} must be a DataFrame with {n_columns} columns")
    if frame.shape[1] != n_columns:
        raise ValueError(f"{what} needs exactly {n_columns} columns, got {frame.shape[1]}")
    non_numeric = [c for c in frame.columns if not pd.api.types.is_numeric_dtype(frame[c])]
    if non_numeric:
        raise ValueError(f"{what} column(s) {non_numeric} are not numeric")
    return frame.astype("float64")


def sus_score(items: pd.DataFrame) -> pd.Series:
    """System Usability Scale score (0-100) per row (Brooke, 1996).

    ``items`` holds the ten items in questionnaire order, answered 1-5. Odd items contribute
    ``x - 1``, even items ``5 - x``; the sum times 2.5 is the score. NaN if any item is missing.
    """
    answers = _numeric_frame(items, SUS_ITEMS, "SUS items")
    _check_range(answers, 1, 5, "SUS")
    values = answers.to_numpy()
    odd = values[:, 0::2] - 1  # items 1, 3, 5, 7, 9
    even = 5 - values[:, 1::2]  # items 2, 4, 6, 8, 10
    total = (odd.sum(axis=1) + even.sum(axis=1)) * 2.5  # NaN propagates: a missing item -> NaN
    return pd.Series(total, index=items.index, name="sus")


def tlx_raw(ratings: pd.DataFrame) -> pd.Series:
    """Raw TLX: the mean of the six 0-100 subscale ratings per row (NaN if any is missing)."""
    values = _numeric_frame(ratings, TLX_SUBSCALES, "TLX ratings")
    _check_range(values, 0, 100, "TLX rating")
    return pd.Series(values.to_numpy().mean(axis=1), index=ratings.index, name="tlx_raw")


def tlx_weighted(ratings: pd.DataFrame, weights: pd.DataFrame) -> pd.Series:
    """Weighted TLX (Hart & Staveland, 1988): sum(rating x weight) / 15 per row.

    ``weights`` are the tallies of the 15 pairwise comparisons: whole numbers 0-5 per subscale,
    summing to 15 in each row. Columns are matched by name, rows by index.
    """
    values = _numeric_frame(ratings, TLX_SUBSCALES, "TLX ratings")
    tallies = _numeric_frame(weights, TLX_SUBSCALES, "TLX weights")
    _check_range(values, 0, 100, "TLX rating")
    if set(values.columns) != set(tallies.columns):
        raise ValueError(
            f"TLX weights columns {list(tallies.columns)} differ from ratings columns "
            f"{list(values.columns)}"
        )
    if not values.index.equals(tallies.index):
        raise ValueError("TLX ratings and weights must have the same index (one row per response)")
    tallies = tallies[list(values.columns)]
    if tallies.isna().any().any():
        raise ValueError("TLX weights must not be missing")
    _check_range(tallies, 0, 5, "TLX weight")
    if not np.allclose(tallies.to_numpy() % 1, 0):
        raise ValueError("TLX weights must be whole numbers (tallies of pairwise comparisons)")
    sums = tallies.sum(axis=1)
    wrong = sums != TLX_COMPARISONS
    if wrong.any():
        row = sums.index[wrong][0]
        raise ValueError(
            f"TLX weights must sum to {TLX_COMPARISONS} (the pairwise comparisons); row {row!r} sums "
            f"to {sums[row]:g}"
        )
    weighted = (values.to_numpy() * tallies.to_numpy()).sum(axis=1) / TLX_COMPARISONS
    weighted[values.isna().any(axis=1).to_numpy()] = np.nan
    return pd.Series(weighted, index=ratings.index, name="tlx_weighted")


def score_by_rule(
    data: pd.DataFrame, *, rule: str, subject: str, within: str, item: str, value: str
) -> pd.DataFrame:
    """One scale's scores by a questionnaire's own formula, per subject and condition.

    ``rule`` is ``"sus"`` (:func:`sus_score`, raw answers, items in questionnaire order) or
    ``"tlx_raw"`` (:func:`tlx_raw`); the scale's items are taken in their order of first appearance
    in ``data``. The score is NaN when any item is unanswered, as the published forms have no rule
    for a missing item. Returns columns ``subject, within, score, n_items`` (answered items).
    """
    formulas = {"sus": sus_score, "tlx_raw": tlx_raw}
    if rule not in formulas:
        raise ValueError(f"rule must be one of {list(formulas)}; got {rule!r}")
    items = list(pd.unique(data[item]))
    wide = data.pivot(index=[subject, within], columns=item, values=value).reindex(columns=items)
    scores = formulas[rule](wide)
    return pd.DataFrame({
        subject: wide.index.get_level_values(subject),
        within: wide.index.get_level_values(within),
        "score": scores.to_numpy(),
        "n_items": wide.notna().sum(axis=1).to_numpy().astype("int64"),
    })
