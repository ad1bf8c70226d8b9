"""Confidence a wizard can trust, on people the model has never seen; prints one JSON line.

Leave-one-subject-out (the outer folds) of the ``best`` presets: inside each fold the temperature is
fitted on out-of-fold predictions of the training subjects only (inner folds of whole subjects, see
``gesture_model.train``), then the held-out subject's predictions are scored:

* expected calibration error (10 equal-width bins) before (temperature 1) and after calibration;
* the coverage/accuracy curve: accepting the suggestions whose calibrated confidence is at least t,
  the share of held-out clips covered and the accuracy of those; the point at 80% coverage;
* the stop guard of the live console (``study_app.wizard.runtime.AutoAccept.applies``): for each
  auto-accept threshold, how many held-out stops would have been auto-accepted as another command
  with the threshold alone and with the guard, and what the guard costs in correct auto-accepts;
  for the dynamic model, the held-out subjects' static stop clips (a person holding up a stop) with
  the static model's stop probability of the same clip, as the live pipeline passes it;
* auto-accept as the console does it: per threshold, the share of held-out clips auto-accepted and
  how many of those were right, with the threshold alone and with the fold's floors (the stop guard
  and the trusted confidence: auto-accept only above the confidence at which the fold's validation
  suggestions were 97% right, never for a model that got there at no confidence);
* ``--png PATH``: the reliability diagrams and the coverage curves (not committed: derived data).

``--from RUNS.json`` reads the runs ``benchmarks/gesture_nested.py --save`` wrote instead of training
(takes seconds); otherwise the folds are trained here (about 1 minute static, 2 minutes dynamic per
seed on two cores). Needs an imported dataset with hands (``make model``).

Run: .venv/bin/python benchmarks/gesture_calibration.py [--task both] [--seeds 0,1,2] [--png rel.png]
     [--from /tmp/gesture_runs.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from _gesture_data import imported_dataset, load_runs  # benchmarks/_gesture_data.py

from gesture_model.calibration import (
    at_coverage,
    coverage_curve,
    expected_calibration_error,
    reliability_bins,
)
from gesture_model.evaluate import loso
from gesture_model.predict import NO_GESTURE
from study_app.robot.commands import CommandName, command_for_gesture
from study_app.wizard.runtime import AutoAccept

THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99)
COVERAGES = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


def suggestion_confidence(row: dict[str, Any]) -> float:
    """A prediction's confidence as a suggestion: an answer of the model's own no_gesture class is never
    shown, so it is never covered (0)."""
    return 0.0 if row["predicted"] == NO_GESTURE else float(row["confidence"])


def calibration_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    correct = np.array([r["true"] == r["predicted"] for r in rows])
    after = np.array([r["confidence"] for r in rows])
    before = np.array([r["uncalibrated_confidence"] for r in rows])
    shown = np.array([suggestion_confidence(r) for r in rows])
    curve = coverage_curve(shown, correct)
    return {
        "n": len(rows),
        "accuracy": round(float(correct.mean()), 4),
        "ece_before": round(expected_calibration_error(before, correct), 4),
        "ece_after": round(expected_calibration_error(after, correct), 4),
        "at_coverage": {f"{c:.0%}": {k: round(v, 4) for k, v in at_coverage(shown, correct, c).items()}
                        for c in COVERAGES},
        "at_threshold": {
            str(t): {"coverage": round(float((shown >= t).mean()), 4),
                     "accuracy": round(float(correct[shown >= t].mean()), 4) if (shown >= t).any() else None}
            for t in THRESHOLDS},
        "_curve": curve,
        "_bins": {"before": reliability_bins(before, correct), "after": reliability_bins(after, correct)},
    }


def command_of(label: str) -> CommandName | None:
    try:
        return command_for_gesture(label)
    except ValueError:  # no_gesture
        return None


def stop_probability(row: dict[str, Any], static_stop: dict[tuple[int, str], float] | None) -> float | None:
    """The stop probability the live pipeline passes with a suggestion: the model's own, else (a dynamic
    model) the static model's on the same clip."""
    if row["stop_probability"] is None and static_stop is not None:
        return static_stop.get((row["seed"], row["clip_id"]))
    return row["stop_probability"]


