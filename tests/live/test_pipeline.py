"""The live pipeline on real frames: sources, latest-frame-wins, the model's suggestion for a dataset
clip, recording, and the pipeline without a model or without frames it can decode."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from live.fixtures import EveryFrameVideo

from study_app.live.pipeline import (
    LivePipeline,
    Models,
    PipelineConfig,
    Suggestion,
    load_models,
    room_skeleton,
)
from study_app.live.recorder import BlockRecorder, Recording
from study_app.live.sources import Frame, LatestFrame, VideoFileSource, source_from_spec


def synthetic_video(path: Path, frames: int = 20, fps: float = 20.0) -> Path:
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (64, 48))
    for index in range(frames):
        image = np.full((48, 64, 3), index * 10 % 255, np.uint8)
        writer.write(image)
    writer.release()
    return path


def run_until_ended(pipeline: LivePipeline, timeout_s: float = 120.0) -> None:
    """Play the source to its end and wait until every frame it offered was processed or dropped."""
    pipeline.start()
    source, stats = pipeline.source, pipeline.stats
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not (
            source.ended and stats.processed + stats.failed + source.slot.dropped >= source.slot.received):
        time.sleep(0.05)
    pipeline.stop()
    assert source.ended, f"the source did not end within {timeout_s} s"


def test_latest_frame_wins_and_drops_are_counted() -> None:
    slot = LatestFrame()
    for seq in (1, 2, 3):
        slot.put(Frame(seq, seq))
    frame = slot.take(timeout=0.01)
    assert frame is not None and frame.seq == 3
    assert (slot.received, slot.dropped) == (3, 2)
    assert slot.take(timeout=0.01) is None


def test_video_file_plays_at_its_frame_rate(tmp_path: Path) -> None:
    source = VideoFileSource(synthetic_video(tmp_path / "clip.avi", frames=20, fps=20.0))
    seen: list[int] = []
    source.start()
    started = time.monotonic()
    while not source.ended:
        frame = source.slot.take(timeout=0.2)
        if frame is not None:
            seen.append(frame.seq)
    elapsed = time.monotonic() - started
    assert 0.8 <= elapsed <= 2.5  # 20 frames at 20 fps: about one second, not as fast as decoding goes
    # Every frame was offered once; one the reader was too late for is dropped, never queued.
    assert source.slot.received == 20 and seen[-1] == 20
    assert len(seen) + source.slot.dropped == 20 and seen == sorted(set(seen))


@pytest.mark.parametrize("spec", ["", "opencv:x", "/no/such/clip.avi", __file__])
def test_bad_camera_specs_are_refused(spec: str) -> None:
    with pytest.raises(ValueError):
        source_from_spec(spec)


def test_without_pose_extra_or_model_the_video_is_still_shown_and_recorded(tmp_path: Path) -> None:
    previews: list[dict] = []
    recorder = BlockRecorder(tmp_path / "rec" / "block1-1-x", {"block_id": 1}, fps=20.0)
    pipeline = LivePipeline(VideoFileSource(synthetic_video(tmp_path / "clip.avi")), models=Models(),
                            on_preview=previews.append, recorder=recorder)
    run_until_ended(pipeline)
    assert pipeline.error is None
    assert previews and all(p["pose"] is None and p["jpeg"][:2] == b"\xff\xd8" for p in previews)
    recording = Recording.load(tmp_path / "rec" / "block1-1-x")
    assert len(recording.mono_ns) == pipeline.stats.processed > 0
    assert np.all(np.diff(recording.mono_ns) > 0) and not recording.detected.any()
    assert recording.video.stat().st_size > 0


def test_no_checkpoint_configured_is_reported_not_raised(tmp_path: Path) -> None:
    models = load_models(None, None)
    assert not models.predicts and any("No gesture model" in m for m in models.messages)
    broken = tmp_path / "static.pt"
    broken.write_bytes(b"not a checkpoint")
    models = load_models(broken, None)
    assert models.static is None and any("could not be loaded" in m for m in models.messages)


def test_a_left_clip_is_suggested_as_left(static_checkpoint: Path, left_clip: Path) -> None:
    models = load_models(static_checkpoint, None)
    assert models.predicts, models.messages
    suggestions: list[Suggestion] = []
    skeletons: list[tuple[np.ndarray | None, np.ndarray | None]] = []
    # The server's default hold (5 frames): the briefly trained model passes through `yes` for 3-4
    # frames as the arm rises (on some CPUs), which the hold is there to keep from being suggested.
    pipeline = LivePipeline(EveryFrameVideo(left_clip), models=models, config=PipelineConfig(),
                            on_suggestion=suggestions.append,
                            on_skeleton=lambda pose, world: skeletons.append((pose, world)))
    run_until_ended(pipeline)
    assert pipeline.error is None
    assert [s.gesture for s in suggestions] == ["left"]  # debounced: one suggestion, not one per frame
    assert suggestions[0].confidence >= 0.6
    assert pipeline.stats.processed + pipeline.source.slot.dropped == 64  # every frame processed or dropped
    shown = [(pose, world) for pose, world in skeletons if pose is not None]
    assert shown and all(world is not None and world.shape == (33, 3) for _, world in shown)
    pose, world = shown[-1]
    for landmarks in (None, world):  # the image-landmark estimate and the world landmarks
        points = room_skeleton(pose, world=landmarks, participant_xy=(2.0, 0.0))
        assert points.shape == (33, 3) and np.isfinite(points).all()
        assert 1.0 < points[0, 2] < 2.3  # the nose at a person's height above the floor

    # The viser view draws it in front of the robot, through the live manager's hand-over.
    import socket

    from study_app.live.manager import LiveManager
    from study_app.robot.scene import RobotScene

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    scene = RobotScene(port)
    scene.start()
    try:
        manager = LiveManager(settings=None, runtime=None, scene=scene)
        manager._skeleton(pose, world)
        assert scene._skeleton_points is not None and scene._skeleton_points.visible
        drawn = np.asarray(scene._skeleton_points.points)
        assert abs(float(drawn[:, 0].mean()) - scene.participant_xy[0]) < 0.5
        assert np.allclose(drawn, room_skeleton(pose, world=world, participant_xy=scene.participant_xy), atol=1e-3)
        manager._skeleton(None)
        assert scene._placeholder.visible and not scene._skeleton_points.visible
    finally:
        scene.stop()


def test_without_the_pose_extra_the_console_is_told(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "mediapipe", None)  # as if the extra were not installed
    models = load_models(None, None)
    assert not models.pose_available and not models.predicts
    assert any("pose extra" in m for m in models.messages)
    previews: list[dict] = []
    pipeline = LivePipeline(VideoFileSource(synthetic_video(tmp_path / "clip.avi")), models=models,
                            on_preview=previews.append)
    run_until_ended(pipeline)
    assert pipeline.error is None and previews and previews[-1]["pose"] is None


def test_a_missing_server_camera_is_reported() -> None:
    source = source_from_spec("opencv:97")  # no such device on any test machine
    source.start()
    deadline = time.monotonic() + 10
    while not source.ended and time.monotonic() < deadline:
        time.sleep(0.05)
    source.stop()
    assert source.ended and source.error is not None and "97" in source.error
    assert source.describe()["kind"] == "server"
