"""Training: presets, nested epoch selection that never sees the held-out subject, calibration."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch

from gesture_model.calibration import fit_temperature, rejection_threshold
from gesture_model.datasets import DYNAMIC_GESTURES, GestureDataset
from gesture_model.predict import NO_GESTURE, GesturePredictor
from gesture_model.presets import PRESETS, Preset, get_preset
from gesture_model.samples import build_static
from gesture_model.train import none_clips, subject_folds, train_model


def tiny(task: str, preset: str = "best", **train: object) -> Preset:
    """A preset shrunk to run in about a second: same features and model family, few epochs."""
    chosen = get_preset(task, preset)
    settings = {"max_epochs": 6, "eval_every": 2, "inner_folds": 2, "ensemble": 2} | train
    return replace(chosen, features=replace(chosen.features, hands=False), train=replace(chosen.train, **settings))


def test_the_paper_preset_is_the_papers_model() -> None:
    paper = PRESETS[("static", "paper")]
    assert paper.labels == ("attention", "right", "left", "stop", "yes", "shrug", "random", "static")
    assert paper.features.kind == "raw" and len(paper.features.landmarks) == 33 and paper.features.frames == 1
    assert paper.model == {"hidden": (256, 128, 64)}
    assert (paper.train.optimizer, paper.train.lr, paper.train.betas, paper.train.eps) == ("adam", 0.01, (0.9, 0.999), 1e-8)
    assert paper.train.weight_decay == 0 and not paper.train.mirror and paper.train.inner_folds >= 2
    with pytest.raises(ValueError, match="preset must be one of"):
        get_preset("static", "fancy")


def test_mirroring_swaps_left_and_right_labels(static_dataset: GestureDataset) -> None:
    preset = tiny("static")
    clips = static_dataset.select(subjects=["S1"]).clips()
    data = build_static(clips, preset, training=True)
    labels = preset.labels
    frames = preset.features.frames
    first_left = next(i for i, c in enumerate(clips) if c.gesture == "left")
    # Each clip contributes its frames, then their mirrored copies.
    start = sum(2 * min(frames, len(c.pose)) for c in clips[:first_left])
    block = data.y[start : start + 2 * min(frames, len(clips[first_left].pose))].tolist()
    half = len(block) // 2
    assert set(block[:half]) == {labels.index("left")} and set(block[half:]) == {labels.index("right")}


def test_subject_folds_partition_the_training_subjects() -> None:
    folds = subject_folds(["S1", "S2", "S3", "S4", "S5"], 2, seed=0)
    assert sorted(s for fold in folds for s in fold) == ["S1", "S2", "S3", "S4", "S5"]
    assert len(folds) == 2
    with pytest.raises(ValueError, match="at least 2 training subjects"):
        subject_folds(["S1"], 2, seed=0)


def test_training_learns_separable_gestures(static_dataset: GestureDataset) -> None:
    trained = train_model(static_dataset, "static", tiny("static", max_epochs=20, eval_every=5), subjects=["S1", "S2", "S3"])
    assert trained.training_subjects == ["S1", "S2", "S3"]
    assert 5 <= trained.metrics["epochs"] <= 20 and len(trained.metrics["inner_folds"]) == 2
    assert trained.metrics["validation_accuracy"] > 0.9
    assert 0.05 <= trained.temperature <= 20 and 0 <= trained.threshold <= 1


def test_held_out_subjects_cannot_influence_training(static_dataset: GestureDataset) -> None:
    """Training on S1-S3 must give the same weights whether or not the dataset also holds S4."""
    preset = tiny("static")
    with_s4 = train_model(static_dataset, "static", preset, subjects=["S1", "S2", "S3"], seed=3)
    without = static_dataset.select(subjects=["S1", "S2", "S3"])
    alone = train_model(without, "static", preset, subjects=["S1", "S2", "S3"], seed=3)
    # S4 rows changed completely: still no effect.
    scrambled = GestureDataset(
        manifest=static_dataset.manifest.copy(),
        pose={k: (v[::-1] * 0.5 if k.startswith("S4") else v) for k, v in static_dataset.pose.items()},
    )
    other = train_model(scrambled, "static", preset, subjects=["S1", "S2", "S3"], seed=3)
    for a, b, c in zip(with_s4.model.state_dict().values(), alone.model.state_dict().values(),
                       other.model.state_dict().values(), strict=True):
        assert torch.equal(a, b) and torch.equal(a, c)
    assert with_s4.temperature == alone.temperature and with_s4.threshold == alone.threshold


def test_dynamic_training_runs_on_sequences(dynamic_dataset: GestureDataset) -> None:
    preset = tiny("dynamic", max_epochs=30, eval_every=10)
    with pytest.warns(UserWarning, match="no static clips"):  # best learns no_gesture from static clips
        trained = train_model(dynamic_dataset, "dynamic", preset, subjects=["S1", "S2", "S3"])
    assert trained.metrics["validation_accuracy"] > 0.6
    assert trained.default_fps in (10.0, 20.0) and trained.motion_threshold > 0


def test_temperature_recovers_a_known_scaling() -> None:
    rng = np.random.default_rng(0)
    true_logits = rng.normal(0, 2, (4000, 5))
    probabilities = np.exp(true_logits) / np.exp(true_logits).sum(1, keepdims=True)
    labels = np.array([rng.choice(5, p=p) for p in probabilities])
    # A model three times too confident: the fitted temperature undoes it.
    assert fit_temperature(true_logits * 3.0, labels) == pytest.approx(3.0, rel=0.1)


def test_rejection_threshold_keeps_the_requested_share_of_correct_predictions() -> None:
    probabilities = np.array([[0.9, 0.1], [0.8, 0.2], [0.7, 0.3], [0.6, 0.4], [0.2, 0.8]])
    labels = np.array([0, 0, 0, 0, 0])
    threshold = rejection_threshold(probabilities, labels, coverage=0.75)
    kept = (probabilities.max(1) >= threshold) & (probabilities.argmax(1) == labels)
    assert kept.sum() == 3


def test_errors_are_actionable(static_dataset: GestureDataset) -> None:
    with pytest.raises(ValueError, match="uses hand landmarks but the dataset has none"):
        train_model(static_dataset, "static", "best")
    with pytest.raises(ValueError, match="no dynamic clips"):
        train_model(static_dataset, "dynamic", tiny("dynamic"))
    odd = static_dataset.manifest.copy()
    odd.loc[0, "gesture"] = "juggle"
    with pytest.raises(ValueError, match="juggle"):
        train_model(GestureDataset(manifest=pd.DataFrame(odd), pose=static_dataset.pose), "static", tiny("static"))


def test_geometry_augmentation_turns_scales_and_keeps_velocities_consistent(dynamic_dataset: GestureDataset) -> None:
    from gesture_model.augmentation import Augmenter
    from gesture_model.features import sequence_pose_slices
    from gesture_model.samples import build_sequences, pad_arrays

    preset = tiny("dynamic", rotate_deg=30.0, scale_jitter=0.2, amplitude_jitter=0.3, time_warp=0.0, hand_dropout=0.0)
    data = build_sequences(dynamic_dataset.select(subjects=["S1", "S2"]).clips(), preset, training=False)
    # Crops of different lengths in one padded batch.
    batch, mask = pad_arrays([data.variants[0][0], data.variants[-1][0][:20]])
    augmenter = Augmenter(preset.train, preset.features, np.random.default_rng(0))
    augmented = augmenter.augment(batch, mask)
    position, velocity = sequence_pose_slices(preset.features)
    assert velocity is not None and augmented.shape == batch.shape
    for row, length in enumerate(mask.sum(axis=1)):
        before, after = batch[row, :length], augmented[row, :length]
        assert not np.allclose(after[:, position], before[:, position])
        xyz = after[:, position].reshape(length, -1, 3)
        # Velocities are still the derivative of the augmented positions (all transforms are linear).
        derivative = np.diff(xyz, axis=0) * preset.features.rate_hz
        assert np.allclose(after[1:, velocity].reshape(length - 1, -1, 3), derivative, atol=1e-3)
        # Hands (not body-frame positions) are left alone.
        rest = np.ones(batch.shape[2], bool)
        rest[position] = rest[velocity] = False
        assert np.array_equal(after[:, rest], before[:, rest])
    # Without augmentation settings nothing changes.
    plain = tiny("dynamic", rotate_deg=0.0, scale_jitter=0.0, amplitude_jitter=0.0, time_warp=0.0, hand_dropout=0.0)
    assert Augmenter(plain.train, plain.features, np.random.default_rng(0)).augment(batch, mask) is batch


def test_time_warp_keeps_each_crops_length_ends_and_order() -> None:
    from gesture_model.augmentation import Augmenter
    from gesture_model.samples import pad_arrays

    preset = tiny("dynamic", time_warp=0.5)
    width = preset.features.per_frame_dim
    ramps = [np.tile(np.arange(n, dtype=np.float32)[:, None], (1, width)) for n in (30, 21)]
    batch, mask = pad_arrays(ramps)
    warped = Augmenter(preset.train, preset.features, np.random.default_rng(3)).time_warp(batch, mask.sum(axis=1))
    assert warped.shape == batch.shape
    for row, length in enumerate((30, 21)):
        values = warped[row, :length, 0]
        assert values[0] == pytest.approx(0.0) and values[-1] == pytest.approx(length - 1, abs=1e-4)
        assert np.all(np.diff(values) > 0) and not np.allclose(values, ramps[row][:, 0])


def test_static_as_none_teaches_the_dynamic_model_a_no_gesture_label(
        dynamic_dataset: GestureDataset, static_dataset: GestureDataset) -> None:
    both = GestureDataset(manifest=pd.concat([dynamic_dataset.manifest, static_dataset.manifest], ignore_index=True),
                          pose={**dynamic_dataset.pose, **static_dataset.pose})
    preset = tiny("dynamic", max_epochs=30, eval_every=10, static_as_none=2)
    assert preset.labels[-1] == NO_GESTURE and preset.labels[:-1] == DYNAMIC_GESTURES
    assert replace(preset, train=replace(preset.train, static_as_none=0)).labels == DYNAMIC_GESTURES
    trained = train_model(both, "dynamic", preset, subjects=["S1", "S2", "S3"])
    # 9 dynamic clips per subject plus 2 static ones, one per static gesture in turn.
    assert trained.metrics["n_clips"] == 3 * (9 + 2)
    assert [c.gesture for c in none_clips(both, ["S1"], 2)] == ["right", "left"]  # the fixture's order
    predictor = GesturePredictor(trained.to_checkpoint())
    assert predictor.labels[-1] == NO_GESTURE
    held_still = static_dataset.clip("S4-static-static_1_1m")
    window = np.repeat(held_still.pose[-1:], 30, axis=0)
    answer = predictor.predict(window, fps=10.0, reject=False)
    assert answer.label in predictor.labels
    assert answer.accepted == (answer.label != NO_GESTURE)  # no_gesture is never an accepted gesture
    with pytest.raises(ValueError, match="dynamic task"):
        replace(get_preset("static", "best"), train=replace(get_preset("static", "best").train, static_as_none=1))
