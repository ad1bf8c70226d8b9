"""Learning curve of a preset: leave-one-subject-out macro-F1 when each fold trains on only k of the
other subjects (k = 3 .. all), several random draws of the k subjects; prints one JSON line.

It answers "would more people help?": a curve still climbing at k = 7 says that the score is limited
by how few people the data has, not by the model. The held-out subject of a fold is never among its k
training subjects, and the epochs are still chosen on the training subjects only.

Needs an imported dataset (``make model``). Takes about 10 minutes per task on two cores with the
default draws.

Run: .venv/bin/python benchmarks/gesture_learning_curve.py [--task dynamic] [--draws 2] [--data data/datasets/iri]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from _gesture_data import imported_dataset  # benchmarks/_gesture_data.py: the script folder is on sys.path

from gesture_model.evaluate import loso


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/datasets/iri"))
    parser.add_argument("--task", default="dynamic", choices=("static", "dynamic"))
    parser.add_argument("--preset", default="best", choices=("paper", "best"))
    parser.add_argument("--sizes", default="", help="comma-separated k (default: 3, 5 and all others)")
    parser.add_argument("--draws", type=int, default=2, help="random draws of the k subjects (seeds 0..)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    dataset = imported_dataset(args.data)
    others = len(dataset.select(kind=args.task).subjects()) - 1
    sizes = [int(k) for k in args.sizes.split(",") if k] or sorted({3, 5, others})
    started = time.perf_counter()
    points = []
    for k in sizes:
        scores = []
        for draw in range(args.draws if k < others else 1):  # with every other subject, a draw changes nothing
            metrics = loso(dataset, args.task, args.preset, seed=draw, workers=args.workers,
                           train_subjects_per_fold=k if k < others else None)
            scores.append(metrics["macro_f1"])
        points.append({"train_subjects": k, "macro_f1": [round(s, 4) for s in scores],
                       "mean": round(float(np.mean(scores)), 4)})
    print(json.dumps({"benchmark": "gesture_learning_curve", "task": args.task, "preset": args.preset,
                      "points": points, "seconds": round(time.perf_counter() - started, 1)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
