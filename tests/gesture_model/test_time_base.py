"""Dynamic gestures in time, not frames: a clip as another camera's frame rate delivers it, the dynamic
features at those rates, and the leave-one-subject-out report at several frame rates and on held poses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from gesture_model.datasets import Clip, GestureDataset
from gesture_model.evaluate import clip_at_fps, loso
from gesture_model.features import sequence_features
from gesture_model.predict import NO_GESTURE
from gesture_model.presets import get_preset


def test_a_clip_at_another_frame_rate_keeps_its_duration_and_motion() -> None:
    times = np.arange(41) / 20.0  # 2 s at 20 fps
    pose = np.zeros((41, 33, 4), np.float32)
    pose[:, :, 0] = (0.1 + 0.2 * times)[:, None]  # x moves linearly: interpolation is exact
    hands = np.broadcast_to(np.arange(41, dtype=np.float32)[:, None, None, None], (41, 2, 21, 3)).copy()
    detected = np.zeros((41, 2), bool)
    detected[::3] = True
    clip = Clip(meta={"clip_id": "c", "fps": 20.0}, pose=pose, timestamps=times, hands=hands, hands_detected=detected)
    for fps in (10.0, 15.0, 30.0):
        resampled = clip_at_fps(clip, fps)
        expected_times = np.arange(int(2.0 * fps) + 1) / fps
        np.testing.assert_allclose(resampled.timestamps, expected_times)
        np.testing.assert_allclose(resampled.pose[:, 0, 0], 0.1 + 0.2 * expected_times, atol=1e-6)
        nearest = np.rint(expected_times * 20.0).astype(int)  # the original frame closest in time
        np.testing.assert_array_equal(resampled.hands[:, 0, 0, 0], nearest)
        np.testing.assert_array_equal(resampled.hands_detected, detected[nearest])
        assert resampled.meta["fps"] == fps and resampled.meta["n_frames"] == len(expected_times)
    with pytest.raises(ValueError, match="fps must be positive"):
        clip_at_fps(clip, 0)


def test_dynamic_features_are_on_a_time_base(dynamic_dataset: GestureDataset) -> None:
    spec = get_preset("dynamic", "best").features
    clip = dynamic_dataset.clips()[0]
    # The same 3 s of motion delivered at 10 and 30 fps: the same number of steps at spec.rate_hz,
    # close in value (velocities in shoulder widths per second, not per frame).
    at_10, at_30 = (sequence_features(c.pose, c.timestamps, replace(spec, hands=False))
                    for c in (clip_at_fps(clip, 10.0), clip_at_fps(clip, 30.0)))
    assert at_10.shape == at_30.shape
    assert np.abs(at_10 - at_30).mean() < 0.1 * np.abs(at_10).mean()


def _both_kinds(dynamic: GestureDataset, static: GestureDataset) -> GestureDataset:
    return GestureDataset(manifest=pd.concat([dynamic.manifest, static.manifest], ignore_index=True),
                          pose={**dynamic.pose, **static.pose}, info={"source": "synthetic"})


def test_loso_reports_frame_rates_and_held_poses_and_trains_with_no_gesture_examples(
        dynamic_dataset: GestureDataset, static_dataset: GestureDataset) -> None:
    best = get_preset("dynamic", "best")
    preset = replace(best, features=replace(best.features, hands=False),
                     train=replace(best.train, max_epochs=4, eval_every=2, inner_folds=2, ensemble=1,
                                   static_as_none=2))
    dataset = _both_kinds(dynamic_dataset, static_dataset)
    result = loso(dataset, "dynamic", preset, workers=1, subjects=["S1"], test_fps=(10.0, 30.0), held_poses=True)
    fold = result["folds"][0]
    held_out_dynamic = len(dataset.select(kind="dynamic", subjects=["S1"]))
    assert set(fold["by_fps"]) == {"10.0", "30.0"}
    assert all(len(rows) == held_out_dynamic for rows in fold["by_fps"].values())
    assert {row["fps"] for row in fold["by_fps"]["30.0"]} == {30.0}
    # The held-out subject's static clips, each of whose truth is no_gesture for a dynamic model.
    assert len(fold["held_poses"]) == len(dataset.select(kind="static", subjects=["S1"]))
    assert {row["true"] for row in fold["held_poses"]} == {NO_GESTURE}
    # The training subjects' no_gesture examples were used: 2 static clips for each of S2-S4.
    assert fold["n_train_clips"] == len(dataset.select(kind="dynamic", subjects=["S2", "S3", "S4"])) + 2 * 3
