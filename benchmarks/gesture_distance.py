"""Distance: what 4 and 6 m do to the landmarks, and whether imitating 6 m in training helps (nested).

``--measure``: on the held poses of all subjects (the last 12 frames of every static clip), the
frame-to-frame noise of each landmark group per camera distance, in the features' units (pose:
shoulder widths about the mid-shoulder point; hands: relative to their wrist, in hand sizes), and the
share of frames each hand is found in (held poses; dynamic clips after short gaps are bridged).

Otherwise: nested leave-one-subject-out of the `best` presets with the distance augmentation's strength
chosen on inner folds. Every outer fold trains the preset twice on its seven training subjects, without
the augmentation (strength 0) and with it (``--strength``; the noise and the miss rate measured on
those seven subjects' held poses only), each with its own inner-fold selection of epochs; the nested
choice is the one whose inner folds scored the higher smoothed validation accuracy (a tie keeps it
off), exactly what ``TrainConfig.distance_choices=(0, strength)`` does inside ``train_model``. The
held-out subject only scores: the chosen model (the nested figure), and, for comparison on the same
folds and seeds, each of the two always. Runs go seed by seed, alternating tasks, one JSON progress
line each, so a stopped run still leaves whole seeds; the last line summarises
(``gesture_nested.summarise``). ``--no-hands``: the presets without hand landmarks (when only static
clips have hands extracted: ``import-iri --no-dynamic-hands``).

``--imitated DIR`` (repeatable): instead of the augmentation, clips made from the upstream videos by
``gesture-model imitate-distance`` (the 4 m videos shrunk to look like 6 m, or ``--to-m 4``: the same
videos through MediaPipe unshrunk, the control for "more clips of the same people"). Every outer fold
trains the preset on its training subjects' real clips alone ("off") and with each set's clips of the
same training subjects added (never the held-out subject's copies: they keep its subject name); the
held-out subject's real clips alone are scored.

Run: nice -n 10 .venv/bin/python benchmarks/gesture_distance.py --measure
     nice -n 10 .venv/bin/python benchmarks/gesture_distance.py [--task both] [--seeds 0,1,2]
         [--strength 1] [--no-hands] [--save /tmp/gesture_distance_runs.json]
     nice -n 10 .venv/bin/python benchmarks/gesture_distance.py --imitated data/datasets/iri-6m-shrunk
         [--imitated data/datasets/iri-4m-again]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas as pd
import torch
from _gesture_data import imported_dataset, save_runs  # benchmarks/_gesture_data.py
from gesture_nested import summarise  # benchmarks/gesture_nested.py

from gesture_model.augmentation import measure_distance
from gesture_model.datasets import GestureDataset
from gesture_model.evaluate import metrics_from_predictions, predict_clips
from gesture_model.presets import Preset, get_preset
from gesture_model.train import train_model


def measure(dataset: Any) -> dict[str, Any]:
    static = dataset.select(kind="static").clips()
    dynamic = dataset.select(kind="dynamic").clips()
    spec = get_preset("dynamic", "best").features
    return {"benchmark": "gesture_distance_measure", "held_frames": 12,
            "by_distance": measure_distance(static, dynamic, spec=spec, hand_gap_s=spec.hand_gap_s).to_dict()}


VARIANTS = ("off", "on", "nested")


def _fold(job: tuple[Any, str, Preset, str, list[str], int, float]) -> dict[str, Any]:
    """One outer fold: the preset trained without and with the augmentation on the training subjects,
    the held-out subject predicted by both; the nested choice from the two inner selections."""
    dataset, task, preset, held_out, train_subjects, seed, strength = job
    torch.set_num_threads(1)
    started = time.perf_counter()
    test_clips = dataset.select(kind=task, subjects=[held_out]).clips()
    out: dict[str, Any] = {"subject": held_out}
    inner = {}
    for name, value in (("off", 0.0), ("on", strength)):
        chosen = replace(preset, train=replace(preset.train, distance_strength=value, distance_choices=()))
        trained = train_model(dataset, task, chosen, subjects=train_subjects, seed=seed)
        selection = trained.metrics["distance_selection"][0]
        inner[name] = selection
        out[name] = predict_clips(trained, test_clips)
        out[f"{name}_epochs"] = trained.metrics["epochs"]
        out["distance_stats"] = trained.metrics["distance_stats"] or out.get("distance_stats", {})
    # The choice train_model makes with distance_choices=(0, strength): higher inner score, tie -> off.
    on_wins = inner["on"]["val_accuracy_smoothed"] > inner["off"]["val_accuracy_smoothed"]
    out["nested"] = out["on" if on_wins else "off"]
    out["chosen_strength"] = strength if on_wins else 0.0
    out["inner"] = inner
    out["seconds"] = time.perf_counter() - started
    return out


def with_clips(dataset: GestureDataset, extra: GestureDataset) -> GestureDataset:
    """``dataset`` with ``extra``'s clips added under their own subjects (an imitated clip belongs to
    the person filmed: leave-subject-out never trains on a copy of the held-out person)."""
    return GestureDataset(manifest=pd.concat([dataset.manifest, extra.manifest], ignore_index=True),
                          pose=dataset.pose | extra.pose, hands=dataset.hands | extra.hands,
                          hands_detected=dataset.hands_detected | extra.hands_detected, info=dataset.info)


def _video_fold(job: tuple[Any, dict[str, Any], str, Preset, str, list[str], int]) -> dict[str, Any]:
    """One outer fold: the preset trained on the training subjects' real clips alone ("off") and with
    each set of imitated clips of the same subjects added; the held-out subject's real clips scored."""
    dataset, extras, task, preset, held_out, train_subjects, seed = job
    torch.set_num_threads(1)
    started = time.perf_counter()
    test_clips = dataset.select(kind=task, subjects=[held_out]).clips()
    out: dict[str, Any] = {"subject": held_out}
    for name, extra in (("off", None), *extras.items()):
        training = dataset if extra is None else with_clips(dataset, extra)
        trained = train_model(training, task, preset, subjects=train_subjects, seed=seed)
        out[name] = predict_clips(trained, test_clips)
        out[f"{name}_epochs"] = trained.metrics["epochs"]
    out["seconds"] = time.perf_counter() - started
    return out


