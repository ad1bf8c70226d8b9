"""Checkpoints and the live predictors: round trips, refusals, NumPy == PyTorch, streaming."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from gesture_model.checkpoint import CheckpointError, load_checkpoint
from gesture_model.datasets import GestureDataset
from gesture_model.evaluate import predict_clips, predict_clips_with
from gesture_model.predict import NO_GESTURE, GesturePredictor, Prediction, StreamingPredictor
from gesture_model.presets import get_preset
from gesture_model.train import TrainedModel, train_model


def _tiny(task: str, **features: object) -> object:
    preset = get_preset(task, "best")
    return replace(preset, features=replace(preset.features, **({"hands": False} | features)),
                   train=replace(preset.train, max_epochs=20, eval_every=5, inner_folds=2, ensemble=2))


@pytest.fixture(scope="module")
def static_model(static_dataset_with_hands: GestureDataset) -> TrainedModel:
    return train_model(static_dataset_with_hands, "static", _tiny("static", hands=True), subjects=["S1", "S2", "S3"])


@pytest.fixture(scope="module")
def dynamic_model(dynamic_dataset: GestureDataset) -> TrainedModel:
    return train_model(dynamic_dataset, "dynamic", _tiny("dynamic"), subjects=["S1", "S2", "S3"])


@pytest.fixture(scope="module")
def static_checkpoint(static_model: TrainedModel, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return static_model.save(tmp_path_factory.mktemp("ckpt") / "static.pt")


@pytest.fixture(scope="module")
def dynamic_checkpoint(dynamic_model: TrainedModel, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dynamic_model.save(tmp_path_factory.mktemp("ckpt") / "dynamic.pt")


def test_checkpoint_holds_everything_and_loads_with_weights_only(static_checkpoint: Path) -> None:
    raw = torch.load(static_checkpoint, weights_only=True)
    for key in ("state_dict", "model_config", "labels", "feature_spec", "training_subjects", "metrics",
                "temperature", "threshold"):
        assert key in raw
    assert raw["training_subjects"] == ["S1", "S2", "S3"] and raw["ensemble"] == 2
    assert raw["feature_spec"]["hands"] is True and "epochs" in raw["metrics"]


def test_a_checkpoint_with_training_settings_since_removed_still_loads(static_checkpoint: Path, tmp_path: Path,
                                                                      pose_factory: Callable[..., np.ndarray]) -> None:
    # Checkpoints written before TrainConfig.noise_std was removed store it in train_config; the
    # stored training settings are a record, never read back into a TrainConfig.
    raw = torch.load(static_checkpoint, weights_only=True)
    assert "noise_std" not in raw["train_config"]["train"]
    raw["train_config"]["train"]["noise_std"] = 0.0
    torch.save(raw, tmp_path / "older.pt")
    older = GesturePredictor.from_checkpoint(tmp_path / "older.pt")
    pose = pose_factory(np.random.default_rng(0), arm="left")
    assert older.predict(pose).probabilities == GesturePredictor.from_checkpoint(static_checkpoint).predict(pose).probabilities


class Payload:
    """An arbitrary object: torch.load(weights_only=True) must not rebuild it."""


def test_loading_refuses_files_that_are_not_checkpoints(tmp_path: Path) -> None:
    (tmp_path / "text.pt").write_text("hello")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "plain.pt")
    torch.save({"format": "gesture-model-checkpoint", "object": Payload()}, tmp_path / "object.pt")
    with pytest.raises(CheckpointError, match="not a gesture-model checkpoint"):
        load_checkpoint(tmp_path / "text.pt")
    with pytest.raises(CheckpointError, match="no format marker"):
        load_checkpoint(tmp_path / "plain.pt")
    with pytest.raises(CheckpointError, match="weights_only"):  # arbitrary objects are not unpickled
        load_checkpoint(tmp_path / "object.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        GesturePredictor.from_checkpoint(tmp_path / "missing.pt")


def test_predictor_reproduces_the_trained_model(static_model: TrainedModel, static_checkpoint: Path,
                                                static_dataset_with_hands: GestureDataset) -> None:
    predictor = GesturePredictor.from_checkpoint(static_checkpoint)
    assert predictor.task == "static" and predictor.labels == list(static_model.preset.labels)
    assert predictor.needs_hands
    clips = static_dataset_with_hands.select(subjects=["S4"]).clips()
    direct = predict_clips(static_model, clips)
    deployed = predict_clips_with(predictor, clips)
    assert [r["predicted"] for r in direct] == [r["predicted"] for r in deployed]
    np.testing.assert_allclose([r["confidence"] for r in direct], [r["confidence"] for r in deployed], atol=1e-5)
    assert np.mean([r["true"] == r["predicted"] for r in deployed]) > 0.8  # an unseen subject


def test_numpy_inference_equals_pytorch(static_checkpoint: Path, pose_factory: Callable[..., np.ndarray]) -> None:
    predictor = GesturePredictor.from_checkpoint(static_checkpoint)
    rng = np.random.default_rng(0)
    batch = np.stack([predictor.features(pose_factory(rng, arm="left"))[0] for _ in range(8)])
    with torch.no_grad():
        expected = predictor.model(torch.from_numpy(batch)).numpy()
    assert predictor._numpy is not None
    np.testing.assert_allclose(predictor._numpy(batch), expected, atol=1e-4)


def test_prediction_shape_and_rejection(static_checkpoint: Path, pose_factory: Callable[..., np.ndarray]) -> None:
    predictor = GesturePredictor.from_checkpoint(static_checkpoint)
    prediction = predictor.predict(pose_factory(np.random.default_rng(1), arm="right"))
    assert isinstance(prediction, Prediction)
    assert set(prediction.probabilities) == set(predictor.labels)
    assert sum(prediction.probabilities.values()) == pytest.approx(1.0)
    assert prediction.confidence == max(prediction.probabilities.values())
    assert prediction.label in (*predictor.labels, NO_GESTURE)
    predictor.threshold = 1.01  # nothing can pass: every prediction becomes "no gesture"
    rejected = predictor.predict(pose_factory(np.random.default_rng(1), arm="right"))
    assert (rejected.label, rejected.accepted) == (NO_GESTURE, False)
    assert predictor.predict(pose_factory(np.random.default_rng(1)), reject=False).label in predictor.labels
    with pytest.raises(ValueError, match=r"\(33, 4\)"):
        predictor.predict(np.zeros((17, 2)))


def test_dynamic_predictor_on_sequences(dynamic_checkpoint: Path, dynamic_dataset: GestureDataset) -> None:
    predictor = GesturePredictor.from_checkpoint(dynamic_checkpoint)
    clips = dynamic_dataset.select(subjects=["S4"]).clips()
    rows = predict_clips_with(predictor, clips)
    assert np.mean([r["true"] == r["predicted"] for r in rows]) > 0.6
    clip = clips[0]
    with_fps = predictor.predict(clip.pose, fps=float(clip.meta["fps"]), reject=False)
    with_times = predictor.predict(clip.pose, timestamps=clip.timestamps, reject=False)
    assert with_fps.probabilities == pytest.approx(with_times.probabilities)
    with pytest.raises(ValueError, match=r"\(T, 33, 4\)"):
        predictor.predict(clip.pose[0])


def test_streaming_reports_static_every_frame_and_dynamic_every_hop(
    static_checkpoint: Path, dynamic_checkpoint: Path, dynamic_dataset: GestureDataset,
    pose_factory: Callable[..., np.ndarray],
) -> None:
    stream = StreamingPredictor(static=GesturePredictor.from_checkpoint(static_checkpoint),
                                dynamic=GesturePredictor.from_checkpoint(dynamic_checkpoint), hop_s=0.5)
    clip = next(c for c in dynamic_dataset.select(subjects=["S4"]).clips() if c.gesture == "greeting")
    updates = list(stream.run(zip(clip.timestamps, clip.pose, strict=True)))
    assert len(updates) == len(clip.pose) and all(u.static is not None for u in updates)
    dynamic = [u.dynamic for u in updates if u.dynamic is not None]
    # First after min_window_s (1.5 s), then every 0.5 s.
    assert len(dynamic) == pytest.approx((clip.timestamps[-1] - 1.5) / 0.5, abs=1.5)
    assert all(d.label in (*stream.dynamic.labels, NO_GESTURE) for d in dynamic)
    # Nobody in front of the camera: "no gesture" from both.
    stream.reset()
    rng = np.random.default_rng(0)
    last = None
    for index in range(40):
        last = stream.update(10.0 + index / 10, np.zeros((33, 4), np.float32), detected=False)
    assert last is not None and last.static is not None and last.static.label == NO_GESTURE
    assert last.dynamic is None or last.dynamic.label == NO_GESTURE
    # Someone standing perfectly still: the motion gate says "no gesture" for the dynamic model.
    stream.reset()
    still = pose_factory(rng)
    results = [stream.update(20.0 + i / 10, still).dynamic for i in range(40)]
    assert [r.label for r in results if r is not None] and all(r.label == NO_GESTURE for r in results if r is not None)
    with pytest.raises(ValueError, match="increase"):
        stream.update(0.0, still)


def test_streaming_needs_a_model_and_an_extractor_for_frames(static_checkpoint: Path) -> None:
    with pytest.raises(ValueError, match="static and/or a dynamic model"):
        StreamingPredictor()
    stream = StreamingPredictor(static=GesturePredictor.from_checkpoint(static_checkpoint))
    with pytest.raises(ValueError, match="extractor"):
        stream.process_frame(0.0, np.zeros((48, 64, 3), np.uint8))


def test_importing_the_predictor_does_not_import_mediapipe() -> None:
    code = ("import sys, gesture_model.predict, gesture_model.checkpoint; "
            "bad = [m for m in ('mediapipe', 'cv2', 'pandas', 'sklearn') if m in sys.modules]; "
            "print(','.join(bad)); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_fast_single_frame_path_gives_the_general_answer(static_checkpoint: Path,
                                                             pose_factory: Callable[..., np.ndarray]) -> None:
    predictor = GesturePredictor.from_checkpoint(static_checkpoint)
    rng = np.random.default_rng(3)
    for arm in ("left", "right", "none"):
        pose = pose_factory(rng, arm=arm)
        hands = rng.uniform(0.3, 0.7, (2, 21, 3)).astype(np.float32)
        flags = np.array([True, False])
        fast = predictor.predict(pose, hands=hands, hands_detected=flags, reject=False)
        general = predictor.prediction_from_logits(
            predictor.logits(predictor.features(pose[None], hands=hands[None], hands_detected=flags[None])),
            reject=False)
        assert fast.label == general.label
        assert fast.probabilities == pytest.approx(general.probabilities, abs=1e-5)


def test_test_time_crops_agree_between_training_code_and_predictor(dynamic_model: TrainedModel,
                                                                   dynamic_dataset: GestureDataset,
                                                                   tmp_path: Path) -> None:
    # The same weights with test_crops on: evaluation (clip_logits) and the deployed predictor must
    # average the same views, so that LOSO figures describe the checkpoint's behaviour.
    spec = replace(dynamic_model.preset.features, test_crops=2, window_s=1.5)
    cropped = replace(dynamic_model, preset=replace(dynamic_model.preset, features=spec))
    predictor = GesturePredictor.from_checkpoint(cropped.save(tmp_path / "crops.pt"))
    clips = dynamic_dataset.select(subjects=["S4"]).clips()
    direct, deployed = predict_clips(cropped, clips), predict_clips_with(predictor, clips)
    assert [r["predicted"] for r in direct] == [r["predicted"] for r in deployed]
    np.testing.assert_allclose([r["confidence"] for r in direct], [r["confidence"] for r in deployed], atol=1e-5)
    # The crops are other views than the plain window: the logits differ (the tiny model's confidences
    # may all be about 1, so they are compared before the softmax).
    from gesture_model.samples import build_data
    from gesture_model.train import clip_logits

    data = build_data(clips, dynamic_model.preset, training=False)
    arch = dynamic_model.preset.architecture
    plain = clip_logits(dynamic_model.model, arch, data, dynamic_model.preset.features)
    with_crops = clip_logits(cropped.model, arch, data, spec)
    assert not torch.allclose(plain, with_crops, atol=1e-3)
