"""Figures: axes in, axes out; what is drawn reflects the data."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from study_app.analysis.plots import (
    MAX_POINTS_PER_BOX,
    figure_png,
    figure_svg,
    order_interaction_figure,
    plot_item_diverging,
    plot_order_interaction,
    plot_scale_ratings,
)
from study_app.analysis.simulate import simulate_study
from study_app.analysis.study import StudyAnalysis, analyze_study


@pytest.fixture(scope="module")
def analysis() -> StudyAnalysis:
    return analyze_study(simulate_study(15, seed=3))


def test_scale_ratings_draws_a_box_and_points_per_scale_and_condition(analysis: StudyAnalysis) -> None:
    ax = Figure().add_subplot()
    returned = plot_scale_ratings(analysis.scores, ax=ax)
    assert returned is ax
    assert len(ax.collections) == 8  # one scatter per scale x condition
    assert all(len(c.get_offsets()) == 15 for c in ax.collections)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["Sociability", "Naturalness", "Security", "Comfort"]
    assert ax.get_ylim() == pytest.approx((0.7, 7.3))


def test_scale_ratings_subsample_points_for_large_studies() -> None:
    big = analyze_study(simulate_study(600, seed=1))
    ax = plot_scale_ratings(big.scores)
    assert isinstance(ax.figure, Figure)
    assert max(len(c.get_offsets()) for c in ax.collections) == MAX_POINTS_PER_BOX


def test_diverging_bars_cover_each_rows_responses(analysis: StudyAnalysis) -> None:
    ax = plot_item_diverging(analysis.tidy, items=["soc_positive", "sec_safe"])
    bars = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_height() > 0]
    widths_by_row: dict[float, float] = {}
    for bar in bars:
        widths_by_row[round(bar.get_y(), 6)] = widths_by_row.get(round(bar.get_y(), 6), 0) + bar.get_width()
    assert len(widths_by_row) == 4  # 2 items x 2 conditions
    assert all(total == pytest.approx(1.0) for total in widths_by_row.values())


def test_order_interaction_has_a_line_per_order(analysis: StudyAnalysis) -> None:
    ax = plot_order_interaction(analysis.scores, scale_name="comfort")
    assert len(ax.lines) >= 2
    means = analysis.scores.query("scale == 'comfort'").groupby(["order", "condition"])["score"].mean()
    plotted = {tuple(np.round(np.asarray(line.get_ydata(), dtype=float), 9)) for line in ax.lines
               if len(line.get_ydata()) == 2}
    expected = tuple(np.round(means.loc["gestures-remote"].reindex(["gestures", "remote"]).to_numpy(), 9))
    assert expected in plotted
    figure = order_interaction_figure(analysis.scores, scales=analysis.scales, conditions=analysis.conditions)
    assert len(figure.axes) == 4


def test_svg_is_inline_and_reproducible_and_png_is_png(analysis: StudyAnalysis) -> None:
    figure = plot_scale_ratings(analysis.scores).figure
    svg = figure_svg(figure)
    assert svg.startswith("<svg") and svg.endswith("</svg>")
    assert figure_svg(figure) == svg
    assert figure_png(figure).startswith(b"\x89PNG")
