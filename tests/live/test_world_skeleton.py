"""The viser view's skeleton from MediaPipe's world landmarks: real MediaPipe on a dataset frame gives a
body of metric size, placed rigidly in front of the robot; without world landmarks (a replayed
recording) the image-landmark estimate is used."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from study_app.live.pipeline import HIP_HEIGHT_M, room_skeleton

PARTICIPANT_XY = (2.0, 0.3)


@pytest.fixture(scope="module")
def landmarks(iri_root: Path):  # type: ignore[no-untyped-def]
    """Pose and world landmarks of frame 10 of S1's `left` clip at 1 m (upper body in view)."""
    pytest.importorskip("mediapipe", reason="world landmarks need the pose extra (MediaPipe)")
    import cv2

    from gesture_model.landmarks import LandmarkExtractor

    capture = cv2.VideoCapture(str(iri_root / "S1" / "videos" / "left_1_1m_upper.avi"))
    for _ in range(10):
        ok, bgr = capture.read()
    capture.release()
    assert ok
    with LandmarkExtractor(mode="still") as extractor:
        found = extractor.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        nobody = extractor.process(np.zeros((240, 320, 3), np.uint8))
    assert nobody.world is None and not nobody.detected
    return found


def test_world_landmarks_have_metric_size(landmarks) -> None:  # type: ignore[no-untyped-def]
    world = landmarks.world
    assert landmarks.detected and world is not None
    assert world.shape == (33, 3) and world.dtype == np.float32
    shoulders = float(np.linalg.norm(world[11] - world[12]))
    assert 0.25 <= shoulders <= 0.5, shoulders
    assert np.linalg.norm((world[23] + world[24]) / 2) < 0.05  # origin between the hips
    assert 0.3 < -world[0, 1] < 0.9  # the nose above the hips (y points down), by a torso and a neck


def test_room_skeleton_moves_the_world_body_rigidly(landmarks) -> None:  # type: ignore[no-untyped-def]
    pose, world = landmarks.pose, landmarks.world
    points = room_skeleton(pose, world=world, participant_xy=PARTICIPANT_XY)
    assert points.shape == (33, 3) and np.isfinite(points).all()
    hips = (points[23] + points[24]) / 2
    assert np.allclose(hips[:2], PARTICIPANT_XY, atol=0.02)
    # Feet out of the picture: the hips at the typical height, y up, the nose above them.
    assert not (pose[27:33, 3] > 0.5).any()
    assert hips[2] == pytest.approx(HIP_HEIGHT_M, abs=0.02)
    assert points[0, 2] == pytest.approx(HIP_HEIGHT_M - world[0, 1], abs=1e-5)
    # A rigid move: every distance between landmarks is the world landmarks' distance.
    pairwise = np.linalg.norm(points[:, None] - points[None], axis=-1)
    assert np.allclose(pairwise, np.linalg.norm(world[:, None] - world[None], axis=-1), atol=1e-5)
    # Facing the robot: the nose nearer to it than the hips; the left shoulder on the robot's right (-y).
    assert points[0, 0] < hips[0] and points[11, 1] < points[12, 1]

    estimate = room_skeleton(pose, participant_xy=PARTICIPANT_XY)  # no world landmarks: the fallback
    assert not np.allclose(estimate, points, atol=0.01)
    assert 1.0 < estimate[0, 2] < 2.3 and np.allclose(estimate[[23, 24], 1].mean(), PARTICIPANT_XY[1], atol=0.02)


def test_visible_feet_stand_on_the_floor() -> None:
    rng = np.random.default_rng(3)
    world = rng.normal(0, 0.2, size=(33, 3)).astype(np.float32)
    world[[27, 28], 1] = [0.85, 0.95]  # ankles 0.85 and 0.95 m below the hips
    pose = np.zeros((33, 4), np.float32)
    pose[:, 3] = 0.1
    pose[[27, 28], 3] = 0.9
    points = room_skeleton(pose, world=world, participant_xy=PARTICIPANT_XY)
    assert points[28, 2] == pytest.approx(0.0, abs=1e-6) and points[27, 2] == pytest.approx(0.1, abs=1e-6)
