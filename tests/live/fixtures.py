"""Shared by tests/live and tests/e2e/test_live*.py: a tiny static checkpoint trained from the real
dataset (a few seconds), and the dataset's location (skipping when absent)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from support import datasets_root

TRAIN_SUBJECTS = ["S1", "S2", "S3"]


def iri_root_or_skip() -> Path:
    root = datasets_root() / "BodyGestureDataset"
    if not (root / "S1" / "videos").is_dir():
        pytest.skip(f"BodyGestureDataset not found at {root} (set STUDY_APP_DATASETS to the datasets folder)")
    return root


def train_static_checkpoint(iri_root: Path, folder: Path) -> Path:
    """The paper's static MLP, briefly trained on the stored landmarks of three subjects."""
    pytest.importorskip("mediapipe", reason="the live pipeline needs the pose extra (MediaPipe)")
    pytest.importorskip("gesture_model.train", reason="the gesture_model package is not installed")
    from gesture_model.checkpoint import save_checkpoint
    from gesture_model.datasets import import_iri
    from gesture_model.presets import get_preset
    from gesture_model.train import train_model

    dataset = import_iri(iri_root, folder / "iri", hands="no", progress=False, subjects=TRAIN_SUBJECTS)
    preset = get_preset("static", "paper")
    preset = dataclasses.replace(preset, train=dataclasses.replace(preset.train, max_epochs=80, inner_folds=2))
    checkpoint = train_model(dataset, "static", preset).to_checkpoint()
    # gesture_model stores torch.__version__ (a TorchVersion), which torch.load(weights_only=True)
    # refuses; stored as a plain string until gesture_model does so itself.
    checkpoint["torch_version"] = str(checkpoint["torch_version"])
    return save_checkpoint(checkpoint, folder / "static.pt")
