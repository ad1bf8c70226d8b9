"""Calibration measured on held-out data: ECE, reliability bins, the coverage/accuracy curve, and the
temperature fitted on validation predictions bringing ECE down on other data."""

from __future__ import annotations

import numpy as np
import pytest

from gesture_model.calibration import (
    at_coverage,
    coverage_curve,
    expected_calibration_error,
    fit_temperature,
    reliability_bins,
)
from gesture_model.predict import softmax


def test_ece_and_bins_match_a_hand_computation() -> None:
    confidences = np.array([0.95, 0.95, 0.95, 0.95, 0.55, 0.55])
    correct = np.array([1, 1, 1, 0, 1, 0], dtype=bool)
    bins = reliability_bins(confidences, correct)
    assert [(b["low"], b["count"], b["accuracy"]) for b in bins] == [(0.5, 2, 0.5), (pytest.approx(0.9), 4, 0.75)]
    # (4/6) * |0.75 - 0.95| + (2/6) * |0.5 - 0.55|
    assert expected_calibration_error(confidences, correct) == pytest.approx(4 / 6 * 0.2 + 2 / 6 * 0.05)
    # A bin edge belongs to the bin below it: 0.6 is in (0.5, 0.6].
    assert reliability_bins(np.array([0.6]), np.array([True]))[0]["high"] == pytest.approx(0.6)
    with pytest.raises(ValueError, match="as many confidences"):
        expected_calibration_error(np.array([0.5, 0.6]), np.array([True]))


def test_coverage_curve_keeps_ties_together() -> None:
    confidences = np.array([0.6, 0.8, 0.9, 0.8])
    correct = np.array([False, True, True, False])
    curve = coverage_curve(confidences, correct)
    assert [(p["threshold"], p["coverage"], p["accuracy"]) for p in curve] == [
        (0.9, 0.25, 1.0), (0.8, 0.75, pytest.approx(2 / 3)), (0.6, 1.0, 0.5)]
    assert at_coverage(confidences, correct, 0.5)["coverage"] == 0.75  # the smallest coverage >= 50%
    assert at_coverage(confidences, correct, 1.0)["accuracy"] == 0.5
    with pytest.raises(ValueError, match="coverage must be in"):
        at_coverage(confidences, correct, 0.0)


def test_a_temperature_fitted_on_validation_data_calibrates_other_data() -> None:
    rng = np.random.default_rng(0)

    def overconfident(n: int) -> tuple[np.ndarray, np.ndarray]:
        # The true class probabilities are softmax(z); the model reports 3 z: far too sure of itself.
        z = rng.normal(0, 1.5, (n, 5))
        p = softmax(z)
        labels = np.array([rng.choice(5, p=row) for row in p])
        return 3.0 * z, labels

    validation, validation_labels = overconfident(3000)
    test, test_labels = overconfident(3000)
    temperature = fit_temperature(validation, validation_labels)
    assert temperature == pytest.approx(3.0, rel=0.1)
    correct = softmax(test).argmax(1) == test_labels
    before = expected_calibration_error(softmax(test).max(1), correct)
    after = expected_calibration_error(softmax(test, temperature).max(1), correct)
    assert before > 0.15 and after < 0.03
