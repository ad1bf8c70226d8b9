"""Shared by tests/live and tests/e2e/test_live*.py: a tiny static checkpoint trained from the real
dataset (a few seconds), the dataset's location (skipping when absent), and a video camera that
classifies the same frames however loaded the machine is."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import pytest
from support import datasets_root

from study_app.live.sources import Frame, VideoFileSource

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


class EveryFrameVideo(VideoFileSource):
    """A clip played as the camera that never gets ahead of the pipeline: each frame is offered once the
    previous one was taken. A loaded machine then changes how long the clip takes, never which frames
    are classified (a real camera's latest-frame-wins drops, timed by the wall clock, would).

    `clock="clip"` stamps frames with the clip's own time, so the predictor's time window holds the
    same frames however slowly a busy machine processes them. `clock="wall"` stamps each frame when it
    is offered, as a camera that queues instead of dropping would: the frames' times then agree with
    the server's own (a suggestion, the wizard's decision, a command), which the export and the review
    page match frames to; only this clock can `loop`."""

    def __init__(self, path: str | Path, *, clock: str = "clip", loop: bool = False) -> None:
        if clock not in ("clip", "wall"):
            raise ValueError(f"clock is 'clip' or 'wall', not {clock!r}")
        if loop and clock == "clip":
            raise ValueError("a looping clip has no single clip time: loop with clock='wall'")
        super().__init__(path, loop=loop)
        self.clock = clock
        self._start_ns: int | None = None

    def _push(self, *, source_time_s: float | None = None, **frame: Any) -> Frame:
        while not self.slot.wait_empty(0.5) and not self._stop.is_set():
            pass
        if self.clock == "wall":
            return super()._push(source_time_s=source_time_s, **frame)
        assert source_time_s is not None, "a video file's frames carry their time in the clip"
        if self._start_ns is None:
            self._start_ns = time.monotonic_ns()
        self._seq += 1
        stamped = Frame(self._seq, self._start_ns + round(source_time_s * 1e9), source_time_s=source_time_s, **frame)
        self.slot.put(stamped)
        return stamped
