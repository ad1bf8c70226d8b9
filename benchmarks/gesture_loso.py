"""Full leave-one-subject-out training time of a preset (every fold with its nested epoch selection,
calibration and ensemble); prints one JSON line with the time and the pooled scores.

Needs an imported dataset (``gesture-model import-iri ../shared/datasets/BodyGestureDataset
data/datasets/iri``, or ``make model``). Folds run in ``--workers`` processes (default: both cores).
Target: under 2 minutes for the static ``best`` preset.

Run: .venv/bin/python benchmarks/gesture_loso.py [--task static] [--preset best] [--data data/datasets/iri]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from _gesture_data import imported_dataset  # benchmarks/_gesture_data.py: the script folder is on sys.path

from gesture_model.evaluate import loso

TARGET_SECONDS = 120.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/datasets/iri"))
    parser.add_argument("--task", default="static", choices=("static", "dynamic"))
    parser.add_argument("--preset", default="best", choices=("paper", "best"))
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    dataset = imported_dataset(args.data)
    started = time.perf_counter()
    metrics = loso(dataset, args.task, args.preset, seed=args.seed, workers=args.workers)
    seconds = time.perf_counter() - started
    print(json.dumps({
        "benchmark": "gesture_loso_training",
        "task": args.task,
        "preset": args.preset,
        "folds": len(metrics["folds"]),
        "workers": args.workers,
        "seconds": round(seconds, 1),
        "target_seconds": TARGET_SECONDS,
        "meets_target": seconds < TARGET_SECONDS,
        "accuracy": round(metrics["accuracy"], 4),
        "macro_f1": round(metrics["macro_f1"], 4),
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