def stop_guard_summary(rows: list[dict[str, Any]], static_stop: dict[tuple[int, str], float] | None = None,
                       ) -> dict[str, Any]:
    """Per auto-accept threshold: stops (true class stop, or a held stop pose) auto-accepted as another
    command with the threshold alone and with the guard; correct non-stop auto-accepts kept by the guard."""
    table = {}
    for threshold in THRESHOLDS:
        auto = AutoAccept(True, threshold)
        stops_bare = stops_guarded = correct_bare = correct_guarded = wrong_bare = wrong_guarded = 0
        for row in rows:
            command = command_of(row["predicted"])
            if command is None or command is CommandName.STOP:
                continue
            stop_p = stop_probability(row, static_stop)
            at_bare = auto.applies(command, row["confidence"])  # no stop probability, no floor: the threshold
            at_guard = auto.applies(command, row["confidence"], stop_probability=stop_p, floor=row["auto_accept_floor"])
            is_stop = row["gesture"] == "stop"
            right = row["true"] == row["predicted"]
            stops_bare += at_bare and is_stop
            stops_guarded += at_guard and is_stop
            correct_bare += at_bare and right
            correct_guarded += at_guard and right
            wrong_bare += at_bare and not right
            wrong_guarded += at_guard and not right
        table[str(threshold)] = {
            "stops_auto_accepted_as_other": {"threshold_only": stops_bare, "with_guard": stops_guarded},
            "wrong_auto_accepts": {"threshold_only": wrong_bare, "with_guard": wrong_guarded},
            "correct_auto_accepts": {"threshold_only": correct_bare, "with_guard": correct_guarded},
        }
    stops = [r for r in rows if r["gesture"] == "stop"]
    mistaken = [r for r in stops if r["predicted"] not in ("stop", NO_GESTURE)]
    return {
        "stop_clips": len(stops),
        "stops_taken_for_another_label": len(mistaken),
        "highest_confidence_of_those": round(max((r["confidence"] for r in mistaken), default=0.0), 4),
        "by_threshold": table,
    }


def auto_accept_summary(rows: list[dict[str, Any]], static_stop: dict[tuple[int, str], float] | None = None,
                        ) -> dict[str, Any]:
    """What auto-accept would do on the held-out clips, per console threshold: with the threshold alone,
    and as the console does it (the fold's floors: stop guard and trusted confidence, and the stop
    veto): the share of clips auto-accepted and how many of those were right."""
    table = {}
    for threshold in THRESHOLDS:
        auto = AutoAccept(True, threshold)
        figures = {}
        for how in ("threshold_only", "console"):
            taken = right = 0
            for row in rows:
                command = command_of(row["predicted"])
                stop_p = stop_probability(row, static_stop)
                if how == "threshold_only":
                    applies = auto.applies(command, row["confidence"])
                else:
                    applies = auto.applies(command, row["confidence"], stop_probability=stop_p,
                                           floor=row["auto_accept_floor"])
                taken += applies
                right += applies and row["true"] == row["predicted"]
            figures[how] = {"coverage": round(taken / len(rows), 4), "auto_accepted": taken,
                            "accuracy": round(right / taken, 4) if taken else None}
        table[str(threshold)] = figures
    return table


