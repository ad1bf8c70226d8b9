"""Body (and optionally hand) landmarks from images and videos with MediaPipe (extra ``pose``).

MediaPipe is imported lazily, inside :func:`require_mediapipe`, so this module imports without it and
raises :class:`MediaPipeUnavailableError` (naming the extra) only when extraction is asked for.

Two extractors share one interface, ``process(rgb_frame) -> FrameLandmarks``:

* pose only: MediaPipe Pose (the model the dataset's stored landmarks come from);
* pose and hands: MediaPipe Holistic, which finds each hand from a region derived from the pose's wrist,
  index and pinky landmarks. That finds the hands of people at 4 and 6 m, where running the hand detector
  on the whole frame (MediaPipe Hands) mostly fails.

Arrays follow one convention throughout the package: pose ``(T, 33, 4)`` float32 of x, y (normalised to
the image width and height), z (relative depth, about the scale of x) and visibility; hands
``(T, 2, 21, 3)`` float32 of x, y, z with index 0 the person's left hand and 1 their right hand
(MediaPipe's body-side naming, the same as pose landmarks 15 and 16); zeros where not detected.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

import numpy as np

N_POSE = 33
N_HAND = 21
Mode = Literal["tracking", "still"]
VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


class MediaPipeUnavailableError(ImportError):
    """MediaPipe (the ``pose`` extra) is not installed."""


def require_mediapipe() -> ModuleType:
    """Import and return ``mediapipe``, or raise an error naming the extra that provides it."""
    try:
        return importlib.import_module("mediapipe")
    except ImportError as error:
        raise MediaPipeUnavailableError(
            "landmark extraction needs MediaPipe, which is not installed: install the 'pose' extra "
            "with `pip install .[pose]` (or `pip install 'study-app[pose]'`)"
        ) from error


def _require_cv2() -> Any:
    try:
        return importlib.import_module("cv2")
    except ImportError as error:  # opencv is a core dependency; this only guards broken installs
        raise ImportError("reading videos needs OpenCV: `pip install opencv-python-headless`") from error


@dataclass(frozen=True)
class FrameLandmarks:
    """Landmarks of one frame: ``pose`` (33, 4), ``hands`` (2, 21, 3) or None when not extracted.

    ``world`` (33, 3) float32: MediaPipe's world landmarks of the same body, in metres, origin between
    the hips, x to the image's right, y down, z away from the camera (the axes of the image
    landmarks); None when nobody was found. The metric body shape, for 3D views; the image landmarks
    stay what the gesture models are trained on.
    """

    pose: np.ndarray
    detected: bool
    hands: np.ndarray | None = None
    hands_detected: np.ndarray | None = None
    world: np.ndarray | None = None


@dataclass(frozen=True)
class LandmarkSequence:
    """Landmarks of a clip: ``pose`` (T, 33, 4), ``detected`` (T,), optional ``hands`` (T, 2, 21, 3)."""

    pose: np.ndarray
    detected: np.ndarray
    timestamps: np.ndarray
    fps: float
    hands: np.ndarray | None = None
    hands_detected: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.pose.shape[0])


def _landmark_array(landmark_list: Any, n: int, channels: int) -> np.ndarray:
    values: list[tuple[float, ...]]
    if channels == 4:
        values = [(p.x, p.y, p.z, p.visibility) for p in landmark_list.landmark]
    else:
        values = [(p.x, p.y, p.z) for p in landmark_list.landmark]
    array = np.asarray(values, dtype=np.float32)
    if array.shape != (n, channels):
        raise RuntimeError(f"MediaPipe returned {array.shape[0]} landmarks, expected {n}")
    return array


class LandmarkExtractor:
    """MediaPipe Pose (``hands=False``) or Holistic (``hands=True``) over RGB frames.

    ``mode="tracking"`` treats successive frames as a video (faster, temporally smooth); ``"still"``
    treats each frame as an unrelated image. Use as a context manager or call :meth:`close`.
    """

    def __init__(
        self,
        *,
        mode: Mode = "tracking",
        hands: bool = False,
        model_complexity: int = 1,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
    ) -> None:
        if mode not in ("tracking", "still"):
            raise ValueError(f"mode must be 'tracking' or 'still', not {mode!r}")
        if model_complexity not in (0, 1, 2):
            raise ValueError(f"model_complexity must be 0, 1 or 2, not {model_complexity!r}")
        mp = require_mediapipe()
        self.mode: Mode = mode
        self.hands = hands
        options: dict[str, Any] = {
            "static_image_mode": mode == "still",
            "model_complexity": model_complexity,
            "min_detection_confidence": min_detection_confidence,
            "min_tracking_confidence": min_tracking_confidence,
        }
        solution = mp.solutions.holistic.Holistic if hands else mp.solutions.pose.Pose
        self._solution = solution(**options)

    def process(self, rgb_frame: np.ndarray) -> FrameLandmarks:
        """Landmarks of one RGB uint8 frame ``(H, W, 3)``; zeros and ``detected=False`` when no person."""
        frame = np.ascontiguousarray(rgb_frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"expected an RGB uint8 frame (H, W, 3), got {frame.dtype} {frame.shape}")
        results = self._solution.process(frame)
        world = None
        if results.pose_landmarks is None:
            pose, detected = np.zeros((N_POSE, 4), np.float32), False
        else:
            pose, detected = _landmark_array(results.pose_landmarks, N_POSE, 4), True
            found_world = getattr(results, "pose_world_landmarks", None)  # Pose and Holistic both give it
            if found_world is not None:
                world = _landmark_array(found_world, N_POSE, 3)
        if not self.hands:
            return FrameLandmarks(pose=pose, detected=detected, world=world)
        hands = np.zeros((2, N_HAND, 3), np.float32)
        hands_detected = np.zeros(2, dtype=bool)
        for side, found in enumerate((results.left_hand_landmarks, results.right_hand_landmarks)):
            if found is not None:
                hands[side] = _landmark_array(found, N_HAND, 3)
                hands_detected[side] = True
        return FrameLandmarks(pose=pose, detected=detected, hands=hands, hands_detected=hands_detected, world=world)

    def close(self) -> None:
        self._solution.close()

    def __enter__(self) -> LandmarkExtractor:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def video_fps(path: str | Path) -> float:
    cv2 = _require_cv2()
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise ValueError(f"cannot open video {path}")
        return float(capture.get(cv2.CAP_PROP_FPS)) or 0.0
    finally:
        capture.release()


def iter_video_frames(path: str | Path) -> Iterator[tuple[float, np.ndarray]]:
    """Yield ``(timestamp_seconds, rgb_frame)`` for every frame of a video file.

    Timestamps are frame index / fps (containers such as AVI often carry no reliable per-frame times).
    """
    cv2 = _require_cv2()
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"video {path} does not exist")
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise ValueError(f"cannot open video {path}")
    fps = float(capture.get(cv2.CAP_PROP_FPS)) or 30.0
    index = 0
    try:
        while True:
            ok, bgr = capture.read()
            if not ok:
                break
            yield index / fps, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            index += 1
    finally:
        capture.release()


def shrink_frame(rgb: np.ndarray, scale: float) -> np.ndarray:
    """The frame as a camera ``1 / scale`` times farther away would see it: the picture shrunk by
    ``scale`` about its centre (area averaging, so a hand keeps only the pixels it would have) on a
    canvas of the same size, filled with the frame's median colour. ``scale`` 1 returns the frame."""
    if not 0 < scale <= 1:
        raise ValueError(f"scale must be in (0, 1], got {scale}")
    if scale == 1:
        return rgb
    cv2 = _require_cv2()
    height, width = rgb.shape[:2]
    small = cv2.resize(rgb, (max(1, round(width * scale)), max(1, round(height * scale))), interpolation=cv2.INTER_AREA)
    canvas = np.empty_like(rgb)
    canvas[:] = np.median(rgb.reshape(-1, rgb.shape[2]), axis=0).astype(rgb.dtype)
    top, left = (height - small.shape[0]) // 2, (width - small.shape[1]) // 2
    canvas[top : top + small.shape[0], left : left + small.shape[1]] = small
    return canvas