def run_variants(dataset: Any, task: str, preset: Preset, seed: int, strength: float,
                 workers: int, extras: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Per variant (off, on, nested; or off and one per set of imitated clips in ``extras``) a LOSO
    result in the shape ``gesture_nested.summarise`` reads."""
    subjects = dataset.select(kind=task).subjects()
    others = {s: [o for o in subjects if o != s] for s in subjects}
    if extras:
        variants: tuple[str, ...] = ("off", *extras)
        fold, jobs = _video_fold, [(dataset, extras, task, preset, s, others[s], seed) for s in subjects]
    else:
        variants, fold = VARIANTS, _fold
        jobs = [(dataset, task, preset, s, others[s], seed, strength) for s in subjects]
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        folds = list(pool.map(fold, jobs))
    seconds = time.perf_counter() - started
    runs = {}
    for variant in variants:
        rows = [row for fold in folds for row in fold[variant]]
        metrics = metrics_from_predictions(rows, preset.labels)
        metrics.update({"task": task, "preset": f"{preset.name}/{variant}", "seed": seed, "seconds": seconds,
                        "predictions": rows, "folds": [{"subject": f["subject"]} for f in folds]})
        runs[variant] = metrics
    if not extras:
        runs["nested"]["folds"] = [{k: v for k, v in f.items() if k not in VARIANTS} for f in folds]
    return runs


def run_summary(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    off = runs["off"]
    summary = {
        "task": off["task"], "seed": off["seed"], "seconds": round(off["seconds"], 1),
        **{variant: {"macro_f1": round(run["macro_f1"], 4), "accuracy": round(run["accuracy"], 4),
                     "by_distance": {d: round(v["accuracy"], 4) for d, v in run["by_distance"].items()}}
           for variant, run in runs.items()},
    }
    if "nested" not in runs:
        return summary
    nested = runs["nested"]
    return {
        **summary,
        "chosen_strength": {f["subject"]: f["chosen_strength"] for f in nested["folds"]},
        "inner": {f["subject"]: {v: (c["val_accuracy_smoothed"], c["val_accuracy_by_distance"].get("6m"))
                                 for v, c in f["inner"].items()} for f in nested["folds"]},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/datasets/iri"))
    parser.add_argument("--measure", action="store_true", help="only the jitter and detection table")
    parser.add_argument("--task", default="both", choices=("static", "dynamic", "both"))
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--strength", type=float, default=1.0, help="the strength the inner folds weigh against off")
    parser.add_argument("--no-hands", action="store_true", help="the presets without hand landmarks")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--imitated", type=Path, action="append", default=[],
                        help="a dataset of imitated clips (gesture-model imitate-distance): trained on beside the "
                             "real clips, against the real clips alone; repeat for several")
    parser.add_argument("--save", type=Path, help="write every held-out prediction here (JSON, outside the repo)")
    args = parser.parse_args()
    dataset = imported_dataset(args.data)
    if args.measure:
        print(json.dumps(measure(dataset)))
        return 0
    tasks = ("static", "dynamic") if args.task == "both" else (args.task,)
    seeds = [int(s) for s in args.seeds.split(",") if s]
    started = time.perf_counter()
    extras = {path.name: imported_dataset(path) for path in args.imitated}
    variants = ("off", *extras) if extras else VARIANTS
    runs: dict[str, dict[str, list[dict[str, Any]]]] = {t: {v: [] for v in variants} for t in tasks}
    for seed in seeds:
        for task in tasks:
            preset = get_preset(task, "best")
            if args.no_hands:
                preset = replace(preset, features=replace(preset.features, hands=False))
            result = run_variants(dataset, task, preset, seed, args.strength, args.workers, extras)
            for variant, run in result.items():
                runs[task][variant].append(run)
            if args.save is not None:
                save_runs([r for by_variant in runs.values() for rs in by_variant.values() for r in rs], args.save)
            print(json.dumps({"progress": run_summary(result)}), flush=True)
    protocol = ("leave-one-subject-out, imitated clips of the training subjects added to training"
                if extras else "nested leave-one-subject-out, the distance augmentation chosen on inner folds")
    summary: dict[str, Any] = {"benchmark": "gesture_distance", "protocol": protocol, "strength": args.strength,
                               "hands": not args.no_hands, "seeds": seeds,
                               "imitated": {name: extra.info.get("imitated") for name, extra in extras.items()}}
    for task, by_variant in runs.items():
        labels = get_preset(task, "best").labels
        for variant, task_runs in by_variant.items():
            summary[f"{task}/{variant}"] = summarise(task_runs, labels)
        if extras:
            continue
        summary[f"{task}/nested"]["chosen_strengths"] = [f["chosen_strength"] for r in by_variant["nested"]
                                                         for f in r["folds"]]
    summary["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
