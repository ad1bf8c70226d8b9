"""The dataset format and its importers (synthetic arrays, and the real upstream data when present)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gesture_model.datasets import GestureDataset, extract_videos, import_iri


def test_save_and_load_round_trip(tmp_path: Path, static_dataset: GestureDataset) -> None:
    dataset = static_dataset.select(subjects=["S1", "S2"])
    clip_id = dataset.manifest["clip_id"].iloc[0]
    dataset.hands = {clip_id: np.full((6, 2, 21, 3), np.nan, np.float32)}
    dataset.hands_detected = {clip_id: np.zeros((6, 2), bool)}
    dataset.save(tmp_path / "ds")
    info = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert info["format"] == "gesture-model-dataset" and info["n_clips"] == len(dataset)
    loaded = GestureDataset.load(tmp_path / "ds")
    assert loaded.subjects() == ["S1", "S2"]
    assert list(loaded.manifest.columns[:3]) == ["clip_id", "subject", "gesture"]
    for clip in dataset.clips():
        np.testing.assert_array_equal(loaded.clip(clip.clip_id).pose, clip.pose)
    assert np.isnan(loaded.clip(clip_id).hands).all()


def test_selection_and_validation(static_dataset: GestureDataset) -> None:
    assert static_dataset.select(kind="dynamic").manifest.empty
    assert static_dataset.select(subjects=["S3"]).subjects() == ["S3"]
    with pytest.raises(ValueError, match=r"subjects \['S9'\] are not in the dataset"):
        static_dataset.select(subjects=["S9"])
    with pytest.raises(ValueError, match="kind must be"):
        static_dataset.select(kind="both")
    broken = static_dataset.manifest.copy()
    with pytest.raises(ValueError, match="no pose array"):
        GestureDataset(manifest=broken, pose={})
    clip = static_dataset.clips()[0]
    assert clip.timestamps[1] == pytest.approx(0.1)  # 10 fps


def test_loading_something_else_says_how_to_make_a_dataset(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="gesture-model import-iri"):
        GestureDataset.load(tmp_path)


def test_import_refuses_a_folder_without_subjects(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no subject folders"):
        import_iri(tmp_path, tmp_path / "out", hands="no", progress=False)


@pytest.mark.dataset
def test_import_of_one_real_subject_without_hands(tmp_path: Path, iri_root: Path) -> None:
    dataset = import_iri(iri_root, tmp_path / "iri", hands="no", subjects=["S2"], progress=False)
    manifest = dataset.manifest
    assert len(manifest) == 45 and set(manifest["kind"]) == {"static", "dynamic"}
    assert manifest.groupby("kind").size().to_dict() == {"dynamic": 21, "static": 24}
    row = manifest[manifest["clip_id"] == "S2-static-left_2_4m_full"].iloc[0]
    assert (row["gesture"], row["distance_m"], row["framing"], row["fps"]) == ("left", 4, "full", 20.0)
    import cv2

    capture = cv2.VideoCapture(str(iri_root / "S2" / "videos" / "left_2_4m_full.avi"))
    frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    capture.release()
    assert row["n_frames"] == frames  # the duplicated first row is dropped: one pose per video frame
    assert not dataset.has_hands
    assert GestureDataset.load(tmp_path / "iri").clip("S2-static-left_2_4m_full").pose.shape == (frames, 33, 4)


@pytest.mark.dataset
def test_import_with_hands_extracts_the_last_frames_and_reuses_them(
    tmp_path: Path, iri_root: Path, needs_mediapipe: None
) -> None:
    out = tmp_path / "iri"
    dataset = import_iri(iri_root, out, hands="yes", hand_frames=2, dynamic_hands=False, subjects=["S6"],
                         workers=2, progress=False)
    assert dataset.info["hands"] == {"static": {"mode": "still", "last_frames": 2}}
    clip = dataset.clip("S6-static-stop_1_1m_upper")
    assert clip.hands is not None and clip.hands_detected is not None
    assert np.isnan(clip.hands[:-2]).all() and not clip.hands_detected[:-2].any()
    assert clip.hands_detected[-2:].any()  # at 1 m the raised hand is found
    assert "S6-dynamic-no_1_1m_upper" not in dataset.hands
    # A second import into the same folder reuses the cached hands (marked here) instead of re-running.
    marked = dataset.hands["S6-static-stop_1_1m_upper"].copy()
    marked[-1] = 0.123
    dataset.hands["S6-static-stop_1_1m_upper"] = marked
    dataset.save(out)
    again = import_iri(iri_root, out, hands="yes", hand_frames=2, dynamic_hands=False, subjects=["S6"],
                       progress=False)
    assert np.all(again.hands["S6-static-stop_1_1m_upper"][-1] == np.float32(0.123))


@pytest.mark.dataset
def test_extract_a_folder_of_labelled_videos(tmp_path: Path, iri_root: Path, needs_mediapipe: None) -> None:
    videos = tmp_path / "videos" / "S6"
    videos.mkdir(parents=True)
    source = iri_root / "S6" / "videos" / "yes_2_4m_full.avi"
    (videos / source.name).symlink_to(source)
    dataset = extract_videos(tmp_path / "videos", tmp_path / "out", hands=False, progress=False)
    row = dataset.manifest.iloc[0]
    assert (row["subject"], row["gesture"], row["kind"], row["distance_m"]) == ("S6", "yes", "static", 4)
    extracted = dataset.clip(row["clip_id"]).pose
    stored = import_iri(iri_root, tmp_path / "iri", hands="no", subjects=["S6"], progress=False).clip(
        "S6-static-yes_2_4m_full").pose
    assert extracted.shape == stored.shape
    # MediaPipe Pose on the video reproduces the landmarks the authors stored.
    assert np.abs(extracted[:, :25, :2] - stored[:, :25, :2]).mean() < 0.02


def test_a_shrunk_frame_keeps_its_size_and_puts_the_picture_in_the_middle() -> None:
    from gesture_model.landmarks import shrink_frame

    frame = np.full((48, 64, 3), 10, np.uint8)
    frame[:24, :32] = 250  # the top-left quarter bright: the median colour stays 10
    small = shrink_frame(frame, 0.5)
    assert small.shape == frame.shape and small.dtype == np.uint8
    assert (small[12:24, 16:32] == 250).all()  # the bright quarter, halved, sits a quarter in
    assert (small[:12] == 10).all() and (small[:, :16] == 10).all() and (small[24:36, 32:48] == 10).all()
    assert shrink_frame(frame, 1.0) is frame
    for scale in (0.0, 1.5):
        with pytest.raises(ValueError, match="scale"):
            shrink_frame(frame, scale)


@pytest.mark.dataset
def test_imitated_clips_keep_their_person_and_say_what_they_were_made_from(
    tmp_path: Path, iri_root: Path, needs_mediapipe: None
) -> None:
    from gesture_model.datasets import imitate_distance

    source = tmp_path / "iri" / "S6"  # one static clip filmed at 4 m and one at 1 m, as the upstream layout has them
    for folder, suffix in (("3Djoints", ".npy"), ("videos", ".avi")):
        (source / folder).mkdir(parents=True)
        for stem in ("stop_2_4m_full", "stop_1_1m_upper"):
            (source / folder / f"{stem}{suffix}").symlink_to(iri_root / "S6" / folder / f"{stem}{suffix}")
    dataset = imitate_distance(tmp_path / "iri", tmp_path / "out", hand_frames=3, workers=1, progress=False)
    assert GestureDataset.load(tmp_path / "out").manifest.equals(dataset.manifest)
    assert dataset.info["imitated"] == {"from_m": 4, "to_m": 6, "shrink": pytest.approx(4 / 6), "left_out": 0}
    row = dataset.manifest.iloc[0]
    assert len(dataset) == 1  # the 1 m clip shows the upper body only: not a 6 m picture
    assert (row["clip_id"], row["subject"], row["gesture"], row["distance_m"], row["n_frames"]) == (
        "S6-static-stop_2_4m_full~6m", "S6", "stop", 6, 3)
    assert "shrunk" in row["source"] and "4 m as 6 m" in row["source"]
    clip = dataset.clip(row["clip_id"])
    assert clip.pose.shape == (3, 33, 4) and clip.hands is not None and clip.hands.shape == (3, 2, 21, 3)
    assert clip.hands_detected is not None and clip.hands_detected.any()  # the raised hand, a third smaller
    with pytest.raises(ValueError, match="no videos filmed at 5 m"):
        imitate_distance(tmp_path / "iri", tmp_path / "none", from_m=5, to_m=6, progress=False)
    with pytest.raises(ValueError, match="shrink factor"):
        imitate_distance(tmp_path / "iri", tmp_path / "none", from_m=6, to_m=4, progress=False)
