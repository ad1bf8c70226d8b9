"""Metrics, LOSO and explicit splits, confusion CSV/PNG."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import pytest

from gesture_model.datasets import GestureDataset
from gesture_model.evaluate import (
    classification_metrics,
    evaluate_model,
    loso,
    metrics_from_predictions,
    plot_confusion,
    write_confusion_csv,
)
from gesture_model.presets import get_preset
from gesture_model.train import train_model


def test_metrics_by_hand() -> None:
    labels = ["a", "b", "c"]
    metrics = classification_metrics(["a", "a", "b", "b", "c"], ["a", "b", "b", "b", "a"], labels)
    assert metrics["accuracy"] == pytest.approx(3 / 5)
    assert metrics["per_class"]["a"] == {"precision": 0.5, "recall": 0.5, "f1": 0.5, "support": 2}
    assert metrics["per_class"]["b"]["precision"] == pytest.approx(2 / 3)
    assert metrics["per_class"]["b"]["f1"] == pytest.approx(0.8)
    assert metrics["per_class"]["c"] == {"precision": 0.0, "recall": 0.0, "f1": 0.0, "support": 1}
    assert metrics["macro_f1"] == pytest.approx((0.5 + 0.8 + 0.0) / 3)
    assert metrics["confusion"] == {"labels": labels, "matrix": [[1, 1, 0], [0, 2, 0], [1, 0, 0]]}
    assert metrics["n"] == 5
    with pytest.raises(ValueError, match="not in"):
        classification_metrics(["z"], ["a"], labels)


def test_confusion_files(tmp_path: Path) -> None:
    metrics = classification_metrics(["a", "b", "b"], ["a", "a", "b"], ["a", "b"])
    rows = list(csv.reader(write_confusion_csv(metrics, tmp_path / "c.csv").open()))
    assert rows == [["true\\predicted", "a", "b"], ["a", "1", "0"], ["b", "1", "1"]]
    plot_confusion(metrics, tmp_path / "c.png", title="test")
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _tiny_static() -> object:
    preset = get_preset("static", "best")
    return replace(preset, features=replace(preset.features, hands=False),
                   train=replace(preset.train, max_epochs=10, eval_every=5, inner_folds=2, ensemble=1))


def test_loso_holds_each_subject_out_and_pools(static_dataset: GestureDataset) -> None:
    result = loso(static_dataset, "static", _tiny_static(), workers=1)
    assert [fold["subject"] for fold in result["folds"]] == ["S1", "S2", "S3", "S4"]
    assert result["n"] == len(static_dataset) == sum(fold["n"] for fold in result["folds"])
    assert {p["subject"] for p in result["predictions"]} == {"S1", "S2", "S3", "S4"}
    assert set(result) >= {"accuracy", "macro_f1", "per_class", "confusion", "n", "folds", "by_distance"}
    assert result["accuracy"] > 0.8
    assert set(result["by_distance"]) == {"1m", "4m", "6m"}


def test_explicit_split_reports_overlap(static_dataset: GestureDataset) -> None:
    trained = train_model(static_dataset, "static", _tiny_static(), subjects=["S1", "S2", "S3"])
    held_out = evaluate_model(trained, static_dataset, ["S4"])
    assert held_out["subjects"] == ["S4"] and held_out["overlap_with_training_subjects"] == []
    assert evaluate_model(trained, static_dataset, ["S1"])["overlap_with_training_subjects"] == ["S1"]


def test_loso_learning_curve_trains_each_fold_on_k_other_subjects(
        five_subject_static_dataset: GestureDataset) -> None:
    dataset = five_subject_static_dataset
    result = loso(dataset, "static", _tiny_static(), workers=1, train_subjects_per_fold=3, seed=1)
    assert result["train_subjects_per_fold"] == 3
    draws = []
    for fold in result["folds"]:
        assert len(fold["train_subjects"]) == 3
        assert fold["subject"] not in fold["train_subjects"]
        draws.append(tuple(fold["train_subjects"]))
    # Reproducible from the seed, and drawn afresh per fold (not one fixed trio for everybody).
    again = loso(dataset, "static", _tiny_static(), workers=1, train_subjects_per_fold=3, seed=1,
                 subjects=["S1"])
    assert tuple(again["folds"][0]["train_subjects"]) == draws[0]
    assert len(set(draws)) > 1
    with pytest.raises(ValueError, match="train_subjects_per_fold"):
        loso(dataset, "static", _tiny_static(), workers=1, train_subjects_per_fold=2)
    with pytest.raises(ValueError, match="train_subjects_per_fold"):
        loso(dataset, "static", _tiny_static(), workers=1, train_subjects_per_fold=5)


def test_a_no_gesture_answer_is_wrong_for_every_class_and_shown_in_the_matrix() -> None:
    rows = [{"true": t, "predicted": p, "distance_m": 4, "accepted": True}
            for t, p in (("a", "a"), ("a", "no_gesture"), ("b", "b"), ("b", "b"))]
    metrics = metrics_from_predictions(rows, ["a", "b", "no_gesture"])
    assert list(metrics["per_class"]) == ["a", "b"]  # a model's own no_gesture label is not scored
    assert metrics["accuracy"] == pytest.approx(3 / 4)
    assert metrics["per_class"]["a"]["recall"] == pytest.approx(0.5)
    assert metrics["macro_f1"] == pytest.approx((2 / 3 + 1.0) / 2)
    assert metrics["confusion"] == {"labels": ["a", "b", "no_gesture"], "matrix": [[1, 0, 1], [0, 2, 0], [0, 0, 0]]}
