"""Would MediaPipe's world landmarks (metres, hip-centred) help the dynamic model? Prints one JSON line.

Runs MediaPipe Pose in tracking mode on every dynamic video (the model the stored landmarks come
from) to get each frame's world landmarks, then the dynamic ``best`` preset's leave-one-subject-out
(nested, as everywhere) three ways: on the stored image landmarks as usual; with the world landmarks
in their place; and with the image x, y but the world depth (rescaled per clip to the image's
shoulder width) instead of the image z. Hand landmarks stay as they are. About 10 minutes of
extraction plus three LOSO runs on two cores.

Needs ../shared/datasets (the videos), the pose extra and an imported dataset (``make model``).

Run: .venv/bin/python benchmarks/gesture_world_landmarks.py [--data data/datasets/iri] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from _gesture_data import imported_dataset  # benchmarks/_gesture_data.py: the script folder is on sys.path

from gesture_model.datasets import GestureDataset
from gesture_model.evaluate import loso
from gesture_model.features import LEFT_SHOULDER, RIGHT_SHOULDER

REPO = Path(__file__).resolve().parents[1]
SOURCE = Path(os.environ.get("STUDY_APP_DATASETS", REPO.parent / "shared" / "datasets")) / "BodyGestureDataset"


def world_of_video(job: tuple[str, str]) -> tuple[str, np.ndarray]:
    """(clip_id, (T, 33, 3) world landmarks, NaN where nobody was found)."""
    from gesture_model.landmarks import LandmarkExtractor, iter_video_frames

    clip_id, video = job
    frames = []
    with LandmarkExtractor(mode="tracking") as extractor:
        for _timestamp, rgb in iter_video_frames(video):
            world = extractor.process(rgb).world
            frames.append(np.full((33, 3), np.nan, np.float32) if world is None else world)
    return clip_id, np.stack(frames)


def with_world(dataset: GestureDataset, worlds: dict[str, np.ndarray], depth_only: bool) -> GestureDataset:
    """A copy of ``dataset`` whose dynamic poses carry world coordinates (x, y, z or only z)."""
    width, height = dataset.info.get("image_size", (640, 480))
    aspect = width / height  # the feature code puts x and z in units of y: undo that for metric values
    pose = dict(dataset.pose)
    for clip_id, world in worlds.items():
        image = pose[clip_id]
        if len(world) != len(image):
            raise ValueError(f"{clip_id}: {len(world)} video frames but {len(image)} stored landmarks")
        world = np.where(np.isfinite(world), world, 0.0)
        new = image.copy()
        if depth_only:
            image_width = np.abs(image[:, LEFT_SHOULDER, 0] - image[:, RIGHT_SHOULDER, 0]).mean()
            world_width = np.abs(world[:, LEFT_SHOULDER, 0] - world[:, RIGHT_SHOULDER, 0]).mean()
            new[..., 2] = world[..., 2] * image_width / max(world_width, 1e-6)
        else:
            new[..., 0] = world[..., 0] / aspect
            new[..., 1] = world[..., 1]
            new[..., 2] = world[..., 2] / aspect
        pose[clip_id] = new.astype(np.float32)
    return GestureDataset(manifest=dataset.manifest, pose=pose, hands=dataset.hands,
                          hands_detected=dataset.hands_detected, info=dataset.info)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/datasets/iri"))
    parser.add_argument("--source", type=Path, default=SOURCE, help="the BodyGestureDataset folder (videos)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    dataset = imported_dataset(args.data)
    dynamic = dataset.manifest[dataset.manifest["kind"] == "dynamic"]
    jobs = [(row.clip_id, str(args.source / row.subject / "dynamic_videos" / f"{Path(row.source).stem}.avi"))
            for row in dynamic.itertuples()]
    missing = [video for _clip, video in jobs if not Path(video).is_file()]
    if missing:
        print(f"the dynamic videos are needed; missing {missing[:3]}", file=sys.stderr)
        return 2
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        worlds = dict(pool.map(world_of_video, jobs))
    extraction_s = time.perf_counter() - started
    variants = {"image_landmarks": dataset, "world_landmarks": with_world(dataset, worlds, depth_only=False),
                "image_xy_world_depth": with_world(dataset, worlds, depth_only=True)}
    result: dict[str, object] = {"benchmark": "gesture_world_landmarks", "task": "dynamic", "preset": "best",
                                 "seed": args.seed, "clips": len(jobs), "extraction_seconds": round(extraction_s, 1)}
    for name, data in variants.items():
        metrics = loso(data, "dynamic", "best", seed=args.seed, workers=args.workers)
        result[name] = {"accuracy": round(metrics["accuracy"], 4), "macro_f1": round(metrics["macro_f1"], 4)}
    result["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
