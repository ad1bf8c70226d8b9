"""What each ingredient of the ``best`` presets is worth: leave-one-subject-out (nested, as everywhere)
for a ladder of variants from the paper's model to ``best``; prints one JSON line.

Static ladder: paper -> body-frame pose (shoulder origin and scale), one frame -> + mirrored copies ->
+ hand landmarks -> + last 10 frames averaged -> best (+ standardised inputs, 3 networks averaged).
Dynamic ladder: best without hand landmarks, best without the canonical arm, best with a 3-step kernel,
best with geometry augmentation and hand dropout, best with test-time crops, best without the
no_gesture examples from static clips, best. Takes
about 10-25 minutes on two cores. Needs an imported dataset with hands (``make model``).

Run: .venv/bin/python benchmarks/gesture_ablation.py [--data data/datasets/iri] [--task static|dynamic|both]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

from _gesture_data import imported_dataset  # benchmarks/_gesture_data.py: the script folder is on sys.path

from gesture_model.evaluate import loso
from gesture_model.presets import Preset, get_preset


def static_ladder() -> list[tuple[str, Preset]]:
    best = get_preset("static", "best")
    plain_model = {"hidden": (128, 64), "dropout": 0.2}
    single = replace(best.train, mirror=False, hand_dropout=0.0, ensemble=1)
    pose_only = replace(best, model=plain_model, train=single,
                        features=replace(best.features, hands=False, frames=1, predict_frames=1))
    mirrored = replace(pose_only, train=replace(single, mirror=True))
    hands = replace(mirrored, features=replace(mirrored.features, hands=True),
                    train=replace(mirrored.train, hand_dropout=best.train.hand_dropout))
    frames = replace(hands, features=replace(hands.features, frames=best.features.frames,
                                             predict_frames=best.features.predict_frames))
    return [("paper", get_preset("static", "paper")), ("body_frame_pose", pose_only), ("+mirror", mirrored),
            ("+hands", hands), ("+10_frames", frames), ("best", best)]


def dynamic_ladder() -> list[tuple[str, Preset]]:
    best = get_preset("dynamic", "best")
    return [
        ("paper", get_preset("dynamic", "paper")),
        ("best_without_hands", replace(best, features=replace(best.features, hands=False))),
        ("best_without_canonical_arm", replace(best, features=replace(best.features, canonical_arm=False),
                                               train=replace(best.train, mirror=True))),
        ("best_kernel_3", replace(best, model={**best.model, "kernel_size": 3, "channels": (64, 64)})),
        ("best_with_geometry_augmentation_and_hand_dropout", replace(best, train=replace(
            best.train, rotate_deg=15.0, scale_jitter=0.1, amplitude_jitter=0.2, time_warp=0.2, hand_dropout=0.15))),
        ("best_with_test_crops", replace(best, features=replace(best.features, test_crops=3))),
        ("best_without_static_as_none", replace(best, train=replace(best.train, static_as_none=0))),
        ("best", best),
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/datasets/iri"))
    parser.add_argument("--task", default="both", choices=("static", "dynamic", "both"))
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--variants", default="", help="comma-separated variant names to run (default: all)")
    args = parser.parse_args()
    wanted = {name for name in args.variants.split(",") if name}
    dataset = imported_dataset(args.data)
    tasks = ("static", "dynamic") if args.task == "both" else (args.task,)
    result: dict[str, object] = {"benchmark": "gesture_ablation", "protocol": "nested leave-one-subject-out"}
    started = time.perf_counter()
    for task in tasks:
        ladder = static_ladder() if task == "static" else dynamic_ladder()
        rows = []
        for name, preset in ladder:
            if wanted and name not in wanted:
                continue
            metrics = loso(dataset, task, preset, workers=args.workers)
            rows.append({"variant": name, "accuracy": round(metrics["accuracy"], 4),
                         "macro_f1": round(metrics["macro_f1"], 4),
                         "per_class_f1": {k: round(v["f1"], 3) for k, v in metrics["per_class"].items()}})
        result[task] = rows
    result["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
