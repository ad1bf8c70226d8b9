"""Exports: CSV round trips, SPSS labels read back, LaTeX tables and the codebook."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd
import pyreadstat
import pytest

from study_app.analysis.exports import (
    codebook,
    latex_escape,
    latex_tables,
    long_csv,
    scale_scores_csv,
    spss_sav,
    wide_table,
    write_exports,
)
from study_app.analysis.simulate import PAPER_ITEM_TEXT, simulate_study
from study_app.analysis.study import StudyAnalysis, analyze_study


@pytest.fixture(scope="module")
def analysis() -> StudyAnalysis:
    tidy = simulate_study(10, missing_rate=0.05, seed=6)
    tidy["value"] = tidy["value"].astype(float)
    return analyze_study(tidy)


def test_long_csv_round_trips_at_full_precision(analysis: StudyAnalysis, tmp_path: Path) -> None:
    data = long_csv(analysis.tidy, tmp_path / "long.csv")
    assert (tmp_path / "long.csv").read_bytes() == data
    back = pd.read_csv(io.BytesIO(data))
    assert list(back.columns) == list(analysis.tidy.columns)
    np.testing.assert_array_equal(back["value"].to_numpy(), analysis.tidy["value"].to_numpy())
    scores = pd.read_csv(io.BytesIO(scale_scores_csv(analysis.scores)))
    np.testing.assert_array_equal(scores["score"].to_numpy(), analysis.scores["score"].to_numpy())  # bit-exact


def test_wide_table_has_one_row_per_participant(analysis: StudyAnalysis) -> None:
    wide = wide_table(analysis.tidy, analysis.scores)
    assert len(wide) == 10
    assert {"soc_positive_gestures", "soc_positive_remote", "comfort_remote"} <= set(wide.columns)
    row = analysis.tidy.query("participant == 'P03' and item == 'sec_safe' and condition == 'remote'")
    np.testing.assert_equal(wide.set_index("participant").loc["P03", "sec_safe_remote"], row["value"].iloc[0])
    wide_scores = pd.read_csv(io.BytesIO(scale_scores_csv(analysis.scores, layout="wide")))
    assert list(wide_scores.columns)[:3] == ["participant", "sociability_gestures", "sociability_remote"]


def test_spss_file_has_variable_and_value_labels(analysis: StudyAnalysis, tmp_path: Path) -> None:
    path = tmp_path / "study.sav"
    spss_sav(analysis.tidy, path, scores=analysis.scores, item_text=PAPER_ITEM_TEXT)
    frame, meta = pyreadstat.read_sav(str(path))
    labels = meta.column_names_to_labels
    assert labels["sec_safe_gestures"] == "How safe did you feel around the robot? [gestures]"
    assert labels["comfort_remote"].startswith("comfort scale score")
    assert meta.variable_value_labels["soc_social_remote"] == {1.0: "1 (low)", 7.0: "7 (high)"}
    assert set(meta.variable_value_labels["order"].values()) == {"gestures-remote", "remote-gestures"}
    assert meta.variable_measure["order"] == "nominal" and meta.variable_measure["sec_safe_remote"] == "scale"
    wide = wide_table(analysis.tidy, analysis.scores)
    np.testing.assert_allclose(frame["comfort_remote"], wide["comfort_remote"], equal_nan=True)


def test_custom_value_labels() -> None:
    tidy = simulate_study(4, seed=1)
    data = spss_sav(tidy, value_labels={1: "not at all", 4: "neutral", 7: "extremely"})
    assert data[:4] == b"$FL2"  # the .sav magic number


def test_latex_tables_escape_and_use_booktabs(analysis: StudyAnalysis) -> None:
    text = latex_tables(analysis).decode()
    # The report's tables: reliability, descriptives, rm, mixed, pairwise, family, item statistics.
    assert text.count(r"\begin{tabular}") == 7
    assert r"\toprule" in text and r"\bottomrule" in text
    assert "gestures $-$ remote" in text
    assert latex_escape("50% of a_b & {c}") == r"50\% of a\_b \& \{c\}"


def test_codebook_lists_every_item(analysis: StudyAnalysis) -> None:
    text = codebook(analysis, item_text=PAPER_ITEM_TEXT).decode()
    for items in analysis.items.values():
        for item in items:
            assert f"| {item} |" in text
    assert "How natural was the robot's behavior?" in text
    assert "1 (low) to 7 (high)" in text


def test_write_exports_names_the_files_the_console_offers(analysis: StudyAnalysis, tmp_path: Path) -> None:
    written = write_exports(analysis, tmp_path / "out", formats=["csv", "sav", "tex", "codebook", "json", "html"])
    assert set(written) == {"long.csv", "wide.csv", "scale_scores.csv", "study.sav", "tables.tex", "codebook.md",
                            "results.json", "report.html"}
    assert all(path.stat().st_size > 0 for path in written.values())
    with pytest.raises(ValueError, match="unknown export format"):
        write_exports(analysis, tmp_path, formats=["docx"])
