"""The gesture-model command, end to end on the real data (three subjects) where it is present."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gesture_model.cli import main
from gesture_model.datasets import GestureDataset

METRIC_KEYS = {"accuracy", "macro_f1", "per_class", "confusion", "n"}


@pytest.fixture(scope="module")
def small_iri(iri_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "iri"
    assert main(["import-iri", str(iri_root), str(out), "--subjects", "S6,S7,S8", "--hands", "no", "--quiet"]) == 0
    return out


@pytest.mark.dataset
def test_import_train_evaluate_predict(small_iri: Path, iri_root: Path, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str], needs_mediapipe: None) -> None:
    assert GestureDataset.load(small_iri).subjects() == ["S6", "S7", "S8"]
    checkpoint = tmp_path / "models" / "static.pt"
    assert main(["train", "--data", str(small_iri), "--task", "static", "--preset", "paper", "--out", str(checkpoint),
                 "--subjects", "S6,S7", "--seed", "1"]) == 0
    assert checkpoint.is_file()
    report = tmp_path / "eval.json"
    assert main(["evaluate", "--checkpoint", str(checkpoint), "--data", str(small_iri), "--subjects", "S8",
                 "--json", str(report), "--confusion-png", str(tmp_path / "cm.png")]) == 0
    metrics = json.loads(report.read_text())
    assert set(metrics) >= METRIC_KEYS and metrics["n"] == 24
    assert set(metrics["per_class"]["stop"]) == {"precision", "recall", "f1", "support"}
    assert metrics["confusion"]["labels"][0] == "attention" and len(metrics["confusion"]["matrix"]) == 8
    assert (tmp_path / "cm.png").is_file()
    capsys.readouterr()
    assert main(["predict", str(checkpoint), str(iri_root / "S8" / "videos" / "right_1_1m_upper.avi")]) == 0
    printed = capsys.readouterr().out
    assert "confidence" in printed and printed.split()[0] in (*metrics["confusion"]["labels"], "no_gesture")


@pytest.mark.dataset
def test_loso_writes_pooled_metrics_and_folds(small_iri: Path, tmp_path: Path) -> None:
    report = tmp_path / "loso.json"
    assert main(["loso", "--data", str(small_iri), "--task", "static", "--preset", "paper", "--json", str(report),
                 "--workers", "2", "--confusion-csv", str(tmp_path / "cm.csv")]) == 0
    metrics = json.loads(report.read_text())
    assert METRIC_KEYS | {"folds"} <= set(metrics)
    assert [fold["subject"] for fold in metrics["folds"]] == ["S6", "S7", "S8"]
    assert metrics["n"] == 72 and (tmp_path / "cm.csv").read_text().startswith("true\\predicted,attention")


@pytest.mark.dataset
def test_errors_exit_2_with_a_message(small_iri: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "fake.pt").write_bytes(b"\x00not a checkpoint")
    assert main(["evaluate", "--checkpoint", str(tmp_path / "fake.pt"), "--data", str(small_iri),
                 "--json", str(tmp_path / "x.json")]) == 2
    assert "not a gesture-model checkpoint" in capsys.readouterr().err
    assert main(["train", "--data", str(small_iri), "--task", "static", "--preset", "best",
                 "--out", str(tmp_path / "b.pt")]) == 2
    assert "import-iri" in capsys.readouterr().err  # the best preset needs hands: how to get them
    assert main(["train", "--data", str(small_iri), "--task", "static", "--preset", "paper",
                 "--out", str(tmp_path / "c.pt"), "--subjects", "S42"]) == 2
    assert "S42" in capsys.readouterr().err
    assert main(["imitate-distance", str(tmp_path), str(tmp_path / "far"), "--quiet"]) == 2
    assert "no subject folders" in capsys.readouterr().err
