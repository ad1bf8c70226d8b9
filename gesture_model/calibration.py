"""Calibration: the softmax temperature, the "no gesture" rejection threshold and the motion gate of
live dynamic prediction, each fitted on data the final model's test subjects never belong to."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy.optimize import minimize_scalar
from torch import nn

from gesture_model.datasets import Clip
from gesture_model.features import FeatureSpec
from gesture_model.predict import motion_energy


def fit_temperature(logits: np.ndarray, labels: np.ndarray) -> float:
    """Temperature minimising the negative log-likelihood of ``softmax(logits / T)`` (Guo et al. 2017)."""
    logits_t = torch.as_tensor(logits, dtype=torch.float64)
    labels_t = torch.as_tensor(labels, dtype=torch.long)

    def nll(log_t: float) -> float:
        return float(nn.functional.cross_entropy(logits_t / np.exp(log_t), labels_t))

    result = minimize_scalar(nll, bounds=(np.log(0.05), np.log(20.0)), method="bounded")
    return float(np.exp(result.x))


def rejection_threshold(probabilities: np.ndarray, labels: np.ndarray, coverage: float) -> float:
    """The confidence below which a prediction is reported as "no gesture".

    Chosen so that ``coverage`` of the correct validation predictions are kept: the (1 - coverage)
    quantile of the top probability over correct predictions.
    """
    correct = probabilities.argmax(axis=1) == labels
    if not correct.any():
        return 0.0
    return float(np.quantile(probabilities.max(axis=1)[correct], 1.0 - coverage))


# Dynamic gestures are movements: a live window whose wrists move less than this share of the slowest
# training clips' motion is reported as "no gesture" before the model is asked.
MOTION_SHARE = 0.25


def motion_threshold_of(clips: Sequence[Clip], spec: FeatureSpec) -> float:
    """Motion gate for live dynamic prediction, from the training clips only."""
    energies = [motion_energy(c.pose, c.timestamps, spec) for c in clips]
    return float(MOTION_SHARE * np.quantile(energies, 0.05)) if energies else 0.0
