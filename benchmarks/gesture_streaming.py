"""The streaming predictor on people it has never seen; prints one JSON line.

Trains the static and dynamic ``best`` models on S1-S6 (nested selection inside, as always), then plays
the stored landmarks (and hands) of every S7 and S8 clip, frame by frame at the clip's own frame rate,
through ``StreamingPredictor``. Reports the per-frame update time, how often the dynamic window's
answer is right on dynamic clips, how often the dynamic model stays silent ("no gesture") on the static
clips (people holding a pose), and the static model's answer at the end of each static clip.

Run: .venv/bin/python benchmarks/gesture_streaming.py [--data data/datasets/iri]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _gesture_data import imported_dataset  # benchmarks/_gesture_data.py: the script folder is on sys.path

from gesture_model.datasets import Clip
from gesture_model.predict import NO_GESTURE, GesturePredictor, StreamingPredictor
from gesture_model.presets import get_preset
from gesture_model.train import train_model

TRAIN = ["S1", "S2", "S3", "S4", "S5", "S6"]
TEST = ["S7", "S8"]


def play(stream: StreamingPredictor, clip: Clip) -> tuple[list[object], list[float]]:
    stream.reset()
    updates, seconds = [], []
    for index, timestamp in enumerate(clip.timestamps):
        hands = None if clip.hands is None else np.nan_to_num(clip.hands[index])
        flags = None if clip.hands_detected is None else clip.hands_detected[index] & np.isfinite(
            clip.hands[index]).all(axis=(-1, -2))
        started = time.perf_counter()
        updates.append(stream.update(float(timestamp), clip.pose[index], hands=hands, hands_detected=flags))
        seconds.append(time.perf_counter() - started)
    return updates, seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/datasets/iri"))
    parser.add_argument("--static-as-none", type=int, default=None,
                        help="static clips per subject the dynamic model learns as no_gesture (default: the preset's)")
    args = parser.parse_args()
    dataset = imported_dataset(args.data)
    static = GesturePredictor(train_model(dataset, "static", "best", subjects=TRAIN).to_checkpoint())
    dynamic_preset = get_preset("dynamic", "best")
    if args.static_as_none is not None:
        dynamic_preset = replace(dynamic_preset, train=replace(dynamic_preset.train, static_as_none=args.static_as_none))
    dynamic = GesturePredictor(train_model(dataset, "dynamic", dynamic_preset, subjects=TRAIN).to_checkpoint())
    stream = StreamingPredictor(static=static, dynamic=dynamic)
    held_out = dataset.select(subjects=TEST)
    timings: list[float] = []
    dynamic_right = dynamic_windows = silent_on_static = windows_on_static = static_right = static_clips = 0
    for clip in held_out.clips():
        updates, seconds = play(stream, clip)
        timings += seconds
        answers = [u.dynamic for u in updates if u.dynamic is not None]  # type: ignore[attr-defined]
        if clip.meta["kind"] == "dynamic":
            dynamic_windows += len(answers)
            dynamic_right += sum(a.label == clip.gesture for a in answers)
        else:
            windows_on_static += len(answers)
            silent_on_static += sum(a.label == NO_GESTURE for a in answers)
            static_clips += 1
            static_right += updates[-1].static.label == clip.gesture  # type: ignore[attr-defined]
    print(json.dumps({
        "benchmark": "gesture_streaming",
        "train_subjects": TRAIN,
        "dynamic_static_as_none": dynamic_preset.train.static_as_none,
        "test_subjects": TEST,
        "frames": len(timings),
        "update_median_us": round(float(np.median(timings)) * 1e6, 1),
        "update_p99_us": round(float(np.percentile(timings, 99)) * 1e6, 1),
        "dynamic_windows": dynamic_windows,
        "dynamic_window_accuracy": round(dynamic_right / max(dynamic_windows, 1), 3),
        "windows_on_static_clips": windows_on_static,
        "no_gesture_share_on_static_clips": round(silent_on_static / max(windows_on_static, 1), 3),
        "static_clip_accuracy_at_last_frame": round(static_right / max(static_clips, 1), 3),
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