def plot(summaries: dict[str, dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(summaries) + 1, figsize=(4.2 * (len(summaries) + 1), 4.0))
    for ax, (task, summary) in zip(axes, summaries.items(), strict=False):
        ax.plot([0, 1], [0, 1], color="grey", linestyle=":", linewidth=1)
        for which, style in (("before", "o--"), ("after", "s-")):
            bins = summary["_bins"][which]
            ece = summary[f"ece_{which}"]
            ax.plot([b["confidence"] for b in bins], [b["accuracy"] for b in bins], style,
                    label=f"{which} calibration (ECE {ece:.3f})")
        ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="confidence (bin mean)", ylabel="accuracy",
               title=f"{task} best, held-out subjects (n={summary['n']})")
        ax.legend(loc="upper left", fontsize=8)
    ax = axes[-1]
    for task, summary in summaries.items():
        curve = summary["_curve"]
        ax.plot([p["coverage"] for p in curve], [p["accuracy"] for p in curve], label=task)
    ax.axvline(0.8, color="grey", linestyle=":", linewidth=1)
    ax.axhline(0.97, color="red", linestyle=":", linewidth=1, label="goal 0.97 at 80%")
    ax.set(xlim=(0, 1), ylim=(0.4, 1.01), xlabel="coverage (share of clips suggested)",
           ylabel="accuracy of the suggestions", title="coverage / accuracy (calibrated)")
    ax.legend(loc="lower left", fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def tagged(run: dict[str, Any]) -> list[dict[str, Any]]:
    return [row | {"seed": run["seed"]} for row in run["predictions"]]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/datasets/iri"))
    parser.add_argument("--task", default="both", choices=("static", "dynamic", "both"))
    parser.add_argument("--seeds", default="0", help="comma-separated seeds (default 0)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--png", type=Path, help="write the reliability diagrams and coverage curves here")
    parser.add_argument("--from", dest="runs", type=Path, help="saved runs of gesture_nested.py --save")
    args = parser.parse_args()
    tasks = ("static", "dynamic") if args.task == "both" else (args.task,)
    seeds = [int(s) for s in args.seeds.split(",") if s]
    started = time.perf_counter()
    if args.runs is not None:
        runs = [r for r in load_runs(args.runs) if r["preset"] == "best" and r["task"] in tasks and r["seed"] in seeds]
    else:
        dataset = imported_dataset(args.data)
        runs = [loso(dataset, task, "best", seed=seed, workers=args.workers, held_poses=task == "dynamic")
                for task in tasks for seed in seeds]
    result: dict[str, Any] = {"benchmark": "gesture_calibration", "protocol": "leave-one-subject-out, best presets",
                              "seeds": seeds}
    summaries = {}
    static_stop = {(r["seed"], row["clip_id"]): row["stop_probability"]
                   for r in runs if r["task"] == "static" for row in r["predictions"]}
    for task in tasks:
        task_runs = [r for r in runs if r["task"] == task]
        if not task_runs:
            print(f"no saved {task} best runs for seeds {seeds}", flush=True)
            return 2
        rows = [row for run in task_runs for row in tagged(run)]
        summary = calibration_summary(rows)
        per_seed = [calibration_summary(tagged(run)) for run in task_runs]
        summary["per_seed"] = [{"seed": run["seed"], "ece_before": s["ece_before"], "ece_after": s["ece_after"],
                                "accuracy_at_80%": s["at_coverage"]["80%"]["accuracy"]}
                               for run, s in zip(task_runs, per_seed, strict=True)]
        summary["temperatures"] = [round(f["temperature"], 3) for run in task_runs for f in run["folds"]]
        summary["trusted_confidences"] = [round(f.get("trusted_confidence", 0.0), 4) for run in task_runs
                                          for f in run["folds"]]
        summary["auto_accept"] = auto_accept_summary(rows, static_stop if task == "dynamic" else None)
        if task == "static":
            summary["stop_guard"] = stop_guard_summary(rows)
            summary["floors"] = [f["auto_accept_floor"] for run in task_runs for f in run["folds"]]
        else:
            held = [row | {"seed": run["seed"]} for run in task_runs for fold in run["folds"]
                    for row in fold.get("held_poses", [])]
            summary["stop_guard_on_held_stop_poses"] = stop_guard_summary(held, static_stop or None)
        summaries[task] = summary
        result[task] = {k: v for k, v in summary.items() if not k.startswith("_")}
    if args.png is not None:
        plot(summaries, args.png)
        result["png"] = str(args.png)
    result["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
