"""`study-app analyze`: the CLI contract, through the project's CLI (study_app.cli.analysis)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from study_app.analysis.simulate import simulate_study


@pytest.fixture(scope="module")
def data_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A long CSV as another tool would write it: its own column names, no period or exclusion."""
    tidy = simulate_study(12, seed=9)
    frame = tidy.rename(columns={"participant": "pid", "condition": "mode", "scale": "construct",
                                 "item": "question", "value": "answer", "order": "sequence"})
    path = tmp_path_factory.mktemp("cli") / "data.csv"
    frame.drop(columns=["period", "excluded"]).to_csv(path, index=False)
    return path


ARGS = ["--subject", "pid", "--within", "mode", "--scale", "construct", "--item", "question", "--value", "answer"]


def run_project_cli(argv: list[str]) -> int:
    from study_app.cli import main

    return main(argv)


def test_analyze_writes_the_contract_to_stdout(data_csv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_project_cli(["analyze", str(data_csv), *ARGS, "--between", "sequence", "--json", "-"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n_subjects"] == 12
    comfort = result["scales"]["comfort"]
    assert set(comfort["mixed_anova"]) == {"sequence", "mode", "sequence:mode"}
    assert comfort["pairwise"][0]["a"] == "gestures"
    assert result["family"]["padjust"] == "bonf"


def test_analyze_to_a_file_with_holm_and_an_html_report(data_csv: Path, tmp_path: Path) -> None:
    out, html = tmp_path / "out.json", tmp_path / "report.html"
    code = run_project_cli(["analyze", str(data_csv), *ARGS, "--padjust", "holm", "--json", str(out),
                           "--html", str(html)])
    assert code == 0
    result = json.loads(out.read_text())
    assert result["family"]["padjust"] == "holm"
    assert "mixed_anova" not in result["scales"]["comfort"]
    assert html.read_text().startswith("<!DOCTYPE html>")


def _error_of(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert run_project_cli(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    return lines[0]


def test_a_missing_column_exits_2_naming_it(data_csv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = [a if a != "answer" else "score" for a in ARGS]
    message = _error_of(["analyze", str(data_csv), *args, "--json", "-"], capsys)
    assert "['score'] not found" in message


def test_a_non_numeric_value_exits_2_naming_the_line(data_csv: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    frame = pd.read_csv(data_csv)
    frame["answer"] = frame["answer"].astype(object)
    frame.loc[4, "answer"] = "n/a?"
    bad = tmp_path / "bad.csv"
    frame.to_csv(bad, index=False)
    message = _error_of(["analyze", str(bad), *ARGS, "--json", "-"], capsys)
    assert "column 'answer' is not numeric at line 6: 'n/a?'" in message


def test_a_subject_missing_a_condition_exits_2_naming_it(data_csv: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    frame = pd.read_csv(data_csv)
    bad = tmp_path / "partial.csv"
    frame[~((frame["pid"] == "P07") & (frame["mode"] == "remote"))].to_csv(bad, index=False)
    message = _error_of(["analyze", str(bad), *ARGS, "--json", "-"], capsys)
    assert "subject 'P07' is missing condition(s) ['remote']" in message and "'mode'" in message


def test_a_missing_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    message = _error_of(["analyze", str(tmp_path / "none.csv"), *ARGS, "--json", "-"], capsys)
    assert "not found" in message
