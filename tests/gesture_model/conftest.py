"""Fixtures for the gesture_model tests: the real BodyGestureDataset (skipped when absent) and small
synthetic datasets made here."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gesture_model.datasets import MANIFEST_COLUMNS, GestureDataset

REPO_ROOT = Path(__file__).resolve().parents[2]


def datasets_root() -> Path:
    configured = os.environ.get("STUDY_APP_DATASETS")
    return Path(configured) if configured else REPO_ROOT.parent / "shared" / "datasets"


@pytest.fixture(scope="session")
def iri_root() -> Path:
    root = datasets_root() / "BodyGestureDataset"
    if not (root / "S1" / "3Djoints").is_dir():
        pytest.skip(f"BodyGestureDataset not found at {root} (set STUDY_APP_DATASETS to the datasets folder)")
    return root


@pytest.fixture(scope="session")
def mediapipe_available() -> bool:
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="session")
def needs_mediapipe(mediapipe_available: bool) -> None:
    if not mediapipe_available:
        pytest.skip("MediaPipe is not installed (pip install .[pose])")


def standing_pose(rng: np.random.Generator, *, arm: str = "none", centre: float = 0.5, scale: float = 0.2) -> np.ndarray:
    """A plausible (33, 4) pose: shoulders ``scale`` apart around ``centre``; one arm raised or not."""
    pose = np.zeros((33, 4), np.float32)
    pose[:, 3] = 1.0
    base = np.array([centre, 0.45])
    offsets = {0: (0, -0.5), 11: (0.5, 0), 12: (-0.5, 0), 13: (0.6, 0.7), 14: (-0.6, 0.7), 15: (0.6, 1.4),
               16: (-0.6, 1.4), 23: (0.3, 1.8), 24: (-0.3, 1.8), 25: (0.3, 2.8), 26: (-0.3, 2.8)}
    for index in range(33):
        dx, dy = offsets.get(index, (0.0, 0.3))
        pose[index, :2] = base + scale * np.array([dx, dy])
    if arm in ("left", "both"):
        pose[13, :2] = base + scale * np.array([1.0, -0.4])
        pose[15, :2] = base + scale * np.array([1.5, -0.9])
    if arm in ("right", "both"):
        pose[14, :2] = base + scale * np.array([-1.0, -0.4])
        pose[16, :2] = base + scale * np.array([-1.5, -0.9])
    pose[:, :3] += rng.normal(0, 0.004, (33, 3)).astype(np.float32)
    return pose


def synthetic_static_dataset(n_subjects: int = 4, frames: int = 6, seed: int = 0) -> GestureDataset:
    """Subjects S1.. making three separable static gestures (arms: left raised, right raised, none),
    labelled with the task's names left, right, static; standing at different places and sizes."""
    rng = np.random.default_rng(seed)
    rows, pose = [], {}
    for number in range(1, n_subjects + 1):
        subject = f"S{number}"
        for gesture, arm in (("left", "left"), ("right", "right"), ("static", "none")):
            for repetition, (distance, scale) in enumerate(((1, 0.3), (4, 0.12), (6, 0.08)), start=1):
                clip_id = f"{subject}-static-{gesture}_{repetition}_{distance}m"
                centre = float(rng.uniform(0.35, 0.65))
                pose[clip_id] = np.stack([standing_pose(rng, arm=arm, centre=centre, scale=scale) for _ in range(frames)])
                rows.append({"clip_id": clip_id, "subject": subject, "gesture": gesture, "kind": "static",
                             "repetition": repetition, "distance_m": distance, "framing": "full",
                             "source": f"{clip_id}.avi", "n_frames": frames, "fps": 10.0})
    return GestureDataset(manifest=pd.DataFrame(rows, columns=list(MANIFEST_COLUMNS)), pose=pose,
                          info={"source": "synthetic"})


def with_hands(dataset: GestureDataset, seed: int = 0) -> GestureDataset:
    """A copy of a dataset with hand landmarks: an open hand for 'left', a fist for the others, found in
    most frames, NaN (not extracted) in the first one."""
    rng = np.random.default_rng(seed)
    hands, detected = {}, {}
    fingers = np.linspace(0, 1, 21)[:, None] * np.array([0.0, -0.05, 0.0])
    for clip in dataset.clips():
        open_hand = clip.gesture == "left"
        shape = fingers * (1.0 if open_hand else 0.3)
        frames = len(clip.pose)
        array = np.zeros((frames, 2, 21, 3), np.float32)
        for side, wrist in ((0, 15), (1, 16)):
            array[:, side] = clip.pose[:, wrist, None, :3] + shape + rng.normal(0, 0.002, (frames, 21, 3))
        flags = rng.random((frames, 2)) < 0.8
        array[0] = np.nan
        flags[0] = False
        hands[clip.clip_id], detected[clip.clip_id] = array, flags
    return GestureDataset(manifest=dataset.manifest.copy(), pose=dict(dataset.pose), hands=hands,
                          hands_detected=detected, info=dict(dataset.info))


def synthetic_dynamic_dataset(n_subjects: int = 4, seconds: float = 3.0, seed: int = 0) -> GestureDataset:
    """Dynamic clips: the left wrist waves sideways (greeting), nods up and down (slowdown) or stays
    still while the body sways (come: a stand-in label), at 10 or 20 fps."""
    rng = np.random.default_rng(seed)
    rows, pose = [], {}
    for number in range(1, n_subjects + 1):
        subject = f"S{number}"
        fps = 10.0 if number % 2 else 20.0
        times = np.arange(int(seconds * fps)) / fps
        for gesture in ("greeting", "slowdown", "come"):
            for repetition in (1, 2, 3):
                clip_id = f"{subject}-dynamic-{gesture}_{repetition}_4m"
                frames = []
                phase = rng.uniform(0, 2 * np.pi)
                for t in times:
                    frame = standing_pose(rng, arm="left", scale=0.15)
                    swing = 0.5 * 0.15 * np.sin(2 * np.pi * 1.5 * t + phase)
                    if gesture == "greeting":
                        frame[[15, 17, 19, 21], 0] += swing
                    elif gesture == "slowdown":
                        frame[[15, 17, 19, 21], 1] += swing
                    else:
                        frame[:, 0] += 0.2 * swing
                    frames.append(frame)
                pose[clip_id] = np.stack(frames)
                rows.append({"clip_id": clip_id, "subject": subject, "gesture": gesture, "kind": "dynamic",
                             "repetition": repetition, "distance_m": 4, "framing": "full",
                             "source": f"{clip_id}.avi", "n_frames": len(times), "fps": fps})
    return GestureDataset(manifest=pd.DataFrame(rows, columns=list(MANIFEST_COLUMNS)), pose=pose,
                          info={"source": "synthetic"})


@pytest.fixture(scope="session")
def pose_factory():  # type: ignore[no-untyped-def]
    """The :func:`standing_pose` helper (tests cannot import conftest modules by name)."""
    return standing_pose


@pytest.fixture(scope="session")
def static_dataset() -> GestureDataset:
    return synthetic_static_dataset()


@pytest.fixture(scope="session")
def five_subject_static_dataset() -> GestureDataset:
    return synthetic_static_dataset(n_subjects=5)


@pytest.fixture(scope="session")
def static_dataset_with_hands(static_dataset: GestureDataset) -> GestureDataset:
    return with_hands(static_dataset)


@pytest.fixture(scope="session")
def dynamic_dataset() -> GestureDataset:
    return synthetic_dynamic_dataset()
