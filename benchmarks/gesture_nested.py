"""The frozen presets on people never seen, over seeds: nested leave-one-subject-out.

Each outer fold holds one subject out and trains the preset on the others exactly as ``gesture-model
train`` does: the preset's choices (features, architecture, ensemble size, ``no_gesture`` examples,
augmentation) are fixed, and everything chosen from data (the number of epochs, the temperature, the
"no gesture" threshold, the stop guard) is chosen on inner folds of the training subjects only. The
presets are frozen (``gesture_model.presets``): none of them was changed after these runs.

Per task and preset: macro-F1 and accuracy per seed with their mean, standard deviation and range, the
per-class F1 of stop and yes (static), accuracy and macro-F1 per camera distance, and the LOSO time.
Dynamic presets also get: the held-out clips as a camera at 10, 15, 20 and 30 fps would deliver them
(``--fps``; the models work on a 10 Hz time base, so the frame rate should not matter), and how often
real gesture clips and held poses (the held-out subject's static clips) are answered ``no_gesture``.

Progress lines, then one JSON line. ``--save PATH`` writes every held-out prediction (JSON; derived from the dataset: keep it outside
the repo) for ``benchmarks/gesture_calibration.py --from PATH``. Takes about 20 minutes for both
tasks, both presets and seeds 0-2 on two cores. Needs an imported dataset with hands (``make model``).

Run: .venv/bin/python benchmarks/gesture_nested.py [--task both] [--presets paper,best] [--seeds 0,1,2]
     [--save /tmp/gesture_runs.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from _gesture_data import imported_dataset, save_runs  # benchmarks/_gesture_data.py

from gesture_model.evaluate import loso, metrics_from_predictions
from gesture_model.predict import NO_GESTURE
from gesture_model.presets import get_preset

FPS = (10.0, 15.0, 20.0, 30.0)


def spread(values: list[float]) -> dict[str, Any]:
    """Mean, sample standard deviation and range of per-seed scores."""
    array = np.asarray(values, dtype=float)
    return {"values": [round(v, 4) for v in values], "mean": round(float(array.mean()), 4),
            "sd": round(float(array.std(ddof=1)), 4) if len(array) > 1 else 0.0,
            "min": round(float(array.min()), 4), "max": round(float(array.max()), 4)}


def answered_no_gesture(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Shares of clips answered no_gesture: by the model's own class, and live (that, or a confidence
    under the checkpoint's threshold: the console then shows nothing)."""
    own = [r["predicted"] == NO_GESTURE for r in rows]
    live = [r["predicted"] == NO_GESTURE or not r["accepted"] for r in rows]
    return {"own_class": float(np.mean(own)), "live": float(np.mean(live))}


def summarise(runs: list[dict[str, Any]], labels: tuple[str, ...]) -> dict[str, Any]:
    summary: dict[str, Any] = {
        "macro_f1": spread([r["macro_f1"] for r in runs]),
        "accuracy": spread([r["accuracy"] for r in runs]),
        "loso_seconds": [round(r["seconds"], 1) for r in runs],
    }
    for label in ("stop", "yes"):
        if label in runs[0]["per_class"]:
            summary[f"{label}_f1"] = spread([r["per_class"][label]["f1"] for r in runs])
    summary["by_distance"] = {
        distance: {key: spread([r["by_distance"][distance][key] for r in runs]) for key in ("accuracy", "macro_f1")}
        for distance in runs[0]["by_distance"]}
    by_fps = {rate: [] for rate in runs[0]["folds"][0].get("by_fps", {})}
    for rate in by_fps:
        for run in runs:
            rows = [row for fold in run["folds"] for row in fold["by_fps"][rate]]
            scored = metrics_from_predictions(rows, labels)
            by_fps[rate].append((scored["macro_f1"], scored["accuracy"], answered_no_gesture(rows)["live"]))
    if by_fps:
        summary["by_fps"] = {f"{float(rate):g}": {"macro_f1": spread([m for m, _, _ in scores]),
                                                  "accuracy": spread([a for _, a, _ in scores]),
                                                  "no_gesture_live": spread([n for _, _, n in scores])}
                             for rate, scores in by_fps.items()}
    if NO_GESTURE in labels:
        gesture = [answered_no_gesture(r["predictions"]) for r in runs]
        held = [answered_no_gesture([row for f in r["folds"] for row in f.get("held_poses", [])]) for r in runs]
        summary["no_gesture_on_gesture_clips"] = {k: spread([g[k] for g in gesture]) for k in ("own_class", "live")}
        if all(r["folds"][0].get("held_poses") for r in runs):
            summary["no_gesture_on_held_poses"] = {k: spread([h[k] for h in held]) for k in ("own_class", "live")}
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/datasets/iri"))
    parser.add_argument("--task", default="both", choices=("static", "dynamic", "both"))
    parser.add_argument("--presets", default="paper,best")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--fps", default=",".join(f"{f:g}" for f in FPS), help="dynamic: held-out clips at these rates")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--save", type=Path, help="write every held-out prediction here (JSON, outside the repo)")
    args = parser.parse_args()
    dataset = imported_dataset(args.data)
    tasks = ("static", "dynamic") if args.task == "both" else (args.task,)
    presets = [p for p in args.presets.split(",") if p]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    fps = tuple(float(f) for f in args.fps.split(",") if f)
    started = time.perf_counter()
    result: dict[str, Any] = {"benchmark": "gesture_nested", "protocol": "nested leave-one-subject-out, frozen presets",
                              "seeds": seeds}
    saved = []
    for task in tasks:
        for name in presets:
            preset = get_preset(task, name)
            runs = [loso(dataset, task, preset, seed=seed, workers=args.workers,
                         test_fps=fps if task == "dynamic" else (), held_poses=task == "dynamic")
                    for seed in seeds]
            result[f"{task}/{name}"] = summarise(runs, preset.labels)
            saved += runs
            if args.save is not None:  # after each preset: the calibration benchmark can start on it
                save_runs(saved, args.save)
            print(json.dumps({"progress": f"{task}/{name}", **result[f"{task}/{name}"]["macro_f1"]}), flush=True)
    result["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
