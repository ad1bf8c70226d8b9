"""Feature computation: normalisation invariances, mirroring, resampling, hands, spec round trips."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gesture_model.features import (
    POSE_MIRROR,
    FeatureSpec,
    frame_features,
    hand_feature_slices,
    mirror_hands,
    mirror_pose,
    normalized_pose,
    resample,
    sequence_features,
    static_inputs,
)


def test_mirror_permutation_is_an_involution_that_swaps_sides() -> None:
    assert np.array_equal(POSE_MIRROR[POSE_MIRROR], np.arange(33))
    assert POSE_MIRROR[0] == 0 and POSE_MIRROR[11] == 12 and POSE_MIRROR[15] == 16 and POSE_MIRROR[31] == 32


def test_mirroring_a_left_arm_raise_gives_a_right_arm_raise(pose_factory: Callable[..., np.ndarray]) -> None:
    rng = np.random.default_rng(0)
    left = pose_factory(rng, arm="left")
    mirrored = mirror_pose(left)
    spec = FeatureSpec()
    # The raised wrist (landmark 15, the person's left) is now the person's right wrist, 16.
    assert mirrored[16, 1] < mirrored[15, 1]
    np.testing.assert_allclose(mirror_pose(mirrored), left, atol=1e-6)
    features = normalized_pose(mirrored, spec)
    assert features[16, 1] < -0.5  # above the shoulders


@settings(max_examples=40, deadline=None)
@given(shift_x=st.floats(-0.3, 0.3), shift_y=st.floats(-0.2, 0.2), factor=st.floats(0.3, 2.5))
def test_normalised_pose_ignores_where_the_person_stands_and_how_far(shift_x: float, shift_y: float, factor: float, pose_factory: Callable[..., np.ndarray]) -> None:
    rng = np.random.default_rng(1)
    pose = pose_factory(rng, arm="right")
    moved = pose.copy()
    # Scaling about the mid-shoulder point and then shifting: the person walks back and sideways.
    centre = 0.5 * (pose[11, :3] + pose[12, :3])
    moved[:, :3] = (pose[:, :3] - centre) * factor + centre + np.array([shift_x, shift_y, 0.0], np.float32)
    spec = FeatureSpec()
    np.testing.assert_allclose(normalized_pose(moved, spec), normalized_pose(pose, spec), atol=2e-4)


def test_feature_sizes_follow_the_spec(pose_factory: Callable[..., np.ndarray]) -> None:
    rng = np.random.default_rng(2)
    pose = np.stack([pose_factory(rng) for _ in range(4)])
    for spec in (FeatureSpec(kind="raw", landmarks=tuple(range(33))), FeatureSpec(), FeatureSpec(hands=True),
                 FeatureSpec(visibility=True, hands=True)):
        assert frame_features(pose, spec).shape == (4, spec.per_frame_dim)
    raw = frame_features(pose[0], FeatureSpec(kind="raw", landmarks=tuple(range(33))))
    np.testing.assert_array_equal(raw, pose[0].reshape(-1))  # the paper's input: the landmarks as they are


def test_hand_block_holds_shape_relative_to_the_wrist_and_a_flag(pose_factory: Callable[..., np.ndarray]) -> None:
    spec = FeatureSpec(hands=True)
    rng = np.random.default_rng(3)
    pose = pose_factory(rng)
    hands = np.zeros((2, 21, 3), np.float32)
    hands[0] = rng.random((21, 3)) * 0.05 + 0.3
    features = frame_features(pose, spec, hands, np.array([True, False]))
    left, right = (features[s] for s in hand_feature_slices(spec))
    assert left[-1] == 1.0 and right[-1] == 0.0
    assert np.all(right == 0) and np.allclose(left[:3], 0.0)  # wrist at the origin
    # Moving the hand in the image does not change its shape.
    shifted = hands.copy()
    shifted[0, :, :2] += 0.1
    moved = frame_features(pose, spec, shifted, np.array([True, False]))
    np.testing.assert_allclose(moved[hand_feature_slices(spec)[0]], left, atol=1e-4)


def test_mirroring_hands_swaps_them_and_flips_x() -> None:
    hands = np.zeros((2, 21, 3), np.float32)
    hands[0, :, 0] = 0.2
    flipped, flags = mirror_hands(hands, np.array([True, False]))
    assert flags.tolist() == [False, True]
    np.testing.assert_allclose(flipped[1, :, 0], 0.8)
    assert np.all(flipped[0] == 0)  # an absent hand stays zeros


def test_static_inputs_treat_unextracted_hands_as_missing(pose_factory: Callable[..., np.ndarray]) -> None:
    spec = FeatureSpec(hands=True, predict_frames=3)
    rng = np.random.default_rng(4)
    pose = np.stack([pose_factory(rng) for _ in range(5)])
    hands = np.full((5, 2, 21, 3), np.nan, np.float32)
    hands[-1, 0] = 0.4
    inputs = static_inputs(pose, spec, hands, np.ones((5, 2), bool))
    assert inputs.shape == (3, spec.per_frame_dim) and np.isfinite(inputs).all()
    flags = inputs[:, [s.stop - 1 for s in hand_feature_slices(spec)]]
    assert flags.tolist() == [[0, 0], [0, 0], [1, 0]]


def test_resampling_to_a_common_rate() -> None:
    times = np.arange(21) / 20.0  # one second at 20 fps
    values = times[:, None] * 2.0
    out = resample(values, times, 10.0)
    assert out.shape == (11, 1)
    np.testing.assert_allclose(out[:, 0], np.arange(11) / 10.0 * 2.0, atol=1e-6)
    with pytest.raises(ValueError, match="increasing"):
        resample(values, np.zeros(21), 10.0)


def test_sequence_features_at_10_and_20_fps_agree(pose_factory: Callable[..., np.ndarray]) -> None:
    rng = np.random.default_rng(5)
    spec = FeatureSpec(velocity=True, rate_hz=10.0)

    def clip(fps: float) -> tuple[np.ndarray, np.ndarray]:
        times = np.arange(int(2 * fps)) / fps
        frames = []
        for t in times:
            frame = pose_factory(rng, arm="left")
            frame[15, 0] += 0.05 * np.sin(2 * np.pi * t)
            frames.append(frame)
        return np.stack(frames), times

    slow = sequence_features(*clip(10.0), spec)
    fast = sequence_features(*clip(20.0), spec)
    assert slow.shape[1] == spec.per_frame_dim
    length = min(len(slow), len(fast))
    positions = len(spec.landmarks) * 3  # velocities amplify the frame-to-frame jitter; compare positions
    assert np.abs(slow[:length, :positions] - fast[:length, :positions]).mean() < 0.03


def test_spec_round_trip_and_validation() -> None:
    spec = FeatureSpec(hands=True, frames=10, predict_frames=4)
    assert FeatureSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(ValueError, match="unknown feature spec fields"):
        FeatureSpec.from_dict({**spec.to_dict(), "colour": 1})
    with pytest.raises(ValueError, match="raw features carry no hand"):
        FeatureSpec(kind="raw", hands=True)
    with pytest.raises(ValueError, match="indices"):
        FeatureSpec(landmarks=(40,))
    with pytest.raises(ValueError, match=r"\(33, 4\)"):
        static_inputs(np.zeros((33, 3)), spec)


def test_single_frame_path_equals_the_general_one(pose_factory: Callable[..., np.ndarray]) -> None:
    from gesture_model.features import SingleFrameFeatures

    rng = np.random.default_rng(6)
    pose = pose_factory(rng, arm="left")
    hands = rng.uniform(0.3, 0.7, (2, 21, 3)).astype(np.float32)
    for spec in (FeatureSpec(hands=True), FeatureSpec(), FeatureSpec(hands=True, visibility=True)):
        fast = SingleFrameFeatures(spec)
        for detected in (np.array([True, True]), np.array([False, True])):
            expected = frame_features(pose[None], spec, hands[None], detected[None])[0]
            np.testing.assert_allclose(fast(pose, hands, detected), expected, atol=1e-5)
    unextracted = hands.copy()
    unextracted[0] = np.nan
    spec = FeatureSpec(hands=True)
    np.testing.assert_allclose(SingleFrameFeatures(spec)(pose, unextracted, np.array([True, True])),
                               static_inputs(pose, spec, unextracted, np.array([True, True]))[0], atol=1e-5)


def test_compact_hand_summary_and_gap_filling(pose_factory: Callable[..., np.ndarray]) -> None:
    from gesture_model.features import fill_hand_gaps

    spec = FeatureSpec(hands=True, hand_features="summary")
    rng = np.random.default_rng(7)
    pose = pose_factory(rng)
    hands = rng.uniform(0.3, 0.7, (2, 21, 3)).astype(np.float32)
    features = frame_features(pose, spec, hands, np.array([True, False]))
    assert features.shape == (spec.per_frame_dim,) and spec.per_frame_dim == 25 * 3 + 2 * 11
    left, right = (features[s] for s in hand_feature_slices(spec))
    assert left[-1] == 1.0 and not right.any()
    # A two-frame dropout inside 0.4 s is bridged; a longer one is not.
    times = np.arange(10) / 10.0
    track = np.repeat(hands[None], 10, axis=0)
    found = np.ones((10, 2), bool)
    found[3:5, 0] = False
    found[5:9, 1] = False
    filled, flags = fill_hand_gaps(track, found, times, max_gap_s=0.4)
    assert flags[3:5, 0].all() and not flags[5:9, 1].any()
    np.testing.assert_allclose(filled[3, 0], hands[0], atol=1e-6)


def test_test_views_are_the_whole_sequence_then_evenly_spaced_windows() -> None:
    from gesture_model.features import test_views

    sequence = np.arange(50, dtype=np.float32)[:, None]
    spec = FeatureSpec(rate_hz=10.0, window_s=3.0, test_crops=3)
    views = test_views(sequence, spec)
    assert [len(v) for v in views] == [50, 30, 30, 30]
    assert [float(v[0, 0]) for v in views] == [0.0, 0.0, 10.0, 20.0]
    assert len(test_views(sequence[:25], spec)) == 1  # shorter than a window: nothing to crop
    assert len(test_views(sequence, FeatureSpec())) == 1
