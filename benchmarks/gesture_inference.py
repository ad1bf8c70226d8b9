"""Static gesture model inference on one core: single-sample latency and batch throughput; one JSON line.

Single sample: ``GesturePredictor.predict`` on one frame's pose (33, 4) plus both hands, end to end
(features, the three-network ensemble, temperature, threshold, the Prediction), median over many calls.
Batch: ``predict_proba_batch`` on prepared feature rows, and the same including feature computation.
Uses ``--checkpoint`` (default data/models/static.pt); without one, an untrained network of the ``best``
preset's shape (latency does not depend on the weights). Target: under 50 us per sample.

Run: .venv/bin/python benchmarks/gesture_inference.py [--checkpoint data/models/static.pt]
"""

from __future__ import annotations

import os

for _variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")  # one core: set before NumPy and PyTorch start their pools

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from gesture_model.checkpoint import build_checkpoint  # noqa: E402
from gesture_model.features import frame_features  # noqa: E402
from gesture_model.models import build_ensemble, config_from_dict, config_to_dict  # noqa: E402
from gesture_model.predict import GesturePredictor  # noqa: E402
from gesture_model.presets import get_preset  # noqa: E402

TARGET_US = 50.0


def untrained_predictor() -> GesturePredictor:
    preset = get_preset("static", "best")
    config = config_from_dict("mlp", {**preset.model, "input_dim": preset.features.per_frame_dim,
                                     "n_classes": len(preset.labels)})
    model = build_ensemble("mlp", config, preset.train.ensemble)
    checkpoint = build_checkpoint(task="static", preset="best", labels=list(preset.labels),
                                  feature_spec=preset.features, architecture="mlp",
                                  model_config=config_to_dict(config), model=model, temperature=1.0,
                                  threshold=0.5, training_subjects=[], metrics={})
    return GesturePredictor(checkpoint)


def sample_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pose = np.zeros((33, 4), np.float32)
    pose[:, :2] = rng.uniform(0.3, 0.7, (33, 2))
    pose[:, 3] = 1.0
    hands = rng.uniform(0.3, 0.7, (2, 21, 3)).astype(np.float32)
    return pose, hands, np.array([True, False])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="data/models/static.pt")
    parser.add_argument("--calls", type=int, default=20_000)
    parser.add_argument("--batch", type=int, default=4096)
    args = parser.parse_args()
    torch.set_num_threads(1)
    path = Path(args.checkpoint)
    predictor = GesturePredictor.from_checkpoint(path) if path.is_file() else untrained_predictor()
    rng = np.random.default_rng(0)
    pose, hands, detected = sample_frame(rng)
    for _ in range(500):  # warm-up
        predictor.predict(pose, hands=hands, hands_detected=detected)
    timings = np.empty(args.calls)
    for index in range(args.calls):
        started = time.perf_counter_ns()
        predictor.predict(pose, hands=hands, hands_detected=detected)
        timings[index] = time.perf_counter_ns() - started
    single_us = float(np.median(timings) / 1e3)

    poses = np.stack([sample_frame(rng)[0] for _ in range(args.batch)])
    batch_hands = rng.uniform(0.3, 0.7, (args.batch, 2, 21, 3)).astype(np.float32)
    batch_flags = np.ones((args.batch, 2), bool)
    features = frame_features(poses, predictor.spec, batch_hands, batch_flags)
    best_model = best_total = float("inf")
    for _ in range(5):
        started = time.perf_counter()
        predictor.predict_proba_batch(features)
        best_model = min(best_model, time.perf_counter() - started)
        started = time.perf_counter()
        predictor.predict_proba_batch(frame_features(poses, predictor.spec, batch_hands, batch_flags))
        best_total = min(best_total, time.perf_counter() - started)
    print(json.dumps({
        "benchmark": "gesture_static_inference",
        "checkpoint": str(path) if path.is_file() else "untrained best-preset network",
        "ensemble": len(predictor.model.members),
        "input_dim": predictor.spec.per_frame_dim,
        "threads": 1,
        "single_sample_us": round(single_us, 1),
        "single_sample_p90_us": round(float(np.percentile(timings, 90) / 1e3), 1),
        "target_us": TARGET_US,
        "meets_target": single_us < TARGET_US,
        "batch_size": args.batch,
        "batch_samples_per_s": round(args.batch / best_model),
        "batch_samples_per_s_with_features": round(args.batch / best_total),
    }))


if __name__ == "__main__":
    main()
