"""A stop is never auto-accepted as another command: the stop guard fitted on validation predictions,
carried by the checkpoint and the predictor, passed on by the live pipeline and enforced by AutoAccept."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from gesture_model.calibration import stop_guard, trusted_confidence
from gesture_model.datasets import GestureDataset
from gesture_model.predict import GesturePredictor, Prediction, StreamUpdate
from gesture_model.presets import get_preset
from gesture_model.train import TrainedModel, train_model
from study_app.live.pipeline import LivePipeline, Models, PipelineConfig, Suggestion
from study_app.live.sources import Frame
from study_app.robot.commands import CommandName
from study_app.wizard.runtime import AutoAccept


def test_stop_guard_is_the_highest_confidence_of_a_stop_taken_for_each_label() -> None:
    names = ("yes", "stop", "left")
    probabilities = np.array([
        [0.70, 0.20, 0.10],  # a stop taken for yes at 0.70
        [0.97, 0.02, 0.01],  # ... and at 0.97
        [0.30, 0.10, 0.60],  # a stop taken for left at 0.60
        [0.10, 0.85, 0.05],  # a stop recognised
        [0.99, 0.00, 0.01],  # a yes: not a stop, no floor from it
    ])
    labels = np.array([1, 1, 1, 1, 0])
    assert stop_guard(probabilities, labels, names) == {"yes": pytest.approx(0.97), "left": pytest.approx(0.60)}
    assert stop_guard(probabilities[3:], labels[3:], names) == {"yes": 0.0, "left": 0.0}
    assert stop_guard(probabilities, labels, ("yes", "no", "left")) == {}  # no stop class: nothing to guard


def test_auto_accept_never_takes_a_likely_stop_for_another_command() -> None:
    auto = AutoAccept(enabled=True, threshold=0.9)
    # The case of issue 17: a stop at 6 m suggested as yes with confidence 0.97.
    assert auto.applies(CommandName.YES, 0.97)  # the threshold alone lets it through
    assert not auto.applies(CommandName.YES, 0.97, floor=0.97)  # the model's own stop confusion: not above it
    assert auto.applies(CommandName.YES, 0.98, floor=0.97)
    assert not auto.applies(CommandName.YES, 0.97, stop_probability=0.03)  # stop not negligible
    assert auto.applies(CommandName.YES, 0.97, stop_probability=0.01)
    assert auto.applies(CommandName.STOP, 0.9, stop_probability=0.9, floor=1.0)  # a stop itself always may
    assert not auto.applies(CommandName.STOP, 0.89)
    assert not auto.applies(None, 0.99)
    assert not AutoAccept(enabled=False).applies(CommandName.YES, 1.0)
    assert auto.to_json()["stop_veto"] == 0.02
    # Why a suggestion waits for the wizard, as the console shows it.
    assert auto.withheld(CommandName.YES, 0.98, floor=0.97) is None
    assert auto.withheld(CommandName.YES, 0.5) == "confidence under the threshold 0.90"
    assert auto.withheld(CommandName.YES, 0.97, floor=0.97) == "this model auto-accepts this gesture only above 0.97"
    assert "never auto-accepted" in auto.withheld(CommandName.COME, 0.999, floor=1.0)
    assert not auto.applies(CommandName.COME, 1.0, floor=1.0)
    assert auto.withheld(CommandName.YES, 0.97, stop_probability=0.03) == "it may be a stop (stop probability 0.03)"


def test_the_trusted_confidence_is_the_lowest_above_which_validation_suggestions_were_97_percent_right() -> None:
    names = ("yes", "left", "no_gesture")

    def clips(confidences: list[float], right: list[bool], predicted: int = 0) -> tuple[np.ndarray, np.ndarray]:
        probabilities = np.zeros((len(confidences), 3))
        probabilities[:, predicted] = confidences
        probabilities[:, (predicted + 1) % 3] = 1 - np.array(confidences)
        labels = np.array([predicted if r else (predicted + 1) % 3 for r in right])
        return probabilities, labels

    # 40 suggestions from 0.99 down to 0.55, the 13th and the last two wrong: the 38 most confident are
    # 37 right (97.4%), the 39 most confident 37 (94.9%).
    confidences = list(np.linspace(0.99, 0.55, 40).round(4))
    right = [n not in (12, 38, 39) for n in range(40)]
    probabilities, labels = clips(confidences, right)
    trusted = trusted_confidence(probabilities, labels, names)
    assert trusted == confidences[38]  # must exceed the first one left out
    covered = [r for c, r in zip(confidences, right, strict=True) if c > trusted]
    assert (len(covered), sum(covered)) == (38, 37)
    assert trusted_confidence(*clips(confidences, [True] * 40), names) == 0.0  # always right: every suggestion
    # The most confident ones wrong: no confidence gets 97% on a tenth of the clips, never auto-accepted.
    assert trusted_confidence(*clips(confidences, [False] * 5 + [True] * 35), names) == 1.0
    # Answers of the model's own no_gesture class are never suggestions, so never covered.
    none_probabilities, none_labels = clips([0.99] * 10, [True] * 10, predicted=2)
    assert trusted_confidence(none_probabilities, none_labels, names) == 1.0


def _with_stop(dataset: GestureDataset) -> GestureDataset:
    """The synthetic static set with its open-hand 'left' gesture called 'stop'."""
    manifest = dataset.manifest.copy()
    manifest["gesture"] = manifest["gesture"].replace({"left": "stop"})
    manifest["clip_id"] = manifest["clip_id"].str.replace("left", "stop")
    rename = dict(zip(dataset.manifest["clip_id"], manifest["clip_id"], strict=True))
    return GestureDataset(manifest=pd.DataFrame(manifest), pose={rename[k]: v for k, v in dataset.pose.items()},
                          info=dict(dataset.info))


@pytest.fixture(scope="module")
def stop_model(static_dataset: GestureDataset) -> TrainedModel:
    best = get_preset("static", "best")
    preset = replace(best, features=replace(best.features, hands=False),
                     train=replace(best.train, max_epochs=8, eval_every=2, inner_folds=3, ensemble=1, mirror=False))
    return train_model(_with_stop(static_dataset), "static", preset, subjects=["S1", "S2", "S3"])


def test_the_checkpoint_and_the_predictor_carry_the_stop_guard(stop_model: TrainedModel, tmp_path: Path,
                                                               static_dataset: GestureDataset) -> None:
    floors = stop_model.auto_accept_floor
    assert set(floors) == set(stop_model.preset.labels) - {"stop"}
    trusted = stop_model.metrics["trusted_confidence"]
    assert all(value >= trusted for value in floors.values())  # the higher of the stop guard and the trust
    assert all(0.0 <= value <= 1.0 for value in floors.values())
    path = stop_model.save(tmp_path / "static.pt")
    predictor = GesturePredictor.from_checkpoint(path)
    assert predictor.auto_accept_floor == pytest.approx(floors)
    for clip in _with_stop(static_dataset).select(subjects=["S4"]).clips():
        prediction = predictor.predict(clip.pose[-1])
        assert prediction.stop_probability == pytest.approx(prediction.probabilities["stop"])
        assert prediction.auto_accept_floor == floors.get(prediction.label, 0.0)
    # A checkpoint from before the stop guard: no floor, the console's threshold alone.
    raw = torch.load(path, weights_only=True)
    del raw["auto_accept_floor"]
    torch.save(raw, tmp_path / "older.pt")
    assert GesturePredictor.from_checkpoint(tmp_path / "older.pt").predict(clip.pose[-1]).auto_accept_floor == 0.0


def test_the_live_pipeline_passes_the_guard_with_each_suggestion() -> None:
    suggestions: list[Suggestion] = []
    pipeline = LivePipeline(source=None, models=Models(),  # type: ignore[arg-type]
                            config=PipelineConfig(min_confidence=0.5, hold_frames=1, dynamic_hold=1),
                            on_suggestion=suggestions.append)
    static = Prediction("yes", 0.97, {"yes": 0.97, "stop": 0.03}, task="static", auto_accept_floor=0.99,
                        stop_probability=0.03)
    pipeline._suggest(Frame(1, 1_000_000_000), StreamUpdate(1.0, True, static, None))
    assert (suggestions[-1].gesture, suggestions[-1].auto_accept_floor, suggestions[-1].stop_probability) == (
        "yes", 0.99, 0.03)
    # A dynamic suggestion while the static model sees a likely stop gets the static model's stop probability.
    held_stop = Prediction("stop", 0.6, {"stop": 0.6, "yes": 0.4}, task="static", stop_probability=0.6)
    come = Prediction("come", 0.95, {"come": 0.95, "back": 0.05}, task="dynamic")
    pipeline._suggest(Frame(2, 5_000_000_000), StreamUpdate(5.0, True, held_stop, come))
    dynamic = [s for s in suggestions if s.task == "dynamic"][-1]
    assert dynamic.gesture == "come" and dynamic.stop_probability == 0.6
    assert not AutoAccept(True, 0.9).applies(CommandName.COME, dynamic.confidence,
                                             stop_probability=dynamic.stop_probability)


def test_on_real_people_no_held_out_stop_is_auto_accepted_as_another_command(
        iri_root: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    """The body-frame pose model without hands (where stop and yes are confused most) trained on S1-S6 of
    the real dataset; S7's and S8's stops through the checkpoint's predictor (about 20 s: the import reads
    the stored pose landmarks only)."""
    from gesture_model.datasets import import_iri
    from study_app.robot.commands import command_for_gesture

    dataset = import_iri(iri_root, tmp_path_factory.mktemp("iri") / "iri", hands="no", progress=False)
    best = get_preset("static", "best")
    preset = replace(best, features=replace(best.features, hands=False),
                     train=replace(best.train, max_epochs=24, ensemble=1))
    trained = train_model(dataset, "static", preset, subjects=["S1", "S2", "S3", "S4", "S5", "S6"])
    predictor = GesturePredictor.from_checkpoint(trained.save(tmp_path_factory.mktemp("ckpt") / "static.pt"))
    stops = [c for c in dataset.select(kind="static", subjects=["S7", "S8"]).clips() if c.gesture == "stop"]
    assert len(stops) == 6
    for clip in stops:
        prediction = predictor.predict(clip.pose)
        if prediction.label in ("stop", "no_gesture"):
            continue
        command = command_for_gesture(prediction.label)
        for threshold in (0.05, 0.5, 0.7, 0.9, 0.99):  # the console offers 0.05 to 1
            assert not AutoAccept(True, threshold).applies(
                command, prediction.confidence, stop_probability=prediction.stop_probability,
                floor=prediction.auto_accept_floor), (clip.clip_id, prediction)