def _stack(frames: list[FrameLandmarks], timestamps: list[float], fps: float, hands: bool) -> LandmarkSequence:
    count = len(frames)
    pose = np.stack([f.pose for f in frames]) if count else np.zeros((0, N_POSE, 4), np.float32)
    detected = np.array([f.detected for f in frames], dtype=bool)
    hand_array = hand_flags = None
    if hands:
        hand_array = (
            np.stack([f.hands for f in frames if f.hands is not None])
            if count
            else np.zeros((0, 2, N_HAND, 3), np.float32)
        )
        hand_flags = (
            np.stack([f.hands_detected for f in frames if f.hands_detected is not None])
            if count
            else np.zeros((0, 2), dtype=bool)
        )
    return LandmarkSequence(
        pose=pose,
        detected=detected,
        timestamps=np.asarray(timestamps, dtype=np.float64),
        fps=fps,
        hands=hand_array,
        hands_detected=hand_flags,
    )


def extract_video(
    path: str | Path,
    *,
    mode: Mode = "tracking",
    hands: bool = False,
    last_frames: int | None = None,
    model_complexity: int = 1,
    shrink: float = 1.0,
) -> LandmarkSequence:
    """Landmarks of every frame of a video (or of its last ``last_frames`` frames).

    In tracking mode every frame is still run through the model (tracking needs the history); only the
    kept frames are returned. In still mode only the kept frames are processed. ``shrink`` < 1: each
    frame as seen from farther away (:func:`shrink_frame`) before MediaPipe sees it.
    """
    if last_frames is not None and last_frames < 1:
        raise ValueError(f"last_frames must be at least 1, got {last_frames}")
    fps = video_fps(path)
    decoded = list(iter_video_frames(path))
    keep_from = 0 if last_frames is None else max(0, len(decoded) - last_frames)
    frames: list[FrameLandmarks] = []
    timestamps: list[float] = []
    with LandmarkExtractor(mode=mode, hands=hands, model_complexity=model_complexity) as extractor:
        for index, (timestamp, rgb) in enumerate(decoded):
            if mode == "still" and index < keep_from:
                continue
            result = extractor.process(shrink_frame(rgb, shrink))
            if index >= keep_from:
                frames.append(result)
                timestamps.append(timestamp)
    return _stack(frames, timestamps, fps, hands)


def extract_image(image: str | Path | np.ndarray, *, hands: bool = False, model_complexity: int = 1) -> LandmarkSequence:
    """Landmarks of one still image (a path or an RGB uint8 array), as a sequence of length 1."""
    if isinstance(image, str | Path):
        cv2 = _require_cv2()
        bgr = cv2.imread(str(image))
        if bgr is None:
            raise ValueError(f"cannot read image {image}")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    else:
        rgb = image
    with LandmarkExtractor(mode="still", hands=hands, model_complexity=model_complexity) as extractor:
        result = extractor.process(rgb)
    return _stack([result], [0.0], 0.0, hands)
